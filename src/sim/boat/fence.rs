//! The boat's geofence, as ArduPilot Rover keeps and enforces it: uploaded,
//! read back and cleared over the mission protocol (`mission_type` FENCE),
//! turned on by FENCE_ENABLE or MAV_CMD_DO_FENCE_ENABLE, checked every
//! step while armed; a breach is reported (STATUSTEXT, FENCE_STATUS) and
//! FENCE_ACTION taken (0 report only, 1 RTL, 2 HOLD, 3 SmartRTL — RTL here
//! —, 4 SmartRTL or HOLD — HOLD here). FENCE_TYPE bit 4 enforces the
//! uploaded polygons and circles, bit 2 the circle of FENCE_RADIUS about
//! home.

use mavlink::dialects::ardupilotmega::*;

use super::telemetry::text;
use super::{Boat, failsafe_mode};
use crate::link::fence::{self, FenceItem, MAX_FENCE_ITEMS};

/// The fence's state on the boat.
#[derive(Default)]
pub(super) struct Fence {
    /// What is stored (what a download returns).
    items: Vec<FenceItem>,
    /// An upload under way: the count announced, the items so far, who sends.
    upload: Option<(usize, Vec<MISSION_ITEM_INT_DATA>, (u8, u8))>,
    /// Outside the fence at the last check.
    pub(super) breached: bool,
    pub(super) breach_count: u16,
    pub(super) breach_time_ms: u32,
}

const FENCE: MavMissionType = MavMissionType::MAV_MISSION_TYPE_FENCE;

impl Boat {
    /// How many times the boat has breached its fence.
    pub fn fence_breaches(&self) -> u16 {
        self.fence.breach_count
    }

    fn mission_ack(&mut self, to: (u8, u8), result: MavMissionResult) {
        self.outbox.push(MavMessage::MISSION_ACK(MISSION_ACK_DATA {
            target_system: to.0,
            target_component: to.1,
            mavtype: result,
            mission_type: FENCE,
            ..Default::default()
        }));
    }

    fn request_item(&mut self, to: (u8, u8), seq: usize) {
        self.outbox
            .push(MavMessage::MISSION_REQUEST_INT(MISSION_REQUEST_INT_DATA {
                seq: seq as u16,
                target_system: to.0,
                target_component: to.1,
                mission_type: FENCE,
            }));
    }

    /// MISSION_COUNT for the fence: an upload starts (a new count restarts it).
    pub(super) fn fence_count(&mut self, from: (u8, u8), count: u16) {
        let n = count as usize;
        if n > MAX_FENCE_ITEMS {
            self.fence.upload = None;
            return self.mission_ack(from, MavMissionResult::MAV_MISSION_NO_SPACE);
        }
        if n == 0 {
            self.fence.upload = None;
            self.fence.items.clear();
            return self.mission_ack(from, MavMissionResult::MAV_MISSION_ACCEPTED);
        }
        self.fence.upload = Some((n, Vec::with_capacity(n), from));
        self.request_item(from, 0);
    }

    /// MISSION_ITEM_INT for the fence: the next item of the upload is kept
    /// and the one after asked for; the last checks and stores the fence.
    pub(super) fn fence_item(&mut self, from: (u8, u8), item: &MISSION_ITEM_INT_DATA) {
        let Some((n, got, by)) = self.fence.upload.as_mut() else {
            return self.mission_ack(from, MavMissionResult::MAV_MISSION_DENIED);
        };
        let (n, by) = (*n, *by);
        if from != by {
            return self.mission_ack(from, MavMissionResult::MAV_MISSION_DENIED);
        }
        if item.seq as usize != got.len() {
            // a repeat or one ahead: ask again for the one wanted
            let want = got.len();
            return self.request_item(from, want);
        }
        got.push(item.clone());
        let have = got.len();
        if have < n {
            return self.request_item(from, have);
        }
        let (_, got, _) = self.fence.upload.take().expect("an upload");
        match fence::decode(&got) {
            Ok(items) => {
                // as ArduRover 4.5.7 does: a circle-only fence uploaded over
                // one with a polygon is accepted and leaves no fence at all
                // (cleared first, then uploaded, it is kept)
                let polygon = |i: &FenceItem| {
                    matches!(i, FenceItem::Inclusion { .. } | FenceItem::Exclusion { .. })
                };
                let over_polygon = self.fence.items.iter().any(polygon);
                let circles_only = !items.is_empty() && !items.iter().any(polygon);
                self.fence.items = if over_polygon && circles_only {
                    Vec::new()
                } else {
                    items
                };
                self.mission_ack(from, MavMissionResult::MAV_MISSION_ACCEPTED);
            }
            Err(e) => {
                self.outbox.push(text(
                    MavSeverity::MAV_SEVERITY_WARNING,
                    &format!("Fence upload refused: {e}"),
                ));
                self.mission_ack(from, MavMissionResult::MAV_MISSION_INVALID);
            }
        }
    }

