//! One WebSocket connection: the snapshot, the ticks, the events, and the
//! commands it sends (see the module above for the protocol).

use std::collections::HashMap;
use std::sync::atomic::Ordering::Relaxed;
use std::sync::{Arc, RwLock};
use std::time::Duration;

use axum::extract::State;
use axum::extract::ws::{Message, WebSocket, WebSocketUpgrade};
use axum::http::HeaderMap;
use axum::response::Response;
use serde::Serialize;
use serde_json::Value;
use tokio::sync::broadcast::error::RecvError;
use tokio::sync::mpsc;

use super::protocol::{
    ActiveSnapshot, ActiveTick, ClientMessage, CommandId, CompactStatus, CompactVessel, EventFrame,
    MissionBrief, MissionList, ServerMessage, Snapshot, Tick, WsAction, round,
};
use crate::api::extract::SysId;
use crate::api::metrics::WsStats;
use crate::api::missions::{lifecycle, start_options};
use crate::api::vessels::{set_armed, set_mode};
use crate::api::{AppState, Who, error::ApiResult};
use crate::mission::StartOptions;
use crate::mission::live::{Live, LiveLog};
use crate::store::now_ms;
use crate::vocab::Lifecycle;

/// The live stream and the commands it takes.
#[utoipa::path(get, path = "/ws", tag = "live",
    description = "WebSocket (subprotocols `usv-gcs` and `bearer.<token>`): the server sends `ServerMessage`s (a `Snapshot`, then `Tick`s at 10 Hz, `EventFrame`s, `Reply`s); a client sends `ClientMessage`s.",
    responses((status = 101, description = "switching to the WebSocket protocol"),
        (status = 401, body = crate::api::error::ErrorBody)))]
pub async fn ws(
    ws: WebSocketUpgrade,
    headers: HeaderMap,
    who: Who,
    State(s): State<Arc<AppState>>,
) -> Response {
    let authorized = crate::api::auth::offered(&headers).is_some_and(|t| s.access.accepts(t));
    // a command is a few hundred bytes: nothing larger is read, before or after auth
    ws.protocols([crate::api::auth::WS_PROTOCOL])
        .max_message_size(MAX_MESSAGE)
        .max_frame_size(MAX_MESSAGE)
        .on_upgrade(move |sock| client(sock, s, who, authorized))
}

/// Largest message (and frame) a client may send, bytes.
pub const MAX_MESSAGE: usize = 4096;
/// Commands of one connection in flight at once; more are refused as busy.
pub const MAX_IN_FLIGHT: usize = 8;
/// Handles one text frame from a client. Commands run in their own task
/// (starting a mission waits for the boats) and reply through `replies`.
fn on_text(
    text: &str,
    s: &Arc<AppState>,
    who: &Who,
    authorized: &mut bool,
    replies: &mpsc::Sender<ServerMessage>,
    in_flight: &Arc<tokio::sync::Semaphore>,
) -> Option<ServerMessage> {
    let msg: ClientMessage = match serde_json::from_str(text) {
        Ok(m) => m,
        Err(e) => {
            let why = format!("not a command frame: {e}");
            return Some(ServerMessage::error(&CommandId::None, "bad_request", why));
        }
    };
    match msg {
        ClientMessage::Auth { id, token } => {
            if s.access.accepts(&token) {
                *authorized = true;
                Some(ServerMessage::ok(
                    id,
                    serde_json::json!({"authorized": true}),
                ))
            } else {
                Some(ServerMessage::error(&id, "unauthorized", "wrong token"))
            }
        }
        ClientMessage::Command { id, action } => {
            if !*authorized {
                return Some(ServerMessage::error(
                    &id,
                    "unauthorized",
                    "commands need the bearer token: open the WebSocket with subprotocol bearer.<token> or send {\"type\":\"auth\",\"token\":…}",
                ));
            }
            let action: WsAction = match serde_json::from_value(action) {
                Ok(a) => a,
                Err(e) => return Some(ServerMessage::error(&id, "bad_request", e.to_string())),
            };
            let Ok(permit) = in_flight.clone().try_acquire_owned() else {
                return Some(ServerMessage::error(
                    &id,
                    "busy",
                    format!("{MAX_IN_FLIGHT} commands of this connection are still running"),
                ));
            };
            let (s, replies, who) = (s.clone(), replies.clone(), who.clone());
            tokio::spawn(async move {
                let v = match command(&s, &who, action).await {
                    Ok(result) => ServerMessage::ok(id, result),
                    Err(e) => ServerMessage::error(&id, e.code, e.message),
                };
                // room for every permit's reply: this never waits long
                let _ = replies.send(v).await;
                drop(permit);
            });
            None
        }
    }
}

