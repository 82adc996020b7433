//! The safety filter's tests.

use super::*;
use std::f64::consts::{FRAC_PI_2, PI};

fn sp() -> SafetyParams {
    SafetyParams {
        safe_distance: 3.0,
        margin: 1.5,
        horizon: 4.0,
        stop_turns: true,
        opening: false,
    }
}

/// A fresh boat at (x, y) on `heading` at `speed`, without a radius.
fn track(x: f64, y: f64, heading: f64, speed: f64) -> Track {
    Track {
        p: Vec2::new(x, y),
        heading,
        speed,
        yaw_rate: 0.0,
        decel: 0.0,
        radius: 0.0,
        stale: false,
    }
}

#[test]
fn a_clear_command_passes_unchanged() {
    let p = VesselParams::default();
    let me = own_state(&p, Vec2::new(0.0, 0.0), 0.0, 2.0, 0.0);
    let far = track(0.0, 30.0, 0.0, 2.0);
    let f = filter(&p, &sp(), &me, (0.0, 2.0), &[far]);
    assert!(!f.changed);
    assert_eq!((f.heading, f.speed), (0.0, 2.0));
}

#[test]
fn head_on_turns_to_starboard() {
    let p = VesselParams::default();
    // heading east at 2 m/s, another boat 10 m ahead heading west
    let me = own_state(&p, Vec2::new(0.0, 0.0), 0.0, 2.0, 0.0);
    let other = track(10.0, 0.0, std::f64::consts::PI, 2.0);
    let f = filter(&p, &sp(), &me, (0.0, 2.0), &[other]);
    assert!(f.changed);
    assert!(
        f.heading < 0.0,
        "starboard (clockwise) turn, got {}",
        f.heading
    );
    assert!(f.speed > 0.0, "turning, not stopping");
}

#[test]
fn a_stale_obstacle_grows() {
    let p = VesselParams::default();
    let me = own_state(&p, Vec2::new(0.0, 0.0), 0.0, 2.0, 0.0);
    let mut obstacle = Track {
        stale: true,
        ..track(14.0, 0.0, 0.0, 0.0)
    };
    // 14 m ahead, 4 s at 2 m/s: 6 m left, enough when fresh
    assert!(!filter(&p, &sp(), &me, (0.0, 2.0), &[obstacle]).changed);
    obstacle.radius = 4.0;
    assert!(filter(&p, &sp(), &me, (0.0, 2.0), &[obstacle]).changed);
}

/// Boats driven straight at goals through the filter, as the planner
/// does it (every boat filtered against the others' observed motion,
/// synchronously). Returns (closest approach, whether each arrived, each
/// boat's first filtered heading change).
fn encounter(
    starts: &[(f64, f64, f64, f64)],
    goals: &[(f64, f64)],
    secs: f64,
) -> (f64, Vec<bool>, Vec<Option<f64>>) {
    let p = VesselParams::default();
    let mut boats: Vec<Vessel> = starts
        .iter()
        .map(|&(x, y, h, u)| Vessel::new(p, x, y, u * h.cos(), u * h.sin()))
        .collect();
    let speed: Vec<f64> = starts.iter().map(|s| s.3).collect();
    let mut arrived = vec![false; boats.len()];
    let mut first = vec![None; boats.len()];
    let mut closest = f64::INFINITY;
    for _ in 0..(secs / p.control_dt) as usize {
        let states: Vec<VesselState> = boats.iter().map(|b| b.state).collect();
        let mut cmds = Vec::new();
        for (i, s) in states.iter().enumerate() {
            let here = Vec2::new(s.x, s.y);
            let g = Vec2::new(goals[i].0, goals[i].1);
            let d = g - here;
            if d.norm() < 2.0 {
                arrived[i] = true;
            }
            let nominal = (d.y.atan2(d.x), if arrived[i] { 0.0 } else { speed[i] });
            let others: Vec<Track> = states
                .iter()
                .enumerate()
                .filter(|(j, _)| *j != i)
                .map(|(_, o)| Track {
                    p: Vec2::new(o.x, o.y),
                    heading: o.heading,
                    speed: o.speed,
                    yaw_rate: o.yaw_rate,
                    decel: 0.0,
                    radius: 0.0,
                    stale: false,
                })
                .collect();
            let me = own_state(&p, here, s.heading, s.speed, s.yaw_rate);
            let f = filter(&p, &sp(), &me, nominal, &others);
            if f.changed && first[i].is_none() {
                first[i] = Some(wrap_angle(f.heading - nominal.0));
            }
            cmds.push((f.heading, f.speed));
        }
        for (b, c) in boats.iter_mut().zip(cmds) {
            b.step(c.0, c.1);
        }
        for i in 0..boats.len() {
            for j in i + 1..boats.len() {
                let (a, b) = (boats[i].state, boats[j].state);
                closest = closest.min((a.x - b.x).hypot(a.y - b.y));
            }
        }
    }
    (closest, arrived, first)
}

