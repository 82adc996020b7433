//! Virtual-target selection (eqs 18–20, PLANNER.md §6).
//!
//! Maps are binary, so `argmax ξ_i = argmin k1‖p_i − x‖ + k2‖p_i^t − x‖`
//! over the admissible cells; ties go to the lowest cell index.
//!
//! [`select_fast`] finds the same cell as the exhaustive [`select_naive`]
//! (kept as the test oracle and benchmark baseline) without looking at most
//! of the map: the cost is convex, so its lower bound per column,
//! `k1·|x − p.x| + k2·|x − q.x|`, is convex over the columns and the search
//! walks outward from the best column and stops once the bound exceeds the
//! best cell found. Inside a column the cost is convex in y: from the
//! column's minimum it scans up and down over the uncovered active bits of
//! the map word by word, and the first admissible cell each way is that
//! direction's best. The local-Voronoi condition is a half-plane per
//! neighbour, i.e. an interval of each column, which bounds the scan.

use super::Vec2;
use super::grid::{Area, GridGeom, next_candidate, prev_candidate};

/// Everything that decides which cells vessel i may choose and what they cost.
#[derive(Clone, Copy, Debug)]
pub struct SelectQuery<'a> {
    /// The vessel's position p_i.
    pub p: Vec2,
    /// Its current virtual target p_i^t.
    pub q: Vec2,
    /// Positions of its neighbours (local-Voronoi condition).
    pub neighbours: &'a [Vec2],
    /// Centres of disks (radius d_s) excluded for this selection (trigger 3).
    pub excluded: &'a [Vec2],
    /// Cells banned for this vessel (sorted).
    pub banned: &'a [u32],
    pub d_s: f64,
    pub k1: f64,
    pub k2: f64,
    /// Whether the local-Voronoi condition applies (dropped by the fallback).
    pub voronoi: bool,
}

impl SelectQuery<'_> {
    /// The cost whose argmin is the revenue's argmax (eqs 18–20).
    #[inline]
    pub fn cost(&self, x: Vec2) -> f64 {
        self.k1 * (self.p - x).norm() + self.k2 * (self.q - x).norm()
    }

    /// The conditions of the admissible set other than "active and
    /// uncovered": beyond d_s, in the local Voronoi cell, not banned, not in
    /// an excluded disk.
    #[inline]
    pub fn admissible(&self, x: Vec2, cell: usize) -> bool {
        let ds2 = self.d_s * self.d_s;
        let di2 = (x - self.p).norm_squared();
        di2 > ds2
            && self.banned.binary_search(&(cell as u32)).is_err()
            && self.excluded.iter().all(|e| (x - e).norm_squared() > ds2)
            && (!self.voronoi
                || self
                    .neighbours
                    .iter()
                    .all(|pj| (x - pj).norm_squared() >= di2))
    }
}

/// Exhaustive selection over every cell: O(cells). The oracle.
pub fn select_naive(
    area: &Area,
    covered: impl Fn(usize) -> bool,
    q: &SelectQuery,
) -> Option<usize> {
    let g = &area.geom;
    let mut best: Option<(f64, usize)> = None;
    for idx in 0..g.cells() {
        if !area.is_active(idx) || covered(idx) {
            continue;
        }
        let x = g.centre(idx);
        if !q.admissible(x, idx) {
            continue;
        }
        let f = q.cost(x);
        if best.is_none_or(|(bf, _)| f < bf) {
            best = Some((f, idx));
        }
    }
    best.map(|(_, i)| i)
}

/// Pruned selection over a bitset map; returns exactly what [`select_naive`]
/// returns.
pub fn select_fast(area: &Area, map: &[u64], q: &SelectQuery) -> Option<usize> {
    if area.active_count() == 0 {
        return None;
    }
    let g = &area.geom;
    let b = area.bounds();
    let active = area.active().words();
    let col_lb = |ix: usize| {
        let x = g.cx(ix);
        q.k1 * (x - q.p.x).abs() + q.k2 * (x - q.q.x).abs()
    };
    // The column bound is convex and piecewise linear with kinks at p.x and
    // q.x: its minimum over the columns is next to one of them.
    let mut start = b.ix0;
    let mut start_lb = f64::INFINITY;
    for x in [q.p.x, q.q.x] {
        let f = g.fx(x) - 0.5;
        for c in [f.floor(), f.ceil()] {
            let c = (c.max(b.ix0 as f64).min(b.ix1 as f64)) as usize;
            let lb = col_lb(c);
            if lb < start_lb || (lb == start_lb && c < start) {
                start = c;
                start_lb = lb;
            }
        }
    }
    let mut best = (f64::INFINITY, usize::MAX);
    let mut left = start as isize; // next column to the west (inclusive)
    let mut right = start + 1; // next column to the east
    loop {
        let l_lb = if left >= b.ix0 as isize {
            col_lb(left as usize)
        } else {
            f64::INFINITY
        };
        let r_lb = if right <= b.ix1 {
            col_lb(right)
        } else {
            f64::INFINITY
        };
        let (ix, lb) = if l_lb <= r_lb {
            (left as usize, l_lb)
        } else {
            (right, r_lb)
        };
        if lb.is_infinite() || lb > best.0 {
            break;
        }
        if l_lb <= r_lb {
            left -= 1;
        } else {
            right += 1;
        }
        scan_column(area, active, map, q, ix, &mut best);
    }
    (best.1 != usize::MAX).then_some(best.1)
}

