//! `/vessels`: every vehicle heard, and the operator's commands to one
//! (mode, arm, disarm, go to). Each command is confirmed by the boat,
//! recorded as an operator event and logged with who sent it.

use std::sync::Arc;

use axum::Json;
use axum::extract::State;
use serde::Deserialize;
use serde_json::{Value, json};
use utoipa::ToSchema;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use super::error::{ApiError, ApiResult, ErrorBody};
use super::extract::{JsonBody, RawBody, SysId, parse_json};
use super::{AppState, Who};
use crate::geo::LatLon;
use crate::link::{VehicleState, rover};
use crate::mission::events::{MissionEvent, Published};

type S = State<Arc<AppState>>;

/// The farthest a go-to may send a boat from where it is, m.
pub const MAX_GOTO_M: f64 = 2_000.0;

pub fn router() -> OpenApiRouter<Arc<AppState>> {
    OpenApiRouter::new()
        .routes(routes!(vessels))
        .routes(routes!(vessel))
        .routes(routes!(vessel_mode))
        .routes(routes!(vessel_arm))
        .routes(routes!(vessel_disarm))
        .routes(routes!(vessel_goto))
}

/// Every vehicle heard, with its live state.
#[utoipa::path(get, path = "/vessels", tag = "vessels",
    responses((status = 200, body = Vec<VehicleState>)))]
async fn vessels(State(s): S) -> Json<Vec<VehicleState>> {
    Json(s.link.vehicles())
}

/// One vehicle.
#[utoipa::path(get, path = "/vessels/{sysid}", tag = "vessels",
    params(("sysid" = u8, Path, description = "MAVLink system id")),
    responses((status = 200, body = VehicleState), (status = 404, body = ErrorBody)))]
async fn vessel(State(s): S, SysId(id): SysId) -> ApiResult<Json<VehicleState>> {
    Ok(Json(known(&s, id)?))
}

fn known(s: &AppState, id: u8) -> ApiResult<VehicleState> {
    s.link
        .vehicle(id)
        .ok_or_else(|| ApiError::not_found(format!("vessel {id} is not known")))
}

/// Records an operator's command to a boat and logs who gave it.
pub(crate) fn operator_event(
    s: &AppState,
    who: &Who,
    sysid: u8,
    action: &str,
    detail: Option<Value>,
) {
    tracing::info!(who = %who, sysid, action, detail = ?detail, "operator command");
    let event = MissionEvent::Operator {
        action: action.into(),
        detail,
    };
    s.missions
        .bus()
        .publish(Published::global(Some(sysid), event));
}

/// An operator's `command` that the boat's running mission would undo:
/// the boat leaves the mission first (an event says which); if the command
/// fails, it goes back in and the error is the answer (nothing changed).
pub(crate) async fn outside<T, E: Into<ApiError>>(
    s: &AppState,
    who: &Who,
    id: u8,
    why: &str,
    command: impl std::future::Future<Output = Result<T, E>>,
) -> ApiResult<T> {
    let (left, out) = s.missions.outside(id, why, command).await?;
    if let Some(l) = left.filter(|l| l.now) {
        let mission = l.mission;
        match &out {
            Ok(_) => {
                tracing::info!(who = %who, sysid = id, mission, reason = why, "boat taken out of its mission")
            }
            Err(_) => {
                tracing::info!(who = %who, sysid = id, mission, reason = why, "the command failed: boat put back in its mission")
            }
        }
    }
    out.map_err(Into::into)
}

/// A mode: a Rover mode name ("GUIDED") or number (15).
#[derive(Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct ModeBody {
    #[schema(value_type = Object, example = "GUIDED")]
    pub mode: Value,
}

/// Set a mode (name or Rover number); confirmed by the boat's HEARTBEAT.
#[utoipa::path(post, path = "/vessels/{sysid}/mode", tag = "vessels",
    params(("sysid" = u8, Path, description = "MAVLink system id")),
    request_body = ModeBody,
    responses((status = 200, body = VehicleState), (status = 404, body = ErrorBody),
        (status = 409, body = ErrorBody), (status = 422, body = ErrorBody), (status = 504, body = ErrorBody)))]
async fn vessel_mode(
    State(s): S,
    who: Who,
    SysId(id): SysId,
    JsonBody(m): JsonBody<ModeBody>,
) -> ApiResult<Json<VehicleState>> {
    set_mode(&s, &who, id, &m.mode).await
}

