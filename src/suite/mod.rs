//! `usv-gcs simulate --suite standard`: every method on the standard
//! scenarios (static 50×50 m; growing 30→50 m at 0.5 and at 1.0 m/s) for
//! n ∈ {1, 2, 3, 5, 8, 10} over 20 seeds, in parallel; a markdown table
//! against the lower bound LB* of BEYOND.md and two SVG plots: time to 99 %
//! against fleet size per scenario (the paper's Fig. 8) and coverage against
//! time for n = 5 (Fig. 7).

pub mod liveness;
pub mod noise;
pub mod water;
pub mod wide;

#[cfg(test)]
mod polygons_tests;

use std::fmt::Write as _;

use serde::Serialize;

use crate::planner::{Extent, Method, PlannerConfig};
use crate::simulate::{RunResult, RunSpec, SimulateError, Stat};

pub const FLEETS: [usize; 6] = [1, 2, 3, 5, 8, 10];

/// One scenario of the suite.
#[derive(Clone, Debug)]
pub struct Scenario {
    pub name: &'static str,
    pub cfg: PlannerConfig,
}

/// The three standard scenarios (on top of `base`, e.g. `--set` values).
pub fn scenarios(base: &PlannerConfig) -> Vec<Scenario> {
    let mut stat = base.clone();
    stat.area_initial = Extent::square(50.0);
    stat.area_final = Extent::square(50.0);
    stat.growth = 0.0;
    let mut slow = base.clone();
    slow.area_initial = Extent::square(30.0);
    slow.area_final = Extent::square(50.0);
    slow.growth = 0.5;
    let mut fast = slow.clone();
    fast.growth = 1.0;
    vec![
        Scenario {
            name: "static50",
            cfg: stat,
        },
        Scenario {
            name: "dyn0.5",
            cfg: slow,
        },
        Scenario {
            name: "dyn1.0",
            cfg: fast,
        },
    ]
}

/// LB* of one run (BEYOND.md): the largest of the area bound LB, the end
/// of growth, and the last-ring bound `t_last + (R − allowed − (2·d_s/cell)·n)
/// / ((U_max/cell)·n)` (R cells arrive at t_last; `allowed` may stay
/// uncovered at completion; a vessel senses at most a 2·d_s chord at once
/// and then U_max/cell new ring cells a second).
pub fn lb_star(r: &RunResult, cfg: &PlannerConfig) -> f64 {
    let final_cells = (cfg.area_final.w / cfg.cell).round() * (cfg.area_final.h / cfg.cell).round();
    let n = r.vessels as f64;
    let (ring, t_last) = r.last_ring;
    let mut lb = r.lower_bound.max(r.growth_end);
    if ring > 0 {
        let allowed = (1.0 - cfg.completion) * final_cells;
        let chord = 2.0 * cfg.d_s / cfg.cell;
        let rate = cfg.u_max / cfg.cell;
        let left = (ring as f64 - allowed - chord * n).max(0.0);
        lb = lb.max(t_last + left / (rate * n));
    }
    lb
}

/// The figures of one (scenario, n, method) cell of the table.
#[derive(Clone, Debug, Serialize)]
pub struct Cell {
    pub scenario: String,
    pub vessels: usize,
    pub method: Method,
    pub runs: usize,
    pub completed: usize,
    pub t99: Option<Stat>,
    pub t99_over_lb_star: Option<Stat>,
    pub lb_star: Option<Stat>,
    pub path_length: Option<Stat>,
    pub overlap: Option<Stat>,
    pub min_sep_after_open: Option<Stat>,
    pub min_sep_after_open_min: f64,
    /// Share of runs whose separation after the opening dipped under 3 m / 1 m.
    pub under_3m: f64,
    pub under_1m: f64,
    /// Median coverage of the current area (percent) at each second.
    #[serde(skip)]
    pub curve: Vec<f32>,
}

/// Everything the suite measured.
#[derive(Clone, Debug, Serialize)]
pub struct SuiteResult {
    pub seeds: u64,
    pub methods: Vec<Method>,
    pub cells: Vec<Cell>,
    pub wall_s: f64,
}

