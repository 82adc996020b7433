//! Target selection of the `cells` method (BEYOND.md §C): distributed like
//! the paper (each vessel on its own map, merged within d_c, local Voronoi),
//! but re-selected every tick with a cost that prefers sweeping:
//!
//! `J(x) = sqrt((α·Δx)² + Δy²) + k_turn·|wrap(bearing(x) − ψ)| + k_prev·‖x − target‖ − k_gain·g(x)`
//!
//! where Δ = x − p, the cross-lane axis is east (α > 1 makes vessels run
//! north–south in lanes), and g(x) is the share of the (2·d_s)-wide box
//! around x that is active and uncovered in the vessel's map (a popcount over
//! the box's column words, only for the cells the search's bounds leave in
//! the running: see [`select`]). The current target is kept while it is still
//! admissible and within `HYST` of the best.

use std::f64::consts::FRAC_PI_2;

use super::Vec2;
use super::field::wrap_angle;
use super::grid::{Bitset, GridGeom, next_candidate_in, prev_candidate_in};
use super::target::voronoi_rows;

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
    /// With no other cell admissible, a cell by a neighbour's target rather
    /// than none (distributed: the neighbour may never get there, and its
    /// map may be out of date); false: hold (one plan for all, where the
    /// neighbour is on its way, and a second boat there only crowds it).
    pub share: bool,
}

/// The active, uncovered cells of the box of `half` cells about cell `c`
/// (clipped to the grid), and the box's full size: one popcount per column
/// word, so a tick costs what the boxes it looks at cost, not the grid. The
/// count stops, at some value below `least`, once the columns left cannot
/// bring it to `least` (0: the whole count).
fn box_bits(
    geom: &GridGeom,
    active: &[u64],
    map: &[u64],
    c: usize,
    half: usize,
    least: u32,
) -> u32 {
    let (ix, iy) = geom.split(c);
    let (ix0, iy0) = (ix.saturating_sub(half), iy.saturating_sub(half));
    let (ix1, iy1) = ((ix + half + 1).min(geom.nx), (iy + half + 1).min(geom.ny));
    let unseen = |w: usize| active[w] & !map[w];
    let rows = (iy1 - iy0) as u32;
    // what the columns not yet counted can add at most
    let mut open = rows * (ix1 - ix0) as u32;
    let mut n = 0;
    for x in ix0..ix1 {
        if n + open < least {
            return n;
        }
        open -= rows;
        // rows iy0..iy1 of column x: bits a..=b, in one word or two
        let (a, b) = (x * geom.ny + iy0, x * geom.ny + iy1 - 1);
        let (wa, wb) = (a / 64, b / 64);
        let lo = u64::MAX << (a % 64);
        let hi = u64::MAX >> (63 - b % 64);
        n += if wa == wb {
            (unseen(wa) & lo & hi).count_ones()
        } else {
            let mid: u32 = (wa + 1..wb).map(|w| unseen(w).count_ones()).sum();
            (unseen(wa) & lo).count_ones() + mid + (unseen(wb) & hi).count_ones()
        };
    }
    n
}

/// The lane-weighted distance to the cell centred at `x` and the distance
/// from the previous target: the parts of its cost that need neither the
/// map nor an arctangent.
fn dist_prev(q: &CellQuery, x: Vec2) -> (f64, f64) {
    let d = x - q.p;
    let dist = ((ALPHA * d.x).powi(2) + d.y * d.y).sqrt();
    (dist, q.prev_target.map_or(0.0, |t| (x - t).norm()))
}

/// The turn to face the cell centred at `x`, rad.
fn turn_to(q: &CellQuery, x: Vec2) -> f64 {
    let d = x - q.p;
    wrap_angle(d.y.atan2(d.x) - q.heading).abs()
}

/// The parts of a cell's cost that do not need the map: the lane-weighted
/// distance, the turn to face it, the distance to the previous target.
fn terms(geom: &GridGeom, q: &CellQuery, c: usize) -> (f64, f64, f64) {
    let x = geom.centre(c);
    let (dist, prev) = dist_prev(q, x);
    (dist, turn_to(q, x), prev)
}

