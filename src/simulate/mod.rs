//! Headless runs: the planner and the vessel model, no network, no clock,
//! as fast as the CPU goes. Produces the metrics of PLANNER.md §7 for one run
//! and the median/IQR summary of many, and optionally a per-tick trace.

use std::io::Write;

use rand_chacha::ChaCha8Rng;
use rand_chacha::rand_core::{RngCore, SeedableRng};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use thiserror::Error;

mod parse;
mod summary;
pub mod world;

pub use crate::mission::metrics::{MILESTONES, Milestones};
use crate::mission::metrics::{lower_bound, overlap, pair_distances};
use crate::planner::{ConfigError, FastMaps, Method, Planner, PlannerConfig};
use crate::vessel::Vessel;
pub use parse::{parse_area, parse_init, parse_seeds};
pub use summary::{MethodSummary, Stat, summarize, table};
pub use world::World;

/// A vessel's initial state, as `--init FILE` lists them.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InitialState {
    pub x: f64,
    pub y: f64,
    pub vx: f64,
    pub vy: f64,
}

/// Errors of `simulate` that are the user's input.
#[derive(Debug, Error)]
pub enum SimulateError {
    #[error(transparent)]
    Config(#[from] ConfigError),
    #[error("--init: {0}")]
    Init(String),
    #[error("{flag}: {message}")]
    Flag { flag: &'static str, message: String },
    /// What the server would refuse to start.
    #[error("the start would be refused: {0}")]
    Refused(String),
}

pub use crate::mission::metrics::OPENING_FROM_S;
pub use truth::Honesty;
use truth::Truth;

pub mod estimate;
mod truth;

/// One headless run.
#[derive(Clone, Debug)]
pub struct RunSpec {
    pub method: Method,
    pub seed: u64,
    pub vessels: usize,
    pub cfg: PlannerConfig,
    /// Exact initial states; otherwise drawn from `seed`.
    pub init: Option<Vec<InitialState>>,
    /// Give up at this simulated time, s.
    pub max_time: f64,
    /// Record a per-tick trace.
    pub trace: bool,
    /// Real water (`--area-file`): the area as the server would plan it, and
    /// its outline to count what is outside. None: the configuration's
    /// rectangle.
    pub water: Option<std::sync::Arc<Water>>,
    /// How the boats' receivers err (`crate::gnss`): the planner is told
    /// the estimate, the metrics are of the truth.
    pub gnss: crate::gnss::Gnss,
    /// Stop computing when this is over (the run ends there, incomplete if
    /// it had not finished): a bound on the work a request may ask for.
    pub deadline: Option<estimate::Budget>,
    /// Current, gusts and a lost boat (`world.rs`).
    pub world: World,
}

impl RunSpec {
    /// A run from seeded initial states, 600 s at most, no trace, in the
    /// configuration's rectangle.
    pub fn new(method: Method, seed: u64, vessels: usize, cfg: PlannerConfig) -> Self {
        RunSpec {
            method,
            seed,
            vessels,
            cfg,
            init: None,
            max_time: 600.0,
            trace: false,
            water: None,
            gnss: crate::gnss::Gnss::NONE,
            deadline: None,
            world: World::default(),
        }
    }
}

/// A polygonal mission area for headless runs.
#[derive(Clone, Debug)]
pub struct Water {
    pub area: crate::planner::grid::Area,
    /// The water (outline less islands and keep-out zones), local m.
    pub shape: crate::mission::spec::WaterShape,
    /// The mission it is of, to plan it for another accuracy.
    resolved: crate::mission::spec::Resolved,
}

impl Water {
    /// An uploaded file (any format the API takes), resolved as the server
    /// resolves an upload: its planner settings and its water.
    pub fn upload(bytes: &[u8]) -> Result<(PlannerConfig, std::sync::Arc<Water>), String> {
        let spec = crate::mission::spec::parse_upload(bytes, &Default::default())
            .map_err(|e| e.to_string())?;
        let r = spec.resolve().map_err(|e| e.to_string())?;
        let w = Water::of(&r).ok_or("not a polygon area")?;
        Ok((r.cfg.clone(), std::sync::Arc::new(w)))
    }

    /// The water of a resolved polygon mission, planned as the server would.
    pub fn of(resolved: &crate::mission::spec::Resolved) -> Option<Water> {
        Some(Water {
            area: resolved.area(),
            shape: resolved.water.clone()?,
            resolved: resolved.clone(),
        })
    }

    /// The area as the server would plan it with `cfg` (what a boat on
    /// navigable water may claim shrinks with the accuracy planned for).
    pub fn area_for(&self, cfg: &PlannerConfig) -> crate::planner::grid::Area {
        let was = &self.resolved.cfg;
        if (cfg.plan_accuracy_m, cfg.d_s, cfg.coverage_k, cfg.cell)
            == (was.plan_accuracy_m, was.d_s, was.coverage_k, was.cell)
        {
            return self.area.clone();
        }
        let mut r = self.resolved.clone();
        r.cfg = cfg.clone();
        r.area()
    }

    /// Why the server would not start a mission here planned with `cfg`
    /// over `area` (its [`Water::area_for`]; see
    /// `mission::spec::water_left`), if it would not.
    pub fn refusal(
        &self,
        cfg: &PlannerConfig,
        area: &crate::planner::grid::Area,
    ) -> Option<String> {
        let margin = self.resolved.navigable_margin_with(cfg);
        crate::mission::spec::check_water_left(area, cfg.plan_accuracy_m, margin).err()
    }

    /// How far `(x, y)` is off the water — on land, an island or in a
    /// keep-out zone (0 on it), m.
    pub fn outside_by(&self, x: f64, y: f64) -> f64 {
        self.shape.distance(crate::planner::Vec2::new(x, y))
    }

    /// How far `(x, y)` is from the water's edge, m.
    pub fn to_edge(&self, x: f64, y: f64) -> f64 {
        let p = crate::planner::Vec2::new(x, y);
        (self.shape.nearest_edge(p) - p).norm()
    }

    /// Uniform positions in navigable water (and velocities in [−1, 1]²), from the seed.
    pub fn initial_states(&self, vessels: usize, seed: u64) -> Vec<InitialState> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut uni =
            |a: f64, b: f64| a + (b - a) * ((rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64);
        let [x0, y0, x1, y1] = self.area.final_outline();
        let mut out = Vec::with_capacity(vessels);
        while out.len() < vessels {
            let (x, y) = (uni(x0, x1), uni(y0, y1));
            let navigable = match self.area.water_map() {
                Some(w) => w.navigable_at(crate::planner::Vec2::new(x, y)),
                None => self.outside_by(x, y) == 0.0,
            };
            if navigable {
                out.push(InitialState {
                    x,
                    y,
                    vx: uni(-1.0, 1.0),
                    vy: uni(-1.0, 1.0),
                });
            }
        }
        out
    }
}

/// The configuration a run plans with: the swath for the receivers'
/// accuracy unless `cfg` sets one (as a mission plans for its boats').
pub fn planned(
    cfg: &PlannerConfig,
    gnss: crate::gnss::Gnss,
) -> std::borrow::Cow<'_, PlannerConfig> {
    if gnss.sigma_m > 0.0 && cfg.plan_accuracy_m == 0.0 {
        std::borrow::Cow::Owned(PlannerConfig {
            plan_accuracy_m: gnss.sigma_m,
            ..cfg.clone()
        })
    } else {
        std::borrow::Cow::Borrowed(cfg)
    }
}

/// The initial states of a run: uniform positions in the initial area and
/// velocities uniform in [−1, 1]² m/s (the paper's set-up), from the seed.
pub fn initial_states(cfg: &PlannerConfig, vessels: usize, seed: u64) -> Vec<InitialState> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut uni =
        |a: f64, b: f64| a + (b - a) * ((rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64);
    let (w, h) = (cfg.area_initial.w, cfg.area_initial.h);
    (0..vessels)
        .map(|_| InitialState {
            x: uni(-w / 2.0, w / 2.0),
            y: uni(-h / 2.0, h / 2.0),
            vx: uni(-1.0, 1.0),
            vy: uni(-1.0, 1.0),
        })
        .collect()
}

/// The metrics of one run (PLANNER.md §7).
#[derive(Clone, Debug, Serialize)]
pub struct RunResult {
    pub method: Method,
    pub seed: u64,
    pub vessels: usize,
    pub completed: bool,
    /// Time to completion (99 % of the final area), s.
    pub t99: Option<f64>,
    pub milestones: Milestones,
    /// Simulated time at the end of the run, s.
    pub sim_time: f64,
    /// Covered fraction of the final area at the end.
    pub final_coverage: f64,
    pub path_length_total: f64,
    pub path_length: Vec<f64>,
    /// Σ cells each vessel swept itself / covered cells (≥ 1).
    pub overlap: f64,
    /// Smallest distance between two vessels over the run, m.
    pub min_separation: f64,
    /// The same from t = 5 s on (after the random starts have spread).
    pub min_separation_after_5s: f64,
    /// When every pair first stood `safe_distance` apart, from
    /// [`OPENING_FROM_S`] on (the opening manoeuvre's end), s; None if never.
    pub opening_s: Option<f64>,
    /// Least pair distance from the opening on (over the whole run if the
    /// boats never all stood apart), m.
    pub min_separation_after_opening: f64,
    /// Target changes after each vessel's first target.
    pub reselections: u64,
    /// Share of vessel control steps with the rudder at its limit.
    pub rudder_saturation_share: f64,
    /// T_lb = (C·A_final − A_seen_at_start) / (n·2·d_s·U_max), s.
    pub lower_bound: f64,
    /// When the area reaches its final size, s (a second lower bound).
    pub growth_end: f64,
    /// The initial states used (for repeating the run with `--init`).
    pub init: Vec<InitialState>,
    /// Coverage of the current area, percent, at every whole second.
    #[serde(skip)]
    pub coverage_curve: Vec<f32>,
    /// Coverage of the final area, percent, at every whole second (as the
    /// live mission's chart shows it).
    #[serde(skip)]
    pub final_curve: Vec<f32>,
    /// Cells of the final area's outermost ring (those that arrive last),
    /// and when they arrive, s: for the last-ring bound of BEYOND.md.
    #[serde(skip)]
    pub last_ring: (usize, f64),
    /// Real water: how much of the fleet's time was outside the outline.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub outside_water: Option<OutsideWater>,
    /// Position error: what the receivers' σ was, and the truth beside the
    /// claims (with no error the truth is the claim).
    pub honesty: Honesty,
}

/// Vessel positions outside the water, over a run.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct OutsideWater {
    /// Share of vessel-ticks off the water (land, islands, keep-out zones).
    pub share: f64,
    /// The farthest off the water, m.
    pub max_m: f64,
    /// The closest any boat on the water came to its edge, m.
    pub closest_m: f64,
}

