//! The link layer against the built-in simulated boats, over real UDP
//! sockets on 127.0.0.1 (every test on its own ports).

// REQUEST_DATA_STREAM is what the stream fallback must send.
#![allow(deprecated)]

mod common;

use std::net::SocketAddr;
use std::time::{Duration, Instant};

use common::boat_heartbeat as heartbeat;
use mavlink::MavHeader;
use mavlink::dialects::ardupilotmega::*;
use usv_gcs::geo::{LatLon, LocalFrame};
use usv_gcs::link::frame::encode_v2;
use usv_gcs::link::signing::Signer;
use usv_gcs::link::{
    CommandError, EndpointConfig, Link, LinkConfig, LinkEvent, LinkStatus, Rejection, Setpoint,
    SigningConfig, SigningKey, rover,
};
use usv_gcs::sim::{SimConfig, SimFleet};

async fn link() -> (Link, SocketAddr) {
    let cfg = LinkConfig {
        endpoints: vec![EndpointConfig::UdpIn("127.0.0.1:0".parse().unwrap())],
        ..Default::default()
    };
    let link = Link::start(cfg).await.unwrap();
    let addr = link.local_addrs()[0].unwrap();
    (link, addr)
}

async fn wait_for(what: &str, secs: f64, mut ok: impl FnMut() -> bool) {
    let deadline = Instant::now() + Duration::from_secs_f64(secs);
    while !ok() {
        assert!(Instant::now() < deadline, "timed out waiting for {what}");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

async fn fleet(n: usize, gcs: SocketAddr, speedup: f64) -> SimFleet {
    let mut cfg = SimConfig::new(n, gcs);
    cfg.speedup = speedup;
    SimFleet::spawn(cfg).await.unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn five_boats_are_tracked_put_in_guided_armed_and_moved() {
    let (link, addr) = link().await;
    let sim = fleet(5, addr, 5.0).await;
    wait_for("5 boats with a position", 10.0, || {
        let v = link.vehicles();
        v.len() == 5 && v.iter().all(|v| v.position.is_some())
    })
    .await;
    for v in link.vehicles() {
        assert_eq!(v.vehicle_type, 11, "SURFACE_BOAT");
        assert_eq!(v.autopilot, 3, "ARDUPILOTMEGA");
        assert_eq!(v.mode_name.as_deref(), Some("MANUAL"));
        assert_eq!(v.link, LinkStatus::Ok);
    }
    let frame = LocalFrame::new(LatLon::new(22.5, 113.9));
    let mut goals = Vec::new();
    for b in &sim.boats {
        link.set_mode(b.sysid, rover::GUIDED).await.unwrap();
        link.arm(b.sysid, true).await.unwrap();
        let (x, y) = b.local();
        let goal = (x + 15.0, y + 10.0);
        link.send_setpoint(b.sysid, Setpoint::Position(frame.to_global(goal.0, goal.1)))
            .unwrap();
        goals.push(goal);
    }
    for v in link.vehicles() {
        assert_eq!(v.mode, rover::GUIDED);
        assert!(v.armed);
    }
    wait_for("every boat at its position target", 20.0, || {
        sim.boats.iter().zip(&goals).all(|(b, g)| {
            let (x, y) = b.local();
            (x - g.0).hypot(y - g.1) < 4.0
        })
    })
    .await;
    // velocity + yaw setpoints, kept up at 10 Hz
    let b1 = &sim.boats[0];
    let y0 = b1.local().1;
    for _ in 0..15 {
        link.send_setpoint(
            1,
            Setpoint::Velocity {
                north: 1.5,
                east: 0.0,
            },
        )
        .unwrap();
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    assert!(
        b1.local().1 - y0 > 4.0,
        "boat 1 moved north by {}",
        b1.local().1 - y0
    );
    // go-to by DO_REPOSITION
    let (x, y) = sim.boats[2].local();
    link.reposition(3, frame.to_global(x - 12.0, y), 2.0)
        .await
        .unwrap();
    wait_for("boat 3 at the reposition point", 15.0, || {
        let (bx, by) = sim.boats[2].local();
        (bx - (x - 12.0)).hypot(by - y) < 4.0
    })
    .await;
    // telemetry reflects the motion
    let v = link.vehicle(1).unwrap();
    assert!(v.packets_received > 50);
    assert!(v.battery_voltage_v.is_some() && v.gps_fix == Some(3));
    link.arm(2, false).await.unwrap();
    assert!(!link.vehicle(2).unwrap().armed);
    assert_eq!(
        link.set_mode(77, rover::GUIDED).await,
        Err(CommandError::UnknownVehicle(77))
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn refusals_come_back_typed_with_the_reason() {
    let (link, addr) = link().await;
    let mut cfg = SimConfig::new(1, addr);
    cfg.speedup = 5.0;
    cfg.gps_fix_s = 10_000.0; // never gets a fix
    let _sim = SimFleet::spawn(cfg).await.unwrap();
    wait_for("the boat in MANUAL", 10.0, || {
        link.vehicle(1).is_some_and(|v| v.mode == rover::MANUAL)
    })
    .await;
    match link.arm(1, true).await {
        Err(CommandError::Denied { result, reason, .. }) => {
            assert_eq!(result, "FAILED");
            assert!(reason.unwrap_or_default().contains("GPS"));
        }
        other => panic!("arming without GPS: {other:?}"),
    }
    // AUTO without a mission: ACK accepted, HEARTBEAT unchanged
    match link.set_mode(1, rover::AUTO).await {
        Err(CommandError::NotConfirmed { reason, .. }) => {
            assert!(reason.unwrap_or_default().contains("mode change failed"));
        }
        other => panic!("AUTO: {other:?}"),
    }
    assert_eq!(link.vehicle(1).unwrap().mode, rover::MANUAL);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn link_loss_and_regain_are_events() {
    let (link, addr) = link().await;
    let mut events = link.subscribe();
    let sim = fleet(2, addr, 2.0).await;
    wait_for("2 boats", 10.0, || link.vehicles().len() == 2).await;
    let heard = Instant::now();
    drop(sim);
    wait_for("both boats lost", 6.0, || {
        link.vehicles().iter().all(|v| v.link == LinkStatus::Lost)
    })
    .await;
    assert!(
        heard.elapsed() >= Duration::from_secs(3),
        "lost only after 3.5 s of silence"
    );
    // the same boats come back (new processes, new ports)
    let _sim = fleet(2, addr, 2.0).await;
    wait_for("both boats regained", 10.0, || {
        link.vehicles().iter().all(|v| v.link == LinkStatus::Ok)
    })
    .await;
    let mut seen = Vec::new();
    while let Ok(e) = events.try_recv() {
        seen.push(e);
    }
    for id in [1u8, 2] {
        assert!(
            seen.contains(&LinkEvent::Lost { system_id: id }),
            "{seen:?}"
        );
        assert!(
            seen.contains(&LinkEvent::Regained { system_id: id }),
            "{seen:?}"
        );
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_second_source_for_a_known_sysid_is_flagged_not_obeyed() {
    let (link, addr) = link().await;
    let mut events = link.subscribe();
    let _sim = fleet(1, addr, 2.0).await;
    wait_for("boat 1", 10.0, || {
        link.vehicle(1).is_some_and(|v| v.mode == rover::MANUAL)
    })
    .await;
    let impostor = tokio::net::UdpSocket::bind("127.0.0.1:0").await.unwrap();
    for seq in 0..20u8 {
        let h = MavHeader {
            system_id: 1,
            component_id: 1,
            sequence: seq,
        };
        impostor
            .send_to(&encode_v2(h, &heartbeat(rover::GUIDED)), addr)
            .await
            .unwrap();
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    tokio::time::sleep(Duration::from_millis(200)).await;
    assert_eq!(
        link.vehicle(1).unwrap().mode,
        rover::MANUAL,
        "the impostor's mode was not taken"
    );
    assert!(link.stats().sysid_conflicts >= 20);
    let mut flagged = false;
    while let Ok(e) = events.try_recv() {
        flagged |= matches!(e, LinkEvent::SysidConflict { system_id: 1, .. });
    }
    assert!(flagged);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn garbage_datagrams_are_counted_and_never_crash_the_endpoint() {
    let (link, addr) = link().await;
    let sock = tokio::net::UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let good = encode_v2(
        MavHeader {
            system_id: 9,
            component_id: 1,
            sequence: 0,
        },
        &heartbeat(0),
    );
    let mut state = 0x1234_5678_9abc_def0u64;
    let mut rnd = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        state
    };
    let n = 4000;
    for k in 0..n {
        let mut d: Vec<u8> = match k % 4 {
            // random bytes, sometimes starting like a frame
            0 => (0..(rnd() % 300) as usize).map(|_| rnd() as u8).collect(),
            // a valid frame cut short
            1 => good[..(rnd() as usize % good.len())].to_vec(),
            // a valid frame with one byte flipped (bad CRC or bad header)
            2 => {
                let mut g = good.clone();
                let i = 1 + rnd() as usize % (g.len() - 1);
                g[i] ^= 1 << (rnd() % 8);
                g
            }
            // magic bytes and lengths that run past the end
            _ => vec![0xFD, 0xFF, 0, 0, 1, 9, 1, 0, 0, 0, 1, 2],
        };
        if k % 4 == 0 && rnd() % 2 == 0 && !d.is_empty() {
            d[0] = 0xFD;
        }
        sock.send_to(&d, addr).await.unwrap();
        // pace the sender so the kernel's receive buffer never overflows
        if k % 50 == 0 {
            tokio::time::sleep(Duration::from_millis(2)).await;
        }
    }
    wait_for("every datagram read", 10.0, || {
        link.stats().rx.datagrams >= n as u64
    })
    .await;
    let s = link.stats().rx;
    assert!(
        s.bad_crc > 0 && s.truncated > 0 && s.junk_bytes > 0,
        "{s:?}"
    );
    // and the endpoint still works
    let _sim = fleet(1, addr, 2.0).await;
    wait_for("a real boat after the garbage", 10.0, || {
        link.vehicle(1).is_some()
    })
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn tlog_reads_back_frame_for_frame() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.tlog");
    let cfg = LinkConfig {
        endpoints: vec![EndpointConfig::UdpIn("127.0.0.1:0".parse().unwrap())],
        tlog: Some(path.clone()),
        ..Default::default()
    };
    let link = Link::start(cfg).await.unwrap();
    let addr = link.local_addrs()[0].unwrap();
    let _sim = fleet(2, addr, 4.0).await;
    wait_for("two boats and some traffic", 10.0, || {
        link.stats().rx.frames > 100 && link.stats().tx_frames > 5
    })
    .await;
    link.shutdown();
    let stats = link.stats();
    let frames = usv_gcs::link::tlog::read_tlog(&path).unwrap();
    assert_eq!(frames.len() as u64, stats.tlog_frames);
    assert!(frames.len() as u64 >= stats.rx.frames);
    let mut last = 0;
    let mut c = usv_gcs::link::RxCounters::default();
    for (ts, bytes) in &frames {
        assert!(*ts >= last);
        last = *ts;
        let mut out = Vec::new();
        usv_gcs::link::frame::parse_datagram(bytes, &mut c, &mut out);
        assert_eq!(out.len(), 1);
    }
    assert_eq!(c.dropped(), 0);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn tcp_client_endpoint_talks_to_a_sitl_style_server() {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let server = listener.local_addr().unwrap();
    let cfg = LinkConfig {
        endpoints: vec![EndpointConfig::TcpClient(server.into())],
        request_streams: false,
        heartbeat_interval: Duration::from_millis(200),
        ..Default::default()
    };
    let link = Link::start(cfg).await.unwrap();
    let (mut sock, _) = tokio::time::timeout(Duration::from_secs(5), listener.accept())
        .await
        .unwrap()
        .unwrap();
    // a heartbeat split across two writes, as a stream may deliver it
    let hb = encode_v2(
        MavHeader {
            system_id: 4,
            component_id: 1,
            sequence: 0,
        },
        &heartbeat(rover::HOLD),
    );
    sock.write_all(&hb[..5]).await.unwrap();
    tokio::time::sleep(Duration::from_millis(50)).await;
    sock.write_all(&hb[5..]).await.unwrap();
    wait_for("the TCP vehicle", 5.0, || {
        link.vehicle(4).is_some_and(|v| v.mode == rover::HOLD)
    })
    .await;
    // our heartbeat comes back on the stream
    let mut buf = vec![0u8; 512];
    let n = tokio::time::timeout(Duration::from_secs(3), sock.read(&mut buf))
        .await
        .unwrap()
        .unwrap();
    let mut c = usv_gcs::link::RxCounters::default();
    let mut out = Vec::new();
    usv_gcs::link::frame::parse_datagram(&buf[..n], &mut c, &mut out);
    assert!(
        out.iter()
            .any(|f| f.header.system_id == 255 && matches!(f.message, MavMessage::HEARTBEAT(_)))
    );
}

/// A vehicle that refuses SET_MESSAGE_INTERVAL gets REQUEST_DATA_STREAM;
/// one that never answers a command gets exactly `command_tries` copies
/// (confirmation 0, 1, 2) and the caller a typed time-out.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn stream_fallback_and_command_timeouts() {
    let cfg = LinkConfig {
        endpoints: vec![EndpointConfig::UdpIn("127.0.0.1:0".parse().unwrap())],
        ack_timeout: Duration::from_millis(200),
        ..Default::default()
    };
    let link = Link::start(cfg).await.unwrap();
    let addr = link.local_addrs()[0].unwrap();
    let sock = tokio::net::UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let hb = encode_v2(
        MavHeader {
            system_id: 7,
            component_id: 1,
            sequence: 0,
        },
        &heartbeat(rover::MANUAL),
    );
    sock.send_to(&hb, addr).await.unwrap();
    let mut got = Vec::new();
    let mut buf = vec![0u8; 2048];
    let deadline = Instant::now() + Duration::from_secs(8);
    let mut arm_tries = Vec::new();
    let mut arm_call = None;
    while Instant::now() < deadline {
        let Ok(Ok((n, _))) =
            tokio::time::timeout(Duration::from_millis(100), sock.recv_from(&mut buf)).await
        else {
            sock.send_to(&hb, addr).await.unwrap();
            continue;
        };
        let mut c = usv_gcs::link::RxCounters::default();
        let mut frames = Vec::new();
        usv_gcs::link::frame::parse_datagram(&buf[..n], &mut c, &mut frames);
        for f in frames {
            match &f.message {
                MavMessage::COMMAND_LONG(cl)
                    if cl.command == MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL =>
                {
                    let ack = MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
                        command: cl.command,
                        result: MavResult::MAV_RESULT_UNSUPPORTED,
                        target_system: 255,
                        target_component: 190,
                        ..Default::default()
                    });
                    sock.send_to(
                        &encode_v2(
                            MavHeader {
                                system_id: 7,
                                component_id: 1,
                                sequence: 1,
                            },
                            &ack,
                        ),
                        addr,
                    )
                    .await
                    .unwrap();
                }
                MavMessage::COMMAND_LONG(cl)
                    if cl.command == MavCmd::MAV_CMD_COMPONENT_ARM_DISARM =>
                {
                    arm_tries.push(cl.confirmation); // never acknowledged
                }
                MavMessage::REQUEST_DATA_STREAM(r) => got.push(r.req_stream_id),
                _ => {}
            }
        }
        if got.len() >= 4 && arm_call.is_none() {
            let l = link.clone();
            arm_call = Some(tokio::spawn(async move { l.arm(7, true).await }));
        }
        if arm_call.as_ref().is_some_and(|h| h.is_finished()) {
            break;
        }
    }
    assert!(
        got.contains(&MavDataStream::MAV_DATA_STREAM_POSITION),
        "{got:?}"
    );
    let r = arm_call.expect("arm was tried").await.unwrap();
    assert!(
        matches!(r, Err(CommandError::TimedOut { tries: 3, .. })),
        "{r:?}"
    );
    assert_eq!(arm_tries, vec![0, 1, 2]);
}

fn signed_link_config(key: &SigningKey, state: &std::path::Path) -> LinkConfig {
    let mut sc = SigningConfig::new(key.clone());
    sc.link_id = 3;
    sc.state_file = Some(state.to_path_buf());
    LinkConfig {
        endpoints: vec![EndpointConfig::UdpIn("127.0.0.1:0".parse().unwrap())],
        signing: vec![Some(sc)],
        ..Default::default()
    }
}

/// A signed link with signed boats works end to end; a boat without the
/// key and one with another key are refused (counted, one event each) and
/// never become vehicles; a recorded signed datagram played again is a
/// replay, also after the link restarts from its persisted state.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn signed_link_obeys_its_key_and_refuses_strangers_and_replays() {
    let dir = tempfile::tempdir().unwrap();
    let state = dir.path().join("link.state");
    let key = SigningKey::from_passphrase("fleet passphrase");
    let link = Link::start(signed_link_config(&key, &state)).await.unwrap();
    let addr = link.local_addrs()[0].unwrap();
    let mut events = link.subscribe();
    let mut cfg = SimConfig::new(2, addr);
    cfg.speedup = 5.0;
    cfg.signing = Some(key.clone());
    let good = SimFleet::spawn(cfg).await.unwrap();
    let mut cfg = SimConfig::new(1, addr);
    cfg.first_sysid = 3;
    let unsigned = SimFleet::spawn(cfg).await.unwrap();
    let mut cfg = SimConfig::new(1, addr);
    cfg.first_sysid = 4;
    cfg.signing = Some(SigningKey::from_passphrase("another fleet"));
    let other = SimFleet::spawn(cfg).await.unwrap();
    wait_for("the two signed boats with a position", 10.0, || {
        let v = link.vehicles();
        v.len() == 2 && v.iter().all(|v| v.position.is_some())
    })
    .await;
    for b in &good.boats {
        link.set_mode(b.sysid, rover::GUIDED).await.unwrap();
        link.arm(b.sysid, true).await.unwrap();
        assert!(b.armed());
        let s = b.signing().unwrap();
        assert!(s.accepted > 0 && s.dropped() == 0, "{s:?}");
    }
    wait_for("both strangers refused", 10.0, || {
        let s = link.stats().signing;
        s.unsigned_dropped > 3 && s.bad_signature > 3
    })
    .await;
    assert!(link.vehicle(3).is_none() && link.vehicle(4).is_none());
    // nothing is sent to a refused source
    assert_eq!(other.boats[0].signing().unwrap().accepted, 0);
    assert!(unsigned.boats[0].signing().is_none());
    let mut reasons = Vec::new();
    while let Ok(e) = events.try_recv() {
        if let LinkEvent::Rejected {
            system_id, reason, ..
        } = e
        {
            reasons.push((system_id, reason));
        }
    }
    reasons.sort_by_key(|r| r.0);
    assert_eq!(
        reasons,
        vec![(3, Rejection::Unsigned), (4, Rejection::BadSignature)],
        "one event per address and reason"
    );

    // a replay: one signed HEARTBEAT sent twice from a new source
    let mut signer = Signer::new(SigningConfig::new(key.clone())).unwrap();
    let mut dgram = encode_v2(
        MavHeader {
            system_id: 9,
            component_id: 1,
            sequence: 0,
        },
        &heartbeat(rover::MANUAL),
    );
    signer.sign(&mut dgram);
    let sock = tokio::net::UdpSocket::bind("127.0.0.1:0").await.unwrap();
    sock.send_to(&dgram, addr).await.unwrap();
    wait_for("sysid 9 from its signed frame", 5.0, || {
        link.vehicle(9).is_some()
    })
    .await;
    let before = link.stats().signing.replayed;
    sock.send_to(&dgram, addr).await.unwrap();
    wait_for("the replay counted", 5.0, || {
        link.stats().signing.replayed == before + 1
    })
    .await;
    link.shutdown();
    drop(link);
    drop((good, unsigned, other));
    // after a restart from the persisted state the same frame is still a replay
    let link = Link::start(signed_link_config(&key, &state)).await.unwrap();
    let addr = link.local_addrs()[0].unwrap();
    sock.send_to(&dgram, addr).await.unwrap();
    wait_for("the replay refused after the restart", 5.0, || {
        link.stats().signing.replayed == 1
    })
    .await;
    assert!(link.vehicle(9).is_none());
}
