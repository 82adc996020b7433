//! After a restart: what was running becomes interrupted (an operator
//! resumes it), its boats are told to LOITER as soon as they are heard, and
//! a stored mission that no longer validates is failed with the reason.

use std::time::Duration;

use tokio::time::Instant;

use super::MissionError;
use super::engage;
use super::events::{MissionEvent, Outcome, Published};
use super::fleet::Fleet;
use super::lease::Leases;
use super::manager::{Missions, spec_of};
use crate::link::rover::{GUIDED, LOITER};
use crate::vocab::MissionState;

impl Missions {
    /// After a restart: missions that were running or paused become
    /// interrupted (an operator resumes them), and their boats are told to
    /// LOITER as soon as they are heard, so none drives on a stale setpoint.
    ///
    /// Nothing else comes first (I8): no stored mission is validated or
    /// resolved before the interrupted boats are told to LOITER; that is
    /// [`Missions::validate_stored`], run after.
    ///
    /// The LOITERs come first for every mission, from reads only; then the
    /// states are written, each mission's on its own: a write that fails (a
    /// full disk) neither keeps a later mission's boats from their LOITER
    /// nor the other missions from being marked, and is tried again in the
    /// background until it is done. An error only if the store cannot be
    /// read.
    pub async fn recover(&self) -> Result<Vec<i64>, MissionError> {
        let store = self.store();
        // what the crash left queued, if the disk takes it in a moment; if
        // not, a take-out not written yet is not seen and that boat is
        // LOITERed as its mission's: the safe side
        let flushed = tokio::time::timeout(Duration::from_secs(1), store.flush()).await;
        if !matches!(flushed, Ok(Ok(()))) {
            tracing::warn!(
                "recovery reads the store without the rows still queued (the disk takes no writes)"
            );
        }
        let mut found = Vec::new();
        // an interrupted one too: a crash soon after a restart may have cut
        // its boats' LOITER off
        for st in [
            MissionState::Running,
            MissionState::Paused,
            MissionState::Interrupted,
        ] {
            for m in store.missions_in(st).await? {
                let run = store.latest_run(m.id).await?;
                if let Some(run) = &run {
                    let mut sysids: Vec<u8> =
                        serde_json::from_str(&run.vessels).unwrap_or_default();
                    // a boat an operator had taken out is theirs: left alone
                    let out = store.out_of_run(run.id).await?;
                    sysids.retain(|s| !out.iter().any(|(o, _)| o == s));
                    self.park_as_heard(m.id, sysids, LOITER);
                }
                if st != MissionState::Interrupted {
                    found.push((m.id, st, run.map(|r| r.id)));
                }
            }
        }
        let mut ids = Vec::new();
        let mut unmarked = Vec::new();
        for (id, st, run) in found {
            ids.push(id);
            if let Err(e) = self.mark_interrupted(id, st, run).await {
                tracing::error!(mission = id, error = %e, "could not mark an interrupted mission (its boats are LOITERed all the same): trying again");
                unmarked.push((id, st, run));
            }
        }
        if !unmarked.is_empty() {
            // a full disk: marked as soon as the store takes writes again
            // (such a mission cannot be resumed before: it is not
            // interrupted yet, and it has no loop)
            let m = self.clone();
            tokio::spawn(async move {
                while !unmarked.is_empty() {
                    tokio::time::sleep(Duration::from_secs(2)).await;
                    let mut left = Vec::new();
                    for (id, st, run) in unmarked {
                        if m.mark_interrupted(id, st, run).await.is_err() {
                            left.push((id, st, run));
                        }
                    }
                    unmarked = left;
                }
            });
        }
        Ok(ids)
    }

    /// Parks `boats` of mission `id` in `mode` as each is heard (see
    /// [`park_as_heard`]), in the background; a resume or an abort of the
    /// mission ends it (it must never park a boat the resumed mission has
    /// just engaged), and so does STOP ALL, which hands on the boats it
    /// did not reach in its own mode.
    pub(super) fn park_as_heard(&self, id: i64, boats: Vec<u8>, mode: u32) {
        let (fleet, leases) = (self.fleet().clone(), self.leases().clone());
        let task = tokio::spawn(park_as_heard(fleet, leases, boats.clone(), mode));
        self.track_recovery(id, task, boats);
    }

