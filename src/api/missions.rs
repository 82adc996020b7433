//! `/missions`: drafts (upload in our JSON, GeoJSON or a QGroundControl
//! `.plan`; replace; delete) and the lifecycle of a mission (start, pause,
//! resume, abort, a boat's rejoin).

use std::sync::Arc;
use std::time::{Duration, Instant};

use axum::Json;
use axum::extract::State;
use axum::http::StatusCode;
use serde::{Deserialize, Serialize};
use serde_json::{Value, json};
use utoipa::{IntoParams, ToSchema};
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use super::error::{ApiError, ApiResult, ErrorBody};
use super::extract::{MissionId, Q, RawBody, SysId};
use super::vessels::operator_event;
use super::{AppState, Who, heavy};
use crate::mission::events::{MissionEvent, Published};
use crate::mission::live::MissionStatus;
use crate::mission::spec::{FleetSpec, MissionSpec, UploadOptions, parse_upload};
use crate::mission::{DEFAULT_START_WAIT_S, MAX_START_WAIT_S, StartOptions, spec_of};
use crate::planner::Method;
use crate::store::MissionRow;
use crate::vocab::{Lifecycle, MissionState};

type S = State<Arc<AppState>>;

pub fn router() -> OpenApiRouter<Arc<AppState>> {
    OpenApiRouter::new()
        .routes(routes!(missions, create_mission))
        .routes(routes!(mission, update_mission, delete_mission))
        .routes(routes!(start_mission))
        .routes(routes!(pause_mission))
        .routes(routes!(resume_mission))
        .routes(routes!(abort_mission))
        .routes(routes!(rejoin_vessel))
}

/// A mission's latest run.
#[derive(Clone, Debug, Serialize, ToSchema)]
pub struct RunView {
    pub id: i64,
    pub state: MissionState,
    pub started_ms: i64,
    pub ended_ms: Option<i64>,
    pub vessels: Vec<u8>,
}

/// A mission: its row, its live status while active, and (one mission
/// asked for) its spec, outline, planner settings and latest run.
#[derive(Clone, Debug, Serialize, ToSchema)]
pub struct MissionView {
    pub id: i64,
    pub name: String,
    pub state: MissionState,
    pub error: Option<String>,
    pub created_ms: i64,
    pub updated_ms: i64,
    /// When an operator archived it (absent: not archived).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub archived_ms: Option<i64>,
    pub method: Option<Method>,
    /// Running or paused: the loop's status now.
    pub status: Option<MissionStatus>,
    /// The mission as stored (our JSON).
    #[serde(skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<Object>)]
    pub spec: Option<Value>,
    /// The final area's outline, `[lon, lat]`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub outline: Option<Vec<[f64; 2]>>,
    /// Its islands and keep-out zones, closed `[lon, lat]` rings.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub keep_out: Option<Vec<Vec<[f64; 2]>>>,
    /// The planner settings it runs with.
    #[serde(skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<Object>)]
    pub planner: Option<Value>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub run: Option<Option<RunView>>,
}

pub(crate) async fn mission_row(s: &AppState, id: i64) -> ApiResult<MissionRow> {
    s.store
        .mission(id)
        .await?
        .ok_or_else(|| ApiError::not_found(format!("mission {id} not found")))
}

