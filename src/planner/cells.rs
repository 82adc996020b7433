//! Target selection of the `cells` method (BEYOND.md §C): distributed like
//! the paper (each vessel on its own map, merged within d_c, local Voronoi),
//! but re-selected every tick with a cost that prefers sweeping:
//!
//! `J(x) = sqrt((α·Δx)² + Δy²) + k_turn·|wrap(bearing(x) − ψ)| + k_prev·‖x − target‖ − k_gain·g(x)`
//!
//! where Δ = x − p, the cross-lane axis is east (α > 1 makes vessels run
//! north–south in lanes), and g(x) is the share of the (2·d_s)-wide box
//! around x that is active and uncovered in the vessel's map (a summed-area
//! table, O(cells) per vessel per tick). The current target is kept while it
//! is still admissible and within `HYST` of the best.

use super::Vec2;
use super::field::wrap_angle;
use super::grid::{Bitset, GridGeom};

/// Cross-lane distance factor α.
pub const ALPHA: f64 = 1.5;
/// Turn penalty, m/rad.
pub const K_TURN: f64 = 3.0;
/// Weight of the distance to the previous target.
pub const K_PREV: f64 = 0.25;
/// Gain bonus, m.
pub const K_GAIN: f64 = 20.0;
/// Keep the current target unless a new one is this much cheaper, m.
pub const HYST: f64 = 1.0;
/// What one vessel's selection needs.
pub struct CellQuery<'a> {
    pub p: Vec2,
    pub heading: f64,
    pub prev_target: Option<Vec2>,
    pub current: Option<usize>,
    /// Positions of the neighbours (local Voronoi).
    pub neighbours: &'a [Vec2],
    /// Cells within d_s of these are not admissible (neighbours' targets).
    pub excluded: &'a [Vec2],
    pub d_s: f64,
}

/// Summed-area table of the active, uncovered cells of one map:
/// `sat[(ix)·(ny+1) + iy]` counts the cells with column < ix and row < iy.
pub fn summed_area(geom: &GridGeom, active: &Bitset, map: &Bitset, sat: &mut Vec<u32>) {
    let (nx, ny) = (geom.nx, geom.ny);
    sat.clear();
    sat.resize((nx + 1) * (ny + 1), 0);
    for ix in 0..nx {
        let mut col = 0u32;
        for iy in 0..ny {
            let idx = geom.index(ix, iy);
            col += (active.get(idx) && !map.get(idx)) as u32;
            sat[(ix + 1) * (ny + 1) + iy + 1] = sat[ix * (ny + 1) + iy + 1] + col;
        }
    }
}

fn box_count(sat: &[u32], ny: usize, ix0: usize, iy0: usize, ix1: usize, iy1: usize) -> u32 {
    // cells with ix0 <= ix < ix1, iy0 <= iy < iy1
    let w = ny + 1;
    sat[ix1 * w + iy1] + sat[ix0 * w + iy0] - sat[ix0 * w + iy1] - sat[ix1 * w + iy0]
}

/// The cost of cell `c` for the query (without the admissibility test).
fn cost(geom: &GridGeom, sat: &[u32], q: &CellQuery, c: usize, half: usize) -> f64 {
    let x = geom.centre(c);
    let d = x - q.p;
    let dist = ((ALPHA * d.x).powi(2) + d.y * d.y).sqrt();
    let turn = wrap_angle(d.y.atan2(d.x) - q.heading).abs();
    let prev = q.prev_target.map_or(0.0, |t| (x - t).norm());
    let (ix, iy) = geom.split(c);
    let (ix0, iy0) = (ix.saturating_sub(half), iy.saturating_sub(half));
    let (ix1, iy1) = ((ix + half + 1).min(geom.nx), (iy + half + 1).min(geom.ny));
    let full = ((2 * half + 1) * (2 * half + 1)) as f64;
    let gain = box_count(sat, geom.ny, ix0, iy0, ix1, iy1) as f64 / full;
    dist + K_TURN * turn + K_PREV * prev - K_GAIN * gain
}

