//! Many runs summarised: median and IQR of every metric per method, and
//! the table `simulate` prints.

use std::collections::BTreeMap;

use serde::Serialize;

use super::{MILESTONES, RunResult};
use crate::planner::Method;

/// Median and interquartile range of a sample.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Stat {
    pub median: f64,
    pub q1: f64,
    pub q3: f64,
    pub n: usize,
}

impl Stat {
    /// Quantiles by linear interpolation between order statistics; `None`
    /// for an empty sample. Non-finite values are left out.
    pub fn of(values: impl IntoIterator<Item = f64>) -> Option<Stat> {
        let mut v: Vec<f64> = values.into_iter().filter(|x| x.is_finite()).collect();
        if v.is_empty() {
            return None;
        }
        v.sort_by(f64::total_cmp);
        let q = |p: f64| {
            let h = (v.len() - 1) as f64 * p;
            let (lo, hi) = (h.floor() as usize, h.ceil() as usize);
            v[lo] + (v[hi] - v[lo]) * (h - lo as f64)
        };
        Some(Stat {
            median: q(0.5),
            q1: q(0.25),
            q3: q(0.75),
            n: v.len(),
        })
    }
}

/// Summary of one method's runs.
#[derive(Clone, Debug, Serialize)]
pub struct MethodSummary {
    pub method: Method,
    pub runs: usize,
    pub completed: usize,
    /// Medians/IQR over the runs that reached each milestone.
    pub milestones: BTreeMap<String, Option<Stat>>,
    pub t99_over_lower_bound: Option<Stat>,
    pub path_length_total: Option<Stat>,
    pub overlap: Option<Stat>,
    pub min_separation: Option<Stat>,
    pub min_separation_after_5s: Option<Stat>,
    pub min_separation_after_opening: Option<Stat>,
    pub reselections: Option<Stat>,
    pub rudder_saturation_share: Option<Stat>,
    pub lower_bound: Option<Stat>,
    /// Real water: share of vessel-ticks outside the outline, and the
    /// farthest outside (m); absent for the rectangle.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub outside_share: Option<Stat>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub outside_max_m: Option<Stat>,
    /// Real water: the closest approach to the water's edge (m).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub closest_to_shore_m: Option<Stat>,
    /// Position error: the true coverage when completion was declared, the
    /// time to true completion, the path from the filtered reports.
    pub true_at_t99: Option<Stat>,
    pub true_t99: Option<Stat>,
    pub reported_path_m: Option<Stat>,
    pub sigma_m: f64,
}

/// Summarises results per method, in the order the methods first appear.
pub fn summarize(results: &[RunResult]) -> Vec<MethodSummary> {
    let mut methods: Vec<Method> = Vec::new();
    for r in results {
        if !methods.contains(&r.method) {
            methods.push(r.method);
        }
    }
    methods
        .into_iter()
        .map(|m| {
            let rs: Vec<&RunResult> = results.iter().filter(|r| r.method == m).collect();
            let stat = |f: &dyn Fn(&RunResult) -> f64| Stat::of(rs.iter().map(|r| f(r)));
            let milestones = MILESTONES
                .iter()
                .enumerate()
                .map(|(k, pct)| {
                    (
                        format!("t{pct}"),
                        Stat::of(rs.iter().filter_map(|r| r.milestones.get(k))),
                    )
                })
                .collect();
            MethodSummary {
                method: m,
                runs: rs.len(),
                completed: rs.iter().filter(|r| r.completed).count(),
                milestones,
                t99_over_lower_bound: Stat::of(
                    rs.iter()
                        .filter_map(|r| r.t99.map(|t| t / r.lower_bound.max(1e-9))),
                ),
                path_length_total: stat(&|r| r.path_length_total),
                overlap: stat(&|r| r.overlap),
                min_separation: stat(&|r| r.min_separation),
                min_separation_after_5s: stat(&|r| r.min_separation_after_5s),
                min_separation_after_opening: stat(&|r| r.min_separation_after_opening),
                reselections: stat(&|r| r.reselections as f64),
                rudder_saturation_share: stat(&|r| r.rudder_saturation_share),
                lower_bound: stat(&|r| r.lower_bound),
                outside_share: Stat::of(rs.iter().filter_map(|r| r.outside_water.map(|o| o.share))),
                outside_max_m: Stat::of(rs.iter().filter_map(|r| r.outside_water.map(|o| o.max_m))),
                closest_to_shore_m: Stat::of(
                    rs.iter()
                        .filter_map(|r| r.outside_water.map(|o| o.closest_m))
                        .filter(|d| d.is_finite()),
                ),
                true_at_t99: Stat::of(rs.iter().filter_map(|r| r.honesty.true_at_t99)),
                true_t99: Stat::of(rs.iter().filter_map(|r| r.honesty.true_t99)),
                reported_path_m: stat(&|r| r.honesty.reported_path_m),
                sigma_m: rs.first().map_or(0.0, |r| r.honesty.sigma_m),
            }
        })
        .collect()
}