/// Runs the suite: every scenario × fleet size × method × seed.
// Long on purpose: the suite's grid of scenarios, runs and lower bounds, in order.
pub fn run(
    base: &PlannerConfig,
    methods: &[Method],
    seeds: u64,
    progress: impl Fn() + Sync,
    total: impl FnOnce(usize),
) -> Result<SuiteResult, SimulateError> {
    let start = std::time::Instant::now();
    let scen = scenarios(base);
    let point = |p: usize| (p / FLEETS.len(), FLEETS[p % FLEETS.len()]);
    let groups = crate::simulate::run_points(
        scen.len() * FLEETS.len(),
        methods,
        seeds,
        |p, m, seed| {
            let (si, n) = point(p);
            RunSpec::new(m, seed, n, scen[si].cfg.clone())
        },
        progress,
        total,
    )?;
    let mut cells = Vec::new();
    for ((p, mi), rs) in groups {
        let (si, n) = point(p);
        let cfg = &scen[si].cfg;
        let lbs: Vec<f64> = rs.iter().map(|r| lb_star(r, cfg)).collect();
        let seps: Vec<f64> = rs.iter().map(|r| r.min_separation_after_opening).collect();
        let finite_seps: Vec<f64> = seps.iter().copied().filter(|s| s.is_finite()).collect();
        let share = |lim: f64| {
            if finite_seps.is_empty() {
                0.0
            } else {
                finite_seps.iter().filter(|&&s| s < lim).count() as f64 / finite_seps.len() as f64
            }
        };
        let len = rs.iter().map(|r| r.coverage_curve.len()).max().unwrap_or(0);
        let curve = (0..len)
            .map(|k| {
                // a finished run stays at its final coverage
                let at: Vec<f64> = rs
                    .iter()
                    .map(|r| {
                        r.coverage_curve
                            .get(k)
                            .or(r.coverage_curve.last())
                            .copied()
                            .unwrap_or(0.0) as f64
                    })
                    .collect();
                Stat::of(at).map_or(0.0, |s| s.median as f32)
            })
            .collect();
        cells.push(Cell {
            scenario: scen[si].name.to_string(),
            vessels: n,
            method: methods[mi],
            runs: rs.len(),
            completed: rs.iter().filter(|r| r.completed).count(),
            t99: Stat::of(rs.iter().filter_map(|r| r.t99)),
            t99_over_lb_star: Stat::of(
                rs.iter()
                    .zip(&lbs)
                    .filter_map(|(r, lb)| r.t99.map(|t| t / lb.max(1e-9))),
            ),
            lb_star: Stat::of(lbs.iter().copied()),
            path_length: Stat::of(rs.iter().map(|r| r.path_length_total)),
            overlap: Stat::of(rs.iter().map(|r| r.overlap)),
            min_sep_after_open: Stat::of(finite_seps.iter().copied()),
            min_sep_after_open_min: finite_seps.iter().copied().fold(f64::INFINITY, f64::min),
            under_3m: share(3.0),
            under_1m: share(1.0),
            curve,
        });
    }
    Ok(SuiteResult {
        seeds,
        methods: methods.to_vec(),
        cells,
        wall_s: start.elapsed().as_secs_f64(),
    })
}

fn med(s: &Option<Stat>, p: usize) -> String {
    s.map_or("–".into(), |s| format!("{:.p$}", s.median))
}

fn med_iqr(s: &Option<Stat>, p: usize) -> String {
    s.map_or("–".into(), |s| {
        format!("{:.p$} [{:.p$}–{:.p$}]", s.median, s.q1, s.q3)
    })
}

impl SuiteResult {
    fn cell(&self, scenario: &str, n: usize, m: Method) -> Option<&Cell> {
        self.cells
            .iter()
            .find(|c| c.scenario == scenario && c.vessels == n && c.method == m)
    }

    fn t99(&self, scenario: &str, n: usize, m: Method) -> Option<f64> {
        self.cell(scenario, n, m)
            .and_then(|c| c.t99)
            .map(|s| s.median)
    }

