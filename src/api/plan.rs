//! Planning before a start: the rehearsal estimate of a draft.

use std::sync::Arc;

use axum::Json;
use axum::extract::State;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use super::AppState;
use super::error::{ApiError, ApiResult, ErrorBody};
use super::extract::MissionId;
use super::missions::mission_row;
use crate::mission::spec_of;
use crate::simulate::estimate::{Estimate, estimate};
use crate::vocab::MissionState;

type S = State<Arc<AppState>>;

pub fn router() -> OpenApiRouter<Arc<AppState>> {
    OpenApiRouter::new().routes(routes!(estimate_mission))
}

/// Rehearse a draft from where its boats are now: the same planner run
/// headless a few times, with the expected time to 99 %, each boat's path
/// and the coverage curve, the lawnmower's beside it; refused (409) as a
/// start would be when a boat is too far from the area, and while the
/// mission's last rehearsal is still being computed. Bounded by 30 s of
/// computing: what was done by then is the answer, saying how far it got.
#[utoipa::path(post, path = "/missions/{id}/estimate", tag = "missions",
    params(("id" = i64, Path, description = "mission id")),
    responses((status = 200, body = Estimate), (status = 404, body = ErrorBody),
        (status = 409, body = ErrorBody)))]
async fn estimate_mission(State(s): S, MissionId(id): MissionId) -> ApiResult<Json<Estimate>> {
    let row = mission_row(&s, id).await?;
    if row.state != MissionState::Draft {
        return Err(ApiError::conflict(format!(
            "mission {id} is {}: only a draft is rehearsed",
            row.state
        )));
    }
    let spec = spec_of(&row.spec)?;
    let boats = s.missions.start_positions(&spec)?;
    // one at a time per mission; the work stops when the request goes away
    // (the client left, or the request timed out)
    let _sole = s.heavy.sole("rehearsal", id)?;
    let stop = tokio_util::sync::CancellationToken::new();
    let _stop_when_gone = stop.clone().drop_guard();
    // resolved on the heavy pool's thread, never on a request worker
    let out = s
        .heavy
        .run(None, async { Ok(()) }, move |()| {
            let resolved = spec.resolve()?;
            Ok(estimate(&resolved, &boats, stop)?)
        })
        .await?;
    Ok(Json((*out).clone()))
}
