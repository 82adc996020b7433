//! The `central` method: what a ground station can do because it knows
//! every boat's position and the union of all maps.
//!
//! The final area's bounding box is cut into lanes of width
//! `w = W / ceil(W / (2·d_s·LANE_FACTOR))` (W the box's side across them);
//! they run the way whose sweep is shorter a boat — along the longer side,
//! the fewer turns, unless the boats outnumber the lanes that way — among
//! the ways with two lanes a boat ([`lanes_run_east`]).
//! Inside, everything is in lane coordinates: `x` across the lanes, `y`
//! along them (north–south lanes: east and north; east–west lanes: the two
//! swapped), so one allocation serves both. Every grid cell belongs to one
//! lane point (its lane, its row). A lane point is *todo* while any active
//! cell of it is uncovered in the union map, so the plan follows the area as
//! it grows and whatever any boat has already seen. A *run* is a stretch of
//! consecutive todo points of one lane (gaps up to `GAP` bridged).
//!
//! The lanes are split into contiguous strips of about equal remaining work,
//! one a boat in east–west order (a balanced partition), and re-split when a
//! boat is lost or regained and every `REPLAN_S` while work remains. A boat
//! without a run picks the run end that costs least:
//! distance + `K_TURN`·(turn to it + turn onto the lane) + `STRIP_PEN` if
//! the lane is outside its strip, never an end another boat has claimed
//! (the rest of its run) except the far end of a long one, which it sweeps
//! towards the other boat (work splitting). It sweeps the run with
//! line-of-sight guidance `LOOK_AHEAD` ahead on the lane, until no todo
//! point is left ahead. With nothing todo in a growing area a boat waits at
//! the nearest cell of its strip still to come; with nothing at all it
//! holds.

use super::Vec2;
use super::field::wrap_angle;
use super::grid::{Area, Bitset};

/// Lane spacing factor: lanes at most 2·d_s·LANE_FACTOR apart.
pub const LANE_FACTOR: f64 = 0.95;
/// Todo gaps up to this long do not end a run, m.
pub const GAP: f64 = 4.0;
/// Turn penalty, m/rad.
pub const K_TURN: f64 = 3.0;
/// Cost of a lane outside the boat's strip, m.
pub const STRIP_PEN: f64 = 30.0;
/// Take the far end of another boat's run if it has this much more left
/// than the way there, m.
pub const SPLIT: f64 = 10.0;
/// Look-ahead of the line-of-sight guidance along the lane, m.
pub const LOOK_AHEAD: f64 = 3.0;
/// A run is over once the boat is this far past its end, m.
pub const PASSED: f64 = 2.0;
/// Re-partition this often while the area grows, s.
pub const REPLAN_S: f64 = 5.0;
/// While the area grows, runs shorter than this are left to grow (the
/// rows trickle in at the lane ends), m.
pub const MIN_RUN: f64 = 10.0;

/// A boat's current run: lane, direction (+1 up the lane: north, or east
/// for east–west lanes; −1 down it), the row it
/// enters at, and the row its run ends at (when chosen).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Run {
    pub lane: usize,
    pub dir: i32,
    pub entry: usize,
    pub end: usize,
}

/// What a boat should do this tick.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Task {
    Sweep(Run),
    /// Go to this point and wait there (the area has not reached it yet).
    Wait(Vec2),
    Hold,
}

/// A U-turn between lanes costs about half a turning circle (the boats here
/// turn on about 2.5 m) on top of the step across, m.
const TURN_M: f64 = std::f64::consts::PI * 2.5;

/// How long one boat's share of a sweep is, m: lanes `along` m long at most
/// `spacing` apart across `across` m (at least `min_lanes` of them), shared
/// by `vessels` boats, a U-turn between a boat's lanes. `whole`: each boat
/// sweeps whole lanes (the lawnmower); else the work is shared evenly
/// (`central` splits runs between boats).
fn share_m(
    across: f64,
    along: f64,
    spacing: f64,
    vessels: usize,
    min_lanes: usize,
    whole: bool,
) -> f64 {
    let m = ((across / spacing).ceil() as usize).max(min_lanes).max(1);
    let n = vessels.max(1);
    let k = if whole {
        m.div_ceil(n) as f64
    } else {
        m as f64 / n as f64
    };
    k * along + (k - 1.0).max(0.0) * (spacing + TURN_M)
}

