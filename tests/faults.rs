//! Bad links: packet loss and latency on every boat's link. The mission
//! still completes; the time penalty against a clean run is printed (a
//! figure, not a timed assertion).

mod common;

use std::time::Duration;

use common::*;
use serde_json::json;
use usv_gcs::sim::{SimConfig, SimFleet};

const K: f64 = 10.0;

/// Runs the default-size static mission with the given faults; returns t99.
async fn run_with(loss_pct: f64, latency_sim_ms: u64) -> f64 {
    let srv = server(K).await;
    let http = srv.app.http_addr;
    let mut cfg = SimConfig::new(5, srv.app.mavlink_addr.unwrap());
    cfg.speedup = K;
    cfg.loss_pct = loss_pct;
    // latency is wall-clock on the boat's socket: scale it so it is
    // `latency_sim_ms` of mission time
    cfg.latency_ms = (latency_sim_ms as f64 / K).round() as u64;
    let _sim = SimFleet::spawn(cfg).await.unwrap();
    let link = srv.app.link.clone();
    wait_for("5 boats with a position", 30.0, || {
        let v = link.vehicles();
        v.len() == 5 && v.iter().all(|v| v.position.is_some())
    })
    .await;
    let id = create_mission(http, &growing_spec("faults")).await;
    let r = post(http, &format!("/api/v1/missions/{id}/start"), &json!({})).await;
    assert_eq!(
        r.status,
        200,
        "start with {loss_pct} % loss: {}",
        String::from_utf8_lossy(&r.body)
    );
    let deadline = std::time::Instant::now() + Duration::from_secs(120);
    let report = loop {
        let m = get(http, &format!("/api/v1/missions/{id}")).await.json();
        if m["state"] == "completed" {
            break get(http, &format!("/api/v1/missions/{id}/report"))
                .await
                .json();
        }
        assert!(m["state"] == "running", "mission {}: {m}", m["state"]);
        assert!(
            std::time::Instant::now() < deadline,
            "no completion with {loss_pct} % loss"
        );
        tokio::time::sleep(Duration::from_millis(200)).await;
    };
    assert!(report["coverage_final"].as_f64().unwrap() >= 0.99);
    let t99 = report["t99"].as_f64().unwrap();
    srv.app.stop().await;
    t99
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn missions_complete_over_lossy_and_slow_links() {
    let clean = run_with(0.0, 0).await;
    let mut lines = vec![format!("clean link: t99 {clean:.1} s")];
    for (loss, lat) in [(20.0, 0), (40.0, 0), (0.0, 200)] {
        let t = run_with(loss, lat).await;
        lines.push(format!(
            "{loss:.0} % loss, {lat} ms latency: t99 {t:.1} s ({:+.0} % against the clean run)",
            (t / clean - 1.0) * 100.0
        ));
    }
    for l in &lines {
        println!("{l}");
    }
}
