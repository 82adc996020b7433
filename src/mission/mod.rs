//! The domain: missions (what to cover, with which boats, how) and their
//! runs.
//!
//! - [`spec`]: what an operator uploads, validated and resolved.
//! - [`manager`]: the registry of active missions; start, pause, resume,
//!   abort, recovery after a restart, shutdown.
//! - [`control`]: one running mission's loop; [`tick`]: its pure step.
//! - [`engage`]: GUIDED + armed and LOITER for a set of boats, one retry policy.
//! - [`fleet`]: the port to the boats (the link, or a fake in tests).
//! - [`events`]: the mission event vocabulary and the bus to viewers and store.
//! - [`metrics`], [`live`], [`snapshot`]: run metrics and report, what live
//!   viewers see, stored maps and the coverage views made from them.

pub mod battery;
pub mod control;
#[cfg(test)]
mod dst;
pub mod engage;
pub mod events;
pub mod fence;
pub mod fleet;
pub mod lease;
pub mod live;
pub mod manager;
pub mod metrics;
pub mod promises;
pub mod recovery;
mod setpoint;
pub mod snapshot;
pub mod spec;
mod start;
pub mod tick;

use thiserror::Error;

use crate::store::StoreError;

pub use engage::{DEFAULT_START_WAIT_S, MAX_START_WAIT_S, StartOptions};
pub use manager::{Missions, spec_of};
pub use start::START_BUDGET_S;

#[derive(Debug, Error)]
pub enum MissionError {
    #[error("mission {0} not found")]
    NotFound(i64),
    /// The request conflicts with the mission's state (HTTP 409).
    #[error("{0}")]
    Conflict(String),
    /// A boat refused or did not answer (HTTP 409 with the reason).
    #[error("{0}")]
    Vessel(String),
    #[error("{0}")]
    Invalid(#[from] spec::SpecError),
    #[error(transparent)]
    Store(#[from] StoreError),
    #[error("{0}")]
    Internal(String),
}
