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
use std::f64::consts::{FRAC_PI_2, PI};

#[path = "safety_paths.rs"]
mod paths;
use paths::{Path, predict, predict_stopping};

/// The filter's parameters (from the planner configuration).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SafetyParams {
    /// Separation to keep, m.
    pub safe_distance: f64,
    /// Extra distance the filter aims for, m.
    pub margin: f64,
    /// Prediction horizon, s.
    pub horizon: f64,
    /// Whether the boat turns to a stop command's heading as it slows (a
    /// boat steered by heading and speed, as in `simulate`), or stops
    /// straight on (an autopilot given a stop as a position target — its
    /// own position — holds its heading; so does one given zero velocity).
    pub stop_turns: bool,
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
    let mut v = Vessel::at(*params, *me);
    let mut d = 0.0;
    for _ in 0..200 {
        d += v.step(me.heading, 0.0);
        if v.state.speed < 0.05 {
            break;
        }
    }
    d
}

/// How long a command runs before the boat could begin to stop, s: the
/// planner's next tick and the link's delay. Every command passes only if
/// a stop begun after it stays on the water too — the boat never carries
/// more speed towards the shore than it can shed, whatever aim comes next.
pub const COMMIT_S: f64 = 0.3;

/// What a rollout must keep from the shore: `keep` along the way to the aim
/// and along a stop begun [`COMMIT_S`] into it, and at least `open` at the
/// end of the way (a boat off the water must be getting back; `-∞`
/// otherwise).
#[derive(Clone, Copy)]
struct ShoreReq<'a> {
    shore: &'a Shore<'a>,
    keep: f64,
    open: f64,
    /// Whether the shore is near enough for a stop after the command to reach.
    contingent: bool,
}

/// The requirement for a boat `now` from the shore that wants `keep`:
/// the full keep when it has it; nearer, no nearer than now (never below
/// the floor: land reads 0, so a boat let to creep closer tick by tick
/// would drive over it); off the water, back towards it.
fn shore_req<'a>(params: &VesselParams, shore: &'a Shore<'a>, now: f64) -> ShoreReq<'a> {
    let (keep, open) = if now >= shore.keep {
        (shore.keep, f64::NEG_INFINITY)
    } else if now >= SHORE_FLOOR + 0.05 {
        (now - 0.05, f64::NEG_INFINITY)
    } else if now >= 0.0 {
        (SHORE_FLOOR, f64::NEG_INFINITY)
    } else {
        // off the water already: the way back may begin with a turn that
        // goes a turning radius farther before it comes back
        let radius = params.u_max / params.max_yaw_rate();
        (now - 0.05 - radius, now + 0.1)
    };
    // a stop from full speed, turning as it slows
    let reach = params.u_max * (COMMIT_S + STOP_S) + params.u_max / params.max_yaw_rate();
    ShoreReq {
        shore,
        keep,
        open,
        contingent: now - keep <= reach + 1.0,
    }
}

/// How much a pair already closer than `safe_distance` must open over the
/// horizon (against the other's prediction; both boats run the filter, so
/// the pair opens by about twice this), m.
pub const OPEN_M: f64 = 1.0;

/// The worst margins (distance − requirement) of one rollout of `cmd`: to
/// the other boats against both requirements (`req`, and the `hard` part of
/// it, and at the end `open`), and to the shore.
fn worst_margin(
    params: &VesselParams,
    me: &VesselState,
    cmd: (f64, f64),
    paths: &[Path],
    steps: usize,
    shore: Option<ShoreReq<'_>>,
) -> Margins {
    let mut v = Vessel::at(*params, *me);
    let commit = ((COMMIT_S / params.control_dt).ceil() as usize).clamp(1, steps);
    // the least squared distance to each predicted path; the margins from
    // them at the end (one square root a path, not one a step)
    let mut least = [f64::INFINITY; 2 * (crate::planner::FILTER_NEAREST + 8)];
    let mut least_many;
    let least: &mut [f64] = if paths.len() <= least.len() {
        &mut least[..paths.len()]
    } else {
        least_many = vec![f64::INFINITY; paths.len()];
        &mut least_many
    };
    let mut shore_worst = f64::INFINITY;
    let mut way_out = f64::INFINITY;
    let mut end = f64::INFINITY;
    let mut prev = Vec2::new(me.x, me.y);
    let mut travelled = 0.0;
    for k in 0..steps {
        v.step(cmd.0, cmd.1);
        let p = Vec2::new(v.state.x, v.state.y);
        travelled += (p - prev).norm();
        prev = p;
        for (l, pj) in least.iter_mut().zip(paths) {
            *l = l.min((pj.pred[k] - p).norm_squared());
        }
        let Some(s) = shore else { continue };
        if travelled <= s.shore.reach {
            end = (s.shore.distance)(p);
            shore_worst = shore_worst.min(end - s.keep);
        }
        if k + 1 == commit && s.contingent {
            let (stop, way) = stop_margin(v, cmd.0, &s);
            shore_worst = shore_worst.min(stop);
            way_out = way;
        }
    }
    if let Some(s) = shore {
        shore_worst = shore_worst.min(end - s.open);
    }
    let (mut worst, mut worst_hard) = (f64::INFINITY, f64::INFINITY);
    let mut open_worst = f64::INFINITY;
    let end_p = Vec2::new(v.state.x, v.state.y);
    for (l, pj) in least.iter().zip(paths) {
        let d = l.sqrt();
        worst = worst.min(d - pj.req);
        worst_hard = worst_hard.min(d - pj.hard);
        if pj.open > f64::NEG_INFINITY {
            open_worst = open_worst.min((pj.pred[steps - 1] - end_p).norm() - pj.open);
        }
    }
    Margins {
        boats: worst,
        boats_hard: worst_hard,
        open: open_worst,
        shore: shore_worst,
        way_out,
    }
}

