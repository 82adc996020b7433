//! The coverage grid over the final area, its active mask and the centred
//! expansion of PLANNER.md §5 (eqs 9–10).
//!
//! Cells are indexed x-major (`ix * ny + iy`, PLANNER.md §9), so one column
//! of the grid is a contiguous run of bits in a [`Bitset`].

use super::Vec2;
use super::config::PlannerConfig;

/// Size and placement of the grid in the local frame (x east, y north).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GridGeom {
    pub nx: usize,
    pub ny: usize,
    /// Cell side, m.
    pub cell: f64,
    /// West edge of the grid, m.
    pub x0: f64,
    /// South edge of the grid, m.
    pub y0: f64,
}

impl GridGeom {
    /// A grid covering the rectangle `[x0, x0 + w] × [y0, y0 + h]`.
    pub fn covering(x0: f64, y0: f64, w: f64, h: f64, cell: f64) -> Self {
        let nx = ((w / cell) - 1e-9).ceil().max(1.0) as usize;
        let ny = ((h / cell) - 1e-9).ceil().max(1.0) as usize;
        GridGeom {
            nx,
            ny,
            cell,
            x0,
            y0,
        }
    }

    pub fn cells(&self) -> usize {
        self.nx * self.ny
    }

    pub fn index(&self, ix: usize, iy: usize) -> usize {
        ix * self.ny + iy
    }

    pub fn split(&self, idx: usize) -> (usize, usize) {
        (idx / self.ny, idx % self.ny)
    }

    pub fn cx(&self, ix: usize) -> f64 {
        self.x0 + (ix as f64 + 0.5) * self.cell
    }

    pub fn cy(&self, iy: usize) -> f64 {
        self.y0 + (iy as f64 + 0.5) * self.cell
    }

    /// Centre of cell `idx`.
    pub fn centre(&self, idx: usize) -> Vec2 {
        let (ix, iy) = self.split(idx);
        Vec2::new(self.cx(ix), self.cy(iy))
    }

    /// The cell holding point `p`, if it is on the grid.
    pub fn cell_at(&self, p: Vec2) -> Option<usize> {
        let fx = ((p.x - self.x0) / self.cell).floor();
        let fy = ((p.y - self.y0) / self.cell).floor();
        if fx < 0.0 || fy < 0.0 || fx >= self.nx as f64 || fy >= self.ny as f64 {
            return None;
        }
        Some(self.index(fx as usize, fy as usize))
    }

    /// Fractional column coordinate of `x` (cell centres at k + 0.5).
    pub fn fx(&self, x: f64) -> f64 {
        (x - self.x0) / self.cell
    }

    pub fn fy(&self, y: f64) -> f64 {
        (y - self.y0) / self.cell
    }
}

/// A fixed-size set of bits, 64 a word.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Bitset {
    words: Vec<u64>,
    len: usize,
}

impl Bitset {
    /// A bitset from its words (extra high bits are cleared).
    pub fn from_words(mut words: Vec<u64>, len: usize) -> Option<Self> {
        if words.len() != len.div_ceil(64) {
            return None;
        }
        if len % 64 != 0
            && let Some(last) = words.last_mut()
        {
            *last &= (1u64 << (len % 64)) - 1;
        }
        Some(Bitset { words, len })
    }

    pub fn new(len: usize) -> Self {
        Bitset {
            words: vec![0; len.div_ceil(64)],
            len,
        }
    }

    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    pub fn words(&self) -> &[u64] {
        &self.words
    }

    pub fn words_mut(&mut self) -> &mut [u64] {
        &mut self.words
    }

    pub fn get(&self, i: usize) -> bool {
        self.words[i / 64] >> (i % 64) & 1 == 1
    }

    pub fn set(&mut self, i: usize) {
        self.words[i / 64] |= 1 << (i % 64);
    }

    pub fn clear(&mut self, i: usize) {
        self.words[i / 64] &= !(1 << (i % 64));
    }

    pub fn count_ones(&self) -> usize {
        self.words.iter().map(|w| w.count_ones() as usize).sum()
    }

