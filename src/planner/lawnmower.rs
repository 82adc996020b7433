//! The boustrophedon ("lawnmower") baseline of PLANNER.md §7/§9: the final
//! area's lanes (at most 2·d_s apart, evenly spaced, 1 m inside the edge,
//! running north–south) are split into n contiguous strips, one a vessel;
//! each vessel goes to the nearest corner of its strip, sweeps it, and runs
//! the sweep backwards, again and again, until the mission completes.
//!
//! Guidance is line-of-sight path following: the desired heading points at a
//! point `LOOK_AHEAD` metres along the current leg from the vessel's
//! projection on it, at full speed.

use super::Vec2;

/// Look-ahead distance of the line-of-sight guidance, m.
const LOOK_AHEAD: f64 = 3.0;
/// A leg is done when the vessel's progress along it is within this of its end, m.
const LEG_DONE: f64 = 1.0;
/// Lanes run this far inside the area's edge, m.
const EDGE_INSET: f64 = 1.0;

/// x positions of the lanes of the area `[x0, x1]`, at most `spacing` apart,
/// and at least `min_lanes` of them.
pub fn lane_positions(x0: f64, x1: f64, spacing: f64, min_lanes: usize) -> Vec<f64> {
    let inset = EDGE_INSET.min((x1 - x0) / 2.0);
    let (a, b) = (x0 + inset, x1 - inset);
    let gaps = ((b - a) / spacing - 1e-9).ceil().max(0.0) as usize;
    let lanes = (gaps + 1).max(min_lanes.max(1));
    if lanes == 1 {
        return vec![(a + b) / 2.0];
    }
    (0..lanes)
        .map(|k| a + (b - a) * k as f64 / (lanes - 1) as f64)
        .collect()
}

/// The lanes of strip `k` of `n`: a contiguous, balanced share.
pub fn strip<T>(lanes: &[T], k: usize, n: usize) -> &[T] {
    let l = lanes.len();
    &lanes[k * l / n..(k + 1) * l / n]
}

/// A lane: its x, and its runs of water `(y_from, y_to)`, south to north.
pub type Lane = (f64, Vec<(f64, f64)>);

/// One vessel's sweep.
#[derive(Clone, Debug)]
pub struct Sweep {
    /// The sweep's waypoints, corner to corner.
    path: Vec<Vec2>,
    /// The leg being followed ends at `legs[leg]`; legs[0] starts at `from`.
    legs: Vec<Vec2>,
    from: Vec2,
    leg: usize,
    forward: bool,
    /// Whole passes over the sweep so far.
    passes: u32,
}

impl Sweep {
    /// The sweep of `lanes` between `y0` and `y1`, starting at the corner
    /// nearest to `start`.
    pub fn new(lanes: &[f64], y0: f64, y1: f64, start: Vec2) -> Self {
        let (ya, yb) = (
            y0 + EDGE_INSET.min((y1 - y0) / 2.0),
            y1 - EDGE_INSET.min((y1 - y0) / 2.0),
        );
        let first = lanes[0];
        let last = lanes[lanes.len() - 1];
        let corners = [
            (Vec2::new(first, ya), false, false),
            (Vec2::new(first, yb), false, true),
            (Vec2::new(last, ya), true, false),
            (Vec2::new(last, yb), true, true),
        ];
        let mut best = corners[0];
        for c in corners {
            if (c.0 - start).norm() < (best.0 - start).norm() {
                best = c;
            }
        }
        let (_, from_east, from_north) = best;
        let order: Vec<f64> = if from_east {
            lanes.iter().rev().copied().collect()
        } else {
            lanes.to_vec()
        };
        let mut path = Vec::with_capacity(order.len() * 2);
        let mut north = from_north;
        for x in order {
            let (s, e) = if north { (yb, ya) } else { (ya, yb) };
            path.push(Vec2::new(x, s));
            path.push(Vec2::new(x, e));
            north = !north;
        }
        Sweep {
            legs: path.clone(),
            path,
            from: start,
            leg: 0,
            forward: true,
            passes: 0,
        }
    }

