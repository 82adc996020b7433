//! The end of a run: its boats parked, its fences put back, and all of
//! it recorded before the loop lets the boats go.

use std::time::Duration;

use super::{Control, End};
use crate::mission::events::{MissionEvent, Outcome};
use crate::mission::fence;
use crate::vocab::MissionState;

impl Control {
    /// The end of a run: boats LOITER, a last snapshot, the report and the
    /// state stored, a last status.
    pub(super) async fn finish(&mut self, end: &End) {
        // a boat the end could not reach is owed its LOITER when it is
        // heard again (I2, I5): written down before the loop lets it go
        let missed: Vec<(u8, String)> = self
            .loiter_ours()
            .await
            .into_iter()
            .map(|(s, mode)| (s, serde_json::json!([mode, true]).to_string()))
            .collect();
        let (store, bus, id) = (&self.deps.store, &self.deps.bus, self.id);
        if !missed.is_empty() {
            durably(id, "the boats the end missed", || {
                store.owe("mode", id, &missed)
            })
            .await;
        }
        let failed = fence::restore(&self.deps.fleet, &self.run.fences).await;
        let run = Some(self.run_id);
        let boats: Vec<u8> = self.run.fences.iter().map(|k| k.sysid).collect();
        durably(id, "the fences put back", || {
            crate::mission::promises::settle(store, bus, id, run, "fence", &boats, &failed)
        })
        .await;
        self.snapshot(self.run.t);
        let (st, error) = match end {
            End::Completed => (MissionState::Completed, None),
            End::Aborted => (MissionState::Aborted, None),
            End::Failed(why) => (MissionState::Failed, Some(why.clone())),
        };
        let report = self.report(st);
        let outcome = Outcome {
            error: error.clone(),
            coverage: Some(self.run.planner.coverage().of_final),
        };
        let event = match st {
            MissionState::Completed => MissionEvent::Completed(outcome),
            MissionState::Aborted => MissionEvent::Aborted(outcome),
            _ => MissionEvent::Failed(outcome),
        };
        self.publish(None, event, self.run.t);
        let store = &self.deps.store;
        let report = serde_json::to_string(&report).unwrap_or_default();
        let (run_id, why, report) = (self.run_id, error.as_deref(), report.as_str());
        // the end is recorded before the loop lets its boats go: until
        // then they stay leased, and nothing else may take them
        durably(id, "the end of the run", || async move {
            store.flush().await?;
            store.end_run(run_id, st, report).await?;
            let from = [MissionState::Running, MissionState::Paused];
            store.transition(id, &from, st, why).await?;
            Ok(())
        })
        .await;
        let mut s = self.status_now();
        s.state = st;
        s.error = error;
        let _ = self.status.send(s);
        tracing::info!(mission = self.id, state = %st, t = self.run.t, "mission ended");
    }
}

/// A write the end of a run must not lose, tried until the store takes it
/// (a full disk): 250 ms after a failure, doubling to 5 s.
async fn durably<T, F, Fut>(mission: i64, what: &str, mut write: F)
where
    F: FnMut() -> Fut,
    Fut: std::future::Future<Output = Result<T, crate::store::StoreError>>,
{
    let mut pause = Duration::from_millis(250);
    while let Err(e) = write().await {
        tracing::error!(mission, error = %e, "{what} could not be recorded: trying again");
        tokio::time::sleep(pause).await;
        pause = (pause * 2).min(Duration::from_secs(5));
    }
}
