use super::*;
use crate::planner::PlannerConfig;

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

fn square(x0: f64, y0: f64, x1: f64, y1: f64) -> Vec<Vec2> {
    vec![
        Vec2::new(x0, y0),
        Vec2::new(x1, y0),
        Vec2::new(x1, y1),
        Vec2::new(x0, y1),
    ]
}

/// A 60 m square lake with a 20 m square island in its middle.
fn island_lake() -> (Vec<Vec<Vec2>>, GridGeom) {
    let rings = vec![
        square(-30.0, -30.0, 30.0, 30.0),
        square(-10.0, -10.0, 10.0, 10.0),
    ];
    let geom = ring_grid(&rings[0], 0.5);
    (rings, geom)
}

#[test]
fn water_distances_match_brute_force() {
    let (rings, geom) = island_lake();
    let w = WaterMap::new(geom, &rings, 3.0, 5.0);
    let water = rasterise(&geom, &rings);
    for idx in (0..geom.cells()).step_by(37) {
        let p = geom.centre(idx);
        let inside = point_in_polygon(p, &rings[0]) && !point_in_polygon(p, &rings[1]);
        assert_eq!(water.get(idx), inside, "cell {idx} at {p:?}");
        if !inside {
            continue;
        }
        // the exact distance to the nearest shore (outline or island)
        let d_out = 30.0 - p.x.abs().max(p.y.abs());
        let (dx, dy) = ((p.x.abs() - 10.0).max(0.0), (p.y.abs() - 10.0).max(0.0));
        let d_in = (dx * dx + dy * dy).sqrt();
        let exact = d_out.min(d_in);
        let got = w.shore_distance(p) + 0.5 * std::f64::consts::FRAC_1_SQRT_2;
        assert!((got - exact).abs() <= 0.5, "{p:?}: {got} vs {exact}");
        assert_eq!(w.is_navigable(idx), got >= 3.0 - 1e-6);
    }
    // every water cell is within d_s − 0.5 m of navigable water here
    assert_eq!(w.unreachable_cells(), 0);
    assert!(w.navigable_cells() < w.water_cells());
}

#[test]
fn paths_go_around_the_island() {
    let (rings, geom) = island_lake();
    let w = WaterMap::new(geom, &rings, 3.0, 5.0);
    let (a, b) = (Vec2::new(-20.0, 0.0), Vec2::new(20.0, 0.0));
    assert!(!w.clear_line(a, b), "the straight line crosses the island");
    assert!(w.clear_line(Vec2::new(-20.0, -20.0), Vec2::new(20.0, -20.0)));
    let goal = w.nearest_navigable(b).unwrap();
    let path = w.path(a, goal).expect("a path around");
    let mut len = 0.0;
    for pair in path.windows(2) {
        let (p, q) = (geom.centre(pair[0]), geom.centre(pair[1]));
        assert!(w.is_navigable(pair[1]));
        assert!((q - p).norm() < 0.75, "8-connected steps");
        len += (q - p).norm();
    }
    // around the island's corner band: longer than 40 m, shorter than 60
    assert!(len > 42.0 && len < 60.0, "path length {len}");
}

#[test]
fn a_channel_narrower_than_the_margin_cuts_off_the_far_pond() {
    // two 30 m ponds joined by a 4 m channel: with a 3 m margin only the
    // larger pond is navigable; the smaller is unreachable but near its shore
    let ring = vec![
        Vec2::new(0.0, 0.0),
        Vec2::new(40.0, 0.0),
        Vec2::new(40.0, 18.0),
        Vec2::new(60.0, 18.0),
        Vec2::new(60.0, 0.0),
        Vec2::new(85.0, 0.0),
        Vec2::new(85.0, 40.0),
        Vec2::new(60.0, 40.0),
        Vec2::new(60.0, 22.0),
        Vec2::new(40.0, 22.0),
        Vec2::new(40.0, 40.0),
        Vec2::new(0.0, 40.0),
    ];
    let geom = ring_grid(&ring, 0.5);
    let w = WaterMap::new(geom, std::slice::from_ref(&ring), 3.0, 5.0);
    assert!(w.navigable_at(Vec2::new(20.0, 20.0)));
    assert!(!w.navigable_at(Vec2::new(72.0, 20.0)), "the smaller pond");
    assert!(!w.navigable_at(Vec2::new(50.0, 20.0)), "the channel");
    assert!(w.unreachable_cells() > 0);
    let area = Area::water(std::sync::Arc::new(w.clone()), &ring, 1.0, 0.0);
    assert_eq!(area.final_count(), w.water_cells() - w.unreachable_cells());
    assert!(
        w.path(
            Vec2::new(20.0, 20.0),
            geom.cell_at(Vec2::new(72.0, 20.0)).unwrap()
        )
        .is_none()
    );
}

