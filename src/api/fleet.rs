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
use super::vessels::{operator_event, take_out};
use super::{AppState, Who};
use crate::link::{LinkStatus, rover};

type S = State<Arc<AppState>>;

pub fn router() -> OpenApiRouter<Arc<AppState>> {
    OpenApiRouter::new()
        .routes(routes!(stop_all))
        .routes(routes!(rtl_all))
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

/// Stop all: pause every running mission, then HOLD every boat heard. The
/// boats stay in their missions: a resume engages them again.
#[utoipa::path(post, path = "/fleet/stop", tag = "vessels",
    responses((status = 200, body = FleetOutcome), (status = 409, body = ErrorBody)))]
async fn stop_all(State(s): S, who: Who) -> ApiResult<Json<FleetOutcome>> {
    let paused = pause_running(&s).await;
    let (done, failed) = every_boat(&s, rover::HOLD).await;
    tracing::warn!(who = %who, ?paused, ?done, "stop all");
    for &id in &done {
        operator_event(&s, &who, id, "stop_all", Some(json!({"paused": paused})));
    }
    Ok(Json(FleetOutcome {
        paused,
        done,
        failed,
    }))
}

/// RTL all: pause every running mission, take every boat out of it and
/// send it home (RTL); each comes back to its mission only by a rejoin.
#[utoipa::path(post, path = "/fleet/rtl", tag = "vessels",
    responses((status = 200, body = FleetOutcome), (status = 409, body = ErrorBody)))]
async fn rtl_all(State(s): S, who: Who) -> ApiResult<Json<FleetOutcome>> {
    let paused = pause_running(&s).await;
    for v in s.link.vehicles() {
        take_out(&s, &who, v.system_id, "operator: RTL all").await?;
    }
    let (done, failed) = every_boat(&s, rover::RTL).await;
    tracing::warn!(who = %who, ?paused, ?done, "RTL all");
    for &id in &done {
        operator_event(&s, &who, id, "rtl_all", None);
    }
    Ok(Json(FleetOutcome {
        paused,
        done,
        failed,
    }))
}

async fn pause_running(s: &AppState) -> Vec<i64> {
    let mut paused = Vec::new();
    for id in s.missions.running() {
        // a mission that ended meanwhile is simply not paused
        if s.missions.pause(id).await.is_ok() {
            paused.push(id);
        }
    }
    paused
}

/// Sets `mode` on every boat heard, all at once (each waits for its own
/// HEARTBEAT); a lost boat is reported, not waited for.
async fn every_boat(s: &AppState, mode: u32) -> (Vec<u8>, Vec<Refused>) {
    let boats = s.link.vehicles();
    let tries = boats
        .iter()
        .filter(|v| v.link != LinkStatus::Lost)
        .map(|v| {
            let link = s.link.clone();
            let id = v.system_id;
            async move { (id, link.set_mode(id, mode).await) }
        });
    let results = futures_util::future::join_all(tries).await;
    let mut done = Vec::new();
    let mut failed: Vec<Refused> = boats
        .iter()
        .filter(|v| v.link == LinkStatus::Lost)
        .map(|v| Refused {
            sysid: v.system_id,
            error: "link lost".into(),
        })
        .collect();
    for (id, r) in results {
        match r {
            Ok(()) => done.push(id),
            Err(e) => failed.push(Refused {
                sysid: id,
                error: e.to_string(),
            }),
        }
    }
    done.sort_unstable();
    failed.sort_by_key(|r| r.sysid);
    (done, failed)
}
