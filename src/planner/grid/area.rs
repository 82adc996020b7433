//! The active area: the final area's cells, the mask of those active now,
//! and its growth (the centred expansion, or a polygon scaled about its
//! centroid).

use std::sync::Arc;

use super::polygon::{point_in_polygon, polygon_centroid, ray_exit};
use super::{Bitset, GridGeom, WaterMap};
use crate::planner::Vec2;
use crate::planner::config::PlannerConfig;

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
    /// The water (shore, islands, keep-out zones) of a polygon area.
    water: Option<Arc<WaterMap>>,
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
            water: None,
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
        let geom = ring_grid(ring, cell);
        Area::masked(geom, ring, initial_scale, rate, None)
    }

    /// A polygon area over its water: the cells of `water` that a boat in
    /// navigable water can see, growing as [`Area::polygon`] does with
    /// `ring` (the outline) — within the water, never onto land or into a
    /// keep-out zone. The grid is the water's.
    pub fn water(water: Arc<WaterMap>, ring: &[Vec2], initial_scale: f64, rate: f64) -> Area {
        let geom = water.geom;
        Area::masked(geom, ring, initial_scale, rate, Some(water))
    }

    fn masked(
        geom: GridGeom,
        ring: &[Vec2],
        initial_scale: f64,
        rate: f64,
        water: Option<Arc<WaterMap>>,
    ) -> Area {
        let c = polygon_centroid(ring);
        let s0 = if rate > 0.0 {
            initial_scale.clamp(0.0, 1.0)
        } else {
            1.0
        };
        let mut order = Vec::new();
        for idx in 0..geom.cells() {
            let x = geom.centre(idx);
            let inside = match &water {
                Some(w) => w.is_seeable(idx),
                None => point_in_polygon(x, ring),
            };
            if !inside {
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
            water,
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
            water: self.water.clone(),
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

    /// The water of the area (a polygon area built from its water).
    pub fn water_map(&self) -> Option<&WaterMap> {
        self.water.as_deref()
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

/// The grid over a ring's bounding box.
pub fn ring_grid(ring: &[Vec2], cell: f64) -> GridGeom {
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
    GridGeom::covering(x0, y0, x1 - x0, y1 - y0, cell)
}
