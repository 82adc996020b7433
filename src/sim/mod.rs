//! SITL-style simulated boats: each its own UDP socket (like separate SITL
//! instances) sending to a ground station, each behaving like ArduPilot Rover
//! in boat frame ([`boat`]), moving by the [`crate::vessel`] model in
//! simulated time scaled by a speed-up factor, with optional packet loss,
//! latency and GPS noise. Startable in-process ([`SimFleet::spawn`]) or as
//! `usv-gcs sim`.

pub mod boat;

use std::collections::VecDeque;
use std::net::{IpAddr, SocketAddr};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use mavlink::MavHeader;
use rand_chacha::ChaCha8Rng;
use rand_chacha::rand_core::{RngCore, SeedableRng};
use tokio::net::UdpSocket;
use tokio::task::JoinHandle;

pub use boat::{Boat, BoatConfig};

use crate::geo::LatLon;
use crate::link::frame::{RxCounters, decode, encode_v2, for_each_raw};
use crate::link::signing::{Signer, SigningConfig, SigningCounters, SigningKey};

/// A fleet of simulated boats.
#[derive(Clone, Debug)]
pub struct SimConfig {
    pub boats: usize,
    /// Where the boats send their telemetry (the ground station).
    pub gcs: SocketAddr,
    /// Simulated seconds per wall-clock second.
    pub speedup: f64,
    /// EKF origin / home of every boat.
    pub origin: LatLon,
    pub seed: u64,
    /// Share of datagrams lost in each direction, percent.
    pub loss_pct: f64,
    /// Delay added in each direction, ms.
    pub latency_ms: u64,
    /// How the boats' receivers err (see [`crate::gnss`]).
    pub gnss: crate::gnss::Gnss,
    /// The boats keep their true tracks (tests compare claims with them).
    pub keep_track: bool,
    /// System id of the first boat (the others follow).
    pub first_sysid: u8,
    /// Boats start spread over a square of this side around the origin, m.
    pub spread_m: f64,
    /// Simulated seconds in INITIALISING, and until GPS fix.
    pub boot_s: f64,
    pub gps_fix_s: f64,
    /// Address the boats' sockets bind to.
    pub bind: IpAddr,
    /// MAVLink 2 signing key: the boats sign everything they send and drop
    /// unsigned or badly signed frames, like ArduPilot with a key installed.
    pub signing: Option<SigningKey>,
    /// Simulated seconds after boot with failing pre-arm checks (ArduPilot
    /// SITL: about 40); 0 in tests that need armable boats at once.
    pub prearm_s: f64,
    /// Water current: speed m/s and the compass direction it flows to, deg.
    pub current_mps: f64,
    pub current_to_deg: f64,
    /// Wind gusts pushing the boats, standard deviation m/s.
    pub gust_mps: f64,
    /// Parameters set at boot (e.g. FS_GCS_ENABLE=1), as on a configured
    /// autopilot.
    pub params: Vec<(String, f32)>,
}

impl SimConfig {
    /// The square boats start in, m: bunched as a fleet is at a slipway.
    pub const DEFAULT_SPREAD_M: f64 = 30.0;

    pub fn new(boats: usize, gcs: SocketAddr) -> Self {
        SimConfig {
            boats,
            gcs,
            speedup: 1.0,
            origin: LatLon::new(22.5, 113.9),
            seed: 1,
            loss_pct: 0.0,
            latency_ms: 0,
            gnss: crate::gnss::Gnss::NONE,
            keep_track: false,
            first_sysid: 1,
            spread_m: Self::DEFAULT_SPREAD_M,
            boot_s: 1.0,
            gps_fix_s: 2.0,
            bind: if gcs.ip().is_loopback() {
                IpAddr::from([127, 0, 0, 1])
            } else {
                IpAddr::from([0, 0, 0, 0])
            },
            signing: None,
            prearm_s: 0.0,
            current_mps: 0.0,
            current_to_deg: 0.0,
            gust_mps: 0.0,
            params: Vec::new(),
        }
    }

    /// Checks the numbers a user typed, naming the `sim` command's flags.
    pub fn validate(&self) -> Result<(), String> {
        self.validate_as(&SIM_FLAGS)
    }

