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
    let id = create_mission(http, &growing_spec("ws")).await;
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
    // how often each cell came: once when covered, and once more if a
    // later, better look firmed up an unsure claim (its new confidence)
    let mut sent: std::collections::HashMap<u64, u32> = Default::default();
    while start.elapsed() < Duration::from_secs(10) {
        let (v, n) = next().await;
        bytes += n;
        if v["type"] != "tick" {
            continue;
        }
        frames += 1;
        for m in v["active"].as_array().unwrap() {
            if m["id"] == id {
                if m["meta"].is_object() {
                    // a rectangle: nothing out of reach of the boats
                    assert_eq!(m["meta"]["unclaimable_m2"], 0.0, "{}", m["meta"]);
                    meta = true;
                }
                cells += m["cells"].as_array().unwrap().len();
                for c in m["cells"].as_array().unwrap() {
                    *sent.entry(c.as_u64().unwrap()).or_default() += 1;
                }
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
        sent.len() > 1000 && sent.len() <= covered,
        "deltas carry newly covered cells only ({} of {covered})",
        sent.len()
    );
    let most = sent.values().max().copied().unwrap_or(0);
    assert!(
        most <= 2,
        "a cell came {most} times: once covered, at most once firmed up"
    );
    assert!(bytes / frames < 4000, "{} bytes a frame", bytes / frames);
    srv.app.stop().await;
}

/// Commands over the WebSocket need the token: with `--public-reads` a
/// client may watch without it, but its commands are refused and change
/// nothing until it sends the token; bad frames get an error reply.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn websocket_commands_need_the_token() {
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = config(dir.path().join("t.db"), "127.0.0.1:0".parse().unwrap(), 5.0);
    cfg.public_reads = true;
    let app = usv_gcs::app::App::start(cfg).await.unwrap();
    let http = app.http_addr;
    let _sim = boats(&app, 2, 5.0).await;
    let link = app.link.clone();
    wait_for("2 boats with a position", 20.0, || {
        let v = link.vehicles();
        v.len() == 2 && v.iter().all(|v| v.position.is_some())
    })
    .await;
    let id = create_mission(http, &growing_spec("ws-commands")).await;
    // no token: reading is allowed here
    let (mut ws, _) = tokio_tungstenite::connect_async(format!("ws://{http}/api/v1/ws"))
        .await
        .unwrap();
    use futures_util::SinkExt;
    let next_reply = async |ws: &mut tokio_tungstenite::WebSocketStream<_>| -> Value {
        let deadline = Instant::now() + Duration::from_secs(20);
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            let m = tokio::time::timeout(left, ws.next())
                .await
                .expect("a reply in time")
                .expect("open")
                .unwrap();
            if let Message::Text(t) = m {
                let v: Value = serde_json::from_str(&t).unwrap();
                if v["type"] == "snapshot" {
                    assert_eq!(v["may_command"], false);
                }
                if v["type"] == "reply" {
                    return v;
                }
            }
        }
    };
    let say = async |ws: &mut tokio_tungstenite::WebSocketStream<_>, v: Value| {
        ws.send(Message::Text(v.to_string().into())).await.unwrap();
    };
    say(
        &mut ws,
        json!({"type": "command", "id": 1, "action": "start", "mission": id}),
    )
    .await;
    let r = next_reply(&mut ws).await;
    assert_eq!(
        (r["id"].as_i64(), r["ok"].as_bool()),
        (Some(1), Some(false))
    );
    assert_eq!(r["error"]["code"], "unauthorized");
    say(
        &mut ws,
        json!({"type": "command", "id": 2, "action": "arm", "vessel": 1}),
    )
    .await;
    assert_eq!(next_reply(&mut ws).await["error"]["code"], "unauthorized");
    ws.send(Message::Text("{not json".into())).await.unwrap();
    assert_eq!(next_reply(&mut ws).await["error"]["code"], "bad_request");
    say(&mut ws, json!({"type": "auth", "id": 3, "token": "wrong"})).await;
    assert_eq!(next_reply(&mut ws).await["error"]["code"], "unauthorized");
    tokio::time::sleep(Duration::from_millis(300)).await;
    assert_eq!(
        get(http, &format!("/api/v1/missions/{id}")).await.json()["state"],
        "draft"
    );
    assert!(
        link.vehicles().iter().all(|v| !v.armed),
        "nothing reached the boats"
    );

    say(&mut ws, json!({"type": "auth", "id": 4, "token": TOKEN})).await;
    let r = next_reply(&mut ws).await;
    assert_eq!(
        (r["id"].as_i64(), r["ok"].as_bool()),
        (Some(4), Some(true)),
        "{r}"
    );
    say(
        &mut ws,
        json!({"type": "command", "id": 5, "action": "launch", "mission": id}),
    )
    .await;
    assert_eq!(next_reply(&mut ws).await["error"]["code"], "bad_request");
    say(
        &mut ws,
        json!({"type": "command", "id": 6, "action": "start", "mission": 9999}),
    )
    .await;
    assert_eq!(next_reply(&mut ws).await["error"]["code"], "not_found");
    say(
        &mut ws,
        json!({"type": "command", "id": 7, "action": "start", "mission": id}),
    )
    .await;
    let r = next_reply(&mut ws).await;
    assert_eq!(r["ok"], true, "{r}");
    assert_eq!(r["result"]["state"], "running");
    say(
        &mut ws,
        json!({"type": "command", "id": 8, "action": "pause", "mission": id}),
    )
    .await;
    let r = next_reply(&mut ws).await;
    assert_eq!(
        (r["id"].as_i64(), r["result"]["state"].as_str()),
        (Some(8), Some("paused")),
        "{r}"
    );
    say(
        &mut ws,
        json!({"type": "command", "id": 9, "action": "abort", "mission": id}),
    )
    .await;
    let r = next_reply(&mut ws).await;
    assert_eq!(r["ok"], true, "{r}");
    assert_eq!(
        get(http, &format!("/api/v1/missions/{id}")).await.json()["state"],
        "aborted"
    );
    app.stop().await;
}
