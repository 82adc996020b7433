use super::*;
use crate::link::LinkStatus;
use crate::mission::spec::{AreaSpec, MissionSpec};
use crate::planner::{Extent, Method};

fn mission(side: f64, guidance: GuidanceStyle, stall_s: Option<f64>) -> Resolved {
    let area = AreaSpec::Rectangle {
        initial: Extent::square(side),
        final_: Extent::square(side),
        growth: 0.0,
    };
    MissionSpec {
        method: Method::Central,
        guidance,
        stall_s,
        ..MissionSpec::new("t", Some(LatLon::new(22.5, 113.9)), area)
    }
    .resolve()
    .unwrap()
}

fn run_of(r: Resolved, sysids: Vec<u8>) -> RunState {
    let planner = Planner::with_area(r.cfg.clone(), Method::Central, r.area(), sysids.len());
    RunState::new(r, planner, sysids, 1.0, Restored::start())
}

/// A boat at local (e, n), in `mode`, armed, heard just now.
fn boat(r: &Resolved, sysid: u8, e: f64, n: f64, mode: u32) -> Option<VehicleView> {
    Some(VehicleView {
        system_id: sysid,
        link: LinkStatus::Ok,
        mode,
        armed: true,
        position: Some(r.frame.to_global(e, n)),
        velocity_north_mps: 0.0,
        velocity_east_mps: 0.5,
        heading_deg: Some(90.0),
        position_age_s: 0.1,
        heartbeat_age_s: 0.1,
        armable: Some(true),
        // an RTK receiver's
        accuracy_m: Some(0.02),
    })
}

/// At the edge, heading out at full speed: the setpoint stays inside
/// the area (it was 6 m past it, the boats' tracks 5–7 m out).
#[test]
fn setpoints_stay_inside_the_area() {
    for style in [GuidanceStyle::Position, GuidanceStyle::Velocity] {
        let r = mission(50.0, style, None);
        let o = Observation {
            position: Vec2::new(23.0, 0.0),
            velocity: Vec2::new(2.0, 0.0),
            heading_rad: 0.0,
            accuracy_m: 0.0,
        };
        let g = Guidance {
            velocity: [2.0, 0.0],
            heading_rad: 0.0,
            speed_mps: 2.0,
            target: [30.0, 0.0],
            holding: false,
        };
        let reached = match setpoint(&r, &g, o) {
            Setpoint::Position(p) => r.frame.to_local(p).0,
            Setpoint::Velocity { east, .. } => 23.0 + east * LOOKAHEAD_S,
        };
        assert!(reached <= 25.0 + 1e-6, "{style:?}: {reached}");
        assert!(
            reached > 24.5,
            "{style:?}: it still goes to the edge: {reached}"
        );
        // a boat a turn carried 1 m past the edge is sent back to it
        let o3 = Observation {
            position: Vec2::new(26.0, 0.0),
            ..o
        };
        match setpoint(&r, &g, o3) {
            Setpoint::Position(p) => {
                let (e, _) = r.frame.to_local(p);
                assert!((e - 25.0).abs() < 1e-6, "{e}");
            }
            Setpoint::Velocity { east, .. } => assert!(east <= 0.0, "{east}"),
        }
        // inside, away from the edge: unchanged
        let o2 = Observation {
            position: Vec2::new(0.0, 0.0),
            ..o
        };
        if let Setpoint::Position(p) = setpoint(&r, &g, o2) {
            let (e, _) = r.frame.to_local(p);
            assert!((e - 6.0).abs() < 1e-6);
        }
    }
}

