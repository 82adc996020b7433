#![allow(deprecated)]

use super::*;

const GCS: (u8, u8) = (255, 190);

fn boat() -> Boat {
    Boat::new(BoatConfig::new(1, LatLon::new(22.5, 113.9)))
}

fn run(b: &mut Boat, secs: f64) {
    for _ in 0..(secs / b.cfg.vessel.control_dt).round() as usize {
        b.step();
    }
}

fn long(cmd: MavCmd, p1: f32, p2: f32) -> MavMessage {
    MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        command: cmd,
        param1: p1,
        param2: p2,
        target_system: 1,
        target_component: 1,
        ..Default::default()
    })
}

fn last_ack(b: &mut Boat) -> Option<MavResult> {
    b.drain().into_iter().rev().find_map(|m| match m {
        MavMessage::COMMAND_ACK(a) => Some(a.result),
        _ => None,
    })
}

fn guided_armed(b: &mut Boat) {
    run(b, 2.5);
    b.handle(
        GCS,
        &long(MavCmd::MAV_CMD_DO_SET_MODE, 1.0, rover::GUIDED as f32),
    );
    b.handle(GCS, &long(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 1.0, 0.0));
    assert!(b.armed && b.mode == rover::GUIDED);
    b.drain();
}

fn velocity(vn: f32, ve: f32, yaw: Option<f32>) -> MavMessage {
    let mask = if yaw.is_some() { 2535 } else { 3527 };
    MavMessage::SET_POSITION_TARGET_GLOBAL_INT(SET_POSITION_TARGET_GLOBAL_INT_DATA {
        target_system: 1,
        target_component: 1,
        coordinate_frame: MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        type_mask: PositionTargetTypemask::from_bits_truncate(mask),
        vx: vn,
        vy: ve,
        yaw: yaw.unwrap_or(0.0),
        ..Default::default()
    })
}

/// ArduRover: a velocity+yaw target (type_mask 2535) with a negative
/// north velocity is reverse thrust; without the yaw (3527) the boat
/// turns and goes that way.
#[test]
fn velocity_with_yaw_southwards_reverses() {
    let mut b = boat();
    b.vessel.state.heading = std::f64::consts::FRAC_PI_2; // facing north
    guided_armed(&mut b);
    let (_, y0) = b.local();
    for _ in 0..50 {
        b.handle(GCS, &velocity(-1.5, 0.0, Some(std::f32::consts::PI)));
        b.step();
    }
    let (_, y1) = b.local();
    assert!(b.reverse_mps > 1.0, "reversing");
    assert!(y1 < y0 - 3.0, "it went south, backwards: {y0} -> {y1}");
    // it points where the yaw says (south) but drives backwards: north of the hull's bow
    let mut c = boat();
    c.vessel.state.heading = std::f64::consts::FRAC_PI_2;
    guided_armed(&mut c);
    for _ in 0..200 {
        c.handle(GCS, &velocity(-1.5, 0.0, None));
        c.step();
    }
    let h = enu_to_compass(c.vessel.state.heading)
        .to_degrees()
        .rem_euclid(360.0);
    assert!((h - 180.0).abs() < 10.0, "turned to the south: {h}");
    assert_eq!(c.reverse_mps, 0.0);
    assert!(c.vessel.state.speed > 1.0, "forward, south");
}

/// ArduPilot's pre-arm checks fail for the first tens of seconds, several
/// at once, each reported; SYS_STATUS says the checks fail until then.
#[test]
fn prearm_checks_fail_with_several_reasons_until_the_estimator_settles() {
    let mut cfg = BoatConfig::new(1, LatLon::new(22.5, 113.9));
    cfg.prearm_s = 40.0;
    let mut b = Boat::new(cfg);
    run(&mut b, 5.0);
    b.drain();
    b.handle(GCS, &long(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 1.0, 0.0));
    let msgs = b.drain();
    let reasons: Vec<String> = msgs
        .iter()
        .filter_map(|m| match m {
            MavMessage::STATUSTEXT(t) => t.text.to_str().ok().map(str::to_string),
            _ => None,
        })
        .collect();
    assert!(reasons.len() >= 3, "{reasons:?}");
    assert!(
        reasons.iter().all(|r| r.starts_with("PreArm: ")),
        "{reasons:?}"
    );
    assert!(reasons.iter().any(|r| r.contains("Gyros inconsistent")));
    assert!(!b.armed);
    let health = |b: &mut Boat| match b.message(1) {
        Some(MavMessage::SYS_STATUS(s)) => s
            .onboard_control_sensors_health
            .contains(MavSysStatusSensor::MAV_SYS_STATUS_PREARM_CHECK),
        _ => panic!("no SYS_STATUS"),
    };
    assert!(!health(&mut b));
    run(&mut b, 36.0);
    assert!(health(&mut b));
    b.handle(GCS, &long(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 1.0, 0.0));
    assert_eq!(last_ack(&mut b), Some(MavResult::MAV_RESULT_ACCEPTED));
}

