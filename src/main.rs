//! The `usv-gcs` command line: the commands and their dispatch; each
//! command is a module of [`cmd`], the work is in the library.

mod cmd;

use std::process::ExitCode;

use clap::{Parser, Subcommand};
use cmd::Failure;
use usv_gcs::config::ServeSettings;
use usv_gcs::logging::LogFormat;

#[derive(Parser)]
#[command(
    name = "usv-gcs",
    version,
    about = "MAVLink ground-control mission service for USV fleets",
    after_help = "Logging: RUST_LOG (e.g. RUST_LOG=usv_gcs=debug,info; default info)."
)]
struct Cli {
    /// With no command: `serve --sim 5` with the default mission (the main job).
    #[command(subcommand)]
    command: Option<Command>,
    /// Log lines as text (colour only on a terminal) or one JSON object per line.
    #[arg(
        long,
        global = true,
        value_enum,
        env = "USV_GCS_LOG_FORMAT",
        default_value_t
    )]
    log_format: LogFormat,
}

#[derive(Subcommand)]
enum Command {
    /// Run the coverage planner headless (no network), faster than real time,
    /// and report the paper's metrics.
    Simulate(cmd::simulate::SimulateArgs),
    /// Run simulated boats (ArduPilot Rover, boat frame) that talk MAVLink to a ground station.
    Sim(cmd::sim::SimArgs),
    /// Listen for vehicles and print the fleet and link events (a MAVLink link check).
    Monitor(cmd::monitor::MonitorArgs),
    /// The mission service: MAVLink link, missions, REST API (and built-in boats with --sim).
    Serve(ServeSettings),
    /// A measured load run: N boats at 10 Hz, a running mission, M WebSocket clients.
    Load(cmd::load::LoadArgs),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let command = cli.command.unwrap_or_else(|| {
        Command::Serve(ServeSettings {
            sim: Some(5),
            ..ServeSettings::default()
        })
    });
    // simulate prints its tables on stdout and has nothing to log
    if !matches!(command, Command::Simulate(_)) {
        usv_gcs::logging::init(cli.log_format);
    }
    let result = match command {
        Command::Simulate(args) => cmd::simulate::run(args),
        Command::Sim(args) => cmd::sim::run(args),
        Command::Monitor(args) => cmd::monitor::run(args),
        Command::Serve(args) => cmd::serve::run(args),
        Command::Load(args) => cmd::load::run(args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(Failure::Usage(msg)) => {
            eprintln!("error: {msg}");
            ExitCode::from(2)
        }
        Err(Failure::Other(e)) => {
            eprintln!("error: {e:#}");
            ExitCode::from(1)
        }
    }
}
#[cfg(test)]
mod tests {
    use super::*;

    /// Southern and western sites: `--origin -35.36,149.16` is a value, not
    /// a flag (it was refused as "unexpected argument '-3'").
    #[test]
    fn negative_origins_parse() {
        let cli = Cli::try_parse_from(["usv-gcs", "serve", "--origin", "-35.36,149.16"])
            .unwrap_or_else(|e| panic!("{e}"));
        let Some(Command::Serve(a)) = cli.command else {
            panic!("not serve")
        };
        let o = a.origin.unwrap();
        assert_eq!((o.lat, o.lon), (-35.36, 149.16));
        let cli =
            Cli::try_parse_from(["usv-gcs", "sim", "--origin", "-33.9,-70.6", "--boats", "2"])
                .unwrap_or_else(|e| panic!("{e}"));
        let Some(Command::Sim(a)) = cli.command else {
            panic!("not sim")
        };
        assert_eq!((a.origin.lat, a.origin.lon, a.boats), (-33.9, -70.6, 2));
        assert!(Cli::try_parse_from(["usv-gcs", "serve", "--origin", "-95,0"]).is_err());
    }
}
