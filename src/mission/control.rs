//! The control loop of one running mission. Every dt of mission time
//! (dt/speed-up of wall time) it takes the boats' views from the fleet,
//! runs the pure [`RunState::tick`] and carries its output out: setpoints
//! to the boats, new cells to the live log, tracks, snapshots and events to
//! the store and the bus. Between ticks it answers commands (pause, resume,
//! rejoin, abort) and records link events about its boats. It returns how
//! the run ended; the manager that spawned it forgets it then.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, RwLock};
use std::time::Duration;

use tokio::sync::{mpsc, oneshot, watch};

use super::MissionError;
use super::engage;
use super::events::{EventBus, MissionEvent, Published};
use super::fleet::Fleet;
use super::live::{LiveLog, MissionStatus, VesselStatus};
use super::metrics::{RunReport, TICK_WINDOW, TickStats, lower_bound, overlap};
use super::snapshot::encode_maps;
use super::tick::{End, RunState, TickOut};
use crate::link::{LinkStatus, VehicleView, rover};
use crate::planner::grid::Bitset;
use crate::store::{SnapshotRow, Store, Write, now_ms};
use crate::vocab::{Lifecycle, MissionState};

/// A command's answer.
pub type Answer = oneshot::Sender<Result<(), MissionError>>;

/// Commands to a running mission's loop.
pub enum Cmd {
    Pause(Answer),
    Resume(Answer),
    Abort(Answer),
    /// An operator put this boat back in the mission (it was engaged).
    Rejoin(u8, Answer),
    /// An operator took this boat out (go-to, HOLD, RTL, a low battery):
    /// no more setpoints to it until it is rejoined. The answer says
    /// whether it was in the mission until now. Unless `announce`, the
    /// release is held back (no event, nothing stored) until a
    /// [`Cmd::Settle`] says whether the operator's command went through.
    TakeOut(
        u8,
        String,
        bool,
        oneshot::Sender<Result<bool, MissionError>>,
    ),
    /// The operator's command after a held-back take-out: done (the
    /// release is announced and stored) or not (the boat is back in).
    Settle(u8, bool, Answer),
}

/// What a loop talks to.
#[derive(Clone)]
pub struct Deps {
    pub fleet: Fleet,
    pub store: Store,
    pub bus: EventBus,
}

pub struct Control {
    id: i64,
    run_id: i64,
    run: RunState,
    deps: Deps,
    log: Arc<RwLock<LiveLog>>,
    status: watch::Sender<MissionStatus>,
    views: Vec<Option<VehicleView>>,
    lateness: Vec<f64>,
    /// Whether planning has been reported taking longer than its tick.
    overrun_told: bool,
    /// STOP ALL's flag: while set, no tick runs and nothing is sent; a
    /// pause records it, a resume clears it.
    halt: Arc<AtomicBool>,
}

impl Control {
    /// A loop for a run, and the receiver of its status.
    pub fn new(
        id: i64,
        run_id: i64,
        run: RunState,
        deps: Deps,
        log: Arc<RwLock<LiveLog>>,
        halt: Arc<AtomicBool>,
    ) -> (Control, watch::Receiver<MissionStatus>) {
        let views = vec![None; run.sysids.len()];
        let mut run = run;
        let first = status_of(id, run_id, &mut run, &views, &[], &deps.store);
        let (status, rx) = watch::channel(first);
        let c = Control {
            id,
            run_id,
            run,
            deps,
            log,
            status,
            views,
            lateness: Vec::new(),
            overrun_told: false,
            halt,
        };
        (c, rx)
    }

    /// Once per run: planning took longer than its tick (a sped-up run on
    /// a small machine), so the boats act on late commands and reports.
    fn tell_overrun(&mut self, took: Duration, period: Duration) {
        if took > period && !self.overrun_told {
            self.overrun_told = true;
            tracing::warn!(
                took_ms = took.as_secs_f64() * 1000.0,
                tick_ms = period.as_secs_f64() * 1000.0,
                speedup = self.run.speedup,
                "planning took longer than its tick: the boats act on late commands (lower the speed-up)"
            );
        }
    }

