//! The control loop of a running mission, and the manager that starts,
//! pauses, resumes and aborts missions.
//!
//! Every dt (0.1 s of mission time; dt/speed-up of wall time) the loop takes
//! a snapshot of the fleet from the link, converts it to the local frame,
//! steps the planner and sends each boat its guidance in GUIDED. It records
//! tracks (1 Hz), coverage snapshots (every few seconds and at the end) and
//! events, and publishes its status.

use std::collections::HashMap;
use std::io::{Read, Write as _};
use std::sync::{Arc, Mutex, RwLock};
use std::time::{Duration, Instant};

use serde::{Deserialize, Serialize};
use serde_json::json;
use thiserror::Error;
use tokio::sync::{mpsc, oneshot, watch};

use super::spec::{FleetSpec, GuidanceStyle, MissionSpec, Resolved};
use crate::geo::{LatLon, compass_to_enu, enu_to_compass};
use crate::link::{Link, LinkEvent, LinkStatus, Setpoint, VehicleState, rover};
use crate::planner::grid::{Area, Bitset, GridGeom};
use crate::planner::{Coverage, FastMaps, Guidance, Observation, Planner, Vec2};
use crate::store::{SnapshotRow, Store, StoreError, Write, now_ms};

/// Mission time between coverage snapshots, s.
pub const SNAPSHOT_INTERVAL_S: f64 = 2.0;
/// Mission time between track points, s.
pub const TRACK_INTERVAL_S: f64 = 1.0;
/// A mission with no boat left for this long (mission time) fails, s.
pub const NO_BOAT_GRACE_S: f64 = 30.0;
/// Ticks over which lateness is summarised (30 s at 10 Hz).
pub const TICK_WINDOW: usize = 300;
/// Look-ahead of position setpoints along the desired velocity, s.
pub const LOOKAHEAD_S: f64 = 3.0;

/// Mission lifecycle states as stored.
pub mod state {
    pub const DRAFT: &str = "draft";
    pub const RUNNING: &str = "running";
    pub const PAUSED: &str = "paused";
    /// Running or paused when the server stopped; waits for an operator's resume.
    pub const INTERRUPTED: &str = "interrupted";
    pub const COMPLETED: &str = "completed";
    pub const ABORTED: &str = "aborted";
    pub const FAILED: &str = "failed";
}

#[derive(Debug, Error)]
pub enum MissionError {
    #[error("mission {0} not found")]
    NotFound(i64),
    /// The request conflicts with the mission's state (HTTP 409).
    #[error("{0}")]
    Conflict(String),
    /// A boat refused or did not answer (HTTP 409 with the reason).
    #[error("{0}")]
    Vessel(String),
    #[error("{0}")]
    Invalid(#[from] super::spec::SpecError),
    #[error(transparent)]
    Store(#[from] StoreError),
    #[error("{0}")]
    Internal(String),
}

/// Tick lateness of the control loop.
/// Tick lateness over the last [`TICK_WINDOW`] ticks.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct TickStats {
    pub ticks: u64,
    pub late_p50_ms: f64,
    pub late_p99_ms: f64,
    pub late_max_ms: f64,
}

/// One boat as the mission sees it.
#[derive(Clone, Debug, Serialize)]
pub struct VesselStatus {
    pub sysid: u8,
    pub present: bool,
    pub in_guided: bool,
    pub position: Option<LatLon>,
    pub target: Option<LatLon>,
    pub holding: bool,
    /// Ticks on which the safety filter changed this boat's command.
    pub safety_interventions: u64,
    /// Out of the mission, and why (someone else changed its mode or
    /// disarmed it): no setpoint is sent to it until an operator rejoins it.
    pub released: Option<String>,
}

/// What a running mission publishes every tick.
#[derive(Clone, Debug, Serialize)]
pub struct MissionStatus {
    pub id: i64,
    pub run_id: i64,
    pub state: String,
    pub method: String,
    /// Whether the safety filter runs on the guidance.
    pub safety: bool,
    pub mission_time: f64,
    pub coverage: Coverage,
    pub milestones: [Option<f64>; 6],
    pub vessels: Vec<VesselStatus>,
    pub tick: TickStats,
    pub store_ok: bool,
    pub error: Option<String>,
    /// Bounding box of the current (active) area, local m: [x0, y0, x1, y1].
    pub area_now_m: [f64; 4],
}

/// Metrics of a run so far (kept in snapshots so a restart continues them).
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct RunMetrics {
    pub milestones: [Option<f64>; 6],
    pub path_m: Vec<f64>,
    pub min_separation: Option<f64>,
    pub min_separation_after_5s: Option<f64>,
    pub seen_at_start: Option<usize>,
    pub tick: TickStats,
}

const PCTS: [f64; 6] = [0.30, 0.45, 0.60, 0.75, 0.90, 0.99];

impl RunMetrics {
    fn observe(
        &mut self,
        t: f64,
        cov: &Coverage,
        complete: bool,
        positions: &[Option<(f64, f64)>],
    ) {
        if self.seen_at_start.is_none() {
            self.seen_at_start = Some(cov.covered_cells);
        }
        for (k, p) in PCTS.iter().enumerate().take(5) {
            if self.milestones[k].is_none() && cov.current >= *p {
                self.milestones[k] = Some(t);
            }
        }
        if complete && self.milestones[5].is_none() {
            self.milestones[5] = Some(t);
        }
        for i in 0..positions.len() {
            for j in i + 1..positions.len() {
                if let (Some(a), Some(b)) = (positions[i], positions[j]) {
                    let d = (a.0 - b.0).hypot(a.1 - b.1);
                    self.min_separation = Some(self.min_separation.map_or(d, |m| m.min(d)));
                    if t >= 5.0 {
                        self.min_separation_after_5s =
                            Some(self.min_separation_after_5s.map_or(d, |m| m.min(d)));
                    }
                }
            }
        }
    }
}

/// Commands to a running mission's loop.
enum Cmd {
    Pause(oneshot::Sender<Result<(), MissionError>>),
    Resume(oneshot::Sender<Result<(), MissionError>>),
    Abort(oneshot::Sender<Result<(), MissionError>>),
    /// An operator put this boat back in the mission (it was engaged).
    Rejoin(u8, oneshot::Sender<Result<(), MissionError>>),
}

/// The coverage of a mission for images and bitmaps.
#[derive(Clone, Debug)]
pub struct CoverageView {
    pub geom: GridGeom,
    pub active: Bitset,
    /// Mission time each cell was first covered (NaN: not covered).
    pub cover_time: Vec<f32>,
    pub mission_time: f64,
}

/// What a running mission shares with live viewers: every covered cell in
/// the order it was covered (viewers keep an offset and take what is new),
/// and coverage against time at 1 Hz of mission time.
#[derive(Debug, Default)]
pub struct LiveLog {
    pub cells: Vec<u32>,
    pub times: Vec<f32>,
    /// [mission time s, covered % of the final area, covered % of the current area]
    pub history: Vec<[f64; 3]>,
}

/// The fixed facts of a running mission a viewer needs once.
#[derive(Clone, Debug, Serialize)]
pub struct LiveMeta {
    pub id: i64,
    pub name: String,
    pub origin: LatLon,
    pub nx: usize,
    pub ny: usize,
    pub cell_m: f64,
    pub x0_m: f64,
    pub y0_m: f64,
    /// Final area outline, [lon, lat] ring.
    pub outline: Vec<[f64; 2]>,
    pub d_c_m: f64,
    pub d_s_m: f64,
    pub method: String,
    /// The safety filter runs on this mission's guidance.
    pub safety: bool,
    pub completion: f64,
}

struct Handle {
    log: Arc<RwLock<LiveLog>>,
    meta: LiveMeta,
    cmd: mpsc::Sender<Cmd>,
    status: watch::Receiver<MissionStatus>,
    sysids: Vec<u8>,
    task: Option<tokio::task::JoinHandle<()>>,
    run_id: i64,
}

/// Starts, steers and watches missions.
#[derive(Clone)]
pub struct Missions {
    inner: Arc<Inner>,
}

struct Inner {
    link: Link,
    store: Store,
    speedup: f64,
    /// Where the control loops run.
    rt: tokio::runtime::Handle,
    /// Where each run's `.tlog` goes.
    tlog_dir: Option<std::path::PathBuf>,
    /// Per interrupted mission, the task that LOITERs its boats as they are
    /// heard after a restart.
    recovering: Mutex<HashMap<i64, tokio::task::JoinHandle<()>>>,
    active: Mutex<HashMap<i64, Handle>>,
    events: tokio::sync::broadcast::Sender<serde_json::Value>,
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

/// Parses a stored spec.
pub fn spec_of(row_spec: &str) -> Result<MissionSpec, MissionError> {
    serde_json::from_str(row_spec).map_err(|e| MissionError::Internal(format!("stored spec: {e}")))
}

impl Missions {
    pub fn new(link: Link, store: Store, speedup: f64) -> Self {
        Self::on(
            link,
            store,
            speedup,
            tokio::runtime::Handle::current(),
            None,
        )
    }