    /// Sets bits `a..=b`; returns how many were newly set.
    pub fn set_range(&mut self, a: usize, b: usize) -> usize {
        let mut added = 0;
        for_range_words(a, b, |w, mask| {
            added += (mask & !self.words[w]).count_ones() as usize;
            self.words[w] |= mask;
        });
        added
    }
}

/// Calls `f(word, mask)` for every word touched by bit range `a..=b`, with the
/// mask of the bits of the range in that word.
#[inline]
pub fn for_range_words(a: usize, b: usize, mut f: impl FnMut(usize, u64)) {
    if a > b {
        return;
    }
    let (wa, wb) = (a / 64, b / 64);
    for w in wa..=wb {
        let lo = if w == wa { a % 64 } else { 0 };
        let hi = if w == wb { b % 64 } else { 63 };
        let mask = (u64::MAX >> (63 - hi)) & (u64::MAX << lo);
        f(w, mask);
    }
}

/// The lowest bit index in `a..=b` set in `yes` and clear in `no`.
#[inline]
pub fn next_candidate(yes: &[u64], no: &[u64], a: usize, b: usize) -> Option<usize> {
    if a > b {
        return None;
    }
    let (wa, wb) = (a / 64, b / 64);
    for w in wa..=wb {
        let lo = if w == wa { a % 64 } else { 0 };
        let hi = if w == wb { b % 64 } else { 63 };
        let mask = (u64::MAX >> (63 - hi)) & (u64::MAX << lo);
        let bits = yes[w] & !no[w] & mask;
        if bits != 0 {
            return Some(w * 64 + bits.trailing_zeros() as usize);
        }
    }
    None
}

/// The highest bit index in `a..=b` set in `yes` and clear in `no`.
#[inline]
pub fn prev_candidate(yes: &[u64], no: &[u64], a: usize, b: usize) -> Option<usize> {
    if a > b {
        return None;
    }
    let (wa, wb) = (a / 64, b / 64);
    for w in (wa..=wb).rev() {
        let lo = if w == wa { a % 64 } else { 0 };
        let hi = if w == wb { b % 64 } else { 63 };
        let mask = (u64::MAX >> (63 - hi)) & (u64::MAX << lo);
        let bits = yes[w] & !no[w] & mask;
        if bits != 0 {
            return Some(w * 64 + 63 - bits.leading_zeros() as usize);
        }
    }
    None
}

/// Inclusive cell-index ranges of a rectangle of cells.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct CellRect {
    pub ix0: usize,
    pub ix1: usize,
    pub iy0: usize,
    pub iy1: usize,
}

impl CellRect {
    pub fn cells(&self) -> usize {
        (self.ix1 - self.ix0 + 1) * (self.iy1 - self.iy0 + 1)
    }
}

/// Growth of a masked (polygon) area: each cell's activation time.
#[derive(Clone, Debug)]
struct MaskGrowth {
    /// Cells inside the final area, by activation time (then index).
    order: Vec<(f64, u32)>,
    /// How many of `order` are active.
    next: usize,
}

/// The monitored area on its grid: which cells are active now, and how the
/// active set grows with time — a centred rectangle (eqs 9–10), or a polygon
/// scaled about its centroid.
#[derive(Clone, Debug)]
pub struct Area {
    mask: Option<MaskGrowth>,
    pub geom: GridGeom,
    active: Bitset,
    active_count: usize,
    final_count: usize,
    initial: CellRect,
    final_rect: CellRect,
    /// Current layers added on every side.
    layers: usize,
    /// Layers per second (Δd / (2·cell)).
    layer_rate: f64,
    current: CellRect,
}

