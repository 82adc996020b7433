//! The safety filter over the whole fleet, every tick (BEYOND.md §S): each
//! boat's command against the others' predicted motion, the fleet's stops
//! (see `safety_gate.rs`) and the shore.

use super::{
    FILTER_NEAREST, Guidance, MapEngine, Observation, Planner, SHORE_HOLD_S, SHORE_KEEP,
    TRAPPED_KEEP, TRAPPED_S, Vec2, field, grid::WaterMap, methods, safety,
};
use crate::vessel::VesselState;

/// Kept beyond `safe_distance` between the fleet's stops: the planner's
/// estimate of a boat's yaw rate is a difference over the last tick, m.
const GATE_GUARD_M: f64 = 0.05;

/// How far along its rollout the shore matters for a boat at `o` steering
/// at `aim`: the way there — straight, plus the turn to face it (an aim
/// behind the boat takes a half circle of the turning radius first, which
/// may swing it through land however near the aim is) — and a metre.
pub(super) fn reach_to(params: &crate::vessel::VesselParams, o: &Observation, aim: Vec2) -> f64 {
    let d = aim - o.position;
    let turn = field::wrap_angle(d.y.atan2(d.x) - o.heading_rad).abs();
    d.norm() + 1.0 + params.u_max / params.max_yaw_rate() * turn
}

/// What the shore filter of one boat needs besides its slot.
struct ShoreCx<'a> {
    w: &'a WaterMap,
    params: &'a crate::vessel::VesselParams,
    sp: &'a safety::SafetyParams,
    me: &'a crate::vessel::VesselState,
    others: &'a [safety::Track],
    gate: safety::Gates<'a>,
    shore_k: f64,
    /// The water's drift, m/s (`planner/drift.rs`).
    drift: Vec2,
}

impl ShoreCx<'_> {
    /// The safety filter with the shore as an obstacle; a boat the shore
    /// has held stopped for a while (at its aim facing the shore, in a
    /// corner: it has no reverse) may turn out using the margin band.
    fn filter(
        &self,
        slot: &mut methods::Slot,
        t: f64,
        o: &Observation,
        nominal: (f64, f64),
        aim: Vec2,
    ) -> safety::Filtered {
        let w = self.w;
        let distance = |p: Vec2| w.shore_distance(p);
        // (a boat with the right of way keeps only the hard requirement)
        let trapped =
            slot.live.has_way() || slot.ashore_stop_since.is_some_and(|s| t - s >= TRAPPED_S);
        // the keep is for the true position: the boat's reported error
        // widens it (live, a boat with a 1 m receiver sailed 2 m ashore)
        let unsure = self.shore_k * o.accuracy_m;
        let shore = safety::Shore {
            distance: &distance,
            keep: unsure
                + if trapped {
                    TRAPPED_KEEP
                } else {
                    SHORE_KEEP.min(w.margin())
                },
            reach: reach_to(self.params, o, aim),
            drift: self.drift,
        };
        let run = |cmd| {
            safety::filter_near_shore(
                self.params,
                self.sp,
                self.me,
                cmd,
                self.others,
                Some(&shore),
                self.gate,
            )
        };
        let mut f = run(nominal);
        // the last stop it chose, while that still keeps the shore and the
        // boats (holding its turns too was worse live: the autopilot's own
        // turn to a held heading swung boats ashore)
        let kept = slot
            .shore_hold
            .filter(|&(_, until)| f.changed && t < until && !trapped)
            .filter(|&(h, _)| !run((h, 0.0)).changed);
        match kept {
            Some((h, _)) => {
                f.heading = h;
                f.speed = 0.0;
            }
            None => {
                slot.shore_hold =
                    (f.changed && f.speed < 0.05).then_some((f.heading, t + SHORE_HOLD_S));
            }
        }
        let held = f.changed && f.speed < 0.05 && nominal.1 > 0.3;
        slot.ashore_stop_since = match (held, slot.ashore_stop_since) {
            (true, Some(s)) => Some(s),
            (true, None) => Some(t),
            (false, _) => None,
        };
        f
    }
}

/// What is near enough to have held a boat at `p`: the nearest other boat
/// within the filter's want and a turning circle's width (its index), and
/// the shore within its keep and that width (its distance, m).
fn held_by(
    params: &crate::vessel::VesselParams,
    sp: &safety::SafetyParams,
    p: Vec2,
    pos: &[Option<Vec2>],
    i: usize,
    water: Option<&WaterMap>,
) -> (Option<usize>, Option<f64>) {
    let turn = 2.0 * params.u_max / params.max_yaw_rate();
    let boat = pos
        .iter()
        .enumerate()
        .filter(|&(j, _)| j != i)
        .filter_map(|(j, q)| q.map(|q| (j, (q - p).norm())))
        .filter(|&(_, d)| d < sp.safe_distance + sp.margin + turn)
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .map(|(j, _)| j);
    let shore = water
        .map(|w| w.shore_distance(p))
        .filter(|&d| d < SHORE_KEEP + turn);
    (boat, shore)
}