/// The view of a mission; `full` adds spec, outline, planner and run.
pub(crate) async fn mission_view(
    s: &AppState,
    row: &MissionRow,
    full: bool,
) -> ApiResult<MissionView> {
    let spec: Value = serde_json::from_str(&row.spec).unwrap_or(Value::Null);
    let live = s.missions.status(row.id);
    let mut v = MissionView {
        id: row.id,
        name: row.name.clone(),
        state: live.as_ref().map_or(row.state, |l| l.state),
        error: row.error.clone(),
        created_ms: row.created_ms,
        updated_ms: row.updated_ms,
        archived_ms: row.archived_ms,
        method: spec
            .get("method")
            .and_then(|m| serde_json::from_value(m.clone()).ok()),
        status: live,
        spec: None,
        outline: None,
        keep_out: None,
        planner: None,
        run: None,
    };
    if !full {
        return Ok(v);
    }
    v.spec = Some(spec);
    // resolving a large outline is work: once per version, off the workers
    let text = row.spec.clone();
    let key = heavy::Key::of("resolved", row, 0);
    let resolved = s
        .heavy
        .run(Some(key), async { Ok(()) }, move |_| {
            Ok(spec_of(&text)
                .ok()
                .and_then(|ms| ms.resolve().ok())
                .map(|r| {
                    let keep_out = r
                        .water
                        .as_ref()
                        .map(|w| w.keep_out_outlines(&r.frame))
                        .unwrap_or_default();
                    (r.outline(), json!(r.cfg), keep_out)
                }))
        })
        .await?;
    if let Some((outline, planner, keep_out)) = resolved.as_ref() {
        v.outline = Some(outline.clone());
        v.planner = Some(planner.clone());
        v.keep_out = Some(keep_out.clone());
    }
    let run = s.store.latest_run(row.id).await?.map(|r| RunView {
        id: r.id,
        state: r.state,
        started_ms: r.started_ms,
        ended_ms: r.ended_ms,
        vessels: serde_json::from_str(&r.vessels).unwrap_or_default(),
    });
    v.run = Some(run);
    Ok(v)
}

/// Which missions a list shows.
#[derive(Deserialize, IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct ListQuery {
    /// Also the archived ones (default: left out).
    #[serde(default)]
    archived: bool,
}

/// Every mission with its state (archived ones only when asked).
#[utoipa::path(get, path = "/missions", tag = "missions", params(ListQuery),
    responses((status = 200, body = Vec<MissionView>)))]
async fn missions(State(s): S, Q(q): Q<ListQuery>) -> ApiResult<Json<Vec<MissionView>>> {
    let rows = s.store.missions().await?;
    let mut out = Vec::with_capacity(rows.len());
    for r in rows
        .iter()
        .filter(|r| q.archived || r.archived_ms.is_none())
    {
        out.push(mission_view(&s, r, false).await?);
    }
    Ok(Json(out))
}

/// Parses and validates an upload, including that listed boats are known.
async fn validated_spec(
    s: &AppState,
    bytes: axum::body::Bytes,
    q: UploadOptions,
) -> ApiResult<MissionSpec> {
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
                let e = crate::mission::spec::SpecError::new(
                    "fleet",
                    format!("vessel {id} is not known"),
                );
                return Err(e.into());
            }
        }
    }
    Ok(spec)
}

fn stored_text(spec: &MissionSpec) -> ApiResult<String> {
    serde_json::to_string(spec).map_err(|e| ApiError::internal(e.to_string()))
}

/// Create a draft from our JSON, GeoJSON or a QGroundControl .plan.
#[utoipa::path(post, path = "/missions", tag = "missions", params(UploadOptions),
    request_body(content = Object, description = "our mission JSON, a GeoJSON Feature/FeatureCollection/Polygon/MultiPolygon, a KML document (its Polygon placemarks), or a QGroundControl .plan", content_type = "application/json"),
    responses((status = 201, body = MissionView), (status = 400, body = ErrorBody),
        (status = 413, body = ErrorBody), (status = 422, body = ErrorBody)))]
async fn create_mission(
    State(s): S,
    who: Who,
    Q(opts): Q<UploadOptions>,
    RawBody(b): RawBody,
) -> ApiResult<(StatusCode, Json<MissionView>)> {
    let spec = validated_spec(&s, b, opts).await?;
    // committed with its `created` event, or an error: never a success for
    // data that is not in the database
    let row = s
        .store
        .insert_mission(&spec.name, &stored_text(&spec)?)
        .await?;
    tracing::info!(who = %who, mission = row.id, name = %spec.name, "mission created");
    s.missions
        .bus()
        .announce(Published::mission(row.id, MissionEvent::Created));
    Ok((
        StatusCode::CREATED,
        Json(mission_view(&s, &row, true).await?),
    ))
}