/// The cost from its terms and the box's count of unseen cells.
fn cost_of((dist, turn, prev): (f64, f64, f64), count: u32, half: usize) -> f64 {
    let full = ((2 * half + 1) * (2 * half + 1)) as f64;
    let gain = count as f64 / full;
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

/// Slack of the lower bounds against rounding, m of cost.
const EPS: f64 = 1e-9;

/// One pass of the pruned search: the admissible cell of least cost among
/// those with both indices multiples of `stride`, ties to the lower index —
/// exactly what scanning them all would give. Columns are taken outward
/// from the least of the column bound `α|Δx| + k_prev·|x − x_prev| − k_gain`
/// (every cost in the column is at least that: it is convex in x, so the
/// search stops when both fronts pass the best cost), rows outward from the
/// boat's until their bound passes it; covered words are skipped whole.
struct Pass<'a> {
    geom: &'a GridGeom,
    active: &'a Bitset,
    map: &'a Bitset,
    q: &'a CellQuery<'a>,
    voronoi: bool,
    stride: usize,
    half: usize,
    /// The boat's heading as a unit vector.
    facing: Vec2,
}

impl Pass<'_> {
    fn col_lb(&self, ix: usize) -> f64 {
        let x = self.geom.cx(ix);
        let prev = self.q.prev_target.map_or(0.0, |t| (x - t.x).abs());
        ALPHA * (x - self.q.p.x).abs() + K_PREV * prev - K_GAIN
    }

    /// The best among those costing at most `bound`.
    fn run(&self, bound: f64) -> Option<(f64, usize)> {
        let (g, s) = (self.geom, self.stride);
        let last = (g.nx - 1) / s * s;
        // the least column bound is next to a kink (the boat's x, the
        // previous target's x)
        let mut start = (f64::INFINITY, 0usize);
        let kinks = [Some(self.q.p.x), self.q.prev_target.map(|t| t.x)];
        for x in kinks.into_iter().flatten() {
            let f = (g.fx(x) - 0.5).clamp(0.0, last as f64);
            let below = (f / s as f64).floor() as usize * s;
            for ix in [below, (below + s).min(last)] {
                let lb = self.col_lb(ix);
                if lb < start.0 || (lb == start.0 && ix < start.1) {
                    start = (lb, ix);
                }
            }
        }
        let mut best = (bound, usize::MAX);
        let from = ((g.fy(self.q.p.y) - 0.5)
            .round()
            .clamp(0.0, (g.ny - 1) as f64)) as usize;
        let mut near = Vec::new();
        // the current target's cell (or the candidate at its corner) first:
        // usually the best or near it, its cost bounds the search at once
        if let Some(cur) = self.q.current {
            let (ix, iy) = g.split(cur);
            let c = g.index(ix / s * s, iy / s * s);
            if self.active.get(c) && !self.map.get(c) {
                self.consider(c, self.q.excluded, &mut best);
            }
        }
        let (mut left, mut right) = (start.1 as isize, start.1 + s);
        // the Voronoi cell is convex and holds the boat: when the boat is
        // within the grid's rows, a column beyond the boat's that misses the
        // cell ends that side
        let own = g.fx(self.q.p.x) - 0.5;
        let band = (g.cy(0)..=g.cy(g.ny - 1)).contains(&self.q.p.y);
        let (mut left_out, mut right_out) = (false, false);
        loop {
            let l = (left >= 0 && !left_out).then(|| self.col_lb(left as usize));
            let r = (right <= last && !right_out).then(|| self.col_lb(right));
            let go_left = match (l, r) {
                (Some(a), Some(b)) => a <= b,
                (Some(_), None) => true,
                (None, Some(_)) => false,
                (None, None) => break,
            };
            let (ix, lb) = if go_left {
                (left as usize, l.unwrap_or(f64::INFINITY))
            } else {
                (right, r.unwrap_or(f64::INFINITY))
            };
            if lb > best.0 + EPS {
                break;
            }
            if go_left {
                left -= s as isize;
            } else {
                right += s;
            }
            if !self.column(ix, from, &mut near, &mut best) && band {
                if go_left && (ix as f64) < own {
                    left_out = true;
                } else if !go_left && (ix as f64) > own {
                    right_out = true;
                }
            }
        }
        (best.1 != usize::MAX).then_some(best)
    }

    /// The column's candidates, upward then downward from the boat's row
    /// `from`; `near` is room for the exclusions that reach the column.
    /// False when the column misses the boat's Voronoi cell.
    fn column(
        &self,
        ix: usize,
        from: usize,
        near: &mut Vec<Vec2>,
        best: &mut (f64, usize),
    ) -> bool {
        let (g, q) = (self.geom, self.q);
        let x = g.cx(ix);
        let (lo, hi) = if self.voronoi {
            match voronoi_rows(g, q.p, q.neighbours, x, 0, g.ny - 1) {
                Some(r) => r,
                None => return false,
            }
        } else {
            (0, g.ny - 1)
        };
        let ax = ALPHA * (x - q.p.x);
        let base = q.prev_target.map_or(0.0, |t| K_PREV * (x - t.x).abs()) - K_GAIN;
        // the neighbours' targets that can exclude a cell of this column
        let ds = q.d_s;
        near.clear();
        near.extend(
            q.excluded
                .iter()
                .filter(|e| (e.x - x).abs() <= ds + EPS)
                .copied(),
        );
        let row_lb = |iy: usize| (ax * ax + (g.cy(iy) - q.p.y).powi(2)).sqrt() + base;
        let col0 = ix * g.ny;
        let (yes, no) = (self.active.words(), self.map.words());
        // the rows a pass takes (every other one: those of the column's
        // parity in each word)
        let pick = match (self.stride, col0 % 2) {
            (1, _) => u64::MAX,
            (_, 0) => 0x5555_5555_5555_5555,
            _ => 0xAAAA_AAAA_AAAA_AAAA,
        };
        // upward: rows from..=hi
        let mut a = col0 + from.max(lo);
        while let Some(c) = next_candidate_in(yes, no, a, col0 + hi, pick) {
            if row_lb(c - col0) > best.0 + EPS {
                break;
            }
            a = c + 1;
            self.consider(c, near, best);
        }
        // downward: rows lo..from
        if from == 0 || from - 1 < lo {
            return true;
        }
        let mut b = col0 + (from - 1).min(hi);
        while let Some(c) = prev_candidate_in(yes, no, col0 + lo, b, pick) {
            if row_lb(c - col0) > best.0 + EPS {
                break;
            }
            self.consider(c, near, best);
            if c == col0 + lo {
                break;
            }
            b = c - 1;
        }
        true
    }

    /// Cell `c` (active, unseen) against the best so far: the cheap bounds
    /// first, the admissibility tests, the box's count last.
    fn consider(&self, c: usize, near: &[Vec2], best: &mut (f64, usize)) {
        let (g, q) = (self.geom, self.q);
        let x = g.centre(c);
        let dp = (x - q.p).norm_squared();
        let ds2 = q.d_s * q.d_s;
        if dp <= ds2 {
            return;
        }
        // [`terms`] in two steps: the turn (an arctangent) only for a cell
        // the distances leave in the running
        let (dist, prev) = dist_prev(q, x);
        if dist + K_PREV * prev - K_GAIN > best.0 + EPS {
            return;
        }
        // a lower bound of the turn without the arctangent: with cos θ = u
        // and sin θ = v ≥ 0, θ = asin(v) ≥ v below a right angle, and
        // θ = π/2 + asin(−u) ≥ π/2 − u beyond it
        let (d, r) = (x - q.p, dp.sqrt());
        let (u, v) = (d.dot(&self.facing) / r, d.perp(&self.facing).abs() / r);
        let turn_lb = if u >= 0.0 { v } else { FRAC_PI_2 - u } - 1e-9;
        if dist + K_TURN * turn_lb + K_PREV * prev - K_GAIN > best.0 + EPS {
            return;
        }
        let turn = turn_to(q, x);
        if dist + K_TURN * turn + K_PREV * prev - K_GAIN > best.0 + EPS {
            return;
        }
        if near.iter().any(|e| (x - e).norm_squared() <= ds2) {
            return;
        }
        if self.voronoi && !q.neighbours.iter().all(|n| (x - n).norm_squared() >= dp) {
            return;
        }
        // the count the gain needs for the cell to be in the running: the
        // box's count stops early below it
        let full = ((2 * self.half + 1) * (2 * self.half + 1)) as f64;
        let rest = dist + K_TURN * turn + K_PREV * prev - best.0 - EPS;
        let least = (rest * full / K_GAIN - 1e-6).ceil().max(0.0) as u32;
        let count = box_bits(
            g,
            self.active.words(),
            self.map.words(),
            c,
            self.half,
            least,
        );
        if count < least {
            return;
        }
        let j = cost_of((dist, turn, prev), count, self.half);
        if j < best.0 || (j == best.0 && c < best.1) {
            *best = (j, c);
        }
    }
}

