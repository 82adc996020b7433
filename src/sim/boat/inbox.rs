//! Messages in: a dispatch by message, and one decoder for the setpoints
//! of SET_POSITION_TARGET_GLOBAL_INT and _LOCAL_NED.

#![allow(deprecated)]

use mavlink::dialects::ardupilotmega::*;

use super::*;

const FENCE: MavMissionType = MavMissionType::MAV_MISSION_TYPE_FENCE;

impl Boat {
    /// Handles one message from (system, component).
    // Long on purpose: one arm per MAVLink message the boat answers, each a few lines: the table reads best whole.
    pub fn handle(&mut self, from: (u8, u8), msg: &MavMessage) {
        if let Some(ts) = msg.target_system_id()
            && ts != 0
            && ts != self.cfg.sysid
        {
            return;
        }
        match msg {
            MavMessage::HEARTBEAT(h) => {
                let gcs = self.param("MAV_GCS_SYSID").unwrap_or(255.0) as u8;
                if from.0 == gcs && h.mavtype == MavType::MAV_TYPE_GCS {
                    self.last_gcs = Some(self.t);
                    self.gcs_failsafe = false;
                }
            }
            MavMessage::COMMAND_LONG(c) => {
                let r = self.command(
                    c.command,
                    [
                        c.param1, c.param2, c.param3, c.param4, c.param5, c.param6, c.param7,
                    ],
                    None,
                );
                self.ack(c.command, r, from);
            }
            MavMessage::COMMAND_INT(c) => {
                let r = self.command(
                    c.command,
                    [c.param1, c.param2, c.param3, c.param4, 0.0, 0.0, c.z],
                    Some((c.x, c.y)),
                );
                self.ack(c.command, r, from);
            }
            MavMessage::SET_MODE(m) => {
                let r = if m
                    .base_mode
                    .contains(MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
                {
                    self.set_mode(m.custom_mode)
                } else {
                    MavResult::MAV_RESULT_UNSUPPORTED
                };
                self.ack(MavCmd::MAV_CMD_DO_SET_MODE, r, from);
            }
            MavMessage::SET_POSITION_TARGET_GLOBAL_INT(sp) => {
                let frame = self.frame;
                let asked = decode(
                    sp.type_mask.bits(),
                    || {
                        let p = LatLon::from_e7(sp.lat_int, sp.lon_int);
                        p.is_valid().then(|| frame.to_local(p))
                    },
                    || (sp.vx as f64, sp.vy as f64),
                    sp.yaw,
                );
                self.take_setpoint(asked);
            }
            MavMessage::SET_POSITION_TARGET_LOCAL_NED(sp) => {
                let (x, y) = self.local();
                // body frames are rotated by the compass heading
                let yaw = enu_to_compass(self.vessel.state.heading);
                let body = |fwd: f64, right: f64| {
                    (
                        fwd * yaw.cos() - right * yaw.sin(),
                        fwd * yaw.sin() + right * yaw.cos(),
                    )
                };
                let is_body = matches!(
                    sp.coordinate_frame,
                    MavFrame::MAV_FRAME_BODY_NED | MavFrame::MAV_FRAME_BODY_OFFSET_NED
                );
                let asked = decode(
                    sp.type_mask.bits(),
                    || {
                        let (n, e) = match sp.coordinate_frame {
                            MavFrame::MAV_FRAME_LOCAL_NED => (sp.x as f64, sp.y as f64),
                            MavFrame::MAV_FRAME_LOCAL_OFFSET_NED => {
                                (y + sp.x as f64, x + sp.y as f64)
                            }
                            _ if is_body => {
                                let (dn, de) = body(sp.x as f64, sp.y as f64);
                                (y + dn, x + de)
                            }
                            _ => return None,
                        };
                        Some((e, n))
                    },
                    || {
                        if is_body {
                            body(sp.vx as f64, sp.vy as f64)
                        } else {
                            (sp.vx as f64, sp.vy as f64)
                        }
                    },
                    sp.yaw,
                );
                self.take_setpoint(asked);
            }
            MavMessage::MISSION_ITEM_INT(m) if m.mission_type == FENCE => {
                self.fence_item(from, m);
            }
            MavMessage::MISSION_ITEM_INT(m) => {
                let p = LatLon::from_e7(m.x, m.y);
                self.guided_item(m.current, p, from);
            }
            MavMessage::MISSION_ITEM(m) => {
                let p = LatLon::new(m.x as f64, m.y as f64);
                self.guided_item(m.current, p, from);
            }
            MavMessage::MISSION_COUNT(m) if m.mission_type == FENCE => {
                self.fence_count(from, m.count);
            }
            MavMessage::MISSION_REQUEST_INT(m) if m.mission_type == FENCE => {
                self.fence_request(from, m.seq);
            }
            MavMessage::MISSION_REQUEST(m) if m.mission_type == FENCE => {
                self.fence_request(from, m.seq);
            }
            MavMessage::MISSION_CLEAR_ALL(m) if m.mission_type == FENCE => {
                self.fence_clear(from);
            }
            MavMessage::MISSION_REQUEST_LIST(m) if m.mission_type == FENCE => {
                self.fence_list(from);
            }
            MavMessage::MISSION_REQUEST_LIST(m) => {
                self.outbox
                    .push(MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
                        count: 0,
                        target_system: from.0,
                        target_component: from.1,
                        mission_type: m.mission_type,
                        ..Default::default()
                    }));
            }
            MavMessage::PARAM_REQUEST_LIST(_) => {
                for i in 0..self.params.len() {
                    let m = self.param_value(i);
                    self.outbox.push(m);
                }
            }
            MavMessage::PARAM_REQUEST_READ(r) => {
                let id = r
                    .param_id
                    .to_str()
                    .unwrap_or("")
                    .trim_end_matches('\0')
                    .to_string();
                let idx = if r.param_index >= 0 {
                    Some(r.param_index as usize).filter(|i| *i < self.params.len())
                } else {
                    self.params.iter().position(|(n, _)| *n == id)
                };
                if let Some(i) = idx {
                    let m = self.param_value(i);
                    self.outbox.push(m);
                }
            }
            MavMessage::PARAM_SET(s) => {
                let id = s
                    .param_id
                    .to_str()
                    .unwrap_or("")
                    .trim_end_matches('\0')
                    .to_string();
                if let Some(i) = self.params.iter().position(|(n, _)| *n == id) {
                    self.set_param(&id, s.param_value);
                    let m = self.param_value(i);
                    self.outbox.push(m);
                }
            }
            MavMessage::REQUEST_DATA_STREAM(r) => {
                let rate = r.req_message_rate as f64;
                for &id in Self::streams_for(r.req_stream_id) {
                    let us = if r.start_stop == 0 || rate <= 0.0 {
                        -1.0
                    } else {
                        1e6 / rate
                    };
                    self.set_interval(id, us as f32);
                }
            }
            _ => {}
        }
    }
}

