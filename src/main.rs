//! The `usv-gcs` command line: argument parsing only; the work is in the library.

use std::io::{IsTerminal, Write};
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use clap::{Args, Parser, Subcommand};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use usv_gcs::planner::{Method, PlannerConfig};
use usv_gcs::simulate::{self, RunSpec, SimulateError};

#[derive(Parser)]
#[command(
    name = "usv-gcs",
    version,
    about = "MAVLink ground-control mission service for USV fleets"
)]
struct Cli {
    /// With no command: `serve --sim 5` with the default mission (the main job).
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Subcommand)]
enum Command {
    /// Run the coverage planner headless (no network), faster than real time,
    /// and report the paper's metrics.
    Simulate(SimulateArgs),
    /// Run simulated boats (ArduPilot Rover, boat frame) that talk MAVLink to a ground station.
    Sim(SimArgs),
    /// Listen for vehicles and print the fleet and link events (a MAVLink link check).
    Monitor(MonitorArgs),
    /// The mission service: MAVLink link, missions, REST API (and built-in boats with --sim).
    Serve(ServeArgs),
    /// A measured load run: N boats at 10 Hz, a running mission, M WebSocket clients.
    Load(LoadArgs),
}

#[derive(Args)]
struct LoadArgs {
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
}

#[derive(Args, Default)]
struct ServeArgs {
    /// Built-in simulated boats, talking to the server over UDP on loopback.
    #[arg(long)]
    sim: Option<usize>,
    /// Simulated seconds per wall second (mission clock and built-in boats).
    #[arg(long)]
    speedup: Option<f64>,
    /// SQLite database file (created if missing).
    #[arg(long)]
    db: Option<PathBuf>,
    /// MAVLink endpoints (repeatable): udpin:ADDR:PORT, udpout:HOST:PORT,
    /// tcp:HOST:PORT (a SITL, router or BlueOS; names resolved on every
    /// reconnect), tcpin:ADDR:PORT (a TCP server), serial:DEVICE:BAUD (a
    /// SiK/RFD900 radio), each optionally signed:
    /// ADDR,key=FILE[,link-id=N][,allow-unsigned][,state=FILE]
    /// (FILE: 64 hex digits or a passphrase, as MAVProxy's `signing key`).
    #[arg(long)]
    mavlink: Vec<usv_gcs::link::EndpointSpec>,
    /// HTTP address of the API and dashboard.
    #[arg(long)]
    http: Option<std::net::SocketAddr>,
    /// A TOML file with any of: db, http, mavlink (list), sim, speedup, origin = [lat, lon], tlog_dir.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Where built-in boats start and the default mission is centred, LAT,LON.
    #[arg(long, value_parser = parse_latlon, allow_hyphen_values = true)]
    origin: Option<usv_gcs::geo::LatLon>,
    /// Directory for .tlog files: one per mission run (mission-ID-run-RUN-MS.tlog,
    /// the frames from and to its boats) and a rotating log of the whole link
    /// (default: tlogs/ beside the database).
    #[arg(long)]
    tlog_dir: Option<PathBuf>,
    /// Do not create the default mission on an empty database.
    #[arg(long)]
    no_default_mission: bool,
    /// The API bearer token. Prefer the api-token file beside the database
    /// (made on first start, mode 0600) or the USV_GCS_TOKEN variable: a
    /// token given as this flag is visible to every user in `ps`.
    #[arg(long, env = "USV_GCS_TOKEN", hide_env_values = true)]
    token: Option<String>,
    /// Allow read-only API requests without the token.
    #[arg(long)]
    public_reads: bool,
    /// Sign MAVLink 2 on every endpoint (and the built-in boats) with the key
    /// in mavlink-signing.key beside the database, generated (0600) on first
    /// use; endpoints with their own key=FILE keep it.
    #[arg(long)]
    signing: bool,
    /// A host name the API is reached by (repeatable); IP addresses and
    /// localhost always are. Other Host headers are refused (DNS rebinding).
    #[arg(long = "allow-host")]
    allow_host: Vec<String>,
    /// An origin (scheme://host[:port]) the dashboard's WebSocket may be
    /// opened from besides the server's own (repeatable).
    #[arg(long = "allow-origin")]
    allow_origin: Vec<String>,
    /// Delete track points and events of finished missions after this many
    /// days (default: keep them; link events are capped at 100 000 rows).
    #[arg(long, value_parser = parse_days)]
    retention_days: Option<f64>,
    /// Built-in boats: simulated seconds after boot with failing pre-arm
    /// checks, as ArduPilot SITL (default 40; 0: armable at once).
    #[arg(long)]
    sim_prearm: Option<f64>,
    /// Built-in boats: a water current, m/s, flowing east.
    #[arg(long)]
    sim_current: Option<f64>,
    /// Built-in boats: wind gusts, standard deviation m/s.
    #[arg(long)]
    sim_gusts: Option<f64>,
}

