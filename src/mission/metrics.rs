//! The metrics of a run (PLANNER.md §7), one set of types for the server's
//! missions and the headless simulator: milestones, separation, path
//! length, the lower bound, the run report.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::planner::{Coverage, Method, PlannerConfig};
use crate::vocab::MissionState;

/// Coverage milestones, percent. 30–90 are over the current area; 99
/// (completion) is over the final area once it has grown.
pub const MILESTONES: [u32; 6] = [30, 45, 60, 75, 90, 99];

/// Times (s) at which each milestone of [`MILESTONES`] was first reached.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, utoipa::ToSchema)]
pub struct Milestones {
    pub t30: Option<f64>,
    pub t45: Option<f64>,
    pub t60: Option<f64>,
    pub t75: Option<f64>,
    pub t90: Option<f64>,
    pub t99: Option<f64>,
}

impl<'de> Deserialize<'de> for Milestones {
    /// The object, or the six-element array older snapshots stored.
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        #[derive(Deserialize)]
        struct Named {
            t30: Option<f64>,
            t45: Option<f64>,
            t60: Option<f64>,
            t75: Option<f64>,
            t90: Option<f64>,
            t99: Option<f64>,
        }
        #[derive(Deserialize)]
        #[serde(untagged)]
        enum Either {
            Named(Named),
            List([Option<f64>; 6]),
        }
        Ok(match Either::deserialize(d)? {
            Either::Named(n) => Milestones {
                t30: n.t30,
                t45: n.t45,
                t60: n.t60,
                t75: n.t75,
                t90: n.t90,
                t99: n.t99,
            },
            Either::List(l) => Milestones::from_array(l),
        })
    }
}

impl Milestones {
    pub fn from_array(l: [Option<f64>; 6]) -> Self {
        Milestones {
            t30: l[0],
            t45: l[1],
            t60: l[2],
            t75: l[3],
            t90: l[4],
            t99: l[5],
        }
    }

    pub fn as_array(&self) -> [Option<f64>; 6] {
        [self.t30, self.t45, self.t60, self.t75, self.t90, self.t99]
    }

    pub fn get(&self, k: usize) -> Option<f64> {
        self.as_array()[k]
    }

    fn slot(&mut self, k: usize) -> &mut Option<f64> {
        match k {
            0 => &mut self.t30,
            1 => &mut self.t45,
            2 => &mut self.t60,
            3 => &mut self.t75,
            4 => &mut self.t90,
            _ => &mut self.t99,
        }
    }

    /// Notes the milestones reached at `t`: 30–90 % of the current area
    /// (`current`), and completion.
    pub fn observe(&mut self, t: f64, current: f64, complete: bool) {
        for (k, pct) in MILESTONES.iter().enumerate().take(5) {
            let slot = self.slot(k);
            if slot.is_none() && current >= *pct as f64 / 100.0 {
                *slot = Some(t);
            }
        }
        if complete && self.t99.is_none() {
            self.t99 = Some(t);
        }
    }
}

/// Calls `f` with the distance of every pair of known points.
pub fn pair_distances(points: &[Option<(f64, f64)>], mut f: impl FnMut(f64)) {
    for i in 0..points.len() {
        for j in i + 1..points.len() {
            if let (Some(a), Some(b)) = (points[i], points[j]) {
                f((a.0 - b.0).hypot(a.1 - b.1));
            }
        }
    }
}

/// How fast a filtered track follows the reports, s.
pub const TRACK_FILTER_TAU_S: f64 = 1.0;

/// A boat's track as a navigation engineer filters it for distances: each
/// report's position blended into the prediction from the last estimate at
/// the reported velocity (an α filter with a constant-velocity model;
/// weight `dt / (dt + TRACK_FILTER_TAU_S)`). A report's jitter (a raw
/// receiver's noise, the 1 cm steps of the coordinates, a radio's late
/// frame) moves the estimate a tenth as much, so it is not summed as
/// distance; the estimator's slow error passes through, as it must (the
/// filter cannot know it).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TrackFilter {
    at: Option<[f64; 2]>,
    t: f64,
    /// The time between the last two reports, s (0 after the first).
    dt: f64,
}

