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

#[path = "safety_paths.rs"]
mod paths;
use paths::{Path, predict, predict_stopping};
#[path = "safety_margins.rs"]
mod margins;
use margins::{Margins, rank, worst_margin};
#[path = "safety_gate.rs"]
mod gate;
pub use gate::{
    GATE_STEPS, Gate, Gates, Stop, StopMemo, contingency, longest_stop, stop_after, stops_apart,
};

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
    /// The fleet is still opening (boats launched together): pairs nearer
    /// than `safe_distance + margin` are opened too, so that a boat just
    /// outside a close pair makes way (three boats stopped nose to tail,
    /// none with room to turn, held each other for good).
    pub opening: bool,
}

/// Another boat as the filter predicts it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Track {
    pub p: Vec2,
    pub heading: f64,
    pub speed: f64,
    pub yaw_rate: f64,
    /// Its surge acceleration where it is slowing down (≤ 0; an estimate
    /// from its telemetry), m/s²: a boat seen slowing is predicted to go on
    /// slowing, not at its present speed for the whole horizon.
    pub decel: f64,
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
pub const HARD_GUARD: f64 = 0.3;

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

/// The state `me` (as observed) has now, when the filter rolled the boat
/// out last tick (`dt` ago) from `prev` and it was then given `cmd`: that
/// tick stepped through the model gives the rudder and throttle, and the
/// yaw rate, corrected by half the heading the model missed. A boat
/// accelerating still has its throttle up, one slowing has it down; the
/// steady-state guess of [`own_state`] has neither, and a boat told to stop
/// while still speeding up ran on a metre further than its rollouts said
/// (two boats closing head-on at 4 m came to 2.1 m). A heading difference
/// over the last tick is its yaw rate half a tick ago: at full rudder a
/// stop's path bends some 10 cm from it. Without a previous tick (the
/// first, a gap in telemetry) the observation and the guess stand.
pub fn with_actuators(
    params: &VesselParams,
    me: VesselState,
    last: Option<(f64, VesselState, (f64, f64))>,
    t: f64,
) -> VesselState {
    let Some((at, prev, cmd)) = last else {
        return me;
    };
    if (t - at - params.control_dt).abs() > 0.5 * params.control_dt {
        return me;
    }
    let mut v = Vessel::at(*params, prev);
    v.step(cmd.0, cmd.1);
    let missed = wrap_angle(me.heading - v.state.heading);
    VesselState {
        rudder: v.state.rudder,
        throttle: v.state.throttle,
        yaw_rate: v.state.yaw_rate + 0.5 * missed / params.control_dt,
        ..me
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
/// `drift` is the water's (m/s, see `planner/drift.rs`): the hull model
/// moves through the water, the shore stays where it is, so a rollout's
/// point `τ` seconds ahead meets the shore `drift·τ` further on (boats all
/// drift alike, so the separation is checked in the water's frame).
#[derive(Clone, Copy)]
pub struct Shore<'a> {
    pub distance: &'a dyn Fn(Vec2) -> f64,
    pub keep: f64,
    pub reach: f64,
    pub drift: Vec2,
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

/// A boat this slow counts as still (it cannot get out of anyone's way,
/// and no stopping path is predicted for it), m/s.
const STILL_MPS: f64 = 0.3;

/// Added to the cost of a stop the method did not ask for: more than any
/// turn and slowing costs, so that among commands that keep every
/// requirement a stop is the last — a stop is no progress, and a boat
/// stopped whenever a 90° turn out cost more than stopping sat facing the
/// shore, its target behind it, with room to turn (the 44 m square, 189 s).
/// Not while the fleet opens: a crowd launched inside `safe_distance` keeps
/// pairs "no nearer than now", and a stop is what keeps that exactly (30
/// boats moving whenever that passed crept together, 0.03 m).
const STOP_LAST: f64 = 5.0;

/// Kept above `safe_distance` where a boat has that much room, m.
const DRIFT_M: f64 = 0.1;

/// How much nearer a pair already inside `safe_distance` may come to open
/// (when nothing opens it without coming nearer: two boats stopped facing
/// each other 2.9 m apart, each turning on a circle of 2.5 m), m.
pub const OPEN_TRADE_M: f64 = 0.25;

/// The same while the fleet opens, m: three boats stopped nose to tail
/// about 3 m apart, none able to turn out without passing within 2.1 m of
/// another (no reverse; a turning circle of 2.5 m), held each other for the
/// whole mission.
pub const OPENING_TRADE_M: f64 = 1.0;

impl SafetyParams {
    /// How much nearer a pair being opened may come.
    pub fn open_trade(&self) -> f64 {
        if self.opening {
            OPENING_TRADE_M
        } else {
            OPEN_TRADE_M
        }
    }
}

/// How much a pair already closer than `safe_distance` must open over the
/// horizon (against the other's prediction; both boats run the filter, so
/// the pair opens by about twice this), m.
pub const OPEN_M: f64 = 1.0;

/// Filters one command. `others` are the boats (and obstacles) near enough
/// to matter.
pub fn filter(
    params: &VesselParams,
    sp: &SafetyParams,
    me: &VesselState,
    nominal: (f64, f64),
    others: &[Track],
) -> Filtered {
    filter_near_shore(params, sp, me, nominal, others, None, Gates::NONE)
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
    gate: Gates<'_>,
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
    if others.is_empty() && shore.is_none() && gate.is_empty() {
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
            // a little above safe_distance where there is room (a boat
            // that cannot keep it exactly drifts a few millimetres a tick),
            // never nearer than now by more than a centimetre below that
            (now - 0.2)
                .max(sp.safe_distance + DRIFT_M)
                .min(now - 0.01)
                .max(sp.safe_distance)
        } else {
            now - 0.05
        };
        let r = t.radius + keep.max(0.0);
        let h = r.min(t.radius + sp.safe_distance + HARD_GUARD);
        let open_below = if sp.opening { want } else { sp.safe_distance };
        let open = if !t.stale && now < open_below {
            t.radius + (now + OPEN_M).min(sp.safe_distance + HARD_GUARD)
        } else {
            f64::NEG_INFINITY
        };
        // what a command that opens every close pair must keep: a little
        // less from those, and from the others no more than safe_distance
        // and its drift allowance (a crowd around a close pair held it
        // stopped for good, every way out a few centimetres nearer a third)
        let trade = if open > f64::NEG_INFINITY {
            h - sp.open_trade()
        } else {
            h.min(t.radius + sp.safe_distance + DRIFT_M)
        };
        let path = |pred, yields| Path {
            pred,
            req: r,
            hard: h,
            trade,
            open,
            yields,
        };
        // a path that runs at most `run` from the track's position cannot
        // come within reach of the boat if even its start is that far
        // beyond it (the same test as below, before the path is built)
        let far = |run: f64| (t.p - here).norm() - run - reach > r + 0.05;
        let moving = if t.stale { 0.0 } else { t.speed };
        if far(moving * dt * steps as f64) {
            continue;
        }
        // the other boat may also be about to stop (its own filter, or its
        // target reached): keep clear of that future too
        let stops = !t.stale && t.speed > STILL_MPS && !far(t.speed * (STOP_S / 2.0 + dt));
        let mut pred = Vec::with_capacity(steps);
        predict(t, dt, steps, &mut pred);
        paths.push(path(pred, stops));
        if stops {
            let mut pred = Vec::with_capacity(steps);
            predict_stopping(t, dt, steps, &mut pred);
            paths.push(path(pred, false));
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
    if paths.is_empty() && shore.is_none() && gate.is_empty() {
        return pass;
    }
    let m0 = worst_margin(params, me, nominal, &paths, steps, shore);
    // the fleet's stops (see [`Gate`]): a command passes only if a stop
    // begun after it keeps clear of every other boat's
    let gated = |cmd: (f64, f64)| gate.is_empty() || gate.margin(params, me, cmd) >= 0.0;
    if m0.min() >= 0.0 && gated(nominal) {
        return pass;
    }
    let u_max = params.u_max;
    // (a quarter of full speed is the tight turn out: a boat stopped by
    // the shore turns on its circle with the least swing before the yaw
    // rate builds up; at half speed it went half a metre wider. Not while
    // the fleet opens: 30 boats launched together crept into each other
    // at it, 0.07 m)
    let slow = if sp.opening { 0.0 } else { u_max / 4.0 };
    let speeds = [nominal.1, u_max / 2.0, slow, 0.0];
    // every candidate rolled out: (cost, heading, speed, margins), the
    // nominal first
    let mut cands: Vec<(f64, f64, f64, Margins)> =
        Vec::with_capacity(speeds.len() * TURNS_DEG.len());
    cands.push((0.0, nominal.0, nominal.1, m0));
    let mut cheapest_pass: Option<f64> = None;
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
                + if dpsi > 0.0 { 0.15 } else { 0.0 }
                + if u < 0.05 && nominal.1 > STILL_MPS && !sp.opening {
                    STOP_LAST
                } else {
                    0.0
                };
            if cheapest_pass.is_some_and(|c| c <= cost) {
                continue; // cannot beat what already passes
            }
            // one rollout for both requirements (the shore part, its
            // distances and stop, is the costly part and the same)
            let ms = worst_margin(params, me, (h, u), &paths, steps, shore);
            // (the gate only for what would pass: most never get that far)
            if ms.min() >= 0.0 && gated((h, u)) {
                cheapest_pass = Some(cheapest_pass.map_or(cost, |c: f64| c.min(cost)));
            }
            cands.push((cost, h, u, ms));
        }
    }
    // a boat (nearly) still is the one the others give way to: its
    // fallback does not dodge a mover's constant-motion path (the mover's
    // filter sees it still and turns); a moving one counts every path
    let still = me.speed <= STILL_MPS;
    cands.sort_by(|a, b| rank(a.0, a.3, still).total_cmp_key(&rank(b.0, b.3, still)));
    let chosen = cands
        .iter()
        .find(|c| gated((c.1, c.2)))
        .map(|c| (c.1, c.2))
        // none keeps clear of the fleet's stops: this boat's own stop,
        // straight on, which the others' commands were checked against
        .unwrap_or_else(|| does((me.heading, 0.0)));
    Filtered {
        heading: chosen.0,
        speed: chosen.1,
        changed: true,
    }
}

#[cfg(test)]
#[path = "safety_tests.rs"]
mod tests;
