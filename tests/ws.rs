//! The live WebSocket stream: a snapshot first, then ticks with fleet,
//! status and coverage deltas; and what it costs per client.

mod common;

use std::time::{Duration, Instant};

use common::*;
use futures_util::StreamExt;
use serde_json::{Value, json};
use tokio_tungstenite::tungstenite::Message;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn snapshot_then_ticks_with_coverage_deltas() {
    let srv = server(1.0).await;
    let http = srv.app.http_addr;
    let _sim = boats(&srv.app, 5, 1.0).await;
    let link = srv.app.link.clone();
    wait_for("5 boats with a position", 20.0, || {
        let v = link.vehicles();
        v.len() == 5 && v.iter().all(|v| v.position.is_some())
    })
    .await;
    let spec = json!({"name": "ws", "origin": {"lat": 22.5, "lon": 113.9}, "area": {"type": "rectangle", "initial": 30, "final": 50, "growth": 1.0}});
    let id = post(http, "/api/v1/missions", &spec).await.json()["id"]
        .as_i64()
        .unwrap();
    use tokio_tungstenite::tungstenite::client::IntoClientRequest;
    // without the token: refused
    assert!(
        tokio_tungstenite::connect_async(format!("ws://{http}/api/v1/ws"))
            .await
            .is_err()
    );
    let mut req = format!("ws://{http}/api/v1/ws")
        .into_client_request()
        .unwrap();
    req.headers_mut().insert(
        "Sec-WebSocket-Protocol",
        format!("usv-gcs, bearer.{TOKEN}").parse().unwrap(),
    );
    let (mut ws, resp) = tokio_tungstenite::connect_async(req).await.unwrap();
    assert_eq!(
        resp.headers().get("sec-websocket-protocol").unwrap(),
        "usv-gcs"
    );
    let mut next = async || -> (Value, usize) {
        loop {
            match tokio::time::timeout(Duration::from_secs(5), ws.next())
                .await
                .expect("a frame")
                .expect("open")
                .unwrap()
            {
                Message::Text(t) => return (serde_json::from_str(&t).unwrap(), t.len()),
                _ => continue,
            }
        }
    };
    let (snap, _) = next().await;
    assert_eq!(snap["type"], "snapshot");
    assert_eq!(snap["fleet"].as_array().unwrap().len(), 5);
    assert!(
        snap["missions"]
            .as_array()
            .unwrap()
            .iter()
            .any(|m| m["id"] == id)
    );
    assert_eq!(
        post(http, &format!("/api/v1/missions/{id}/start"), &json!({}))
            .await
            .status,
        200
    );
    // measure a client for 10 s of the running mission, 5 boats, real time
    let start = Instant::now();
    let (mut bytes, mut frames, mut cells, mut meta) = (0usize, 0usize, 0usize, false);
    while start.elapsed() < Duration::from_secs(10) {
        let (v, n) = next().await;
        bytes += n;
        if v["type"] != "tick" {
            continue;
        }
        frames += 1;
        for m in v["active"].as_array().unwrap() {
            if m["id"] == id {
                meta |= m["meta"].is_object();
                cells += m["cells"].as_array().unwrap().len();
                assert_eq!(
                    m["cells"].as_array().unwrap().len(),
                    m["times"].as_array().unwrap().len()
                );
            }
        }
    }
    let secs = start.elapsed().as_secs_f64();
    let rate = bytes as f64 / secs;
    println!(
        "WebSocket, 5 boats, default mission, real time: {frames} ticks in {secs:.1} s, {bytes} bytes = {:.1} KB/s per client, {cells} covered cells as deltas",
        rate / 1000.0
    );
    assert!(meta, "the new mission's grid came once");
    assert!(frames > 50, "about 10 ticks a second");
    let covered = srv.app.missions.status(id).unwrap().coverage.covered_cells;
    assert!(
        cells > 1000 && cells <= covered,
        "deltas carry newly covered cells only ({cells} of {covered})"
    );
    assert!(bytes / frames < 4000, "{} bytes a frame", bytes / frames);
    srv.app.stop().await;
}
