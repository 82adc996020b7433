//! Per-vessel coverage maps M_i (eqs 6–8) in centralized-mirror form: the
//! server keeps, for every vessel, the map that vessel would hold on board,
//! and applies the neighbour-exchange rule.
//!
//! [`MapEngine`] is the interface the planner drives; [`FastMaps`] is the
//! implementation it uses (bitsets, merging only the words that changed),
//! [`super::naive::NaiveMaps`] the exhaustive one kept as the test oracle.

use super::Vec2;
use super::grid::{Area, Bitset, GridGeom, for_range_words};
use super::target::{SelectQuery, select_fast};

/// True if the centre `c` of a cell is sensed from `p` (‖c − p‖ ≤ d_s). Both
/// engines use this one predicate, so they mark the same cells.
#[inline]
pub fn sensed(c: Vec2, p: Vec2, ds2: f64) -> bool {
    (c - p).norm_squared() <= ds2
}

/// Storage and queries of the coverage maps.
pub trait MapEngine: Send + Sync {
    /// Maps for `vessels` vessels over `geom`; with `shared`, one map that
    /// every vessel reads and writes (perfect communication).
    fn new(geom: GridGeom, vessels: usize, shared: bool) -> Self
    where
        Self: Sized;

    /// Sensing (eq 7): every vessel with a position marks the active cells
    /// within `radius[i]` of it (the sensor's range less what its position
    /// error may take: see `Planner::claim_radius`) in its own map.
    /// `added[i]` receives the number of cells newly marked in vessel i's
    /// map by its own sensor.
    fn sense(
        &mut self,
        area: &Area,
        positions: &[Option<Vec2>],
        radius: &[f64],
        added: &mut [usize],
    );

    /// The synchronous one-hop union (eq 8): `M_i ← M_i ∪ ⋃_{j ∈ N_i} M_j`
    /// over the maps as they were after this tick's sensing. `neighbours[i]`
    /// is sorted and symmetric. `changed[i]` tells whether M_i grew.
    fn merge(&mut self, neighbours: &[Vec<usize>], changed: &mut [bool]);

    /// m_i(cell).
    fn covered(&self, i: usize, cell: usize) -> bool;

    /// Covered (active) cells in M_i.
    fn own_count(&self, i: usize) -> usize;

    /// Covered cells of the union of all maps.
    fn union_count(&self) -> usize;

    /// Cells vessel i has sensed itself (its swept area).
    fn swept_count(&self, i: usize) -> usize;

    /// Whether `cell` is covered in the union of all maps.
    fn union_covered(&self, cell: usize) -> bool;

    /// The admissible cell of least cost for vessel i, if any.
    fn select(&self, area: &Area, i: usize, q: &SelectQuery) -> Option<usize>;

    /// Vessel i's map as a bitset (for the methods beyond the paper).
    fn map_bits(&self, i: usize) -> std::borrow::Cow<'_, Bitset>;

    /// The union of all maps as a bitset.
    fn union_bits(&self) -> std::borrow::Cow<'_, Bitset>;
}

/// Bitset maps. Each tick's work is proportional to the cells sensed and the
/// words that changed, not to the map size:
/// - sensing ORs the disk's column runs into the map;
/// - a vessel remembers which words of its map changed since its previous
///   post-sensing state; two vessels that were neighbours last tick already
///   share everything else, so only those words are OR-ed across; a new
///   neighbour pair ORs the whole map once.
#[derive(Clone, Debug)]
pub struct FastMaps {
    geom: GridGeom,
    shared: bool,
    maps: Vec<Bitset>,
    swept: Vec<Bitset>,
    union: Bitset,
    own: Vec<usize>,
    swept_n: Vec<usize>,
    union_n: usize,
    /// Words changed by this tick's sensing, per map.
    dirty_sense: Vec<Vec<u32>>,
    /// Words changed by the previous merge, per map.
    dirty_merge: Vec<Vec<u32>>,
    /// Neighbour lists of the previous merge.
    prev_neighbours: Vec<Vec<usize>>,
    pending: Vec<Vec<(u32, u64)>>,
    /// Bits newly set in the union by this tick's sensing (word, bits).
    union_added: Vec<(u32, u64)>,
}

