//! Wires the tasks of `usv-gcs serve` together: the MAVLink link, the
//! store, the mission manager, the HTTP API, and optionally built-in
//! simulated boats talking to the server over real UDP on loopback.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Instant;

use thiserror::Error;
use tokio_util::sync::CancellationToken;
use tokio_util::task::TaskTracker;

use crate::api::{AppState, router};
use crate::geo::LatLon;
use crate::link::{EndpointConfig, EndpointSpec, Link, LinkConfig, LinkError, LinkEvent};
use crate::mission::Missions;
use crate::mission::events::{EventBus, MissionEvent, Published};
use crate::mission::spec::{AreaSpec, MissionSpec};
use crate::sim::{SimConfig, SimFleet};
use crate::store::{Store, StoreError, Write};

/// Settings of `usv-gcs serve`.
#[derive(Clone, Debug)]
pub struct ServeConfig {
    pub db: PathBuf,
    pub http: SocketAddr,
    pub mavlink: Vec<EndpointSpec>,
    /// Built-in simulated boats (0 = none).
    pub sim: usize,
    /// Simulated seconds per wall second, for the mission clock and the built-in boats.
    pub speedup: f64,
    /// Where built-in boats start and the default mission is centred.
    pub origin: LatLon,
    /// Write a `.tlog` of every frame here, one file per server run.
    pub tlog_dir: Option<PathBuf>,
    /// Create the paper's 30→50 m mission as a draft if there is no mission.
    pub default_mission: bool,
    pub sim_seed: u64,
    /// The API token; `None`: the `api-token` file beside the database,
    /// created with a random token on first start.
    pub token: Option<String>,
    /// Allow GET requests without a token (health is always open).
    pub public_reads: bool,
    /// Host names and WebSocket origins accepted besides this machine's.
    pub hosts: crate::api::guard::HostPolicy,
    /// Sign every endpoint that has no key of its own with the key file
    /// beside the database (generated on first use), the built-in boats too.
    pub sign_all: bool,
    /// Delete track points and events of finished missions older than this
    /// (None: keep them); link events are capped at the newest 100 000.
    pub retention: Option<std::time::Duration>,
    /// Built-in boats: seconds of failing pre-arm checks after boot, water
    /// current (m/s, flowing east) and gusts (m/s).
    pub sim_prearm_s: f64,
    pub sim_current_mps: f64,
    pub sim_gust_mps: f64,
    /// How the built-in boats' receivers err.
    pub sim_gnss: crate::gnss::Gnss,
    /// Built-in boats start spread over a square of this side, m.
    pub sim_spread_m: f64,
    /// Built-in boats' battery capacity, mAh (None: BATT_CAPACITY's 10 000).
    pub sim_battery_mah: Option<f64>,
    /// The low-battery alarm.
    pub battery: crate::mission::battery::BatteryPolicy,
    /// The map's background tiles, if any.
    pub tiles: Option<crate::api::tiles::TileSource>,
}

impl ServeConfig {
    pub fn new(db: PathBuf) -> Self {
        ServeConfig {
            db,
            http: "127.0.0.1:8080".parse().expect("literal"),
            mavlink: vec![EndpointSpec::unsigned(EndpointConfig::UdpIn(
                "0.0.0.0:14550".parse().expect("literal"),
            ))],
            sim: 0,
            speedup: 1.0,
            origin: LatLon::new(22.5, 113.9),
            tlog_dir: None,
            default_mission: false,
            sim_seed: 1,
            token: None,
            public_reads: false,
            hosts: Default::default(),
            sign_all: false,
            retention: None,
            sim_prearm_s: 0.0,
            sim_current_mps: 0.0,
            sim_gust_mps: 0.0,
            sim_gnss: crate::gnss::Gnss::NONE,
            sim_spread_m: crate::sim::SimConfig::DEFAULT_SPREAD_M,
            sim_battery_mah: None,
            battery: Default::default(),
            tiles: None,
        }
    }
}

