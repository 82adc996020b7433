//! Hostile input, second round (issue 32): attacks the first round did not
//! try, each a reproduction that failed before its fix.

mod common;

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use common::*;
use mavlink::MavHeader;
use mavlink::dialects::ardupilotmega::{MavMessage, RADIO_STATUS_DATA};
use usv_gcs::app::App;
use usv_gcs::link::frame::encode_v2;
use usv_gcs::link::{LinkEvent, SigningKey};

const K: f64 = 10.0;

fn frame(sysid: u8, compid: u8, seq: u8, msg: &MavMessage) -> Vec<u8> {
    encode_v2(
        MavHeader {
            system_id: sysid as u32,
            component_id: compid,
            sequence: seq,
        },
        msg,
    )
}

fn radio_status(sysid: u8, compid: u8, seq: u8) -> Vec<u8> {
    let status = RADIO_STATUS_DATA {
        rssi: 200,
        remrssi: 190,
        ..Default::default()
    };
    frame(sysid, compid, seq, &MavMessage::RADIO_STATUS(status))
}

/// A link with one endpoint that asks for no streams.
async fn link_on(endpoint: usv_gcs::link::EndpointConfig) -> usv_gcs::link::Link {
    usv_gcs::link::Link::start(usv_gcs::link::LinkConfig {
        endpoints: vec![endpoint],
        request_streams: false,
        ..Default::default()
    })
    .await
    .unwrap()
}

/// §1: on a signed link a stranger's unsigned RADIO_STATUS (4 Hz, as
/// systems 7 and 8, from the radio's component id 68 and from the
/// autopilot's 1) went through the route like a signed frame. It held boat
/// 7 out for as long as it was sent ("second source for a known system id:
/// ignored", the boat never appeared), and took the route of boat 8 once
/// that was silent. Now it is radio statistics at most, counted apart.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_unsigned_radio_status_never_takes_or_holds_a_route() {
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = config(dir.path().join("t.db"), "127.0.0.1:0".parse().unwrap(), K);
    cfg.sign_all = true;
    let app = App::start(cfg).await.unwrap();
    let mav = app.mavlink_addr.unwrap();
    let link = app.link.clone();
    let mut events = link.subscribe();
    let key = SigningKey::from_file(&dir.path().join("mavlink-signing.key")).unwrap();
    // the stranger starts first, so that it holds the route before the boats
    let stop = Arc::new(AtomicBool::new(false));
    let stranger = {
        let stop = stop.clone();
        tokio::spawn(async move {
            let sock = tokio::net::UdpSocket::bind("127.0.0.1:0").await.unwrap();
            let mut seq = 0u8;
            while !stop.load(Ordering::SeqCst) {
                for sysid in [7, 8] {
                    for compid in [68, 1] {
                        let _ = sock.send_to(&radio_status(sysid, compid, seq), mav).await;
                    }
                }
                seq = seq.wrapping_add(1);
                tokio::time::sleep(Duration::from_millis(250)).await;
            }
        })
    };
    wait_for("the stranger heard", 10.0, || {
        let s = link.stats().signing;
        s.radio_unsigned >= 2 && s.unsigned_dropped >= 2
    })
    .await;
    let mut c = usv_gcs::sim::SimConfig::new(2, mav);
    c.first_sysid = 7;
    c.speedup = K;
    c.signing = Some(key);
    let boats = usv_gcs::sim::SimFleet::spawn(c).await.unwrap();
    ready(&app, 2).await;
    assert!(link.vehicle(7).is_some() && link.vehicle(8).is_some());
    // boat 8 falls silent for longer than the link timeout: its route stays
    boats.kill(8);
    let quiet = Instant::now() + Duration::from_secs(6);
    while Instant::now() < quiet {
        if let Ok(Ok(e)) = tokio::time::timeout(Duration::from_millis(100), events.recv()).await {
            assert!(
                !matches!(
                    e,
                    LinkEvent::RouteMoved { .. } | LinkEvent::SysidConflict { .. }
                ),
                "{e:?}"
            );
        }
    }
    let stats = link.stats();
    assert_eq!(
        (stats.route_moves, stats.sysid_conflicts),
        (0, 0),
        "{stats:?}"
    );
    assert!(stats.signing.radio_unsigned > 8, "{:?}", stats.signing);
    stop.store(true, Ordering::SeqCst);
    let _ = stranger.await;
    app.stop().await;
}