#[test]
fn head_on_with_swapped_targets_both_turn_starboard_and_arrive() {
    let (closest, arrived, first) = encounter(
        &[(-15.0, 0.0, 0.0, 2.0), (15.0, 0.0, PI, 2.0)],
        &[(15.0, 0.0), (-15.0, 0.0)],
        60.0,
    );
    assert!(closest >= 3.0, "closest {closest:.2} m");
    assert_eq!(arrived, vec![true, true], "no deadlock");
    for f in first {
        assert!(f.unwrap() < 0.0, "starboard first, got {f:?}");
    }
}

#[test]
fn crossing_at_right_angles() {
    let (closest, arrived, _) = encounter(
        &[(-15.0, 0.0, 0.0, 2.0), (0.0, -15.0, FRAC_PI_2, 2.0)],
        &[(15.0, 0.0), (0.0, 15.0)],
        60.0,
    );
    assert!(closest >= 3.0, "closest {closest:.2} m");
    assert_eq!(arrived, vec![true, true]);
}

#[test]
fn overtaking_a_slower_boat() {
    let (closest, arrived, first) = encounter(
        &[(-12.0, 0.0, 0.0, 2.0), (0.0, 0.0, 0.0, 1.0)],
        &[(45.0, 0.0), (30.0, 0.0)],
        80.0,
    );
    assert!(closest >= 3.0, "closest {closest:.2} m");
    assert_eq!(arrived, vec![true, true]);
    assert!(first[0].is_some(), "the faster boat had to give way");
}

#[test]
fn three_boats_squeezed_into_a_corner() {
    let (closest, arrived, _) = encounter(
        &[
            (18.0, 14.0, -2.4, 2.0),
            (14.0, 18.0, -2.2, 2.0),
            (20.0, 20.0, -2.36, 2.0),
        ],
        // goals about 6.5 m apart: room for safe_distance + margin
        &[(1.0, 8.0), (8.0, 1.0), (1.5, 1.5)],
        90.0,
    );
    assert!(closest >= 3.0, "closest {closest:.2} m");
    assert_eq!(arrived, vec![true, true, true], "no deadlock");
}

/// A boat with a rudder and no reverse turns on one circle whatever its
/// speed, so one stopped facing the shore nearer than that can never turn
/// away; an autopilot stops straight on. Live, boats crept up to an aim by
/// the shore, stopped facing it and sat there for the rest of the mission
/// (the 44 m square of `tests/server.rs` stalled at 97 %). A command now
/// passes only if a stop after it ends with room to turn away.
#[test]
fn a_boat_held_off_the_shore_can_still_turn_away_from_it() {
    let p = VesselParams::default();
    let sp = SafetyParams {
        stop_turns: false,
        ..sp()
    };
    // the shore runs east–west at y = 30
    let distance = |q: Vec2| 30.0 - q.y;
    let mut v = Vessel::at(p, own_state(&p, Vec2::new(0.0, 22.0), FRAC_PI_2, 1.0, 0.0));
    let mut nearest = f64::INFINITY;
    for k in 0..600 {
        // 20 s steering at a cell by the shore, then 40 s at one behind
        let aim = if k < 200 {
            Vec2::new(0.0, 29.0)
        } else {
            Vec2::new(0.0, 10.0)
        };
        let to = aim - Vec2::new(v.state.x, v.state.y);
        let shore = Shore {
            distance: &distance,
            keep: 0.5,
            reach: to.norm() + 1.0 + p.u_max / p.max_yaw_rate() * PI,
            drift: Vec2::zeros(),
        };
        let f = filter_near_shore(
            &p,
            &sp,
            &v.state,
            (to.y.atan2(to.x), 1.0),
            &[],
            Some(&shore),
            Gates::NONE,
        );
        v.step(f.heading, f.speed);
        nearest = nearest.min(distance(Vec2::new(v.state.x, v.state.y)));
    }
    assert!(nearest >= 0.15, "{nearest:.2} m from the shore");
    assert!(
        v.state.y < 20.0,
        "still at y = {:.2}, heading {:.0}°, speed {:.2}",
        v.state.y,
        v.state.heading.to_degrees(),
        v.state.speed
    );
}

