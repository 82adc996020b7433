//! MAVLink transport: knows bytes and vehicles, not missions.
//!
//! A [`Link`] owns one or more endpoints (a UDP socket that serves every
//! boat, `udpout` to a fixed address, a TCP client to a SITL), parses every
//! frame that arrives, keeps the table of vehicles ([`fleet`]), routes
//! replies to the address each system id was heard from, sends our
//! HEARTBEAT, detects link loss, and publishes [`LinkEvent`]s. Commands with
//! acknowledgement are in [`command`]. The `mavlink` crate is the codec only.

pub mod command;
mod endpoint;
pub mod fleet;
pub mod frame;
pub mod reports;
pub mod signing;
pub mod tlog;

use std::collections::{HashMap, HashSet};
use std::net::SocketAddr;
use std::path::PathBuf;
use std::str::FromStr;
use std::sync::{Arc, Mutex, MutexGuard, Weak};
use std::time::{Duration, Instant};

use mavlink::MavHeader;
use mavlink::dialects::ardupilotmega::{
    HEARTBEAT_DATA, MavAutopilot, MavMessage, MavModeFlag, MavResult, MavState, MavType,
};
use serde::Serialize;
use thiserror::Error;
use tokio::sync::{broadcast, mpsc};
use tokio::task::JoinHandle;

pub use command::{CommandError, CommandOutcome, Setpoint};
pub use fleet::{LinkEvent, LinkStatus, VehicleState, VehicleView, rover};
pub use frame::RxCounters;
use frame::{decode, encode_v2};
use signing::Signer;
pub use signing::{Rejection, SigningConfig, SigningCounters, SigningKey};
use tlog::TlogWriter;

/// A peer by name or address: `HOST:PORT` (`[v6]:PORT`), resolved when the
/// link connects and again on every reconnect (a boat's DHCP lease, a
/// BlueOS `*.local` name).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Target {
    pub host: String,
    pub port: u16,
}

impl From<SocketAddr> for Target {
    fn from(a: SocketAddr) -> Self {
        Target {
            host: a.ip().to_string(),
            port: a.port(),
        }
    }
}

impl FromStr for Target {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let (host, port) = s
            .rsplit_once(':')
            .ok_or_else(|| format!("{s:?}: expected HOST:PORT"))?;
        let host = host.trim_start_matches('[').trim_end_matches(']');
        let port: u16 = port
            .parse()
            .map_err(|_| format!("{s:?}: {port:?} is not a port"))?;
        let ok = !host.is_empty()
            && host.len() <= 253
            && host
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || ".-:_".contains(c));
        if !ok {
            return Err(format!("{s:?}: {host:?} is not a host name or address"));
        }
        Ok(Target {
            host: host.to_string(),
            port,
        })
    }
}

impl std::fmt::Display for Target {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        if self.host.contains(':') {
            write!(f, "[{}]:{}", self.host, self.port)
        } else {
            write!(f, "{}:{}", self.host, self.port)
        }
    }
}

impl Target {
    /// The first address the name resolves to now.
    pub async fn resolve(&self) -> std::io::Result<SocketAddr> {
        if let Ok(ip) = self.host.parse::<std::net::IpAddr>() {
            return Ok(SocketAddr::new(ip, self.port));
        }
        tokio::net::lookup_host((self.host.as_str(), self.port))
            .await?
            .next()
            .ok_or_else(|| std::io::Error::other(format!("{self}: no address")))
    }

    /// Whether it names this machine (loopback address or `localhost`).
    pub fn is_loopback(&self) -> bool {
        self.host == "localhost"
            || self
                .host
                .parse::<std::net::IpAddr>()
                .is_ok_and(|ip| ip.is_loopback())
    }
}

/// Where the link listens or connects.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum EndpointConfig {
    /// A UDP socket bound here that serves every boat that sends to it.
    UdpIn(SocketAddr),
    /// A UDP socket that sends to a fixed peer (and hears its replies).
    UdpOut(Target),
    /// A TCP connection to a SITL, router or BlueOS (reconnects when
    /// dropped, resolving the name again).
    TcpClient(Target),
    /// A TCP server: each client (a radio bridge, mavlink-router, a SITL
    /// started with `--serialN tcpclient:…`) is a link of its own.
    TcpIn(SocketAddr),
    /// A serial port (a SiK/RFD900 telemetry radio): device and baud rate.
    Serial { path: String, baud: u32 },
}