/// A generous interval `lo..=hi` (within the given one) of the rows of the
/// column at `x` inside the local Voronoi cell of a boat at `p`: a
/// half-plane per neighbour, `|c − p_j|² ≥ |c − p|²  ⇔  A·y + B ≥ 0`; None
/// when the column misses the cell. Cells are still checked exactly; the
/// interval only bounds a scan (of this method and of `cells`).
pub fn voronoi_rows(
    g: &GridGeom,
    p: Vec2,
    neighbours: &[Vec2],
    x: f64,
    lo: usize,
    hi: usize,
) -> Option<(usize, usize)> {
    let (mut lo, mut hi) = (lo as f64, hi as f64);
    for pj in neighbours {
        let a = 2.0 * (p.y - pj.y);
        let bb = 2.0 * x * (p.x - pj.x) + pj.norm_squared() - p.norm_squared();
        if a.abs() < 1e-12 {
            if bb < -1e-6 {
                return None;
            }
            continue;
        }
        let fy = g.fy(-bb / a) - 0.5;
        if a > 0.0 {
            lo = lo.max(fy.ceil() - 1.0);
        } else {
            hi = hi.min(fy.floor() + 1.0);
        }
        if lo > hi {
            return None;
        }
    }
    Some((lo as usize, hi as usize))
}