/// FS_GCS_ENABLE: when the ground station's HEARTBEAT stops for
/// FS_GCS_TIMEOUT, an armed boat in GUIDED does FS_ACTION (2: HOLD).
#[test]
fn gcs_failsafe_holds_when_our_heartbeat_stops() {
    let mut b = boat();
    assert!(b.set_param("FS_GCS_ENABLE", 1.0));
    guided_armed(&mut b);
    let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        mavtype: MavType::MAV_TYPE_GCS,
        autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
        ..Default::default()
    });
    for _ in 0..10 {
        b.handle(GCS, &hb);
        run(&mut b, 1.0);
    }
    assert_eq!(b.mode, rover::GUIDED, "heartbeats keep it");
    run(&mut b, 5.5);
    assert_eq!(b.mode, rover::HOLD);
    assert!(b.gcs_failsafe);
    // a heartbeat clears the failsafe; the mode stays what it became
    b.handle(GCS, &hb);
    assert!(!b.gcs_failsafe);
    assert_eq!(b.mode, rover::HOLD);
}

/// DO_REPOSITION with a speed from a boat not in GUIDED: ArduRover
/// enters GUIDED, FAILS and holds; without the speed it goes, and
/// DO_CHANGE_SPEED then sets the speed.
#[test]
fn reposition_with_a_speed_from_loiter_fails_and_holds() {
    let mut b = boat();
    run(&mut b, 2.5);
    b.handle(
        GCS,
        &long(MavCmd::MAV_CMD_DO_SET_MODE, 1.0, rover::LOITER as f32),
    );
    b.handle(GCS, &long(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 1.0, 0.0));
    b.drain();
    let to = b.frame.to_global(30.0, 0.0).to_e7();
    let repo = |speed: f32| {
        MavMessage::COMMAND_INT(COMMAND_INT_DATA {
            command: MavCmd::MAV_CMD_DO_REPOSITION,
            param1: speed,
            param2: 1.0,
            x: to.0,
            y: to.1,
            target_system: 1,
            target_component: 1,
            ..Default::default()
        })
    };
    b.handle(GCS, &repo(1.0));
    assert_eq!(last_ack(&mut b), Some(MavResult::MAV_RESULT_FAILED));
    assert_eq!(b.mode, rover::GUIDED);
    assert_eq!(b.guided, Guided::None, "holding");
    b.handle(
        GCS,
        &long(MavCmd::MAV_CMD_DO_SET_MODE, 1.0, rover::LOITER as f32),
    );
    b.handle(GCS, &repo(-1.0));
    assert_eq!(last_ack(&mut b), Some(MavResult::MAV_RESULT_ACCEPTED));
    b.handle(GCS, &long(MavCmd::MAV_CMD_DO_CHANGE_SPEED, 1.0, 1.0));
    assert_eq!(last_ack(&mut b), Some(MavResult::MAV_RESULT_ACCEPTED));
    assert!(matches!(b.guided, Guided::Position { .. }));
    assert_eq!(b.guided_speed, Some(1.0));
}

/// A current carries a boat that holds still, and its reported velocity
/// says so.
#[test]
fn current_drifts_the_boat() {
    let mut cfg = BoatConfig::new(1, LatLon::new(22.5, 113.9));
    cfg.current = (0.3, 0.0);
    let mut b = Boat::new(cfg);
    run(&mut b, 10.0);
    let (x, _) = b.local();
    assert!((x - 3.0).abs() < 0.1, "{x}");
    match b.message(33) {
        Some(MavMessage::GLOBAL_POSITION_INT(p)) => assert_eq!(p.vy, 30),
        _ => panic!(),
    }
}

