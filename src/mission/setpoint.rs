//! The setpoint a tick sends a boat for its guidance (MAVLINK.md): a
//! look-ahead point along the desired velocity, kept inside the area and
//! off the shore, or velocity and yaw.

use super::spec::{GuidanceStyle, Resolved};
use super::tick::{LOOKAHEAD_S, MIN_LOOKAHEAD_M};
use crate::link::Setpoint;
use crate::planner::{Guidance, Observation, Vec2};

/// The setpoint for one boat from its guidance (MAVLINK.md): a look-ahead
/// point along the desired velocity (the boat's own position to stop), or
/// velocity + yaw.
pub fn setpoint(resolved: &Resolved, g: &Guidance, o: Observation) -> Setpoint {
    let frame = resolved.frame;
    let (sin, cos) = g.heading_rad.sin_cos();
    let ahead = if g.holding || g.speed_mps < 0.05 {
        0.0
    } else {
        // beyond the autopilot's arrival radius (WP_RADIUS, 2 m on Rover):
        // a nearer point reads as reached and the boat stops for good
        (g.speed_mps * LOOKAHEAD_S).max(MIN_LOOKAHEAD_M)
    };
    // a stop is the boat's own position, wherever it is: any other point
    // is a destination the autopilot drives to (one behind the boat it
    // turns round to, at the last speed it was given); the look-ahead point
    // never leaves the mission's final area: at the edge it is pulled back
    // to the last point inside
    let p = if ahead == 0.0 {
        o.position
    } else {
        inside_area(
            resolved,
            o.position,
            o.position + Vec2::new(cos, sin) * ahead,
        )
    };
    match resolved.spec.guidance {
        GuidanceStyle::Position => Setpoint::Position(frame.to_global(p.x, p.y)),
        GuidanceStyle::Velocity => {
            // the velocity that reaches the (kept-inside) point in the look-ahead
            let v = (p - o.position) / LOOKAHEAD_S;
            let k = if v.norm() > g.speed_mps && v.norm() > 0.0 {
                g.speed_mps / v.norm()
            } else {
                1.0
            };
            Setpoint::Velocity {
                north: v.y * k,
                east: v.x * k,
            }
        }
    }
}

/// `to` if it is on the final area's water; else the farthest point on it on
/// the way from `from`, or — for a boat already outside (a turn carried it
/// past the edge) — the nearest point of the area's edge, so no setpoint
/// leads out of the area. (Keeping the hull itself off the edge, against
/// its momentum, is the planner's job: a margin for its targets and lanes.)
fn inside_area(resolved: &Resolved, from: Vec2, to: Vec2) -> Vec2 {
    // on water, the point keeps half the shore margin from the shore: the
    // autopilot runs on past a point it reaches (its stopping distance, a
    // metre or two at full speed), and a point on the outline sent boats
    // onto their own fence
    let keep = if resolved.water.is_some() {
        (0.5 * resolved.shore_margin()).max(crate::planner::SHORE_KEEP)
    } else {
        0.0
    };
    let inside = |p: Vec2| {
        resolved.on_water(p) && (keep == 0.0 || (resolved.nearest_edge(p) - p).norm() >= keep)
    };
    if inside(to) {
        return to;
    }
    if !inside(from) {
        // a boat nearer the shore than the keep (or past it): the point
        // that keeps the keep nearest its aim, else nearest itself — the
        // shore itself was the setpoint, and the boat drove onto it
        if keep > 0.0 {
            for p in [to, from] {
                if let Some(q) = off_the_shore(resolved, p, from, keep, inside) {
                    return q;
                }
            }
            if resolved.on_water(from) {
                return from;
            }
        }
        return resolved.nearest_edge(to);
    }
    // bisection: 20 halvings of a few metres is well under a centimetre
    let (mut a, mut b) = (0.0, 1.0);
    for _ in 0..20 {
        let m = 0.5 * (a + b);
        if inside(from + (to - from) * m) {
            a = m;
        } else {
            b = m;
        }
    }
    from + (to - from) * a
}

/// A point inside the water from the shore point nearest `p`, on the side
/// of the water: `keep` (and a little) in, or deeper until it is the
/// look-ahead from the boat at `from` (a nearer point reads as reached on
/// the autopilot, and the boat stopped at the shore for good).
fn off_the_shore(
    resolved: &Resolved,
    p: Vec2,
    from: Vec2,
    keep: f64,
    inside: impl Fn(Vec2) -> bool,
) -> Option<Vec2> {
    let edge = resolved.nearest_edge(p);
    let inward = if resolved.on_water(p) {
        p - edge
    } else {
        edge - p
    };
    let dir = inward.try_normalize(1e-9)?;
    let mut best = None;
    for k in 0..8 {
        let q = edge + dir * (keep + 0.05 + 0.5 * k as f64);
        if !inside(q) {
            break;
        }
        best = Some(q);
        if (q - from).norm() >= MIN_LOOKAHEAD_M {
            break;
        }
    }
    best
}
