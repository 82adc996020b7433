//! `usv-gcs load`: a measured load run (N boats at 10 Hz, a running
//! mission, M WebSocket clients).

use clap::Args;

use super::{Failure, runtime, usage};

#[derive(Args)]
pub struct LoadArgs {
    #[arg(long, default_value_t = 100, value_parser = clap::value_parser!(u32).range(1..=250))]
    boats: u32,
    #[arg(long, default_value_t = 20, value_parser = clap::value_parser!(u32).range(0..=500))]
    clients: u32,
    /// Seconds to measure after a 10 s warm-up.
    #[arg(long, default_value_t = 30.0)]
    seconds: f64,
    /// Side of the static square mission, m.
    #[arg(long, default_value_t = 500.0)]
    side: f64,
    /// The mission's method (default: the live default).
    #[arg(long, default_value_t = usv_gcs::planner::Method::Central)]
    method: usv_gcs::planner::Method,
    /// Turn the safety filter off (live missions have it on).
    #[arg(long)]
    no_safety: bool,
    /// The boats start spread over a square of this side, m (default: bunched, 30 m).
    #[arg(long, default_value_t = usv_gcs::sim::SimConfig::DEFAULT_SPREAD_M)]
    spread: f64,
}

pub fn run(a: LoadArgs) -> Result<(), Failure> {
    if !(a.seconds.is_finite() && a.seconds > 0.0 && a.seconds <= 3600.0) {
        return Err(usage(format!(
            "--seconds {}: must be in (0, 3600]",
            a.seconds
        )));
    }
    if !(a.side.is_finite() && a.side >= 20.0 && a.side <= 2000.0) {
        return Err(usage(format!("--side {}: must be 20..=2000 m", a.side)));
    }
    if !(a.spread.is_finite() && a.spread >= 0.0 && a.spread <= a.side) {
        return Err(usage(format!(
            "--spread {}: must be 0..=--side ({}) m",
            a.spread, a.side
        )));
    }
    let cfg = usv_gcs::load::LoadConfig {
        boats: a.boats as usize,
        clients: a.clients as usize,
        seconds: a.seconds,
        side_m: a.side,
        method: a.method,
        safety: !a.no_safety,
        spread_m: a.spread,
    };
    let out = runtime()?
        .block_on(usv_gcs::load::run(cfg))
        .map_err(|e| Failure::Other(anyhow::anyhow!("load run: {e}")))?;
    println!("{}", serde_json::to_string_pretty(&out).unwrap_or_default());
    Ok(())
}