/// The worst shore margin of a stop from `v`, straight on or still turning
/// to the command's heading `h` (a boat turning away from the shore may
/// slow down as it turns; a straight stop would run it ashore), whichever
/// is better, and the margin of the way out where it ends (see [`way_out`]).
fn stop_margin(v: Vessel, h: f64, s: &ShoreReq<'_>) -> (f64, f64) {
    // on the water first, then by the worse of the two margins
    let rank =
        |(stop, way): (f64, f64)| (stop >= 0.0, if stop >= 0.0 { stop.min(way) } else { stop });
    let mut best: Option<(f64, f64)> = None;
    for h in [v.state.heading, h] {
        // while no stop stays on the water, one already worse is given up
        let bound = best.map_or(f64::NEG_INFINITY, |b| {
            if b.0 < 0.0 { b.0 } else { f64::NEG_INFINITY }
        });
        let mut v = v;
        let mut worst = f64::INFINITY;
        for _ in 0..200 {
            if v.state.speed < 0.05 || worst < bound {
                break;
            }
            v.step(h, 0.0);
            worst = worst.min((s.shore.distance)(Vec2::new(v.state.x, v.state.y)) - s.keep);
        }
        let way = if worst >= 0.0 {
            way_out(&v, s)
        } else {
            f64::NEG_INFINITY
        };
        if best.is_none_or(|b| rank((worst, way)) > rank(b)) {
            best = Some((worst, way));
        }
        if best.is_some_and(|b| b.0.min(b.1) >= 0.0) {
            break;
        }
    }
    best.unwrap_or((f64::NEG_INFINITY, f64::NEG_INFINITY))
}

/// The better worst shore margin of a quarter turn to either side from a
/// boat stopped at `v`, at half speed (a speed the filter can always
/// command): a boat with a rudder and no reverse turns on a circle of one
/// radius whatever its speed, so one stopped facing the shore nearer than
/// that can never leave it (live, boats sat at the edge of a 44 m square
/// for the rest of the mission).
fn way_out(v: &Vessel, s: &ShoreReq<'_>) -> f64 {
    let h0 = v.state.heading;
    let mut best = f64::NEG_INFINITY;
    for side in [1.0, -1.0] {
        let mut w = *v;
        let mut worst = f64::INFINITY;
        for _ in 0..100 {
            w.step(h0 + side * 0.6 * PI, 0.5 * w.params().u_max);
            worst = worst.min((s.shore.distance)(Vec2::new(w.state.x, w.state.y)) - s.keep);
            if worst <= best || side * wrap_angle(w.state.heading - h0) >= FRAC_PI_2 {
                break;
            }
        }
        best = best.max(worst);
    }
    best
}

/// The worst margins of a rollout: to the other boats (keeping `req`, and
/// keeping only its hard part), and to the shore (on the way, and stopping
/// after it).
#[derive(Clone, Copy, Debug)]
struct Margins {
    boats: f64,
    boats_hard: f64,
    /// At the end of the horizon, to the pairs to open.
    open: f64,
    shore: f64,
    /// Where a stop after the command ends: room to turn away.
    way_out: f64,
}

