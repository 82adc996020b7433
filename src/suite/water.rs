//! `usv-gcs simulate --suite water`: every method on real-water areas as
//! tools export them (a lake with an island as GeoJSON MultiPolygon, a
//! harbour `.plan` with exclusion zones, a concave bay, MAVSDK's QGC
//! survey plan, QGroundControl's KML polygon, a real OpenStreetMap lake),
//! n ∈ {3, 5}, with what boats
//! stay in the water by: the share of time and the farthest any boat was
//! outside the water, and the closest any came to its edge.
//!
//! Separate from the standard suite: a run on a 120–160 m water area with
//! its A* routing takes 10–30× a run on the 50 m square, and the standard
//! suite's figures stay comparable across versions.

use std::fmt::Write as _;
use std::sync::Arc;

use serde::Serialize;

use crate::planner::Method;
use crate::simulate::{RunSpec, SimulateError, Stat, Water};

pub const FLEETS: [usize; 2] = [3, 5];

/// The areas, as the files the tests use (`tests/fixtures`), built in.
const AREAS: [(&str, &[u8]); 6] = [
    (
        "island-lake.geojson",
        include_bytes!("../../tests/fixtures/island-lake.geojson"),
    ),
    (
        "harbour-keep-out.plan",
        include_bytes!("../../tests/fixtures/harbour-keep-out.plan"),
    ),
    (
        "concave-bay.geojson",
        include_bytes!("../../tests/fixtures/concave-bay.geojson"),
    ),
    (
        "mavsdk-survey.plan",
        include_bytes!(
            "../../tests/fixtures/exported/mavsdk-qgroundcontrol_sample_with_survey.plan"
        ),
    ),
    (
        "qgc-GoodPolygon.kml",
        include_bytes!("../../tests/fixtures/exported/qgc-GoodPolygon.kml"),
    ),
    // a real OpenStreetMap lake (way 54228760, 9.5 ha, © OpenStreetMap
    // contributors, ODbL), as another project exported it
    (
        "osm-ballaleshwar-lake.geojson",
        include_bytes!("../../tests/fixtures/exported/osm-ballaleshwar-lake.geojson"),
    ),
];

/// One (area, n, method) cell of the water table.
#[derive(Clone, Debug, Serialize)]
pub struct WaterCell {
    pub area: String,
    pub vessels: usize,
    pub method: Method,
    pub runs: usize,
    pub completed: usize,
    pub t99: Option<Stat>,
    pub t99_over_lb: Option<Stat>,
    /// Runs with any moment outside the water.
    pub runs_outside: usize,
    /// The largest share of vessel-time outside the water in a run.
    pub outside_share_max: f64,
    /// The farthest outside the water in any run, m.
    pub outside_max_m: f64,
    /// The closest any boat on the water came to its edge, m.
    pub closest_m: f64,
}

/// Everything the water suite measured.
#[derive(Clone, Debug, Serialize)]
pub struct WaterSuite {
    pub seeds: u64,
    pub cells: Vec<WaterCell>,
    pub wall_s: f64,
}

