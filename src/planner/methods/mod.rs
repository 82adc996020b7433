//! The coverage methods behind one trait. The pipeline in
//! [`super::Planner::step`] (growth → sense → neighbours → merge) is shared;
//! a [`Strategy`] chooses each boat's target ([`Strategy::plan`]) and turns
//! it into guidance ([`Strategy::guide`]), keeping whatever per-boat state
//! it needs itself. Adding a method: a file here, its variant in [`Method`]
//! with its arms below.

mod cells;
mod central;
mod lawnmower;
mod paper;

use serde::{Deserialize, Serialize};

use super::field::{self, FieldConsts, Kin};
use super::grid::Area;
use super::mirror::MapEngine;
use super::{Guidance, Observation, PlannerConfig, TriggerCounts, Vec2};

/// Which coverage method drives the vessels.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum Method {
    /// The paper: per-vessel maps merged within d_c, anti-flocking field,
    /// revenue-function targets.
    Paper,
    /// The paper's method with one map for all (perfect communication).
    Shared,
    /// Boustrophedon strips, planned centrally (baseline).
    Lawnmower,
    /// Distributed like the paper (own maps merged within d_c, local
    /// Voronoi) with a sweeping cell cost re-selected every tick
    /// (BEYOND.md §C); safety filter on.
    Cells,
    /// Centralised: the union map cut into north–south lanes, a balanced
    /// partition of the remaining work, runs allocated to boats and
    /// re-planned as the area grows and boats come and go; safety filter on.
    Central,
}

impl Method {
    pub const ALL: [Method; 5] = [
        Method::Paper,
        Method::Shared,
        Method::Lawnmower,
        Method::Cells,
        Method::Central,
    ];

    /// The method new missions get.
    pub const BEST: Method = Method::Central;

    pub fn name(self) -> &'static str {
        match self {
            Method::Paper => "paper",
            Method::Shared => "shared",
            Method::Lawnmower => "lawnmower",
            Method::Cells => "cells",
            Method::Central => "central",
        }
    }

    /// Whether the safety filter runs unless the configuration says.
    pub fn safety_by_default(self) -> bool {
        matches!(self, Method::Cells | Method::Central)
    }
}

impl std::str::FromStr for Method {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Method::ALL
            .into_iter()
            .find(|m| m.name() == s)
            .ok_or_else(|| {
                let names: Vec<&str> = Method::ALL.iter().map(|m| m.name()).collect();
                format!(
                    "unknown method {s:?} (expected one of {})",
                    names.join(", ")
                )
            })
    }
}

impl std::fmt::Display for Method {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// A method's strategy and whether it keeps one map for all boats.
pub(crate) struct Built<E> {
    pub strategy: Box<dyn Strategy<E>>,
    pub shared_map: bool,
}

/// The strategy of `method` for `vessels` boats over `area`.
pub(crate) fn build<E: MapEngine>(
    method: Method,
    cfg: &PlannerConfig,
    area: &Area,
    vessels: usize,
) -> Built<E> {
    match method {
        Method::Paper => paper::build(false),
        Method::Shared => paper::build(true),
        Method::Lawnmower => lawnmower::build(cfg, area, vessels),
        Method::Cells => cells::build(false),
        Method::Central => central::build(cfg, area, vessels),
    }
}

/// What a strategy sees of this tick.
pub(crate) struct Ctx<'a, E> {
    pub t: f64,
    pub cfg: &'a PlannerConfig,
    pub field: &'a FieldConsts,
    /// While planning: the area with obstacles' keep-clear disks taken out.
    pub area: &'a Area,
    pub maps: &'a E,
    pub obs: &'a [Option<Observation>],
    pub positions: &'a [Option<Vec2>],
    /// Neighbour lists (within d_c), symmetric and sorted.
    pub neighbours: &'a [Vec<usize>],
    /// Whether each boat's map gained cells from a merge this tick.
    pub changed: &'a [bool],
}