/// One mission: spec, state, live status, latest run.
#[utoipa::path(get, path = "/missions/{id}", tag = "missions",
    params(("id" = i64, Path, description = "mission id")),
    responses((status = 200, body = MissionView), (status = 404, body = ErrorBody)))]
async fn mission(State(s): S, MissionId(id): MissionId) -> ApiResult<Json<MissionView>> {
    let row = mission_row(&s, id).await?;
    Ok(Json(mission_view(&s, &row, true).await?))
}

/// Replace a draft's spec.
#[utoipa::path(put, path = "/missions/{id}", tag = "missions",
    params(("id" = i64, Path, description = "mission id"), UploadOptions),
    request_body(content = Object, content_type = "application/json"),
    responses((status = 200, body = MissionView), (status = 404, body = ErrorBody),
        (status = 409, body = ErrorBody), (status = 422, body = ErrorBody)))]
async fn update_mission(
    State(s): S,
    who: Who,
    MissionId(id): MissionId,
    Q(opts): Q<UploadOptions>,
    RawBody(b): RawBody,
) -> ApiResult<Json<MissionView>> {
    let row = mission_row(&s, id).await?;
    if row.state != MissionState::Draft {
        return Err(ApiError::conflict(format!(
            "mission {id} is {}, only a draft can be changed",
            row.state
        )));
    }
    let spec = validated_spec(&s, b, opts).await?;
    // refused at once while a start of it is under way (it runs the
    // version it checked, and only that)
    if !s
        .missions
        .edit_draft(id, &spec.name, &stored_text(&spec)?)
        .await?
    {
        return Err(ApiError::conflict(format!(
            "mission {id} is no longer a draft"
        )));
    }
    tracing::info!(who = %who, mission = id, "draft replaced");
    s.missions
        .bus()
        .announce(Published::mission(id, MissionEvent::Edited));
    let row = mission_row(&s, id).await?;
    Ok(Json(mission_view(&s, &row, true).await?))
}

/// Delete a draft, or an ended mission with all it recorded (runs,
/// snapshots, tracks, events).
#[utoipa::path(delete, path = "/missions/{id}", tag = "missions",
    params(("id" = i64, Path, description = "mission id")),
    responses((status = 204, description = "deleted"), (status = 404, body = ErrorBody),
        (status = 409, body = ErrorBody)))]
async fn delete_mission(State(s): S, who: Who, MissionId(id): MissionId) -> ApiResult<StatusCode> {
    let row = mission_row(&s, id).await?;
    let deleted = s.missions.delete(id, row.state).await?;
    if !deleted {
        return Err(ApiError::conflict(format!(
            "mission {id} is {}: only a draft or an ended mission can be deleted",
            row.state
        )));
    }
    tracing::info!(who = %who, mission = id, state = %row.state, "mission deleted");
    s.missions
        .bus()
        .announce(Published::mission(id, MissionEvent::Deleted));
    Ok(StatusCode::NO_CONTENT)
}

/// Takes a lifecycle action (REST and WebSocket): the same checks, events
/// and log line either way.
pub(crate) async fn lifecycle(
    s: &AppState,
    who: &Who,
    id: i64,
    action: Lifecycle,
    opts: StartOptions,
) -> ApiResult<MissionView> {
    mission_row(s, id).await?;
    tracing::info!(who = %who, mission = id, action = %action, "operator command");
    // a start or resume runs to its end in its own task: a client that
    // gives up (or the request timeout) must not leave boats half-engaged
    let m = s.missions.clone();
    let done = tokio::spawn(async move { m.act(id, action, opts).await })
        .await
        .map_err(|e| ApiError::internal(e.to_string()))?;
    if let Err(e) = done {
        tracing::info!(who = %who, mission = id, action = %action, error = %e, "operator command refused");
        return Err(e.into());
    }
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
    mission_view(s, &row, true).await
}

/// How a start goes.
#[derive(Deserialize, IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct StartQuery {
    /// Start with the boats that are ready and answer, leaving the others.
    #[serde(default)]
    partial: bool,
    /// Seconds to wait for the boats to become armable (default 45, at most 50).
    #[serde(default)]
    wait: Option<f64>,
}

