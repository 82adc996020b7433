//! Commands (COMMAND_LONG/INT) with ArduPilot's acknowledgements, mode
//! changes, arming with the pre-arm checks, message intervals, parameters.

#![allow(deprecated)]

use mavlink::dialects::ardupilotmega::*;

use super::*;

impl Boat {
    /// Sets a parameter that exists (as PARAM_SET would); false if not.
    pub fn set_param(&mut self, name: &str, value: f32) -> bool {
        match self.params.iter_mut().find(|(n, _)| n == name) {
            Some(p) if value.is_finite() => {
                p.1 = value;
                if name == "WP_SPEED" {
                    self.cfg.cruise_mps = value.max(0.1) as f64;
                }
                true
            }
            _ => false,
        }
    }

    pub fn param(&self, name: &str) -> Option<f32> {
        self.params.iter().find(|(n, _)| n == name).map(|(_, v)| *v)
    }

    pub(super) fn param_value(&self, index: usize) -> MavMessage {
        let (name, value) = &self.params[index];
        MavMessage::PARAM_VALUE(PARAM_VALUE_DATA {
            param_value: *value,
            param_count: self.params.len() as u16,
            param_index: index as u16,
            param_id: name.as_str().into(),
            param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
        })
    }

    // ------------------------------------------------------------- inbound

    /// Modes this simulation drives; others are refused the way ArduPilot
    /// refuses a mode it cannot enter (ACK accepted, mode unchanged).
    pub(super) fn set_mode(&mut self, mode: u32) -> MavResult {
        if rover::name(mode).is_none() || mode == rover::INITIALISING {
            return MavResult::MAV_RESULT_FAILED;
        }
        if !self.booted() {
            return MavResult::MAV_RESULT_TEMPORARILY_REJECTED;
        }
        match mode {
            rover::MANUAL | rover::HOLD | rover::ACRO | rover::STEERING => {
                self.mode = mode;
                self.keep = None;
            }
            rover::LOITER => {
                self.mode = mode;
                self.keep = Some(self.local());
                self.start_leg();
            }
            rover::RTL => {
                self.mode = mode;
                self.keep = Some((0.0, 0.0));
                self.start_leg();
            }
            rover::GUIDED => {
                if self.mode != rover::GUIDED {
                    self.guided = Guided::None;
                    self.guided_speed = None;
                    self.keep = Some(self.local());
                    self.arrived = true;
                }
                self.mode = mode;
            }
            _ => {
                self.outbox.push(text(
                    MavSeverity::MAV_SEVERITY_WARNING,
                    "Flight mode change failed",
                ));
            }
        }
        MavResult::MAV_RESULT_ACCEPTED
    }

    pub(super) fn arm(&mut self, arm: bool, force: bool) -> MavResult {
        if !arm {
            self.armed = false;
            self.outbox
                .push(text(MavSeverity::MAV_SEVERITY_INFO, "Disarming motors"));
            return MavResult::MAV_RESULT_ACCEPTED;
        }
        if self.armed {
            return MavResult::MAV_RESULT_ACCEPTED;
        }
        if !force {
            // every failing check, as ArduPilot reports them on an arm attempt
            let reasons = self.prearm_failures();
            if !reasons.is_empty() {
                for r in reasons {
                    self.outbox.push(text(
                        MavSeverity::MAV_SEVERITY_CRITICAL,
                        &format!("PreArm: {r}"),
                    ));
                }
                return MavResult::MAV_RESULT_FAILED;
            }
        }
        self.armed = true;
        self.outbox
            .push(text(MavSeverity::MAV_SEVERITY_INFO, "Arming motors"));
        MavResult::MAV_RESULT_ACCEPTED
    }

    pub(super) fn set_interval(&mut self, id: u32, interval_us: f32) -> MavResult {
        let Some(s) = self.streams.iter_mut().find(|s| s.id == id) else {
            return MavResult::MAV_RESULT_FAILED;
        };
        s.interval = if interval_us < 0.0 {
            None
        } else if interval_us == 0.0 {
            Some(s.default)
        } else {
            Some((interval_us as f64 / 1e6).max(0.01))
        };
        s.next = self.t;
        MavResult::MAV_RESULT_ACCEPTED
    }

    pub(super) fn go_to(&mut self, p: LatLon, speed: Option<f64>) {
        let (e, n) = self.frame.to_local(p);
        if let Some(s) = speed.filter(|s| *s > 0.0) {
            self.guided_speed = Some(s);
        }
        self.guided = Guided::Position { e, n };
        self.start_leg();
    }

