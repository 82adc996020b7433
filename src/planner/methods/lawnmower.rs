//! The lawnmower baseline: the final area's width cut into lanes 2·d_s
//! apart, a strip of lanes per boat, swept boustrophedon.

use super::{Built, Ctx, Slot, Strategy, steer};
use crate::planner::grid::Area;
use crate::planner::lawnmower::{Sweep, lane_positions, strip};
use crate::planner::mirror::MapEngine;
use crate::planner::{Guidance, Observation, PlannerConfig};

pub(super) struct Lawnmower {
    lanes: Vec<f64>,
    /// Each boat's sweep, from its first position.
    sweeps: Vec<Option<Sweep>>,
}

pub(super) fn build<E: MapEngine>(cfg: &PlannerConfig, area: &Area, vessels: usize) -> Built<E> {
    let [x0, _, x1, _] = area.final_outline();
    Built {
        strategy: Box::new(Lawnmower {
            lanes: lane_positions(x0, x1, 2.0 * cfg.d_s, vessels),
            sweeps: vec![None; vessels],
        }),
        shared_map: false,
    }
}

impl<E: MapEngine> Strategy<E> for Lawnmower {
    fn plan(&mut self, cx: &Ctx<'_, E>, _: &mut [Slot]) {
        let n = self.sweeps.len();
        let [_, y0, _, y1] = cx.area.final_outline();
        for i in 0..n {
            if let (Some(p), None) = (cx.positions[i], &self.sweeps[i]) {
                let lanes = strip(&self.lanes, i, n);
                self.sweeps[i] = Some(Sweep::new(lanes, y0, y1, p));
            }
        }
    }

    fn guide(&mut self, cx: &Ctx<'_, E>, i: usize, o: Observation, slot: &mut Slot) -> Guidance {
        let Some(sweep) = self.sweeps[i].as_mut() else {
            return steer(cx, i, o, slot);
        };
        let h = sweep.heading(o.position);
        let wp = sweep.waypoint();
        let u = cx.cfg.u_max;
        Guidance {
            velocity: [u * h.cos(), u * h.sin()],
            heading_rad: h,
            speed_mps: u,
            target: [wp.x, wp.y],
            holding: false,
        }
    }

    fn target(&self, i: usize, _: &Slot, _: Option<Guidance>) -> Option<[f64; 2]> {
        self.sweeps[i]
            .as_ref()
            .map(|w| [w.waypoint().x, w.waypoint().y])
    }
}
