//! Logging: `RUST_LOG` filters (as every tracing program; `USV_GCS_LOG` is
//! read when it is unset, the name earlier versions used), `info` by
//! default. Text with colour only on a terminal (and never with
//! `NO_COLOR`), or one JSON object per line for log collectors.

use std::io::IsTerminal;

use tracing_subscriber::EnvFilter;

/// How log lines are written.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum LogFormat {
    /// Human-readable lines.
    #[default]
    Text,
    /// One JSON object per line (with the span fields: mission, request).
    Json,
}

/// The filter: `RUST_LOG`, else `USV_GCS_LOG`, else `info`. A filter that
/// does not parse is reported on stderr and `info` is used.
pub fn filter() -> EnvFilter {
    for var in ["RUST_LOG", "USV_GCS_LOG"] {
        match std::env::var(var) {
            Ok(v) if !v.trim().is_empty() => match EnvFilter::try_new(&v) {
                Ok(f) => return f,
                Err(e) => eprintln!("{var}={v:?}: {e}; logging at info"),
            },
            _ => {}
        }
    }
    EnvFilter::new("info")
}

/// Installs the global subscriber (once; later calls do nothing).
pub fn init(format: LogFormat) {
    let colour = std::io::stderr().is_terminal() && std::env::var_os("NO_COLOR").is_none();
    let builder = tracing_subscriber::fmt()
        .with_env_filter(filter())
        .with_writer(std::io::stderr);
    let _ = match format {
        LogFormat::Text => builder.with_ansi(colour).try_init(),
        LogFormat::Json => builder
            .json()
            .with_current_span(true)
            .with_span_list(false)
            .try_init(),
    };
}
