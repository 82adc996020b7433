//! The safety filter's rollouts: the worst margins of one command to the
//! boats and the shore, and the order candidates are taken in.

use super::paths::Path;
use super::{COMMIT_S, ShoreReq, wrap_angle};
use crate::planner::Vec2;
use crate::vessel::{Vessel, VesselParams, VesselState};
use std::f64::consts::{FRAC_PI_2, PI};

/// The worst margins (distance − requirement) of one rollout of `cmd`: to
/// the other boats against both requirements (`req`, and the `hard` part of
/// it, and at the end `open`), and to the shore.
pub(super) fn worst_margin(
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
        // where the water has carried that point by then
        let tau = (k + 1) as f64 * params.control_dt;
        if travelled <= s.shore.reach {
            end = (s.shore.distance)(p + s.shore.drift * tau);
            shore_worst = shore_worst.min(end - s.keep);
        }
        if k + 1 == commit && s.contingent {
            let (stop, way) = stop_margin(v, cmd.0, &s, tau);
            shore_worst = shore_worst.min(stop);
            way_out = way;
        }
    }
    if let Some(s) = shore {
        shore_worst = shore_worst.min(end - s.open);
    }
    let (mut worst, mut worst_hard) = (f64::INFINITY, f64::INFINITY);
    let (mut worst_sure, mut worst_trade) = (f64::INFINITY, f64::INFINITY);
    let mut open_worst = f64::INFINITY;
    let end_p = Vec2::new(v.state.x, v.state.y);
    for (l, pj) in least.iter().zip(paths) {
        let d = l.sqrt();
        worst = worst.min(d - pj.req);
        worst_hard = worst_hard.min(d - pj.hard);
        if !pj.yields {
            worst_sure = worst_sure.min(d - pj.hard);
        }
        worst_trade = worst_trade.min(d - pj.trade);
        if pj.open > f64::NEG_INFINITY {
            open_worst = open_worst.min((pj.pred[steps - 1] - end_p).norm() - pj.open);
        }
    }
    Margins {
        boats: worst,
        boats_hard: worst_hard,
        boats_sure: worst_sure,
        boats_trade: worst_trade,
        open: open_worst,
        shore: shore_worst,
        way_out,
    }
}