impl FastMaps {
    fn map_of(&self, i: usize) -> usize {
        if self.shared { 0 } else { i }
    }

    /// Vessel i's map as a bitset over the grid (x-major cells).
    pub fn map(&self, i: usize) -> &Bitset {
        &self.maps[self.map_of(i)]
    }

    /// The union of all maps.
    pub fn union(&self) -> &Bitset {
        &self.union
    }

    /// Cells vessel i has swept with its own sensor.
    pub fn swept(&self, i: usize) -> &Bitset {
        &self.swept[i]
    }

    /// Bits newly covered in the union by the last tick, as (word, bits).
    pub fn union_added(&self) -> &[(u32, u64)] {
        &self.union_added
    }

    /// Restores maps saved from [`FastMaps::map`] and [`FastMaps::swept`]
    /// (one map per vessel, or one for a shared map). Every pair of vessels
    /// is treated as new neighbours at the next merge.
    pub fn load(&mut self, maps: Vec<Bitset>, swept: Vec<Bitset>) -> Result<(), String> {
        let cells = self.geom.cells();
        if maps.len() != self.maps.len() || swept.len() != self.swept.len() {
            return Err(format!(
                "snapshot has {} maps and {} swept maps; the planner has {} and {}",
                maps.len(),
                swept.len(),
                self.maps.len(),
                self.swept.len()
            ));
        }
        if maps.iter().chain(&swept).any(|b| b.len() != cells) {
            return Err(format!("snapshot maps are not of {cells} cells"));
        }
        self.union = Bitset::new(cells);
        for m in &maps {
            for (u, w) in self.union.words_mut().iter_mut().zip(m.words()) {
                *u |= *w;
            }
        }
        self.union_n = self.union.count_ones();
        self.own = maps.iter().map(Bitset::count_ones).collect();
        self.swept_n = swept.iter().map(Bitset::count_ones).collect();
        self.maps = maps;
        self.swept = swept;
        for v in self
            .dirty_sense
            .iter_mut()
            .chain(self.dirty_merge.iter_mut())
        {
            v.clear();
        }
        for v in &mut self.prev_neighbours {
            v.clear();
        }
        self.union_added.clear();
        Ok(())
    }

    /// How many maps there are (one per vessel, or one if shared).
    pub fn map_count(&self) -> usize {
        self.maps.len()
    }
}

impl MapEngine for FastMaps {
    fn new(geom: GridGeom, vessels: usize, shared: bool) -> Self {
        let nmaps = if shared { 1 } else { vessels };
        FastMaps {
            geom,
            shared,
            maps: vec![Bitset::new(geom.cells()); nmaps],
            swept: vec![Bitset::new(geom.cells()); vessels],
            union: Bitset::new(geom.cells()),
            own: vec![0; nmaps],
            swept_n: vec![0; vessels],
            union_n: 0,
            dirty_sense: vec![Vec::new(); nmaps],
            dirty_merge: vec![Vec::new(); nmaps],
            prev_neighbours: vec![Vec::new(); vessels],
            pending: vec![Vec::new(); nmaps],
            union_added: Vec::new(),
        }
    }