#[derive(Debug, Error)]
pub enum AppError {
    #[error(transparent)]
    Store(#[from] StoreError),
    #[error(transparent)]
    Link(#[from] LinkError),
    #[error("HTTP {addr}: {source}")]
    Http {
        addr: SocketAddr,
        source: std::io::Error,
    },
    #[error("simulated boats: {0}")]
    Sim(std::io::Error),
    #[error("{0}")]
    Config(String),
}

/// `serve`'s names for its built-in fleet's settings (flag, and config
/// file key where they differ): `sim --boats` is `serve --sim`.
const SERVE_SIM_FLAGS: crate::sim::Flags = crate::sim::Flags {
    boats: "--sim (`sim` in the config file)",
    speedup: "--speedup",
    loss: "the built-in boats' loss",
    origin: "--origin",
    gnss: "--sim-gnss (`sim_gnss`)",
    prearm: "--sim-prearm (`sim_prearm`)",
    current: "--sim-current (`sim_current`)",
    current_to: "the built-in current's direction",
    gusts: "--sim-gusts (`sim_gusts`)",
};

/// The endpoints as configured, and with `sign_all` every unsigned one
/// signed with the key file beside the database (made on first use, 0600;
/// one timestamp state file per endpoint).
fn endpoints_with_signing(cfg: &ServeConfig) -> Result<Vec<EndpointSpec>, AppError> {
    let mut list = cfg.mavlink.clone();
    if !cfg.sign_all {
        return Ok(list);
    }
    let dir = cfg.db.parent().unwrap_or(std::path::Path::new("."));
    let path = dir.join("mavlink-signing.key");
    // 24 random bytes as 48 hex digits: a passphrase (not 64 digits, which
    // would be a raw key), so MAVProxy's `signing setup PASSPHRASE` and
    // Mission Planner derive the same key from the file's text
    let (_, new) = crate::api::auth::load_or_create_secret(&path, 24)
        .map_err(|e| AppError::Config(format!("signing key file {}: {e}", path.display())))?;
    if new {
        tracing::warn!(path = %path.display(), "generated a MAVLink signing key: provision it to every boat (README: Security)");
    }
    let key = crate::link::SigningKey::from_file(&path).map_err(AppError::Config)?;
    for (i, e) in list.iter_mut().enumerate() {
        if e.signing.is_some() {
            continue;
        }
        let mut sc = crate::link::SigningConfig::new(key.clone());
        sc.link_id = i as u8;
        sc.state_file = Some(dir.join(if i == 0 {
            "mavlink-signing.key.state".to_string()
        } else {
            format!("mavlink-signing.key.{i}.state")
        }));
        e.signing = Some(sc);
    }
    Ok(list)
}

/// A running server.
pub struct App {
    pub http_addr: SocketAddr,
    /// The first UDP endpoint's bound address.
    pub mavlink_addr: Option<SocketAddr>,
    pub link: Link,
    pub store: Store,
    pub missions: Missions,
    pub sim: Option<SimFleet>,
    /// Set when the token was generated by this start (to print it once).
    pub new_token: Option<String>,
    /// The server's own tasks (pruning, vessel registry, HTTP): cancelled
    /// together at a stop, and waited for.
    tasks: TaskTracker,
    stop: CancellationToken,
    control: Control,
}

/// The runtime of the link and the control loops: one worker thread,
/// stopped (without blocking) when the app is.
struct Control {
    rt: Option<tokio::runtime::Runtime>,
    handle: tokio::runtime::Handle,
}

impl Control {
    fn new() -> Result<Self, AppError> {
        let rt = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(1)
            .thread_name("usv-control")
            .enable_all()
            .build()
            .map_err(|e| AppError::Config(format!("control runtime: {e}")))?;
        Ok(Control {
            handle: rt.handle().clone(),
            rt: Some(rt),
        })
    }

    fn handle(&self) -> &tokio::runtime::Handle {
        &self.handle
    }

    /// Ends every task left on it, without waiting (callable from async code).
    fn stop(mut self) {
        if let Some(rt) = self.rt.take() {
            rt.shutdown_background();
        }
    }
}

impl Drop for Control {
    fn drop(&mut self) {
        if let Some(rt) = self.rt.take() {
            rt.shutdown_background();
        }
    }
}

/// The paper's scenario: 30×30 → 50×50 m at 1 m/s, centred on `origin`.
pub fn default_mission(origin: LatLon) -> MissionSpec {
    let area = AreaSpec::Rectangle {
        initial: crate::planner::Extent::square(30.0),
        final_: crate::planner::Extent::square(50.0),
        growth: 1.0,
    };
    MissionSpec::new("Growing spill 30→50 m", Some(origin), area)
}

impl App {
    pub async fn start(cfg: ServeConfig) -> Result<App, AppError> {
        if !(cfg.speedup.is_finite() && cfg.speedup > 0.0 && cfg.speedup <= 100.0) {
            return Err(AppError::Config(format!(
                "--speedup {}: must be in (0, 100]",
                cfg.speedup
            )));
        }
        let (token, new_token) = api_token(&cfg)?;
        let mavlink = endpoints_with_signing(&cfg)?;
        for e in &mavlink {
            if e.signing.is_none() && e.endpoint.beyond_loopback() {
                tracing::warn!(endpoint = %e.endpoint, "unsigned MAVLink endpoint reachable beyond this machine: anyone who can send it UDP can appear as a boat; use --signing (see README, Security)");
            }
        }
        let store = Store::open(&cfg.db).await?;
        // the link's receive path and the control loops run on a runtime of
        // their own: no request, however heavy, waits in front of a tick
        let control = Control::new()?;
        let link = start_link(&cfg, &mavlink, &control).await?;
        // the first UDP endpoint: where built-in boats talk (with its key)
        let sim_endpoint = link.local_addrs().iter().position(|a| a.is_some());
        let mavlink_addr = sim_endpoint.and_then(|i| link.local_addrs()[i]);
        let missions = Missions::on(
            std::sync::Arc::new(link.clone()),
            store.clone(),
            cfg.speedup,
            control.handle().clone(),
            cfg.tlog_dir.clone(),
        );
        recover_and_seed(&missions, &store, &cfg).await?;
        let tasks = TaskTracker::new();
        let stop = CancellationToken::new();
        background(&tasks, &cfg, &link, &store, &missions, &stop);
        let tiles = match &cfg.tiles {
            Some(t) => Some(
                crate::api::tiles::Tiles::open(t)
                    .await
                    .map_err(AppError::Config)?,
            ),
            None => None,
        };
        let tiles_from = cfg.tiles.as_ref().and_then(|t| t.img_origin());
        let state = AppState {
            battery_low_pct: cfg.battery.low_pct,
            csp: crate::api::guard::csp(tiles_from.as_deref()),
            tiles,
            link: link.clone(),
            store: store.clone(),
            missions: missions.clone(),
            started: Instant::now(),
            access: crate::api::auth::Access::new(&token, cfg.public_reads),
            hosts: cfg.hosts.clone(),
            heavy: Default::default(),
            ws: Default::default(),
            shutdown: stop.clone(),
        };
        let http_addr = serve_http(cfg.http, state, &tasks, stop.clone()).await?;
        let signing_key = sim_endpoint
            .and_then(|i| mavlink[i].signing.as_ref())
            .map(|s| s.key.clone());
        let sim = built_in_boats(&cfg, mavlink_addr, signing_key).await?;
        Ok(App {
            http_addr,
            mavlink_addr,
            link,
            store,
            missions,
            sim,
            new_token,
            tasks,
            stop,
            control,
        })
    }

    /// A clean stop: boats of running missions LOITER, the missions are kept
    /// as interrupted, everything queued is written.
    pub async fn stop(self) {
        self.missions.shutdown().await;
        self.halt().await;
    }

    /// Stops everything without any of the clean-stop steps (as a crash
    /// would, minus the lost queue): for rehearsing restarts.
    pub async fn crash(self) {
        self.missions.kill();
        self.halt().await;
    }

    async fn halt(self) {
        // every task of ours ends at the token (WebSocket clients too, so
        // the HTTP server's graceful stop does not wait on them)
        self.stop.cancel();
        self.tasks.close();
        if tokio::time::timeout(std::time::Duration::from_secs(5), self.tasks.wait())
            .await
            .is_err()
        {
            tracing::warn!("server tasks did not stop within 5 s");
        }
        self.link.shutdown();
        self.store.close().await;
        drop(self.sim);
        self.control.stop();
    }
}

/// The API token: configured (at least 16 characters), or the `api-token`
/// file beside the database, made with a random token on first start (then
/// also returned, to be printed once).
fn api_token(cfg: &ServeConfig) -> Result<(String, Option<String>), AppError> {
    match &cfg.token {
        Some(t) if t.len() >= 16 => Ok((t.clone(), None)),
        Some(_) => Err(AppError::Config(
            "the API token must be at least 16 characters".into(),
        )),
        None => {
            let path = cfg
                .db
                .parent()
                .unwrap_or(std::path::Path::new("."))
                .join("api-token");
            let (t, new) = crate::api::auth::load_or_create_token(&path)
                .map_err(|e| AppError::Config(format!("API token file {}: {e}", path.display())))?;
            Ok((t.clone(), new.then_some(t)))
        }
    }
}

/// The link on the control runtime, with the server's rotating tlog.
async fn start_link(
    cfg: &ServeConfig,
    mavlink: &[EndpointSpec],
    control: &Control,
) -> Result<Link, AppError> {
    let tlog = cfg
        .tlog_dir
        .as_ref()
        .map(|d| d.join(format!("usv-gcs-{}.tlog", crate::store::now_ms())));
    let (endpoints, signing) = EndpointSpec::split(mavlink);
    control
        .handle()
        .spawn(Link::start(LinkConfig {
            endpoints,
            signing,
            tlog,
            ..Default::default()
        }))
        .await
        .map_err(|e| AppError::Config(format!("link task: {e}")))?
        .map_err(Into::into)
}

/// Missions the last stop interrupted are marked so (and their boats told
/// to LOITER when heard); an empty database gets the default mission.
async fn recover_and_seed(
    missions: &Missions,
    store: &Store,
    cfg: &ServeConfig,
) -> Result<(), AppError> {
    let interrupted = missions
        .recover()
        .await
        .map_err(|e| AppError::Config(e.to_string()))?;
    if !interrupted.is_empty() {
        tracing::warn!(
            ?interrupted,
            "missions interrupted by the last stop; resume them to continue"
        );
    }
    if cfg.default_mission && store.missions().await?.is_empty() {
        let spec = default_mission(cfg.origin);
        let text = serde_json::to_string(&spec).unwrap_or_default();
        store.insert_mission(&spec.name, &text).await?;
    }
    Ok(())
}

/// Keeps the tables bounded: now, then every ten minutes, until `stop`.
async fn prune_every_ten_minutes(
    store: Store,
    retention: Option<std::time::Duration>,
    stop: CancellationToken,
) {
    let mut every = tokio::time::interval(std::time::Duration::from_secs(600));
    loop {
        tokio::select! {
            _ = every.tick() => {}
            _ = stop.cancelled() => break,
        }
        match store.prune(retention).await {
            Ok(0) => {}
            Ok(n) => tracing::info!(rows = n, "pruned old rows"),
            Err(e) => tracing::warn!(error = %e, "pruning old rows failed"),
        }
    }
}

/// Remembers every vessel heard, and records the link events of note
/// (loss, conflicts, refusals, moves) outside any mission, until `stop`.
/// The server's own background tasks: pruning, the vessel registry and
/// link-event log, the battery alarm.
fn background(
    tasks: &TaskTracker,
    cfg: &ServeConfig,
    link: &Link,
    store: &Store,
    missions: &Missions,
    stop: &CancellationToken,
) {
    tasks.spawn(prune_every_ten_minutes(
        store.clone(),
        cfg.retention,
        stop.clone(),
    ));
    tasks.spawn(record_link_events(
        link.clone(),
        store.clone(),
        missions.bus().clone(),
        stop.clone(),
    ));
    tasks.spawn(crate::mission::battery::watch(
        link.clone(),
        missions.clone(),
        cfg.battery,
        stop.clone(),
    ));
    // what runs owe boats (their own fences), tried whenever they are heard
    let keeper = missions.clone();
    let until = stop.clone();
    tasks.spawn(async move {
        tokio::select! {
            _ = keeper.keep_promises() => {}
            _ = until.cancelled() => {}
        }
    });
    // stored missions validated after the boats are safe (resolving a
    // large one takes seconds: on blocking threads, never before serving)
    let checker = missions.clone();
    tasks.spawn(async move {
        if let Err(e) = checker.validate_stored().await {
            tracing::error!(error = %e, "validating the stored missions failed");
        }
    });
}

async fn record_link_events(link: Link, store: Store, bus: EventBus, stop: CancellationToken) {
    let mut ev = link.subscribe();
    loop {
        let e = tokio::select! {
            e = ev.recv() => match e {
                Ok(e) => e,
                Err(tokio::sync::broadcast::error::RecvError::Lagged(_)) => continue,
                Err(_) => break,
            },
            _ = stop.cancelled() => break,
        };
        if let LinkEvent::Appeared { system_id, .. } | LinkEvent::Regained { system_id } = &e
            && let Some(v) = link.vehicle(*system_id)
        {
            store.queue(Write::VesselSeen {
                sysid: v.system_id as i64,
                vehicle_type: v.vehicle_type as i64,
                autopilot: v.autopilot as i64,
                address: v.address.clone(),
            });
        }
        if matches!(
            e,
            LinkEvent::Lost { .. }
                | LinkEvent::Regained { .. }
                | LinkEvent::SysidConflict { .. }
                | LinkEvent::Rejected { .. }
                | LinkEvent::RouteMoved { .. }
                | LinkEvent::Suppressed { .. }
        ) {
            bus.publish(Published::global(None, MissionEvent::Link(e)));
        }
    }
}

/// The API and dashboard on `addr`, stopping gracefully at `stop`; the
/// address bound.
async fn serve_http(
    addr: SocketAddr,
    state: AppState,
    tasks: &TaskTracker,
    stop: CancellationToken,
) -> Result<SocketAddr, AppError> {
    let http_err = |source| AppError::Http { addr, source };
    let listener = tokio::net::TcpListener::bind(addr)
        .await
        .map_err(http_err)?;
    let bound = listener.local_addr().map_err(http_err)?;
    let app = router(state).into_make_service_with_connect_info::<SocketAddr>();
    tasks.spawn(async move {
        let serve = axum::serve(listener, app).with_graceful_shutdown(stop.cancelled_owned());
        if let Err(e) = serve.await {
            tracing::error!(error = %e, "HTTP server stopped");
        }
    });
    Ok(bound)
}

/// `--sim N` boats talking to the first UDP endpoint over loopback (signed
/// with its key, if it has one).
async fn built_in_boats(
    cfg: &ServeConfig,
    mavlink_addr: Option<SocketAddr>,
    signing: Option<crate::link::SigningKey>,
) -> Result<Option<SimFleet>, AppError> {
    if cfg.sim == 0 {
        return Ok(None);
    }
    let target = mavlink_addr
        .map(|a| {
            if a.ip().is_unspecified() {
                SocketAddr::new([127, 0, 0, 1].into(), a.port())
            } else {
                a
            }
        })
        .ok_or_else(|| AppError::Config("--sim needs a UDP MAVLink endpoint".into()))?;
    let mut sc = SimConfig::new(cfg.sim, target);
    sc.speedup = cfg.speedup;
    sc.origin = cfg.origin;
    sc.seed = cfg.sim_seed;
    sc.prearm_s = cfg.sim_prearm_s;
    sc.current_mps = cfg.sim_current_mps;
    sc.current_to_deg = 90.0;
    sc.gust_mps = cfg.sim_gust_mps;
    sc.gnss = cfg.sim_gnss;
    sc.spread_m = cfg.sim_spread_m;
    if let Some(mah) = cfg.sim_battery_mah {
        sc.params.push(("BATT_CAPACITY".into(), mah as f32));
    }
    sc.validate_as(&SERVE_SIM_FLAGS).map_err(AppError::Config)?;
    sc.signing = signing;
    Ok(Some(SimFleet::spawn(sc).await.map_err(AppError::Sim)?))
}
