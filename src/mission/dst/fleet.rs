//! The simulated fleet of the control-plane simulation: boats that
//! answer as an ArduPilot boat does over the link's port, and hostile ones.

use std::collections::BTreeMap;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use futures_util::future::BoxFuture;
use tokio::sync::broadcast;
use tokio::time::Instant;

use crate::geo::{LatLon, LocalFrame};
use crate::link::fence::FenceItem;
use crate::link::own_fence::OwnFence;
use crate::link::{
    CommandError, LinkEvent, LinkStatus, Setpoint, VehicleState, VehicleView, rover,
};
use crate::mission::fleet::{FleetPort, Reply};

/// A command's round trip to a boat that answers, s.
const LATENCY_S: f64 = 0.05;
/// How long the link's tries take on a boat that does not answer, s.
const SILENT_S: f64 = 3.0;
/// ArduRover's EKF settles this long after boot; before, its pre-arm bit
/// flips and an arm is refused, s.
pub(super) const FLAP_S: f64 = 42.0;

#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) enum Kind {
    Good,
    /// Asks for fence item 0 again after every item: a fence transfer
    /// never ends (the link's own counter ends it; here it hangs, to prove
    /// the mission's deadline).
    FenceLooper,
    /// Takes our fence, then loops the transfer that would put its own
    /// back.
    RestoreLooper,
    /// Heard, but answers no command.
    Silent,
    /// Goes silent for good when its mission stops it (LOITER or HOLD).
    Vanisher,
    /// ArduRover after boot: pre-arm flapping, arming refused until its EKF
    /// settles.
    Flapper,
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) enum FenceOn {
    Own,
    Ours,
    Cleared,
}

pub(super) struct Boat {
    pub(super) kind: Kind,
    pub(super) view: VehicleView,
    pub(super) linked: bool,
    pub(super) fence: FenceOn,
    boot: Instant,
    pub(super) guided_armed_since: Option<Instant>,
}

/// The simulated fleet.
pub(super) struct SimFleet {
    pub(super) boats: Mutex<BTreeMap<u8, Boat>>,
    /// Every command a boat took, with when (printed with SIM_TRACE=1).
    pub(super) trace: Mutex<Vec<String>>,
    pub(super) setpoints: Mutex<Vec<(Instant, u8)>>,
    events: broadcast::Sender<LinkEvent>,
}

pub(super) fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

pub(super) const ORIGIN: LatLon = LatLon {
    lat: 47.0,
    lon: 8.0,
};

fn own_fence() -> OwnFence {
    OwnFence {
        items: vec![FenceItem::InclusionCircle {
            center: ORIGIN,
            radius_m: 500.0,
        }],
        enabled: true,
        circle_m: None,
    }
}

impl SimFleet {
    pub(super) fn new(kinds: &[Kind]) -> Arc<SimFleet> {
        let f = LocalFrame::new(ORIGIN);
        let now = Instant::now();
        let boats = kinds
            .iter()
            .enumerate()
            .map(|(i, &kind)| {
                let s = i as u8 + 1;
                let view = VehicleView {
                    system_id: s,
                    link: LinkStatus::Ok,
                    mode: rover::HOLD,
                    armed: false,
                    position: Some(f.to_global(-12.0 + 6.0 * i as f64, -5.0)),
                    velocity_north_mps: 0.0,
                    velocity_east_mps: 0.0,
                    heading_deg: Some(0.0),
                    position_age_s: 0.1,
                    heartbeat_age_s: 0.1,
                    armable: Some(true),
                    accuracy_m: Some(0.3),
                };
                let b = Boat {
                    kind,
                    view,
                    linked: true,
                    fence: FenceOn::Own,
                    boot: now,
                    guided_armed_since: None,
                };
                (s, b)
            })
            .collect();
        Arc::new(SimFleet {
            boats: Mutex::new(boats),
            trace: Mutex::new(Vec::new()),
            setpoints: Mutex::new(Vec::new()),
            events: broadcast::channel(64).0,
        })
    }

    pub(super) fn kind(&self, s: u8) -> Option<Kind> {
        lock(&self.boats).get(&s).map(|b| b.kind)
    }

    pub(super) fn reachable(&self, s: u8) -> bool {
        lock(&self.boats).get(&s).is_some_and(|b| b.linked)
    }

    pub(super) fn set_link(&self, s: u8, up: bool) {
        if let Some(b) = lock(&self.boats).get_mut(&s) {
            // a vanished boat never comes back
            if b.kind == Kind::Vanisher && !b.linked && b.view.mode != rover::GUIDED {
                return;
            }
            if b.linked != up {
                b.linked = up;
                let e = if up {
                    LinkEvent::Regained { system_id: s }
                } else {
                    LinkEvent::Lost { system_id: s }
                };
                let _ = self.events.send(e);
            }
        }
    }