    // Long on purpose: the hot loop of sensing (every boat's footprint, word by word), kept whole for the compiler; the naive oracle pins it.
    fn sense(
        &mut self,
        area: &Area,
        positions: &[Option<Vec2>],
        radius: &[f64],
        added: &mut [usize],
    ) {
        let g = self.geom;
        let b = area.bounds();
        let active = area.active().words();
        for d in &mut self.dirty_sense {
            d.clear();
        }
        self.union_added.clear();
        for (i, pos) in positions.iter().enumerate() {
            added[i] = 0;
            let Some(p) = *pos else { continue };
            let d_s = radius[i];
            if d_s <= 0.0 {
                continue;
            }
            let ds2 = d_s * d_s;
            let reach = d_s / g.cell;
            let m = self.map_of(i);
            let fx = g.fx(p.x) - 0.5;
            let c0 = ((fx - reach).floor() - 1.0).max(b.ix0 as f64);
            let c1 = ((fx + reach).ceil() + 1.0).min(b.ix1 as f64);
            if c0 > c1 {
                continue;
            }
            for ix in c0 as usize..=c1 as usize {
                let dx = g.cx(ix) - p.x;
                if dx * dx > ds2 {
                    continue;
                }
                // the run of rows of this column inside the disk, made exact
                // with the shared predicate
                let half = (ds2 - dx * dx).sqrt();
                let cx = g.cx(ix);
                let inside = |iy: usize| sensed(Vec2::new(cx, g.cy(iy)), p, ds2);
                let mut lo =
                    ((g.fy(p.y - half) - 0.5).ceil()).clamp(b.iy0 as f64, b.iy1 as f64) as usize;
                let mut hi =
                    ((g.fy(p.y + half) - 0.5).floor()).clamp(b.iy0 as f64, b.iy1 as f64) as usize;
                while lo > b.iy0 && inside(lo - 1) {
                    lo -= 1;
                }
                while lo <= hi && !inside(lo) {
                    lo += 1;
                }
                while hi < b.iy1 && inside(hi + 1) {
                    hi += 1;
                }
                while hi >= lo && !inside(hi) {
                    if hi == 0 {
                        break;
                    }
                    hi -= 1;
                }
                if lo > hi || !inside(lo) {
                    continue;
                }
                let map = self.maps[m].words_mut();
                let union = self.union.words_mut();
                let swept = self.swept[i].words_mut();
                let dirty = &mut self.dirty_sense[m];
                let union_added = &mut self.union_added;
                let (mut own_add, mut union_add, mut swept_add) = (0usize, 0usize, 0usize);
                for_range_words(g.index(ix, lo), g.index(ix, hi), |w, mask| {
                    let act = active[w] & mask;
                    let new = act & !map[w];
                    if new != 0 {
                        map[w] |= new;
                        dirty.push(w as u32);
                        own_add += new.count_ones() as usize;
                        let nu = new & !union[w];
                        if nu != 0 {
                            union[w] |= nu;
                            union_add += nu.count_ones() as usize;
                            union_added.push((w as u32, nu));
                        }
                    }
                    let sw = act & !swept[w];
                    swept[w] |= sw;
                    swept_add += sw.count_ones() as usize;
                });
                added[i] += own_add;
                self.own[m] += own_add;
                self.union_n += union_add;
                self.swept_n[i] += swept_add;
            }
        }
    }

    fn merge(&mut self, neighbours: &[Vec<usize>], changed: &mut [bool]) {
        changed.iter_mut().for_each(|c| *c = false);
        if self.shared {
            self.prev_neighbours.clone_from_slice(neighbours);
            return;
        }
        let nwords = self.union.words().len();
        for (i, nbs) in neighbours.iter().enumerate() {
            let pend = &mut self.pending[i];
            pend.clear();
            let mine = self.maps[i].words();
            for &j in nbs {
                let theirs = self.maps[j].words();
                let known = self.prev_neighbours[i].binary_search(&j).is_ok();
                let mut take = |w: usize| {
                    let v = theirs[w] & !mine[w];
                    if v != 0 {
                        pend.push((w as u32, v));
                    }
                };
                if known {
                    for &w in self.dirty_merge[j].iter().chain(&self.dirty_sense[j]) {
                        take(w as usize);
                    }
                } else {
                    for w in 0..nwords {
                        take(w);
                    }
                }
            }
        }
        for (i, ch) in changed.iter_mut().enumerate().take(self.maps.len()) {
            self.dirty_merge[i].clear();
            let map = self.maps[i].words_mut();
            for &(w, v) in &self.pending[i] {
                let new = v & !map[w as usize];
                if new != 0 {
                    map[w as usize] |= new;
                    self.own[i] += new.count_ones() as usize;
                    self.dirty_merge[i].push(w);
                    *ch = true;
                }
            }
        }
        self.prev_neighbours.clone_from_slice(neighbours);
    }

