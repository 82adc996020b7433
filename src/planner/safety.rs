//! The safety filter (BEYOND.md §S): a stage between any method's guidance
//! and the boat, every tick.
//!
//! The vessel's own model (PLANNER.md §4) is rolled out over a short horizon
//! for the planned command (ψ_d, U_d); every other boat is predicted with
//! constant speed and yaw rate. If the predicted distance to each stays at
//! least `req` (safe_distance + margin, or what is left of it, never less
//! than safe_distance once there) the command passes
//! unchanged. Otherwise candidates ψ_d + {0, ±15, ±30, ±45, ±60, ±90, ±120,
//! ±150, 180}° × U ∈ {U_d, U_max/2, 0} are rolled out and the one that keeps
//! every `req` with the least `|Δψ| + 1.5·|ΔU|/U_max + 0.15·[port turn]` is
//! taken: turning before stopping (stopping deadlocks head-on pairs), and
//! starboard before port (COLREG rule 14, so both boats of a head-on pair
//! turn the same way). If none keeps them all, the one with the largest
//! worst-case margin is taken; between the two, a candidate that keeps
//! `safe_distance` without the margin is preferred. An obstacle (a boat whose telemetry is stale)
//! is a disk at its last position whose radius grows with its possible
//! motion.
//!
//! The filter is pure and deterministic; it does not guarantee separation (a
//! neighbour that changes its command inside the horizon breaks the
//! prediction) but in practice keeps it because every boat runs it.

use super::Vec2;
use super::field::wrap_angle;
use crate::vessel::{Vessel, VesselParams, VesselState};

/// The filter's parameters (from the planner configuration).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SafetyParams {
    /// Separation to keep, m.
    pub safe_distance: f64,
    /// Extra distance the filter aims for, m.
    pub margin: f64,
    /// Prediction horizon, s.
    pub horizon: f64,
}

/// Another boat as the filter predicts it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Track {
    pub p: Vec2,
    pub heading: f64,
    pub speed: f64,
    pub yaw_rate: f64,
    /// Extra radius (stale telemetry: how far it may have gone), m.
    pub radius: f64,
    /// True for a stale obstacle: held still at its last position.
    pub stale: bool,
}

/// What the filter made of a command.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Filtered {
    pub heading: f64,
    pub speed: f64,
    /// True when the command was changed.
    pub changed: bool,
}

/// Kept beyond `safe_distance` even in the must-hold tier: the prediction
/// is of a neighbour that does not avoid, and reality differs a little, m.
const HARD_GUARD: f64 = 0.3;

const TURNS_DEG: [f64; 17] = [
    0.0, -15.0, 15.0, -30.0, 30.0, -45.0, 45.0, -60.0, 60.0, -90.0, 90.0, -120.0, 120.0, -150.0,
    150.0, 180.0, -180.0,
];

/// The state of this vessel as the filter rolls it out: from what the
/// planner observes (position, heading, speed, an estimated yaw rate), with
/// the rudder and throttle that would hold that yaw rate and speed.
pub fn own_state(
    params: &VesselParams,
    p: Vec2,
    heading: f64,
    speed: f64,
    yaw_rate: f64,
) -> VesselState {
    let u = speed.clamp(0.0, params.u_max);
    let rudder = if u > 0.05 {
        (yaw_rate * params.u_max / (params.yaw_gain * u))
            .clamp(-params.rudder_max, params.rudder_max)
    } else {
        0.0
    };
    VesselState {
        x: p.x,
        y: p.y,
        heading,
        speed: u,
        yaw_rate,
        rudder,
        throttle: (u / params.u_max).min(params.throttle_max),
    }
}

/// Positions of a track over the horizon, one a control step.
fn predict(t: &Track, dt: f64, steps: usize, out: &mut Vec<Vec2>) {
    out.clear();
    let (mut p, mut h) = (t.p, t.heading);
    for _ in 0..steps {
        if !t.stale {
            h += t.yaw_rate * dt;
            p += Vec2::new(h.cos(), h.sin()) * t.speed * dt;
        }
        out.push(p);
    }
}

