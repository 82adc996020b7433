//! What an operator of the service sees: logs that honour RUST_LOG, are
//! JSON on request and carry no colour codes into files; every operator
//! command logged with who sent it; Prometheus figures read by the
//! reference parser; every serve flag settable from the environment.

mod common;

use std::path::PathBuf;
use std::process::Stdio;
use std::time::{Duration, Instant};

use common::*;
use serde_json::{Value, json};
use tokio::io::{AsyncBufReadExt, BufReader};
use tokio::process::{Child, Command};

/// The server binary with `args`, its HTTP address, and its stderr lines
/// (collected as they come).
async fn serve(
    db: &std::path::Path,
    env: &[(&str, &str)],
    args: &[&str],
) -> (
    Child,
    std::net::SocketAddr,
    std::sync::Arc<std::sync::Mutex<Vec<String>>>,
) {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_usv-gcs"));
    cmd.args([
        "serve",
        "--http",
        "127.0.0.1:0",
        "--mavlink",
        "udpin:127.0.0.1:0",
    ])
    .args(["--no-default-mission", "--token", TOKEN, "--db"])
    .arg(db)
    .args(args)
    .env_remove("RUST_LOG")
    .env_remove("USV_GCS_LOG")
    .stdout(Stdio::piped())
    .stderr(Stdio::piped())
    .kill_on_drop(true);
    for (k, v) in env {
        cmd.env(k, v);
    }
    let mut child = cmd.spawn().unwrap();
    let err = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
    let mut errs = BufReader::new(child.stderr.take().unwrap()).lines();
    let sink = err.clone();
    tokio::spawn(async move {
        while let Ok(Some(l)) = errs.next_line().await {
            sink.lock().unwrap().push(l);
        }
    });
    let addr = printed_address(child.stdout.take().unwrap())
        .await
        .expect("the server starts and prints its address");
    (child, addr, err)
}

