//! The coordinate-coverage planner (PLANNER.md): pure — no I/O, no clock, no
//! tokio, no global state; deterministic given its inputs.
//!
//! [`Planner::step`] takes the time `t` and every vessel's observed state (or
//! `None` for a vessel that is not there: lost, or not yet seen) and returns
//! guidance per vessel. One tick runs, in PLANNER.md §9's order: growth →
//! sense → merge → (coverage, read by the caller) → target selection →
//! control. The vessel model ([`crate::vessel`]) is not part of the planner.

pub mod cells;
pub mod central;
pub mod config;
pub mod drift;
pub mod field;
pub mod grid;
mod guard;
pub mod lawnmower;
pub mod methods;
pub mod mirror;
pub mod naive;
pub mod route;
pub mod safety;
pub mod target;
pub mod way;

use serde::Serialize;

pub use config::{Action, ConfigError, Extent, PlannerConfig};
use field::FieldConsts;
use grid::Area;
pub use methods::Method;
use methods::{Ctx, Slot, Strategy};
pub use mirror::{FastMaps, MapEngine};
pub use naive::NaiveMaps;

/// The safety filter checks each vessel against at most this many of the
/// nearest others (and every stale obstacle).
pub const FILTER_NEAREST: usize = 9;

/// The safety filter keeps boats this far from the shore, m (the shore
/// margin keeps their targets and paths farther out; the band between is
/// room to turn).
pub const SHORE_KEEP: f64 = 0.5;
/// How long the shore filter keeps a stop it chose while that stop still
/// keeps the shore, s.
pub const SHORE_HOLD_S: f64 = 2.0;

/// How long the shore may hold a boat stopped against its method's wish
/// before it may use the whole margin band to turn out, s.
pub const TRAPPED_S: f64 = 3.0;
/// What a trapped boat keeps from the shore while it turns out, m: less
/// than [`SHORE_KEEP`] (at 0.5 m, the same, the escape did nothing, and
/// live two boats stopped 4.5 m apart at an edge, each boxed in by the
/// shore on one side and the other boat on the other, for 150 s).
pub const TRAPPED_KEEP: f64 = 0.25;

pub use crate::kinematics::{Observation, Vec2};

/// The planner's output for one vessel (PLANNER.md §3).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Guidance {
    /// Desired velocity v_d, m/s.
    pub velocity: [f64; 2],
    /// Desired heading ψ_d, radians from east, counter-clockwise.
    pub heading_rad: f64,
    /// Desired speed U_d, m/s.
    pub speed_mps: f64,
    /// The virtual target p_i^t (the current waypoint for the lawnmower).
    pub target: [f64; 2],
    /// True when the vessel has nothing left to do and holds (U_d = 0).
    pub holding: bool,
}

/// Why a vessel chose a new target (PLANNER.md §6's five triggers).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct TriggerCounts {
    pub reached: u64,
    pub covered: u64,
    pub conflict: u64,
    pub merged: u64,
    pub timeout: u64,
}

/// Read-only view of one vessel's planner state.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct VesselInfo {
    pub target: Option<[f64; 2]>,
    pub holding: bool,
    /// Target changes after the first selection.
    pub reselections: u64,
    pub triggers: TriggerCounts,
    pub banned_cells: usize,
    /// Covered active cells in this vessel's own map.
    pub known_cells: usize,
    /// Cells this vessel's own sensor has swept.
    pub swept_cells: usize,
    /// Ticks on which the safety filter changed its command.
    pub safety_interventions: u64,
    /// Since when the safety filter has held it stopped against its
    /// method's wish (None: it is not held), s.
    pub held_since: Option<f64>,
    /// What held it: the nearest boat near enough (its index) and the
    /// shore's distance if near enough, m.
    pub held_by_boat: Option<usize>,
    pub held_by_shore_m: Option<f64>,
    /// Times it was given the right of way out of a jam (`way.rs`).
    pub rights_of_way: u64,
}

/// Coverage of the union of all maps.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, utoipa::ToSchema)]
pub struct Coverage {
    pub covered_cells: usize,
    pub active_cells: usize,
    pub final_cells: usize,
    /// Covered / active cells of the current area.
    pub current: f64,
    /// Covered / cells of the final area.
    pub of_final: f64,
    /// True once the area has reached its final size.
    pub area_final: bool,
}

