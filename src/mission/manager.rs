//! The mission manager: starts, pauses, resumes, aborts and recovers
//! missions, and owns the lifetimes of their control loops (a registry of
//! the active ones; a loop that ends is removed by the task that ran it,
//! the loop itself knows nothing of the registry).

use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};

use tokio::sync::{mpsc, oneshot};
use tokio::task::JoinHandle;
use tracing::Instrument;

use super::MissionError;
use super::control::{Cmd, Control, Deps};
use super::engage::{self, StartOptions};
use super::events::{EventBus, MissionEvent, Outcome, Published};
use super::fence;
use super::fleet::Fleet;
use super::lease::{Claim, Leases};
use super::live::{Live, LiveLog, LiveMeta, MissionStatus};
use super::spec::{MissionSpec, Resolved};
use super::tick::{Restored, RunState};
use crate::link::rover;
use crate::planner::{FastMaps, Planner};
use crate::store::{MissionRow, Store, now_ms};
use crate::vocab::{Lifecycle, MissionState};

/// A restart's task that parks an interrupted mission's boats as they are
/// heard, and those boats.
type Recovering = (JoinHandle<()>, Vec<u8>);

struct Handle {
    live: Live,
    cmd: mpsc::Sender<Cmd>,
    sysids: Vec<u8>,
    /// Where its boats may go.
    resolved: Arc<Resolved>,
    task: Option<JoinHandle<()>>,
    run_id: i64,
    /// Set by STOP ALL: the loop sends nothing until it is paused and
    /// resumed (read by the loop every tick, never waited for).
    halt: Arc<AtomicBool>,
}

type Registry = Arc<Mutex<HashMap<i64, Handle>>>;

/// Starts, steers and watches missions.
#[derive(Clone)]
pub struct Missions {
    inner: Arc<Inner>,
}

struct Inner {
    deps: Deps,
    speedup: f64,
    /// Where the control loops run.
    rt: tokio::runtime::Handle,
    /// Where each run's `.tlog` goes.
    tlog_dir: Option<std::path::PathBuf>,
    /// Per interrupted mission, the task that parks its boats as they
    /// are heard, and those boats.
    recovering: Mutex<HashMap<i64, Recovering>>,
    active: Registry,
    /// Which mission owns which boat, and which mission is being changed.
    leases: Arc<Leases>,
    /// Counts STOP ALLs and RTL alls: a start or resume that began before
    /// one does not drive its boats after it.
    stop_epoch: Arc<AtomicU64>,
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

/// Parses a stored spec.
pub fn spec_of(row_spec: &str) -> Result<MissionSpec, MissionError> {
    serde_json::from_str(row_spec).map_err(|e| MissionError::Internal(format!("stored spec: {e}")))
}

impl Missions {
    /// A manager whose control loops run on `rt` (the server gives them a
    /// runtime of their own, so that no request can delay a tick), writing
    /// a `.tlog` of each run into `tlog_dir`.
    pub fn on(
        fleet: Fleet,
        store: Store,
        speedup: f64,
        rt: tokio::runtime::Handle,
        tlog_dir: Option<std::path::PathBuf>,
    ) -> Self {
        let bus = EventBus::new(store.clone());
        Missions {
            inner: Arc::new(Inner {
                deps: Deps { fleet, store, bus },
                speedup,
                rt,
                tlog_dir,
                recovering: Mutex::new(HashMap::new()),
                active: Arc::new(Mutex::new(HashMap::new())),
                leases: Arc::new(Leases::default()),
                stop_epoch: Arc::new(AtomicU64::new(0)),
            }),
        }
    }

    pub(super) fn store(&self) -> &Store {
        &self.inner.deps.store
    }

    pub(super) fn fleet(&self) -> &Fleet {
        &self.inner.deps.fleet
    }

    /// The event bus every mission event goes through.
    pub fn bus(&self) -> &EventBus {
        &self.inner.deps.bus
    }

    /// Simulated seconds per wall second of the mission clocks.
    pub fn speedup(&self) -> f64 {
        self.inner.speedup
    }

