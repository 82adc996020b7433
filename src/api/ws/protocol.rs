//! The WebSocket protocol's messages as types: what the server sends
//! (snapshot, tick, event, reply) and what a client may send (command,
//! auth). The OpenAPI document's `ws` schemas are made from them.

use serde::{Deserialize, Serialize};
use serde_json::Value;
use utoipa::ToSchema;

use crate::api::error::ErrorDetail;
use crate::link::{LinkEvent, LinkStatus, VehicleState};
use crate::mission::events::Published;
use crate::mission::live::{LiveMeta, MissionStatus};
use crate::mission::metrics::Milestones;
use crate::planner::Method;
use crate::store::{EventRow, StoreHealth};
use crate::vocab::MissionState;

/// Everything the server sends, tagged by `type`.
#[derive(Debug, Serialize, ToSchema)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum ServerMessage {
    /// On connect: everything a dashboard needs to draw.
    Snapshot(Snapshot),
    /// At 10 Hz: the fleet, each active mission's status and new cells.
    Tick(Tick),
    /// As it happens.
    Event(EventFrame),
    /// The answer to a command or an auth.
    Reply(Reply),
}

pub fn round(x: f64, digits: i32) -> f64 {
    let k = 10f64.powi(digits);
    (x * k).round() / k
}

/// One vehicle, as small as a tick can carry it (7 decimals of a degree ≈ 1 cm).
#[derive(Debug, Serialize, ToSchema)]
pub struct CompactVessel {
    pub id: u8,
    pub mode: String,
    pub armed: bool,
    pub link: LinkStatus,
    /// Seconds since its last HEARTBEAT.
    pub age: f64,
    pub lat: Option<f64>,
    pub lon: Option<f64>,
    pub hdg: Option<f64>,
    pub spd: Option<f64>,
    pub bat: Option<i8>,
    pub volt: Option<f64>,
    pub fix: Option<u8>,
    pub sats: Option<u8>,
    /// The receiver's horizontal accuracy, per-axis 1σ, m (absent: it does
    /// not say; the planner then assumes `default_accuracy_m`).
    pub acc: Option<f64>,
    /// Pre-arm checks passing (absent: the autopilot does not say).
    pub ready: Option<bool>,
    pub why: String,
    pub stale: bool,
}

impl CompactVessel {
    pub fn of(v: &VehicleState) -> Self {
        CompactVessel {
            id: v.system_id,
            mode: v.mode_name.clone().unwrap_or_else(|| v.mode.to_string()),
            armed: v.armed,
            link: v.link,
            age: round(v.heartbeat_age_s, 1),
            lat: v.position.map(|p| round(p.lat, 7)),
            lon: v.position.map(|p| round(p.lon, 7)),
            hdg: v.heading_deg.map(f64::round),
            spd: v.groundspeed_mps.map(|s| round(s, 1)),
            bat: v.battery_remaining_pct,
            volt: v.battery_voltage_v.map(|x| round(x, 1)),
            fix: v.gps_fix,
            sats: v.satellites,
            acc: v.accuracy_m.map(|a| round(a, 2)),
            ready: v.readiness.armable,
            why: v.readiness.why_not(),
            stale: v.stale,
        }
    }
}

#[derive(Debug, Serialize, ToSchema)]
pub struct CompactCoverage {
    pub of_final: f64,
    pub current: f64,
}

#[derive(Debug, Serialize, ToSchema)]
pub struct CompactPoint {
    pub lat: f64,
    pub lon: f64,
}

#[derive(Debug, Serialize, ToSchema)]
pub struct CompactVesselStatus {
    pub sysid: u8,
    pub holding: bool,
    pub released: Option<String>,
    pub target: Option<CompactPoint>,
}

#[derive(Debug, Serialize, ToSchema)]
pub struct CompactTick {
    pub late_p99_ms: f64,
}

