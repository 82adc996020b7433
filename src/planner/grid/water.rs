//! Water on the grid: which cells are water (inside the outline, outside
//! its islands and keep-out zones), how far each is from the shore, which
//! are navigable (at least the shore margin from it, in the largest
//! connected body of navigable water), which can be seen from there, and
//! paths through navigable water.
//!
//! Built once per mission from the water's rings (even-odd: an outline and
//! its holes, non-overlapping) by a scanline rasteriser and two exact
//! Euclidean distance transforms (Felzenszwalb & Huttenlocher's separable
//! lower envelope of parabolas) that also give each cell its nearest shore
//! or navigable cell.

use std::cmp::Reverse;
use std::collections::BinaryHeap;

use super::{Bitset, GridGeom};
use crate::planner::Vec2;

/// Far enough to be "no feature" in a squared distance, cells².
const FAR: f64 = 1e18;

/// The water of a mission on its grid.
#[derive(Clone, Debug)]
pub struct WaterMap {
    pub geom: GridGeom,
    water: Bitset,
    navigable: Bitset,
    /// Distance from each cell centre to the shore (the nearest non-water
    /// cell centre, less half a cell), m; off the water, minus the distance
    /// to the nearest water cell centre less half a cell (the way back).
    shore: Vec<f32>,
    /// The nearest navigable cell of every cell (`u32::MAX`: none).
    nearest_nav: Vec<u32>,
    /// Water cells that a sensor of range `d_s` reaches from navigable water.
    seeable: Bitset,
    margin: f64,
    water_cells: usize,
}

impl WaterMap {
    /// The water inside `rings` (even-odd) on `geom`, navigable at least
    /// `margin` from the shore, seen by a sensor of range `d_s` (cells
    /// farther than `d_s − 0.5 m` from navigable water are unreachable).
    pub fn new(geom: GridGeom, rings: &[Vec<Vec2>], margin: f64, d_s: f64) -> WaterMap {
        let water = rasterise(&geom, rings);
        let water_cells = water.count_ones();
        // shore distance: to the nearest non-water cell, off-grid counting as land
        let (px, py) = (geom.nx + 2, geom.ny + 2);
        let mut f = vec![FAR; px * py];
        for (ix, col) in f.chunks_mut(py).enumerate() {
            for (iy, v) in col.iter_mut().enumerate() {
                let on_grid = ix > 0 && iy > 0 && ix <= geom.nx && iy <= geom.ny;
                if !on_grid || !water.get(geom.index(ix - 1, iy - 1)) {
                    *v = 0.0;
                }
            }
        }
        let (d2, _) = edt(px, py, &f);
        let mut shore = vec![0f32; geom.cells()];
        let mut navigable = Bitset::new(geom.cells());
        for (idx, s) in shore.iter_mut().enumerate() {
            if !water.get(idx) {
                continue;
            }
            let (ix, iy) = geom.split(idx);
            let d = (d2[(ix + 1) * py + iy + 1].sqrt() - 0.5) * geom.cell;
            *s = d as f32;
            if d >= margin {
                navigable.set(idx);
            }
        }
        keep_largest_component(&geom, &mut navigable);
        // off the water: how far back to it, negative
        let f: Vec<f64> = (0..geom.cells())
            .map(|i| if water.get(i) { 0.0 } else { FAR })
            .collect();
        let (d2, _) = edt(geom.nx, geom.ny, &f);
        for (idx, s) in shore.iter_mut().enumerate() {
            if !water.get(idx) && d2[idx] < FAR / 2.0 {
                *s = -((d2[idx].sqrt() - 0.5).max(0.0) * geom.cell) as f32;
            }
        }
        // nearest navigable cell, and what a boat there sees
        let f: Vec<f64> = (0..geom.cells())
            .map(|i| if navigable.get(i) { 0.0 } else { FAR })
            .collect();
        let (d2, nearest) = edt(geom.nx, geom.ny, &f);
        let reach = ((d_s - 0.5).max(0.0) / geom.cell).powi(2);
        let mut seeable = Bitset::new(geom.cells());
        let mut nearest_nav = vec![u32::MAX; geom.cells()];
        for idx in 0..geom.cells() {
            if d2[idx] < FAR / 2.0 {
                nearest_nav[idx] = nearest[idx];
                if water.get(idx) && d2[idx] <= reach {
                    seeable.set(idx);
                }
            }
        }
        WaterMap {
            geom,
            water,
            navigable,
            shore,
            nearest_nav,
            seeable,
            margin,
            water_cells,
        }
    }

