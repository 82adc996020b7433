//! Commands to vehicles: COMMAND_LONG / COMMAND_INT with COMMAND_ACK
//! matching, bounded retries and a typed outcome; mode and arming changes
//! confirmed from the HEARTBEAT (an ACK alone is not the truth on ArduPilot);
//! go-to; guidance setpoints; telemetry stream requests.

// REQUEST_DATA_STREAM and the *_INT frame numbers are deprecated in the
// MAVLink definitions but are what older autopilots understand: the fallback
// path uses them on purpose.
#![allow(deprecated)]

use std::time::{Duration, Instant};

use mavlink::dialects::ardupilotmega::{
    COMMAND_INT_DATA, COMMAND_LONG_DATA, MavCmd, MavDataStream, MavFrame, MavMessage, MavResult,
    PositionTargetTypemask, REQUEST_DATA_STREAM_DATA, SET_POSITION_TARGET_GLOBAL_INT_DATA,
};
use serde::Serialize;
use thiserror::Error;
use tokio::sync::mpsc;

use super::fleet::{LinkEvent, LinkStatus};
use super::{Link, Pending, lock};
use crate::geo::LatLon;

/// How a command ended.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum CommandOutcome {
    Accepted,
    /// The vehicle answered with this MAV_RESULT.
    Denied(MavResult),
    /// No COMMAND_ACK after every try.
    TimedOut,
}

/// A command that did not take effect.
#[derive(Clone, Debug, Error, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum CommandError {
    #[error("vehicle {0} is not known")]
    UnknownVehicle(u8),
    #[error("vehicle {0} is lost (no HEARTBEAT)")]
    Lost(u8),
    #[error("{command} refused by vehicle {sysid}: {result}{}", reason.as_ref().map(|r| format!(" ({r})")).unwrap_or_default())]
    Denied {
        sysid: u8,
        command: String,
        result: String,
        reason: Option<String>,
    },
    #[error("{command}: no COMMAND_ACK from vehicle {sysid} after {tries} tries")]
    TimedOut {
        sysid: u8,
        command: String,
        tries: u32,
    },
    #[error("{what} on vehicle {sysid} not confirmed by its HEARTBEAT{}", reason.as_ref().map(|r| format!(" ({r})")).unwrap_or_default())]
    NotConfirmed {
        sysid: u8,
        what: String,
        reason: Option<String>,
    },
    #[error("send failed: {0}")]
    Send(String),
    /// A mission-protocol transfer (the fence) that did not complete.
    #[error("fence {action} with vehicle {sysid}: {why}")]
    Fence {
        sysid: u8,
        action: String,
        why: String,
    },
}

/// A guidance setpoint for SET_POSITION_TARGET_GLOBAL_INT.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Setpoint {
    /// Go to (and hold at) this position: type_mask 3580. Persists on the boat.
    Position(LatLon),
    /// Velocity north/east (m/s) without yaw: type_mask 3527, so the
    /// autopilot steers along the velocity. (With a yaw, type_mask 2535,
    /// ArduRover takes a negative north component as reverse thrust: every
    /// southward course becomes driving backwards.) Expires after 3 s on
    /// ArduPilot, so keep sending.
    Velocity { north: f64, east: f64 },
}

/// type_mask: position only (ignore velocity, acceleration, yaw, yaw rate).
pub const TYPE_MASK_POSITION: u16 = 3580;
/// type_mask: velocity and yaw (ignore position, acceleration, yaw rate).
/// Not sent: ArduRover reverses on a negative north velocity with a yaw.
pub const TYPE_MASK_VELOCITY_YAW: u16 = 2535;
/// type_mask: velocity only (ignore position, acceleration, yaw, yaw rate).
pub const TYPE_MASK_VELOCITY: u16 = 3527;

fn cmd_name(c: MavCmd) -> String {
    let s = format!("{c:?}");
    s.strip_prefix("MAV_CMD_").unwrap_or(&s).to_string()
}

fn result_name(r: MavResult) -> String {
    let s = format!("{r:?}");
    s.strip_prefix("MAV_RESULT_").unwrap_or(&s).to_string()
}

/// Streams we ask for when a vehicle appears: (message id, rate factor of
/// the position rate or a fixed Hz).
const STREAMS: [(u32, Option<f64>); 5] = [
    (33, None),      // GLOBAL_POSITION_INT at the position rate
    (30, None),      // ATTITUDE at the position rate
    (1, Some(1.0)),  // SYS_STATUS
    (24, Some(1.0)), // GPS_RAW_INT
    (74, Some(2.0)), // VFR_HUD
];

