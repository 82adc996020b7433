//! Through water: every method's guidance, on an area with a shore, is
//! turned into guidance that stays in navigable water.
//!
//! A method aims at a point (its target, waypoint or lane end). Where that
//! point is nearer the shore than the margin (or on land), the boat aims at
//! the nearest navigable point instead — a sensor of range d_s still sees
//! the water between it and the shore. Where the straight run to the aim
//! crosses land, an island or a keep-out zone, the boat follows a shortest
//! path through navigable water (A* on the grid), steering at the farthest
//! point of it in sight. Guidance whose aim is navigable and in sight is
//! left as the method made it.

use super::grid::WaterMap;
use super::{Guidance, Observation, Vec2};

/// How many path cells ahead the boat looks for the farthest one in sight.
const LOOK_CELLS: usize = 240;
/// Path cells between two sight checks.
const LOOK_STRIDE: usize = 4;

/// One boat's path through water, kept while its goal holds.
#[derive(Clone, Debug, Default)]
pub struct Route {
    goal: Option<usize>,
    path: Vec<usize>,
    /// The path cell steered at.
    next: usize,
    /// Paths planned around land.
    pub detours: u64,
}

impl Route {
    fn clear(&mut self) {
        self.goal = None;
        self.path.clear();
        self.next = 0;
    }
}

/// Guidance `g` of a boat at `o`, kept in navigable water.
pub fn through_water(w: &WaterMap, r: &mut Route, o: &Observation, g: Guidance) -> Guidance {
    if g.holding || g.speed_mps <= 0.0 {
        return g;
    }
    let p = o.position;
    let aim = Vec2::new(g.target[0], g.target[1]);
    let Some(goal_cell) = w.nearest_navigable(aim) else {
        return hold(g, o);
    };
    let aim_ok = w.navigable_at(aim);
    let goal = if aim_ok {
        aim
    } else {
        w.geom.centre(goal_cell)
    };
    if w.clear_line(p, goal) {
        r.clear();
        return if aim_ok { g } else { toward(g, p, goal) };
    }
    let lost = r
        .path
        .get(r.next)
        .is_none_or(|&c| !w.clear_line(p, w.geom.centre(c)));
    if r.goal != Some(goal_cell) || lost {
        r.path = w.path(p, goal_cell).unwrap_or_default();
        r.goal = Some(goal_cell);
        r.next = 0;
        r.detours += 1;
    }
    if r.path.is_empty() {
        // no path through water to it: back into navigable water
        return match w.nearest_navigable(p) {
            Some(c) => toward(g, p, w.geom.centre(c)),
            None => hold(g, o),
        };
    }
    // the farthest path cell in sight, looking a stretch ahead
    let end = (r.next + LOOK_CELLS).min(r.path.len() - 1);
    let mut k = end;
    while k > r.next {
        if w.clear_line(p, w.geom.centre(r.path[k])) {
            break;
        }
        k = k.saturating_sub(LOOK_STRIDE).max(r.next);
    }
    r.next = k;
    toward(g, p, w.geom.centre(r.path[k]))
}

/// `g` re-aimed straight at `q` (its target now: the point steered at),
/// slowing over the last 2 m.
fn toward(g: Guidance, p: Vec2, q: Vec2) -> Guidance {
    let d = q - p;
    let dist = d.norm();
    let h = if dist > 1e-9 {
        d.y.atan2(d.x)
    } else {
        g.heading_rad
    };
    let u = g.speed_mps * (dist / 2.0).clamp(0.0, 1.0);
    Guidance {
        velocity: [u * h.cos(), u * h.sin()],
        heading_rad: h,
        speed_mps: u,
        target: [q.x, q.y],
        ..g
    }
}