/// How far from its reported position a boat with a sensor of range `d_s`
/// may claim water as seen when its position is known to `accuracy_m`
/// (per-axis 1σ): the footprint shrunk by `k`·σ, so a claimed cell is
/// inside the true footprint unless the error along the way to it exceeds
/// kσ (one-sided, 97.7 % at k = 2 for each claim); 0 when nothing can be
/// claimed.
pub fn claim_radius(d_s: f64, k: f64, accuracy_m: f64) -> f64 {
    (d_s - k * accuracy_m.max(0.0)).max(0.0)
}

/// The planner; `E` is the map engine ([`FastMaps`] unless testing).
pub struct Planner<E: MapEngine = FastMaps> {
    cfg: PlannerConfig,
    method: Method,
    field: FieldConsts,
    area: Area,
    maps: E,
    slots: Vec<Slot>,
    strategy: Box<dyn Strategy<E>>,
    safety: bool,
    /// Whether a stop command turns the boat as it slows (see
    /// [`safety::SafetyParams::stop_turns`]); live autopilots stop straight on.
    stops_turn: bool,
    /// Set once every pair of present boats, and their stops, have stood
    /// `safe_distance` apart: until then boats that start nearer are moved
    /// apart first.
    opened: bool,
    /// Whether every pair of present boats stood apart at this tick's
    /// opening check.
    apart: bool,
    /// [`safety::longest_stop`] of the configured vessel, m.
    stop_run: f64,
    /// The sensor's range d_s as configured, m (`cfg.d_s` is what the
    /// methods plan with: the range less what the fleet's expected
    /// position error takes, see [`claim_radius`]).
    sensor_ds: f64,
    /// Boats not in the observations that the filter must keep clear of
    /// (stale telemetry): last position and how far they may have gone.
    obstacles: Vec<safety::Track>,
    /// Each boat's path through water (areas with a shore).
    routes: Vec<route::Route>,
    /// The water's drift as the fleet's velocities show it.
    drift: drift::Drift,
    // per-tick scratch, kept to avoid allocating every tick
    positions: Vec<Option<Vec2>>,
    radius: Vec<f64>,
    neighbours: Vec<Vec<usize>>,
    added: Vec<usize>,
    changed: Vec<bool>,
    out: Vec<Option<Guidance>>,
}

impl<E: MapEngine> Planner<E> {
    /// A planner for `vessels` vessel slots over the configuration's
    /// rectangle (centred on the local origin).
    pub fn new(cfg: PlannerConfig, method: Method, vessels: usize) -> Result<Self, ConfigError> {
        cfg.validate()?;
        let area = Area::from_config(&cfg);
        Ok(Self::with_area(cfg, method, area, vessels))
    }

    /// A planner over a prepared area (the configuration must be valid).
    pub fn with_area(cfg: PlannerConfig, method: Method, area: Area, vessels: usize) -> Self {
        let sensor_ds = cfg.d_s;
        let mut cfg = cfg;
        // the swath the methods plan with: what a boat can claim at the
        // accuracy expected
        cfg.d_s = cfg.planned_claim_radius();
        let built = methods::build::<E>(method, &cfg, &area, vessels);
        let maps = E::new(area.geom, vessels, built.shared_map);
        let stop_run = safety::longest_stop(&cfg.vessel_params());
        Planner {
            field: FieldConsts::new(&cfg),
            safety: cfg.safety.unwrap_or(method.safety_by_default()),
            cfg,
            method,
            area,
            maps,
            slots: vec![Slot::default(); vessels],
            strategy: built.strategy,
            stops_turn: true,
            opened: false,
            apart: false,
            stop_run,
            sensor_ds,
            obstacles: Vec::new(),
            routes: vec![route::Route::default(); vessels],
            drift: drift::Drift::default(),
            positions: vec![None; vessels],
            radius: vec![0.0; vessels],
            neighbours: vec![Vec::new(); vessels],
            added: vec![0; vessels],
            changed: vec![false; vessels],
            out: vec![None; vessels],
        }
    }