/// What a position target asks for, the same for every frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) enum Asked {
    /// Go to (east, north), local m.
    Position(f64, f64),
    /// Hold this velocity (north, east, m/s), and the yaw if given.
    Velocity { vn: f64, ve: f64, yaw: Option<f64> },
    /// Nothing the boat can follow (no field used, or a bad position/frame).
    Nothing,
}

/// The type mask decides (ArduPilot Rover): position if its bits are not
/// all ignored, else velocity if its bits are not, with yaw unless bit 10
/// ignores it. `position` gives (east, north) or None when unusable;
/// `velocity` gives (north, east).
pub(super) fn decode(
    mask: u16,
    position: impl FnOnce() -> Option<(f64, f64)>,
    velocity: impl FnOnce() -> (f64, f64),
    yaw: f32,
) -> Asked {
    if mask & 0x7 != 0x7 {
        match position() {
            Some((e, n)) => Asked::Position(e, n),
            None => Asked::Nothing,
        }
    } else if mask & 0x38 != 0x38 {
        let (vn, ve) = velocity();
        let yaw = (mask & 0x400 == 0).then_some(yaw as f64);
        Asked::Velocity { vn, ve, yaw }
    } else {
        Asked::Nothing
    }
}

impl Boat {
    /// A setpoint is followed in GUIDED only; anything else is counted dropped.
    fn take_setpoint(&mut self, asked: Asked) {
        if self.mode != rover::GUIDED {
            self.setpoints_dropped += 1;
            return;
        }
        self.guided = match asked {
            Asked::Position(e, n) => Guided::Position { e, n },
            Asked::Velocity { vn, ve, yaw } => Guided::Velocity {
                vn,
                ve,
                yaw,
                at: self.t,
            },
            Asked::Nothing => {
                self.setpoints_dropped += 1;
                return;
            }
        };
        self.start_leg();
        self.setpoints_received += 1;
    }
}
