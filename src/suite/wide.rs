//! `usv-gcs simulate --suite wide`: every method on a grid much wider than
//! the standard suite's twelve points — fleets of 1 to 30, squares and 1:4
//! rectangles lying both ways, real-water outlines, sensing ranges of 3 to
//! 10 m, communication ranges of 5 to 40 m, static areas and areas growing
//! at 0.25 to 2 m/s — with, at every point, the live default's margin over
//! the best of the other methods and every method's separation.
//!
//! The points are drawn once from the full factorial of those levels by a
//! fixed seed (so they are the same in every version) and split in two
//! halves: `tune` (even ids) and `holdout` (odd ids). Planner changes are
//! tuned on the first half only; the second says whether they generalise.

use std::fmt::Write as _;
use std::sync::Arc;

use rand_chacha::ChaCha8Rng;
use rand_chacha::rand_core::{RngCore, SeedableRng};
use serde::Serialize;

use crate::planner::{Extent, Method, PlannerConfig};
use crate::simulate::{RunResult, RunSpec, SimulateError, Stat, Water};

/// The method a live mission runs unless told otherwise.
pub const DEFAULT: Method = Method::Central;

/// The grid's levels.
const FLEETS: [usize; 7] = [1, 2, 4, 8, 12, 20, 30];
const SENSING: [f64; 3] = [3.0, 5.0, 10.0];
const COMMS: [f64; 3] = [5.0, 15.0, 40.0];
const GROWTH: [f64; 4] = [0.0, 0.25, 1.0, 2.0];
/// Rectangles drawn from: (name, east–west, north–south side, m).
const SHAPES: [(&str, f64, f64); 5] = [
    ("square60", 60.0, 60.0),
    ("square100", 100.0, 100.0),
    ("tall40x160", 40.0, 160.0),
    ("wide160x40", 160.0, 40.0),
    ("tall25x100", 25.0, 100.0),
];
/// Rectangle points drawn, and the seed they are drawn with.
const RECT_POINTS: usize = 48;
const GRID_SEED: u64 = 0x57_1DE;
/// Real-water points: (area of the water suite, fleet size).
const WATER_POINTS: [(&str, usize); 4] = [
    ("island-lake.geojson", 3),
    ("island-lake.geojson", 8),
    ("concave-bay.geojson", 2),
    ("concave-bay.geojson", 6),
];
/// Mission time each run is given, s.
pub const MAX_TIME_S: f64 = 1800.0;

/// One point of the grid.
#[derive(Clone, Debug, Serialize)]
pub struct Point {
    pub id: usize,
    /// "tune" or "holdout".
    pub split: &'static str,
    pub area: String,
    pub vessels: usize,
    pub d_s: f64,
    pub d_c: f64,
    /// Growth of each side, m/s (from half the final sides; 0: static).
    pub growth: f64,
    #[serde(skip)]
    cfg: PlannerConfig,
    #[serde(skip)]
    water: Option<Arc<Water>>,
}

/// The points, the same in every version: rectangles drawn from the
/// factorial by [`GRID_SEED`], then the real-water points.
pub fn points(base: &PlannerConfig) -> Result<Vec<Point>, String> {
    let mut rng = ChaCha8Rng::seed_from_u64(GRID_SEED);
    let mut out = Vec::new();
    let mut seen = std::collections::HashSet::new();
    let mut pick = |k: usize| (rng.next_u64() % k as u64) as usize;
    while out.len() < RECT_POINTS {
        let shape = pick(SHAPES.len());
        let n = FLEETS[pick(FLEETS.len())];
        let ds = pick(SENSING.len());
        let dc = pick(COMMS.len());
        let g = pick(GROWTH.len());
        if !seen.insert((shape, n, ds, dc, g)) {
            continue;
        }
        let (name, w, h) = SHAPES[shape];
        let mut cfg = base.clone();
        cfg.d_s = SENSING[ds];
        cfg.d_c = COMMS[dc];
        cfg.area_final = Extent { w, h };
        cfg.growth = GROWTH[g];
        cfg.area_initial = if cfg.growth > 0.0 {
            Extent {
                w: w / 2.0,
                h: h / 2.0,
            }
        } else {
            cfg.area_final
        };
        out.push(point(out.len(), name.to_string(), n, cfg, None));
    }
    let areas = super::water::areas()?;
    for (name, n) in WATER_POINTS {
        let (_, cfg, w) = areas
            .iter()
            .find(|a| a.0 == name)
            .ok_or_else(|| format!("{name}: not a water-suite area"))?;
        out.push(point(
            out.len(),
            name.to_string(),
            n,
            cfg.clone(),
            Some(w.clone()),
        ));
    }
    Ok(out)
}

