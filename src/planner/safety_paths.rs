//! The safety filter's view of the other boats: their predicted paths
//! over the horizon and what each must keep.

use super::{STOP_S, Track};
use crate::kinematics::small_sin_cos;
use crate::planner::Vec2;

/// Positions of a track over the horizon, one a control step: a constant
/// turn, so the heading's direction is carried by one rotation.
///
/// A boat seen slowing (`decel` < 0) goes on slowing at that rate to a stop,
/// its yaw rate falling with its speed (a rudder turns a boat in proportion
/// to its speed); the turn's rotation is then worked out a step at a time.
pub(super) fn predict(t: &Track, dt: f64, steps: usize, out: &mut Vec<Vec2>) {
    out.clear();
    let mut p = t.p;
    let (mut s, mut c) = t.heading.sin_cos();
    if t.stale {
        out.resize(steps, p);
        return;
    }
    if t.decel < 0.0 && t.speed > 0.0 {
        for k in 0..steps {
            let u = (t.speed + t.decel * (k as f64 + 0.5) * dt).max(0.0);
            if u == 0.0 {
                out.resize(steps, p);
                return;
            }
            let (sd, cd) = small_sin_cos(t.yaw_rate * u / t.speed * dt);
            (s, c) = (s * cd + c * sd, c * cd - s * sd);
            p += Vec2::new(c, s) * u * dt;
            out.push(p);
        }
        return;
    }
    let (sd, cd) = small_sin_cos(t.yaw_rate * dt);
    for _ in 0..steps {
        (s, c) = (s * cd + c * sd, c * cd - s * sd);
        p += Vec2::new(c, s) * t.speed * dt;
        out.push(p);
    }
}

/// The same track slowing to a stop over `STOP_S` (throttle and surge lag).
pub(super) fn predict_stopping(t: &Track, dt: f64, steps: usize, out: &mut Vec<Vec2>) {
    out.clear();
    let mut p = t.p;
    let (mut s, mut c) = t.heading.sin_cos();
    for k in 0..steps {
        // the share of the speed (and of the yaw rate) left: it falls
        // linearly to 0 at STOP_S, where the boat stays
        let f = 1.0 - (k + 1) as f64 * dt / STOP_S;
        if f <= 0.0 {
            out.resize(steps, p);
            return;
        }
        let (sd, cd) = small_sin_cos(t.yaw_rate * dt * f);
        (s, c) = (s * cd + c * sd, c * cd - s * sd);
        p += Vec2::new(c, s) * (t.speed * f * dt);
        out.push(p);
    }
}

/// A predicted path of another boat and what to keep from it: `req` at
/// every step, its `hard` part when nothing keeps it all, and `open` at the
/// end of the horizon (`-∞` but for a pair to open). `yields`: the
/// constant-motion path of a boat that also has a stopping path — one it
/// may leave, as its own filter runs too.
pub(super) struct Path {
    pub pred: Vec<Vec2>,
    pub req: f64,
    pub hard: f64,
    /// What a command that opens every close pair keeps (see `Margins`).
    pub trade: f64,
    pub open: f64,
    pub yields: bool,
}