/// The same track slowing to a stop over `STOP_S` (throttle and surge lag).
fn predict_stopping(t: &Track, dt: f64, steps: usize, out: &mut Vec<Vec2>) {
    out.clear();
    let (mut p, mut h) = (t.p, t.heading);
    for k in 0..steps {
        let u = t.speed * (1.0 - (k + 1) as f64 * dt / STOP_S).max(0.0);
        h += t.yaw_rate * dt * (u / t.speed.max(1e-9));
        p += Vec2::new(h.cos(), h.sin()) * u * dt;
        out.push(p);
    }
}

/// The least distance to the shore a rollout may come to, m, whatever
/// the boat's state (nearer already, only commands that open it pass, or
/// the one that opens it most).
pub const SHORE_FLOOR: f64 = 0.15;

/// How long a boat takes to stop from full speed (throttle rate and surge
/// lag of the vessel model), s.
const STOP_S: f64 = 3.0;

/// The shore as the filter sees it: the distance from a point to the
/// nearest land, island or keep-out zone (negative off the map), how much
/// of it to keep, and how far along a rollout it matters — the way to the
/// command's aim: a boat that stops or turns there (its method's doing)
/// does not sail on into the shore, as a rollout of a held command would.
#[derive(Clone, Copy)]
pub struct Shore<'a> {
    pub distance: &'a dyn Fn(Vec2) -> f64,
    pub keep: f64,
    pub reach: f64,
}

/// How far the boat runs on before it stops, m.
fn stop_distance(params: &VesselParams, me: &VesselState) -> f64 {
    let mut v = Vessel {
        params: *params,
        state: *me,
    };
    let mut d = 0.0;
    for _ in 0..200 {
        d += v.step(me.heading, 0.0);
        if v.state.speed < 0.05 {
            break;
        }
    }
    d
}

