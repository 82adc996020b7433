//! The server as an attacker and a hostile environment try it (issue
//! "Hardening"): numbers from outside, heavy reads during a mission, a row
//! that can never be written, strangers on the MAVLink port, failed starts,
//! hostile hosts and origins, WebSocket frames of any size.

mod common;

use std::net::SocketAddr;
use std::time::{Duration, Instant};

use common::*;
use futures_util::{SinkExt, StreamExt};
use mavlink::MavHeader;
use mavlink::dialects::ardupilotmega::{GLOBAL_POSITION_INT_DATA, MavMessage};
use serde_json::{Value, json};
use tokio_tungstenite::tungstenite::Message;
use tokio_tungstenite::tungstenite::client::IntoClientRequest;
use usv_gcs::app::App;
use usv_gcs::link::frame::encode_v2;
use usv_gcs::link::{LinkEvent, LinkStatus, rover};
use usv_gcs::store::Store;
use usv_gcs::vocab::MissionState;

const K: f64 = 10.0;

fn frame(sysid: u8, seq: u8, msg: &MavMessage) -> Vec<u8> {
    encode_v2(
        MavHeader {
            system_id: sysid as u32,
            component_id: 1,
            sequence: seq,
        },
        msg,
    )
}

fn position(lat: f64, lon: f64) -> MavMessage {
    MavMessage::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA {
        time_boot_ms: 1000,
        lat: (lat * 1e7) as i32,
        lon: (lon * 1e7) as i32,
        alt: 0,
        relative_alt: 0,
        vx: 0,
        vy: 0,
        vz: 0,
        hdg: 0,
    })
}

async fn missions_count(http: SocketAddr) -> usize {
    get(http, "/api/v1/missions")
        .await
        .json()
        .as_array()
        .unwrap()
        .len()
}

fn with_planner(planner: Value) -> Value {
    let mut m = growing_spec("hostile");
    m["planner"] = planner;
    m
}

/// §1: every planner, area and origin number has a physical range, named in
/// the refusal, at upload and at draft replacement; a mission whose work
/// cannot fit its tick is refused at upload.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn hostile_numbers_are_refused_with_the_field_named() {
    let srv = server(K).await;
    let http = srv.app.http_addr;
    let mut rect_growth = growing_spec("g");
    rect_growth["area"]["growth"] = json!(1e300);
    let mut pole = growing_spec("pole");
    pole["origin"] = json!({"lat": 90.0, "lon": 113.9});
    let cases: Vec<(Value, &str)> = vec![
        (with_planner(json!({"dt": 1e-9})), "planner.dt"),
        (with_planner(json!({"dt": 1e-4})), "planner.dt"),
        (with_planner(json!({"d_s": 1e6})), "planner.d_s"),
        (with_planner(json!({"u_max": 1e300})), "planner.u_max"),
        (
            with_planner(json!({"dt": 0.02, "safety_horizon": 30})),
            "planner.safety_horizon",
        ),
        (rect_growth, "growth"),
        (pole, "origin"),
    ];
    let n0 = missions_count(http).await;
    for (body, field) in &cases {
        let r = post(http, "/api/v1/missions", body).await;
        assert_eq!(
            r.status,
            422,
            "{field}: {}",
            String::from_utf8_lossy(&r.body)
        );
        let msg = r.json()["error"]["message"].as_str().unwrap().to_string();
        assert!(msg.contains(field), "{field}: {msg}");
    }
    // a polygon growing 1e300 per second, from a query parameter
    let area = square_feature(22.5, 113.9, 40.0, json!({"name": "spill"}));
    let r = request(
        http,
        "POST",
        "/api/v1/missions?growth_rate=1e300",
        Some(area.to_string().as_bytes()),
    )
    .await;
    assert_eq!(r.status, 422);
    assert!(
        r.json()["error"]["message"]
            .as_str()
            .unwrap()
            .contains("growth_rate")
    );
    // a legal area whose planning cannot fit the tick: 250 boats running
    // the cell cost over 49 M cells (the search skips covered words, but
    // the words are there to skip)
    let fleet: Vec<u32> = (1..=250).collect();
    let big = json!({"name": "big", "origin": {"lat": 22.5, "lon": 113.9}, "method": "central",
        "fleet": fleet,
        "area": {"type": "rectangle", "initial": 3500, "final": 3500, "growth": 0}});
    let r = post(http, "/api/v1/missions", &big).await;
    assert_eq!(r.status, 422, "{}", String::from_utf8_lossy(&r.body));
    assert!(
        r.json()["error"]["message"]
            .as_str()
            .unwrap()
            .contains("per tick"),
        "{}",
        r.json()
    );
    assert_eq!(missions_count(http).await, n0, "nothing stored");
    // the same area with the paper's method and the boats there are fits;
    // a draft replacement with a hostile dt is refused and changes nothing
    let mut ok = big.clone();
    ok["method"] = json!("paper");
    ok.as_object_mut().unwrap().remove("fleet");
    let id = create_mission(http, &ok).await;
    let mut bad = ok.clone();
    bad["planner"] = json!({"dt": 1e-9});
    let r = request(
        http,
        "PUT",
        &format!("/api/v1/missions/{id}"),
        Some(bad.to_string().as_bytes()),
    )
    .await;
    assert_eq!(r.status, 422);
    let m = get(http, &format!("/api/v1/missions/{id}")).await.json();
    assert_eq!(m["spec"]["planner"], json!({}), "{m}");
    srv.app.stop().await;
}

