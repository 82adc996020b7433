//! What the boat sends: HEARTBEAT, the telemetry streams at their rates,
//! STATUSTEXT.

#![allow(deprecated)]

use mavlink::dialects::ardupilotmega::*;

use super::*;

pub(super) fn text(severity: MavSeverity, s: &str) -> MavMessage {
    MavMessage::STATUSTEXT(STATUSTEXT_DATA {
        severity,
        text: s.into(),
        ..Default::default()
    })
}

impl Boat {
    pub(super) fn telemetry(&mut self) {
        if self.t >= self.next_heartbeat {
            self.next_heartbeat = self.t + 1.0;
            let hb = self.heartbeat();
            self.outbox.push(hb);
        }
        let t = self.t;
        let due: Vec<u32> = self
            .streams
            .iter_mut()
            .filter_map(|s| {
                let iv = s.interval?;
                if t + 1e-9 >= s.next {
                    s.next = if t - s.next > iv { t + iv } else { s.next + iv };
                    Some(s.id)
                } else {
                    None
                }
            })
            .collect();
        for id in due {
            if let Some(m) = self.message(id) {
                self.outbox.push(m);
            }
            // ArduPilot sends FENCE_STATUS with the extended status
            if id == 1
                && let Some(m) = self.fence_status()
            {
                self.outbox.push(m);
            }
        }
    }

