//! One simulated boat's autopilot, behaving like ArduPilot Rover in boat
//! frame as far as a ground station can tell (MAVLINK.md): modes, arming
//! with a pre-arm check, GUIDED setpoints, commands with the right
//! COMMAND_ACK, telemetry streams at the requested rates, parameters.
//!
//! Pure state machine: messages in, messages out, `step` advances simulated
//! time by one control period. The runner ([`super`]) owns sockets and clocks.

// REQUEST_DATA_STREAM, SET_MODE and the *_INT frames are deprecated in the
// definitions but real ground stations still send them; a boat must answer.
#![allow(deprecated)]

use mavlink::Message;
use mavlink::dialects::ardupilotmega::*;
use rand_chacha::ChaCha8Rng;
use rand_chacha::rand_core::{RngCore, SeedableRng};

use crate::geo::{LatLon, LocalFrame, compass_to_enu, enu_to_compass};
use crate::link::rover;
use crate::vessel::{Vessel, VesselParams};

/// A velocity/yaw target is dropped after this long without a new one, s.
pub const VELOCITY_TARGET_TIMEOUT_S: f64 = 3.0;
/// Force-arm magic number of MAV_CMD_COMPONENT_ARM_DISARM param2.
const FORCE_ARM: f32 = 21196.0;

/// How one boat starts.
#[derive(Clone, Debug)]
pub struct BoatConfig {
    pub sysid: u8,
    /// EKF origin and home.
    pub origin: LatLon,
    /// Start position, m east/north of the origin, and heading (rad from east, CCW).
    pub east: f64,
    pub north: f64,
    pub heading: f64,
    /// Simulated seconds in INITIALISING after boot.
    pub boot_s: f64,
    /// Simulated seconds until GPS fix (no position and no arming before).
    pub gps_fix_s: f64,
    /// Standard deviation of the reported position, m.
    pub gps_noise_m: f64,
    pub seed: u64,
    pub vessel: VesselParams,
    /// WP_SPEED: speed to position targets, m/s.
    pub cruise_mps: f64,
    /// Simulated seconds after boot during which the pre-arm checks fail
    /// (ArduPilot SITL: about 40 s while the EKF settles); 0: none.
    pub prearm_s: f64,
    /// Water current, m/s towards east and north: the boat drifts with it.
    pub current: (f64, f64),
    /// Standard deviation of wind gusts pushing the boat, m/s (a slowly
    /// varying drift, 20 s correlation time); 0: calm.
    pub gust_mps: f64,
}

