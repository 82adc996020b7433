//! What the water does to a headless run, as the built-in boats of `sim`
//! and `serve` have it: a current the boats drift with, wind gusts (a
//! slowly varying random push), and a boat whose link is lost at a time.

use rand_chacha::ChaCha8Rng;
use rand_chacha::rand_core::SeedableRng;

use crate::planner::{Observation, Vec2};
use crate::vessel::Vessel;

/// The water and the link of a run.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct World {
    /// Water current, m/s towards east and north (local x, y).
    pub current: (f64, f64),
    /// Standard deviation of the gusts' push, m/s (correlation time 20 s,
    /// as the built-in boats').
    pub gust_mps: f64,
    /// A boat (index) whose link is lost at a time (s): the planner hears
    /// no more of it and keeps clear of where it may be; the boat stops
    /// where its last command leaves it and holds there (a boat's
    /// autopilot, GUIDED at its destination or in LOITER, keeps station
    /// against the current; one left to drift would be the current's
    /// doing, not the planner's).
    pub lost: Option<(usize, f64)>,
}

impl World {
    /// No current and no gusts.
    fn calm(&self) -> bool {
        self.current == (0.0, 0.0) && self.gust_mps == 0.0
    }

    /// What the water does to a boat with gust `g`: the current and the
    /// gust, m/s.
    fn push(&self, g: (f64, f64)) -> Vec2 {
        Vec2::new(self.current.0 + g.0, self.current.1 + g.1)
    }
}

/// Gusts' correlation time, s.
const GUST_TAU_S: f64 = 20.0;
/// How far a lost boat is taken to drive on to its last target, s of its
/// last velocity (the mission's look-ahead).
const LOST_RUN_S: f64 = 2.0;
/// How large a lost boat's keep-clear disk grows, m (the mission's).
const LOST_RADIUS_M: f64 = crate::mission::tick::STALE_RADIUS_M;

/// The world's state over a run.
pub(super) struct WorldState {
    world: World,
    gusts: Vec<(f64, f64)>,
    rng: ChaCha8Rng,
    /// The lost boat's last observation.
    last: Option<Observation>,
}

impl WorldState {
    pub(super) fn new(world: World, n: usize, seed: u64) -> Self {
        WorldState {
            world,
            gusts: vec![(0.0, 0.0); n],
            rng: ChaCha8Rng::seed_from_u64(seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) ^ 0x5752),
            last: None,
        }
    }

    /// Whether boat `i` is lost at `t`.
    pub(super) fn is_lost(&self, i: usize, t: f64) -> bool {
        self.world.lost.is_some_and(|(j, at)| j == i && t >= at)
    }

    /// Takes the lost boat out of the planner's observations from its time
    /// on; returns the obstacle the planner keeps clear of (as a mission
    /// does for a stale boat: where its last velocity takes it in the
    /// look-ahead, a disk that grows with the time since).
    pub(super) fn observe(&mut self, t: f64, obs: &mut [Option<Observation>]) -> Vec<(Vec2, f64)> {
        let Some((i, at)) = self.world.lost else {
            return Vec::new();
        };
        let Some(o) = obs.get_mut(i) else {
            return Vec::new();
        };
        if t < at {
            self.last = *o;
            return Vec::new();
        }
        *o = None;
        let Some(last) = self.last else {
            return Vec::new();
        };
        let age = t - at;
        let p = last.position + last.velocity * age.min(LOST_RUN_S);
        let radius = (1.0 + 0.25 * last.velocity.norm().max(1.0) * age).min(LOST_RADIUS_M);
        vec![(p, radius)]
    }

    /// Adds the water's drift to each boat's velocity over ground, as a
    /// receiver measures it (the hull model's velocity is through the
    /// water; the built-in boats of `sim` report the sum too).
    pub(super) fn over_ground(&self, t: f64, obs: &mut [Option<Observation>]) {
        let w = self.world;
        if w.calm() {
            return;
        }
        for (i, (o, g)) in obs.iter_mut().zip(&self.gusts).enumerate() {
            if let (Some(o), false) = (o.as_mut(), self.is_lost(i, t)) {
                o.velocity += w.push(*g);
            }
        }
    }

    /// Moves every boat with the current and its gust over `dt` (all but
    /// a lost boat, which keeps station from `t` on).
    pub(super) fn drift(&mut self, boats: &mut [Vessel], dt: f64, t: f64) {
        let w = self.world;
        if w.calm() {
            return;
        }
        let k = dt / GUST_TAU_S;
        let sd = w.gust_mps * (2.0 * k).sqrt();
        let lost = w.lost.filter(|&(_, at)| t >= at).map(|(i, _)| i);
        for (i, (b, g)) in boats.iter_mut().zip(&mut self.gusts).enumerate() {
            if lost == Some(i) {
                continue;
            }
            if w.gust_mps > 0.0 {
                let (a, c) = (
                    crate::gnss::gauss(&mut self.rng),
                    crate::gnss::gauss(&mut self.rng),
                );
                *g = (g.0 * (1.0 - k) + sd * a, g.1 * (1.0 - k) + sd * c);
            }
            let v = w.push(*g);
            b.state.x += v.x * dt;
            b.state.y += v.y * dt;
        }
    }
}