    async fn mark_interrupted(
        &self,
        id: i64,
        st: MissionState,
        run: Option<i64>,
    ) -> Result<(), MissionError> {
        let store = self.store();
        let why = Some("the server stopped while the mission ran");
        // an operator may have aborted it meanwhile (a mark that waited
        // for the disk): that stands
        if !store
            .transition(id, &[st], MissionState::Interrupted, why)
            .await?
        {
            return Ok(());
        }
        if let Some(run) = run {
            store.set_run_state(run, MissionState::Interrupted).await?;
        }
        let reason = "server restarted; resume to continue".to_string();
        self.bus()
            .publish(Published::mission(id, MissionEvent::Interrupted { reason }));
        Ok(())
    }

    /// A stored mission that no longer passes validation (written by an
    /// older version, or by hand) is marked failed with the reason, so
    /// neither a later start nor a resume trips over it. Each is resolved
    /// on a blocking thread.
    pub async fn validate_stored(&self) -> Result<(), MissionError> {
        let store = self.store();
        for st in MissionState::ALL.into_iter().filter(|s| !s.is_terminal()) {
            for m in store.missions_in(st).await? {
                let checked = match spec_of(&m.spec) {
                    Ok(spec) => spec
                        .resolve_off_thread()
                        .await
                        .map(|_| ())
                        .map_err(Into::into),
                    Err(e) => Err(e),
                };
                let Err(e) = checked else {
                    continue;
                };
                let why = format!("the stored mission is no longer valid: {e}");
                tracing::error!(mission = m.id, error = %why, "stored mission refused");
                store
                    .transition(m.id, &[st], MissionState::Failed, Some(&why))
                    .await?;
                if let Some(run) = store.latest_run(m.id).await?
                    && run.ended_ms.is_none()
                {
                    store.end_run(run.id, MissionState::Failed, "{}").await?;
                }
                let failed = MissionEvent::Failed(Outcome {
                    error: Some(why),
                    coverage: None,
                });
                self.bus().publish(Published::mission(m.id, failed));
            }
        }
        Ok(())
    }
}

/// How long after a restart a boat of an interrupted mission is still
/// parked when it is first heard, s: a boat out of range that long has
/// had its own GCS failsafe (it heard no heartbeat), so it is no longer
/// GUIDED on our setpoint.
const PARK_AS_HEARD_S: u64 = 15 * 60;

/// After a restart, puts each of `sysids` in `mode` (LOITER; HOLD or RTL
/// once an operator pressed STOP ALL or RTL all) as soon as it is heard
/// (up to [`PARK_AS_HEARD_S`]), unless a mission has leased it since (a
/// boat of an aborted interrupted mission may be in another mission's
/// start by then). A command that fails (the link dropped before the
/// answer) is tried again the next time the boat is heard.
async fn park_as_heard(fleet: Fleet, leases: std::sync::Arc<Leases>, sysids: Vec<u8>, mode: u32) {
    let deadline = Instant::now() + Duration::from_secs(PARK_AS_HEARD_S);
    let mut left = sysids;
    while !left.is_empty() && Instant::now() < deadline {
        left.retain(|s| leases.owner(*s).is_none());
        // every boat heard now, at once
        let (heard, mut still): (Vec<u8>, Vec<u8>) = left
            .iter()
            .partition(|&&s| fleet.view(s).is_some_and(|v| v.link_ok()));
        // only a boat still GUIDED drives on a stale setpoint: one in any
        // other mode was stopped or taken meanwhile, and is left so
        let heard: Vec<u8> = heard
            .into_iter()
            .filter(|&s| fleet.view(s).is_some_and(|v| v.mode == GUIDED))
            .collect();
        for (s, e) in engage::park(&fleet, &heard, mode).await {
            tracing::warn!(sysid = s, error = %e, "could not park a boat of an interrupted mission: tried again when it is heard");
            still.push(s);
        }
        left = still;
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
}
