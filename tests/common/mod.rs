//! Shared by the server tests: a whole server on 127.0.0.1:0 ports with a
//! temporary SQLite file, simulated boats talking to it over UDP, and a
//! small HTTP client. Waits poll with a deadline.

#![allow(dead_code)]

use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use serde_json::Value;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use usv_gcs::app::{App, ServeConfig};
use usv_gcs::link::{EndpointConfig, EndpointSpec};
use usv_gcs::sim::{SimConfig, SimFleet};

pub struct Server {
    pub app: App,
    pub dir: tempfile::TempDir,
}

/// The API token every test server uses.
pub const TOKEN: &str = "test-token-0123456789abcdef";

pub fn config(db: PathBuf, mavlink: SocketAddr, speedup: f64) -> ServeConfig {
    let mut cfg = ServeConfig::new(db);
    cfg.token = Some(TOKEN.to_string());
    cfg.http = "127.0.0.1:0".parse().unwrap();
    cfg.mavlink = vec![EndpointSpec::unsigned(EndpointConfig::UdpIn(mavlink))];
    cfg.speedup = speedup;
    cfg
}

/// A server on free ports with a fresh database.
pub async fn server(speedup: f64) -> Server {
    let dir = tempfile::tempdir().unwrap();
    let app = App::start(config(
        dir.path().join("test.db"),
        "127.0.0.1:0".parse().unwrap(),
        speedup,
    ))
    .await
    .unwrap();
    Server { app, dir }
}

/// A server started again on the same database and MAVLink port after a
/// stop or crash. The old socket closes once its last task has wound down:
/// the bind is retried for up to 15 s.
pub async fn restart(db: &std::path::Path, mavlink: SocketAddr, speedup: f64) -> App {
    let deadline = Instant::now() + Duration::from_secs(15);
    loop {
        match App::start(config(db.to_path_buf(), mavlink, speedup)).await {
            Ok(a) => return a,
            Err(e) => {
                assert!(Instant::now() < deadline, "restart: {e}");
                tokio::time::sleep(Duration::from_millis(100)).await;
            }
        }
    }
}

/// A mission's events (up to 5000).
pub async fn mission_events(http: SocketAddr, id: i64) -> Vec<Value> {
    get(http, &format!("/api/v1/missions/{id}/events?limit=5000"))
        .await
        .json()
        .as_array()
        .unwrap()
        .clone()
}

/// Simulated boats sending to the server.
pub async fn boats(s: &App, n: usize, speedup: f64) -> SimFleet {
    let mut cfg = SimConfig::new(n, s.mavlink_addr.unwrap());
    cfg.speedup = speedup;
    SimFleet::spawn(cfg).await.unwrap()
}

pub async fn wait_for<F: FnMut() -> bool>(what: &str, secs: f64, mut ok: F) {
    let deadline = Instant::now() + Duration::from_secs_f64(secs);
    while !ok() {
        assert!(Instant::now() < deadline, "timed out waiting for {what}");
        tokio::time::sleep(Duration::from_millis(25)).await;
    }
}

/// One HTTP response.
#[derive(Debug)]
pub struct Resp {
    pub status: u16,
    pub headers: Vec<(String, String)>,
    pub body: Vec<u8>,
}

impl Resp {
    pub fn json(&self) -> Value {
        serde_json::from_slice(&self.body)
            .unwrap_or_else(|e| panic!("not JSON ({e}): {}", String::from_utf8_lossy(&self.body)))
    }

    pub fn header(&self, name: &str) -> Option<&str> {
        self.headers
            .iter()
            .find(|(k, _)| k.eq_ignore_ascii_case(name))
            .map(|(_, v)| v.as_str())
    }

    pub fn error_code(&self) -> String {
        self.json()["error"]["code"]
            .as_str()
            .unwrap_or("")
            .to_string()
    }

    pub fn error_message(&self) -> String {
        self.json()["error"]["message"]
            .as_str()
            .unwrap_or("")
            .to_string()
    }
}