    /// [`Self::validate`], naming each setting as the user gave it (`serve`
    /// sets the built-in fleet with flags of its own).
    pub fn validate_as(&self, f: &Flags) -> Result<(), String> {
        if self.boats == 0 || self.boats > 250 {
            return Err(format!("{} {}: must be 1..=250", f.boats, self.boats));
        }
        if self.first_sysid as usize + self.boats - 1 > 254 {
            return Err("system ids would pass 254".into());
        }
        if !(self.speedup.is_finite() && self.speedup > 0.0 && self.speedup <= 1000.0) {
            return Err(format!(
                "{} {}: must be in (0, 1000]",
                f.speedup, self.speedup
            ));
        }
        if !(0.0..=100.0).contains(&self.loss_pct) {
            return Err(format!(
                "{} {}: must be a percentage 0..=100",
                f.loss, self.loss_pct
            ));
        }
        if !self.origin.is_valid() {
            return Err(format!(
                "{} {},{}: not a position",
                f.origin, self.origin.lat, self.origin.lon
            ));
        }
        self.gnss
            .validate()
            .map_err(|e| format!("{}: {e}", f.gnss))?;
        if !(self.prearm_s.is_finite() && (0.0..=600.0).contains(&self.prearm_s)) {
            return Err(format!(
                "{} {}: must be in [0, 600] s",
                f.prearm, self.prearm_s
            ));
        }
        if !(self.current_mps.is_finite() && (0.0..=3.0).contains(&self.current_mps)) {
            return Err(format!(
                "{} {}: must be in [0, 3] m/s",
                f.current, self.current_mps
            ));
        }
        if !self.current_to_deg.is_finite() {
            return Err(format!("{}: not a direction", f.current_to));
        }
        if !(self.gust_mps.is_finite() && (0.0..=2.0).contains(&self.gust_mps)) {
            return Err(format!(
                "{} {}: must be in [0, 2] m/s",
                f.gusts, self.gust_mps
            ));
        }
        Ok(())
    }
}

/// How a user names each setting of a simulated fleet, for its errors.
pub struct Flags {
    pub boats: &'static str,
    pub speedup: &'static str,
    pub loss: &'static str,
    pub origin: &'static str,
    pub gnss: &'static str,
    pub prearm: &'static str,
    pub current: &'static str,
    pub current_to: &'static str,
    pub gusts: &'static str,
}

/// The `sim` command's flags.
pub const SIM_FLAGS: Flags = Flags {
    boats: "--boats",
    speedup: "--speedup",
    loss: "--loss",
    origin: "--origin",
    gnss: "--gnss",
    prearm: "--prearm",
    current: "--current",
    current_to: "--current-to",
    gusts: "--gusts",
};

/// One running boat: its address and a view of its state.
#[derive(Clone)]
pub struct SimBoat {
    pub sysid: u8,
    pub local_addr: SocketAddr,
    state: Arc<Mutex<Boat>>,
    signer: Option<Arc<Mutex<Signer>>>,
    /// While set, the boat's radio is out: nothing in, nothing out (it
    /// keeps running, as a boat out of radio range does).
    radio_out: Arc<std::sync::atomic::AtomicBool>,
}

impl SimBoat {
    /// Takes the boat's radio out of range (`false`) or back (`true`).
    pub fn radio(&self, on: bool) {
        self.radio_out
            .store(!on, std::sync::atomic::Ordering::SeqCst);
    }

    /// A person on the boat's RC transmitter (or at its own ground
    /// station) switches its mode.
    pub fn rc_mode(&self, mode: u32) {
        self.state
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .rc_mode(mode);
    }

    /// Runs `f` on the boat's state.
    pub fn with<T>(&self, f: impl FnOnce(&Boat) -> T) -> T {
        f(&self.state.lock().unwrap_or_else(|p| p.into_inner()))
    }

    pub fn position(&self) -> LatLon {
        self.with(|b| b.position())
    }

    pub fn local(&self) -> (f64, f64) {
        self.with(|b| b.local())
    }

    pub fn mode(&self) -> u32 {
        self.with(|b| b.mode)
    }

    pub fn armed(&self) -> bool {
        self.with(|b| b.armed)
    }