#[test]
fn boots_then_arms_after_gps_fix() {
    let mut b = boat();
    assert_eq!(b.mode, rover::INITIALISING);
    b.handle(GCS, &long(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 1.0, 0.0));
    assert_eq!(last_ack(&mut b), Some(MavResult::MAV_RESULT_FAILED));
    run(&mut b, 1.2);
    assert_eq!(b.mode, rover::MANUAL);
    // no position before the fix
    let msgs = b.drain();
    assert!(
        msgs.iter()
            .any(|m| matches!(m, MavMessage::GLOBAL_POSITION_INT(p) if p.lat == 0 && p.lon == 0))
    );
    run(&mut b, 1.0);
    b.handle(GCS, &long(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 1.0, 0.0));
    assert_eq!(last_ack(&mut b), Some(MavResult::MAV_RESULT_ACCEPTED));
    assert!(b.armed);
}

#[test]
fn guided_position_target_is_reached_and_held() {
    let mut b = boat();
    run(&mut b, 2.5);
    b.handle(
        GCS,
        &long(MavCmd::MAV_CMD_DO_SET_MODE, 1.0, rover::GUIDED as f32),
    );
    assert_eq!(last_ack(&mut b), Some(MavResult::MAV_RESULT_ACCEPTED));
    b.handle(GCS, &long(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 1.0, 0.0));
    let target = LocalFrame::new(b.cfg.origin).to_global(30.0, 20.0);
    let (lat, lon) = target.to_e7();
    b.handle(
        GCS,
        &MavMessage::SET_POSITION_TARGET_GLOBAL_INT(SET_POSITION_TARGET_GLOBAL_INT_DATA {
            lat_int: lat,
            lon_int: lon,
            type_mask: PositionTargetTypemask::from_bits_truncate(3580),
            target_system: 1,
            ..Default::default()
        }),
    );
    run(&mut b, 40.0);
    let (x, y) = b.local();
    assert!((x - 30.0).hypot(y - 20.0) < 4.0, "at {x},{y}");
    assert!(b.vessel.state.speed < 0.3);
}

fn position(b: &Boat, e: f64, n: f64) -> MavMessage {
    let (lat, lon) = LocalFrame::new(b.cfg.origin).to_global(e, n).to_e7();
    MavMessage::SET_POSITION_TARGET_GLOBAL_INT(SET_POSITION_TARGET_GLOBAL_INT_DATA {
        lat_int: lat,
        lon_int: lon,
        type_mask: PositionTargetTypemask::from_bits_truncate(3580),
        target_system: 1,
        ..Default::default()
    })
}

/// ArduRover: DO_CHANGE_SPEED in GUIDED sets the waypoint controller's
/// speed, which holds for every later position target (a GCS streaming
/// look-ahead points slows a boat that way) until GUIDED is entered again.
/// A new target used to put the boat back at WP_SPEED.
#[test]
fn a_guided_speed_holds_for_later_position_targets() {
    let mut b = boat();
    guided_armed(&mut b);
    // holding in GUIDED (a boat loiters): taken, for the loiter only
    b.handle(GCS, &long(MavCmd::MAV_CMD_DO_CHANGE_SPEED, 1.0, 0.5));
    assert_eq!(last_ack(&mut b), Some(MavResult::MAV_RESULT_ACCEPTED));
    let msg = position(&b, 3.0, 0.0);
    b.handle(GCS, &msg);
    b.handle(GCS, &long(MavCmd::MAV_CMD_DO_CHANGE_SPEED, 1.0, 0.5));
    assert_eq!(last_ack(&mut b), Some(MavResult::MAV_RESULT_ACCEPTED));
    // a look-ahead point 3 m ahead, re-sent at 10 Hz
    let mut top: f64 = 0.0;
    for _ in 0..100 {
        let (x, y) = b.local();
        let msg = position(&b, x + 3.0, y);
        b.handle(GCS, &msg);
        run(&mut b, 0.1);
        top = top.max(b.vessel.state.speed);
    }
    assert!(top < 0.6, "{top} m/s against 0.5 asked");
    assert!(b.vessel.state.speed > 0.4, "{}", b.vessel.state.speed);
    // GUIDED entered again: WP_SPEED
    b.handle(
        GCS,
        &long(MavCmd::MAV_CMD_DO_SET_MODE, 1.0, rover::LOITER as f32),
    );
    b.handle(
        GCS,
        &long(MavCmd::MAV_CMD_DO_SET_MODE, 1.0, rover::GUIDED as f32),
    );
    let (x, y) = b.local();
    let msg = position(&b, x + 30.0, y);
    b.handle(GCS, &msg);
    run(&mut b, 10.0);
    assert!(b.vessel.state.speed > 1.5, "{}", b.vessel.state.speed);
    // velocity guidance sets its speed in each message
    b.handle(GCS, &velocity(0.0, 1.0, None));
    b.handle(GCS, &long(MavCmd::MAV_CMD_DO_CHANGE_SPEED, 1.0, 0.5));
    assert_eq!(last_ack(&mut b), Some(MavResult::MAV_RESULT_FAILED));
}