/// A plain HTTP/1.1 request (Connection: close) with the test token.
pub async fn request(addr: SocketAddr, method: &str, path: &str, body: Option<&[u8]>) -> Resp {
    request_as(addr, method, path, body, Some(TOKEN)).await
}

/// The same with a given token, or none.
pub async fn request_as(
    addr: SocketAddr,
    method: &str,
    path: &str,
    body: Option<&[u8]>,
    token: Option<&str>,
) -> Resp {
    let auth = token.map(|t| format!("Bearer {t}"));
    let host = addr.to_string();
    let mut headers = vec![("Host", host.as_str())];
    if let Some(a) = &auth {
        headers.push(("Authorization", a.as_str()));
    }
    request_with(addr, method, path, body, &headers).await
}

/// A request with exactly these headers (Host among them, or none).
pub async fn request_with(
    addr: SocketAddr,
    method: &str,
    path: &str,
    body: Option<&[u8]>,
    headers: &[(&str, &str)],
) -> Resp {
    let mut s = tokio::net::TcpStream::connect(addr).await.unwrap();
    let body = body.unwrap_or(&[]);
    let extra: String = headers
        .iter()
        .map(|(k, v)| format!("{k}: {v}\r\n"))
        .collect();
    let head = format!(
        "{method} {path} HTTP/1.1\r\nConnection: close\r\n{extra}Content-Type: application/json\r\nContent-Length: {}\r\n\r\n",
        body.len()
    );
    s.write_all(head.as_bytes()).await.unwrap();
    s.write_all(body).await.unwrap();
    let mut raw = Vec::new();
    tokio::time::timeout(Duration::from_secs(60), s.read_to_end(&mut raw))
        .await
        .expect("HTTP response in time")
        .unwrap();
    let split = raw
        .windows(4)
        .position(|w| w == b"\r\n\r\n")
        .expect("HTTP head");
    let head = String::from_utf8_lossy(&raw[..split]).to_string();
    let mut lines = head.split("\r\n");
    let status: u16 = lines
        .next()
        .unwrap()
        .split(' ')
        .nth(1)
        .unwrap()
        .parse()
        .unwrap();
    let headers: Vec<(String, String)> = lines
        .filter_map(|l| {
            l.split_once(':')
                .map(|(k, v)| (k.trim().to_string(), v.trim().to_string()))
        })
        .collect();
    let mut body = raw[split + 4..].to_vec();
    if headers
        .iter()
        .any(|(k, v)| k.eq_ignore_ascii_case("transfer-encoding") && v.contains("chunked"))
    {
        let mut out = Vec::new();
        let mut i = 0;
        while let Some(e) = body[i..].windows(2).position(|w| w == b"\r\n") {
            let n = usize::from_str_radix(String::from_utf8_lossy(&body[i..i + e]).trim(), 16)
                .unwrap_or(0);
            if n == 0 {
                break;
            }
            out.extend_from_slice(&body[i + e + 2..i + e + 2 + n]);
            i += e + 2 + n + 2;
        }
        body = out;
    }
    Resp {
        status,
        headers,
        body,
    }
}

pub async fn get(addr: SocketAddr, path: &str) -> Resp {
    request(addr, "GET", path, None).await
}

pub async fn post(addr: SocketAddr, path: &str, body: &Value) -> Resp {
    request(addr, "POST", path, Some(body.to_string().as_bytes())).await
}

/// A square polygon (GeoJSON Feature) of `side` m around (lat, lon).
pub fn square_feature(lat: f64, lon: f64, side: f64, props: Value) -> Value {
    let dlat = side / 2.0 / 111_320.0;
    let dlon = side / 2.0 / (111_320.0 * lat.to_radians().cos());
    let ring = vec![
        [lon - dlon, lat - dlat],
        [lon + dlon, lat - dlat],
        [lon + dlon, lat + dlat],
        [lon - dlon, lat + dlat],
        [lon - dlon, lat - dlat],
    ];
    serde_json::json!({"type": "Feature", "properties": props, "geometry": {"type": "Polygon", "coordinates": [ring]}})
}

