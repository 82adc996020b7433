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
//!
//! [`protocol`] has the messages as types; [`client`] serves one connection.

pub mod client;
pub mod protocol;

pub use client::{MAX_IN_FLIGHT, MAX_MESSAGE};