impl Link {
    fn check_vehicle(&self, sysid: u8) -> Result<(), CommandError> {
        let st = lock(&self.inner.state);
        match st.fleet.get(sysid) {
            None => Err(CommandError::UnknownVehicle(sysid)),
            Some(v) if v.link == LinkStatus::Lost => Err(CommandError::Lost(sysid)),
            Some(_) => Ok(()),
        }
    }

    /// Sends a command until it is acknowledged, at most `command_tries`
    /// times `ack_timeout` apart; MAV_RESULT_IN_PROGRESS extends the wait.
    async fn command_with_ack(
        &self,
        sysid: u8,
        command: MavCmd,
        build: impl Fn(u8) -> MavMessage,
    ) -> Result<CommandOutcome, CommandError> {
        self.check_vehicle(sysid)?;
        let (tx, mut rx) = mpsc::unbounded_channel();
        lock(&self.inner.state).pending.push(Pending {
            sysid,
            command: command as u32,
            tx,
        });
        let cfg = &self.inner.cfg;
        let mut outcome = CommandOutcome::TimedOut;
        'tries: for attempt in 0..cfg.command_tries.max(1) {
            self.send(sysid, &build(attempt.min(255) as u8))?;
            let mut deadline = tokio::time::Instant::now() + cfg.ack_timeout;
            let mut extensions = 0;
            loop {
                match tokio::time::timeout_at(deadline, rx.recv()).await {
                    Ok(Some(MavResult::MAV_RESULT_IN_PROGRESS)) if extensions < 30 => {
                        extensions += 1;
                        deadline = tokio::time::Instant::now() + cfg.ack_timeout;
                    }
                    Ok(Some(MavResult::MAV_RESULT_ACCEPTED)) => {
                        outcome = CommandOutcome::Accepted;
                        break 'tries;
                    }
                    Ok(Some(r)) => {
                        outcome = CommandOutcome::Denied(r);
                        break 'tries;
                    }
                    Ok(None) | Err(_) => break,
                }
            }
        }
        drop(rx);
        lock(&self.inner.state)
            .pending
            .retain(|p| !p.tx.is_closed());
        Ok(outcome)
    }

    /// COMMAND_LONG with acknowledgement.
    pub async fn command_long(
        &self,
        sysid: u8,
        command: MavCmd,
        params: [f32; 7],
    ) -> Result<CommandOutcome, CommandError> {
        let comp = self.target_component(sysid);
        self.command_with_ack(sysid, command, |confirmation| {
            MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
                param1: params[0],
                param2: params[1],
                param3: params[2],
                param4: params[3],
                param5: params[4],
                param6: params[5],
                param7: params[6],
                command,
                target_system: sysid,
                target_component: comp,
                confirmation,
            })
        })
        .await
    }

    /// COMMAND_INT with acknowledgement (x, y = lat, lon × 1e7 in global frames).
    pub async fn command_int(
        &self,
        sysid: u8,
        command: MavCmd,
        frame: MavFrame,
        params: [f32; 4],
        (x, y, z): (i32, i32, f32),
    ) -> Result<CommandOutcome, CommandError> {
        let comp = self.target_component(sysid);
        self.command_with_ack(sysid, command, |_| {
            MavMessage::COMMAND_INT(COMMAND_INT_DATA {
                param1: params[0],
                param2: params[1],
                param3: params[2],
                param4: params[3],
                x,
                y,
                z,
                command,
                target_system: sysid,
                target_component: comp,
                frame,
                current: 0,
                autocontinue: 0,
            })
        })
        .await
    }

    fn target_component(&self, sysid: u8) -> u8 {
        lock(&self.inner.state)
            .fleet
            .get(sysid)
            .map_or(1, |v| v.component_id)
    }

    /// Turns an outcome into `Ok` or an error naming the command and, for a
    /// refusal, the vehicle's reason (its STATUSTEXT during the command).
    fn accepted(
        &self,
        sysid: u8,
        command: MavCmd,
        outcome: CommandOutcome,
        reason: Option<String>,
    ) -> Result<(), CommandError> {
        match outcome {
            CommandOutcome::Accepted => Ok(()),
            CommandOutcome::Denied(r) => Err(CommandError::Denied {
                sysid,
                command: cmd_name(command),
                result: result_name(r),
                reason,
            }),
            CommandOutcome::TimedOut => Err(CommandError::TimedOut {
                sysid,
                command: cmd_name(command),
                tries: self.inner.cfg.command_tries,
            }),
        }
    }

    /// Waits until `ok(vehicle)` holds, for at most the confirm timeout.
    /// Waits for a HEARTBEAT heard after `since` that shows `ok`: the table
    /// may still show a state from before a command in flight (ours or
    /// another station's), so an older one proves nothing.
    async fn confirm(
        &self,
        sysid: u8,
        since: Instant,
        ok: impl Fn(&super::VehicleState) -> bool,
    ) -> bool {
        let deadline = Instant::now() + self.inner.cfg.confirm_timeout;
        loop {
            if self
                .vehicle(sysid)
                .is_some_and(|v| v.last_heartbeat >= since && ok(&v))
            {
                return true;
            }
            if Instant::now() >= deadline {
                return false;
            }
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    }

    /// Collects the vehicle's STATUSTEXTs while `f` runs; returns the last.
    async fn with_reason<T>(
        &self,
        sysid: u8,
        f: impl std::future::Future<Output = T>,
    ) -> (T, Option<String>) {
        let mut events = self.subscribe();
        let heard = |l: &Self| l.vehicle(sysid).map_or(0, |v| v.statustexts);
        let before = heard(self);
        let out = f.await;
        // (a text repeated within the events' window is no event: then the
        // vehicle's last one, if it sent any meanwhile)
        let mut reason = (heard(self) != before)
            .then(|| self.vehicle(sysid).and_then(|v| v.last_statustext))
            .flatten();
        while let Ok(e) = events.try_recv() {
            if let LinkEvent::StatusText {
                system_id, text, ..
            } = e
                && system_id == sysid
            {
                reason = Some(text);
            }
        }
        (out, reason)
    }

    /// Sets a custom mode (Rover mode number) and waits for the HEARTBEAT to show it.
    pub async fn set_mode(&self, sysid: u8, mode: u32) -> Result<(), CommandError> {
        let what = super::rover::name(mode)
            .map_or_else(|| format!("mode {mode}"), |n| format!("mode {n}"));
        let params = [1.0, mode as f32, 0.0, 0.0, 0.0, 0.0, 0.0];
        self.confirmed_command(sysid, MavCmd::MAV_CMD_DO_SET_MODE, params, what, |v| {
            v.mode == mode
        })
        .await
    }

    /// Arms (true) or disarms (false), confirmed from the HEARTBEAT's armed bit.
    pub async fn arm(&self, sysid: u8, arm: bool) -> Result<(), CommandError> {
        let what = if arm { "arming" } else { "disarming" }.to_string();
        let params = [if arm { 1.0 } else { 0.0 }, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
        self.confirmed_command(
            sysid,
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            params,
            what,
            |v| v.armed == arm,
        )
        .await
    }

    /// A COMMAND_LONG whose effect shows in the HEARTBEAT: skipped if
    /// `done` already holds, acknowledged, then confirmed; a failure carries
    /// the vehicle's STATUSTEXT.
    async fn confirmed_command(
        &self,
        sysid: u8,
        cmd: MavCmd,
        params: [f32; 7],
        what: String,
        done: impl Fn(&super::VehicleState) -> bool,
    ) -> Result<(), CommandError> {
        // always sent, even when the table already shows it: the table may
        // be a HEARTBEAT behind a mode change in flight
        let (outcome, reason) = self
            .with_reason(sysid, self.command_long(sysid, cmd, params))
            .await;
        self.accepted(sysid, cmd, outcome?, reason.clone())?;
        let acked = Instant::now();
        let (ok, later) = self
            .with_reason(sysid, self.confirm(sysid, acked, &done))
            .await;
        if ok {
            Ok(())
        } else {
            Err(CommandError::NotConfirmed {
                sysid,
                what,
                reason: later.or(reason),
            })
        }
    }

    /// "Send the boat here": MAV_CMD_DO_REPOSITION (switches to GUIDED),
    /// then, for a speed, MAV_CMD_DO_CHANGE_SPEED. The speed is never put
    /// in the reposition itself: ArduRover refuses a reposition with a
    /// speed from a boat not yet in GUIDED (FAILED, and the boat is left
    /// GUIDED and holding), so a go-to from LOITER with a speed failed.
    pub async fn reposition(
        &self,
        sysid: u8,
        to: LatLon,
        speed_mps: f32,
    ) -> Result<(), CommandError> {
        let cmd = MavCmd::MAV_CMD_DO_REPOSITION;
        let (lat, lon) = to.to_e7();
        let (outcome, reason) = self
            .with_reason(
                sysid,
                self.command_int(
                    sysid,
                    cmd,
                    MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                    [-1.0, 1.0, 0.0, f32::NAN],
                    (lat, lon, 0.0),
                ),
            )
            .await;
        self.accepted(sysid, cmd, outcome?, reason)?;
        if speed_mps > 0.0 {
            let cmd = MavCmd::MAV_CMD_DO_CHANGE_SPEED;
            let (outcome, reason) = self
                .with_reason(
                    sysid,
                    self.command_long(sysid, cmd, [1.0, speed_mps, -1.0, 0.0, 0.0, 0.0, 0.0]),
                )
                .await;
            self.accepted(sysid, cmd, outcome?, reason)?;
        }
        Ok(())
    }

    /// One guidance setpoint (no acknowledgement; setpoints outside GUIDED
    /// are dropped by the boat, so callers check the mode).
    pub fn send_setpoint(&self, sysid: u8, sp: Setpoint) -> Result<(), CommandError> {
        let comp = self.target_component(sysid);
        let mut m = SET_POSITION_TARGET_GLOBAL_INT_DATA {
            target_system: sysid,
            target_component: comp,
            coordinate_frame: MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
            ..Default::default()
        };
        match sp {
            Setpoint::Position(p) => {
                let (lat, lon) = p.to_e7();
                m.lat_int = lat;
                m.lon_int = lon;
                m.type_mask = PositionTargetTypemask::from_bits_truncate(TYPE_MASK_POSITION);
            }
            Setpoint::Velocity { north, east } => {
                m.vx = north as f32;
                m.vy = east as f32;
                m.type_mask = PositionTargetTypemask::from_bits_truncate(TYPE_MASK_VELOCITY);
            }
        }
        self.send(sysid, &MavMessage::SET_POSITION_TARGET_GLOBAL_INT(m))
    }

    /// The speed for position setpoints: MAV_CMD_DO_CHANGE_SPEED (ground
    /// speed, m/s), sent like a setpoint, without waiting for its
    /// acknowledgement. In GUIDED, ArduRover's waypoint controller keeps it
    /// for every later position target until GUIDED is entered again; the
    /// caller re-sends it now and then, so one lost datagram costs little.
    pub fn send_guided_speed(&self, sysid: u8, speed_mps: f32) -> Result<(), CommandError> {
        let comp = self.target_component(sysid);
        self.send(
            sysid,
            &MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
                param1: 1.0,
                param2: speed_mps,
                param3: -1.0,
                command: MavCmd::MAV_CMD_DO_CHANGE_SPEED,
                target_system: sysid,
                target_component: comp,
                ..Default::default()
            }),
        )
    }

    /// Asks a vehicle for its telemetry with MAV_CMD_SET_MESSAGE_INTERVAL;
    /// falls back to REQUEST_DATA_STREAM if a request is refused or unanswered.
    pub async fn request_streams(&self, sysid: u8) -> Result<(), CommandError> {
        let pos_hz = self.inner.cfg.position_rate_hz.max(0.1);
        let mut refused = false;
        for (id, hz) in STREAMS {
            let hz = hz.unwrap_or(pos_hz);
            let interval_us = (1e6 / hz) as f32;
            match self
                .command_long(
                    sysid,
                    MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
                    [id as f32, interval_us, 0.0, 0.0, 0.0, 0.0, 0.0],
                )
                .await?
            {
                CommandOutcome::Accepted => {}
                _ => {
                    refused = true;
                    break;
                }
            }
        }
        if refused {
            tracing::info!(
                sysid,
                "SET_MESSAGE_INTERVAL refused; falling back to REQUEST_DATA_STREAM"
            );
            let comp = self.target_component(sysid);
            for (stream, hz) in [
                (MavDataStream::MAV_DATA_STREAM_POSITION, pos_hz),
                (MavDataStream::MAV_DATA_STREAM_EXTRA1, pos_hz),
                (MavDataStream::MAV_DATA_STREAM_EXTENDED_STATUS, 1.0),
                (MavDataStream::MAV_DATA_STREAM_EXTRA2, 2.0),
            ] {
                self.send(
                    sysid,
                    &MavMessage::REQUEST_DATA_STREAM(REQUEST_DATA_STREAM_DATA {
                        req_message_rate: hz.round().max(1.0) as u16,
                        target_system: sysid,
                        target_component: comp,
                        req_stream_id: stream,
                        start_stop: 1,
                    }),
                )?;
            }
        }
        Ok(())
    }
}
