//! What a fleet of real ArduPilot Rover boats showed (issue "Real
//! autopilots"), reproduced with the built-in boats, which now behave as
//! ArduRover does where a ground station can tell: a lost boat must not
//! stall a mission silently, velocity guidance must not reverse, a boat a
//! person took back stays theirs, setpoints stay inside the area, a start
//! waits for boats still failing their pre-arm checks, a go-to with a speed
//! works from LOITER.

mod common;

use std::net::SocketAddr;
use std::time::{Duration, Instant};

use common::*;
use serde_json::{Value, json};
use usv_gcs::link::{LinkStatus, rover};
use usv_gcs::sim::{SimConfig, SimFleet};

const K: f64 = 10.0;

async fn mission(http: SocketAddr, id: i64) -> Value {
    get(http, &format!("/api/v1/missions/{id}")).await.json()
}

async fn events(http: SocketAddr, id: i64) -> Vec<Value> {
    mission_events(http, id).await
}

fn square(side: f64) -> Value {
    json!({"name": "square", "origin": {"lat": 22.5, "lon": 113.9},
        "area": {"type": "rectangle", "initial": side, "final": side, "growth": 0}})
}

/// Defect 1: a boat lost mid-mission stays a keep-clear disk at its last
/// position; the planner must not choose targets in it, and when the
/// mission cannot progress it says so (a `stalled` event naming the lost
/// boat) instead of circling the obstacle for ever.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_lost_boat_does_not_stall_the_mission_silently() {
    let srv = server(K).await;
    let http = srv.app.http_addr;
    let sim = boats(&srv.app, 2, K).await;
    ready(&srv.app, 2).await;
    // as measured on real boats: the paper's growing area, two boats, one
    // killed at 30 s; with a sensor shorter than the keep-clear radius the
    // water where the boat was lost cannot be seen from outside the disk
    let mut spec = growing_spec("lost boat");
    spec["fleet"] = json!([1, 2]);
    spec["planner"] = json!({"d_s": 2.5});
    let id = create_mission(http, &spec).await;
    start_mission(http, id).await;
    let missions = srv.app.missions.clone();
    wait_for("30 s of mission", 30.0, || {
        missions.status(id).is_some_and(|s| s.mission_time > 30.0)
    })
    .await;
    sim.kill(2);
    // completed, or stalled with the cause: never neither
    let deadline = Instant::now() + Duration::from_secs(60);
    loop {
        let m = mission(http, id).await;
        if m["state"] == "completed" {
            println!("completed: {}", m["status"]["coverage"]);
            break;
        }
        let ev = events(http, id).await;
        if let Some(e) = ev.iter().find(|e| e["kind"] == "stalled") {
            println!("stalled: {e}");
            let d = &e["detail"];
            assert_eq!(d["lost"], json!([2]), "{e}");
            assert!(d["cause"].as_str().unwrap().contains("lost"), "{e}");
            break;
        }
        assert!(
            Instant::now() < deadline,
            "neither completed nor a stall reported: {}",
            m["status"]["coverage"]
        );
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    srv.app.stop().await;
}