fn fmt_stat(s: &Option<Stat>, scale: f64, prec: usize) -> String {
    match s {
        None => "–".to_string(),
        Some(s) => format!(
            "{:.p$} [{:.p$}–{:.p$}]",
            s.median * scale,
            s.q1 * scale,
            s.q3 * scale,
            p = prec
        ),
    }
}

/// The readable table: one column per method, median [IQR] per metric.
// Long on purpose: one row per metric, in the order printed; the table reads best whole.
pub fn table(summaries: &[MethodSummary]) -> String {
    let mut rows: Vec<(String, Vec<String>)> = Vec::new();
    rows.push((
        "completed".into(),
        summaries
            .iter()
            .map(|s| format!("{}/{}", s.completed, s.runs))
            .collect(),
    ));
    for pct in MILESTONES {
        let key = format!("t{pct}");
        let label = if pct == 99 {
            "time to 99 % [s]".to_string()
        } else {
            format!("time to {pct} % [s]")
        };
        rows.push((
            label,
            summaries
                .iter()
                .map(|s| fmt_stat(s.milestones.get(&key).unwrap_or(&None), 1.0, 1))
                .collect(),
        ));
    }
    let mut add = |label: &str, f: &dyn Fn(&MethodSummary) -> String| {
        rows.push((label.to_string(), summaries.iter().map(f).collect()));
    };
    add("t99 / lower bound", &|s| {
        fmt_stat(&s.t99_over_lower_bound, 1.0, 2)
    });
    add("lower bound [s]", &|s| fmt_stat(&s.lower_bound, 1.0, 1));
    add("path length, total [m]", &|s| {
        fmt_stat(&s.path_length_total, 1.0, 0)
    });
    add("overlap", &|s| fmt_stat(&s.overlap, 1.0, 2));
    add("min separation [m]", &|s| {
        fmt_stat(&s.min_separation, 1.0, 2)
    });
    add("min separation after 5 s [m]", &|s| {
        fmt_stat(&s.min_separation_after_5s, 1.0, 2)
    });
    add("min separation after the opening [m]", &|s| {
        fmt_stat(&s.min_separation_after_opening, 1.0, 2)
    });
    add("target re-selections", &|s| {
        fmt_stat(&s.reselections, 1.0, 0)
    });
    add("rudder saturated [%]", &|s| {
        fmt_stat(&s.rudder_saturation_share, 100.0, 1)
    });
    if summaries.iter().any(|s| s.outside_share.is_some()) {
        add("time outside the water [%]", &|s| {
            fmt_stat(&s.outside_share, 100.0, 1)
        });
        add("farthest outside the water [m]", &|s| {
            fmt_stat(&s.outside_max_m, 1.0, 1)
        });
        add("closest to the shore [m]", &|s| {
            fmt_stat(&s.closest_to_shore_m, 1.0, 1)
        });
    }
    if summaries.iter().any(|s| s.sigma_m > 0.0) {
        add("true coverage at declared 99 % [%]", &|s| {
            fmt_stat(&s.true_at_t99, 100.0, 2)
        });
        add("time to true 99 % [s]", &|s| fmt_stat(&s.true_t99, 1.0, 1));
        add("path length, reported (filtered) [m]", &|s| {
            fmt_stat(&s.reported_path_m, 1.0, 0)
        });
    }
    let w0 = rows.iter().map(|r| r.0.chars().count()).max().unwrap_or(0);
    let mut widths: Vec<usize> = summaries.iter().map(|s| s.method.name().len()).collect();
    for (_, cells) in &rows {
        for (k, c) in cells.iter().enumerate() {
            widths[k] = widths[k].max(c.chars().count());
        }
    }
    let mut out = String::new();
    let pad = |s: &str, w: usize| format!("{s}{}", " ".repeat(w.saturating_sub(s.chars().count())));
    out.push_str(&pad("median [IQR]", w0));
    for (k, s) in summaries.iter().enumerate() {
        out.push_str("  ");
        out.push_str(&pad(s.method.name(), widths[k]));
    }
    out.push('\n');
    for (label, cells) in &rows {
        out.push_str(&pad(label, w0));
        for (k, c) in cells.iter().enumerate() {
            out.push_str("  ");
            out.push_str(&pad(c, widths[k]));
        }
        out.push('\n');
    }
    out
}