    pub fn config(&self) -> &PlannerConfig {
        &self.cfg
    }

    pub fn method(&self) -> Method {
        self.method
    }

    pub fn area(&self) -> &Area {
        &self.area
    }

    pub fn maps(&self) -> &E {
        &self.maps
    }

    pub fn vessels(&self) -> usize {
        self.slots.len()
    }

    /// Neighbour lists (within d_c) of the last tick.
    pub fn neighbours(&self) -> &[Vec<usize>] {
        &self.neighbours
    }

    pub fn coverage(&self) -> Coverage {
        let covered = self.maps.union_count();
        let active = self.area.active_count();
        let fin = self.area.final_count();
        Coverage {
            covered_cells: covered,
            active_cells: active,
            final_cells: fin,
            current: covered as f64 / active.max(1) as f64,
            of_final: covered as f64 / fin.max(1) as f64,
            area_final: self.area.is_final(),
        }
    }

    /// True once the area is at its final size and the union covers at least
    /// the completion threshold of it (PLANNER.md §7).
    pub fn complete(&self) -> bool {
        let c = self.coverage();
        c.area_final && c.of_final >= self.cfg.completion
    }

    /// Mutable access to the maps, for restoring a snapshot.
    pub fn maps_mut(&mut self) -> &mut E {
        &mut self.maps
    }

    /// Brings the area to its extent at time `t` (after restoring maps taken
    /// at `t`, before the first `step` after a restart).
    pub fn advance_area(&mut self, t: f64) {
        self.area.update(t);
    }

    /// Whether the safety filter runs.
    pub fn safety(&self) -> bool {
        self.safety
    }

    /// The area for this tick's target selection when there are obstacles:
    /// the active cells within an obstacle's radius plus `safe_distance`
    /// taken out (they stay in the real area, and count for coverage when
    /// sensed from outside).
    fn blocked_area(&self) -> Option<grid::Area> {
        if self.obstacles.is_empty() {
            return None;
        }
        // what no boat can see from where the filter lets it come (its
        // keep from the disk less what a boat claims around it): the rest
        // stays a target, seen from the disk's edge — a whole keep-clear
        // disk left out held 1 % of a 50 m square unseen for good when a
        // boat was lost in water not yet covered (`cfg.d_s` is already the
        // claim at the planned accuracy)
        let claim = self.cfg.d_s;
        let disks: Vec<(Vec2, f64)> = self
            .obstacles
            .iter()
            .map(|o| {
                let core = o.radius + self.cfg.safe_distance + self.cfg.safety_margin - claim;
                (o.p, core.clamp(o.radius, o.radius + self.cfg.safe_distance))
            })
            .collect();
        Some(self.area.without_disks(&disks))
    }

    /// Whether the boats turn to a stop command's heading as they slow
    /// (true, the default: `simulate`'s boats steered by heading and speed)
    /// or stop straight on (autopilots given a position or velocity target).
    pub fn set_stops_turn(&mut self, turns: bool) {
        self.stops_turn = turns;
    }

    /// Boats the observations do not carry (stale telemetry) that the
    /// safety filter must keep clear of this tick: `(position, radius)`.
    pub fn set_obstacles(&mut self, obstacles: &[(Vec2, f64)]) {
        self.obstacles.clear();
        self.obstacles
            .extend(obstacles.iter().map(|&(p, radius)| safety::Track {
                p,
                heading: 0.0,
                speed: 0.0,
                yaw_rate: 0.0,
                decel: 0.0,
                radius,
                stale: true,
            }));
    }

    pub fn vessel(&self, i: usize) -> VesselInfo {
        let s = &self.slots[i];
        let last = self.out.get(i).copied().flatten();
        let target = self.strategy.target(i, s, last);
        VesselInfo {
            target,
            holding: s.holding,
            reselections: s.reselections,
            triggers: s.triggers,
            banned_cells: s.banned.len(),
            known_cells: self.maps.own_count(i),
            swept_cells: self.maps.swept_count(i),
            safety_interventions: s.interventions,
            held_since: s.live.held_since,
            held_by_boat: s.live.by_boat,
            held_by_shore_m: s.live.by_shore_m,
            rights_of_way: s.live.ways,
        }
    }

