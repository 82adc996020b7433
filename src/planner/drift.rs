//! The water's drift as the fleet sees it: the current (and the common
//! part of the wind's push) estimated from the boats' own velocities over
//! ground, for the safety filter to carry in its rollouts against the
//! shore (the shore is fixed to the ground; a boat's hull model is of its
//! motion through the water).
//!
//! A hull without sway moves through the water along its heading ψ, so
//! the part of its velocity over ground across the heading, `v·n` with
//! `n = (−sin ψ, cos ψ)`, is the drift's part across it: `c·n`. Each
//! moving boat the planner commands gives one such equation a tick; over
//! boats on different headings (or one boat turning) they fix both
//! components. They are solved in the least-squares sense, the older ones
//! weighed down with a time constant of [`TAU_S`], and drawn towards no
//! drift by [`PRIOR_S`] seconds' worth of a boat's equations: a component
//! nothing measured (every boat on parallel lanes) reads as none, which is
//! what the filter assumed before.

use super::{Observation, Vec2};

/// How long an equation counts in the fleet's estimate, s (e-folding).
pub const TAU_S: f64 = 20.0;
/// The same in a boat's own estimate, s: what pushes one boat and not the
/// others (a gust, its own wind) changes faster than the current.
pub const OWN_TAU_S: f64 = 5.0;
/// The pull of the fleet's estimate towards no drift, and of a boat's own
/// towards the fleet's, in seconds of one boat's equations.
pub const PRIOR_S: f64 = 0.5;
/// Boats slower than this are not used, m/s: a boat holding station (an
/// autopilot's LOITER) pushes against the current it would show.
pub const MOVING_MPS: f64 = 0.3;
/// Less drift than this reads as none, m/s: a receiver's velocity noise
/// (and rounding in calm water) is not a current.
pub const DEAD_MPS: f64 = 0.03;
/// The most drift the estimate reports, m/s (a tidal race; beyond it a
/// velocity is more likely a glitch than water).
pub const MAX_MPS: f64 = 2.0;

/// Weighted normal equations of a drift.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct Sums {
    /// Σ w·n·nᵀ (xx, xy, yy).
    a: [f64; 3],
    /// Σ w·n·(v·n).
    b: [f64; 2],
}

impl Sums {
    fn fade(&mut self, keep: f64) {
        for x in self.a.iter_mut().chain(self.b.iter_mut()) {
            *x *= keep;
        }
    }

    fn add(&mut self, w: f64, n: Vec2, across: f64) {
        self.a[0] += w * n.x * n.x;
        self.a[1] += w * n.x * n.y;
        self.a[2] += w * n.y * n.y;
        self.b[0] += w * n.x * across;
        self.b[1] += w * n.y * across;
    }

    /// The least-squares drift drawn towards `prior` (bounded).
    fn solve(&self, prior: Vec2) -> Vec2 {
        let (xx, xy, yy) = (self.a[0] + PRIOR_S, self.a[1], self.a[2] + PRIOR_S);
        let (bx, by) = (self.b[0] + PRIOR_S * prior.x, self.b[1] + PRIOR_S * prior.y);
        let det = xx * yy - xy * xy;
        if det.is_nan() || det <= 1e-9 {
            return prior;
        }
        let c = Vec2::new((yy * bx - xy * by) / det, (xx * by - xy * bx) / det);
        if !(c.x.is_finite() && c.y.is_finite()) {
            return Vec2::zeros();
        }
        let s = c.norm();
        if s > MAX_MPS { c * (MAX_MPS / s) } else { c }
    }
}

/// The fleet's drift and each boat's own.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Drift {
    fleet: Sums,
    own: Vec<Sums>,
    /// The fleet's estimate as of the last update.
    common: Vec2,
    /// The time of the last update, s.
    at: Option<f64>,
}

impl Drift {
    /// Adds this tick's equations: every boat in `obs` that `commanded`
    /// admits and that is moving.
    pub fn update(
        &mut self,
        t: f64,
        obs: &[Option<Observation>],
        commanded: impl Fn(usize) -> bool,
    ) {
        let dt = match self.at {
            Some(at) if t > at => t - at,
            Some(_) => return,
            None => 0.0,
        };
        self.at = Some(t);
        self.own.resize(obs.len(), Sums::default());
        self.fleet.fade((-dt / TAU_S).exp());
        let keep = (-dt / OWN_TAU_S).exp();
        for s in &mut self.own {
            s.fade(keep);
        }
        // a first tick weighs as one control step would
        let w = if dt > 0.0 { dt.min(1.0) } else { 0.1 };
        for (i, o) in obs.iter().enumerate() {
            let Some(o) = o else { continue };
            let v = o.velocity;
            let usable = commanded(i)
                && v.x.is_finite()
                && v.y.is_finite()
                && o.heading_rad.is_finite()
                && v.norm() >= MOVING_MPS;
            if !usable {
                continue;
            }
            let (s, c) = o.heading_rad.sin_cos();
            let n = Vec2::new(-s, c);
            let across = v.dot(&n);
            self.fleet.add(w, n, across);
            self.own[i].add(w, n, across);
        }
        self.common = self.fleet.solve(Vec2::zeros());
    }

