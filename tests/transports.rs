//! The transports a real fleet uses besides UDP on one port: a TCP server
//! (radio bridges, mavlink-router, SITL's tcpclient), a TCP client and a
//! udpout peer given by host name, and a `.tlog` per mission run.

mod common;

use std::time::{Duration, Instant};

use common::*;
use mavlink::MavHeader;
use mavlink::dialects::ardupilotmega::{HEARTBEAT_DATA, MavMessage};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use usv_gcs::link::frame::{RxCounters, decode, encode_v2, for_each_raw};
use usv_gcs::link::tlog::read_tlog;
use usv_gcs::link::{EndpointConfig, Link, LinkConfig, Target, rover};

fn boat_frame(sysid: u8, seq: u8) -> Vec<u8> {
    encode_v2(
        MavHeader {
            system_id: sysid as u32,
            component_id: 1,
            sequence: seq,
        },
        &boat_heartbeat(rover::MANUAL),
    )
}

fn messages(bytes: &[u8]) -> Vec<(u8, MavMessage)> {
    let mut out = Vec::new();
    let mut c = RxCounters::default();
    for_each_raw(bytes, &mut c, |raw| {
        if let Some(f) = decode(&raw, &mut RxCounters::default()) {
            out.push((f.header.system_id as u8, f.message));
        }
    });
    out
}

fn link_cfg(endpoints: Vec<EndpointConfig>) -> LinkConfig {
    LinkConfig {
        endpoints,
        request_streams: false,
        ..Default::default()
    }
}

/// `tcpin:`: two boats on two TCP connections to one server endpoint;
/// each is a vehicle, and what we send one goes down its own connection.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_tcp_server_serves_each_client_as_its_own_link() {
    let link = Link::start(link_cfg(vec![EndpointConfig::TcpIn(
        "127.0.0.1:0".parse().unwrap(),
    )]))
    .await
    .unwrap();
    let addr = link.local_addrs()[0].unwrap();
    let mut a = tokio::net::TcpStream::connect(addr).await.unwrap();
    let mut b = tokio::net::TcpStream::connect(addr).await.unwrap();
    a.write_all(&boat_frame(1, 0)).await.unwrap();
    b.write_all(&boat_frame(2, 0)).await.unwrap();
    wait_for("both boats", 10.0, || link.vehicles().len() == 2).await;
    link.send(
        2,
        &MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: 77,
            ..Default::default()
        }),
    )
    .unwrap();
    let mut got = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(5);
    let mut buf = vec![0u8; 4096];
    while Instant::now() < deadline
        && !messages(&got)
            .iter()
            .any(|(_, m)| matches!(m, MavMessage::HEARTBEAT(h) if h.custom_mode == 77))
    {
        if let Ok(Ok(n)) = tokio::time::timeout(Duration::from_millis(200), b.read(&mut buf)).await
        {
            got.extend_from_slice(&buf[..n]);
        }
    }
    assert!(
        messages(&got)
            .iter()
            .any(|(s, m)| *s == 255 && matches!(m, MavMessage::HEARTBEAT(h) if h.custom_mode == 77)),
        "the frame for boat 2 came down boat 2's connection"
    );
    link.shutdown();
}

/// `tcp:HOST:PORT` and `udpout:HOST:PORT` take host names (resolved on
/// connect and again later): our HEARTBEAT reaches both peers.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn host_names_for_tcp_and_udpout() {
    let sitl = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let radio = tokio::net::UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let by_name = |port: u16| Target {
        host: "localhost".into(),
        port,
    };
    let link = Link::start(link_cfg(vec![
        EndpointConfig::TcpClient(by_name(sitl.local_addr().unwrap().port())),
        EndpointConfig::UdpOut(by_name(radio.local_addr().unwrap().port())),
    ]))
    .await
    .unwrap();
    let (mut conn, _) = tokio::time::timeout(Duration::from_secs(10), sitl.accept())
        .await
        .expect("the TCP client connected by name")
        .unwrap();
    let mut buf = vec![0u8; 4096];
    let n = tokio::time::timeout(Duration::from_secs(5), conn.read(&mut buf))
        .await
        .expect("our heartbeat over TCP")
        .unwrap();
    assert!(
        messages(&buf[..n])
            .iter()
            .any(|(s, m)| *s == 255 && matches!(m, MavMessage::HEARTBEAT(_)))
    );
    let (n, _) = tokio::time::timeout(Duration::from_secs(5), radio.recv_from(&mut buf))
        .await
        .expect("our heartbeat over udpout")
        .unwrap();
    assert!(
        messages(&buf[..n])
            .iter()
            .any(|(s, m)| *s == 255 && matches!(m, MavMessage::HEARTBEAT(_)))
    );
    link.shutdown();
}

/// Every mission run gets its own `.tlog` of the frames from and to its
/// boats (MAVLINK.md), readable frame by frame; a boat not in the mission
/// is not in it.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn each_mission_run_has_its_own_tlog() {
    let dir = tempfile::tempdir().unwrap();
    let tlogs = dir.path().join("tlogs");
    let mut cfg = config(
        dir.path().join("t.db"),
        "127.0.0.1:0".parse().unwrap(),
        10.0,
    );
    cfg.tlog_dir = Some(tlogs.clone());
    let app = usv_gcs::app::App::start(cfg).await.unwrap();
    let http = app.http_addr;
    let _sim = boats(&app, 3, 10.0).await;
    let link = app.link.clone();
    wait_for("3 boats", 20.0, || {
        link.vehicles()
            .iter()
            .filter(|v| v.position.is_some())
            .count()
            == 3
    })
    .await;
    let mut spec = growing_spec("logged");
    spec["fleet"] = serde_json::json!([1, 2]);
    let id = create_mission(http, &spec).await;
    start_mission(http, id).await;
    tokio::time::sleep(Duration::from_secs(2)).await;
    let r = post(
        http,
        &format!("/api/v1/missions/{id}/abort"),
        &serde_json::json!({}),
    )
    .await;
    assert_eq!(r.status, 200);
    let file = std::fs::read_dir(&tlogs)
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| {
            p.file_name()
                .unwrap()
                .to_string_lossy()
                .starts_with(&format!("mission-{id}-run-"))
        })
        .expect("the run's tlog");
    let frames = read_tlog(&file).unwrap();
    assert!(frames.len() > 50, "{} frames", frames.len());
    let mut from: Vec<u8> = frames
        .iter()
        .flat_map(|(_, f)| messages(f))
        .map(|(s, _)| s)
        .collect();
    from.sort_unstable();
    from.dedup();
    assert_eq!(from, vec![1, 2, 255], "only the mission's boats and us");
    app.stop().await;
}
