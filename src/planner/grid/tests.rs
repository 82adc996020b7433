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