/// §1: a stored mission that fails validation (an older version wrote it,
/// or a person) comes back failed with the reason; startup goes on.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_stored_mission_that_no_longer_validates_comes_back_failed() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("old.db");
    {
        let store = Store::open(&db).await.unwrap();
        let mut spec = growing_spec("from an older version");
        spec["planner"] = json!({"dt": 1e-9});
        let m = store
            .insert_mission("from an older version", &spec.to_string())
            .await
            .unwrap();
        store
            .transition(m.id, &[MissionState::Draft], MissionState::Running, None)
            .await
            .unwrap();
        store.insert_run(m.id, "[1]").await.unwrap();
        store.close().await;
    }
    let app = App::start(config(db, "127.0.0.1:0".parse().unwrap(), K))
        .await
        .expect("startup survives the stored mission");
    let http = app.http_addr;
    // validated after the boats are safe, in the background (recovery first)
    let deadline = std::time::Instant::now() + Duration::from_secs(20);
    let m = loop {
        let m = get(http, "/api/v1/missions/1").await.json();
        let done = m["state"] == "failed" && m["run"]["state"] == "failed";
        if done || std::time::Instant::now() > deadline {
            break m;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    };
    assert_eq!(m["state"], "failed", "{m}");
    assert!(m["error"].as_str().unwrap().contains("planner.dt"), "{m}");
    assert_eq!(m["run"]["state"], "failed");
    let r = post(http, "/api/v1/missions/1/resume", &json!({})).await;
    assert_eq!(r.status, 409);
    app.stop().await;
}

