//! The coverage grid over the final area, its active mask and the centred
//! expansion of PLANNER.md §5 (eqs 9–10).
//!
//! Cells are indexed x-major (`ix * ny + iy`, PLANNER.md §9), so one column
//! of the grid is a contiguous run of bits in a [`Bitset`].

mod area;
mod bitset;
mod polygon;
mod water;

pub use area::{Area, CellRect, ring_grid};
pub use water::{WaterMap, rasterise};

use super::Vec2;
pub use bitset::{
    Bitset, for_range_words, next_candidate, next_candidate_in, prev_candidate, prev_candidate_in,
};
pub use polygon::{
    point_in_polygon, polygon_area, polygon_centroid, segments_intersect, self_intersection,
};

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

#[cfg(test)]
#[path = "tests.rs"]
mod tests;
