//! A start, as one bounded transaction against the fleet and the store.
//!
//! - it holds the mission (a second start, a PUT, a DELETE get 409 at
//!   once) and claims its boats before the first command (I1);
//! - everything it changes on a boat is written down before it is sent
//!   ([`Undo`]), and a start that fails, is cut short by its budget or by
//!   a STOP ALL puts back exactly that and nothing else (I2, I6);
//! - it has a budget shorter than the request's timeout: an operator told
//!   "error" is never followed by a start that completes later (I6);
//! - it records exactly the stored version it checked (I1).

use std::sync::Mutex;
use std::time::Duration;

use tokio::time::Instant;

use super::MissionError;
use super::engage::{self, Before, StartOptions};
use super::events::{MissionEvent, Published};
use super::fence::{self, Kept};
use super::lease::Claim;
use super::manager::{Missions, spec_of};
use super::spec::{MissionSpec, Resolved};
use super::tick::Restored;
use crate::link::rover;
use crate::planner::Planner;

/// The most a start may take, s: under the request's 60 s timeout, so
/// that the answer the operator gets is the outcome. Of it, the boats'
/// part may take [`ENGAGE_BUDGET_S`] and putting them back after a
/// failure [`UNDO_BUDGET_S`]; what the undo could not finish in its time
/// is an open obligation, done by the promise keeper as soon as the boat
/// answers (I5).
pub const START_BUDGET_S: f64 = ENGAGE_BUDGET_S + UNDO_BUDGET_S;
const ENGAGE_BUDGET_S: f64 = 50.0;
const UNDO_BUDGET_S: f64 = 6.0;

/// What a start has changed on the boats so far.
#[derive(Default)]
pub(super) struct Undo {
    /// Boats it sent GUIDED or an arm to, as they were found.
    engaged: Mutex<Vec<Before>>,
    /// Boats it sent our fence to, with their own.
    fenced: Mutex<Vec<Kept>>,
    /// Its boats, leased until the undo is done.
    claim: Mutex<Option<Claim>>,
    /// The obligations it wrote to put modes back (a crash mid-start
    /// leaves them to the next server; the run takes them over).
    modes: Mutex<Vec<i64>>,
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

impl Undo {
    /// Puts back what the start changed: fences first (while the boats
    /// are still ours), then modes and arming. After a STOP ALL the boats
    /// are HOLDing: they keep HOLD (and are disarmed if they were found so).
    async fn run(&self, m: &Missions, id: i64, stopped: bool) {
        let fleet = m.fleet();
        let fenced = std::mem::take(&mut *lock(&self.fenced));
        let mut engaged = std::mem::take(&mut *lock(&self.engaged));
        if stopped {
            for (_, before) in engaged.iter_mut() {
                let armed = before.is_some_and(|b| b.1);
                *before = Some((rover::HOLD, armed));
            }
        }
        // every boat at once, each recorded as soon as it is done: a boat
        // that does not answer holds up no other (what the budget cuts off
        // stays owed)
        let (store, bus) = (m.store(), m.bus());
        let fences = fenced.iter().map(|k| async move {
            let failed = match fence::restore_one(fleet, k.sysid, k.own.clone()).await {
                Ok(()) => Vec::new(),
                Err(e) => vec![(k.sysid, e)],
            };
            let _ =
                super::promises::settle(store, bus, id, None, "fence", &[k.sysid], &failed).await;
        });
        let modes = engaged.iter().map(|&(s, before)| async move {
            let failed = match engage::restore_one(fleet, s, before).await {
                Ok(()) => Vec::new(),
                Err(e) => vec![(s, e)],
            };
            let _ = super::promises::settle(store, bus, id, None, "mode", &[s], &failed).await;
        });
        futures_util::future::join(
            futures_util::future::join_all(fences),
            futures_util::future::join_all(modes),
        )
        .await;
        // the boats are free only now
        lock(&self.claim).take();
    }
}

/// The error of a start or resume that a STOP ALL overtook.
pub(super) fn stopped() -> MissionError {
    MissionError::Conflict(
        "STOP ALL was pressed while it started: the boats hold, nothing else was changed; start again"
            .into(),
    )
}

/// What the boats' part of a start hands to its recording.
struct Engaged {
    resolved: Resolved,
    /// The area as planned for the boats' accuracy (built once, checked).
    area: crate::planner::grid::Area,
    spec: MissionSpec,
    sysids: Vec<u8>,
    fenced: fence::Fenced,
    updated_ms: i64,
    /// The obligations its fences wrote down.
    owed: Vec<i64>,
}

impl Missions {
    /// Starts a draft mission: waits up to `opts.wait_s` for its boats to be
    /// armable (reporting progress and who holds it back), then engages
    /// them; with `opts.partial`, it goes with the boats that are ready and
    /// answer (the others are left, or put back, as they were).
    #[tracing::instrument(name = "start", skip(self, opts), fields(mission = id))]
    pub async fn start(&self, id: i64, opts: StartOptions) -> Result<(), MissionError> {
        let _busy = self.leases().begin(id, "starting")?;
        let epoch = self.stop_epoch();
        let undo = Undo::default();
        let budget = Duration::from_secs_f64(ENGAGE_BUDGET_S);
        let boats = tokio::time::timeout(budget, self.engage_for(id, opts, epoch, &undo)).await;
        let e = match boats {
            Ok(Ok(done)) => match self.record_start(id, epoch, done, &undo).await {
                Ok(()) => return Ok(()),
                Err(e) => e,
            },
            Ok(Err(e)) => e,
            Err(_) => MissionError::Vessel(format!(
                "the start did not complete within {ENGAGE_BUDGET_S:.0} s; every boat was put back as it was"
            )),
        };
        let undo_for = Duration::from_secs_f64(UNDO_BUDGET_S);
        let stopped = self.stop_epoch() != epoch;
        if tokio::time::timeout(undo_for, undo.run(self, id, stopped))
            .await
            .is_err()
        {
            tracing::warn!(
                mission = id,
                "a failed start's undo was cut off at its budget: the promise keeper finishes it"
            );
        }
        lock(&undo.claim).take();
        Err(e)
    }

