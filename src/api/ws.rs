//! The live stream `/api/v1/ws`: on connect a full snapshot (fleet, missions,
//! every active mission's grid, outline and coverage so far, recent events);
//! then at 10 Hz the fleet, each active mission's status and the cells
//! covered since the last frame (deltas), and events as they happen.
//!
//! Commands go the other way, as text frames
//! `{"type":"command","id":ID,"action":"start|pause|resume|abort","mission":N}`,
//! `{…"action":"arm|disarm","vessel":N}` or `{…"action":"mode","vessel":N,"mode":"HOLD"}`;
//! each gets `{"type":"reply","id":ID,"ok":true,"result":…}` or
//! `{"type":"reply","id":ID,"ok":false,"error":{"code","message"}}`. They
//! need the token: a connection opened with it (subprotocol `bearer.<token>`)
//! may command; one opened without it (possible only with `--public-reads`)
//! may send `{"type":"auth","token":"…"}` first. A bad frame gets an error
//! reply and changes nothing.
//!
//! Each client has its own task that reads shared state; nothing is queued
//! per client. A client that cannot keep up skips frames (the next frame
//! carries everything new since the last one it got), and the control loop
//! never waits for a client.

use std::collections::HashMap;
use std::sync::{Arc, RwLock};
use std::time::Duration;

use axum::extract::State;
use axum::extract::ws::{Message, WebSocket, WebSocketUpgrade};
use axum::http::HeaderMap;
use axum::response::Response;
use serde::Deserialize;
use serde_json::{Value, json};
use tokio::sync::broadcast::error::RecvError;
use tokio::sync::mpsc;

use super::{AppState, WsAction, ws_command};
use crate::link::VehicleState;
use crate::mission::live::{Live, LiveLog, MissionStatus};
use crate::mission::metrics::Milestones;
use crate::store::now_ms;

pub async fn ws(
    ws: WebSocketUpgrade,
    headers: HeaderMap,
    State(s): State<Arc<AppState>>,
) -> Response {
    let authorized = super::auth::offered(&headers).is_some_and(|t| s.access.accepts(t));
    // a command is a few hundred bytes: nothing larger is read, before or after auth
    ws.protocols([super::auth::WS_PROTOCOL])
        .max_message_size(MAX_MESSAGE)
        .max_frame_size(MAX_MESSAGE)
        .on_upgrade(move |sock| client(sock, s, authorized))
}

/// Largest message (and frame) a client may send, bytes.
pub const MAX_MESSAGE: usize = 4096;
/// Commands of one connection in flight at once; more are refused as busy.
pub const MAX_IN_FLIGHT: usize = 8;
/// Longest string id a command may carry.
const MAX_ID_LEN: usize = 64;

/// A command's id: a number or a short string, echoed in the reply.
#[derive(Clone, Debug, Default, serde::Serialize, PartialEq)]
#[serde(untagged)]
pub enum CommandId {
    #[default]
    None,
    Number(serde_json::Number),
    Text(String),
}

fn command_id<'de, D: serde::Deserializer<'de>>(d: D) -> Result<CommandId, D::Error> {
    let v = Option::<Value>::deserialize(d)?;
    match v {
        None | Some(Value::Null) => Ok(CommandId::None),
        Some(Value::Number(n)) => Ok(CommandId::Number(n)),
        Some(Value::String(t)) if t.len() <= MAX_ID_LEN => Ok(CommandId::Text(t)),
        Some(_) => Err(serde::de::Error::custom(format!(
            "id must be a number or a string of at most {MAX_ID_LEN} bytes"
        ))),
    }
}

/// A client's command frame: what to do, or the token.
#[derive(Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
enum Incoming {
    Command {
        #[serde(default, deserialize_with = "command_id")]
        id: CommandId,
        #[serde(flatten)]
        action: Value,
    },
    Auth {
        #[serde(default, deserialize_with = "command_id")]
        id: CommandId,
        token: String,
    },
}

fn reply_error(id: &CommandId, code: &str, message: impl Into<String>) -> Value {
    json!({"type": "reply", "id": id, "ok": false, "error": {"code": code, "message": message.into()}})
}

