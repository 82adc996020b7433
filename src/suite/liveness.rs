//! Liveness on water: no boat held for good near a shore or another boat,
//! none ashore, none nearer another than `safe_distance`.
//!
//! `usv-gcs simulate --suite liveness`: `central` and `cells` (the methods
//! that stalled) on water none of the planner was tuned on — a rotated
//! rectangle, an L, a U-shaped bay, a bent river reach, a narrow channel
//! with a pond at its end, and two real outlines (a lake with an island, a
//! concave bay) — with no position error, `standard` (1 m) and `degraded`
//! (3 m) receivers, in calm water and with a 0.2 m/s current, gusts and a
//! boat lost at 30 s. Each run counts as *stuck* if it has not reached
//! 99 % in 600 s, *ashore* if any boat's true position left the water, and
//! *close* if two boats came nearer than 3 m after the opening.
//!
//! The findings of issue 31 are tests below: runs that stalled for good
//! before the right of way (`planner/way.rs`), the stop-last rule of the
//! filter (`planner/safety.rs`) and the lost boat's smaller keep-out.

use std::fmt::Write as _;
use std::sync::Arc;

use serde::Serialize;

use crate::geo::{LatLon, LocalFrame};
use crate::gnss::Gnss;
use crate::planner::{Method, PlannerConfig};
use crate::simulate::{RunSpec, SimulateError, Water, World};

/// The methods the suite runs.
pub const METHODS: [Method; 2] = [Method::Central, Method::Cells];
/// Boats per run.
pub const FLEET: usize = 4;

/// A generated area: its name and outline, local metres (counter-clockwise).
fn shapes() -> Vec<(&'static str, Vec<(f64, f64)>)> {
    let rot = |pts: &[(f64, f64)], deg: f64| -> Vec<(f64, f64)> {
        let (s, c) = deg.to_radians().sin_cos();
        pts.iter()
            .map(|&(x, y)| (x * c - y * s, x * s + y * c))
            .collect()
    };
    // a river reach 14 m wide bending twice: its right bank downstream,
    // then its left bank back up (each vertex offset along the mean
    // normal of its two legs)
    let centre = [(-45.0, -10.0), (-15.0, -10.0), (5.0, 12.0), (45.0, 12.0)];
    let bank = |side: f64| -> Vec<(f64, f64)> {
        (0..centre.len())
            .map(|k| {
                let a: (f64, f64) = centre[k.saturating_sub(1)];
                let b: (f64, f64) = centre[(k + 1).min(centre.len() - 1)];
                let (dx, dy) = (b.0 - a.0, b.1 - a.1);
                let l = dx.hypot(dy);
                (
                    centre[k].0 - side * dy / l * 7.0,
                    centre[k].1 + side * dx / l * 7.0,
                )
            })
            .collect()
    };
    let mut river = bank(-1.0);
    river.extend(bank(1.0).into_iter().rev());
    vec![
        (
            "rotated rectangle 50×24 m at 25°",
            rot(
                &[(-25.0, -12.0), (25.0, -12.0), (25.0, 12.0), (-25.0, 12.0)],
                25.0,
            ),
        ),
        (
            "L 44×44 m",
            vec![
                (-22.0, -22.0),
                (22.0, -22.0),
                (22.0, -2.0),
                (0.0, -2.0),
                (0.0, 22.0),
                (-22.0, 22.0),
            ],
        ),
        (
            "U-shaped bay 56×36 m",
            rot(
                &[
                    (-28.0, -18.0),
                    (28.0, -18.0),
                    (28.0, 18.0),
                    (10.0, 18.0),
                    (10.0, -2.0),
                    (-10.0, -2.0),
                    (-10.0, 18.0),
                    (-28.0, 18.0),
                ],
                -10.0,
            ),
        ),
        ("bent river reach 14 m wide", river),
        (
            "channel and pond",
            vec![
                (-40.0, -5.0),
                (0.0, -5.0),
                (0.0, -15.0),
                (30.0, -15.0),
                (30.0, 15.0),
                (0.0, 15.0),
                (0.0, 5.0),
                (-40.0, 5.0),
            ],
        ),
    ]
}

/// The real outlines, as exported (`tests/fixtures`).
const REAL: [(&str, &[u8]); 2] = [
    (
        "island-lake.geojson",
        include_bytes!("../../tests/fixtures/island-lake.geojson"),
    ),
    (
        "concave-bay.geojson",
        include_bytes!("../../tests/fixtures/concave-bay.geojson"),
    ),
];

