//! Liveness on water: no boat held for good near a shore or another boat.
//!
//! The findings of issue 31 as tests: runs that stalled for good before the
//! right of way (`planner/way.rs`) and the stop-last rule of the filter
//! (`planner/safety.rs`), each on the case and seed where it was measured.

#[cfg(test)]
mod tests {
    use std::sync::Arc;

    use crate::planner::Method;
    use crate::simulate::{RunSpec, Water, run};

    /// The 44 m harbour square of `tests/server.rs` (growing from 0.6 of
    /// its size at 2 %/s), resolved as the server resolves an upload.
    fn harbour() -> (crate::planner::PlannerConfig, Arc<Water>) {
        let bytes = include_bytes!("../../tests/fixtures/liveness/harbour-square-44m.geojson");
        let r = crate::mission::spec::parse_upload(bytes, &Default::default())
            .unwrap()
            .resolve()
            .unwrap();
        let w = Water::of(&r).unwrap();
        (r.cfg.clone(), Arc::new(w))
    }

    /// Runs `method` with 5 boats on the harbour at `seed` to 99 %.
    fn completes(method: Method, seed: u64) {
        let (cfg, water) = harbour();
        let mut s = RunSpec::new(method, seed, 5, cfg);
        s.water = Some(water);
        s.max_time = 400.0;
        let (r, _) = run(&s).unwrap();
        assert!(
            r.completed,
            "{method} seed {seed}: {:.1} % at {:.0} s",
            r.final_coverage * 100.0,
            r.sim_time
        );
        assert!(r.min_separation_after_opening >= 3.0, "{r:?}");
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
            s.max_time = 400.0;
            let (r, _) = run(&s).unwrap();
            assert!(
                r.completed,
                "seed {seed}: {:.1} % at {:.0} s",
                r.final_coverage * 100.0,
                r.sim_time
            );
            assert!(r.min_separation_after_opening >= 3.0, "{r:?}");
        }
    }
}