impl FromStr for EndpointConfig {
    type Err = String;
    /// `udpin:ADDR:PORT` (or plain `ADDR:PORT`), `udpout:HOST:PORT`,
    /// `tcp:HOST:PORT`, `tcpin:ADDR:PORT`, `serial:DEVICE:BAUD`.
    fn from_str(s: &str) -> Result<Self, String> {
        let (kind, rest) = match s.split_once(':') {
            Some((k @ ("udpin" | "udpout" | "tcp" | "tcpin" | "serial"), rest)) => (k, rest),
            _ => ("udpin", s),
        };
        let numeric = |r: &str| -> Result<SocketAddr, String> {
            r.parse().map_err(|_| {
                format!("{s:?}: expected {kind}:ADDR:PORT with a numeric address to listen on")
            })
        };
        Ok(match kind {
            "udpout" => EndpointConfig::UdpOut(rest.parse()?),
            "tcp" => EndpointConfig::TcpClient(rest.parse()?),
            "tcpin" => EndpointConfig::TcpIn(numeric(rest)?),
            "serial" => {
                let (path, baud) = rest.rsplit_once(':').ok_or_else(|| {
                    format!("{s:?}: expected serial:DEVICE:BAUD, e.g. serial:/dev/ttyUSB0:57600")
                })?;
                let baud: u32 = baud
                    .parse()
                    .ok()
                    .filter(|b| (1200..=4_000_000).contains(b))
                    .ok_or_else(|| {
                        format!("{s:?}: {baud:?} is not a baud rate (1200..=4000000)")
                    })?;
                if path.is_empty() || path.len() > 255 {
                    return Err(format!("{s:?}: no device"));
                }
                EndpointConfig::Serial {
                    path: path.to_string(),
                    baud,
                }
            }
            _ => EndpointConfig::UdpIn(numeric(rest)?),
        })
    }
}

impl std::fmt::Display for EndpointConfig {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            EndpointConfig::UdpIn(a) => write!(f, "udpin:{a}"),
            EndpointConfig::UdpOut(a) => write!(f, "udpout:{a}"),
            EndpointConfig::TcpClient(a) => write!(f, "tcp:{a}"),
            EndpointConfig::TcpIn(a) => write!(f, "tcpin:{a}"),
            EndpointConfig::Serial { path, baud } => write!(f, "serial:{path}:{baud}"),
        }
    }
}

impl EndpointConfig {
    /// Whether others than this machine can reach it (a serial radio can).
    pub fn beyond_loopback(&self) -> bool {
        match self {
            EndpointConfig::UdpIn(a) | EndpointConfig::TcpIn(a) => !a.ip().is_loopback(),
            EndpointConfig::UdpOut(t) | EndpointConfig::TcpClient(t) => !t.is_loopback(),
            EndpointConfig::Serial { .. } => true,
        }
    }
}

/// An endpoint as an operator writes it:
/// `ADDR[,key=FILE][,link-id=N][,allow-unsigned][,state=FILE]`, e.g.
/// `udpin:0.0.0.0:14550,key=/etc/usv-gcs/fleet.key`. The key file's first
/// line is 64 hex digits (the key) or a passphrase (SHA-256 of it is the
/// key, as MAVProxy's `signing key`). The timestamps are kept in
/// `state=FILE`, by default beside the key file as `FILE.state`.
#[derive(Clone, Debug)]
pub struct EndpointSpec {
    pub endpoint: EndpointConfig,
    pub signing: Option<SigningConfig>,
}

impl EndpointSpec {
    pub fn unsigned(endpoint: EndpointConfig) -> Self {
        EndpointSpec {
            endpoint,
            signing: None,
        }
    }

    /// Splits a list into the link's endpoints and their signing.
    pub fn split(list: &[EndpointSpec]) -> (Vec<EndpointConfig>, Vec<Option<SigningConfig>>) {
        list.iter()
            .map(|e| (e.endpoint.clone(), e.signing.clone()))
            .unzip()
    }
}