    /// Every active mission as viewers see it.
    pub fn live(&self) -> Vec<Live> {
        lock(&self.inner.active)
            .values()
            .map(|h| h.live.clone())
            .collect()
    }

    /// Live status of a running or paused mission.
    pub fn status(&self, id: i64) -> Option<MissionStatus> {
        lock(&self.inner.active)
            .get(&id)
            .map(|h| h.live.status.borrow().clone())
    }

    pub fn is_active(&self, id: i64) -> bool {
        lock(&self.inner.active).contains_key(&id)
    }

    /// What a viewer needs to build an active mission's coverage off the
    /// loop: its mission time now and its shared log.
    pub fn live_of(&self, id: i64) -> Option<(f64, Arc<std::sync::RwLock<LiveLog>>)> {
        lock(&self.inner.active)
            .get(&id)
            .map(|h| (h.live.status.borrow().mission_time, h.live.log.clone()))
    }

    /// Why boat `sysid` may not be sent to `p`: it is in an active mission
    /// whose water `p` is not on (land, an island, a keep-out zone, or
    /// nearer their edge than the mission's shore margin). `None`: no
    /// mission of its says so.
    pub fn water_refusal(&self, sysid: u8, p: crate::geo::LatLon) -> Option<String> {
        let active = lock(&self.inner.active);
        let (id, h) = active.iter().find(|(_, h)| h.sysids.contains(&sysid))?;
        let w = h.resolved.water.as_ref()?;
        let (e, n) = h.resolved.frame.to_local(p);
        let q = crate::planner::Vec2::new(e, n);
        let margin = h.resolved.navigable_margin();
        if !w.contains(q) {
            return Some(format!(
                "({}, {}) is not on the water of mission {id} (land, an island or a keep-out zone, {:.1} m off it)",
                p.lat,
                p.lon,
                w.distance(q)
            ));
        }
        let edge = (w.nearest_edge(q) - q).norm();
        (edge < margin).then(|| {
            format!(
                "({}, {}) is {edge:.1} m from the shore or a keep-out zone of mission {id}; its boats keep {margin:.1} m",
                p.lat, p.lon
            )
        })
    }

    /// Boats in any mission's lease (active, or starting).
    fn claimed(&self) -> Vec<u8> {
        self.inner.leases.leased()
    }

    /// The leases of the boats and the missions being changed.
    pub fn leases(&self) -> &Arc<Leases> {
        &self.inner.leases
    }

    /// Every active mission and the boats its loop drives (for the
    /// invariant checks of the simulation tests).
    #[cfg(test)]
    pub(super) fn active_boats(&self) -> Vec<(i64, Vec<u8>)> {
        lock(&self.inner.active)
            .iter()
            .map(|(&id, h)| (id, h.sysids.clone()))
            .collect()
    }

    /// How many STOP ALLs there have been.
    pub(super) fn stop_epoch(&self) -> u64 {
        self.inner.stop_epoch.load(Ordering::SeqCst)
    }

    /// Keeps the LOITER-on-hearing task of an interrupted mission until a
    /// resume or an abort ends it.
    pub(super) fn track_recovery(&self, id: i64, task: JoinHandle<()>, boats: Vec<u8>) {
        if let Some((old, _)) = lock(&self.inner.recovering).insert(id, (task, boats)) {
            old.abort();
        }
    }

    /// Ends the LOITER-on-hearing task of an interrupted mission.
    fn stop_recovering(&self, id: i64) {
        if let Some((t, _)) = lock(&self.inner.recovering).remove(&id) {
            t.abort();
        }
    }

    pub(super) async fn row(&self, id: i64) -> Result<MissionRow, MissionError> {
        self.store()
            .mission(id)
            .await?
            .ok_or(MissionError::NotFound(id))
    }

    /// Takes a lifecycle action on a mission.
    pub async fn act(
        &self,
        id: i64,
        action: Lifecycle,
        opts: StartOptions,
    ) -> Result<(), MissionError> {
        match action {
            Lifecycle::Start => self.start(id, opts).await,
            Lifecycle::Pause => self.pause(id).await,
            Lifecycle::Resume => self.resume(id).await,
            Lifecycle::Abort => self.abort(id).await,
        }
    }