    /// The checks of the issue, as lines of text: for n ∈ {2, 3, 5, 10} the
    /// best new method against `paper` and `lawnmower`, the mean gain over
    /// `paper`, and the separation of the new methods.
    pub fn targets(&self) -> Vec<String> {
        let new: Vec<Method> = self
            .methods
            .iter()
            .copied()
            .filter(|m| matches!(m, Method::Cells | Method::Central))
            .collect();
        let mut out = Vec::new();
        if new.is_empty()
            || !self.methods.contains(&Method::Paper)
            || !self.methods.contains(&Method::Lawnmower)
        {
            return out;
        }
        let mut ratios = Vec::new();
        let mut wins = 0;
        let mut points = 0;
        for s in ["static50", "dyn0.5", "dyn1.0"] {
            for n in [2, 3, 5, 10] {
                let best = new
                    .iter()
                    .filter_map(|&m| self.t99(s, n, m).map(|t| (t, m)))
                    .min_by(|a, b| a.0.total_cmp(&b.0));
                let (Some((b, bm)), Some(p), Some(l)) = (
                    best,
                    self.t99(s, n, Method::Paper),
                    self.t99(s, n, Method::Lawnmower),
                ) else {
                    continue;
                };
                points += 1;
                let ok = b <= p && b <= l;
                wins += ok as usize;
                ratios.push(b / p);
                out.push(format!(
                    "{s} n={n}: best new {bm} {b:.1} s, paper {p:.1} s, lawnmower {l:.1} s — {}",
                    if ok { "ok" } else { "MISSED" }
                ));
            }
        }
        if !ratios.is_empty() {
            let mean = ratios.iter().sum::<f64>() / ratios.len() as f64;
            out.push(format!(
                "best new method ≤ paper and lawnmower at {wins}/{points} points; on average {:.1} % below the paper (target ≥ 15 %)",
                (1.0 - mean) * 100.0
            ));
        }
        for &m in &new {
            let (mut runs, mut under) = (0usize, 0.0);
            let mut worst = f64::INFINITY;
            for c in self.cells.iter().filter(|c| c.method == m && c.vessels > 1) {
                runs += c.runs;
                under += c.under_3m * c.runs as f64;
                worst = worst.min(c.min_sep_after_open_min);
            }
            out.push(format!(
                "{m}: {:.1} % of {runs} multi-boat runs ≥ 3 m apart after the opening (closest {worst:.2} m)",
                100.0 - 100.0 * under / runs.max(1) as f64
            ));
        }
        out
    }

    /// The markdown table.
    pub fn markdown(&self) -> String {
        let mut s = String::new();
        let _ = writeln!(
            s,
            "{} seeds per point; t99 = time to 99 % of the final area, median [IQR]; LB* as in BEYOND.md; separation after the opening (from the first moment every pair stood 3 m apart; a run that never got there counts from its start).\n",
            self.seeds
        );
        let _ = writeln!(
            s,
            "| scenario | n | method | t99 [s] | t99 / LB* | path [m] | overlap | min sep [m] (median, min) | < 3 m | < 1 m |"
        );
        let _ = writeln!(s, "|---|---|---|---|---|---|---|---|---|---|");
        for c in &self.cells {
            let done = if c.completed < c.runs {
                format!(" ({}/{} done)", c.completed, c.runs)
            } else {
                String::new()
            };
            let sep = if c.vessels < 2 {
                "–".to_string()
            } else {
                format!(
                    "{}, {:.2}",
                    med(&c.min_sep_after_open, 2),
                    c.min_sep_after_open_min
                )
            };
            let pct = |x: f64| {
                if c.vessels < 2 {
                    "–".to_string()
                } else {
                    format!("{:.0} %", x * 100.0)
                }
            };
            let _ = writeln!(
                s,
                "| {} | {} | {} | {}{} | {} | {} | {} | {} | {} | {} |",
                c.scenario,
                c.vessels,
                c.method,
                med_iqr(&c.t99, 1),
                done,
                med(&c.t99_over_lb_star, 2),
                med(&c.path_length, 0),
                med(&c.overlap, 2),
                sep,
                pct(c.under_3m),
                pct(c.under_1m),
            );
        }
        s
    }