/// §2: 24 clients hammering every heavy GET (a 3.5 km draft at 0.5 m,
/// and the running mission) do not make the control loop late, and no boat
/// is marked lost.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn heavy_reads_leave_the_control_loop_on_time() {
    let srv = server(K).await;
    let http = srv.app.http_addr;
    let _sim = boats(&srv.app, 3, K).await;
    ready(&srv.app, 3).await;
    let draft = create_mission(
        http,
        &json!({"name": "large draft", "origin": {"lat": 22.5, "lon": 113.9}, "method": "paper",
            "area": {"type": "rectangle", "initial": 3500, "final": 3500, "growth": 0}}),
    )
    .await;
    let mut spec = growing_spec("running");
    spec["area"]["final"] = json!(80);
    spec["area"]["growth"] = json!(0.2);
    let id = create_mission(http, &spec).await;
    start_mission(http, id).await;
    let missions = srv.app.missions.clone();
    wait_for("a few seconds of mission", 20.0, || {
        missions.status(id).is_some_and(|s| s.mission_time > 3.0)
    })
    .await;
    let paths: Vec<String> = [draft, id]
        .iter()
        .flat_map(|m| {
            [
                "coverage",
                "coverage.png",
                "tracks",
                "tracks.gpx",
                "report",
                "",
            ]
            .map(|p| format!("/api/v1/missions/{m}/{p}"))
        })
        .chain(["/api/v1/missions".to_string()])
        .collect();
    let until = Instant::now() + Duration::from_secs(8);
    let mut clients = Vec::new();
    for c in 0..24 {
        let paths = paths.clone();
        clients.push(tokio::spawn(async move {
            let mut k = c;
            let mut worst = 0u16;
            while Instant::now() < until {
                let r = get(http, paths[k % paths.len()].trim_end_matches('/')).await;
                worst = worst.max(r.status);
                k += 1;
            }
            worst
        }));
    }
    let link = srv.app.link.clone();
    let mut lost = false;
    while Instant::now() < until {
        lost |= link.vehicles().iter().any(|v| v.link != LinkStatus::Ok);
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    for c in clients {
        // 422 (the draft's PNG is too large) and 409 (no report yet) are answers
        assert!(c.await.unwrap() < 500, "a heavy GET failed");
    }
    let s = missions.status(id).expect("still running");
    println!(
        "under 24 clients of heavy GETs: tick lateness p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms",
        s.tick.late_p50_ms, s.tick.late_p99_ms, s.tick.late_max_ms
    );
    assert_eq!(s.state.as_str(), "running");
    assert!(!lost, "a boat was marked lost");
    assert!(
        s.tick.late_p99_ms < 20.0,
        "tick lateness p99 {} ms under heavy reads",
        s.tick.late_p99_ms
    );
    let events = get(http, &format!("/api/v1/missions/{id}/events"))
        .await
        .json();
    assert!(
        !events
            .as_array()
            .unwrap()
            .iter()
            .any(|e| e["kind"] == "vessel_lost"),
        "{events}"
    );
    srv.app.stop().await;
}

/// §3: drafts created and deleted at once never leave a row behind that
/// stops the writer: what comes after is stored.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn create_and_delete_races_lose_no_later_write() {
    let srv = server(K).await;
    let http = srv.app.http_addr;
    for k in 0..30 {
        let id = create_mission(http, &growing_spec(&format!("gone {k}"))).await;
        let r = request(http, "DELETE", &format!("/api/v1/missions/{id}"), None).await;
        assert_eq!(r.status, 204);
    }
    let id = create_mission(http, &growing_spec("kept")).await;
    srv.app.store.flush().await.unwrap();
    let ev = get(http, &format!("/api/v1/missions/{id}/events"))
        .await
        .json();
    assert_eq!(ev[0]["kind"], "created", "{ev}");
    let h = srv.app.store.health();
    assert!(h.ok && h.dropped_rows == 0, "{h:?}");
    srv.app.stop().await;
}