impl FromStr for EndpointSpec {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let mut parts = s.split(',');
        let endpoint: EndpointConfig = parts.next().unwrap_or("").parse()?;
        let (mut key, mut link_id, mut allow, mut state) = (None, None, false, None);
        for opt in parts {
            match opt.split_once('=') {
                Some(("key", f)) if !f.is_empty() => key = Some(PathBuf::from(f)),
                Some(("state", f)) if !f.is_empty() => state = Some(PathBuf::from(f)),
                Some(("link-id", n)) => {
                    link_id = Some(
                        n.parse::<u8>()
                            .map_err(|_| format!("{s:?}: link-id={n}: must be a number 0..=255"))?,
                    )
                }
                None if opt == "allow-unsigned" => allow = true,
                _ => {
                    return Err(format!(
                        "{s:?}: unknown option {opt:?} (expected key=FILE, link-id=N, allow-unsigned, state=FILE)"
                    ));
                }
            }
        }
        let signing = match key {
            Some(path) => {
                let mut sc = SigningConfig::new(SigningKey::from_file(&path)?);
                sc.link_id = link_id.unwrap_or(0);
                sc.allow_unsigned = allow;
                let mut default_state = path.into_os_string();
                default_state.push(".state");
                sc.state_file = Some(state.unwrap_or_else(|| PathBuf::from(default_state)));
                Some(sc)
            }
            None if link_id.is_some() || allow || state.is_some() => {
                return Err(format!("{s:?}: signing options need key=FILE"));
            }
            None => None,
        };
        Ok(EndpointSpec { endpoint, signing })
    }
}

/// Settings of the link (MAVLINK.md's conventions as defaults).
#[derive(Clone, Debug)]
pub struct LinkConfig {
    pub endpoints: Vec<EndpointConfig>,
    /// Our system id (255: ArduPilot's default MAV_GCS_SYSID).
    pub system_id: u8,
    /// Our component id (190: MAV_COMP_ID_MISSIONPLANNER).
    pub component_id: u8,
    pub heartbeat_interval: Duration,
    /// A vehicle without HEARTBEAT for this long is lost (QGC: 3.5 s).
    pub link_timeout: Duration,
    /// Wait this long for each COMMAND_ACK …
    pub ack_timeout: Duration,
    /// … and send a command at most this many times.
    pub command_tries: u32,
    /// How long a mode or arming change may take to show in the HEARTBEAT.
    pub confirm_timeout: Duration,
    /// Ask every new vehicle for its telemetry streams.
    pub request_streams: bool,
    /// Rate of GLOBAL_POSITION_INT and ATTITUDE asked for, Hz.
    pub position_rate_hz: f64,
    /// Record every frame in and out here.
    pub tlog: Option<PathBuf>,
    /// MAVLink 2 signing per endpoint (by index into `endpoints`; missing
    /// or `None`: unsigned).
    pub signing: Vec<Option<SigningConfig>>,
}

impl Default for LinkConfig {
    fn default() -> Self {
        LinkConfig {
            endpoints: vec![EndpointConfig::UdpIn(
                "0.0.0.0:14550".parse().expect("literal address"),
            )],
            system_id: 255,
            component_id: 190,
            heartbeat_interval: Duration::from_secs(1),
            link_timeout: Duration::from_millis(3500),
            ack_timeout: Duration::from_secs(1),
            command_tries: 3,
            confirm_timeout: Duration::from_secs(3),
            request_streams: true,
            position_rate_hz: 10.0,
            tlog: None,
            signing: Vec::new(),
        }
    }
}

#[derive(Debug, Error)]
pub enum LinkError {
    #[error("endpoint {endpoint}: {source}")]
    Bind {
        endpoint: String,
        source: std::io::Error,
    },
    #[error("telemetry log {path}: {source}")]
    Tlog {
        path: String,
        source: std::io::Error,
    },
    #[error("endpoint {endpoint}: {message}")]
    Signing { endpoint: String, message: String },
}

/// Counters of the whole link.
#[derive(Clone, Debug, Default, Serialize)]
pub struct LinkStats {
    pub rx: RxCounters,
    /// Frames dropped because their system id was claimed from a second address.
    pub sysid_conflicts: u64,
    /// Times a system id's route moved to another address.
    pub route_moves: u64,
    pub tx_frames: u64,
    pub tx_errors: u64,
    pub tlog_frames: u64,
    /// Endpoints that sign and check signatures.
    pub signed_endpoints: usize,
    /// Signing counters summed over the signed endpoints.
    pub signing: SigningCounters,
}

/// A mission run's telemetry log.
struct RunLog {
    key: i64,
    sysids: Vec<u8>,
    writer: TlogWriter,
}

/// How to send on one endpoint.
pub(crate) enum Tx {
    Udp(Arc<tokio::net::UdpSocket>),
    /// A TCP client or a serial port: one stream.
    Stream(mpsc::UnboundedSender<Vec<u8>>),
    /// A TCP server: one stream per client address.
    Clients(endpoint::Clients),
}

pub(crate) struct EndpointHandle {
    pub(crate) tx: Tx,
    pub(crate) local: Option<SocketAddr>,
    /// udpout's fixed peer (resolved by the endpoint's task)
    pub(crate) fixed_peer: Arc<Mutex<Option<SocketAddr>>>,
    pub(crate) name: String,
}

