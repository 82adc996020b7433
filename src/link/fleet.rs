//! Live state of every vehicle heard, keyed by MAVLink system id, built from
//! the telemetry it sends; and the events the link publishes.

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use mavlink::dialects::ardupilotmega::{MavAutopilot, MavMessage, MavModeFlag, MavType};
use serde::Serialize;

use crate::geo::LatLon;

use super::ardupilot::rover;

/// Whether the vehicle is being heard.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, utoipa::ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum LinkStatus {
    Ok,
    Lost,
}

/// Everything known about one vehicle.
#[derive(Clone, Debug, Serialize, utoipa::ToSchema)]
pub struct VehicleState {
    pub system_id: u8,
    /// The component that sends the vehicle's HEARTBEAT (the autopilot).
    pub component_id: u8,
    /// MAV_TYPE number and name (11 SURFACE_BOAT, 10 GROUND_ROVER, …).
    pub vehicle_type: u8,
    pub vehicle_type_name: String,
    pub autopilot: u8,
    pub autopilot_name: String,
    /// HEARTBEAT.custom_mode and, for ArduPilot Rover, its name.
    pub mode: u32,
    pub mode_name: Option<String>,
    pub armed: bool,
    /// MAV_STATE number.
    pub system_status: u8,
    /// None until the vehicle reports a real position (not 0, 0).
    pub position: Option<LatLon>,
    /// Altitude above home, m.
    pub relative_alt_m: f64,
    /// Velocity over ground, m/s, north and east.
    pub velocity_north_mps: f64,
    pub velocity_east_mps: f64,
    /// Heading, degrees from north, clockwise.
    pub heading_deg: Option<f64>,
    pub groundspeed_mps: Option<f64>,
    pub throttle_pct: Option<u16>,
    pub battery_voltage_v: Option<f64>,
    pub battery_remaining_pct: Option<i8>,
    /// GPS_FIX_TYPE number (0 none … 3 3D, 4 DGPS, 5/6 RTK).
    pub gps_fix: Option<u8>,
    pub satellites: Option<u8>,
    /// The receiver's horizontal accuracy (GPS_RAW_INT.h_acc; taken as a
    /// per-axis 1σ), m; None when it does not say.
    pub accuracy_m: Option<f64>,
    pub link: LinkStatus,
    /// Seconds since the last HEARTBEAT, at the time of the snapshot.
    pub heartbeat_age_s: f64,
    /// Frames received from this system and frames missed (sequence gaps).
    pub packets_received: u64,
    pub packets_lost: u64,
    pub last_statustext: Option<String>,
    /// STATUSTEXTs heard from it (every one, events or not).
    pub statustexts: u64,
    /// Where its frames come from (endpoint and address).
    pub address: String,
    /// Seconds since the last position report (GLOBAL_POSITION_INT), at the
    /// time of the snapshot; infinite before the first.
    pub position_age_s: f64,
    /// Whether it can be armed, and why not.
    pub readiness: Readiness,
    /// The link is lost: mode, armed, speed, battery and position are the
    /// last ones heard, not the boat's state now.
    pub stale: bool,
    #[serde(skip)]
    pub(crate) last_heartbeat: Instant,
    #[serde(skip)]
    pub(crate) last_position: Option<Instant>,
}

/// How long a pre-arm failure the autopilot reported counts (ArduPilot
/// repeats them every 30 s while they last).
pub const PREARM_REASON_S: f64 = 35.0;
/// Reasons kept at most.
const MAX_REASONS: usize = 8;

/// Whether a vehicle can be armed, and why not: ArduPilot's pre-arm check
/// state (SYS_STATUS' MAV_SYS_STATUS_PREARM_CHECK sensor: healthy when the
/// checks pass), the failures it reported (STATUSTEXT "PreArm: …" and
/// "Arm: …"), and the unhealthy sensors.
#[derive(Clone, Debug, Default, PartialEq, Serialize, utoipa::ToSchema)]
pub struct Readiness {
    /// None until the autopilot says (no SYS_STATUS with the pre-arm bit).
    pub armable: Option<bool>,
    /// The failures reported in the last [`PREARM_REASON_S`], newest last.
    pub reasons: Vec<String>,
    /// Sensors enabled but not healthy (SYS_STATUS), by name.
    pub unhealthy: Vec<String>,
    /// The estimator has a good absolute horizontal position
    /// (EKF_STATUS_REPORT); None until it reports.
    pub ekf_position_ok: Option<bool>,
    #[serde(skip)]
    reported: Vec<(Instant, String)>,
}