// Long on purpose: the hot loop of target selection (eq 11 over one grid column), kept whole for the compiler; the naive oracle pins it.
fn scan_column(
    area: &Area,
    active: &[u64],
    map: &[u64],
    q: &SelectQuery,
    ix: usize,
    best: &mut (f64, usize),
) {
    let g = &area.geom;
    let b = area.bounds();
    let x = g.cx(ix);
    let (lo, hi) = if q.voronoi {
        match voronoi_rows(g, q.p, q.neighbours, x, b.iy0, b.iy1) {
            Some(r) => r,
            None => return,
        }
    } else {
        (b.iy0, b.iy1)
    };
    let cost_at = |iy: usize| q.cost(Vec2::new(x, g.cy(iy)));
    // argmin of the convex cost over [lo, hi]: it lies between the rows of
    // p and q (± one cell), clamped to the interval.
    let (ya, yb) = if q.p.y <= q.q.y {
        (q.p.y, q.q.y)
    } else {
        (q.q.y, q.p.y)
    };
    let ra = ((g.fy(ya) - 0.5).floor() - 1.0).max(lo as f64);
    let rb = ((g.fy(yb) - 0.5).ceil() + 1.0).min(hi as f64);
    let ystar = if rb < lo as f64 {
        lo
    } else if ra > hi as f64 {
        hi
    } else if ra > rb {
        // empty search range: the interval lies to one side
        if (ra as usize) >= hi { hi } else { lo }
    } else {
        let (mut a, mut z) = (ra as usize, rb as usize);
        // first iy in [a, z] with cost(iy + 1) >= cost(iy)
        while a < z {
            let m = a + (z - a) / 2;
            if cost_at(m + 1) >= cost_at(m) {
                z = m;
            } else {
                a = m + 1;
            }
        }
        a
    };
    let col = ix * g.ny;
    // upward: indices grow, so an equal cost never beats the best found
    let mut pos = ystar;
    while pos <= hi {
        let Some(c) = next_candidate(active, map, col + pos, col + hi) else {
            break;
        };
        let iy = c - col;
        let xc = Vec2::new(x, g.cy(iy));
        let f = q.cost(xc);
        if f > best.0 || (f == best.0 && c > best.1) {
            break;
        }
        if q.admissible(xc, c) {
            *best = (f, c);
            break;
        }
        pos = iy + 1;
    }
    // downward: an equal cost at a lower index wins, so go on while equal
    if ystar == 0 || ystar - 1 < lo {
        return;
    }
    let mut pos = ystar - 1;
    while let Some(c) = prev_candidate(active, map, col + lo, col + pos) {
        let iy = c - col;
        let xc = Vec2::new(x, g.cy(iy));
        let f = q.cost(xc);
        if f > best.0 {
            break;
        }
        if (f < best.0 || c < best.1) && q.admissible(xc, c) {
            *best = (f, c);
        }
        if iy == lo {
            break;
        }
        pos = iy - 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::planner::config::{Extent, PlannerConfig};
    use crate::planner::grid::Bitset;
    use proptest::prelude::*;

    fn area(static_side: f64, cell: f64) -> Area {
        Area::from_config(&PlannerConfig {
            cell,
            area_initial: Extent::square(static_side),
            area_final: Extent::square(static_side),
            growth: 0.0,
            ..PlannerConfig::default()
        })
    }

    /// The revenue ξ of eq 18 (with the exp), for checking argmin ≡ argmax.
    fn revenue(q: &SelectQuery, covered: bool, x: Vec2, rho: f64) -> f64 {
        let lambda = (-q.k1 * (q.p - x).norm() - q.k2 * (q.q - x).norm()).exp();
        (1.0 - covered as u8 as f64) * (rho + (1.0 - rho) * lambda)
    }

    #[test]
    fn argmin_cost_is_argmax_revenue() {
        let a = area(20.0, 0.5);
        let map = Bitset::new(a.geom.cells());
        let q = SelectQuery {
            p: Vec2::new(1.3, -2.2),
            q: Vec2::new(4.0, 3.0),
            neighbours: &[],
            excluded: &[],
            banned: &[],
            d_s: 5.0,
            k1: 0.04,
            k2: 0.01,
            voronoi: true,
        };
        let got = select_naive(&a, |i| map.get(i), &q).unwrap();
        let mut best = (f64::NEG_INFINITY, 0usize);
        for idx in 0..a.geom.cells() {
            let x = a.geom.centre(idx);
            if !q.admissible(x, idx) {
                continue;
            }
            let r = revenue(&q, map.get(idx), x, 0.2);
            if r > best.0 {
                best = (r, idx);
            }
        }
        assert_eq!(got, best.1);
        assert_eq!(select_fast(&a, map.words(), &q), Some(got));
    }

    #[test]
    fn voronoi_tie_goes_to_self() {
        // A cell equidistant from i and its neighbour is admissible for i (≥).
        let a = area(20.0, 0.5);
        let map = Bitset::new(a.geom.cells());
        let p = Vec2::new(-5.25, 0.25);
        let nb = [Vec2::new(5.75, 0.25)];
        let q = SelectQuery {
            p,
            q: p,
            neighbours: &nb,
            excluded: &[],
            banned: &[],
            d_s: 5.0,
            k1: 0.04,
            k2: 0.01,
            voronoi: true,
        };
        // the cell centred at x = 0.25 is equidistant
        let idx = a.geom.cell_at(Vec2::new(0.25, 0.25)).unwrap();
        let x = a.geom.centre(idx);
        assert_eq!((x - p).norm_squared(), (x - nb[0]).norm_squared());
        assert!(q.admissible(x, idx));
        let beyond = a.geom.cell_at(Vec2::new(0.75, 0.25)).unwrap();
        assert!(!q.admissible(a.geom.centre(beyond), beyond));
        // the chosen cell lies in i's half
        let got = select_fast(&a, map.words(), &q).unwrap();
        assert!(a.geom.centre(got).x <= 0.25);
        assert_eq!(Some(got), select_naive(&a, |i| map.get(i), &q));
    }

    #[test]
    fn nothing_admissible_gives_none() {
        let a = area(10.0, 0.5);
        let mut map = Bitset::new(a.geom.cells());
        for i in 0..a.geom.cells() {
            map.set(i);
        }
        let q = SelectQuery {
            p: Vec2::zeros(),
            q: Vec2::zeros(),
            neighbours: &[],
            excluded: &[],
            banned: &[],
            d_s: 1.0,
            k1: 0.04,
            k2: 0.01,
            voronoi: true,
        };
        assert_eq!(select_fast(&a, map.words(), &q), None);
        assert_eq!(select_naive(&a, |i| map.get(i), &q), None);
    }

    fn pt(r: f64) -> impl Strategy<Value = Vec2> {
        (-r..r, -r..r).prop_map(|(x, y)| Vec2::new(x, y))
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(300))]
        #[test]
        fn fast_equals_naive(
            p in pt(14.0),
            tq in pt(14.0),
            nbs in proptest::collection::vec(pt(14.0), 0..4),
            exc in proptest::collection::vec(pt(14.0), 0..2),
            covered_frac in 0.0f64..1.0,
            blobs in proptest::collection::vec((pt(14.0), 0.5f64..6.0), 0..6),
            seed in any::<u64>(),
            k2 in prop_oneof![Just(0.0), 0.0f64..0.1],
            k1 in 0.001f64..0.2,
            voronoi in any::<bool>(),
            ban_n in 0usize..5,
        ) {
            let a = area(28.0, 0.5);
            let g = a.geom;
            let mut map = Bitset::new(g.cells());
            // random covered cells plus covered disks
            let mut s = seed | 1;
            for idx in 0..g.cells() {
                s ^= s << 13; s ^= s >> 7; s ^= s << 17;
                let c = g.centre(idx);
                let in_blob = blobs.iter().any(|(b, r)| (c - b).norm() < *r);
                if in_blob || ((s % 1000) as f64) < covered_frac * 300.0 {
                    map.set(idx);
                }
            }
            let mut banned: Vec<u32> = (0..ban_n).map(|k| ((seed >> (k * 8)) % g.cells() as u64) as u32).collect();
            banned.sort_unstable();
            banned.dedup();
            let q = SelectQuery { p, q: tq, neighbours: &nbs, excluded: &exc, banned: &banned, d_s: 5.0, k1, k2, voronoi };
            let naive = select_naive(&a, |i| map.get(i), &q);
            let fast = select_fast(&a, map.words(), &q);
            prop_assert_eq!(fast, naive);
        }
    }
}