    /// A manager whose control loops run on `rt` (the server gives them a
    /// runtime of their own, so that no request can delay a tick), writing
    /// a `.tlog` of each run into `tlog_dir`.
    pub fn on(
        link: Link,
        store: Store,
        speedup: f64,
        rt: tokio::runtime::Handle,
        tlog_dir: Option<std::path::PathBuf>,
    ) -> Self {
        Missions {
            inner: Arc::new(Inner {
                link,
                store,
                speedup,
                rt,
                tlog_dir,
                recovering: Mutex::new(HashMap::new()),
                active: Mutex::new(HashMap::new()),
                events: tokio::sync::broadcast::channel(256).0,
            }),
        }
    }

    /// After a restart: missions that were running or paused become
    /// interrupted (an operator resumes them), and their boats are told to
    /// LOITER as soon as they are heard, so none drives on a stale setpoint.
    pub async fn recover(&self) -> Result<Vec<i64>, MissionError> {
        let store = &self.inner.store;
        self.fail_invalid().await?;
        let mut ids = Vec::new();
        for st in [state::RUNNING, state::PAUSED] {
            for m in store.missions_in(st).await? {
                store
                    .transition(
                        m.id,
                        &[st],
                        state::INTERRUPTED,
                        Some("the server stopped while the mission ran"),
                    )
                    .await?;
                if let Some(run) = store.latest_run(m.id).await? {
                    store.set_run_state(run.id, state::INTERRUPTED).await?;
                    let sysids: Vec<u8> = serde_json::from_str(&run.vessels).unwrap_or_default();
                    let link = self.inner.link.clone();
                    let task = tokio::spawn(async move {
                        let deadline = Instant::now() + Duration::from_secs(120);
                        let mut left = sysids;
                        while !left.is_empty() && Instant::now() < deadline {
                            // every boat heard now, at once
                            let (heard, still): (Vec<u8>, Vec<u8>) = left.iter().partition(|&&s| {
                                link.vehicle(s).is_some_and(|v| v.link == LinkStatus::Ok)
                            });
                            // joined, not spawned: aborting this task (a resume)
                            // must stop every LOITER still being retried
                            futures_util::future::join_all(heard.into_iter().map(|s| {
                                let link = link.clone();
                                async move {
                                    if let Err(e) = link.set_mode(s, rover::LOITER).await {
                                        tracing::warn!(sysid = s, error = %e, "could not LOITER a boat of an interrupted mission");
                                    }
                                }
                            }))
                            .await;
                            left = still;
                            tokio::time::sleep(Duration::from_millis(200)).await;
                        }
                    });
                    // a resume or an abort ends it: it must never LOITER a
                    // boat the resumed mission has just engaged
                    lock(&self.inner.recovering).insert(m.id, task);
                }
                store.queue(Write::Event {
                    mission_id: Some(m.id),
                    run_id: None,
                    mission_time: None,
                    sysid: None,
                    kind: "interrupted".into(),
                    detail: json!({"reason": "server restarted; resume to continue"}),
                });
                ids.push(m.id);
            }
        }
        Ok(ids)
    }

    /// A stored mission that no longer passes validation (written by an
    /// older version, or by hand) is marked failed with the reason, so
    /// neither startup nor a later start or resume trips over it.
    async fn fail_invalid(&self) -> Result<(), MissionError> {
        let store = &self.inner.store;
        for st in [
            state::DRAFT,
            state::RUNNING,
            state::PAUSED,
            state::INTERRUPTED,
        ] {
            for m in store.missions_in(st).await? {
                let Err(e) = spec_of(&m.spec).and_then(|s| s.resolve().map_err(Into::into)) else {
                    continue;
                };
                let why = format!("the stored mission is no longer valid: {e}");
                tracing::error!(mission = m.id, error = %why, "stored mission refused");
                store
                    .transition(m.id, &[st], state::FAILED, Some(&why))
                    .await?;
                if let Some(run) = store.latest_run(m.id).await?
                    && run.ended_ms.is_none()
                {
                    store.end_run(run.id, state::FAILED, "{}").await?;
                }
                self.event(m.id, None, "failed", None, json!({"error": why}))
                    .await;
            }
        }
        Ok(())
    }

    /// Simulated seconds per wall second of the mission clocks.
    pub fn speedup(&self) -> f64 {
        self.inner.speedup
    }

    /// Tells live viewers about a change made outside a loop (created,
    /// edited, deleted drafts).
    pub fn notify(&self, mission_id: i64, kind: &str) {
        let _ = self
            .inner
            .events
            .send(json!({"mission_id": mission_id, "kind": kind}));
    }

    /// Mission events as they happen (JSON objects with mission_id, kind, …).
    pub fn subscribe(&self) -> tokio::sync::broadcast::Receiver<serde_json::Value> {
        self.inner.events.subscribe()
    }

    /// The shared log and the fixed facts of every active mission.
    pub fn live(
        &self,
    ) -> Vec<(
        LiveMeta,
        watch::Receiver<MissionStatus>,
        Arc<RwLock<LiveLog>>,
    )> {
        lock(&self.inner.active)
            .values()
            .map(|h| (h.meta.clone(), h.status.clone(), h.log.clone()))
            .collect()
    }

    /// Live status of a running or paused mission.
    pub fn status(&self, id: i64) -> Option<MissionStatus> {
        lock(&self.inner.active)
            .get(&id)
            .map(|h| h.status.borrow().clone())
    }

    /// Status receivers of every active mission (for live streams).
    pub fn watch_all(&self) -> Vec<watch::Receiver<MissionStatus>> {
        lock(&self.inner.active)
            .values()
            .map(|h| h.status.clone())
            .collect()
    }

    pub fn is_active(&self, id: i64) -> bool {
        lock(&self.inner.active).contains_key(&id)
    }

    /// What a viewer needs to build an active mission's coverage off the
    /// loop: its mission time now and its shared log.
    pub fn live_of(&self, id: i64) -> Option<(f64, Arc<RwLock<LiveLog>>)> {
        lock(&self.inner.active)
            .get(&id)
            .map(|h| (h.status.borrow().mission_time, h.log.clone()))
    }

    async fn event(
        &self,
        mission_id: i64,
        run_id: Option<i64>,
        kind: &str,
        sysid: Option<u8>,
        detail: serde_json::Value,
    ) {
        self.inner.store.queue(Write::Event {
            mission_id: Some(mission_id),
            run_id,
            mission_time: None,
            sysid: sysid.map(i64::from),
            kind: kind.into(),
            detail,
        });
    }

    /// Puts boats in GUIDED and arms them, all at once. Each step gets up
    /// to [`ENGAGE_ROUNDS`] rounds (each round is the link's own bounded
    /// retries), so a lossy link does not fail a start (40 % loss each way:
    /// a round succeeds about one time in three); a clear refusal is final.
    /// A boat that fails is put back as it was found (disarmed if it was,
    /// its old mode); with `partial` the others go on, otherwise they are
    /// put back too and the error names every boat that failed and why.
    /// Returns the boats engaged.
    async fn engage(&self, sysids: &[u8], partial: bool) -> Result<Vec<u8>, MissionError> {
        let link = &self.inner.link;
        let before = self.states(sysids);
        let tasks: Vec<_> = sysids
            .iter()
            .map(|&s| {
                let link = link.clone();
                tokio::spawn(async move {
                    for arm in [false, true] {
                        let mut last = Ok(());
                        for _ in 0..ENGAGE_ROUNDS {
                            last = if arm {
                                link.arm(s, true).await
                            } else {
                                link.set_mode(s, rover::GUIDED).await
                            };
                            match &last {
                                Ok(()) => break,
                                // a clear refusal is final; silence may be loss
                                Err(crate::link::CommandError::Denied { .. })
                                | Err(crate::link::CommandError::UnknownVehicle(_)) => break,
                                Err(_) => tokio::time::sleep(Duration::from_millis(200)).await,
                            }
                        }
                        last?;
                    }
                    Ok::<(), crate::link::CommandError>(())
                })
            })
            .collect();
        let mut failed = Vec::new();
        let mut engaged = Vec::new();
        for (&s, t) in sysids.iter().zip(tasks) {
            match t.await {
                Ok(Ok(())) => engaged.push(s),
                Ok(Err(e)) => failed.push(format!("vessel {s}: {e}")),
                Err(e) => failed.push(format!("vessel {s}: {e}")),
            }
        }
        if failed.is_empty() {
            return Ok(engaged);
        }
        let keep = partial && !engaged.is_empty();
        let restore: Vec<(u8, Option<(u32, bool)>)> = before
            .into_iter()
            .filter(|(s, _)| !keep || !engaged.contains(s))
            .collect();
        self.restore(&restore).await;
        if keep {
            tracing::warn!(failed = %failed.join("; "), ?engaged, "started with the boats that answered");
            return Ok(engaged);
        }
        let hint = if engaged.is_empty() {
            String::new()
        } else {
            format!(
                "; every boat was put back as it was (start with ?partial=true to go with vessels {engaged:?})"
            )
        };
        Err(MissionError::Vessel(format!("{}{hint}", failed.join("; "))))
    }