async fn ws_connect(
    http: SocketAddr,
    headers: &[(&'static str, String)],
) -> Result<
    tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>,
    tokio_tungstenite::tungstenite::Error,
> {
    let mut req = format!("ws://{http}/api/v1/ws")
        .into_client_request()
        .unwrap();
    for (k, v) in headers {
        req.headers_mut().insert(*k, v.parse().unwrap());
    }
    tokio_tungstenite::connect_async(req)
        .await
        .map(|(ws, _)| ws)
}

/// §6 and §9: a WebSocket frame larger than a command closes the
/// connection before it costs memory, an `id` must be a scalar, a WebSocket
/// opened with an `Authorization` header may command, and one from a
/// foreign origin is refused.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn websocket_messages_are_bounded_and_origins_checked() {
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = config(dir.path().join("t.db"), "127.0.0.1:0".parse().unwrap(), K);
    cfg.public_reads = true;
    let app = App::start(cfg).await.unwrap();
    let http = app.http_addr;
    // before auth (public reads): ten 15 MiB frames with a large id array
    let ids = "1,".repeat(15 << 19);
    let huge = format!(r#"{{"type":"command","id":[{ids}1],"action":"start","mission":1}}"#);
    let rss0 = proc_mib("VmRSS");
    for _ in 0..10 {
        let mut ws = ws_connect(http, &[]).await.unwrap();
        let _ = ws.send(Message::Text(huge.clone().into())).await;
        // the server closes the connection instead of reading it
        let closed = tokio::time::timeout(Duration::from_secs(10), async {
            loop {
                match ws.next().await {
                    None | Some(Err(_)) | Some(Ok(Message::Close(_))) => return true,
                    Some(Ok(_)) => continue,
                }
            }
        })
        .await
        .unwrap_or(false);
        assert!(closed, "an oversized frame must close the connection");
    }
    let grown = proc_mib("VmRSS") - rss0;
    assert!(
        grown < 400.0,
        "RSS grew by {grown:.0} MiB for ten 15 MiB frames"
    );
    assert_eq!(get(http, "/api/v1/health").await.status, 200);
    // an id that is not a scalar is refused; a header token may command
    let mut ws = ws_connect(http, &[("Authorization", format!("bearer {TOKEN}"))])
        .await
        .unwrap();
    let snap = loop {
        if let Some(Ok(Message::Text(t))) = ws.next().await {
            break serde_json::from_str::<Value>(&t).unwrap();
        }
    };
    assert_eq!(snap["may_command"], true, "{snap}");
    ws.send(Message::Text(
        r#"{"type":"command","id":[1,2],"action":"abort","mission":1}"#.into(),
    ))
    .await
    .unwrap();
    let reply = loop {
        if let Some(Ok(Message::Text(t))) = ws.next().await {
            let v: Value = serde_json::from_str(&t).unwrap();
            if v["type"] == "reply" {
                break v;
            }
        }
    };
    assert_eq!(reply["error"]["code"], "bad_request", "{reply}");
    // a foreign origin is refused, the server's own accepted
    let host = http.to_string();
    assert!(
        ws_connect(http, &[("Origin", "http://evil.example".into())])
            .await
            .is_err()
    );
    assert!(
        ws_connect(http, &[("Origin", format!("http://{host}"))])
            .await
            .is_ok()
    );
    app.stop().await;
}

/// §9: a Host the server is not (DNS rebinding) is refused; the Bearer
/// scheme is case-insensitive; an out-of-range mode number is refused, not
/// truncated to MANUAL; responses carry the security headers.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn hosts_schemes_and_mode_numbers() {
    let srv = server(K).await;
    let http = srv.app.http_addr;
    let sim = boats(&srv.app, 1, K).await;
    ready(&srv.app, 1).await;
    let auth = format!("Bearer {TOKEN}");
    let r = request_with(
        http,
        "GET",
        "/api/v1/vessels",
        None,
        &[
            ("Host", "rebind.evil.example:8080"),
            ("Authorization", &auth),
        ],
    )
    .await;
    assert_eq!(r.status, 421, "{}", String::from_utf8_lossy(&r.body));
    let r = request_with(
        http,
        "GET",
        "/",
        None,
        &[("Host", &format!("localhost:{}", http.port()))],
    )
    .await;
    assert_eq!(r.status, 200);
    assert!(
        r.header("content-security-policy")
            .unwrap()
            .contains("frame-ancestors 'none'")
    );
    assert_eq!(r.header("x-content-type-options"), Some("nosniff"));
    assert_eq!(r.header("referrer-policy"), Some("no-referrer"));
    let host = http.to_string();
    let lower = format!("bearer {TOKEN}");
    let r = request_with(
        http,
        "GET",
        "/api/v1/vessels",
        None,
        &[("Host", &host), ("Authorization", &lower)],
    )
    .await;
    assert_eq!(r.status, 200);
    let r = post(http, "/api/v1/vessels/1/mode", &json!({"mode": 1u64 << 40})).await;
    assert_eq!(r.status, 422, "{}", String::from_utf8_lossy(&r.body));
    let r = post(
        http,
        "/api/v1/vessels/1/mode",
        &json!({"mode": (1u64 << 32) + 15}),
    )
    .await;
    assert_eq!(r.status, 422);
    tokio::time::sleep(Duration::from_millis(300)).await;
    assert_eq!(sim.boats[0].mode(), rover::MANUAL, "no mode was sent");
    srv.app.stop().await;
}

/// §8: a fake system id that sends only HEARTBEAT and a position (it never
/// answers a command) fails a `fleet: "all"` start; every real boat is put
/// back as it was (disarmed, in its mode), the error names the fake, and
/// `?partial=true` starts with the boats that answered.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_failed_start_leaves_the_fleet_as_it_was() {
    let srv = server(K).await;
    let http = srv.app.http_addr;
    let mav = srv.app.mavlink_addr.unwrap();
    let sim = boats(&srv.app, 3, K).await;
    ready(&srv.app, 3).await;
    let fake = tokio::spawn(async move {
        let sock = tokio::net::UdpSocket::bind("127.0.0.1:0").await.unwrap();
        for seq in 0u32.. {
            let s = (seq % 256) as u8;
            let _ = sock
                .send_to(&frame(42, s, &boat_heartbeat(rover::MANUAL)), mav)
                .await;
            let _ = sock
                .send_to(&frame(42, s, &position(22.5001, 113.9001)), mav)
                .await;
            tokio::time::sleep(Duration::from_millis(200)).await;
        }
    });
    ready(&srv.app, 4).await;
    let id = create_mission(http, &growing_spec("with a stranger")).await;
    let r = post(http, &format!("/api/v1/missions/{id}/start"), &json!({})).await;
    assert_eq!(r.status, 409, "{}", String::from_utf8_lossy(&r.body));
    let msg = r.json()["error"]["message"].as_str().unwrap().to_string();
    assert!(msg.contains("vessel 42"), "{msg}");
    assert!(msg.contains("partial=true"), "{msg}");
    wait_for("the real boats back as they were", 10.0, || {
        sim.boats
            .iter()
            .all(|b| !b.armed() && b.mode() == rover::MANUAL)
    })
    .await;
    assert_eq!(
        get(http, &format!("/api/v1/missions/{id}")).await.json()["state"],
        "draft"
    );
    let r = post(
        http,
        &format!("/api/v1/missions/{id}/start?partial=true"),
        &json!({}),
    )
    .await;
    assert_eq!(r.status, 200, "{}", String::from_utf8_lossy(&r.body));
    let m = r.json();
    assert_eq!(m["state"], "running");
    assert_eq!(m["run"]["vessels"], json!([1, 2, 3]), "{m}");
    for b in &sim.boats {
        assert!(b.armed() && b.mode() == rover::GUIDED);
    }
    fake.abort();
    srv.app.stop().await;
}

