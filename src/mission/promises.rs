//! Promises kept (I5): what a mission must undo on a boat — its own
//! geofence; its mode and arming while a start is under way — is an
//! obligation in the store from before our fence is sent
//! until it is met or an operator waives it. A run's end, a failed start
//! and an abort try it once; what they could not do is an event
//! (`fence_not_restored`) and is tried again whenever the boat is heard
//! and no mission leases it, across restarts, with a growing pause between
//! tries. A mission whose run owes something cannot be deleted.

use std::collections::{HashMap, HashSet};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use tokio::time::Instant;

use super::MissionError;
use super::events::{EventBus, MissionEvent, Published};
use super::fence::{self, Kept};
use super::manager::Missions;
use crate::link::own_fence::OwnFence;
use crate::store::{ObligationRow, Store, StoreError};
use crate::vocab::MissionState;

/// The first pause between two tries of one obligation, s; it doubles
/// after each failed try, up to [`MAX_RETRY_S`].
const FIRST_RETRY_S: f64 = 2.0;
const MAX_RETRY_S: f64 = 60.0;

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

/// After `kind` (`fence`, `mode`) was put back (or not) on `boats` at the
/// end of a run or a failed start of `mission`: met obligations are
/// closed, the others stay open with the reason, as an event. An error if
/// the store did not take it (a full disk): the caller may try again, or
/// leave it to the keeper, which tries every open obligation again.
pub async fn settle(
    store: &Store,
    bus: &EventBus,
    mission: i64,
    run: Option<i64>,
    kind: &str,
    boats: &[u8],
    failed: &[(u8, String)],
) -> Result<(), StoreError> {
    if boats.is_empty() {
        return Ok(());
    }
    let open = store.open_obligations().await.inspect_err(|e| {
        tracing::error!(error = %e, "obligations could not be read: they are tried again later");
    })?;
    for &s in boats {
        let Some(o) = open
            .iter()
            .find(|o| o.sysid == s && o.kind == kind && o.mission_id == Some(mission))
        else {
            continue;
        };
        let error = failed.iter().find(|(b, _)| *b == s).map(|(_, e)| e);
        store
            .obligation_tried(o.id, error.map(String::as_str))
            .await
            .inspect_err(|e| {
                tracing::error!(error = %e, obligation = o.id, "an obligation's try was not recorded");
            })?;
        if let Some(error) = error {
            let event = not_met(kind, error.clone(), o.tries + 1);
            let mut p = Published::mission(mission, event).boat(Some(s));
            if let Some(r) = run {
                p = p.in_run(r, None);
            }
            bus.publish(p);
        }
    }
    Ok(())
}

/// The event of a try that did not meet an obligation.
fn not_met(kind: &str, error: String, tries: i64) -> MissionEvent {
    match kind {
        "fence" => MissionEvent::FenceNotRestored { error, tries },
        _ => MissionEvent::Error {
            action: "put back as it was found".into(),
            error,
        },
    }
}

impl Missions {
    /// What earlier runs still owe the boats: their own fences (a boat
    /// with one open may carry our old fence now; it is not its own).
    pub(super) async fn owed_fences(&self) -> Result<Vec<Kept>, MissionError> {
        let open = self.store().open_obligations().await?;
        Ok(open
            .iter()
            .filter(|o| o.kind == "fence")
            .filter_map(|o| {
                let own: OwnFence = serde_json::from_str(&o.payload).ok()?;
                Some(Kept {
                    sysid: o.sysid,
                    own,
                })
            })
            .collect())
    }

    /// Every open obligation.
    pub async fn obligations(&self) -> Result<Vec<ObligationRow>, MissionError> {
        Ok(self.store().open_obligations().await?)
    }

    /// An operator gives up an obligation (the boat's own fence will not
    /// be put back by us); an event says who.
    pub async fn waive(&self, id: i64, by: &str) -> Result<ObligationRow, MissionError> {
        let o = self
            .store()
            .waive_obligation(id, by)
            .await?
            .ok_or_else(|| MissionError::Conflict(format!("obligation {id} is not open")))?;
        let event = MissionEvent::ObligationWaived {
            obligation: id,
            by: by.to_string(),
        };
        let p = match o.mission_id {
            Some(m) => Published::mission(m, event),
            None => Published::global(None, event),
        };
        self.bus().publish(p.boat(Some(o.sysid)));
        tracing::warn!(obligation = id, sysid = o.sysid, by, "obligation waived");
        Ok(o)
    }

