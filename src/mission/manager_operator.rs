//! What an operator does to a running mission's boats from outside it:
//! takes one out for a command the mission must not undo, and finds the
//! missions a "stop all" pauses.

use std::sync::atomic::Ordering;
use std::time::Duration;

use tokio::time::Instant;

use super::{Cmd, Missions, lock};
use crate::link::CommandError;
use crate::mission::MissionError;
use crate::vocab::MissionState;

/// How long STOP ALL waits for a boat to confirm its mode, s: every
/// reachable boat is sent the command at once, and the answer comes
/// within 2 s whatever a boat, a mission loop or the store does (I3).
pub const STOP_CONFIRM_S: f64 = 1.5;
/// How long STOP ALL then waits for the halted missions' pauses to be
/// recorded, at most, s (they are halted already: nothing is sent).
const STOP_RECORD_S: f64 = 0.4;

/// What STOP ALL or RTL all did.
#[derive(Debug, Default)]
pub struct FleetStop {
    /// Missions halted (no setpoint is sent after the call) and paused.
    pub paused: Vec<i64>,
    /// Boats that confirmed the mode.
    pub done: Vec<u8>,
    /// Boats that did not (lost, refused, no answer in time), and why.
    pub failed: Vec<(u8, String)>,
}

impl Missions {
    /// Takes a boat out of the running mission it is in, for an
    /// operator's command that the mission must not undo (a go-to, HOLD,
    /// RTL): the mission stops sending it setpoints and says so (an event),
    /// until the operator rejoins it. The mission it left, if any.
    pub async fn take_out(&self, sysid: u8, why: &str) -> Result<Option<i64>, MissionError> {
        // a start refuses a boat another active mission has: at most one
        let Some(id) = self.mission_of(sysid) else {
            return Ok(None);
        };
        let why = why.to_string();
        self.command(id, |tx| Cmd::TakeOut(sysid, why, tx)).await?;
        Ok(Some(id))
    }

    /// STOP ALL (`mode` HOLD) or RTL all (`take_out`: every boat leaves
    /// its mission): first every mission loop is halted (a flag it reads
    /// each tick: nothing waits on it), starts and resumes under way are
    /// overtaken, then every reachable boat is sent `mode` at once, each
    /// bounded by [`STOP_CONFIRM_S`]; only then are the missions paused,
    /// by their loops, without the caller waiting on them beyond a moment.
    pub async fn stop_all(&self, mode: u32, take_out: Option<&str>) -> FleetStop {
        let began = Instant::now();
        let halted = self.halt_all();
        let mut out = self.every_boat(mode).await;
        // the record: each halted mission paused (and its boats taken
        // out for RTL all) by its own loop, in the background
        let why = take_out.map(str::to_string);
        let records: Vec<_> = halted
            .iter()
            .map(|(id, boats)| {
                // only a boat that took the command leaves its mission: one
                // not reached stays, and is stopped with it
                let boats: Vec<u8> = boats
                    .iter()
                    .copied()
                    .filter(|b| out.done.contains(b))
                    .collect();
                let (m, id, why) = (self.clone(), *id, why.clone());
                tokio::spawn(async move {
                    if let Some(why) = &why {
                        for s in boats {
                            let _ = m.command(id, |tx| Cmd::TakeOut(s, why.clone(), tx)).await;
                        }
                    }
                    let _ = m.command(id, Cmd::Pause).await;
                })
            })
            .collect();
        let wait = Duration::from_secs_f64(1.9)
            .saturating_sub(began.elapsed())
            .min(Duration::from_secs_f64(STOP_RECORD_S));
        let _ = tokio::time::timeout(wait, futures_util::future::join_all(records)).await;
        out.paused = halted.into_iter().map(|(id, _)| id).collect();
        out
    }

    /// Every mission loop halted and every start under way overtaken, at
    /// once; the running missions and their boats.
    fn halt_all(&self) -> Vec<(i64, Vec<u8>)> {
        let halted: Vec<(i64, Vec<u8>)> = {
            let active = lock(&self.inner.active);
            self.inner.stop_epoch.fetch_add(1, Ordering::SeqCst);
            for h in active.values() {
                h.halt.store(true, Ordering::SeqCst);
            }
            let mut ids: Vec<(i64, Vec<u8>)> = active
                .iter()
                .filter(|(_, h)| h.live.status.borrow().state == MissionState::Running)
                .map(|(&id, h)| (id, h.sysids.clone()))
                .collect();
            ids.sort_unstable();
            ids
        };
        // a restart's recoveries must not LOITER a boat after it is held
        for (_, t) in lock(&self.inner.recovering).drain() {
            t.abort();
        }
        halted
    }

