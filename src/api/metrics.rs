//! `/metrics`: Prometheus (OpenMetrics text) figures of the link, the
//! fleet, the missions, their control loops' tick lateness, the store and
//! the WebSocket clients. Read from the live state at each scrape; nothing
//! is kept for it between scrapes.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use axum::extract::State;
use axum::http::{HeaderValue, header};
use axum::response::{IntoResponse, Response};
use prometheus_client::encoding::text::encode;
use prometheus_client::metrics::counter::Counter;
use prometheus_client::metrics::family::Family;
use prometheus_client::metrics::gauge::Gauge;
use prometheus_client::registry::Registry;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use super::AppState;
use super::error::{ApiError, ApiResult};
use crate::link::LinkStatus;

type Labels = Vec<(String, String)>;
type FGauge = Gauge<f64, AtomicU64>;

/// WebSocket figures, counted by the clients as they go.
#[derive(Debug, Default)]
pub struct WsStats {
    pub clients: AtomicU64,
    pub bytes_sent: AtomicU64,
    pub messages_sent: AtomicU64,
    pub commands: AtomicU64,
}

pub fn router() -> OpenApiRouter<Arc<AppState>> {
    OpenApiRouter::new().routes(routes!(metrics))
}

fn counter(r: &mut Registry, name: &str, help: &str, v: u64) {
    let c: Counter = Counter::default();
    c.inc_by(v);
    r.register(name, help, c);
}

fn gauge(r: &mut Registry, name: &str, help: &str, v: f64) {
    let g = FGauge::default();
    g.set(v);
    r.register(name, help, g);
}

fn family(r: &mut Registry, name: &str, help: &str, values: &[(Labels, f64)]) {
    let f = Family::<Labels, FGauge>::default();
    for (labels, v) in values {
        f.get_or_create(labels).set(*v);
    }
    r.register(name, help, f);
}

fn link_figures(r: &mut Registry, s: &AppState) {
    let st = s.link.stats();
    counter(
        r,
        "usv_link_frames_received",
        "MAVLink frames received",
        st.rx.frames,
    );
    counter(
        r,
        "usv_link_bytes_received",
        "bytes received on every endpoint",
        st.rx.bytes,
    );
    let bad = st.rx.bad_crc + st.rx.truncated + st.rx.bad_flags + st.rx.undecodable;
    counter(
        r,
        "usv_link_frames_bad",
        "frames refused: bad CRC, truncated, unsupported flags, undecodable",
        bad,
    );
    counter(
        r,
        "usv_link_frames_sent",
        "MAVLink frames sent",
        st.tx_frames,
    );
    counter(r, "usv_link_send_errors", "sends that failed", st.tx_errors);
    counter(
        r,
        "usv_link_sysid_conflicts",
        "frames dropped: a system id claimed from a second address",
        st.sysid_conflicts,
    );
    counter(
        r,
        "usv_link_route_moves",
        "times a system id's route moved to another address",
        st.route_moves,
    );
    let rejected = st.signing.unsigned_dropped
        + st.signing.bad_signature
        + st.signing.replayed
        + st.signing.stale;
    counter(
        r,
        "usv_link_signing_rejected",
        "frames refused by MAVLink 2 signing",
        rejected,
    );
}

fn fleet_figures(r: &mut Registry, s: &AppState) {
    let vehicles = s.link.vehicles();
    let n = |f: &dyn Fn(&crate::link::VehicleState) -> bool| {
        vehicles.iter().filter(|v| f(v)).count() as f64
    };
    let by_link = [
        (
            vec![("link".to_string(), "ok".to_string())],
            n(&|v| v.link == LinkStatus::Ok),
        ),
        (
            vec![("link".to_string(), "lost".to_string())],
            n(&|v| v.link == LinkStatus::Lost),
        ),
    ];
    family(
        r,
        "usv_fleet_vehicles",
        "vehicles heard, by link state",
        &by_link,
    );
    gauge(r, "usv_fleet_armed", "vehicles armed", n(&|v| v.armed));
    let loss: Vec<(Labels, f64)> = vehicles
        .iter()
        .map(|v| {
            (
                vec![("sysid".into(), v.system_id.to_string())],
                v.loss_ratio(),
            )
        })
        .collect();
    family(
        r,
        "usv_fleet_packet_loss_ratio",
        "frames missed / (received + missed), per vehicle",
        &loss,
    );
}