impl BoatConfig {
    pub fn new(sysid: u8, origin: LatLon) -> Self {
        BoatConfig {
            sysid,
            origin,
            east: 0.0,
            north: 0.0,
            heading: 0.0,
            boot_s: 1.0,
            gps_fix_s: 2.0,
            gps_noise_m: 0.0,
            seed: sysid as u64,
            vessel: VesselParams::default(),
            cruise_mps: 2.0,
            prearm_s: 0.0,
            current: (0.0, 0.0),
            gust_mps: 0.0,
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Guided {
    None,
    Position {
        e: f64,
        n: f64,
        speed: f64,
    },
    Velocity {
        ve: f64,
        vn: f64,
        yaw: Option<f64>,
        at: f64,
    },
}

/// GCS failsafe action (FS_ACTION): 0 nothing, 1 RTL, 2 HOLD, 3/4 SmartRTL
/// (simulated as RTL, then HOLD).
fn failsafe_mode(action: f32) -> Option<u32> {
    match action as i32 {
        1 | 3 => Some(rover::RTL),
        2 | 4 => Some(rover::HOLD),
        _ => None,
    }
}

/// A telemetry stream: message id, interval (None = off), next due time.
#[derive(Clone, Copy, Debug)]
struct Stream {
    id: u32,
    interval: Option<f64>,
    default: f64,
    next: f64,
}

/// The boat.
pub struct Boat {
    pub cfg: BoatConfig,
    frame: LocalFrame,
    pub vessel: Vessel,
    /// Simulated seconds since boot.
    pub t: f64,
    pub mode: u32,
    pub armed: bool,
    guided: Guided,
    /// Where LOITER/HOLD-at-target keep station.
    keep: Option<(f64, f64)>,
    arrived: bool,
    streams: Vec<Stream>,
    next_heartbeat: f64,
    params: Vec<(String, f32)>,
    outbox: Vec<MavMessage>,
    rng: ChaCha8Rng,
    battery_used_mah: f64,
    /// Guidance setpoints accepted (in GUIDED).
    pub setpoints_received: u64,
    /// Setpoints dropped because the boat was not in GUIDED.
    pub setpoints_dropped: u64,
    /// Backwards speed commanded (ArduRover's reverse on a velocity+yaw
    /// target with a negative north component), m/s.
    pub reverse_mps: f64,
    /// The gust part of the drift, m/s east/north.
    gust: (f64, f64),
    /// When the ground station's HEARTBEAT was last heard (MAV_GCS_SYSID).
    last_gcs: Option<f64>,
    /// The GCS failsafe has fired and not yet been cleared by a HEARTBEAT.
    pub gcs_failsafe: bool,
    next_prearm_report: f64,
}

fn text(severity: MavSeverity, s: &str) -> MavMessage {
    MavMessage::STATUSTEXT(STATUSTEXT_DATA {
        severity,
        text: s.into(),
        ..Default::default()
    })
}

impl Boat {
    pub fn new(cfg: BoatConfig) -> Self {
        let vessel = {
            let mut v = Vessel::new(cfg.vessel, cfg.east, cfg.north, 0.0, 0.0);
            v.state.heading = cfg.heading;
            v
        };
        let streams = vec![
            Stream {
                id: 33,
                interval: Some(0.2),
                default: 0.2,
                next: 0.0,
            }, // GLOBAL_POSITION_INT
            Stream {
                id: 30,
                interval: Some(0.2),
                default: 0.2,
                next: 0.0,
            }, // ATTITUDE
            Stream {
                id: 1,
                interval: Some(1.0),
                default: 1.0,
                next: 0.0,
            }, // SYS_STATUS
            Stream {
                id: 24,
                interval: Some(1.0),
                default: 1.0,
                next: 0.0,
            }, // GPS_RAW_INT
            Stream {
                id: 74,
                interval: Some(0.5),
                default: 0.5,
                next: 0.0,
            }, // VFR_HUD
            Stream {
                id: 193,
                interval: Some(1.0),
                default: 1.0,
                next: 0.0,
            }, // EKF_STATUS_REPORT (ArduPilot sends it with EXTENDED_STATUS)
        ];
        let params = vec![
            ("SYSID_THISMAV".to_string(), cfg.sysid as f32),
            ("FRAME_CLASS".to_string(), 2.0), // boat
            ("WP_SPEED".to_string(), cfg.cruise_mps as f32),
            ("CRUISE_SPEED".to_string(), cfg.cruise_mps as f32),
            ("WP_RADIUS".to_string(), 2.0),
            ("MAV_GCS_SYSID".to_string(), 255.0),
            ("ARMING_CHECK".to_string(), 1.0),
            ("BATT_CAPACITY".to_string(), 10_000.0),
            ("FS_GCS_ENABLE".to_string(), 0.0),
            ("FS_GCS_TIMEOUT".to_string(), 5.0),
            ("FS_ACTION".to_string(), 2.0),
            ("GUID_TIMEOUT".to_string(), VELOCITY_TARGET_TIMEOUT_S as f32),
        ];
        Boat {
            frame: LocalFrame::new(cfg.origin),
            rng: ChaCha8Rng::seed_from_u64(cfg.seed),
            vessel,
            t: 0.0,
            mode: rover::INITIALISING,
            armed: false,
            guided: Guided::None,
            keep: None,
            arrived: false,
            streams,
            next_heartbeat: 0.0,
            params,
            outbox: Vec::new(),
            battery_used_mah: 0.0,
            setpoints_received: 0,
            setpoints_dropped: 0,
            reverse_mps: 0.0,
            gust: (0.0, 0.0),
            last_gcs: None,
            gcs_failsafe: false,
            // the first report comes soon after boot, then every 30 s
            next_prearm_report: cfg.boot_s + 1.0,
            cfg,
        }
    }

    /// What keeps the boat from arming now, as ArduPilot words it (several
    /// at once while its estimator settles after boot).
    pub fn prearm_failures(&self) -> Vec<&'static str> {
        let mut out = Vec::new();
        if !self.booted() {
            out.push("AHRS: waiting for home");
        }
        if !self.gps_ok() {
            out.push("GPS 1: Bad fix");
        }
        if self.t < self.cfg.prearm_s {
            if self.t < 0.5 * self.cfg.prearm_s {
                out.push("Gyros inconsistent");
                out.push("EKF3 waiting for GPS config data");
            }
            out.push("AHRS: not using configured AHRS type");
        }
        out
    }

    /// Water current and gusts, m/s east/north.
    fn drift(&self) -> (f64, f64) {
        (
            self.cfg.current.0 + self.gust.0,
            self.cfg.current.1 + self.gust.1,
        )
    }

    /// Velocity over ground, m/s east/north: the hull's through the water,
    /// backwards when reversing, plus the drift.
    fn ground_velocity(&self) -> (f64, f64) {
        let s = self.vessel.state;
        let u = s.speed - self.reverse_mps;
        let (d_e, d_n) = self.drift();
        (u * s.heading.cos() + d_e, u * s.heading.sin() + d_n)
    }

    fn booted(&self) -> bool {
        self.t >= self.cfg.boot_s
    }

    fn gps_ok(&self) -> bool {
        self.t >= self.cfg.gps_fix_s
    }

    /// True position, m east/north of the origin.
    pub fn local(&self) -> (f64, f64) {
        (self.vessel.state.x, self.vessel.state.y)
    }

    /// True position.
    pub fn position(&self) -> LatLon {
        self.frame
            .to_global(self.vessel.state.x, self.vessel.state.y)
    }

    /// Messages to send, oldest first.
    pub fn drain(&mut self) -> Vec<MavMessage> {
        std::mem::take(&mut self.outbox)
    }

    fn gauss(&mut self) -> f64 {
        let u1 = ((self.rng.next_u64() >> 11) as f64 + 1.0) / (1u64 << 53) as f64;
        let u2 = (self.rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }

    /// Reported position (with GPS noise), or None before the fix.
    fn reported(&mut self) -> Option<LatLon> {
        if !self.gps_ok() {
            return None;
        }
        let (mut e, mut n) = self.local();
        if self.cfg.gps_noise_m > 0.0 {
            e += self.cfg.gps_noise_m * self.gauss();
            n += self.cfg.gps_noise_m * self.gauss();
        }
        Some(self.frame.to_global(e, n))
    }

    // ---------------------------------------------------------------- time

    /// Advances one control period: guidance, vessel model, telemetry.
    pub fn step(&mut self) {
        let dt = self.cfg.vessel.control_dt;
        self.t += dt;
        if self.mode == rover::INITIALISING && self.booted() {
            self.mode = rover::MANUAL;
            self.outbox.push(text(
                MavSeverity::MAV_SEVERITY_INFO,
                "ArduRover (simulated) ready",
            ));
        }
        if let Guided::Velocity { at, .. } = self.guided
            && self.t - at > VELOCITY_TARGET_TIMEOUT_S
        {
            self.guided = Guided::None;
            self.keep = Some(self.local());
            self.arrived = true;
            self.outbox.push(text(
                MavSeverity::MAV_SEVERITY_WARNING,
                "target not received last 3secs, stopping",
            ));
        }
        self.gcs_failsafe_check();
        if self.cfg.prearm_s > 0.0 && !self.armed && self.t >= self.next_prearm_report {
            // ArduPilot repeats its pre-arm failures every 30 s while disarmed
            self.next_prearm_report = self.t + 30.0;
            for r in self.prearm_failures() {
                self.outbox.push(text(
                    MavSeverity::MAV_SEVERITY_CRITICAL,
                    &format!("PreArm: {r}"),
                ));
            }
        }
        self.reverse_mps = 0.0;
        let (heading, speed) = self.guidance();
        self.vessel.step(heading, speed);
        // what the hull's own model does not move: reversing, current, wind
        if self.cfg.gust_mps > 0.0 {
            let k = dt / 20.0;
            let sd = self.cfg.gust_mps * (2.0 * k).sqrt();
            let (g1, g2) = (self.gauss(), self.gauss());
            self.gust = (
                self.gust.0 * (1.0 - k) + sd * g1,
                self.gust.1 * (1.0 - k) + sd * g2,
            );
        }
        let h = self.vessel.state.heading;
        let (d_e, d_n) = self.drift();
        self.vessel.state.x += (d_e - self.reverse_mps * h.cos()) * dt;
        self.vessel.state.y += (d_n - self.reverse_mps * h.sin()) * dt;
        // battery: 20 A at full throttle, 0.5 A idle
        let amps = 0.5 + 19.5 * self.vessel.state.throttle;
        self.battery_used_mah += amps * dt / 3.6;
        self.telemetry();
    }

    /// ArduPilot's GCS failsafe: armed, in a mode the GCS drives (GUIDED),
    /// and no HEARTBEAT from MAV_GCS_SYSID for FS_GCS_TIMEOUT: FS_ACTION.
    fn gcs_failsafe_check(&mut self) {
        let enabled = self.param("FS_GCS_ENABLE").unwrap_or(0.0) != 0.0;
        let timeout = self.param("FS_GCS_TIMEOUT").unwrap_or(5.0) as f64;
        let Some(last) = self.last_gcs else { return };
        if !enabled || !self.armed || self.gcs_failsafe || self.mode != rover::GUIDED {
            return;
        }
        if self.t - last > timeout {
            self.gcs_failsafe = true;
            self.outbox
                .push(text(MavSeverity::MAV_SEVERITY_CRITICAL, "Failsafe: GCS"));
            if let Some(m) = failsafe_mode(self.param("FS_ACTION").unwrap_or(2.0)) {
                self.set_mode(m);
            }
        }
    }

    fn drive_to(&mut self, e: f64, n: f64, speed: f64) -> (f64, f64) {
        let (x, y) = self.local();
        let (dx, dy) = (e - x, n - y);
        let d = dx.hypot(dy);
        let bearing = dy.atan2(dx);
        let off = crate::kinematics::wrap_angle(bearing - self.vessel.state.heading).abs();
        if self.arrived {
            if d > 3.0 {
                self.arrived = false;
            } else {
                return (self.vessel.state.heading, 0.0);
            }
        }
        // arrived when close, or when just passed it (turning radius ≈ 2.5 m)
        if d < 1.5 || (d < 4.0 && off > 1.75) {
            self.arrived = true;
            return (self.vessel.state.heading, 0.0);
        }
        (
            bearing,
            speed.min(self.cfg.vessel.u_max).min((0.5 * d).max(0.4)),
        )
    }

    fn guidance(&mut self) -> (f64, f64) {
        let hold = (self.vessel.state.heading, 0.0);
        if !self.armed {
            return hold;
        }
        match self.mode {
            rover::GUIDED => match self.guided {
                Guided::Position { e, n, speed } => self.drive_to(e, n, speed),
                Guided::Velocity { ve, vn, yaw, .. } => {
                    let s = ve.hypot(vn).min(self.cfg.vessel.u_max);
                    match yaw {
                        // ArduRover: with a yaw, the heading is the yaw and a
                        // negative north velocity means reverse
                        Some(y) if vn < 0.0 => {
                            self.reverse_mps = s;
                            (compass_to_enu(y), 0.0)
                        }
                        Some(y) => (compass_to_enu(y), s),
                        None if s > 0.05 => (vn.atan2(ve), s),
                        None => (self.vessel.state.heading, 0.0),
                    }
                }
                Guided::None => match self.keep {
                    Some((e, n)) => self.drive_to(e, n, 1.0),
                    None => hold,
                },
            },
            rover::LOITER | rover::RTL => match self.keep {
                Some((e, n)) => {
                    let s = self.cfg.cruise_mps;
                    self.drive_to(e, n, s)
                }
                None => hold,
            },
            _ => hold,
        }
    }

    fn telemetry(&mut self) {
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

    fn time_boot_ms(&self) -> u32 {
        (self.t * 1000.0) as u32
    }

    /// Builds one telemetry message by id (None for ids we do not produce).
    fn message(&mut self, id: u32) -> Option<MavMessage> {
        let s = self.vessel.state;
        let compass = enu_to_compass(s.heading);
        let (ve, vn) = self.ground_velocity();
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
                let (lat, lon) = self.reported().map_or((0, 0), |p| p.to_e7());
                MavMessage::GPS_RAW_INT(GPS_RAW_INT_DATA {
                    time_usec: (self.t * 1e6) as u64,
                    lat,
                    lon,
                    alt: 0,
                    eph: if fix { 90 } else { u16::MAX },
                    epv: if fix { 120 } else { u16::MAX },
                    vel: (s.speed * 100.0) as u16,
                    cog: ((compass.to_degrees() * 100.0).round() as u32 % 36_000) as u16,
                    fix_type: if fix {
                        GpsFixType::GPS_FIX_TYPE_3D_FIX
                    } else {
                        GpsFixType::GPS_FIX_TYPE_NO_FIX
                    },
                    satellites_visible: if fix { 12 } else { 0 },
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

    /// The GUIDED position target it drives to, m east/north (None without one).
    pub fn position_target(&self) -> Option<(f64, f64)> {
        match self.guided {
            Guided::Position { e, n, .. } if self.mode == rover::GUIDED => Some((e, n)),
            _ => None,
        }
    }

    /// A mode switch on the RC transmitter (or another ground station):
    /// not a command from us, but the HEARTBEAT shows it all the same.
    pub fn rc_mode(&mut self, mode: u32) {
        self.set_mode(mode);
    }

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

    fn param(&self, name: &str) -> Option<f32> {
        self.params.iter().find(|(n, _)| n == name).map(|(_, v)| *v)
    }

    fn param_value(&self, index: usize) -> MavMessage {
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
    fn set_mode(&mut self, mode: u32) -> MavResult {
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
                self.arrived = false;
            }
            rover::RTL => {
                self.mode = mode;
                self.keep = Some((0.0, 0.0));
                self.arrived = false;
            }
            rover::GUIDED => {
                if self.mode != rover::GUIDED {
                    self.guided = Guided::None;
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

    fn arm(&mut self, arm: bool, force: bool) -> MavResult {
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

    fn set_interval(&mut self, id: u32, interval_us: f32) -> MavResult {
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

    fn go_to(&mut self, p: LatLon, speed: Option<f64>) {
        let (e, n) = self.frame.to_local(p);
        let speed = speed.filter(|s| *s > 0.0).unwrap_or(self.cfg.cruise_mps);
        self.guided = Guided::Position { e, n, speed };
        self.arrived = false;
    }

    fn ack(&mut self, command: MavCmd, result: MavResult, to: (u8, u8)) {
        self.outbox.push(MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
            command,
            result,
            target_system: to.0,
            target_component: to.1,
            ..Default::default()
        }));
    }

    fn command(&mut self, cmd: MavCmd, p: [f32; 7], int_xy: Option<(i32, i32)>) -> MavResult {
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
                match &mut self.guided {
                    Guided::Position { speed: s, .. } if self.mode == rover::GUIDED => {
                        if speed > 0.0 {
                            *s = speed;
                        }
                        MavResult::MAV_RESULT_ACCEPTED
                    }
                    // a mode without a destination takes no speed
                    _ => MavResult::MAV_RESULT_FAILED,
                }
            }
            _ => MavResult::MAV_RESULT_UNSUPPORTED,
        }
    }

    fn streams_for(stream: MavDataStream) -> &'static [u32] {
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

    /// Handles one message from (system, component).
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
                if self.mode != rover::GUIDED {
                    self.setpoints_dropped += 1;
                    return;
                }
                let mask = sp.type_mask.bits();
                if mask & 0x7 != 0x7 {
                    let p = LatLon::from_e7(sp.lat_int, sp.lon_int);
                    if !p.is_valid() {
                        self.setpoints_dropped += 1;
                        return;
                    }
                    self.go_to(p, None);
                } else if mask & 0x38 != 0x38 {
                    self.guided = Guided::Velocity {
                        vn: sp.vx as f64,
                        ve: sp.vy as f64,
                        yaw: (mask & 0x400 == 0).then_some(sp.yaw as f64),
                        at: self.t,
                    };
                    self.arrived = false;
                } else {
                    self.setpoints_dropped += 1;
                    return;
                }
                self.setpoints_received += 1;
            }
            MavMessage::SET_POSITION_TARGET_LOCAL_NED(sp) => {
                if self.mode != rover::GUIDED {
                    self.setpoints_dropped += 1;
                    return;
                }
                let mask = sp.type_mask.bits();
                let (x, y) = self.local();
                let h = self.vessel.state.heading;
                // body frames are rotated by the compass heading
                let yaw = enu_to_compass(h);
                let body = |fwd: f64, right: f64| {
                    (
                        fwd * yaw.cos() - right * yaw.sin(),
                        fwd * yaw.sin() + right * yaw.cos(),
                    )
                };
                if mask & 0x7 != 0x7 {
                    let (n, e) = match sp.coordinate_frame {
                        MavFrame::MAV_FRAME_LOCAL_NED => (sp.x as f64, sp.y as f64),
                        MavFrame::MAV_FRAME_LOCAL_OFFSET_NED => (y + sp.x as f64, x + sp.y as f64),
                        MavFrame::MAV_FRAME_BODY_NED | MavFrame::MAV_FRAME_BODY_OFFSET_NED => {
                            let (dn, de) = body(sp.x as f64, sp.y as f64);
                            (y + dn, x + de)
                        }
                        _ => {
                            self.setpoints_dropped += 1;
                            return;
                        }
                    };
                    self.guided = Guided::Position {
                        e,
                        n,
                        speed: self.cfg.cruise_mps,
                    };
                    self.arrived = false;
                } else if mask & 0x38 != 0x38 {
                    let (vn, ve) = match sp.coordinate_frame {
                        MavFrame::MAV_FRAME_BODY_NED | MavFrame::MAV_FRAME_BODY_OFFSET_NED => {
                            body(sp.vx as f64, sp.vy as f64)
                        }
                        _ => (sp.vx as f64, sp.vy as f64),
                    };
                    self.guided = Guided::Velocity {
                        vn,
                        ve,
                        yaw: (mask & 0x400 == 0).then_some(sp.yaw as f64),
                        at: self.t,
                    };
                    self.arrived = false;
                } else {
                    self.setpoints_dropped += 1;
                    return;
                }
                self.setpoints_received += 1;
            }
            MavMessage::MISSION_ITEM_INT(m) => {
                let p = LatLon::from_e7(m.x, m.y);
                self.guided_item(m.current, p, from);
            }
            MavMessage::MISSION_ITEM(m) => {
                let p = LatLon::new(m.x as f64, m.y as f64);
                self.guided_item(m.current, p, from);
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

    fn guided_item(&mut self, current: u8, p: LatLon, from: (u8, u8)) {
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

#[cfg(test)]
mod tests {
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
        assert!(matches!(b.guided, Guided::Position { speed, .. } if speed == 1.0));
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
            msgs.iter().any(
                |m| matches!(m, MavMessage::GLOBAL_POSITION_INT(p) if p.lat == 0 && p.lon == 0)
            )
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
}
