//! One control tick of a running mission, as a pure function: the boats'
//! views in; setpoints, newly covered cells, track points, events, whether a
//! snapshot is due and whether the run has ended out. No I/O, no clock:
//! the control loop does the sending and storing, tests call it directly.

use super::events::MissionEvent;
use super::metrics::RunMetrics;
use super::spec::{GuidanceStyle, Resolved};
use crate::geo::{LatLon, compass_to_enu, enu_to_compass};
use crate::link::{Setpoint, VehicleView, rover};
use crate::planner::{FastMaps, Guidance, Observation, Planner, Vec2};

pub use super::metrics::{LOW_CONFIDENCE, claim_confidence};
pub use super::setpoint::setpoint;

/// Mission time between coverage snapshots, s.
pub const SNAPSHOT_INTERVAL_S: f64 = 2.0;
/// Mission time between track points, s.
pub const TRACK_INTERVAL_S: f64 = 1.0;
/// A mission with no boat left for this long (mission time) fails, s.
pub const NO_BOAT_GRACE_S: f64 = 30.0;
/// Look-ahead of position setpoints along the desired velocity, s.
pub const LOOKAHEAD_S: f64 = 3.0;
/// The nearest a moving boat's position setpoint is put ahead of it, m.
pub const MIN_LOOKAHEAD_M: f64 = 3.0;
/// Mission time after which a boat's guided speed is sent again though it
/// did not change (a lost datagram, a GUIDED entered again), s.
pub const SPEED_REFRESH_S: f64 = 1.0;
/// A guided speed this much from the last one sent is sent, m/s.
pub const SPEED_STEP_MPS: f32 = 0.05;
/// Mission time without new coverage, while boats are engaged, after which
/// the mission reports a stall, s.
pub const STALL_S: f64 = 60.0;
/// A position older than this (wall clock) is stale: the boat is not
/// planned with it and the safety filter treats it as an obstacle, s.
pub const STALE_POSITION_S: f64 = 1.5;
/// How large a stale boat's obstacle may grow, m.
pub const STALE_RADIUS_M: f64 = 3.0;

/// How a run ended.
#[derive(Clone, Debug, PartialEq)]
pub enum End {
    Completed,
    Aborted,
    Failed(String),
}

/// A boat's position at a track time.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrackPoint {
    pub sysid: u8,
    pub at: LatLon,
    pub heading_deg: f64,
    pub speed_mps: f64,
}

/// What one tick produced.
#[derive(Debug, Default)]
pub struct TickOut {
    /// The mission time of this tick, s.
    pub t: f64,
    pub setpoints: Vec<(u8, Setpoint)>,
    /// Guided speeds for the position setpoints (sent after them): the
    /// planner's speed, which a look-ahead point alone does not carry.
    pub speeds: Vec<(u8, f32)>,
    /// Cells first covered on this tick.
    pub new_cells: Vec<u32>,
    /// How sure each new cell's claim was (see [`RunState::confidence`]).
    pub new_confidence: Vec<f32>,
    /// Cells a better look made sure this tick: cell, its cover time, its
    /// confidence now.
    pub firmed: Vec<(u32, f32, f32)>,
    /// Every [`TRACK_INTERVAL_S`]: a point per boat seen, and the coverage
    /// (mission time, % of the final area, % of the current area).
    pub tracks: Vec<TrackPoint>,
    pub history: Option<[f64; 3]>,
    /// Events, with the boat they are about.
    pub events: Vec<(Option<u8>, MissionEvent)>,
    /// Every [`SNAPSHOT_INTERVAL_S`]: store the maps now.
    pub snapshot_due: bool,
    pub end: Option<End>,
}

/// Where a run picks up: the start (all zero) or a resume's last snapshot.
#[derive(Clone, Debug, Default)]
pub struct Restored {
    /// Mission time, s.
    pub t: f64,
    pub metrics: RunMetrics,
    /// Mission time each cell was first covered, if known.
    pub cover_time: Option<Vec<f32>>,
    /// How sure the claim of each cell was, if known (see
    /// [`RunState::confidence`]).
    pub confidence: Option<Vec<f32>>,
    /// Per boat: out of the mission, and why.
    pub released: Vec<Option<String>>,
    /// The boats' own fences, put back when the run ends.
    pub fences: Vec<super::fence::Kept>,
}

