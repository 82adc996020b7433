use super::*;
use crate::planner::PlannerConfig;

fn static_area() -> Area {
    let mut cfg = PlannerConfig::default();
    cfg.growth = 0.0;
    cfg.area_initial = cfg.area_final;
    Area::from_config(&cfg)
}

#[test]
fn lanes_cover_the_area_and_strips_partition_them() {
    let area = static_area();
    let mut c = Central::new(&area, 5.0, 3);
    assert_eq!(c.xs.len(), 6, "50 m / (2·5·0.95) → 6 lanes");
    // every cell is within d_s (across) of its lane
    let g = area.geom;
    for ix in 0..g.nx {
        assert!((g.cx(ix) - c.xs[c.lane_of_ix[ix]]).abs() <= 5.0);
    }
    let union = Bitset::new(g.cells());
    let obs = [
        Some((Vec2::new(-20.0, 0.0), 0.0)),
        Some((Vec2::new(20.0, 0.0), 0.0)),
        Some((Vec2::new(0.0, 0.0), 0.0)),
    ];
    let mut out = Vec::new();
    c.plan(0.0, &area, &union, &obs, &mut out);
    assert_eq!(c.strip(0), (0, 2));
    assert_eq!(c.strip(2), (2, 4));
    assert_eq!(c.strip(1), (4, 6));
    // each boat starts in its own strip, at a lane end
    for (i, t) in out.iter().enumerate() {
        let Task::Sweep(r) = t else {
            panic!("boat {i}: {t:?}")
        };
        let (a, b) = c.strip(i);
        assert!(r.lane >= a && r.lane < b, "boat {i} lane {}", r.lane);
        assert!(r.entry == 0 || r.entry == g.ny - 1);
    }
}

#[test]
fn lanes_run_along_the_long_side_unless_the_boats_lack_room() {
    // two boats: along the long side, the fewest turns
    assert!(lanes_run_east(160.0, 40.0, 9.5, 2));
    assert!(!lanes_run_east(40.0, 160.0, 9.5, 2));
    // 5 north–south lanes for 5 boats (10 wanted); 17 east–west ones
    assert!(lanes_run_east(40.0, 160.0, 9.5, 5));
    assert!(!lanes_run_east(60.0, 60.0, 9.5, 2));
    // the lawnmower: 20 boats on 160 × 40 m at 20 m spacing sweep one
    // lane each, 40 m long north–south or 160 m long east–west
    assert!(!mower_runs_east(160.0, 40.0, 20.0, 20));
    assert!(mower_runs_east(160.0, 40.0, 20.0, 2));
}

#[test]
fn east_west_lanes_are_swept_east_and_west() {
    let mut cfg = PlannerConfig::default();
    cfg.growth = 0.0;
    cfg.area_final = crate::planner::Extent { w: 160.0, h: 40.0 };
    cfg.area_initial = cfg.area_final;
    let area = Area::from_config(&cfg);
    let mut c = Central::new(&area, 5.0, 2);
    assert!(c.east);
    assert_eq!(c.xs.len(), 5, "40 m across / 9.5 m → 5 lanes");
    let union = Bitset::new(area.geom.cells());
    let (west, east) = (Vec2::new(-78.0, -15.0), Vec2::new(78.0, 15.0));
    let obs = [Some((west, 0.0)), Some((east, std::f64::consts::PI))];
    let mut out = Vec::new();
    c.plan(0.0, &area, &union, &obs, &mut out);
    for (i, p) in [west, east].into_iter().enumerate() {
        let Task::Sweep(r) = out[i] else {
            panic!("boat {i}: {:?}", out[i])
        };
        let (_, aim) = c.sweep_heading(&r, p);
        // the aim is on the lane, ahead along it: east from the west
        // end, west from the east end
        let ahead = if i == 0 { 1.0 } else { -1.0 };
        assert_eq!(r.dir as f64, ahead, "boat {i}: {r:?}");
        assert!((aim.y - c.xs[r.lane]).abs() < 1e-9, "boat {i}: {aim:?}");
        assert!((aim.x - p.x) * ahead > 0.0, "boat {i}: {aim:?}");
        // once on the lane, the heading is along it
        let on = Vec2::new(p.x + 5.0 * ahead, c.xs[r.lane]);
        let (h, _) = c.sweep_heading(&r, on);
        let want = if i == 0 { 0.0 } else { std::f64::consts::PI };
        assert!(wrap_angle(h - want).abs() < 1e-6, "boat {i}: heading {h}");
    }
}

#[test]
fn a_long_run_is_split_from_its_far_end() {
    let area = static_area();
    let mut c = Central::new(&area, 5.0, 2);
    let union = Bitset::new(area.geom.cells());
    // one boat starts up lane 0 from the south; the other is at the north end
    let mut out = Vec::new();
    c.strips = vec![(0, 1), (0, 1)];
    c.present = vec![true, true];
    c.last_plan = 0.0;
    c.runs[0] = Some(Run {
        lane: 0,
        dir: 1,
        entry: 0,
        end: area.geom.ny - 1,
    });
    let obs = [
        Some((Vec2::new(c.xs[0], -24.0), std::f64::consts::FRAC_PI_2)),
        Some((Vec2::new(c.xs[0], 26.0), -std::f64::consts::FRAC_PI_2)),
    ];
    c.plan(0.1, &area, &union, &obs, &mut out);
    let Task::Sweep(r) = out[1] else {
        panic!("{:?}", out[1])
    };
    assert_eq!((r.lane, r.dir), (0, -1), "meets the other half way");
}
