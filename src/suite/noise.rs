//! `usv-gcs simulate --suite noise`: what "99 % covered" is worth under
//! real position error. Every method on the standard suite's static 50 m
//! square and its area growing 30→50 m at 0.5 m/s, n ∈ {3, 5}, with the
//! boats' receivers erring as an EKF's output does (`crate::gnss`: a
//! slowly wandering error, τ = 60 s) at σ = 0, 0.5 and 2 m: the coverage
//! the planner claims (its footprint shrunk for the reported accuracy)
//! against what the sensors really saw along the true tracks, the time to
//! the claimed and to the true 99 %, and the path length from the filtered
//! reports against the true one.

use std::fmt::Write as _;

use serde::Serialize;

use crate::gnss::Gnss;
use crate::planner::{Extent, Method, PlannerConfig};
use crate::simulate::{RunSpec, SimulateError, Stat};

pub const FLEETS: [usize; 2] = [3, 5];
pub const SIGMAS: [f64; 3] = [0.0, 0.5, 2.0];
/// How much less than claimed the truth may be at the declaration.
pub const HONEST_SLACK: f64 = 0.005;

/// The scenarios: (name, initial side, growth m/s).
const SCENARIOS: [(&str, f64, f64); 2] = [("static50", 50.0, 0.0), ("dyn0.5", 30.0, 0.5)];

/// One (scenario, n, σ, method) cell.
#[derive(Clone, Debug, Serialize)]
pub struct NoiseCell {
    pub scenario: String,
    pub vessels: usize,
    pub sigma_m: f64,
    pub method: Method,
    pub runs: usize,
    pub completed: usize,
    /// Time to the declared (claimed) 99 %, s.
    pub t99: Option<Stat>,
    /// Time to the true 99 %, s.
    pub true_t99: Option<Stat>,
    /// True coverage when 99 % was declared.
    pub true_at_t99: Option<Stat>,
    /// Completed runs whose truth was at least the claim less
    /// [`HONEST_SLACK`] at the declaration.
    pub honest: usize,
    /// The lowest truth less claim at a declaration.
    pub worst_gap: f64,
    pub path_m: Option<Stat>,
    /// The largest |reported − true| / true path length of a run.
    pub path_error_max: f64,
}

#[derive(Clone, Debug, Serialize)]
pub struct NoiseSuite {
    pub seeds: u64,
    pub coverage_k: f64,
    pub cells: Vec<NoiseCell>,
    pub wall_s: f64,
}

/// Runs every scenario × fleet × σ × method × seed from `base`.
pub fn run(
    base: &PlannerConfig,
    methods: &[Method],
    seeds: u64,
    progress: impl Fn() + Sync,
    total: impl FnOnce(usize),
) -> Result<NoiseSuite, SimulateError> {
    let start = std::time::Instant::now();
    let per_scen = FLEETS.len() * SIGMAS.len();
    let point = |p: usize| {
        let (si, rest) = (p / per_scen, p % per_scen);
        (si, FLEETS[rest / SIGMAS.len()], SIGMAS[rest % SIGMAS.len()])
    };
    let groups = crate::simulate::run_points(
        SCENARIOS.len() * per_scen,
        methods,
        seeds,
        |p, m, seed| {
            let (si, n, sigma) = point(p);
            let (_, from, growth) = SCENARIOS[si];
            let cfg = PlannerConfig {
                area_initial: Extent::square(from),
                area_final: Extent::square(50.0),
                growth,
                ..base.clone()
            };
            let mut s = RunSpec::new(m, seed, n, cfg);
            s.gnss = Gnss {
                sigma_m: sigma,
                tau_s: Gnss::DEFAULT_TAU_S,
            };
            s.max_time = 1200.0;
            s
        },
        progress,
        total,
    )?;
    let cells = groups
        .into_iter()
        .map(|((p, mi), rs)| {
            let (si, n, sigma) = point(p);
            cell(SCENARIOS[si].0, n, sigma, methods[mi], &rs)
        })
        .collect();
    Ok(NoiseSuite {
        seeds,
        coverage_k: base.coverage_k,
        cells,
        wall_s: start.elapsed().as_secs_f64(),
    })
}

