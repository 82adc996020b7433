//! Finished missions: archived or restored, and replayed (the area, the
//! cells with the time each was covered, the boats' tracks), so that the
//! console can show any past mission again with a time slider.

use std::sync::Arc;

use axum::Json;
use axum::extract::State;
use axum::response::Response;
use serde_json::json;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use super::error::{ApiError, ApiResult, ErrorBody};
use super::extract::MissionId;
use super::missions::{MissionView, mission_row, mission_view};
use super::{AppState, Who, heavy};
use crate::mission::live::LiveMeta;
use crate::mission::snapshot::stored_coverage;
use crate::mission::spec_of;
use crate::store::TrackRow;

type S = State<Arc<AppState>>;

/// Most covered cells a replay carries (beyond: the GeoTIFF).
pub const MAX_REPLAY_CELLS: usize = 1_000_000;
/// Most track points a replay carries per boat (evenly thinned beyond).
pub const MAX_TRACK_POINTS: usize = 5_000;

pub fn router() -> OpenApiRouter<Arc<AppState>> {
    OpenApiRouter::new()
        .routes(routes!(archive))
        .routes(routes!(unarchive))
        .routes(routes!(replay))
}

async fn set_archived(s: &AppState, who: &Who, id: i64, on: bool) -> ApiResult<Json<MissionView>> {
    let row = mission_row(s, id).await?;
    if !s.store.archive(id, on).await? {
        return Err(ApiError::conflict(format!(
            "mission {id} is {}: only an ended mission is archived",
            row.state
        )));
    }
    tracing::info!(who = %who, mission = id, archived = on, "mission archive");
    let row = mission_row(s, id).await?;
    Ok(Json(mission_view(s, &row, false).await?))
}

/// Archive an ended mission: kept with all it recorded, left out of the
/// default list (`GET /missions?archived=true` shows it).
#[utoipa::path(post, path = "/missions/{id}/archive", tag = "missions",
    params(("id" = i64, Path, description = "mission id")),
    responses((status = 200, body = MissionView), (status = 404, body = ErrorBody), (status = 409, body = ErrorBody)))]
async fn archive(State(s): S, who: Who, MissionId(id): MissionId) -> ApiResult<Json<MissionView>> {
    set_archived(&s, &who, id, true).await
}

/// Restore an archived mission to the list.
#[utoipa::path(post, path = "/missions/{id}/unarchive", tag = "missions",
    params(("id" = i64, Path, description = "mission id")),
    responses((status = 200, body = MissionView), (status = 404, body = ErrorBody), (status = 409, body = ErrorBody)))]
async fn unarchive(
    State(s): S,
    who: Who,
    MissionId(id): MissionId,
) -> ApiResult<Json<MissionView>> {
    set_archived(&s, &who, id, false).await
}

/// A mission to replay: its area as the live view has it (`meta`), its
/// covered cells in the order they were covered with their cover times
/// and claim confidence, and each boat's track (mission time, lat, lon,
/// heading), from its last run's stored snapshot and track points.
#[utoipa::path(get, path = "/missions/{id}/replay", tag = "results",
    params(("id" = i64, Path, description = "mission id")),
    responses((status = 200, description = "meta, cells, times, conf, tracks", body = Object),
        (status = 404, body = ErrorBody), (status = 422, body = ErrorBody)))]
async fn replay(State(s): S, MissionId(id): MissionId) -> ApiResult<Response> {
    let row = mission_row(&s, id).await?;
    let key = (!s.missions.is_active(id)).then(|| heavy::Key::of("replay", &row, 0));
    let store = s.store.clone();
    let out = s
        .heavy
        .run(
            key,
            async move {
                let Some(run) = store.latest_run(id).await? else {
                    return Ok((None, Vec::new()));
                };
                Ok((store.latest_snapshot(run.id).await?, store.tracks(run.id).await?))
            },
            move |(snap, tracks)| {
                let resolved = spec_of(&row.spec)?.resolve()?;
                let view = stored_coverage(&resolved, snap.as_ref())?;
                let mut order: Vec<u32> = (0..view.cover_time.len() as u32)
                    .filter(|&i| view.cover_time[i as usize].is_finite())
                    .collect();
                if order.len() > MAX_REPLAY_CELLS {
                    return Err(ApiError::new(
                        axum::http::StatusCode::UNPROCESSABLE_ENTITY,
                        "too_large",
                        format!("{} covered cells are over the {MAX_REPLAY_CELLS} a replay carries: download coverage.tif", order.len()),
                    ));
                }
                order.sort_by(|&a, &b| {
                    view.cover_time[a as usize].total_cmp(&view.cover_time[b as usize])
                });
                let times: Vec<f32> = order.iter().map(|&i| view.cover_time[i as usize]).collect();
                let conf: Vec<f32> = order.iter().map(|&i| view.confidence[i as usize]).collect();
                let body = json!({
                    "meta": LiveMeta::of(id, &resolved, view.geom),
                    "state": row.state,
                    "mission_time": view.mission_time,
                    "active_cells": view.active.count_ones(),
                    "cells": order,
                    "times": times,
                    "conf": conf,
                    "tracks": tracks_by_boat(&tracks),
                });
                let bytes =
                    serde_json::to_vec(&body).map_err(|e| ApiError::internal(e.to_string()))?;
                Ok(("application/json", bytes))
            },
        )
        .await?;
    Ok(super::results::rendered(out))
}

/// Each boat's track as columns, thinned evenly to [`MAX_TRACK_POINTS`].
fn tracks_by_boat(rows: &[TrackRow]) -> Vec<serde_json::Value> {
    let mut out = Vec::new();
    let mut i = 0;
    while i < rows.len() {
        let sysid = rows[i].sysid;
        let end = rows[i..]
            .iter()
            .position(|r| r.sysid != sysid)
            .map_or(rows.len(), |k| i + k);
        let boat = &rows[i..end];
        let step = boat.len().div_ceil(MAX_TRACK_POINTS).max(1);
        let kept: Vec<&TrackRow> = boat.iter().step_by(step).collect();
        let r7 = |x: f64| (x * 1e7).round() / 1e7;
        out.push(json!({
            "sysid": sysid,
            "t": kept.iter().map(|r| (r.mission_time * 10.0).round() / 10.0).collect::<Vec<_>>(),
            "lat": kept.iter().map(|r| r7(r.lat)).collect::<Vec<_>>(),
            "lon": kept.iter().map(|r| r7(r.lon)).collect::<Vec<_>>(),
            "hdg": kept.iter().map(|r| r.heading_deg.map(|h| h.round())).collect::<Vec<_>>(),
        }));
        i = end;
    }
    out
}