    /// One planner tick at time `t` (s). `obs[i]` is vessel i's state, or
    /// `None` if it is absent this tick (it then neither senses, merges nor
    /// counts as anyone's neighbour; its map is kept). Returns the guidance
    /// for every present vessel.
    pub fn step(&mut self, t: f64, obs: &[Option<Observation>]) -> &[Option<Guidance>] {
        assert_eq!(
            obs.len(),
            self.slots.len(),
            "one observation slot per vessel"
        );
        let n = self.slots.len();
        // growth
        self.area.update(t);
        for (i, o) in obs.iter().enumerate() {
            self.positions[i] = o.map(|o| o.position);
            let s = &mut self.slots[i];
            match o {
                Some(o) if !s.seen => {
                    s.seen = true;
                    s.target = o.position; // PLANNER.md §9: p_i^t(0) = p_i(0)
                    s.target_since = t;
                }
                Some(_) if !s.present => s.target_since = t, // rejoined: restart the timer
                _ => {}
            }
            s.present = o.is_some();
        }
        // sense: what each boat may claim given how well it knows where
        // it is
        for (r, o) in self.radius.iter_mut().zip(obs) {
            *r = o.map_or(0.0, |o| {
                claim_radius(self.sensor_ds, self.cfg.coverage_k, o.accuracy_m)
            });
        }
        self.maps
            .sense(&self.area, &self.positions, &self.radius, &mut self.added);
        // neighbours (eq 5): symmetric, sorted
        for nb in &mut self.neighbours {
            nb.clear();
        }
        for i in 0..n {
            let Some(pi) = self.positions[i] else {
                continue;
            };
            for j in i + 1..n {
                if let Some(pj) = self.positions[j]
                    && (pj - pi).norm() < self.cfg.d_c
                {
                    self.neighbours[i].push(j);
                    self.neighbours[j].push(i);
                }
            }
        }
        for nb in &mut self.neighbours {
            nb.sort_unstable();
        }
        // merge
        self.maps.merge(&self.neighbours, &mut self.changed);
        if self.strategy.others_cells_are_news() {
            // trigger (4) with one map: another vessel added cells this tick
            let total: usize = self.added.iter().sum();
            for i in 0..n {
                self.changed[i] = self.positions[i].is_some() && total > self.added[i];
            }
        }
        let surge_tau = self.cfg.vessel_params().surge_tau;
        for (s, o) in self.slots.iter_mut().zip(obs) {
            s.observe_motion(o.as_ref(), self.cfg.dt, surge_tau);
        }
        self.plan_and_guide(t, obs);
        if self.safety && !self.opened {
            self.open_up(obs);
        }
        // on water with a shore the filter always runs: for the shore
        if self.safety || self.area.water_map().is_some() {
            self.filter(t, obs);
        }
        &self.out
    }

    /// The method's target selection (no target is chosen inside an
    /// obstacle's keep-clear disk: a lost boat may still be there, so
    /// selection sees the area without them), then each present boat's
    /// guidance.
    fn plan_and_guide(&mut self, t: f64, obs: &[Option<Observation>]) {
        let blocked = self.blocked_area();
        let Planner {
            cfg,
            field,
            area,
            maps,
            slots,
            strategy,
            positions,
            neighbours,
            changed,
            out,
            routes,
            ..
        } = self;
        let mut cx = Ctx {
            t,
            cfg,
            field,
            area: blocked.as_ref().unwrap_or(area),
            maps,
            obs,
            positions,
            neighbours,
            changed,
        };
        strategy.plan(&cx, slots);
        cx.area = area;
        for (i, o) in obs.iter().enumerate() {
            out[i] = o.map(|o| strategy.guide(&cx, i, o, &mut slots[i]));
        }
        if let Some(w) = area.water_map() {
            for (i, o) in obs.iter().enumerate() {
                if let (Some(o), Some(g)) = (o, out[i]) {
                    out[i] = Some(route::through_water(w, &mut routes[i], o, g));
                }
            }
        }
    }
}

#[cfg(test)]
#[path = "tests.rs"]
mod tests;
