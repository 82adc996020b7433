//! `usv-gcs load`: a measured load run, not a test. One server in this
//! process, N built-in boats streaming telemetry at 10 Hz over UDP on
//! loopback, a running mission over a static square, and M WebSocket
//! clients reading the live stream; after a warm-up it prints the control
//! loop's tick lateness (p50/p99/max over the last 30 s), MAVLink frames handled per second,
//! WebSocket bytes per client per second, CPU and peak memory.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use futures_util::StreamExt;
use serde_json::json;
use tokio_tungstenite::tungstenite::client::IntoClientRequest;

use crate::app::{App, ServeConfig};
use crate::geo::LatLon;
use crate::link::{EndpointConfig, EndpointSpec, LinkStatus};
use crate::mission::spec::{AreaSpec, MissionSpec};
use crate::planner::{Extent, Method};

#[derive(Clone, Debug)]
pub struct LoadConfig {
    pub boats: usize,
    pub clients: usize,
    pub seconds: f64,
    /// Side of the static square mission, m.
    pub side_m: f64,
    pub method: Method,
    /// The safety filter (on in live missions).
    pub safety: bool,
    /// The boats start spread over a square of this side, m.
    pub spread_m: f64,
}

/// CPU seconds (user + system) of this process, from /proc.
fn cpu_seconds() -> Option<f64> {
    let s = std::fs::read_to_string("/proc/self/stat").ok()?;
    let rest = s.rsplit_once(')')?.1;
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks = f.get(11)?.parse::<f64>().ok()? + f.get(12)?.parse::<f64>().ok()?;
    Some(ticks / 100.0)
}

/// (current, peak) resident memory in MiB, from /proc.
fn memory_mib() -> (Option<f64>, Option<f64>) {
    let s = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    let kb = |key: &str| {
        s.lines()
            .find(|l| l.starts_with(key))
            .and_then(|l| l.split_whitespace().nth(1))
            .and_then(|v| v.parse::<f64>().ok())
            .map(|k| k / 1024.0)
    };
    (kb("VmRSS:"), kb("VmHWM:"))
}

// Long on purpose: a measurement script: set-up, warm-up, measure, report, in order.
pub async fn run(cfg: LoadConfig) -> Result<serde_json::Value, String> {
    let dir = std::env::temp_dir().join(format!("usv-gcs-load-{}", std::process::id()));
    std::fs::create_dir_all(&dir).map_err(|e| e.to_string())?;
    let mut sc = ServeConfig::new(dir.join("load.db"));
    sc.http = "127.0.0.1:0".parse().expect("literal");
    sc.mavlink = vec![EndpointSpec::unsigned(EndpointConfig::UdpIn(
        "127.0.0.1:0".parse().expect("literal"),
    ))];
    sc.sim = cfg.boats;
    sc.sim_spread_m = cfg.spread_m;
    sc.token = Some("load-test-token-0123456789".into());
    let app = App::start(sc).await.map_err(|e| e.to_string())?;
    let http = app.http_addr;
    let deadline = Instant::now() + Duration::from_secs(60);
    while app
        .link
        .vehicles()
        .iter()
        .filter(|v| v.link == LinkStatus::Ok && v.position.is_some())
        .count()
        < cfg.boats
    {
        if Instant::now() > deadline {
            return Err(format!(
                "only {} of {} boats came up",
                app.link.vehicles().len(),
                cfg.boats
            ));
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    let area = AreaSpec::Rectangle {
        initial: Extent::square(cfg.side_m),
        final_: Extent::square(cfg.side_m),
        growth: 0.0,
    };
    let spec = MissionSpec {
        // as a live mission runs unless told otherwise: the safety filter on
        planner: [("safety".to_string(), serde_json::Value::Bool(cfg.safety))]
            .into_iter()
            .collect(),
        method: cfg.method,
        ..MissionSpec::new("load", Some(LatLon::new(22.5, 113.9)), area)
    };
    let id = app
        .store
        .insert_mission(
            &spec.name,
            &serde_json::to_string(&spec).unwrap_or_default(),
        )
        .await
        .map_err(|e| e.to_string())?
        .id;
    app.missions
        .start(id, Default::default())
        .await
        .map_err(|e| e.to_string())?;
    let bytes = Arc::new(AtomicU64::new(0));
    let mut clients = Vec::new();
    for _ in 0..cfg.clients {
        let bytes = bytes.clone();
        let mut req = format!("ws://{http}/api/v1/ws")
            .into_client_request()
            .map_err(|e| e.to_string())?;
        req.headers_mut().insert(
            "Sec-WebSocket-Protocol",
            "usv-gcs, bearer.load-test-token-0123456789"
                .parse()
                .map_err(|_| "header".to_string())?,
        );
        let (mut ws, _) = tokio_tungstenite::connect_async(req)
            .await
            .map_err(|e| e.to_string())?;
        clients.push(tokio::spawn(async move {
            while let Some(Ok(m)) = ws.next().await {
                bytes.fetch_add(m.len() as u64, Ordering::Relaxed);
            }
        }));
    }
    // warm up (the first ticks merge every map of a fleet that starts
    // bunched up), then measure; lateness is over the last 30 s of ticks
    tokio::time::sleep(Duration::from_secs(10)).await;
    let (rx0, cpu0, b0, t0) = (
        app.link.stats().rx.frames,
        cpu_seconds(),
        bytes.load(Ordering::Relaxed),
        Instant::now(),
    );
    let ticks0 = app.missions.status(id).map(|s| s.tick.ticks).unwrap_or(0);
    tokio::time::sleep(Duration::from_secs_f64(cfg.seconds)).await;
    let secs = t0.elapsed().as_secs_f64();
    let status = app.missions.status(id);
    let (rx1, cpu1, b1) = (
        app.link.stats().rx.frames,
        cpu_seconds(),
        bytes.load(Ordering::Relaxed),
    );
    let (rss, hwm) = memory_mib();
    let tick = status.as_ref().map(|s| s.tick.clone()).unwrap_or_default();
    let out = json!({
        "boats": cfg.boats,
        "ws_clients": cfg.clients,
        "area_m": cfg.side_m,
        "measured_s": secs,
        "mission_state": status.as_ref().map(|s| s.state),
        "coverage": status.as_ref().map(|s| s.coverage.of_final),
        "control_ticks": tick.ticks.saturating_sub(ticks0),
        "tick_late_p50_ms": tick.late_p50_ms,
        "tick_late_p99_ms": tick.late_p99_ms,
        "tick_late_max_ms": tick.late_max_ms,
        "mavlink_frames_per_s": (rx1 - rx0) as f64 / secs,
        "ws_bytes_per_client_per_s": (b1 - b0) as f64 / secs / cfg.clients.max(1) as f64,
        "cpu_cores_used": match (cpu0, cpu1) { (Some(a), Some(b)) => Some((b - a) / secs), _ => None },
        "rss_mib": rss,
        "peak_rss_mib": hwm,
        // a boat whose reports were dropped (a socket overflowed, the
        // machine fell behind) is not planned for: the figures above hold
        // for this many
        "boats_linked_at_end": app.link.vehicles().iter().filter(|v| v.link == LinkStatus::Ok).count(),
    });
    for c in clients {
        c.abort();
    }
    app.stop().await;
    let _ = std::fs::remove_dir_all(&dir);
    Ok(out)
}