    fn covered(&self, i: usize, cell: usize) -> bool {
        self.maps[self.map_of(i)].get(cell)
    }

    fn own_count(&self, i: usize) -> usize {
        self.own[self.map_of(i)]
    }

    fn union_count(&self) -> usize {
        self.union_n
    }

    fn swept_count(&self, i: usize) -> usize {
        self.swept_n[i]
    }

    fn union_covered(&self, cell: usize) -> bool {
        self.union.get(cell)
    }

    fn map_bits(&self, i: usize) -> std::borrow::Cow<'_, Bitset> {
        std::borrow::Cow::Borrowed(self.map(i))
    }

    fn union_bits(&self) -> std::borrow::Cow<'_, Bitset> {
        std::borrow::Cow::Borrowed(self.union())
    }

    fn select(&self, area: &Area, i: usize, q: &SelectQuery) -> Option<usize> {
        select_fast(area, self.maps[self.map_of(i)].words(), q)
    }
}

#[cfg(test)]
mod tests {
    use super::super::naive::NaiveMaps;
    use super::*;
    use crate::planner::config::{Extent, PlannerConfig};
    use proptest::prelude::*;

    fn area() -> Area {
        Area::from_config(&PlannerConfig {
            area_initial: Extent::square(40.0),
            area_final: Extent::square(40.0),
            growth: 0.0,
            ..PlannerConfig::default()
        })
    }

    fn neighbours_of(pos: &[Option<Vec2>], d_c: f64) -> Vec<Vec<usize>> {
        let n = pos.len();
        (0..n)
            .map(|i| {
                (0..n)
                    .filter(|&j| {
                        j != i
                            && matches!((pos[i], pos[j]), (Some(a), Some(b)) if (a - b).norm() < d_c)
                    })
                    .collect()
            })
            .collect()
    }

    fn snapshot<E: MapEngine>(e: &E, n: usize, cells: usize) -> Vec<Vec<bool>> {
        (0..n)
            .map(|i| (0..cells).map(|c| e.covered(i, c)).collect())
            .collect()
    }

    fn pt() -> impl Strategy<Value = Option<Vec2>> {
        prop_oneof![
            1 => Just(None),
            6 => (-22.0f64..22.0, -22.0f64..22.0).prop_map(|(x, y)| Some(Vec2::new(x, y))),
        ]
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]