    /// Tries every open obligation whose boat is heard and leased by no
    /// mission, each after its pause; runs until the task is dropped.
    pub async fn keep_promises(self) {
        // each try runs on its own: a boat that never answers (its try
        // lasts to its deadline) holds up no other boat's promise
        let next: Arc<Mutex<HashMap<i64, Instant>>> = Arc::default();
        let busy: Arc<Mutex<HashSet<i64>>> = Arc::default();
        let mut tick = tokio::time::interval(Duration::from_secs(1));
        tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        loop {
            tick.tick().await;
            let open = match self.store().open_obligations().await {
                Ok(o) => o,
                Err(e) => {
                    tracing::warn!(error = %e, "obligations could not be read");
                    continue;
                }
            };
            lock(&next).retain(|id, _| open.iter().any(|o| o.id == *id));
            let now = Instant::now();
            let due: Vec<ObligationRow> = open
                .into_iter()
                .filter(|o| lock(&next).get(&o.id).is_none_or(|t| *t <= now))
                .filter(|o| !lock(&busy).contains(&o.id))
                .filter(|o| self.leases().owner(o.sysid).is_none())
                .filter(|o| self.fleet().view(o.sysid).is_some_and(|v| v.link_ok()))
                .collect();
            for o in due {
                // a mission still to be resumed keeps our fence on its boats
                let active = match o.mission_id {
                    Some(m) => self
                        .store()
                        .mission(m)
                        .await
                        .ok()
                        .flatten()
                        .is_some_and(|r| !r.state.is_terminal() && r.state != MissionState::Draft),
                    None => false,
                };
                if active {
                    continue;
                }
                lock(&busy).insert(o.id);
                let (me, next, busy) = (self.clone(), next.clone(), busy.clone());
                tokio::spawn(async move {
                    let r = me.try_obligation(&o).await;
                    let pause =
                        (FIRST_RETRY_S * 2f64.powi(o.tries.clamp(0, 10) as i32)).min(MAX_RETRY_S);
                    lock(&next).insert(o.id, Instant::now() + Duration::from_secs_f64(pause));
                    lock(&busy).remove(&o.id);
                    me.tell_try(&o, r);
                });
            }
        }
    }

    /// The event of one try (a failed retry only now and then: a boat
    /// that never answers must not fill the log).
    fn tell_try(&self, o: &ObligationRow, r: Result<(), String>) {
        let (ok, tries) = (r.is_ok(), o.tries + 1);
        let event = match r {
            Ok(()) if o.kind == "fence" => MissionEvent::FenceRestored { tries },
            Ok(()) => MissionEvent::Operator {
                action: "put back as it was found".into(),
                detail: Some(serde_json::json!({"after_restart": true, "tries": tries})),
            },
            Err(error) => not_met(&o.kind, error, tries),
        };
        if ok || tries <= 3 || tries % 10 == 0 {
            let p = match o.mission_id {
                Some(m) => Published::mission(m, event),
                None => Published::global(None, event),
            };
            self.bus().publish(p.boat(Some(o.sysid)));
        }
    }

    /// One try: the boat's own fence put back (cleared, uploaded, read
    /// back), recorded either way.
    async fn try_obligation(&self, o: &ObligationRow) -> Result<(), String> {
        let r = match o.kind.as_str() {
            "fence" => match serde_json::from_str::<OwnFence>(&o.payload) {
                Ok(own) => fence::restore_one(self.fleet(), o.sysid, own).await,
                Err(e) => Err(format!("the stored fence does not read: {e}")),
            },
            "mode" => match serde_json::from_str::<Option<(u32, bool)>>(&o.payload) {
                Ok(before) => super::engage::restore_one(self.fleet(), o.sysid, before).await,
                Err(e) => Err(format!("the stored mode does not read: {e}")),
            },
            other => Err(format!("unknown obligation {other:?}")),
        };
        if let Err(e) = self
            .store()
            .obligation_tried(o.id, r.as_ref().err().map(String::as_str))
            .await
        {
            tracing::error!(error = %e, obligation = o.id, "an obligation's try was not recorded");
        }
        r
    }
}