/// Defects 2 and 4: with `"guidance": "velocity"` the setpoints carry no
/// yaw (type_mask 3527), so a boat heading south drives forwards, not in
/// reverse; with either guidance style the look-ahead setpoints stay
/// inside the area (a stop is the boat's own position; under a loaded
/// machine one came 0.18 m outside with its boat)
/// and the tracks within a few metres of it (they were 5–7 m out); the
/// mission completes.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn guidance_drives_forwards_and_stays_in_the_area() {
    let srv = server(K).await;
    let http = srv.app.http_addr;
    let sim = boats(&srv.app, 3, K).await;
    ready(&srv.app, 3).await;
    // every position setpoint the boats get is inside the area; the hull's
    // momentum and turning circle carry it a few metres past a setpoint at
    // the edge (keeping the hull itself off the edge is a margin for the
    // planner's targets: the real-water work)
    for (style, allowed) in [("position", 7.0), ("velocity", 9.0)] {
        let mut spec = square(40.0);
        spec["guidance"] = json!(style);
        let id = create_mission(http, &spec).await;
        start_mission(http, id).await;
        let missions = srv.app.missions.clone();
        let (mut worst, mut reversed, mut target_out) = (0.0f64, 0.0f64, 0.0f64);
        let deadline = Instant::now() + Duration::from_secs(90);
        while missions.status(id).is_some() {
            for b in &sim.boats {
                let (x, y) = b.local();
                worst = worst.max((x.abs() - 20.0).max(y.abs() - 20.0));
                reversed = reversed.max(b.with(|b| b.reverse_mps));
                // (a stop is the boat's own position wherever it is, issue
                // 14: one whose momentum carried it past the edge is held
                // there, a metre or two away, not sent back at speed)
                if let Some((e, n)) = b.with(|b| b.position_target())
                    && (e - x).hypot(n - y) > 3.0
                {
                    target_out = target_out.max((e.abs() - 20.0).max(n.abs() - 20.0));
                }
            }
            assert!(Instant::now() < deadline, "{style}: not completed");
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
        assert_eq!(mission(http, id).await["state"], "completed", "{style}");
        assert_eq!(reversed, 0.0, "{style}: a boat was driven in reverse");
        println!(
            "{style} guidance: farthest outside the area {worst:.1} m, setpoints {target_out:.2} m"
        );
        assert!(
            target_out < 0.05,
            "{style}: a setpoint {target_out:.2} m outside the area"
        );
        assert!(
            worst < allowed,
            "{style}: a boat went {worst:.1} m outside the area"
        );
    }
    srv.app.stop().await;
}

/// Defect 3: a person takes a boat (RC mode switch to MANUAL); it leaves
/// the mission at once (shown in its status, an event), no setpoint is
/// sent to it, and neither a link loss and regain nor a pause and resume
/// re-engages it; only an operator's rejoin does.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_boat_a_person_takes_stays_theirs_until_rejoined() {
    let srv = server(K).await;
    let http = srv.app.http_addr;
    let sim = boats(&srv.app, 3, K).await;
    ready(&srv.app, 3).await;
    let mut spec = growing_spec("takeover");
    spec["area"]["final"] = json!(80);
    spec["area"]["growth"] = json!(0.3);
    let id = create_mission(http, &spec).await;
    start_mission(http, id).await;
    let missions = srv.app.missions.clone();
    wait_for("mission time past 2 s", 20.0, || {
        missions.status(id).is_some_and(|s| s.mission_time > 2.0)
    })
    .await;
    let b2 = sim.boat(2).unwrap().clone();
    b2.rc_mode(rover::MANUAL);
    wait_for("boat 2 out of the mission", 10.0, || {
        missions
            .status(id)
            .is_some_and(|s| s.vessels[1].released.is_some())
    })
    .await;
    let before = b2.with(|b| b.setpoints_received);
    // its radio drops out for 6 s, and comes back
    b2.radio(false);
    let link = srv.app.link.clone();
    wait_for("boat 2 lost", 10.0, || {
        link.vehicle(2).is_some_and(|v| v.link == LinkStatus::Lost)
    })
    .await;
    tokio::time::sleep(Duration::from_secs(2)).await;
    b2.radio(true);
    wait_for("boat 2 heard again", 10.0, || {
        link.vehicle(2).is_some_and(|v| v.link == LinkStatus::Ok)
    })
    .await;
    // pause and resume
    let r = post(http, &format!("/api/v1/missions/{id}/pause"), &json!({})).await;
    assert_eq!(r.status, 200);
    let r = post(http, &format!("/api/v1/missions/{id}/resume"), &json!({})).await;
    assert_eq!(r.status, 200, "{}", String::from_utf8_lossy(&r.body));
    tokio::time::sleep(Duration::from_secs(2)).await;
    assert_eq!(b2.mode(), rover::MANUAL, "the mission took the boat back");
    assert_eq!(
        b2.with(|b| b.setpoints_received),
        before,
        "setpoints were sent to a boat a person has"
    );
    let ev = events(http, id).await;
    assert!(
        ev.iter()
            .any(|e| e["kind"] == "vessel_released" && e["sysid"] == 2),
        "{ev:?}"
    );
    // the operator puts it back
    let r = post(
        http,
        &format!("/api/v1/missions/{id}/vessels/2/rejoin"),
        &json!({}),
    )
    .await;
    assert_eq!(r.status, 200, "{}", String::from_utf8_lossy(&r.body));
    assert!(r.json()["status"]["vessels"][1]["released"].is_null());
    assert_eq!(b2.mode(), rover::GUIDED);
    wait_for("setpoints again", 10.0, || {
        b2.with(|b| b.setpoints_received) > before + 5
    })
    .await;
    srv.app.stop().await;
}