/// Where a system id is heard from.
#[derive(Clone, Debug)]
struct Route {
    endpoint: usize,
    addr: Option<SocketAddr>,
    last_heard: Instant,
}

struct Pending {
    sysid: u8,
    command: u32,
    tx: mpsc::UnboundedSender<MavResult>,
}

#[derive(Default)]
struct State {
    fleet: fleet::Fleet,
    routes: HashMap<u8, Route>,
    tx_seq: HashMap<u8, u8>,
    pending: Vec<Pending>,
    stats: LinkStats,
    reports: Option<reports::Reports>,
}

pub(crate) struct Inner {
    cfg: LinkConfig,
    state: Mutex<State>,
    events: broadcast::Sender<LinkEvent>,
    endpoints: Vec<EndpointHandle>,
    tasks: Mutex<Vec<JoinHandle<()>>>,
    tlog: Option<Mutex<TlogWriter>>,
    /// One `.tlog` per mission run: the frames from and to its boats.
    run_logs: Mutex<Vec<RunLog>>,
    /// Set by [`Link::shutdown`]: nothing is sent, received or logged after.
    stopped: std::sync::atomic::AtomicBool,
    /// One per endpoint; `None`: that endpoint does not sign.
    signers: Vec<Option<Mutex<Signer>>>,
}

impl Drop for Inner {
    fn drop(&mut self) {
        if let Ok(tasks) = self.tasks.get_mut() {
            for t in tasks.drain(..) {
                t.abort();
            }
        }
        self.save_signing(true);
    }
}

/// A handle to the running link; cheap to clone. The link's tasks stop when
/// the last handle is dropped (or on [`Link::shutdown`]).
#[derive(Clone)]
pub struct Link {
    inner: Arc<Inner>,
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

impl Link {
    /// Binds every endpoint and starts the link's tasks (needs a tokio runtime).
    pub async fn start(cfg: LinkConfig) -> Result<Link, LinkError> {
        let tlog = match &cfg.tlog {
            Some(p) => Some(Mutex::new(TlogWriter::create(p).map_err(|e| {
                LinkError::Tlog {
                    path: p.display().to_string(),
                    source: e,
                }
            })?)),
            None => None,
        };
        let mut signers = Vec::new();
        for (i, ep) in cfg.endpoints.iter().enumerate() {
            signers.push(match cfg.signing.get(i).cloned().flatten() {
                Some(sc) => Some(Mutex::new(Signer::new(sc).map_err(|message| {
                    LinkError::Signing {
                        endpoint: ep.to_string(),
                        message,
                    }
                })?)),
                None => None,
            });
        }
        let mut endpoints = Vec::new();
        let mut receivers = Vec::new();
        for ep in &cfg.endpoints {
            let (h, rx) = endpoint::open(ep).await.map_err(|e| LinkError::Bind {
                endpoint: ep.to_string(),
                source: e,
            })?;
            endpoints.push(h);
            receivers.push(rx);
        }
        let (events, _) = broadcast::channel(1024);
        let inner = Arc::new(Inner {
            cfg,
            state: Mutex::new(State::default()),
            events,
            endpoints,
            tasks: Mutex::new(Vec::new()),
            tlog,
            run_logs: Mutex::new(Vec::new()),
            stopped: std::sync::atomic::AtomicBool::new(false),
            signers,
        });
        let mut tasks = Vec::new();
        for (idx, rx) in receivers.into_iter().enumerate() {
            tasks.push(tokio::spawn(endpoint::run(Arc::downgrade(&inner), idx, rx)));
        }
        tasks.push(tokio::spawn(heartbeat_task(Arc::downgrade(&inner))));
        tasks.push(tokio::spawn(timeout_task(Arc::downgrade(&inner))));
        *lock(&inner.tasks) = tasks;
        Ok(Link { inner })
    }

    pub fn config(&self) -> &LinkConfig {
        &self.inner.cfg
    }

    /// The bound local address of each endpoint (None for TCP).
    pub fn local_addrs(&self) -> Vec<Option<SocketAddr>> {
        self.inner.endpoints.iter().map(|e| e.local).collect()
    }

    pub fn subscribe(&self) -> broadcast::Receiver<LinkEvent> {
        self.inner.events.subscribe()
    }

    pub fn vehicles(&self) -> Vec<VehicleState> {
        lock(&self.inner.state).fleet.snapshot(Instant::now())
    }

    pub fn vehicle(&self, sysid: u8) -> Option<VehicleState> {
        let st = lock(&self.inner.state);
        st.fleet.get(sysid).map(|v| v.at(Instant::now()))
    }