    /// Runs a mission's control loop over the boats its `claim` holds
    /// (kept until the loop has ended and put them back). A STOP ALL since
    /// `epoch` (when the start or resume began) starts it halted and paused.
    #[allow(clippy::too_many_arguments)]
    pub(super) fn spawn_loop(
        &self,
        id: i64,
        run_id: i64,
        resolved: Resolved,
        planner: Planner<FastMaps>,
        sysids: Vec<u8>,
        from: Restored,
        claim: Claim,
        epoch: u64,
    ) {
        let geom = planner.area().geom;
        let meta = LiveMeta::of(id, &resolved, geom).planned_on(planner.area());
        let shared = Arc::new(resolved.clone());
        let log = match &from.cover_time {
            Some(ct) => LiveLog::from_cover_times(ct, from.confidence.as_deref()),
            None => LiveLog::default(),
        };
        let log = Arc::new(std::sync::RwLock::new(log));
        let run = RunState::new(resolved, planner, sysids.clone(), self.inner.speedup, from);
        let deps = self.inner.deps.clone();
        if let Some(dir) = &self.inner.tlog_dir {
            // a new file for every start and resume: nothing is overwritten
            let path = dir.join(format!("mission-{id}-run-{run_id}-{}.tlog", now_ms()));
            match deps.fleet.open_run_log(id, &path, &sysids) {
                Ok(()) => {
                    let tlog = MissionEvent::Tlog {
                        path: path.display().to_string(),
                    };
                    let at = Some(run.t);
                    deps.bus
                        .publish(Published::mission(id, tlog).in_run(run_id, at));
                }
                Err(e) => tracing::warn!(mission = id, error = %e, "could not open the run's tlog"),
            }
        }
        let halt = Arc::new(AtomicBool::new(false));
        let (control, status) =
            Control::new(id, run_id, run, deps.clone(), log.clone(), halt.clone());
        let (cmd_tx, cmd_rx) = mpsc::channel(16);
        let live = Live { meta, status, log };
        let handle = Handle {
            live,
            cmd: cmd_tx.clone(),
            sysids,
            resolved: shared,
            task: None,
            run_id,
            halt: halt.clone(),
        };
        {
            // under the registry's lock, as STOP ALL halts every loop in it
            let mut active = lock(&self.inner.active);
            if self.stop_epoch() != epoch {
                halt.store(true, Ordering::SeqCst);
                let (tx, _) = oneshot::channel();
                let _ = cmd_tx.try_send(Cmd::Pause(tx));
                tracing::warn!(mission = id, "STOP ALL while it started: it begins paused");
            }
            active.insert(id, handle);
        }
        claim.keep();
        let registry = self.inner.active.clone();
        let leases = self.inner.leases.clone();
        let span = tracing::info_span!("mission", id, run = run_id);
        let task = self.inner.rt.spawn(
            async move {
                control.run(cmd_rx).await;
                lock(&registry).remove(&id);
                // the run has put its boats back: they are free now
                leases.release(id);
                deps.fleet.close_run_log(id);
            }
            .instrument(span),
        );
        if let Some(h) = lock(&self.inner.active).get_mut(&id) {
            h.task = Some(task);
        }
    }

    /// Server shutdown: every active mission's loop stops, its boats LOITER,
    /// and it is kept as interrupted (resumable from its last snapshot).
    pub async fn shutdown(&self) {
        let handles: Vec<(i64, Handle)> = lock(&self.inner.active).drain().collect();
        let store = self.store();
        for (id, h) in handles {
            if let Some(t) = h.task {
                t.abort();
            }
            self.fleet().close_run_log(id);
            engage::loiter(self.fleet(), &h.sysids).await;
            self.inner.leases.release(id);
            let from = [MissionState::Running, MissionState::Paused];
            let why = Some("the server was stopped");
            let _ = store
                .transition(id, &from, MissionState::Interrupted, why)
                .await;
            let _ = store
                .set_run_state(h.run_id, MissionState::Interrupted)
                .await;
            let reason = "server stopped".to_string();
            let event = MissionEvent::Interrupted { reason };
            self.bus()
                .publish(Published::mission(id, event).in_run(h.run_id, None));
            tracing::info!(mission = id, "mission interrupted by the shutdown");
        }
        let _ = store.flush().await;
    }

