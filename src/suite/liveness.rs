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
}