    /// The control loop's view of `sysids` (in that order) into `out`: one
    /// lock, nothing cloned but a few numbers per boat.
    pub fn views(&self, sysids: &[u8], out: &mut Vec<Option<VehicleView>>) {
        let now = Instant::now();
        let st = lock(&self.inner.state);
        out.clear();
        out.extend(sysids.iter().map(|&s| st.fleet.get(s).map(|v| v.view(now))));
    }

    /// The control view of every vehicle heard.
    pub fn all_views(&self) -> Vec<VehicleView> {
        let now = Instant::now();
        let st = lock(&self.inner.state);
        st.fleet.iter().map(|v| v.view(now)).collect()
    }

    pub fn stats(&self) -> LinkStats {
        let mut s = lock(&self.inner.state).stats.clone();
        if let Some(t) = &self.inner.tlog {
            s.tlog_frames = lock(t).frames;
        }
        for signer in self.inner.signers.iter().flatten() {
            s.signed_endpoints += 1;
            s.signing.add(&lock(signer).counters());
        }
        s
    }

    /// Starts a run's own `.tlog` (rotating like the server's): every frame
    /// from and to `sysids` until [`Link::close_run_log`] with the same key.
    pub fn open_run_log(
        &self,
        key: i64,
        path: &std::path::Path,
        sysids: &[u8],
    ) -> std::io::Result<()> {
        let writer = TlogWriter::create(path)?;
        let mut logs = lock(&self.inner.run_logs);
        logs.retain(|l| l.key != key);
        logs.push(RunLog {
            key,
            sysids: sysids.to_vec(),
            writer,
        });
        Ok(())
    }

    /// Ends a run's `.tlog` (flushed).
    pub fn close_run_log(&self, key: i64) {
        lock(&self.inner.run_logs).retain(|l| l.key != key);
    }

    /// Flushes the telemetry log.
    pub fn flush_tlog(&self) -> std::io::Result<()> {
        for l in lock(&self.inner.run_logs).iter_mut() {
            let _ = l.writer.flush();
        }
        match &self.inner.tlog {
            Some(t) => lock(t).flush(),
            None => Ok(()),
        }
    }

    /// Stops the link's tasks now; a send still under way elsewhere after
    /// this is dropped, so the logs end here.
    pub fn shutdown(&self) {
        self.inner
            .stopped
            .store(true, std::sync::atomic::Ordering::SeqCst);
        for t in lock(&self.inner.tasks).drain(..) {
            t.abort();
        }
        let _ = self.flush_tlog();
        self.inner.save_signing(true);
    }

    /// Sends one message to a vehicle, to the address it was heard from.
    pub fn send(&self, sysid: u8, msg: &MavMessage) -> Result<(), CommandError> {
        self.inner.send_to_vehicle(sysid, msg)
    }
}

impl Inner {
    fn header_for(&self, st: &mut State, sysid: u8) -> MavHeader {
        let seq = st.tx_seq.entry(sysid).or_insert(0);
        let h = MavHeader {
            system_id: self.cfg.system_id as u32,
            component_id: self.cfg.component_id,
            sequence: *seq,
        };
        *seq = seq.wrapping_add(1);
        h
    }

    /// One frame for an endpoint: signed if the endpoint signs.
    fn encode(&self, endpoint: usize, h: MavHeader, msg: &MavMessage) -> Vec<u8> {
        let mut bytes = encode_v2(h, msg);
        if let Some(Some(s)) = self.signers.get(endpoint) {
            lock(s).sign(&mut bytes);
        }
        bytes
    }

    /// Writes the signing timestamps of every signed endpoint (all of them
    /// with `force`, else those that moved on since their last save).
    fn save_signing(&self, force: bool) {
        for (i, s) in self.signers.iter().enumerate() {
            let Some(s) = s else { continue };
            let mut s = lock(s);
            if (force || s.save_due())
                && let Err(e) = s.save()
            {
                tracing::warn!(endpoint = %self.endpoints.get(i).map(|e| e.name.as_str()).unwrap_or("?"), error = %e, "could not save the MAVLink signing state");
            }
        }
    }

    /// Records a frame from or to `sysid` in the logs of the runs it is in.
    fn log_run(&self, sysid: u8, bytes: &[u8]) {
        let mut logs = lock(&self.run_logs);
        for l in logs.iter_mut().filter(|l| l.sysids.contains(&sysid)) {
            let _ = l.writer.write(TlogWriter::now_us(), bytes);
        }
    }