fn point(
    id: usize,
    area: String,
    vessels: usize,
    cfg: PlannerConfig,
    water: Option<Arc<Water>>,
) -> Point {
    Point {
        id,
        split: if id % 2 == 0 { "tune" } else { "holdout" },
        area,
        vessels,
        d_s: cfg.d_s,
        d_c: cfg.d_c,
        growth: cfg.growth,
        cfg,
        water,
    }
}

/// One method at one point.
#[derive(Clone, Debug, Serialize)]
pub struct Entry {
    pub method: Method,
    pub runs: usize,
    pub completed: usize,
    /// Median time to 99 % with a run that did not get there counted as
    /// never (None when half or more did not).
    pub t99: Option<f64>,
    pub t99_iqr: Option<Stat>,
    /// Median final coverage, fraction.
    pub coverage: f64,
    /// Share of runs whose boats came under 3 m after the opening.
    pub under_3m: f64,
    /// The closest two boats came after the opening in any run, m.
    pub closest_m: f64,
    /// Median t99 / LB* over the runs that reached 99 % (how far from the
    /// lower bound: BEYOND.md's LB*, the growth's end and the last ring).
    pub t99_over_lb: Option<f64>,
    /// Median overlap (cells swept by each boat over cells covered; 1: no
    /// cell seen twice): the re-visits.
    pub overlap: Option<f64>,
}

/// A point's results, and the default's margin over the best other method.
#[derive(Clone, Debug, Serialize)]
pub struct Row {
    pub point: Point,
    pub entries: Vec<Entry>,
    /// The best other method by (t99, coverage).
    pub best_other: Option<Method>,
    /// The default's t99 over the best other's (≤ 1: the default is at or
    /// below every other method). None when either did not reach 99 %.
    pub margin: Option<f64>,
    /// The default is at or below every other method here.
    pub default_wins: bool,
}

/// Everything the wide suite measured.
#[derive(Clone, Debug, Serialize)]
pub struct WideSuite {
    pub seeds: u64,
    pub rows: Vec<Row>,
    pub wall_s: f64,
}

/// The median of `xs`, infinities included (None for an empty list).
fn median(mut xs: Vec<f64>) -> Option<f64> {
    if xs.is_empty() {
        return None;
    }
    xs.sort_by(f64::total_cmp);
    let k = xs.len();
    Some(if k % 2 == 1 {
        xs[k / 2]
    } else {
        (xs[k / 2 - 1] + xs[k / 2]) / 2.0
    })
}

fn entry(method: Method, rs: &[RunResult], cfg: &PlannerConfig) -> Entry {
    let t = median(rs.iter().map(|r| r.t99.unwrap_or(f64::INFINITY)).collect())
        .filter(|t| t.is_finite());
    let seps: Vec<f64> = rs
        .iter()
        .map(|r| r.min_separation_after_opening)
        .filter(|s| s.is_finite())
        .collect();
    Entry {
        method,
        runs: rs.len(),
        completed: rs.iter().filter(|r| r.completed).count(),
        t99: t,
        t99_iqr: Stat::of(rs.iter().filter_map(|r| r.t99)),
        coverage: median(rs.iter().map(|r| r.final_coverage).collect()).unwrap_or(0.0),
        under_3m: if seps.is_empty() {
            0.0
        } else {
            seps.iter().filter(|&&s| s < 3.0).count() as f64 / seps.len() as f64
        },
        closest_m: seps.iter().copied().fold(f64::INFINITY, f64::min),
        t99_over_lb: median(
            rs.iter()
                .filter_map(|r| Some(r.t99? / super::lb_star(r, cfg)))
                .collect(),
        ),
        overlap: median(rs.iter().map(|r| r.overlap).collect()),
    }
}

