//! What an operator does to a running mission's boats from outside it:
//! takes one out for a command the mission must not undo, and finds the
//! missions a "stop all" pauses.

use super::{Cmd, Missions, lock};
use crate::mission::MissionError;
use crate::vocab::MissionState;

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
