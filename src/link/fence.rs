//! The autopilot's own geofence, as ArduPilot keeps it: a list of
//! inclusion/exclusion polygons and circles sent over the mission
//! protocol with `mission_type` FENCE (one MISSION_ITEM_INT per polygon
//! vertex, `param1` the polygon's vertex count; one per circle, `param1`
//! its radius). The encoding both ways and the breach test live here, for
//! the ground station's upload and read-back ([`super::Link`]) and for the
//! simulated boats that keep and enforce a fence.

// MISSION_REQUEST is deprecated for MISSION_REQUEST_INT, but older
// autopilots still ask for items with it: the upload answers both.
#![allow(deprecated)]

use std::time::Duration;

use mavlink::dialects::ardupilotmega::{
    MISSION_ACK_DATA, MISSION_CLEAR_ALL_DATA, MISSION_COUNT_DATA, MISSION_ITEM_INT_DATA,
    MISSION_REQUEST_INT_DATA, MISSION_REQUEST_LIST_DATA, MavCmd, MavFrame, MavMessage,
    MavMissionResult, MavMissionType,
};
use serde::{Deserialize, Serialize};
use tokio::sync::mpsc;

use super::command::{CommandError, CommandOutcome};
use super::{Link, lock};
use crate::geo::{LatLon, LocalFrame};

/// The most items a fence may hold, here and on the simulated boats
/// (ArduPilot's fence storage holds a few hundred points on most boards).
pub const MAX_FENCE_ITEMS: usize = 1000;

/// One fence element.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum FenceItem {
    /// The boat must stay inside (every inclusion, when there are several).
    Inclusion {
        vertices: Vec<LatLon>,
    },
    /// The boat must stay out.
    Exclusion {
        vertices: Vec<LatLon>,
    },
    InclusionCircle {
        center: LatLon,
        radius_m: f64,
    },
    ExclusionCircle {
        center: LatLon,
        radius_m: f64,
    },
}

/// Positions as sent: 1e-7 degrees (what a read-back can compare).
fn e7(p: LatLon) -> LatLon {
    let (lat, lon) = p.to_e7();
    LatLon::from_e7(lat, lon)
}

impl FenceItem {
    /// The item as it reads back (positions rounded to 1e-7°, radii to
    /// the f32 of `param1`).
    pub fn as_sent(&self) -> FenceItem {
        match self {
            FenceItem::Inclusion { vertices } => FenceItem::Inclusion {
                vertices: vertices.iter().map(|p| e7(*p)).collect(),
            },
            FenceItem::Exclusion { vertices } => FenceItem::Exclusion {
                vertices: vertices.iter().map(|p| e7(*p)).collect(),
            },
            FenceItem::InclusionCircle { center, radius_m } => FenceItem::InclusionCircle {
                center: e7(*center),
                radius_m: *radius_m as f32 as f64,
            },
            FenceItem::ExclusionCircle { center, radius_m } => FenceItem::ExclusionCircle {
                center: e7(*center),
                radius_m: *radius_m as f32 as f64,
            },
        }
    }

    /// How many mission items it takes (a vertex each, one a circle).
    pub fn items(&self) -> usize {
        match self {
            FenceItem::Inclusion { vertices } | FenceItem::Exclusion { vertices } => vertices.len(),
            _ => 1,
        }
    }
}

/// The mission items of a fence, numbered from 0, addressed to `target`.
pub fn encode(fence: &[FenceItem], target: (u8, u8)) -> Vec<MISSION_ITEM_INT_DATA> {
    let mut out = Vec::with_capacity(fence.iter().map(FenceItem::items).sum());
    let mut push = |command: MavCmd, p: LatLon, param1: f32| {
        let (x, y) = p.to_e7();
        out.push(MISSION_ITEM_INT_DATA {
            param1,
            x,
            y,
            seq: out.len() as u16,
            command,
            target_system: target.0,
            target_component: target.1,
            frame: MavFrame::MAV_FRAME_GLOBAL,
            autocontinue: 1,
            mission_type: MavMissionType::MAV_MISSION_TYPE_FENCE,
            ..Default::default()
        });
    };
    for f in fence {
        match f {
            FenceItem::Inclusion { vertices } | FenceItem::Exclusion { vertices } => {
                let cmd = if matches!(f, FenceItem::Inclusion { .. }) {
                    MavCmd::MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
                } else {
                    MavCmd::MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION
                };
                for p in vertices {
                    push(cmd, *p, vertices.len() as f32);
                }
            }
            FenceItem::InclusionCircle { center, radius_m } => push(
                MavCmd::MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION,
                *center,
                *radius_m as f32,
            ),
            FenceItem::ExclusionCircle { center, radius_m } => push(
                MavCmd::MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION,
                *center,
                *radius_m as f32,
            ),
        }
    }
    out
}