/// Handles one text frame from a client. Commands run in their own task
/// (starting a mission waits for the boats) and reply through `replies`.
fn on_text(
    text: &str,
    s: &Arc<AppState>,
    authorized: &mut bool,
    replies: &mpsc::Sender<Value>,
    in_flight: &Arc<tokio::sync::Semaphore>,
) -> Option<Value> {
    let msg: Incoming = match serde_json::from_str(text) {
        Ok(m) => m,
        Err(e) => {
            return Some(reply_error(
                &CommandId::None,
                "bad_request",
                format!("not a command frame: {e}"),
            ));
        }
    };
    match msg {
        Incoming::Auth { id, token } => {
            if s.access.accepts(&token) {
                *authorized = true;
                Some(json!({"type": "reply", "id": id, "ok": true, "result": {"authorized": true}}))
            } else {
                Some(reply_error(&id, "unauthorized", "wrong token"))
            }
        }
        Incoming::Command { id, action } => {
            if !*authorized {
                return Some(reply_error(
                    &id,
                    "unauthorized",
                    "commands need the bearer token: open the WebSocket with subprotocol bearer.<token> or send {\"type\":\"auth\",\"token\":…}",
                ));
            }
            let action: WsAction = match serde_json::from_value(action) {
                Ok(a) => a,
                Err(e) => return Some(reply_error(&id, "bad_request", e.to_string())),
            };
            let Ok(permit) = in_flight.clone().try_acquire_owned() else {
                return Some(reply_error(
                    &id,
                    "busy",
                    format!("{MAX_IN_FLIGHT} commands of this connection are still running"),
                ));
            };
            let (s, replies) = (s.clone(), replies.clone());
            tokio::spawn(async move {
                let v = match ws_command(s, action).await {
                    Ok(result) => json!({"type": "reply", "id": id, "ok": true, "result": result}),
                    Err(e) => reply_error(&id, e.code, e.message),
                };
                // room for every permit's reply: this never waits long
                let _ = replies.send(v).await;
                drop(permit);
            });
            None
        }
    }
}

fn round(x: f64, digits: i32) -> f64 {
    let k = 10f64.powi(digits);
    (x * k).round() / k
}

/// One vehicle, as small as a tick can carry it (7 decimals of a degree ≈ 1 cm).
fn compact(v: &VehicleState) -> Value {
    json!({
        "id": v.system_id,
        "mode": v.mode_name.clone().unwrap_or_else(|| v.mode.to_string()),
        "armed": v.armed,
        "link": v.link,
        "age": round(v.heartbeat_age_s, 1),
        "lat": v.position.map(|p| round(p.lat, 7)),
        "lon": v.position.map(|p| round(p.lon, 7)),
        "hdg": v.heading_deg.map(f64::round),
        "spd": v.groundspeed_mps.map(|s| round(s, 1)),
        "bat": v.battery_remaining_pct,
        "volt": v.battery_voltage_v.map(|x| round(x, 1)),
        "fix": v.gps_fix,
        "sats": v.satellites,
        "ready": v.readiness.armable,
        "why": v.readiness.why_not(),
        "stale": v.stale,
    })
}

/// A mission's status for a tick: what the dashboard draws, rounded.
fn compact_status(s: &MissionStatus) -> Value {
    json!({
        "state": s.state,
        "mission_time": round(s.mission_time, 1),
        "coverage": {"of_final": round(s.coverage.of_final, 4), "current": round(s.coverage.current, 4)},
        "milestones": Milestones::from_array(s.milestones.as_array().map(|m| m.map(|t| round(t, 1)))),
        "vessels": s.vessels.iter().map(|v| json!({
            "sysid": v.sysid, "holding": v.holding, "released": v.released,
            "target": v.target.map(|t| json!({"lat": round(t.lat, 7), "lon": round(t.lon, 7)})),
        })).collect::<Vec<_>>(),
        "area_now_m": s.area_now_m,
        "tick": {"late_p99_ms": round(s.tick.late_p99_ms, 1)},
        "store_ok": s.store_ok,
        "error": s.error,
    })
}

/// What a mission's log gained since (`cells`, `history`) offsets.
struct Since {
    cells: Vec<u32>,
    times: Vec<f64>,
    history: Vec<[f64; 3]>,
    /// The offsets to ask from next time.
    next: (usize, usize),
}

/// Cells covered since `c0` (with their cover times to 0.1 s) and history
/// since `h0`. The log is read in slices, so the control loop, which
/// appends to it every tick, never waits long behind a new viewer's
/// snapshot of a large mission.
fn log_since(log: &RwLock<LiveLog>, c0: usize, h0: usize) -> Since {
    const SLICE: usize = 1 << 16;
    let read = || log.read().unwrap_or_else(|p| p.into_inner());
    let (n, n_history, history) = {
        let g = read();
        let h = g.history.len();
        (g.cells.len(), h, g.history[h0.min(h)..].to_vec())
    };
    let next = (n, h0.min(n_history) + history.len());
    let mut off = c0.min(n);
    let mut cells = Vec::with_capacity(n - off);
    let mut times = Vec::with_capacity(n - off);
    while off < n {
        let g = read();
        let end = (off + SLICE).min(n);
        cells.extend_from_slice(&g.cells[off..end]);
        times.extend(g.times[off..end].iter().map(|t| round(*t as f64, 1)));
        off = end;
    }
    Since {
        cells,
        times,
        history,
        next,
    }
}

async fn missions_list(s: &AppState) -> Value {
    match s.store.missions().await {
        Ok(rows) => json!(rows
            .iter()
            .map(|r| {
                let live = s.missions.status(r.id);
                json!({"id": r.id, "name": r.name, "state": live.map_or(r.state.clone(), |l| l.state),
                       "error": r.error,
                       "method": serde_json::from_str::<Value>(&r.spec).ok().and_then(|v| v.get("method").cloned())})
            })
            .collect::<Vec<_>>()),
        Err(e) => json!({"error": e.to_string()}),
    }
}

