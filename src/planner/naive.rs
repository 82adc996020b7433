//! The exhaustive O(vessels × cells) map engine: one `bool` a cell, sensing
//! and selection scan the whole grid, the union copies every map. Kept as
//! the oracle the fast engine is tested against and as the benchmark
//! baseline; never used by the product.

use super::Vec2;
use super::grid::{Area, Bitset, GridGeom};
use super::mirror::{MapEngine, sensed};
use super::target::{SelectQuery, select_naive};

#[derive(Clone, Debug)]
pub struct NaiveMaps {
    geom: GridGeom,
    shared: bool,
    maps: Vec<Vec<bool>>,
    swept: Vec<Vec<bool>>,
}

impl NaiveMaps {
    fn map_of(&self, i: usize) -> usize {
        if self.shared { 0 } else { i }
    }
}

impl MapEngine for NaiveMaps {
    fn new(geom: GridGeom, vessels: usize, shared: bool) -> Self {
        let nmaps = if shared { 1 } else { vessels };
        NaiveMaps {
            geom,
            shared,
            maps: vec![vec![false; geom.cells()]; nmaps],
            swept: vec![vec![false; geom.cells()]; vessels],
        }
    }

    fn sense(
        &mut self,
        area: &Area,
        positions: &[Option<Vec2>],
        radius: &[f64],
        added: &mut [usize],
    ) {
        for (i, pos) in positions.iter().enumerate() {
            added[i] = 0;
            let Some(p) = *pos else { continue };
            if radius[i] <= 0.0 {
                continue;
            }
            let ds2 = radius[i] * radius[i];
            let m = self.map_of(i);
            for c in 0..self.geom.cells() {
                if area.is_active(c) && sensed(self.geom.centre(c), p, ds2) {
                    if !self.maps[m][c] {
                        self.maps[m][c] = true;
                        added[i] += 1;
                    }
                    self.swept[i][c] = true;
                }
            }
        }
    }

    fn merge(&mut self, neighbours: &[Vec<usize>], changed: &mut [bool]) {
        changed.iter_mut().for_each(|c| *c = false);
        if self.shared {
            return;
        }
        let before = self.maps.clone();
        for (i, nbs) in neighbours.iter().enumerate() {
            for &j in nbs {
                for (mine, &theirs) in self.maps[i].iter_mut().zip(&before[j]) {
                    if theirs && !*mine {
                        *mine = true;
                        changed[i] = true;
                    }
                }
            }
        }
    }

    fn covered(&self, i: usize, cell: usize) -> bool {
        self.maps[self.map_of(i)][cell]
    }

    fn own_count(&self, i: usize) -> usize {
        self.maps[self.map_of(i)].iter().filter(|&&b| b).count()
    }

    fn union_count(&self) -> usize {
        (0..self.geom.cells())
            .filter(|&c| self.union_covered(c))
            .count()
    }

    fn swept_count(&self, i: usize) -> usize {
        self.swept[i].iter().filter(|&&b| b).count()
    }

    fn union_covered(&self, cell: usize) -> bool {
        self.maps.iter().any(|m| m[cell])
    }

    fn map_bits(&self, i: usize) -> std::borrow::Cow<'_, Bitset> {
        let mut b = Bitset::new(self.geom.cells());
        for (c, &v) in self.maps[self.map_of(i)].iter().enumerate() {
            if v {
                b.set(c);
            }
        }
        std::borrow::Cow::Owned(b)
    }

    fn union_bits(&self) -> std::borrow::Cow<'_, Bitset> {
        let mut b = Bitset::new(self.geom.cells());
        for c in 0..self.geom.cells() {
            if self.union_covered(c) {
                b.set(c);
            }
        }
        std::borrow::Cow::Owned(b)
    }

    fn select(&self, area: &Area, i: usize, q: &SelectQuery) -> Option<usize> {
        let m = &self.maps[self.map_of(i)];
        select_naive(area, |c| m[c], q)
    }
}
