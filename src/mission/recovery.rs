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
use crate::vocab::MissionState;

impl Missions {
    /// After a restart: missions that were running or paused become
    /// interrupted (an operator resumes them), and their boats are told to
    /// LOITER as soon as they are heard, so none drives on a stale setpoint.
    ///
    /// Nothing else comes first (I8): no stored mission is validated or
    /// resolved before the interrupted boats are told to LOITER; that is
    /// [`Missions::validate_stored`], run after.
    pub async fn recover(&self) -> Result<Vec<i64>, MissionError> {
        let store = self.store();
        let mut ids = Vec::new();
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
                    let leases = self.leases().clone();
                    let task = tokio::spawn(loiter_as_heard(self.fleet().clone(), leases, sysids));
                    // a resume ends it: it must never LOITER a boat the
                    // resumed mission has just engaged
                    self.track_recovery(m.id, task);
                }
                if st == MissionState::Interrupted {
                    continue;
                }
                let why = Some("the server stopped while the mission ran");
                store
                    .transition(m.id, &[st], MissionState::Interrupted, why)
                    .await?;
                if let Some(run) = &run {
                    store
                        .set_run_state(run.id, MissionState::Interrupted)
                        .await?;
                }
                let reason = "server restarted; resume to continue".to_string();
                self.bus().publish(Published::mission(
                    m.id,
                    MissionEvent::Interrupted { reason },
                ));
                ids.push(m.id);
            }
        }
        Ok(ids)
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

/// After a restart, LOITERs each of `sysids` as soon as it is heard (up to
/// 2 min), unless a mission has leased it since (a boat of an aborted
/// interrupted mission may be in another mission's start by then).
async fn loiter_as_heard(fleet: Fleet, leases: std::sync::Arc<Leases>, sysids: Vec<u8>) {
    let deadline = Instant::now() + Duration::from_secs(120);
    let mut left = sysids;
    while !left.is_empty() && Instant::now() < deadline {
        left.retain(|s| leases.owner(*s).is_none());
        // every boat heard now, at once
        let (heard, still): (Vec<u8>, Vec<u8>) = left
            .iter()
            .partition(|&&s| fleet.view(s).is_some_and(|v| v.link_ok()));
        // only a boat still GUIDED drives on a stale setpoint: one in any
        // other mode was stopped or taken meanwhile, and is left so
        let heard: Vec<u8> = heard
            .into_iter()
            .filter(|&s| {
                fleet
                    .view(s)
                    .is_some_and(|v| v.mode == crate::link::rover::GUIDED)
            })
            .collect();
        for (s, e) in engage::loiter(&fleet, &heard).await {
            tracing::warn!(sysid = s, error = %e, "could not LOITER a boat of an interrupted mission");
        }
        left = still;
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
}