/// A fence from its mission items (in `seq` order), checked as ArduPilot
/// checks an upload: each polygon's vertices in one run of its stated
/// count (at least 3), circles with a positive radius, no other command.
/// The return point (MAV_CMD_NAV_FENCE_RETURN_POINT) is skipped.
pub fn decode(items: &[MISSION_ITEM_INT_DATA]) -> Result<Vec<FenceItem>, String> {
    let mut out = Vec::new();
    let mut i = 0;
    while i < items.len() {
        let it = &items[i];
        let p = LatLon::from_e7(it.x, it.y);
        if !p.is_valid() {
            return Err(format!(
                "item {i}: position {}, {} is not on Earth",
                it.x, it.y
            ));
        }
        match it.command {
            MavCmd::MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
            | MavCmd::MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION => {
                let n = it.param1;
                if !(3.0..=MAX_FENCE_ITEMS as f32).contains(&n) || n.fract() != 0.0 {
                    return Err(format!("item {i}: a polygon of {n} vertices"));
                }
                let n = n as usize;
                let run = items.get(i..i + n).ok_or_else(|| {
                    format!(
                        "item {i}: a polygon of {n} vertices, {} left",
                        items.len() - i
                    )
                })?;
                if run
                    .iter()
                    .any(|v| v.command != it.command || v.param1 != it.param1)
                {
                    return Err(format!(
                        "items {i}..{}: a polygon's vertices disagree",
                        i + n
                    ));
                }
                let vertices = run.iter().map(|v| LatLon::from_e7(v.x, v.y)).collect();
                out.push(
                    if it.command == MavCmd::MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION {
                        FenceItem::Inclusion { vertices }
                    } else {
                        FenceItem::Exclusion { vertices }
                    },
                );
                i += n;
                continue;
            }
            MavCmd::MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION
            | MavCmd::MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION => {
                let r = it.param1 as f64;
                if !(r.is_finite() && r > 0.0) {
                    return Err(format!("item {i}: a circle of radius {r}"));
                }
                out.push(
                    if it.command == MavCmd::MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION {
                        FenceItem::InclusionCircle {
                            center: p,
                            radius_m: r,
                        }
                    } else {
                        FenceItem::ExclusionCircle {
                            center: p,
                            radius_m: r,
                        }
                    },
                );
            }
            MavCmd::MAV_CMD_NAV_FENCE_RETURN_POINT => {}
            other => return Err(format!("item {i}: {other:?} is not a fence item")),
        }
        i += 1;
    }
    Ok(out)
}

/// Whether `p` is outside what `fence` allows: outside an inclusion, or
/// inside an exclusion (an empty fence allows everything).
pub fn breached(fence: &[FenceItem], p: LatLon) -> bool {
    let frame = LocalFrame::new(p);
    let inside = |ring: &[LatLon]| {
        // even-odd rule around p, in metres about p
        let pts: Vec<(f64, f64)> = ring.iter().map(|q| frame.to_local(*q)).collect();
        let mut c = false;
        for k in 0..pts.len() {
            let (a, b) = (pts[k], pts[(k + 1) % pts.len()]);
            if (a.1 > 0.0) != (b.1 > 0.0) && 0.0 < a.0 + (0.0 - a.1) * (b.0 - a.0) / (b.1 - a.1) {
                c = !c;
            }
        }
        c
    };
    let within = |c: LatLon, r: f64| {
        let (e, n) = frame.to_local(c);
        e.hypot(n) <= r
    };
    fence.iter().any(|f| match f {
        FenceItem::Inclusion { vertices } => !inside(vertices),
        FenceItem::Exclusion { vertices } => inside(vertices),
        FenceItem::InclusionCircle { center, radius_m } => !within(*center, *radius_m),
        FenceItem::ExclusionCircle { center, radius_m } => within(*center, *radius_m),
    })
}