/// A built-in area: its file name, planner settings and water.
pub type WaterArea = (&'static str, crate::planner::PlannerConfig, Arc<Water>);

/// The built-in areas, resolved as the server resolves an upload.
pub fn areas() -> Result<Vec<WaterArea>, String> {
    AREAS
        .iter()
        .map(|&(name, bytes)| {
            let (cfg, w) = Water::upload(bytes).map_err(|e| format!("{name}: {e}"))?;
            Ok((name, cfg, w))
        })
        .collect()
}

/// Runs every area × fleet × method × seed.
pub fn run(
    methods: &[Method],
    seeds: u64,
    progress: impl Fn() + Sync,
    total: impl FnOnce(usize),
) -> Result<WaterSuite, SimulateError> {
    let start = std::time::Instant::now();
    let areas = areas().map_err(SimulateError::Init)?;
    let point = |p: usize| (p / FLEETS.len(), FLEETS[p % FLEETS.len()]);
    let groups = crate::simulate::run_points(
        areas.len() * FLEETS.len(),
        methods,
        seeds,
        |p, m, seed| {
            let (ai, n) = point(p);
            let (_, cfg, water) = &areas[ai];
            let mut s = RunSpec::new(m, seed, n, cfg.clone());
            s.water = Some(water.clone());
            s
        },
        progress,
        total,
    )?;
    let cells = groups
        .into_iter()
        .map(|((p, mi), rs)| {
            let (ai, n) = point(p);
            let out: Vec<_> = rs.iter().filter_map(|r| r.outside_water).collect();
            WaterCell {
                area: areas[ai].0.to_string(),
                vessels: n,
                method: methods[mi],
                runs: rs.len(),
                completed: rs.iter().filter(|r| r.completed).count(),
                t99: Stat::of(rs.iter().filter_map(|r| r.t99)),
                t99_over_lb: Stat::of(
                    rs.iter()
                        .filter_map(|r| r.t99.map(|t| t / r.lower_bound.max(1e-9))),
                ),
                runs_outside: out.iter().filter(|o| o.max_m > 0.0).count(),
                outside_share_max: out.iter().map(|o| o.share).fold(0.0, f64::max),
                outside_max_m: out.iter().map(|o| o.max_m).fold(0.0, f64::max),
                closest_m: out
                    .iter()
                    .map(|o| o.closest_m)
                    .fold(f64::INFINITY, f64::min),
            }
        })
        .collect();
    Ok(WaterSuite {
        seeds,
        cells,
        wall_s: start.elapsed().as_secs_f64(),
    })
}

impl WaterSuite {
    /// The markdown table.
    pub fn markdown(&self) -> String {
        let mut s = String::new();
        let _ = writeln!(
            s,
            "{} seeds per point; t99 median [IQR] over the runs that reached 99 % (in 600 s); LB = the area bound; outside = off the water (land, islands, keep-out zones), over all runs of the point.\n",
            self.seeds
        );
        let _ = writeln!(
            s,
            "| area | n | method | done | t99 [s] | t99 / LB | runs outside | farthest outside [m] | most time outside | closest to the edge [m] |"
        );
        let _ = writeln!(s, "|---|---|---|---|---|---|---|---|---|---|");
        for c in &self.cells {
            let t99 = c.t99.map_or("–".into(), |t| {
                format!("{:.0} [{:.0}–{:.0}]", t.median, t.q1, t.q3)
            });
            let lb = c
                .t99_over_lb
                .map_or("–".into(), |t| format!("{:.2}", t.median));
            let _ = writeln!(
                s,
                "| {} | {} | {} | {}/{} | {} | {} | {}/{} | {:.2} | {:.2} % | {:.2} |",
                c.area,
                c.vessels,
                c.method,
                c.completed,
                c.runs,
                t99,
                lb,
                c.runs_outside,
                c.runs,
                c.outside_max_m,
                c.outside_share_max * 100.0,
                c.closest_m,
            );
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every built-in file is an area the server takes, with its islands
    /// and keep-out zones; the table shows what a run outside would.
    #[test]
    fn the_built_in_areas_resolve_and_the_table_shows_outside() {
        let a = areas().unwrap();
        assert_eq!(a.len(), AREAS.len());
        let island = &a[0].2.shape;
        assert_eq!(island.holes.len(), 1, "the island");
        assert!(!a[1].2.shape.zones.is_empty(), "the harbour's keep-outs");
        let cell = WaterCell {
            area: "harbour-keep-out.plan".into(),
            vessels: 5,
            method: Method::Lawnmower,
            runs: 8,
            completed: 0,
            t99: None,
            t99_over_lb: None,
            runs_outside: 1,
            outside_share_max: 0.0019,
            outside_max_m: 3.92,
            closest_m: 0.02,
        };
        let md = WaterSuite {
            seeds: 8,
            cells: vec![cell],
            wall_s: 1.0,
        }
        .markdown();
        assert!(
            md.contains("| harbour-keep-out.plan | 5 | lawnmower | 0/8 | – | – | 1/8 | 3.92 | 0.19 % | 0.02 |"),
            "{md}"
        );
    }
}