fn to_json<T: Serialize>(v: &T) -> Value {
    serde_json::to_value(v).unwrap_or_default()
}

/// A WebSocket command: the same actions, checks and events as the REST
/// calls of the same name.
async fn command(s: &AppState, who: &Who, a: WsAction) -> ApiResult<Value> {
    let sysid = |v: i64| SysId::parse(&v.to_string()).map(|s| s.0);
    let (action, mission, opts) = match a {
        WsAction::Start {
            mission,
            partial,
            wait_s,
        } => (Lifecycle::Start, mission, start_options(partial, wait_s)?),
        WsAction::Pause { mission } => (Lifecycle::Pause, mission, StartOptions::default()),
        WsAction::Resume { mission } => (Lifecycle::Resume, mission, StartOptions::default()),
        WsAction::Abort { mission } => (Lifecycle::Abort, mission, StartOptions::default()),
        WsAction::Arm { vessel } => {
            return Ok(to_json(&set_armed(s, who, sysid(vessel)?, true).await?.0));
        }
        WsAction::Disarm { vessel } => {
            return Ok(to_json(&set_armed(s, who, sysid(vessel)?, false).await?.0));
        }
        WsAction::Mode { vessel, mode } => {
            return Ok(to_json(&set_mode(s, who, sysid(vessel)?, &mode).await?.0));
        }
    };
    Ok(to_json(&lifecycle(s, who, mission, action, opts).await?))
}

/// What a mission's log gained since (`cells`, `history`) offsets.
struct Since {
    cells: Vec<u32>,
    times: Vec<f64>,
    conf: Vec<Option<f64>>,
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
    let mut conf = Vec::with_capacity(n - off);
    while off < n {
        let g = read();
        let end = (off + SLICE).min(n);
        cells.extend_from_slice(&g.cells[off..end]);
        times.extend(g.times[off..end].iter().map(|t| round(*t as f64, 1)));
        conf.extend((off..end).map(|k| {
            g.confidence
                .get(k)
                .filter(|c| c.is_finite())
                .map(|c| round(*c as f64, 3))
        }));
        off = end;
    }
    Since {
        cells,
        times,
        conf,
        history,
        next,
    }
}

async fn missions_list(s: &AppState) -> MissionList {
    match s.store.missions().await {
        Ok(rows) => MissionList::Missions(
            rows.iter()
                .map(|r| MissionBrief {
                    id: r.id,
                    name: r.name.clone(),
                    state: s.missions.status(r.id).map_or(r.state, |l| l.state),
                    error: r.error.clone(),
                    archived_ms: r.archived_ms,
                    method: serde_json::from_str::<Value>(&r.spec)
                        .ok()
                        .and_then(|v| serde_json::from_value(v.get("method")?.clone()).ok()),
                })
                .collect(),
        ),
        Err(e) => MissionList::Unavailable {
            error: e.to_string(),
        },
    }
}

async fn send(sock: &mut WebSocket, m: &ServerMessage, stats: &WsStats) -> bool {
    let text = serde_json::to_string(m).unwrap_or_default();
    stats.bytes_sent.fetch_add(text.len() as u64, Relaxed);
    stats.messages_sent.fetch_add(1, Relaxed);
    sock.send(Message::Text(text.into())).await.is_ok()
}

/// Counts a connected client while it lives.
struct Connected(Arc<WsStats>);

impl Connected {
    fn new(stats: &Arc<WsStats>) -> Self {
        stats.clients.fetch_add(1, Relaxed);
        Connected(stats.clone())
    }
}

impl Drop for Connected {
    fn drop(&mut self) {
        self.0.clients.fetch_sub(1, Relaxed);
    }
}

fn fleet(s: &AppState) -> Vec<CompactVessel> {
    s.link.vehicles().iter().map(CompactVessel::of).collect()
}