async fn send(sock: &mut WebSocket, v: &Value, bytes: &mut u64) -> bool {
    let text = v.to_string();
    *bytes += text.len() as u64;
    sock.send(Message::Text(text.into())).await.is_ok()
}

async fn client(mut sock: WebSocket, s: Arc<AppState>, mut authorized: bool) {
    let mut bytes = 0u64;
    let (replies, mut reply_rx) = mpsc::channel::<Value>(MAX_IN_FLIGHT);
    let in_flight = Arc::new(tokio::sync::Semaphore::new(MAX_IN_FLIGHT));
    let mut offsets: HashMap<i64, (usize, usize)> = HashMap::new();
    let mut active = Vec::new();
    for Live { meta, status, log } in s.missions.live() {
        let d = log_since(&log, 0, 0);
        offsets.insert(meta.id, d.next);
        active.push(json!({"meta": meta, "status": *status.borrow(), "cells": d.cells, "times": d.times, "history": d.history}));
    }
    let events = s
        .store
        .events(None, 0, 50)
        .await
        .map(|e| json!(e))
        .unwrap_or(json!([]));
    let snapshot = json!({
        "type": "snapshot",
        "time_ms": now_ms(),
        "fleet": s.link.vehicles().iter().map(compact).collect::<Vec<_>>(),
        "missions": missions_list(&s).await,
        "active": active,
        "events": events,
        "store": s.store.health(),
        "may_command": authorized,
    });
    if !send(&mut sock, &snapshot, &mut bytes).await {
        return;
    }
    let mut link_events = s.link.subscribe();
    let mut mission_events = s.missions.bus().subscribe();
    let mut tick = tokio::time::interval(Duration::from_millis(100));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut list_due = true;
    loop {
        tokio::select! {
            _ = tick.tick() => {
                let mut ms = Vec::new();
                let mut live_ids = Vec::new();
                for Live { meta, status, log } in s.missions.live() {
                    live_ids.push(meta.id);
                    let entry = offsets.get(&meta.id).copied();
                    let (c0, h0) = entry.unwrap_or((0, 0));
                    let d = log_since(&log, c0, h0);
                    offsets.insert(meta.id, d.next);
                    let st = compact_status(&status.borrow());
                    let mut m = json!({"id": meta.id, "status": st, "cells": d.cells, "times": d.times, "history": d.history});
                    if entry.is_none() {
                        // a mission that started since the snapshot: its facts once
                        m["meta"] = json!(meta);
                        list_due = true;
                    }
                    ms.push(m);
                }
                let before = offsets.len();
                offsets.retain(|id, _| live_ids.contains(id));
                if offsets.len() != before {
                    list_due = true;
                }
                let mut frame = json!({
                    "type": "tick",
                    "time_ms": now_ms(),
                    "fleet": s.link.vehicles().iter().map(compact).collect::<Vec<_>>(),
                    "active": ms,
                });
                if list_due {
                    frame["missions"] = missions_list(&s).await;
                    frame["store"] = json!(s.store.health());
                    list_due = false;
                }
                if !send(&mut sock, &frame, &mut bytes).await {
                    break;
                }
            }
            e = link_events.recv() => match e {
                Ok(e) => {
                    if !send(&mut sock, &json!({"type": "event", "source": "link", "event": e}), &mut bytes).await {
                        break;
                    }
                }
                Err(RecvError::Lagged(_)) => {}
                Err(RecvError::Closed) => break,
            },
            e = mission_events.recv() => match e {
                Ok(e) => {
                    list_due = true;
                    if !send(&mut sock, &json!({"type": "event", "source": "mission", "event": e}), &mut bytes).await {
                        break;
                    }
                }
                Err(RecvError::Lagged(_)) => {}
                Err(RecvError::Closed) => break,
            },
            m = sock.recv() => match m {
                None | Some(Err(_)) | Some(Ok(Message::Close(_))) => break,
                Some(Ok(Message::Text(t))) => {
                    if let Some(v) = on_text(t.as_str(), &s, &mut authorized, &replies, &in_flight)
                        && !send(&mut sock, &v, &mut bytes).await
                    {
                        break;
                    }
                }
                Some(Ok(Message::Binary(_))) => {
                    let v = reply_error(&CommandId::None, "bad_request", "binary frames are not commands; send JSON text");
                    if !send(&mut sock, &v, &mut bytes).await {
                        break;
                    }
                }
                Some(Ok(_)) => {}
            },
            Some(v) = reply_rx.recv() => {
                if !send(&mut sock, &v, &mut bytes).await {
                    break;
                }
            }
        }
    }
    tracing::debug!(bytes, "WebSocket client left");
}
