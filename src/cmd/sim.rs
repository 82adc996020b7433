//! `usv-gcs sim`: simulated boats (ArduPilot Rover, boat frame) that talk
//! MAVLink to a ground station.

use std::path::PathBuf;

use clap::Args;
use usv_gcs::config::parse_latlon;

use super::{Failure, runtime, stop_signal, usage};

#[derive(Args)]
pub struct SimArgs {
    /// Number of boats (system ids 1..=N).
    #[arg(long, default_value_t = 5)]
    pub boats: usize,
    /// Ground station address the boats send to.
    #[arg(long, default_value = "127.0.0.1:14550")]
    gcs: std::net::SocketAddr,
    /// Simulated seconds per wall-clock second.
    #[arg(long, default_value_t = 1.0)]
    speedup: f64,
    /// Home / EKF origin of the boats, LAT,LON in degrees.
    #[arg(long, default_value = "22.5,113.9", value_parser = parse_latlon, allow_hyphen_values = true)]
    pub origin: usv_gcs::geo::LatLon,
    /// Seed for start positions, loss and noise.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Packets lost in each direction, percent.
    #[arg(long, default_value_t = 0.0)]
    loss: f64,
    /// Latency added in each direction, ms.
    #[arg(long, default_value_t = 0)]
    latency: u64,
    /// How the receivers err: `none`, `rtk` (2 cm), `standard` (1 m),
    /// `degraded` (3 m), or σ in metres with an optional correlation time
    /// (`0.5`, `2:30`): a slowly wandering error, as an EKF's output has.
    #[arg(long, default_value = "none", value_parser = usv_gcs::gnss::Gnss::parse)]
    gnss: usv_gcs::gnss::Gnss,
    /// The receivers' error σ in metres (the same as `--gnss σ`).
    #[arg(long, conflicts_with = "gnss")]
    gps_noise: Option<f64>,
    /// System id of the first boat.
    #[arg(long, default_value_t = 1)]
    first_sysid: u8,
    /// Sign MAVLink 2 with the key in this file (64 hex digits or a
    /// passphrase) and drop unsigned or badly signed frames.
    #[arg(long)]
    signing_key: Option<PathBuf>,
    /// Simulated seconds after boot with failing pre-arm checks, as
    /// ArduPilot SITL's estimator takes (0: armable at once).
    #[arg(long, default_value_t = 40.0)]
    prearm: f64,
    /// Water current, m/s, flowing towards --current-to degrees (compass).
    #[arg(long, default_value_t = 0.0)]
    current: f64,
    #[arg(long, default_value_t = 90.0)]
    current_to: f64,
    /// Wind gusts pushing the boats, standard deviation m/s.
    #[arg(long, default_value_t = 0.0)]
    gusts: f64,
    /// An autopilot parameter set at boot, NAME=VALUE (repeatable), e.g.
    /// FS_GCS_ENABLE=1.
    #[arg(long = "param", value_parser = parse_param)]
    params: Vec<(String, f32)>,
}

fn parse_param(s: &str) -> Result<(String, f32), String> {
    let (n, v) = s
        .split_once('=')
        .ok_or_else(|| format!("{s:?}: expected NAME=VALUE"))?;
    let v: f32 = v
        .trim()
        .parse()
        .map_err(|_| format!("{s:?}: {v:?} is not a number"))?;
    if !v.is_finite() || n.trim().is_empty() || n.len() > 16 {
        return Err(format!("{s:?}: not a parameter"));
    }
    Ok((n.trim().to_string(), v))
}

pub fn run(a: SimArgs) -> Result<(), Failure> {
    let mut cfg = usv_gcs::sim::SimConfig::new(a.boats, a.gcs);
    cfg.speedup = a.speedup;
    cfg.origin = a.origin;
    cfg.seed = a.seed;
    cfg.loss_pct = a.loss;
    cfg.latency_ms = a.latency;
    cfg.gnss = match a.gps_noise {
        Some(s) => usv_gcs::gnss::Gnss::parse(&s.to_string()).map_err(usage)?,
        None => a.gnss,
    };
    cfg.first_sysid = a.first_sysid;
    cfg.prearm_s = a.prearm;
    cfg.current_mps = a.current;
    cfg.current_to_deg = a.current_to;
    cfg.gust_mps = a.gusts;
    cfg.params = a.params.clone();
    if let Some(path) = &a.signing_key {
        cfg.signing = Some(usv_gcs::link::SigningKey::from_file(path).map_err(usage)?);
    }
    cfg.validate().map_err(usage)?;
    runtime()?.block_on(async move {
        let fleet = usv_gcs::sim::SimFleet::spawn(cfg.clone())
            .await
            .map_err(|e| Failure::Other(anyhow::anyhow!("starting the boats: {e}")))?;
        for b in &fleet.boats {
            println!(
                "boat sysid {} on {} -> gcs {}",
                b.sysid, b.local_addr, cfg.gcs
            );
        }
        println!(
            "{} simulated boats running at {}x; Ctrl-C to stop",
            fleet.boats.len(),
            cfg.speedup
        );
        stop_signal().await;
        drop(fleet);
        Ok(())
    })
}
