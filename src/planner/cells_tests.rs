//! The `cells` search's tests, and its oracle: the exhaustive scan the
//! pruned search must equal.

use super::*;

/// Summed-area table of the active, uncovered cells of one map:
/// `sat[(ix)·(ny+1) + iy]` counts the cells with column < ix and row < iy.
/// The exhaustive oracle's gain; [`select`] counts the box's bits instead.
fn summed_area(geom: &GridGeom, active: &Bitset, map: &Bitset, sat: &mut Vec<u32>) {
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

/// The cost of cell `c` for the query (without the admissibility test),
/// its gain read from a summed-area table (the oracle's way).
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

/// [`select`] as it was first written: every candidate cell scanned, the
/// gain from a summed-area table. The oracle the pruned search must equal.
fn select_exhaustive(
    geom: &GridGeom,
    active: &Bitset,
    map: &Bitset,
    sat: &[u32],
    q: &CellQuery,
) -> Option<usize> {
    let half = ((q.d_s / geom.cell).round() as usize).max(1);
    let scan = |query: &CellQuery, voronoi: bool, stride: usize, bound: f64| {
        let mut best: Option<(f64, usize)> = None;
        for ix in (0..geom.nx).step_by(stride) {
            for iy in (0..geom.ny).step_by(stride) {
                let c = geom.index(ix, iy);
                if !admissible(geom, active, map, query, c, voronoi) {
                    continue;
                }
                let j = cost(geom, sat, query, c, half);
                if j <= bound && best.is_none_or(|b| j < b.0) {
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
        share: true,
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
        share in any::<bool>(),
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
            share,
        };
        prop_assert_eq!(
            select(&geom, &active, &map, &q),
            select_exhaustive(&geom, &active, &map, &sat, &q)
        );
    }
}

#[test]
fn one_plan_for_all_holds_rather_than_share_a_target() {
    // the only unseen cells lie within d_s of a neighbour's target: the
    // distributed search takes one anyway, the central one holds
    let geom = GridGeom::covering(0.0, 0.0, 20.0, 20.0, 1.0);
    let mut active = Bitset::new(geom.cells());
    let mut map = Bitset::new(geom.cells());
    for c in 0..geom.cells() {
        active.set(c);
        if (geom.centre(c) - Vec2::new(15.0, 15.0)).norm() > 2.0 {
            map.set(c);
        }
    }
    let excluded = [Vec2::new(14.0, 14.0)];
    let q = CellQuery {
        p: Vec2::new(2.0, 2.0),
        heading: 0.0,
        prev_target: None,
        current: None,
        neighbours: &[],
        excluded: &excluded,
        d_s: 5.0,
        share: true,
    };
    let c = select(&geom, &active, &map, &q).expect("shared");
    assert!((geom.centre(c) - Vec2::new(15.0, 15.0)).norm() <= 2.0);
    let central = CellQuery { share: false, ..q };
    assert_eq!(select(&geom, &active, &map, &central), None);
}