/// §7 and §8: thousands of spoofed source ports claiming a boat's system id
/// give a handful of reports and one summary, not a log line, a row and a
/// WebSocket message each; none reaches the tlog. A route that moves to a
/// new address is an event.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_spoof_flood_is_bounded_and_a_moved_route_is_reported() {
    let srv = server(K).await;
    let mav = srv.app.mavlink_addr.unwrap();
    let sim = boats(&srv.app, 1, K).await;
    ready(&srv.app, 1).await;
    let link = srv.app.link.clone();
    let mut events = link.subscribe();
    let tlog0 = link.stats().tlog_frames;
    let rows0 = srv.app.store.counts().await.unwrap();
    const FLOOD: usize = 3000;
    for k in 0..FLOOD {
        let sock = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
        let _ = sock.send_to(&frame(1, k as u8, &boat_heartbeat(rover::GUIDED)), mav);
        if k % 50 == 49 {
            // paced so the socket buffer holds them: each one is to count
            tokio::time::sleep(Duration::from_millis(5)).await;
        }
    }
    wait_for("the conflicts counted", 10.0, || {
        link.stats().sysid_conflicts >= FLOOD as u64 * 9 / 10
    })
    .await;
    let counted = link.stats().sysid_conflicts;
    // every conflict is either reported in full (a few a window) or summed
    // up in a window's summary
    let deadline = Instant::now() + Duration::from_secs(25);
    let (mut conflicts, mut summed, mut summaries) = (0u64, 0u64, 0);
    while conflicts + summed < counted && Instant::now() < deadline {
        match tokio::time::timeout(Duration::from_millis(200), events.recv()).await {
            Ok(Ok(LinkEvent::SysidConflict { .. })) => conflicts += 1,
            Ok(Ok(LinkEvent::Suppressed { kind, count, .. })) if kind == "sysid_conflict" => {
                summed += count;
                summaries += 1;
            }
            _ => {}
        }
    }
    println!(
        "{counted} spoofed conflicts: {conflicts} reported in full, {summed} in {summaries} summaries"
    );
    assert!(
        conflicts + summed >= counted,
        "{conflicts} reported + {summed} summed < {counted}"
    );
    assert!(
        (1..=10).contains(&conflicts) && (1..=2).contains(&summaries),
        "{conflicts} reports, {summaries} summaries"
    );
    let tlogged = link.stats().tlog_frames - tlog0;
    assert!(
        tlogged < 500,
        "{tlogged} frames in the tlog: the flood was recorded"
    );
    srv.app.store.flush().await.unwrap();
    let rows = srv.app.store.counts().await.unwrap();
    let events_of = |c: &[(String, i64)]| c.iter().find(|(t, _)| t == "events").unwrap().1;
    assert!(
        events_of(&rows) - events_of(&rows0) <= 10,
        "{rows:?} vs {rows0:?}"
    );
    // the real boat falls silent; a new address for its id is reported
    sim.kill(1);
    wait_for("boat 1 lost", 10.0, || {
        link.vehicle(1).is_some_and(|v| v.link == LinkStatus::Lost)
    })
    .await;
    let sock = tokio::net::UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let new_addr = sock.local_addr().unwrap().to_string();
    // the route gives way once the old address has been silent for the link
    // timeout (its last frame may be later than its last HEARTBEAT)
    let deadline = Instant::now() + Duration::from_secs(8);
    let mut moved = None;
    let mut seq = 0u8;
    while moved.is_none() && Instant::now() < deadline {
        sock.send_to(&frame(1, seq, &boat_heartbeat(rover::MANUAL)), mav)
            .await
            .unwrap();
        seq = seq.wrapping_add(1);
        if let Ok(Ok(LinkEvent::RouteMoved {
            system_id: 1, to, ..
        })) = tokio::time::timeout(Duration::from_millis(200), events.recv()).await
        {
            moved = Some(to);
        }
    }
    assert_eq!(moved, Some(new_addr));
    assert_eq!(link.stats().route_moves, 1);
    srv.app.stop().await;
}