impl Readiness {
    fn note_text(&mut self, text: &str, now: Instant) {
        let reason = text
            .strip_prefix("PreArm: ")
            .or_else(|| text.strip_prefix("Arm: "));
        if let Some(r) = reason {
            self.reported.retain(|(_, t)| t != r);
            self.reported.push((now, r.to_string()));
            if self.reported.len() > MAX_REASONS {
                self.reported.remove(0);
            }
        }
    }

    fn note_status(&mut self, s: &mavlink::dialects::ardupilotmega::SYS_STATUS_DATA) {
        use mavlink::dialects::ardupilotmega::MavSysStatusSensor as S;
        if s.onboard_control_sensors_present
            .contains(S::MAV_SYS_STATUS_PREARM_CHECK)
        {
            let ok = s
                .onboard_control_sensors_health
                .contains(S::MAV_SYS_STATUS_PREARM_CHECK);
            self.armable = Some(ok);
            if ok {
                self.reported.clear();
            }
        }
        let bad = s.onboard_control_sensors_enabled & !s.onboard_control_sensors_health;
        self.unhealthy = bad
            .iter_names()
            .filter(|(_, f)| *f != S::MAV_SYS_STATUS_PREARM_CHECK)
            .map(|(n, _)| n.trim_start_matches("MAV_SYS_STATUS_").to_string())
            .collect();
    }

    /// The reasons still current at `now`.
    fn refresh(&mut self, now: Instant) {
        self.reported
            .retain(|(t, _)| now.saturating_duration_since(*t).as_secs_f64() <= PREARM_REASON_S);
        self.reasons = self.reported.iter().map(|(_, r)| r.clone()).collect();
    }

    fn note_ekf(&mut self, r: &mavlink::dialects::ardupilotmega::EKF_STATUS_REPORT_DATA) {
        use mavlink::dialects::ardupilotmega::EkfStatusFlags as F;
        let good = F::EKF_ATTITUDE | F::EKF_POS_HORIZ_ABS;
        self.ekf_position_ok = Some(
            r.flags.contains(good)
                && !r
                    .flags
                    .intersects(F::EKF_CONST_POS_MODE | F::EKF_GPS_GLITCHING),
        );
    }

    /// Why it cannot arm, in a line (empty when nothing is known).
    pub fn why_not(&self) -> String {
        let mut parts = self.reasons.clone();
        if parts.is_empty() && !self.unhealthy.is_empty() {
            parts.push(format!("unhealthy: {}", self.unhealthy.join(", ")));
        }
        if parts.is_empty() && self.ekf_position_ok == Some(false) {
            parts.push("EKF: no position estimate yet".into());
        }
        parts.join("; ")
    }
}

impl VehicleState {
    /// This vehicle as seen at `now`: ages, current pre-arm reasons, stale.
    pub fn at(&self, now: Instant) -> VehicleState {
        let mut v = self.clone();
        v.heartbeat_age_s = now
            .saturating_duration_since(v.last_heartbeat)
            .as_secs_f64();
        v.position_age_s = v.last_position.map_or(f64::INFINITY, |t| {
            now.saturating_duration_since(t).as_secs_f64()
        });
        v.readiness.refresh(now);
        v.stale = v.link == LinkStatus::Lost;
        v
    }

    /// Position as local metres is the caller's business; this is the raw
    /// link quality: lost / (received + lost).
    pub fn loss_ratio(&self) -> f64 {
        let total = self.packets_received + self.packets_lost;
        if total == 0 {
            0.0
        } else {
            self.packets_lost as f64 / total as f64
        }
    }
}

