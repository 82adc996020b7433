//! The rows the store reads and writes: ids, JSON text, blobs.

use serde::Serialize;

use crate::vocab::MissionState;

#[derive(Clone, Debug, Serialize)]
pub struct MissionRow {
    pub id: i64,
    pub name: String,
    pub spec: String,
    pub state: MissionState,
    pub error: Option<String>,
    pub created_ms: i64,
    pub updated_ms: i64,
    /// When an operator archived it (None: not archived).
    pub archived_ms: Option<i64>,
}

#[derive(Clone, Debug, Serialize)]
pub struct RunRow {
    pub id: i64,
    pub mission_id: i64,
    pub started_ms: i64,
    pub ended_ms: Option<i64>,
    pub state: MissionState,
    pub vessels: String,
    pub report: Option<String>,
    /// The boats' own fences to put back at the run's end (JSON), if any.
    pub fences: Option<String>,
}

#[derive(Clone, Debug)]
pub struct SnapshotRow {
    pub run_id: i64,
    pub created_ms: i64,
    pub mission_time: f64,
    pub covered: i64,
    pub active: i64,
    pub maps: Vec<u8>,
    pub state: String,
}

#[derive(Clone, Debug, Serialize)]
pub struct TrackRow {
    pub sysid: i64,
    pub mission_time: f64,
    pub time_ms: i64,
    pub lat: f64,
    pub lon: f64,
    pub heading_deg: Option<f64>,
    pub speed_mps: Option<f64>,
}

#[derive(Clone, Debug, Serialize, utoipa::ToSchema)]
pub struct EventRow {
    pub id: i64,
    pub time_ms: i64,
    pub mission_id: Option<i64>,
    pub run_id: Option<i64>,
    pub mission_time: Option<f64>,
    pub sysid: Option<i64>,
    pub kind: String,
    #[schema(value_type = Object)]
    pub detail: serde_json::Value,
}

#[derive(Clone, Debug, Serialize)]
pub struct VesselRow {
    pub sysid: i64,
    pub vehicle_type: i64,
    pub autopilot: i64,
    pub address: String,
    pub first_seen_ms: i64,
    pub last_seen_ms: i64,
}

/// A stored state word; one this version does not know (written by hand,
/// or by a newer version) reads as failed, so nothing acts on it.
pub(crate) fn parse_state(word: String) -> MissionState {
    word.parse().unwrap_or_else(|e| {
        tracing::error!(error = %e, "stored mission state");
        MissionState::Failed
    })
}
