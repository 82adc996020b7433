//! The safety filter's view of the other boats: their predicted paths
//! over the horizon and what each must keep.

use super::{STOP_S, Track};
use crate::planner::Vec2;

/// The sine and cosine of a small angle (a turn over one control step) by
/// their series, to 1e-12 below 0.2 rad; larger ones exactly.
#[inline]
pub(super) fn small_sin_cos(a: f64) -> (f64, f64) {
    if a.abs() > 0.2 {
        return a.sin_cos();
    }
    let a2 = a * a;
    (
        a * (1.0 - a2 / 6.0 * (1.0 - a2 / 20.0 * (1.0 - a2 / 42.0))),
        1.0 - a2 / 2.0 * (1.0 - a2 / 12.0 * (1.0 - a2 / 30.0)),
    )
}

/// Positions of a track over the horizon, one a control step: a constant
/// turn, so the heading's direction is carried by one rotation.
pub(super) fn predict(t: &Track, dt: f64, steps: usize, out: &mut Vec<Vec2>) {
    out.clear();
    let mut p = t.p;
    let (mut s, mut c) = t.heading.sin_cos();
    let (sd, cd) = small_sin_cos(t.yaw_rate * dt);
    for _ in 0..steps {
        if !t.stale {
            (s, c) = (s * cd + c * sd, c * cd - s * sd);
            p += Vec2::new(c, s) * t.speed * dt;
        }
        out.push(p);
    }
}

/// The same track slowing to a stop over `STOP_S` (throttle and surge lag).
pub(super) fn predict_stopping(t: &Track, dt: f64, steps: usize, out: &mut Vec<Vec2>) {
    out.clear();
    let mut p = t.p;
    let (mut s, mut c) = t.heading.sin_cos();
    for k in 0..steps {
        let u = t.speed * (1.0 - (k + 1) as f64 * dt / STOP_S).max(0.0);
        let (sd, cd) = small_sin_cos(t.yaw_rate * dt * (u / t.speed.max(1e-9)));
        (s, c) = (s * cd + c * sd, c * cd - s * sd);
        p += Vec2::new(c, s) * u * dt;
        out.push(p);
    }
}

/// A predicted path of another boat and what to keep from it: `req` at
/// every step, its `hard` part when nothing keeps it all, and `open` at the
/// end of the horizon (`-∞` but for a pair to open).
pub(super) struct Path {
    pub pred: Vec<Vec2>,
    pub req: f64,
    pub hard: f64,
    pub open: f64,
}