    /// The shore margin, m.
    pub fn margin(&self) -> f64 {
        self.margin
    }

    pub fn is_water(&self, idx: usize) -> bool {
        self.water.get(idx)
    }

    pub fn is_navigable(&self, idx: usize) -> bool {
        self.navigable.get(idx)
    }

    /// Whether a boat in navigable water can see cell `idx`.
    pub fn is_seeable(&self, idx: usize) -> bool {
        self.seeable.get(idx)
    }

    pub fn water_cells(&self) -> usize {
        self.water_cells
    }

    /// Water cells no boat can see from navigable water.
    pub fn unreachable_cells(&self) -> usize {
        self.water_cells - self.seeable.count_ones()
    }

    /// [`Self::unreachable_cells`] as an area, m².
    pub fn unreachable_m2(&self) -> f64 {
        self.unreachable_cells() as f64 * self.geom.cell * self.geom.cell
    }

    pub fn navigable_cells(&self) -> usize {
        self.navigable.count_ones()
    }

    /// The distance from `p` to the shore, m, at most: its cell's, less
    /// half the cell's diagonal (any point of the cell may be that much
    /// nearer); off the water, 0 or less: minus how far it is back to the
    /// water, so that a boat carried ashore has a way back to follow; −1
    /// off the grid (a rollout that leaves it is as bad as any other).
    pub fn shore_distance(&self, p: Vec2) -> f64 {
        match self.geom.cell_at(p) {
            Some(idx) if self.water.get(idx) => {
                self.shore[idx] as f64 - self.geom.cell * std::f64::consts::FRAC_1_SQRT_2
            }
            Some(idx) => self.shore[idx] as f64,
            None => -1.0,
        }
    }

    /// Whether `p` is in navigable water.
    pub fn navigable_at(&self, p: Vec2) -> bool {
        self.geom.cell_at(p).is_some_and(|i| self.navigable.get(i))
    }

    /// The navigable cell nearest to `p` (clamped onto the grid).
    pub fn nearest_navigable(&self, p: Vec2) -> Option<usize> {
        let g = &self.geom;
        let ix = g.fx(p.x).floor().clamp(0.0, (g.nx - 1) as f64) as usize;
        let iy = g.fy(p.y).floor().clamp(0.0, (g.ny - 1) as f64) as usize;
        let n = self.nearest_nav[g.index(ix, iy)];
        (n != u32::MAX).then_some(n as usize)
    }

    /// Whether the straight run from `a` to `b` stays in navigable water,
    /// except for its start inside the shore band (a boat that is already
    /// nearer the shore than the margin may head out of it through water).
    pub fn clear_line(&self, a: Vec2, b: Vec2) -> bool {
        let d = b - a;
        let len = d.norm();
        let step = self.geom.cell * 0.5;
        let n = (len / step).ceil().max(1.0) as usize;
        let band = self.margin + self.geom.cell;
        for k in 0..=n {
            let p = a + d * (k as f64 / n as f64);
            let Some(idx) = self.geom.cell_at(p) else {
                return false;
            };
            if self.navigable.get(idx) {
                continue;
            }
            if !(self.water.get(idx) && (p - a).norm() <= band) {
                return false;
            }
        }
        true
    }