    /// Waits until every boat is ready to arm (heard, with a position, and
    /// its autopilot's pre-arm checks passing — a boat whose autopilot does
    /// not say counts as ready), up to `opts.wait_s`. Every 2 s it tells
    /// viewers who holds the start back and why. At the deadline: with
    /// `opts.partial` the ready boats, otherwise an error naming the others.
    async fn wait_ready(
        &self,
        id: i64,
        sysids: &[u8],
        opts: StartOptions,
    ) -> Result<Vec<u8>, MissionError> {
        let started = Instant::now();
        let deadline = started + Duration::from_secs_f64(opts.wait_s.clamp(0.0, MAX_START_WAIT_S));
        let mut next_report = started;
        loop {
            let waiting: Vec<(u8, String)> = sysids
                .iter()
                .filter_map(|&s| {
                    let why = match self.inner.link.vehicle(s) {
                        None => "not heard".to_string(),
                        Some(v) if v.link != LinkStatus::Ok => "link lost".to_string(),
                        Some(v) if v.position.is_none() => "no position yet".to_string(),
                        Some(v) if v.readiness.armable == Some(false) => {
                            let w = v.readiness.why_not();
                            if w.is_empty() {
                                "pre-arm checks failing".to_string()
                            } else {
                                w
                            }
                        }
                        Some(_) => return None,
                    };
                    Some((s, why))
                })
                .collect();
            let now = Instant::now();
            if waiting.is_empty() {
                return Ok(sysids.to_vec());
            }
            if now >= deadline {
                let ready: Vec<u8> = sysids
                    .iter()
                    .copied()
                    .filter(|s| !waiting.iter().any(|w| w.0 == *s))
                    .collect();
                if opts.partial && !ready.is_empty() {
                    tracing::warn!(
                        mission = id,
                        ?waiting,
                        "starting without the boats that are not ready"
                    );
                    return Ok(ready);
                }
                let list: Vec<String> = waiting
                    .iter()
                    .map(|(s, w)| format!("vessel {s}: {w}"))
                    .collect();
                let hint = if ready.is_empty() {
                    String::new()
                } else {
                    format!(" (start with ?partial=true to go with vessels {ready:?})")
                };
                return Err(MissionError::Vessel(format!(
                    "not ready after {:.0} s: {}{hint}; nothing was changed",
                    opts.wait_s,
                    list.join("; ")
                )));
            }
            if now >= next_report {
                next_report = now + Duration::from_secs(2);
                let detail = json!({
                    "waiting": waiting.iter().map(|(s, w)| json!({"sysid": s, "why": w})).collect::<Vec<_>>(),
                    "elapsed_s": now.duration_since(started).as_secs_f64(),
                    "deadline_s": opts.wait_s,
                });
                let _ = self.inner.events.send(
                    json!({"mission_id": id, "kind": "start_waiting", "detail": detail.clone()}),
                );
                self.event(id, None, "start_waiting", None, detail).await;
            }
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    }

    /// Ends the LOITER-on-hearing task of an interrupted mission.
    fn stop_recovering(&self, id: i64) {
        if let Some(t) = lock(&self.inner.recovering).remove(&id) {
            t.abort();
        }
    }

    /// Each boat's (mode, armed) now, to put it back later.
    fn states(&self, sysids: &[u8]) -> Vec<(u8, Option<(u32, bool)>)> {
        sysids
            .iter()
            .map(|&s| (s, self.inner.link.vehicle(s).map(|v| (v.mode, v.armed))))
            .collect()
    }

    /// Puts boats back as they were: disarmed if they were, then their old
    /// mode (a boat not known before is told to LOITER).
    async fn restore(&self, boats: &[(u8, Option<(u32, bool)>)]) {
        let tasks: Vec<_> = boats
            .iter()
            .map(|&(s, before)| {
                let link = self.inner.link.clone();
                tokio::spawn(async move {
                    let (mode, armed) = before.unwrap_or((rover::LOITER, true));
                    let now = link.vehicle(s);
                    if !armed
                        && now.as_ref().is_some_and(|v| v.armed)
                        && let Err(e) = link.arm(s, false).await
                    {
                        tracing::warn!(sysid = s, error = %e, "could not disarm a boat after a failed start");
                    }
                    if now.as_ref().is_some_and(|v| v.mode != mode)
                        && let Err(e) = link.set_mode(s, mode).await
                    {
                        tracing::warn!(sysid = s, error = %e, "could not put a boat back in its mode after a failed start");
                    }
                })
            })
            .collect();
        for t in tasks {
            let _ = t.await;
        }
    }

    fn claimed(&self) -> Vec<u8> {
        lock(&self.inner.active)
            .values()
            .flat_map(|h| h.sysids.clone())
            .collect()
    }

    /// Starts a draft mission: waits up to `opts.wait_s` for its boats to be
    /// armable (reporting progress and who holds it back), then engages
    /// them; with `opts.partial`, it goes with the boats that are ready and
    /// answer (the others are left, or put back, as they were).
    pub async fn start(&self, id: i64, opts: StartOptions) -> Result<(), MissionError> {
        let partial = opts.partial;
        let store = &self.inner.store;
        let row = store.mission(id).await?.ok_or(MissionError::NotFound(id))?;
        if row.state != state::DRAFT || self.is_active(id) {
            return Err(MissionError::Conflict(format!(
                "mission {id} is {}, only a draft can be started",
                row.state
            )));
        }
        let spec = spec_of(&row.spec)?;
        let resolved = spec.resolve()?;
        let vehicles = self.inner.link.vehicles();
        let ready = |v: &VehicleState| v.link == LinkStatus::Ok && v.position.is_some();
        let claimed = self.claimed();
        let sysids: Vec<u8> = match &spec.fleet {
            FleetSpec::All => vehicles
                .iter()
                .filter(|v| ready(v) && !claimed.contains(&v.system_id))
                .map(|v| v.system_id)
                .collect(),
            FleetSpec::Ids(ids) => {
                for s in ids {
                    match vehicles.iter().find(|v| v.system_id == *s) {
                        None => {
                            return Err(MissionError::Conflict(format!(
                                "vessel {s} is not connected"
                            )));
                        }
                        Some(v) if !ready(v) => {
                            return Err(MissionError::Conflict(format!(
                                "vessel {s} is not ready (link lost or no position)"
                            )));
                        }
                        _ => {}
                    }
                    if claimed.contains(s) {
                        return Err(MissionError::Conflict(format!(
                            "vessel {s} is in another running mission"
                        )));
                    }
                }
                ids.clone()
            }
        };
        if sysids.is_empty() {
            return Err(MissionError::Conflict(
                "no boat is connected and ready".into(),
            ));
        }
        resolved.check_tick(sysids.len(), self.inner.speedup)?;
        let sysids = self.wait_ready(id, &sysids, opts).await?;
        let before = self.states(&sysids);
        let sysids = self.engage(&sysids, partial).await?;
        // the boats are engaged: if the start cannot be recorded (a full
        // disk, a concurrent change), they are put back as they were
        let run_id = match store
            .start_run(id, &serde_json::to_string(&sysids).unwrap_or_default())
            .await
        {
            Ok(Some(run)) => run,
            failed => {
                self.restore(&before).await;
                return Err(match failed {
                    Err(e) => e.into(),
                    _ => MissionError::Conflict(format!("mission {id} changed state meanwhile")),
                });
            }
        };
        self.event(
            id,
            Some(run_id),
            "started",
            None,
            json!({"vessels": sysids, "method": spec.method}),
        )
        .await;
        let planner = Planner::with_area(
            resolved.cfg.clone(),
            spec.method,
            resolved.area(),
            sysids.len(),
        );
        let n_boats = sysids.len();
        self.spawn_loop(
            id,
            run_id,
            resolved,
            planner,
            sysids,
            0.0,
            RunMetrics::default(),
            None,
            vec![None; n_boats],
        );
        Ok(())
    }

    #[allow(clippy::too_many_arguments)]
    fn spawn_loop(
        &self,
        id: i64,
        run_id: i64,
        resolved: Resolved,
        planner: Planner<FastMaps>,
        sysids: Vec<u8>,
        t: f64,
        metrics: RunMetrics,
        cover_time: Option<Vec<f32>>,
        released: Vec<Option<String>>,
    ) {
        let n_cells = planner.area().geom.cells();
        let (cmd_tx, cmd_rx) = mpsc::channel(16);
        let status = MissionStatus {
            id,
            run_id,
            state: state::RUNNING.into(),
            method: resolved.spec.method.to_string(),
            safety: planner.safety(),
            mission_time: t,
            coverage: planner.coverage(),
            milestones: metrics.milestones,
            vessels: Vec::new(),
            tick: metrics.tick.clone(),
            store_ok: true,
            error: None,
            area_now_m: planner.area().current_outline(),
        };
        let (status_tx, status_rx) = watch::channel(status);
        let geom = planner.area().geom;
        let meta = LiveMeta {
            id,
            name: resolved.spec.name.clone(),
            origin: resolved.frame.origin,
            nx: geom.nx,
            ny: geom.ny,
            cell_m: geom.cell,
            x0_m: geom.x0,
            y0_m: geom.y0,
            outline: resolved.outline(),
            d_c_m: resolved.cfg.d_c,
            d_s_m: resolved.cfg.d_s,
            method: resolved.spec.method.to_string(),
            safety: planner.safety(),
            completion: resolved.cfg.completion,
        };
        let mut log = LiveLog::default();
        if let Some(ct) = &cover_time {
            let mut cells: Vec<(f32, u32)> = ct
                .iter()
                .enumerate()
                .filter(|(_, t)| t.is_finite())
                .map(|(i, t)| (*t, i as u32))
                .collect();
            cells.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
            log.times = cells.iter().map(|c| c.0).collect();
            log.cells = cells.iter().map(|c| c.1).collect();
        }
        let log = Arc::new(RwLock::new(log));
        lock(&self.inner.active).insert(
            id,
            Handle {
                log: log.clone(),
                meta,
                cmd: cmd_tx,
                status: status_rx,
                sysids: sysids.clone(),
                task: None,
                run_id,
            },
        );
        let rt = Runtime {
            fleet: vec![None; sysids.len()],
            log,
            missions: self.clone(),
            id,
            run_id,
            resolved,
            positions: vec![None; sysids.len()],
            last_obs: vec![None; sysids.len()],
            planner,
            sysids,
            t,
            metrics,
            cover_time: cover_time.unwrap_or_else(|| vec![f32::NAN; n_cells]),
            paused: false,
            last_track: f64::NEG_INFINITY,
            last_snapshot: t,
            alone_since: None,
            lateness: Vec::new(),
            released,
            progress_at: t,
            stall_reported: false,
            last_covered: 0,
        };
        if let Some(dir) = &self.inner.tlog_dir {
            // a new file for every start and resume: nothing is overwritten
            let path = dir.join(format!("mission-{id}-run-{run_id}-{}.tlog", now_ms()));
            match self.inner.link.open_run_log(id, &path, &rt.sysids) {
                Ok(()) => rt.event("tlog", None, json!({"path": path.display().to_string()})),
                Err(e) => tracing::warn!(mission = id, error = %e, "could not open the run's tlog"),
            }
        }
        let task = self.inner.rt.spawn(rt.run(cmd_rx, status_tx));
        if let Some(h) = lock(&self.inner.active).get_mut(&id) {
            h.task = Some(task);
        }
    }

    /// Server shutdown: every active mission's loop stops, its boats LOITER,
    /// and it is kept as interrupted (resumable from its last snapshot).
    pub async fn shutdown(&self) {
        let handles: Vec<(i64, Handle)> = lock(&self.inner.active).drain().collect();
        for (id, h) in handles {
            if let Some(t) = h.task {
                t.abort();
            }
            self.inner.link.close_run_log(id);
            // all boats at once: a fleet of 100 must not take 100 confirmations in a row
            let tasks: Vec<_> = h
                .sysids
                .iter()
                .map(|&s| {
                    let link = self.inner.link.clone();
                    tokio::spawn(async move { link.set_mode(s, rover::LOITER).await })
                })
                .collect();
            for t in tasks {
                let _ = t.await;
            }
            let store = &self.inner.store;
            let _ = store
                .transition(
                    id,
                    &[state::RUNNING, state::PAUSED],
                    state::INTERRUPTED,
                    Some("the server was stopped"),
                )
                .await;
            let _ = store.set_run_state(h.run_id, state::INTERRUPTED).await;
            self.event(
                id,
                Some(h.run_id),
                "interrupted",
                None,
                json!({"reason": "server stopped"}),
            )
            .await;
        }
        let _ = self.inner.store.flush().await;
    }

    /// Stops every loop at once without touching boats or states, as a
    /// crash would (tests use it to rehearse a crash).
    pub fn kill(&self) {
        for (_, h) in lock(&self.inner.active).drain() {
            if let Some(t) = h.task {
                t.abort();
            }
        }
    }

    async fn command(
        &self,
        id: i64,
        make: impl FnOnce(oneshot::Sender<Result<(), MissionError>>) -> Cmd,
    ) -> Result<(), MissionError> {
        let cmd = lock(&self.inner.active).get(&id).map(|h| h.cmd.clone());
        let Some(cmd) = cmd else {
            let row = self
                .inner
                .store
                .mission(id)
                .await?
                .ok_or(MissionError::NotFound(id))?;
            return Err(MissionError::Conflict(format!(
                "mission {id} is {}, not running",
                row.state
            )));
        };
        let (tx, rx) = oneshot::channel();
        cmd.send(make(tx))
            .await
            .map_err(|_| MissionError::Conflict(format!("mission {id} has ended")))?;
        rx.await
            .map_err(|_| MissionError::Conflict(format!("mission {id} has ended")))?
    }

    pub async fn pause(&self, id: i64) -> Result<(), MissionError> {
        self.command(id, Cmd::Pause).await
    }

    /// An operator puts a boat that left the mission back in: GUIDED and
    /// armed, then the mission drives it again.
    pub async fn rejoin(&self, id: i64, sysid: u8) -> Result<(), MissionError> {
        let (boats, paused) = {
            let active = lock(&self.inner.active);
            let h = active
                .get(&id)
                .ok_or_else(|| MissionError::Conflict(format!("mission {id} is not running")))?;
            (h.sysids.clone(), h.status.borrow().state == state::PAUSED)
        };
        if !boats.contains(&sysid) {
            return Err(MissionError::Conflict(format!(
                "vessel {sysid} is not in mission {id}"
            )));
        }
        if !paused {
            self.engage(&[sysid], false).await?;
        }
        self.command(id, |tx| Cmd::Rejoin(sysid, tx)).await
    }

    pub async fn abort(&self, id: i64) -> Result<(), MissionError> {
        if !self.is_active(id) {
            // an interrupted mission can be aborted without its loop
            let store = &self.inner.store;
            let row = store.mission(id).await?.ok_or(MissionError::NotFound(id))?;
            if row.state == state::INTERRUPTED {
                self.stop_recovering(id);
                store
                    .transition(id, &[state::INTERRUPTED], state::ABORTED, None)
                    .await?;
                if let Some(run) = store.latest_run(id).await? {
                    store.end_run(run.id, state::ABORTED, "{}").await?;
                }
                self.event(id, None, "aborted", None, json!({})).await;
                return Ok(());
            }
        }
        self.command(id, Cmd::Abort).await
    }

    /// Resumes a paused mission, or an interrupted one from its last snapshot.
    pub async fn resume(&self, id: i64) -> Result<(), MissionError> {
        if self.is_active(id) {
            return self.command(id, Cmd::Resume).await;
        }
        let store = &self.inner.store;
        let row = store.mission(id).await?.ok_or(MissionError::NotFound(id))?;
        if row.state != state::INTERRUPTED {
            return Err(MissionError::Conflict(format!(
                "mission {id} is {}, not paused or interrupted",
                row.state
            )));
        }
        let run = store
            .latest_run(id)
            .await?
            .ok_or_else(|| MissionError::Internal(format!("mission {id} has no run")))?;
        self.stop_recovering(id);
        let spec = spec_of(&row.spec)?;
        let resolved = spec.resolve()?;
        let sysids: Vec<u8> = serde_json::from_str(&run.vessels)
            .map_err(|e| MissionError::Internal(e.to_string()))?;
        resolved.check_tick(sysids.len(), self.inner.speedup)?;
        let mut planner: Planner<FastMaps> = Planner::with_area(
            resolved.cfg.clone(),
            spec.method,
            resolved.area(),
            sysids.len(),
        );
        let (t, metrics, cover) = match store.latest_snapshot(run.id).await? {
            Some(s) => {
                let (maps, swept, cover) = decode_maps(&s.maps, planner.area().geom.cells())?;
                planner
                    .maps_mut()
                    .load(maps, swept)
                    .map_err(MissionError::Internal)?;
                planner.advance_area(s.mission_time);
                let metrics: RunMetrics = serde_json::from_str(&s.state).unwrap_or_default();
                (s.mission_time, metrics, Some(cover))
            }
            None => (0.0, RunMetrics::default(), None),
        };
        // boats heard again; one found in another mode than LOITER (which
        // we set at the restart) or GUIDED was taken over meanwhile: it is
        // not engaged, and stays out until an operator rejoins it
        let mut released: Vec<Option<String>> = vec![None; sysids.len()];
        let mut present = Vec::new();
        for (i, &s) in sysids.iter().enumerate() {
            match self.inner.link.vehicle(s) {
                Some(v) if v.link == LinkStatus::Ok => {
                    if v.mode == rover::LOITER || v.mode == rover::GUIDED {
                        present.push(s);
                    } else {
                        released[i] = Some(format!(
                            "found in {} when the mission was resumed: someone else has it",
                            v.mode_name.clone().unwrap_or_else(|| v.mode.to_string())
                        ));
                    }
                }
                _ => {}
            }
        }
        if present.is_empty() {
            return Err(MissionError::Conflict(
                "none of the mission's boats is connected (and ours)".into(),
            ));
        }
        let before = self.states(&present);
        self.engage(&present, false).await?;
        match store.resume_run(id, run.id).await {
            Ok(true) => {}
            failed => {
                self.restore(&before).await;
                return Err(match failed {
                    Err(e) => e.into(),
                    _ => MissionError::Conflict(format!("mission {id} changed state meanwhile")),
                });
            }
        }
        self.event(
            id,
            Some(run.id),
            "resumed",
            None,
            json!({"from_snapshot_at": t}),
        )
        .await;
        for (i, r) in released.iter().enumerate() {
            if let Some(why) = r {
                self.event(
                    id,
                    Some(run.id),
                    "vessel_released",
                    Some(sysids[i]),
                    json!({"reason": why}),
                )
                .await;
            }
        }
        self.spawn_loop(
            id, run.id, resolved, planner, sysids, t, metrics, cover, released,
        );
        Ok(())
    }
}

/// Encodes maps for a snapshot: deflate of [n_maps u32, n_swept u32, cells
/// u64, map words…, swept words…, cover times f32…], little-endian.
pub fn encode_maps(maps: &[&Bitset], swept: &[&Bitset], cover_time: &[f32]) -> Vec<u8> {
    let cells = cover_time.len() as u64;
    let mut raw = Vec::new();
    raw.extend((maps.len() as u32).to_le_bytes());
    raw.extend((swept.len() as u32).to_le_bytes());
    raw.extend(cells.to_le_bytes());
    for b in maps.iter().chain(swept) {
        for w in b.words() {
            raw.extend(w.to_le_bytes());
        }
    }
    for c in cover_time {
        raw.extend(c.to_le_bytes());
    }
    let mut enc = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::fast());
    let _ = enc.write_all(&raw);
    enc.finish().unwrap_or_default()
}

/// Maps restored from a snapshot: per-vessel maps, swept maps, cover times.
pub type SavedMaps = (Vec<Bitset>, Vec<Bitset>, Vec<f32>);

/// The inverse of [`encode_maps`].
pub fn decode_maps(blob: &[u8], cells: usize) -> Result<SavedMaps, MissionError> {
    let bad = |m: &str| MissionError::Internal(format!("snapshot: {m}"));
    let mut raw = Vec::new();
    flate2::read::ZlibDecoder::new(blob)
        .read_to_end(&mut raw)
        .map_err(|e| bad(&e.to_string()))?;
    if raw.len() < 16 {
        return Err(bad("too short"));
    }
    let nm = u32::from_le_bytes(raw[0..4].try_into().unwrap_or_default()) as usize;
    let ns = u32::from_le_bytes(raw[4..8].try_into().unwrap_or_default()) as usize;
    let c = u64::from_le_bytes(raw[8..16].try_into().unwrap_or_default()) as usize;
    if c != cells {
        return Err(bad(&format!("{c} cells, the mission has {cells}")));
    }
    let words = cells.div_ceil(64);
    let need = 16 + (nm + ns) * words * 8 + cells * 4;
    if raw.len() != need {
        return Err(bad("wrong length"));
    }
    let mut off = 16;
    let mut take = |k: usize| -> Vec<Bitset> {
        (0..k)
            .map(|_| {
                let w: Vec<u64> = raw[off..off + words * 8]
                    .chunks_exact(8)
                    .map(|b| u64::from_le_bytes(b.try_into().unwrap_or_default()))
                    .collect();
                off += words * 8;
                Bitset::from_words(w, cells).unwrap_or_else(|| Bitset::new(cells))
            })
            .collect()
    };
    let maps = take(nm);
    let swept = take(ns);
    let cover = raw[off..]
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes(b.try_into().unwrap_or_default()))
        .collect();
    Ok((maps, swept, cover))
}

/// Builds an active mission's coverage at mission time `t` from its shared
/// log, off the control loop: the area is rebuilt from the spec, and the
/// log is read in slices so the loop, which appends to it every tick,
/// never waits long for its lock.
pub fn live_coverage(resolved: &Resolved, t: f64, log: &RwLock<LiveLog>) -> CoverageView {
    const SLICE: usize = 1 << 16;
    let mut area: Area = resolved.area();
    area.update(t);
    let cells = area.geom.cells();
    let mut cover_time = vec![f32::NAN; cells];
    let n = log.read().unwrap_or_else(|p| p.into_inner()).cells.len();
    let mut off = 0;
    while off < n {
        let g = log.read().unwrap_or_else(|p| p.into_inner());
        let end = (off + SLICE).min(n);
        for (&c, &tc) in g.cells[off..end].iter().zip(&g.times[off..end]) {
            if let Some(slot) = cover_time.get_mut(c as usize) {
                *slot = tc;
            }
        }
        off = end;
    }
    CoverageView {
        geom: area.geom,
        active: area.active().clone(),
        cover_time,
        mission_time: t,
    }
}

/// Builds the coverage view of a stored mission from its last snapshot.
pub fn stored_coverage(
    resolved: &Resolved,
    snap: Option<&SnapshotRow>,
) -> Result<CoverageView, MissionError> {
    let mut area: Area = resolved.area();
    let cells = area.geom.cells();
    let (t, cover) = match snap {
        Some(s) => {
            let (_, _, cover) = decode_maps(&s.maps, cells)?;
            (s.mission_time, cover)
        }
        None => (0.0, vec![f32::NAN; cells]),
    };
    area.update(t);
    Ok(CoverageView {
        geom: area.geom,
        active: area.active().clone(),
        cover_time: cover,
        mission_time: t,
    })
}

struct Runtime {
    /// The mission's boats as the link saw them this tick (one look per tick).
    fleet: Vec<Option<VehicleState>>,
    log: Arc<RwLock<LiveLog>>,
    missions: Missions,
    id: i64,
    run_id: i64,
    resolved: Resolved,
    planner: Planner<FastMaps>,
    sysids: Vec<u8>,
    t: f64,
    metrics: RunMetrics,
    cover_time: Vec<f32>,
    paused: bool,
    positions: Vec<Option<(f64, f64)>>,
    /// Each boat's last fresh observation (path length, the stale-boat
    /// obstacle).
    last_obs: Vec<Option<Observation>>,
    last_track: f64,
    last_snapshot: f64,
    alone_since: Option<f64>,
    lateness: Vec<f64>,
    /// Per boat: out of the mission, and why.
    released: Vec<Option<String>>,
    /// Mission time of the last new coverage, and whether a stall was
    /// reported since.
    progress_at: f64,
    stall_reported: bool,
    last_covered: usize,
}

/// Mission time without new coverage, while boats are engaged, after which
/// the mission reports a stall, s.
pub const STALL_S: f64 = 60.0;

enum End {
    Completed,
    Aborted,
    Failed(String),
}

impl Runtime {
    fn link(&self) -> &Link {
        &self.missions.inner.link
    }