/// A transfer under way with one vehicle: its replies of that kind go here.
pub(crate) struct Transfer {
    sysid: u8,
    kind: Kind,
    tx: mpsc::UnboundedSender<MavMessage>,
}

/// What a transfer exchanges: the fence over the mission protocol, or a
/// parameter (PARAM_REQUEST_READ / PARAM_VALUE).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Kind {
    Fence,
    Param,
}

/// Hands a vehicle's reply about its fence (mission protocol, addressed to
/// us, `own`) or a parameter to the transfer waiting for it.
pub(crate) fn route_reply(transfers: &mut Vec<Transfer>, own: u8, sys: u8, msg: &MavMessage) {
    if transfers.is_empty() {
        return;
    }
    let (target, mission) = match msg {
        MavMessage::PARAM_VALUE(_) => (0, None),
        MavMessage::MISSION_ACK(m) => (m.target_system, Some(m.mission_type)),
        MavMessage::MISSION_REQUEST_INT(m) => (m.target_system, Some(m.mission_type)),
        MavMessage::MISSION_REQUEST(m) => (m.target_system, Some(m.mission_type)),
        MavMessage::MISSION_COUNT(m) => (m.target_system, Some(m.mission_type)),
        MavMessage::MISSION_ITEM_INT(m) => (m.target_system, Some(m.mission_type)),
        _ => return,
    };
    let kind = match mission {
        None => Kind::Param,
        Some(MavMissionType::MAV_MISSION_TYPE_FENCE) => Kind::Fence,
        Some(_) => return,
    };
    if target != 0 && target != own {
        return;
    }
    transfers.retain(|t| !t.tx.is_closed());
    for t in transfers
        .iter()
        .filter(|t| t.sysid == sys && t.kind == kind)
    {
        let _ = t.tx.send(msg.clone());
    }
}

/// One transfer: the vehicle's replies, and the last message sent (sent
/// again when the vehicle is silent for the ack timeout).
pub(crate) struct Session<'a> {
    link: &'a Link,
    sysid: u8,
    pub(crate) target: (u8, u8),
    action: String,
    rx: mpsc::UnboundedReceiver<MavMessage>,
}

impl Session<'_> {
    pub(crate) fn error(&self, why: impl Into<String>) -> CommandError {
        CommandError::Fence {
            sysid: self.sysid,
            action: self.action.clone(),
            why: why.into(),
        }
    }

    /// Sends `msg`, then waits for a reply that `pick` takes, sending again
    /// after each silent ack timeout (command_tries in all).
    pub(crate) async fn exchange<T>(
        &mut self,
        msg: &MavMessage,
        mut pick: impl FnMut(&MavMessage) -> Option<Result<T, String>>,
    ) -> Result<T, CommandError> {
        let cfg = self.link.config();
        let timeout: Duration = cfg.ack_timeout;
        for _ in 0..cfg.command_tries.max(1) {
            self.link.send(self.sysid, msg)?;
            let deadline = tokio::time::Instant::now() + timeout;
            while let Ok(Some(reply)) = tokio::time::timeout_at(deadline, self.rx.recv()).await {
                if let MavMessage::MISSION_ACK(a) = &reply
                    && a.mavtype != MavMissionResult::MAV_MISSION_ACCEPTED
                {
                    let r = format!("{:?}", a.mavtype);
                    return Err(
                        self.error(format!("refused: {}", r.strip_prefix("MAV_").unwrap_or(&r)))
                    );
                }
                if let Some(r) = pick(&reply) {
                    return r.map_err(|e| self.error(e));
                }
            }
        }
        Err(self.error(format!(
            "no answer after {} tries",
            cfg.command_tries.max(1)
        )))
    }
}