/// One tick of a trace.
#[derive(Clone, Debug, Serialize)]
pub struct TraceTick {
    pub t: f64,
    /// Covered fraction of the current area.
    pub coverage: f64,
    pub vessels: Vec<TraceVessel>,
}

#[derive(Clone, Debug, Serialize)]
pub struct TraceVessel {
    pub x: f64,
    pub y: f64,
    pub heading: f64,
    pub speed: f64,
    pub target: Option<[f64; 2]>,
    /// Real water: how far off the water the boat is (0 on it), m.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub off_water_m: Option<f64>,
}

/// Runs one headless simulation.
// Long on purpose: the headless loop, whose order of operations the standard suite pins bit for bit.
pub fn run(spec: &RunSpec) -> Result<(RunResult, Vec<TraceTick>), SimulateError> {
    let cfg = &spec.cfg;
    let n = spec.vessels;
    let water = spec.water.as_deref();
    let init = match (&spec.init, water) {
        (Some(v), _) => v.clone(),
        (None, Some(w)) => w.initial_states(n, spec.seed),
        (None, None) => initial_states(cfg, n, spec.seed),
    };
    if init.len() != n {
        return Err(SimulateError::Init(format!(
            "{} initial states for {n} vessels",
            init.len()
        )));
    }
    let cfg = &*planned(cfg, spec.gnss);
    let mut planner: Planner<FastMaps> = match water {
        Some(w) => {
            cfg.validate()?;
            let area = w.area_for(cfg);
            // the server refuses such a start
            if let Some(why) = w.refusal(cfg, &area) {
                return Err(SimulateError::Refused(why));
            }
            Planner::with_area(cfg.clone(), spec.method, area, n)
        }
        None => Planner::new(cfg.clone(), spec.method, n)?,
    };
    let mut truth = Truth::new(spec, &planner, n);
    let mut world = world::WorldState::new(spec.world, n, spec.seed);
    let (mut outside_ticks, mut vessel_ticks, mut outside_max) = (0u64, 0u64, 0.0f64);
    let mut closest = f64::INFINITY;
    let params = cfg.vessel_params();
    let mut boats: Vec<Vessel> = init
        .iter()
        .map(|s| Vessel::new(params, s.x, s.y, s.vx, s.vy))
        .collect();
    let mut obs = vec![None; n];
    let mut milestones = Milestones::default();
    let mut path = vec![0.0; n];
    let mut min_sep = f64::INFINITY;
    let mut min_sep_5 = f64::INFINITY;
    let mut opening = crate::mission::metrics::Opening::default();
    let mut saturated = 0u64;
    let mut control_steps = 0u64;
    let mut seen_at_start = 0usize;
    let mut trace = Vec::new();
    let mut points = Vec::with_capacity(n);
    let mut curve = Vec::new();
    let mut final_curve = Vec::new();
    let mut t = 0.0;
    let per_second = (1.0 / cfg.dt).round().max(1.0) as u64;
    let max_ticks = (spec.max_time / cfg.dt).ceil() as u64;
    for k in 0..=max_ticks {
        if k % 16 == 0 && spec.deadline.as_ref().is_some_and(estimate::Budget::over) {
            break;
        }
        t = k as f64 * cfg.dt;
        truth.observe(t, &boats, &mut obs, cfg.dt);
        world.over_ground(t, &mut obs);
        if spec.world.lost.is_some() {
            planner.set_obstacles(&world.observe(t, &mut obs));
        }
        if let Some(w) = water {
            for b in &boats {
                let d = w.outside_by(b.state.x, b.state.y);
                vessel_ticks += 1;
                outside_ticks += (d > 0.0) as u64;
                outside_max = outside_max.max(d);
                if d == 0.0 {
                    closest = closest.min(w.to_edge(b.state.x, b.state.y));
                }
            }
        }
        let guidance = planner.step(t, &obs).to_vec();
        let cov = planner.coverage();
        if k == 0 {
            seen_at_start = cov.covered_cells;
        }
        if k % per_second == 0 {
            curve.push((cov.current * 100.0) as f32);
            final_curve.push((cov.of_final * 100.0) as f32);
        }
        let complete = planner.complete();
        milestones.observe(t, cov.current, complete);
        truth.note(t, &boats, &planner, cfg, complete);
        points.clear();
        points.extend(boats.iter().map(|b| Some((b.state.x, b.state.y))));
        let mut tick_min = f64::INFINITY;
        pair_distances(&points, |d| {
            min_sep = min_sep.min(d);
            tick_min = tick_min.min(d);
            if t >= 5.0 {
                min_sep_5 = min_sep_5.min(d);
            }
        });
        opening.note(t, tick_min, cfg.safe_distance);
        if spec.trace {
            trace.push(TraceTick {
                t,
                coverage: cov.current,
                vessels: boats
                    .iter()
                    .enumerate()
                    .map(|(i, b)| TraceVessel {
                        x: b.state.x,
                        y: b.state.y,
                        heading: b.state.heading,
                        speed: b.state.speed,
                        target: planner.vessel(i).target,
                        off_water_m: water.map(|w| w.outside_by(b.state.x, b.state.y)),
                    })
                    .collect(),
            });
        }
        if complete {
            break;
        }
        if k == max_ticks {
            break;
        }
        for (i, b) in boats.iter_mut().enumerate() {
            if let Some(g) = guidance[i] {
                path[i] += b.step(g.heading_rad, g.speed_mps);
                saturated += b.rudder_saturated() as u64;
                control_steps += 1;
            } else if world.is_lost(i, t) {
                // its autopilot's link-loss hold: it stops where it is
                let h = b.state.heading;
                path[i] += b.step(h, 0.0);
            }
        }
        world.drift(&mut boats, cfg.dt, t);
    }
    let cov = planner.coverage();
    let lower_bound = lower_bound(cfg, cov.final_cells, seen_at_start, n);
    let swept: usize = (0..n).map(|i| planner.vessel(i).swept_cells).sum();
    let reselections = (0..n).map(|i| planner.vessel(i).reselections).sum();
    let result = RunResult {
        method: spec.method,
        seed: spec.seed,
        vessels: n,
        completed: milestones.t99.is_some(),
        t99: milestones.t99,
        milestones,
        sim_time: t,
        final_coverage: cov.of_final,
        path_length_total: path.iter().sum(),
        path_length: path,
        overlap: overlap(swept, cov.covered_cells),
        min_separation: min_sep,
        min_separation_after_5s: min_sep_5,
        opening_s: opening.at_s,
        // a run whose boats never all stood apart: its closest approach
        min_separation_after_opening: match opening.at_s {
            Some(_) => opening.min_after.unwrap_or(f64::INFINITY),
            None => min_sep,
        },
        reselections,
        rudder_saturation_share: saturated as f64 / control_steps.max(1) as f64,
        lower_bound,
        growth_end: planner.area().growth_end(),
        init,
        coverage_curve: curve,
        final_curve,
        last_ring: last_ring(planner.area()),
        outside_water: water.map(|_| OutsideWater {
            share: outside_ticks as f64 / vessel_ticks.max(1) as f64,
            max_m: outside_max,
            closest_m: closest,
        }),
        honesty: truth.result(&planner),
    };
    Ok((result, trace))
}