fn parse_days(s: &str) -> Result<f64, String> {
    let d: f64 = s
        .parse()
        .map_err(|_| format!("{s:?} is not a number of days"))?;
    if !(d.is_finite() && d > 0.0 && d <= 36_500.0) {
        return Err(format!("{d}: must be in (0, 36500] days"));
    }
    Ok(d)
}

#[derive(serde::Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct ServeFile {
    db: Option<PathBuf>,
    http: Option<std::net::SocketAddr>,
    mavlink: Option<Vec<String>>,
    sim: Option<usize>,
    speedup: Option<f64>,
    origin: Option<[f64; 2]>,
    tlog_dir: Option<PathBuf>,
    signing: Option<bool>,
    retention_days: Option<f64>,
    allow_host: Option<Vec<String>>,
    allow_origin: Option<Vec<String>>,
}

#[derive(Args)]
struct SimArgs {
    /// Number of boats (system ids 1..=N).
    #[arg(long, default_value_t = 5)]
    boats: usize,
    /// Ground station address the boats send to.
    #[arg(long, default_value = "127.0.0.1:14550")]
    gcs: std::net::SocketAddr,
    /// Simulated seconds per wall-clock second.
    #[arg(long, default_value_t = 1.0)]
    speedup: f64,
    /// Home / EKF origin of the boats, LAT,LON in degrees.
    #[arg(long, default_value = "22.5,113.9", value_parser = parse_latlon, allow_hyphen_values = true)]
    origin: usv_gcs::geo::LatLon,
    /// Seed for start positions, loss and noise.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Packets lost in each direction, percent.
    #[arg(long, default_value_t = 0.0)]
    loss: f64,
    /// Latency added in each direction, ms.
    #[arg(long, default_value_t = 0)]
    latency: u64,
    /// Standard deviation of reported positions, m.
    #[arg(long, default_value_t = 0.0)]
    gps_noise: f64,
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

#[derive(Args)]
struct MonitorArgs {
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

fn parse_latlon(s: &str) -> Result<usv_gcs::geo::LatLon, String> {
    let (a, b) = s
        .split_once(',')
        .ok_or_else(|| format!("{s:?}: expected LAT,LON"))?;
    let p = usv_gcs::geo::LatLon::new(
        a.trim()
            .parse()
            .map_err(|_| format!("{a:?} is not a latitude"))?,
        b.trim()
            .parse()
            .map_err(|_| format!("{b:?} is not a longitude"))?,
    );
    if !p.is_valid() {
        return Err(format!("{s:?} is not a position"));
    }
    Ok(p)
}

fn runtime() -> Result<tokio::runtime::Runtime, Failure> {
    tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .map_err(|e| Failure::Other(anyhow::anyhow!("tokio runtime: {e}")))
}

/// Waits for Ctrl-C (SIGINT) or SIGTERM (what systemd and Docker send) and
/// names which.
async fn stop_signal() -> &'static str {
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

fn init_logging() {
    let filter = tracing_subscriber::EnvFilter::try_from_env("USV_GCS_LOG")
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .try_init();
}

fn sim_cmd(a: SimArgs) -> Result<(), Failure> {
    let mut cfg = usv_gcs::sim::SimConfig::new(a.boats, a.gcs);
    cfg.speedup = a.speedup;
    cfg.origin = a.origin;
    cfg.seed = a.seed;
    cfg.loss_pct = a.loss;
    cfg.latency_ms = a.latency;
    cfg.gps_noise_m = a.gps_noise;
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
    init_logging();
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

fn serve_config(a: &ServeArgs) -> Result<usv_gcs::app::ServeConfig, Failure> {
    let file: ServeFile = match &a.config {
        Some(p) => {
            let text = std::fs::read_to_string(p)
                .map_err(|e| usage(format!("--config {}: {e}", p.display())))?;
            toml::from_str(&text).map_err(|e| usage(format!("--config {}: {e}", p.display())))?
        }
        None => ServeFile::default(),
    };
    let db =
        a.db.clone()
            .or(file.db)
            .unwrap_or_else(|| PathBuf::from("data/usv-gcs.db"));
    let mut cfg = usv_gcs::app::ServeConfig::new(db.clone());
    if let Some(h) = a.http.or(file.http) {
        cfg.http = h;
    }
    if !a.mavlink.is_empty() {
        cfg.mavlink = a.mavlink.clone();
    } else if let Some(list) = file.mavlink {
        cfg.mavlink = list
            .iter()
            .map(|s| {
                s.parse()
                    .map_err(|e: String| usage(format!("--config mavlink: {e}")))
            })
            .collect::<Result<_, _>>()?;
    }
    cfg.sim = a.sim.or(file.sim).unwrap_or(0);
    cfg.speedup = a.speedup.or(file.speedup).unwrap_or(1.0);
    if let Some(o) = a.origin {
        cfg.origin = o;
    } else if let Some([lat, lon]) = file.origin {
        cfg.origin = usv_gcs::geo::LatLon::new(lat, lon);
    }
    cfg.tlog_dir = Some(a.tlog_dir.clone().or(file.tlog_dir).unwrap_or_else(|| {
        db.parent()
            .map(|p| p.join("tlogs"))
            .unwrap_or_else(|| PathBuf::from("tlogs"))
    }));
    cfg.default_mission = !a.no_default_mission;
    cfg.token = a.token.clone();
    cfg.public_reads = a.public_reads;
    cfg.sign_all = a.signing || file.signing.unwrap_or(false);
    cfg.sim_prearm_s = a.sim_prearm.unwrap_or(40.0);
    cfg.sim_current_mps = a.sim_current.unwrap_or(0.0);
    cfg.sim_gust_mps = a.sim_gusts.unwrap_or(0.0);
    if let Some(d) = a.retention_days.or(file.retention_days) {
        parse_days(&d.to_string()).map_err(|e| usage(format!("retention_days: {e}")))?;
        cfg.retention = Some(std::time::Duration::from_secs_f64(d * 86_400.0));
    }
    cfg.hosts.hosts = [a.allow_host.clone(), file.allow_host.unwrap_or_default()].concat();
    cfg.hosts.origins = [
        a.allow_origin.clone(),
        file.allow_origin.unwrap_or_default(),
    ]
    .concat();
    Ok(cfg)
}

fn serve_cmd(a: ServeArgs) -> Result<(), Failure> {
    let cfg = serve_config(&a)?;
    init_logging();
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
        println!("{why}: stopping; running missions are kept as interrupted, boats LOITER");
        app.stop().await;
        Ok(())
    })
}

fn load_cmd(a: LoadArgs) -> Result<(), Failure> {
    if !(a.seconds.is_finite() && a.seconds > 0.0 && a.seconds <= 3600.0) {
        return Err(usage(format!(
            "--seconds {}: must be in (0, 3600]",
            a.seconds
        )));
    }
    if !(a.side.is_finite() && a.side >= 20.0 && a.side <= 2000.0) {
        return Err(usage(format!("--side {}: must be 20..=2000 m", a.side)));
    }
    let cfg = usv_gcs::load::LoadConfig {
        boats: a.boats as usize,
        clients: a.clients as usize,
        seconds: a.seconds,
        side_m: a.side,
    };
    let out = runtime()?
        .block_on(usv_gcs::load::run(cfg))
        .map_err(|e| Failure::Other(anyhow::anyhow!("load run: {e}")))?;
    println!("{}", serde_json::to_string_pretty(&out).unwrap_or_default());
    Ok(())
}

fn monitor_cmd(a: MonitorArgs) -> Result<(), Failure> {
    init_logging();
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

#[derive(Args)]
struct SimulateArgs {
    /// Number of vessels.
    #[arg(long, short = 'n', value_parser = clap::value_parser!(u32).range(1..=1000))]
    vessels: Option<u32>,
    /// Seeds: a count K (seeds 1..=K), a list (3,7,9) or a range (10..20).
    /// (default 1; for --suite, a count K runs seeds 1..=K, default 20)
    #[arg(long, value_parser = parse_seeds)]
    seeds: Option<Seeds>,
    /// Growing area INITIAL:FINAL in metres, each a side or WxH (default 30:50).
    #[arg(long, value_parser = simulate::parse_area, conflicts_with = "static_side")]
    area: Option<(usv_gcs::planner::Extent, usv_gcs::planner::Extent)>,
    /// Growth of each side per second, m/s (default 1.0).
    #[arg(long, conflicts_with = "static_side", allow_negative_numbers = true)]
    growth: Option<f64>,
    /// A static square area of this side, m.
    #[arg(long = "static", value_name = "SIDE", allow_negative_numbers = true)]
    static_side: Option<f64>,
    /// Method(s), comma-separated: paper, shared, lawnmower, cells, central.
    #[arg(long, default_value = "paper", value_delimiter = ',')]
    method: Vec<Method>,
    /// Run a whole suite instead: `standard` (every method, n ∈ {1,2,3,5,8,10},
    /// static 50 m and growing 30→50 m at 0.5 and 1.0 m/s, 20 seeds).
    #[arg(long, value_parser = ["standard"])]
    suite: Option<String>,
    /// Where the suite writes suite.md, suite.json, t99.svg and coverage.svg.
    #[arg(long, value_name = "DIR", requires = "suite")]
    out: Option<PathBuf>,
    /// Set a planner parameter, e.g. --set k1=0.05 (repeatable).
    #[arg(long = "set", value_name = "NAME=VALUE")]
    set: Vec<String>,
    /// A TOML file of planner parameters (applied before --set).
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// A JSON list of initial states [{"x","y","vx","vy"}, ...] to start every run from.
    #[arg(long, value_name = "FILE")]
    init: Option<PathBuf>,
    /// Give up a run at this simulated time, s.
    #[arg(long, default_value_t = 600.0, allow_negative_numbers = true)]
    max_time: f64,
    /// Print one JSON object per run and a summary (JSON lines) instead of the table.
    #[arg(long)]
    json: bool,
    /// Write a per-tick trace: JSON lines, or CSV if FILE ends in .csv.
    #[arg(long, value_name = "FILE")]
    trace: Option<PathBuf>,
}

#[derive(Clone)]
struct Seeds(Vec<u64>);

fn parse_seeds(s: &str) -> Result<Seeds, String> {
    simulate::parse_seeds(s).map(Seeds)
}

/// A user error: exit status 2 with a message, as for bad flags.
struct Usage(String);

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command.unwrap_or(Command::Serve(ServeArgs {
        sim: Some(5),
        ..ServeArgs::default()
    })) {
        Command::Simulate(args) => simulate_cmd(args),
        Command::Sim(args) => sim_cmd(args),
        Command::Monitor(args) => monitor_cmd(args),
        Command::Serve(args) => serve_cmd(args),
        Command::Load(args) => load_cmd(args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(Failure::Usage(Usage(msg))) => {
            eprintln!("error: {msg}");
            ExitCode::from(2)
        }
        Err(Failure::Other(e)) => {
            eprintln!("error: {e:#}");
            ExitCode::from(1)
        }
    }
}

enum Failure {
    Usage(Usage),
    Other(anyhow::Error),
}

impl From<anyhow::Error> for Failure {
    fn from(e: anyhow::Error) -> Self {
        Failure::Other(e)
    }
}

impl From<SimulateError> for Failure {
    fn from(e: SimulateError) -> Self {
        Failure::Usage(Usage(e.to_string()))
    }
}

fn usage(msg: impl Into<String>) -> Failure {
    Failure::Usage(Usage(msg.into()))
}

fn suite_cmd(a: &SimulateArgs, base: &PlannerConfig) -> Result<(), Failure> {
    let out_dir = a.out.clone().unwrap_or_else(|| PathBuf::from("suite"));
    std::fs::create_dir_all(&out_dir).with_context(|| format!("--out {}", out_dir.display()))?;
    let seeds = a.seeds.as_ref().map_or(20, |s| s.0.len() as u64);
    let bar = ProgressBar::new(0);
    if !std::io::stderr().is_terminal() {
        bar.set_draw_target(ProgressDrawTarget::hidden());
    }
    bar.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} runs, {elapsed} (eta {eta})")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let r = usv_gcs::suite::run(
        base,
        &Method::ALL,
        seeds,
        || bar.inc(1),
        |n| bar.set_length(n as u64),
    )?;
    bar.finish_and_clear();
    let md = r.markdown();
    let targets = r.targets();
    let write = |name: &str, text: &str| -> Result<(), Failure> {
        let p = out_dir.join(name);
        std::fs::write(&p, text).with_context(|| format!("writing {}", p.display()))?;
        Ok(())
    };
    let mut doc = md.clone();
    doc.push('\n');
    for l in &targets {
        doc.push_str(&format!("- {l}\n"));
    }
    doc.push_str(
        "\n![t99 against fleet size](t99.svg)\n\n![coverage against time](coverage.svg)\n",
    );
    write("suite.md", &doc)?;
    write(
        "suite.json",
        &serde_json::to_string_pretty(&r).context("serialising the suite")?,
    )?;
    write("t99.svg", &r.svg_t99())?;
    write("coverage.svg", &r.svg_coverage())?;
    let out = std::io::stdout();
    let mut out = out.lock();
    writeln!(out, "{md}").context("stdout")?;
    for l in &targets {
        writeln!(out, "{l}").context("stdout")?;
    }
    writeln!(
        out,
        "\n{} runs in {:.0} s; wrote suite.md, suite.json, t99.svg, coverage.svg to {}",
        r.cells.iter().map(|c| c.runs).sum::<usize>(),
        r.wall_s,
        out_dir.display()
    )
    .context("stdout")?;
    Ok(())
}