impl Restored {
    pub fn start() -> Self {
        Restored::default()
    }
}

/// Everything a run keeps between ticks.
pub struct RunState {
    pub resolved: Resolved,
    pub planner: Planner<FastMaps>,
    pub sysids: Vec<u8>,
    /// Simulated seconds per wall second (ages are wall time).
    pub speedup: f64,
    /// Mission time of the next tick, s.
    pub t: f64,
    pub metrics: RunMetrics,
    /// Mission time each cell was first covered (NaN: not yet).
    pub cover_time: Vec<f32>,
    /// How sure each covered cell's claim was: the probability, given the
    /// reported accuracy of the boat best placed to see it when it was
    /// claimed, that the cell was inside its sensor's footprint,
    /// Φ((d_s − distance)/σ) (NaN: not covered, or from a snapshot made
    /// before it was kept).
    pub confidence: Vec<f32>,
    pub paused: bool,
    /// Per boat: out of the mission, and why (someone else has it).
    pub released: Vec<Option<String>>,
    /// The boats' own fences, put back when the run ends.
    pub fences: Vec<super::fence::Kept>,
    /// Per boat: where it was planned this tick (local m).
    pub positions: Vec<Option<(f64, f64)>>,
    /// Each boat's last fresh observation (path length, the stale-boat
    /// obstacle).
    last_obs: Vec<Option<Observation>>,
    /// Per boat: its filtered track (path length and separation are of
    /// it, not of the reports' jitter) and where it is on it.
    filters: Vec<super::metrics::TrackFilter>,
    filtered: Vec<Option<(f64, f64)>>,
    /// Per boat: the guided speed last sent and its mission time.
    speed_sent: Vec<Option<(f32, f64)>>,
    last_track: f64,
    last_snapshot: f64,
    alone_since: Option<f64>,
    /// Mission time of the last new coverage, whether a stall was reported
    /// since, and the covered cells then.
    progress_at: f64,
    stall_reported: bool,
    last_covered: usize,
}

impl RunState {
    /// A run of `sysids` from `from` (a start: [`Restored::start`]).
    pub fn new(
        resolved: Resolved,
        mut planner: Planner<FastMaps>,
        sysids: Vec<u8>,
        speedup: f64,
        from: Restored,
    ) -> Self {
        // the autopilot is given a stop as its own position (or as zero
        // velocity) and holds its heading as it slows
        planner.set_stops_turn(false);
        let n = sysids.len();
        let cells = planner.area().geom.cells();
        let Restored {
            t,
            mut metrics,
            cover_time,
            confidence,
            mut released,
            fences,
        } = from;
        metrics.path_m.resize(n, 0.0);
        metrics.accuracy_m.resize(n, 0.0);
        metrics.odometer_m.resize(n, 0.0);
        metrics
            .plan_accuracy_m
            .get_or_insert(resolved.cfg.plan_accuracy_m);
        released.resize(n, None);
        RunState {
            resolved,
            planner,
            sysids,
            speedup,
            t,
            metrics,
            cover_time: cover_time.unwrap_or_else(|| vec![f32::NAN; cells]),
            confidence: confidence.unwrap_or_else(|| vec![f32::NAN; cells]),
            paused: false,
            released,
            fences,
            positions: vec![None; n],
            last_obs: vec![None; n],
            filters: vec![Default::default(); n],
            filtered: vec![None; n],
            speed_sent: vec![None; n],
            last_track: f64::NEG_INFINITY,
            last_snapshot: t,
            alone_since: None,
            progress_at: t,
            stall_reported: false,
            last_covered: 0,
        }
    }

