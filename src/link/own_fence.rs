//! A mission's fence on a boat that may have one of its own: what the boat
//! had is read first (its fence items and the FENCE_* parameters that say
//! what is enforced), ours is set and checked, and at the end the boat's
//! own is put back as it was.

use mavlink::dialects::ardupilotmega::{MavMessage, PARAM_REQUEST_READ_DATA};
use serde::{Deserialize, Serialize};

use super::Link;
use super::command::CommandError;
use super::fence::{FenceItem, Kind};

/// ArduPilot's FENCE_TYPE bit for the circle about home.
const FENCE_TYPE_CIRCLE: i32 = 2;

/// What a boat had of its own fence before a mission set ours.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct OwnFence {
    /// Its fence items (polygons and circles), as read back.
    pub items: Vec<FenceItem>,
    /// FENCE_ENABLE was set.
    pub enabled: bool,
    /// The circle about home it enforces once enabled (FENCE_TYPE has the
    /// circle bit): FENCE_RADIUS, m.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub circle_m: Option<f64>,
}

impl Link {
    /// One parameter's value (PARAM_REQUEST_READ by name, its PARAM_VALUE).
    pub async fn read_param(&self, sysid: u8, name: &str) -> Result<f32, CommandError> {
        let mut s = self.session_of(sysid, &format!("read of {name}"), Kind::Param)?;
        let msg = MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
            param_index: -1,
            target_system: s.target.0,
            target_component: s.target.1,
            param_id: name.into(),
        });
        s.exchange(&msg, |r| match r {
            MavMessage::PARAM_VALUE(v)
                if v.param_id
                    .to_str()
                    .is_ok_and(|id| id.trim_end_matches('\0') == name) =>
            {
                Some(Ok(v.param_value))
            }
            _ => None,
        })
        .await
    }

    /// The boat's own fence and what it enforces, to be put back later.
    pub async fn own_fence(&self, sysid: u8) -> Result<OwnFence, CommandError> {
        let items = self.download_fence(sysid).await?;
        let enabled = self.read_param(sysid, "FENCE_ENABLE").await? != 0.0;
        let kind = self.read_param(sysid, "FENCE_TYPE").await? as i32;
        let circle_m = if kind & FENCE_TYPE_CIRCLE != 0 {
            Some(self.read_param(sysid, "FENCE_RADIUS").await? as f64)
        } else {
            None
        };
        Ok(OwnFence {
            items,
            enabled,
            circle_m,
        })
    }

    /// Uploads `fence` and reads it back: Ok only when the boat holds
    /// exactly what was sent.
    async fn put_fence(&self, sysid: u8, fence: &[FenceItem]) -> Result<(), CommandError> {
        self.upload_fence(sysid, fence).await?;
        let back = self.download_fence(sysid).await?;
        let sent: Vec<FenceItem> = fence.iter().map(FenceItem::as_sent).collect();
        if back != sent {
            return Err(CommandError::Fence {
                sysid,
                action: "read-back".to_string(),
                why: format!(
                    "{} element(s) read back, {} sent, and they differ",
                    back.len(),
                    sent.len()
                ),
            });
        }
        Ok(())
    }

    /// Uploads `fence`, reads it back and checks it is what was sent, then
    /// enables it: the fence is the boat's only when the read-back agrees.
    pub async fn set_fence(&self, sysid: u8, fence: &[FenceItem]) -> Result<(), CommandError> {
        self.put_fence(sysid, fence).await?;
        self.enable_fence(sysid, true).await
    }

    /// Puts back the fence the boat had ([`Link::own_fence`]): ours off,
    /// cleared, its items (if any) uploaded and read back, enabled as it
    /// was.
    pub async fn restore_fence(&self, sysid: u8, own: &OwnFence) -> Result<(), CommandError> {
        self.enable_fence(sysid, false).await?;
        // cleared first, always: ArduRover 4.5.7 accepts a circle-only
        // fence uploaded over a polygon one and keeps no fence at all; the
        // read-back of put_fence checks the result either way
        self.clear_fence(sysid).await?;
        if !own.items.is_empty() {
            self.put_fence(sysid, &own.items).await?;
        }
        if own.enabled {
            self.enable_fence(sysid, true).await?;
        }
        Ok(())
    }
}