fn mission_figures(r: &mut Registry, s: &AppState) {
    let live = s.missions.live();
    gauge(
        r,
        "usv_missions_active",
        "missions running or paused",
        live.len() as f64,
    );
    let mut cov = Vec::new();
    let (mut p50, mut p99, mut max, mut ticks, mut released) =
        (vec![], vec![], vec![], vec![], vec![]);
    for l in &live {
        let st = l.status.borrow();
        let m = vec![("mission".to_string(), l.meta.id.to_string())];
        cov.push((m.clone(), st.coverage.of_final));
        p50.push((m.clone(), st.tick.late_p50_ms / 1000.0));
        p99.push((m.clone(), st.tick.late_p99_ms / 1000.0));
        max.push((m.clone(), st.tick.late_max_ms / 1000.0));
        ticks.push((m.clone(), st.tick.ticks as f64));
        released.push((
            m,
            st.vessels.iter().filter(|v| v.released.is_some()).count() as f64,
        ));
    }
    family(
        r,
        "usv_mission_coverage_ratio",
        "covered fraction of the final area",
        &cov,
    );
    family(
        r,
        "usv_mission_tick_lateness_p50_seconds",
        "median tick lateness over the last 30 s",
        &p50,
    );
    family(
        r,
        "usv_mission_tick_lateness_p99_seconds",
        "99th percentile tick lateness over the last 30 s",
        &p99,
    );
    family(
        r,
        "usv_mission_tick_lateness_max_seconds",
        "largest tick lateness over the last 30 s",
        &max,
    );
    family(r, "usv_mission_ticks", "control ticks run", &ticks);
    family(
        r,
        "usv_mission_vessels_released",
        "boats out of the mission (someone else has them)",
        &released,
    );
}

fn store_and_ws_figures(r: &mut Registry, s: &AppState) {
    let h = s.store.health();
    gauge(
        r,
        "usv_store_ok",
        "1 while the database is written",
        if h.ok { 1.0 } else { 0.0 },
    );
    gauge(
        r,
        "usv_store_backlog_rows",
        "rows queued for the database",
        h.backlog as f64,
    );
    counter(
        r,
        "usv_store_dropped_rows",
        "rows that can never be written, dropped",
        h.dropped_rows,
    );
    counter(
        r,
        "usv_store_shed_rows",
        "high-rate rows shed while the database could not be written",
        h.shed_rows,
    );
    let ws = &s.ws;
    gauge(
        r,
        "usv_ws_clients",
        "WebSocket clients connected",
        ws.clients.load(Ordering::Relaxed) as f64,
    );
    counter(
        r,
        "usv_ws_bytes_sent",
        "bytes sent to WebSocket clients",
        ws.bytes_sent.load(Ordering::Relaxed),
    );
    counter(
        r,
        "usv_ws_messages_sent",
        "messages sent to WebSocket clients",
        ws.messages_sent.load(Ordering::Relaxed),
    );
    counter(
        r,
        "usv_ws_commands",
        "commands received over WebSockets",
        ws.commands.load(Ordering::Relaxed),
    );
    gauge(
        r,
        "usv_uptime_seconds",
        "seconds since the server started",
        s.started.elapsed().as_secs_f64(),
    );
}

/// The text of every figure now.
pub fn render(s: &AppState) -> Result<String, std::fmt::Error> {
    let mut r = Registry::default();
    link_figures(&mut r, s);
    fleet_figures(&mut r, s);
    mission_figures(&mut r, s);
    store_and_ws_figures(&mut r, s);
    let mut out = String::new();
    encode(&mut out, &r)?;
    Ok(out)
}

/// Prometheus figures (OpenMetrics text): link, fleet, missions, tick
/// lateness, store, WebSocket clients.
#[utoipa::path(get, path = "/metrics", tag = "system",
    responses((status = 200, description = "OpenMetrics text", content_type = "application/openmetrics-text", body = String)))]
async fn metrics(State(s): State<Arc<AppState>>) -> ApiResult<Response> {
    let text = render(&s).map_err(|e| ApiError::internal(e.to_string()))?;
    let ct = "application/openmetrics-text; version=1.0.0; charset=utf-8";
    Ok(([(header::CONTENT_TYPE, HeaderValue::from_static(ct))], text).into_response())
}