/// Better of two entries: the earlier t99, else (neither got there) the
/// higher coverage.
fn better(a: &Entry, b: &Entry) -> std::cmp::Ordering {
    match (a.t99, b.t99) {
        (Some(x), Some(y)) => x.total_cmp(&y),
        (Some(_), None) => std::cmp::Ordering::Less,
        (None, Some(_)) => std::cmp::Ordering::Greater,
        (None, None) => b.coverage.total_cmp(&a.coverage),
    }
}

fn row(point: Point, entries: Vec<Entry>) -> Row {
    let def = entries.iter().find(|e| e.method == DEFAULT);
    let best = entries
        .iter()
        .filter(|e| e.method != DEFAULT)
        .min_by(|a, b| better(a, b));
    let margin = match (def.and_then(|d| d.t99), best.and_then(|b| b.t99)) {
        (Some(d), Some(b)) => Some(d / b.max(1e-9)),
        _ => None,
    };
    let default_wins = match (def, best) {
        (Some(d), Some(b)) => better(d, b) != std::cmp::Ordering::Greater,
        (Some(_), None) => true,
        _ => false,
    };
    Row {
        best_other: best.map(|b| b.method),
        margin,
        default_wins,
        point,
        entries,
    }
}

/// Runs every point × method × seed.
pub fn run(
    base: &PlannerConfig,
    methods: &[Method],
    seeds: u64,
    progress: impl Fn() + Sync,
    total: impl FnOnce(usize),
) -> Result<WideSuite, SimulateError> {
    let start = std::time::Instant::now();
    let pts = points(base).map_err(SimulateError::Init)?;
    let groups = crate::simulate::run_points(
        pts.len(),
        methods,
        seeds,
        |pi, m, seed| {
            let p = &pts[pi];
            let mut s = RunSpec::new(m, seed, p.vessels, p.cfg.clone());
            s.water = p.water.clone();
            s.max_time = MAX_TIME_S;
            s
        },
        progress,
        total,
    )?;
    let mut per_point: Vec<Vec<Entry>> = vec![Vec::new(); pts.len()];
    for ((pi, mi), rs) in groups {
        per_point[pi].push(entry(methods[mi], &rs, &pts[pi].cfg));
    }
    let rows = pts
        .into_iter()
        .zip(per_point)
        .map(|(p, es)| row(p, es))
        .collect();
    Ok(WideSuite {
        seeds,
        rows,
        wall_s: start.elapsed().as_secs_f64(),
    })
}