/// A coverage method.
pub(crate) trait Strategy<E: MapEngine>: Send + Sync {
    /// Chooses the targets of this tick.
    fn plan(&mut self, cx: &Ctx<'_, E>, slots: &mut [Slot]);

    /// Present boat `i`'s guidance; by default the field control law
    /// towards its target, or holding.
    fn guide(&mut self, cx: &Ctx<'_, E>, i: usize, o: Observation, slot: &mut Slot) -> Guidance {
        steer(cx, i, o, slot)
    }

    /// Boat `i`'s target as viewers see it (`last`: its last guidance).
    fn target(&self, i: usize, slot: &Slot, last: Option<Guidance>) -> Option<[f64; 2]> {
        let _ = (i, last);
        slot.shown_target()
    }

    /// With one map for all: another boat's new cells count as a merge
    /// (trigger 4).
    fn others_cells_are_news(&self) -> bool {
        false
    }
}

/// The planner's state of one boat, shared by every method.
#[derive(Clone, Debug, Default)]
pub(crate) struct Slot {
    pub seen: bool,
    pub present: bool,
    /// p_i^t
    pub target: Vec2,
    pub target_cell: Option<usize>,
    pub target_since: f64,
    pub holding: bool,
    pub banned: Vec<u32>,
    pub reselections: u64,
    pub triggers: TriggerCounts,
    /// Heading at the previous tick (yaw-rate estimate for the filter).
    pub prev_heading: Option<f64>,
    pub yaw_rate: f64,
    /// Speed at the previous tick, its smoothed rate of change, and that
    /// as the filter predicts the boat with (slowing only), m/s, m/s².
    pub prev_speed: Option<f64>,
    pub accel: f64,
    pub decel: f64,
    /// The state the safety filter rolled this boat out from last tick, the
    /// command it was then given, and when: the rudder and throttle that
    /// command left are this tick's (see [`crate::planner::safety::own_state`]).
    pub last_command: Option<(f64, crate::vessel::VesselState, (f64, f64))>,
    /// The stop the filter checked that command with (see
    /// `safety_gate.rs`): this tick's stop begun now is the rest of it
    /// when the boat did what the model said.
    pub last_stop: Option<crate::planner::safety::Stop>,
    /// Ticks on which the safety filter changed this vessel's command.
    pub interventions: u64,
    /// Since when the shore has held the boat stopped while its method
    /// wants it moving (None: it is not).
    pub ashore_stop_since: Option<f64>,
    /// A stop the shore filter chose instead of the method's command: its
    /// heading, and until when it is kept while it still keeps the shore
    /// (re-choosing every tick went from stopping to full speed and back,
    /// a near-180° turn flipping side, and the boat, still turning the old
    /// way, sailed ashore).
    pub shore_hold: Option<(f64, f64)>,
    /// Held by the filter, and its right of way (`way.rs`).
    pub live: crate::planner::way::Liveness,
}

/// Over how long a boat's acceleration is smoothed for the filter's
/// prediction of it, s.
const DECEL_SMOOTH_S: f64 = 0.3;

impl Slot {
    /// The target as viewers see it: none before the boat is seen or
    /// while it holds.
    pub fn shown_target(&self) -> Option<[f64; 2]> {
        (self.seen && !self.holding).then_some([self.target.x, self.target.y])
    }

    /// The boat's yaw rate (a heading difference over the tick) and how
    /// fast it is slowing, from this tick's observation (none: forgotten).
    pub fn observe_motion(&mut self, o: Option<&Observation>, dt: f64, surge_tau: f64) {
        let Some(o) = o else {
            self.prev_heading = None;
            self.prev_speed = None;
            self.accel = 0.0;
            self.decel = 0.0;
            return;
        };
        self.yaw_rate = self.prev_heading.map_or(0.0, |h| {
            crate::planner::field::wrap_angle(o.heading_rad - h) / dt
        });
        self.prev_heading = Some(o.heading_rad);
        // slowing: smoothed (a speed over ground is noisy), no faster than
        // the boat's surge lag lets it slow with the throttle shut
        let u = o.velocity.norm();
        let a = self.prev_speed.map_or(0.0, |v| (u - v) / dt);
        self.accel += (dt / DECEL_SMOOTH_S).min(1.0) * (a - self.accel);
        self.decel = self.accel.clamp(-u / surge_tau, 0.0);
        self.prev_speed = Some(u);
    }

    /// Takes the selected cell (with its centre) as the target, counting a
    /// change as a re-selection; no cell: hold.
    pub fn adopt(&mut self, chosen: Option<(usize, Vec2)>, t: f64) {
        match chosen {
            Some((c, at)) => {
                if self.target_cell != Some(c) {
                    if self.target_cell.is_some() {
                        self.reselections += 1;
                    }
                    self.target_cell = Some(c);
                    self.target = at;
                    self.target_since = t;
                }
                self.holding = false;
            }
            None => {
                self.holding = true;
                self.target_cell = None;
            }
        }
    }
}

/// The targets before this tick's selection (selection is synchronous).
pub(crate) fn previous_targets(slots: &[Slot]) -> Vec<Option<Vec2>> {
    slots
        .iter()
        .map(|s| (s.present && !s.holding).then_some(s.target))
        .collect()
}

/// Holding in place, or the field control law (eqs 14–17) towards the
/// boat's target with its neighbours.
pub(crate) fn steer<E>(cx: &Ctx<'_, E>, i: usize, o: Observation, s: &Slot) -> Guidance {
    if s.holding {
        return Guidance {
            velocity: [0.0, 0.0],
            heading_rad: o.heading_rad,
            speed_mps: 0.0,
            target: [s.target.x, s.target.y],
            holding: true,
        };
    }
    let me = Kin {
        p: o.position,
        v: o.velocity,
    };
    let nbk: Vec<Kin> = cx.neighbours[i]
        .iter()
        .filter_map(|&j| {
            cx.obs[j].map(|oj| Kin {
                p: oj.position,
                v: oj.velocity,
            })
        })
        .collect();
    let c = field::control(cx.cfg, cx.field, me, o.heading_rad, &nbk, s.target);
    Guidance {
        velocity: [c.velocity.x, c.velocity.y],
        heading_rad: c.heading_rad,
        speed_mps: c.speed_mps,
        target: [s.target.x, s.target.y],
        holding: false,
    }
}