/// Setpoints go to GUIDED boats only; a boat found in another mode is
/// released once, with its event, and gets nothing after.
#[test]
fn a_boat_out_of_guided_is_released_and_sent_nothing() {
    let r = mission(60.0, GuidanceStyle::Position, None);
    let mut run = run_of(r.clone(), vec![1, 2]);
    let views = [
        boat(&r, 1, -10.0, 0.0, rover::GUIDED),
        boat(&r, 2, 10.0, 0.0, rover::GUIDED),
    ];
    let out = run.tick(&views);
    assert_eq!(out.t, 0.0);
    let to: Vec<u8> = out.setpoints.iter().map(|s| s.0).collect();
    assert_eq!(to, vec![1, 2]);
    assert!(out.events.is_empty(), "{:?}", out.events);
    assert!(
        !out.new_cells.is_empty(),
        "the boats' footprints are covered"
    );
    assert_eq!(out.tracks.len(), 2, "the first tick is a track time");
    let views = [
        boat(&r, 1, -10.0, 0.0, rover::GUIDED),
        boat(&r, 2, 10.0, 0.0, rover::MANUAL),
    ];
    let out = run.tick(&views);
    assert!((out.t - r.cfg.dt).abs() < 1e-12);
    let to: Vec<u8> = out.setpoints.iter().map(|s| s.0).collect();
    assert_eq!(to, vec![1]);
    match &out.events[..] {
        [(Some(2), MissionEvent::VesselReleased { reason, mode })] => {
            assert!(reason.contains("MANUAL"), "{reason}");
            assert_eq!(mode.as_deref(), Some("MANUAL"));
        }
        other => panic!("{other:?}"),
    }
    // back in GUIDED on its own: still out until an operator rejoins it
    let views = [
        boat(&r, 1, -10.0, 0.0, rover::GUIDED),
        boat(&r, 2, 10.0, 0.0, rover::GUIDED),
    ];
    let out = run.tick(&views);
    assert_eq!(out.setpoints.len(), 1);
    assert!(out.events.is_empty());
    assert!(run.rejoin(1));
    assert!(!run.rejoin(1));
    assert_eq!(run.tick(&views).setpoints.len(), 2);
}

#[test]
fn a_paused_run_does_nothing() {
    let r = mission(60.0, GuidanceStyle::Position, None);
    let mut run = run_of(r.clone(), vec![1]);
    run.paused = true;
    let out = run.tick(&[boat(&r, 1, 0.0, 0.0, rover::MANUAL)]);
    assert!(out.setpoints.is_empty() && out.events.is_empty() && out.new_cells.is_empty());
    assert!(out.end.is_none());
    assert_eq!(run.t, 0.0, "mission time stands still");
    assert!(run.released[0].is_none(), "nothing is noticed while paused");
}

/// Track points every second, snapshots every two, of mission time.
#[test]
fn tracks_and_snapshots_follow_mission_time() {
    let r = mission(200.0, GuidanceStyle::Position, None);
    let mut run = run_of(r.clone(), vec![1]);
    let per_s = (1.0 / r.cfg.dt).round() as usize;
    let (mut tracks, mut snaps) = (0, 0);
    for _ in 0..(5 * per_s) {
        let out = run.tick(&[boat(&r, 1, 0.0, 0.0, rover::GUIDED)]);
        tracks += out.tracks.len();
        snaps += out.snapshot_due as usize;
        assert!(out.end.is_none());
    }
    assert_eq!(tracks, 5);
    assert_eq!(snaps, 2);
}

/// No boat seen for the grace: the run fails, saying why.
#[test]
fn a_run_with_no_boat_fails_after_the_grace() {
    let r = mission(60.0, GuidanceStyle::Position, None);
    let mut run = run_of(r.clone(), vec![1]);
    let ticks = (NO_BOAT_GRACE_S / r.cfg.dt).round() as usize;
    for k in 0..ticks {
        let out = run.tick(&[None]);
        assert!(out.end.is_none(), "ended at tick {k}");
    }
    match run.tick(&[None]).end {
        Some(End::Failed(why)) => assert!(why.contains("no boat"), "{why}"),
        other => panic!("{other:?}"),
    }
}

/// A boat that stays put covers its footprint once, then nothing: one
/// stall report after the mission's stall time.
#[test]
fn a_stall_is_reported_once() {
    let r = mission(200.0, GuidanceStyle::Position, Some(10.0));
    let mut run = run_of(r.clone(), vec![1]);
    let mut stalls = Vec::new();
    for _ in 0..(20.0 / r.cfg.dt) as usize {
        let out = run.tick(&[boat(&r, 1, 0.0, 0.0, rover::GUIDED)]);
        for (_, e) in out.events {
            if let MissionEvent::Stalled {
                since_s,
                cells_left,
                ..
            } = e
            {
                stalls.push((out.t, since_s, cells_left));
            }
        }
    }
    assert_eq!(stalls.len(), 1, "{stalls:?}");
    let (at, since, left) = stalls[0];
    assert!(at - since >= 10.0 - 1e-9 && at - since < 10.5, "{stalls:?}");
    assert!(left > 0);
}