impl Area {
    /// The centred growing rectangle of the configuration, centred on the
    /// local origin.
    pub fn from_config(cfg: &PlannerConfig) -> Self {
        let fw = cfg.area_final.w;
        let fh = cfg.area_final.h;
        let geom = GridGeom::covering(-fw / 2.0, -fh / 2.0, fw, fh, cfg.cell);
        let ni_x = ((cfg.area_initial.w / cfg.cell).round() as usize).clamp(1, geom.nx);
        let ni_y = ((cfg.area_initial.h / cfg.cell).round() as usize).clamp(1, geom.ny);
        let lx = (geom.nx - ni_x) / 2;
        let ly = (geom.ny - ni_y) / 2;
        let initial = CellRect {
            ix0: lx,
            ix1: lx + ni_x - 1,
            iy0: ly,
            iy1: ly + ni_y - 1,
        };
        let final_rect = CellRect {
            ix0: 0,
            ix1: geom.nx - 1,
            iy0: 0,
            iy1: geom.ny - 1,
        };
        let layer_rate = cfg.growth / (2.0 * cfg.cell);
        let mut area = Area {
            mask: None,
            geom,
            active: Bitset::new(geom.cells()),
            active_count: 0,
            final_count: final_rect.cells(),
            initial,
            final_rect,
            layers: 0,
            layer_rate,
            current: initial,
        };
        if layer_rate == 0.0 {
            // static: the whole final area from the start
            area.current = final_rect;
            area.initial = final_rect;
        }
        area.fill(area.current);
        area
    }

    fn fill(&mut self, r: CellRect) {
        for ix in r.ix0..=r.ix1 {
            let a = self.geom.index(ix, r.iy0);
            let b = self.geom.index(ix, r.iy1);
            self.active_count += self.active.set_range(a, b);
        }
    }

    fn rect_at(&self, layers: usize) -> CellRect {
        CellRect {
            ix0: self.initial.ix0.saturating_sub(layers),
            ix1: (self.initial.ix1 + layers).min(self.final_rect.ix1),
            iy0: self.initial.iy0.saturating_sub(layers),
            iy1: (self.initial.iy1 + layers).min(self.final_rect.iy1),
        }
    }

    /// A polygon area (local metres, a simple ring without the closing
    /// vertex): the grid covers its bounding box and the active mask is the
    /// polygon scaled about its centroid by `initial_scale + rate·t` (capped
    /// at 1); `rate == 0` means static at full size.
    pub fn polygon(cell: f64, ring: &[Vec2], initial_scale: f64, rate: f64) -> Area {
        let (mut x0, mut y0, mut x1, mut y1) = (
            f64::INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NEG_INFINITY,
        );
        for p in ring {
            x0 = x0.min(p.x);
            y0 = y0.min(p.y);
            x1 = x1.max(p.x);
            y1 = y1.max(p.y);
        }
        let geom = GridGeom::covering(x0, y0, x1 - x0, y1 - y0, cell);
        let c = polygon_centroid(ring);
        let s0 = if rate > 0.0 {
            initial_scale.clamp(0.0, 1.0)
        } else {
            1.0
        };
        let mut order = Vec::new();
        for idx in 0..geom.cells() {
            let x = geom.centre(idx);
            if !point_in_polygon(x, ring) {
                continue;
            }
            // the scale at which the scaled polygon first reaches x: along the
            // ray from the centroid through x, x/u_exit of the way to the edge
            let u_exit = ray_exit(c, x, ring).unwrap_or(1.0);
            let s_cell = (1.0 / u_exit).min(1.0);
            let t = if s_cell <= s0 {
                0.0
            } else {
                (s_cell - s0) / rate
            };
            order.push((t, idx as u32));
        }
        order.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        let final_count = order.len();
        let empty = CellRect {
            ix0: geom.nx - 1,
            ix1: 0,
            iy0: geom.ny - 1,
            iy1: 0,
        };
        let mut area = Area {
            mask: Some(MaskGrowth { order, next: 0 }),
            geom,
            active: Bitset::new(geom.cells()),
            active_count: 0,
            final_count,
            initial: empty,
            final_rect: empty,
            layers: 0,
            layer_rate: rate,
            current: empty,
        };
        area.update(0.0);
        area
    }