/// §8: one switch signs every endpoint and the built-in boats with a key
/// generated beside the database (0600); an unsigned stranger never
/// becomes a vehicle.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn one_switch_signs_every_endpoint_and_the_built_in_boats() {
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = config(dir.path().join("t.db"), "127.0.0.1:0".parse().unwrap(), K);
    cfg.sign_all = true;
    cfg.sim = 2;
    let app = App::start(cfg).await.unwrap();
    let key = dir.path().join("mavlink-signing.key");
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        let mode = std::fs::metadata(&key).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode, 0o600);
    }
    assert_eq!(app.link.stats().signed_endpoints, 1);
    let stranger = boats(&app, 1, K).await; // unsigned, sysid 1 too
    let mut c = usv_gcs::sim::SimConfig::new(1, app.mavlink_addr.unwrap());
    c.first_sysid = 9;
    let stranger9 = usv_gcs::sim::SimFleet::spawn(c).await.unwrap();
    ready(&app, 2).await;
    let link = app.link.clone();
    wait_for("the strangers refused", 10.0, || {
        link.stats().signing.unsigned_dropped > 3
    })
    .await;
    assert!(link.vehicle(9).is_none());
    assert_eq!(link.vehicles().len(), 2);
    drop((stranger, stranger9));
    app.stop().await;
}

/// A sibling of §4 and §8: the boats are engaged but the start cannot be
/// recorded (the disk refuses writes): the start fails with the store's
/// error, nothing is half-recorded, and the boats are put back as they were.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_start_that_cannot_be_recorded_puts_the_boats_back() {
    let srv = server(K).await;
    let http = srv.app.http_addr;
    let sim = boats(&srv.app, 2, K).await;
    ready(&srv.app, 2).await;
    let id = create_mission(http, &growing_spec("unrecorded")).await;
    srv.app
        .store
        .set_fault(usv_gcs::store::Fault::read_only())
        .await
        .unwrap();
    let r = post(http, &format!("/api/v1/missions/{id}/start"), &json!({})).await;
    assert_eq!(r.status, 503, "{}", String::from_utf8_lossy(&r.body));
    wait_for("the boats back as they were", 10.0, || {
        sim.boats
            .iter()
            .all(|b| !b.armed() && b.mode() == rover::MANUAL)
    })
    .await;
    srv.app
        .store
        .set_fault(usv_gcs::store::Fault::default())
        .await
        .unwrap();
    let m = get(http, &format!("/api/v1/missions/{id}")).await.json();
    assert_eq!(m["state"], "draft", "{m}");
    assert!(m["run"].is_null(), "{m}");
    assert!(!srv.app.missions.is_active(id));
    srv.app.stop().await;
}