pub(crate) fn start_options(partial: bool, wait: Option<f64>) -> ApiResult<StartOptions> {
    let wait_s = wait.unwrap_or(DEFAULT_START_WAIT_S);
    if !(wait_s.is_finite() && (0.0..=MAX_START_WAIT_S).contains(&wait_s)) {
        return Err(ApiError::invalid(format!(
            "wait must be 0..={MAX_START_WAIT_S} s"
        )));
    }
    Ok(StartOptions { partial, wait_s })
}

/// Start a draft: the boats GUIDED and armed, then the control loop; a
/// failed start puts every boat back as it was.
#[utoipa::path(post, path = "/missions/{id}/start", tag = "missions",
    params(("id" = i64, Path, description = "mission id"), StartQuery),
    responses((status = 200, body = MissionView), (status = 404, body = ErrorBody),
        (status = 409, body = ErrorBody), (status = 422, body = ErrorBody)))]
async fn start_mission(
    State(s): S,
    who: Who,
    MissionId(id): MissionId,
    Q(q): Q<StartQuery>,
) -> ApiResult<Json<MissionView>> {
    let opts = start_options(q.partial, q.wait)?;
    Ok(Json(lifecycle(&s, &who, id, Lifecycle::Start, opts).await?))
}

/// Pause: the boats LOITER, mission time stops.
#[utoipa::path(post, path = "/missions/{id}/pause", tag = "missions",
    params(("id" = i64, Path, description = "mission id")),
    responses((status = 200, body = MissionView), (status = 404, body = ErrorBody), (status = 409, body = ErrorBody)))]
async fn pause_mission(
    State(s): S,
    who: Who,
    MissionId(id): MissionId,
) -> ApiResult<Json<MissionView>> {
    let opts = StartOptions::default();
    Ok(Json(lifecycle(&s, &who, id, Lifecycle::Pause, opts).await?))
}

/// Resume a paused mission, or an interrupted one from its last snapshot.
#[utoipa::path(post, path = "/missions/{id}/resume", tag = "missions",
    params(("id" = i64, Path, description = "mission id")),
    responses((status = 200, body = MissionView), (status = 404, body = ErrorBody), (status = 409, body = ErrorBody)))]
async fn resume_mission(
    State(s): S,
    who: Who,
    MissionId(id): MissionId,
) -> ApiResult<Json<MissionView>> {
    let opts = StartOptions::default();
    Ok(Json(
        lifecycle(&s, &who, id, Lifecycle::Resume, opts).await?,
    ))
}

/// Abort: the boats LOITER, the run ends.
#[utoipa::path(post, path = "/missions/{id}/abort", tag = "missions",
    params(("id" = i64, Path, description = "mission id")),
    responses((status = 200, body = MissionView), (status = 404, body = ErrorBody), (status = 409, body = ErrorBody)))]
async fn abort_mission(
    State(s): S,
    who: Who,
    MissionId(id): MissionId,
) -> ApiResult<Json<MissionView>> {
    let opts = StartOptions::default();
    Ok(Json(lifecycle(&s, &who, id, Lifecycle::Abort, opts).await?))
}

/// Put a boat that left the mission (someone else changed its mode or
/// disarmed it) back in: GUIDED, armed, driven again.
#[utoipa::path(post, path = "/missions/{id}/vessels/{sysid}/rejoin", tag = "missions",
    params(("id" = i64, Path, description = "mission id"), ("sysid" = u8, Path, description = "MAVLink system id")),
    responses((status = 200, body = MissionView), (status = 404, body = ErrorBody), (status = 409, body = ErrorBody)))]
async fn rejoin_vessel(
    State(s): S,
    who: Who,
    MissionId(id): MissionId,
    SysId(sysid): SysId,
) -> ApiResult<Json<MissionView>> {
    mission_row(&s, id).await?;
    s.missions.rejoin(id, sysid).await?;
    operator_event(&s, &who, sysid, "rejoin", Some(json!({"mission": id})));
    let row = mission_row(&s, id).await?;
    Ok(Json(mission_view(&s, &row, true).await?))
}