    fn store(&self) -> &Store {
        &self.missions.inner.store
    }

    fn event(&self, kind: &str, sysid: Option<u8>, detail: serde_json::Value) {
        let _ = self.missions.inner.events.send(
            json!({"mission_id": self.id, "kind": kind, "sysid": sysid, "mission_time": self.t, "detail": detail.clone()}),
        );
        self.store().queue(Write::Event {
            mission_id: Some(self.id),
            run_id: Some(self.run_id),
            mission_time: Some(self.t),
            sysid: sysid.map(i64::from),
            kind: kind.into(),
            detail,
        });
    }

    async fn run(mut self, mut cmds: mpsc::Receiver<Cmd>, status: watch::Sender<MissionStatus>) {
        let dt = self.resolved.cfg.dt;
        let speedup = self.missions.inner.speedup;
        let period = Duration::from_secs_f64((dt / speedup).max(0.0005));
        let mut tick = tokio::time::interval(period);
        tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Burst);
        let mut link_events = self.link().subscribe();
        self.metrics.path_m.resize(self.sysids.len(), 0.0);
        let end = loop {
            tokio::select! {
                scheduled = tick.tick() => {
                    let late = tokio::time::Instant::now().saturating_duration_since(scheduled).as_secs_f64() * 1000.0;
                    self.lateness.push(late);
                    self.look();
                    if !self.paused {
                        if let Some(end) = self.tick() {
                            break end;
                        }
                    }
                    let _ = status.send(self.status());
                }
                Some(cmd) = cmds.recv() => {
                    let (reply, result) = match cmd {
                        Cmd::Pause(reply) => (reply, self.pause().await),
                        Cmd::Resume(reply) => (reply, self.resume().await),
                        Cmd::Rejoin(sysid, reply) => (reply, self.rejoin(sysid)),
                        Cmd::Abort(reply) => { let _ = reply.send(Ok(())); break End::Aborted; }
                    };
                    // the answer shows the state the command left
                    let _ = status.send(self.status());
                    let _ = reply.send(result);
                }
                ev = link_events.recv() => {
                    if let Ok(e) = ev {
                        self.on_link_event(e);
                    }
                }
            }
        };
        self.finish(end, &status).await;
    }

