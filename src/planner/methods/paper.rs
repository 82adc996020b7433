//! The paper's method (and `shared`, the same with one map for all): a
//! virtual target per boat chosen by the revenue function over the cells
//! its own map has not seen, re-selected on the five triggers of
//! PLANNER.md §6, reached with the anti-flocking field.

use super::{Built, Ctx, Slot, Strategy, previous_targets};
use crate::planner::mirror::MapEngine;
use crate::planner::target::SelectQuery;

pub(super) struct Paper {
    /// One map for all (`shared`).
    shared: bool,
}

pub(super) fn build<E: MapEngine>(shared: bool) -> Built<E> {
    Built {
        strategy: Box::new(Paper { shared }),
        shared_map: shared,
    }
}

impl<E: MapEngine> Strategy<E> for Paper {
    fn others_cells_are_news(&self) -> bool {
        self.shared
    }

    /// Target selection with the five re-selection triggers (PLANNER.md §6, §9).
    fn plan(&mut self, cx: &Ctx<'_, E>, slots: &mut [Slot]) {
        let (t, ds) = (cx.t, cx.cfg.d_s);
        let prev = previous_targets(slots);
        let mut excluded = Vec::new();
        let mut nb_pos = Vec::new();
        for (i, slot) in slots.iter_mut().enumerate() {
            let Some(p) = cx.positions[i] else { continue };
            excluded.clear();
            let reselect = if slot.holding {
                // nothing to do unless this vessel's own map has uncovered active cells
                cx.maps.own_count(i) < cx.area.active_count()
            } else {
                triggers(cx, i, p, &prev, slot, &mut excluded)
            };
            if !reselect {
                continue;
            }
            nb_pos.clear();
            nb_pos.extend(cx.neighbours[i].iter().filter_map(|&j| cx.positions[j]));
            let s = &*slot;
            let mut q = SelectQuery {
                p,
                q: s.target,
                neighbours: &nb_pos,
                excluded: &excluded,
                banned: &s.banned,
                d_s: ds,
                k1: cx.cfg.k1,
                k2: cx.cfg.k2,
                voronoi: true,
            };
            let mut chosen = cx.maps.select(cx.area, i, &q);
            if chosen.is_none() {
                q.voronoi = false; // fallback: drop the local-Voronoi condition
                chosen = cx.maps.select(cx.area, i, &q);
            }
            let at = chosen.map(|c| (c, cx.area.geom.centre(c)));
            slot.adopt(at, t);
        }
    }
}

/// Whether boat `i` (at `p`, not holding) re-selects this tick, counting
/// each trigger; a timed-out target's cell is banned. `excluded` gets the
/// targets of closer neighbours within d_s of ours.
fn triggers<E: MapEngine>(
    cx: &Ctx<'_, E>,
    i: usize,
    p: crate::planner::Vec2,
    prev: &[Option<crate::planner::Vec2>],
    s: &mut Slot,
    excluded: &mut Vec<crate::planner::Vec2>,
) -> bool {
    let ds = cx.cfg.d_s;
    let di = (p - s.target).norm();
    // (3) a neighbour, closer to its own target, aims within d_s of ours
    for &j in &cx.neighbours[i] {
        if let (Some(tj), Some(pj)) = (prev[j], cx.positions[j]) {
            let dj = (pj - tj).norm();
            if (tj - s.target).norm() <= ds && (dj < di || (dj == di && j < i)) {
                excluded.push(tj);
            }
        }
    }
    let reached = di <= ds; // (1)
    let covered = s.target_cell.is_some_and(|c| cx.maps.covered(i, c)); // (2)
    let conflict = !excluded.is_empty(); // (3)
    let merged = cx.changed[i]; // (4)
    let timeout = cx.t - s.target_since >= cx.cfg.target_timeout; // (5)
    let tc = &mut s.triggers;
    tc.reached += reached as u64;
    tc.covered += covered as u64;
    tc.conflict += conflict as u64;
    tc.merged += merged as u64;
    if timeout {
        tc.timeout += 1;
        if let Some(c) = s.target_cell
            && let Err(k) = s.banned.binary_search(&(c as u32))
        {
            s.banned.insert(k, c as u32);
        }
    }
    reached || covered || conflict || merged || timeout
}