/// The few facts of a vehicle the control loop reads every tick: `Copy`, so
/// a tick takes its boats without cloning strings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VehicleView {
    pub system_id: u8,
    pub link: LinkStatus,
    /// HEARTBEAT.custom_mode.
    pub mode: u32,
    pub armed: bool,
    pub position: Option<LatLon>,
    pub velocity_north_mps: f64,
    pub velocity_east_mps: f64,
    /// Degrees from north, clockwise.
    pub heading_deg: Option<f64>,
    /// Seconds since the last position report; infinite before the first.
    pub position_age_s: f64,
    /// Seconds since the last HEARTBEAT.
    pub heartbeat_age_s: f64,
    /// The autopilot's pre-arm state (None: it does not say).
    pub armable: Option<bool>,
    /// The receiver's horizontal accuracy, m (None: it does not say).
    pub accuracy_m: Option<f64>,
}

impl VehicleView {
    pub fn link_ok(&self) -> bool {
        self.link == LinkStatus::Ok
    }

    /// The mode's name for people (ArduPilot Rover's table), or its number.
    pub fn mode_label(&self) -> String {
        rover::name(self.mode).map_or_else(|| self.mode.to_string(), str::to_string)
    }
}

impl VehicleState {
    /// The control loop's view of this vehicle at `now`.
    pub fn view(&self, now: Instant) -> VehicleView {
        VehicleView {
            system_id: self.system_id,
            link: self.link,
            mode: self.mode,
            armed: self.armed,
            position: self.position,
            velocity_north_mps: self.velocity_north_mps,
            velocity_east_mps: self.velocity_east_mps,
            heading_deg: self.heading_deg,
            position_age_s: self.last_position.map_or(f64::INFINITY, |t| {
                now.saturating_duration_since(t).as_secs_f64()
            }),
            heartbeat_age_s: now
                .saturating_duration_since(self.last_heartbeat)
                .as_secs_f64(),
            armable: self.readiness.armable,
            accuracy_m: self.accuracy_m,
        }
    }
}

/// What the link tells its subscribers.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(tag = "event", rename_all = "snake_case")]
pub enum LinkEvent {
    Appeared {
        system_id: u8,
        vehicle_type: u8,
        autopilot: u8,
        address: String,
    },
    Lost {
        system_id: u8,
    },
    Regained {
        system_id: u8,
    },
    ModeChanged {
        system_id: u8,
        from: u32,
        to: u32,
        name: Option<String>,
    },
    ArmedChanged {
        system_id: u8,
        armed: bool,
    },
    StatusText {
        system_id: u8,
        severity: u8,
        text: String,
    },
    /// A second source claimed a known system id; its frames are ignored.
    SysidConflict {
        system_id: u8,
        known: String,
        claimed_by: String,
    },
    /// Frames from this address were refused by the endpoint's signing
    /// (reported once per address and reason; every one is counted).
    Rejected {
        system_id: u8,
        address: String,
        reason: super::signing::Rejection,
    },
    /// A system id is now heard from another address (its old one was
    /// silent for the link timeout): replies go to the new one.
    RouteMoved {
        system_id: u8,
        from: String,
        to: String,
    },
    /// Reports of `kind` held back during the last window (too many, or
    /// repeats): how many, from how many sources (`sources_at_least`: more
    /// than could be counted).
    Suppressed {
        kind: String,
        count: u64,
        sources: usize,
        sources_at_least: bool,
        window_s: f64,
    },
}

/// Frame-sequence bookkeeping per (system, component).
#[derive(Clone, Copy, Debug, Default)]
struct SeqTrack {
    last: Option<u8>,
}

/// The table of vehicles.
#[derive(Debug, Default)]
pub struct Fleet {
    vehicles: BTreeMap<u8, VehicleState>,
    seq: BTreeMap<(u8, u8), SeqTrack>,
}

fn is_vehicle(t: MavType, a: MavAutopilot) -> bool {
    !matches!(
        t,
        MavType::MAV_TYPE_GCS
            | MavType::MAV_TYPE_ONBOARD_CONTROLLER
            | MavType::MAV_TYPE_GIMBAL
            | MavType::MAV_TYPE_ADSB
            | MavType::MAV_TYPE_CAMERA
            | MavType::MAV_TYPE_ANTENNA_TRACKER
    ) && a != MavAutopilot::MAV_AUTOPILOT_INVALID
}