    fn update_mask(&mut self, t: f64) -> bool {
        let Some(m) = self.mask.as_mut() else {
            return false;
        };
        let before = m.next;
        while m.next < m.order.len() && m.order[m.next].0 <= t + 1e-9 {
            let idx = m.order[m.next].1 as usize;
            self.active.set(idx);
            let (ix, iy) = self.geom.split(idx);
            let r = &mut self.current;
            if self.active_count == 0 {
                *r = CellRect {
                    ix0: ix,
                    ix1: ix,
                    iy0: iy,
                    iy1: iy,
                };
            } else {
                r.ix0 = r.ix0.min(ix);
                r.ix1 = r.ix1.max(ix);
                r.iy0 = r.iy0.min(iy);
                r.iy1 = r.iy1.max(iy);
            }
            self.active_count += 1;
            m.next += 1;
        }
        m.next > before
    }

    /// Grows the active area to its extent at time `t`; returns true if any
    /// cell became active. Growth never shrinks the area.
    pub fn update(&mut self, t: f64) -> bool {
        if self.mask.is_some() {
            return self.update_mask(t);
        }
        if self.is_final() {
            return false;
        }
        let want = (self.layer_rate * t + 1e-9).floor().max(0.0) as usize;
        if want <= self.layers {
            return false;
        }
        self.layers = want;
        let r = self.rect_at(want);
        let before = self.active_count;
        self.fill(r);
        self.current = r;
        self.active_count > before
    }

    /// True once the active area is the final area.
    pub fn is_final(&self) -> bool {
        self.active_count == self.final_count
    }

    /// The time at which the area reaches its final size.
    pub fn growth_end(&self) -> f64 {
        if let Some(m) = &self.mask {
            return m.order.last().map_or(0.0, |c| c.0);
        }
        let need = [
            self.initial.ix0 - self.final_rect.ix0,
            self.final_rect.ix1 - self.initial.ix1,
            self.initial.iy0 - self.final_rect.iy0,
            self.final_rect.iy1 - self.initial.iy1,
        ]
        .into_iter()
        .max()
        .unwrap_or(0);
        if need == 0 {
            0.0
        } else {
            need as f64 / self.layer_rate
        }
    }

    pub fn active(&self) -> &Bitset {
        &self.active
    }

    /// A copy at its current extent with the cells whose centres lie in any
    /// of the disks `(centre, radius)` taken out of the active set (it does
    /// not grow: a view for one tick's target selection).
    pub fn without_disks(&self, disks: &[(Vec2, f64)]) -> Area {
        let mut a = Area {
            mask: None,
            geom: self.geom,
            active: self.active.clone(),
            active_count: self.active_count,
            final_count: self.final_count,
            initial: self.initial,
            final_rect: self.final_rect,
            layers: self.layers,
            layer_rate: 0.0,
            current: self.current,
        };
        let g = self.geom;
        for &(c, r) in disks {
            if !(r.is_finite() && r > 0.0 && c.x.is_finite() && c.y.is_finite()) {
                continue;
            }
            let (fx0, fx1) = (g.fx(c.x - r).floor().max(0.0), g.fx(c.x + r).ceil());
            let (fy0, fy1) = (g.fy(c.y - r).floor().max(0.0), g.fy(c.y + r).ceil());
            let (ix1, iy1) = (
                (fx1 as usize).min(g.nx.saturating_sub(1)),
                (fy1 as usize).min(g.ny.saturating_sub(1)),
            );
            for ix in fx0 as usize..=ix1 {
                for iy in fy0 as usize..=iy1 {
                    let idx = g.index(ix, iy);
                    if (g.centre(idx) - c).norm() <= r && a.active.get(idx) {
                        a.active.clear(idx);
                        a.active_count -= 1;
                    }
                }
            }
        }
        a
    }

    /// Every cell's activation time, s (infinite for cells outside the
    /// final area).
    pub fn activation_times(&self) -> Vec<f32> {
        let mut out = vec![f32::INFINITY; self.geom.cells()];
        if let Some(m) = &self.mask {
            for &(t, idx) in &m.order {
                out[idx as usize] = t as f32;
            }
            return out;
        }
        let i = self.initial;
        for (idx, o) in out.iter_mut().enumerate() {
            let (ix, iy) = self.geom.split(idx);
            let layers = [
                i.ix0.saturating_sub(ix),
                ix.saturating_sub(i.ix1),
                i.iy0.saturating_sub(iy),
                iy.saturating_sub(i.iy1),
            ]
            .into_iter()
            .max()
            .unwrap_or(0);
            *o = if layers == 0 {
                0.0
            } else {
                (layers as f64 / self.layer_rate) as f32
            };
        }
        out
    }