    /// The boat's signing counters (None: it does not sign).
    pub fn signing(&self) -> Option<SigningCounters> {
        self.signer
            .as_ref()
            .map(|s| s.lock().unwrap_or_else(|p| p.into_inner()).counters())
    }
}

/// The running fleet; its tasks stop when it is dropped.
pub struct SimFleet {
    pub boats: Vec<SimBoat>,
    tasks: Vec<JoinHandle<()>>,
}

impl Drop for SimFleet {
    fn drop(&mut self) {
        for t in &self.tasks {
            t.abort();
        }
    }
}

impl SimFleet {
    /// Starts the boats (needs a tokio runtime).
    pub async fn spawn(cfg: SimConfig) -> std::io::Result<SimFleet> {
        cfg.validate().map_err(std::io::Error::other)?;
        let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
        let mut uni =
            |a: f64, b: f64| a + (b - a) * ((rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64);
        let mut boats = Vec::new();
        let mut tasks = Vec::new();
        for k in 0..cfg.boats {
            let sysid = cfg.first_sysid + k as u8;
            let mut bc = BoatConfig::new(sysid, cfg.origin);
            bc.east = uni(-cfg.spread_m / 2.0, cfg.spread_m / 2.0);
            bc.north = uni(-cfg.spread_m / 2.0, cfg.spread_m / 2.0);
            bc.heading = uni(-std::f64::consts::PI, std::f64::consts::PI);
            bc.gnss = cfg.gnss;
            bc.keep_track = cfg.keep_track;
            bc.boot_s = cfg.boot_s;
            bc.gps_fix_s = cfg.gps_fix_s;
            bc.prearm_s = cfg.prearm_s;
            let to = crate::geo::compass_to_enu(cfg.current_to_deg.to_radians());
            bc.current = (cfg.current_mps * to.cos(), cfg.current_mps * to.sin());
            bc.gust_mps = cfg.gust_mps;
            bc.seed = cfg.seed.wrapping_mul(1000).wrapping_add(sysid as u64);
            let mut boat = Boat::new(bc);
            for (name, value) in &cfg.params {
                boat.set_param(name, *value);
            }
            let state = Arc::new(Mutex::new(boat));
            let sock = UdpSocket::bind(SocketAddr::new(cfg.bind, 0)).await?;
            let local_addr = sock.local_addr()?;
            let signer = match &cfg.signing {
                Some(k) => Some(Arc::new(Mutex::new(
                    Signer::new(SigningConfig::new(k.clone())).map_err(std::io::Error::other)?,
                ))),
                None => None,
            };
            let radio_out = Arc::new(std::sync::atomic::AtomicBool::new(false));
            tasks.push(tokio::spawn(run_boat(
                sock,
                state.clone(),
                signer.clone(),
                cfg.clone(),
                sysid,
                radio_out.clone(),
            )));
            boats.push(SimBoat {
                sysid,
                local_addr,
                state,
                signer,
                radio_out,
            });
        }
        Ok(SimFleet { boats, tasks })
    }

    pub fn boat(&self, sysid: u8) -> Option<&SimBoat> {
        self.boats.iter().find(|b| b.sysid == sysid)
    }

    /// Stops one boat dead (its radio goes silent), as a failure would.
    pub fn kill(&self, sysid: u8) {
        if let Some(k) = self.boats.iter().position(|b| b.sysid == sysid) {
            self.tasks[k].abort();
        }
    }
}

fn sign_lock(s: &Mutex<Signer>) -> std::sync::MutexGuard<'_, Signer> {
    s.lock().unwrap_or_else(|p| p.into_inner())
}