    /// Where a route leads, for people.
    fn route_name(&self, r: &Route) -> String {
        match r.addr {
            Some(a) => a.to_string(),
            None => self.endpoints[r.endpoint].name.clone(),
        }
    }

    fn send_to_vehicle(&self, sysid: u8, msg: &MavMessage) -> Result<(), CommandError> {
        let (bytes, route) = {
            let mut st = lock(&self.state);
            let Some(route) = st.routes.get(&sysid).cloned() else {
                return Err(CommandError::UnknownVehicle(sysid));
            };
            if !st.fleet.contains(sysid) {
                return Err(CommandError::UnknownVehicle(sysid));
            }
            let h = self.header_for(&mut st, sysid);
            (self.encode(route.endpoint, h, msg), route)
        };
        let r = self
            .transmit(route.endpoint, route.addr, &bytes)
            .map_err(|e| CommandError::Send(e.to_string()));
        if r.is_ok() {
            self.log_run(sysid, &bytes);
        }
        r
    }

    fn transmit(
        &self,
        endpoint: usize,
        addr: Option<SocketAddr>,
        bytes: &[u8],
    ) -> std::io::Result<()> {
        if self.stopped.load(std::sync::atomic::Ordering::SeqCst) {
            return Err(std::io::Error::other("the link is stopped"));
        }
        let ep = &self.endpoints[endpoint];
        let fixed = *lock(&ep.fixed_peer);
        let r = match (&ep.tx, addr.or(fixed)) {
            (Tx::Udp(sock), Some(a)) => sock.try_send_to(bytes, a).map(|_| ()),
            (Tx::Udp(_), None) => Err(std::io::Error::other("no peer address")),
            (Tx::Stream(tx), _) => tx
                .send(bytes.to_vec())
                .map_err(|_| std::io::Error::other("endpoint closed")),
            (Tx::Clients(c), Some(a)) => c.send(a, bytes),
            (Tx::Clients(_), None) => Err(std::io::Error::other("no client address")),
        };
        {
            let mut st = lock(&self.state);
            match &r {
                Ok(()) => st.stats.tx_frames += 1,
                Err(_) => st.stats.tx_errors += 1,
            }
        }
        if r.is_ok()
            && let Some(t) = &self.tlog
        {
            let _ = lock(t).write(TlogWriter::now_us(), bytes);
        }
        r
    }