    pub fn is_active(&self, idx: usize) -> bool {
        self.active.get(idx)
    }

    pub fn active_count(&self) -> usize {
        self.active_count
    }

    pub fn final_count(&self) -> usize {
        self.final_count
    }

    /// Bounding rectangle of the active cells.
    pub fn bounds(&self) -> CellRect {
        self.current
    }

    /// Outline of the current active rectangle in metres: (x_min, y_min, x_max, y_max).
    pub fn current_outline(&self) -> [f64; 4] {
        let g = &self.geom;
        let r = self.current;
        [
            g.x0 + r.ix0 as f64 * g.cell,
            g.y0 + r.iy0 as f64 * g.cell,
            g.x0 + (r.ix1 + 1) as f64 * g.cell,
            g.y0 + (r.iy1 + 1) as f64 * g.cell,
        ]
    }

    /// True for a polygon (masked) area.
    pub fn is_polygon(&self) -> bool {
        self.mask.is_some()
    }

    /// Outline of the final area's bounding box in metres.
    pub fn final_outline(&self) -> [f64; 4] {
        let g = &self.geom;
        [
            g.x0,
            g.y0,
            g.x0 + g.nx as f64 * g.cell,
            g.y0 + g.ny as f64 * g.cell,
        ]
    }
}

/// Even-odd rule; points on an edge may go either way.
pub fn point_in_polygon(p: Vec2, ring: &[Vec2]) -> bool {
    let mut inside = false;
    let n = ring.len();
    let mut j = n - 1;
    for i in 0..n {
        let (a, b) = (ring[i], ring[j]);
        if (a.y > p.y) != (b.y > p.y) && p.x < (b.x - a.x) * (p.y - a.y) / (b.y - a.y) + a.x {
            inside = !inside;
        }
        j = i;
    }
    inside
}

/// Signed area (positive counter-clockwise).
pub fn polygon_area(ring: &[Vec2]) -> f64 {
    let n = ring.len();
    (0..n)
        .map(|i| {
            let (a, b) = (ring[i], ring[(i + 1) % n]);
            a.x * b.y - b.x * a.y
        })
        .sum::<f64>()
        / 2.0
}

/// Area centroid of a simple polygon (the vertex mean if degenerate).
pub fn polygon_centroid(ring: &[Vec2]) -> Vec2 {
    let a = polygon_area(ring);
    let n = ring.len();
    if a.abs() < 1e-12 {
        return ring.iter().sum::<Vec2>() / n as f64;
    }
    let mut c = Vec2::zeros();
    for i in 0..n {
        let (p, q) = (ring[i], ring[(i + 1) % n]);
        let k = p.x * q.y - q.x * p.y;
        c += (p + q) * k;
    }
    c / (6.0 * a)
}

/// The smallest u > 1e-12 at which the ray c + u·(x − c) crosses an edge.
fn ray_exit(c: Vec2, x: Vec2, ring: &[Vec2]) -> Option<f64> {
    let d = x - c;
    if d.norm_squared() < 1e-18 {
        return None;
    }
    let n = ring.len();
    let mut best: Option<f64> = None;
    for i in 0..n {
        let (a, b) = (ring[i], ring[(i + 1) % n]);
        let e = b - a;
        let den = d.x * e.y - d.y * e.x;
        if den.abs() < 1e-15 {
            continue;
        }
        let w = a - c;
        let u = (w.x * e.y - w.y * e.x) / den;
        let v = (w.x * d.y - w.y * d.x) / den;
        if u > 1e-12 && (-1e-12..=1.0 + 1e-12).contains(&v) && best.is_none_or(|b| u < b) {
            best = Some(u);
        }
    }
    best
}

