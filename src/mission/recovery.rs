//! After a restart: what was running becomes interrupted (an operator
//! resumes it), its boats are told to LOITER as soon as they are heard, and
//! a stored mission that no longer validates is failed with the reason.

use std::time::{Duration, Instant};

use super::MissionError;
use super::engage;
use super::events::{MissionEvent, Outcome, Published};
use super::fleet::Fleet;
use super::manager::{Missions, spec_of};
use crate::vocab::MissionState;

impl Missions {
    /// After a restart: missions that were running or paused become
    /// interrupted (an operator resumes them), and their boats are told to
    /// LOITER as soon as they are heard, so none drives on a stale setpoint.
    pub async fn recover(&self) -> Result<Vec<i64>, MissionError> {
        self.fail_invalid().await?;
        let store = self.store();
        let mut ids = Vec::new();
        for st in [MissionState::Running, MissionState::Paused] {
            for m in store.missions_in(st).await? {
                let why = Some("the server stopped while the mission ran");
                store
                    .transition(m.id, &[st], MissionState::Interrupted, why)
                    .await?;
                if let Some(run) = store.latest_run(m.id).await? {
                    store
                        .set_run_state(run.id, MissionState::Interrupted)
                        .await?;
                    let mut sysids: Vec<u8> =
                        serde_json::from_str(&run.vessels).unwrap_or_default();
                    // a boat an operator had taken out is theirs: left alone
                    let out = store.out_of_run(run.id).await?;
                    sysids.retain(|s| !out.iter().any(|(o, _)| o == s));
                    let task = tokio::spawn(loiter_as_heard(self.fleet().clone(), sysids));
                    // a resume or an abort ends it: it must never LOITER a
                    // boat the resumed mission has just engaged
                    self.track_recovery(m.id, task);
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
    /// neither startup nor a later start or resume trips over it.
    async fn fail_invalid(&self) -> Result<(), MissionError> {
        let store = self.store();
        for st in MissionState::ALL.into_iter().filter(|s| !s.is_terminal()) {
            for m in store.missions_in(st).await? {
                let Err(e) = spec_of(&m.spec).and_then(|s| s.resolve().map_err(Into::into)) else {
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
/// 2 min).
async fn loiter_as_heard(fleet: Fleet, sysids: Vec<u8>) {
    let deadline = Instant::now() + Duration::from_secs(120);
    let mut left = sysids;
    while !left.is_empty() && Instant::now() < deadline {
        // every boat heard now, at once
        let (heard, still): (Vec<u8>, Vec<u8>) = left
            .iter()
            .partition(|&&s| fleet.view(s).is_some_and(|v| v.link_ok()));
        for (s, e) in engage::loiter(&fleet, &heard).await {
            tracing::warn!(sysid = s, error = %e, "could not LOITER a boat of an interrupted mission");
        }
        left = still;
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
}