    /// The speed to send boat `i` with its position setpoint, if it is due:
    /// the autopilot drives to a look-ahead point at its own speed (WP_SPEED
    /// and its approach) unless told, so a boat the safety filter slowed
    /// for the shore ran on at 1.5 m/s onto it.
    fn guided_speed(&mut self, i: usize, g: &Guidance) -> Option<f32> {
        if self.resolved.spec.guidance != GuidanceStyle::Position || g.holding || g.speed_mps < 0.05
        {
            return None;
        }
        let v = (g.speed_mps.min(self.resolved.cfg.u_max) as f32 / SPEED_STEP_MPS).round()
            * SPEED_STEP_MPS;
        let v = v.max(SPEED_STEP_MPS);
        let due = match self.speed_sent[i] {
            None => true,
            Some((sent, at)) => {
                (sent - v).abs() >= SPEED_STEP_MPS - 1e-4 || self.t - at >= SPEED_REFRESH_S - 1e-9
            }
        };
        if due {
            self.speed_sent[i] = Some((v, self.t));
        }
        due.then_some(v)
    }

    pub fn index(&self, sysid: u8) -> Option<usize> {
        self.sysids.iter().position(|&s| s == sysid)
    }

    /// One tick over the boats' views (one per boat, in `sysids` order).
    /// Paused: nothing moves, nothing is noticed.
    pub fn tick(&mut self, views: &[Option<VehicleView>]) -> TickOut {
        let mut out = TickOut {
            t: self.t,
            ..Default::default()
        };
        if self.paused {
            // a resume enters GUIDED again, which resets the boat's speed
            self.speed_sent.fill(None);
            return out;
        }
        self.notice_takeovers(views, &mut out);
        let (obs, obstacles) = self.observe(views);
        self.planner.set_obstacles(&obstacles);
        let guidance: Vec<Option<Guidance>> = self.planner.step(self.t, &obs).to_vec();
        self.collect_new_cells(&mut out, &obs);
        for (i, g) in guidance.iter().enumerate() {
            let (Some(g), Some(o)) = (g, obs[i]) else {
                continue;
            };
            let guided = views[i].is_some_and(|v| v.mode == rover::GUIDED);
            if guided && self.released[i].is_none() {
                out.setpoints
                    .push((self.sysids[i], setpoint(&self.resolved, g, o)));
                if let Some(v) = self.guided_speed(i, g) {
                    out.speeds.push((self.sysids[i], v));
                }
            } else {
                self.speed_sent[i] = None;
            }
        }
        let cov = self.planner.coverage();
        let complete = self.planner.complete();
        self.metrics.observe(
            self.t,
            &cov,
            complete,
            &self.filtered,
            self.resolved.cfg.safe_distance,
        );
        self.metrics.tick.ticks += 1;
        if self.t - self.last_track >= TRACK_INTERVAL_S - 1e-9 {
            self.last_track = self.t;
            out.history = Some([self.t, cov.of_final * 100.0, cov.current * 100.0]);
            out.tracks = self.track_points(&obs);
        }
        if self.t - self.last_snapshot >= SNAPSHOT_INTERVAL_S - 1e-9 {
            self.last_snapshot = self.t;
            out.snapshot_due = true;
        }
        if complete {
            out.end = Some(End::Completed);
            return out;
        }
        self.watch_progress(&cov, !obstacles.is_empty(), &mut out);
        // every boat gone, and not because an operator took them all: fail
        // after the grace (boats someone else has wait for a rejoin)
        if obs.iter().all(Option::is_none) && self.released.iter().any(Option::is_none) {
            let since = *self.alone_since.get_or_insert(self.t);
            if self.t - since >= NO_BOAT_GRACE_S {
                out.end = Some(End::Failed(format!("no boat left for {NO_BOAT_GRACE_S} s")));
                return out;
            }
        } else {
            self.alone_since = None;
        }
        self.t += self.resolved.cfg.dt;
        out
    }