/// Whether the lanes run east–west over a `w` × `h` box: the way with the
/// shorter sweep a boat ([`share_m`]) — along the longer side, the fewer
/// turns, unless the boats outnumber the lanes that way — among the ways
/// that give at least `needed` lanes (`central` wants two a boat, else it
/// leaves lanes for cells). A tie (a square): north–south.
fn runs_east(w: f64, h: f64, spacing: f64, vessels: usize, needed: usize, whole: bool) -> bool {
    let lanes = |across: f64| ((across / spacing).ceil() as usize).max(1);
    let (ns_ok, ew_ok) = (lanes(w) >= needed, lanes(h) >= needed);
    if ns_ok != ew_ok {
        return ew_ok;
    }
    let min = if whole { vessels } else { 1 };
    share_m(h, w, spacing, vessels, min, whole) < share_m(w, h, spacing, vessels, min, whole)
}

/// `central`'s lane direction (two lanes a boat wanted, work shared).
pub fn lanes_run_east(w: f64, h: f64, spacing: f64, vessels: usize) -> bool {
    runs_east(w, h, spacing, vessels, 2 * vessels, false)
}

/// The lawnmower's lane direction (a lane a boat at least, whole lanes).
pub fn mower_runs_east(w: f64, h: f64, spacing: f64, vessels: usize) -> bool {
    runs_east(w, h, spacing, vessels, 0, true)
}

/// The lanes and the allocation state.
#[derive(Clone, Debug)]
pub struct Central {
    /// Lane coordinate (across the lanes) of each lane's centre line.
    pub xs: Vec<f64>,
    /// The lanes run east–west (lane coordinates are world (y, x)).
    pub east: bool,
    /// The lane of each grid column across the lanes (ix, or iy when east).
    lane_of_ix: Vec<usize>,
    /// Rows along the lanes (ny, or nx when east), and where they start.
    ny: usize,
    y0: f64,
    /// The grid's ny, to split a cell index.
    grid_ny: usize,
    cell: f64,
    activation: Vec<f32>,
    /// Uncovered active cells per lane point (lane·ny + row), this tick.
    todo: Vec<u32>,
    runs: Vec<Option<Run>>,
    /// Each boat's strip of lanes [a, b).
    strips: Vec<(usize, usize)>,
    present: Vec<bool>,
    last_plan: f64,
}

impl Central {
    pub fn new(area: &Area, d_s: f64, vessels: usize) -> Self {
        let g = area.geom;
        let [wx0, wy0, wx1, wy1] = area.final_outline();
        let spacing = 2.0 * d_s * LANE_FACTOR;
        let east = lanes_run_east(wx1 - wx0, wy1 - wy0, spacing, vessels);
        let (x0, x1, y0) = if east {
            (wy0, wy1, wx0)
        } else {
            (wx0, wx1, wy0)
        };
        let width = x1 - x0;
        let m = ((width / spacing).ceil() as usize).max(1);
        let w = width / m as f64;
        let xs = (0..m).map(|k| x0 + (k as f64 + 0.5) * w).collect();
        let (across, rows) = if east { (g.ny, g.nx) } else { (g.nx, g.ny) };
        let centre = |k: usize| if east { g.cy(k) } else { g.cx(k) };
        let lane_of_ix = (0..across)
            .map(|k| (((centre(k) - x0) / w).floor() as usize).min(m - 1))
            .collect();
        Central {
            xs,
            east,
            lane_of_ix,
            ny: rows,
            y0,
            grid_ny: g.ny,
            cell: g.cell,
            activation: area.activation_times(),
            todo: vec![0; m * rows],
            runs: vec![None; vessels],
            strips: vec![(0, m); vessels],
            present: vec![false; vessels],
            last_plan: f64::NEG_INFINITY,
        }
    }

    /// A world point in lane coordinates, and back (a swap is its own
    /// inverse).
    pub fn to_lane(&self, p: Vec2) -> Vec2 {
        if self.east { Vec2::new(p.y, p.x) } else { p }
    }

