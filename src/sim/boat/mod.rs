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

mod commands;
mod fence;
mod inbox;
mod telemetry;

use telemetry::text;

use mavlink::Message;
use mavlink::dialects::ardupilotmega::*;
use rand_chacha::ChaCha8Rng;
use rand_chacha::rand_core::SeedableRng;

use crate::geo::{LatLon, LocalFrame, compass_to_enu, enu_to_compass};
use crate::link::rover;
use crate::vessel::{Vessel, VesselParams};

/// A velocity/yaw target is dropped after this long without a new one, s.
pub const VELOCITY_TARGET_TIMEOUT_S: f64 = 3.0;
/// Force-arm magic number of MAV_CMD_COMPONENT_ARM_DISARM param2.
const FORCE_ARM: f32 = 21196.0;

/// The most points of a true track a boat keeps (about 2.8 h at 10 Hz).
pub const TRACK_POINTS: usize = 100_000;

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
    /// How its receiver errs (see [`crate::gnss`]).
    pub gnss: crate::gnss::Gnss,
    /// Keep the true track (see [`Boat::true_track`]).
    pub keep_track: bool,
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
            gnss: crate::gnss::Gnss::NONE,
            keep_track: false,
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
    /// Driven at `guided_speed` (else WP_SPEED).
    Position {
        e: f64,
        n: f64,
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
    /// The speed DO_CHANGE_SPEED (or a go-to's speed) set for position
    /// targets in this GUIDED session; None: WP_SPEED. ArduRover keeps it
    /// across new targets (its waypoint controller's speed limit) and
    /// resets it when GUIDED is entered.
    guided_speed: Option<f64>,
    /// Where LOITER/HOLD-at-target keep station.
    keep: Option<(f64, f64)>,
    arrived: bool,
    /// Where the current leg began (ArduRover's `_origin`): the finish line
    /// is across the leg at its destination.
    leg_from: (f64, f64),
    streams: Vec<Stream>,
    next_heartbeat: f64,
    params: Vec<(String, f32)>,
    outbox: Vec<MavMessage>,
    rng: ChaCha8Rng,
    /// The receiver's error now, and the true track kept.
    gnss: crate::gnss::GnssError,
    track: Vec<(f64, f64)>,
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
    /// The geofence it keeps and enforces.
    fence: fence::Fence,
}

impl Boat {
    // Long on purpose: the autopilot's initial state and ArduPilot's parameter table, field by field.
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
            // the fence: off until enabled; Rover's defaults (circle about
            // home and polygons, RTL on a breach)
            ("FENCE_ENABLE".to_string(), 0.0),
            ("FENCE_TYPE".to_string(), 6.0),
            ("FENCE_ACTION".to_string(), 1.0),
            ("FENCE_RADIUS".to_string(), 300.0),
        ];
        Boat {
            frame: LocalFrame::new(cfg.origin),
            rng: ChaCha8Rng::seed_from_u64(cfg.seed),
            gnss: crate::gnss::GnssError::new(cfg.gnss, cfg.seed),
            track: Vec::new(),
            vessel,
            t: 0.0,
            mode: rover::INITIALISING,
            armed: false,
            guided: Guided::None,
            guided_speed: None,
            keep: None,
            arrived: false,
            leg_from: (0.0, 0.0),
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
            fence: fence::Fence::default(),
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
        crate::gnss::gauss(&mut self.rng)
    }

    /// The estimated position (the EKF's: truth and the receiver's
    /// wandering error), or None before the fix.
    fn reported(&self) -> Option<LatLon> {
        if !self.gps_ok() {
            return None;
        }
        let (e, n) = self.local();
        let o = self.gnss.offset();
        Some(self.frame.to_global(e + o.x, n + o.y))
    }

    /// The raw receiver's position (the estimate's error and a report's
    /// white jitter), or None before the fix.
    fn raw_position(&mut self) -> Option<LatLon> {
        let (e, n) = self.local();
        let o = self.gnss.offset() + self.gnss.jitter();
        self.gps_ok()
            .then(|| self.frame.to_global(e + o.x, n + o.y))
    }

    /// The horizontal accuracy the receiver reports (per-axis 1σ), m: the
    /// model's, no better than a centimetre.
    pub fn accuracy_m(&self) -> f64 {
        self.cfg.gnss.sigma_m.max(0.01)
    }

    /// The true track so far, a point a control step, if the boat keeps it
    /// ([`BoatConfig::keep_track`]; at most [`TRACK_POINTS`]): a test's
    /// truth to compare the ground station's claims with.
    pub fn true_track(&self) -> &[(f64, f64)] {
        &self.track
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
        self.fence_check();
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
        self.gnss.step(dt);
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
        if self.cfg.keep_track && self.track.len() < TRACK_POINTS {
            self.track.push(self.local());
        }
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

    /// A new destination: the leg starts where the boat is (ArduRover starts
    /// it at the boat's stopping point, or at the last destination if that
    /// was reached; a ground station streaming look-ahead points sees no
    /// difference).
    pub(super) fn start_leg(&mut self) {
        self.arrived = false;
        self.leg_from = self.local();
    }

    /// ArduRover's waypoint controller, as far as a ground station can tell:
    /// a destination is reached within WP_RADIUS or once past the finish
    /// line across the leg (AR_WPNav); one behind the boat is not reached,
    /// the boat turns round to it. A reached one is kept until the boat has
    /// drifted off it.
    fn drive_to(&mut self, e: f64, n: f64, speed: f64) -> (f64, f64) {
        let (x, y) = self.local();
        let (dx, dy) = (e - x, n - y);
        let d = dx.hypot(dy);
        let bearing = dy.atan2(dx);
        if self.arrived {
            if d > 3.0 {
                self.start_leg();
            } else {
                return (self.vessel.state.heading, 0.0);
            }
        }
        let radius = self.param("WP_RADIUS").map_or(2.0, f64::from);
        let (lx, ly) = (e - self.leg_from.0, n - self.leg_from.1);
        let passed = lx.hypot(ly) > 1e-6 && -dx * lx - dy * ly > 0.0;
        if d <= radius || passed {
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
                Guided::Position { e, n } => {
                    let speed = self.guided_speed.unwrap_or(self.cfg.cruise_mps);
                    self.drive_to(e, n, speed)
                }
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
}

#[cfg(test)]
#[path = "tests.rs"]
mod tests;