    /// The planner's observations of the boats (None: not planned with this
    /// tick) and the obstacles the safety filter keeps clear of: boats whose
    /// position is stale, and boats someone else drives.
    fn observe(
        &mut self,
        views: &[Option<VehicleView>],
    ) -> (Vec<Option<Observation>>, Vec<(Vec2, f64)>) {
        let frame = self.resolved.frame;
        let mut obs = Vec::with_capacity(self.sysids.len());
        let mut obstacles = Vec::new();
        for (i, v) in views.iter().enumerate().take(self.sysids.len()) {
            let v = v.as_ref();
            // a boat lost, or whose position is stale, does not sense; the
            // safety filter keeps clear of where it may be by now
            let age = v.map_or(f64::INFINITY, |v| {
                if v.link_ok() {
                    v.position_age_s
                } else {
                    v.position_age_s.max(v.heartbeat_age_s)
                }
            });
            if age > STALE_POSITION_S
                && let Some(last) = self.last_obs[i]
            {
                // it drives on to its last position target (ArduPilot keeps
                // it), at most the look-ahead ahead, then stops; the disk
                // grows with the uncertainty
                let age_m = age * self.speedup;
                let p = last.position + last.velocity * age_m.min(LOOKAHEAD_S);
                let radius = (1.0 + 0.25 * self.resolved.cfg.u_max * age_m).min(STALE_RADIUS_M);
                obstacles.push((p, radius));
            }
            let released = self.released[i].is_some();
            if released && let Some(p) = v.and_then(|v| v.position) {
                // someone else drives it: keep clear of where it is
                let (e, n) = frame.to_local(p);
                obstacles.push((Vec2::new(e, n), STALE_RADIUS_M));
            }
            let o = v
                .filter(|v| !released && v.link_ok() && v.position_age_s <= STALE_POSITION_S)
                .and_then(|v| observation(&self.resolved, v));
            self.positions[i] = o.map(|o| (o.position.x, o.position.y));
            self.filtered[i] = None;
            if let Some(now) = o {
                let (p, moved) = self.filters[i].update(
                    self.t,
                    [now.position.x, now.position.y],
                    [now.velocity.x, now.velocity.y],
                );
                self.metrics.path_m[i] += moved;
                self.metrics.odometer_m[i] += now.velocity.norm() * self.filters[i].dt();
                self.filtered[i] = Some((p[0], p[1]));
                let worst = &mut self.metrics.accuracy_m[i];
                *worst = worst.max(now.accuracy_m);
                self.last_obs[i] = o;
            }
            obs.push(o);
        }
        (obs, obstacles)
    }

    /// Cells the fleet covered this tick: stamped with its time and how
    /// sure the claim was, and listed.
    fn collect_new_cells(&mut self, out: &mut TickOut, obs: &[Option<Observation>]) {
        let geom = self.planner.area().geom;
        let cells = geom.cells();
        let d_s = self.resolved.cfg.d_s;
        for &(w, bits) in self.planner.maps().union_added() {
            let mut b = bits;
            while b != 0 {
                let idx = w as usize * 64 + b.trailing_zeros() as usize;
                if idx < cells {
                    let c = geom.centre(idx);
                    let conf = obs
                        .iter()
                        .flatten()
                        .map(|o| claim_confidence(d_s, (c - o.position).norm(), o.accuracy_m))
                        .fold(0.0f64, f64::max) as f32;
                    self.cover_time[idx] = self.t as f32;
                    self.confidence[idx] = conf;
                    out.new_cells.push(idx as u32);
                    out.new_confidence.push(conf);
                }
                b &= b - 1;
            }
        }
        self.firm_up(out, obs);
    }