#[test]
fn predictions_carried_by_rotation_follow_the_heading_step_by_step() {
    let t = Track {
        p: Vec2::new(3.0, -2.0),
        heading: 3.0,
        speed: 1.7,
        yaw_rate: 0.9,
        decel: 0.0,
        radius: 0.0,
        stale: false,
    };
    let (dt, steps) = (0.1, 300);
    let (mut a, mut b) = (Vec::new(), Vec::new());
    predict(&t, dt, steps, &mut a);
    predict_stopping(&t, dt, steps, &mut b);
    let (mut p, mut h) = (t.p, t.heading);
    let (mut q, mut g) = (t.p, t.heading);
    for k in 0..steps {
        h += t.yaw_rate * dt;
        p += Vec2::new(h.cos(), h.sin()) * t.speed * dt;
        assert!((a[k] - p).norm() < 1e-9, "step {k}: {:?} {p:?}", a[k]);
        let u = t.speed * (1.0 - (k + 1) as f64 * dt / STOP_S).max(0.0);
        g += t.yaw_rate * dt * (u / t.speed);
        q += Vec2::new(g.cos(), g.sin()) * u * dt;
        assert!((b[k] - q).norm() < 1e-9, "step {k}: {:?} {q:?}", b[k]);
    }
}

/// The state a boat has after a few commands, observed as the planner
/// observes it (position, heading, speed) with the yaw rate a heading
/// difference gives, then completed from the last tick's state and command:
/// rudder, throttle and yaw rate as the boat has them. The steady-state
/// guess has a boat told to stop while speeding up at the throttle of its
/// speed, not the full throttle it still has.
#[test]
fn the_actuators_follow_from_the_last_command() {
    let p = VesselParams::default();
    let mut v = Vessel::new(p, 0.0, 0.0, 0.3, 0.0);
    let cmds = [(0.0, 2.0), (1.0, 2.0), (1.5, 0.0), (-2.0, 1.0), (0.5, 0.0)];
    let mut est = v.state;
    let mut last = None;
    let mut t = 0.0;
    for (k, &cmd) in cmds.iter().cycle().take(60).enumerate() {
        let before = v.state.heading;
        if k > 0 {
            let observed = own_state(
                &p,
                Vec2::new(v.state.x, v.state.y),
                v.state.heading,
                v.state.speed,
                wrap_angle(v.state.heading - before) / p.control_dt,
            );
            est = with_actuators(&p, observed, last, t);
            assert!((est.throttle - v.state.throttle).abs() < 1e-9, "tick {k}");
            assert!((est.rudder - v.state.rudder).abs() < 1e-9, "tick {k}");
            assert!((est.yaw_rate - v.state.yaw_rate).abs() < 1e-6, "tick {k}");
        }
        last = Some((t, est, cmd));
        v.step(cmd.0, cmd.1);
        t += p.control_dt;
    }
}

/// The fleet's stops decide where the predictions would let a boat on: no
/// other boat's motion is predicted here (no tracks at all), but another's
/// stop ends 6 m dead ahead; full speed on would leave this boat a stop
/// that runs within 3 m of it, so the command is changed to one whose stop
/// keeps clear.
#[test]
fn a_command_whose_stop_meets_another_boats_stop_is_changed() {
    let p = VesselParams::default();
    let me = own_state(&p, Vec2::new(0.0, 0.0), 0.0, 2.0, 0.0);
    let theirs = [Vec2::new(6.0, 0.0)];
    let gate = [Gate {
        path: &theirs,
        req: 3.05,
    }];
    let memo = StopMemo::default();
    let gates = Gates {
        of: &gate,
        memo: Some(&memo),
    };
    let f = filter_near_shore(&p, &sp(), &me, (0.0, 2.0), &[], None, gates);
    assert!(f.changed);
    let fresh = Gates {
        memo: None,
        ..gates
    };
    assert!(
        fresh.margin(&p, &me, (f.heading, f.speed)) >= 0.0 || f.speed == 0.0,
        "{f:?}"
    );
    // the memo holds the chosen command's stop, as rolled out afresh
    let kept = memo.take((f.heading, f.speed)).expect("rolled out");
    assert_eq!(
        kept.path,
        stop_after(&p, &me, Some((f.heading, f.speed))).path
    );
    // without the gate the same command passes
    assert!(!filter(&p, &sp(), &me, (0.0, 2.0), &[]).changed);
}