    /// The boats' part of a start: checks, the claim, readiness, GUIDED and
    /// armed, the fence.
    async fn engage_for(
        &self,
        id: i64,
        opts: StartOptions,
        epoch: u64,
        undo: &Undo,
    ) -> Result<Engaged, MissionError> {
        let began = Instant::now();
        let row = self.row(id).await?;
        if self.is_active(id) {
            return Err(MissionError::Conflict(format!(
                "mission {id} is running, only a draft can be started"
            )));
        }
        row.state
            .apply(crate::vocab::Lifecycle::Start)
            .map_err(|c| MissionError::Conflict(c.message(id)))?;
        let spec = spec_of(&row.spec)?;
        let mut resolved = spec.resolve_off_thread().await?;
        let fleet = self.fleet();
        let sysids = engage::fleet_for(fleet, &self.leases().leased(), &spec)?;
        let sysids = engage::near_enough(fleet, &resolved, sysids, opts.partial)?;
        resolved.check_tick(sysids.len(), self.speedup())?;
        // the boats are this start's before anything is sent to them
        let claim = self.leases().claim(id, &sysids)?;
        let sysids = engage::wait_ready(fleet, self.bus(), id, &sysids, opts).await?;
        claim.narrow(&sysids);
        *lock(&undo.claim) = Some(claim);
        let area = engage::plan_for_accuracy(&mut resolved, fleet, &sysids)?;
        if self.stop_epoch() != epoch {
            return Err(stopped());
        }
        // how the boats were found, written down before anything is sent
        // (carried from an earlier start that a crash cut off)
        let mut before = engage::states(fleet, &sysids);
        for o in self.store().open_obligations().await? {
            if o.kind == "mode"
                && let Some(b) = before.iter_mut().find(|b| b.0 == o.sysid)
                && let Ok(found) = serde_json::from_str(&o.payload)
            {
                b.1 = found;
            }
        }
        let payloads: Vec<(u8, String)> = before
            .iter()
            .map(|(s, b)| (*s, serde_json::to_string(b).unwrap_or_default()))
            .collect();
        let ids = self.store().owe("mode", id, &payloads).await?;
        lock(&undo.modes).extend(ids);
        lock(&undo.engaged).extend(before);
        // an autopilot still settling may refuse to arm: tried again until
        // the start's wait is over
        let wait = Duration::from_secs_f64(opts.wait_s.clamp(0.0, engage::MAX_START_WAIT_S));
        let sysids = engage::engage(fleet, &sysids, opts.partial, Some(began + wait)).await?;
        if let Some(c) = lock(&undo.claim).as_ref() {
            c.narrow(&sysids);
        }
        lock(&undo.engaged).retain(|(s, _)| sysids.contains(s));
        if self.stop_epoch() != epoch {
            return Err(stopped());
        }
        let (fenced, owed) = self.fence_for(id, &resolved, &sysids, undo).await?;
        if fence::required(&resolved) && !fenced.refused.is_empty() {
            return Err(MissionError::Vessel(fence::refusals(&fenced.refused)));
        }
        if self.stop_epoch() != epoch {
            return Err(stopped());
        }
        Ok(Engaged {
            resolved,
            area,
            spec,
            sysids,
            fenced,
            updated_ms: row.updated_ms,
            owed,
        })
    }