    /// Takes this tick's view of the mission's boats from the link.
    fn look(&mut self) {
        let all = self.link().vehicles();
        for (slot, s) in self.fleet.iter_mut().zip(&self.sysids) {
            *slot = all.iter().find(|v| v.system_id == *s).cloned();
        }
        if !self.paused {
            self.notice_takeovers();
        }
    }

    /// A boat of the running mission heard out of GUIDED or disarmed was
    /// changed by someone else (an operator at another GCS or the RC, its
    /// own failsafe, our own mode call): it leaves the mission — no
    /// setpoints, no re-engaging on a link regain, a resume or a restart —
    /// until an operator rejoins it.
    fn notice_takeovers(&mut self) {
        for i in 0..self.sysids.len() {
            let Some(v) = self.fleet[i].as_ref() else {
                continue;
            };
            if self.released[i].is_some() || v.link != LinkStatus::Ok {
                continue;
            }
            let why = if v.mode != rover::GUIDED {
                format!(
                    "now in {}: someone else changed its mode",
                    v.mode_name.clone().unwrap_or_else(|| v.mode.to_string())
                )
            } else if !v.armed {
                "disarmed by someone else".to_string()
            } else {
                continue;
            };
            let sysid = self.sysids[i];
            tracing::warn!(mission = self.id, sysid, reason = %why, "a boat left the mission");
            self.event(
                "vessel_released",
                Some(sysid),
                json!({"reason": why, "mode": v.mode_name}),
            );
            self.released[i] = Some(why);
        }
    }

