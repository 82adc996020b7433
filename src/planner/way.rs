//! Right of way: the liveness half of the safety filter.
//!
//! The filter keeps every pair `safe_distance` plus a margin apart and every
//! boat off the shore; a boat with no admissible motion is stopped. Boats
//! without reverse, stopped near each other or near a shore, can each have
//! every way out blocked by the *margin* of another that is itself stopped:
//! a fixed point that held boats for the rest of a mission (two boats 5.5 m
//! apart at a shore, each turn out passing 4.0 m from the other; the margin
//! wants 4.5 m).
//!
//! Multi-robot deadlock resolution gives one of them the right of way. Here:
//! a boat the filter has held stopped against its method's wish for
//! [`YIELD_AFTER_S`] asks for it; among those asking, the one held longest
//! (then the lowest index) gets it when no boat within the filter's reach
//! has it. With the right of way the boat's filter keeps only the hard
//! requirement — `safe_distance` and a guard from every boat, the trapped
//! band from the shore — for [`WAY_S`], long enough for a turn out. The
//! others keep their full margins and, being stopped, are exactly what its
//! prediction says. A boat that cannot move even so gives the right of way
//! up at once and does not ask again for [`WAY_COOLDOWN_S`]: the next in
//! line gets it, so the right of way goes round a jam until one moves.
//!
//! Separation is kept as before (the hard requirement is the filter's own);
//! what changes is that a stop is final only while no boat of the jam can
//! move at all — and that is reported, naming the boats.

use super::Vec2;
use super::methods::Slot;

/// How long the filter holds a boat stopped before it asks for the right
/// of way, s.
pub const YIELD_AFTER_S: f64 = 2.0;
/// How long a right of way lasts, s: a turn out at half speed (a half
/// circle of 2.5 m is 7.9 m, 7.9 s at 1 m/s).
pub const WAY_S: f64 = 8.0;
/// How long a boat that had the right of way and could not move with it
/// waits before it asks again, s.
pub const WAY_COOLDOWN_S: f64 = 10.0;

/// One boat's liveness: since when it is held, its right of way.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Liveness {
    /// Since when the filter has held the boat stopped while its method
    /// wants it moving.
    pub held_since: Option<f64>,
    /// When it was given the right of way (None: it has not).
    pub way_since: Option<f64>,
    /// It does not ask for the right of way before this time.
    pub quiet_until: f64,
    /// How many times it was given the right of way.
    pub ways: u64,
    /// What held it, as last seen: the nearest boat within a turn of
    /// its way (its index) and the shore within a turn (its distance, m).
    pub by_boat: Option<usize>,
    pub by_shore_m: Option<f64>,
}

impl Liveness {
    /// Whether the boat has the right of way now.
    pub fn has_way(&self) -> bool {
        self.way_since.is_some()
    }

    /// Records this tick's filter outcome: held (stopped against the
    /// method's wish) or not, and what is near enough to have held it.
    pub fn record_by(&mut self, t: f64, held: bool, by: (Option<usize>, Option<f64>)) {
        self.record(t, held);
        (self.by_boat, self.by_shore_m) = if held { by } else { (None, None) };
    }

    /// [`Liveness::record_by`] without the cause.
    pub fn record(&mut self, t: f64, held: bool) {
        self.held_since = match (held, self.held_since) {
            (true, Some(s)) => Some(s),
            (true, None) => Some(t),
            (false, _) => None,
        };
    }

    /// Whether the boat has been held at least `s` seconds at `t`.
    pub fn held_for(&self, t: f64, s: f64) -> bool {
        self.held_since.is_some_and(|h| t - h >= s - 1e-9)
    }
}