impl TrackFilter {
    /// The estimate after a report at `z` with velocity `v` at time `t`
    /// (s), and how far it moved.
    pub fn update(&mut self, t: f64, z: [f64; 2], v: [f64; 2]) -> ([f64; 2], f64) {
        let dt = (t - self.t).clamp(0.0, 10.0);
        self.t = t;
        let Some(p) = self.at else {
            self.at = Some(z);
            self.dt = 0.0;
            return (z, 0.0);
        };
        self.dt = dt;
        let pred = [p[0] + v[0] * dt, p[1] + v[1] * dt];
        let g = if dt > 0.0 {
            dt / (dt + TRACK_FILTER_TAU_S)
        } else {
            0.0
        };
        let mut e = [
            pred[0] + g * (z[0] - pred[0]),
            pred[1] + g * (z[1] - pred[1]),
        ];
        // a report far from the prediction (a jump, a boat moved by hand, a
        // long gap) restarts the track there
        if (z[0] - e[0]).hypot(z[1] - e[1]) > 20.0 {
            e = z;
        }
        self.at = Some(e);
        (e, (e[0] - p[0]).hypot(e[1] - p[1]))
    }

    /// The time the last report came after the one before it, s: with its
    /// speed, an odometer's step (an independent estimate of the distance,
    /// from the estimator's velocity, not its positions).
    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// The estimate now.
    pub fn at(&self) -> Option<[f64; 2]> {
        self.at
    }

    /// Forgets the track (the boat went away).
    pub fn reset(&mut self) {
        self.at = None;
    }
}

/// T_lb = (C·A_final − A_seen_at_start) / (n·2·d_s·U_max), s: no fleet can
/// finish sooner than sweeping what is left at full speed without overlap.
pub fn lower_bound(cfg: &PlannerConfig, final_cells: usize, seen_at_start: usize, n: usize) -> f64 {
    let cell_area = cfg.cell * cfg.cell;
    let a_final = final_cells as f64 * cell_area;
    ((cfg.completion * a_final - seen_at_start as f64 * cell_area)
        / (n as f64 * 2.0 * cfg.d_s * cfg.u_max))
        .max(0.0)
}

/// Σ cells each vessel swept itself / covered cells (≥ 1).
pub fn overlap(swept: usize, covered: usize) -> f64 {
    swept as f64 / covered.max(1) as f64
}

/// Tick lateness over the last [`TICK_WINDOW`] ticks.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct TickStats {
    pub ticks: u64,
    pub late_p50_ms: f64,
    pub late_p99_ms: f64,
    pub late_max_ms: f64,
}

/// Ticks over which lateness is summarised (30 s at 10 Hz).
pub const TICK_WINDOW: usize = 300;

impl TickStats {
    /// The summary of the recent lateness (ms), with `ticks` so far.
    pub fn of(lateness: &[f64], ticks: u64) -> TickStats {
        if lateness.is_empty() {
            return TickStats {
                ticks,
                ..Default::default()
            };
        }
        // the recent 30 s at 10 Hz: what the loop is doing now, not at start-up
        let tail = &lateness[lateness.len().saturating_sub(TICK_WINDOW)..];
        let mut v = tail.to_vec();
        v.sort_by(f64::total_cmp);
        let q = |p: f64| v[((v.len() - 1) as f64 * p).round() as usize];
        TickStats {
            ticks,
            late_p50_ms: q(0.5),
            late_p99_ms: q(0.99),
            late_max_ms: v[v.len() - 1],
        }
    }
}

/// The opening manoeuvre ends no earlier than this, s: boats launched
/// moving (the suite's random start velocities, up to 1.4 m/s, the
/// paper's) need about this long to shed it (the vessel model's stop from
/// full speed).
pub const OPENING_FROM_S: f64 = 3.0;

/// Separation from the opening on: the first moment from
/// [`OPENING_FROM_S`] that every pair stood `safe_distance` apart, and the
/// least pair distance since (what the separation invariant is measured
/// by, in every suite run and every server run).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Opening {
    pub at_s: Option<f64>,
    pub min_after: Option<f64>,
}