    /// Everything that arrives on any endpoint comes through here.
    pub(crate) fn handle_bytes(
        self: &Arc<Self>,
        endpoint: usize,
        from: Option<SocketAddr>,
        buf: &[u8],
        stream: bool,
    ) -> usize {
        if self.stopped.load(std::sync::atomic::Ordering::SeqCst) {
            return buf.len();
        }
        let now = Instant::now();
        let address = match from {
            Some(a) => a.to_string(),
            None => self.endpoints[endpoint].name.clone(),
        };
        let mut events = Vec::new();
        let mut appeared = Vec::new();
        let used;
        {
            let mut guard = lock(&self.state);
            let st = &mut *guard;
            let mut rx = RxCounters::default();
            let timeout = self.cfg.link_timeout;
            let own = self.cfg.system_id;
            let tlog = &self.tlog;
            let mut signer = self
                .signers
                .get(endpoint)
                .and_then(|s| s.as_ref())
                .map(lock);
            let reports = st.reports.get_or_insert_with(|| reports::Reports::new(now));
            let on_frame = |raw: frame::RawFrame| {
                let sys = raw.header.system_id as u8;
                if let Some(s) = signer.as_mut()
                    && let Err(why) = s.check(&raw)
                {
                    if reports.admit(why.as_str(), sys, &address) {
                        tracing::warn!(sysid = sys, from = %address, reason = why.as_str(), "MAVLink frame refused on a signed link");
                        events.push(LinkEvent::Rejected {
                            system_id: sys,
                            address: address.clone(),
                            reason: why,
                        });
                    }
                    return;
                }
                if sys == own {
                    return;
                }
                match st.routes.get_mut(&sys) {
                    Some(r) if r.endpoint == endpoint && r.addr == from => r.last_heard = now,
                    Some(r) if now.saturating_duration_since(r.last_heard) < timeout => {
                        st.stats.sysid_conflicts += 1;
                        if reports.admit("sysid_conflict", sys, &address) {
                            let known = self.route_name(r);
                            tracing::warn!(sysid = sys, %known, claimed_by = %address, "second source for a known system id: ignored");
                            events.push(LinkEvent::SysidConflict {
                                system_id: sys,
                                known,
                                claimed_by: address.clone(),
                            });
                        }
                        return;
                    }
                    old => {
                        // a silent route gives way, and the operator hears of it
                        if let Some(r) = old {
                            st.stats.route_moves += 1;
                            if reports.admit("route_moved", sys, &address) {
                                let from_name = self.route_name(r);
                                tracing::warn!(sysid = sys, from = %from_name, to = %address, "a system id is now heard from another address");
                                events.push(LinkEvent::RouteMoved {
                                    system_id: sys,
                                    from: from_name,
                                    to: address.clone(),
                                });
                            }
                        }
                        st.routes.insert(
                            sys,
                            Route {
                                endpoint,
                                addr: from,
                                last_heard: now,
                            },
                        );
                    }
                }
                // only what was accepted is recorded
                if let Some(t) = tlog {
                    let _ = lock(t).write(TlogWriter::now_us(), raw.bytes);
                }
                self.log_run(sys, raw.bytes);
                let mut dec = RxCounters::default();
                let Some(f) = decode(&raw, &mut dec) else {
                    st.stats.rx.undecodable += dec.undecodable;
                    return;
                };
                st.fleet
                    .count_sequence(sys, raw.header.component_id, raw.header.sequence);
                let before = events.len();
                st.fleet.apply(
                    sys,
                    raw.header.component_id,
                    &f.message,
                    &address,
                    now,
                    &mut events,
                );
                for e in &events[before..] {
                    if let LinkEvent::Appeared { system_id, .. } = e {
                        appeared.push(*system_id);
                    }
                }
                if let MavMessage::COMMAND_ACK(ack) = &f.message
                    && (ack.target_system == 0 || ack.target_system == own)
                {
                    st.pending.retain(|p| !p.tx.is_closed());
                    for p in &st.pending {
                        if p.sysid == sys && p.command == ack.command as u32 {
                            let _ = p.tx.send(ack.result);
                        }
                    }
                }
            };
            used = if stream {
                frame::for_each_raw_stream(buf, &mut rx, on_frame)
            } else {
                frame::for_each_raw(buf, &mut rx, on_frame);
                buf.len()
            };
            st.stats.rx.add(&rx);
        }
        for e in events {
            let _ = self.events.send(e);
        }
        if self.cfg.request_streams {
            for sysid in appeared {
                let link = Link {
                    inner: self.clone(),
                };
                tokio::spawn(async move {
                    let _ = link.request_streams(sysid).await;
                });
            }
        }
        used
    }

    fn our_heartbeat() -> MavMessage {
        MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: 0,
            mavtype: MavType::MAV_TYPE_GCS,
            autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
            base_mode: MavModeFlag::empty(),
            system_status: MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        })
    }

    fn send_heartbeats(&self) {
        let hb = Self::our_heartbeat();
        let mut out: Vec<(usize, Option<SocketAddr>, Vec<u8>)> = Vec::new();
        {
            let mut st = lock(&self.state);
            let mut dests: Vec<(u8, usize, Option<SocketAddr>)> = st
                .routes
                .iter()
                .filter(|(s, _)| st.fleet.contains(**s))
                .map(|(s, r)| (*s, r.endpoint, r.addr))
                .collect();
            dests.sort_by_key(|d| d.0);
            let mut seen: HashSet<(usize, Option<SocketAddr>)> = HashSet::new();
            for (sysid, ep, addr) in dests {
                if seen.insert((ep, addr)) {
                    let h = self.header_for(&mut st, sysid);
                    out.push((ep, addr, self.encode(ep, h, &hb)));
                }
            }
            // fixed peers (udpout, tcp) hear us even before they speak
            for (idx, ep) in self.endpoints.iter().enumerate() {
                let peer = *lock(&ep.fixed_peer);
                let fixed = matches!(ep.tx, Tx::Stream(_)) || peer.is_some();
                if fixed && seen.insert((idx, peer)) {
                    let h = self.header_for(&mut st, 0);
                    out.push((idx, peer, self.encode(idx, h, &hb)));
                }
            }
        }
        for (ep, addr, bytes) in out {
            let _ = self.transmit(ep, addr, &bytes);
        }
    }
}

async fn heartbeat_task(inner: Weak<Inner>) {
    let period = match inner.upgrade() {
        Some(i) => i.cfg.heartbeat_interval,
        None => return,
    };
    let mut tick = tokio::time::interval(period);
    loop {
        tick.tick().await;
        let Some(i) = inner.upgrade() else { return };
        i.send_heartbeats();
    }
}