impl WideSuite {
    /// The table, one row a point, then what the default loses and where
    /// boats came closer than 3 m.
    pub fn markdown(&self) -> String {
        let methods: Vec<Method> = self
            .rows
            .first()
            .map(|r| r.entries.iter().map(|e| e.method).collect())
            .unwrap_or_default();
        let mut s = String::new();
        let _ = writeln!(
            s,
            "{} seeds per point, {MAX_TIME_S:.0} s of mission time each; t99 = median time to 99 % of the final area (a run that did not get there counts as never; `–` then, with the median final coverage); margin = {DEFAULT}'s t99 over the best other method's (≤ 1.00: {DEFAULT} at or below every other); < 3 m = share of {DEFAULT}'s runs with two boats under 3 m after the opening (the first moment every pair stood 3 m apart; a run that never got there counts from its start); t99/LB* and overlap = {DEFAULT}'s medians (LB*: BEYOND.md's bound with the growth's end and the last ring; overlap: cells swept by each boat over cells covered, 1 = nothing seen twice). Growing areas grow from half their final sides.\n",
            self.seeds
        );
        let names: Vec<String> = methods.iter().map(|m| m.to_string()).collect();
        let _ = writeln!(
            s,
            "| id | split | area | n | d_s | d_c | growth | {} | best other | margin | < 3 m | t99/LB* | overlap |",
            names.join(" | ")
        );
        let _ = writeln!(s, "|{}", "---|".repeat(12 + methods.len()));
        for r in &self.rows {
            let p = &r.point;
            let cols: Vec<String> = r
                .entries
                .iter()
                .map(|e| match e.t99 {
                    Some(t) => format!("{t:.0}"),
                    None => format!("– ({:.0} %)", e.coverage * 100.0),
                })
                .collect();
            let def = r.entries.iter().find(|e| e.method == DEFAULT);
            let margin = match (r.margin, r.default_wins) {
                (Some(m), _) => format!("{m:.2}"),
                (None, true) => "wins".to_string(),
                (None, false) => "loses".to_string(),
            };
            let sep = match def {
                Some(d) if p.vessels > 1 => format!("{:.0} %", d.under_3m * 100.0),
                _ => "–".to_string(),
            };
            let _ = writeln!(
                s,
                "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
                p.id,
                p.split,
                p.area,
                p.vessels,
                p.d_s,
                p.d_c,
                p.growth,
                cols.join(" | "),
                r.best_other.map_or("–".to_string(), |m| m.to_string()),
                margin,
                sep,
                def.and_then(|d| d.t99_over_lb)
                    .map_or("–".to_string(), |x| format!("{x:.2}")),
                def.and_then(|d| d.overlap)
                    .map_or("–".to_string(), |x| format!("{x:.2}")),
            );
        }
        s.push('\n');
        for line in self.summary() {
            let _ = writeln!(s, "- {line}");
        }
        s
    }

    /// How near the default comes to LB*, as one line (None if it completes
    /// nowhere).
    fn bound_line(&self) -> Option<String> {
        let ratios: Vec<(usize, f64)> = self
            .rows
            .iter()
            .filter_map(|r| {
                let d = r.entries.iter().find(|e| e.method == DEFAULT)?;
                Some((r.point.id, d.t99_over_lb?))
            })
            .collect();
        if ratios.is_empty() {
            return None;
        }
        let near = ratios.iter().filter(|(_, x)| *x <= 1.3).count();
        let far: Vec<String> = ratios
            .iter()
            .filter(|(_, x)| *x > 2.0)
            .map(|(id, x)| format!("{id} ({x:.2})"))
            .collect();
        Some(format!(
            "{DEFAULT}'s t99/LB*: at most 1.3 at {near} of the {} points it completes, median {:.2}; above 2 at {}",
            ratios.len(),
            median(ratios.iter().map(|r| r.1).collect()).unwrap_or(f64::NAN),
            if far.is_empty() {
                "none".to_string()
            } else {
                far.join(", ")
            }
        ))
    }