/// Honest coverage: a boat that does not report its accuracy is taken to
/// be a plain receiver's (`default_accuracy_m`, 2 m) and claims only
/// within d_s − 1.5·2 m = 2 m of where it says it is: the 6 m square an
/// RTK boat sees whole from its centre is not complete, and one that says
/// 1 m claims between the two.
#[test]
fn a_boat_claims_what_its_accuracy_allows() {
    let r = mission(6.0, GuidanceStyle::Position, None);
    let covered = |acc: Option<f64>| {
        let mut run = run_of(r.clone(), vec![1]);
        let mut b = boat(&r, 1, 0.0, 0.0, rover::GUIDED);
        if let Some(v) = b.as_mut() {
            v.accuracy_m = acc;
        }
        let out = run.tick(&[b]);
        (out.end.is_some(), run.planner.coverage().covered_cells)
    };
    let (rtk_done, rtk) = covered(Some(0.02));
    let (one_done, one) = covered(Some(1.0));
    let (none_done, none) = covered(None);
    assert!(rtk_done && !one_done && !none_done);
    assert!(rtk > one && one > none && none > 0, "{rtk} {one} {none}");
}

/// How sure each claim was: an RTK boat's claims are all sure; a boat known
/// to 2 m claims within 2 m (d_s 5 − 1.5·2), each with Φ((5 − d)/2) ≥ 93 %,
/// those in the footprint's outer half-metre under `LOW_CONFIDENCE`; the
/// snapshot keeps the confidence and a snapshot from before it reads as
/// unknown.
#[test]
fn each_claim_carries_how_sure_it_was() {
    assert!((claim_confidence(5.0, 5.0, 2.0) - 0.5).abs() < 1e-6);
    assert!((claim_confidence(5.0, 2.0, 2.0) - 0.933_193).abs() < 1e-5);
    assert!((claim_confidence(5.0, 7.0, 2.0) - 0.158_655).abs() < 1e-5);
    assert_eq!(claim_confidence(5.0, 4.9, 0.0), 1.0);
    let r = mission(30.0, GuidanceStyle::Position, None);
    let conf = |acc: f64| {
        let mut run = run_of(r.clone(), vec![1]);
        let mut b = boat(&r, 1, 0.0, 0.0, rover::GUIDED);
        if let Some(v) = b.as_mut() {
            v.accuracy_m = Some(acc);
        }
        let out = run.tick(&[b]);
        assert_eq!(out.new_cells.len(), out.new_confidence.len());
        (out.new_confidence, run)
    };
    let (rtk, _) = conf(0.02);
    assert!(rtk.iter().all(|&c| c >= LOW_CONFIDENCE), "{rtk:?}");
    let (gnss, mut run) = conf(2.0);
    assert!(gnss.iter().all(|&c| c >= 0.933), "{gnss:?}");
    let low = gnss.iter().filter(|&&c| c < LOW_CONFIDENCE).count();
    assert!(low > 0 && low < gnss.len(), "{low} of {}", gnss.len());
    // a later look from nearer makes an edge claim sure, listed again with
    // its first cover time
    let mut b = boat(&r, 1, 1.0, 0.0, rover::GUIDED);
    if let Some(v) = b.as_mut() {
        v.accuracy_m = Some(2.0);
    }
    let out = run.tick(&[b]);
    assert!(!out.firmed.is_empty());
    assert!(
        out.firmed
            .iter()
            .all(|&(_, t, k)| t == 0.0 && k >= LOW_CONFIDENCE)
    );
    // kept through a snapshot; an old one's reads as unknown
    let geom = run.planner.area().geom;
    let maps = crate::planner::grid::Bitset::new(geom.cells());
    let blob =
        super::super::snapshot::encode_maps(&[&maps], &[&maps], &run.cover_time, &run.confidence);
    let (_, _, cover, back) = super::super::snapshot::decode_maps(&blob, geom.cells()).unwrap();
    assert_eq!(cover.len(), back.len());
    let same = |a: f32, b: f32| a == b || (a.is_nan() && b.is_nan());
    assert!(back.iter().zip(&run.confidence).all(|(a, b)| same(*a, *b)));
    let old = super::super::snapshot::encode_maps(&[&maps], &[&maps], &run.cover_time, &[]);
    let (_, _, _, unknown) = super::super::snapshot::decode_maps(&old, geom.cells()).unwrap();
    assert!(unknown.iter().all(|c| c.is_nan()));
}