/// What a new client gets first; `offsets` start after what it carries.
async fn snapshot(
    s: &AppState,
    authorized: bool,
    offsets: &mut HashMap<i64, (usize, usize)>,
) -> ServerMessage {
    let mut active = Vec::new();
    for Live { meta, status, log } in s.missions.live() {
        let d = log_since(&log, 0, 0);
        offsets.insert(meta.id, d.next);
        let status = status.borrow().clone();
        active.push(ActiveSnapshot {
            meta,
            status,
            cells: d.cells,
            times: d.times,
            conf: d.conf,
            history: d.history,
        });
    }
    ServerMessage::Snapshot(Snapshot {
        time_ms: now_ms(),
        fleet: fleet(s),
        missions: missions_list(s).await,
        active,
        events: s.store.events(None, 0, 50).await.unwrap_or_default(),
        store: s.store.health(),
        may_command: authorized,
    })
}

/// A tick: what changed since `offsets`; `list_due` asks for the mission
/// list (and is set when a mission came or went).
async fn tick(
    s: &AppState,
    offsets: &mut HashMap<i64, (usize, usize)>,
    list_due: &mut bool,
) -> ServerMessage {
    let mut active = Vec::new();
    for Live { meta, status, log } in s.missions.live() {
        let entry = offsets.get(&meta.id).copied();
        let (c0, h0) = entry.unwrap_or((0, 0));
        let d = log_since(&log, c0, h0);
        offsets.insert(meta.id, d.next);
        // a mission that started since the snapshot: its facts once
        *list_due |= entry.is_none();
        active.push(ActiveTick {
            id: meta.id,
            status: CompactStatus::of(&status.borrow()),
            cells: d.cells,
            times: d.times,
            conf: d.conf,
            history: d.history,
            meta: entry.is_none().then_some(meta),
        });
    }
    let before = offsets.len();
    offsets.retain(|id, _| active.iter().any(|a| a.id == *id));
    *list_due |= offsets.len() != before;
    let (missions, store) = if std::mem::take(list_due) {
        (Some(missions_list(s).await), Some(s.store.health()))
    } else {
        (None, None)
    };
    ServerMessage::Tick(Tick {
        time_ms: now_ms(),
        fleet: fleet(s),
        active,
        missions,
        store,
    })
}

async fn client(mut sock: WebSocket, s: Arc<AppState>, who: Who, mut authorized: bool) {
    let _counted = Connected::new(&s.ws);
    let stats = &*s.ws.clone();
    let (replies, mut reply_rx) = mpsc::channel::<ServerMessage>(MAX_IN_FLIGHT);
    let in_flight = Arc::new(tokio::sync::Semaphore::new(MAX_IN_FLIGHT));
    let mut offsets: HashMap<i64, (usize, usize)> = HashMap::new();
    let first = snapshot(&s, authorized, &mut offsets).await;
    if !send(&mut sock, &first, stats).await {
        return;
    }
    let mut link_events = s.link.subscribe();
    let mut mission_events = s.missions.bus().subscribe();
    let mut every = tokio::time::interval(Duration::from_millis(100));
    every.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut list_due = true;
    loop {
        let out = tokio::select! {
            _ = every.tick() => Some(tick(&s, &mut offsets, &mut list_due).await),
            e = link_events.recv() => match e {
                Ok(e) => Some(ServerMessage::Event(EventFrame::Link(e))),
                Err(RecvError::Lagged(_)) => None,
                Err(RecvError::Closed) => break,
            },
            e = mission_events.recv() => match e {
                Ok(e) => {
                    list_due = true;
                    Some(ServerMessage::Event(EventFrame::Mission(e)))
                }
                Err(RecvError::Lagged(_)) => None,
                Err(RecvError::Closed) => break,
            },
            m = sock.recv() => match m {
                None | Some(Err(_)) | Some(Ok(Message::Close(_))) => break,
                Some(Ok(Message::Text(t))) => {
                    stats.commands.fetch_add(1, Relaxed);
                    on_text(t.as_str(), &s, &who, &mut authorized, &replies, &in_flight)
                }
                Some(Ok(Message::Binary(_))) => Some(ServerMessage::error(
                    &CommandId::None,
                    "bad_request",
                    "binary frames are not commands; send JSON text",
                )),
                Some(Ok(_)) => None,
            },
            Some(v) = reply_rx.recv() => Some(v),
            _ = s.shutdown.cancelled() => break,
        };
        if let Some(m) = out
            && !send(&mut sock, &m, stats).await
        {
            break;
        }
    }
    tracing::debug!(who = %who, "WebSocket client left");
}