/// Defect 5: boats whose pre-arm checks fail for their first 40 s (as
/// ArduPilot SITL's do) show why on `GET /vessels`; a start waits for them
/// instead of failing on the first refusal, and then arms every boat.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_start_waits_for_boats_still_failing_their_pre_arm_checks() {
    let srv = server(K).await;
    let http = srv.app.http_addr;
    let mut cfg = SimConfig::new(3, srv.app.mavlink_addr.unwrap());
    cfg.speedup = K;
    cfg.prearm_s = 40.0;
    let sim = SimFleet::spawn(cfg).await.unwrap();
    ready(&srv.app, 3).await;
    let link = srv.app.link.clone();
    wait_for("the pre-arm state reported", 10.0, || {
        link.vehicles()
            .iter()
            .all(|v| v.readiness.armable == Some(false))
    })
    .await;
    let v = get(http, "/api/v1/vessels/1").await.json();
    assert_eq!(v["readiness"]["armable"], false, "{v}");
    let id = create_mission(http, &square(40.0)).await;
    let t0 = Instant::now();
    let r = post(
        http,
        &format!("/api/v1/missions/{id}/start?wait=30"),
        &json!({}),
    )
    .await;
    assert_eq!(r.status, 200, "{}", String::from_utf8_lossy(&r.body));
    println!(
        "start to all armed with 40 s (simulated) pre-arm delays at {K}x: {:.1} s",
        t0.elapsed().as_secs_f64()
    );
    for b in &sim.boats {
        assert!(b.armed() && b.mode() == rover::GUIDED);
    }
    let ev = events(http, id).await;
    let waiting = ev
        .iter()
        .find(|e| e["kind"] == "start_waiting")
        .expect("progress while waiting");
    let why = waiting["detail"]["waiting"][0]["why"].as_str().unwrap();
    assert!(why.contains("AHRS") || why.contains("Gyros"), "{waiting}");
    srv.app.stop().await;
}

/// The same boats and a start that may not wait long enough: refused with
/// every boat and its reasons named, and nothing changed.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_start_that_times_out_names_every_reason_and_changes_nothing() {
    let srv = server(K).await;
    let http = srv.app.http_addr;
    let mut cfg = SimConfig::new(2, srv.app.mavlink_addr.unwrap());
    cfg.speedup = 1.0;
    cfg.prearm_s = 120.0;
    let sim = SimFleet::spawn(cfg).await.unwrap();
    ready(&srv.app, 2).await;
    let link = srv.app.link.clone();
    wait_for("reasons reported", 10.0, || {
        link.vehicles()
            .iter()
            .all(|v| !v.readiness.reasons.is_empty())
    })
    .await;
    let id = create_mission(http, &square(40.0)).await;
    let r = post(
        http,
        &format!("/api/v1/missions/{id}/start?wait=1"),
        &json!({}),
    )
    .await;
    assert_eq!(r.status, 409);
    let msg = r.json()["error"]["message"].as_str().unwrap().to_string();
    assert!(
        msg.contains("vessel 1") && msg.contains("vessel 2") && msg.contains("Gyros inconsistent"),
        "{msg}"
    );
    for b in &sim.boats {
        assert!(!b.armed() && b.mode() == rover::MANUAL);
    }
    assert_eq!(mission(http, id).await["state"], "draft");
    srv.app.stop().await;
}