    /// Fig. 8: median t99 against n, one panel per scenario.
    pub fn svg_t99(&self) -> String {
        let panels: Vec<Panel> = ["static50", "dyn0.5", "dyn1.0"]
            .iter()
            .map(|sc| {
                let mut lines: Vec<(String, Vec<(f64, f64)>)> = self
                    .methods
                    .iter()
                    .map(|&m| {
                        let pts = FLEETS
                            .iter()
                            .filter_map(|&n| self.t99(sc, n, m).map(|t| (n as f64, t)))
                            .collect();
                        (m.to_string(), pts)
                    })
                    .collect();
                let lb = FLEETS
                    .iter()
                    .filter_map(|&n| {
                        self.methods
                            .first()
                            .and_then(|&m| self.cell(sc, n, m))
                            .and_then(|c| c.lb_star)
                            .map(|s| (n as f64, s.median))
                    })
                    .collect();
                lines.push(("LB*".to_string(), lb));
                (sc.to_string(), lines)
            })
            .collect();
        svg_panels(
            "Time to 99 % against fleet size (paper Fig. 8)",
            "vessels",
            "t99 [s]",
            &panels,
        )
    }

    /// Fig. 7: median coverage of the current area against time, n = 5.
    pub fn svg_coverage(&self) -> String {
        let panels: Vec<Panel> = ["static50", "dyn0.5", "dyn1.0"]
            .iter()
            .map(|sc| {
                let lines = self
                    .methods
                    .iter()
                    .filter_map(|&m| self.cell(sc, 5, m))
                    .map(|c| {
                        let pts = c
                            .curve
                            .iter()
                            .enumerate()
                            .map(|(k, &v)| (k as f64, v as f64))
                            .collect();
                        (c.method.to_string(), pts)
                    })
                    .collect();
                (format!("{sc}, n = 5"), lines)
            })
            .collect();
        svg_panels(
            "Coverage against time, five vessels (paper Fig. 7)",
            "time [s]",
            "coverage [%]",
            &panels,
        )
    }
}

/// One chart: its title and its named lines of (x, y) points.
type Panel = (String, Vec<(String, Vec<(f64, f64)>)>);

const COLOURS: [&str; 7] = [
    "#d62728", "#7f7f7f", "#ff7f0e", "#1f77b4", "#2ca02c", "#9467bd", "#000000",
];