    /// Stops every loop at once without touching boats or states, as a
    /// crash would (tests use it to rehearse a crash).
    pub fn kill(&self) {
        for (id, h) in lock(&self.inner.active).drain() {
            if let Some(t) = h.task {
                t.abort();
            }
            self.inner.leases.release(id);
        }
        for (_, (t, _)) in lock(&self.inner.recovering).drain() {
            t.abort();
        }
    }

    async fn command<T>(
        &self,
        id: i64,
        make: impl FnOnce(oneshot::Sender<Result<T, MissionError>>) -> Cmd,
    ) -> Result<T, MissionError> {
        let cmd = lock(&self.inner.active).get(&id).map(|h| h.cmd.clone());
        let Some(cmd) = cmd else {
            let row = self.row(id).await?;
            return Err(MissionError::Conflict(format!(
                "mission {id} is {}, not running",
                row.state
            )));
        };
        let (tx, rx) = oneshot::channel();
        let ended = || MissionError::Conflict(format!("mission {id} has ended"));
        cmd.send(make(tx)).await.map_err(|_| ended())?;
        rx.await.map_err(|_| ended())?
    }

    pub async fn pause(&self, id: i64) -> Result<(), MissionError> {
        self.command(id, Cmd::Pause).await
    }

    pub async fn abort(&self, id: i64) -> Result<(), MissionError> {
        if !self.is_active(id) {
            // an interrupted mission can be aborted without its loop
            let _busy = self.inner.leases.begin(id, "being aborted")?;
            let row = self.row(id).await?;
            // interrupted, or still stored as running or paused with no
            // loop: a restart's mark that waits for a full disk
            let unlooped = [
                MissionState::Interrupted,
                MissionState::Running,
                MissionState::Paused,
            ];
            if unlooped.contains(&row.state) {
                // its recovery goes on: a boat not yet heard is LOITERed
                // when it is (unless a mission has leased it by then)
                let store = self.store();
                store
                    .transition(id, &unlooped, MissionState::Aborted, None)
                    .await?;
                if let Some(run) = store.latest_run(id).await? {
                    store.end_run(run.id, MissionState::Aborted, "{}").await?;
                    let kept = fence::from_json(run.fences.as_deref());
                    let failed = fence::restore(self.fleet(), &kept).await;
                    let bus = self.bus();
                    let boats: Vec<u8> = kept.iter().map(|k| k.sysid).collect();
                    let run = Some(run.id);
                    // what the store does not take now, the keeper tries again
                    let _ = super::promises::settle(store, bus, id, run, "fence", &boats, &failed)
                        .await;
                }
                let event = MissionEvent::Aborted(Outcome::default());
                self.bus().publish(Published::mission(id, event));
                return Ok(());
            }
        }
        self.command(id, Cmd::Abort).await
    }

