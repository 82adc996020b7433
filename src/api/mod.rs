//! The REST API (`/api/v1`, JSON): health, vessels and their commands,
//! missions and their lifecycle, coverage (PNG and run-length JSON),
//! tracks (GeoJSON and GPX), events, reports, and the OpenAPI document.
//!
//! Errors are `{"error": {"code", "message"}}` with 400 (malformed), 404,
//! 409 (state conflict or a boat's refusal), 413 (body too large), 422
//! (invalid values), 504 (a boat did not answer). Nothing stored changes on
//! an error.

pub mod auth;
pub mod guard;
pub mod heavy;
mod render;
mod ws;

use std::sync::Arc;
use std::time::{Duration, Instant};

use axum::body::Bytes;
use axum::extract::rejection::BytesRejection;
use axum::extract::{DefaultBodyLimit, Path, Query, State};
use axum::http::{HeaderValue, Method, StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use axum::{Json, Router};
use serde::Deserialize;
use serde_json::{Value, json};
use tower_http::compression::CompressionLayer;
use tower_http::limit::RequestBodyLimitLayer;
use tower_http::timeout::TimeoutLayer;
use tower_http::trace::TraceLayer;

use crate::geo::LatLon;
use crate::link::{CommandError, Link, rover};
use crate::mission::events::{MissionEvent, Published};
use crate::mission::live::LiveLog;
use crate::mission::snapshot::{CoverageView, live_coverage, stored_coverage};
use crate::mission::spec::{
    FleetSpec, MissionSpec, Resolved, SpecError, UploadOptions, parse_upload,
};
use crate::mission::{
    DEFAULT_START_WAIT_S, MAX_START_WAIT_S, MissionError, Missions, StartOptions, spec_of,
};
use crate::store::{MissionRow, Store, StoreError};
use crate::vocab::{Lifecycle, MissionState};

/// Largest request body accepted, bytes.
pub const MAX_BODY: usize = 1 << 20;

/// What every handler gets.
#[derive(Clone)]
pub struct AppState {
    pub link: Link,
    pub store: Store,
    pub missions: Missions,
    pub started: Instant,
    pub access: auth::Access,
    pub hosts: guard::HostPolicy,
    /// The pool of CPU-heavy request work.
    pub heavy: Arc<heavy::Heavy>,
}

/// An API error: status, a stable code and a message for people.
#[derive(Debug)]
pub struct ApiError {
    pub status: StatusCode,
    pub code: &'static str,
    pub message: String,
}

impl ApiError {
    pub fn new(status: StatusCode, code: &'static str, message: impl Into<String>) -> Self {
        ApiError {
            status,
            code,
            message: message.into(),
        }
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        (
            self.status,
            Json(json!({"error": {"code": self.code, "message": self.message}})),
        )
            .into_response()
    }
}

impl From<StoreError> for ApiError {
    fn from(e: StoreError) -> Self {
        tracing::error!(error = %e, "store");
        ApiError::new(
            StatusCode::SERVICE_UNAVAILABLE,
            "store_unavailable",
            e.to_string(),
        )
    }
}

impl From<SpecError> for ApiError {
    fn from(e: SpecError) -> Self {
        if e.syntax {
            ApiError::new(StatusCode::BAD_REQUEST, "malformed", e.to_string())
        } else {
            ApiError::new(StatusCode::UNPROCESSABLE_ENTITY, "invalid", e.to_string())
        }
    }
}

impl From<MissionError> for ApiError {
    fn from(e: MissionError) -> Self {
        match e {
            MissionError::NotFound(_) => {
                ApiError::new(StatusCode::NOT_FOUND, "not_found", e.to_string())
            }
            MissionError::Conflict(m) => ApiError::new(StatusCode::CONFLICT, "conflict", m),
            MissionError::Vessel(m) => ApiError::new(StatusCode::CONFLICT, "vessel_refused", m),
            MissionError::Invalid(s) => s.into(),
            MissionError::Store(s) => s.into(),
            MissionError::Internal(m) => {
                ApiError::new(StatusCode::INTERNAL_SERVER_ERROR, "internal", m)
            }
        }
    }
}

impl From<CommandError> for ApiError {
    fn from(e: CommandError) -> Self {
        let (status, code) = match &e {
            CommandError::UnknownVehicle(_) => (StatusCode::NOT_FOUND, "not_found"),
            CommandError::Lost(_) => (StatusCode::CONFLICT, "vessel_lost"),
            CommandError::Denied { .. } | CommandError::NotConfirmed { .. } => {
                (StatusCode::CONFLICT, "vessel_refused")
            }
            CommandError::TimedOut { .. } => (StatusCode::GATEWAY_TIMEOUT, "vessel_timeout"),
            CommandError::Send(_) => (StatusCode::BAD_GATEWAY, "send_failed"),
        };
        ApiError::new(status, code, e.to_string())
    }
}

type ApiResult<T> = Result<T, ApiError>;

fn body(b: Result<Bytes, BytesRejection>) -> ApiResult<Bytes> {
    b.map_err(|e| {
        if e.status() == StatusCode::PAYLOAD_TOO_LARGE {
            ApiError::new(
                StatusCode::PAYLOAD_TOO_LARGE,
                "too_large",
                format!("request body over {MAX_BODY} bytes"),
            )
        } else {
            ApiError::new(StatusCode::BAD_REQUEST, "malformed", e.body_text())
        }
    })
}

fn json_body<T: for<'de> Deserialize<'de>>(b: Result<Bytes, BytesRejection>) -> ApiResult<T> {
    let bytes = body(b)?;
    let v: Value = serde_json::from_slice(&bytes).map_err(|e| {
        ApiError::new(
            StatusCode::BAD_REQUEST,
            "malformed",
            format!("not JSON: {e}"),
        )
    })?;
    serde_json::from_value(v)
        .map_err(|e| ApiError::new(StatusCode::UNPROCESSABLE_ENTITY, "invalid", e.to_string()))
}

/// Every route: (method, path, summary). The OpenAPI document is made from
/// this table, and a test checks that each entry answers.
pub const ROUTES: &[(&str, &str, &str)] = &[
    (
        "GET",
        "/api/v1/health",
        "Service health: link, store, uptime",
    ),
    ("GET", "/api/v1/openapi.json", "This document"),
    (
        "GET",
        "/api/v1/vessels",
        "Every vehicle heard, with its live state",
    ),
    ("GET", "/api/v1/vessels/{sysid}", "One vehicle"),
    (
        "POST",
        "/api/v1/vessels/{sysid}/mode",
        "Set a mode: {\"mode\": \"GUIDED\"} (name or Rover number); confirmed by HEARTBEAT",
    ),
    (
        "POST",
        "/api/v1/vessels/{sysid}/arm",
        "Arm; confirmed by HEARTBEAT",
    ),
    (
        "POST",
        "/api/v1/vessels/{sysid}/disarm",
        "Disarm; confirmed by HEARTBEAT",
    ),
    (
        "POST",
        "/api/v1/vessels/{sysid}/goto",
        "Go to {\"lat\", \"lon\", \"speed_mps\"?} (DO_REPOSITION, switches to GUIDED)",
    ),
    ("GET", "/api/v1/missions", "Every mission with its state"),
    (
        "POST",
        "/api/v1/missions",
        "Create a draft from our JSON, GeoJSON or a QGroundControl .plan (query: name, method, guidance, fleet, initial_scale, growth_rate)",
    ),
    (
        "GET",
        "/api/v1/missions/{id}",
        "One mission: spec, state, live status, latest run",
    ),
    ("PUT", "/api/v1/missions/{id}", "Replace a draft's spec"),
    ("DELETE", "/api/v1/missions/{id}", "Delete a draft"),
    (
        "POST",
        "/api/v1/missions/{id}/start",
        "Start a draft: every boat GUIDED and armed, then the control loop (query: partial=true starts with the boats that answer; a failed start puts every boat back as it was)",
    ),
    (
        "POST",
        "/api/v1/missions/{id}/pause",
        "Pause: boats LOITER, mission time stops",
    ),
    (
        "POST",
        "/api/v1/missions/{id}/resume",
        "Resume a paused mission, or an interrupted one from its last snapshot",
    ),
    (
        "POST",
        "/api/v1/missions/{id}/abort",
        "Abort: boats LOITER, the run ends",
    ),
    (
        "POST",
        "/api/v1/missions/{id}/vessels/{sysid}/rejoin",
        "Put a boat that left the mission (its mode was changed by someone else, or it was disarmed) back in: GUIDED, armed, driven again",
    ),
    (
        "GET",
        "/api/v1/missions/{id}/coverage.png",
        "Coverage image, shaded by the time each cell was covered (query: scale)",
    ),
    (
        "GET",
        "/api/v1/missions/{id}/coverage",
        "Coverage as a run-length bitmap",
    ),
    (
        "GET",
        "/api/v1/missions/{id}/tracks",
        "Tracks as GeoJSON LineStrings, one per boat",
    ),
    ("GET", "/api/v1/missions/{id}/tracks.gpx", "Tracks as GPX"),
    (
        "GET",
        "/api/v1/missions/{id}/events",
        "Mission events (query: after, limit)",
    ),
    (
        "GET",
        "/api/v1/missions/{id}/report",
        "The run's report: coverage, milestones, path lengths, overlap, separation",
    ),
];

/// The OpenAPI 3.1 document of [`ROUTES`].
pub fn openapi() -> Value {
    let mut paths = serde_json::Map::new();
    for (method, path, summary) in ROUTES {
        let rel = path.trim_start_matches("/api/v1");
        let entry = paths.entry(rel.to_string()).or_insert_with(|| json!({}));
        let mut params = Vec::new();
        for name in ["sysid", "id"] {
            if rel.contains(&format!("{{{name}}}")) {
                params.push(json!({"name": name, "in": "path", "required": true, "schema": {"type": "integer"}}));
            }
        }
        let mut op = json!({
            "summary": summary,
            "parameters": params,
            "responses": {
                "200": {"description": "OK"},
                "default": {"description": "Error", "content": {"application/json": {"schema": {"$ref": "#/components/schemas/Error"}}}}
            }
        });
        if *method == "POST" || *method == "PUT" {
            op["requestBody"] = json!({"required": false, "content": {"application/json": {"schema": {"type": "object"}}}});
        }
        entry[method.to_lowercase()] = op;
    }
    json!({
        "openapi": "3.1.0",
        "info": {"title": "usv-gcs", "version": env!("CARGO_PKG_VERSION"),
                 "description": "MAVLink ground-control mission service for USV fleets"},
        "servers": [{"url": "/api/v1"}],
        "paths": paths,
        "components": {"schemas": {"Error": {"type": "object", "required": ["error"], "properties": {
            "error": {"type": "object", "required": ["code", "message"], "properties": {
                "code": {"type": "string"}, "message": {"type": "string"}}}}}}}
    })
}

/// The router with its middleware.
pub fn router(state: AppState) -> Router {
    let api = Router::new()
        .route("/health", get(health))
        .route("/openapi.json", get(|| async { Json(openapi()) }))
        .route("/vessels", get(vessels))
        .route("/vessels/{sysid}", get(vessel))
        .route("/vessels/{sysid}/mode", post(vessel_mode))
        .route("/vessels/{sysid}/arm", post(vessel_arm))
        .route("/vessels/{sysid}/disarm", post(vessel_disarm))
        .route("/vessels/{sysid}/goto", post(vessel_goto))
        .route("/missions", get(missions).post(create_mission))
        .route(
            "/missions/{id}",
            get(mission).put(update_mission).delete(delete_mission),
        )
        .route("/missions/{id}/start", post(start_mission))
        .route("/missions/{id}/pause", post(pause_mission))
        .route("/missions/{id}/resume", post(resume_mission))
        .route("/missions/{id}/abort", post(abort_mission))
        .route("/missions/{id}/vessels/{sysid}/rejoin", post(rejoin_vessel))
        .route("/missions/{id}/coverage.png", get(coverage_png))
        .route("/missions/{id}/coverage", get(coverage_rle))
        .route("/missions/{id}/tracks", get(tracks_geojson))
        .route("/missions/{id}/tracks.gpx", get(tracks_gpx))
        .route("/missions/{id}/events", get(events))
        .route("/missions/{id}/report", get(report))
        .route("/ws", get(ws::ws))
        .fallback(no_route);
    let state = Arc::new(state);
    let api = api.layer(axum::middleware::from_fn_with_state(
        state.clone(),
        auth::require,
    ));
    Router::new()
        .route(
            "/",
            get(|| async {
                static_file(
                    "text/html; charset=utf-8",
                    include_str!("../../web-ui/index.html"),
                )
            }),
        )
        .route(
            "/app.js",
            get(|| async {
                static_file(
                    "text/javascript; charset=utf-8",
                    include_str!("../../web-ui/app.js"),
                )
            }),
        )
        .route(
            "/style.css",
            get(|| async {
                static_file(
                    "text/css; charset=utf-8",
                    include_str!("../../web-ui/style.css"),
                )
            }),
        )
        .nest("/api/v1", api)
        .layer(DefaultBodyLimit::max(MAX_BODY))
        .layer(RequestBodyLimitLayer::new(MAX_BODY * 4))
        .layer(TimeoutLayer::with_status_code(
            StatusCode::GATEWAY_TIMEOUT,
            Duration::from_secs(60),
        ))
        .layer(CompressionLayer::new())
        .layer(axum::middleware::from_fn_with_state(
            state.clone(),
            guard::check,
        ))
        .layer(axum::middleware::from_fn(guard::headers))
        .layer(TraceLayer::new_for_http())
        .with_state(state)
}

type S = State<Arc<AppState>>;

/// The dashboard's files are compiled into the binary: nothing to find at run time.
fn static_file(content_type: &'static str, body: &'static str) -> Response {
    (
        [
            (header::CONTENT_TYPE, HeaderValue::from_static(content_type)),
            (header::CACHE_CONTROL, HeaderValue::from_static("no-cache")),
        ],
        body,
    )
        .into_response()
}

async fn no_route(method: Method, uri: axum::http::Uri) -> ApiError {
    ApiError::new(
        StatusCode::NOT_FOUND,
        "no_route",
        format!("no route for {method} {uri}"),
    )
}

async fn health(State(s): S) -> Json<Value> {
    let h = s.store.health();
    Json(json!({
        "status": if h.ok { "ok" } else { "degraded" },
        "version": env!("CARGO_PKG_VERSION"),
        "uptime_s": s.started.elapsed().as_secs_f64(),
        "vehicles": s.link.vehicles().len(),
        "store": h,
        "link": s.link.stats(),
    }))
}

fn sysid_of(raw: &str) -> ApiResult<u8> {
    raw.parse::<u8>().map_err(|_| {
        ApiError::new(
            StatusCode::NOT_FOUND,
            "not_found",
            format!("vessel {raw:?} is not a system id"),
        )
    })
}

async fn vessels(State(s): S) -> Json<Value> {
    Json(json!(s.link.vehicles()))
}

async fn vessel(State(s): S, Path(raw): Path<String>) -> ApiResult<Json<Value>> {
    let id = sysid_of(&raw)?;
    let v = s.link.vehicle(id).ok_or_else(|| {
        ApiError::new(
            StatusCode::NOT_FOUND,
            "not_found",
            format!("vessel {id} is not known"),
        )
    })?;
    Ok(Json(json!(v)))
}

fn known(s: &AppState, id: u8) -> ApiResult<()> {
    if s.link.vehicle(id).is_none() {
        return Err(ApiError::new(
            StatusCode::NOT_FOUND,
            "not_found",
            format!("vessel {id} is not known"),
        ));
    }
    Ok(())
}

fn operator_event(s: &AppState, sysid: u8, action: &str, detail: Option<Value>) {
    let event = MissionEvent::Operator {
        action: action.into(),
        detail,
    };
    s.missions
        .bus()
        .publish(Published::global(Some(sysid), event));
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ModeBody {
    mode: Value,
}

async fn vessel_mode(
    State(s): S,
    Path(raw): Path<String>,
    b: Result<Bytes, BytesRejection>,
) -> ApiResult<Json<Value>> {
    let m: ModeBody = json_body(b)?;
    set_mode(&s, &raw, &m.mode).await
}

/// Sets a vessel's mode from a Rover mode name or number (REST and WebSocket).
async fn set_mode(s: &AppState, raw: &str, mode: &Value) -> ApiResult<Json<Value>> {
    let id = sysid_of(raw)?;
    known(s, id)?;
    let number = match mode {
        Value::String(name) => rover::from_name(name),
        // out-of-range numbers are refused, never truncated to a valid mode
        Value::Number(n) => n
            .as_u64()
            .and_then(|n| u32::try_from(n).ok())
            .filter(|n| rover::name(*n).is_some()),
        _ => None,
    }
    .ok_or_else(|| {
        ApiError::new(
            StatusCode::UNPROCESSABLE_ENTITY,
            "invalid",
            format!("mode {mode}: not a Rover mode name or number"),
        )
    })?;
    s.link.set_mode(id, number).await?;
    operator_event(s, id, "mode", Some(json!(rover::name(number))));
    Ok(Json(json!(s.link.vehicle(id))))
}

async fn vessel_arm(State(s): S, Path(raw): Path<String>) -> ApiResult<Json<Value>> {
    set_armed(&s, &raw, true).await
}

async fn vessel_disarm(State(s): S, Path(raw): Path<String>) -> ApiResult<Json<Value>> {
    set_armed(&s, &raw, false).await
}

/// Arms or disarms a vessel (REST and WebSocket).
async fn set_armed(s: &AppState, raw: &str, arm: bool) -> ApiResult<Json<Value>> {
    let id = sysid_of(raw)?;
    known(s, id)?;
    s.link.arm(id, arm).await?;
    operator_event(s, id, if arm { "arm" } else { "disarm" }, None);
    Ok(Json(json!(s.link.vehicle(id))))
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct GotoBody {
    lat: f64,
    lon: f64,
    #[serde(default)]
    speed_mps: Option<f32>,
}

async fn vessel_goto(
    State(s): S,
    Path(raw): Path<String>,
    b: Result<Bytes, BytesRejection>,
) -> ApiResult<Json<Value>> {
    let id = sysid_of(&raw)?;
    known(&s, id)?;
    let g: GotoBody = json_body(b)?;
    let p = LatLon::new(g.lat, g.lon);
    if !p.is_valid() {
        return Err(ApiError::new(
            StatusCode::UNPROCESSABLE_ENTITY,
            "invalid",
            format!("({}, {}) is not a position", g.lat, g.lon),
        ));
    }
    let speed = g.speed_mps.unwrap_or(0.0);
    if !(speed.is_finite() && (0.0..=20.0).contains(&speed)) {
        return Err(ApiError::new(
            StatusCode::UNPROCESSABLE_ENTITY,
            "invalid",
            "speed_mps must be in [0, 20]",
        ));
    }
    s.link.reposition(id, p, speed).await?;
    let detail = json!({"lat": g.lat, "lon": g.lon, "speed_mps": speed});
    operator_event(&s, id, "goto", Some(detail));
    Ok(Json(json!(s.link.vehicle(id))))
}

fn mission_id(raw: &str) -> ApiResult<i64> {
    raw.parse::<i64>().map_err(|_| {
        ApiError::new(
            StatusCode::NOT_FOUND,
            "not_found",
            format!("mission {raw:?} is not an id"),
        )
    })
}

async fn mission_row(s: &AppState, id: i64) -> ApiResult<MissionRow> {
    s.store.mission(id).await?.ok_or_else(|| {
        ApiError::new(
            StatusCode::NOT_FOUND,
            "not_found",
            format!("mission {id} not found"),
        )
    })
}

async fn mission_json(s: &AppState, row: &MissionRow, full: bool) -> ApiResult<Value> {
    let spec: Value = serde_json::from_str(&row.spec).unwrap_or(Value::Null);
    let live = s.missions.status(row.id);
    let mut v = json!({
        "id": row.id,
        "name": row.name,
        "state": live.as_ref().map_or(row.state, |l| l.state),
        "error": row.error,
        "created_ms": row.created_ms,
        "updated_ms": row.updated_ms,
        "method": spec.get("method"),
        "status": live,
    });
    if full {
        v["spec"] = spec;
        // resolving a large outline is work: once per version, off the workers
        let text = row.spec.clone();
        let key = heavy::Key {
            what: "resolved",
            mission: row.id,
            version: row.updated_ms,
            arg: 0,
        };
        let resolved = s
            .heavy
            .run(Some(key), async { Ok(()) }, move |_| {
                Ok(spec_of(&text)
                    .ok()
                    .and_then(|ms| ms.resolve().ok())
                    .map(|r| (json!(r.outline()), json!(r.cfg))))
            })
            .await?;
        if let Some((outline, planner)) = resolved.as_ref() {
            v["outline"] = outline.clone();
            v["planner"] = planner.clone();
        }
        v["run"] = json!(s.store.latest_run(row.id).await?.map(|r| json!({
            "id": r.id, "state": r.state, "started_ms": r.started_ms, "ended_ms": r.ended_ms,
            "vessels": serde_json::from_str::<Value>(&r.vessels).unwrap_or(Value::Null)})));
    }
    Ok(v)
}

async fn missions(State(s): S) -> ApiResult<Json<Value>> {
    let rows = s.store.missions().await?;
    let mut out = Vec::with_capacity(rows.len());
    for r in &rows {
        out.push(mission_json(&s, r, false).await?);
    }
    Ok(Json(json!(out)))
}

/// Parses and validates an upload, including that listed boats are known.
async fn validated_spec(
    s: &AppState,
    b: Result<Bytes, BytesRejection>,
    q: &UploadOptions,
) -> ApiResult<MissionSpec> {
    let bytes = body(b)?;
    let q = q.clone();
    let parsed = s
        .heavy
        .run(None, async { Ok(()) }, move |_| {
            let spec = parse_upload(&bytes, &q)?;
            let resolved = spec.resolve()?;
            Ok((spec, resolved))
        })
        .await?;
    let (spec, resolved) = (parsed.0.clone(), &parsed.1);
    // the fleet it will have: the listed boats, or every boat connected now
    let boats = match &spec.fleet {
        FleetSpec::Ids(ids) => ids.len(),
        FleetSpec::All => s.link.vehicles().len().max(1),
    };
    resolved.check_tick(boats, s.missions.speedup())?;
    if let FleetSpec::Ids(ids) = &spec.fleet {
        let seen = s.store.vessels_seen().await?;
        for id in ids {
            if s.link.vehicle(*id).is_none() && !seen.iter().any(|v| v.sysid == *id as i64) {
                return Err(SpecError::new("fleet", format!("vessel {id} is not known")).into());
            }
        }
    }
    Ok(spec)
}

/// A query string, or a 422 that says what was wrong with it.
fn query<T>(q: Result<Query<T>, axum::extract::rejection::QueryRejection>) -> ApiResult<T> {
    q.map(|Query(q)| q)
        .map_err(|e| ApiError::new(StatusCode::UNPROCESSABLE_ENTITY, "invalid", e.body_text()))
}

fn query_opts(
    q: Result<Query<UploadOptions>, axum::extract::rejection::QueryRejection>,
) -> ApiResult<UploadOptions> {
    query(q)
}

async fn create_mission(
    State(s): S,
    q: Result<Query<UploadOptions>, axum::extract::rejection::QueryRejection>,
    b: Result<Bytes, BytesRejection>,
) -> ApiResult<(StatusCode, Json<Value>)> {
    let opts = query_opts(q)?;
    let spec = validated_spec(&s, b, &opts).await?;
    let text = serde_json::to_string(&spec)
        .map_err(|e| ApiError::new(StatusCode::INTERNAL_SERVER_ERROR, "internal", e.to_string()))?;
    // committed with its `created` event, or an error: never a success for
    // data that is not in the database
    let row = s.store.insert_mission(&spec.name, &text).await?;
    s.missions
        .bus()
        .announce(Published::mission(row.id, MissionEvent::Created));
    Ok((
        StatusCode::CREATED,
        Json(mission_json(&s, &row, true).await?),
    ))
}

async fn mission(State(s): S, Path(raw): Path<String>) -> ApiResult<Json<Value>> {
    let row = mission_row(&s, mission_id(&raw)?).await?;
    Ok(Json(mission_json(&s, &row, true).await?))
}

async fn update_mission(
    State(s): S,
    Path(raw): Path<String>,
    q: Result<Query<UploadOptions>, axum::extract::rejection::QueryRejection>,
    b: Result<Bytes, BytesRejection>,
) -> ApiResult<Json<Value>> {
    let id = mission_id(&raw)?;
    let row = mission_row(&s, id).await?;
    if row.state != MissionState::Draft {
        return Err(ApiError::new(
            StatusCode::CONFLICT,
            "conflict",
            format!("mission {id} is {}, only a draft can be changed", row.state),
        ));
    }
    let opts = query_opts(q)?;
    let spec = validated_spec(&s, b, &opts).await?;
    let text = serde_json::to_string(&spec)
        .map_err(|e| ApiError::new(StatusCode::INTERNAL_SERVER_ERROR, "internal", e.to_string()))?;
    if !s.store.update_draft(id, &spec.name, &text).await? {
        return Err(ApiError::new(
            StatusCode::CONFLICT,
            "conflict",
            format!("mission {id} is no longer a draft"),
        ));
    }
    s.missions
        .bus()
        .announce(Published::mission(id, MissionEvent::Edited));
    let row = mission_row(&s, id).await?;
    Ok(Json(mission_json(&s, &row, true).await?))
}

async fn delete_mission(State(s): S, Path(raw): Path<String>) -> ApiResult<StatusCode> {
    let id = mission_id(&raw)?;
    let row = mission_row(&s, id).await?;
    if row.state != MissionState::Draft || !s.store.delete_draft(id).await? {
        return Err(ApiError::new(
            StatusCode::CONFLICT,
            "conflict",
            format!("mission {id} is {}, only a draft can be deleted", row.state),
        ));
    }
    s.missions
        .bus()
        .announce(Published::mission(id, MissionEvent::Deleted));
    Ok(StatusCode::NO_CONTENT)
}

async fn lifecycle(s: &AppState, raw: &str, action: Lifecycle) -> ApiResult<Json<Value>> {
    lifecycle_with(s, raw, action, StartOptions::default()).await
}

async fn lifecycle_with(
    s: &AppState,
    raw: &str,
    action: Lifecycle,
    opts: StartOptions,
) -> ApiResult<Json<Value>> {
    let id = mission_id(raw)?;
    mission_row(s, id).await?;
    // a start or resume runs to its end in its own task: a client that
    // gives up (or the request timeout) must not leave boats half-engaged
    let m = s.missions.clone();
    tokio::spawn(async move { m.act(id, action, opts).await })
        .await
        .map_err(|e| {
            ApiError::new(StatusCode::INTERNAL_SERVER_ERROR, "internal", e.to_string())
        })??;
    let event = MissionEvent::Operator {
        action: action.to_string(),
        detail: None,
    };
    s.missions.bus().publish(Published::mission(id, event));
    // an abort ends the loop asynchronously; give it a moment to settle
    if action == Lifecycle::Abort {
        let deadline = Instant::now() + Duration::from_secs(10);
        while s.missions.is_active(id) && Instant::now() < deadline {
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    }
    let row = mission_row(s, id).await?;
    Ok(Json(mission_json(s, &row, true).await?))
}

/// A command sent over the WebSocket: the same actions, checks and events
/// as the REST calls of the same name.
#[derive(Debug, Deserialize)]
#[serde(tag = "action", rename_all = "snake_case", deny_unknown_fields)]
pub(crate) enum WsAction {
    Start {
        mission: i64,
        #[serde(default)]
        partial: bool,
        #[serde(default)]
        wait_s: Option<f64>,
    },
    Pause {
        mission: i64,
    },
    Resume {
        mission: i64,
    },
    Abort {
        mission: i64,
    },
    Arm {
        vessel: i64,
    },
    Disarm {
        vessel: i64,
    },
    Mode {
        vessel: i64,
        mode: Value,
    },
}

pub(crate) async fn ws_command(s: Arc<AppState>, a: WsAction) -> ApiResult<Value> {
    let r = match a {
        WsAction::Start {
            mission,
            partial,
            wait_s,
        } => {
            let opts = start_options(partial, wait_s)?;
            lifecycle_with(&s, &mission.to_string(), Lifecycle::Start, opts).await
        }
        WsAction::Pause { mission } => lifecycle(&s, &mission.to_string(), Lifecycle::Pause).await,
        WsAction::Resume { mission } => {
            lifecycle(&s, &mission.to_string(), Lifecycle::Resume).await
        }
        WsAction::Abort { mission } => lifecycle(&s, &mission.to_string(), Lifecycle::Abort).await,
        WsAction::Arm { vessel } => set_armed(&s, &vessel.to_string(), true).await,
        WsAction::Disarm { vessel } => set_armed(&s, &vessel.to_string(), false).await,
        WsAction::Mode { vessel, mode } => set_mode(&s, &vessel.to_string(), &mode).await,
    };
    r.map(|Json(v)| v)
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct StartQuery {
    /// Start with the boats that are ready and answer, leaving the others.
    #[serde(default)]
    partial: bool,
    /// Seconds to wait for the boats to become armable (default 45, at most 50).
    #[serde(default)]
    wait: Option<f64>,
}

fn start_options(partial: bool, wait: Option<f64>) -> ApiResult<StartOptions> {
    let wait_s = wait.unwrap_or(DEFAULT_START_WAIT_S);
    if !(wait_s.is_finite() && (0.0..=MAX_START_WAIT_S).contains(&wait_s)) {
        return Err(ApiError::new(
            StatusCode::UNPROCESSABLE_ENTITY,
            "invalid",
            format!("wait must be 0..={MAX_START_WAIT_S} s"),
        ));
    }
    Ok(StartOptions { partial, wait_s })
}

async fn start_mission(
    State(s): S,
    Path(raw): Path<String>,
    q: Result<Query<StartQuery>, axum::extract::rejection::QueryRejection>,
) -> ApiResult<Json<Value>> {
    let q = query(q)?;
    lifecycle_with(
        &s,
        &raw,
        Lifecycle::Start,
        start_options(q.partial, q.wait)?,
    )
    .await
}
async fn pause_mission(State(s): S, Path(raw): Path<String>) -> ApiResult<Json<Value>> {
    lifecycle(&s, &raw, Lifecycle::Pause).await
}
async fn resume_mission(State(s): S, Path(raw): Path<String>) -> ApiResult<Json<Value>> {
    lifecycle(&s, &raw, Lifecycle::Resume).await
}
async fn abort_mission(State(s): S, Path(raw): Path<String>) -> ApiResult<Json<Value>> {
    lifecycle(&s, &raw, Lifecycle::Abort).await
}

async fn rejoin_vessel(
    State(s): S,
    Path((raw, vessel)): Path<(String, String)>,
) -> ApiResult<Json<Value>> {
    let id = mission_id(&raw)?;
    let sysid = sysid_of(&vessel)?;
    mission_row(&s, id).await?;
    s.missions.rejoin(id, sysid).await?;
    operator_event(&s, sysid, "rejoin", Some(json!({"mission": id})));
    let row = mission_row(&s, id).await?;
    Ok(Json(mission_json(&s, &row, true).await?))
}

/// The body of a heavy answer, made once off the async workers.
type Rendered = (&'static str, Vec<u8>);

fn rendered(r: Arc<Rendered>) -> Response {
    (
        [(header::CONTENT_TYPE, HeaderValue::from_static(r.0))],
        Bytes::from(r.1.clone()),
    )
        .into_response()
}

fn json_bytes(v: &Value) -> ApiResult<Vec<u8>> {
    serde_json::to_vec(v)
        .map_err(|e| ApiError::new(StatusCode::INTERNAL_SERVER_ERROR, "internal", e.to_string()))
}

/// Where a mission's coverage comes from: the live log of its loop, or its
/// last stored snapshot.
enum CoverageSource {
    Live(f64, Arc<std::sync::RwLock<LiveLog>>),
    Stored(Option<crate::store::SnapshotRow>),
}

/// Renders a mission's coverage with `render` in the heavy pool; cached
/// while the mission is not running (`what` and `arg` name the rendering).
async fn coverage_job(
    s: &AppState,
    raw: &str,
    what: &'static str,
    arg: u32,
    render: fn(&CoverageView, &Resolved, u32) -> ApiResult<Rendered>,
) -> ApiResult<Response> {
    let id = mission_id(raw)?;
    let row = mission_row(s, id).await?;
    let live = s.missions.live_of(id);
    let key = live.is_none().then_some(heavy::Key {
        what,
        mission: id,
        version: row.updated_ms,
        arg,
    });
    let store = s.store.clone();
    let out = s
        .heavy
        .run(
            key,
            async move {
                Ok(match live {
                    Some((t, log)) => CoverageSource::Live(t, log),
                    None => CoverageSource::Stored(match store.latest_run(id).await? {
                        Some(run) => store.latest_snapshot(run.id).await?,
                        None => None,
                    }),
                })
            },
            move |src| {
                let resolved = spec_of(&row.spec)?.resolve()?;
                let view = match src {
                    CoverageSource::Live(t, log) => live_coverage(&resolved, t, &log),
                    CoverageSource::Stored(snap) => stored_coverage(&resolved, snap.as_ref())?,
                };
                render(&view, &resolved, arg)
            },
        )
        .await?;
    Ok(rendered(out))
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct PngQuery {
    scale: Option<u32>,
}

async fn coverage_png(
    State(s): S,
    Path(raw): Path<String>,
    q: Result<Query<PngQuery>, axum::extract::rejection::QueryRejection>,
) -> ApiResult<Response> {
    let scale = query(q)?.scale;
    if scale.is_some_and(|k| !(1..=16).contains(&k)) {
        return Err(ApiError::new(
            StatusCode::UNPROCESSABLE_ENTITY,
            "invalid",
            "scale must be 1..=16",
        ));
    }
    coverage_job(&s, &raw, "png", scale.unwrap_or(0), |view, _, scale| {
        let png = render::coverage_png(view, (scale > 0).then_some(scale))
            .map_err(|e| ApiError::new(StatusCode::UNPROCESSABLE_ENTITY, "too_large", e))?;
        Ok(("image/png", png))
    })
    .await
}

async fn coverage_rle(State(s): S, Path(raw): Path<String>) -> ApiResult<Response> {
    coverage_job(&s, &raw, "rle", 0, |view, resolved, _| {
        Ok((
            "application/json",
            json_bytes(&render::coverage_rle(view, resolved))?,
        ))
    })
    .await
}

/// Tracks rendered with `render` in the heavy pool; cached while the
/// mission is not running.
async fn tracks_job(
    s: &AppState,
    raw: &str,
    what: &'static str,
    render: fn(&MissionRow, &[crate::store::TrackRow]) -> ApiResult<Rendered>,
) -> ApiResult<Response> {
    let id = mission_id(raw)?;
    let row = mission_row(s, id).await?;
    let key = (!s.missions.is_active(id)).then_some(heavy::Key {
        what,
        mission: id,
        version: row.updated_ms,
        arg: 0,
    });
    let store = s.store.clone();
    let out = s
        .heavy
        .run(
            key,
            async move {
                Ok(match store.latest_run(id).await? {
                    Some(run) => store.tracks(run.id).await?,
                    None => Vec::new(),
                })
            },
            move |rows| render(&row, &rows),
        )
        .await?;
    Ok(rendered(out))
}

async fn tracks_geojson(State(s): S, Path(raw): Path<String>) -> ApiResult<Response> {
    tracks_job(&s, &raw, "geojson", |_, rows| {
        Ok((
            "application/geo+json",
            json_bytes(&render::tracks_geojson(rows))?,
        ))
    })
    .await
}

async fn tracks_gpx(State(s): S, Path(raw): Path<String>) -> ApiResult<Response> {
    tracks_job(&s, &raw, "gpx", |row, rows| {
        Ok((
            "application/gpx+xml",
            render::tracks_gpx(&row.name, rows).into_bytes(),
        ))
    })
    .await
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct EventsQuery {
    after: Option<i64>,
    limit: Option<i64>,
}

async fn events(
    State(s): S,
    Path(raw): Path<String>,
    q: Result<Query<EventsQuery>, axum::extract::rejection::QueryRejection>,
) -> ApiResult<Json<Value>> {
    let q = query(q)?;
    let id = mission_id(&raw)?;
    mission_row(&s, id).await?;
    let limit = q.limit.unwrap_or(500).clamp(1, 5000);
    Ok(Json(json!(
        s.store
            .events(Some(id), q.after.unwrap_or(0), limit)
            .await?
    )))
}

async fn report(State(s): S, Path(raw): Path<String>) -> ApiResult<Json<Value>> {
    let id = mission_id(&raw)?;
    let row = mission_row(&s, id).await?;
    if let Some(live) = s.missions.status(id) {
        return Ok(Json(json!({
            "mission_id": id, "state": live.state, "completed": false, "partial": true,
            "mission_time_s": live.mission_time, "coverage_final": live.coverage.of_final,
            "coverage_current": live.coverage.current,
            "milestones": live.milestones,
            "tick": live.tick,
        })));
    }
    let run = s.store.latest_run(id).await?.ok_or_else(|| {
        ApiError::new(
            StatusCode::CONFLICT,
            "conflict",
            format!("mission {id} is {} and has no run yet", row.state),
        )
    })?;
    match run.report {
        Some(r) => Ok(Json(serde_json::from_str(&r).unwrap_or(Value::Null))),
        None => Err(ApiError::new(
            StatusCode::CONFLICT,
            "conflict",
            format!("mission {id} is {}: the run has no report yet", row.state),
        )),
    }
}