/// A generated outline as the GeoJSON an operator would upload.
pub(crate) fn geojson(ring: &[(f64, f64)]) -> Vec<u8> {
    let f = LocalFrame::new(LatLon::new(22.5, 113.9));
    let mut coords: Vec<[f64; 2]> = ring
        .iter()
        .map(|&(e, n)| {
            let p = f.to_global(e, n);
            [p.lon, p.lat]
        })
        .collect();
    coords.push(coords[0]);
    serde_json::to_vec(&serde_json::json!({
        "type": "Feature", "properties": {"name": "liveness"},
        "geometry": {"type": "Polygon", "coordinates": [coords]}
    }))
    .unwrap_or_default()
}

/// An area of the suite: its name, planner settings and water.
pub type Area = (String, PlannerConfig, Arc<Water>);

/// Every area, resolved as the server resolves an upload.
pub fn areas() -> Result<Vec<Area>, String> {
    let generated = shapes()
        .into_iter()
        .map(|(name, ring)| (name.to_string(), geojson(&ring)));
    let real = REAL.iter().map(|&(n, b)| (n.to_string(), b.to_vec()));
    generated
        .chain(real)
        .map(|(name, bytes)| {
            let (cfg, w) = Water::upload(&bytes).map_err(|e| format!("{name}: {e}"))?;
            Ok((name, cfg, w))
        })
        .collect()
}

/// The receivers and the water of a point: (name, receivers, world).
fn variants() -> Vec<(&'static str, Gnss, World)> {
    let rough = World {
        current: (0.2 * 0.6, 0.2 * 0.8),
        gust_mps: 0.2,
        lost: Some((1, 30.0)),
    };
    let g = |s: &str| Gnss::parse(s).unwrap_or(Gnss::NONE);
    vec![
        ("exact, calm", Gnss::NONE, World::default()),
        ("exact, current + lost boat", Gnss::NONE, rough),
        ("standard, calm", g("standard"), World::default()),
        ("standard, current + lost boat", g("standard"), rough),
        ("degraded, calm", g("degraded"), World::default()),
        ("degraded, current + lost boat", g("degraded"), rough),
    ]
}

/// One (area, variant, method) row.
#[derive(Clone, Debug, Serialize)]
pub struct LivenessRow {
    pub area: String,
    pub variant: String,
    pub method: Method,
    pub runs: usize,
    /// Not at 99 % in 600 s and no longer gaining (see [`held_for_good`]):
    /// the seeds.
    pub stuck: Vec<u64>,
    /// Not at 99 % in 600 s but still gaining: the seeds.
    pub slow: Vec<u64>,
    /// A boat's true position off the water: the seeds, and the farthest, m.
    pub ashore: Vec<u64>,
    pub ashore_max_m: f64,
    /// Two boats nearer than 3 m after the opening: the seeds, the closest.
    pub close: Vec<u64>,
    pub closest_m: f64,
    pub t99_median: Option<f64>,
    /// The start a server would refuse (the receivers leave too little
    /// water): why; no runs.
    pub refused: Option<String>,
}

/// The suite's result.
#[derive(Clone, Debug, Serialize)]
pub struct LivenessSuite {
    pub seeds: u64,
    pub rows: Vec<LivenessRow>,
    pub wall_s: f64,
}

/// How long a run must have gained nothing to count as held, s (the
/// issue's stuck runs had no new coverage for 189 s and more).
pub const STUCK_S: usize = 120;

/// Whether a run gained less than 0.1 % of the final area over its last
/// [`STUCK_S`] (a run still gaining at the end is slow, not stuck: with
/// 3 m receivers a 5 m sensor claims 0.5 m around the boat, and the
/// mission takes that much longer).
pub fn held_for_good(r: &crate::simulate::RunResult) -> bool {
    gained_nothing(&r.final_curve)
}

/// Whether coverage at every whole second, percent, `c` rose less than
/// 0.1 over its last [`STUCK_S`] seconds.
fn gained_nothing(c: &[f32]) -> bool {
    match (c.last(), c.len().checked_sub(STUCK_S + 1).map(|k| c[k])) {
        (Some(&end), Some(before)) => end - before < 0.1,
        _ => false,
    }
}