    pub fn heartbeat(&self) -> MavMessage {
        let mut base = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED;
        if self.armed {
            base |= MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
        }
        if self.mode == rover::GUIDED {
            base |= MavModeFlag::MAV_MODE_FLAG_GUIDED_ENABLED;
        }
        let status = if !self.booted() {
            MavState::MAV_STATE_BOOT
        } else if self.armed {
            MavState::MAV_STATE_ACTIVE
        } else {
            MavState::MAV_STATE_STANDBY
        };
        MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: self.mode,
            mavtype: MavType::MAV_TYPE_SURFACE_BOAT,
            autopilot: MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
            base_mode: base,
            system_status: status,
            mavlink_version: 3,
        })
    }

    pub(super) fn time_boot_ms(&self) -> u32 {
        (self.t * 1000.0) as u32
    }

    /// Builds one telemetry message by id (None for ids we do not produce).
    // Long on purpose: one arm per message the boat can send (a stream or MAV_CMD_REQUEST_MESSAGE): the table reads best whole.
    pub(super) fn message(&mut self, id: u32) -> Option<MavMessage> {
        let s = self.vessel.state;
        let compass = enu_to_compass(s.heading);
        let (ve, vn) = self.ground_velocity();
        // the estimate's velocity errs as its position does
        let rate = self.gnss.rate();
        let (ve, vn) = (ve + rate.x, vn + rate.y);
        Some(match id {
            33 => {
                let (lat, lon) = self.reported().map_or((0, 0), |p| p.to_e7());
                MavMessage::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA {
                    time_boot_ms: self.time_boot_ms(),
                    lat,
                    lon,
                    alt: 0,
                    relative_alt: 0,
                    vx: (vn * 100.0).round() as i16,
                    vy: (ve * 100.0).round() as i16,
                    vz: 0,
                    hdg: ((compass.to_degrees() * 100.0).round() as u32 % 36_000) as u16,
                })
            }
            30 => MavMessage::ATTITUDE(ATTITUDE_DATA {
                time_boot_ms: self.time_boot_ms(),
                yaw: crate::kinematics::wrap_angle(compass) as f32,
                yawspeed: -s.yaw_rate as f32,
                ..Default::default()
            }),
            1 => {
                let cap = self.param("BATT_CAPACITY").unwrap_or(10_000.0) as f64;
                let remaining = (100.0 * (1.0 - self.battery_used_mah / cap)).clamp(0.0, 100.0);
                // ArduPilot reports its pre-arm checks as a sensor: present
                // and enabled, healthy when they pass
                let sensors = MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_GPS
                    | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_3D_GYRO
                    | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
                    | MavSysStatusSensor::MAV_SYS_STATUS_PREARM_CHECK;
                let mut health = sensors;
                if !self.gps_ok() {
                    health &= !MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_GPS;
                }
                if !self.prearm_failures().is_empty() {
                    health &= !MavSysStatusSensor::MAV_SYS_STATUS_PREARM_CHECK;
                }
                if self.t < 0.5 * self.cfg.prearm_s {
                    health &= !MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_3D_GYRO;
                }
                MavMessage::SYS_STATUS(SYS_STATUS_DATA {
                    onboard_control_sensors_present: sensors,
                    onboard_control_sensors_enabled: sensors,
                    onboard_control_sensors_health: health,
                    voltage_battery: (12_600.0 - 1_800.0 * (1.0 - remaining / 100.0)) as u16,
                    current_battery: ((0.5 + 19.5 * s.throttle) * 100.0) as i16,
                    battery_remaining: remaining.round() as i8,
                    ..Default::default()
                })
            }
            24 => {
                let fix = self.gps_ok();
                let (lat, lon) = self.raw_position().map_or((0, 0), |p| p.to_e7());
                // HDOP from the receiver's accuracy (about 1.5 m a unit of
                // HDOP for a plain receiver's ranging error), ×100
                let hdop = (self.accuracy_m() / 1.5).clamp(0.5, 20.0);
                MavMessage::GPS_RAW_INT(GPS_RAW_INT_DATA {
                    time_usec: (self.t * 1e6) as u64,
                    lat,
                    lon,
                    alt: 0,
                    eph: if fix { (hdop * 100.0) as u16 } else { u16::MAX },
                    epv: if fix { 120 } else { u16::MAX },
                    vel: (s.speed * 100.0) as u16,
                    cog: ((compass.to_degrees() * 100.0).round() as u32 % 36_000) as u16,
                    fix_type: if fix {
                        GpsFixType::GPS_FIX_TYPE_3D_FIX
                    } else {
                        GpsFixType::GPS_FIX_TYPE_NO_FIX
                    },
                    satellites_visible: if fix { 12 } else { 0 },
                    // ArduPilot's GPS_RAW_INT extensions: the receiver's
                    // horizontal and speed accuracy, mm and mm/s
                    h_acc: if fix {
                        (self.accuracy_m() * 1000.0).round() as u32
                    } else {
                        0
                    },
                    v_acc: if fix {
                        (self.accuracy_m() * 1500.0).round() as u32
                    } else {
                        0
                    },
                    vel_acc: if fix { 100 } else { 0 },
                    ..Default::default()
                })
            }
            193 => {
                // the estimator: attitude first, position once it has settled
                let mut flags = EkfStatusFlags::EKF_ATTITUDE;
                if self.gps_ok() && self.t >= 0.5 * self.cfg.prearm_s {
                    flags |= EkfStatusFlags::EKF_VELOCITY_HORIZ
                        | EkfStatusFlags::EKF_POS_HORIZ_REL
                        | EkfStatusFlags::EKF_POS_HORIZ_ABS
                        | EkfStatusFlags::EKF_PRED_POS_HORIZ_REL
                        | EkfStatusFlags::EKF_PRED_POS_HORIZ_ABS;
                } else {
                    flags |= EkfStatusFlags::EKF_CONST_POS_MODE;
                }
                MavMessage::EKF_STATUS_REPORT(EKF_STATUS_REPORT_DATA {
                    flags,
                    velocity_variance: 0.1,
                    pos_horiz_variance: 0.1,
                    pos_vert_variance: 0.1,
                    compass_variance: 0.1,
                    ..Default::default()
                })
            }
            74 => MavMessage::VFR_HUD(VFR_HUD_DATA {
                airspeed: s.speed as f32,
                groundspeed: ve.hypot(vn) as f32,
                alt: 0.0,
                climb: 0.0,
                heading: (compass.to_degrees().round() as i16).rem_euclid(360),
                throttle: (s.throttle * 100.0).round() as u16,
            }),
            148 => MavMessage::AUTOPILOT_VERSION(AUTOPILOT_VERSION_DATA {
                capabilities: MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_MAVLINK2
                    | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                    | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_MISSION_INT
                    | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
                    | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                    | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
                    | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED,
                uid: 0x5553_5600_0000_0000 | self.cfg.sysid as u64,
                // 4.7.0 official
                flight_sw_version: (4 << 24) | (7 << 16) | 0xFF,
                vendor_id: 0x1209,
                product_id: 0x5741,
                ..Default::default()
            }),
            242 => {
                let (lat, lon) = self.cfg.origin.to_e7();
                MavMessage::HOME_POSITION(HOME_POSITION_DATA {
                    latitude: lat,
                    longitude: lon,
                    q: [1.0, 0.0, 0.0, 0.0],
                    ..Default::default()
                })
            }
            49 => {
                let (lat, lon) = self.cfg.origin.to_e7();
                MavMessage::GPS_GLOBAL_ORIGIN(GPS_GLOBAL_ORIGIN_DATA {
                    latitude: lat,
                    longitude: lon,
                    ..Default::default()
                })
            }
            _ => return None,
        })
    }
}