    /// `mode` sent to every reachable boat at once, each bounded.
    async fn every_boat(&self, mode: u32) -> FleetStop {
        let views = self.fleet().all_views();
        let confirm = Duration::from_secs_f64(STOP_CONFIRM_S);
        let tries = views.iter().filter(|v| v.link_ok()).map(|v| {
            let s = v.system_id;
            let sent = self.fleet().set_mode(s, mode);
            async move {
                match tokio::time::timeout(confirm, sent).await {
                    Ok(r) => (s, r.map_err(|e| e.to_string())),
                    Err(_) => (
                        s,
                        Err(format!(
                            "sent; not confirmed within {STOP_CONFIRM_S} s (no HEARTBEAT in the new mode yet)"
                        )),
                    ),
                }
            }
        });
        let results = futures_util::future::join_all(tries).await;
        let mut out = FleetStop::default();
        for v in views.iter().filter(|v| !v.link_ok()) {
            out.failed
                .push((v.system_id, CommandError::Lost(v.system_id).to_string()));
        }
        for (s, r) in results {
            match r {
                Ok(()) => out.done.push(s),
                Err(e) => out.failed.push((s, e)),
            }
        }
        out.done.sort_unstable();
        out.failed.sort_by_key(|f| f.0);
        out
    }

    /// A draft replaced, unless it is being started (409 at once).
    pub async fn edit_draft(&self, id: i64, name: &str, spec: &str) -> Result<bool, MissionError> {
        let _busy = self.leases().begin(id, "being edited")?;
        Ok(self.store().update_draft(id, name, spec).await?)
    }

    /// A draft or an ended mission deleted, unless it is being started
    /// (409 at once) or one of its runs still owes a boat its own fence.
    pub async fn delete(&self, id: i64, state: MissionState) -> Result<bool, MissionError> {
        let _busy = self.leases().begin(id, "being deleted")?;
        let store = self.store();
        Ok(match state {
            MissionState::Draft => store.delete_draft(id).await?,
            st if st.is_terminal() => {
                let owed: Vec<String> = store
                    .open_obligations()
                    .await?
                    .iter()
                    .filter(|o| o.mission_id == Some(id))
                    .map(|o| {
                        let what = match o.kind.as_str() {
                            "fence" => "its own geofence back",
                            _ => "its mode put back",
                        };
                        format!("vessel {} is owed {what} (obligation {})", o.sysid, o.id)
                    })
                    .collect();
                if !owed.is_empty() {
                    return Err(MissionError::Conflict(format!(
                        "mission {id} cannot be deleted yet: {}; each is tried whenever the boat is heard, or waive it (POST /api/v1/obligations/{{id}}/waive)",
                        owed.join("; ")
                    )));
                }
                store.delete_ended(id).await?
            }
            _ => false,
        })
    }

    /// The running (not paused) missions.
    pub fn running(&self) -> Vec<i64> {
        let active = lock(&self.inner.active);
        let mut ids: Vec<i64> = active
            .iter()
            .filter(|(_, h)| h.live.status.borrow().state == MissionState::Running)
            .map(|(&id, _)| id)
            .collect();
        ids.sort_unstable();
        ids
    }

    /// The active mission (running or paused) a boat is in.
    pub fn mission_of(&self, sysid: u8) -> Option<i64> {
        lock(&self.inner.active)
            .iter()
            .filter(|(_, h)| h.sysids.contains(&sysid))
            .map(|(&id, _)| id)
            .min()
    }

    /// The boats a start of `spec` would take now, with their positions.
    pub fn start_positions(
        &self,
        spec: &crate::mission::spec::MissionSpec,
    ) -> Result<Vec<(u8, crate::geo::LatLon)>, MissionError> {
        let ids = crate::mission::engage::fleet_for(self.fleet(), &self.claimed(), spec)?;
        Ok(ids
            .into_iter()
            .filter_map(|s| Some((s, self.fleet().view(s)?.position?)))
            .collect())
    }
}