/// An (area, variant) index pair.
type Point = (usize, usize);

/// The (area, variant) points a server would start, and those it would
/// refuse by name (the receivers leave too little water), with why.
fn starts(areas: &[Area], vs: &[(&str, Gnss, World)]) -> (Vec<Point>, Vec<(usize, usize, String)>) {
    let mut started = Vec::new();
    let mut refused = Vec::new();
    for (ai, (_, cfg, water)) in areas.iter().enumerate() {
        for (vi, v) in vs.iter().enumerate() {
            let planned = crate::simulate::planned(cfg, v.1);
            match water.refusal(&planned, &water.area_for(&planned)) {
                Some(why) => refused.push((ai, vi, why)),
                None => started.push((ai, vi)),
            }
        }
    }
    (started, refused)
}

impl LivenessRow {
    /// The row of a start the server would refuse.
    fn refused(area: &str, variant: &str, method: Method, why: &str) -> LivenessRow {
        LivenessRow {
            area: area.to_string(),
            variant: variant.to_string(),
            method,
            runs: 0,
            stuck: Vec::new(),
            slow: Vec::new(),
            ashore: Vec::new(),
            ashore_max_m: 0.0,
            close: Vec::new(),
            closest_m: f64::INFINITY,
            t99_median: None,
            refused: Some(why.to_string()),
        }
    }
}

/// Runs every area × variant × method × seed.
pub fn run(
    seeds: u64,
    progress: impl Fn() + Sync,
    total: impl FnOnce(usize),
) -> Result<LivenessSuite, SimulateError> {
    let start = std::time::Instant::now();
    let areas = areas().map_err(SimulateError::Init)?;
    let vs = variants();
    let (started, refused) = starts(&areas, &vs);
    let point = |p: usize| started[p];
    let groups = crate::simulate::run_points(
        started.len(),
        &METHODS,
        seeds,
        |p, m, seed| {
            let (ai, vi) = point(p);
            let (_, cfg, water) = &areas[ai];
            let mut s = RunSpec::new(m, seed, FLEET, cfg.clone());
            s.water = Some(water.clone());
            s.gnss = vs[vi].1;
            s.world = vs[vi].2;
            s
        },
        progress,
        total,
    )?;
    let mut rows: Vec<LivenessRow> = groups
        .into_iter()
        .map(|((p, mi), rs)| {
            let (ai, vi) = point(p);
            let pick = |f: &dyn Fn(&crate::simulate::RunResult) -> bool| {
                rs.iter()
                    .filter(|r| f(r))
                    .map(|r| r.seed)
                    .collect::<Vec<_>>()
            };
            let out = |r: &crate::simulate::RunResult| r.outside_water.map_or(0.0, |o| o.max_m);
            let mut t99: Vec<f64> = rs.iter().filter_map(|r| r.t99).collect();
            t99.sort_by(f64::total_cmp);
            LivenessRow {
                area: areas[ai].0.clone(),
                variant: vs[vi].0.to_string(),
                method: METHODS[mi],
                runs: rs.len(),
                stuck: pick(&|r| !r.completed && held_for_good(r)),
                slow: pick(&|r| !r.completed && !held_for_good(r)),
                ashore: pick(&|r| out(r) > 0.0),
                ashore_max_m: rs.iter().map(out).fold(0.0, f64::max),
                close: pick(&|r| r.min_separation_after_opening < 3.0),
                closest_m: rs
                    .iter()
                    .map(|r| r.min_separation_after_opening)
                    .fold(f64::INFINITY, f64::min),
                t99_median: (!t99.is_empty()).then(|| t99[t99.len() / 2]),
                refused: None,
            }
        })
        .collect();
    for (ai, vi, why) in refused {
        for &method in &METHODS {
            rows.push(LivenessRow::refused(&areas[ai].0, vs[vi].0, method, &why));
        }
    }
    // in the areas' and variants' order
    let order = |r: &LivenessRow| {
        let a = areas.iter().position(|x| x.0 == r.area);
        let v = vs.iter().position(|x| x.0 == r.variant);
        (a, v, METHODS.iter().position(|&m| m == r.method))
    };
    rows.sort_by_key(order);
    Ok(LivenessSuite {
        seeds,
        rows,
        wall_s: start.elapsed().as_secs_f64(),
    })
}