    /// The fleet's drift, m/s east and north (none until measured).
    pub fn current(&self) -> Vec2 {
        dead(self.common)
    }

    /// Boat `i`'s drift: its own equations, the fleet's estimate where
    /// they say nothing.
    pub fn of(&self, i: usize) -> Vec2 {
        match self.own.get(i) {
            Some(s) => dead(s.solve(self.common)),
            None => self.current(),
        }
    }
}

/// `c`, or none below [`DEAD_MPS`].
fn dead(c: Vec2) -> Vec2 {
    if c.norm() < DEAD_MPS {
        Vec2::zeros()
    } else {
        c
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ob(heading: f64, speed: f64, c: Vec2) -> Option<Observation> {
        let h = Vec2::new(heading.cos(), heading.sin());
        Some(Observation {
            position: Vec2::zeros(),
            velocity: h * speed + c,
            heading_rad: heading,
            accuracy_m: 0.0,
        })
    }

    #[test]
    fn boats_on_different_headings_find_the_current() {
        let c = Vec2::new(0.12, 0.16);
        let mut d = Drift::default();
        for k in 0..300 {
            let t = k as f64 * 0.1;
            let obs = [ob(0.3, 2.0, c), ob(2.0, 1.5, c), ob(-1.2, 2.0, c)];
            d.update(t, &obs, |_| true);
        }
        let e = d.current();
        assert!((e - c).norm() < 0.02, "{e:?}");
    }

    #[test]
    fn a_turning_boat_alone_finds_it_and_parallel_lanes_give_only_the_part_across() {
        let c = Vec2::new(-0.2, 0.1);
        let mut d = Drift::default();
        for k in 0..600 {
            let t = k as f64 * 0.1;
            d.update(t, &[ob(t * 0.3, 2.0, c)], |_| true);
        }
        assert!((d.current() - c).norm() < 0.03, "{:?}", d.current());
        // every boat north or south: east is measured, north is not
        let mut d = Drift::default();
        for k in 0..300 {
            let t = k as f64 * 0.1;
            let obs = [
                ob(std::f64::consts::FRAC_PI_2, 2.0, c),
                ob(-std::f64::consts::FRAC_PI_2, 2.0, c),
            ];
            d.update(t, &obs, |_| true);
        }
        let e = d.current();
        assert!((e.x - c.x).abs() < 0.01 && e.y.abs() < 1e-3, "{e:?}");
    }

    #[test]
    fn still_boats_unknown_boats_and_garbage_give_no_drift() {
        let c = Vec2::new(0.5, 0.0);
        let mut d = Drift::default();
        let nan = Some(Observation {
            position: Vec2::zeros(),
            velocity: Vec2::new(f64::NAN, 1.0),
            heading_rad: 0.0,
            accuracy_m: 0.0,
        });
        for k in 0..100 {
            let t = k as f64 * 0.1;
            d.update(
                t,
                &[ob(1.0, 0.0, Vec2::zeros()), ob(1.0, 2.0, c), nan],
                |i| i != 1,
            );
        }
        assert_eq!(d.current(), Vec2::zeros());
        // a huge reading is bounded
        let mut d = Drift::default();
        for k in 0..100 {
            let t = k as f64 * 0.1;
            d.update(t, &[ob(0.0, 2.0, Vec2::new(0.0, 50.0))], |_| true);
        }
        assert!((d.current().norm() - MAX_MPS).abs() < 1e-9);
    }

    #[test]
    fn a_boat_pushed_apart_from_the_fleet_sees_its_own_push() {
        let c = Vec2::new(0.1, 0.0);
        let gust = Vec2::new(0.0, 0.3);
        let mut d = Drift::default();
        for k in 0..300 {
            let t = k as f64 * 0.1;
            let obs = [
                ob(0.0, 2.0, c + gust),
                ob(1.0, 2.0, c),
                ob(2.0, 2.0, c),
                ob(-2.0, 2.0, c),
            ];
            d.update(t, &obs, |_| true);
        }
        // boat 0 runs east: the push across it (north) is its own; the
        // fleet's current along it (east) comes from the others
        let e = d.of(0);
        assert!((e.y - (c + gust).y).abs() < 0.03, "{e:?} {:?}", d.current());
        assert!(
            (e.x - d.current().x).abs() < 1e-9,
            "{e:?} {:?}",
            d.current()
        );
        // the others, on other headings, each nearer the current than the
        // fleet's estimate that boat 0's push spoils
        for i in 1..4 {
            assert!(
                (d.of(i) - c).norm() < (d.current() - c).norm(),
                "{i}: {:?}",
                d.of(i)
            );
        }
        // a boat never heard of: the fleet's
        assert_eq!(d.of(9), d.current());
    }

    #[test]
    fn old_equations_fade() {
        let mut d = Drift::default();
        for k in 0..300 {
            let t = k as f64 * 0.1;
            d.update(t, &[ob(t, 2.0, Vec2::new(0.3, 0.0))], |_| true);
        }
        for k in 300..1500 {
            let t = k as f64 * 0.1;
            d.update(t, &[ob(t, 2.0, Vec2::zeros())], |_| true);
        }
        assert!(d.current().norm() < 0.01, "{:?}", d.current());
    }
}