    /// A shortest 8-connected path through navigable cells from the cell
    /// nearest `from` to `goal` (A*, octile distance), as cell indices from
    /// the start; `None` if there is none.
    pub fn path(&self, from: Vec2, goal: usize) -> Option<Vec<usize>> {
        let start = self.nearest_navigable(from)?;
        if !self.navigable.get(goal) {
            return None;
        }
        let g = self.geom;
        let (gx, gy) = g.split(goal);
        let h = |idx: usize| {
            let (x, y) = g.split(idx);
            let (dx, dy) = (x.abs_diff(gx) as f64, y.abs_diff(gy) as f64);
            dx.max(dy) + (std::f64::consts::SQRT_2 - 1.0) * dx.min(dy)
        };
        // f64 costs and a closed set: with f32 costs rounded on storing, a
        // re-expanded cell could relax its neighbours again and again (an
        // endless search, its heap growing without bound)
        let mut cost = vec![f64::INFINITY; g.cells()];
        let mut came = vec![u32::MAX; g.cells()];
        let mut closed = Bitset::new(g.cells());
        let mut open = BinaryHeap::new();
        cost[start] = 0.0;
        open.push(Reverse((ordered(h(start)), start)));
        while let Some(Reverse((_, cur))) = open.pop() {
            if closed.get(cur) {
                continue;
            }
            closed.set(cur);
            if cur == goal {
                let mut out = vec![goal];
                let mut c = goal;
                while c != start {
                    c = came[c] as usize;
                    out.push(c);
                }
                out.reverse();
                return Some(out);
            }
            let (cx, cy) = g.split(cur);
            let here = cost[cur];
            for (dx, dy) in NEIGHBOURS {
                let (nx, ny) = (cx as isize + dx, cy as isize + dy);
                if nx < 0 || ny < 0 || nx >= g.nx as isize || ny >= g.ny as isize {
                    continue;
                }
                let next = g.index(nx as usize, ny as usize);
                if !self.navigable.get(next) || closed.get(next) {
                    continue;
                }
                let step = if dx != 0 && dy != 0 {
                    std::f64::consts::SQRT_2
                } else {
                    1.0
                };
                let c = here + step;
                if c < cost[next] {
                    cost[next] = c;
                    came[next] = cur as u32;
                    open.push(Reverse((ordered(c + h(next)), next)));
                }
            }
        }
        None
    }
}

const NEIGHBOURS: [(isize, isize); 8] = [
    (1, 0),
    (-1, 0),
    (0, 1),
    (0, -1),
    (1, 1),
    (1, -1),
    (-1, 1),
    (-1, -1),
];

/// An f64 ordered for the heap (never NaN here), in thousandths of a cell.
fn ordered(x: f64) -> u64 {
    (x * 1000.0) as u64
}

/// The cells whose centres lie inside `rings` (even-odd rule over all of
/// them), by scanlines through the rows of cell centres.
pub fn rasterise(geom: &GridGeom, rings: &[Vec<Vec2>]) -> Bitset {
    let mut out = Bitset::new(geom.cells());
    let mut xs: Vec<f64> = Vec::new();
    for iy in 0..geom.ny {
        let y = geom.cy(iy);
        xs.clear();
        for ring in rings {
            let n = ring.len();
            for i in 0..n {
                let (a, b) = (ring[i], ring[(i + 1) % n]);
                if (a.y > y) != (b.y > y) {
                    xs.push(a.x + (y - a.y) * (b.x - a.x) / (b.y - a.y));
                }
            }
        }
        xs.sort_by(f64::total_cmp);
        for pair in xs.chunks_exact(2) {
            // centres cx(k) = x0 + (k + 0.5)·cell strictly inside [pair[0], pair[1])
            let k0 = (geom.fx(pair[0]) - 0.5).ceil().max(0.0) as usize;
            let k1 = (geom.fx(pair[1]) - 0.5).ceil().min(geom.nx as f64) as usize;
            for ix in k0..k1 {
                out.set(geom.index(ix, iy));
            }
        }
    }
    out
}