/// `A@B` of a flag as its two numbers, each refused by what it means.
fn at_pair<A: std::str::FromStr, B: std::str::FromStr>(
    s: &str,
    example: &str,
    what: (&str, &str),
) -> Result<(A, B), String> {
    let (a, b) = s
        .split_once('@')
        .ok_or_else(|| format!("{s:?}: expected {example}"))?;
    let a = a
        .trim()
        .parse()
        .map_err(|_| format!("{a:?}: not {}", what.0))?;
    let b = b
        .trim()
        .parse()
        .map_err(|_| format!("{b:?}: not {}", what.1))?;
    Ok((a, b))
}

/// Parses `--current SPEED@TO` (m/s, the compass direction it flows to,
/// degrees: `0.3@90` flows east) into east and north m/s.
pub fn parse_current(s: &str) -> Result<(f64, f64), String> {
    let (speed, to): (f64, f64) = at_pair(
        s,
        "SPEED@TO, e.g. 0.3@90 (m/s, flowing to 90°)",
        ("a speed in m/s", "a compass direction in degrees"),
    )?;
    if !(speed.is_finite() && (0.0..=3.0).contains(&speed)) {
        return Err(format!("{speed}: must be in [0, 3] m/s"));
    }
    if !to.is_finite() {
        return Err(format!("{to}: not a direction"));
    }
    let a = crate::geo::compass_to_enu(to.to_radians());
    Ok((speed * a.cos(), speed * a.sin()))
}

/// Parses `--lose N@T`: boat N (1-based, as the table numbers them) lost
/// at T seconds.
pub fn parse_lost(s: &str) -> Result<(usize, f64), String> {
    let (n, t): (usize, f64) = at_pair(
        s,
        "BOAT@T, e.g. 3@40 (boat 3 at 40 s)",
        ("a boat number (1, 2, …)", "a time in seconds"),
    )?;
    if n == 0 {
        return Err("boats are numbered from 1".into());
    }
    if !(t.is_finite() && t >= 0.0) {
        return Err(format!("{t}: must be a time ≥ 0 s"));
    }
    Ok((n - 1, t))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::vessel::VesselParams;

    #[test]
    fn flags_parse_and_refuse_what_they_cannot_mean() {
        let (e, n) = parse_current("0.5@90").unwrap();
        assert!((e - 0.5).abs() < 1e-9 && n.abs() < 1e-9, "{e} {n}");
        let (e, n) = parse_current("1@0").unwrap();
        assert!(e.abs() < 1e-9 && (n - 1.0).abs() < 1e-9);
        for bad in ["0.5", "x@1", "1@y", "9@0", "-1@0", "NaN@0", "1@inf"] {
            assert!(parse_current(bad).is_err(), "{bad}");
        }
        assert_eq!(parse_lost("3@40").unwrap(), (2, 40.0));
        for bad in ["0@1", "3", "a@1", "1@-2", "1@nan"] {
            assert!(parse_lost(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn a_current_moves_every_boat_and_a_lost_boat_leaves_the_plan() {
        let p = VesselParams::default();
        let mut boats = vec![Vessel::new(p, 0.0, 0.0, 0.0, 0.0); 2];
        let mut w = WorldState::new(
            World {
                current: (0.5, 0.0),
                gust_mps: 0.0,
                lost: Some((1, 1.0)),
            },
            2,
            1,
        );
        for k in 0..20 {
            w.drift(&mut boats, 0.1, k as f64 * 0.1);
        }
        // the lost boat keeps station once lost (at 1 s)
        assert!(
            (boats[0].state.x - 1.0).abs() < 1e-9,
            "{}",
            boats[0].state.x
        );
        assert!(
            (boats[1].state.x - 0.5).abs() < 1e-9,
            "{}",
            boats[1].state.x
        );
        let o = boats[1].observation();
        let mut obs = vec![Some(boats[0].observation()), Some(o)];
        assert!(w.observe(0.9, &mut obs).is_empty() && obs[1].is_some());
        let near = w.observe(1.0, &mut obs);
        assert!(obs[1].is_none() && obs[0].is_some());
        assert_eq!(near.len(), 1);
        assert!((near[0].0 - o.position).norm() < 1e-9);
        assert!(w.is_lost(1, 1.5) && !w.is_lost(0, 1.5) && !w.is_lost(1, 0.5));
        // a receiver measures the velocity over ground: the hull's through
        // the water and the current (the planner estimates the drift from
        // it, as from a real boat's GLOBAL_POSITION_INT)
        let mut obs = vec![Some(boats[0].observation()), None];
        let through = obs[0].unwrap().velocity;
        w.over_ground(0.5, &mut obs);
        let over = obs[0].unwrap().velocity;
        assert!(
            (over - through - Vec2::new(0.5, 0.0)).norm() < 1e-12,
            "{over:?}"
        );
    }

    #[test]
    fn gusts_push_boats_apart_and_are_the_same_for_a_seed() {
        let p = VesselParams::default();
        let world = World {
            gust_mps: 0.5,
            ..World::default()
        };
        let run = |seed| {
            let mut boats = vec![Vessel::new(p, 0.0, 0.0, 0.0, 0.0); 2];
            let mut w = WorldState::new(world, 2, seed);
            for k in 0..600 {
                w.drift(&mut boats, 0.1, k as f64 * 0.1);
            }
            (boats[0].state.x, boats[1].state.x)
        };
        let a = run(7);
        assert_eq!(a, run(7));
        assert_ne!(a, run(8));
        assert!(a.0 != a.1 && a.0.abs() > 1e-3);
    }
}
