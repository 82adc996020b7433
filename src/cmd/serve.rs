//! `usv-gcs serve`: the mission service (MAVLink link, missions, REST API,
//! dashboard, and built-in boats with `--sim`).

use usv_gcs::config::ServeSettings;

use super::{Failure, runtime, stop_signal, usage};

pub fn run(settings: ServeSettings) -> Result<(), Failure> {
    let cfg = settings
        .with_file()
        .and_then(|s| s.resolve())
        .map_err(usage)?;
    runtime()?.block_on(async move {
        let app = usv_gcs::app::App::start(cfg.clone())
            .await
            .map_err(|e| Failure::Other(anyhow::anyhow!("{e}")))?;
        println!(
            "usv-gcs dashboard: http://{}/   (API: http://{}/api/v1)",
            app.http_addr, app.http_addr
        );
        if let Some(m) = app.mavlink_addr {
            println!("MAVLink: {m}");
        }
        if cfg.sim > 0 {
            println!("{} built-in simulated boats at {}x", cfg.sim, cfg.speedup);
        }
        println!("database: {}", cfg.db.display());
        match &app.new_token {
            Some(t) => println!("API token (new; kept in the api-token file beside the database, shown only now): {t}"),
            None => println!("API token: in the api-token file beside the database (or --token / USV_GCS_TOKEN)"),
        }
        let why = stop_signal().await;
        tracing::info!(signal = why, "stopping");
        println!("{why}: stopping; running missions are kept as interrupted, boats LOITER");
        app.stop().await;
        Ok(())
    })
}