/// A mission's status for a tick: what the dashboard draws, rounded.
#[derive(Debug, Serialize, ToSchema)]
pub struct CompactStatus {
    pub state: MissionState,
    pub mission_time: f64,
    pub coverage: CompactCoverage,
    pub milestones: Milestones,
    pub vessels: Vec<CompactVesselStatus>,
    /// Bounding box of the current area, local m: [x0, y0, x1, y1].
    pub area_now_m: [f64; 4],
    pub tick: CompactTick,
    pub store_ok: bool,
    pub error: Option<String>,
}

impl CompactStatus {
    pub fn of(s: &MissionStatus) -> Self {
        let r1 = |t: Option<f64>| t.map(|t| round(t, 1));
        CompactStatus {
            state: s.state,
            mission_time: round(s.mission_time, 1),
            coverage: CompactCoverage {
                of_final: round(s.coverage.of_final, 4),
                current: round(s.coverage.current, 4),
            },
            milestones: Milestones::from_array(s.milestones.as_array().map(r1)),
            vessels: s
                .vessels
                .iter()
                .map(|v| CompactVesselStatus {
                    sysid: v.sysid,
                    holding: v.holding,
                    released: v.released.clone(),
                    target: v.target.map(|t| CompactPoint {
                        lat: round(t.lat, 7),
                        lon: round(t.lon, 7),
                    }),
                })
                .collect(),
            area_now_m: s.area_now_m,
            tick: CompactTick {
                late_p99_ms: round(s.tick.late_p99_ms, 1),
            },
            store_ok: s.store_ok,
            error: s.error.clone(),
        }
    }
}

/// A mission in the list.
#[derive(Debug, Serialize, ToSchema)]
pub struct MissionBrief {
    pub id: i64,
    pub name: String,
    pub state: MissionState,
    pub error: Option<String>,
    pub method: Option<Method>,
    /// When an operator archived it (absent: not archived).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub archived_ms: Option<i64>,
}

/// The mission list, or why it could not be read.
#[derive(Debug, Serialize, ToSchema)]
#[serde(untagged)]
pub enum MissionList {
    Missions(Vec<MissionBrief>),
    Unavailable { error: String },
}

/// An active mission in the snapshot: its fixed facts, full status and
/// every cell covered so far (cover times to 0.1 s).
#[derive(Debug, Serialize, ToSchema)]
pub struct ActiveSnapshot {
    pub meta: LiveMeta,
    pub status: MissionStatus,
    pub cells: Vec<u32>,
    pub times: Vec<f64>,
    /// How sure each cell's claim was (null: unknown): the probability,
    /// given the reported accuracy, that it was inside a footprint.
    pub conf: Vec<Option<f64>>,
    /// [mission time s, % of the final area, % of the current area] at 1 Hz.
    pub history: Vec<[f64; 3]>,
}

/// An active mission in a tick: what is new since the last frame.
#[derive(Debug, Serialize, ToSchema)]
pub struct ActiveTick {
    pub id: i64,
    pub status: CompactStatus,
    pub cells: Vec<u32>,
    pub times: Vec<f64>,
    /// How sure each cell's claim was (null: unknown): the probability,
    /// given the reported accuracy, that it was inside a footprint.
    pub conf: Vec<Option<f64>>,
    pub history: Vec<[f64; 3]>,
    /// A mission that started since the snapshot: its facts, once.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub meta: Option<LiveMeta>,
}

#[derive(Debug, Serialize, ToSchema)]
pub struct Snapshot {
    pub time_ms: i64,
    pub fleet: Vec<CompactVessel>,
    pub missions: MissionList,
    pub active: Vec<ActiveSnapshot>,
    /// The latest events, newest first.
    pub events: Vec<EventRow>,
    pub store: StoreHealth,
    /// This connection may send commands.
    pub may_command: bool,
}

#[derive(Debug, Serialize, ToSchema)]
pub struct Tick {
    pub time_ms: i64,
    pub fleet: Vec<CompactVessel>,
    pub active: Vec<ActiveTick>,
    /// When the list changed.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub missions: Option<MissionList>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub store: Option<StoreHealth>,
}

/// An event, by where it comes from.
#[derive(Debug, Serialize, ToSchema)]
#[serde(tag = "source", content = "event", rename_all = "snake_case")]
pub enum EventFrame {
    /// A link event (`event`: lost, regained, mode_changed, …).
    Link(LinkEvent),
    /// A mission event: `{mission_id, run_id, mission_time, sysid, kind, detail}`.
    Mission(Published),
}