impl LivenessSuite {
    /// The markdown table and the totals.
    pub fn markdown(&self) -> String {
        let mut s = String::new();
        let runs: usize = self.rows.iter().map(|r| r.runs).sum();
        let count = |f: &dyn Fn(&LivenessRow) -> usize| self.rows.iter().map(f).sum::<usize>();
        let _ = writeln!(
            s,
            "{} boats, {} seeds per row, {runs} runs: **{} stuck** (not at 99 % in 600 s, nothing gained in the last {STUCK_S} s), {} slow (not at 99 % in 600 s, still gaining), **{} ashore** (true position), **{} under 3 m** after the opening; {} starts refused (the receivers leave too little water).\n",
            FLEET,
            self.seeds,
            count(&|r| r.stuck.len()),
            count(&|r| r.slow.len()),
            count(&|r| r.ashore.len()),
            count(&|r| r.close.len()),
            self.rows.iter().filter(|r| r.refused.is_some()).count(),
        );
        let _ = writeln!(
            s,
            "| area | receivers, water | method | runs | t99 [s] | stuck (seeds) | slow (seeds) | ashore (seeds) | farthest ashore [m] | under 3 m (seeds) | closest [m] |"
        );
        let _ = writeln!(s, "|---|---|---|---|---|---|---|---|---|---|---|");
        let list = |v: &[u64]| {
            if v.is_empty() {
                "0".to_string()
            } else {
                format!(
                    "{} ({})",
                    v.len(),
                    v.iter()
                        .map(|x| x.to_string())
                        .collect::<Vec<_>>()
                        .join(", ")
                )
            }
        };
        for r in &self.rows {
            if let Some(why) = &r.refused {
                let _ = writeln!(
                    s,
                    "| {} | {} | {} | refused: {} | | | | | | | |",
                    r.area,
                    r.variant,
                    r.method,
                    why.replace('|', "/")
                );
                continue;
            }
            let _ = writeln!(
                s,
                "| {} | {} | {} | {} | {} | {} | {} | {} | {:.2} | {} | {:.2} |",
                r.area,
                r.variant,
                r.method,
                r.runs,
                r.t99_median.map_or("–".into(), |t| format!("{t:.0}")),
                list(&r.stuck),
                list(&r.slow),
                list(&r.ashore),
                r.ashore_max_m,
                list(&r.close),
                r.closest_m,
            );
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use std::sync::Arc;

    use crate::planner::Method;
    use crate::simulate::{RunSpec, Water, run};

    /// The 44 m harbour square of `tests/server.rs` (growing from 0.6 of
    /// its size at 2 %/s), resolved as the server resolves an upload.
    fn harbour() -> (crate::planner::PlannerConfig, Arc<Water>) {
        Water::upload(include_bytes!(
            "../../tests/fixtures/liveness/harbour-square-44m.geojson"
        ))
        .unwrap()
    }

    #[test]
    fn a_run_that_gains_nothing_for_two_minutes_is_stuck_one_still_gaining_is_slow() {
        let flat: Vec<f32> = (0..600).map(|t| (t as f32 / 3.0).min(98.0)).collect();
        assert!(super::gained_nothing(&flat));
        let slow: Vec<f32> = (0..600).map(|t| t as f32 / 10.0).collect();
        assert!(!super::gained_nothing(&slow));
        // too short to say
        assert!(!super::gained_nothing(&flat[..100]));
    }

    /// Issue 31: with 3 m receivers the targets keep 8 m from the shore of
    /// a 14 m river, and the boats sat there for 600 s (every run stuck,
    /// one 90 m ashore as it drifted). Such a start is refused by name, as
    /// the server refuses it; a rectangle's start with 1 m receivers is not.
    #[test]
    fn receivers_that_leave_too_little_water_are_refused_by_name() {
        let areas = super::areas().unwrap();
        let planned = |cfg: &crate::planner::PlannerConfig, sigma: f64| {
            let mut c = cfg.clone();
            c.plan_accuracy_m = sigma;
            c
        };
        let mut refused = Vec::new();
        for (name, cfg, water) in &areas {
            for sigma in [1.0, 3.0] {
                let c = planned(cfg, sigma);
                if let Some(why) = water.refusal(&c, &water.area_for(&c)) {
                    assert!(why.contains("position error (σ"), "{why}");
                    refused.push((name.clone(), sigma, why));
                }
            }
        }
        eprintln!("{refused:#?}");
        assert!(
            refused
                .iter()
                .any(|(n, s, _)| n.contains("river") && *s == 3.0),
            "{refused:?}"
        );
        assert!(refused.iter().all(|(_, s, _)| *s == 3.0), "{refused:?}");
        // the run itself is refused, before any tick
        let (_, cfg, water) = areas.iter().find(|a| a.0.contains("river")).unwrap();
        let mut s = RunSpec::new(Method::Central, 1, 4, cfg.clone());
        s.water = Some(water.clone());
        s.gnss = crate::gnss::Gnss::parse("degraded").unwrap();
        assert!(matches!(
            run(&s),
            Err(crate::simulate::SimulateError::Refused(_))
        ));
    }

    /// Runs `s` to 99 % within 400 s, no pair nearer than 3 m after the
    /// opening.
    fn run_completes(mut s: RunSpec) -> crate::simulate::RunResult {
        s.max_time = 400.0;
        let (r, _) = run(&s).unwrap();
        assert!(
            r.completed,
            "{} seed {}: {:.1} % at {:.0} s",
            s.method,
            s.seed,
            r.final_coverage * 100.0,
            r.sim_time
        );
        assert!(r.min_separation_after_opening >= 3.0, "{r:?}");
        r
    }

    /// Runs `method` with 5 boats on the harbour at `seed` to 99 %.
    fn completes(method: Method, seed: u64) {
        let (cfg, water) = harbour();
        let mut s = RunSpec::new(method, seed, 5, cfg);
        s.water = Some(water);
        run_completes(s);
    }

    /// Five boats stopped at the shores, every one facing it with its
    /// target behind it: a 90° turn out at quarter speed kept the shore,
    /// but the filter's stop cost less than the turn (98.7 % for good).
    #[test]
    fn central_harbour_seed_35_is_not_held_at_the_shore() {
        completes(Method::Central, 35);
    }

    /// A boat 5.5 m from another at a shore, each turn out 4.0 m from the
    /// other (the margin wants 4.5 m): both stopped for good (93.8 %).
    #[test]
    fn cells_harbour_seed_17_gives_one_of_a_jam_the_way() {
        completes(Method::Cells, 17);
    }

    #[test]
    fn central_harbour_seed_21_completes() {
        completes(Method::Central, 21);
    }

    #[test]
    fn cells_harbour_seeds_2_and_24_complete() {
        completes(Method::Cells, 2);
        completes(Method::Cells, 24);
    }

    /// Issue 31, part 2: with 1 m receivers the filter kept the shore
    /// for the *reported* position, and boats sailed up to 1.2 m ashore
    /// (central seed 2, cells seed 9; 11 and 15 of 20 runs ashore). The
    /// keep and the targets' margin now grow with the reported accuracy.
    #[test]
    fn with_standard_receivers_no_boat_leaves_the_harbours_water() {
        let (cfg, water) = harbour();
        for (method, seed) in [(Method::Central, 2), (Method::Cells, 9)] {
            let mut s = RunSpec::new(method, seed, 5, cfg.clone());
            s.water = Some(water.clone());
            s.gnss = crate::gnss::Gnss::STANDARD;
            let r = run_completes(s);
            let out = r.outside_water.expect("a water run").max_m;
            assert_eq!(out, 0.0, "{method} seed {seed}: {out:.2} m ashore");
        }
    }

    /// A boat lost 5 s into the paper's growing 30→50 m square (the
    /// server's test of a lost boat, a CI flake 1 run in 5): the whole
    /// keep-clear disk around where it may be was left out of every
    /// target, and the water in it never seen (98.3–98.9 % for good,
    /// every other boat holding). Now only what no boat can see from the
    /// disk's edge is left out.
    #[test]
    fn a_boat_lost_in_water_not_yet_seen_does_not_hold_the_rest_for_good() {
        let cfg = crate::planner::PlannerConfig {
            area_initial: crate::planner::Extent::square(30.0),
            area_final: crate::planner::Extent::square(50.0),
            growth: 1.0,
            ..Default::default()
        };
        for seed in [12, 13, 23] {
            let mut s = RunSpec::new(Method::Central, seed, 5, cfg.clone());
            s.world.lost = Some((2, 5.0));
            run_completes(s);
        }
    }
}