/// ArduRover's waypoint controller reaches a destination within WP_RADIUS
/// or past the finish line across its leg; a point behind the boat is
/// neither, and the boat turns round to it. Ours read a point within 4 m
/// and more than 100° off the bow as reached and stopped: a boat the
/// planner turned round at the edge of a 44 m square (its look-ahead point
/// 3 m behind) stopped there for good, and the mission stalled at 97 %.
#[test]
fn a_position_target_behind_the_boat_is_turned_to_not_taken_as_reached() {
    let mut b = boat();
    guided_armed(&mut b);
    // under way eastwards
    for _ in 0..50 {
        let (x, y) = b.local();
        let msg = position(&b, x + 3.0, y);
        b.handle(GCS, &msg);
        run(&mut b, 0.1);
    }
    assert!(b.vessel.state.speed > 0.5, "{}", b.vessel.state.speed);
    // a look-ahead point 3 m behind, re-sent at 10 Hz from where the boat is
    for _ in 0..200 {
        let (x, y) = b.local();
        let msg = position(&b, x - 3.0, y);
        b.handle(GCS, &msg);
        run(&mut b, 0.1);
    }
    let h = b.vessel.state.heading;
    assert!(h.cos() < -0.9, "still heading {h} rad (east is 0)");
    assert!(b.vessel.state.speed > 0.5, "{}", b.vessel.state.speed);
    // a fixed point is reached: within the radius or past it, then kept
    let (x, y) = b.local();
    let msg = position(&b, x - 10.0, y + 1.0);
    b.handle(GCS, &msg);
    run(&mut b, 30.0);
    let (x2, y2) = b.local();
    assert!(
        (x2 - (x - 10.0)).hypot(y2 - (y + 1.0)) < 3.0,
        "at {x2},{y2}"
    );
    assert!(b.vessel.state.speed < 0.2, "{}", b.vessel.state.speed);
}

#[test]
fn velocity_target_expires_and_setpoints_outside_guided_are_dropped() {
    let mut b = boat();
    run(&mut b, 2.5);
    let vel = MavMessage::SET_POSITION_TARGET_GLOBAL_INT(SET_POSITION_TARGET_GLOBAL_INT_DATA {
        vx: 1.0,
        vy: 1.0,
        type_mask: PositionTargetTypemask::from_bits_truncate(2535),
        target_system: 1,
        ..Default::default()
    });
    b.handle(GCS, &vel);
    assert_eq!(b.setpoints_dropped, 1);
    b.handle(
        GCS,
        &long(MavCmd::MAV_CMD_DO_SET_MODE, 1.0, rover::GUIDED as f32),
    );
    b.handle(GCS, &long(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 1.0, 0.0));
    b.handle(GCS, &vel);
    run(&mut b, 2.0);
    assert!(b.vessel.state.speed > 0.5);
    run(&mut b, 4.0);
    let texts: Vec<_> = b
        .drain()
        .into_iter()
        .filter_map(|m| match m {
            MavMessage::STATUSTEXT(t) => Some(t.text.to_str().unwrap_or("").to_string()),
            _ => None,
        })
        .collect();
    assert!(
        texts.iter().any(|t| t.contains("target not received")),
        "{texts:?}"
    );
    assert!(b.vessel.state.speed < 0.5);
}