    /// A command: after the round trip, `f` on the boat (or the refusal).
    fn exchange<T: Send + 'static>(
        self: &Arc<Self>,
        s: u8,
        what: &'static str,
        f: impl FnOnce(&mut Boat) -> Result<T, CommandError> + Send + 'static,
    ) -> BoxFuture<'static, Result<T, CommandError>> {
        let me = self.clone();
        Box::pin(async move {
            let kind = match lock(&me.boats).get(&s) {
                None => return Err(CommandError::UnknownVehicle(s)),
                Some(b) if !b.linked => return Err(CommandError::Lost(s)),
                Some(b) => b.kind,
            };
            if kind == Kind::Silent {
                tokio::time::sleep(Duration::from_secs_f64(SILENT_S)).await;
                return Err(CommandError::TimedOut {
                    sysid: s,
                    command: what.into(),
                    tries: 3,
                });
            }
            tokio::time::sleep(Duration::from_secs_f64(LATENCY_S)).await;
            let mut boats = lock(&me.boats);
            let b = boats.get_mut(&s).ok_or(CommandError::UnknownVehicle(s))?;
            if !b.linked {
                return Err(CommandError::Lost(s));
            }
            let r = f(b);
            b.note();
            let line = format!(
                "{:.3} vessel {s}: {what} -> mode {} armed {} ({})",
                b.boot.elapsed().as_secs_f64(),
                b.view.mode,
                b.view.armed,
                if r.is_ok() { "ok" } else { "refused" }
            );
            drop(boats);
            lock(&me.trace).push(line);
            r
        })
    }
}

impl Boat {
    fn note(&mut self) {
        let on = self.view.mode == rover::GUIDED && self.view.armed;
        match (on, self.guided_armed_since) {
            (true, None) => self.guided_armed_since = Some(Instant::now()),
            (false, Some(_)) => self.guided_armed_since = None,
            _ => {}
        }
    }

    fn settled(&self) -> bool {
        self.kind != Kind::Flapper || self.boot.elapsed().as_secs_f64() >= FLAP_S
    }
}

impl FleetPort for Arc<SimFleet> {
    fn views(&self, sysids: &[u8], out: &mut Vec<Option<VehicleView>>) {
        let boats = lock(&self.boats);
        out.clear();
        out.extend(sysids.iter().map(|s| boats.get(s).map(view_of)));
    }
    fn all_views(&self) -> Vec<VehicleView> {
        lock(&self.boats).values().map(view_of).collect()
    }
    fn vehicle(&self, _: u8) -> Option<VehicleState> {
        None
    }
    fn set_mode(&self, s: u8, mode: u32) -> Reply {
        self.exchange(s, "DO_SET_MODE", move |b| {
            b.view.mode = mode;
            if b.kind == Kind::Vanisher && (mode == rover::LOITER || mode == rover::HOLD) {
                b.linked = false;
            }
            Ok(())
        })
    }
    fn arm(&self, s: u8, arm: bool) -> Reply {
        self.exchange(s, "COMPONENT_ARM_DISARM", move |b| {
            if arm && !b.settled() {
                return Err(CommandError::Denied {
                    sysid: b.view.system_id,
                    command: "COMPONENT_ARM_DISARM".into(),
                    result: "FAILED".into(),
                    reason: Some("Arm: AHRS: not using configured AHRS type".into()),
                });
            }
            b.view.armed = arm;
            Ok(())
        })
    }
    fn send_setpoint(&self, s: u8, _: Setpoint) {
        if self.reachable(s) {
            lock(&self.setpoints).push((Instant::now(), s));
        }
    }
    fn send_guided_speed(&self, _: u8, _: f32) {}
    fn events(&self) -> broadcast::Receiver<LinkEvent> {
        self.events.subscribe()
    }
    fn open_run_log(&self, _: i64, _: &std::path::Path, _: &[u8]) -> std::io::Result<()> {
        Ok(())
    }
    fn close_run_log(&self, _: i64) {}
    fn set_fence(&self, s: u8, _: Vec<FenceItem>) -> Reply {
        if self.kind(s) == Some(Kind::FenceLooper) {
            let me = self.clone();
            return Box::pin(async move {
                // it has ours in part, and asks for item 0 for ever
                if let Some(b) = lock(&me.boats).get_mut(&s) {
                    b.fence = FenceOn::Ours;
                }
                std::future::pending().await
            });
        }
        self.exchange(s, "fence upload", |b| {
            b.fence = FenceOn::Ours;
            Ok(())
        })
    }
    fn own_fence(&self, s: u8) -> BoxFuture<'static, Result<OwnFence, CommandError>> {
        self.exchange(s, "fence download", |b| {
            Ok(match b.fence {
                FenceOn::Own => own_fence(),
                // what it has is what it has: a start must not take ours
                // for its own (the obligation says what is owed)
                FenceOn::Ours => OwnFence {
                    items: vec![FenceItem::InclusionCircle {
                        center: ORIGIN,
                        radius_m: 1.0,
                    }],
                    enabled: true,
                    circle_m: None,
                },
                FenceOn::Cleared => OwnFence::default(),
            })
        })
    }
    fn restore_fence(&self, s: u8, own: OwnFence) -> Reply {
        if matches!(self.kind(s), Some(Kind::FenceLooper | Kind::RestoreLooper)) {
            return Box::pin(std::future::pending());
        }
        self.exchange(s, "fence restore", move |b| {
            b.fence = if own == own_fence() {
                FenceOn::Own
            } else if own.items.is_empty() {
                FenceOn::Cleared
            } else {
                // a start took our fence for the boat's own
                FenceOn::Ours
            };
            Ok(())
        })
    }
}

fn view_of(b: &Boat) -> VehicleView {
    let mut v = b.view;
    if !b.linked {
        v.link = LinkStatus::Lost;
        v.heartbeat_age_s = 10.0;
    }
    if b.kind == Kind::Flapper && !b.settled() {
        // flips every 0.7 s until the EKF settles
        let t = b.boot.elapsed().as_secs_f64();
        v.armable = Some((t / 0.7) as i64 % 2 == 0);
    }
    v
}