/// One point's runs as a row of the table.
fn cell(
    scenario: &str,
    vessels: usize,
    sigma_m: f64,
    method: Method,
    rs: &[crate::simulate::RunResult],
) -> NoiseCell {
    let gaps: Vec<f64> = rs
        .iter()
        .filter_map(|r| Some(r.honesty.true_at_t99? - r.honesty.claimed_at_t99?))
        .collect();
    NoiseCell {
        scenario: scenario.to_string(),
        vessels,
        sigma_m,
        method,
        runs: rs.len(),
        completed: rs.iter().filter(|r| r.completed).count(),
        t99: Stat::of(rs.iter().filter_map(|r| r.t99)),
        true_t99: Stat::of(rs.iter().filter_map(|r| r.honesty.true_t99)),
        true_at_t99: Stat::of(rs.iter().filter_map(|r| r.honesty.true_at_t99)),
        honest: gaps.iter().filter(|&&g| g >= -HONEST_SLACK).count(),
        worst_gap: gaps.iter().copied().fold(f64::INFINITY, f64::min),
        path_m: Stat::of(rs.iter().map(|r| r.path_length_total)),
        path_error_max: rs
            .iter()
            .map(|r| {
                (r.honesty.reported_path_m - r.path_length_total).abs()
                    / r.path_length_total.max(1e-9)
            })
            .fold(0.0, f64::max),
    }
}

impl NoiseSuite {
    /// Completed runs, and those honest at their declaration, with σ > 0.
    pub fn honest_share(&self) -> (usize, usize) {
        self.cells
            .iter()
            .filter(|c| c.sigma_m > 0.0)
            .fold((0, 0), |(n, h), c| (n + c.completed, h + c.honest))
    }

    /// The markdown table and its summary.
    // Long on purpose: the table, then its summary lines, in the order printed; it reads best whole.
    pub fn markdown(&self) -> String {
        let mut s = String::new();
        let _ = writeln!(
            s,
            "{} seeds per point, 1200 s allowed; receivers err as an EKF's output does (a wandering error, τ = 60 s, per-axis σ as given; the boats report σ as their accuracy); a boat claims cells within d_s − {}·σ of its reported position. t99 = median [IQR] time to the declared 99 %; true t99 = to 99 % of the final area really inside a sensor's footprint along the true tracks; true at 99 % = true coverage when 99 % was declared; honest = runs whose truth was at least the claim − {:.1} % then; path = true path length, path error = the largest |filtered reported − true| / true of a run.\n",
            self.seeds,
            self.coverage_k,
            HONEST_SLACK * 100.0
        );
        let _ = writeln!(
            s,
            "| scenario | n | σ [m] | method | done | t99 [s] | true t99 [s] | true at 99 % | worst truth − claim | honest | path [m] | path error |"
        );
        let _ = writeln!(s, "|---|---|---|---|---|---|---|---|---|---|---|---|");
        let stat = |t: &Option<Stat>, scale: f64, p: usize| {
            t.map_or("–".into(), |t| {
                format!(
                    "{:.p$} [{:.p$}–{:.p$}]",
                    t.median * scale,
                    t.q1 * scale,
                    t.q3 * scale
                )
            })
        };
        for c in &self.cells {
            let gap = if c.worst_gap.is_finite() {
                format!("{:+.2} %", c.worst_gap * 100.0)
            } else {
                "–".into()
            };
            let _ = writeln!(
                s,
                "| {} | {} | {} | {} | {}/{} | {} | {} | {} | {} | {}/{} | {} | {:.1} % |",
                c.scenario,
                c.vessels,
                c.sigma_m,
                c.method,
                c.completed,
                c.runs,
                stat(&c.t99, 1.0, 1),
                stat(&c.true_t99, 1.0, 1),
                stat(&c.true_at_t99, 100.0, 2),
                gap,
                c.honest,
                c.completed,
                stat(&c.path_m, 1.0, 0),
                c.path_error_max * 100.0,
            );
        }
        let (n, h) = self.honest_share();
        let _ = writeln!(
            s,
            "\n- with position error (σ > 0): true coverage ≥ claimed − {:.1} % at the declaration in {h} of {n} completed runs ({:.1} %)",
            HONEST_SLACK * 100.0,
            100.0 * h as f64 / n.max(1) as f64
        );
        for sigma in SIGMAS.iter().filter(|&&s| s > 0.0) {
            // what honesty costs: the declared t99 over the σ = 0 one, per
            // scenario, n and method (medians)
            let ratios: Vec<f64> = self
                .cells
                .iter()
                .filter(|c| c.sigma_m == *sigma)
                .filter_map(|c| {
                    let clean = self.cells.iter().find(|d| {
                        d.sigma_m == 0.0
                            && d.scenario == c.scenario
                            && d.vessels == c.vessels
                            && d.method == c.method
                    })?;
                    Some(c.t99?.median / clean.t99?.median)
                })
                .collect();
            if let Some(r) = Stat::of(ratios) {
                let _ = writeln!(
                    s,
                    "- σ = {sigma} m: declared t99 over the same point's σ = 0 t99: median {:.2} [{:.2}–{:.2}]",
                    r.median, r.q1, r.q3
                );
            }
        }
        s
    }
}
