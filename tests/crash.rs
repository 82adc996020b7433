//! The server process killed with SIGKILL at pseudo-random moments of a
//! running mission, ten times in a row, on one database: it opens every
//! time, the mission is never lost, and the coverage it resumes with is at
//! least the coverage of the last snapshot before the kill. Then the mission
//! completes.

mod common;

use std::process::Stdio;
use std::time::{Duration, Instant};

use common::*;
use serde_json::json;
use tokio::process::{Child, Command};
use usv_gcs::sim::{SimConfig, SimFleet};
use usv_gcs::store::Store;

const K: f64 = 2.0;

async fn start_server(db: &std::path::Path, mav: u16) -> (Child, std::net::SocketAddr) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_usv-gcs"))
        .args([
            "serve",
            "--speedup",
            &K.to_string(),
            "--http",
            "127.0.0.1:0",
            "--no-default-mission",
            "--token",
            TOKEN,
        ])
        .args(["--mavlink", &format!("udpin:127.0.0.1:{mav}"), "--db"])
        .arg(db)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .kill_on_drop(true)
        .spawn()
        .unwrap();
    let addr = printed_address(child.stdout.take().unwrap()).await;
    (child, addr.expect("the server printed its address"))
}

/// Waits (30 s at most) until the server lists `n` boats with a position.
async fn boats_with_positions(http: std::net::SocketAddr, n: usize) {
    let deadline = Instant::now() + Duration::from_secs(30);
    while get(http, "/api/v1/vessels")
        .await
        .json()
        .as_array()
        .map_or(0, |v| {
            v.iter().filter(|v| v["position"].is_object()).count()
        })
        < n
    {
        assert!(Instant::now() < deadline, "boats not seen");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn ten_sigkills_lose_no_mission_and_no_snapshot() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("crash.db");
    let mav = std::net::UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let mut cfg = SimConfig::new(4, format!("127.0.0.1:{mav}").parse().unwrap());
    cfg.speedup = K;
    let _boats = SimFleet::spawn(cfg).await.unwrap();
    let (mut child, mut http) = start_server(&db, mav).await;
    boats_with_positions(http, 4).await;
    let id = create_mission(http, &growing_spec("crash")).await;
    start_mission(http, id).await;
    let mut rng = 0x9e37_79b9_7f4a_7c15u64;
    for round in 0..10 {
        rng ^= rng << 13;
        rng ^= rng >> 7;
        rng ^= rng << 17;
        let wait = Duration::from_millis(1200 + rng % 2500);
        tokio::time::sleep(wait).await;
        child.kill().await.unwrap(); // SIGKILL
        // the database opens, the mission is there, its last snapshot is read
        let store = Store::open(&db)
            .await
            .unwrap_or_else(|e| panic!("round {round}: the database does not open: {e}"));
        let m = store
            .mission(id)
            .await
            .unwrap()
            .unwrap_or_else(|| panic!("round {round}: the mission is lost"));
        let run = store.latest_run(id).await.unwrap().expect("its run");
        let snap = store.latest_snapshot(run.id).await.unwrap();
        store.close().await;
        if m.state.as_str() == "completed" {
            break;
        }
        let (c, h) = start_server(&db, mav).await;
        (child, http) = (c, h);
        let state = get(http, &format!("/api/v1/missions/{id}")).await.json()["state"].clone();
        assert_eq!(state, "interrupted", "round {round}");
        // an operator resumes once the boats are heard again
        let deadline = Instant::now() + Duration::from_secs(20);
        while get(http, "/api/v1/vessels")
            .await
            .json()
            .as_array()
            .map_or(0, |v| v.iter().filter(|v| v["link"] == "ok").count())
            < 4
        {
            assert!(
                Instant::now() < deadline,
                "round {round}: boats not heard after the restart"
            );
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
        let r = post(http, &format!("/api/v1/missions/{id}/resume"), &json!({})).await;
        assert_eq!(
            r.status,
            200,
            "round {round}: {}",
            String::from_utf8_lossy(&r.body)
        );
        let covered = r.json()["status"]["coverage"]["covered_cells"]
            .as_i64()
            .unwrap();
        if let Some(s) = &snap {
            assert!(
                covered >= s.covered,
                "round {round}: resumed with {covered} cells, the last snapshot had {}",
                s.covered
            );
        }
        println!(
            "round {round}: killed after {wait:?}; last snapshot {:?} cells at t = {:?} s; resumed with {covered}",
            snap.as_ref().map(|s| s.covered),
            snap.as_ref().map(|s| s.mission_time)
        );
    }
    // and it completes
    let deadline = Instant::now() + Duration::from_secs(120);
    loop {
        let m = get(http, &format!("/api/v1/missions/{id}")).await.json();
        if m["state"] == "completed" {
            break;
        }
        assert!(Instant::now() < deadline, "not completed: {m}");
        tokio::time::sleep(Duration::from_millis(250)).await;
    }
    let report = get(http, &format!("/api/v1/missions/{id}/report"))
        .await
        .json();
    assert!(
        report["coverage_final"].as_f64().unwrap() >= 0.99,
        "{report}"
    );
    let _ = child.kill().await;
}

/// SIGTERM (what systemd and Docker send) does what Ctrl-C does: the boats
/// of the running mission LOITER, the mission is kept as interrupted, and
/// everything queued is written before the process exits.
#[cfg(unix)]
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sigterm_stops_cleanly() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("term.db");
    let mav = std::net::UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let mut cfg = SimConfig::new(2, format!("127.0.0.1:{mav}").parse().unwrap());
    cfg.speedup = K;
    let boats = SimFleet::spawn(cfg).await.unwrap();
    let (mut child, http) = start_server(&db, mav).await;
    boats_with_positions(http, 2).await;
    let id = create_mission(http, &growing_spec("term")).await;
    start_mission(http, id).await;
    tokio::time::sleep(Duration::from_secs(2)).await;
    let pid = child.id().unwrap();
    let status = std::process::Command::new("kill")
        .args(["-TERM", &pid.to_string()])
        .status()
        .unwrap();
    assert!(status.success());
    let exit = tokio::time::timeout(Duration::from_secs(30), child.wait())
        .await
        .expect("the server stops after SIGTERM")
        .unwrap();
    assert!(exit.success(), "{exit:?}");
    for b in &boats.boats {
        assert_eq!(
            b.mode(),
            usv_gcs::link::rover::LOITER,
            "boat {} not told to LOITER",
            b.sysid
        );
    }
    let store = Store::open(&db).await.unwrap();
    let m = store.mission(id).await.unwrap().unwrap();
    assert_eq!(m.state.as_str(), "interrupted");
    let ev = store.events(Some(id), 0, 100).await.unwrap();
    assert!(ev.iter().any(|e| e.kind == "interrupted"), "{ev:?}");
    store.close().await;
}
