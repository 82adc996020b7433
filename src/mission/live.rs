//! What a running mission shows live viewers: its status every tick (a
//! `watch`), the cells as they are covered (an append-only log viewers read
//! from an offset), and the fixed facts they need once.

use crate::planner::grid::GridGeom;
use std::sync::{Arc, RwLock};

use serde::Serialize;
use tokio::sync::watch;

use super::metrics::{Milestones, TickStats};
use crate::geo::LatLon;
use crate::planner::{Coverage, Method};
use crate::vocab::MissionState;

/// One boat as the mission sees it.
#[derive(Clone, Debug, Serialize, utoipa::ToSchema)]
pub struct VesselStatus {
    pub sysid: u8,
    pub present: bool,
    pub in_guided: bool,
    pub position: Option<LatLon>,
    pub target: Option<LatLon>,
    pub holding: bool,
    /// Ticks on which the safety filter changed this boat's command.
    pub safety_interventions: u64,
    /// Out of the mission, and why (someone else changed its mode or
    /// disarmed it): no setpoint is sent to it until an operator rejoins it.
    pub released: Option<String>,
}

/// What a running mission publishes every tick.
#[derive(Clone, Debug, Serialize, utoipa::ToSchema)]
pub struct MissionStatus {
    pub id: i64,
    pub run_id: i64,
    pub state: MissionState,
    pub method: Method,
    /// Whether the safety filter runs on the guidance.
    pub safety: bool,
    pub mission_time: f64,
    pub coverage: Coverage,
    pub milestones: Milestones,
    pub vessels: Vec<VesselStatus>,
    pub tick: TickStats,
    pub store_ok: bool,
    pub error: Option<String>,
    /// Bounding box of the current (active) area, local m: [x0, y0, x1, y1].
    pub area_now_m: [f64; 4],
}

/// What a running mission shares with live viewers: every covered cell in
/// the order it was covered (viewers keep an offset and take what is new),
/// and coverage against time at 1 Hz of mission time.
#[derive(Debug, Default)]
pub struct LiveLog {
    pub cells: Vec<u32>,
    pub times: Vec<f32>,
    /// How sure each cell's claim was (see `RunState::confidence`).
    pub confidence: Vec<f32>,
    /// [mission time s, covered % of the final area, covered % of the current area]
    pub history: Vec<[f64; 3]>,
}

/// The fixed facts of a running mission a viewer needs once.
#[derive(Clone, Debug, Serialize, utoipa::ToSchema)]
pub struct LiveMeta {
    pub id: i64,
    pub name: String,
    pub origin: LatLon,
    pub nx: usize,
    pub ny: usize,
    pub cell_m: f64,
    pub x0_m: f64,
    pub y0_m: f64,
    /// Final area outline, [lon, lat] ring.
    pub outline: Vec<[f64; 2]>,
    pub d_c_m: f64,
    pub d_s_m: f64,
    pub method: Method,
    /// The safety filter runs on this mission's guidance.
    pub safety: bool,
    pub completion: f64,
    /// Islands and keep-out zones, closed `[lon, lat]` rings.
    pub keep_out: Vec<Vec<[f64; 2]>>,
    /// The boundary of navigable water (the water less the shore margin),
    /// closed `[lon, lat]` rings.
    pub navigable: Vec<Vec<[f64; 2]>>,
    /// Water no boat can claim from navigable water at the accuracy
    /// planned for (the shore margin and the position error), m²; not
    /// known for a replay.
    pub unclaimable_m2: Option<f64>,
}

impl LiveMeta {
    /// What a viewer needs of a mission planned on `geom`.
    pub fn of(id: i64, resolved: &super::spec::Resolved, geom: GridGeom) -> LiveMeta {
        let method = resolved.spec.method;
        LiveMeta {
            id,
            name: resolved.spec.name.clone(),
            origin: resolved.frame.origin,
            nx: geom.nx,
            ny: geom.ny,
            cell_m: geom.cell,
            x0_m: geom.x0,
            y0_m: geom.y0,
            outline: resolved.outline(),
            d_c_m: resolved.cfg.d_c,
            d_s_m: resolved.cfg.d_s,
            method,
            safety: resolved.cfg.safety.unwrap_or(method.safety_by_default()),
            completion: resolved.cfg.completion,
            keep_out: resolved.keep_out_outlines(),
            navigable: resolved.navigable_outlines(),
            unclaimable_m2: None,
        }
    }

    /// What the run's area adds: how much water is out of reach.
    pub fn planned_on(self, area: &crate::planner::grid::Area) -> LiveMeta {
        LiveMeta {
            unclaimable_m2: Some(area.water_map().map_or(0.0, |w| w.unreachable_m2())),
            ..self
        }
    }
}

/// One active mission as a viewer sees it.
#[derive(Clone)]
pub struct Live {
    pub meta: LiveMeta,
    pub status: watch::Receiver<MissionStatus>,
    pub log: Arc<RwLock<LiveLog>>,
}

impl LiveLog {
    /// A log rebuilt from cover times (a resume): cells in the order they
    /// were covered.
    pub fn from_cover_times(cover_time: &[f32], confidence: Option<&[f32]>) -> LiveLog {
        let mut cells: Vec<(f32, u32)> = cover_time
            .iter()
            .enumerate()
            .filter(|(_, t)| t.is_finite())
            .map(|(i, t)| (*t, i as u32))
            .collect();
        cells.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        LiveLog {
            times: cells.iter().map(|c| c.0).collect(),
            cells: cells.iter().map(|c| c.1).collect(),
            confidence: cells
                .iter()
                .map(|c| {
                    confidence
                        .and_then(|k| k.get(c.1 as usize).copied())
                        .unwrap_or(f32::NAN)
                })
                .collect(),
            history: Vec::new(),
        }
    }
}
