//! What a mission produced: coverage (PNG, run-length JSON), tracks
//! (GeoJSON, GPX), events and the run's report. The heavy renderings run
//! in the blocking pool and are cached while the mission is not running.

use std::sync::Arc;

use axum::Json;
use axum::body::Bytes;
use axum::extract::State;
use axum::http::{HeaderValue, header};
use axum::response::{IntoResponse, Response};
use serde::Deserialize;
use serde_json::{Value, json};
use utoipa::IntoParams;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use super::error::{ApiError, ApiResult, ErrorBody};
use super::extract::{MissionId, Q};
use super::missions::mission_row;
use super::{AppState, heavy, render};
use crate::mission::live::LiveLog;
use crate::mission::snapshot::{CoverageView, live_coverage, stored_coverage};
use crate::mission::spec::Resolved;
use crate::mission::spec_of;
use crate::store::{EventRow, MissionRow, SnapshotRow, TrackRow};

type S = State<Arc<AppState>>;

pub fn router() -> OpenApiRouter<Arc<AppState>> {
    OpenApiRouter::new()
        .routes(routes!(coverage_png))
        .routes(routes!(coverage_rle))
        .routes(routes!(coverage_tif))
        .routes(routes!(coverage_cells))
        .routes(routes!(tracks_geojson))
        .routes(routes!(tracks_gpx))
        .routes(routes!(events))
        .routes(routes!(report))
}

/// The body of a heavy answer, made once off the async workers.
pub(super) type Rendered = (&'static str, Vec<u8>);

pub(super) fn rendered(r: Arc<Rendered>) -> Response {
    (
        [(header::CONTENT_TYPE, HeaderValue::from_static(r.0))],
        Bytes::from(r.1.clone()),
    )
        .into_response()
}

fn json_bytes(v: &Value) -> ApiResult<Vec<u8>> {
    serde_json::to_vec(v).map_err(|e| ApiError::internal(e.to_string()))
}

/// Where a mission's coverage comes from: the live log of its loop, or its
/// last stored snapshot.
enum CoverageSource {
    Live(f64, Arc<std::sync::RwLock<LiveLog>>),
    Stored(Option<SnapshotRow>),
}

/// Renders a mission's coverage with `render` in the heavy pool; cached
/// while the mission is not running (`what` and `arg` name the rendering).
async fn coverage_job(
    s: &AppState,
    id: i64,
    what: &'static str,
    arg: u32,
    render: fn(&CoverageView, &Resolved, u32) -> ApiResult<Rendered>,
) -> ApiResult<Response> {
    let row = mission_row(s, id).await?;
    let live = s.missions.live_of(id);
    let key = live.is_none().then(|| heavy::Key::of(what, &row, arg));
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

#[derive(Deserialize, IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct PngQuery {
    /// Pixels per cell, 1–16 (default: fit about 1000 px).
    scale: Option<u32>,
}

/// Coverage image, shaded by the time each cell was covered.
#[utoipa::path(get, path = "/missions/{id}/coverage.png", tag = "results",
    params(("id" = i64, Path, description = "mission id"), PngQuery),
    responses((status = 200, description = "PNG", content_type = "image/png", body = Vec<u8>),
        (status = 404, body = ErrorBody), (status = 422, body = ErrorBody)))]
async fn coverage_png(
    State(s): S,
    MissionId(id): MissionId,
    Q(q): Q<PngQuery>,
) -> ApiResult<Response> {
    if q.scale.is_some_and(|k| !(1..=16).contains(&k)) {
        return Err(ApiError::invalid("scale must be 1..=16"));
    }
    coverage_job(&s, id, "png", q.scale.unwrap_or(0), |view, _, scale| {
        let png = render::coverage_png(view, (scale > 0).then_some(scale)).map_err(|e| {
            ApiError::new(axum::http::StatusCode::UNPROCESSABLE_ENTITY, "too_large", e)
        })?;
        Ok(("image/png", png))
    })
    .await
}

/// Coverage as a run-length bitmap.
#[utoipa::path(get, path = "/missions/{id}/coverage", tag = "results",
    params(("id" = i64, Path, description = "mission id")),
    responses((status = 200, description = "grid geometry and run lengths of covered/uncovered/outside cells", body = Object),
        (status = 404, body = ErrorBody)))]
async fn coverage_rle(State(s): S, MissionId(id): MissionId) -> ApiResult<Response> {
    coverage_job(&s, id, "rle", 0, |view, resolved, _| {
        Ok((
            "application/json",
            json_bytes(&render::coverage_rle(view, resolved))?,
        ))
    })
    .await
}

/// Coverage as a GeoTIFF in WGS 84 (EPSG:4326), one pixel a cell, the
/// colours of coverage.png: GIS software places it without help.
#[utoipa::path(get, path = "/missions/{id}/coverage.tif", tag = "results",
    params(("id" = i64, Path, description = "mission id")),
    responses((status = 200, description = "GeoTIFF", content_type = "image/tiff", body = Vec<u8>),
        (status = 404, body = ErrorBody)))]