/// Keeps only the largest 8-connected component of `set`.
fn keep_largest_component(geom: &GridGeom, set: &mut Bitset) {
    let mut label = vec![0u32; geom.cells()];
    let mut sizes = vec![0usize]; // label 0: none
    let mut stack = Vec::new();
    for seed in 0..geom.cells() {
        if !set.get(seed) || label[seed] != 0 {
            continue;
        }
        let l = sizes.len() as u32;
        let mut size = 0;
        label[seed] = l;
        stack.push(seed);
        while let Some(c) = stack.pop() {
            size += 1;
            let (cx, cy) = geom.split(c);
            for (dx, dy) in NEIGHBOURS {
                let (nx, ny) = (cx as isize + dx, cy as isize + dy);
                if nx < 0 || ny < 0 || nx >= geom.nx as isize || ny >= geom.ny as isize {
                    continue;
                }
                let n = geom.index(nx as usize, ny as usize);
                if set.get(n) && label[n] == 0 {
                    label[n] = l;
                    stack.push(n);
                }
            }
        }
        sizes.push(size);
    }
    let Some(best) = (1..sizes.len()).max_by_key(|&l| (sizes[l], Reverse(l))) else {
        return;
    };
    for (idx, &l) in label.iter().enumerate() {
        if l != 0 && l as usize != best {
            set.clear(idx);
        }
    }
}

/// The squared Euclidean distance transform of `f` (0 on features, [`FAR`]
/// elsewhere) on an `nx`×`ny` x-major grid, in cells², with the index of
/// each cell's nearest feature.
fn edt(nx: usize, ny: usize, f: &[f64]) -> (Vec<f64>, Vec<u32>) {
    let mut d = vec![0.0; nx * ny];
    let mut arg = vec![0u32; nx * ny];
    let mut line = Vec::new();
    let mut out = Vec::new();
    let mut from = Vec::new();
    // along y within each column: the nearest feature row
    let mut row_of = vec![0u32; nx * ny];
    for ix in 0..nx {
        line.clear();
        line.extend_from_slice(&f[ix * ny..(ix + 1) * ny]);
        envelope(&line, &mut out, &mut from);
        for iy in 0..ny {
            d[ix * ny + iy] = out[iy];
            row_of[ix * ny + iy] = from[iy] as u32;
        }
    }
    // along x within each row, over the column results
    for iy in 0..ny {
        line.clear();
        line.extend((0..nx).map(|ix| d[ix * ny + iy]));
        envelope(&line, &mut out, &mut from);
        for ix in 0..nx {
            let sx = from[ix];
            let idx = ix * ny + iy;
            d[idx] = out[ix];
            arg[idx] = (sx * ny) as u32 + row_of[sx * ny + iy];
        }
    }
    (d, arg)
}

/// One-dimensional squared distance transform of the sampled function `f`
/// (the lower envelope of parabolas rooted at each sample), with the sample
/// each minimum comes from.
fn envelope(f: &[f64], out: &mut Vec<f64>, from: &mut Vec<usize>) {
    let n = f.len();
    out.clear();
    from.clear();
    out.resize(n, FAR);
    from.resize(n, 0);
    let roots: Vec<usize> = (0..n).filter(|&q| f[q] < FAR / 2.0).collect();
    if roots.is_empty() {
        return;
    }
    let meet = |q: usize, p: usize| {
        let (q2, p2) = ((q * q) as f64, (p * p) as f64);
        ((f[q] + q2) - (f[p] + p2)) / (2.0 * (q as f64 - p as f64))
    };
    let mut v: Vec<usize> = vec![roots[0]];
    let mut z: Vec<f64> = Vec::with_capacity(roots.len());
    for &q in &roots[1..] {
        let mut s = meet(q, v[v.len() - 1]);
        // the last parabola is hidden where the new one meets the one before it first
        while let Some(&zl) = z.last() {
            if s > zl {
                break;
            }
            v.pop();
            z.pop();
            s = meet(q, v[v.len() - 1]);
        }
        z.push(s);
        v.push(q);
    }
    // z[k] is the boundary between v[k] and v[k+1]
    let mut k = 0;
    for (q, (o, fr)) in out.iter_mut().zip(from.iter_mut()).enumerate() {
        while k < z.len() && z[k] < q as f64 {
            k += 1;
        }
        let p = v[k];
        let dq = q as f64 - p as f64;
        *o = dq * dq + f[p];
        *fr = p;
    }
}
