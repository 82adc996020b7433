//! The lawnmower baseline: the final area cut into lanes 2·d_s apart along
//! the way with the shorter sweep a boat (along its longer side, the fewer
//! turns, unless the boats outnumber the lanes that way: the same rule
//! that gives `central` its direction,
//! [`crate::planner::central::mower_runs_east`], so a win over the
//! baseline means something), a strip of
//! lanes per boat, swept boustrophedon. The sweeps are planned in lane
//! coordinates (x across the lanes, y along them: for east–west lanes the
//! world's (y, x)).
//!
//! On water with a shore, lanes miss what lies beyond their ends where a
//! shore runs slanted to them (and a boat cut off by land sweeps on for
//! nothing): a boat that has run its whole sweep once goes on to the
//! uncovered water it knows of, by the `cells` cost (its own map, as the
//! sweep kept it), instead of sweeping again. Without that the baseline
//! finished 1 of 20 runs on uploaded polygons (80–98.9 % for good).

use super::cells::Cells;
use super::{Built, Ctx, Slot, Strategy, steer};
use crate::planner::central::mower_runs_east;
use crate::planner::grid::{Area, WaterMap};
use crate::planner::lawnmower::{Lane, Sweep, lane_positions, strip};
use crate::planner::mirror::MapEngine;
use crate::planner::{Guidance, Observation, PlannerConfig, Vec2};

pub(super) struct Lawnmower {
    /// The lanes run east–west.
    east: bool,
    lanes: Vec<f64>,
    /// On water with a shore: each lane's runs of navigable water.
    runs: Option<Vec<Lane>>,
    /// Each boat's sweep, from its first position.
    sweeps: Vec<Option<Sweep>>,
    /// On water: what a boat done with its sweep steers for.
    mop: Option<Cells>,
}

pub(super) fn build<E: MapEngine>(cfg: &PlannerConfig, area: &Area, vessels: usize) -> Built<E> {
    let [x0, y0, x1, y1] = area.final_outline();
    let east = mower_runs_east(x1 - x0, y1 - y0, 2.0 * cfg.d_s, vessels);
    let (a, b) = if east { (y0, y1) } else { (x0, x1) };
    let lanes = lane_positions(a, b, 2.0 * cfg.d_s, vessels);
    let runs = area
        .water_map()
        .map(|w| lanes.iter().map(|&x| (x, water_runs(w, x, east))).collect());
    Built {
        strategy: Box::new(Lawnmower {
            east,
            runs,
            lanes,
            sweeps: vec![None; vessels],
            mop: area.water_map().map(|_| Cells::new(false)),
        }),
        shared_map: false,
    }
}

impl<E: MapEngine> Strategy<E> for Lawnmower {
    fn plan(&mut self, cx: &Ctx<'_, E>, slots: &mut [Slot]) {
        let n = self.sweeps.len();
        let [x0, y0, x1, y1] = cx.area.final_outline();
        let (y0, y1) = if self.east { (x0, x1) } else { (y0, y1) };
        for i in 0..n {
            if let (Some(p), None) = (cx.positions[i], &self.sweeps[i]) {
                let p = self.swap(p);
                self.sweeps[i] = match &self.runs {
                    Some(runs) => Sweep::through(strip(runs, i, n), p),
                    None => Some(Sweep::new(strip(&self.lanes, i, n), y0, y1, p)),
                };
            }
        }
        if let Some(mop) = &self.mop {
            let sweeps = &self.sweeps;
            mop.select_for(cx, slots, |i| Self::swept(sweeps, i));
        }
    }

    fn guide(&mut self, cx: &Ctx<'_, E>, i: usize, o: Observation, slot: &mut Slot) -> Guidance {
        let mopping = self.mop.is_some() && Self::swept(&self.sweeps, i);
        let Some(sweep) = self.sweeps[i].as_mut().filter(|_| !mopping) else {
            return steer(cx, i, o, slot);
        };
        let east = self.east;
        let swap = |p: Vec2| if east { Vec2::new(p.y, p.x) } else { p };
        let h = sweep.heading(swap(o.position));
        let h = if east {
            crate::planner::field::wrap_angle(std::f64::consts::FRAC_PI_2 - h)
        } else {
            h
        };
        let wp = swap(sweep.waypoint());
        let u = cx.cfg.u_max;
        Guidance {
            velocity: [u * h.cos(), u * h.sin()],
            heading_rad: h,
            speed_mps: u,
            target: [wp.x, wp.y],
            holding: false,
        }
    }

    fn target(&self, i: usize, slot: &Slot, _: Option<Guidance>) -> Option<[f64; 2]> {
        if self.mop.is_some() && Self::swept(&self.sweeps, i) {
            return slot.shown_target();
        }
        self.sweeps[i].as_ref().map(|w| {
            let p = self.swap(w.waypoint());
            [p.x, p.y]
        })
    }
}

impl Lawnmower {
    /// Whether boat `i` has run its whole sweep once (or has none: no
    /// lane of its strip has water).
    fn swept(sweeps: &[Option<Sweep>], i: usize) -> bool {
        sweeps[i].as_ref().is_none_or(|w| w.passes() > 0)
    }

    /// A world point in lane coordinates, and back.
    fn swap(&self, p: Vec2) -> Vec2 {
        if self.east { Vec2::new(p.y, p.x) } else { p }
    }
}

/// The runs of navigable water along the lane at `x` (lane coordinates:
/// world y when the lanes run `east`), up the lane, as the first and last
/// cell centres of each (runs under 1 m dropped).
fn water_runs(w: &WaterMap, x: f64, east: bool) -> Vec<(f64, f64)> {
    let g = w.geom;
    let (across, along) = if east { (g.ny, g.nx) } else { (g.nx, g.ny) };
    let f = if east { g.fy(x) } else { g.fx(x) };
    let k = f.floor().clamp(0.0, (across - 1) as f64) as usize;
    let cell = |j: usize| if east { g.index(j, k) } else { g.index(k, j) };
    let centre = |j: usize| if east { g.cx(j) } else { g.cy(j) };
    let mut runs = Vec::new();
    let mut open: Option<usize> = None;
    for iy in 0..=along {
        let nav = iy < along && w.is_navigable(cell(iy));
        match (nav, open) {
            (true, None) => open = Some(iy),
            (false, Some(a)) => {
                let (ya, yb) = (centre(a), centre(iy - 1));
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
