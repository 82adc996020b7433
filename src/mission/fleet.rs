//! The control loop's port to the boats: what it reads of them and the
//! commands it sends. [`Link`] implements it for real MAVLink; tests
//! implement it with a fake fleet.

use std::path::Path;
use std::sync::Arc;

use futures_util::future::BoxFuture;
use tokio::sync::broadcast;

use crate::link::fence::FenceItem;
use crate::link::own_fence::OwnFence;
use crate::link::{CommandError, Link, LinkEvent, Setpoint, VehicleState, VehicleView};

/// A command's answer, to be awaited (owned: it can be spawned).
pub type Reply = BoxFuture<'static, Result<(), CommandError>>;

/// The boats as the mission runtime needs them.
pub trait FleetPort: Send + Sync + 'static {
    /// `sysids`' views (in that order) into `out`.
    fn views(&self, sysids: &[u8], out: &mut Vec<Option<VehicleView>>);
    /// Every boat heard.
    fn all_views(&self) -> Vec<VehicleView>;
    /// Everything known about one boat (for the rare paths: a start's
    /// readiness report).
    fn vehicle(&self, sysid: u8) -> Option<VehicleState>;
    /// Mode change, confirmed by the boat.
    fn set_mode(&self, sysid: u8, mode: u32) -> Reply;
    /// Arm or disarm, confirmed by the boat.
    fn arm(&self, sysid: u8, arm: bool) -> Reply;
    /// A guidance setpoint (not acknowledged).
    fn send_setpoint(&self, sysid: u8, sp: Setpoint);
    /// The speed for the position setpoints that follow (not acknowledged).
    fn send_guided_speed(&self, sysid: u8, speed_mps: f32);
    fn events(&self) -> broadcast::Receiver<LinkEvent>;
    /// A run's own telemetry log of `sysids`' frames, until closed.
    fn open_run_log(&self, key: i64, path: &Path, sysids: &[u8]) -> std::io::Result<()>;
    fn close_run_log(&self, key: i64);
    /// Uploads a geofence, checks its read-back and enables it.
    fn set_fence(&self, sysid: u8, fence: Vec<FenceItem>) -> Reply {
        let _ = fence;
        Box::pin(async move { Err(no_fence(sysid)) })
    }
    /// The geofence the boat has of its own, to be put back at the end.
    fn own_fence(&self, sysid: u8) -> BoxFuture<'static, Result<OwnFence, CommandError>> {
        Box::pin(async move { Err(no_fence(sysid)) })
    }
    /// Puts back the geofence the boat had (`OwnFence::default()`: none,
    /// disabled).
    fn restore_fence(&self, sysid: u8, own: OwnFence) -> Reply {
        let _ = own;
        Box::pin(async move { Err(no_fence(sysid)) })
    }

    fn view(&self, sysid: u8) -> Option<VehicleView> {
        let mut out = Vec::with_capacity(1);
        self.views(&[sysid], &mut out);
        out.pop().flatten()
    }
}

fn no_fence(sysid: u8) -> CommandError {
    CommandError::Fence {
        sysid,
        action: "upload".to_string(),
        why: "this fleet keeps no fence".to_string(),
    }
}

/// The fleet a manager and its loops share.
pub type Fleet = Arc<dyn FleetPort>;

impl FleetPort for Link {
    fn views(&self, sysids: &[u8], out: &mut Vec<Option<VehicleView>>) {
        Link::views(self, sysids, out)
    }
    fn all_views(&self) -> Vec<VehicleView> {
        Link::all_views(self)
    }
    fn vehicle(&self, sysid: u8) -> Option<VehicleState> {
        Link::vehicle(self, sysid)
    }
    fn set_mode(&self, sysid: u8, mode: u32) -> Reply {
        let link = self.clone();
        Box::pin(async move { link.set_mode(sysid, mode).await })
    }
    fn arm(&self, sysid: u8, arm: bool) -> Reply {
        let link = self.clone();
        Box::pin(async move { link.arm(sysid, arm).await })
    }
    fn send_setpoint(&self, sysid: u8, sp: Setpoint) {
        let _ = Link::send_setpoint(self, sysid, sp);
    }
    fn send_guided_speed(&self, sysid: u8, speed_mps: f32) {
        let _ = Link::send_guided_speed(self, sysid, speed_mps);
    }
    fn events(&self) -> broadcast::Receiver<LinkEvent> {
        self.subscribe()
    }
    fn open_run_log(&self, key: i64, path: &Path, sysids: &[u8]) -> std::io::Result<()> {
        Link::open_run_log(self, key, path, sysids)
    }
    fn close_run_log(&self, key: i64) {
        Link::close_run_log(self, key)
    }
    fn set_fence(&self, sysid: u8, fence: Vec<FenceItem>) -> Reply {
        let link = self.clone();
        Box::pin(async move { link.set_fence(sysid, &fence).await })
    }
    fn own_fence(&self, sysid: u8) -> BoxFuture<'static, Result<OwnFence, CommandError>> {
        let link = self.clone();
        Box::pin(async move { link.own_fence(sysid).await })
    }
    fn restore_fence(&self, sysid: u8, own: OwnFence) -> Reply {
        let link = self.clone();
        Box::pin(async move { link.restore_fence(sysid, &own).await })
    }
}
