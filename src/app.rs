//! Wires the tasks of `usv-gcs serve` together: the MAVLink link, the
//! store, the mission manager, the HTTP API, and optionally built-in
//! simulated boats talking to the server over real UDP on loopback.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Instant;

use serde_json::json;
use thiserror::Error;
use tokio::task::JoinHandle;

use crate::api::{AppState, router};
use crate::geo::LatLon;
use crate::link::{EndpointConfig, Link, LinkConfig, LinkError, LinkEvent};
use crate::mission::runtime::Missions;
use crate::mission::spec::{AreaSpec, FleetSpec, GuidanceStyle, MissionSpec};
use crate::planner::Method;
use crate::sim::{SimConfig, SimFleet};
use crate::store::{Store, StoreError, Write};

/// Settings of `usv-gcs serve`.
#[derive(Clone, Debug)]
pub struct ServeConfig {
    pub db: PathBuf,
    pub http: SocketAddr,
    pub mavlink: Vec<EndpointConfig>,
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
}

impl ServeConfig {
    pub fn new(db: PathBuf) -> Self {
        ServeConfig {
            db,
            http: "127.0.0.1:8080".parse().expect("literal"),
            mavlink: vec![EndpointConfig::UdpIn(
                "0.0.0.0:14550".parse().expect("literal"),
            )],
            sim: 0,
            speedup: 1.0,
            origin: LatLon::new(22.5, 113.9),
            tlog_dir: None,
            default_mission: false,
            sim_seed: 1,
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

/// A running server.
pub struct App {
    pub http_addr: SocketAddr,
    /// The first UDP endpoint's bound address.
    pub mavlink_addr: Option<SocketAddr>,
    pub link: Link,
    pub store: Store,
    pub missions: Missions,
    pub sim: Option<SimFleet>,
    tasks: Vec<JoinHandle<()>>,
}

/// The paper's scenario: 30×30 → 50×50 m at 1 m/s, centred on `origin`.
pub fn default_mission(origin: LatLon) -> MissionSpec {
    MissionSpec {
        name: "Growing spill 30→50 m (paper)".into(),
        origin: Some(origin),
        area: AreaSpec::Rectangle {
            initial: crate::planner::Extent::square(30.0),
            final_: crate::planner::Extent::square(50.0),
            growth: 1.0,
        },
        fleet: FleetSpec::All,
        planner: Default::default(),
        method: Method::Paper,
        completion: None,
        guidance: GuidanceStyle::Position,
    }
}

impl App {
    pub async fn start(cfg: ServeConfig) -> Result<App, AppError> {
        if !(cfg.speedup.is_finite() && cfg.speedup > 0.0 && cfg.speedup <= 100.0) {
            return Err(AppError::Config(format!(
                "--speedup {}: must be in (0, 100]",
                cfg.speedup
            )));
        }
        let store = Store::open(&cfg.db).await?;
        let tlog = cfg
            .tlog_dir
            .as_ref()
            .map(|d| d.join(format!("usv-gcs-{}.tlog", crate::store::now_ms())));
        let link = Link::start(LinkConfig {
            endpoints: cfg.mavlink.clone(),
            tlog,
            ..Default::default()
        })
        .await?;
        let mavlink_addr = link.local_addrs().into_iter().flatten().next();
        let missions = Missions::new(link.clone(), store.clone(), cfg.speedup);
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
            store
                .insert_mission(
                    &spec.name,
                    &serde_json::to_string(&spec).unwrap_or_default(),
                )
                .await?;
        }
        let mut tasks = Vec::new();
        // remember every vessel heard
        {
            let (store, link) = (store.clone(), link.clone());
            let mut ev = link.subscribe();
            tasks.push(tokio::spawn(async move {
                while let Ok(e) = ev.recv().await {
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
                    if matches!(e, LinkEvent::Lost { .. } | LinkEvent::Regained { .. } | LinkEvent::SysidConflict { .. }) {
                        store.queue(Write::Event {
                            mission_id: None,
                            run_id: None,
                            mission_time: None,
                            sysid: None,
                            kind: "link".into(),
                            detail: json!(e),
                        });
                    }
                }
            }));
        }
        let state = AppState {
            link: link.clone(),
            store: store.clone(),
            missions: missions.clone(),
            started: Instant::now(),
        };
        let listener =
            tokio::net::TcpListener::bind(cfg.http)
                .await
                .map_err(|e| AppError::Http {
                    addr: cfg.http,
                    source: e,
                })?;
        let http_addr = listener.local_addr().map_err(|e| AppError::Http {
            addr: cfg.http,
            source: e,
        })?;
        let app = router(state);
        tasks.push(tokio::spawn(async move {
            if let Err(e) = axum::serve(listener, app).await {
                tracing::error!(error = %e, "HTTP server stopped");
            }
        }));
        let sim = if cfg.sim > 0 {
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
            Some(SimFleet::spawn(sc).await.map_err(AppError::Sim)?)
        } else {
            None
        };
        Ok(App {
            http_addr,
            mavlink_addr,
            link,
            store,
            missions,
            sim,
            tasks,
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
        for t in &self.tasks {
            t.abort();
        }
        self.link.shutdown();
        self.store.close().await;
        drop(self.sim);
    }
}