/// The paper's growing 30→50 m square at the test origin.
pub fn growing_spec(name: &str) -> Value {
    serde_json::json!({"name": name, "origin": {"lat": 22.5, "lon": 113.9},
        "area": {"type": "rectangle", "initial": 30, "final": 50, "growth": 1.0}})
}

/// Uploads a mission (must be accepted) and returns its id.
pub async fn create_mission(addr: SocketAddr, spec: &Value) -> i64 {
    let r = post(addr, "/api/v1/missions", spec).await;
    assert_eq!(r.status, 201, "{}", String::from_utf8_lossy(&r.body));
    r.json()["id"].as_i64().unwrap()
}

/// Starts a mission (must succeed) and returns the answer.
pub async fn start_mission(addr: SocketAddr, id: i64) -> Resp {
    let r = post(
        addr,
        &format!("/api/v1/missions/{id}/start"),
        &serde_json::json!({}),
    )
    .await;
    assert_eq!(r.status, 200, "{}", String::from_utf8_lossy(&r.body));
    r
}

/// Waits until at least `n` boats are heard with a position.
pub async fn ready(s: &App, n: usize) {
    let link = s.link.clone();
    wait_for("boats with a position", 20.0, || {
        let v = link.vehicles();
        v.len() >= n && v.iter().all(|v| v.position.is_some())
    })
    .await;
}

/// An ArduPilot boat's HEARTBEAT in `mode`.
pub fn boat_heartbeat(mode: u32) -> mavlink::dialects::ardupilotmega::MavMessage {
    use mavlink::dialects::ardupilotmega::*;
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: mode,
        mavtype: MavType::MAV_TYPE_SURFACE_BOAT,
        autopilot: MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
        base_mode: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
        system_status: MavState::MAV_STATE_STANDBY,
        mavlink_version: 3,
    })
}

/// The venv's Python (`tests/run` makes it; `USV_GCS_PYTHON` names it).
/// Without it the caller skips, unless `USV_GCS_REQUIRE_PEERS` says the
/// venv must be there.
pub fn python() -> Option<PathBuf> {
    let p = std::env::var_os("USV_GCS_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| {
            PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("target/pyenv/bin/python")
        });
    if p.exists() {
        return Some(p);
    }
    if std::env::var_os("USV_GCS_REQUIRE_PEERS").is_some() {
        panic!("the Python venv is missing at {}", p.display());
    }
    eprintln!("skipped: no Python venv at {} (run tests/run)", p.display());
    None
}

/// The HTTP address a `usv-gcs serve` process prints on its stdout (30 s
/// at most); the rest of its output is drained.
pub async fn printed_address(stdout: tokio::process::ChildStdout) -> Option<std::net::SocketAddr> {
    use tokio::io::AsyncBufReadExt;
    let mut lines = tokio::io::BufReader::new(stdout).lines();
    let addr = tokio::time::timeout(Duration::from_secs(30), async {
        loop {
            // the UDP port of a killed process may take a moment to free
            let l = lines.next_line().await.ok()??;
            if let Some(rest) = l.strip_prefix("usv-gcs dashboard: http://") {
                return rest.split('/').next().and_then(|a| a.parse().ok());
            }
        }
    })
    .await
    .ok()
    .flatten();
    tokio::spawn(async move { while let Ok(Some(_)) = lines.next_line().await {} });
    addr
}

/// A memory figure of this process from /proc/self/status (`VmRSS`, now;
/// `VmHWM`, its peak so far), MiB; 0 where there is none.
pub fn proc_mib(field: &str) -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.strip_prefix(field).is_some_and(|r| r.starts_with(':')))
                .and_then(|l| l.split_whitespace().nth(1))
                .and_then(|k| k.parse::<f64>().ok())
        })
        .map_or(0.0, |kb| kb / 1024.0)
}