/// True if two segments properly intersect or touch.
pub fn segments_intersect(p1: Vec2, p2: Vec2, q1: Vec2, q2: Vec2) -> bool {
    let cross = |o: Vec2, a: Vec2, b: Vec2| (a.x - o.x) * (b.y - o.y) - (a.y - o.y) * (b.x - o.x);
    let on = |a: Vec2, b: Vec2, p: Vec2| {
        p.x >= a.x.min(b.x) - 1e-12
            && p.x <= a.x.max(b.x) + 1e-12
            && p.y >= a.y.min(b.y) - 1e-12
            && p.y <= a.y.max(b.y) + 1e-12
    };
    let d1 = cross(q1, q2, p1);
    let d2 = cross(q1, q2, p2);
    let d3 = cross(p1, p2, q1);
    let d4 = cross(p1, p2, q2);
    if ((d1 > 0.0 && d2 < 0.0) || (d1 < 0.0 && d2 > 0.0))
        && ((d3 > 0.0 && d4 < 0.0) || (d3 < 0.0 && d4 > 0.0))
    {
        return true;
    }
    (d1 == 0.0 && on(q1, q2, p1))
        || (d2 == 0.0 && on(q1, q2, p2))
        || (d3 == 0.0 && on(p1, p2, q1))
        || (d4 == 0.0 && on(p1, p2, q2))
}