/// Ends rights of way that ran out or did not free their boat, then gives
/// it to the boats asking, longest held first, one within `reach` of
/// another at a time. `pos[i]` is boat `i`'s position (None: not present);
/// `open`: the fleet has opened (before, nobody gets the right of way).
pub(crate) fn grant(slots: &mut [Slot], pos: &[Option<Vec2>], t: f64, reach: f64, open: bool) {
    for (s, p) in slots.iter_mut().zip(pos) {
        let l = &mut s.live;
        let Some(since) = l.way_since else { continue };
        // still held a whole YIELD_AFTER_S after it got the way: even the
        // hard requirement holds it; the next in line may try
        let stuck =
            l.held_since.is_some_and(|h| h <= since + 1e-9) && t - since >= YIELD_AFTER_S - 1e-9;
        if !open || p.is_none() || stuck || t - since >= WAY_S - 1e-9 {
            l.way_since = None;
            if stuck {
                l.quiet_until = t + WAY_COOLDOWN_S;
            }
        }
    }
    let mut asking: Vec<(f64, usize)> = slots
        .iter()
        .enumerate()
        .filter(|(i, s)| {
            open && pos[*i].is_some()
                && !s.live.has_way()
                && t >= s.live.quiet_until
                && s.live.held_for(t, YIELD_AFTER_S)
        })
        .filter_map(|(i, s)| s.live.held_since.map(|h| (h, i)))
        .collect();
    asking.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    for (_, i) in asking {
        let Some(pi) = pos[i] else { continue };
        let taken = slots.iter().enumerate().any(|(j, s)| {
            j != i && s.live.has_way() && pos[j].is_some_and(|pj| (pj - pi).norm() < reach)
        });
        if !taken {
            let l = &mut slots[i].live;
            l.way_since = Some(t);
            l.ways += 1;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn slots_held(n: usize, since: &[f64]) -> Vec<Slot> {
        (0..n)
            .map(|i| {
                let mut s = Slot::default();
                s.live.held_since = since.get(i).copied();
                s
            })
            .collect()
    }

    #[test]
    fn the_boat_held_longest_gets_the_way_and_only_one_of_a_jam() {
        let mut slots = slots_held(3, &[1.0, 0.5, 0.7]);
        let pos = vec![
            Some(Vec2::new(0.0, 0.0)),
            Some(Vec2::new(5.0, 0.0)),
            Some(Vec2::new(100.0, 0.0)),
        ];
        grant(&mut slots, &pos, 3.0, 30.0, true);
        // boat 1 is held longest; boat 0 is within reach of it; boat 2 is
        // far away and gets its own
        assert!(slots[1].live.has_way());
        assert!(!slots[0].live.has_way());
        assert!(slots[2].live.has_way());
    }

    #[test]
    fn a_way_that_frees_nobody_goes_to_the_next_in_line() {
        let mut slots = slots_held(2, &[0.0, 0.5]);
        let pos = vec![Some(Vec2::new(0.0, 0.0)), Some(Vec2::new(5.0, 0.0))];
        grant(&mut slots, &pos, 2.5, 30.0, true);
        assert!(slots[0].live.has_way() && !slots[1].live.has_way());
        // boat 0 stays held with the way for YIELD_AFTER_S: it gives it up
        grant(&mut slots, &pos, 4.5, 30.0, true);
        assert!(!slots[0].live.has_way());
        assert!(slots[1].live.has_way(), "{:?}", slots[1].live);
        // and it does not ask again before its quiet time, when it does
        slots[1].live = Liveness::default();
        grant(&mut slots, &pos, 6.0, 30.0, true);
        assert!(!slots[0].live.has_way());
        grant(&mut slots, &pos, 4.5 + WAY_COOLDOWN_S, 30.0, true);
        assert!(slots[0].live.has_way());
    }

    #[test]
    fn a_way_that_freed_its_boat_runs_its_time() {
        let mut slots = slots_held(1, &[0.0]);
        let pos = vec![Some(Vec2::new(0.0, 0.0))];
        grant(&mut slots, &pos, 2.0, 30.0, true);
        assert!(slots[0].live.has_way());
        // it moved: no longer held
        slots[0].live.record(2.1, false);
        grant(&mut slots, &pos, 2.0 + WAY_S - 0.1, 30.0, true);
        assert!(slots[0].live.has_way());
        grant(&mut slots, &pos, 2.0 + WAY_S, 30.0, true);
        assert!(!slots[0].live.has_way());
    }
}
