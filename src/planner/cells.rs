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
}

/// Summed-area table of the active, uncovered cells of one map:
/// `sat[(ix)·(ny+1) + iy]` counts the cells with column < ix and row < iy.
/// The exhaustive oracle's gain; [`select`] counts the box's bits instead.
#[cfg(test)]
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

#[cfg(test)]
fn box_count(sat: &[u32], ny: usize, ix0: usize, iy0: usize, ix1: usize, iy1: usize) -> u32 {
    // cells with ix0 <= ix < ix1, iy0 <= iy < iy1
    let w = ny + 1;
    sat[ix1 * w + iy1] + sat[ix0 * w + iy0] - sat[ix0 * w + iy1] - sat[ix1 * w + iy0]
}

/// The active, uncovered cells of the box of `half` cells about cell `c`
/// (clipped to the grid), and the box's full size: one popcount per column
/// word, so a tick costs what the boxes it looks at cost, not the grid.
fn box_bits(geom: &GridGeom, active: &[u64], map: &[u64], c: usize, half: usize) -> u32 {
    let (ix, iy) = geom.split(c);
    let (ix0, iy0) = (ix.saturating_sub(half), iy.saturating_sub(half));
    let (ix1, iy1) = ((ix + half + 1).min(geom.nx), (iy + half + 1).min(geom.ny));
    let unseen = |w: usize| active[w] & !map[w];
    let mut n = 0;
    for x in ix0..ix1 {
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

/// The cost of cell `c` for the query (without the admissibility test),
/// its gain read from a summed-area table (the oracle's way).
#[cfg(test)]
fn cost(geom: &GridGeom, sat: &[u32], q: &CellQuery, c: usize, half: usize) -> f64 {
    let (ix, iy) = geom.split(c);
    let (ix0, iy0) = (ix.saturating_sub(half), iy.saturating_sub(half));
    let (ix1, iy1) = ((ix + half + 1).min(geom.nx), (iy + half + 1).min(geom.ny));
    cost_of(
        terms(geom, q, c),
        box_count(sat, geom.ny, ix0, iy0, ix1, iy1),
        half,
    )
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
}

impl Pass<'_> {
    fn col_lb(&self, ix: usize) -> f64 {
        let x = self.geom.cx(ix);
        let prev = self.q.prev_target.map_or(0.0, |t| (x - t.x).abs());
        ALPHA * (x - self.q.p.x).abs() + K_PREV * prev - K_GAIN
    }

    fn run(&self) -> Option<(f64, usize)> {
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
        let mut best = (f64::INFINITY, usize::MAX);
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
        let count = box_bits(g, self.active.words(), self.map.words(), c, self.half);
        let j = cost_of((dist, turn, prev), count, self.half);
        if j < best.0 || (j == best.0 && c < best.1) {
            *best = (j, c);
        }
    }
}

/// The passes of a selection, in order — every other cell in each
/// direction first (the gain term is smooth), every cell if that finds
/// none; then without the Voronoi condition, then without the exclusions —
/// and the hysteresis: the current target is kept while admissible and
/// within [`HYST`] of the pass's best. `best(query, voronoi, stride)` is a
/// pass's best (cost, cell), `cost_at(query, cell)` a cell's cost.
fn by_passes(
    geom: &GridGeom,
    active: &Bitset,
    map: &Bitset,
    q: &CellQuery,
    best: impl Fn(&CellQuery, bool, usize) -> Option<(f64, usize)>,
    cost_at: impl Fn(&CellQuery, usize) -> f64,
) -> Option<usize> {
    let no_excl = CellQuery {
        excluded: &[],
        ..*q
    };
    for (query, voronoi) in [(q, true), (q, false), (&no_excl, false)] {
        for stride in [2usize, 1] {
            if let Some((jb, cb)) = best(query, voronoi, stride) {
                if let Some(cur) = q.current
                    && admissible(geom, active, map, query, cur, voronoi)
                    && cost_at(query, cur) <= jb + HYST
                {
                    return Some(cur);
                }
                return Some(cb);
            }
        }
    }
    None
}

/// The best admissible cell, or None (hold): [`by_passes`] over the pruned
/// search.
pub fn select(geom: &GridGeom, active: &Bitset, map: &Bitset, q: &CellQuery) -> Option<usize> {
    let half = ((q.d_s / geom.cell).round() as usize).max(1);
    by_passes(
        geom,
        active,
        map,
        q,
        |query, voronoi, stride| {
            Pass {
                geom,
                active,
                map,
                q: query,
                voronoi,
                stride,
                half,
            }
            .run()
        },
        |query, c| {
            let count = box_bits(geom, active.words(), map.words(), c, half);
            cost_of(terms(geom, query, c), count, half)
        },
    )
}

/// [`select`] as it was first written: every candidate cell scanned, the
/// gain from a summed-area table. The oracle the pruned search must equal.
#[cfg(test)]
pub fn select_exhaustive(
    geom: &GridGeom,
    active: &Bitset,
    map: &Bitset,
    sat: &[u32],
    q: &CellQuery,
) -> Option<usize> {
    let half = ((q.d_s / geom.cell).round() as usize).max(1);
    let scan = |query: &CellQuery, voronoi: bool, stride: usize| {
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
        best
    };
    by_passes(geom, active, map, q, scan, |query, c| {
        cost(geom, sat, query, c, half)
    })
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
        let c = select(&geom, &active, &map, &q).unwrap();
        assert_eq!(Some(c), select_exhaustive(&geom, &active, &map, &sat, &q));
        let x = geom.centre(c);
        assert!(x.y > 4.0 && x.x.abs() < 1.5, "ahead on the lane: {x:?}");
        // a neighbour to the north takes that half (local Voronoi)
        let nb = [Vec2::new(0.0, 12.0)];
        let q2 = CellQuery {
            neighbours: &nb,
            ..q
        };
        let c = select(&geom, &active, &map, &q2).unwrap();
        assert_eq!(Some(c), select_exhaustive(&geom, &active, &map, &sat, &q2));
        assert!(geom.centre(c).y < 6.0);
    }

    /// A map with blobs seen and an active area cut to a disk, or all.
    fn scene(seed: u64, nx: usize, ny: usize) -> (GridGeom, Bitset, Bitset) {
        let geom = GridGeom {
            nx,
            ny,
            cell: 0.5,
            x0: -3.0,
            y0: 7.0,
        };
        let mut rng = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
        let mut next = move || {
            rng ^= rng << 13;
            rng ^= rng >> 7;
            rng ^= rng << 17;
            rng
        };
        let (mut active, mut map) = (Bitset::new(geom.cells()), Bitset::new(geom.cells()));
        let round = next() % 2 == 0;
        let blobs: Vec<(Vec2, f64)> = (0..next() % 12)
            .map(|_| {
                let c = geom.centre((next() % geom.cells() as u64) as usize);
                (c, 1.0 + (next() % 80) as f64 / 10.0)
            })
            .collect();
        let mid = geom.centre(geom.index(nx / 2, ny / 2));
        for c in 0..geom.cells() {
            let x = geom.centre(c);
            if !round || (x - mid).norm() < 0.45 * (nx.min(ny) as f64) * geom.cell {
                active.set(c);
            }
            if blobs.iter().any(|(b, r)| (x - b).norm() < *r) || next() % 50 == 0 {
                map.set(c);
            }
        }
        (geom, active, map)
    }

    use proptest::prelude::*;
    proptest! {
        #![proptest_config(ProptestConfig::with_cases(400))]
        /// The pruned search chooses what scanning every cell chooses:
        /// any map, any boat (on the grid or off it), any neighbours,
        /// exclusions, previous target and current cell.
        #[test]
        fn the_pruned_search_equals_the_exhaustive_scan(
            seed in any::<u64>(),
            nx in 1usize..70,
            ny in 1usize..70,
            p in (-10.0f64..40.0, 0.0f64..50.0),
            heading in -3.2f64..3.2,
            d_s in 0.4f64..6.0,
            prev in proptest::option::of((-5.0f64..35.0, 5.0f64..45.0)),
            nbs in proptest::collection::vec((-5.0f64..35.0, 5.0f64..45.0), 0..6),
            excl in proptest::collection::vec((-5.0f64..35.0, 5.0f64..45.0), 0..4),
            current in proptest::option::of(0usize..5000),
        ) {
            let (geom, active, map) = scene(seed, nx, ny);
            let mut sat = Vec::new();
            summed_area(&geom, &active, &map, &mut sat);
            let nb: Vec<Vec2> = nbs.iter().map(|&(x, y)| Vec2::new(x, y)).collect();
            let ex: Vec<Vec2> = excl.iter().map(|&(x, y)| Vec2::new(x, y)).collect();
            let q = CellQuery {
                p: Vec2::new(p.0, p.1),
                heading,
                prev_target: prev.map(|(x, y)| Vec2::new(x, y)),
                current: current.filter(|&c| c < geom.cells()),
                neighbours: &nb,
                excluded: &ex,
                d_s,
            };
            prop_assert_eq!(
                select(&geom, &active, &map, &q),
                select_exhaustive(&geom, &active, &map, &sat, &q)
            );
        }
    }
}