/// The worst margin (distance − requirement) of a rollout of `cmd`, to the
/// other boats and to the shore (`(shore, distance to keep)`).
fn worst_margin(
    params: &VesselParams,
    me: &VesselState,
    cmd: (f64, f64),
    preds: &[Vec<Vec2>],
    req: &[f64],
    steps: usize,
    shore: Option<(&Shore<'_>, f64)>,
) -> Margins {
    let mut v = Vessel {
        params: *params,
        state: *me,
    };
    let mut worst = f64::INFINITY;
    let mut shore_worst = f64::INFINITY;
    let mut prev = Vec2::new(me.x, me.y);
    let mut travelled = 0.0;
    for k in 0..steps {
        v.step(cmd.0, cmd.1);
        let p = Vec2::new(v.state.x, v.state.y);
        travelled += (p - prev).norm();
        prev = p;
        for (j, pj) in preds.iter().enumerate() {
            let m = (pj[k] - p).norm() - req[j];
            if m < worst {
                worst = m;
            }
        }
        if let Some((s, keep)) = shore
            && travelled <= s.reach
        {
            shore_worst = shore_worst.min((s.distance)(p) - keep);
        }
    }
    Margins {
        boats: worst,
        shore: shore_worst,
    }
}

/// The worst margins of a rollout: to the other boats, and to the shore.
#[derive(Clone, Copy, Debug)]
struct Margins {
    boats: f64,
    shore: f64,
}

impl Margins {
    fn min(self) -> f64 {
        self.boats.min(self.shore)
    }
}

/// Filters one command. `others` are the boats (and obstacles) near enough
/// to matter.
pub fn filter(
    params: &VesselParams,
    sp: &SafetyParams,
    me: &VesselState,
    nominal: (f64, f64),
    others: &[Track],
) -> Filtered {
    filter_near_shore(params, sp, me, nominal, others, None)
}

/// [`filter`] with the shore as an obstacle too: a rollout keeps
/// `shore.keep` from it (or, already nearer, no nearer than now).
// Long on purpose: the candidate search of BEYOND.md §S over one rollout state; splitting it would pass that state around for nothing.
pub fn filter_near_shore(
    params: &VesselParams,
    sp: &SafetyParams,
    me: &VesselState,
    nominal: (f64, f64),
    others: &[Track],
    shore: Option<&Shore<'_>>,
) -> Filtered {
    let pass = Filtered {
        heading: nominal.0,
        speed: nominal.1,
        changed: false,
    };
    if others.is_empty() && shore.is_none() {
        return pass;
    }
    let dt = params.control_dt;
    let steps =
        ((sp.horizon / dt).round() as usize).clamp(1, crate::planner::config::MAX_ROLLOUT_STEPS);
    let here = Vec2::new(me.x, me.y);
    let want = sp.safe_distance + sp.margin;
    // the shore within the boat's stopping distance always matters, however
    // near its aim: a new aim every tick must not carry it ashore
    let stopping = stop_distance(params, me);
    let reach_shore;
    let shore = match shore {
        Some(s) => {
            let now = (s.distance)(here);
            reach_shore = Shore {
                reach: s.reach.max(stopping + 1.0),
                ..*s
            };
            Some((
                &reach_shore,
                // never below the floor: land reads 0, so a boat let to
                // creep closer tick by tick would end up driving over it
                if now >= s.keep {
                    s.keep
                } else {
                    (now - 0.05).max(SHORE_FLOOR)
                },
            ))
        }
        None => None,
    };
    // per predicted path: the distance to keep (`req`), and the part of it
    // that must hold when nothing keeps it all (`hard`)
    let (mut preds, mut req, mut hard) = (Vec::new(), Vec::new(), Vec::new());
    for t in others {
        // what to keep: the full margin when there is room for it; never
        // less than safe_distance once there (a boat may not creep closer
        // tick by tick); closer than that already (a start, an obstacle
        // that grew), no closer than now
        let now = (t.p - here).norm() - t.radius;
        let keep = if now >= want {
            want
        } else if now >= sp.safe_distance {
            (now - 0.2).max(sp.safe_distance)
        } else {
            now - 0.05
        };
        let r = t.radius + keep.max(0.0);
        let h = r.min(t.radius + sp.safe_distance + HARD_GUARD);
        let mut path = Vec::with_capacity(steps);
        predict(t, dt, steps, &mut path);
        preds.push(path);
        req.push(r);
        hard.push(h);
        // the other boat may also be about to stop (its own filter, or its
        // target reached): keep clear of that future too
        if !t.stale && t.speed > 0.3 {
            let mut path = Vec::with_capacity(steps);
            predict_stopping(t, dt, steps, &mut path);
            preds.push(path);
            req.push(r);
            hard.push(h);
        }
    }
    let m0 = worst_margin(params, me, nominal, &preds, &req, steps, shore).min();
    if m0 >= 0.0 {
        return pass;
    }
    let u_max = params.u_max;
    let speeds = [nominal.1, u_max / 2.0, 0.0];
    // (cost, heading, speed) of the cheapest candidate keeping `req`, and
    // of the cheapest keeping `hard`; else the largest worst hard margin
    let mut best: Option<(f64, f64, f64)> = None;
    let mut best_hard: Option<(f64, f64, f64)> = None;
    // (keeps the shore, margin, cost, heading, speed): the shore first — a
    // boat may pass nearer another than it should, never aground; margins
    // within a centimetre are a tie that the preference (turn, starboard)
    // decides
    // among rollouts that all go nearer the shore than they may, the one
    // that goes least near is taken, whatever it does to the boat margins
    let key = |m: Margins| {
        let ok = m.shore >= 0.0;
        (ok, if ok { m.min() } else { m.shore })
    };
    let (ok0, k0) = key(worst_margin(
        params, me, nominal, &preds, &hard, steps, shore,
    ));
    let mut fallback = (ok0, k0, 0.0, nominal.0, nominal.1);
    for (si, &u) in speeds.iter().enumerate() {
        if si > 0 && speeds[..si].iter().any(|&x| (x - u).abs() < 1e-9) {
            continue;
        }
        for &d in &TURNS_DEG {
            if d == 0.0 && si == 0 {
                continue; // the nominal command, already tried
            }
            let dpsi = d.to_radians();
            let h = wrap_angle(nominal.0 + dpsi);
            let cost = dpsi.abs()
                + 1.5 * (u - nominal.1).abs() / u_max
                + if dpsi > 0.0 { 0.15 } else { 0.0 };
            if best.is_some_and(|b| b.0 <= cost) {
                continue; // cannot beat what already passes
            }
            if worst_margin(params, me, (h, u), &preds, &req, steps, shore).min() >= 0.0 {
                best = Some((cost, h, u));
                continue;
            }
            if best_hard.is_some_and(|b| b.0 <= cost) {
                continue;
            }
            let ms = worst_margin(params, me, (h, u), &preds, &hard, steps, shore);
            let (ok, m) = key(ms);
            if ms.min() >= 0.0 {
                best_hard = Some((cost, h, u));
            } else if (ok && !fallback.0)
                || (ok == fallback.0
                    && (m > fallback.1 + 0.01 || (m > fallback.1 - 0.01 && cost < fallback.2)))
            {
                fallback = (ok, m, cost, h, u);
            }
        }
    }
    let (h, u) = match best.or(best_hard) {
        Some((_, h, u)) => (h, u),
        None => (fallback.3, fallback.4),
    };
    Filtered {
        heading: h,
        speed: u,
        changed: true,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sp() -> SafetyParams {
        SafetyParams {
            safe_distance: 3.0,
            margin: 1.5,
            horizon: 4.0,
        }
    }

    #[test]
    fn a_clear_command_passes_unchanged() {
        let p = VesselParams::default();
        let me = own_state(&p, Vec2::new(0.0, 0.0), 0.0, 2.0, 0.0);
        let far = Track {
            p: Vec2::new(0.0, 30.0),
            heading: 0.0,
            speed: 2.0,
            yaw_rate: 0.0,
            radius: 0.0,
            stale: false,
        };
        let f = filter(&p, &sp(), &me, (0.0, 2.0), &[far]);
        assert!(!f.changed);
        assert_eq!((f.heading, f.speed), (0.0, 2.0));
    }

    #[test]
    fn head_on_turns_to_starboard() {
        let p = VesselParams::default();
        // heading east at 2 m/s, another boat 10 m ahead heading west
        let me = own_state(&p, Vec2::new(0.0, 0.0), 0.0, 2.0, 0.0);
        let other = Track {
            p: Vec2::new(10.0, 0.0),
            heading: std::f64::consts::PI,
            speed: 2.0,
            yaw_rate: 0.0,
            radius: 0.0,
            stale: false,
        };
        let f = filter(&p, &sp(), &me, (0.0, 2.0), &[other]);
        assert!(f.changed);
        assert!(
            f.heading < 0.0,
            "starboard (clockwise) turn, got {}",
            f.heading
        );
        assert!(f.speed > 0.0, "turning, not stopping");
    }

    #[test]
    fn a_stale_obstacle_grows() {
        let p = VesselParams::default();
        let me = own_state(&p, Vec2::new(0.0, 0.0), 0.0, 2.0, 0.0);
        let mut obstacle = Track {
            p: Vec2::new(14.0, 0.0),
            heading: 0.0,
            speed: 0.0,
            yaw_rate: 0.0,
            radius: 0.0,
            stale: true,
        };
        // 14 m ahead, 4 s at 2 m/s: 6 m left, enough when fresh
        assert!(!filter(&p, &sp(), &me, (0.0, 2.0), &[obstacle]).changed);
        obstacle.radius = 4.0;
        assert!(filter(&p, &sp(), &me, (0.0, 2.0), &[obstacle]).changed);
    }

    /// Boats driven straight at goals through the filter, as the planner
    /// does it (every boat filtered against the others' observed motion,
    /// synchronously). Returns (closest approach, whether each arrived, each
    /// boat's first filtered heading change).
    fn encounter(
        starts: &[(f64, f64, f64, f64)],
        goals: &[(f64, f64)],
        secs: f64,
    ) -> (f64, Vec<bool>, Vec<Option<f64>>) {
        let p = VesselParams::default();
        let mut boats: Vec<Vessel> = starts
            .iter()
            .map(|&(x, y, h, u)| Vessel::new(p, x, y, u * h.cos(), u * h.sin()))
            .collect();
        let speed: Vec<f64> = starts.iter().map(|s| s.3).collect();
        let mut arrived = vec![false; boats.len()];
        let mut first = vec![None; boats.len()];
        let mut closest = f64::INFINITY;
        for _ in 0..(secs / p.control_dt) as usize {
            let states: Vec<VesselState> = boats.iter().map(|b| b.state).collect();
            let mut cmds = Vec::new();
            for (i, s) in states.iter().enumerate() {
                let here = Vec2::new(s.x, s.y);
                let g = Vec2::new(goals[i].0, goals[i].1);
                let d = g - here;
                if d.norm() < 2.0 {
                    arrived[i] = true;
                }
                let nominal = (d.y.atan2(d.x), if arrived[i] { 0.0 } else { speed[i] });
                let others: Vec<Track> = states
                    .iter()
                    .enumerate()
                    .filter(|(j, _)| *j != i)
                    .map(|(_, o)| Track {
                        p: Vec2::new(o.x, o.y),
                        heading: o.heading,
                        speed: o.speed,
                        yaw_rate: o.yaw_rate,
                        radius: 0.0,
                        stale: false,
                    })
                    .collect();
                let me = own_state(&p, here, s.heading, s.speed, s.yaw_rate);
                let f = filter(&p, &sp(), &me, nominal, &others);
                if f.changed && first[i].is_none() {
                    first[i] = Some(wrap_angle(f.heading - nominal.0));
                }
                cmds.push((f.heading, f.speed));
            }
            for (b, c) in boats.iter_mut().zip(cmds) {
                b.step(c.0, c.1);
            }
            for i in 0..boats.len() {
                for j in i + 1..boats.len() {
                    let (a, b) = (boats[i].state, boats[j].state);
                    closest = closest.min((a.x - b.x).hypot(a.y - b.y));
                }
            }
        }
        (closest, arrived, first)
    }

    #[test]
    fn head_on_with_swapped_targets_both_turn_starboard_and_arrive() {
        use std::f64::consts::PI;
        let (closest, arrived, first) = encounter(
            &[(-15.0, 0.0, 0.0, 2.0), (15.0, 0.0, PI, 2.0)],
            &[(15.0, 0.0), (-15.0, 0.0)],
            60.0,
        );
        assert!(closest >= 3.0, "closest {closest:.2} m");
        assert_eq!(arrived, vec![true, true], "no deadlock");
        for f in first {
            assert!(f.unwrap() < 0.0, "starboard first, got {f:?}");
        }
    }

    #[test]
    fn crossing_at_right_angles() {
        use std::f64::consts::FRAC_PI_2;
        let (closest, arrived, _) = encounter(
            &[(-15.0, 0.0, 0.0, 2.0), (0.0, -15.0, FRAC_PI_2, 2.0)],
            &[(15.0, 0.0), (0.0, 15.0)],
            60.0,
        );
        assert!(closest >= 3.0, "closest {closest:.2} m");
        assert_eq!(arrived, vec![true, true]);
    }

    #[test]
    fn overtaking_a_slower_boat() {
        let (closest, arrived, first) = encounter(
            &[(-12.0, 0.0, 0.0, 2.0), (0.0, 0.0, 0.0, 1.0)],
            &[(45.0, 0.0), (30.0, 0.0)],
            80.0,
        );
        assert!(closest >= 3.0, "closest {closest:.2} m");
        assert_eq!(arrived, vec![true, true]);
        assert!(first[0].is_some(), "the faster boat had to give way");
    }

    #[test]
    fn three_boats_squeezed_into_a_corner() {
        let (closest, arrived, _) = encounter(
            &[
                (18.0, 14.0, -2.4, 2.0),
                (14.0, 18.0, -2.2, 2.0),
                (20.0, 20.0, -2.36, 2.0),
            ],
            // goals about 6.5 m apart: room for safe_distance + margin
            &[(1.0, 8.0), (8.0, 1.0), (1.5, 1.5)],
            90.0,
        );
        assert!(closest >= 3.0, "closest {closest:.2} m");
        assert_eq!(arrived, vec![true, true, true], "no deadlock");
    }
}