    fn publish(&self, sysid: Option<u8>, event: MissionEvent, t: f64) {
        self.deps.bus.publish(
            Published::mission(self.id, event)
                .in_run(self.run_id, Some(t))
                .boat(sysid),
        );
    }

    /// Runs the mission until it ends; returns how.
    pub async fn run(mut self, mut cmds: mpsc::Receiver<Cmd>) -> End {
        let dt = self.run.resolved.cfg.dt;
        let period = Duration::from_secs_f64((dt / self.run.speedup).max(0.0005));
        let mut tick = tokio::time::interval(period);
        tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Burst);
        let mut link_events = self.deps.fleet.events();
        let end = loop {
            tokio::select! {
                scheduled = tick.tick() => {
                    let late = tokio::time::Instant::now().saturating_duration_since(scheduled);
                    // only the summary window is ever read: keep no more
                    if self.lateness.len() >= TICK_WINDOW {
                        self.lateness.remove(0);
                    }
                    self.lateness.push(late.as_secs_f64() * 1000.0);
                    if self.halted() {
                        // STOP ALL: its boats are HOLDing; nothing is sent
                        // and nothing is noticed until the pause is recorded
                        continue;
                    }
                    self.deps.fleet.views(&self.run.sysids, &mut self.views);
                    let began = std::time::Instant::now();
                    let out = self.run.tick(&self.views);
                    self.tell_overrun(began.elapsed(), period);
                    if let Some(end) = self.carry_out(out) {
                        break end;
                    }
                    self.send_status();
                }
                Some(cmd) = cmds.recv() => {
                    let (reply, result) = match cmd {
                        Cmd::Pause(reply) => (reply, self.pause().await),
                        Cmd::Resume(reply) => (reply, self.resume().await),
                        Cmd::Rejoin(sysid, reply) => (reply, self.rejoin(sysid)),
                        Cmd::Settle(sysid, done, reply) => (reply, self.settle(sysid, done)),
                        Cmd::TakeOut(sysid, why, announce, reply) => {
                            let out = self.take_out(sysid, why, announce);
                            self.send_status();
                            let _ = reply.send(out);
                            continue;
                        }
                        Cmd::Abort(reply) => { let _ = reply.send(Ok(())); break End::Aborted; }
                    };
                    // the answer shows the state the command left
                    self.send_status();
                    let _ = reply.send(result);
                }
                ev = link_events.recv() => {
                    if let Ok(e) = ev
                        && let Some((sysid, event)) = MissionEvent::from_link(&e)
                        && self.run.index(sysid).is_some()
                    {
                        // a boat back from a link loss is not re-engaged: if
                        // it is still GUIDED and armed it goes on; if anyone
                        // changed it meanwhile, the tick takes it out
                        self.publish(Some(sysid), event, self.run.t);
                        // … but one back while its mission is stopped is
                        // stopped too: the pause or STOP ALL missed it
                        let stopped = self.run.paused || self.halted();
                        if stopped
                            && matches!(e, crate::link::LinkEvent::Regained { .. })
                            && self.ours().contains(&sysid)
                        {
                            let fleet = self.deps.fleet.clone();
                            let mode = self.parking_mode();
                            tokio::spawn(async move {
                                engage::park(&fleet, &[sysid], mode).await;
                            });
                        }
                    }
                }
            }
        };
        // from here on a command is refused at once ("has ended"), not
        // queued behind the end's LOITERs and fence restores
        drop(cmds);
        self.finish(&end).await;
        end
    }

    /// Sends, logs and stores what a tick produced; how the run ended, if it did.
    fn carry_out(&mut self, out: TickOut) -> Option<End> {
        for (sysid, event) in out.events {
            self.publish(sysid, event, out.t);
        }
        for (sysid, sp) in out.setpoints {
            self.deps.fleet.send_setpoint(sysid, sp);
        }
        // after the targets: a boat holding in GUIDED loiters, and its
        // loiter, not its next target, would take a speed sent before
        for (sysid, v) in out.speeds {
            self.deps.fleet.send_guided_speed(sysid, v);
        }
        if !out.new_cells.is_empty() || !out.firmed.is_empty() || out.history.is_some() {
            let mut log = self.log.write().unwrap_or_else(|p| p.into_inner());
            log.times
                .extend(std::iter::repeat_n(out.t as f32, out.new_cells.len()));
            log.cells.extend(out.new_cells);
            log.confidence.extend(out.new_confidence);
            // a cell made sure is listed again with its first cover time
            for (c, t, k) in out.firmed {
                log.cells.push(c);
                log.times.push(t);
                log.confidence.push(k);
            }
            log.history.extend(out.history);
        }
        for p in out.tracks {
            self.deps.store.queue(Write::Track {
                run_id: self.run_id,
                sysid: p.sysid as i64,
                mission_time: out.t,
                lat: p.at.lat,
                lon: p.at.lon,
                heading_deg: Some(p.heading_deg),
                speed_mps: Some(p.speed_mps),
            });
        }
        if out.snapshot_due {
            self.snapshot(out.t);
        }
        out.end
    }

    /// Queues the run's maps and metrics as of mission time `t`.
    fn snapshot(&mut self, t: f64) {
        self.run.metrics.tick = TickStats::of(&self.lateness, self.run.metrics.tick.ticks);
        let maps = self.run.planner.maps();
        let all: Vec<&Bitset> = (0..maps.map_count()).map(|i| maps.map(i)).collect();
        let swept: Vec<&Bitset> = (0..self.run.sysids.len()).map(|i| maps.swept(i)).collect();
        let cov = self.run.planner.coverage();
        self.deps.store.queue(Write::Snapshot(SnapshotRow {
            run_id: self.run_id,
            created_ms: now_ms(),
            mission_time: t,
            covered: cov.covered_cells as i64,
            active: cov.active_cells as i64,
            maps: encode_maps(&all, &swept, &self.run.cover_time, &self.run.confidence),
            state: serde_json::to_string(&self.run.metrics).unwrap_or_default(),
        }));
    }

    fn send_status(&mut self) {
        let s = self.status_now();
        let _ = self.status.send(s);
    }

    fn status_now(&mut self) -> MissionStatus {
        let (id, run_id) = (self.id, self.run_id);
        status_of(
            id,
            run_id,
            &mut self.run,
            &self.views,
            &self.lateness,
            &self.deps.store,
        )
    }

    /// Puts a released boat back (the manager has engaged it).
    fn rejoin(&mut self, sysid: u8) -> Result<(), MissionError> {
        let Some(i) = self.run.index(sysid) else {
            return Err(MissionError::Conflict(format!(
                "vessel {sysid} is not in mission {}",
                self.id
            )));
        };
        if self.run.rejoin(i) {
            self.publish(Some(sysid), MissionEvent::VesselRejoined {}, self.run.t);
        }
        Ok(())
    }

    /// Takes a boat out of the mission for an operator's command; the
    /// planner re-allocates its work among the rest at the next tick.
    /// Whether it was in the mission until now.
    fn take_out(&mut self, sysid: u8, why: String, announce: bool) -> Result<bool, MissionError> {
        let i = self.index_of(sysid)?;
        if self.run.released[i].is_some() {
            return Ok(false);
        }
        self.run.released[i] = Some(why);
        if announce {
            self.announce_release(i);
        }
        Ok(true)
    }

    /// After a held-back take-out: the release announced (and so stored:
    /// a restart leaves the boat to the operator), or the boat back in.
    fn settle(&mut self, sysid: u8, done: bool) -> Result<(), MissionError> {
        let i = self.index_of(sysid)?;
        if done {
            self.announce_release(i);
        } else {
            self.run.rejoin(i);
        }
        Ok(())
    }

    fn announce_release(&self, i: usize) {
        let Some(why) = self.run.released[i].clone() else {
            return;
        };
        let sysid = self.run.sysids[i];
        let mode = self
            .deps
            .fleet
            .view(sysid)
            .and_then(|v| rover::name(v.mode));
        let event = MissionEvent::VesselReleased {
            reason: why,
            mode: mode.map(str::to_string),
        };
        self.publish(Some(sysid), event, self.run.t);
    }

    fn index_of(&self, sysid: u8) -> Result<usize, MissionError> {
        self.run.index(sysid).ok_or_else(|| {
            MissionError::Conflict(format!("vessel {sysid} is not in mission {}", self.id))
        })
    }

    /// The boats still in the mission (a boat someone else has is theirs).
    fn ours(&self) -> Vec<u8> {
        self.run
            .sysids
            .iter()
            .zip(&self.run.released)
            .filter(|(_, r)| r.is_none())
            .map(|(&s, _)| s)
            .collect()
    }

    fn halted(&self) -> bool {
        self.halt.load(Ordering::SeqCst)
    }

    /// LOITER for every boat still in the mission (HOLD after a STOP ALL:
    /// what the operator asked for stays).
    /// Returns the boats it could not reach, with the mode they are owed.
    async fn loiter_ours(&self) -> Vec<(u8, u32)> {
        let mode = self.parking_mode();
        let action = rover::name(mode).unwrap_or("LOITER");
        let mut missed = Vec::new();
        for (s, e) in engage::park(&self.deps.fleet, &self.ours(), mode).await {
            let error = MissionEvent::Error {
                action: action.into(),
                error: e.to_string(),
            };
            self.publish(Some(s), error, self.run.t);
            missed.push((s, mode));
        }
        missed
    }

    /// Where a boat of this mission stops: HOLD after STOP ALL, else LOITER.
    fn parking_mode(&self) -> u32 {
        if self.halted() {
            rover::HOLD
        } else {
            rover::LOITER
        }
    }

    fn state(&self) -> MissionState {
        if self.run.paused {
            MissionState::Paused
        } else {
            MissionState::Running
        }
    }

    async fn pause(&mut self) -> Result<(), MissionError> {
        let to = self
            .state()
            .apply(Lifecycle::Pause)
            .map_err(|c| MissionError::Conflict(c.message(self.id)))?;
        self.run.paused = true;
        // a boat it misses is stopped when it is heard again (run's events)
        self.loiter_ours().await;
        self.record(MissionState::Running, to, MissionEvent::Paused {})
            .await
    }

    async fn resume(&mut self) -> Result<(), MissionError> {
        if !self.run.paused && self.halted() {
            // halted by STOP ALL, its pause not recorded yet: record it
            self.pause().await?;
        }
        if !self.run.paused {
            return Err(MissionError::Conflict(format!(
                "mission {} is running, not paused",
                self.id
            )));
        }
        // boats an operator took out stay out: a resume engages only the rest
        let present: Vec<u8> = self
            .ours()
            .into_iter()
            .filter(|&s| {
                self.deps
                    .fleet
                    .view(s)
                    .is_some_and(|v| v.link == LinkStatus::Ok)
            })
            .collect();
        engage::engage(&self.deps.fleet, &present, false, None).await?;
        self.halt.store(false, Ordering::SeqCst);
        self.run.paused = false;
        let resumed = MissionEvent::Resumed {
            from_snapshot_at: None,
        };
        self.record(MissionState::Paused, MissionState::Running, resumed)
            .await
    }

    /// Stores a state change of the mission and its run, and its event.
    async fn record(
        &self,
        from: MissionState,
        to: MissionState,
        event: MissionEvent,
    ) -> Result<(), MissionError> {
        let store = &self.deps.store;
        store.transition(self.id, &[from], to, None).await?;
        store.set_run_state(self.run_id, to).await?;
        self.publish(None, event, self.run.t);
        tracing::info!(mission = self.id, from = %from, to = %to, "mission state");
        Ok(())
    }

    fn report(&self, state: MissionState) -> RunReport {
        let run = &self.run;
        let cov = run.planner.coverage();
        let cfg = &run.resolved.cfg;
        let n = run.sysids.len();
        let swept: usize = (0..n).map(|i| run.planner.vessel(i).swept_cells).sum();
        let m = &run.metrics;
        RunReport {
            mission_id: self.id,
            run_id: self.run_id,
            state,
            method: run.resolved.spec.method,
            vessels: run.sysids.clone(),
            mission_time_s: run.t,
            completed: state == MissionState::Completed,
            coverage_final: cov.of_final,
            coverage_current: cov.current,
            covered_cells: cov.covered_cells,
            final_cells: cov.final_cells,
            area_m2: cov.final_cells as f64 * cfg.cell * cfg.cell,
            t99: m.milestones.t99,
            milestones: m.milestones,
            path_length_m: run
                .sysids
                .iter()
                .zip(&m.path_m)
                .map(|(s, p)| (s.to_string(), *p))
                .collect(),
            path_length_total_m: m.path_m.iter().sum(),
            overlap: overlap(swept, cov.covered_cells),
            min_separation_m: m.min_separation,
            min_separation_after_5s_m: m.min_separation_after_5s,
            opening_s: m.opening.at_s,
            min_separation_after_opening_m: m.opening.min_after,
            reselections: (0..n).map(|i| run.planner.vessel(i).reselections).sum(),
            lower_bound_s: lower_bound(
                cfg,
                cov.final_cells,
                m.seen_at_start.unwrap_or(0),
                n.max(1),
            ),
            growth_end_s: run.planner.area().growth_end(),
            tick: m.tick.clone(),
            coverage_k: cfg.coverage_k,
            plan_accuracy_m: cfg.plan_accuracy_m,
            unclaimable_m2: run
                .planner
                .area()
                .water_map()
                .map_or(0.0, |w| w.unreachable_m2()),
            accuracy_m: run
                .sysids
                .iter()
                .zip(&m.accuracy_m)
                .map(|(s, a)| (s.to_string(), *a))
                .collect(),
            low_confidence_cells: run
                .confidence
                .iter()
                .filter(|c| **c < super::tick::LOW_CONFIDENCE)
                .count(),
            path_length_uncertainty_m: m
                .path_m
                .iter()
                .zip(&m.odometer_m)
                .map(|(p, o)| (p - o).abs())
                .sum(),
            separation_uncertainty_m: 2.0
                * std::f64::consts::SQRT_2
                * m.accuracy_m.iter().copied().fold(0.0, f64::max),
        }
    }
}

