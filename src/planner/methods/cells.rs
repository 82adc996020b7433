//! `cells` (BEYOND.md §C): distributed like the paper — own maps merged
//! within d_c, a local Voronoi split — with a sweeping cell cost re-selected
//! every tick. Also `central`'s fallback for fleets too large for its lanes,
//! with one map and every boat a neighbour.

use super::{Built, Ctx, Slot, Strategy, previous_targets};
use crate::planner::Vec2;
use crate::planner::cells as cost;
use crate::planner::mirror::MapEngine;

pub(super) struct Cells {
    /// Every present boat counts as every boat's neighbour.
    everyone: bool,
}

pub(super) fn build<E: MapEngine>(everyone: bool) -> Built<E> {
    Built {
        strategy: Box::new(Cells::new(everyone)),
        shared_map: everyone,
    }
}

impl Cells {
    pub(super) fn new(everyone: bool) -> Self {
        Cells { everyone }
    }

    /// The selection: every tick, every present vessel.
    pub(super) fn select<E: MapEngine>(&self, cx: &Ctx<'_, E>, slots: &mut [Slot]) {
        self.select_for(cx, slots, |_| true);
    }

    /// The selection of the present vessels `which` admits.
    pub(super) fn select_for<E: MapEngine>(
        &self,
        cx: &Ctx<'_, E>,
        slots: &mut [Slot],
        which: impl Fn(usize) -> bool,
    ) {
        let n = slots.len();
        let prev = previous_targets(slots);
        let geom = cx.area.geom;
        for (i, slot) in slots.iter_mut().enumerate() {
            let Some(p) = cx.positions[i].filter(|_| which(i)) else {
                continue;
            };
            let map = cx.maps.map_bits(i);
            let all: Vec<usize>;
            let nbs: &[usize] = if self.everyone {
                all = (0..n)
                    .filter(|&j| j != i && cx.positions[j].is_some())
                    .collect();
                &all
            } else {
                &cx.neighbours[i]
            };
            let nb: Vec<Vec2> = nbs.iter().filter_map(|&j| cx.positions[j]).collect();
            // neighbours closer to their targets keep them
            let s = &*slot;
            let excluded: Vec<Vec2> = nbs
                .iter()
                .filter_map(|&j| {
                    let (tj, pj) = (prev[j]?, cx.positions[j]?);
                    ((pj - tj).norm() <= (p - tj).norm()).then_some(tj)
                })
                .collect();
            let q = cost::CellQuery {
                p,
                heading: s.prev_heading.unwrap_or(0.0),
                prev_target: s.target_cell.map(|_| s.target),
                current: s.target_cell,
                neighbours: &nb,
                excluded: &excluded,
                d_s: cx.cfg.d_s,
                share: !self.everyone,
            };
            let chosen = cost::select(&geom, cx.area.active(), &map, &q);
            drop(map);
            slot.adopt(chosen.map(|c| (c, geom.centre(c))), cx.t);
        }
    }
}

impl<E: MapEngine> Strategy<E> for Cells {
    fn plan(&mut self, cx: &Ctx<'_, E>, slots: &mut [Slot]) {
        self.select(cx, slots);
    }
}