    pub(super) fn ack(&mut self, command: MavCmd, result: MavResult, to: (u8, u8)) {
        self.outbox.push(MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
            command,
            result,
            target_system: to.0,
            target_component: to.1,
            ..Default::default()
        }));
    }

    // Long on purpose: one arm per MAV_CMD with ArduPilot's answer: the table reads best whole.
    pub(super) fn command(
        &mut self,
        cmd: MavCmd,
        p: [f32; 7],
        int_xy: Option<(i32, i32)>,
    ) -> MavResult {
        use MavCmd::*;
        match cmd {
            MAV_CMD_DO_SET_MODE => {
                if (p[0] as u32) & 1 == 0 {
                    return MavResult::MAV_RESULT_UNSUPPORTED;
                }
                self.set_mode(p[1] as u32)
            }
            MAV_CMD_COMPONENT_ARM_DISARM => self.arm(p[0] >= 0.5, p[1] == FORCE_ARM),
            MAV_CMD_SET_MESSAGE_INTERVAL => self.set_interval(p[0] as u32, p[1]),
            MAV_CMD_GET_MESSAGE_INTERVAL => {
                let id = p[0] as u32;
                let Some(s) = self.streams.iter().find(|s| s.id == id) else {
                    return MavResult::MAV_RESULT_FAILED;
                };
                let us = s.interval.map_or(-1, |i| (i * 1e6) as i32);
                self.outbox
                    .push(MavMessage::MESSAGE_INTERVAL(MESSAGE_INTERVAL_DATA {
                        interval_us: us,
                        message_id: id as u16,
                    }));
                MavResult::MAV_RESULT_ACCEPTED
            }
            MAV_CMD_REQUEST_MESSAGE => match self.message(p[0] as u32) {
                Some(m) => {
                    self.outbox.push(m);
                    MavResult::MAV_RESULT_ACCEPTED
                }
                None if p[0] as u32 == 0 => {
                    let hb = self.heartbeat();
                    self.outbox.push(hb);
                    MavResult::MAV_RESULT_ACCEPTED
                }
                None => MavResult::MAV_RESULT_FAILED,
            },
            MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES => {
                if let Some(m) = self.message(148) {
                    self.outbox.push(m);
                }
                MavResult::MAV_RESULT_ACCEPTED
            }
            MAV_CMD_GET_HOME_POSITION => {
                if let Some(m) = self.message(242) {
                    self.outbox.push(m);
                }
                MavResult::MAV_RESULT_ACCEPTED
            }
            MAV_CMD_NAV_RETURN_TO_LAUNCH => self.set_mode(rover::RTL),
            MAV_CMD_DO_REPOSITION => {
                // ArduPilot takes DO_REPOSITION only as COMMAND_INT
                let Some((lat, lon)) = int_xy else {
                    return MavResult::MAV_RESULT_UNSUPPORTED;
                };
                let target = LatLon::from_e7(lat, lon);
                if !target.is_valid() {
                    return MavResult::MAV_RESULT_DENIED;
                }
                let speed = (p[0].is_finite() && p[0] > 0.0).then_some(p[0] as f64);
                if self.mode != rover::GUIDED {
                    if (p[1] as u32) & 1 == 0 {
                        return MavResult::MAV_RESULT_FAILED;
                    }
                    if self.set_mode(rover::GUIDED) != MavResult::MAV_RESULT_ACCEPTED
                        || self.mode != rover::GUIDED
                    {
                        return MavResult::MAV_RESULT_FAILED;
                    }
                    // ArduRover: entering GUIDED here, the new mode cannot
                    // take a speed yet; the reposition FAILS and the boat is
                    // left GUIDED, holding where it is
                    if speed.is_some() {
                        return MavResult::MAV_RESULT_FAILED;
                    }
                }
                self.go_to(target, speed);
                MavResult::MAV_RESULT_ACCEPTED
            }
            MAV_CMD_DO_CHANGE_SPEED => {
                // param2: the speed, m/s (negative: no change)
                let speed = p[1] as f64;
                if self.mode != rover::GUIDED {
                    // a mode without a destination takes no speed
                    return MavResult::MAV_RESULT_FAILED;
                }
                match self.guided {
                    // the waypoint controller's speed limit: it holds for
                    // every later target until GUIDED is entered again
                    Guided::Position { .. } => {
                        if speed >= 0.0 {
                            self.guided_speed = Some(speed);
                        }
                        MavResult::MAV_RESULT_ACCEPTED
                    }
                    // a boat holding in GUIDED loiters: the loiter takes
                    // the speed, the next target does not
                    Guided::None => MavResult::MAV_RESULT_ACCEPTED,
                    // velocity guidance: "speed is set from mavlink message"
                    Guided::Velocity { .. } => MavResult::MAV_RESULT_FAILED,
                }
            }
            MAV_CMD_DO_FENCE_ENABLE => match p[0] as i32 {
                // 0 off, 1 on, 2 the floor only off (a boat has no floor)
                0 | 1 => {
                    self.set_param("FENCE_ENABLE", p[0]);
                    MavResult::MAV_RESULT_ACCEPTED
                }
                2 => MavResult::MAV_RESULT_ACCEPTED,
                _ => MavResult::MAV_RESULT_DENIED,
            },
            _ => MavResult::MAV_RESULT_UNSUPPORTED,
        }
    }

    pub(super) fn streams_for(stream: MavDataStream) -> &'static [u32] {
        use MavDataStream::*;
        match stream {
            MAV_DATA_STREAM_ALL => &[33, 30, 1, 24, 74, 193],
            MAV_DATA_STREAM_EXTENDED_STATUS => &[1, 24, 193],
            MAV_DATA_STREAM_POSITION => &[33],
            MAV_DATA_STREAM_EXTRA1 => &[30],
            MAV_DATA_STREAM_EXTRA2 => &[74],
            _ => &[],
        }
    }

    pub(super) fn guided_item(&mut self, current: u8, p: LatLon, from: (u8, u8)) {
        let result = if current != 2 {
            MavMissionResult::MAV_MISSION_UNSUPPORTED
        } else if self.mode != rover::GUIDED || !p.is_valid() {
            MavMissionResult::MAV_MISSION_ERROR
        } else {
            self.go_to(p, None);
            self.setpoints_received += 1;
            MavMissionResult::MAV_MISSION_ACCEPTED
        };
        self.outbox.push(MavMessage::MISSION_ACK(MISSION_ACK_DATA {
            target_system: from.0,
            target_component: from.1,
            mavtype: result,
            ..Default::default()
        }));
    }
}