/// Side-by-side line-chart panels as one SVG document.
// Long on purpose: an SVG drawn element by element.
fn svg_panels(title: &str, xlabel: &str, ylabel: &str, panels: &[Panel]) -> String {
    let (pw, ph, ml, mt, mb) = (330.0, 260.0, 50.0, 40.0, 45.0);
    let width = ml + panels.len() as f64 * pw + 130.0;
    let height = mt + ph + mb;
    let mut s = String::new();
    let _ = writeln!(
        s,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{height}" viewBox="0 0 {width} {height}" font-family="sans-serif" font-size="11">"#
    );
    let _ = writeln!(s, r#"<rect width="100%" height="100%" fill="white"/>"#);
    let _ = writeln!(
        s,
        r#"<text x="{}" y="18" font-size="14" text-anchor="middle">{title}</text>"#,
        width / 2.0
    );
    let mut names: Vec<String> = Vec::new();
    for (pi, (ptitle, lines)) in panels.iter().enumerate() {
        let x0 = ml + pi as f64 * pw;
        let (w, h) = (pw - 40.0, ph);
        let pts = lines.iter().flat_map(|l| l.1.iter());
        let (mut xmin, mut xmax, mut ymax) = (f64::INFINITY, f64::NEG_INFINITY, 0.0f64);
        for &(x, y) in pts {
            xmin = xmin.min(x);
            xmax = xmax.max(x);
            ymax = ymax.max(y);
        }
        if !xmin.is_finite() {
            continue;
        }
        if xmax <= xmin {
            xmax = xmin + 1.0;
        }
        let ymax = nice(ymax * 1.05);
        let px = |x: f64| x0 + (x - xmin) / (xmax - xmin) * w;
        let py = |y: f64| mt + h - y / ymax * h;
        let _ = writeln!(
            s,
            r##"<rect x="{x0}" y="{mt}" width="{w}" height="{h}" fill="none" stroke="#999"/>"##
        );
        let _ = writeln!(
            s,
            r#"<text x="{}" y="{}" text-anchor="middle">{ptitle}</text>"#,
            x0 + w / 2.0,
            mt - 6.0
        );
        for k in 0..=4 {
            let y = ymax * k as f64 / 4.0;
            let _ = writeln!(
                s,
                r##"<line x1="{x0}" x2="{}" y1="{py}" y2="{py}" stroke="#eee"/><text x="{}" y="{}" text-anchor="end">{y:.0}</text>"##,
                x0 + w,
                x0 - 4.0,
                py(y) + 4.0,
                py = py(y)
            );
            let x = xmin + (xmax - xmin) * k as f64 / 4.0;
            let _ = writeln!(
                s,
                r#"<text x="{}" y="{}" text-anchor="middle">{x:.0}</text>"#,
                px(x),
                mt + h + 14.0
            );
        }
        let _ = writeln!(
            s,
            r#"<text x="{}" y="{}" text-anchor="middle">{xlabel}</text>"#,
            x0 + w / 2.0,
            mt + h + 30.0
        );
        if pi == 0 {
            let _ = writeln!(
                s,
                r#"<text x="12" y="{}" transform="rotate(-90 12 {})" text-anchor="middle">{ylabel}</text>"#,
                mt + h / 2.0,
                mt + h / 2.0
            );
        }
        for (name, line) in lines {
            if !names.contains(name) {
                names.push(name.clone());
            }
            let ci = names.iter().position(|n| n == name).unwrap_or(0) % COLOURS.len();
            let colour = if name == "LB*" {
                "#000000"
            } else {
                COLOURS[ci]
            };
            let dash = if name == "LB*" {
                r#" stroke-dasharray="4 3""#
            } else {
                ""
            };
            let d: Vec<String> = line
                .iter()
                .map(|&(x, y)| format!("{:.1},{:.1}", px(x), py(y)))
                .collect();
            let _ = writeln!(
                s,
                r#"<polyline points="{}" fill="none" stroke="{colour}" stroke-width="1.6"{dash}/>"#,
                d.join(" ")
            );
        }
    }
    let lx = ml + panels.len() as f64 * pw;
    for (k, name) in names.iter().enumerate() {
        let ci = k % COLOURS.len();
        let colour = if name == "LB*" {
            "#000000"
        } else {
            COLOURS[ci]
        };
        let y = mt + 14.0 + k as f64 * 16.0;
        let _ = writeln!(
            s,
            r#"<line x1="{lx}" x2="{}" y1="{y}" y2="{y}" stroke="{colour}" stroke-width="2"/><text x="{}" y="{}">{name}</text>"#,
            lx + 20.0,
            lx + 26.0,
            y + 4.0
        );
    }
    s.push_str("</svg>\n");
    s
}

/// A round number at or above `x` for an axis end.
fn nice(x: f64) -> f64 {
    if x <= 0.0 {
        return 1.0;
    }
    let p = 10f64.powf(x.log10().floor());
    for m in [1.0, 2.0, 2.5, 5.0, 10.0] {
        if m * p >= x {
            return m * p;
        }
    }
    10.0 * p
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lb_star_takes_the_last_ring_in_a_growing_area() {
        let cfg = scenarios(&PlannerConfig::default())[2].cfg.clone();
        let spec = RunSpec {
            max_time: 200.0,
            ..RunSpec::new(Method::Central, 1, 5, cfg.clone())
        };
        let (r, _) = crate::simulate::run(&spec).unwrap();
        let lb = lb_star(&r, &cfg);
        // growth ends at 20 s; 396 ring cells arrive then; 100 may stay
        // uncovered; 5 boats sense 100 at once, then 20 a second
        assert_eq!(r.last_ring.0, 396);
        assert!((lb - (20.0 + 196.0 / 20.0)).abs() < 1e-9, "{lb}");
        assert!(r.t99.unwrap() >= lb);
    }

    #[test]
    fn svg_is_well_formed_enough() {
        let s = svg_panels(
            "t",
            "x",
            "y",
            &[("p".into(), vec![("a".into(), vec![(1.0, 2.0), (2.0, 3.0)])])],
        );
        assert!(s.starts_with("<svg") && s.trim_end().ends_with("</svg>"));
        assert!(s.contains("<polyline"));
    }
}