    /// What the table says, as lines: the default's wins per split, every
    /// point it loses and by how much, and each method's separation.
    pub fn summary(&self) -> Vec<String> {
        let mut out = Vec::new();
        for split in ["tune", "holdout"] {
            let rows: Vec<&Row> = self
                .rows
                .iter()
                .filter(|r| r.point.split == split)
                .collect();
            let wins = rows.iter().filter(|r| r.default_wins).count();
            out.push(format!(
                "{split}: {DEFAULT} at or below every other method at {wins} of {} points",
                rows.len()
            ));
        }
        out.extend(self.bound_line());
        for r in self.rows.iter().filter(|r| !r.default_wins) {
            let p = &r.point;
            let by = match r.margin {
                Some(m) => format!("{:+.1} % slower", (m - 1.0) * 100.0),
                None => "did not reach 99 % where it did".to_string(),
            };
            out.push(format!(
                "{DEFAULT} loses at {} ({}, {}, n={}, d_s={}, d_c={}, growth {}): {by} than {}",
                p.id,
                p.split,
                p.area,
                p.vessels,
                p.d_s,
                p.d_c,
                p.growth,
                r.best_other.map_or("–".to_string(), |m| m.to_string())
            ));
        }
        let methods: Vec<Method> = self
            .rows
            .first()
            .map(|r| r.entries.iter().map(|e| e.method).collect())
            .unwrap_or_default();
        for m in methods {
            let es: Vec<(&Entry, usize)> = self
                .rows
                .iter()
                .filter(|r| r.point.vessels > 1)
                .filter_map(|r| {
                    r.entries
                        .iter()
                        .find(|e| e.method == m)
                        .map(|e| (e, r.point.vessels))
                })
                .collect();
            let runs: usize = es.iter().map(|(e, _)| e.runs).sum();
            let under: f64 = es.iter().map(|(e, _)| e.under_3m * e.runs as f64).sum();
            let closest = es
                .iter()
                .map(|(e, _)| e.closest_m)
                .fold(f64::INFINITY, f64::min);
            let big: Vec<&(&Entry, usize)> = es.iter().filter(|(_, n)| *n > 10).collect();
            let big_runs: usize = big.iter().map(|(e, _)| e.runs).sum();
            let big_under: f64 = big.iter().map(|(e, _)| e.under_3m * e.runs as f64).sum();
            out.push(format!(
                "{m}: under 3 m after the opening in {:.0} of {runs} multi-boat runs ({:.0} of {big_runs} with more than 10 boats), closest {closest:.2} m",
                under, big_under
            ));
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_grid_is_wide_fixed_and_split_in_halves() {
        let base = PlannerConfig::default();
        let a = points(&base).unwrap();
        let b = points(&base).unwrap();
        assert_eq!(a.len(), RECT_POINTS + WATER_POINTS.len());
        let key = |p: &Point| (p.area.clone(), p.vessels, p.d_s, p.d_c, p.growth);
        assert_eq!(
            a.iter().map(key).collect::<Vec<_>>(),
            b.iter().map(key).collect::<Vec<_>>()
        );
        // every level of every axis appears, and both splits have points
        for n in FLEETS {
            assert!(a.iter().any(|p| p.vessels == n), "fleet {n}");
        }
        for d in SENSING {
            assert!(a.iter().any(|p| p.d_s == d), "d_s {d}");
        }
        for d in COMMS {
            assert!(a.iter().any(|p| p.d_c == d), "d_c {d}");
        }
        for g in GROWTH {
            assert!(a.iter().any(|p| p.growth == g), "growth {g}");
        }
        for (name, ..) in SHAPES {
            assert!(a.iter().any(|p| p.area == name), "{name}");
        }
        assert_eq!(
            a.iter().filter(|p| p.split == "holdout").count(),
            a.len() / 2
        );
    }

    #[test]
    fn a_default_that_never_gets_there_loses_and_is_listed() {
        let e = |method, t99: Option<f64>, coverage| Entry {
            method,
            runs: 3,
            completed: t99.map_or(0, |_| 3),
            t99,
            t99_iqr: None,
            coverage,
            under_3m: 0.0,
            closest_m: 5.0,
            t99_over_lb: t99.map(|t| t / 200.0),
            overlap: Some(1.1),
        };
        let base = PlannerConfig::default();
        let p = points(&base).unwrap().remove(0);
        let lost = row(
            p.clone(),
            vec![e(Method::Paper, Some(300.0), 1.0), e(DEFAULT, None, 0.97)],
        );
        assert!(!lost.default_wins);
        assert_eq!(lost.margin, None);
        let won = row(
            p,
            vec![
                e(Method::Paper, Some(300.0), 1.0),
                e(DEFAULT, Some(240.0), 1.0),
            ],
        );
        assert!(won.default_wins);
        assert_eq!(won.margin, Some(0.8));
        let suite = WideSuite {
            seeds: 3,
            rows: vec![lost, won],
            wall_s: 1.0,
        };
        let md = suite.markdown();
        assert!(
            md.contains("did not reach 99 % where it did than paper"),
            "{md}"
        );
        assert!(md.contains("| 0.80 |"), "{md}");
        // the default's distance from the bound, per point and summed up
        assert!(md.contains("| 1.20 | 1.10 |"), "{md}");
        assert!(
            md.contains("t99/LB*: at most 1.3 at 1 of the 1 points it completes, median 1.20"),
            "{md}"
        );
    }
}