/// The cells that arrive last in a growing area and when (0 cells when static).
fn last_ring(area: &crate::planner::grid::Area) -> (usize, f64) {
    let times = area.activation_times();
    let last = times
        .iter()
        .filter(|t| t.is_finite())
        .fold(0.0f32, |a, &b| a.max(b));
    if last <= 0.0 {
        return (0, 0.0);
    }
    let ring = times.iter().filter(|&&t| t == last).count();
    (ring, last as f64)
}

/// Runs every (point, method, seed) of a suite in parallel: `spec` builds
/// point `p`'s run of a method and seed. Returns each (point, method
/// index)'s runs, in point then method order.
pub fn run_points(
    points: usize,
    methods: &[Method],
    seeds: u64,
    spec: impl Fn(usize, Method, u64) -> RunSpec,
    progress: impl Fn() + Sync,
    total: impl FnOnce(usize),
) -> Result<std::collections::BTreeMap<(usize, usize), Vec<RunResult>>, SimulateError> {
    let mut specs = Vec::new();
    let mut keys = Vec::new();
    for p in 0..points {
        for (mi, &m) in methods.iter().enumerate() {
            for seed in 1..=seeds {
                specs.push(spec(p, m, seed));
                keys.push((p, mi));
            }
        }
    }
    total(specs.len());
    let runs = run_all(&specs, progress)?;
    let mut groups: std::collections::BTreeMap<(usize, usize), Vec<RunResult>> =
        std::collections::BTreeMap::new();
    for ((r, _), key) in runs.into_iter().zip(keys) {
        groups.entry(key).or_default().push(r);
    }
    Ok(groups)
}