impl Opening {
    /// Notes a tick at `t` whose closest pair was `tick_min` apart.
    pub fn note(&mut self, t: f64, tick_min: f64, safe_distance: f64) {
        if self.at_s.is_none() && t >= OPENING_FROM_S && tick_min >= safe_distance {
            self.at_s = Some(t);
        }
        if self.at_s.is_some() && tick_min.is_finite() {
            self.min_after = Some(self.min_after.map_or(tick_min, |m| m.min(tick_min)));
        }
    }
}

/// Metrics of a server run so far (kept in snapshots so a restart
/// continues them).
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct RunMetrics {
    pub milestones: Milestones,
    pub path_m: Vec<f64>,
    pub min_separation: Option<f64>,
    pub min_separation_after_5s: Option<f64>,
    #[serde(default)]
    pub opening: Opening,
    pub seen_at_start: Option<usize>,
    pub tick: TickStats,
    /// Per boat, the worst position accuracy it reported (or was assumed
    /// to have), m.
    #[serde(default)]
    pub accuracy_m: Vec<f64>,
    /// The accuracy the run's swath was planned for (kept so a resume plans
    /// the same layout its maps were built with), m.
    #[serde(default)]
    pub plan_accuracy_m: Option<f64>,
    /// Per boat, the distance from its reported speed over time, m (the
    /// odometer the path length is checked against).
    #[serde(default)]
    pub odometer_m: Vec<f64>,
}

impl RunMetrics {
    /// Notes a tick at mission time `t`: milestones and separation of the
    /// boats seen (local m).
    pub fn observe(
        &mut self,
        t: f64,
        cov: &Coverage,
        complete: bool,
        positions: &[Option<(f64, f64)>],
        safe_distance: f64,
    ) {
        if self.seen_at_start.is_none() {
            self.seen_at_start = Some(cov.covered_cells);
        }
        self.milestones.observe(t, cov.current, complete);
        let (min, min5) = (&mut self.min_separation, &mut self.min_separation_after_5s);
        let mut tick_min = f64::INFINITY;
        pair_distances(positions, |d| {
            *min = Some(min.map_or(d, |m| m.min(d)));
            tick_min = tick_min.min(d);
            if t >= 5.0 {
                *min5 = Some(min5.map_or(d, |m| m.min(d)));
            }
        });
        self.opening.note(t, tick_min, safe_distance);
    }
}

/// The report of a server run, stored with it when it ends.
#[derive(Clone, Debug, Serialize, utoipa::ToSchema)]
pub struct RunReport {
    pub mission_id: i64,
    pub run_id: i64,
    pub state: MissionState,
    pub method: Method,
    pub vessels: Vec<u8>,
    pub mission_time_s: f64,
    pub completed: bool,
    pub coverage_final: f64,
    pub coverage_current: f64,
    pub covered_cells: usize,
    pub final_cells: usize,
    pub area_m2: f64,
    pub t99: Option<f64>,
    pub milestones: Milestones,
    /// Per boat (by system id), m.
    pub path_length_m: BTreeMap<String, f64>,
    pub path_length_total_m: f64,
    pub overlap: f64,
    pub min_separation_m: Option<f64>,
    pub min_separation_after_5s_m: Option<f64>,
    /// When every pair first stood `safe_distance` apart (from 3 s on), s.
    pub opening_s: Option<f64>,
    /// The least pair distance since, m: the separation invariant.
    pub min_separation_after_opening_m: Option<f64>,
    pub reselections: u64,
    pub lower_bound_s: f64,
    pub growth_end_s: f64,
    pub tick: TickStats,
    /// What the figures are worth under position error. Coverage is
    /// claimed within d_s − `coverage_k`·σ of each reported position (σ
    /// the boat's reported accuracy); the methods planned their swath for
    /// `plan_accuracy_m`.
    pub coverage_k: f64,
    pub plan_accuracy_m: f64,
    /// Water left out of `area_m2` because no boat may claim it at that
    /// accuracy: farther from navigable water (`shore_margin` plus
    /// `shore_k`·σ from the shore) than a claim reaches, m² (0 for a
    /// rectangle).
    pub unclaimable_m2: f64,
    /// Per boat (by system id), the worst accuracy it reported (or was
    /// assumed to have), per-axis 1σ, m.
    pub accuracy_m: BTreeMap<String, f64>,
    /// Path lengths and separations are of the filtered tracks; a
    /// separation is uncertain by this much (2·√2 times the worst
    /// accuracy: two boats' errors, 95 %), m.
    pub separation_uncertainty_m: f64,
    /// Covered cells whose claim was below `LOW_CONFIDENCE` (the coverage
    /// export lists them).
    pub low_confidence_cells: usize,
    /// How far the path lengths may be off: the filtered tracks' lengths
    /// against the odometer's (speed over time), summed over the boats, m.
    pub path_length_uncertainty_m: f64,
}