    /// Our fence on the boats: each one's own read (or what an earlier
    /// run still owes it), written down as owed, then ours sent. Returns
    /// what was done and the obligations written.
    async fn fence_for(
        &self,
        id: i64,
        resolved: &Resolved,
        sysids: &[u8],
        undo: &Undo,
    ) -> Result<(fence::Fenced, Vec<i64>), MissionError> {
        let fleet = self.fleet();
        let owed = self.owed_fences().await?;
        let Some((kept, read)) = fence::read_own(fleet, resolved, sysids, &owed).await else {
            return Ok((fence::Fenced::default(), Vec::new()));
        };
        let payloads: Vec<(u8, String)> = kept
            .iter()
            .map(|k| (k.sysid, serde_json::to_string(&k.own).unwrap_or_default()))
            .collect();
        let ids = self.store().owe("fence", id, &payloads).await?;
        let fenced = fence::put_ours(fleet, resolved, kept.clone(), read, &undo.fenced).await;
        // boats that refused ours and have their own back owe nothing
        let back: Vec<Kept> = kept
            .into_iter()
            .filter(|k| !fenced.kept.iter().any(|f| f.sysid == k.sysid))
            .filter(|k| !lock(&undo.fenced).iter().any(|f| f.sysid == k.sysid))
            .collect();
        let back: Vec<u8> = back.iter().map(|k| k.sysid).collect();
        let _ =
            super::promises::settle(self.store(), self.bus(), id, None, "fence", &back, &[]).await;
        Ok((fenced, ids))
    }

    /// The start recorded (the version it checked, or nothing) and its
    /// loop spawned with the claim.
    async fn record_start(
        &self,
        id: i64,
        epoch: u64,
        done: Engaged,
        undo: &Undo,
    ) -> Result<(), MissionError> {
        let Engaged {
            resolved,
            area,
            spec,
            sysids,
            fenced,
            updated_ms,
            owed,
        } = done;
        let vessels = serde_json::to_string(&sysids).unwrap_or_default();
        let modes = lock(&undo.modes).clone();
        let kept = fence::to_json(&fenced.kept);
        let run_id = match self
            .store()
            .start_run(id, &vessels, &kept, updated_ms, &modes)
            .await?
        {
            Some(run) => run,
            None => {
                return Err(MissionError::Conflict(format!(
                    "mission {id} changed meanwhile (edited, deleted or started elsewhere); every boat was put back as it was"
                )));
            }
        };
        self.store().owed_by_run(&owed, run_id).await?;
        let started = MissionEvent::Started {
            vessels: sysids.clone(),
            method: spec.method,
        };
        self.bus()
            .publish(Published::mission(id, started).in_run(run_id, None));
        if fenced.items > 0 {
            let event = MissionEvent::Fence {
                vessels: fenced.vessels(),
                items: fenced.items,
                refused: fenced
                    .refused
                    .iter()
                    .map(|(s, e)| format!("vessel {s}: {e}"))
                    .collect(),
            };
            self.bus()
                .publish(Published::mission(id, event).in_run(run_id, None));
        }
        let planner = Planner::with_area(resolved.cfg.clone(), spec.method, area, sysids.len());
        let from = Restored {
            fences: fenced.kept,
            ..Restored::start()
        };
        let claim = lock(&undo.claim)
            .take()
            .ok_or_else(|| MissionError::Internal("a start without its claim".into()))?;
        // the run owns what the start changed now
        lock(&undo.engaged).clear();
        lock(&undo.fenced).clear();
        self.spawn_loop(id, run_id, resolved, planner, sysids, from, claim, epoch);
        tracing::info!(mission = id, run = run_id, "mission started");
        Ok(())
    }
}