impl Margins {
    /// Everything a command must keep to pass (and what the "nothing
    /// passes" fallback weighs: a crowd that starts bunched opens only if
    /// the opening counts there too).
    fn min(self) -> f64 {
        self.boats.min(self.shore).min(self.way_out).min(self.open)
    }
    /// The margins as the hard requirement counts them.
    fn hard(self) -> Margins {
        Margins {
            boats: self.boats_hard,
            ..self
        }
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
    // what the boat does with a command: a stop that cannot turn it is a
    // stop straight on
    let does = |(h, u): (f64, f64)| {
        if u < 0.05 && !sp.stop_turns {
            (me.heading, u)
        } else {
            (h, u)
        }
    };
    let nominal = does(nominal);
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
    let reach_shore;
    let shore = match shore {
        Some(s) => {
            reach_shore = Shore {
                reach: s.reach.max(stop_distance(params, me) + 1.0),
                ..*s
            };
            Some(shore_req(params, &reach_shore, (s.distance)(here)))
        }
        None => None,
    };
    let mut paths = Vec::new();
    // how far the boat can run in the horizon
    let reach = params.u_max * dt * steps as f64;
    for t in others {
        // what to keep: the full margin when there is room for it; never
        // less than safe_distance once there (a boat may not creep closer
        // tick by tick); closer than that already (a start, an obstacle
        // that grew), no closer than now — and, a boat, farther at the end
        // of the horizon: a close pair is opened, never left inside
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
        let open = if !t.stale && now < sp.safe_distance {
            t.radius + (now + OPEN_M).min(sp.safe_distance + HARD_GUARD)
        } else {
            f64::NEG_INFINITY
        };
        let path = |pred| Path {
            pred,
            req: r,
            hard: h,
            open,
        };
        // a path that runs at most `run` from the track's position cannot
        // come within reach of the boat if even its start is that far
        // beyond it (the same test as below, before the path is built)
        let far = |run: f64| (t.p - here).norm() - run - reach > r + 0.05;
        let moving = if t.stale { 0.0 } else { t.speed };
        if far(moving * dt * steps as f64) {
            continue;
        }
        let mut pred = Vec::with_capacity(steps);
        predict(t, dt, steps, &mut pred);
        paths.push(path(pred));
        // the other boat may also be about to stop (its own filter, or its
        // target reached): keep clear of that future too
        if !t.stale && t.speed > 0.3 && !far(t.speed * (STOP_S / 2.0 + dt)) {
            let mut pred = Vec::with_capacity(steps);
            predict_stopping(t, dt, steps, &mut pred);
            paths.push(path(pred));
        }
    }
    // a path the boat cannot reach inside its requirement at any step, at
    // full speed in any direction, cannot decide anything: left out (most
    // of a crowd, and every check of a boat with no one near)
    paths.retain(|pj| {
        pj.pred
            .iter()
            .enumerate()
            .any(|(s, q)| (q - here).norm() - params.u_max * dt * (s + 1) as f64 <= pj.req + 0.05)
    });
    if paths.is_empty() && shore.is_none() {
        return pass;
    }
    let m0 = worst_margin(params, me, nominal, &paths, steps, shore);
    if m0.min() >= 0.0 {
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
    // that goes least near is taken, whatever it does to the boat margins;
    // a lost way out counts as a margin, never as going ashore
    let key = |m: Margins| {
        let ok = m.shore >= 0.0;
        (ok, if ok { m.min() } else { m.shore })
    };
    let (ok0, k0) = key(m0.hard());
    let mut fallback = (ok0, k0, 0.0, nominal.0, nominal.1);
    for (si, &u) in speeds.iter().enumerate() {
        if si > 0 && speeds[..si].iter().any(|&x| (x - u).abs() < 1e-9) {
            continue;
        }
        for &d in &TURNS_DEG {
            if d == 0.0 && si == 0 {
                continue; // the nominal command, already tried
            }
            if d != 0.0 && u < 0.05 && !sp.stop_turns {
                continue; // every stop is the same stop straight on
            }
            let dpsi = d.to_radians();
            let (h, u) = does((wrap_angle(nominal.0 + dpsi), u));
            let cost = dpsi.abs()
                + 1.5 * (u - nominal.1).abs() / u_max
                + if dpsi > 0.0 { 0.15 } else { 0.0 };
            if best.is_some_and(|b| b.0 <= cost) {
                continue; // cannot beat what already passes
            }
            // one rollout for both requirements (the shore part, its
            // distances and stop, is the costly part and the same)
            let ms = worst_margin(params, me, (h, u), &paths, steps, shore);
            if ms.min() >= 0.0 {
                best = Some((cost, h, u));
                continue;
            }
            if best_hard.is_some_and(|b| b.0 <= cost) {
                continue;
            }
            let ms = ms.hard();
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
#[path = "safety_tests.rs"]
mod tests;
