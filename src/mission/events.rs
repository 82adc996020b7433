//! What happens to missions, as one typed vocabulary, and the one bus that
//! takes every event to both the live viewers (WebSocket) and the store, so
//! the two see the same shape: `{mission_id, run_id, mission_time, sysid,
//! kind, detail}`.

use serde::Serialize;
use serde_json::Value;
use tokio::sync::broadcast;

use crate::link::LinkEvent;
use crate::planner::Method;
use crate::store::{Store, Write};

/// One boat that holds a start back, and why.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Waiting {
    pub sysid: u8,
    pub why: String,
}

/// How a run ended (completed, aborted, failed).
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Outcome {
    pub error: Option<String>,
    /// Covered fraction of the final area, when the run's loop ended it.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub coverage: Option<f64>,
}

/// Everything that is recorded about a mission. Serialised as
/// `{"kind": …, "detail": {…}}` (`detail` absent for the bare ones).
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(tag = "kind", content = "detail", rename_all = "snake_case")]
pub enum MissionEvent {
    /// A draft was uploaded, changed or deleted (the row is written in the
    /// same transaction as the change: these are announced only).
    Created,
    Edited,
    Deleted,
    /// A start waits for boats to become armable (every 2 s).
    StartWaiting {
        waiting: Vec<Waiting>,
        elapsed_s: f64,
        deadline_s: f64,
    },
    Started {
        vessels: Vec<u8>,
        method: Method,
    },
    /// Resumed: from pause (no detail fields) or from the last snapshot.
    Resumed {
        #[serde(skip_serializing_if = "Option::is_none")]
        from_snapshot_at: Option<f64>,
    },
    Paused {},
    Interrupted {
        reason: String,
    },
    Completed(Outcome),
    Aborted(Outcome),
    Failed(Outcome),
    /// A boat left the mission: someone else has it.
    VesselReleased {
        reason: String,
        #[serde(skip_serializing_if = "Option::is_none")]
        mode: Option<String>,
    },
    VesselRejoined {},
    /// The run's own telemetry log.
    Tlog {
        path: String,
    },
    /// No new coverage for the mission's stall time.
    Stalled {
        since_s: f64,
        cells_left: usize,
        cause: String,
        lost: Vec<u8>,
        released: Vec<u8>,
        /// Boats the safety filter holds stopped against their method's
        /// wish (by the shore or another boat).
        #[serde(default, skip_serializing_if = "Vec::is_empty")]
        held: Vec<u8>,
    },
    /// The boats' own geofence at a start: who has it (uploaded, read
    /// back, enabled), its elements, and who does not and why.
    Fence {
        vessels: Vec<u8>,
        items: usize,
        #[serde(skip_serializing_if = "Vec::is_empty")]
        refused: Vec<String>,
    },
    /// A boat's own geofence is not back after the mission that set ours
    /// (the boat did not answer, refused, or read back wrong): kept as an
    /// obligation and tried again whenever the boat is heard.
    FenceNotRestored {
        error: String,
        tries: i64,
    },
    /// A boat's own geofence is back, after `tries` tries.
    FenceRestored {
        tries: i64,
    },
    /// An operator gave up on putting a boat's own fence back.
    ObligationWaived {
        obligation: i64,
        by: String,
    },
    /// A boat's battery is at or under the alarm level (once per crossing).
    BatteryLow {
        remaining_pct: i8,
        threshold_pct: f64,
        /// Taken out of its mission and sent home (`--battery-rtl`).
        sent_home: bool,
    },
    /// A command to a boat failed.
    Error {
        action: String,
        error: String,
    },
    /// An operator's command (lifecycle or a boat's).
    Operator {
        action: String,
        #[serde(skip_serializing_if = "Option::is_none")]
        detail: Option<Value>,
    },
    /// What the link reported about one of the mission's boats.
    VesselLost(LinkEvent),
    VesselRegained(LinkEvent),
    ModeChanged(LinkEvent),
    ArmedChanged(LinkEvent),
    Statustext(LinkEvent),
    SysidConflict(LinkEvent),
    SigningRejected(LinkEvent),
    RouteMoved(LinkEvent),
    /// A link event of note outside any mission.
    Link(LinkEvent),
}

