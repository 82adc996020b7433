//! `central`: the union map cut into lanes along the area's longer side
//! (across it when that leaves boats without room), a balanced
//! partition of the remaining work, runs allocated to boats and re-planned
//! as the area grows and boats come and go. While the fleet is large
//! against the lanes (n > m/2, BEYOND.md §M) it runs the cell cost on the
//! union map with every boat as a neighbour instead.

use super::cells::Cells;
use super::{Built, Ctx, Slot, Strategy, steer};
use crate::planner::central::{Central as Lanes, Task};
use crate::planner::grid::Area;
use crate::planner::mirror::MapEngine;
use crate::planner::{Guidance, Observation, PlannerConfig, Vec2};

pub(super) enum Central {
    Lanes { lanes: Box<Lanes>, tasks: Vec<Task> },
    Cells(Cells),
}

pub(super) fn build<E: MapEngine>(cfg: &PlannerConfig, area: &Area, vessels: usize) -> Built<E> {
    let lanes = Lanes::new(area, cfg.d_s, vessels);
    // lanes need open water: a run ends when its boat has passed it, which
    // a shore or an island can forbid; there the cells of the union map
    // (routed through water) do the work
    let (strategy, shared_map) = if area.water_map().is_none() && 2 * vessels <= lanes.xs.len() {
        let tasks = Vec::new();
        let lanes = Box::new(lanes);
        (Central::Lanes { lanes, tasks }, false)
    } else {
        (Central::Cells(Cells::new(true)), true)
    };
    Built {
        strategy: Box::new(strategy),
        shared_map,
    }
}

impl<E: MapEngine> Strategy<E> for Central {
    fn plan(&mut self, cx: &Ctx<'_, E>, slots: &mut [Slot]) {
        match self {
            Central::Lanes { lanes, tasks } => {
                let o2: Vec<Option<(Vec2, f64)>> = cx
                    .obs
                    .iter()
                    .map(|o| o.map(|o| (o.position, o.heading_rad)))
                    .collect();
                lanes.plan(cx.t, cx.area, &cx.maps.union_bits(), &o2, tasks);
            }
            Central::Cells(c) => c.select(cx, slots),
        }
    }

    fn guide(&mut self, cx: &Ctx<'_, E>, i: usize, o: Observation, s: &mut Slot) -> Guidance {
        let Central::Lanes { lanes, tasks } = self else {
            return steer(cx, i, o, s);
        };
        let Some(task) = tasks.get(i) else {
            return steer(cx, i, o, s);
        };
        let u = cx.cfg.u_max;
        let (h, aim, speed) = match task {
            Task::Sweep(r) => {
                let (h, aim) = lanes.sweep_heading(r, o.position);
                (h, aim, u)
            }
            Task::Wait(w) => {
                let d = *w - o.position;
                let speed = if d.norm() > 2.0 { u } else { 0.0 };
                (d.y.atan2(d.x), *w, speed)
            }
            Task::Hold => (o.heading_rad, o.position, 0.0),
        };
        s.holding = matches!(task, Task::Hold);
        Guidance {
            velocity: [speed * h.cos(), speed * h.sin()],
            heading_rad: h,
            speed_mps: speed,
            target: [aim.x, aim.y],
            holding: s.holding,
        }
    }

    fn target(&self, _: usize, _: &Slot, last: Option<Guidance>) -> Option<[f64; 2]> {
        last.filter(|g| !g.holding).map(|g| g.target)
    }
}