    /// A later, better-placed look makes a low-confidence claim surer:
    /// within each boat's claim radius, covered cells still under
    /// [`LOW_CONFIDENCE`] take the confidence of this look if it is higher;
    /// those that pass it are listed again (a viewer redraws them).
    fn firm_up(&mut self, out: &mut TickOut, obs: &[Option<Observation>]) {
        let geom = self.planner.area().geom;
        let cfg = &self.resolved.cfg;
        for o in obs.iter().flatten() {
            let r = crate::planner::claim_radius(cfg.d_s, cfg.coverage_k, o.accuracy_m);
            if r <= 0.0 {
                continue;
            }
            let span = |f: f64, n: usize| {
                let lo = (f - r / geom.cell - 1.0).floor().max(0.0) as usize;
                let hi = ((f + r / geom.cell).ceil().max(0.0) as usize).min(n);
                lo..hi
            };
            for ix in span(geom.fx(o.position.x), geom.nx) {
                for iy in span(geom.fy(o.position.y), geom.ny) {
                    let idx = geom.index(ix, iy);
                    let was = self.confidence[idx];
                    if was.is_nan() || was >= LOW_CONFIDENCE {
                        continue; // sure already, not covered, or unknown
                    }
                    let d = (geom.centre(idx) - o.position).norm();
                    if d > r {
                        continue;
                    }
                    let now = claim_confidence(cfg.d_s, d, o.accuracy_m) as f32;
                    if now > was {
                        self.confidence[idx] = now;
                        if now >= LOW_CONFIDENCE {
                            out.firmed.push((idx as u32, self.cover_time[idx], now));
                        }
                    }
                }
            }
        }
    }

    fn track_points(&self, obs: &[Option<Observation>]) -> Vec<TrackPoint> {
        let frame = self.resolved.frame;
        self.sysids
            .iter()
            .zip(obs)
            .filter_map(|(&sysid, o)| {
                let o = o.as_ref()?;
                Some(TrackPoint {
                    sysid,
                    at: frame.to_global(o.position.x, o.position.y),
                    heading_deg: enu_to_compass(o.heading_rad).to_degrees(),
                    speed_mps: o.velocity.norm(),
                })
            })
            .collect()
    }

    /// A boat of the running mission heard out of GUIDED or disarmed was
    /// changed by someone else (an operator at another GCS or the RC, its
    /// own failsafe, our own mode call): it leaves the mission — no
    /// setpoints, no re-engaging on a link regain, a resume or a restart —
    /// until an operator rejoins it.
    fn notice_takeovers(&mut self, views: &[Option<VehicleView>], out: &mut TickOut) {
        for (i, v) in views.iter().enumerate().take(self.sysids.len()) {
            let Some(v) = *v else {
                continue;
            };
            if self.released[i].is_some() || !v.link_ok() {
                continue;
            }
            let why = if v.mode != rover::GUIDED {
                format!("now in {}: someone else changed its mode", v.mode_label())
            } else if !v.armed {
                "disarmed by someone else".to_string()
            } else {
                continue;
            };
            let sysid = self.sysids[i];
            tracing::warn!(sysid, reason = %why, "a boat left the mission");
            out.events.push((
                Some(sysid),
                MissionEvent::VesselReleased {
                    reason: why.clone(),
                    mode: rover::name(v.mode).map(str::to_string),
                },
            ));
            self.released[i] = Some(why);
        }
    }

    /// Puts a released boat back (the caller has engaged it); whether it
    /// was out.
    pub fn rejoin(&mut self, i: usize) -> bool {
        self.released[i].take().is_some()
    }
}

/// The planner's observation of a boat from its view (local frame).
fn observation(resolved: &Resolved, v: &VehicleView) -> Option<Observation> {
    // how well it knows where it is: what it reports, else the default
    let accuracy_m = v
        .accuracy_m
        .unwrap_or(resolved.cfg.default_accuracy_m)
        .clamp(0.0, 1000.0);
    let p = v.position?;
    let (e, n) = resolved.frame.to_local(p);
    let vel = Vec2::new(v.velocity_east_mps, v.velocity_north_mps);
    let heading = match v.heading_deg {
        Some(h) => compass_to_enu(h.to_radians()),
        None => vel.y.atan2(vel.x),
    };
    Some(Observation {
        position: Vec2::new(e, n),
        velocity: vel,
        heading_rad: heading,
        accuracy_m,
    })
}

#[path = "tick_stall.rs"]
mod stall;

#[cfg(test)]
#[path = "tick_tests.rs"]
mod tests;