/// §4: 64 TCP connections that never sent a byte locked every later boat
/// or radio bridge out of a `tcpin` endpoint ("too many clients; refused")
/// for good. A client that sends no frame the link takes within
/// `TCP_FIRST_FRAME` (5 s) is dropped, a full endpoint drops its idlest
/// client for a new one, and one address holds at most
/// `MAX_TCP_CLIENTS_PER_IP` (8): a boat that reconnects, as bridges do, is in
/// within seconds, and it stays.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn idle_tcp_clients_cannot_lock_a_tcpin_endpoint() {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    use usv_gcs::link::{
        EndpointConfig, MAX_TCP_CLIENTS, MAX_TCP_CLIENTS_PER_IP, TCP_FIRST_FRAME, rover,
    };
    let link = link_on(EndpointConfig::TcpIn("127.0.0.1:0".parse().unwrap())).await;
    let addr = link.local_addrs()[0].unwrap();
    // every slot taken by silent clients, from as many loopback addresses
    let mut idle = Vec::new();
    for k in 0..MAX_TCP_CLIENTS {
        let ip = format!("127.0.0.{}", 2 + k / MAX_TCP_CLIENTS_PER_IP);
        let s = tokio::net::TcpSocket::new_v4().unwrap();
        s.bind(format!("{ip}:0").parse().unwrap()).unwrap();
        idle.push(s.connect(addr).await.unwrap());
    }
    // one more from an address that has its share: closed at once
    let s = tokio::net::TcpSocket::new_v4().unwrap();
    s.bind("127.0.0.2:0".parse().unwrap()).unwrap();
    let mut extra = s.connect(addr).await.unwrap();
    let mut b = [0u8; 16];
    let n = tokio::time::timeout(Duration::from_secs(5), extra.read(&mut b)).await;
    assert!(matches!(n, Ok(Ok(0)) | Ok(Err(_))), "{n:?}");
    // a boat that reconnects until it is served
    let t0 = Instant::now();
    let hb = frame(3, 1, 0, &boat_heartbeat(rover::MANUAL));
    let mut boat = None;
    while boat.is_none() {
        assert!(
            t0.elapsed() < TCP_FIRST_FRAME * 4,
            "the boat was never let in"
        );
        let mut c = tokio::net::TcpStream::connect(addr).await.unwrap();
        let _ = c.write_all(&hb).await;
        let deadline = Instant::now() + Duration::from_millis(500);
        while Instant::now() < deadline && link.vehicle(3).is_none() {
            tokio::time::sleep(Duration::from_millis(25)).await;
        }
        if link.vehicle(3).is_some() {
            boat = Some(c);
        }
    }
    println!("the boat was in after {:.1} s", t0.elapsed().as_secs_f64());
    // the silent ones are gone
    for mut c in idle {
        let n = tokio::time::timeout(TCP_FIRST_FRAME * 2, c.read(&mut b)).await;
        assert!(
            matches!(n, Ok(Ok(0)) | Ok(Err(_))),
            "an idle client is still served: {n:?}"
        );
    }
    // the boat, sending, is still served after the first-frame deadline
    let mut boat = boat.unwrap();
    let until = Instant::now() + TCP_FIRST_FRAME + Duration::from_secs(2);
    while Instant::now() < until {
        boat.write_all(&hb).await.unwrap();
        tokio::time::sleep(Duration::from_millis(500)).await;
    }
    let sent = link.stats().tx_frames;
    link.send(3, &boat_heartbeat(rover::MANUAL)).unwrap();
    let n = tokio::time::timeout(Duration::from_secs(5), boat.read(&mut b)).await;
    assert!(
        matches!(n, Ok(Ok(k)) if k > 0),
        "the boat's connection: {n:?} (sent {sent})"
    );
    link.shutdown();
}

/// §6: `serve --sim 100000` (or `sim = 100000` in the config file) said
/// "--boats 100000: must be 1..=250", a flag `serve` does not have; its
/// other built-in fleet settings the same.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_built_in_fleet_too_large_names_the_flag_given() {
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = config(dir.path().join("t.db"), "127.0.0.1:0".parse().unwrap(), K);
    cfg.sim = 100_000;
    let e = match App::start(cfg).await {
        Ok(app) => {
            app.stop().await;
            panic!("100 000 built-in boats started");
        }
        Err(e) => e.to_string(),
    };
    assert!(
        e.contains("--sim") && e.contains("`sim`") && e.contains("1..=250"),
        "{e}"
    );
    assert!(!e.contains("--boats"), "{e}");
    // every setting by serve's own name (`sim --gusts` is `serve --sim-gusts`)
    let mut cfg = config(dir.path().join("t.db"), "127.0.0.1:0".parse().unwrap(), K);
    cfg.sim = 2;
    cfg.sim_gust_mps = 5.0;
    let e = App::start(cfg).await.err().expect("refused").to_string();
    assert!(e.contains("--sim-gusts (`sim_gusts`) 5"), "{e}");
}

