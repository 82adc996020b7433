use super::*;
use crate::simulate::initial_states;
use crate::vessel::Vessel;

fn observe(boats: &[Vessel]) -> Vec<Option<Observation>> {
    boats.iter().map(|b| Some(b.observation())).collect()
}

/// Runs both engines side by side on the same boats and demands the same
/// guidance, bit for bit, every tick.
fn lockstep(
    cfg: PlannerConfig,
    method: Method,
    n: usize,
    seed: u64,
    ticks: usize,
    drop: Option<(usize, std::ops::Range<usize>)>,
) {
    let mut fast: Planner<FastMaps> = Planner::new(cfg.clone(), method, n).unwrap();
    let mut naive: Planner<NaiveMaps> = Planner::new(cfg.clone(), method, n).unwrap();
    let params = cfg.vessel_params();
    let mut boats: Vec<Vessel> = initial_states(&cfg, n, seed)
        .iter()
        .map(|s| Vessel::new(params, s.x, s.y, s.vx, s.vy))
        .collect();
    for k in 0..ticks {
        let t = k as f64 * cfg.dt;
        let mut obs = observe(&boats);
        if let Some((i, r)) = &drop
            && r.contains(&k)
        {
            obs[*i] = None;
        }
        let gf = fast.step(t, &obs).to_vec();
        let gn = naive.step(t, &obs).to_vec();
        assert_eq!(gf, gn, "guidance differs at tick {k}");
        assert_eq!(
            fast.coverage(),
            naive.coverage(),
            "coverage differs at tick {k}"
        );
        for i in 0..n {
            assert_eq!(
                fast.vessel(i),
                naive.vessel(i),
                "vessel {i} differs at tick {k}"
            );
        }
        for (b, g) in boats.iter_mut().zip(&gf) {
            if let Some(g) = g {
                b.step(g.heading_rad, g.speed_mps);
            }
        }
    }
}

#[test]
fn fast_planner_equals_naive_oracle() {
    let cfg = PlannerConfig {
        area_initial: Extent::square(16.0),
        area_final: Extent::square(30.0),
        ..PlannerConfig::default()
    };
    lockstep(cfg.clone(), Method::Paper, 4, 11, 700, None);
    lockstep(cfg.clone(), Method::Shared, 3, 5, 400, None);
    // a vessel lost for a while and back
    lockstep(cfg, Method::Paper, 3, 2, 500, Some((1, 100..220)));
}

#[test]
fn lost_vessel_keeps_its_cells_and_rejoins() {
    let cfg = PlannerConfig::default();
    let mut p: Planner = Planner::new(cfg, Method::Paper, 2).unwrap();
    let at = |x: f64| {
        Some(Observation {
            position: Vec2::new(x, 0.0),
            velocity: Vec2::zeros(),
            heading_rad: 0.0,
            accuracy_m: 0.0,
        })
    };
    p.step(0.0, &[at(-10.0), at(10.0)]);
    let both = p.coverage().covered_cells;
    let g = p.step(0.1, &[at(-10.0), None]);
    assert!(g[1].is_none() && g[0].is_some());
    assert_eq!(
        p.coverage().covered_cells,
        both,
        "a lost vessel's cells stay covered"
    );
    let g = p.step(0.2, &[at(-10.0), at(10.0)]);
    assert!(g[1].is_some());
}

#[test]
fn timeout_bans_the_target_and_reselects() {
    let cfg = PlannerConfig {
        target_timeout: 1.0,
        ..PlannerConfig::default()
    };
    let mut p: Planner = Planner::new(cfg, Method::Paper, 1).unwrap();
    // a vessel that never moves: its first target (just beyond d_s) is
    // neither reached nor covered, so only the timeout re-selects
    let still = [Some(Observation {
        position: Vec2::new(0.1, 0.2),
        velocity: Vec2::zeros(),
        heading_rad: 0.0,
        accuracy_m: 0.0,
    })];
    p.step(0.0, &still);
    let first = p.vessel(0).target.unwrap();
    for k in 1..10 {
        p.step(k as f64 * 0.1, &still);
        assert_eq!(p.vessel(0).target.unwrap(), first);
    }
    p.step(1.0, &still);
    let v = p.vessel(0);
    assert_eq!(v.triggers.timeout, 1);
    assert_eq!(v.banned_cells, 1);
    assert_ne!(
        v.target.unwrap(),
        first,
        "a banned cell is not chosen again"
    );
    // the timer restarted with the new target
    p.step(1.1, &still);
    assert_eq!(p.vessel(0).triggers.timeout, 1);
}

#[test]
fn conflicting_targets_resolve_to_the_closer_vessel() {
    let cfg = PlannerConfig::default();
    let mut p: Planner = Planner::new(cfg, Method::Paper, 2).unwrap();
    // two vessels side by side heading the same way pick nearby targets;
    // after a few ticks no two targets are within d_s unless one holds
    let obs = |y: f64| Observation {
        position: Vec2::new(-12.0, y),
        velocity: Vec2::new(1.0, 0.0),
        heading_rad: 0.0,
        accuracy_m: 0.0,
    };
    for k in 0..5 {
        p.step(k as f64 * 0.1, &[Some(obs(0.0)), Some(obs(1.0))]);
    }
    let (a, b) = (p.vessel(0).target.unwrap(), p.vessel(1).target.unwrap());
    let d = ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt();
    assert!(d > 5.0, "targets {a:?} and {b:?} are {d} m apart");
}

#[test]
fn holds_when_own_map_is_complete() {
    let cfg = PlannerConfig {
        area_initial: Extent::square(4.0),
        area_final: Extent::square(4.0),
        growth: 0.0,
        ..PlannerConfig::default()
    };
    let mut p: Planner = Planner::new(cfg, Method::Paper, 1).unwrap();
    let g = p.step(
        0.0,
        &[Some(Observation {
            position: Vec2::zeros(),
            velocity: Vec2::new(1.0, 0.0),
            heading_rad: 0.3,
            accuracy_m: 0.0,
        })],
    )[0]
    .unwrap();
    assert!(g.holding);
    assert_eq!(g.speed_mps, 0.0);
    assert_eq!(g.heading_rad, 0.3);
    assert!(p.complete());
}

/// The shore matters along the whole way to an aim: an aim behind the
/// boat is reached by a half circle first (seed 2 of the island lake with
/// `cells` swung a boat 6 m onto the island turning back to an aim 4 m
/// away, the turn beyond what the filter looked at).
#[test]
fn the_shore_is_checked_through_the_turn_to_an_aim_behind() {
    let params = crate::vessel::VesselParams::default();
    let radius = params.u_max / params.max_yaw_rate();
    let o = Observation {
        position: Vec2::new(0.0, 0.0),
        velocity: Vec2::new(2.0, 0.0),
        heading_rad: 0.0,
        accuracy_m: 0.0,
    };
    let ahead = super::guard::reach_to(&params, &o, Vec2::new(4.0, 0.0));
    let behind = super::guard::reach_to(&params, &o, Vec2::new(-4.0, 0.0));
    assert!((ahead - 5.0).abs() < 1e-9, "{ahead}");
    assert!(
        (behind - (5.0 + radius * std::f64::consts::PI)).abs() < 1e-9,
        "{behind}"
    );
    // a half circle of radius R is πR long: all of it is looked at
    assert!(behind - 4.0 - 1.0 >= std::f64::consts::PI * radius - 1e-9);
}