impl<E: MapEngine> Planner<E> {
    /// The opening manoeuvre: while any two present boats (or their stops)
    /// are nearer than
    /// `safe_distance` (boats launched together), each boat that has one
    /// within `safe_distance` and the filter's margin (a boat just outside a
    /// close pair blocks its way out) steers away from those (the sum of their
    /// directions to it, weighted by nearness) at half speed instead of its
    /// method's guidance; the filter still vets it. A method's targets
    /// drive a bunched fleet through itself; the filter alone then holds
    /// close pairs stopped, facing each other (no reverse), for good.
    pub(super) fn open_up(&mut self, obs: &[Option<Observation>]) {
        let near = self.cfg.safe_distance + self.cfg.safety_margin;
        let mut closest = f64::INFINITY;
        for i in 0..obs.len() {
            let (Some(o), Some(g)) = (obs[i], self.out[i]) else {
                continue;
            };
            let mut away = Vec2::zeros();
            let mut inside = false;
            for (j, oj) in obs.iter().enumerate() {
                let Some(oj) = oj.filter(|_| j != i) else {
                    continue;
                };
                let d = o.position - oj.position;
                let r = d.norm();
                closest = closest.min(r);
                if r < near {
                    inside = true;
                    away += d / r.max(0.05).powi(2);
                }
            }
            if inside && away.norm() > 1e-9 {
                let heading = away.y.atan2(away.x);
                let speed = self.cfg.u_max / 2.0;
                self.out[i] = Some(Guidance {
                    velocity: [speed * heading.cos(), speed * heading.sin()],
                    heading_rad: heading,
                    speed_mps: speed,
                    ..g
                });
            }
        }
        self.apart = closest >= self.cfg.safe_distance;
    }