/// Sets a vessel's mode from a Rover mode name or number (REST and WebSocket).
pub(crate) async fn set_mode(
    s: &AppState,
    who: &Who,
    id: u8,
    mode: &Value,
) -> ApiResult<Json<VehicleState>> {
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
    .ok_or_else(|| ApiError::invalid(format!("mode {mode}: not a Rover mode name or number")))?;
    // a boat an operator sends elsewhere leaves its mission first: the
    // mission must not take it back (GUIDED is the mission's own mode)
    if number != rover::GUIDED {
        let label = rover::name(number).unwrap_or("another mode");
        let why = format!("operator: {label}");
        outside(s, who, id, &why, s.link.set_mode(id, number)).await?;
    } else {
        s.link.set_mode(id, number).await?;
    }
    operator_event(s, who, id, "mode", Some(json!(rover::name(number))));
    Ok(Json(known(s, id)?))
}

/// Arm; confirmed by the boat's HEARTBEAT.
#[utoipa::path(post, path = "/vessels/{sysid}/arm", tag = "vessels",
    params(("sysid" = u8, Path, description = "MAVLink system id")),
    responses((status = 200, body = VehicleState), (status = 404, body = ErrorBody),
        (status = 409, body = ErrorBody), (status = 504, body = ErrorBody)))]
async fn vessel_arm(State(s): S, who: Who, SysId(id): SysId) -> ApiResult<Json<VehicleState>> {
    set_armed(&s, &who, id, true).await
}

/// Disarm; confirmed by the boat's HEARTBEAT.
#[utoipa::path(post, path = "/vessels/{sysid}/disarm", tag = "vessels",
    params(("sysid" = u8, Path, description = "MAVLink system id")),
    responses((status = 200, body = VehicleState), (status = 404, body = ErrorBody),
        (status = 409, body = ErrorBody), (status = 504, body = ErrorBody)))]
async fn vessel_disarm(State(s): S, who: Who, SysId(id): SysId) -> ApiResult<Json<VehicleState>> {
    set_armed(&s, &who, id, false).await
}

/// Arms or disarms a vessel (REST and WebSocket).
pub(crate) async fn set_armed(
    s: &AppState,
    who: &Who,
    id: u8,
    arm: bool,
) -> ApiResult<Json<VehicleState>> {
    known(s, id)?;
    if arm {
        s.link.arm(id, true).await?;
    } else {
        outside(s, who, id, "operator: disarm", s.link.arm(id, false)).await?;
    }
    operator_event(s, who, id, if arm { "arm" } else { "disarm" }, None);
    Ok(Json(known(s, id)?))
}

/// Where to go.
#[derive(Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct GotoBody {
    pub lat: f64,
    pub lon: f64,
    /// 0–20 m/s; absent or 0: the boat's own cruise speed.
    #[serde(default)]
    pub speed_mps: Option<f32>,
}

/// Go to a point (DO_REPOSITION; the boat switches to GUIDED).
#[utoipa::path(post, path = "/vessels/{sysid}/goto", tag = "vessels",
    params(("sysid" = u8, Path, description = "MAVLink system id")),
    request_body = GotoBody,
    responses((status = 200, body = VehicleState), (status = 404, body = ErrorBody),
        (status = 409, body = ErrorBody), (status = 422, body = ErrorBody), (status = 504, body = ErrorBody)))]
async fn vessel_goto(
    State(s): S,
    who: Who,
    SysId(id): SysId,
    RawBody(b): RawBody,
) -> ApiResult<Json<VehicleState>> {
    let here = known(&s, id)?.position;
    let g: GotoBody = parse_json(&b)?;
    let p = LatLon::new(g.lat, g.lon);
    if !p.is_valid() {
        return Err(ApiError::invalid(format!(
            "({}, {}) is not a position",
            g.lat, g.lon
        )));
    }
    if let Some(here) = here {
        let (e, n) = crate::geo::LocalFrame::new(here).to_local(p);
        let d = e.hypot(n);
        if d > MAX_GOTO_M {
            return Err(ApiError::invalid(format!(
                "({}, {}) is {:.1} km from vessel {id}; a go-to goes at most {:.1} km",
                g.lat,
                g.lon,
                d / 1000.0,
                MAX_GOTO_M / 1000.0
            )));
        }
    }
    if let Some(why) = s.missions.water_refusal(id, p) {
        return Err(ApiError::invalid(why));
    }
    let speed = g.speed_mps.unwrap_or(0.0);
    if !(speed.is_finite() && (0.0..=20.0).contains(&speed)) {
        return Err(ApiError::invalid("speed_mps must be in [0, 20]"));
    }
    let go = s.link.reposition(id, p, speed);
    outside(&s, &who, id, "operator: go-to", go).await?;
    let detail = json!({"lat": g.lat, "lon": g.lon, "speed_mps": speed});
    operator_event(&s, &who, id, "goto", Some(detail));
    Ok(Json(known(&s, id)?))
}
