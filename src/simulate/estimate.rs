//! The rehearsal before a start: the mission run headless from where its
//! boats are now, with the same planner and the same boat model as
//! `simulate`, a few times (the boats' starts moved by a metre or two, as
//! the next seconds will move them), beside the lawnmower's run. The
//! operator sees the expected time to 99 %, each boat's path and the
//! coverage curve before committing the fleet; a boat too far from the
//! area refuses the estimate as it would refuse the start, one merely far
//! is a warning (its transit is in the figures).

use rand_chacha::ChaCha8Rng;
use rand_chacha::rand_core::{RngCore, SeedableRng};
use serde::Serialize;

use super::{InitialState, RunResult, RunSpec, Water};
use crate::geo::LatLon;
use crate::mission::MissionError;
use crate::mission::spec::Resolved;
use crate::planner::Method;

/// Runs per method.
pub const RUNS: usize = 3;
/// Simulated time a rehearsal may take, s.
pub const MAX_TIME_S: f64 = 3_600.0;
/// Computing time a rehearsal may take, all its runs together.
pub const BUDGET: std::time::Duration = std::time::Duration::from_secs(30);
/// Boats farther than this from the area are named in a warning, m.
pub const FAR_M: f64 = 100.0;

/// A bound on computing: a moment, and the asker's going away (a request
/// whose client left, or that timed out, is cancelled).
#[derive(Clone, Debug)]
pub struct Budget {
    pub until: std::time::Instant,
    pub stop: tokio_util::sync::CancellationToken,
}

impl Budget {
    /// Whether the work must stop now.
    pub fn over(&self) -> bool {
        self.stop.is_cancelled() || std::time::Instant::now() > self.until
    }
}

/// Median and range of a figure over the runs.
#[derive(Clone, Debug, PartialEq, Serialize, utoipa::ToSchema)]
pub struct Spread {
    pub median: f64,
    pub min: f64,
    pub max: f64,
}

impl Spread {
    fn of(mut xs: Vec<f64>) -> Option<Spread> {
        if xs.is_empty() {
            return None;
        }
        xs.sort_by(f64::total_cmp);
        let r = |x: f64| (x * 10.0).round() / 10.0;
        Some(Spread {
            median: r(xs[xs.len() / 2]),
            min: r(xs[0]),
            max: r(xs[xs.len() - 1]),
        })
    }
}

/// One method's rehearsal.
#[derive(Clone, Debug, Serialize, utoipa::ToSchema)]
pub struct Rehearsal {
    pub method: Method,
    /// Runs that reached 99 % of the final area within [`MAX_TIME_S`].
    pub completed: usize,
    pub runs: usize,
    /// Time to 99 %, s, over the completed runs.
    pub t99_s: Option<Spread>,
    /// Path per boat (the median run's), m, in the order of `boats`.
    pub path_m: Vec<f64>,
    pub path_total_m: Spread,
    /// The median run's coverage of the final area, percent, at each whole
    /// second up to its end (its t99 comes after the last sample).
    pub curve: Vec<f32>,
}

/// What a start from here is expected to give.
#[derive(Clone, Debug, Serialize, utoipa::ToSchema)]
pub struct Estimate {
    /// The boats a start would take, and how far each is from the area, m.
    pub boats: Vec<u8>,
    pub distance_m: Vec<f64>,
    /// The mission's own method, and the lawnmower beside it.
    pub plan: Rehearsal,
    pub lawnmower: Option<Rehearsal>,
    pub warnings: Vec<String>,
}

/// Rehearses `resolved` from the boats' positions (sysid, where it is).
/// CPU-heavy: run it off the async workers.
pub fn estimate(
    resolved: &Resolved,
    boats: &[(u8, LatLon)],
    stop: tokio_util::sync::CancellationToken,
) -> Result<Estimate, MissionError> {
    if boats.is_empty() {
        return Err(MissionError::Conflict(
            "no boat is connected with a position".into(),
        ));
    }
    let (distance_m, mut warnings) = distances(resolved, boats)?;
    let starts: Vec<(f64, f64)> = boats
        .iter()
        .map(|&(_, p)| resolved.frame.to_local(p))
        .collect();
    let water = Water::of(resolved).map(std::sync::Arc::new);
    let method = resolved.spec.method;
    // a huge area or fleet must not hold a worker for minutes: the runs
    // share a budget, checked before each run's set-up and every 16 ticks
    // in it, and end when the request goes away; what it cut short is said
    let budget = Budget {
        until: std::time::Instant::now() + BUDGET,
        stop,
    };
    let mut cut: Vec<String> = Vec::new();
    let rehearse = Rehearse {
        resolved,
        starts: &starts,
        water: &water,
        budget: &budget,
    };
    let plan = rehearse.run(method, &mut cut)?.ok_or_else(|| {
        MissionError::Conflict("the rehearsal was stopped before its first run".into())
    })?;
    // the lawnmower knows no keep-out zones or islands: it is the
    // baseline for open water only
    let lawnmower = if method != Method::Lawnmower && resolved.water.is_none() {
        rehearse.run(Method::Lawnmower, &mut cut)?
    } else {
        None
    };
    if !cut.is_empty() {
        warnings.push(format!(
            "the rehearsal was cut short after {} s of computing (a large area or fleet; its figures are partial): {}",
            BUDGET.as_secs(),
            cut.join("; ")
        ));
    }
    if plan.completed < plan.runs {
        warnings.push(format!(
            "{} of {} rehearsals did not reach 99 % within {:.0} min",
            plan.runs - plan.completed,
            plan.runs,
            MAX_TIME_S / 60.0
        ));
    }
    Ok(Estimate {
        boats: boats.iter().map(|b| b.0).collect(),
        distance_m,
        plan,
        lawnmower,
        warnings,
    })
}