#[test]
fn water_growth_never_reaches_the_island() {
    let (rings, geom) = island_lake();
    let w = std::sync::Arc::new(WaterMap::new(geom, &rings, 3.0, 5.0));
    let mut a = Area::water(w.clone(), &rings[0], 0.4, 0.05);
    let mut prev = a.active_count();
    for k in 0..=200 {
        a.update(k as f64 * 0.1);
        assert!(a.active_count() >= prev);
        prev = a.active_count();
        for idx in 0..geom.cells() {
            if a.is_active(idx) {
                assert!(w.is_water(idx), "active cell {idx} is not water");
            }
        }
    }
    a.update(1e6);
    assert!(a.is_final());
    assert_eq!(a.final_count(), w.water_cells());
}

/// A* on a large lake (400 × 300 m at 0.5 m, islands) ends with a
/// shortest path for every pair tried: the same length as a plain
/// Dijkstra search. (With its costs kept in f32, the search re-expanded
/// cells without end on such grids, its heap growing until memory ran out.)
#[test]
fn water_paths_are_shortest_on_a_large_lake() {
    let mut rings = vec![square(-200.0, -150.0, 200.0, 150.0)];
    for k in 0..6 {
        let x = -150.0 + 55.0 * k as f64;
        let y = if k % 2 == 0 { -40.0 } else { 30.0 };
        rings.push(square(x, y, x + 23.7, y + 61.3));
    }
    let geom = ring_grid(&rings[0], 0.5);
    let w = WaterMap::new(geom, &rings, 3.0, 5.0);
    let len = |path: &[usize]| -> f64 {
        path.windows(2)
            .map(|p| (geom.centre(p[1]) - geom.centre(p[0])).norm())
            .sum()
    };
    let dijkstra = |from: usize, to: usize| -> f64 {
        use std::cmp::Reverse;
        let mut cost = vec![f64::INFINITY; geom.cells()];
        let mut heap = std::collections::BinaryHeap::new();
        cost[from] = 0.0;
        heap.push(Reverse((0u64, from)));
        while let Some(Reverse((c, cur))) = heap.pop() {
            let c = c as f64 / 1e6;
            if c > cost[cur] + 1e-9 {
                continue;
            }
            if cur == to {
                return c;
            }
            let (cx, cy) = geom.split(cur);
            for dx in -1isize..=1 {
                for dy in -1isize..=1 {
                    let (nx, ny) = (cx as isize + dx, cy as isize + dy);
                    if (dx, dy) == (0, 0)
                        || nx < 0
                        || ny < 0
                        || nx >= geom.nx as isize
                        || ny >= geom.ny as isize
                    {
                        continue;
                    }
                    let n = geom.index(nx as usize, ny as usize);
                    if !w.is_navigable(n) {
                        continue;
                    }
                    let step = if dx != 0 && dy != 0 {
                        std::f64::consts::SQRT_2
                    } else {
                        1.0
                    };
                    let nc = c + step;
                    if nc < cost[n] - 1e-9 {
                        cost[n] = nc;
                        heap.push(Reverse(((nc * 1e6) as u64, n)));
                    }
                }
            }
        }
        f64::INFINITY
    };
    let pts = [
        (-190.0, -140.0, 190.0, 140.0),
        (-120.0, 0.0, 130.0, -10.0),
        (0.0, 140.0, 10.0, -140.0),
        (-137.3, -45.1, 60.2, 99.9),
        (185.0, -5.0, -185.0, 5.0),
    ];
    for (x0, y0, x1, y1) in pts {
        let from = w.nearest_navigable(Vec2::new(x0, y0)).unwrap();
        let to = w.nearest_navigable(Vec2::new(x1, y1)).unwrap();
        let path = w.path(geom.centre(from), to).expect("a path");
        assert_eq!((path[0], *path.last().unwrap()), (from, to));
        let best = dijkstra(from, to) * 0.5;
        assert!(
            (len(&path) - best).abs() < 1e-3,
            "({x0}, {y0}) → ({x1}, {y1}): {} m, the shortest is {best} m",
            len(&path)
        );
    }
}