async fn coverage_tif(State(s): S, MissionId(id): MissionId) -> ApiResult<Response> {
    coverage_job(&s, id, "tif", 0, |view, resolved, _| {
        Ok((
            "image/tiff",
            super::raster::coverage_geotiff(view, &resolved.frame),
        ))
    })
    .await
}

/// The covered cells as GeoJSON polygons (a run of cells up a grid column
/// each), with cover times and the least claim confidence.
#[utoipa::path(get, path = "/missions/{id}/coverage.geojson", tag = "results",
    params(("id" = i64, Path, description = "mission id")),
    responses((status = 200, description = "GeoJSON FeatureCollection", content_type = "application/geo+json", body = Object),
        (status = 404, body = ErrorBody), (status = 422, body = ErrorBody)))]
async fn coverage_cells(State(s): S, MissionId(id): MissionId) -> ApiResult<Response> {
    coverage_job(&s, id, "cells", 0, |view, resolved, _| {
        let v = super::raster::covered_cells_geojson(view, &resolved.frame).map_err(|e| {
            ApiError::new(axum::http::StatusCode::UNPROCESSABLE_ENTITY, "too_large", e)
        })?;
        Ok(("application/geo+json", json_bytes(&v)?))
    })
    .await
}

/// Tracks rendered with `render` in the heavy pool; cached while the
/// mission is not running.
async fn tracks_job(
    s: &AppState,
    id: i64,
    what: &'static str,
    render: fn(&MissionRow, &[TrackRow]) -> ApiResult<Rendered>,
) -> ApiResult<Response> {
    let row = mission_row(s, id).await?;
    let key = (!s.missions.is_active(id)).then(|| heavy::Key::of(what, &row, 0));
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

/// Tracks as GeoJSON LineStrings, one per boat.
#[utoipa::path(get, path = "/missions/{id}/tracks", tag = "results",
    params(("id" = i64, Path, description = "mission id")),
    responses((status = 200, description = "GeoJSON FeatureCollection", content_type = "application/geo+json", body = Object),
        (status = 404, body = ErrorBody)))]
async fn tracks_geojson(State(s): S, MissionId(id): MissionId) -> ApiResult<Response> {
    tracks_job(&s, id, "geojson", |_, rows| {
        Ok((
            "application/geo+json",
            json_bytes(&render::tracks_geojson(rows))?,
        ))
    })
    .await
}

/// Tracks as GPX.
#[utoipa::path(get, path = "/missions/{id}/tracks.gpx", tag = "results",
    params(("id" = i64, Path, description = "mission id")),
    responses((status = 200, description = "GPX 1.1", content_type = "application/gpx+xml", body = String),
        (status = 404, body = ErrorBody)))]
async fn tracks_gpx(State(s): S, MissionId(id): MissionId) -> ApiResult<Response> {
    tracks_job(&s, id, "gpx", |row, rows| {
        Ok((
            "application/gpx+xml",
            render::tracks_gpx(&row.name, rows).into_bytes(),
        ))
    })
    .await
}

#[derive(Deserialize, IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct EventsQuery {
    /// Only events with a larger id.
    after: Option<i64>,
    /// At most this many (1–5000, default 500).
    limit: Option<i64>,
}

/// Mission events, oldest first.
#[utoipa::path(get, path = "/missions/{id}/events", tag = "results",
    params(("id" = i64, Path, description = "mission id"), EventsQuery),
    responses((status = 200, body = Vec<EventRow>), (status = 404, body = ErrorBody),
        (status = 422, body = ErrorBody)))]
async fn events(
    State(s): S,
    MissionId(id): MissionId,
    Q(q): Q<EventsQuery>,
) -> ApiResult<Json<Vec<EventRow>>> {
    mission_row(&s, id).await?;
    let limit = q.limit.unwrap_or(500).clamp(1, 5000);
    let rows = s
        .store
        .events(Some(id), q.after.unwrap_or(0), limit)
        .await?;
    Ok(Json(rows))
}

/// The run's report (a `RunReport`; while the mission runs, a partial one
/// with `"partial": true`).
#[utoipa::path(get, path = "/missions/{id}/report", tag = "results",
    params(("id" = i64, Path, description = "mission id")),
    responses((status = 200, description = "the report", body = crate::mission::metrics::RunReport),
        (status = 404, body = ErrorBody), (status = 409, body = ErrorBody)))]
async fn report(State(s): S, MissionId(id): MissionId) -> ApiResult<Json<Value>> {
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
        ApiError::conflict(format!("mission {id} is {} and has no run yet", row.state))
    })?;
    match run.report {
        Some(r) => Ok(Json(serde_json::from_str(&r).unwrap_or(Value::Null))),
        None => Err(ApiError::conflict(format!(
            "mission {id} is {}: the run has no report yet",
            row.state
        ))),
    }
}