fn type_name(t: MavType) -> String {
    let s = format!("{t:?}");
    s.strip_prefix("MAV_TYPE_").unwrap_or(&s).to_string()
}

fn autopilot_name(a: MavAutopilot) -> String {
    let s = format!("{a:?}");
    s.strip_prefix("MAV_AUTOPILOT_").unwrap_or(&s).to_string()
}

impl Fleet {
    pub fn get(&self, sysid: u8) -> Option<&VehicleState> {
        self.vehicles.get(&sysid)
    }

    pub fn iter(&self) -> impl Iterator<Item = &VehicleState> {
        self.vehicles.values()
    }

    pub fn contains(&self, sysid: u8) -> bool {
        self.vehicles.contains_key(&sysid)
    }

    /// Every vehicle, with `heartbeat_age_s` filled in for `now`.
    pub fn snapshot(&self, now: Instant) -> Vec<VehicleState> {
        self.vehicles.values().map(|v| v.at(now)).collect()
    }

    /// Counts a frame's sequence number (any message of a known or unknown
    /// system): gaps are lost frames.
    pub fn count_sequence(&mut self, sysid: u8, compid: u8, seq: u8) {
        let t = self.seq.entry((sysid, compid)).or_default();
        let lost = match t.last {
            Some(last) => seq.wrapping_sub(last).wrapping_sub(1) as u64,
            None => 0,
        };
        t.last = Some(seq);
        if let Some(v) = self.vehicles.get_mut(&sysid) {
            v.packets_received += 1;
            // a gap of more than half the sequence space is a reordering or
            // a restart, not 200 lost frames
            if lost < 128 {
                v.packets_lost += lost;
            }
        }
    }