/// Below this a covered cell's claim counts as low confidence (the
/// dashboard marks it, the exports list it): a claim at the edge of an
/// uncertain footprint that no later pass made surer.
pub const LOW_CONFIDENCE: f32 = 0.95;

/// The probability that a cell `distance` from a reported position known
/// to `sigma` (per-axis 1σ) was inside a sensor footprint of `d_s`: the
/// error along the way to it, one-sided, Φ((d_s − distance)/σ); certain or
/// not at all for an exact position.
pub fn claim_confidence(d_s: f64, distance: f64, sigma: f64) -> f64 {
    let margin = d_s - distance;
    if sigma <= 1e-9 {
        return if margin >= 0.0 { 1.0 } else { 0.0 };
    }
    normal_cdf(margin / sigma)
}

/// Φ(x), the standard normal distribution (Abramowitz & Stegun 7.1.26 for
/// erf, error under 1.5e-7).
fn normal_cdf(x: f64) -> f64 {
    let z = x.abs() / std::f64::consts::SQRT_2;
    let t = 1.0 / (1.0 + 0.327_591_1 * z);
    let poly = t
        * (0.254_829_592
            + t * (-0.284_496_736
                + t * (1.421_413_741 + t * (-1.453_152_027 + t * 1.061_405_429))));
    let erf = 1.0 - poly * (-z * z).exp();
    if x >= 0.0 {
        0.5 * (1.0 + erf)
    } else {
        0.5 * (1.0 - erf)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn milestones_read_both_stored_shapes() {
        let m = Milestones::from_array([Some(1.0), None, None, None, None, Some(9.0)]);
        let named = serde_json::to_string(&m).unwrap();
        assert_eq!(serde_json::from_str::<Milestones>(&named).unwrap(), m);
        let old: Milestones = serde_json::from_str("[1.0,null,null,null,null,9.0]").unwrap();
        assert_eq!(old, m);
        let stored: RunMetrics = serde_json::from_str(
            r#"{"milestones":[null,null,null,null,null,null],"path_m":[1.5],"min_separation":null,
                "min_separation_after_5s":null,"seen_at_start":4,"tick":{"ticks":3,"late_p50_ms":0,
                "late_p99_ms":0,"late_max_ms":0}}"#,
        )
        .unwrap();
        assert_eq!(stored.path_m, vec![1.5]);
        assert_eq!(stored.tick.ticks, 3);
    }

    #[test]
    fn milestones_are_first_times() {
        let mut m = Milestones::default();
        m.observe(1.0, 0.29, false);
        m.observe(2.0, 0.50, false);
        m.observe(3.0, 0.95, false);
        m.observe(4.0, 0.97, true);
        m.observe(5.0, 1.0, true);
        assert_eq!(
            m.as_array(),
            [
                Some(2.0),
                Some(2.0),
                Some(3.0),
                Some(3.0),
                Some(3.0),
                Some(4.0)
            ]
        );
    }

    #[test]
    fn tick_stats_use_the_recent_window() {
        let mut late = vec![1000.0; 10];
        late.extend(std::iter::repeat_n(1.0, TICK_WINDOW));
        let s = TickStats::of(&late, 7);
        assert_eq!((s.ticks, s.late_p50_ms, s.late_max_ms), (7, 1.0, 1.0));
        assert_eq!(TickStats::of(&[], 2).ticks, 2);
    }
}