/// The first pair of non-adjacent edges that intersect, if any.
pub fn self_intersection(ring: &[Vec2]) -> Option<(usize, usize)> {
    let n = ring.len();
    // sweep along x: only edges whose x-ranges overlap can cross, so a
    // 10 000-vertex shoreline costs about n log n, not n²
    let mut edges: Vec<(f64, f64, usize)> = (0..n)
        .map(|i| {
            let (a, b) = (ring[i], ring[(i + 1) % n]);
            (a.x.min(b.x), a.x.max(b.x), i)
        })
        .collect();
    edges.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.2.cmp(&b.2)));
    let mut found: Option<(usize, usize)> = None;
    for (k, &(_, x1, i)) in edges.iter().enumerate() {
        for &(x0j, _, j) in &edges[k + 1..] {
            if x0j > x1 {
                break;
            }
            let (lo, hi) = (i.min(j), i.max(j));
            if hi == lo + 1 || (lo == 0 && hi == n - 1) {
                continue;
            }
            if segments_intersect(ring[lo], ring[(lo + 1) % n], ring[hi], ring[(hi + 1) % n])
                && found.is_none_or(|f| (lo, hi) < f)
            {
                found = Some((lo, hi));
            }
        }
    }
    found
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_expansion_3600_to_10000() {
        let cfg = PlannerConfig::default();
        let mut area = Area::from_config(&cfg);
        assert_eq!(area.active_count(), 3600);
        assert_eq!(area.active().count_ones(), 3600);
        let mut prev = 3600;
        for k in 1..=400 {
            let t = k as f64 * cfg.dt;
            area.update(t);
            assert!(area.active_count() >= prev, "growth never shrinks");
            prev = area.active_count();
            if t < 20.0 - 1e-9 {
                assert!(area.active_count() < 10_000, "full too early at t={t}");
            } else {
                assert_eq!(area.active_count(), 10_000, "not full at t={t}");
            }
            // centred: one cell on every side per metre of growth
            if k == 10 {
                assert_eq!(area.active_count(), 62 * 62);
            }
        }
        assert_eq!(area.active().count_ones(), 10_000);
        assert!((area.growth_end() - 20.0).abs() < 1e-9);
    }

    #[test]
    fn static_area_is_full_at_start() {
        let cfg = PlannerConfig {
            area_initial: super::super::config::Extent::square(50.0),
            growth: 0.0,
            ..PlannerConfig::default()
        };
        let area = Area::from_config(&cfg);
        assert_eq!(area.active_count(), 10_000);
        assert!(area.is_final());
        assert_eq!(area.growth_end(), 0.0);
    }

    #[test]
    fn candidate_search() {
        let mut yes = Bitset::new(300);
        let no = Bitset::new(300);
        yes.set(5);
        yes.set(130);
        yes.set(299);
        assert_eq!(next_candidate(yes.words(), no.words(), 0, 299), Some(5));
        assert_eq!(next_candidate(yes.words(), no.words(), 6, 299), Some(130));
        assert_eq!(next_candidate(yes.words(), no.words(), 6, 129), None);
        assert_eq!(prev_candidate(yes.words(), no.words(), 0, 298), Some(130));
        assert_eq!(prev_candidate(yes.words(), no.words(), 0, 299), Some(299));
        assert_eq!(prev_candidate(yes.words(), no.words(), 6, 129), None);
        let mut b = Bitset::new(200);
        assert_eq!(b.set_range(10, 140), 131);
        assert_eq!(b.set_range(0, 20), 10);
        assert_eq!(b.count_ones(), 141);
    }

    #[test]
    fn polygon_area_grows_about_its_centroid() {
        // an L-shaped polygon, 40 m across
        let ring: Vec<Vec2> = [
            (0.0, 0.0),
            (40.0, 0.0),
            (40.0, 20.0),
            (20.0, 20.0),
            (20.0, 40.0),
            (0.0, 40.0),
        ]
        .iter()
        .map(|&(x, y)| Vec2::new(x, y))
        .collect();
        assert!((polygon_area(&ring) - 1200.0).abs() < 1e-9);
        let mut a = Area::polygon(0.5, &ring, 0.5, 0.05);
        let full = a.final_count();
        assert!((full as f64 * 0.25 - 1200.0).abs() < 30.0, "{full}");
        let start = a.active_count();
        assert!(start > 0 && start < full / 2);
        assert!((a.growth_end() - 10.0).abs() < 0.5, "{}", a.growth_end());
        let mut prev = start;
        for k in 1..=120 {
            a.update(k as f64 * 0.1);
            assert!(a.active_count() >= prev);
            prev = a.active_count();
        }
        assert_eq!(a.active_count(), full);
        assert!(a.is_final());
        // nothing outside the polygon is ever active
        for idx in 0..a.geom.cells() {
            if a.is_active(idx) {
                assert!(point_in_polygon(a.geom.centre(idx), &ring));
            }
        }
        let stat = Area::polygon(0.5, &ring, 0.5, 0.0);
        assert_eq!(stat.active_count(), stat.final_count());
    }

    #[test]
    fn self_intersections_are_found() {
        let bowtie: Vec<Vec2> = [(0.0, 0.0), (10.0, 10.0), (10.0, 0.0), (0.0, 10.0)]
            .iter()
            .map(|&(x, y)| Vec2::new(x, y))
            .collect();
        assert!(self_intersection(&bowtie).is_some());
        let square: Vec<Vec2> = [(0.0, 0.0), (10.0, 0.0), (10.0, 10.0), (0.0, 10.0)]
            .iter()
            .map(|&(x, y)| Vec2::new(x, y))
            .collect();
        assert_eq!(self_intersection(&square), None);
    }

    proptest::proptest! {
        /// The sweep finds exactly the first crossing the all-pairs check finds.
        #[test]
        fn sweep_equals_all_pairs(pts in proptest::collection::vec((-20i32..20, -20i32..20), 3..24)) {
            let ring: Vec<Vec2> = pts.iter().map(|&(x, y)| Vec2::new(x as f64, y as f64)).collect();
            let n = ring.len();
            let mut brute = None;
            'o: for i in 0..n {
                for j in i + 1..n {
                    if j == i + 1 || (i == 0 && j == n - 1) {
                        continue;
                    }
                    if segments_intersect(ring[i], ring[(i + 1) % n], ring[j], ring[(j + 1) % n]) {
                        brute = Some((i, j));
                        break 'o;
                    }
                }
            }
            proptest::prop_assert_eq!(self_intersection(&ring), brute);
        }
    }

    #[test]
    fn geometry_round_trip() {
        let g = GridGeom::covering(-25.0, -25.0, 50.0, 50.0, 0.5);
        assert_eq!((g.nx, g.ny), (100, 100));
        for idx in [0, 1, 99, 100, 5050, 9999] {
            assert_eq!(g.cell_at(g.centre(idx)), Some(idx));
        }
        assert_eq!(g.cell_at(Vec2::new(-25.1, 0.0)), None);
        assert_eq!(g.cell_at(Vec2::new(0.0, 25.0)), None);
    }
}