    /// MISSION_REQUEST_LIST for the fence: its item count.
    pub(super) fn fence_list(&mut self, from: (u8, u8)) {
        let count = fence::encode(&self.fence.items, from).len() as u16;
        self.outbox
            .push(MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
                count,
                target_system: from.0,
                target_component: from.1,
                mission_type: FENCE,
                ..Default::default()
            }));
    }

    /// MISSION_REQUEST_INT (or MISSION_REQUEST) for a fence item.
    pub(super) fn fence_request(&mut self, from: (u8, u8), seq: u16) {
        match fence::encode(&self.fence.items, from).get(seq as usize) {
            Some(it) => self.outbox.push(MavMessage::MISSION_ITEM_INT(it.clone())),
            None => self.mission_ack(from, MavMissionResult::MAV_MISSION_INVALID_SEQUENCE),
        }
    }

    /// MISSION_CLEAR_ALL for the fence.
    pub(super) fn fence_clear(&mut self, from: (u8, u8)) {
        self.fence.items.clear();
        self.fence.upload = None;
        self.mission_ack(from, MavMissionResult::MAV_MISSION_ACCEPTED);
    }

    /// The fence check of one step: enabled, armed, outside → a breach.
    pub(super) fn fence_check(&mut self) {
        let enabled = self.param("FENCE_ENABLE").unwrap_or(0.0) != 0.0;
        if !enabled || !self.armed {
            self.fence.breached = false;
            return;
        }
        let kind = self.param("FENCE_TYPE").unwrap_or(6.0) as i32;
        let p = self.position();
        let (e, n) = self.local();
        let radius = self.param("FENCE_RADIUS").unwrap_or(300.0) as f64;
        let out = (kind & 4 != 0 && fence::breached(&self.fence.items, p))
            || (kind & 2 != 0 && e.hypot(n) > radius);
        if out && !self.fence.breached {
            self.fence.breach_count = self.fence.breach_count.saturating_add(1);
            self.fence.breach_time_ms = self.time_boot_ms();
            self.outbox
                .push(text(MavSeverity::MAV_SEVERITY_CRITICAL, "Fence Breached"));
            if let Some(m) = failsafe_mode(self.param("FENCE_ACTION").unwrap_or(1.0)) {
                self.set_mode(m);
            }
        }
        self.fence.breached = out;
    }

    /// FENCE_STATUS, sent with SYS_STATUS while the fence is enabled.
    pub(super) fn fence_status(&self) -> Option<MavMessage> {
        (self.param("FENCE_ENABLE").unwrap_or(0.0) != 0.0).then(|| {
            MavMessage::FENCE_STATUS(FENCE_STATUS_DATA {
                breach_time: self.fence.breach_time_ms,
                breach_count: self.fence.breach_count,
                breach_status: self.fence.breached as u8,
                breach_type: if self.fence.breached {
                    FenceBreach::FENCE_BREACH_BOUNDARY
                } else {
                    FenceBreach::FENCE_BREACH_NONE
                },
                ..Default::default()
            })
        })
    }
}