    /// A world heading in lane coordinates (math angle), and back.
    fn heading_to_lane(&self, h: f64) -> f64 {
        if self.east {
            wrap_angle(std::f64::consts::FRAC_PI_2 - h)
        } else {
            h
        }
    }

    /// A cell's (column across the lanes, row along them).
    fn lane_cell(&self, idx: usize) -> (usize, usize) {
        let (ix, iy) = (idx / self.grid_ny, idx % self.grid_ny);
        if self.east { (iy, ix) } else { (ix, iy) }
    }

    fn row_of(&self, y: f64) -> usize {
        (((y - self.y0) / self.cell).floor().max(0.0) as usize).min(self.ny - 1)
    }

    fn row_y(&self, iy: usize) -> f64 {
        self.y0 + (iy as f64 + 0.5) * self.cell
    }

    fn is_todo(&self, lane: usize, iy: usize) -> bool {
        self.todo[lane * self.ny + iy] > 0
    }

    pub fn strip(&self, i: usize) -> (usize, usize) {
        self.strips[i]
    }

    pub fn run(&self, i: usize) -> Option<Run> {
        self.runs[i]
    }

    /// Recounts the todo points from the union map.
    fn recount(&mut self, area: &Area, union: &Bitset) {
        let g = area.geom;
        self.todo.iter_mut().for_each(|c| *c = 0);
        let act = area.active().words();
        let cov = union.words();
        for (wi, (&a, &c)) in act.iter().zip(cov).enumerate() {
            let mut bits = a & !c;
            while bits != 0 {
                let idx = wi * 64 + bits.trailing_zeros() as usize;
                bits &= bits - 1;
                if idx >= g.cells() {
                    break;
                }
                let (ix, iy) = self.lane_cell(idx);
                self.todo[self.lane_of_ix[ix] * self.ny + iy] += 1;
            }
        }
    }

    /// Contiguous strips of about equal remaining work (unseen cells of the
    /// final area per lane), one per present boat in east–west order.
    fn partition(&mut self, positions: &[Option<Vec2>], union: &Bitset) {
        let mut order: Vec<(f64, usize)> = positions
            .iter()
            .enumerate()
            .filter_map(|(i, p)| p.map(|p| (p.x, i)))
            .collect();
        order.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        let k = order.len();
        if k == 0 {
            return;
        }
        let m = self.xs.len();
        let mut work = vec![0u64; m];
        for (idx, t) in self.activation.iter().enumerate() {
            if t.is_finite() && !union.get(idx) {
                work[self.lane_of_ix[self.lane_cell(idx).0]] += 1;
            }
        }
        // every lane weighs at least one cell, so strips stay defined
        let mut cum = vec![0u64; m + 1];
        for l in 0..m {
            cum[l + 1] = cum[l] + work[l].max(1);
        }
        let total = cum[m];
        for (r, &(_, i)) in order.iter().enumerate() {
            // lanes whose midpoint of work falls in this boat's share
            let lo = total * r as u64 / k as u64;
            let hi = total * (r as u64 + 1) / k as u64;
            let mut a = (0..m)
                .find(|&l| cum[l] + cum[l + 1] > 2 * lo)
                .unwrap_or(m - 1);
            let mut b = (0..m)
                .rfind(|&l| cum[l] + cum[l + 1] <= 2 * hi)
                .map_or(a + 1, |l| l + 1);
            if b <= a {
                // more boats than lanes: share the lane under the middle of the share
                let mid = (lo + hi) / 2;
                a = (0..m).find(|&l| cum[l + 1] > mid).unwrap_or(m - 1);
                b = a + 1;
            }
            self.strips[i] = (a, b);
        }
    }

    /// The todo rows of a lane as runs [a, b] (inclusive), gaps bridged.
    fn lane_runs(&self, lane: usize, out: &mut Vec<(usize, usize)>) {
        out.clear();
        let gap = (GAP / self.cell).round() as usize;
        let mut cur: Option<(usize, usize)> = None;
        for iy in 0..self.ny {
            if !self.is_todo(lane, iy) {
                continue;
            }
            cur = match cur {
                Some((a, b)) if iy <= b + gap + 1 => Some((a, iy)),
                Some(r) => {
                    out.push(r);
                    Some((iy, iy))
                }
                None => Some((iy, iy)),
            };
        }
        out.extend(cur);
    }