    /// Puts a released boat back (the caller has engaged it).
    fn rejoin(&mut self, sysid: u8) -> Result<(), MissionError> {
        let Some(i) = self.sysids.iter().position(|&s| s == sysid) else {
            return Err(MissionError::Conflict(format!(
                "vessel {sysid} is not in mission {}",
                self.id
            )));
        };
        if self.released[i].take().is_some() {
            self.event("vessel_rejoined", Some(sysid), json!({}));
        }
        Ok(())
    }

    fn status(&mut self) -> MissionStatus {
        let frame = self.resolved.frame;
        let vehicles: Vec<VesselStatus> = self
            .sysids
            .iter()
            .enumerate()
            .map(|(i, &s)| {
                let info = self.planner.vessel(i);
                let v = self.fleet[i].as_ref();
                VesselStatus {
                    sysid: s,
                    present: self.positions[i].is_some(),
                    in_guided: v.is_some_and(|v| v.mode == rover::GUIDED),
                    position: v.and_then(|v| v.position),
                    target: info.target.map(|t| frame.to_global(t[0], t[1])),
                    holding: info.holding,
                    safety_interventions: info.safety_interventions,
                    released: self.released[i].clone(),
                }
            })
            .collect();
        self.metrics.tick = tick_stats(&self.lateness, self.metrics.tick.ticks);
        MissionStatus {
            id: self.id,
            run_id: self.run_id,
            state: if self.paused {
                state::PAUSED
            } else {
                state::RUNNING
            }
            .into(),
            method: self.resolved.spec.method.to_string(),
            safety: self.planner.safety(),
            mission_time: self.t,
            coverage: self.planner.coverage(),
            milestones: self.metrics.milestones,
            vessels: vehicles,
            tick: self.metrics.tick.clone(),
            store_ok: self.store().health().ok,
            error: self.store().health().last_error,
            area_now_m: self.planner.area().current_outline(),
        }
    }

