//! Who owns a boat, and who may change a mission now.
//!
//! Two rules of the control plane live here, so that no code path can
//! forget them:
//!
//! - **one owner** (I1): a boat is in at most one mission's lease, from
//!   the moment its start claims it (before the first command is sent) to
//!   the moment its run has ended and put it back. Claims are all or
//!   nothing, under one lock.
//! - **one change at a time**: a start, a resume from a restart, an abort
//!   of an interrupted mission, a PUT and a DELETE of one mission are
//!   serialized; a second one while the first is under way is refused at
//!   once (409), never queued behind a start that may wait 50 s.

use std::collections::BTreeMap;
use std::sync::{Arc, Mutex, MutexGuard};

use super::MissionError;

#[derive(Default)]
struct Table {
    /// boat → the mission that leases it
    boats: BTreeMap<u8, i64>,
    /// mission → what is being done to it now
    busy: BTreeMap<i64, &'static str>,
}

/// The leases of every boat and the missions being changed.
#[derive(Default)]
pub struct Leases {
    table: Mutex<Table>,
}

fn lock(m: &Mutex<Table>) -> MutexGuard<'_, Table> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

/// A change under way on one mission; dropping it ends the change.
pub struct Busy {
    leases: Arc<Leases>,
    mission: i64,
}

impl Drop for Busy {
    fn drop(&mut self) {
        lock(&self.leases.table).busy.remove(&self.mission);
    }
}

/// Boats claimed for a mission that is starting: released when dropped
/// unless [`Claim::keep`] hands them to the mission's run.
pub struct Claim {
    leases: Arc<Leases>,
    mission: i64,
    kept: bool,
}

impl Claim {
    /// Keeps only `boats` of the claim (the ones the start goes with).
    pub fn narrow(&self, boats: &[u8]) {
        let mut t = lock(&self.leases.table);
        t.boats
            .retain(|b, m| *m != self.mission || boats.contains(b));
    }

    /// The run has the boats now: they stay leased until
    /// [`Leases::release`] at the run's end.
    pub fn keep(mut self) {
        self.kept = true;
    }
}

impl Drop for Claim {
    fn drop(&mut self) {
        if !self.kept {
            self.leases.release(self.mission);
        }
    }
}

impl Leases {
    /// Begins a change of `mission` (`what`: "starting", "being edited"…);
    /// 409 at once when another change of it is under way.
    pub fn begin(self: &Arc<Self>, mission: i64, what: &'static str) -> Result<Busy, MissionError> {
        let mut t = lock(&self.table);
        if let Some(now) = t.busy.get(&mission) {
            return Err(MissionError::Conflict(format!(
                "mission {mission} is {now}: try again when that is done"
            )));
        }
        t.busy.insert(mission, what);
        Ok(Busy {
            leases: self.clone(),
            mission,
        })
    }

    /// What is being done to `mission` now, if anything.
    pub fn busy(&self, mission: i64) -> Option<&'static str> {
        lock(&self.table).busy.get(&mission).copied()
    }

    /// Claims `boats` for `mission`, all or none: a boat another mission
    /// leases refuses the claim (409) naming it and that mission.
    pub fn claim(self: &Arc<Self>, mission: i64, boats: &[u8]) -> Result<Claim, MissionError> {
        let mut t = lock(&self.table);
        let taken: Vec<String> = boats
            .iter()
            .filter_map(|b| {
                t.boats
                    .get(b)
                    .filter(|m| **m != mission)
                    .map(|m| format!("vessel {b} is in mission {m}"))
            })
            .collect();
        if !taken.is_empty() {
            return Err(MissionError::Conflict(format!(
                "{}; nothing was changed",
                taken.join("; ")
            )));
        }
        for &b in boats {
            t.boats.insert(b, mission);
        }
        Ok(Claim {
            leases: self.clone(),
            mission,
            kept: false,
        })
    }

    /// Ends `mission`'s lease of every boat.
    pub fn release(&self, mission: i64) {
        lock(&self.table).boats.retain(|_, m| *m != mission);
    }

    /// The mission that leases `boat`.
    pub fn owner(&self, boat: u8) -> Option<i64> {
        lock(&self.table).boats.get(&boat).copied()
    }

    /// Every leased boat.
    pub fn leased(&self) -> Vec<u8> {
        lock(&self.table).boats.keys().copied().collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_boat_has_one_owner_and_a_mission_one_change() {
        let l = Arc::new(Leases::default());
        let a = l.claim(1, &[1, 2, 3]).unwrap();
        let e = l.claim(2, &[3, 4]).err().unwrap();
        assert!(e.to_string().contains("vessel 3 is in mission 1"), "{e}");
        assert_eq!(l.owner(4), None, "a refused claim takes nothing");
        a.narrow(&[1, 2]);
        assert_eq!(l.owner(3), None);
        let b = l.claim(2, &[3, 4]).unwrap();
        drop(b);
        assert_eq!(l.owner(3), None, "a dropped claim is released");
        a.keep();
        assert_eq!(
            (l.owner(1), l.owner(2), l.owner(3)),
            (Some(1), Some(1), None)
        );
        l.release(1);
        assert!(l.leased().is_empty());

        let busy = l.begin(7, "starting").unwrap();
        let e = l.begin(7, "being edited").err().unwrap();
        assert!(e.to_string().contains("mission 7 is starting"), "{e}");
        drop(busy);
        assert!(l.begin(7, "being edited").is_ok());
    }
}