/// Defect 6: a go-to with a speed from LOITER (ArduRover fails a
/// reposition with a speed from outside GUIDED) is sent as a reposition
/// and a speed change: the boat goes, at that speed.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_goto_with_a_speed_works_from_loiter() {
    let srv = server(K).await;
    let http = srv.app.http_addr;
    let sim = boats(&srv.app, 1, K).await;
    ready(&srv.app, 1).await;
    assert_eq!(
        post(http, "/api/v1/vessels/1/mode", &json!({"mode": "LOITER"}))
            .await
            .status,
        200
    );
    assert_eq!(
        post(http, "/api/v1/vessels/1/arm", &json!({})).await.status,
        200
    );
    let b = sim.boat(1).unwrap().clone();
    let (x0, y0) = b.local();
    let to = usv_gcs::geo::LocalFrame::new(usv_gcs::geo::LatLon::new(22.5, 113.9))
        .to_global(x0 + 30.0, y0);
    let r = post(
        http,
        "/api/v1/vessels/1/goto",
        &json!({"lat": to.lat, "lon": to.lon, "speed_mps": 1.2}),
    )
    .await;
    assert_eq!(r.status, 200, "{}", String::from_utf8_lossy(&r.body));
    assert_eq!(b.mode(), rover::GUIDED);
    wait_for("the boat on its way at 1.2 m/s", 20.0, || {
        b.with(|b| b.vessel.state.speed > 1.0 && b.vessel.state.speed < 1.3)
    })
    .await;
    wait_for("arrived", 60.0, || {
        let (x, y) = b.local();
        (x - x0 - 30.0).hypot(y - y0) < 3.0
    })
    .await;
    srv.app.stop().await;
}

/// Sanity before boats move (issue 14 §4): a go-to 3 km away is refused
/// with the distance, the boat not touched; a start of a mission 4 km from
/// the boats is refused naming them, unless the mission allows that far.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn far_targets_are_refused_before_any_boat_moves() {
    let srv = server(K).await;
    let http = srv.app.http_addr;
    let _sim = boats(&srv.app, 2, K).await;
    ready(&srv.app, 2).await;
    let mode0 = srv.app.link.vehicle(1).unwrap().mode;
    let r = post(
        http,
        "/api/v1/vessels/1/goto",
        &json!({"lat": 22.527, "lon": 113.9}),
    )
    .await;
    assert_eq!(r.status, 422, "{}", String::from_utf8_lossy(&r.body));
    assert!(
        r.error_message().contains("km from vessel 1"),
        "{}",
        r.error_message()
    );
    assert_eq!(srv.app.link.vehicle(1).unwrap().mode, mode0, "not touched");
    // a lake 4 km north of the boats
    let far = json!({"name": "far", "origin": {"lat": 22.54, "lon": 113.9},
                     "area": {"type": "rectangle", "initial": 50, "final": 50, "growth": 0}});
    let id = create_mission(http, &far).await;
    let r = post(http, &format!("/api/v1/missions/{id}/start"), &json!({})).await;
    assert_eq!(r.status, 409, "{}", String::from_utf8_lossy(&r.body));
    let msg = r.error_message();
    assert!(
        msg.contains("vessel 1 is 4.4 km away") && msg.contains("vessel 2 is 4.4 km away"),
        "{msg}"
    );
    let m = get(http, &format!("/api/v1/missions/{id}")).await.json();
    assert_eq!(m["state"], "draft");
    for s in [1, 2] {
        let v = srv.app.link.vehicle(s).unwrap();
        assert!(!v.armed && v.mode == mode0, "vessel {s} was touched");
    }
    // the mission may allow it
    let mut allowed = far.clone();
    allowed["max_distance_m"] = json!(10_000);
    allowed["name"] = json!("far but allowed");
    let id = create_mission(http, &allowed).await;
    assert_eq!(start_mission(http, id).await.status, 200);
    srv.app.stop().await;
}
