//! The commands of the `usv-gcs` binary, one module each; what they share:
//! the exit status of a failure, the runtime, the stop signal.

pub mod load;
pub mod monitor;
pub mod serve;
pub mod sim;
pub mod simulate;

use usv_gcs::simulate::SimulateError;

/// How a command failed: a user error (exit status 2, as for bad flags) or
/// anything else (1).
pub enum Failure {
    Usage(String),
    Other(anyhow::Error),
}

impl From<anyhow::Error> for Failure {
    fn from(e: anyhow::Error) -> Self {
        Failure::Other(e)
    }
}

impl From<SimulateError> for Failure {
    fn from(e: SimulateError) -> Self {
        Failure::Usage(e.to_string())
    }
}

pub fn usage(msg: impl Into<String>) -> Failure {
    Failure::Usage(msg.into())
}

pub fn runtime() -> Result<tokio::runtime::Runtime, Failure> {
    tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .map_err(|e| Failure::Other(anyhow::anyhow!("tokio runtime: {e}")))
}

/// Waits for Ctrl-C (SIGINT) or SIGTERM (what systemd and Docker send) and
/// names which.
pub async fn stop_signal() -> &'static str {
    #[cfg(unix)]
    {
        use tokio::signal::unix::{SignalKind, signal};
        if let Ok(mut term) = signal(SignalKind::terminate()) {
            return tokio::select! {
                _ = tokio::signal::ctrl_c() => "interrupt",
                _ = term.recv() => "SIGTERM",
            };
        }
    }
    let _ = tokio::signal::ctrl_c().await;
    "interrupt"
}