async fn wait_lines(
    log: &std::sync::Mutex<Vec<String>>,
    what: &str,
    mut ok: impl FnMut(&str) -> bool,
) -> String {
    let deadline = Instant::now() + Duration::from_secs(20);
    loop {
        if let Some(l) = log.lock().unwrap().iter().find(|l| ok(l)) {
            return l.clone();
        }
        assert!(
            Instant::now() < deadline,
            "no log line {what} in {:?}",
            log.lock().unwrap()
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

/// `--log-format json` with `RUST_LOG`: one JSON object per line, debug
/// lines present (RUST_LOG was honoured), the operator's command with who
/// sent it; and the text format into a pipe has no ANSI colour codes.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn logs_honour_rust_log_and_name_who_commanded() {
    let dir = tempfile::tempdir().unwrap();
    let (mut child, http, log) = serve(
        &dir.path().join("a.db"),
        &[("RUST_LOG", "info,tower_http=debug")],
        &["--log-format", "json"],
    )
    .await;
    let id = create_mission(http, &growing_spec("logged")).await;
    let r = post(http, &format!("/api/v1/missions/{id}/pause"), &json!({})).await;
    assert_eq!(r.status, 409, "a draft cannot be paused");
    let line = wait_lines(&log, "with the operator's command", |l| {
        l.contains("operator command") && l.contains("pause")
    })
    .await;
    let v: Value = serde_json::from_str(&line).expect("a JSON log line");
    assert_eq!(v["fields"]["action"], "pause", "{v}");
    let who = v["fields"]["who"].as_str().unwrap();
    assert!(
        who.starts_with("127.0.0.1:") && who.contains("token:"),
        "{who}"
    );
    assert!(!line.contains(TOKEN), "the token itself is never logged");
    // the request's span rides along
    assert_eq!(v["span"]["method"], "POST", "{v}");
    assert!(
        v["span"]["uri"].as_str().unwrap().ends_with("/pause"),
        "{v}"
    );
    let created = wait_lines(&log, "for the upload", |l| l.contains("mission created")).await;
    assert!(serde_json::from_str::<Value>(&created).is_ok());
    // the default is info: a debug line of the request trace means RUST_LOG was read
    wait_lines(&log, "at debug level", |l| {
        l.contains("\"DEBUG\"") && l.contains("tower_http")
    })
    .await;
    for l in log.lock().unwrap().iter() {
        assert!(serde_json::from_str::<Value>(l).is_ok(), "not JSON: {l}");
    }
    child.kill().await.unwrap();

    // text into a pipe: no colour; USV_GCS_LOG still works when RUST_LOG is unset
    let (mut child, http, log) =
        serve(&dir.path().join("b.db"), &[("USV_GCS_LOG", "warn")], &[]).await;
    create_mission(http, &growing_spec("quiet")).await;
    let r = post(http, "/api/v1/missions/999/start", &json!({})).await;
    assert_eq!(r.status, 404);
    tokio::time::sleep(Duration::from_millis(300)).await;
    let lines = log.lock().unwrap().clone();
    assert!(lines.iter().all(|l| !l.contains('\u{1b}')), "{lines:?}");
    assert!(
        lines.iter().all(|l| !l.contains(" INFO ")),
        "warn level: no info lines: {lines:?}"
    );
    child.kill().await.unwrap();
}

/// `/metrics` with boats and a running mission: the figures a dashboard
/// needs, as the reference Prometheus client library parses them.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn metrics_cover_link_fleet_missions_store_and_websockets() {
    let srv = server(10.0).await;
    let http = srv.app.http_addr;
    let _sim = boats(&srv.app, 2, 10.0).await;
    ready(&srv.app, 2).await;
    let id = create_mission(http, &growing_spec("measured")).await;
    assert_eq!(start_mission(http, id).await.status, 200);
    wait_for("ticks", 20.0, || {
        srv.app
            .missions
            .status(id)
            .is_some_and(|s| s.tick.ticks > 20)
    })
    .await;
    let unauth = request_as(http, "GET", "/api/v1/metrics", None, None).await;
    assert_eq!(unauth.status, 401, "figures need the token like every read");
    let r = get(http, "/api/v1/metrics").await;
    assert_eq!(r.status, 200);
    assert!(
        r.header("content-type")
            .unwrap()
            .starts_with("application/openmetrics-text")
    );
    let text = String::from_utf8(r.body.clone()).unwrap();
    let m = format!("mission=\"{id}\"");
    for want in [
        "usv_link_frames_received_total ",
        "usv_fleet_vehicles{link=\"ok\"} 2",
        "usv_missions_active 1",
        &format!("usv_mission_tick_lateness_p99_seconds{{{m}}}"),
        &format!("usv_mission_coverage_ratio{{{m}}}"),
        "usv_store_ok 1",
        "usv_ws_clients ",
        "# EOF",
    ] {
        assert!(text.contains(want), "{want} missing from:\n{text}");
    }
    if let Some(py) = python() {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("metrics.txt");
        std::fs::write(&file, &text).unwrap();
        let out = std::process::Command::new(py)
            .args([
                "-c",
                "import sys\nfrom prometheus_client.openmetrics.parser import text_string_to_metric_families as p\nprint(len(list(p(open(sys.argv[1]).read()))))",
            ])
            .arg(&file)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(out.status.success(), "prometheus_client: {err}");
        let families: usize = String::from_utf8_lossy(&out.stdout).trim().parse().unwrap();
        assert!(families >= 20, "{families} families");
    }
    srv.app.stop().await;
}

/// Every `serve` flag has a USV_GCS_* variable, and a variable is used.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_serve_flag_has_an_environment_variable() {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_usv-gcs"))
        .args(["serve", "--help"])
        .output()
        .unwrap();
    let help = String::from_utf8_lossy(&out.stdout);
    let mut flags = 0;
    for block in help.split("\n      --").skip(1) {
        let flag = block.split_whitespace().next().unwrap();
        if flag == "help" {
            continue;
        }
        flags += 1;
        assert!(
            block.contains("[env: USV_GCS_"),
            "{flag} has no variable:\n{block}"
        );
    }
    assert!(flags >= 18, "{flags} flags in:\n{help}");
    // a variable below the flags: the database path from the environment
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("from-env.db");
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_usv-gcs"));
    cmd.args([
        "serve",
        "--http",
        "127.0.0.1:0",
        "--mavlink",
        "udpin:127.0.0.1:0",
        "--token",
        TOKEN,
    ])
    .env("USV_GCS_DB", &db)
    .env("USV_GCS_NO_DEFAULT_MISSION", "true")
    .stdout(Stdio::piped())
    .stderr(Stdio::null())
    .kill_on_drop(true);
    let mut child = cmd.spawn().unwrap();
    let mut lines = BufReader::new(child.stdout.take().unwrap()).lines();
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        let l = tokio::time::timeout(Duration::from_secs(30), lines.next_line())
            .await
            .unwrap()
            .unwrap()
            .expect("the server prints its database");
        if let Some(p) = l.strip_prefix("database: ") {
            assert_eq!(PathBuf::from(p), db);
            break;
        }
        assert!(Instant::now() < deadline);
    }
    assert!(db.exists());
    child.kill().await.unwrap();
}