/// The passes of a selection, in order — every other cell in each
/// direction first (the gain term is smooth), every cell if that finds
/// none; then without the Voronoi condition, then without the exclusions —
/// and the hysteresis: the current target, while admissible in a pass, is
/// kept unless a cell of the pass beats it by more than [`HYST`], so only
/// those are searched for (none among every other cell: kept).
/// `best(query, voronoi, stride, bound)` is a pass's best (cost, cell)
/// among those costing at most `bound`, `cost_at(query, cell)` a cell's
/// cost.
fn by_passes(
    geom: &GridGeom,
    active: &Bitset,
    map: &Bitset,
    q: &CellQuery,
    best: impl Fn(&CellQuery, bool, usize, f64) -> Option<(f64, usize)>,
    cost_at: impl Fn(&CellQuery, usize) -> f64,
) -> Option<usize> {
    let no_excl = CellQuery {
        excluded: &[],
        ..*q
    };
    let passes: &[(&CellQuery, bool)] = if q.share {
        &[(q, true), (q, false), (&no_excl, false)]
    } else {
        &[(q, true), (q, false)]
    };
    for &(query, voronoi) in passes {
        let keep = q
            .current
            .filter(|&c| admissible(geom, active, map, query, c, voronoi))
            .map(|c| (c, cost_at(query, c)));
        let bound = keep.map_or(f64::INFINITY, |(_, j)| j - HYST);
        for stride in [2usize, 1] {
            match best(query, voronoi, stride, bound) {
                Some((jb, cb)) => {
                    return Some(match keep {
                        Some((cur, j)) if j <= jb + HYST => cur,
                        _ => cb,
                    });
                }
                None if keep.is_some() => return keep.map(|(cur, _)| cur),
                None => {}
            }
        }
    }
    None
}

/// The best admissible cell, or None (hold): [`by_passes`] over the pruned
/// search.
pub fn select(geom: &GridGeom, active: &Bitset, map: &Bitset, q: &CellQuery) -> Option<usize> {
    let half = ((q.d_s / geom.cell).round() as usize).max(1);
    // every pass's query has the boat's heading
    let facing = Vec2::new(q.heading.cos(), q.heading.sin());
    by_passes(
        geom,
        active,
        map,
        q,
        |query, voronoi, stride, bound| {
            Pass {
                geom,
                active,
                map,
                q: query,
                voronoi,
                stride,
                half,
                facing,
            }
            .run(bound)
        },
        |query, c| {
            let count = box_bits(geom, active.words(), map.words(), c, half, 0);
            cost_of(terms(geom, query, c), count, half)
        },
    )
}

#[cfg(test)]
#[path = "cells_tests.rs"]
mod tests;