/// What each of a rehearsal's runs shares.
struct Rehearse<'a> {
    resolved: &'a Resolved,
    starts: &'a [(f64, f64)],
    water: &'a Option<std::sync::Arc<Water>>,
    budget: &'a Budget,
}

impl Rehearse<'_> {
    /// Up to [`RUNS`] runs of `m`, each begun only while the budget lasts;
    /// what it cut short is said in `cut`. None if not one was begun.
    fn run(&self, m: Method, cut: &mut Vec<String>) -> Result<Option<Rehearsal>, MissionError> {
        let mut results = Vec::with_capacity(RUNS);
        for seed in 0..RUNS as u64 {
            if self.budget.over() {
                break;
            }
            let n = self.starts.len();
            let mut spec = RunSpec::new(m, seed, n, self.resolved.cfg.clone());
            spec.init = Some(jittered(self.starts, seed));
            spec.max_time = MAX_TIME_S;
            spec.water = self.water.clone();
            spec.deadline = Some(self.budget.clone());
            let (r, _) =
                super::run(&spec).map_err(|e| MissionError::Internal(format!("rehearsal: {e}")))?;
            results.push(r);
        }
        if self.budget.over() {
            let reached = results.last().map_or(0.0, |r| r.sim_time);
            cut.push(format!(
                "{m}: {} of {RUNS} runs begun, the last to t = {reached:.0} s",
                results.len()
            ));
        }
        Ok((!results.is_empty()).then(|| summarise(m, results)))
    }
}

/// How far each boat is from the area; refused for one too far (as the
/// start would be), a warning for one merely far.
fn distances(
    resolved: &Resolved,
    boats: &[(u8, LatLon)],
) -> Result<(Vec<f64>, Vec<String>), MissionError> {
    let limit = resolved.max_distance_m();
    let distance_m: Vec<f64> = boats
        .iter()
        .map(|&(_, p)| resolved.distance_to_area(p))
        .collect();
    let far: Vec<String> = boats
        .iter()
        .zip(&distance_m)
        .filter(|(_, d)| **d > limit)
        .map(|((s, _), d)| format!("vessel {s} is {:.1} km away", d / 1000.0))
        .collect();
    if !far.is_empty() {
        return Err(MissionError::Conflict(format!(
            "{}: a mission starts only with boats within {:.1} km of its area",
            far.join("; "),
            limit / 1000.0
        )));
    }
    let warnings: Vec<String> = boats
        .iter()
        .zip(&distance_m)
        .filter(|(_, d)| **d > FAR_M)
        .map(|((s, _), d)| {
            format!("vessel {s} is {d:.0} m from the area: its transit is in the estimate")
        })
        .collect();
    Ok((distance_m, warnings))
}

/// The starts, each moved up to a metre and a half (none for seed 0).
fn jittered(starts: &[(f64, f64)], seed: u64) -> Vec<InitialState> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut u = || ((rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0;
    let k = if seed == 0 { 0.0 } else { 1.5 };
    starts
        .iter()
        .map(|&(x, y)| InitialState {
            x: x + k * u(),
            y: y + k * u(),
            vx: 0.0,
            vy: 0.0,
        })
        .collect()
}

fn summarise(method: Method, mut runs: Vec<RunResult>) -> Rehearsal {
    let n = runs.len();
    let t99: Vec<f64> = runs.iter().filter_map(|r| r.t99).collect();
    let totals: Vec<f64> = runs.iter().map(|r| r.path_length_total).collect();
    // the median run: by t99 (a run that never completed counts as last)
    runs.sort_by(|a, b| {
        let key = |r: &RunResult| r.t99.unwrap_or(f64::INFINITY);
        key(a).total_cmp(&key(b))
    });
    let median = &runs[n / 2];
    Rehearsal {
        method,
        completed: t99.len(),
        runs: n,
        t99_s: Spread::of(t99),
        path_m: median
            .path_length
            .iter()
            .map(|p| (p * 10.0).round() / 10.0)
            .collect(),
        path_total_m: Spread::of(totals).unwrap_or(Spread {
            median: 0.0,
            min: 0.0,
            max: 0.0,
        }),
        curve: median.final_curve.clone(),
    }
}