impl MissionEvent {
    /// The mission event for a link event about a boat, and the boat.
    pub fn from_link(e: &LinkEvent) -> Option<(u8, MissionEvent)> {
        let e2 = e.clone();
        Some(match e {
            LinkEvent::Lost { system_id } => (*system_id, MissionEvent::VesselLost(e2)),
            LinkEvent::Regained { system_id } => (*system_id, MissionEvent::VesselRegained(e2)),
            LinkEvent::ModeChanged { system_id, .. } => (*system_id, MissionEvent::ModeChanged(e2)),
            LinkEvent::ArmedChanged { system_id, .. } => {
                (*system_id, MissionEvent::ArmedChanged(e2))
            }
            LinkEvent::StatusText { system_id, .. } => (*system_id, MissionEvent::Statustext(e2)),
            LinkEvent::SysidConflict { system_id, .. } => {
                (*system_id, MissionEvent::SysidConflict(e2))
            }
            LinkEvent::Rejected { system_id, .. } => {
                (*system_id, MissionEvent::SigningRejected(e2))
            }
            LinkEvent::RouteMoved { system_id, .. } => (*system_id, MissionEvent::RouteMoved(e2)),
            LinkEvent::Appeared { .. } | LinkEvent::Suppressed { .. } => return None,
        })
    }

    /// The stored `kind` and `detail` (an object; `{}` for bare events).
    pub fn row(&self) -> (String, Value) {
        let mut v = serde_json::to_value(self).unwrap_or_default();
        let kind = v["kind"].as_str().unwrap_or("unknown").to_string();
        let detail = v
            .get_mut("detail")
            .map(Value::take)
            .unwrap_or_else(|| Value::Object(Default::default()));
        (kind, detail)
    }
}

/// An event with where and when it happened.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Published {
    pub mission_id: Option<i64>,
    pub run_id: Option<i64>,
    pub mission_time: Option<f64>,
    pub sysid: Option<u8>,
    #[serde(flatten)]
    pub event: MissionEvent,
}

impl Published {
    /// An event of a mission, outside any run.
    pub fn mission(id: i64, event: MissionEvent) -> Self {
        Published {
            mission_id: Some(id),
            run_id: None,
            mission_time: None,
            sysid: None,
            event,
        }
    }

    /// An event of no mission (an operator's boat command, a link event).
    pub fn global(sysid: Option<u8>, event: MissionEvent) -> Self {
        Published {
            mission_id: None,
            run_id: None,
            mission_time: None,
            sysid,
            event,
        }
    }

    pub fn in_run(mut self, run_id: i64, mission_time: Option<f64>) -> Self {
        self.run_id = Some(run_id);
        self.mission_time = mission_time;
        self
    }

    pub fn boat(mut self, sysid: Option<u8>) -> Self {
        self.sysid = sysid;
        self
    }
}

/// The one way an event leaves: to live viewers and to the store.
#[derive(Clone)]
pub struct EventBus {
    tx: broadcast::Sender<Published>,
    store: Store,
}

impl EventBus {
    pub fn new(store: Store) -> Self {
        EventBus {
            tx: broadcast::channel(256).0,
            store,
        }
    }

    /// Broadcasts a mission's event to viewers (events of no mission are
    /// only stored) and queues its row.
    pub fn publish(&self, p: Published) {
        let (kind, detail) = p.event.row();
        self.store.queue(Write::Event {
            mission_id: p.mission_id,
            run_id: p.run_id,
            mission_time: p.mission_time,
            sysid: p.sysid.map(i64::from),
            kind,
            detail,
        });
        self.announce(p);
    }

    /// Tells viewers only: the event's row was written with the change it
    /// reports (in one transaction).
    pub fn announce(&self, p: Published) {
        if p.mission_id.is_some() {
            let _ = self.tx.send(p);
        }
    }

    pub fn subscribe(&self) -> broadcast::Receiver<Published> {
        self.tx.subscribe()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    /// The WebSocket's shape and the stored row come from the same value.
    #[test]
    fn one_shape_for_viewers_and_rows() {
        let p = Published::mission(3, MissionEvent::Paused {}).in_run(9, Some(12.5));
        assert_eq!(
            serde_json::to_value(&p).unwrap(),
            json!({"mission_id": 3, "run_id": 9, "mission_time": 12.5, "sysid": null,
                   "kind": "paused", "detail": {}})
        );
        assert_eq!(p.event.row(), ("paused".into(), json!({})));
        let e = MissionEvent::Resumed {
            from_snapshot_at: Some(4.0),
        };
        assert_eq!(
            e.row(),
            ("resumed".into(), json!({"from_snapshot_at": 4.0}))
        );
        assert_eq!(MissionEvent::Created.row(), ("created".into(), json!({})));
        let lost = LinkEvent::Lost { system_id: 4 };
        let (s, e) = MissionEvent::from_link(&lost).unwrap();
        assert_eq!(s, 4);
        assert_eq!(e.row().0, "vessel_lost");
        assert_eq!(e.row().1["event"], "lost");
        let done = MissionEvent::Completed(Outcome {
            error: None,
            coverage: Some(0.99),
        });
        assert_eq!(
            done.row(),
            ("completed".into(), json!({"error": null, "coverage": 0.99}))
        );
    }
}