#[test]
fn unsupported_commands_and_modes() {
    let mut b = boat();
    run(&mut b, 2.5);
    b.handle(GCS, &long(MavCmd::MAV_CMD_NAV_TAKEOFF, 0.0, 0.0));
    assert_eq!(last_ack(&mut b), Some(MavResult::MAV_RESULT_UNSUPPORTED));
    // AUTO without a mission: accepted, but the mode stays (as ArduPilot does)
    b.handle(
        GCS,
        &long(MavCmd::MAV_CMD_DO_SET_MODE, 1.0, rover::AUTO as f32),
    );
    assert_eq!(last_ack(&mut b), Some(MavResult::MAV_RESULT_ACCEPTED));
    assert_eq!(b.mode, rover::MANUAL);
    b.handle(GCS, &long(MavCmd::MAV_CMD_DO_SET_MODE, 1.0, 99.0));
    assert_eq!(last_ack(&mut b), Some(MavResult::MAV_RESULT_FAILED));
    // a command for another system is not ours
    let mut other = long(MavCmd::MAV_CMD_DO_SET_MODE, 1.0, rover::HOLD as f32);
    if let MavMessage::COMMAND_LONG(c) = &mut other {
        c.target_system = 9;
    }
    b.handle(GCS, &other);
    assert_eq!(last_ack(&mut b), None);
}

#[test]
fn message_intervals_follow_requests() {
    let mut b = boat();
    b.handle(
        GCS,
        &long(MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL, 33.0, 100_000.0),
    );
    assert_eq!(last_ack(&mut b), Some(MavResult::MAV_RESULT_ACCEPTED));
    run(&mut b, 2.0);
    let n = b
        .drain()
        .iter()
        .filter(|m| matches!(m, MavMessage::GLOBAL_POSITION_INT(_)))
        .count();
    assert!((19..=21).contains(&n), "{n} positions in 2 s at 10 Hz");
    b.handle(GCS, &long(MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL, 33.0, -1.0));
    run(&mut b, 1.0);
    assert!(
        !b.drain()
            .iter()
            .any(|m| matches!(m, MavMessage::GLOBAL_POSITION_INT(_)))
    );
}

/// A receiver that errs as an EKF's output does: GLOBAL_POSITION_INT
/// wanders slowly about the truth (consecutive reports a step apart differ
/// by centimetres, not metres, as the white noise the simulator had gave),
/// GPS_RAW_INT carries the accuracy ArduPilot reports (h_acc, mm) and its
/// raw position a jitter on top; the true track is kept when asked.
#[test]
fn the_receiver_errs_smoothly_and_says_how_much() {
    let mut cfg = BoatConfig::new(1, LatLon::new(22.5, 113.9));
    cfg.gnss = crate::gnss::Gnss {
        sigma_m: 2.0,
        tau_s: 60.0,
    };
    cfg.keep_track = true;
    let mut b = Boat::new(cfg);
    run(&mut b, 3.0);
    b.drain();
    let frame = LocalFrame::new(LatLon::new(22.5, 113.9));
    let (mut fused, mut raw) = (Vec::new(), Vec::new());
    let mut h_acc = None;
    for _ in 0..300 {
        b.step();
        let truth = b.local();
        for m in b.drain() {
            match m {
                MavMessage::GLOBAL_POSITION_INT(p) => {
                    let (e, n) =
                        frame.to_local(LatLon::new(p.lat as f64 / 1e7, p.lon as f64 / 1e7));
                    fused.push((e - truth.0, n - truth.1));
                }
                MavMessage::GPS_RAW_INT(g) => {
                    let (e, n) =
                        frame.to_local(LatLon::new(g.lat as f64 / 1e7, g.lon as f64 / 1e7));
                    raw.push((e - truth.0, n - truth.1));
                    h_acc = Some(g.h_acc);
                }
                _ => {}
            }
        }
    }
    assert_eq!(h_acc, Some(2000));
    assert!(
        fused.len() > 20 && raw.len() > 10,
        "{} {}",
        fused.len(),
        raw.len()
    );
    let steps: f64 = fused
        .windows(2)
        .map(|w| (w[1].0 - w[0].0).hypot(w[1].1 - w[0].1))
        .fold(0.0, f64::max);
    assert!(
        steps < 0.1,
        "the estimate jumped {steps:.2} m between reports"
    );
    // the error is there (a metre or so), and the raw fixes scatter about it
    let mean = fused.iter().map(|e| e.0.hypot(e.1)).sum::<f64>() / fused.len() as f64;
    assert!(mean > 0.05, "no error: {mean:.3} m");
    let raw_steps = raw
        .windows(2)
        .map(|w| (w[1].0 - w[0].0).hypot(w[1].1 - w[0].1))
        .fold(0.0, f64::max);
    assert!(raw_steps > steps, "{raw_steps} {steps}");
    assert!(b.true_track().len() >= 330);
}
