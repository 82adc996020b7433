//! The mission service end to end: REST against in-process simulated boats
//! over real UDP, real SQLite files.

mod common;

use std::time::Duration;

use common::*;
use serde_json::json;
use usv_gcs::app::App;
use usv_gcs::link::rover;
use usv_gcs::store::Fault;

const K: f64 = 10.0;

async fn mission_state(addr: std::net::SocketAddr, id: i64) -> serde_json::Value {
    get(addr, &format!("/api/v1/missions/{id}")).await.json()
}

async fn wait_state(
    addr: std::net::SocketAddr,
    id: i64,
    want: &str,
    secs: f64,
) -> serde_json::Value {
    let deadline = std::time::Instant::now() + Duration::from_secs_f64(secs);
    loop {
        let m = mission_state(addr, id).await;
        if m["state"] == want {
            return m;
        }
        assert!(
            std::time::Instant::now() < deadline,
            "mission {id} never {want}: {m}"
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

async fn all_ready(s: &App, n: usize) {
    let link = s.link.clone();
    wait_for("boats with a position", 20.0, || {
        let v = link.vehicles();
        v.len() == n
            && v.iter()
                .all(|v| v.position.is_some() && v.mode == rover::MANUAL)
    })
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_geojson_mission_runs_to_99_percent_and_serves_its_results() {
    // 5×, not 10×: at 10× on this 2-core machine, busy, the boats' reports
    // reached the planner up to 3 s of mission time late (0.3 s of wall
    // time), which no real link does, and a boat acting on them could stop
    // facing the edge for good (1 of 8 runs under three busy loops)
    const K: f64 = 5.0;
    let srv = server(K).await;
    let http = srv.app.http_addr;
    let sim = boats(&srv.app, 5, K).await;
    all_ready(&srv.app, 5).await;
    let area = square_feature(
        22.5,
        113.9,
        44.0,
        json!({"name": "harbour spill", "growth_rate": 0.02, "initial_scale": 0.6}),
    );
    let r = post(http, "/api/v1/missions", &area).await;
    assert_eq!(r.status, 201, "{}", String::from_utf8_lossy(&r.body));
    let id = r.json()["id"].as_i64().unwrap();
    assert_eq!(r.json()["state"], "draft");
    let r = post(http, &format!("/api/v1/missions/{id}/start"), &json!({})).await;
    assert_eq!(r.status, 200, "{}", String::from_utf8_lossy(&r.body));
    assert_eq!(r.json()["state"], "running");
    // the default method, with the safety filter on for real boats
    assert_eq!(r.json()["method"], "central");
    assert_eq!(r.json()["status"]["safety"], true);
    for b in &sim.boats {
        assert_eq!(b.mode(), rover::GUIDED);
        assert!(b.armed());
    }
    let m = wait_state(http, id, "completed", 60.0).await;
    assert_eq!(m["run"]["state"], "completed");
    let modes = || -> Vec<(u8, u32, u16)> {
        sim.boats
            .iter()
            .map(|b| (b.sysid, b.mode(), b.with(|b| b.fence_breaches())))
            .collect()
    };
    let deadline = std::time::Instant::now() + Duration::from_secs(10);
    while !sim.boats.iter().all(|b| b.mode() == rover::LOITER) {
        assert!(
            std::time::Instant::now() < deadline,
            "boats not in LOITER (sysid, mode, fence breaches): {:?}",
            modes()
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let report = get(http, &format!("/api/v1/missions/{id}/report"))
        .await
        .json();
    assert_eq!(report["completed"], true, "{report}");
    assert!(report["coverage_final"].as_f64().unwrap() >= 0.99);
    assert!(report["t99"].as_f64().unwrap() >= report["growth_end_s"].as_f64().unwrap() - 0.2);
    assert!(report["path_length_total_m"].as_f64().unwrap() > 50.0);
    // the separation invariant, live: every pair apart once the fleet has
    // opened, to the end
    assert!(report["opening_s"].as_f64().is_some(), "{report}");
    assert!(
        report["min_separation_after_opening_m"].as_f64().unwrap() >= 3.0,
        "{report}"
    );
    let tracks = get(http, &format!("/api/v1/missions/{id}/tracks"))
        .await
        .json();
    assert_eq!(tracks["features"].as_array().unwrap().len(), 5);
    assert!(
        tracks["features"][0]["geometry"]["coordinates"]
            .as_array()
            .unwrap()
            .len()
            > 10
    );
    let gpx = get(http, &format!("/api/v1/missions/{id}/tracks.gpx")).await;
    assert!(String::from_utf8_lossy(&gpx.body).contains("<trkpt lat="));
    let png = get(http, &format!("/api/v1/missions/{id}/coverage.png")).await;
    assert_eq!(png.header("content-type"), Some("image/png"));
    assert_eq!(&png.body[..8], b"\x89PNG\r\n\x1a\n");
    let rle = get(http, &format!("/api/v1/missions/{id}/coverage"))
        .await
        .json();
    let runs: u64 = rle["covered_runs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_u64().unwrap())
        .sum();
    assert_eq!(
        runs,
        rle["nx"].as_u64().unwrap() * rle["ny"].as_u64().unwrap()
    );
    let events = get(http, &format!("/api/v1/missions/{id}/events"))
        .await
        .json();
    let kinds: Vec<&str> = events
        .as_array()
        .unwrap()
        .iter()
        .map(|e| e["kind"].as_str().unwrap())
        .collect();
    assert!(
        kinds.contains(&"started") && kinds.contains(&"completed"),
        "{kinds:?}"
    );
    srv.app.stop().await;
}

/// Honest coverage, live: boats whose receivers err by 2 m (a plain GNSS
/// under poor sky, wandering over a minute, reported as their accuracy)
/// run a mission to completion; what the sensors really saw along the boats'
/// true tracks is at least what the ground station claimed, less 0.5 %,
/// and the report's path length (of the filtered tracks) is within 5 % of
/// the true one. Before, every cell near a reported position counted as
/// seen and 2 m of white noise cost nothing, and the jitter was summed as
/// distance (14–19× the true path). Taking the reports at face value
/// (`coverage_k` 0) fails the first check here.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn with_position_error_the_claimed_coverage_was_really_seen() {
    const K: f64 = 5.0;
    let srv = server(K).await;
    let http = srv.app.http_addr;
    let mut cfg = usv_gcs::sim::SimConfig::new(5, srv.app.mavlink_addr.unwrap());
    cfg.speedup = K;
    cfg.gnss = usv_gcs::gnss::Gnss {
        sigma_m: 2.0,
        tau_s: 60.0,
    };
    cfg.keep_track = true;
    let sim = usv_gcs::sim::SimFleet::spawn(cfg).await.unwrap();
    all_ready(&srv.app, 5).await;
    let link = srv.app.link.clone();
    wait_for("the boats' accuracy", 10.0, || {
        link.vehicles().iter().all(|v| v.accuracy_m == Some(2.0))
    })
    .await;
    // a static 30 m square about the boats' origin: the mission's frame is
    // the boats' own
    let spec = json!({"name": "noisy", "origin": {"lat": 22.5, "lon": 113.9},
        "area": {"type": "rectangle", "initial": 30, "final": 30, "growth": 0.0}});
    let id = create_mission(http, &spec).await;
    let from: Vec<usize> = sim
        .boats
        .iter()
        .map(|b| b.with(|b| b.true_track().len()))
        .collect();
    let r = post(http, &format!("/api/v1/missions/{id}/start"), &json!({})).await;
    assert_eq!(r.status, 200, "{}", String::from_utf8_lossy(&r.body));
    let deadline = std::time::Instant::now() + Duration::from_secs(180);
    while mission_state(http, id).await["state"] != "completed" {
        assert!(std::time::Instant::now() < deadline, "never completed");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    let tracks: Vec<Vec<(f64, f64)>> = sim
        .boats
        .iter()
        .zip(&from)
        .map(|(b, &k)| b.with(|b| b.true_track()[k..].to_vec()))
        .collect();
    let report = get(http, &format!("/api/v1/missions/{id}/report"))
        .await
        .json();
    assert_eq!(report["completed"], true, "{report}");
    assert_eq!(report["plan_accuracy_m"], 2.0, "{report}");
    let claimed = report["coverage_final"].as_f64().unwrap();
    // the truth: 0.5 m cells of the square within d_s (5 m) of a true
    // position, at every control step
    let (cell, half, ds2) = (0.5, 15.0, 25.0);
    let n = (2.0 * half / cell) as usize;
    let mut seen = vec![false; n * n];
    for p in tracks.iter().flatten() {
        let (ix0, ix1) = (
            ((p.0 - 5.0 + half) / cell).floor().max(0.0) as usize,
            (((p.0 + 5.0 + half) / cell).ceil() as usize).min(n),
        );
        let (iy0, iy1) = (
            ((p.1 - 5.0 + half) / cell).floor().max(0.0) as usize,
            (((p.1 + 5.0 + half) / cell).ceil() as usize).min(n),
        );
        for ix in ix0..ix1 {
            for iy in iy0..iy1 {
                let (cx, cy) = (
                    -half + (ix as f64 + 0.5) * cell,
                    -half + (iy as f64 + 0.5) * cell,
                );
                if (cx - p.0).powi(2) + (cy - p.1).powi(2) <= ds2 {
                    seen[ix * n + iy] = true;
                }
            }
        }
    }
    let truth = seen.iter().filter(|&&s| s).count() as f64 / seen.len() as f64;
    assert!(
        truth >= claimed - 0.005,
        "claimed {claimed:.4}, really seen {truth:.4}"
    );
    let true_path: f64 = tracks
        .iter()
        .map(|t| {
            t.windows(2)
                .map(|w| (w[1].0 - w[0].0).hypot(w[1].1 - w[0].1))
                .sum::<f64>()
        })
        .sum();
    let path = report["path_length_total_m"].as_f64().unwrap();
    assert!(
        (path - true_path).abs() <= 0.05 * true_path,
        "reported path {path:.0} m, true {true_path:.0} m"
    );
    // the report says what its figures are worth
    assert_eq!(report["coverage_k"], 1.5, "{report}");
    assert!(
        report["separation_uncertainty_m"].as_f64().unwrap() > 2.0,
        "{report}"
    );
    assert_eq!(report["accuracy_m"]["1"], 2.0, "{report}");
    // the path's stated uncertainty (its two estimates, the filtered track
    // and the odometer from the reported speeds, apart) is within 5 % too
    let unsure = report["path_length_uncertainty_m"].as_f64().unwrap();
    assert!(unsure <= 0.05 * true_path, "{report}");
    // and where its claims were least sure: counted in the report, listed
    // in the coverage export
    let low = report["low_confidence_cells"].as_u64().unwrap();
    let rle = get(http, &format!("/api/v1/missions/{id}/coverage"))
        .await
        .json();
    assert_eq!(rle["low_confidence_cells"].as_u64(), Some(low), "{rle}");
    assert_eq!(rle["low_confidence_below"], 0.95);
    let runs: u64 = rle["low_confidence_runs"]
        .as_array()
        .unwrap()
        .iter()
        .skip(1)
        .step_by(2)
        .map(|r| r.as_u64().unwrap())
        .sum();
    assert_eq!(runs, low, "{rle}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_mission_survives_a_server_restart() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("restart.db");
    let app = App::start(config(db.clone(), "127.0.0.1:0".parse().unwrap(), K))
        .await
        .unwrap();
    let mav = app.mavlink_addr.unwrap();
    let sim = boats(&app, 4, K).await;
    all_ready(&app, 4).await;
    let id = create_mission(app.http_addr, &growing_spec("restart")).await;
    start_mission(app.http_addr, id).await;
    // run past a couple of snapshots, then stop hard (no clean shutdown)
    let missions = app.missions.clone();
    wait_for("mission time past 12 s", 30.0, || {
        missions.status(id).is_some_and(|s| s.mission_time > 12.0)
    })
    .await;
    let store = app.store.clone();
    store.flush().await.unwrap();
    let run = store.latest_run(id).await.unwrap().unwrap();
    let snap = store
        .latest_snapshot(run.id)
        .await
        .unwrap()
        .expect("a snapshot");
    drop((missions, store)); // the test's handles would keep the old link's socket open
    app.crash().await;
    // the same database and MAVLink port; the boats never stopped
    let app = restart(&db, mav, K).await;
    assert_eq!(
        mission_state(app.http_addr, id).await["state"],
        "interrupted"
    );
    // its boats are told to LOITER when heard
    wait_for("boats LOITER after the restart", 20.0, || {
        sim.boats.iter().all(|b| b.mode() == rover::LOITER)
    })
    .await;
    let r = post(
        app.http_addr,
        &format!("/api/v1/missions/{id}/resume"),
        &json!({}),
    )
    .await;
    assert_eq!(r.status, 200, "{}", String::from_utf8_lossy(&r.body));
    let status = app.missions.status(id).expect("running again");
    assert!(
        status.coverage.covered_cells as i64 >= snap.covered,
        "coverage after restart {} < snapshot {}",
        status.coverage.covered_cells,
        snap.covered
    );
    assert!(status.mission_time >= snap.mission_time - 1e-9);
    let m = wait_state(app.http_addr, id, "completed", 60.0).await;
    assert_eq!(
        m["run"]["id"].as_i64(),
        Some(run.id),
        "the same run continued"
    );
    let report = get(app.http_addr, &format!("/api/v1/missions/{id}/report"))
        .await
        .json();
    assert!(report["coverage_final"].as_f64().unwrap() >= 0.99);
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_boat_lost_mid_mission_is_an_event_and_the_others_finish() {
    let srv = server(K).await;
    let http = srv.app.http_addr;
    let sim = boats(&srv.app, 5, K).await;
    all_ready(&srv.app, 5).await;
    let mut spec = growing_spec("loss");
    spec["fleet"] = json!([1, 2, 3, 4, 5]);
    let id = create_mission(http, &spec).await;
    start_mission(http, id).await;
    let missions = srv.app.missions.clone();
    wait_for("mission time past 5 s", 30.0, || {
        missions.status(id).is_some_and(|s| s.mission_time > 5.0)
    })
    .await;
    sim.kill(3);
    wait_state(http, id, "completed", 90.0).await;
    let events = get(http, &format!("/api/v1/missions/{id}/events"))
        .await
        .json();
    assert!(
        events
            .as_array()
            .unwrap()
            .iter()
            .any(|e| e["kind"] == "vessel_lost" && e["sysid"] == 3),
        "{events}"
    );
    srv.app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_input_gets_the_right_status_and_changes_nothing() {
    let srv = server(K).await;
    let http = srv.app.http_addr;
    let _sim = boats(&srv.app, 2, K).await;
    all_ready(&srv.app, 2).await;
    let good =
        json!({"name": "ok", "origin": {"lat": 22.5, "lon": 113.9}, "area": {"type": "rectangle"}});
    let id = post(http, "/api/v1/missions", &good).await.json()["id"]
        .as_i64()
        .unwrap();
    let before_counts = srv.app.store.counts().await.unwrap();
    let before = mission_state(http, id).await;
    let bow = json!({"type": "Polygon", "coordinates": [[[113.9, 22.5], [113.9004, 22.5004], [113.9004, 22.5], [113.9, 22.5004]]]});
    let big = vec![b' '; 2 << 20];
    type Case<'a> = (&'a str, String, Option<Vec<u8>>, u16, &'a str);
    let cases: Vec<Case> = vec![
        ("POST", "/api/v1/missions".into(), Some(b"{broken".to_vec()), 400, "malformed"),
        ("POST", "/api/v1/missions".into(), Some(br#"{"name": 5, "area": {"type": "rectangle"}}"#.to_vec()), 422, "invalid"),
        ("POST", "/api/v1/missions".into(), Some(bow.to_string().into_bytes()), 422, "invalid"),
        ("POST", "/api/v1/missions".into(), Some(br#"{"name":"x","origin":{"lat":22.5,"lon":113.9},"area":{"type":"rectangle"},"fleet":[77]}"#.to_vec()), 422, "invalid"),
        ("POST", "/api/v1/missions".into(), Some(br#"{"name":"x","origin":{"lat":22.5,"lon":113.9},"area":{"type":"rectangle"},"planner":{"h_a":3}}"#.to_vec()), 422, "invalid"),
        ("POST", "/api/v1/missions".into(), Some(big.clone()), 413, "too_large"),
        ("POST", "/api/v1/missions?bogus=1".into(), Some(good.to_string().into_bytes()), 422, "invalid"),
        ("GET", "/api/v1/missions/999".into(), None, 404, "not_found"),
        ("GET", "/api/v1/missions/abc".into(), None, 404, "not_found"),
        ("PUT", "/api/v1/missions/999".into(), Some(good.to_string().into_bytes()), 404, "not_found"),
        ("PUT", format!("/api/v1/missions/{id}"), Some(b"[1,2".to_vec()), 400, "malformed"),
        ("DELETE", "/api/v1/missions/999".into(), None, 404, "not_found"),
        ("POST", "/api/v1/missions/999/start".into(), None, 404, "not_found"),
        ("POST", format!("/api/v1/missions/{id}/pause"), None, 409, "conflict"),
        ("POST", format!("/api/v1/missions/{id}/resume"), None, 409, "conflict"),
        ("GET", format!("/api/v1/missions/{id}/report"), None, 409, "conflict"),
        ("GET", format!("/api/v1/missions/{id}/coverage.png?scale=99"), None, 422, "invalid"),
        ("GET", "/api/v1/vessels/77".into(), None, 404, "not_found"),
        ("POST", "/api/v1/vessels/77/arm".into(), None, 404, "not_found"),
        ("POST", "/api/v1/vessels/1/mode".into(), Some(br#"{"mode": "WARP"}"#.to_vec()), 422, "invalid"),
        ("POST", "/api/v1/vessels/1/mode".into(), Some(b"{".to_vec()), 400, "malformed"),
        ("POST", "/api/v1/vessels/1/goto".into(), Some(br#"{"lat": 200, "lon": 0}"#.to_vec()), 422, "invalid"),
        ("POST", "/api/v1/vessels/1/goto".into(), Some(br#"{"lat": "x"}"#.to_vec()), 422, "invalid"),
        ("GET", "/api/v1/nowhere".into(), None, 404, "no_route"),
    ];
    for (method, path, body, status, code) in &cases {
        let r = request(http, method, path, body.as_deref()).await;
        assert_eq!(
            r.status,
            *status,
            "{method} {path}: {}",
            String::from_utf8_lossy(&r.body[..r.body.len().min(300)])
        );
        assert_eq!(r.error_code(), *code, "{method} {path}");
    }
    srv.app.store.flush().await.unwrap();
    assert_eq!(
        srv.app.store.counts().await.unwrap(),
        before_counts,
        "nothing stored changed"
    );
    assert_eq!(mission_state(http, id).await, before);
    // start twice: the second is a conflict and changes nothing
    assert_eq!(
        post(http, &format!("/api/v1/missions/{id}/start"), &json!({}))
            .await
            .status,
        200
    );
    let r = post(http, &format!("/api/v1/missions/{id}/start"), &json!({})).await;
    assert_eq!((r.status, r.error_code().as_str()), (409, "conflict"));
    let r = request(http, "DELETE", &format!("/api/v1/missions/{id}"), None).await;
    assert_eq!(r.status, 409);
    let r = request(
        http,
        "PUT",
        &format!("/api/v1/missions/{id}"),
        Some(good.to_string().as_bytes()),
    )
    .await;
    assert_eq!(r.status, 409);
    assert_eq!(
        post(http, &format!("/api/v1/missions/{id}/abort"), &json!({}))
            .await
            .status,
        200
    );
    assert_eq!(mission_state(http, id).await["state"], "aborted");
    srv.app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn drafts_are_edited_and_deleted_and_plans_accepted() {
    let srv = server(K).await;
    let http = srv.app.http_addr;
    let plan = json!({"fileType": "Plan", "version": 1, "groundStation": "QGroundControl",
        "geoFence": {"polygons": [{"inclusion": true, "version": 1, "polygon": [[22.5, 113.9], [22.5, 113.9004], [22.5004, 113.9004], [22.5004, 113.9]]}]},
        "mission": {"items": []}});
    let r = post(
        http,
        "/api/v1/missions?name=from%20qgc&method=shared",
        &plan,
    )
    .await;
    assert_eq!(r.status, 201, "{}", String::from_utf8_lossy(&r.body));
    let m = r.json();
    assert_eq!(
        (m["name"].as_str(), m["method"].as_str()),
        (Some("from qgc"), Some("shared"))
    );
    let id = m["id"].as_i64().unwrap();
    let edit = json!({"name": "renamed", "origin": {"lat": 22.5, "lon": 113.9}, "area": {"type": "rectangle", "final": 60}});
    let r = request(
        http,
        "PUT",
        &format!("/api/v1/missions/{id}"),
        Some(edit.to_string().as_bytes()),
    )
    .await;
    assert_eq!(r.status, 200);
    assert_eq!(r.json()["name"], "renamed");
    assert_eq!(
        get(http, "/api/v1/missions")
            .await
            .json()
            .as_array()
            .unwrap()
            .len(),
        1
    );
    assert_eq!(
        request(http, "DELETE", &format!("/api/v1/missions/{id}"), None)
            .await
            .status,
        204
    );
    assert_eq!(
        get(http, &format!("/api/v1/missions/{id}")).await.status,
        404
    );
    srv.app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn openapi_lists_every_route_and_each_answers() {
    let srv = server(K).await;
    let http = srv.app.http_addr;
    let doc = get(http, "/api/v1/openapi.json").await.json();
    assert_eq!(doc["openapi"], "3.1.0");
    let paths = doc["paths"].as_object().unwrap();
    for (method, path, _) in &usv_gcs::api::routes() {
        let rel = path.trim_start_matches("/api/v1");
        assert!(
            paths[rel][method.to_lowercase()].is_object(),
            "{method} {rel} missing from the document"
        );
        let concrete = path.replace("{sysid}", "1").replace("{id}", "1");
        let r = request(http, method, &concrete, Some(b"{}")).await;
        let no_route = r.status == 404 && r.error_code() == "no_route";
        assert!(
            !no_route && r.status != 405,
            "{method} {path} is documented but not routed ({})",
            r.status
        );
    }
    srv.app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn without_the_token_nothing_changes() {
    let srv = server(K).await;
    let http = srv.app.http_addr;
    let _sim = boats(&srv.app, 1, K).await;
    all_ready(&srv.app, 1).await;
    let good =
        json!({"name": "ok", "origin": {"lat": 22.5, "lon": 113.9}, "area": {"type": "rectangle"}});
    let id = post(http, "/api/v1/missions", &good).await.json()["id"]
        .as_i64()
        .unwrap();
    srv.app.store.flush().await.unwrap();
    let before = srv.app.store.counts().await.unwrap();
    let body = good.to_string();
    for (method, path, _) in &usv_gcs::api::routes() {
        let concrete = path
            .replace("{sysid}", "1")
            .replace("{id}", &id.to_string());
        for token in [None, Some("wrong-token-0123456789abcdef")] {
            let r = request_as(http, method, &concrete, Some(body.as_bytes()), token).await;
            if *path == "/api/v1/health" {
                assert_eq!(r.status, 200);
                assert!(!String::from_utf8_lossy(&r.body).contains(TOKEN));
                continue;
            }
            assert_eq!(r.status, 401, "{method} {concrete} with {token:?}");
            assert_eq!(r.error_code(), "unauthorized");
            assert_eq!(r.header("www-authenticate"), Some("Bearer"));
        }
    }
    srv.app.store.flush().await.unwrap();
    assert_eq!(
        srv.app.store.counts().await.unwrap(),
        before,
        "nothing stored changed"
    );
    assert_eq!(
        srv.app.link.vehicle(1).unwrap().mode,
        rover::MANUAL,
        "no command reached the boat"
    );
    // the dashboard's files are public: it asks for the token itself
    assert_eq!(request_as(http, "GET", "/", None, None).await.status, 200);
    srv.app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_unwritable_database_is_reported_and_the_boats_stay_controlled() {
    let srv = server(K).await;
    let http = srv.app.http_addr;
    let sim = boats(&srv.app, 3, K).await;
    all_ready(&srv.app, 3).await;
    let id = create_mission(http, &growing_spec("disk")).await;
    start_mission(http, id).await;
    let missions = srv.app.missions.clone();
    wait_for("mission time past 3 s", 20.0, || {
        missions.status(id).is_some_and(|s| s.mission_time > 3.0)
    })
    .await;
    // a real SQLITE_FULL: the database may not grow by more than a page
    let store = srv.app.store.clone();
    let pages = store.page_count().await.unwrap();
    store.set_fault(Fault::full(pages + 1)).await.unwrap();
    wait_for("the store reported unhealthy", 20.0, || !store.health().ok).await;
    let h = get(http, "/api/v1/health").await.json();
    assert_eq!(h["status"], "degraded");
    assert!(
        h["store"]["last_error"].as_str().unwrap().contains("full"),
        "{h}"
    );
    // no request reports success for data that was not committed: a
    // create that needs new pages (a 2000-vertex outline) is refused
    let listed = get(http, "/api/v1/missions")
        .await
        .json()
        .as_array()
        .unwrap()
        .len();
    let ring: Vec<[f64; 2]> = (0..=2000)
        .map(|k| {
            let a = k as f64 / 2000.0 * std::f64::consts::TAU;
            [113.9 + 0.0004 * a.cos(), 22.5 + 0.0004 * a.sin()]
        })
        .collect();
    let outline = json!({"type": "Polygon", "coordinates": [ring]});
    for _ in 0..3 {
        let r = post(http, "/api/v1/missions", &outline).await;
        assert_eq!(r.status, 503, "{}", String::from_utf8_lossy(&r.body));
        assert_eq!(r.error_code(), "store_unavailable");
    }
    assert_eq!(
        get(http, "/api/v1/missions")
            .await
            .json()
            .as_array()
            .unwrap()
            .len(),
        listed
    );
    let t0 = missions.status(id).unwrap().mission_time;
    let before: Vec<u64> = sim
        .boats
        .iter()
        .map(|b| b.with(|b| b.setpoints_received))
        .collect();
    wait_for("the loop going on", 10.0, || {
        missions
            .status(id)
            .is_some_and(|s| s.mission_time > t0 + 3.0)
    })
    .await;
    let s = missions.status(id).unwrap();
    assert!(
        !s.store_ok && s.error.is_some(),
        "the mission status carries the store error"
    );
    // still driven: GUIDED, and every boat got a stream of fresh setpoints
    // (10 Hz; a boat the plan holds gets its own position as a setpoint)
    for (b, n0) in sim.boats.iter().zip(&before) {
        let n = b.with(|b| b.setpoints_received);
        assert_eq!(b.mode(), rover::GUIDED, "boat {} left GUIDED", b.sysid);
        assert!(
            n >= n0 + 10,
            "boat {}: {} setpoints in 3 s of mission time",
            b.sysid,
            n - n0
        );
    }
    assert!(
        sim.boats
            .iter()
            .any(|b| b.with(|b| b.vessel.state.speed) > 0.5),
        "the fleet is still moving"
    );
    // then read-only (SQLITE_READONLY), still retried
    store.set_fault(Fault::read_only()).await.unwrap();
    wait_for("a read-only error", 20.0, || {
        store
            .health()
            .last_error
            .is_some_and(|e| e.contains("readonly"))
    })
    .await;
    // the disk comes back: by itself, within seconds, what was queued is written
    store.set_fault(Fault::default()).await.unwrap();
    wait_for("the store healthy again", 15.0, || store.health().ok).await;
    let r = post(http, "/api/v1/missions", &growing_spec("after the fault")).await;
    assert_eq!(r.status, 201, "{}", String::from_utf8_lossy(&r.body));
    let new_id = r.json()["id"].as_i64().unwrap();
    assert_eq!(mission_state(http, new_id).await["name"], "after the fault");
    let m = {
        let deadline = std::time::Instant::now() + Duration::from_secs(60);
        loop {
            let m = mission_state(http, id).await;
            if m["state"] == "completed" {
                break m;
            }
            assert!(std::time::Instant::now() < deadline, "{m}");
            tokio::time::sleep(Duration::from_millis(200)).await;
        }
    };
    assert_eq!(m["run"]["state"], "completed");
    let tracks = get(http, &format!("/api/v1/missions/{id}/tracks"))
        .await
        .json();
    let pts = tracks["features"][0]["geometry"]["coordinates"]
        .as_array()
        .unwrap()
        .len() as f64;
    let t99 = get(http, &format!("/api/v1/missions/{id}/report"))
        .await
        .json()["t99"]
        .as_f64()
        .unwrap();
    assert!(
        pts >= t99 - 2.0,
        "1 Hz track points kept through the outage: {pts} for {t99} s"
    );
    srv.app.stop().await;
}
