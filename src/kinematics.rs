//! The planar words the planner and the vessel model share, with no
//! dependency on either: a leaf both import.

/// A point or vector in the local frame, metres (x east, y north).
pub type Vec2 = nalgebra::Vector2<f64>;

/// What the planner is told about one vessel each tick.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Observation {
    pub position: Vec2,
    /// Velocity over ground, m/s (speed·(cos ψ, sin ψ) for a boat without sway).
    pub velocity: Vec2,
    /// Heading ψ, radians from east, counter-clockwise.
    pub heading_rad: f64,
    /// The position's accuracy, per-axis 1σ, m (0: exact, as a
    /// simulation's truth).
    pub accuracy_m: f64,
}

/// An angle wrapped to (−π, π].
pub fn wrap_angle(a: f64) -> f64 {
    use std::f64::consts::{PI, TAU};
    // most angles are in range already (a remainder is a division)
    if a > -PI && a <= PI {
        return a;
    }
    let mut w = a.rem_euclid(TAU);
    if w > PI {
        w -= TAU;
    }
    w
}

/// The sine and cosine of a small angle (a turn over one control step) by
/// their series, to 1e-12 below 0.2 rad; larger ones exactly.
#[inline]
pub fn small_sin_cos(a: f64) -> (f64, f64) {
    if a.abs() > 0.2 {
        return a.sin_cos();
    }
    let a2 = a * a;
    (
        a * (1.0 - a2 / 6.0 * (1.0 - a2 / 20.0 * (1.0 - a2 / 42.0))),
        1.0 - a2 / 2.0 * (1.0 - a2 / 12.0 * (1.0 - a2 / 30.0)),
    )
}
