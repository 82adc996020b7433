//! A run's progress watch: one stall report per stall, with its cause —
//! lost or released boats, boats the safety filter holds (and what holds
//! them), boats with nothing left, or boats that find no new water.

use super::*;
use crate::planner::Coverage;

impl RunState {
    /// Reports, once per stall, a mission that has had no new coverage for
    /// its `stall_s` ([`STALL_S`] by default) of mission time while boats
    /// are engaged, with the likely cause.
    pub(super) fn watch_progress(&mut self, cov: &Coverage, obstacles: bool, out: &mut TickOut) {
        if cov.covered_cells > self.last_covered {
            self.last_covered = cov.covered_cells;
            self.progress_at = self.t;
            self.stall_reported = false;
            return;
        }
        let n = self.sysids.len();
        let seen = |i: usize| self.positions[i].is_some();
        let out_of = |i: usize| self.released[i].is_some();
        let engaged = (0..n).filter(|&i| !out_of(i) && seen(i)).count();
        let stall_s = self.resolved.spec.stall_s.unwrap_or(STALL_S);
        if self.stall_reported || engaged == 0 || self.t - self.progress_at < stall_s {
            return;
        }
        self.stall_reported = true;
        let pick = |f: &dyn Fn(usize) -> bool| -> Vec<u8> {
            (0..n).filter(|&i| f(i)).map(|i| self.sysids[i]).collect()
        };
        let lost = pick(&|i| !seen(i) && !out_of(i));
        let released = pick(&|i| out_of(i));
        let holding = (0..n)
            .filter(|&i| seen(i) && self.planner.vessel(i).holding)
            .count();
        let (held, why_held) = self.held_boats();
        let cause = if !lost.is_empty() && obstacles {
            format!(
                "vessel(s) {lost:?} lost: the water near their last positions is kept clear and may be what is left"
            )
        } else if !released.is_empty() {
            format!(
                "vessel(s) {released:?} are out of the mission: rejoin them or let the others finish"
            )
        } else if !held.is_empty() {
            format!("the safety filter holds {}", why_held.join("; "))
        } else if holding == engaged {
            "every engaged boat is holding: what is left may be out of reach".to_string()
        } else {
            "the boats are moving but find no new water (re-visits)".to_string()
        };
        let left = cov.active_cells.saturating_sub(cov.covered_cells);
        tracing::warn!(%cause, left, "mission stalled");
        out.events.push((
            None,
            MissionEvent::Stalled {
                since_s: self.progress_at,
                cells_left: left,
                cause,
                lost,
                released,
                held,
            },
        ));
    }

    /// The engaged boats the safety filter holds stopped, and for each
    /// what holds it ("vessel 3 for 120 s: the shore 1.6 m off, vessel 4").
    fn held_boats(&self) -> (Vec<u8>, Vec<String>) {
        let mut held = Vec::new();
        let mut why = Vec::new();
        for i in 0..self.sysids.len() {
            if self.positions[i].is_none() || self.released[i].is_some() {
                continue;
            }
            let v = self.planner.vessel(i);
            let Some(since) = v.held_since else { continue };
            let mut by = Vec::new();
            if let Some(d) = v.held_by_shore_m {
                by.push(format!("the shore {d:.1} m off"));
            }
            if let Some(j) = v.held_by_boat.and_then(|j| self.sysids.get(j)) {
                by.push(format!("vessel {j}"));
            }
            if by.is_empty() {
                by.push("its separation from the others".into());
            }
            held.push(self.sysids[i]);
            why.push(format!(
                "vessel {} for {:.0} s: {} (given the right of way {} times)",
                self.sysids[i],
                self.t - since,
                by.join(", "),
                v.rights_of_way
            ));
        }
        (held, why)
    }
}