    /// The sweep of lanes cut by land: each lane `(x, runs)` is swept over
    /// its runs of water (`(y_from, y_to)`, south to north), starting at
    /// the end nearest to `start`; lanes without water are skipped.
    pub fn through(lanes: &[Lane], start: Vec2) -> Option<Self> {
        let lanes: Vec<&Lane> = lanes.iter().filter(|(_, r)| !r.is_empty()).collect();
        let (first, last) = (lanes.first()?, lanes.last()?);
        let south = |l: &Lane| Vec2::new(l.0, l.1[0].0);
        let north = |l: &Lane| Vec2::new(l.0, l.1[l.1.len() - 1].1);
        let corners = [
            (south(first), false, false),
            (north(first), false, true),
            (south(last), true, false),
            (north(last), true, true),
        ];
        let mut best = corners[0];
        for c in corners {
            if (c.0 - start).norm() < (best.0 - start).norm() {
                best = c;
            }
        }
        let (_, from_east, mut to_south) = best;
        let order: Vec<&Lane> = if from_east {
            lanes.iter().rev().copied().collect()
        } else {
            lanes
        };
        let mut path = Vec::new();
        for (x, runs) in order {
            if to_south {
                for &(a, b) in runs.iter().rev() {
                    path.push(Vec2::new(*x, b));
                    path.push(Vec2::new(*x, a));
                }
            } else {
                for &(a, b) in runs {
                    path.push(Vec2::new(*x, a));
                    path.push(Vec2::new(*x, b));
                }
            }
            to_south = !to_south;
        }
        Some(Sweep {
            legs: path.clone(),
            path,
            from: start,
            leg: 0,
            forward: true,
            passes: 0,
        })
    }

    /// How many times the whole sweep has been run.
    pub fn passes(&self) -> u32 {
        self.passes
    }

    /// The end of the current leg.
    pub fn waypoint(&self) -> Vec2 {
        self.legs[self.leg]
    }

    /// Advances along the sweep from position `p` and returns the desired
    /// heading.
    pub fn heading(&mut self, p: Vec2) -> f64 {
        loop {
            let a = if self.leg == 0 {
                self.from
            } else {
                self.legs[self.leg - 1]
            };
            let b = self.legs[self.leg];
            let d = b - a;
            let len = d.norm();
            let along = if len > 1e-9 {
                (p - a).dot(&d) / len
            } else {
                len
            };
            if along >= len - LEG_DONE || len <= 1e-9 {
                self.advance(p);
                continue;
            }
            let dir = d / len;
            let aim = a + dir * (along.max(0.0) + LOOK_AHEAD).min(len);
            let v = aim - p;
            return v.y.atan2(v.x);
        }
    }

    fn advance(&mut self, p: Vec2) {
        if self.leg + 1 < self.legs.len() {
            self.leg += 1;
            return;
        }
        // end of the sweep: run it backwards, from where the vessel is
        self.passes += 1;
        self.forward = !self.forward;
        self.legs = if self.forward {
            self.path.clone()
        } else {
            self.path.iter().rev().copied().collect()
        };
        self.from = p;
        self.leg = 0;
        // skip the first waypoint if the vessel is already on it
        if self.legs.len() > 1 && (self.legs[0] - p).norm() < LEG_DONE {
            self.from = self.legs[0];
            self.leg = 1;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lanes_are_spaced_and_inset() {
        let l = lane_positions(-25.0, 25.0, 10.0, 1);
        assert_eq!(l.len(), 6);
        assert!((l[0] + 24.0).abs() < 1e-12 && (l[5] - 24.0).abs() < 1e-12);
        for w in l.windows(2) {
            assert!(w[1] - w[0] <= 10.0 + 1e-9);
        }
        // more vessels than lanes: one lane each
        assert_eq!(lane_positions(-25.0, 25.0, 10.0, 10).len(), 10);
        // strips partition the lanes
        let mut all = Vec::new();
        for k in 0..4 {
            all.extend_from_slice(strip(&l, k, 4));
        }
        assert_eq!(all, l);
    }

    #[test]
    fn sweep_starts_at_nearest_corner_and_reverses() {
        let lanes = [-20.0, -10.0];
        let mut s = Sweep::new(&lanes, -25.0, 25.0, Vec2::new(-9.0, 30.0));
        assert_eq!(s.waypoint(), Vec2::new(-10.0, 24.0));
        // walk the path by jumping onto each waypoint
        let mut seen = vec![];
        for _ in 0..8 {
            let w = s.waypoint();
            seen.push(w);
            s.heading(w);
        }
        assert_eq!(seen[1], Vec2::new(-10.0, -24.0));
        assert_eq!(seen[2], Vec2::new(-20.0, -24.0));
        assert_eq!(seen[3], Vec2::new(-20.0, 24.0));
        // then backwards
        assert_eq!(seen[4], Vec2::new(-20.0, -24.0));
    }
}
