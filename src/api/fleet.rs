//! `/fleet`: commands to every boat at once, reachable in one click from
//! the console. "Stop all" pauses every running mission and holds every
//! boat where it is (a resume drives them on); "RTL all" takes every boat
//! out of its mission and sends it home.

use std::sync::Arc;

use axum::Json;
use axum::extract::State;
use serde::Serialize;
use serde_json::json;
use utoipa::ToSchema;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use super::error::{ApiResult, ErrorBody};
use super::extract::ObligationId;
use super::vessels::operator_event;
use super::{AppState, Who};
use crate::link::rover;
use crate::store::ObligationRow;

type S = State<Arc<AppState>>;

pub fn router() -> OpenApiRouter<Arc<AppState>> {
    OpenApiRouter::new()
        .routes(routes!(stop_all))
        .routes(routes!(rtl_all))
        .routes(routes!(obligations))
        .routes(routes!(waive))
}

/// One boat the command could not reach, and why.
#[derive(Serialize, ToSchema)]
pub struct Refused {
    pub sysid: u8,
    pub error: String,
}

/// What a fleet command did.
#[derive(Serialize, ToSchema)]
pub struct FleetOutcome {
    /// Missions paused by it.
    pub paused: Vec<i64>,
    /// Boats that confirmed the mode.
    pub done: Vec<u8>,
    /// Boats that did not (lost, refused, no answer).
    pub failed: Vec<Refused>,
}

/// Stop all: every boat heard is sent HOLD at once and every mission loop
/// stops sending before anything else is done (no mission loop, request,
/// heavy job or store write is waited on: the answer comes within 2 s);
/// then the running missions are paused. The boats stay in their missions:
/// a resume engages them again.
#[utoipa::path(post, path = "/fleet/stop", tag = "vessels",
    responses((status = 200, body = FleetOutcome), (status = 409, body = ErrorBody)))]
async fn stop_all(State(s): S, who: Who) -> ApiResult<Json<FleetOutcome>> {
    let out = s.missions.stop_all(rover::HOLD, None).await;
    tracing::warn!(who = %who, paused = ?out.paused, done = ?out.done, "stop all");
    for &id in &out.done {
        let detail = Some(json!({"paused": out.paused}));
        operator_event(&s, &who, id, "stop_all", detail);
    }
    Ok(Json(outcome(out)))
}

/// RTL all: as stop all, with RTL; every boat is taken out of its mission
/// and comes back to it only by a rejoin.
#[utoipa::path(post, path = "/fleet/rtl", tag = "vessels",
    responses((status = 200, body = FleetOutcome), (status = 409, body = ErrorBody)))]
async fn rtl_all(State(s): S, who: Who) -> ApiResult<Json<FleetOutcome>> {
    let out = s
        .missions
        .stop_all(rover::RTL, Some("operator: RTL all"))
        .await;
    tracing::warn!(who = %who, paused = ?out.paused, done = ?out.done, "RTL all");
    for &id in &out.done {
        operator_event(&s, &who, id, "rtl_all", None);
    }
    Ok(Json(outcome(out)))
}

fn outcome(out: crate::mission::manager::FleetStop) -> FleetOutcome {
    FleetOutcome {
        paused: out.paused,
        done: out.done,
        failed: out
            .failed
            .into_iter()
            .map(|(sysid, error)| Refused { sysid, error })
            .collect(),
    }
}

/// What runs still owe boats (their own geofence back, after a mission set
/// ours and could not put theirs back): tried again whenever the boat is
/// heard and in no mission; a mission that owes one cannot be deleted.
#[utoipa::path(get, path = "/obligations", tag = "vessels",
    responses((status = 200, body = Vec<ObligationRow>)))]
async fn obligations(State(s): S) -> ApiResult<Json<Vec<ObligationRow>>> {
    Ok(Json(s.missions.obligations().await?))
}

/// Give up an obligation: we will not put that boat's own fence back (the
/// operator has seen to it); its mission can be deleted then.
#[utoipa::path(post, path = "/obligations/{id}/waive", tag = "vessels",
    params(("id" = i64, Path, description = "obligation id")),
    responses((status = 200, body = ObligationRow), (status = 409, body = ErrorBody)))]
async fn waive(
    State(s): S,
    who: Who,
    ObligationId(id): ObligationId,
) -> ApiResult<Json<ObligationRow>> {
    let o = s.missions.waive(id, &who.to_string()).await?;
    Ok(Json(o))
}