/// The status of a run now (its tick figures brought up to date).
fn status_of(
    id: i64,
    run_id: i64,
    run: &mut RunState,
    views: &[Option<VehicleView>],
    lateness: &[f64],
    store: &Store,
) -> MissionStatus {
    run.metrics.tick = TickStats::of(lateness, run.metrics.tick.ticks);
    let frame = run.resolved.frame;
    let vessels = run
        .sysids
        .iter()
        .enumerate()
        .map(|(i, &s)| {
            let info = run.planner.vessel(i);
            let v = views[i];
            VesselStatus {
                sysid: s,
                present: run.positions[i].is_some(),
                in_guided: v.is_some_and(|v| v.mode == rover::GUIDED),
                position: v.and_then(|v| v.position),
                target: info.target.map(|t| frame.to_global(t[0], t[1])),
                holding: info.holding,
                safety_interventions: info.safety_interventions,
                released: run.released[i].clone(),
            }
        })
        .collect();
    let health = store.health();
    MissionStatus {
        id,
        run_id,
        state: if run.paused {
            MissionState::Paused
        } else {
            MissionState::Running
        },
        method: run.resolved.spec.method,
        safety: run.planner.safety(),
        mission_time: run.t,
        coverage: run.planner.coverage(),
        milestones: run.metrics.milestones,
        vessels,
        tick: run.metrics.tick.clone(),
        store_ok: health.ok,
        error: health.last_error,
        area_now_m: run.planner.area().current_outline(),
    }
}

#[path = "control_end.rs"]
mod ending;