/// A small area the boat sees whole: complete on the first tick.
#[test]
fn a_run_completes_when_the_area_is_covered() {
    let r = mission(4.0, GuidanceStyle::Position, None);
    let mut run = run_of(r.clone(), vec![1]);
    let out = run.tick(&[boat(&r, 1, 0.0, 0.0, rover::GUIDED)]);
    assert_eq!(out.end, Some(End::Completed));
    assert_eq!(out.new_cells.len(), run.planner.coverage().covered_cells);
    assert_eq!(run.metrics.milestones.t99, Some(0.0));
    assert!(run.cover_time.contains(&0.0));
}

/// Position guidance carries the planner's speed as a guided speed: sent
/// with the first target, again when it changes by a step or a second has
/// passed, never while holding, never for velocity guidance (its speed is
/// in the setpoint). A boat the filter slowed to 0.5 m/s near the shore
/// drove its 3 m look-ahead point at 1.5 m/s: the autopilot's own speed.
#[test]
fn position_guidance_sends_the_planners_speed() {
    let g = |speed_mps: f64, holding: bool| Guidance {
        velocity: [speed_mps, 0.0],
        heading_rad: 0.0,
        speed_mps,
        target: [30.0, 0.0],
        holding,
    };
    let r = mission(60.0, GuidanceStyle::Position, None);
    let mut run = run_of(r, vec![1]);
    assert_eq!(run.guided_speed(0, &g(0.52, false)), Some(0.5));
    run.t += 0.1;
    assert_eq!(run.guided_speed(0, &g(0.51, false)), None, "unchanged");
    assert_eq!(run.guided_speed(0, &g(0.0, true)), None, "holding");
    run.t += 0.1;
    assert_eq!(run.guided_speed(0, &g(1.2, false)), Some(1.2), "changed");
    run.t += 0.5;
    assert_eq!(run.guided_speed(0, &g(1.2, false)), None);
    run.t += 0.5;
    assert_eq!(run.guided_speed(0, &g(1.2, false)), Some(1.2), "refreshed");
    assert_eq!(run.guided_speed(0, &g(9.0, false)), Some(2.0), "u_max");
    let r = mission(60.0, GuidanceStyle::Velocity, None);
    let mut run = run_of(r, vec![1]);
    assert_eq!(run.guided_speed(0, &g(1.0, false)), None, "velocity");
}

/// The island lake as exported, and a point west of the island's middle,
/// 1 m off its shore (a boat there heading east heads onto it).
fn off_the_island() -> (Resolved, Vec2) {
    let file = format!(
        "{}/tests/fixtures/island-lake.geojson",
        env!("CARGO_MANIFEST_DIR")
    );
    let upload = crate::mission::spec::UploadOptions::default();
    let r = crate::mission::spec::parse_upload(&std::fs::read(file).unwrap(), &upload)
        .unwrap()
        .resolve()
        .unwrap();
    let mut p = Vec2::new(12.0, -4.0);
    while !r.on_water(p) || (r.nearest_edge(p) - p).norm() < 1.0 {
        p.x -= 0.01;
    }
    (r, p)
}