/// A free-form object schema with a description, for types whose shape
/// is documented where they are defined.
fn object(description: &str) -> utoipa::openapi::RefOr<utoipa::openapi::schema::Schema> {
    utoipa::openapi::ObjectBuilder::new()
        .description(Some(description))
        .build()
        .into()
}

impl utoipa::PartialSchema for LinkEvent {
    fn schema() -> utoipa::openapi::RefOr<utoipa::openapi::schema::Schema> {
        object(
            "a link event: `event` (appeared, lost, regained, mode_changed, armed_changed, status_text, sysid_conflict, rejected, route_moved, suppressed), `system_id` and its fields",
        )
    }
}
impl ToSchema for LinkEvent {}

impl utoipa::PartialSchema for Published {
    fn schema() -> utoipa::openapi::RefOr<utoipa::openapi::schema::Schema> {
        object(
            "a mission event: `mission_id`, `run_id`, `mission_time`, `sysid`, `kind` (created, started, paused, resumed, interrupted, completed, aborted, failed, vessel_released, vessel_rejoined, stalled, start_waiting, operator, error, tlog, vessel_lost, …) and `detail`",
        )
    }
}
impl ToSchema for Published {}

/// A command's id: a number or a short string, echoed in the reply.
#[derive(Clone, Debug, Default, Serialize, PartialEq, ToSchema)]
#[serde(untagged)]
pub enum CommandId {
    #[default]
    None,
    #[schema(value_type = f64)]
    Number(serde_json::Number),
    Text(String),
}

#[derive(Debug, Serialize, ToSchema)]
pub struct Reply {
    pub id: CommandId,
    pub ok: bool,
    #[serde(skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<Object>)]
    pub result: Option<Value>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error: Option<ErrorDetail>,
}

impl ServerMessage {
    pub fn ok(id: CommandId, result: Value) -> Self {
        ServerMessage::Reply(Reply {
            id,
            ok: true,
            result: Some(result),
            error: None,
        })
    }

    pub fn error(id: &CommandId, code: &str, message: impl Into<String>) -> Self {
        ServerMessage::Reply(Reply {
            id: id.clone(),
            ok: false,
            result: None,
            error: Some(ErrorDetail {
                code: code.into(),
                message: message.into(),
            }),
        })
    }
}

/// A command sent over the WebSocket: the same actions, checks and events
/// as the REST calls of the same name.
#[derive(Debug, Deserialize, ToSchema)]
#[serde(tag = "action", rename_all = "snake_case", deny_unknown_fields)]
pub enum WsAction {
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
        /// A Rover mode name or number.
        #[schema(value_type = Object)]
        mode: Value,
    },
}

/// Longest string id a command may carry.
const MAX_ID_LEN: usize = 64;

fn command_id<'de, D: serde::Deserializer<'de>>(d: D) -> Result<CommandId, D::Error> {
    let v = Option::<Value>::deserialize(d)?;
    match v {
        None | Some(Value::Null) => Ok(CommandId::None),
        Some(Value::Number(n)) => Ok(CommandId::Number(n)),
        Some(Value::String(t)) if t.len() <= MAX_ID_LEN => Ok(CommandId::Text(t)),
        Some(_) => Err(serde::de::Error::custom(format!(
            "id must be a number or a string of at most {MAX_ID_LEN} bytes"
        ))),
    }
}

/// What a client sends: a command (its action is checked after the
/// connection's right to command, so a refusal keeps the id), or the token.
#[derive(Deserialize, ToSchema)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum ClientMessage {
    Command {
        #[serde(default, deserialize_with = "command_id")]
        #[schema(value_type = Option<Object>)]
        id: CommandId,
        #[serde(flatten)]
        #[schema(value_type = WsAction)]
        action: Value,
    },
    Auth {
        #[serde(default, deserialize_with = "command_id")]
        #[schema(value_type = Option<Object>)]
        id: CommandId,
        token: String,
    },
}