/// A boat stopped 1.6 m off a shore at 45° to it, its target 3.7 m behind
/// it (central, the 44 m harbour, seed 35): a quarter-speed turn away from
/// the shore keeps it, and a stop must not win over that turn for being
/// cheaper — it sat there for good.
#[test]
fn a_boat_stopped_at_a_shore_turns_out_to_a_target_behind_it() {
    let p = VesselParams::default();
    let sp = SafetyParams {
        horizon: 6.0,
        stop_turns: false,
        ..sp()
    };
    // the west shore of a square at x = -22
    let distance = |q: Vec2| (q.x + 22.0).min(22.0 - q.y).min(22.0 + q.y).min(22.0 - q.x);
    let aim = Vec2::new(-18.8, 4.4);
    let mut v = Vessel::at(
        p,
        own_state(&p, Vec2::new(-20.4, 7.45), 135f64.to_radians(), 0.0, 0.0),
    );
    let (mut nearest, mut closest_aim) = (f64::INFINITY, f64::INFINITY);
    for _ in 0..300 {
        let here = Vec2::new(v.state.x, v.state.y);
        let to = aim - here;
        let shore = Shore {
            distance: &distance,
            keep: 0.5,
            reach: to.norm() + 1.0 + p.u_max / p.max_yaw_rate() * PI,
            drift: Vec2::zeros(),
        };
        let nominal = (to.y.atan2(to.x), to.norm().min(2.0));
        let f = filter_near_shore(&p, &sp, &v.state, nominal, &[], Some(&shore), Gates::NONE);
        v.step(f.heading, f.speed);
        nearest = nearest.min(distance(Vec2::new(v.state.x, v.state.y)));
        closest_aim = closest_aim.min(to.norm());
    }
    assert!(nearest >= 0.15, "{nearest:.2} m from the shore");
    assert!(
        closest_aim < 1.0,
        "came no nearer its target than {closest_aim:.2} m"
    );
}

/// Issue 31: the filter rolled the hull out through still water while a
/// current carried it; a boat sailing along a shore with the current
/// setting onto it crept in a few centimetres a tick ("no nearer than
/// now" held for every rollout) to the floor. With the drift in its
/// rollouts the shore's keep holds.
#[test]
fn a_current_setting_onto_the_shore_is_in_the_rollouts() {
    let nearest = |drift: Vec2| {
        let p = VesselParams::default();
        // the shore runs east–west at y = 30; the current sets north
        let distance = |q: Vec2| 30.0 - q.y;
        let current = Vec2::new(0.0, 0.3);
        let mut v = Vessel::at(p, own_state(&p, Vec2::new(0.0, 27.0), 0.0, 2.0, 0.0));
        let mut nearest = f64::INFINITY;
        for _ in 0..400 {
            let shore = Shore {
                distance: &distance,
                keep: 0.5,
                reach: 20.0,
                drift,
            };
            // the method steers due east, along the shore
            let f = filter_near_shore(
                &p,
                &sp(),
                &v.state,
                (0.0, 2.0),
                &[],
                Some(&shore),
                Gates::NONE,
            );
            v.step(f.heading, f.speed);
            v.state.x += current.x * p.control_dt;
            v.state.y += current.y * p.control_dt;
            nearest = nearest.min(distance(Vec2::new(v.state.x, v.state.y)));
        }
        nearest
    };
    let blind = nearest(Vec2::zeros());
    let seen = nearest(Vec2::new(0.0, 0.3));
    eprintln!("nearest: {seen:.2} m with the drift, {blind:.2} m without");
    assert!(
        seen >= 0.4,
        "with the drift: {seen:.2} m (without: {blind:.2} m)"
    );
    assert!(blind < 0.4, "without the drift: {blind:.2} m");
}