fn simulate_cmd(a: SimulateArgs) -> Result<(), Failure> {
    let mut cfg = match &a.config {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .map_err(|e| usage(format!("--config {}: {e}", path.display())))?;
            PlannerConfig::from_toml(&text)
                .map_err(|e| usage(format!("--config {}: {e}", path.display())))?
        }
        None => PlannerConfig::default(),
    };
    if let Some(side) = a.static_side {
        if !(side.is_finite() && side > 0.0) {
            return Err(usage(format!(
                "--static {side}: must be a positive side length in metres"
            )));
        }
        cfg.area_initial = usv_gcs::planner::Extent::square(side);
        cfg.area_final = usv_gcs::planner::Extent::square(side);
        cfg.growth = 0.0;
    }
    if let Some((i, f)) = a.area {
        cfg.area_initial = i;
        cfg.area_final = f;
    }
    if let Some(g) = a.growth {
        cfg.growth = g;
    }
    cfg.validate()
        .map_err(|e| usage(format!("scenario: {e}")))?;
    for kv in &a.set {
        let (k, v) = kv
            .split_once('=')
            .ok_or_else(|| usage(format!("--set {kv:?}: expected NAME=VALUE, e.g. k1=0.05")))?;
        cfg.set(k.trim(), v.trim())
            .map_err(|e| usage(format!("--set {kv}: {e}")))?;
    }
    if !(a.max_time.is_finite() && a.max_time > 0.0) {
        return Err(usage(format!("--max-time {}: must be > 0 s", a.max_time)));
    }
    let init = match &a.init {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .map_err(|e| usage(format!("--init {}: {e}", path.display())))?;
            Some(simulate::parse_init(&text)?)
        }
        None => None,
    };
    let vessels = match (&init, a.vessels) {
        (Some(v), Some(n)) if v.len() != n as usize => {
            return Err(usage(format!(
                "--init lists {} vessels but --vessels is {n}",
                v.len()
            )));
        }
        (Some(v), _) => v.len(),
        (None, n) => n.unwrap_or(5) as usize,
    };
    if a.suite.is_some() {
        return suite_cmd(&a, &cfg);
    }
    let mut methods = a.method.clone();
    methods.dedup();
    let seeds: Vec<u64> = a.seeds.as_ref().map_or(vec![1], |s| s.0.clone());
    let seeds = &seeds;
    let (max_time, trace) = (a.max_time, a.trace.is_some());
    let specs: Vec<RunSpec> = methods
        .iter()
        .flat_map(|&m| {
            let cfg = &cfg;
            let init = &init;
            seeds.iter().map(move |&seed| RunSpec {
                method: m,
                seed,
                vessels,
                cfg: cfg.clone(),
                init: init.clone(),
                max_time,
                trace,
            })
        })
        .collect();
    let bar = ProgressBar::new(specs.len() as u64);
    if a.json || specs.len() < 2 || !std::io::stderr().is_terminal() {
        bar.set_draw_target(ProgressDrawTarget::hidden());
    }
    bar.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} runs, {elapsed} (eta {eta})")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let runs = simulate::run_all(&specs, || bar.inc(1))?;
    bar.finish_and_clear();
    if let Some(path) = &a.trace {
        let csv = path
            .extension()
            .is_some_and(|e| e.eq_ignore_ascii_case("csv"));
        let f =
            std::fs::File::create(path).with_context(|| format!("--trace {}", path.display()))?;
        let mut w = std::io::BufWriter::new(f);
        simulate::write_trace(&mut w, csv, &runs)
            .with_context(|| format!("--trace {}", path.display()))?;
        w.flush()
            .with_context(|| format!("--trace {}", path.display()))?;
    }
    let results: Vec<_> = runs.into_iter().map(|(r, _)| r).collect();
    let summary = simulate::summarize(&results);
    let out = std::io::stdout();
    let mut out = out.lock();
    if a.json {
        for r in &results {
            let mut v = serde_json::to_value(r).context("serialising a run")?;
            v["kind"] = "run".into();
            writeln!(out, "{v}").context("stdout")?;
        }
        let v = serde_json::json!({ "kind": "summary", "config": cfg, "methods": summary });
        writeln!(out, "{v}").context("stdout")?;
    } else {
        let scenario = if cfg.growth == 0.0 {
            format!("static {}×{} m", cfg.area_final.w, cfg.area_final.h)
        } else {
            format!(
                "growing {}×{} → {}×{} m at {} m/s",
                cfg.area_initial.w,
                cfg.area_initial.h,
                cfg.area_final.w,
                cfg.area_final.h,
                cfg.growth
            )
        };
        writeln!(
            out,
            "usv-gcs simulate: {vessels} vessels, {} seed(s), {scenario}; cell {} m, d_s {} m, d_c {} m",
            seeds.len(),
            cfg.cell,
            cfg.d_s,
            cfg.d_c
        )
        .context("stdout")?;
        writeln!(out).context("stdout")?;
        write!(out, "{}", simulate::table(&summary)).context("stdout")?;
    }
    Ok(())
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