impl Link {
    fn session(&self, sysid: u8, action: &str) -> Result<Session<'_>, CommandError> {
        self.session_of(sysid, action, Kind::Fence)
    }

    /// A transfer of `kind` with a vehicle (one of a kind at a time).
    pub(crate) fn session_of(
        &self,
        sysid: u8,
        action: &str,
        kind: Kind,
    ) -> Result<Session<'_>, CommandError> {
        let target = (sysid, {
            let st = lock(&self.inner.state);
            match st.fleet.get(sysid) {
                None => return Err(CommandError::UnknownVehicle(sysid)),
                Some(v) if v.link == super::LinkStatus::Lost => {
                    return Err(CommandError::Lost(sysid));
                }
                Some(v) => v.component_id,
            }
        });
        let (tx, rx) = mpsc::unbounded_channel();
        let mut st = lock(&self.inner.state);
        st.transfers.retain(|t| !t.tx.is_closed());
        if st
            .transfers
            .iter()
            .any(|t| t.sysid == sysid && t.kind == kind)
        {
            return Err(CommandError::Fence {
                sysid,
                action: action.to_string(),
                why: "another transfer of its fence is under way".to_string(),
            });
        }
        st.transfers.push(Transfer { sysid, kind, tx });
        Ok(Session {
            link: self,
            sysid,
            target,
            action: action.to_string(),
            rx,
        })
    }

    /// Uploads `fence` as the vehicle's fence (replacing what it had):
    /// MISSION_COUNT, the MISSION_ITEM_INTs the vehicle asks for, its
    /// MISSION_ACK.
    pub async fn upload_fence(&self, sysid: u8, fence: &[FenceItem]) -> Result<(), CommandError> {
        let mut s = self.session(sysid, "upload")?;
        let items = encode(fence, s.target);
        if items.len() > MAX_FENCE_ITEMS {
            return Err(s.error(format!(
                "{} items, more than the {MAX_FENCE_ITEMS} a fence holds",
                items.len()
            )));
        }
        let count = items.len();
        let mut msg = MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
            count: count as u16,
            target_system: s.target.0,
            target_component: s.target.1,
            mission_type: MavMissionType::MAV_MISSION_TYPE_FENCE,
            ..Default::default()
        });
        // a vehicle may ask for an item again (a lost item), but not for
        // ever: every item its tries, and the count's tries (I4)
        let tries = self.config().command_tries.max(1) as usize;
        let most = (count + 1) * tries;
        let mut answered = 0usize;
        loop {
            answered += 1;
            if answered > most {
                return Err(s.error(format!(
                    "the vehicle asked for {answered} items of {count}: more than {tries} tries each; given up"
                )));
            }
            let asked = s
                .exchange(&msg, |r| match r {
                    MavMessage::MISSION_ACK(_) => Some(Ok(None)),
                    MavMessage::MISSION_REQUEST_INT(m) => Some(Ok(Some(m.seq))),
                    MavMessage::MISSION_REQUEST(m) => Some(Ok(Some(m.seq))),
                    _ => None,
                })
                .await?;
            match asked {
                None if count == 0
                    || matches!(msg, MavMessage::MISSION_ITEM_INT(ref m) if m.seq as usize + 1 == count) =>
                {
                    return Ok(());
                }
                None => return Err(s.error("acknowledged before every item was sent")),
                Some(seq) => match items.get(seq as usize) {
                    Some(it) => msg = MavMessage::MISSION_ITEM_INT(it.clone()),
                    None => return Err(s.error(format!("asked for item {seq} of {count}"))),
                },
            }
        }
    }

    /// Reads the vehicle's fence back: MISSION_REQUEST_LIST, each item by
    /// MISSION_REQUEST_INT, then our MISSION_ACK.
    pub async fn download_fence(&self, sysid: u8) -> Result<Vec<FenceItem>, CommandError> {
        let mut s = self.session(sysid, "download")?;
        let fence = MavMissionType::MAV_MISSION_TYPE_FENCE;
        let list = MavMessage::MISSION_REQUEST_LIST(MISSION_REQUEST_LIST_DATA {
            target_system: s.target.0,
            target_component: s.target.1,
            mission_type: fence,
        });
        let count = s
            .exchange(&list, |r| match r {
                MavMessage::MISSION_COUNT(c) if c.count as usize > MAX_FENCE_ITEMS => Some(Err(
                    format!("{} items, more than {MAX_FENCE_ITEMS}", c.count),
                )),
                MavMessage::MISSION_COUNT(c) => Some(Ok(c.count)),
                _ => None,
            })
            .await?;
        let mut items = Vec::with_capacity(count as usize);
        for seq in 0..count {
            let req = MavMessage::MISSION_REQUEST_INT(MISSION_REQUEST_INT_DATA {
                seq,
                target_system: s.target.0,
                target_component: s.target.1,
                mission_type: fence,
            });
            let it = s
                .exchange(&req, |r| match r {
                    MavMessage::MISSION_ITEM_INT(m) if m.seq == seq => Some(Ok(m.clone())),
                    _ => None,
                })
                .await?;
            items.push(it);
        }
        self.send(
            sysid,
            &MavMessage::MISSION_ACK(MISSION_ACK_DATA {
                target_system: s.target.0,
                target_component: s.target.1,
                mavtype: MavMissionResult::MAV_MISSION_ACCEPTED,
                mission_type: fence,
                ..Default::default()
            }),
        )?;
        decode(&items).map_err(|e| s.error(format!("the vehicle's fence does not read: {e}")))
    }

    /// Clears the vehicle's fence (MISSION_CLEAR_ALL, FENCE).
    pub async fn clear_fence(&self, sysid: u8) -> Result<(), CommandError> {
        let mut s = self.session(sysid, "clear")?;
        let msg = MavMessage::MISSION_CLEAR_ALL(MISSION_CLEAR_ALL_DATA {
            target_system: s.target.0,
            target_component: s.target.1,
            mission_type: MavMissionType::MAV_MISSION_TYPE_FENCE,
        });
        s.exchange(&msg, |r| {
            matches!(r, MavMessage::MISSION_ACK(_)).then_some(Ok(()))
        })
        .await
    }

    /// Turns the vehicle's fence on or off (MAV_CMD_DO_FENCE_ENABLE).
    pub async fn enable_fence(&self, sysid: u8, on: bool) -> Result<(), CommandError> {
        let cmd = MavCmd::MAV_CMD_DO_FENCE_ENABLE;
        let p = [if on { 1.0 } else { 0.0 }, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
        match self.command_long(sysid, cmd, p).await? {
            CommandOutcome::Accepted => Ok(()),
            other => Err(CommandError::Fence {
                sysid,
                action: if on { "enable" } else { "disable" }.to_string(),
                why: format!("{other:?}"),
            }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn square(o: LatLon, half: f64) -> Vec<LatLon> {
        let f = LocalFrame::new(o);
        [(-half, -half), (half, -half), (half, half), (-half, half)]
            .iter()
            .map(|&(e, n)| f.to_global(e, n))
            .collect()
    }

    #[test]
    fn a_fence_round_trips_through_its_mission_items() {
        let o = LatLon::new(47.1, 8.2);
        let fence = vec![
            FenceItem::Inclusion {
                vertices: square(o, 50.0),
            },
            FenceItem::Exclusion {
                vertices: square(o, 5.0),
            },
            FenceItem::ExclusionCircle {
                center: LocalFrame::new(o).to_global(20.0, 20.0),
                radius_m: 4.5,
            },
        ];
        let items = encode(&fence, (3, 1));
        assert_eq!(items.len(), 9);
        assert!(items.iter().enumerate().all(|(i, it)| it.seq as usize == i));
        let back = decode(&items).unwrap();
        let sent: Vec<_> = fence.iter().map(FenceItem::as_sent).collect();
        assert_eq!(back, sent);
        // inside the lake, on the island, in the circle, outside
        let f = LocalFrame::new(o);
        assert!(!breached(&back, f.to_global(-30.0, 10.0)));
        assert!(breached(&back, f.to_global(1.0, -1.0)));
        assert!(breached(&back, f.to_global(21.0, 19.0)));
        assert!(breached(&back, f.to_global(60.0, 0.0)));
    }

    #[test]
    fn a_broken_fence_upload_is_refused_with_the_item() {
        let o = LatLon::new(47.1, 8.2);
        let mut items = encode(
            &[FenceItem::Inclusion {
                vertices: square(o, 50.0),
            }],
            (3, 1),
        );
        items.pop();
        let e = decode(&items).unwrap_err();
        assert!(e.contains("4 vertices, 3 left"), "{e}");
        items[0].param1 = 2.0;
        assert!(decode(&items).unwrap_err().contains("2 vertices"));
        items[0].command = MavCmd::MAV_CMD_NAV_WAYPOINT;
        assert!(decode(&items).unwrap_err().contains("not a fence item"));
    }
}
