//! MAVLink transport: knows bytes and vehicles, not missions.
//!
//! A [`Link`] owns one or more endpoints (a UDP socket that serves every
//! boat, `udpout` to a fixed address, a TCP client to a SITL), parses every
//! frame that arrives, keeps the table of vehicles ([`fleet`]), routes
//! replies to the address each system id was heard from, sends our
//! HEARTBEAT, detects link loss, and publishes [`LinkEvent`]s. Commands with
//! acknowledgement are in [`command`]. The `mavlink` crate is the codec only.

pub mod ardupilot;
pub mod command;
pub mod config;
mod endpoint;
pub mod fence;
pub mod fleet;
pub mod frame;
pub mod own_fence;
pub mod reports;
pub mod routes;
mod rx;
pub mod signing;
mod tasks;
pub mod tlog;

use std::collections::HashMap;
use std::net::SocketAddr;
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Instant;

use mavlink::MavHeader;
use mavlink::dialects::ardupilotmega::{MavMessage, MavResult};
use serde::Serialize;
use tokio::sync::{broadcast, mpsc};
use tokio::task::JoinHandle;

pub use ardupilot::rover;
pub use command::{CommandError, CommandOutcome, Setpoint};
pub use config::{EndpointConfig, EndpointSpec, LinkConfig, LinkError, Target};
pub use endpoint::{MAX_TCP_CLIENTS, MAX_TCP_CLIENTS_PER_IP, TCP_FIRST_FRAME, TCP_IDLE};
pub use fleet::{LinkEvent, LinkStatus, VehicleState, VehicleView};
pub use frame::RxCounters;
use frame::encode_v2;
use routes::Route;
use signing::Signer;
pub use signing::{Passed, Rejection, SigningConfig, SigningCounters, SigningKey};
use tasks::{heartbeat_task, timeout_task};
use tlog::TlogWriter;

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
    /// Mission-protocol transfers under way: the vehicle's replies go to them.
    transfers: Vec<fence::Transfer>,
    stats: LinkStats,
    reports: Option<reports::Reports>,
    /// The boats' STATUSTEXTs that go out as events.
    texts: reports::Texts,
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
}