/// The worst shore margin of a stop from `v`, straight on or still turning
/// to the command's heading `h` (a boat turning away from the shore may
/// slow down as it turns; a straight stop would run it ashore), whichever
/// is better, and the margin of the way out where it ends (see [`way_out`]).
/// `tau`: how long the water has carried the boat at `v` already, s.
fn stop_margin(v: Vessel, h: f64, s: &ShoreReq<'_>, tau: f64) -> (f64, f64) {
    let dt = v.params().control_dt;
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
        let mut tau = tau;
        for _ in 0..200 {
            if v.state.speed < 0.05 || worst < bound {
                break;
            }
            v.step(h, 0.0);
            tau += dt;
            let p = Vec2::new(v.state.x, v.state.y) + s.shore.drift * tau;
            worst = worst.min((s.shore.distance)(p) - s.keep);
        }
        let way = if worst >= 0.0 {
            way_out(&v, s, tau)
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

/// A drift at least this strong is a current the way out must allow for,
/// m/s: below it (a few centimetres a second of velocity noise in calm
/// water reads as drift) a quarter turn is out, as in still water.
const CURRENT_MPS: f64 = 0.1;

/// The better worst shore margin of a quarter turn (a half turn in a
/// current, [`CURRENT_MPS`]) to either side from a boat stopped at `v`, at
/// half speed (a speed the filter can always
/// command): a boat with a rudder and no reverse turns on a circle of one
/// radius whatever its speed, so one stopped facing the shore nearer than
/// that can never leave it (live, boats sat at the edge of a 44 m square
/// for the rest of the mission).
fn way_out(v: &Vessel, s: &ShoreReq<'_>, tau: f64) -> f64 {
    let h0 = v.state.heading;
    let dt = v.params().control_dt;
    let mut best = f64::NEG_INFINITY;
    // a quarter turn; in a current, a half turn: a boat turned across a
    // current setting onto the shore is still carried in, and one that
    // kept room for only a quarter turn drifted in for good (concave bay,
    // 11.7–20.1 m ashore)
    let half = s.shore.drift.norm() >= CURRENT_MPS;
    for side in [1.0, -1.0] {
        let mut w = *v;
        let mut worst = f64::INFINITY;
        for k in 1..=160 {
            let turned = side * wrap_angle(w.state.heading - h0);
            let h = if turned >= FRAC_PI_2 { PI } else { 0.6 * PI };
            w.step(h0 + side * h, 0.5 * w.params().u_max);
            let p = Vec2::new(w.state.x, w.state.y) + s.shore.drift * (tau + k as f64 * dt);
            worst = worst.min((s.shore.distance)(p) - s.keep);
            let turned = side * wrap_angle(w.state.heading - h0);
            let out = if half { 0.95 * PI } else { FRAC_PI_2 };
            if worst <= best || turned >= out {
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
pub(super) struct Margins {
    boats: f64,
    boats_hard: f64,
    /// The hard margin to every path but the constant motion of boats that
    /// may yet stop: what the "nothing keeps" fallback weighs. A boat held
    /// still 3 m from another, seeing a third 10 m off heading its way,
    /// sailed past the still one at 2.0 m to dodge a prediction the third
    /// boat's own filter was about to break.
    boats_sure: f64,
    /// The margin to what a command that opens the close pairs keeps.
    boats_trade: f64,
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
    pub(super) fn min(self) -> f64 {
        self.boats.min(self.shore).min(self.way_out).min(self.open)
    }
    /// Whether the rollout keeps the shore, and the boats: a command that
    /// opens every close pair (or has none to open) keeps the relaxed floor
    /// (`safe_distance` and its drift allowance from the others, a little
    /// less from the pairs it opens: [`super::OPEN_TRADE_M`]); one that
    /// does not open them keeps the hard requirement (never a little nearer
    /// for nothing, tick after tick).
    pub(super) fn keeps(self) -> bool {
        // (no pair to open is an infinite margin: the relaxed floor holds —
        // a crowd at the start, every way out a little nearer a third boat,
        // held a pair inside the distance for good)
        let boats = if self.open >= 0.0 {
            self.boats_trade
        } else {
            self.boats_hard
        };
        boats.min(self.shore).min(self.way_out) >= 0.0
    }
    /// The margins as the hard requirement counts them.
    pub(super) fn hard(self) -> Margins {
        Margins {
            boats: self.boats_hard,
            ..self
        }
    }
    /// The margins as the fallback counts them.
    pub(super) fn sure(self, still: bool) -> Margins {
        Margins {
            boats: if still {
                self.boats_sure
            } else {
                self.boats_hard
            },
            ..self
        }
    }
}

/// The order candidates are taken in: first the cheapest that keeps every
/// requirement; then the cheapest that keeps the hard part of it; then,
/// where nothing can open a close pair in the horizon, the one that opens
/// it most among those that keep every boat no nearer than its hard
/// requirement and the shore (a stop beats trading getting nearer now for
/// opening later: a boat stopped 2.95 m from another, told to open, sailed
/// past it at 2.03 m); else the largest worst margin, the shore first — a
/// boat may pass nearer another than it should, never aground (among
/// rollouts that all go nearer the shore than they may, the one that goes
/// least near; a lost way out counts as a margin, never as going ashore).
/// Margins within a centimetre are a tie that the cost (turn, starboard)
/// decides.
pub(super) fn rank(cost: f64, m: Margins, still: bool) -> Rank {
    let cm = |x: f64| -(x / 0.01).round();
    if m.min() >= 0.0 {
        Rank(0, 0.0, cost)
    } else if m.hard().min() >= 0.0 {
        Rank(1, 0.0, cost)
    } else if m.hard().keeps() {
        Rank(2, cm(m.open), cost)
    } else {
        let f = m.sure(still);
        if f.shore >= 0.0 {
            Rank(3, cm(f.min()), cost)
        } else {
            Rank(4, cm(f.shore), cost)
        }
    }
}

/// (tier, quantised margin to maximise as its negative, cost): less is
/// better, compared in that order.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct Rank(u8, f64, f64);

impl Rank {
    pub(super) fn total_cmp_key(&self, o: &Rank) -> std::cmp::Ordering {
        self.0
            .cmp(&o.0)
            .then(self.1.total_cmp(&o.1))
            .then(self.2.total_cmp(&o.2))
    }
}