fn admissible(
    geom: &GridGeom,
    active: &Bitset,
    map: &Bitset,
    q: &CellQuery,
    c: usize,
    voronoi: bool,
) -> bool {
    if map.get(c) || !active.get(c) {
        return false;
    }
    let x = geom.centre(c);
    let dp = (x - q.p).norm_squared();
    if dp <= q.d_s * q.d_s {
        return false;
    }
    if q.excluded
        .iter()
        .any(|e| (x - e).norm_squared() <= q.d_s * q.d_s)
    {
        return false;
    }
    !voronoi || q.neighbours.iter().all(|n| (x - n).norm_squared() >= dp)
}

/// The best admissible cell, or None (hold). Scans every other cell in each
/// direction first (the gain term is smooth), every cell if that finds
/// none; drops the Voronoi condition, then the exclusions, if nothing is
/// left.
pub fn select(
    geom: &GridGeom,
    active: &Bitset,
    map: &Bitset,
    sat: &[u32],
    q: &CellQuery,
) -> Option<usize> {
    let half = ((q.d_s / geom.cell).round() as usize).max(1);
    let no_excl = CellQuery {
        excluded: &[],
        ..*q
    };
    for (query, voronoi) in [(q, true), (q, false), (&no_excl, false)] {
        for stride in [2usize, 1] {
            let mut best: Option<(f64, usize)> = None;
            for ix in (0..geom.nx).step_by(stride) {
                for iy in (0..geom.ny).step_by(stride) {
                    let c = geom.index(ix, iy);
                    if !admissible(geom, active, map, query, c, voronoi) {
                        continue;
                    }
                    let j = cost(geom, sat, query, c, half);
                    if best.is_none_or(|b| j < b.0) {
                        best = Some((j, c));
                    }
                }
            }
            if let Some((jb, cb)) = best {
                if let Some(cur) = q.current
                    && admissible(geom, active, map, query, cur, voronoi)
                    && cost(geom, sat, query, cur, half) <= jb + HYST
                {
                    return Some(cur);
                }
                return Some(cb);
            }
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn summed_area_counts_boxes() {
        let geom = GridGeom::covering(0.0, 0.0, 5.0, 5.0, 1.0);
        let mut active = Bitset::new(geom.cells());
        let map = Bitset::new(geom.cells());
        for c in 0..geom.cells() {
            active.set(c);
        }
        let mut sat = Vec::new();
        summed_area(&geom, &active, &map, &mut sat);
        assert_eq!(box_count(&sat, geom.ny, 0, 0, 5, 5), 25);
        assert_eq!(box_count(&sat, geom.ny, 1, 2, 3, 5), 6);
    }

    #[test]
    fn prefers_cells_along_the_lane_and_ahead() {
        let geom = GridGeom::covering(-25.0, -25.0, 50.0, 50.0, 0.5);
        let mut active = Bitset::new(geom.cells());
        for c in 0..geom.cells() {
            active.set(c);
        }
        let map = Bitset::new(geom.cells());
        let mut sat = Vec::new();
        summed_area(&geom, &active, &map, &mut sat);
        let q = CellQuery {
            p: Vec2::new(0.0, 0.0),
            heading: std::f64::consts::FRAC_PI_2, // north
            prev_target: None,
            current: None,
            neighbours: &[],
            excluded: &[],
            d_s: 5.0,
        };
        let c = select(&geom, &active, &map, &sat, &q).unwrap();
        let x = geom.centre(c);
        assert!(x.y > 4.0 && x.x.abs() < 1.5, "ahead on the lane: {x:?}");
        // a neighbour to the north takes that half (local Voronoi)
        let nb = [Vec2::new(0.0, 12.0)];
        let q2 = CellQuery {
            neighbours: &nb,
            ..q
        };
        let c = select(&geom, &active, &map, &sat, &q2).unwrap();
        assert!(geom.centre(c).y < 6.0);
    }
}