/// A boat's I/O loop: socket in, simulated time by the wall clock × speed-up,
/// socket out, with the configured faults.
// Long on purpose: one boat's I/O loop: socket, signing, loss, latency and clock in one select.
async fn run_boat(
    sock: UdpSocket,
    state: Arc<Mutex<Boat>>,
    signer: Option<Arc<Mutex<Signer>>>,
    cfg: SimConfig,
    sysid: u8,
    radio_out: Arc<std::sync::atomic::AtomicBool>,
) {
    let out_of_range = || radio_out.load(std::sync::atomic::Ordering::SeqCst);
    let dt = state.lock().map(|b| b.cfg.vessel.control_dt).unwrap_or(0.1);
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed ^ (0x5eed_0000 + sysid as u64));
    let mut lose =
        move || cfg.loss_pct > 0.0 && (rng.next_u64() % 1_000_000) as f64 / 10_000.0 < cfg.loss_pct;
    let latency = Duration::from_millis(cfg.latency_ms);
    let start = Instant::now();
    let mut steps_done: u64 = 0;
    let mut seq: u8 = 0;
    let mut peers: Vec<(SocketAddr, Instant)> = Vec::new();
    let mut inbox: VecDeque<(Instant, Vec<u8>, SocketAddr)> = VecDeque::new();
    let mut outq: VecDeque<(Instant, Vec<u8>, SocketAddr)> = VecDeque::new();
    let period = Duration::from_secs_f64((dt / cfg.speedup).max(0.001));
    // each boat's clock has its own phase, as real autopilots' do: a fleet
    // started together and ticking in step sent every report in the same
    // millisecond (250 boats overflowed the ground station's socket)
    let phase = (f64::from(sysid) * 0.618_033_988_75).fract();
    let mut tick =
        tokio::time::interval_at(tokio::time::Instant::now() + period.mul_f64(phase), period);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    let mut buf = vec![0u8; 4096];
    loop {
        tokio::select! {
            r = sock.recv_from(&mut buf) => {
                let Ok((n, from)) = r else { continue };
                if lose() || out_of_range() {
                    continue;
                }
                inbox.push_back((Instant::now() + latency, buf[..n].to_vec(), from));
            }
            _ = tick.tick() => {}
        }
        let now = Instant::now();
        let mut b = state.lock().unwrap_or_else(|p| p.into_inner());
        // inbound, after the latency
        while inbox.front().is_some_and(|(due, _, _)| *due <= now) {
            let Some((_, bytes, from)) = inbox.pop_front() else {
                break;
            };
            let mut c = RxCounters::default();
            let mut heard = false;
            let mut signer = signer.as_ref().map(|s| sign_lock(s));
            for_each_raw(&bytes, &mut c, |raw| {
                if let Some(s) = signer.as_mut()
                    && s.check(&raw).is_err()
                {
                    return;
                }
                if let Some(f) = decode(&raw, &mut RxCounters::default()) {
                    heard = true;
                    b.handle(
                        (f.header.system_id as u8, f.header.component_id),
                        &f.message,
                    );
                }
            });
            if heard && from != cfg.gcs {
                if let Some(p) = peers.iter_mut().find(|(a, _)| *a == from) {
                    p.1 = now;
                } else if peers.len() < 8 {
                    peers.push((from, now));
                }
            }
        }
        // simulated time catches up with the wall clock (bounded per wake-up)
        let due_steps = (now.duration_since(start).as_secs_f64() * cfg.speedup / dt) as u64;
        let mut n = 0;
        while steps_done < due_steps && n < 2000 {
            b.step();
            steps_done += 1;
            n += 1;
        }
        if steps_done < due_steps {
            steps_done = due_steps; // too far behind: skip rather than spiral
        }
        let mut out = b.drain();
        drop(b);
        if out_of_range() {
            out.clear();
        }
        peers.retain(|(_, seen)| now.duration_since(*seen) < Duration::from_secs(30));
        for msg in out {
            let h = MavHeader {
                system_id: sysid as u32,
                component_id: 1,
                sequence: seq,
            };
            seq = seq.wrapping_add(1);
            let mut bytes = encode_v2(h, &msg);
            if let Some(s) = &signer {
                sign_lock(s).sign(&mut bytes);
            }
            for dest in std::iter::once(cfg.gcs).chain(peers.iter().map(|p| p.0)) {
                if lose() {
                    continue;
                }
                if latency.is_zero() {
                    let _ = sock.try_send_to(&bytes, dest);
                } else {
                    outq.push_back((now + latency, bytes.clone(), dest));
                }
            }
        }
        while outq.front().is_some_and(|(due, _, _)| *due <= now) {
            if let Some((_, bytes, dest)) = outq.pop_front() {
                let _ = sock.try_send_to(&bytes, dest);
            }
        }
    }
}