async fn timeout_task(inner: Weak<Inner>) {
    let mut tick = tokio::time::interval(Duration::from_millis(100));
    loop {
        tick.tick().await;
        let Some(i) = inner.upgrade() else { return };
        if i.signers.iter().flatten().any(|s| lock(s).save_due()) {
            let i = i.clone();
            let _ = tokio::task::spawn_blocking(move || i.save_signing(false)).await;
        }
        let mut events = Vec::new();
        let now = Instant::now();
        {
            let mut st = lock(&i.state);
            st.fleet
                .check_timeouts(now, i.cfg.link_timeout, &mut events);
            if let Some(r) = st.reports.as_mut() {
                for e in r.roll(now) {
                    tracing::warn!(?e, "link reports held back in the last window");
                    events.push(e);
                }
            }
        }
        for e in events {
            tracing::info!(?e, "link");
            let _ = i.events.send(e);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn endpoint_strings() {
        assert_eq!(
            "udpin:0.0.0.0:14550".parse::<EndpointConfig>().unwrap(),
            EndpointConfig::UdpIn("0.0.0.0:14550".parse().unwrap())
        );
        assert_eq!(
            "127.0.0.1:14551".parse::<EndpointConfig>().unwrap(),
            EndpointConfig::UdpIn("127.0.0.1:14551".parse().unwrap())
        );
        assert_eq!(
            "udpout:10.0.0.2:14550".parse::<EndpointConfig>().unwrap(),
            EndpointConfig::UdpOut("10.0.0.2:14550".parse().unwrap())
        );
        assert_eq!(
            "tcp:127.0.0.1:5760".parse::<EndpointConfig>().unwrap(),
            EndpointConfig::TcpClient("127.0.0.1:5760".parse().unwrap())
        );
        // host names, re-resolved on reconnect; a TCP server; a serial radio
        assert_eq!(
            "tcp:blueos.local:5777".parse::<EndpointConfig>().unwrap(),
            EndpointConfig::TcpClient(Target {
                host: "blueos.local".into(),
                port: 5777
            })
        );
        assert_eq!(
            "udpout:boat3.lan:14550"
                .parse::<EndpointConfig>()
                .unwrap()
                .to_string(),
            "udpout:boat3.lan:14550"
        );
        assert_eq!(
            "tcpin:0.0.0.0:5760".parse::<EndpointConfig>().unwrap(),
            EndpointConfig::TcpIn("0.0.0.0:5760".parse().unwrap())
        );
        assert_eq!(
            "serial:/dev/ttyUSB0:57600"
                .parse::<EndpointConfig>()
                .unwrap(),
            EndpointConfig::Serial {
                path: "/dev/ttyUSB0".into(),
                baud: 57600
            }
        );
        for bad in [
            "serial:/dev/ttyUSB0",
            "serial:/dev/ttyUSB0:fast",
            "serial:/dev/ttyUSB0:9",
            "tcp:bad host:1",
            "tcpin:somewhere:5760",
            "udpout:host:99999",
        ] {
            assert!(bad.parse::<EndpointConfig>().is_err(), "{bad}");
        }
        assert!("udpin:nowhere".parse::<EndpointConfig>().is_err());
        assert!("bogus".parse::<EndpointConfig>().is_err());
    }

    #[test]
    fn endpoint_specs_with_signing() {
        let dir = tempfile::tempdir().unwrap();
        let key = dir.path().join("fleet.key");
        std::fs::write(&key, "correct horse battery staple\n").unwrap();
        let e: EndpointSpec = format!("udpin:127.0.0.1:0,key={},link-id=7", key.display())
            .parse()
            .unwrap();
        let sc = e.signing.unwrap();
        assert_eq!(
            sc.key,
            SigningKey::from_passphrase("correct horse battery staple")
        );
        assert_eq!(sc.link_id, 7);
        assert!(!sc.allow_unsigned);
        assert_eq!(sc.state_file.unwrap(), dir.path().join("fleet.key.state"));
        let plain: EndpointSpec = "udpout:10.0.0.2:14550".parse().unwrap();
        assert!(plain.signing.is_none());
        for bad in [
            "udpin:127.0.0.1:0,allow-unsigned".to_string(),
            "udpin:127.0.0.1:0,colour=blue".to_string(),
            format!(
                "udpin:127.0.0.1:0,key={}",
                dir.path().join("missing").display()
            ),
            format!("udpin:127.0.0.1:0,key={},link-id=300", key.display()),
        ] {
            let err = bad.parse::<EndpointSpec>().unwrap_err();
            assert!(
                !err.contains("horse"),
                "the key must not appear in errors: {err}"
            );
        }
    }
}