    /// One control tick; returns how the mission ended, if it did.
    fn tick(&mut self) -> Option<End> {
        let dt = self.resolved.cfg.dt;
        let frame = self.resolved.frame;
        let link = self.link().clone();
        let mut obs: Vec<Option<Observation>> = Vec::with_capacity(self.sysids.len());
        let mut modes = Vec::with_capacity(self.sysids.len());
        let mut obstacles = Vec::new();
        for i in 0..self.sysids.len() {
            let v = self.fleet[i].as_ref();
            // a boat lost, or whose position is stale, does not sense; the
            // safety filter keeps clear of where it may be by now
            let age = v.map_or(f64::INFINITY, |v| {
                if v.link == LinkStatus::Ok {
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
                let age_m = age * self.missions.inner.speedup;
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
                .filter(|v| {
                    !released && v.link == LinkStatus::Ok && v.position_age_s <= STALE_POSITION_S
                })
                .and_then(|v| {
                    let p = v.position?;
                    let (e, n) = frame.to_local(p);
                    let vel = Vec2::new(v.velocity_east_mps, v.velocity_north_mps);
                    let heading = match v.heading_deg {
                        Some(h) => compass_to_enu(h.to_radians()),
                        None => vel.y.atan2(vel.x),
                    };
                    Some(Observation {
                        position: Vec2::new(e, n),
                        velocity: vel,
                        heading_rad: heading,
                    })
                });
            self.positions[i] = o.map(|o| (o.position.x, o.position.y));
            if let Some(now) = o {
                if let Some(prev) = self.last_obs[i] {
                    self.metrics.path_m[i] += (now.position - prev.position).norm();
                }
                self.last_obs[i] = o;
            }
            modes.push(v.map(|v| v.mode));
            obs.push(o);
        }
        self.planner.set_obstacles(&obstacles);
        let guidance: Vec<Option<Guidance>> = self.planner.step(self.t, &obs).to_vec();
        let geom = self.planner.area().geom;
        {
            let mut log = self.log.write().unwrap_or_else(|p| p.into_inner());
            for &(w, bits) in self.planner.maps().union_added() {
                let mut b = bits;
                while b != 0 {
                    let k = b.trailing_zeros() as usize;
                    let idx = w as usize * 64 + k;
                    if idx < geom.cells() {
                        self.cover_time[idx] = self.t as f32;
                        log.cells.push(idx as u32);
                        log.times.push(self.t as f32);
                    }
                    b &= b - 1;
                }
            }
        }
        for (i, g) in guidance.iter().enumerate() {
            let (Some(g), Some(o)) = (g, obs[i]) else {
                continue;
            };
            if modes[i] != Some(rover::GUIDED) || self.released[i].is_some() {
                continue;
            }
            let sp = setpoint(&self.resolved, g, o);
            let _ = link.send_setpoint(self.sysids[i], sp);
        }
        let cov = self.planner.coverage();
        let complete = self.planner.complete();
        self.metrics
            .observe(self.t, &cov, complete, &self.positions);
        self.metrics.tick.ticks += 1;
        if self.t - self.last_track >= TRACK_INTERVAL_S - 1e-9 {
            self.last_track = self.t;
            self.log
                .write()
                .unwrap_or_else(|p| p.into_inner())
                .history
                .push([self.t, cov.of_final * 100.0, cov.current * 100.0]);
            for (i, &s) in self.sysids.iter().enumerate() {
                if let Some(o) = obs[i] {
                    let p = frame.to_global(o.position.x, o.position.y);
                    self.store().queue(Write::Track {
                        run_id: self.run_id,
                        sysid: s as i64,
                        mission_time: self.t,
                        lat: p.lat,
                        lon: p.lon,
                        heading_deg: Some(enu_to_compass(o.heading_rad).to_degrees()),
                        speed_mps: Some(o.velocity.norm()),
                    });
                }
            }
        }
        if self.t - self.last_snapshot >= SNAPSHOT_INTERVAL_S - 1e-9 {
            self.snapshot();
        }
        if complete {
            return Some(End::Completed);
        }
        self.watch_progress(&cov, &obstacles);
        // every boat gone, and not because an operator took them all: fail
        // after the grace (boats someone else has wait for a rejoin)
        if obs.iter().all(Option::is_none) && self.released.iter().any(Option::is_none) {
            let since = *self.alone_since.get_or_insert(self.t);
            if self.t - since >= NO_BOAT_GRACE_S {
                return Some(End::Failed(format!("no boat left for {NO_BOAT_GRACE_S} s")));
            }
        } else {
            self.alone_since = None;
        }
        self.t += dt;
        None
    }

    /// Reports, once per stall, a mission that has had no new coverage for
    /// its `stall_s` ([`STALL_S`] by default) of mission time while boats are engaged, with the likely
    /// cause.
    fn watch_progress(&mut self, cov: &Coverage, obstacles: &[(Vec2, f64)]) {
        if cov.covered_cells > self.last_covered {
            self.last_covered = cov.covered_cells;
            self.progress_at = self.t;
            self.stall_reported = false;
            return;
        }
        let engaged = (0..self.sysids.len())
            .filter(|&i| self.released[i].is_none() && self.positions[i].is_some())
            .count();
        let stall_s = self.resolved.spec.stall_s.unwrap_or(STALL_S);
        if self.stall_reported || engaged == 0 || self.t - self.progress_at < stall_s {
            return;
        }
        self.stall_reported = true;
        let lost: Vec<u8> = (0..self.sysids.len())
            .filter(|&i| self.positions[i].is_none() && self.released[i].is_none())
            .map(|i| self.sysids[i])
            .collect();
        let out: Vec<u8> = (0..self.sysids.len())
            .filter(|&i| self.released[i].is_some())
            .map(|i| self.sysids[i])
            .collect();
        let holding = (0..self.sysids.len())
            .filter(|&i| self.positions[i].is_some() && self.planner.vessel(i).holding)
            .count();
        let cause = if !lost.is_empty() && !obstacles.is_empty() {
            format!(
                "vessel(s) {lost:?} lost: the water near their last positions is kept clear and may be what is left"
            )
        } else if !out.is_empty() {
            format!(
                "vessel(s) {out:?} are out of the mission: rejoin them or let the others finish"
            )
        } else if holding == engaged {
            "every engaged boat is holding: what is left may be out of reach".to_string()
        } else {
            "the boats are moving but find no new water (re-visits)".to_string()
        };
        let left = cov.active_cells.saturating_sub(cov.covered_cells);
        tracing::warn!(mission = self.id, %cause, left, "mission stalled");
        self.event(
            "stalled",
            None,
            json!({"since_s": self.progress_at, "cells_left": left, "cause": cause, "lost": lost, "released": out}),
        );
    }

    fn snapshot(&mut self) {
        self.last_snapshot = self.t;
        let n = self.planner.maps().map_count();
        let maps: Vec<&Bitset> = (0..n).map(|i| self.planner.maps().map(i)).collect();
        let swept: Vec<&Bitset> = (0..self.sysids.len())
            .map(|i| self.planner.maps().swept(i))
            .collect();
        let cov = self.planner.coverage();
        self.store().queue(Write::Snapshot(SnapshotRow {
            run_id: self.run_id,
            created_ms: now_ms(),
            mission_time: self.t,
            covered: cov.covered_cells as i64,
            active: cov.active_cells as i64,
            maps: encode_maps(&maps, &swept, &self.cover_time),
            state: serde_json::to_string(&self.metrics).unwrap_or_default(),
        }));
    }

    fn on_link_event(&mut self, e: LinkEvent) {
        let (kind, sysid) = match &e {
            LinkEvent::Lost { system_id } => ("vessel_lost", *system_id),
            LinkEvent::Regained { system_id } => ("vessel_regained", *system_id),
            LinkEvent::ModeChanged { system_id, .. } => ("mode_changed", *system_id),
            LinkEvent::ArmedChanged { system_id, .. } => ("armed_changed", *system_id),
            LinkEvent::StatusText { system_id, .. } => ("statustext", *system_id),
            LinkEvent::SysidConflict { system_id, .. } => ("sysid_conflict", *system_id),
            LinkEvent::Rejected { system_id, .. } => ("signing_rejected", *system_id),
            LinkEvent::RouteMoved { system_id, .. } => ("route_moved", *system_id),
            LinkEvent::Appeared { .. } | LinkEvent::Suppressed { .. } => return,
        };
        if !self.sysids.contains(&sysid) {
            return;
        }
        self.event(
            kind,
            Some(sysid),
            serde_json::to_value(&e).unwrap_or_default(),
        );
        // A boat back from a link loss is not re-engaged: if it is still
        // GUIDED and armed it goes on; if anyone (a person, its own GCS
        // failsafe) changed it meanwhile, `notice_takeovers` takes it out.
        let _ = e;
    }

    /// LOITER for every boat still in the mission (a boat someone else has
    /// taken is left to them).
    async fn loiter_all(&self) {
        let link = self.link().clone();
        let tasks: Vec<_> = self
            .sysids
            .iter()
            .zip(&self.released)
            .filter(|(_, r)| r.is_none())
            .map(|(&s, _)| {
                let link = link.clone();
                tokio::spawn(async move { (s, link.set_mode(s, rover::LOITER).await) })
            })
            .collect();
        for t in tasks {
            if let Ok((s, Err(e))) = t.await {
                self.event(
                    "error",
                    Some(s),
                    json!({"action": "LOITER", "error": e.to_string()}),
                );
            }
        }
    }

    async fn pause(&mut self) -> Result<(), MissionError> {
        if self.paused {
            return Err(MissionError::Conflict(format!(
                "mission {} is already paused",
                self.id
            )));
        }
        self.paused = true;
        self.loiter_all().await;
        self.record(state::RUNNING, state::PAUSED, "paused").await
    }

    /// Stores a state change of the mission and its run, and its event.
    async fn record(&self, from: &str, to: &str, event: &str) -> Result<(), MissionError> {
        self.store().transition(self.id, &[from], to, None).await?;
        self.store().set_run_state(self.run_id, to).await?;
        self.event(event, None, json!({}));
        Ok(())
    }

    async fn resume(&mut self) -> Result<(), MissionError> {
        if !self.paused {
            return Err(MissionError::Conflict(format!(
                "mission {} is running, not paused",
                self.id
            )));
        }
        // boats an operator took out stay out: a resume engages only the rest
        let present: Vec<u8> = self
            .sysids
            .iter()
            .enumerate()
            .filter(|(i, s)| {
                self.released[*i].is_none()
                    && self
                        .link()
                        .vehicle(**s)
                        .is_some_and(|v| v.link == LinkStatus::Ok)
            })
            .map(|(_, s)| *s)
            .collect();
        self.missions.engage(&present, false).await?;
        self.paused = false;
        self.record(state::PAUSED, state::RUNNING, "resumed").await
    }

    fn report(&self, end_state: &str) -> serde_json::Value {
        let cov = self.planner.coverage();
        let cfg = &self.resolved.cfg;
        let cell_area = cfg.cell * cfg.cell;
        let n = self.sysids.len().max(1) as f64;
        let lower_bound = ((cfg.completion * cov.final_cells as f64
            - self.metrics.seen_at_start.unwrap_or(0) as f64)
            * cell_area
            / (n * 2.0 * cfg.d_s * cfg.u_max))
            .max(0.0);
        let swept: usize = (0..self.sysids.len())
            .map(|i| self.planner.vessel(i).swept_cells)
            .sum();
        let reselections: u64 = (0..self.sysids.len())
            .map(|i| self.planner.vessel(i).reselections)
            .sum();
        let m = &self.metrics.milestones;
        json!({
            "mission_id": self.id,
            "run_id": self.run_id,
            "state": end_state,
            "method": self.resolved.spec.method,
            "vessels": self.sysids,
            "mission_time_s": self.t,
            "completed": end_state == state::COMPLETED,
            "coverage_final": cov.of_final,
            "coverage_current": cov.current,
            "covered_cells": cov.covered_cells,
            "final_cells": cov.final_cells,
            "area_m2": cov.final_cells as f64 * cell_area,
            "t99": m[5],
            "milestones": {"t30": m[0], "t45": m[1], "t60": m[2], "t75": m[3], "t90": m[4], "t99": m[5]},
            "path_length_m": self.sysids.iter().zip(&self.metrics.path_m).map(|(s, p)| (s.to_string(), json!(p))).collect::<serde_json::Map<_, _>>(),
            "path_length_total_m": self.metrics.path_m.iter().sum::<f64>(),
            "overlap": swept as f64 / cov.covered_cells.max(1) as f64,
            "min_separation_m": self.metrics.min_separation,
            "min_separation_after_5s_m": self.metrics.min_separation_after_5s,
            "reselections": reselections,
            "lower_bound_s": lower_bound,
            "growth_end_s": self.planner.area().growth_end(),
            "tick": self.metrics.tick,
        })
    }

    async fn finish(mut self, end: End, status: &watch::Sender<MissionStatus>) {
        self.loiter_all().await;
        self.snapshot();
        let (st, err) = match &end {
            End::Completed => (state::COMPLETED, None),
            End::Aborted => (state::ABORTED, None),
            End::Failed(why) => (state::FAILED, Some(why.clone())),
        };
        self.metrics.tick = tick_stats(&self.lateness, self.metrics.tick.ticks);
        let report = self.report(st);
        self.event(
            st,
            None,
            json!({"error": err, "coverage": self.planner.coverage().of_final}),
        );
        let _ = self.store().flush().await;
        let store = self.store().clone();
        let _ = store.end_run(self.run_id, st, &report.to_string()).await;
        let _ = store
            .transition(
                self.id,
                &[state::RUNNING, state::PAUSED],
                st,
                err.as_deref(),
            )
            .await;
        let mut s = self.status();
        s.state = st.into();
        s.error = err;
        let _ = status.send(s);
        lock(&self.missions.inner.active).remove(&self.id);
        self.link().close_run_log(self.id);
        tracing::info!(mission = self.id, state = st, t = self.t, "mission ended");
    }
}

fn tick_stats(lateness: &[f64], ticks: u64) -> TickStats {
    if lateness.is_empty() {
        return TickStats {
            ticks,
            ..Default::default()
        };
    }
    // the recent 30 s at 10 Hz: what the loop is doing now, not at start-up
    let tail = &lateness[lateness.len().saturating_sub(TICK_WINDOW)..];
    let mut v = tail.to_vec();
    v.sort_by(f64::total_cmp);
    let q = |p: f64| v[((v.len() - 1) as f64 * p).round() as usize];
    TickStats {
        ticks,
        late_p50_ms: q(0.5),
        late_p99_ms: q(0.99),
        late_max_ms: v[v.len() - 1],
    }
}

/// How a start goes.
#[derive(Clone, Copy, Debug)]
pub struct StartOptions {
    /// Go with the boats that are ready and answer.
    pub partial: bool,
    /// How long to wait for the boats to become armable, s.
    pub wait_s: f64,
}

impl Default for StartOptions {
    fn default() -> Self {
        StartOptions {
            partial: false,
            wait_s: DEFAULT_START_WAIT_S,
        }
    }
}

/// How long a start waits for boats to become armable by default, s.
pub const DEFAULT_START_WAIT_S: f64 = 45.0;
/// The longest wait a start may ask for, s (a request times out at 60 s).
pub const MAX_START_WAIT_S: f64 = 50.0;

/// Rounds of retries for each of GUIDED and arming at a mission start.
const ENGAGE_ROUNDS: usize = 6;

/// A position older than this (wall clock) is stale: the boat is not
/// planned with it and the safety filter treats it as an obstacle, s.
const STALE_POSITION_S: f64 = 1.5;
/// How large a stale boat's obstacle may grow, m.
const STALE_RADIUS_M: f64 = 3.0;

/// The setpoint for one boat from its guidance (MAVLINK.md): a look-ahead
/// point along the desired velocity (the boat's own position to stop), or
/// velocity + yaw.
pub fn setpoint(resolved: &Resolved, g: &Guidance, o: Observation) -> Setpoint {
    let frame = resolved.frame;
    let (sin, cos) = g.heading_rad.sin_cos();
    let ahead = if g.holding || g.speed_mps < 0.05 {
        0.0
    } else {
        (g.speed_mps * LOOKAHEAD_S).max(1.0)
    };
    // the look-ahead point never leaves the mission's final area: at the
    // edge it is pulled back to the last point inside
    let p = inside_area(
        resolved,
        o.position,
        o.position + Vec2::new(cos, sin) * ahead,
    );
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

/// `to` if it is inside the final area; else the farthest point inside on
/// the way from `from`, or — for a boat already outside (a turn carried it
/// past the edge) — the nearest point of the area's edge, so no setpoint
/// leads out of the area. (Keeping the hull itself off the edge, against
/// its momentum, is the planner's job: a margin for its targets and lanes.)
fn inside_area(resolved: &Resolved, from: Vec2, to: Vec2) -> Vec2 {
    let (w, h) = (
        resolved.cfg.area_final.w / 2.0,
        resolved.cfg.area_final.h / 2.0,
    );
    let rect = [
        Vec2::new(-w, -h),
        Vec2::new(w, -h),
        Vec2::new(w, h),
        Vec2::new(-w, h),
    ];
    let ring: &[Vec2] = resolved.ring.as_deref().unwrap_or(&rect);
    let inside = |p: Vec2| crate::planner::grid::point_in_polygon(p, ring);
    if inside(to) {
        return to;
    }
    if !inside(from) {
        return nearest_on_ring(ring, to);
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

/// The point of a closed ring's edges nearest to `p`.
fn nearest_on_ring(ring: &[Vec2], p: Vec2) -> Vec2 {
    let mut best = (f64::INFINITY, p);
    for k in 0..ring.len() {
        let (a, b) = (ring[k], ring[(k + 1) % ring.len()]);
        let ab = b - a;
        let t = if ab.norm_squared() > 0.0 {
            ((p - a).dot(&ab) / ab.norm_squared()).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let q = a + ab * t;
        let d = (q - p).norm();
        if d < best.0 {
            best = (d, q);
        }
    }
    best.1
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mission::spec::{AreaSpec, FleetSpec};

    fn square_mission(guidance: GuidanceStyle) -> Resolved {
        MissionSpec {
            name: "t".into(),
            origin: Some(LatLon::new(22.5, 113.9)),
            area: AreaSpec::Rectangle {
                initial: crate::planner::Extent::square(50.0),
                final_: crate::planner::Extent::square(50.0),
                growth: 0.0,
            },
            fleet: FleetSpec::All,
            planner: Default::default(),
            method: crate::planner::Method::Central,
            completion: None,
            guidance,
            stall_s: None,
        }
        .resolve()
        .unwrap()
    }

    /// At the edge, heading out at full speed: the setpoint stays inside
    /// the area (it was 6 m past it, the boats' tracks 5–7 m out).
    #[test]
    fn setpoints_stay_inside_the_area() {
        for style in [GuidanceStyle::Position, GuidanceStyle::Velocity] {
            let r = square_mission(style);
            let o = Observation {
                position: Vec2::new(23.0, 0.0),
                velocity: Vec2::new(2.0, 0.0),
                heading_rad: 0.0,
            };
            let g = Guidance {
                velocity: [2.0, 0.0],
                heading_rad: 0.0,
                speed_mps: 2.0,
                target: [30.0, 0.0],
                holding: false,
            };
            let reached = match setpoint(&r, &g, o) {
                Setpoint::Position(p) => {
                    let (e, _) = r.frame.to_local(p);
                    e
                }
                Setpoint::Velocity { east, .. } => 23.0 + east * LOOKAHEAD_S,
            };
            assert!(reached <= 25.0 + 1e-6, "{style:?}: {reached}");
            assert!(
                reached > 24.5,
                "{style:?}: it still goes to the edge: {reached}"
            );
            // a boat a turn carried 1 m past the edge is sent back to it
            let o3 = Observation {
                position: Vec2::new(26.0, 0.0),
                ..o
            };
            match setpoint(&r, &g, o3) {
                Setpoint::Position(p) => {
                    let (e, _) = r.frame.to_local(p);
                    assert!((e - 25.0).abs() < 1e-6, "{e}");
                }
                Setpoint::Velocity { east, .. } => assert!(east <= 0.0, "{east}"),
            }
            // inside, away from the edge: unchanged
            let o2 = Observation {
                position: Vec2::new(0.0, 0.0),
                ..o
            };
            if let Setpoint::Position(p) = setpoint(&r, &g, o2) {
                let (e, _) = r.frame.to_local(p);
                assert!((e - 6.0).abs() < 1e-6);
            }
        }
    }
}