        /// Over random walks of 4 vessels, the fast maps equal the naive
        /// ones every tick, and the union only ever spreads within d_c.
        #[test]
        fn fast_merge_equals_naive(steps in proptest::collection::vec(proptest::collection::vec(pt(), 4), 1..12), d_c in 3.0f64..30.0) {
            let a = area();
            let cells = a.geom.cells();
            let mut fast = FastMaps::new(a.geom, 4, false);
            let mut naive = NaiveMaps::new(a.geom, 4, false);
            let mut added_f = vec![0; 4];
            let mut added_n = vec![0; 4];
            let mut ch_f = vec![false; 4];
            let mut ch_n = vec![false; 4];
            for pos in &steps {
                // boats claim different radii (their accuracy), one nothing
                let radius = [5.0, 3.3, 0.0, 4.1];
                fast.sense(&a, pos, &radius, &mut added_f);
                naive.sense(&a, pos, &radius, &mut added_n);
                prop_assert_eq!(&added_f, &added_n);
                let before = snapshot(&naive, 4, cells);
                let nb = neighbours_of(pos, d_c);
                fast.merge(&nb, &mut ch_f);
                naive.merge(&nb, &mut ch_n);
                prop_assert_eq!(&ch_f, &ch_n);
                let after = snapshot(&naive, 4, cells);
                prop_assert_eq!(&snapshot(&fast, 4, cells), &after);
                // union semantics: exactly own ∪ neighbours' post-sensing maps
                for i in 0..4 {
                    for c in 0..cells {
                        let expect = before[i][c] || nb[i].iter().any(|&j| before[j][c]);
                        prop_assert_eq!(after[i][c], expect);
                    }
                    prop_assert_eq!(fast.own_count(i), after[i].iter().filter(|&&b| b).count());
                }
                prop_assert_eq!(fast.union_count(), naive.union_count());
                for i in 0..4 {
                    prop_assert_eq!(fast.swept_count(i), naive.swept_count(i));
                }
            }
        }

        /// The union is idempotent and commutative: merging twice with no
        /// new sensing changes nothing, and the result does not depend on
        /// the order of the vessels.
        #[test]
        fn union_idempotent_and_commutative(pos in proptest::collection::vec(pt(), 3), d_c in 3.0f64..40.0) {
            let a = area();
            let cells = a.geom.cells();
            let nb = neighbours_of(&pos, d_c);
            let mut added = vec![0; 3];
            let mut ch = vec![false; 3];
            let mut m = FastMaps::new(a.geom, 3, false);
            m.sense(&a, &pos, &[5.0; 8][..pos.len()], &mut added);
            m.merge(&nb, &mut ch);
            let once = snapshot(&m, 3, cells);
            m.sense(&a, &[None, None, None], &[5.0; 3], &mut added);
            m.merge(&nb, &mut ch);
            // one-hop: a second merge may spread two hops, but never
            // changes a pair that is mutually in range only
            let twice = snapshot(&m, 3, cells);
            for i in 0..3 {
                if nb[i].iter().all(|&j| nb[j].iter().all(|&k| k == i || nb[i].contains(&k))) {
                    prop_assert_eq!(&once[i], &twice[i]);
                }
            }
            // reversed order gives the reversed result
            let rpos: Vec<_> = pos.iter().rev().cloned().collect();
            let rnb = neighbours_of(&rpos, d_c);
            let mut r = FastMaps::new(a.geom, 3, false);
            r.sense(&a, &rpos, &[5.0; 8][..rpos.len()], &mut added);
            r.merge(&rnb, &mut ch);
            let rev = snapshot(&r, 3, cells);
            for i in 0..3 {
                prop_assert_eq!(&once[i], &rev[2 - i]);
            }
        }
    }

    #[test]
    fn no_exchange_beyond_d_c() {
        let a = area();
        let mut m = FastMaps::new(a.geom, 2, false);
        let pos = [Some(Vec2::new(-10.0, 0.0)), Some(Vec2::new(10.0, 0.0))];
        let mut added = vec![0; 2];
        let mut ch = vec![false; 2];
        m.sense(&a, &pos, &[5.0; 8][..pos.len()], &mut added);
        assert!(added[0] > 0 && added[0] == added[1]);
        // 20 m apart: not neighbours (‖p_j − p_i‖ < d_c is strict)
        m.merge(&neighbours_of(&pos, 20.0), &mut ch);
        assert_eq!(ch, vec![false, false]);
        let c1 = a.geom.cell_at(Vec2::new(10.0, 0.0)).unwrap();
        assert!(!m.covered(0, c1));
        m.merge(&neighbours_of(&pos, 20.5), &mut ch);
        assert_eq!(ch, vec![true, true]);
        assert!(m.covered(0, c1));
        assert_eq!(m.own_count(0), m.union_count());
    }
}
