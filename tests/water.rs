//! Real water end to end: a lake with an island, uploaded as exported,
//! flown by the built-in boats over real UDP to 99 % — and no track point
//! on land or on the island; go-to refused onto land.

mod common;

use std::time::Duration;

use common::*;
use serde_json::{Value, json};
use usv_gcs::geo::LatLon;
use usv_gcs::link::rover;
use usv_gcs::mission::spec::{Resolved, UploadOptions, parse_upload};
use usv_gcs::planner::Vec2;
use usv_gcs::sim::{SimConfig, SimFleet};

/// Speed-up of the built-in boats. At 10× this machine's control tick has
/// 10 ms of wall time and planning took up to 20 ms: the boats ran on
/// commands and reports a second of mission time old and went ashore in a
/// third of the runs (8 of 8 passed at 5×; real boats run at 1×: 100 ms).
const K: f64 = 5.0;

fn fixture(name: &str) -> Vec<u8> {
    std::fs::read(format!(
        "{}/tests/fixtures/{name}",
        env!("CARGO_MANIFEST_DIR")
    ))
    .unwrap()
}

/// The island lake as exported, resolved, and a server with `n` built-in
/// boats in the lake's western part, clear of the island, spread over a
/// square of `spread` m.
async fn island_lake_with(n: usize, spread: f64) -> (Vec<u8>, Resolved, Server, SimFleet) {
    let bytes = fixture("island-lake.geojson");
    let resolved = parse_upload(&bytes, &UploadOptions::default())
        .unwrap()
        .resolve()
        .unwrap();
    let srv = server(K).await;
    let mut cfg = SimConfig::new(n, srv.app.mavlink_addr.unwrap());
    cfg.speedup = K;
    cfg.origin = resolved.frame.to_global(-45.0, 8.0);
    cfg.spread_m = spread;
    let sim = SimFleet::spawn(cfg).await.unwrap();
    (bytes, resolved, srv, sim)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_lake_with_an_island_is_covered_without_a_boat_ashore() {
    let (bytes, resolved, srv, sim) = island_lake_with(4, 12.0).await;
    let http = srv.app.http_addr;
    let link = srv.app.link.clone();
    wait_for("boats with a position", 20.0, || {
        let v = link.vehicles();
        v.len() == 4
            && v.iter()
                .all(|v| v.position.is_some() && v.mode == rover::MANUAL)
    })
    .await;
    // as exported, plus the one property that asks for the boats' own fence
    let mut body: Value = serde_json::from_slice(&bytes).unwrap();
    body["features"][0]["properties"]["fence"] = json!(true);
    let r = post(http, "/api/v1/missions?name=island%20lake", &body).await;
    assert_eq!(r.status, 201, "{}", String::from_utf8_lossy(&r.body));
    let id = r.json()["id"].as_i64().unwrap();
    let view = get(http, &format!("/api/v1/missions/{id}")).await.json();
    assert_eq!(
        view["keep_out"].as_array().unwrap().len(),
        1,
        "the island: {view}"
    );
    let r = post(http, &format!("/api/v1/missions/{id}/start"), &json!({})).await;
    assert_eq!(r.status, 200, "{}", String::from_utf8_lossy(&r.body));
    // the boats' own fence: the lake and its island, uploaded, read back, on
    wait_for("every boat's fence enabled", 20.0, || {
        sim.boats
            .iter()
            .all(|b| b.with(|b| b.param("FENCE_ENABLE")) == Some(1.0))
    })
    .await;
    let deadline = std::time::Instant::now() + Duration::from_secs(10);
    let fence = loop {
        let events = get(http, &format!("/api/v1/missions/{id}/events"))
            .await
            .json();
        if let Some(e) = events
            .as_array()
            .unwrap()
            .iter()
            .find(|e| e["kind"] == "fence")
        {
            break e.clone();
        }
        assert!(
            std::time::Instant::now() < deadline,
            "no fence event: {events}"
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    };
    assert_eq!(
        fence["detail"]["vessels"].as_array().unwrap().len(),
        4,
        "{fence}"
    );
    assert_eq!(fence["detail"]["items"], 2, "{fence}");
    // a go-to onto the island is refused while the mission runs
    let island = resolved.frame.to_global(12.0, -4.0);
    let r = post(
        http,
        "/api/v1/vessels/1/goto",
        &json!({"lat": island.lat, "lon": island.lon}),
    )
    .await;
    assert_eq!(r.status, 422, "{}", String::from_utf8_lossy(&r.body));
    assert!(
        r.error_message().contains("not on the water"),
        "{}",
        r.error_message()
    );
    // run to completion
    let deadline = std::time::Instant::now() + Duration::from_secs(150);
    loop {
        let m = get(http, &format!("/api/v1/missions/{id}")).await.json();
        if m["state"] == "completed" {
            break;
        }
        assert!(
            std::time::Instant::now() < deadline,
            "never completed: {}",
            m["status"]["coverage"]
        );
        tokio::time::sleep(Duration::from_millis(250)).await;
    }
    let report = get(http, &format!("/api/v1/missions/{id}/report"))
        .await
        .json();
    assert!(
        report["coverage_final"].as_f64().unwrap() >= 0.99,
        "{report}"
    );
    // every track point on the water
    let tracks = get(http, &format!("/api/v1/missions/{id}/tracks"))
        .await
        .json();
    let mut points = 0;
    let mut closest = f64::INFINITY;
    let mut ashore = Vec::new();
    for f in tracks["features"].as_array().unwrap() {
        let (sysid, t0) = (
            &f["properties"]["sysid"],
            &f["properties"]["start_mission_time_s"],
        );
        let t0 = t0.as_f64().unwrap_or(0.0);
        let cs = f["geometry"]["coordinates"].as_array().unwrap();
        for (k, c) in cs.iter().enumerate() {
            let p = LatLon::new(c[1].as_f64().unwrap(), c[0].as_f64().unwrap());
            let (e, n) = resolved.frame.to_local(p);
            let q = Vec2::new(e, n);
            let d = (resolved.nearest_edge(q) - q).norm();
            if !resolved.on_water(q) {
                ashore.push(format!(
                    "boat {sysid} at {:.0} s: ({e:.1}, {n:.1}) {d:.2} m ashore",
                    t0 + k as f64
                ));
            }
            closest = closest.min(d);
            points += 1;
        }
    }
    assert!(points > 100, "{points} track points");
    assert!(
        ashore.is_empty(),
        "{} of {points} track points ashore: {ashore:?}",
        ashore.len()
    );
    // no boat breached its fence, and at the end the fences are off again
    wait_for("the fences cleared", 20.0, || {
        sim.boats
            .iter()
            .all(|b| b.with(|b| b.param("FENCE_ENABLE")) == Some(0.0))
    })
    .await;
    for b in &sim.boats {
        assert_eq!(
            b.with(|b| b.fence_breaches()),
            0,
            "boat {} breached",
            b.sysid
        );
    }
    eprintln!(
        "{points} track points, closest to the shore {closest:.2} m, t99 {}",
        report["t99"]
    );
    drop(sim);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_boats_own_fence_is_put_back_when_the_mission_ends() {
    use usv_gcs::link::fence::FenceItem;
    let (bytes, resolved, srv, sim) = island_lake_with(1, 12.0).await;
    let http = srv.app.http_addr;
    let link = srv.app.link.clone();
    wait_for("the boat with a position", 20.0, || {
        link.vehicle(1)
            .is_some_and(|v| v.position.is_some() && v.mode == rover::MANUAL)
    })
    .await;
    // the operator's own fence, set as any ground station sets one: a
    // circle round the whole lake and a keep-out far to the east
    let own = vec![
        FenceItem::InclusionCircle {
            center: resolved.frame.to_global(0.0, 0.0),
            radius_m: 250.0,
        },
        FenceItem::ExclusionCircle {
            center: resolved.frame.to_global(180.0, 0.0),
            radius_m: 20.0,
        },
    ];
    link.set_fence(1, &own).await.unwrap();
    assert_eq!(sim.boats[0].with(|b| b.param("FENCE_ENABLE")), Some(1.0));
    // the lake as exported, nothing said of a fence: on for this water
    let r = post(
        http,
        "/api/v1/missions?name=lake",
        &serde_json::from_slice(&bytes).unwrap(),
    )
    .await;
    assert_eq!(r.status, 201, "{}", String::from_utf8_lossy(&r.body));
    let id = r.json()["id"].as_i64().unwrap();
    let r = post(http, &format!("/api/v1/missions/{id}/start"), &json!({})).await;
    assert_eq!(r.status, 200, "{}", String::from_utf8_lossy(&r.body));
    let ours = link.download_fence(1).await.unwrap();
    assert_eq!(ours.len(), 2, "the lake and its island: {ours:?}");
    assert!(
        matches!(&ours[0], FenceItem::Inclusion { vertices } if vertices.len() > 4),
        "{ours:?}"
    );
    let r = post(http, &format!("/api/v1/missions/{id}/abort"), &json!({})).await;
    assert_eq!(r.status, 200, "{}", String::from_utf8_lossy(&r.body));
    let deadline = std::time::Instant::now() + Duration::from_secs(20);
    let sent: Vec<FenceItem> = own.iter().map(FenceItem::as_sent).collect();
    loop {
        let back = link.download_fence(1).await;
        let on = sim.boats[0].with(|b| b.param("FENCE_ENABLE"));
        if back.as_ref().ok() == Some(&sent) && on == Some(1.0) {
            break;
        }
        assert!(
            std::time::Instant::now() < deadline,
            "the boat's own fence not back: {back:?}, FENCE_ENABLE {on:?}"
        );
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    drop(sim);
}