    /// The safety filter over every present vessel's guidance, against the
    /// others' observed motion (all from this tick: synchronous) when it is
    /// on, and against the shore of an area that has one.
    // Long on purpose: one pass over the fleet in decision order, each boat's stop replaced once it is decided; split, the stops and states would be passed around for nothing.
    pub(super) fn filter(&mut self, t: f64, obs: &[Option<Observation>]) {
        let params = self.cfg.vessel_params();
        let sp = safety::SafetyParams {
            safe_distance: self.cfg.safe_distance,
            margin: self.cfg.safety_margin,
            horizon: self.cfg.safety_horizon,
            stop_turns: self.stops_turn,
            opening: !self.opened,
        };
        let reach = 2.0 * self.cfg.u_max * self.cfg.safety_horizon
            + self.cfg.safe_distance
            + self.cfg.safety_margin;
        let stop_run = self.stop_run;
        let mut others = Vec::new();
        let n = self.slots.len();
        // the water's drift, from the boats this planner commands
        let out = &self.out;
        self.drift.update(t, obs, |i| out[i].is_some());
        let drifts: Vec<Vec2> = (0..n).map(|i| self.drift.of(i)).collect();
        // every present boat's state as the filter rolls it out, and its
        // stop begun now; replaced by its stop after its command once that
        // is decided
        let mes: Vec<Option<VesselState>> = (0..n)
            .map(|i| {
                let (o, _) = (obs[i]?, self.out[i]?);
                Some(safety::with_actuators(
                    &params,
                    safety::own_state(
                        &params,
                        o.position,
                        o.heading_rad,
                        // through the water (over ground without a drift)
                        (o.velocity - drifts[i]).norm(),
                        self.slots[i].yaw_rate,
                    ),
                    self.slots[i].last_command,
                    t,
                ))
            })
            .collect();
        // only boats with another whose stop could meet theirs need one
        let worst = obs
            .iter()
            .flatten()
            .map(|o| o.accuracy_m)
            .fold(0.0, f64::max);
        let pair_reach = 2.0 * stop_run
            + sp.safe_distance
            + GATE_GUARD_M
            + 0.1
            + self.cfg.separation_k * worst * std::f64::consts::SQRT_2;
        let needs: Vec<bool> = (0..n)
            .map(|i| {
                self.safety
                    && mes[i].is_some_and(|a| {
                        mes.iter().enumerate().any(|(j, b)| {
                            b.is_some_and(|b| j != i && (a.x - b.x).hypot(a.y - b.y) < pair_reach)
                        })
                    })
            })
            .collect();
        let mut stops: Vec<Vec<Vec2>> = vec![Vec::new(); n];
        for (i, me) in mes.iter().enumerate() {
            let last = self.slots[i].last_stop.take();
            if let (Some(me), true) = (me, needs[i]) {
                // the rest of last tick's stop, if the boat did what the
                // model said (rolled out afresh if not)
                if !last.is_some_and(|s| s.from_here(&params, me, &mut stops[i])) {
                    safety::contingency(&params, me, None, &mut stops[i]);
                }
            }
        }
        // who has the right of way this tick (way.rs)
        let pos: Vec<Option<Vec2>> = obs.iter().map(|o| o.map(|o| o.position)).collect();
        // (not while the fleet opens: pairs launched inside the separation
        // are kept no nearer than now, which only a stop keeps exactly)
        super::way::grant(&mut self.slots, &pos, t, reach, self.opened);
        let memo = safety::StopMemo::default();
        let now_stops = stops.clone();
        let mut gate_idx: Vec<(usize, f64)> = Vec::new();
        let mut stops_min = f64::INFINITY;
        for i in 0..n {
            let (Some(o), Some(g), Some(me)) = (obs[i], self.out[i], mes[i]) else {
                continue;
            };
            others.clear();
            gate_idx.clear();
            for (j, oj) in obs.iter().enumerate() {
                let Some(oj) = oj else { continue };
                if !self.safety || j == i {
                    continue;
                }
                let d = (oj.position - o.position).norm();
                // what the pair's position errors may hide of the distance
                let unsure = self.cfg.separation_k * o.accuracy_m.hypot(oj.accuracy_m);
                if d < reach + unsure {
                    others.push(safety::Track {
                        p: oj.position,
                        heading: oj.heading_rad,
                        speed: oj.velocity.norm(),
                        yaw_rate: mes[j].map_or(self.slots[j].yaw_rate, |m| m.yaw_rate),
                        decel: self.slots[j].decel,
                        radius: unsure,
                        stale: false,
                    });
                }
                // the fleet's stops near enough to meet this boat's
                if needs[i] && needs[j] && d < pair_reach {
                    let apart = safety::stops_apart(&now_stops[i], &now_stops[j]);
                    stops_min = stops_min.min(apart);
                    // (the pair's position errors widen what they keep;
                    // a pair already nearer keeps what it has)
                    let keep = sp.safe_distance + GATE_GUARD_M + unsure;
                    let req = if apart >= keep {
                        keep
                    } else if self.opened {
                        // no nearer than now (the model missed a little)
                        apart - 0.01
                    } else {
                        // nearer while the fleet opens (a start): no nearer
                        // than now but for what opening it may take
                        apart - sp.open_trade()
                    };
                    gate_idx.push((j, req));
                }
            }
            // the nearest few decide; a crowd of a hundred would cost a
            // hundred rollouts' checks per candidate for nothing
            if others.len() > FILTER_NEAREST {
                others.sort_by(|a, b| {
                    (a.p - o.position)
                        .norm_squared()
                        .total_cmp(&(b.p - o.position).norm_squared())
                });
                others.truncate(FILTER_NEAREST);
            }
            others.extend(
                self.obstacles
                    .iter()
                    .filter(|t| self.safety && (t.p - o.position).norm() < reach + t.radius),
            );
            let gate: Vec<safety::Gate<'_>> = gate_idx
                .iter()
                .map(|&(j, req)| safety::Gate {
                    path: &stops[j],
                    req,
                })
                .collect();
            memo.clear();
            let gate = safety::Gates {
                of: &gate,
                memo: Some(&memo),
            };
            let nominal = (g.heading_rad, g.speed_mps);
            let sp = if self.slots[i].live.has_way() {
                safety::SafetyParams {
                    margin: sp.margin.min(safety::HARD_GUARD),
                    ..sp
                }
            } else {
                sp
            };
            let f = match self.area.water_map() {
                Some(w) => ShoreCx {
                    w,
                    params: &params,
                    sp: &sp,
                    me: &me,
                    others: &others,
                    gate,
                    shore_k: self.cfg.shore_k,
                    drift: drifts[i],
                }
                .filter(&mut self.slots[i], t, &o, nominal, g.target.into()),
                None => safety::filter_near_shore(&params, &sp, &me, nominal, &others, None, gate),
            };
            // what the boat does with a stop that cannot turn it
            let heading = if f.speed < 0.05 && !sp.stop_turns {
                me.heading
            } else {
                f.heading
            };
            self.slots[i].last_command = Some((t, me, (heading, f.speed)));
            let held = f.changed && f.speed < 0.05 && nominal.1 > 0.3;
            let by = if held {
                held_by(&params, &sp, o.position, &pos, i, self.area.water_map())
            } else {
                (None, None)
            };
            self.slots[i].live.record_by(t, held, by);
            if needs[i] {
                let cmd = (heading, f.speed);
                let stop = memo
                    .take(cmd)
                    .unwrap_or_else(|| safety::stop_after(&params, &me, Some(cmd)));
                stops[i].clone_from(&stop.path);
                self.slots[i].last_stop = Some(stop);
            }
            if f.changed {
                self.slots[i].interventions += 1;
                let (sin, cos) = f.heading.sin_cos();
                self.out[i] = Some(Guidance {
                    velocity: [f.speed * cos, f.speed * sin],
                    heading_rad: f.heading,
                    speed_mps: f.speed,
                    ..g
                });
            }
        }
        // open once the boats stand apart and so do their stops (a pair
        // apart but closing at the start came to 2.67 m after it)
        if self.apart && stops_min >= sp.safe_distance {
            self.opened = true;
        }
    }
}
