use super::*;
use crate::planner::Extent;

#[test]
fn seeds_and_areas_parse() {
    assert_eq!(parse_seeds("3").unwrap(), vec![1, 2, 3]);
    assert_eq!(parse_seeds("4,9").unwrap(), vec![4, 9]);
    assert_eq!(parse_seeds("10..13").unwrap(), vec![10, 11, 12]);
    assert_eq!(parse_seeds("10..=11").unwrap(), vec![10, 11]);
    assert!(parse_seeds("x").is_err());
    assert!(parse_seeds("5..5").is_err());
    let (a, b) = parse_area("30x20:50").unwrap();
    assert_eq!((a.w, a.h, b.w, b.h), (30.0, 20.0, 50.0, 50.0));
    assert!(parse_area("30").is_err());
    assert!(parse_area("-1:5").is_err());
}

#[test]
fn stat_quantiles() {
    let s = Stat::of([1.0, 2.0, 3.0, 4.0, 5.0]).unwrap();
    assert_eq!((s.q1, s.median, s.q3, s.n), (2.0, 3.0, 4.0, 5));
    let s = Stat::of([4.0, 1.0]).unwrap();
    assert_eq!(s.median, 2.5);
    assert!(Stat::of([f64::INFINITY]).is_none());
}

#[test]
fn init_file_is_checked() {
    assert_eq!(
        parse_init(r#"[{"x":1,"y":2,"vx":0,"vy":0.5}]"#)
            .unwrap()
            .len(),
        1
    );
    assert!(parse_init("[]").is_err());
    assert!(parse_init(r#"[{"x":1,"y":2}]"#).is_err());
    assert!(parse_init("{").is_err());
}

#[test]
fn initial_states_are_deterministic_and_inside() {
    let cfg = PlannerConfig::default();
    let a = initial_states(&cfg, 5, 7);
    assert_eq!(a, initial_states(&cfg, 5, 7));
    assert_ne!(a, initial_states(&cfg, 5, 8));
    for s in a {
        assert!(s.x.abs() <= 15.0 && s.y.abs() <= 15.0);
        assert!(s.vx.abs() <= 1.0 && s.vy.abs() <= 1.0);
    }
}

#[test]
fn a_run_is_deterministic_and_completes() {
    let spec = RunSpec {
        method: Method::Paper,
        seed: 3,
        vessels: 5,
        cfg: PlannerConfig::default(),
        init: None,
        max_time: 400.0,
        trace: false,
        water: None,
        gnss: crate::gnss::Gnss::NONE,
        deadline: None,
        world: World::default(),
    };
    let (a, _) = run(&spec).unwrap();
    let (b, _) = run(&spec).unwrap();
    assert!(a.completed, "{a:?}");
    assert_eq!(a.t99, b.t99);
    assert_eq!(a.path_length_total, b.path_length_total);
    // completion never before the area is full (20 s with the defaults)
    assert!(a.t99.unwrap() >= 20.0);
    assert!(a.overlap >= 1.0);
    assert!(a.lower_bound > 0.0 && a.lower_bound < a.t99.unwrap());
    let m = &a.milestones;
    assert!(m.t30.unwrap() <= m.t45.unwrap() && m.t90.unwrap() <= m.t99.unwrap());
}

/// Boats of an area-file run start in the water, even in a concave area
/// whose bounding box is a quarter land.
#[test]
fn water_initial_states_are_inside_the_outline() {
    let m = 1.0 / 111_320.0;
    let (lat, lon): (f64, f64) = (22.5, 113.9);
    let k = 1.0 / (111_320.0 * lat.to_radians().cos());
    let ring: Vec<[f64; 2]> = [
        (0.0, 0.0),
        (120.0, 0.0),
        (120.0, 60.0),
        (60.0, 60.0),
        (60.0, 120.0),
        (0.0, 120.0),
    ]
    .iter()
    .map(|(e, n)| [lon + e * k, lat + n * m])
    .collect();
    let r = crate::mission::spec::MissionSpec::static_polygon("L", ring)
        .resolve()
        .unwrap();
    let w = Water::of(&r).unwrap();
    let init = w.initial_states(200, 7);
    assert_eq!(init.len(), 200);
    assert!(init.iter().all(|s| w.outside_by(s.x, s.y) == 0.0));
    // the notch is land: its middle is 30 m outside (from the nearest edge)
    let (e, n) = r
        .frame
        .to_local(crate::geo::LatLon::new(lat + 90.0 * m, lon + 90.0 * k));
    let d = w.outside_by(e, n);
    assert!((d - 30.0).abs() < 0.5, "{d}");
    assert_eq!(
        w.initial_states(5, 7),
        w.initial_states(5, 7),
        "deterministic"
    );
}

/// The share of a run's track that goes east–west.
fn east_west_share(method: Method, w: f64, h: f64, n: usize) -> f64 {
    let mut cfg = PlannerConfig::default();
    cfg.area_final = Extent { w, h };
    cfg.area_initial = cfg.area_final;
    cfg.growth = 0.0;
    let mut spec = RunSpec::new(method, 1, n, cfg);
    spec.trace = true;
    spec.max_time = 300.0;
    let (_, trace) = run(&spec).unwrap();
    let (mut ew, mut ns) = (0.0, 0.0);
    for pair in trace.windows(2) {
        for (a, b) in pair[0].vessels.iter().zip(&pair[1].vessels) {
            ew += (b.x - a.x).abs();
            ns += (b.y - a.y).abs();
        }
    }
    ew / (ew + ns).max(1e-9)
}

#[test]
fn sweeps_run_along_the_long_side_whichever_way_it_lies() {
    for method in [Method::Lawnmower, Method::Central] {
        let wide = east_west_share(method, 160.0, 40.0, 2);
        let tall = east_west_share(method, 40.0, 160.0, 2);
        assert!(
            wide > 0.75,
            "{method} on 160 × 40: {wide:.2} of the track east–west"
        );
        assert!(
            tall < 0.25,
            "{method} on 40 × 160: {tall:.2} of the track east–west"
        );
    }
}

/// Issue 15's separation reproductions: boats that start closer than
/// `safe_distance` — a stopped pair 1.3 m apart, a fleet of 20 bunched on a
/// 6 m disk — are opened, and from the moment every pair stands 3 m apart
/// no pair comes under it again (cells and central, the filter on).
#[test]
fn close_boats_are_opened_and_stay_apart() {
    let mut cfg = PlannerConfig {
        area_initial: Extent::square(40.0),
        area_final: Extent::square(40.0),
        growth: 0.0,
        ..PlannerConfig::default()
    };
    cfg.safety = Some(true);
    let pair = vec![
        InitialState {
            x: 0.0,
            y: 0.0,
            vx: 0.0,
            vy: 0.0,
        },
        InitialState {
            x: 1.3,
            y: 0.0,
            vx: 0.0,
            vy: 0.0,
        },
    ];
    let bunch: Vec<InitialState> = (0..20)
        .map(|k| {
            let a = k as f64 * 2.399_963; // golden angle: a sunflower
            let r = 3.0 * ((k as f64 + 0.5) / 20.0).sqrt();
            InitialState {
                x: r * a.cos(),
                y: r * a.sin(),
                vx: 0.3 * a.sin(),
                vy: -0.3 * a.cos(),
            }
        })
        .collect();
    for method in [Method::Cells, Method::Central] {
        for init in [pair.clone(), bunch.clone()] {
            let spec = RunSpec {
                vessels: init.len(),
                init: Some(init),
                max_time: 120.0,
                ..RunSpec::new(method, 1, 0, cfg.clone())
            };
            let (r, _) = run(&spec).unwrap();
            let n = r.vessels;
            let opened = r
                .opening_s
                .unwrap_or_else(|| panic!("{method}, {n} boats: never opened"));
            assert!(
                opened < 30.0,
                "{method}, {n} boats: opened only at {opened} s"
            );
            assert!(
                r.min_separation_after_opening >= cfg.safe_distance,
                "{method}, {n} boats: {:.2} m after the opening at {opened} s",
                r.min_separation_after_opening
            );
        }
    }
}

#[test]
fn a_crowd_on_a_thin_frontier_keeps_apart() {
    // 30 boats on an area growing from 30 m to 60 m at 1 m/s with a 10 m
    // sensor (a point of the wide suite): what is left unseen is a thin
    // ring, and boats that joined another's target when none was left for
    // them came within 2.76 m of each other (seed 2). One plan for all now
    // holds such a boat instead.
    let cfg = PlannerConfig {
        area_initial: Extent::square(30.0),
        area_final: Extent::square(60.0),
        growth: 1.0,
        d_s: 10.0,
        d_c: 40.0,
        ..PlannerConfig::default()
    };
    for seed in 1..=3 {
        let spec = RunSpec {
            max_time: 120.0,
            ..RunSpec::new(Method::Central, seed, 30, cfg.clone())
        };
        let (r, _) = run(&spec).unwrap();
        assert!(r.t99.is_some(), "seed {seed}: never reached 99 %");
        assert!(
            r.min_separation_after_opening >= cfg.safe_distance,
            "seed {seed}: {:.2} m after the opening at {:?} s",
            r.min_separation_after_opening,
            r.opening_s
        );
    }
}

#[test]
fn the_fleets_stops_keep_every_pair_apart_after_the_opening() {
    // 30 boats on a 1:4 area growing from 80×20 m to 160×40 m with a 5 m
    // sensor (a point of the wide suite): a boat told to stop while still
    // speeding up towards another ran on past what its rollouts said
    // (central, seed 1: 2.09 m), and one boat dodged a prediction another
    // boat's own filter was about to break (cells, seed 3: 2.75 m). Every
    // command now leaves its boat a stop clear of every other's.
    let cfg = PlannerConfig {
        area_initial: Extent { w: 80.0, h: 20.0 },
        area_final: Extent { w: 160.0, h: 40.0 },
        growth: 1.0,
        d_s: 5.0,
        d_c: 40.0,
        ..PlannerConfig::default()
    };
    for (method, seed) in [(Method::Central, 1), (Method::Cells, 3)] {
        let spec = RunSpec {
            max_time: 120.0,
            ..RunSpec::new(method, seed, 30, cfg.clone())
        };
        let (r, _) = run(&spec).unwrap();
        assert!(
            r.opening_s.is_some(),
            "{method:?} seed {seed}: never opened"
        );
        assert!(
            r.min_separation_after_opening >= cfg.safe_distance,
            "{method:?} seed {seed}: {:.2} m after the opening at {:?} s",
            r.min_separation_after_opening,
            r.opening_s
        );
    }
}

/// Honest coverage: with receivers that err by 2 m (wandering, as an EKF's
/// output does), what the planner declares 99 % covered was really inside
/// a sensor's footprint along the true tracks, less 0.5 % at most; taking
/// the reported positions at face value (coverage_k = 0, the old rule)
/// declares 99 % with only 96–98 % really seen. The path from the filtered
/// reports is within 5 % of the true one.
#[test]
fn with_position_error_what_is_declared_covered_was_seen() {
    for k in [1.5, 0.0] {
        for seed in 1..=3 {
            let cfg = PlannerConfig {
                area_initial: crate::planner::Extent::square(50.0),
                area_final: crate::planner::Extent::square(50.0),
                growth: 0.0,
                coverage_k: k,
                ..PlannerConfig::default()
            };
            let spec = RunSpec {
                gnss: crate::gnss::Gnss {
                    sigma_m: 2.0,
                    tau_s: 60.0,
                },
                max_time: 1200.0,
                ..RunSpec::new(Method::Central, seed, 5, cfg)
            };
            let (r, _) = run(&spec).unwrap();
            let h = r.honesty;
            let (truth, claim) = (h.true_at_t99.unwrap(), h.claimed_at_t99.unwrap());
            if k > 0.0 {
                assert!(truth >= claim - 0.005, "seed {seed}: {h:?}");
                let err = (h.reported_path_m - r.path_length_total).abs() / r.path_length_total;
                assert!(err < 0.05, "seed {seed}: path off by {:.1} %", err * 100.0);
            } else {
                assert!(truth < claim - 0.005, "face value, seed {seed}: {h:?}");
            }
        }
    }
}