/// A boat within the keep of the shore (1.5 m of it, half the margin),
/// aiming at the island: its setpoint keeps the keep. It was the shore
/// point nearest the aim, and the autopilot drove onto the shore.
#[test]
fn a_boat_near_the_shore_is_led_off_it() {
    let (r, p) = off_the_island();
    let keep = 0.5 * r.shore_margin();
    let shore = |p: Vec2| (r.nearest_edge(p) - p).norm();
    let o = Observation {
        position: p,
        velocity: Vec2::new(0.5, 0.0),
        heading_rad: 0.0,
        accuracy_m: 0.0,
    };
    for speed_mps in [0.5, 2.0] {
        let g = Guidance {
            velocity: [speed_mps, 0.0],
            heading_rad: 0.0,
            speed_mps,
            target: [12.0, -4.0],
            holding: false,
        };
        let Setpoint::Position(at) = setpoint(&r, &g, o) else {
            panic!("position guidance");
        };
        let (e, n) = r.frame.to_local(at);
        let q = Vec2::new(e, n);
        assert!(r.on_water(q), "{q:?} ashore");
        assert!(
            shore(q) >= keep,
            "the setpoint {q:?} is {:.2} m from the shore",
            shore(q)
        );
    }
}

/// A stop is the boat's own position, even within the keep of the shore:
/// it was a point 3 m inside the water from the shore, behind a boat
/// heading for the shore, and an autopilot turns round to a point behind it
/// at the last speed it was given — live, a boat the filter had told to
/// stop 1.5 m off the shore sped up from 0.3 to 0.9 m/s, swung round
/// through the shore and went 1.8 m onto the land.
#[test]
fn a_stop_by_the_shore_is_the_boats_own_position() {
    let (r, p) = off_the_island();
    let o = Observation {
        position: p,
        velocity: Vec2::new(0.3, 0.0),
        heading_rad: 0.0,
        accuracy_m: 0.0,
    };
    for holding in [false, true] {
        let g = Guidance {
            velocity: [0.0, 0.0],
            heading_rad: std::f64::consts::PI,
            speed_mps: 0.0,
            target: [0.0, -4.0],
            holding,
        };
        let Setpoint::Position(at) = setpoint(&r, &g, o) else {
            panic!("position guidance");
        };
        let (e, n) = r.frame.to_local(at);
        let q = Vec2::new(e, n);
        assert!((q - p).norm() < 0.01, "a stop at {q:?}, the boat at {p:?}");
    }
}

/// Issue 31: a boat the filter holds for good must be named in the stall
/// report, with what holds it. A boat 0.8 m off the north shore of a 40 m
/// pond, facing it, its target behind it (it has no reverse and no room to
/// turn), reported where it is tick after tick: within the stall time the
/// event names it in `held`, and its cause says the shore holds it.
#[test]
fn a_stall_names_the_boat_the_shore_holds() {
    let (lat, lon): (f64, f64) = (22.5, 113.9);
    let (dn, de) = (
        20.0 / 111_320.0,
        20.0 / (111_320.0 * lat.to_radians().cos()),
    );
    let ring = [
        [lon - de, lat - dn],
        [lon + de, lat - dn],
        [lon + de, lat + dn],
        [lon - de, lat + dn],
    ];
    let spec: MissionSpec = serde_json::from_value(serde_json::json!({
        "name": "pond", "origin": {"lat": lat, "lon": lon}, "stall_s": 10.0,
        "area": {"type": "polygon", "coordinates": ring}}))
    .unwrap();
    let r = spec.resolve().unwrap();
    let mut run = run_of(r.clone(), vec![1]);
    let (_, n) = r.frame.to_local(r.frame.to_global(0.0, 19.2));
    let view = Some(VehicleView {
        heading_deg: Some(0.0),
        velocity_north_mps: 0.0,
        velocity_east_mps: 0.0,
        ..boat(&r, 1, 0.0, n, rover::GUIDED).unwrap()
    });
    let mut stall = None;
    for _ in 0..(15.0 / r.cfg.dt) as usize {
        let out = run.tick(&[view]);
        for (_, e) in out.events {
            if let MissionEvent::Stalled { held, cause, .. } = e {
                stall = Some((out.t, held, cause));
            }
        }
    }
    let (at, held, cause) = stall.expect("a stall report");
    assert!(at <= 10.5, "reported at {at:.1} s");
    assert_eq!(held, vec![1], "{cause}");
    assert!(
        cause.contains("vessel 1") && cause.contains("the shore"),
        "{cause}"
    );
}