    /// The last todo row ahead of `from` on `lane` in `dir`, gaps bridged.
    fn run_end(&self, lane: usize, from: usize, dir: i32) -> Option<usize> {
        let gap = (GAP / self.cell).round() as i64;
        let mut iy = from as i64;
        let mut last = None;
        let mut since = 0;
        while iy >= 0 && (iy as usize) < self.ny {
            if self.is_todo(lane, iy as usize) {
                last = Some(iy as usize);
                since = 0;
            } else {
                since += 1;
                if since > gap && last.is_some() {
                    break;
                }
                if since > gap * 4 && last.is_none() {
                    break;
                }
            }
            iy += dir as i64;
        }
        last
    }

    /// One tick of allocation; returns each present boat's task.
    // Long on purpose: the allocation's numbered steps share the lane counts and runs of one tick; the tests and the standard suite pin its results.
    pub fn plan(
        &mut self,
        t: f64,
        area: &Area,
        union: &Bitset,
        obs: &[Option<(Vec2, f64)>],
        out: &mut Vec<Task>,
    ) {
        self.recount(area, union);
        let obs: Vec<Option<(Vec2, f64)>> = obs
            .iter()
            .map(|o| o.map(|(p, h)| (self.to_lane(p), self.heading_to_lane(h))))
            .collect();
        let obs = &obs[..];
        let positions: Vec<Option<Vec2>> = obs.iter().map(|o| o.map(|o| o.0)).collect();
        let present: Vec<bool> = obs.iter().map(|o| o.is_some()).collect();
        let growing = !area.is_final();
        if present != self.present || (growing && t - self.last_plan >= REPLAN_S) {
            self.partition(&positions, union);
            self.present = present;
            self.last_plan = t;
        }
        // continue the runs that still have work ahead
        for (i, o) in obs.iter().enumerate() {
            let Some((p, _)) = *o else {
                self.runs[i] = None;
                continue;
            };
            if let Some(r) = self.runs[i] {
                let row = self.row_of(p.y);
                // progress: the boat's row, but never before the entry
                let from = if (row as i64 - r.entry as i64) * r.dir as i64 >= 0 {
                    row
                } else {
                    r.entry
                };
                let back = (from as i64 - r.dir as i64).clamp(0, self.ny as i64 - 1) as usize;
                // past the run's end (or out of the area): the run is over,
                // whatever arrived behind the boat is a new run
                let rp = (p.y - self.y0) / self.cell;
                let past = (rp - r.end as f64) * r.dir as f64 > PASSED / self.cell;
                match self.run_end(r.lane, back, r.dir) {
                    Some(end) if !past && (end as i64 - back as i64) * r.dir as i64 >= 0 => {
                        self.runs[i] = Some(Run { end, ..r });
                    }
                    _ => self.runs[i] = None,
                }
            }
        }
        // free boats choose, in index order, seeing the claims made so far;
        // the lanes' runs are found once a tick, when a boat needs them
        let mut lane_runs: Vec<Vec<(usize, usize)>> = Vec::new();
        for (i, o) in obs.iter().enumerate() {
            let Some((p, psi)) = *o else { continue };
            if self.runs[i].is_some() {
                continue;
            }
            if lane_runs.is_empty() {
                lane_runs = (0..self.xs.len())
                    .map(|lane| {
                        let mut r = Vec::new();
                        self.lane_runs(lane, &mut r);
                        r
                    })
                    .collect();
            }
            let (sa, sb) = self.strips[i];
            let mut best: Option<(f64, Run)> = None;
            let min_rows = if growing {
                (MIN_RUN / self.cell) as usize
            } else {
                0
            };
            for (lane, runs) in lane_runs.iter().enumerate() {
                for &(a, b) in runs {
                    if b - a < min_rows {
                        continue;
                    }
                    for (entry, dir, end) in [(a, 1, b), (b, -1, a)] {
                        if !self.entry_free(i, p, lane, entry, dir) {
                            continue;
                        }
                        let e = Vec2::new(self.xs[lane], self.row_y(entry));
                        let lead = e - Vec2::new(0.0, dir as f64 * 2.0);
                        let d = lead - p;
                        let beta = d.y.atan2(d.x);
                        let lane_psi = if dir > 0 {
                            std::f64::consts::FRAC_PI_2
                        } else {
                            -std::f64::consts::FRAC_PI_2
                        };
                        let mut j = d.norm()
                            + K_TURN
                                * (wrap_angle(beta - psi).abs()
                                    + wrap_angle(lane_psi - beta).abs());
                        if lane < sa || lane >= sb {
                            j += STRIP_PEN;
                        }
                        if best.is_none_or(|bst| j < bst.0) {
                            best = Some((
                                j,
                                Run {
                                    lane,
                                    dir,
                                    entry,
                                    end,
                                },
                            ));
                        }
                    }
                }
            }
            self.runs[i] = best.map(|b| b.1);
        }
        out.clear();
        for (i, o) in obs.iter().enumerate() {
            let task = match (*o, self.runs[i]) {
                (None, _) => Task::Hold,
                (Some(_), Some(r)) => Task::Sweep(r),
                (Some((p, _)), None) => match self.waiting_point(i, p, t) {
                    Some(w) => Task::Wait(self.to_lane(w)),
                    None => Task::Hold,
                },
            };
            out.push(task);
        }
    }

