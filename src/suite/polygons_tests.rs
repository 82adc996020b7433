//! Issue 31, part 3: the lawnmower baseline finishes on uploaded water.

use std::sync::Arc;

use crate::planner::{Method, PlannerConfig};
use crate::simulate::{RunSpec, Water, run};

fn t99(method: Method, seed: u64, n: usize, (cfg, w): (PlannerConfig, Arc<Water>)) -> f64 {
    let mut s = RunSpec::new(method, seed, n, cfg);
    s.water = Some(w);
    s.max_time = 900.0;
    let (r, _) = run(&s).unwrap();
    assert!(
        r.completed,
        "{method} seed {seed}: {:.1} % at {:.0} s",
        r.final_coverage * 100.0,
        r.sim_time
    );
    assert_eq!(r.outside_water.map_or(0.0, |o| o.max_m), 0.0, "{r:?}");
    r.t99.unwrap()
}

/// The lawnmower swept its lanes' navigable runs again and again and
/// never saw what lies beyond their ends by a slanted shore: 0 of 4 runs
/// of the concave bay and the island lake finished in 900 s. A boat done
/// with its sweep now goes for the water it has not seen.
#[test]
fn the_lawnmower_finishes_on_real_water() {
    for bytes in [
        include_bytes!("../../tests/fixtures/concave-bay.geojson").as_slice(),
        include_bytes!("../../tests/fixtures/island-lake.geojson").as_slice(),
    ] {
        t99(Method::Lawnmower, 1, 4, Water::upload(bytes).unwrap());
    }
    // and on a rectangle uploaded turned by 30° (lanes on the grid's axes
    // cut by every edge): 403 s before, from a sweep run again and again
    let (s, c) = 30f64.to_radians().sin_cos();
    let ring: Vec<(f64, f64)> = [(-20.0, -60.0), (20.0, -60.0), (20.0, 60.0), (-20.0, 60.0)]
        .iter()
        .map(|&(x, y)| (x * c - y * s, x * s + y * c))
        .collect();
    let t = t99(
        Method::Lawnmower,
        1,
        5,
        Water::upload(&super::liveness::geojson(&ring)).unwrap(),
    );
    assert!(t < 200.0, "{t:.0} s");
}

/// Issue 31, part 2: in the concave bay with a 0.2 m/s current setting
/// north-east, gusts and a boat lost at 30 s, `cells` boats stopped near
/// a corner drifted in for good: 11.7, 6.3, 8.4 and 20.1 m ashore in
/// these seeds. The way out the filter keeps after every stop was a
/// quarter turn, after which a boat across the current is still carried
/// onto the shore; it now turns on until the boat gains water.
#[test]
fn boats_in_a_current_keep_a_way_out_that_gains_water() {
    let (cfg, w) =
        Water::upload(include_bytes!("../../tests/fixtures/concave-bay.geojson")).unwrap();
    // (`--current 0.2@37 --gusts 0.2 --lose 2@30`)
    let to = 37f64.to_radians();
    for seed in [3, 7, 15, 19] {
        let mut s = RunSpec::new(Method::Cells, seed, 4, cfg.clone());
        s.water = Some(w.clone());
        s.world = crate::simulate::World {
            current: (0.2 * to.sin(), 0.2 * to.cos()),
            gust_mps: 0.2,
            lost: Some((1, 30.0)),
        };
        let (r, _) = run(&s).unwrap();
        let ashore = r.outside_water.map_or(0.0, |o| o.max_m);
        assert!(
            r.completed,
            "seed {seed}: {:.1} %",
            r.final_coverage * 100.0
        );
        assert!(ashore < 1.0, "seed {seed}: {ashore:.2} m ashore");
    }
}