/// §5: a boat sending ~1 900 STATUSTEXT a second (a companion computer
/// behind mavlink-router) was an event each: 56 494 rows in 30 s, 25× the
/// WebSocket traffic, the control loop 20× late. Each text now goes out
/// once a window, at most ten a boat; the rest are summed up in one
/// `suppressed` event; every one still counts for the vehicle.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_statustext_flood_is_a_few_events_and_a_summary() {
    use mavlink::dialects::ardupilotmega::{MavSeverity, STATUSTEXT_DATA};
    use usv_gcs::link::{EndpointConfig, rover};
    let link = link_on(EndpointConfig::UdpIn("127.0.0.1:0".parse().unwrap())).await;
    let addr = link.local_addrs()[0].unwrap();
    let mut events = link.subscribe();
    let sock = tokio::net::UdpSocket::bind("127.0.0.1:0").await.unwrap();
    sock.send_to(&frame(3, 1, 0, &boat_heartbeat(rover::MANUAL)), addr)
        .await
        .unwrap();
    wait_for("the boat", 5.0, || link.vehicle(3).is_some()).await;
    const FLOOD: u64 = 1900;
    for k in 0..FLOOD {
        let text = if k % 2 == 0 {
            "Bad AHRS".to_string()
        } else {
            format!("EKF3 lane {} switch", k % 40)
        };
        let msg = MavMessage::STATUSTEXT(STATUSTEXT_DATA {
            severity: MavSeverity::MAV_SEVERITY_WARNING,
            text: text.as_str().into(),
            ..Default::default()
        });
        sock.send_to(&frame(3, 1, k as u8, &msg), addr)
            .await
            .unwrap();
        if k % 100 == 99 {
            tokio::time::sleep(Duration::from_millis(5)).await;
        }
    }
    wait_for("every text heard", 10.0, || {
        link.vehicle(3).is_some_and(|v| v.statustexts == FLOOD)
    })
    .await;
    let (mut texts, mut held) = (0, None);
    let deadline = Instant::now() + Duration::from_secs(15);
    while held.is_none() && Instant::now() < deadline {
        match tokio::time::timeout(Duration::from_millis(200), events.recv()).await {
            Ok(Ok(LinkEvent::StatusText { .. })) => texts += 1,
            Ok(Ok(LinkEvent::Suppressed { kind, count, .. })) if kind == "statustext" => {
                held = Some(count)
            }
            _ => {}
        }
    }
    println!("{FLOOD} STATUSTEXT: {texts} events, {held:?} held back");
    assert!((1..=10).contains(&texts), "{texts} events");
    assert_eq!(held, Some(FLOOD - texts));
    link.shutdown();
}

/// §3: a rehearsal's budget was checked every 256 ticks inside a run and
/// not before each run's set-up, so a large draft answered 504 after 60 s
/// with nothing, six at once held the one heavy-work slot, and the work
/// went on after the request was gone. Now one rehearsal a mission runs at
/// a time (a second is a 409), the budget is checked before each run's
/// set-up and every 16 ticks, and the answer comes within it with what was
/// computed and how far it got; a request dropped (its timeout) stops its
/// work.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_rehearsal_is_one_at_a_time_and_bounded() {
    use serde_json::json;
    let srv = server(K).await;
    let http = srv.app.http_addr;
    let _sim = boats(&srv.app, 3, K).await;
    ready(&srv.app, 3).await;
    let big = json!({"name": "a square kilometre", "origin": {"lat": 22.5, "lon": 113.9},
        "area": {"type": "rectangle", "initial": 1000, "final": 1000, "growth": 0.0}});
    let id = create_mission(http, &big).await;
    let path = format!("/api/v1/missions/{id}/estimate");
    // two at once: whichever is first is answered, the other refused
    let (a, b) = tokio::join!(
        request(http, "POST", &path, Some(b"{}")),
        request(http, "POST", &path, Some(b"{}"))
    );
    let (done, refused) = if a.status == 409 { (b, a) } else { (a, b) };
    assert_eq!(
        refused.status,
        409,
        "{}",
        String::from_utf8_lossy(&refused.body)
    );
    let msg = refused.error_message();
    assert!(msg.contains("under way"), "{msg}");
    // the answer came within the budget, saying how far it got
    assert_eq!(done.status, 200, "{}", String::from_utf8_lossy(&done.body));
    let body = done.json();
    let warnings = body["warnings"].to_string();
    assert!(
        warnings.contains("cut short") && warnings.contains("runs begun"),
        "{warnings}"
    );
    assert!(body["plan"]["runs"].as_u64().unwrap() >= 1, "{body}");
    // and the mission may be rehearsed again (a try cut off by the client)
    let again = tokio::time::timeout(
        Duration::from_millis(500),
        request(http, "POST", &path, Some(b"{}")),
    )
    .await;
    assert!(again.is_err() || again.is_ok_and(|r| r.status != 409));
    srv.app.stop().await;
}