    /// Whether boat `i` may enter `lane` at `entry` going `dir`: not inside
    /// the rest of another boat's run on that lane, unless it is that run's
    /// far end, approached head-on, with enough work left to split.
    fn entry_free(&self, i: usize, p: Vec2, lane: usize, entry: usize, dir: i32) -> bool {
        for (j, r) in self.runs.iter().enumerate() {
            let Some(r) = r else { continue };
            if j == i || r.lane != lane {
                continue;
            }
            let (lo, hi) = if r.dir > 0 {
                (r.entry.min(r.end), r.end)
            } else {
                (r.end, r.entry.max(r.end))
            };
            if entry < lo || entry > hi {
                continue;
            }
            let far_end = entry == r.end && dir == -r.dir;
            let left = (r.end as f64 - r.entry as f64).abs() * self.cell;
            let e = Vec2::new(self.xs[lane], self.row_y(entry));
            if !(far_end && (e - p).norm() + SPLIT < left) {
                return false;
            }
        }
        true
    }

    /// Where a boat with nothing todo waits: the nearest final-area cell
    /// of its strip (else anywhere) that is not active yet.
    fn waiting_point(&self, i: usize, p: Vec2, t: f64) -> Option<Vec2> {
        let (sa, sb) = self.strips[i];
        let mut best: Option<(f64, Vec2)> = None;
        let mut any: Option<(f64, Vec2)> = None;
        for (idx, &ta) in self.activation.iter().enumerate() {
            if !(ta.is_finite() && (ta as f64) > t) {
                continue;
            }
            let (ix, iy) = self.lane_cell(idx);
            let lane = self.lane_of_ix[ix];
            let x = Vec2::new(self.xs[lane], self.row_y(iy));
            let d = (x - p).norm() + (ta as f64 - t).max(0.0);
            if any.is_none_or(|b| d < b.0) {
                any = Some((d, x));
            }
            if lane >= sa && lane < sb && best.is_none_or(|b| d < b.0) {
                best = Some((d, x));
            }
        }
        best.or(any).map(|b| b.1)
    }

    /// The line-of-sight heading of a sweep from world position `p`, and
    /// its aim (world).
    pub fn sweep_heading(&self, r: &Run, p: Vec2) -> (f64, Vec2) {
        let p = self.to_lane(p);
        let x = self.xs[r.lane];
        let ye = self.row_y(r.entry);
        let yend = self.row_y(r.end) + r.dir as f64 * LOOK_AHEAD;
        let y = if r.dir > 0 {
            (p.y.max(ye - 2.0) + LOOK_AHEAD).min(yend)
        } else {
            (p.y.min(ye + 2.0) - LOOK_AHEAD).max(yend)
        };
        let aim = Vec2::new(x, y);
        let d = aim - p;
        (self.heading_to_lane(d.y.atan2(d.x)), self.to_lane(aim))
    }
}

#[cfg(test)]
#[path = "central_tests.rs"]
mod tests;
