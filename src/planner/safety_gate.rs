//! The fleet's stops: the invariant that keeps every pair apart.
//!
//! The filter's predictions of the other boats (constant motion, or a
//! stop) are guesses, and a crowd breaks them: each boat dodges what it
//! predicts of the others while they dodge it. What the ground station
//! does know is every boat's state and, once decided, its command. So
//! every command must also leave the boat a *stop* — the command for one
//! control step, then the throttle shut and the turn damped out — that keeps
//! `req` from every other boat's stop: its stop begun now, or after its
//! command of this tick where that is already decided (boats are decided
//! one after another). If every pair's stops were apart at the last tick,
//! each boat's stop begun now is the one it was checked with, so a stop
//! now always passes, and the pairs' stops stay apart: whatever the
//! predictions get wrong, no pair comes nearer than `req` while the model
//! holds. A pair whose stops are already nearer than `safe_distance` (a
//! start, a boat taken back from a person) keeps at least what it has.

use crate::planner::Vec2;
use crate::vessel::{Vessel, VesselParams, VesselState};

/// Control steps a stop is followed for: from full speed the vessel model
/// is within a few centimetres of where it comes to rest.
pub const GATE_STEPS: usize = 80;

/// Another boat's stop and what to keep from it.
#[derive(Clone, Copy, Debug)]
pub struct Gate<'a> {
    /// Its positions, one a control step from now; it stays at the last.
    pub path: &'a [Vec2],
    pub req: f64,
}

/// A stop rolled out: its positions, the state it stops from (after the
/// command's step, if it had one) and the state at its last point.
#[derive(Clone, Debug)]
pub struct Stop {
    pub path: Vec<Vec2>,
    pub from: VesselState,
    pub end: VesselState,
}

/// The positions of a boat from `me` that runs `first` for one control
/// step (`None`: not at all) and then stops, aiming each step at the
/// heading it has (its turn damped out, never steered back), one a
/// control step, up to [`GATE_STEPS`] and no further than where it has
/// stopped; with the state it stops from and the one it ends in.
pub fn contingency(
    params: &VesselParams,
    me: &VesselState,
    first: Option<(f64, f64)>,
    out: &mut Vec<Vec2>,
) -> (VesselState, VesselState) {
    out.clear();
    let mut v = Vessel::at(*params, *me);
    if let Some((h, u)) = first {
        v.step(h, u);
        out.push(Vec2::new(v.state.x, v.state.y));
    }
    let from = v.state;
    while out.len() < GATE_STEPS && !at_rest(&v.state) {
        // each step aims at the heading it starts from: a stop begun a
        // step later, from where this one is then, is the rest of this one
        v.step(v.state.heading, 0.0);
        out.push(Vec2::new(v.state.x, v.state.y));
    }
    if out.is_empty() {
        out.push(Vec2::new(v.state.x, v.state.y));
    }
    (from, v.state)
}

fn at_rest(s: &VesselState) -> bool {
    s.speed < 0.01 && s.throttle <= 0.0
}

/// [`contingency`] as a [`Stop`].
pub fn stop_after(params: &VesselParams, me: &VesselState, first: Option<(f64, f64)>) -> Stop {
    let mut path = Vec::with_capacity(GATE_STEPS);
    let (from, end) = contingency(params, me, first, &mut path);
    Stop { path, from, end }
}

impl Stop {
    /// The stop begun now from `me`, if `me` is (to rounding) the state
    /// this stop stops from: the rest of this one — a stop begun a step
    /// later is the rest of the one begun now (see [`contingency`]) — with
    /// the step it runs past the end of this one. None if `me` is elsewhere
    /// (the boat did not do what the model said).
    pub fn from_here(&self, params: &VesselParams, me: &VesselState, out: &mut Vec<Vec2>) -> bool {
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-9;
        let (f, m) = (&self.from, me);
        let same = close(f.x, m.x)
            && close(f.y, m.y)
            && close(crate::kinematics::wrap_angle(f.heading - m.heading), 0.0)
            && close(f.speed, m.speed)
            && close(f.yaw_rate, m.yaw_rate)
            && close(f.rudder, m.rudder)
            && close(f.throttle, m.throttle);
        // the first point is the command's step (a stop with none has
        // nothing to drop)
        if !same {
            return false;
        }
        out.clear();
        out.extend_from_slice(&self.path[1..]);
        if self.path.len() == GATE_STEPS && !at_rest(&self.end) {
            let mut v = Vessel::at(*params, self.end);
            v.step(v.state.heading, 0.0);
            out.push(Vec2::new(v.state.x, v.state.y));
        }
        if out.is_empty() {
            out.push(self.path[0]);
        }
        true
    }
}

/// How far a stop after any command can run: from full speed, plus the
/// command's step, m (a constant of the vessel).
pub fn longest_stop(params: &VesselParams) -> f64 {
    let full = VesselState {
        x: 0.0,
        y: 0.0,
        heading: 0.0,
        speed: params.u_max,
        yaw_rate: 0.0,
        rudder: 0.0,
        throttle: params.throttle_max,
    };
    let mut run = Vec::new();
    contingency(params, &full, Some((0.0, params.u_max)), &mut run);
    run.last().map_or(0.0, |p| p.norm())
}

