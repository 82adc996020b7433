//! The lawnmower baseline: the final area's width cut into lanes 2·d_s
//! apart, a strip of lanes per boat, swept boustrophedon.

use super::{Built, Ctx, Slot, Strategy, steer};
use crate::planner::grid::{Area, WaterMap};
use crate::planner::lawnmower::{Lane, Sweep, lane_positions, strip};
use crate::planner::mirror::MapEngine;
use crate::planner::{Guidance, Observation, PlannerConfig};

pub(super) struct Lawnmower {
    lanes: Vec<f64>,
    /// On water with a shore: each lane's runs of navigable water.
    runs: Option<Vec<Lane>>,
    /// Each boat's sweep, from its first position.
    sweeps: Vec<Option<Sweep>>,
}

pub(super) fn build<E: MapEngine>(cfg: &PlannerConfig, area: &Area, vessels: usize) -> Built<E> {
    let [x0, _, x1, _] = area.final_outline();
    let lanes = lane_positions(x0, x1, 2.0 * cfg.d_s, vessels);
    let runs = area
        .water_map()
        .map(|w| lanes.iter().map(|&x| (x, water_runs(w, x))).collect());
    Built {
        strategy: Box::new(Lawnmower {
            runs,
            lanes,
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
                self.sweeps[i] = match &self.runs {
                    Some(runs) => Sweep::through(strip(runs, i, n), p),
                    None => Some(Sweep::new(strip(&self.lanes, i, n), y0, y1, p)),
                };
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

/// The runs of navigable water along the lane at `x`, south to north, as
/// the first and last cell centres of each (runs under 1 m dropped).
fn water_runs(w: &WaterMap, x: f64) -> Vec<(f64, f64)> {
    let g = w.geom;
    let ix = g.fx(x).floor().clamp(0.0, (g.nx - 1) as f64) as usize;
    let mut runs = Vec::new();
    let mut open: Option<usize> = None;
    for iy in 0..=g.ny {
        let nav = iy < g.ny && w.is_navigable(g.index(ix, iy));
        match (nav, open) {
            (true, None) => open = Some(iy),
            (false, Some(a)) => {
                let (ya, yb) = (g.cy(a), g.cy(iy - 1));
                if yb - ya >= 1.0 {
                    runs.push((ya, yb));
                }
                open = None;
            }
            _ => {}
        }
    }
    runs
}
