//! What an operator does to a running mission's boats from outside it:
//! takes one out for a command the mission must not undo, puts it back in,
//! and stops every boat at once (STOP ALL, RTL all).

use std::sync::atomic::Ordering;
use std::time::Duration;

use tokio::time::Instant;

use super::{Cmd, Missions, lock};
use crate::link::{CommandError, rover};
use crate::mission::MissionError;
use crate::mission::engage;
use crate::vocab::MissionState;

/// How long STOP ALL waits for a boat to confirm its mode, s: every
/// reachable boat is sent the command at once, and the answer comes
/// within 2 s whatever a boat, a mission loop or the store does (I3).
pub const STOP_CONFIRM_S: f64 = 1.5;
/// How long STOP ALL then waits for the halted missions' pauses to be
/// recorded, at most, s (they are halted already: nothing is sent).
const STOP_RECORD_S: f64 = 0.4;

/// A mission and its boats.
type Boats = (i64, Vec<u8>);

/// The mission a boat was taken out of.
#[derive(Clone, Copy, Debug)]
pub struct Left {
    pub mission: i64,
    /// It was in the mission until now (not out already).
    pub now: bool,
}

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
    /// Takes a boat out of mission `id`, for an operator's command that
    /// the mission must not undo (a go-to, HOLD, RTL): the mission stops
    /// sending it setpoints until the operator rejoins it, and says so (an
    /// event) now if `announce`, else when the command is settled. The
    /// mission, and whether the boat was in it until now.
    async fn leave(
        &self,
        id: i64,
        sysid: u8,
        why: &str,
        announce: bool,
    ) -> Result<Left, MissionError> {
        let why = why.to_string();
        let now = self
            .command(id, |tx| Cmd::TakeOut(sysid, why, announce, tx))
            .await?;
        Ok(Left { mission: id, now })
    }

    /// An operator's `command` to a boat that the mission must not undo:
    /// the boat leaves its mission first ([`Missions::leave`]); if the
    /// command then fails, nothing has changed (I6): a boat this call took
    /// out goes back in, so the mission that still leases it drives it or
    /// puts it back when it ends — never a GUIDED boat nobody drives (I2).
    pub async fn outside<T, E>(
        &self,
        sysid: u8,
        why: &str,
        command: impl std::future::Future<Output = Result<T, E>>,
    ) -> Result<(Option<Left>, Result<T, E>), MissionError> {
        // the release is stored only once the command went through: after
        // a crash in between, the restart LOITERs the boat as its mission's
        let left = match self.mission_of(sysid) {
            Some(id) => Some(self.leave(id, sysid, why, false).await?),
            None => None,
        };
        let out = command.await;
        if let Some(l) = left.filter(|l| l.now) {
            let done = out.is_ok();
            let _ = self
                .command(l.mission, |tx| Cmd::Settle(sysid, done, tx))
                .await;
        }
        Ok((left, out))
    }

    /// An operator puts a boat that left the mission back in: GUIDED and
    /// armed, then the mission drives it again.
    pub async fn rejoin(&self, id: i64, sysid: u8) -> Result<(), MissionError> {
        let (boats, paused) = {
            let active = lock(&self.inner.active);
            let h = active
                .get(&id)
                .ok_or_else(|| MissionError::Conflict(format!("mission {id} is not running")))?;
            let paused = h.live.status.borrow().state == MissionState::Paused;
            (h.sysids.clone(), paused)
        };
        if !boats.contains(&sysid) {
            return Err(MissionError::Conflict(format!(
                "vessel {sysid} is not in mission {id}"
            )));
        }
        if !paused {
            engage::engage(self.fleet(), &[sysid], false, None).await?;
        }
        let out = self.command(id, |tx| Cmd::Rejoin(sysid, tx)).await;
        if out.is_err() && !paused {
            // the mission ended meanwhile: the boat it will not drive is
            // parked now, or owed its LOITER when it is heard (I2)
            let fleet = self.fleet();
            if !engage::park(fleet, &[sysid], rover::LOITER)
                .await
                .is_empty()
            {
                let owed = [(sysid, serde_json::json!([rover::LOITER, true]).to_string())];
                if let Err(e) = self.store().owe("mode", id, &owed).await {
                    tracing::error!(mission = id, sysid, error = %e, "a boat a rejoin left GUIDED could not be written down");
                }
            }
        }
        out
    }

    /// STOP ALL (`mode` HOLD) or RTL all (`take_out`: every boat leaves
    /// its mission): first every mission loop is halted (a flag it reads
    /// each tick: nothing waits on it), starts and resumes under way are
    /// overtaken, then every reachable boat is sent `mode` at once, each
    /// bounded by [`STOP_CONFIRM_S`]; only then are the missions paused,
    /// by their loops, without the caller waiting on them beyond a moment.
    pub async fn stop_all(&self, mode: u32, take_out: Option<&str>) -> FleetStop {
        let began = Instant::now();
        let (halted, recovering) = self.halt_all();
        let mut out = self.every_boat(mode).await;
        // a restart's boats not reached now get the STOP's mode, not
        // their LOITER, as soon as they are heard
        for (id, boats) in recovering {
            let left: Vec<u8> = boats
                .into_iter()
                .filter(|b| !out.done.contains(b))
                .collect();
            if !left.is_empty() {
                self.park_as_heard(id, left, mode);
            }
        }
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
                            let _ = m.leave(id, s, why, true).await;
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

    /// Every mission loop halted, every start under way overtaken and
    /// every restart's recovery ended, at once; the running missions and
    /// their boats, and the recoveries' missions and boats.
    fn halt_all(&self) -> (Vec<Boats>, Vec<Boats>) {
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
        let recovering = lock(&self.inner.recovering)
            .drain()
            .map(|(id, (t, boats))| {
                t.abort();
                (id, boats)
            })
            .collect();
        (halted, recovering)
    }

    /// `mode` sent to every reachable boat at once, each bounded.
    async fn every_boat(&self, mode: u32) -> FleetStop {
        let views = self.fleet().all_views();
        let confirm = Duration::from_secs_f64(STOP_CONFIRM_S);
        let tries = views.iter().filter(|v| v.link_ok()).map(|v| {
            let (s, fleet) = (v.system_id, self.fleet().clone());
            async move {
                // a boat whose link drops mid-command is tried again as
                // soon as it is heard, until the confirmation's deadline
                let deadline = Instant::now() + confirm;
                let mut last = None;
                while Instant::now() < deadline {
                    let heard = fleet.view(s).is_some_and(|v| v.link_ok());
                    let sent = if heard {
                        tokio::time::timeout_at(deadline, fleet.set_mode(s, mode)).await
                    } else {
                        Ok(Err(CommandError::Lost(s)))
                    };
                    match sent {
                        Ok(Ok(())) => return (s, Ok(())),
                        Ok(Err(e @ CommandError::Lost(_))) => {
                            last = Some(e.to_string());
                            tokio::time::sleep(Duration::from_millis(50)).await;
                        }
                        Ok(Err(e)) => return (s, Err(e.to_string())),
                        Err(_) => break,
                    }
                }
                let why = last.unwrap_or_else(|| {
                    format!("sent; not confirmed within {STOP_CONFIRM_S} s (no HEARTBEAT in the new mode yet)")
                });
                (s, Err(why))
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