    /// Applies one message; returns the events it causes.
    // Long on purpose: one arm per telemetry message folded into the vehicle table: the table reads best whole.
    pub fn apply(
        &mut self,
        sysid: u8,
        compid: u8,
        msg: &MavMessage,
        address: &str,
        now: Instant,
        events: &mut Vec<LinkEvent>,
    ) {
        if let MavMessage::HEARTBEAT(hb) = msg {
            if !is_vehicle(hb.mavtype, hb.autopilot) {
                return;
            }
            let armed = hb
                .base_mode
                .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED);
            match self.vehicles.get_mut(&sysid) {
                None => {
                    self.vehicles.insert(
                        sysid,
                        VehicleState {
                            system_id: sysid,
                            component_id: compid,
                            vehicle_type: hb.mavtype as u8,
                            vehicle_type_name: type_name(hb.mavtype),
                            autopilot: hb.autopilot as u8,
                            autopilot_name: autopilot_name(hb.autopilot),
                            mode: hb.custom_mode,
                            mode_name: rover::name(hb.custom_mode).map(str::to_string),
                            armed,
                            system_status: hb.system_status as u8,
                            position: None,
                            relative_alt_m: 0.0,
                            velocity_north_mps: 0.0,
                            velocity_east_mps: 0.0,
                            heading_deg: None,
                            groundspeed_mps: None,
                            throttle_pct: None,
                            battery_voltage_v: None,
                            battery_remaining_pct: None,
                            gps_fix: None,
                            satellites: None,
                            accuracy_m: None,
                            link: LinkStatus::Ok,
                            heartbeat_age_s: 0.0,
                            packets_received: 1,
                            packets_lost: 0,
                            last_statustext: None,
                            statustexts: 0,
                            address: address.to_string(),
                            position_age_s: f64::INFINITY,
                            readiness: Readiness::default(),
                            stale: false,
                            last_heartbeat: now,
                            last_position: None,
                        },
                    );
                    events.push(LinkEvent::Appeared {
                        system_id: sysid,
                        vehicle_type: hb.mavtype as u8,
                        autopilot: hb.autopilot as u8,
                        address: address.to_string(),
                    });
                }
                Some(v) => {
                    if compid != v.component_id {
                        return;
                    }
                    v.last_heartbeat = now;
                    v.address = address.to_string();
                    if v.link == LinkStatus::Lost {
                        v.link = LinkStatus::Ok;
                        events.push(LinkEvent::Regained { system_id: sysid });
                    }
                    if v.mode != hb.custom_mode {
                        events.push(LinkEvent::ModeChanged {
                            system_id: sysid,
                            from: v.mode,
                            to: hb.custom_mode,
                            name: rover::name(hb.custom_mode).map(str::to_string),
                        });
                        v.mode = hb.custom_mode;
                        v.mode_name = rover::name(hb.custom_mode).map(str::to_string);
                    }
                    if v.armed != armed {
                        v.armed = armed;
                        events.push(LinkEvent::ArmedChanged {
                            system_id: sysid,
                            armed,
                        });
                    }
                    v.system_status = hb.system_status as u8;
                    v.vehicle_type = hb.mavtype as u8;
                }
            }
            return;
        }
        let Some(v) = self.vehicles.get_mut(&sysid) else {
            return;
        };
        if compid != v.component_id && !matches!(msg, MavMessage::STATUSTEXT(_)) {
            return;
        }
        match msg {
            MavMessage::GLOBAL_POSITION_INT(p) => {
                let ll = LatLon::from_e7(p.lat, p.lon);
                v.position = ll.is_valid().then_some(ll);
                v.last_position = Some(now);
                v.relative_alt_m = p.relative_alt as f64 / 1000.0;
                v.velocity_north_mps = p.vx as f64 / 100.0;
                v.velocity_east_mps = p.vy as f64 / 100.0;
                if p.hdg != u16::MAX {
                    v.heading_deg = Some(p.hdg as f64 / 100.0);
                }
            }
            MavMessage::ATTITUDE(a) if v.heading_deg.is_none() => {
                v.heading_deg = Some((a.yaw as f64).to_degrees().rem_euclid(360.0));
            }
            MavMessage::EKF_STATUS_REPORT(r) => v.readiness.note_ekf(r),
            MavMessage::SYS_STATUS(s) => {
                v.readiness.note_status(s);
                if s.voltage_battery != u16::MAX {
                    v.battery_voltage_v = Some(s.voltage_battery as f64 / 1000.0);
                }
                if s.battery_remaining >= 0 {
                    v.battery_remaining_pct = Some(s.battery_remaining);
                }
            }
            MavMessage::GPS_RAW_INT(g) => {
                v.gps_fix = Some(g.fix_type as u8);
                if g.satellites_visible != u8::MAX {
                    v.satellites = Some(g.satellites_visible);
                }
                // h_acc is a MAVLink 2 extension: 0 from an autopilot that
                // does not fill it (or a MAVLink 1 frame) means unknown;
                // no fix, no accuracy
                v.accuracy_m = (g.h_acc > 0 && g.fix_type as u8 >= 3)
                    .then(|| (f64::from(g.h_acc) / 1000.0).min(1000.0));
            }
            MavMessage::VFR_HUD(h) => {
                v.groundspeed_mps = Some(h.groundspeed as f64);
                v.throttle_pct = Some(h.throttle);
            }
            MavMessage::STATUSTEXT(s) => {
                let text = s
                    .text
                    .to_str()
                    .unwrap_or("")
                    .trim_end_matches('\0')
                    .to_string();
                v.last_statustext = Some(text.clone());
                v.statustexts += 1;
                v.readiness.note_text(&text, now);
                events.push(LinkEvent::StatusText {
                    system_id: sysid,
                    severity: s.severity as u8,
                    text,
                });
            }
            _ => {}
        }
    }

    /// Marks vehicles not heard for `timeout` as lost.
    pub fn check_timeouts(&mut self, now: Instant, timeout: Duration, events: &mut Vec<LinkEvent>) {
        for v in self.vehicles.values_mut() {
            if v.link == LinkStatus::Ok && now.saturating_duration_since(v.last_heartbeat) > timeout
            {
                v.link = LinkStatus::Lost;
                events.push(LinkEvent::Lost {
                    system_id: v.system_id,
                });
            }
        }
    }
}