fn hold(g: Guidance, o: &Observation) -> Guidance {
    Guidance {
        velocity: [0.0, 0.0],
        heading_rad: o.heading_rad,
        speed_mps: 0.0,
        ..g
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::planner::grid::ring_grid;
    use crate::planner::{PlannerConfig, safety};

    fn square(x0: f64, y0: f64, x1: f64, y1: f64) -> Vec<Vec2> {
        vec![
            Vec2::new(x0, y0),
            Vec2::new(x1, y0),
            Vec2::new(x1, y1),
            Vec2::new(x0, y1),
        ]
    }

    fn lake() -> WaterMap {
        let rings = vec![
            square(-30.0, -30.0, 30.0, 30.0),
            square(-10.0, -10.0, 10.0, 10.0),
        ];
        WaterMap::new(ring_grid(&rings[0], 0.5), &rings, 3.0, 5.0)
    }

    fn heading_south(at: Vec2) -> Observation {
        Observation {
            position: at,
            velocity: Vec2::new(0.0, -2.0),
            heading_rad: -std::f64::consts::FRAC_PI_2,
            accuracy_m: 0.0,
        }
    }

    fn aiming_at(q: Vec2) -> Guidance {
        Guidance {
            velocity: [0.0, -2.0],
            heading_rad: -std::f64::consts::FRAC_PI_2,
            speed_mps: 2.0,
            target: [q.x, q.y],
            holding: false,
        }
    }

    #[test]
    fn a_target_behind_the_island_is_reached_around_it() {
        let w = lake();
        let mut r = Route::default();
        let o = heading_south(Vec2::new(0.0, 20.0));
        let g = through_water(&w, &mut r, &o, aiming_at(Vec2::new(0.0, -20.0)));
        assert_eq!(r.detours, 1);
        let q = Vec2::new(g.target[0], g.target[1]);
        assert!(w.navigable_at(q) && w.clear_line(o.position, q), "{q:?}");
        assert!(q.x.abs() > 10.0, "steers past the island's side: {q:?}");
        // in open water with the target in sight: the method's guidance as it was
        let g0 = aiming_at(Vec2::new(-20.0, -20.0));
        let o = heading_south(Vec2::new(-20.0, 20.0));
        assert_eq!(through_water(&w, &mut r, &o, g0), g0);
        // a target on the shore: the nearest navigable point instead
        let g = through_water(&w, &mut r, &o, aiming_at(Vec2::new(-20.0, 29.5)));
        let q = Vec2::new(g.target[0], g.target[1]);
        assert!(w.navigable_at(q) && q.y < 27.0 && q.y > 26.0, "{q:?}");
    }

    #[test]
    fn the_filter_keeps_a_boat_running_at_the_shore_off_it() {
        let w = lake();
        let (params, sp) = filter_params();
        let d = |p: Vec2| w.shore_distance(p);
        let shore = safety::Shore {
            distance: &d,
            keep: 0.5,
            reach: 3.0,
            drift: Vec2::zeros(),
        };
        // 5 m north of the island at full speed, aiming 2 m short of it:
        // it cannot stop in time unless it turns
        let me = safety::own_state(
            &params,
            Vec2::new(0.0, 15.0),
            -std::f64::consts::FRAC_PI_2,
            2.0,
            0.0,
        );
        let f = safety::filter_near_shore(
            &params,
            &sp,
            &me,
            (me.heading, 2.0),
            &[],
            Some(&shore),
            safety::Gates::NONE,
        );
        assert!(f.changed);
        let mut v = crate::vessel::Vessel::at(params, me);
        for _ in 0..60 {
            v.step(f.heading, f.speed);
            assert!(
                w.shore_distance(Vec2::new(v.state.x, v.state.y)) > 0.0,
                "{:?}",
                v.state
            );
        }
        // without the shore it would have run aground
        let mut v = crate::vessel::Vessel::at(params, me);
        let aground = (0..60).any(|_| {
            v.step(me.heading, 2.0);
            w.shore_distance(Vec2::new(v.state.x, v.state.y)) <= 0.0
        });
        assert!(aground);
    }

    /// The default boat and safety filter.
    fn filter_params() -> (crate::vessel::VesselParams, safety::SafetyParams) {
        let cfg = PlannerConfig::default();
        let sp = safety::SafetyParams {
            safe_distance: cfg.safe_distance,
            margin: cfg.safety_margin,
            horizon: cfg.safety_horizon,
            stop_turns: true,
            opening: false,
        };
        (cfg.vessel_params(), sp)
    }

    /// Closed loop: the boat steers at `aim(t)` at full speed through the
    /// shore filter each control step (as the planner's shore filter does:
    /// the shore matters along the way to the aim); the distances from the
    /// shore it passes.
    fn sail(w: &WaterMap, from: Vec2, heading: f64, aim: impl Fn(f64) -> Vec2) -> Vec<f64> {
        let (params, sp) = filter_params();
        let d = |p: Vec2| w.shore_distance(p);
        let me = safety::own_state(&params, from, heading, 2.0, 0.0);
        let mut v = crate::vessel::Vessel::at(params, me);
        let mut seen = Vec::new();
        for k in 0..200 {
            let p = Vec2::new(v.state.x, v.state.y);
            let a = aim(k as f64 * params.control_dt);
            let to = a - p;
            let turn = crate::planner::field::wrap_angle(to.y.atan2(to.x) - v.state.heading).abs();
            let shore = safety::Shore {
                distance: &d,
                keep: 0.5,
                reach: to.norm() + 1.0 + params.u_max / params.max_yaw_rate() * turn,
                drift: Vec2::zeros(),
            };
            let f = safety::filter_near_shore(
                &params,
                &sp,
                &v.state,
                (to.y.atan2(to.x), 2.0),
                &[],
                Some(&shore),
                safety::Gates::NONE,
            );
            v.step(f.heading, f.speed);
            seen.push(w.shore_distance(Vec2::new(v.state.x, v.state.y)));
        }
        seen
    }

    /// Off the water (carried there, or an outline drawn a little inside
    /// the real shore) the shore used to read 0 everywhere: every way was
    /// as bad as any other and the boat stayed on the land for good (3 m
    /// ashore for the rest of a 600 s run). The distance off the water is
    /// now negative, and the filter takes the boat back.
    #[test]
    fn a_boat_ashore_is_brought_back_to_the_water() {
        let w = lake();
        // 2 m onto the island, its aim across it
        let seen = sail(
            &w,
            Vec2::new(0.0, 8.0),
            -std::f64::consts::FRAC_PI_2,
            |_| Vec2::new(0.0, -20.0),
        );
        assert!(seen[0] < 0.0, "starts ashore: {}", seen[0]);
        let back = seen.iter().position(|&d| d > 0.0);
        assert!(
            back.is_some(),
            "still {:.2} m ashore",
            -seen[seen.len() - 1]
        );
        let last = seen[back.unwrap()..]
            .iter()
            .copied()
            .fold(f64::INFINITY, f64::min);
        assert!(
            last >= 0.0,
            "back on the water, then ashore again ({last:.2})"
        );
    }
}