/// Runs many specs in parallel on all cores, calling `progress` after each.
pub fn run_all(
    specs: &[RunSpec],
    progress: impl Fn() + Sync,
) -> Result<Vec<(RunResult, Vec<TraceTick>)>, SimulateError> {
    specs
        .par_iter()
        .map(|s| {
            let r = run(s);
            progress();
            r
        })
        .collect()
}

/// Writes traces as JSON lines (one tick a line) or, for a `.csv` path, CSV
/// (one vessel-tick a row).
pub fn write_trace(
    w: &mut impl Write,
    csv: bool,
    runs: &[(RunResult, Vec<TraceTick>)],
) -> std::io::Result<()> {
    if csv {
        writeln!(
            w,
            "run,method,seed,t,coverage,vessel,x,y,heading,speed,target_x,target_y"
        )?;
    }
    for (k, (r, ticks)) in runs.iter().enumerate() {
        for tick in ticks {
            if csv {
                for (i, v) in tick.vessels.iter().enumerate() {
                    let (tx, ty) = v.target.map_or((String::new(), String::new()), |t| {
                        (format!("{:.3}", t[0]), format!("{:.3}", t[1]))
                    });
                    writeln!(
                        w,
                        "{k},{},{},{:.2},{:.5},{i},{:.3},{:.3},{:.4},{:.3},{tx},{ty}",
                        r.method, r.seed, tick.t, tick.coverage, v.x, v.y, v.heading, v.speed
                    )?;
                }
            } else {
                let line = serde_json::json!({
                    "run": k, "method": r.method, "seed": r.seed,
                    "t": tick.t, "coverage": tick.coverage, "vessels": tick.vessels,
                });
                writeln!(w, "{line}")?;
            }
        }
    }
    Ok(())
}

#[cfg(test)]
#[path = "tests.rs"]
mod tests;
