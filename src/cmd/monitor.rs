//! `usv-gcs monitor`: listen for vehicles and print the fleet and link
//! events (a MAVLink link check).

use std::path::PathBuf;

use clap::Args;

use super::{Failure, runtime, stop_signal};

#[derive(Args)]
pub struct MonitorArgs {
    /// Endpoints: udpin:ADDR:PORT (default udpin:0.0.0.0:14550), udpout:HOST:PORT, tcp:HOST:PORT,
    /// tcpin:ADDR:PORT, serial:DEVICE:BAUD,
    /// each optionally signed: ADDR,key=FILE[,link-id=N][,allow-unsigned][,state=FILE].
    #[arg(long = "endpoint", default_value = "udpin:0.0.0.0:14550")]
    endpoints: Vec<usv_gcs::link::EndpointSpec>,
    /// Write every frame in and out to this .tlog file.
    #[arg(long)]
    tlog: Option<PathBuf>,
    /// Stop after this many seconds (default: run until Ctrl-C).
    #[arg(long)]
    seconds: Option<f64>,
}

pub fn run(a: MonitorArgs) -> Result<(), Failure> {
    let (endpoints, signing) = usv_gcs::link::EndpointSpec::split(&a.endpoints);
    let cfg = usv_gcs::link::LinkConfig {
        endpoints,
        signing,
        tlog: a.tlog.clone(),
        ..Default::default()
    };
    runtime()?.block_on(async move {
        let link = usv_gcs::link::Link::start(cfg)
            .await
            .map_err(|e| Failure::Other(anyhow::anyhow!("{e}")))?;
        for (spec, addr) in a.endpoints.iter().zip(link.local_addrs()) {
            let ep = &spec.endpoint;
            let signed = if spec.signing.is_some() { " (signed)" } else { "" };
            match addr {
                Some(addr) => println!("listening: {ep} (bound {addr}){signed}"),
                None => println!("connecting: {ep}{signed}"),
            }
        }
        let mut events = link.subscribe();
        let mut tick = tokio::time::interval(std::time::Duration::from_secs(2));
        let deadline = a.seconds.map(|s| tokio::time::Instant::now() + std::time::Duration::from_secs_f64(s.max(0.0)));
        loop {
            let stop = async {
                match deadline {
                    Some(d) => tokio::time::sleep_until(d).await,
                    None => std::future::pending().await,
                }
            };
            tokio::select! {
                _ = stop_signal() => break,
                _ = stop => break,
                e = events.recv() => {
                    if let Ok(e) = e {
                        println!("event: {}", serde_json::to_string(&e).unwrap_or_default());
                    }
                }
                _ = tick.tick() => {
                    for v in link.vehicles() {
                        println!(
                            "sysid {:>3} {:<13} {:<12} {:<8} {:<5} link {:<4} pos {} fix {:?} rx {} lost {}",
                            v.system_id,
                            v.vehicle_type_name,
                            v.mode_name.clone().unwrap_or_else(|| v.mode.to_string()),
                            if v.armed { "ARMED" } else { "disarmed" },
                            v.autopilot_name,
                            format!("{:?}", v.link).to_lowercase(),
                            v.position.map_or("-".to_string(), |p| format!("{:.6},{:.6}", p.lat, p.lon)),
                            v.gps_fix,
                            v.packets_received,
                            v.packets_lost,
                        );
                    }
                }
            }
        }
        link.shutdown();
        Ok(())
    })
}