    /// Resumes a paused mission, or an interrupted one from its last snapshot.
    #[tracing::instrument(name = "resume", skip(self), fields(mission = id))]
    pub async fn resume(&self, id: i64) -> Result<(), MissionError> {
        if self.is_active(id) {
            return self.command(id, Cmd::Resume).await;
        }
        let _busy = self.inner.leases.begin(id, "resuming")?;
        let epoch = self.stop_epoch();
        let row = self.row(id).await?;
        if row.state != MissionState::Interrupted {
            let c = row.state.apply(Lifecycle::Resume).err();
            let msg = c.map_or_else(
                || format!("mission {id} is {}, not paused or interrupted", row.state),
                |c| c.message(id),
            );
            return Err(MissionError::Conflict(msg));
        }
        let store = self.store();
        let run = store
            .latest_run(id)
            .await?
            .ok_or_else(|| MissionError::Internal(format!("mission {id} has no run")))?;
        let spec = spec_of(&row.spec)?;
        let mut resolved = spec.resolve_off_thread().await?;
        let sysids: Vec<u8> = serde_json::from_str(&run.vessels)
            .map_err(|e| MissionError::Internal(e.to_string()))?;
        resolved.check_tick(sysids.len(), self.inner.speedup)?;
        // its boats, all of them (taken-out ones stay its own), before any
        // command: a boat another mission has now refuses the resume
        let claim = self.inner.leases.claim(id, &sysids)?;
        self.stop_recovering(id);
        let snapshot = store.latest_snapshot(run.id).await?;
        // the swath the run was planned with (its maps were built for it:
        // another accuracy can make another layout), else the boats' now
        let area = match snapshot
            .as_ref()
            .and_then(|s| super::snapshot::planned_accuracy(&s.state))
        {
            Some(a) => {
                resolved.cfg.plan_accuracy_m = a;
                resolved.area()
            }
            None => engage::plan_for_accuracy(&mut resolved, self.fleet(), &sysids)?,
        };
        let (planner, mut from) =
            super::snapshot::restored(&resolved, area, sysids.len(), snapshot)?;
        let (present, released) = self.found_on_resume(run.id, &sysids).await?;
        if present.is_empty() {
            return Err(MissionError::Conflict(
                "none of the mission's boats is connected (and ours)".into(),
            ));
        }
        let fleet = self.fleet();
        let before = engage::states(fleet, &present);
        if self.stop_epoch() != epoch {
            return Err(super::start::stopped());
        }
        engage::engage(fleet, &present, false, None).await?;
        match store.resume_run(id, run.id).await {
            Ok(true) => {}
            failed => {
                engage::restore(fleet, &before).await;
                return Err(match failed {
                    Err(e) => e.into(),
                    _ => MissionError::Conflict(format!("mission {id} changed state meanwhile")),
                });
            }
        }
        self.announce_resume(id, run.id, from.t, &released, &sysids);
        from.released = released;
        from.fences = fence::from_json(run.fences.as_deref());
        self.spawn_loop(id, run.id, resolved, planner, sysids, from, claim, epoch);
        tracing::info!(mission = id, run = run.id, "mission resumed");
        Ok(())
    }

    /// The events of a resume from a snapshot taken at `t`: resumed, and
    /// each boat that stays out, why.
    fn announce_resume(
        &self,
        id: i64,
        run: i64,
        t: f64,
        released: &[Option<String>],
        sysids: &[u8],
    ) {
        let resumed = MissionEvent::Resumed {
            from_snapshot_at: Some(t),
        };
        self.bus()
            .publish(Published::mission(id, resumed).in_run(run, None));
        for (i, r) in released.iter().enumerate() {
            if let Some(why) = r {
                let event = MissionEvent::VesselReleased {
                    reason: why.clone(),
                    mode: None,
                };
                let p = Published::mission(id, event).in_run(run, None);
                self.bus().publish(p.boat(Some(sysids[i])));
            }
        }
    }

    /// The boats of a resumed mission heard again: one in LOITER (which we
    /// set at the restart) or GUIDED is engaged; one found in another mode
    /// was taken over meanwhile, and one the run's events say an operator
    /// took out (a go-to, HOLD) is still out: each stays out until an
    /// operator rejoins it.
    async fn found_on_resume(
        &self,
        run_id: i64,
        sysids: &[u8],
    ) -> Result<(Vec<u8>, Vec<Option<String>>), MissionError> {
        self.store().flush().await?;
        let out = self.store().out_of_run(run_id).await?;
        let mut released = vec![None; sysids.len()];
        let mut present = Vec::new();
        for (i, &s) in sysids.iter().enumerate() {
            if let Some((_, why)) = out.iter().find(|(o, _)| *o == s) {
                released[i] = Some(why.clone());
                continue;
            }
            let Some(v) = self.fleet().view(s).filter(|v| v.link_ok()) else {
                continue;
            };
            if v.mode == rover::LOITER || v.mode == rover::GUIDED {
                present.push(s);
            } else {
                released[i] = Some(format!(
                    "found in {} when the mission was resumed: someone else has it",
                    v.mode_label()
                ));
            }
        }
        Ok((present, released))
    }
}

#[path = "manager_operator.rs"]
mod operator;
pub use operator::{FleetStop, STOP_CONFIRM_S};

#[cfg(test)]
#[path = "manager_tests.rs"]
mod tests;