/// The least distance between two stops, each staying at its last point.
pub fn stops_apart(a: &[Vec2], b: &[Vec2]) -> f64 {
    let n = a.len().max(b.len());
    let at = |p: &[Vec2], k: usize| p[k.min(p.len() - 1)];
    (0..n)
        .map(|k| (at(a, k) - at(b, k)).norm_squared())
        .fold(f64::INFINITY, f64::min)
        .sqrt()
}

/// A command, its stop's worst margin to the gates, and the stop.
type Rolled = ((f64, f64), f64, Stop);

/// The stops one filter call rolled out, by command: a command is rolled
/// out once however often it is checked, and the caller takes the chosen
/// one's stop instead of rolling it out again.
#[derive(Default)]
pub struct StopMemo {
    done: std::cell::RefCell<Vec<Rolled>>,
}

impl StopMemo {
    pub fn clear(&self) {
        self.done.borrow_mut().clear();
    }

    /// The stop after `cmd` from `me`, if this memo rolled it out.
    pub fn take(&self, cmd: (f64, f64)) -> Option<Stop> {
        let mut done = self.done.borrow_mut();
        let k = done.iter().position(|e| e.0 == cmd)?;
        Some(done.swap_remove(k).2)
    }
}

/// The other boats' stops a boat's commands are checked against, and
/// (where the caller wants the chosen command's stop) the memo of those
/// rolled out.
#[derive(Clone, Copy)]
pub struct Gates<'a> {
    pub of: &'a [Gate<'a>],
    pub memo: Option<&'a StopMemo>,
}

impl Gates<'_> {
    /// No other boat's stop to keep from.
    pub const NONE: Gates<'static> = Gates {
        of: &[],
        memo: None,
    };

    pub fn is_empty(&self) -> bool {
        self.of.is_empty()
    }

    /// The worst margin of `cmd`'s stop from `me` to the gates.
    pub(super) fn margin(&self, params: &VesselParams, me: &VesselState, cmd: (f64, f64)) -> f64 {
        if let Some(e) = self
            .memo
            .and_then(|m| m.done.borrow().iter().find(|e| e.0 == cmd).map(|e| e.1))
        {
            return e;
        }
        let stop = stop_after(params, me, Some(cmd));
        let m = self
            .of
            .iter()
            .map(|g| stops_apart(&stop.path, g.path) - g.req)
            .fold(f64::INFINITY, f64::min);
        if let Some(memo) = self.memo {
            memo.done.borrow_mut().push((cmd, m, stop));
        }
        m
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::vessel::Vessel;

    /// A boat at full speed and full rudder: the stop begun a step later,
    /// from where the first step left it, is the rest of the stop begun
    /// now (a stop steered back to the heading it began with is not: the
    /// fleet's stops would not carry over from one tick to the next).
    #[test]
    fn a_stop_begun_a_step_later_is_the_rest_of_the_stop() {
        let p = VesselParams::default();
        let mut v = Vessel::new(p, 0.0, 0.0, 2.0, 0.0);
        for _ in 0..30 {
            let h = v.state.heading + 1.0;
            v.step(h, 2.0);
        }
        assert!(v.state.yaw_rate.abs() > 0.5, "{:?}", v.state);
        let (mut now, mut later) = (Vec::new(), Vec::new());
        contingency(&p, &v.state, None, &mut now);
        let mut w = v;
        w.step(w.state.heading, 0.0);
        contingency(&p, &w.state, None, &mut later);
        // and the same from the stop after a command: its rest, and the
        // step past its end
        let cmd = (v.state.heading + 0.7, 1.5);
        let after = stop_after(&p, &v.state, Some(cmd));
        let mut x = v;
        x.step(cmd.0, cmd.1);
        let (mut fresh, mut reused) = (Vec::new(), Vec::new());
        contingency(&p, &x.state, None, &mut fresh);
        assert!(after.from_here(&p, &x.state, &mut reused));
        assert_eq!(fresh.len(), reused.len());
        for (a, b) in fresh.iter().zip(&reused) {
            assert!((a - b).norm() < 1e-9);
        }
        let mut elsewhere = x.state;
        elsewhere.x += 0.01;
        assert!(!after.from_here(&p, &elsewhere, &mut reused));
        assert!(now.len() > 10);
        // (a stop from full speed is followed for GATE_STEPS: the later one
        // runs a step past the end of the earlier)
        for (k, q) in later.iter().enumerate().take(now.len() - 1) {
            assert!((now[k + 1] - q).norm() < 1e-9, "step {k}");
        }
    }

    #[test]
    fn stops_of_different_lengths_compare_at_their_last_points() {
        let a = [
            Vec2::new(0.0, 0.0),
            Vec2::new(1.0, 0.0),
            Vec2::new(2.0, 0.0),
        ];
        let b = [Vec2::new(5.0, 0.0)];
        assert!((stops_apart(&a, &b) - 3.0).abs() < 1e-12);
        assert!((stops_apart(&b, &a) - 3.0).abs() < 1e-12);
    }
}
