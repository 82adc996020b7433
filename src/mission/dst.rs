//! A deterministic simulation of the control plane (in the manner of
//! FoundationDB's simulator and TigerBeetle's VOPR): the mission manager,
//! its control loops and a real SQLite store, on tokio's paused clock,
//! against in-process boats that include hostile ones — a boat that loops
//! the fence transfer, a silent one, one that vanishes when its mission
//! ends, ArduRover's flapping pre-arm — driven by a random schedule of
//! operator commands (start, a double start, pause, resume, abort, edit,
//! delete, go-to, rejoin, STOP ALL, RTL all) and faults (link drops, a
//! crash and restart). After every step, and every 100 ms of simulated
//! time, it checks the invariants of the README's safety section:
//!
//! - I1 one owner: no boat in two missions' loops or leases; every loop's
//!   boats leased by it; no lease left by a mission that is neither
//!   active nor being changed.
//! - I2 no orphans: no boat GUIDED and armed without a lease for more than
//!   [`ORPHAN_S`] (operators' go-tos aside).
//! - I3 STOP first: STOP ALL and RTL all answer within 2 s, every boat that
//!   answers commands confirmed, and no setpoint is sent after the answer
//!   until an operator drives a mission again.
//! - I4 bounded: every operation ends within [`OP_BOUND_S`]; after the
//!   schedule every loop ends.
//! - I5 promises: at the end, every boat that still carries our fence has
//!   an open obligation, and every boat that answers has its own back.
//! - I6 told the truth: the runs in the store are exactly the starts that
//!   answered Ok (an error never completes later).
//!
//! Each seed gives one schedule (the fleet's kinds, the operations, their
//! delays); a failure prints the seed and the schedule. `SIM_SEEDS=N` runs
//! N seeds (default 60), `SIM_SEED=S` one. The SQLite store runs on its
//! own threads: the schedule is reproducible from the seed, the exact
//! interleaving with the store's answers is not guaranteed to be.

use std::collections::BTreeMap;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use futures_util::future::BoxFuture;
use rand_chacha::ChaCha8Rng;
use rand_chacha::rand_core::{RngCore, SeedableRng};
use tokio::sync::broadcast;
use tokio::time::Instant;

use super::engage::StartOptions;
use super::fleet::{Fleet, FleetPort, Reply};
use super::manager::Missions;
use crate::geo::{LatLon, LocalFrame};
use crate::link::fence::FenceItem;
use crate::link::own_fence::OwnFence;
use crate::link::{
    CommandError, LinkEvent, LinkStatus, Setpoint, VehicleState, VehicleView, rover,
};
use crate::store::Store;
use crate::vocab::{Lifecycle, MissionState};

/// A boat GUIDED and armed with no mission's lease longer than this is an
/// orphan, s.
const ORPHAN_S: f64 = 6.0;
/// Every operation ends within this, s (a start's budget is 55 s).
const OP_BOUND_S: f64 = 70.0;
/// A command's round trip to a boat that answers, s.
const LATENCY_S: f64 = 0.05;
/// How long the link's tries take on a boat that does not answer, s.
const SILENT_S: f64 = 3.0;
/// ArduRover's EKF settles this long after boot; before, its pre-arm bit
/// flips and an arm is refused, s.
const FLAP_S: f64 = 42.0;

#[derive(Clone, Copy, Debug, PartialEq)]
enum Kind {
    Good,
    /// Asks for fence item 0 again after every item: a fence transfer
    /// never ends (the link's own counter ends it; here it hangs, to prove
    /// the mission's deadline).
    FenceLooper,
    /// Takes our fence, then loops the transfer that would put its own
    /// back.
    RestoreLooper,
    /// Heard, but answers no command.
    Silent,
    /// Goes silent for good when its mission stops it (LOITER or HOLD).
    Vanisher,
    /// ArduRover after boot: pre-arm flapping, arming refused until its EKF
    /// settles.
    Flapper,
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum FenceOn {
    Own,
    Ours,
    Cleared,
}

struct Boat {
    kind: Kind,
    view: VehicleView,
    linked: bool,
    fence: FenceOn,
    boot: Instant,
    guided_armed_since: Option<Instant>,
}

/// The simulated fleet.
struct SimFleet {
    boats: Mutex<BTreeMap<u8, Boat>>,
    /// Every command a boat took, with when (printed with SIM_TRACE=1).
    trace: Mutex<Vec<String>>,
    setpoints: Mutex<Vec<(Instant, u8)>>,
    events: broadcast::Sender<LinkEvent>,
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

const ORIGIN: LatLon = LatLon {
    lat: 47.0,
    lon: 8.0,
};

fn own_fence() -> OwnFence {
    OwnFence {
        items: vec![FenceItem::InclusionCircle {
            center: ORIGIN,
            radius_m: 500.0,
        }],
        enabled: true,
        circle_m: None,
    }
}

impl SimFleet {
    fn new(kinds: &[Kind]) -> Arc<SimFleet> {
        let f = LocalFrame::new(ORIGIN);
        let now = Instant::now();
        let boats = kinds
            .iter()
            .enumerate()
            .map(|(i, &kind)| {
                let s = i as u8 + 1;
                let view = VehicleView {
                    system_id: s,
                    link: LinkStatus::Ok,
                    mode: rover::HOLD,
                    armed: false,
                    position: Some(f.to_global(-12.0 + 6.0 * i as f64, -5.0)),
                    velocity_north_mps: 0.0,
                    velocity_east_mps: 0.0,
                    heading_deg: Some(0.0),
                    position_age_s: 0.1,
                    heartbeat_age_s: 0.1,
                    armable: Some(true),
                    accuracy_m: Some(0.3),
                };
                let b = Boat {
                    kind,
                    view,
                    linked: true,
                    fence: FenceOn::Own,
                    boot: now,
                    guided_armed_since: None,
                };
                (s, b)
            })
            .collect();
        Arc::new(SimFleet {
            boats: Mutex::new(boats),
            trace: Mutex::new(Vec::new()),
            setpoints: Mutex::new(Vec::new()),
            events: broadcast::channel(64).0,
        })
    }

    fn kind(&self, s: u8) -> Option<Kind> {
        lock(&self.boats).get(&s).map(|b| b.kind)
    }

    fn reachable(&self, s: u8) -> bool {
        lock(&self.boats).get(&s).is_some_and(|b| b.linked)
    }

    fn set_link(&self, s: u8, up: bool) {
        if let Some(b) = lock(&self.boats).get_mut(&s) {
            // a vanished boat never comes back
            if b.kind == Kind::Vanisher && !b.linked && b.view.mode != rover::GUIDED {
                return;
            }
            if b.linked != up {
                b.linked = up;
                let e = if up {
                    LinkEvent::Regained { system_id: s }
                } else {
                    LinkEvent::Lost { system_id: s }
                };
                let _ = self.events.send(e);
            }
        }
    }

    /// A command: after the round trip, `f` on the boat (or the refusal).
    fn exchange<T: Send + 'static>(
        self: &Arc<Self>,
        s: u8,
        what: &'static str,
        f: impl FnOnce(&mut Boat) -> Result<T, CommandError> + Send + 'static,
    ) -> BoxFuture<'static, Result<T, CommandError>> {
        let me = self.clone();
        Box::pin(async move {
            let kind = match lock(&me.boats).get(&s) {
                None => return Err(CommandError::UnknownVehicle(s)),
                Some(b) if !b.linked => return Err(CommandError::Lost(s)),
                Some(b) => b.kind,
            };
            if kind == Kind::Silent {
                tokio::time::sleep(Duration::from_secs_f64(SILENT_S)).await;
                return Err(CommandError::TimedOut {
                    sysid: s,
                    command: what.into(),
                    tries: 3,
                });
            }
            tokio::time::sleep(Duration::from_secs_f64(LATENCY_S)).await;
            let mut boats = lock(&me.boats);
            let b = boats.get_mut(&s).ok_or(CommandError::UnknownVehicle(s))?;
            if !b.linked {
                return Err(CommandError::Lost(s));
            }
            let r = f(b);
            b.note();
            let line = format!(
                "{:.3} vessel {s}: {what} -> mode {} armed {} ({})",
                b.boot.elapsed().as_secs_f64(),
                b.view.mode,
                b.view.armed,
                if r.is_ok() { "ok" } else { "refused" }
            );
            drop(boats);
            lock(&me.trace).push(line);
            r
        })
    }
}

impl Boat {
    fn note(&mut self) {
        let on = self.view.mode == rover::GUIDED && self.view.armed;
        match (on, self.guided_armed_since) {
            (true, None) => self.guided_armed_since = Some(Instant::now()),
            (false, Some(_)) => self.guided_armed_since = None,
            _ => {}
        }
    }

    fn settled(&self) -> bool {
        self.kind != Kind::Flapper || self.boot.elapsed().as_secs_f64() >= FLAP_S
    }
}

impl FleetPort for Arc<SimFleet> {
    fn views(&self, sysids: &[u8], out: &mut Vec<Option<VehicleView>>) {
        let boats = lock(&self.boats);
        out.clear();
        out.extend(sysids.iter().map(|s| boats.get(s).map(view_of)));
    }
    fn all_views(&self) -> Vec<VehicleView> {
        lock(&self.boats).values().map(view_of).collect()
    }
    fn vehicle(&self, _: u8) -> Option<VehicleState> {
        None
    }
    fn set_mode(&self, s: u8, mode: u32) -> Reply {
        self.exchange(s, "DO_SET_MODE", move |b| {
            b.view.mode = mode;
            if b.kind == Kind::Vanisher && (mode == rover::LOITER || mode == rover::HOLD) {
                b.linked = false;
            }
            Ok(())
        })
    }
    fn arm(&self, s: u8, arm: bool) -> Reply {
        self.exchange(s, "COMPONENT_ARM_DISARM", move |b| {
            if arm && !b.settled() {
                return Err(CommandError::Denied {
                    sysid: b.view.system_id,
                    command: "COMPONENT_ARM_DISARM".into(),
                    result: "FAILED".into(),
                    reason: Some("Arm: AHRS: not using configured AHRS type".into()),
                });
            }
            b.view.armed = arm;
            Ok(())
        })
    }
    fn send_setpoint(&self, s: u8, _: Setpoint) {
        if self.reachable(s) {
            lock(&self.setpoints).push((Instant::now(), s));
        }
    }
    fn send_guided_speed(&self, _: u8, _: f32) {}
    fn events(&self) -> broadcast::Receiver<LinkEvent> {
        self.events.subscribe()
    }
    fn open_run_log(&self, _: i64, _: &std::path::Path, _: &[u8]) -> std::io::Result<()> {
        Ok(())
    }
    fn close_run_log(&self, _: i64) {}
    fn set_fence(&self, s: u8, _: Vec<FenceItem>) -> Reply {
        if self.kind(s) == Some(Kind::FenceLooper) {
            let me = self.clone();
            return Box::pin(async move {
                // it has ours in part, and asks for item 0 for ever
                if let Some(b) = lock(&me.boats).get_mut(&s) {
                    b.fence = FenceOn::Ours;
                }
                std::future::pending().await
            });
        }
        self.exchange(s, "fence upload", |b| {
            b.fence = FenceOn::Ours;
            Ok(())
        })
    }
    fn own_fence(&self, s: u8) -> BoxFuture<'static, Result<OwnFence, CommandError>> {
        self.exchange(s, "fence download", |b| {
            Ok(match b.fence {
                FenceOn::Own => own_fence(),
                // what it has is what it has: a start must not take ours
                // for its own (the obligation says what is owed)
                FenceOn::Ours => OwnFence {
                    items: vec![FenceItem::InclusionCircle {
                        center: ORIGIN,
                        radius_m: 1.0,
                    }],
                    enabled: true,
                    circle_m: None,
                },
                FenceOn::Cleared => OwnFence::default(),
            })
        })
    }
    fn restore_fence(&self, s: u8, own: OwnFence) -> Reply {
        if matches!(self.kind(s), Some(Kind::FenceLooper | Kind::RestoreLooper)) {
            return Box::pin(std::future::pending());
        }
        self.exchange(s, "fence restore", move |b| {
            b.fence = if own == own_fence() {
                FenceOn::Own
            } else if own.items.is_empty() {
                FenceOn::Cleared
            } else {
                // a start took our fence for the boat's own
                FenceOn::Ours
            };
            Ok(())
        })
    }
}

fn view_of(b: &Boat) -> VehicleView {
    let mut v = b.view;
    if !b.linked {
        v.link = LinkStatus::Lost;
        v.heartbeat_age_s = 10.0;
    }
    if b.kind == Kind::Flapper && !b.settled() {
        // flips every 0.7 s until the EKF settles
        let t = b.boot.elapsed().as_secs_f64();
        v.armable = Some((t / 0.7) as i64 % 2 == 0);
    }
    v
}

#[derive(Clone, Debug)]
enum Op {
    Start { m: usize, partial: bool, wait: f64 },
    DoubleStart { m: usize },
    Pause { m: usize },
    Resume { m: usize },
    Abort { m: usize },
    Edit { m: usize },
    Delete { m: usize },
    GoTo { boat: u8 },
    Rejoin { m: usize, boat: u8 },
    StopAll,
    RtlAll,
    LinkDrop { boat: u8, secs: f64 },
    Restart,
}

/// One seed's world: its fleet, its schedule.
struct Schedule {
    kinds: Vec<Kind>,
    steps: Vec<(f64, Op)>,
}

fn pick(rng: &mut ChaCha8Rng, n: u32) -> u32 {
    rng.next_u32() % n
}

impl Schedule {
    fn of(seed: u64) -> Schedule {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut kinds = vec![Kind::Good; 5];
        // one or two hostile boats, anywhere
        for _ in 0..1 + pick(&mut rng, 2) {
            let k = match pick(&mut rng, 5) {
                0 => Kind::FenceLooper,
                1 => Kind::Silent,
                2 => Kind::Vanisher,
                3 => Kind::RestoreLooper,
                _ => Kind::Flapper,
            };
            kinds[pick(&mut rng, 5) as usize] = k;
        }
        let n = 10 + pick(&mut rng, 10) as usize;
        let steps = (0..n)
            .map(|_| {
                let delay = (pick(&mut rng, 4000) as f64) / 1000.0;
                let m = pick(&mut rng, 3) as usize;
                let boat = 1 + pick(&mut rng, 5) as u8;
                let op = match pick(&mut rng, 100) {
                    0..=21 => Op::Start {
                        m,
                        partial: pick(&mut rng, 2) == 0,
                        wait: [0.0, 5.0, 45.0][pick(&mut rng, 3) as usize],
                    },
                    22..=31 => Op::DoubleStart { m },
                    32..=39 => Op::Pause { m },
                    40..=49 => Op::Resume { m },
                    50..=57 => Op::Abort { m },
                    58..=63 => Op::Edit { m },
                    64..=67 => Op::Delete { m },
                    68..=72 => Op::GoTo { boat },
                    73..=76 => Op::Rejoin { m, boat },
                    77..=83 => Op::StopAll,
                    84..=86 => Op::RtlAll,
                    87..=94 => Op::LinkDrop {
                        boat,
                        secs: 1.0 + pick(&mut rng, 60) as f64 / 10.0,
                    },
                    _ => Op::Restart,
                };
                (delay, op)
            })
            .collect();
        Schedule { kinds, steps }
    }
}

impl std::fmt::Display for Schedule {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(f, "fleet: {:?}", self.kinds)?;
        for (i, (d, op)) in self.steps.iter().enumerate() {
            writeln!(f, "  {i:2}. after {d:.3} s: {op:?}")?;
        }
        Ok(())
    }
}

fn spec(name: &str, fleet: serde_json::Value, fence: Option<bool>) -> String {
    let mut v = serde_json::json!({
        "name": name,
        "origin": {"lat": ORIGIN.lat, "lon": ORIGIN.lon},
        "area": {"type": "rectangle", "initial": 60, "final": 60, "growth": 0},
        "fleet": fleet,
    });
    if let Some(f) = fence {
        v["fence"] = serde_json::json!(f);
    }
    let spec: super::spec::MissionSpec = serde_json::from_value(v).expect("a valid spec");
    serde_json::to_string(&spec).expect("a spec as text")
}

/// What the run found wrong, shared by the operations' tasks.
#[derive(Default)]
struct World {
    violations: Vec<String>,
    /// Per mission, the starts that answered Ok …
    ok_runs: BTreeMap<i64, i64>,
    /// … the starts under way now …
    starting: BTreeMap<i64, i64>,
    /// … and those a crash cut off (they answered nothing: each may or
    /// may not have recorded its run).
    crashed: BTreeMap<i64, i64>,
    /// Boats an operator drives (a go-to): theirs, not orphans.
    operators: Vec<u8>,
    /// When the last STOP ALL / RTL all answered, and when an operator
    /// last drove a mission (start, resume, rejoin) after it began.
    stop_answered: Option<Instant>,
    stop_began: Option<Instant>,
    driven_since_stop: bool,
}

struct Sim {
    fleet: Arc<SimFleet>,
    store: Store,
    missions: Mutex<Missions>,
    keeper: Mutex<Option<tokio::task::JoinHandle<()>>>,
    ids: Mutex<Vec<i64>>,
    specs: Vec<String>,
    world: Mutex<World>,
    started: Instant,
    /// Since when each boat has been GUIDED and armed with no lease.
    unleased: Mutex<BTreeMap<u8, Instant>>,
}

impl Sim {
    fn m(&self) -> Missions {
        lock(&self.missions).clone()
    }

    fn violate(&self, what: String) {
        let t = self.started.elapsed().as_secs_f64();
        lock(&self.world)
            .violations
            .push(format!("t={t:.2} s: {what}"));
    }

    fn mission(&self, m: usize) -> i64 {
        lock(&self.ids)[m]
    }

    /// I1 and I2, now.
    fn check(&self) {
        let m = self.m();
        let active = m.active_boats();
        let leases = m.leases();
        let mut seen: BTreeMap<u8, i64> = BTreeMap::new();
        for (id, boats) in &active {
            for &b in boats {
                if let Some(other) = seen.insert(b, *id) {
                    self.violate(format!(
                        "I1: vessel {b} in the loops of missions {other} and {id}"
                    ));
                }
                if leases.owner(b) != Some(*id) {
                    self.violate(format!(
                        "I1: vessel {b} driven by mission {id}'s loop, leased by {:?}",
                        leases.owner(b)
                    ));
                }
            }
        }
        for b in leases.leased() {
            let owner = leases.owner(b).unwrap_or_default();
            let live = active.iter().any(|(id, _)| *id == owner) || leases.busy(owner).is_some();
            if !live {
                self.violate(format!(
                    "I1: vessel {b} leased by mission {owner}, which is neither active nor being changed"
                ));
            }
        }
        let operators = lock(&self.world).operators.clone();
        let mut orphans = Vec::new();
        {
            let mut unleased = lock(&self.unleased);
            for (s, b) in lock(&self.fleet.boats).iter() {
                let orphan = b.guided_armed_since.is_some()
                    && b.linked
                    && !operators.contains(s)
                    && leases.owner(*s).is_none();
                if !orphan {
                    unleased.remove(s);
                    continue;
                }
                let since = *unleased.entry(*s).or_insert_with(Instant::now);
                if since.elapsed().as_secs_f64() > ORPHAN_S {
                    orphans.push((*s, since.elapsed().as_secs_f64()));
                    // once per episode
                    unleased.insert(*s, Instant::now());
                }
            }
        }
        for (s, for_s) in orphans {
            self.violate(format!(
                "I2: vessel {s} GUIDED and armed with no mission's lease for {for_s:.1} s"
            ));
        }
        // I3: nothing sent after a STOP ALL answered until a mission is
        // driven again
        let w = lock(&self.world);
        if let (Some(at), false) = (w.stop_answered, w.driven_since_stop) {
            let after = lock(&self.fleet.setpoints)
                .iter()
                .filter(|(t, _)| *t > at + Duration::from_millis(1))
                .map(|(_, s)| *s)
                .next();
            if let Some(s) = after {
                drop(w);
                self.violate(format!(
                    "I3: a setpoint to vessel {s} after STOP ALL answered"
                ));
                lock(&self.world).stop_answered = None;
            }
        }
    }

    async fn run(self: &Arc<Self>, op: Op) {
        let m = self.m();
        let began = Instant::now();
        let bound = Duration::from_secs_f64(OP_BOUND_S);
        let me = self.clone();
        let label = format!("{op:?}");
        let work = async move {
            match op {
                Op::Start {
                    m: i,
                    partial,
                    wait,
                } => {
                    let id = me.mission(i);
                    me.driven();
                    let opts = StartOptions {
                        partial,
                        wait_s: wait,
                    };
                    *lock(&me.world).starting.entry(id).or_default() += 1;
                    let ok = m.act(id, Lifecycle::Start, opts).await.is_ok();
                    let mut w = lock(&me.world);
                    *w.starting.entry(id).or_default() -= 1;
                    *w.ok_runs.entry(id).or_default() += ok as i64;
                }
                Op::DoubleStart { m: i } => {
                    let id = me.mission(i);
                    me.driven();
                    let opts = StartOptions {
                        partial: false,
                        wait_s: 5.0,
                    };
                    *lock(&me.world).starting.entry(id).or_default() += 2;
                    let (a, b) = tokio::join!(m.start(id, opts), m.start(id, opts));
                    let ok = a.is_ok() as i64 + b.is_ok() as i64;
                    let mut w = lock(&me.world);
                    *w.starting.entry(id).or_default() -= 2;
                    *w.ok_runs.entry(id).or_default() += ok;
                    drop(w);
                    if ok == 2 {
                        me.violate(format!(
                            "I1: both of two starts of mission {id} answered Ok"
                        ));
                    }
                }
                Op::Pause { m: i } => {
                    let _ = m.pause(me.mission(i)).await;
                }
                Op::Resume { m: i } => {
                    let id = me.mission(i);
                    me.driven();
                    let interrupted = matches!(
                        me.store.mission(id).await.ok().flatten().map(|r| r.state),
                        Some(MissionState::Interrupted)
                    );
                    let ok = m.resume(id).await.is_ok();
                    if ok && interrupted {
                        // a resume from a restart continues the same run
                    }
                }
                Op::Abort { m: i } => {
                    let _ = m.abort(me.mission(i)).await;
                }
                Op::Edit { m: i } => {
                    let id = me.mission(i);
                    let _ = m.edit_draft(id, "edited", &me.specs[i]).await;
                }
                Op::Delete { m: i } => {
                    let id = me.mission(i);
                    let Ok(Some(row)) = me.store.mission(id).await else {
                        return;
                    };
                    if let Ok(true) = m.delete(id, row.state).await {
                        // a new draft takes its place
                        if let Ok(r) = me.store.insert_mission("again", &me.specs[i]).await {
                            lock(&me.ids)[i] = r.id;
                        }
                    }
                }
                Op::GoTo { boat } => {
                    if m.take_out(boat, "operator: go-to").await.is_ok() {
                        let fleet: Fleet = Arc::new(me.fleet.clone());
                        if fleet.set_mode(boat, rover::GUIDED).await.is_ok() {
                            lock(&me.world).operators.push(boat);
                        }
                    }
                }
                Op::Rejoin { m: i, boat } => {
                    me.driven();
                    if m.rejoin(me.mission(i), boat).await.is_ok() {
                        lock(&me.world).operators.retain(|b| *b != boat);
                    }
                }
                Op::StopAll | Op::RtlAll => {
                    let rtl = matches!(op, Op::RtlAll);
                    {
                        let mut w = lock(&me.world);
                        w.stop_began = Some(Instant::now());
                        w.driven_since_stop = false;
                        w.stop_answered = None;
                    }
                    let up: Vec<u8> = (1..=5).filter(|s| me.fleet.reachable(*s)).collect();
                    let t0 = Instant::now();
                    let out = if rtl {
                        m.stop_all(rover::RTL, Some("operator: RTL all")).await
                    } else {
                        m.stop_all(rover::HOLD, None).await
                    };
                    let took = t0.elapsed().as_secs_f64();
                    if took > 2.0 {
                        me.violate(format!("I3: STOP ALL answered after {took:.2} s"));
                    }
                    for (s, why) in &out.failed {
                        let answers = me.fleet.kind(*s) != Some(Kind::Silent);
                        // one lost while it was stopped could not be
                        if answers && up.contains(s) && me.fleet.reachable(*s) {
                            me.violate(format!("I3: STOP ALL did not stop vessel {s}: {why}"));
                        }
                    }
                    let mut w = lock(&me.world);
                    if !w.driven_since_stop {
                        w.stop_answered = Some(Instant::now());
                    }
                    if rtl {
                        // every boat is out of its mission now: RTL is theirs
                        w.operators.extend(out.done.iter().copied());
                    }
                }
                Op::LinkDrop { boat, secs } => {
                    me.fleet.set_link(boat, false);
                    tokio::time::sleep(Duration::from_secs_f64(secs)).await;
                    me.fleet.set_link(boat, true);
                }
                Op::Restart => {}
            }
        };
        match tokio::time::timeout(bound, work).await {
            Ok(()) => {}
            Err(_) => self.violate(format!(
                "I4: {label} did not end within {OP_BOUND_S} s (began at {:.2} s)",
                began.duration_since(self.started).as_secs_f64()
            )),
        }
    }

    fn driven(&self) {
        let mut w = lock(&self.world);
        if w.stop_began.is_some() {
            w.driven_since_stop = true;
            w.stop_answered = None;
        }
    }

    /// A crash and a restart: every task of the old manager dies, a new
    /// one recovers from the same store.
    async fn restart(self: &Arc<Self>, running: &mut Vec<tokio::task::JoinHandle<()>>) {
        for t in running.drain(..) {
            t.abort();
        }
        {
            let mut w = lock(&self.world);
            for (id, n) in std::mem::take(&mut w.starting) {
                *w.crashed.entry(id).or_default() += n;
            }
        }
        self.m().kill();
        if let Some(k) = lock(&self.keeper).take() {
            k.abort();
        }
        let fleet: Fleet = Arc::new(self.fleet.clone());
        let m = Missions::on(
            fleet,
            self.store.clone(),
            1.0,
            tokio::runtime::Handle::current(),
            None,
        );
        if let Err(e) = m.recover().await {
            self.violate(format!("recovery failed: {e}"));
        }
        *lock(&self.keeper) = Some(tokio::spawn(m.clone().keep_promises()));
        // boats an operator sent somewhere stay theirs across the restart
        *lock(&self.missions) = m;
    }
}

/// A store for one simulation (in memory where the machine has it:
/// SQLite's answers come sooner), with the keeper of its clock.
async fn open_store() -> (tempfile::TempDir, Store, tokio::task::JoinHandle<()>) {
    let shm = std::path::Path::new("/dev/shm");
    let dir = if shm.is_dir() {
        tempfile::tempdir_in(shm)
    } else {
        tempfile::tempdir()
    }
    .expect("a temporary directory");
    let day = Duration::from_secs(86_400);
    // while it opens, the clock only steps (there is no pool to ask yet)
    let stepping = tokio::spawn(async {
        loop {
            tokio::time::sleep(Duration::from_millis(CLOCK_STEP_MS)).await;
        }
    });
    let store = Store::open_with(&dir.path().join("dst.db"), day)
        .await
        .expect("a store");
    stepping.abort();
    let clock = hold_clock(store.clone());
    (dir, store, clock)
}

/// Runs one seed; the violations found.
async fn run_seed(seed: u64) -> (Schedule, Vec<String>) {
    let schedule = Schedule::of(seed);
    let (dir, store, clock) = open_store().await;
    let fleet = SimFleet::new(&schedule.kinds);
    let port: Fleet = Arc::new(fleet.clone());
    let m = Missions::on(
        port,
        store.clone(),
        1.0,
        tokio::runtime::Handle::current(),
        None,
    );
    let specs = vec![
        spec("one", serde_json::json!([1, 2, 3]), Some(true)),
        spec("two", serde_json::json!([3, 4, 5]), None),
        spec("all", serde_json::json!("all"), Some(true)),
    ];
    let mut ids = Vec::new();
    for (i, s) in specs.iter().enumerate() {
        let r = store
            .insert_mission(&format!("m{i}"), s)
            .await
            .expect("a draft");
        ids.push(r.id);
    }
    let sim = Arc::new(Sim {
        fleet,
        store: store.clone(),
        missions: Mutex::new(m.clone()),
        keeper: Mutex::new(Some(tokio::spawn(m.clone().keep_promises()))),
        ids: Mutex::new(ids),
        specs,
        world: Mutex::new(World::default()),
        started: Instant::now(),
        unleased: Mutex::new(BTreeMap::new()),
    });
    let watcher = {
        let sim = sim.clone();
        tokio::spawn(async move {
            let mut every = tokio::time::interval(Duration::from_millis(100));
            loop {
                every.tick().await;
                sim.check();
            }
        })
    };
    let mut running = Vec::new();
    for (delay, op) in &schedule.steps {
        tokio::time::sleep(Duration::from_secs_f64(*delay)).await;
        sim.check();
        if matches!(op, Op::Restart) {
            sim.restart(&mut running).await;
            continue;
        }
        let sim2 = sim.clone();
        let op = op.clone();
        running.push(tokio::spawn(async move { sim2.run(op).await }));
    }
    for t in running {
        let _ = t.await;
    }
    // the end: every mission aborted, every loop gone, every promise kept
    let m = sim.m();
    for i in 0..3 {
        let _ = m.abort(sim.mission(i)).await;
    }
    let deadline = Instant::now() + Duration::from_secs_f64(OP_BOUND_S);
    while !m.active_boats().is_empty() && Instant::now() < deadline {
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    if !m.active_boats().is_empty() {
        sim.violate(format!(
            "I4: loops still running {OP_BOUND_S} s after their abort: {:?}",
            m.active_boats()
        ));
    }
    // the keeper's turn: boats that answer get their own fence back
    for b in lock(&sim.fleet.boats).values_mut() {
        if b.kind != Kind::Vanisher {
            b.linked = true;
        }
    }
    tokio::time::sleep(Duration::from_secs(90)).await;
    sim.check();
    let open = store.open_obligations().await.unwrap_or_default();
    for (s, b) in lock(&sim.fleet.boats).iter() {
        let owed = open.iter().any(|o| o.sysid == *s);
        if b.fence == FenceOn::Ours && !owed {
            sim.violate(format!(
                "I5: vessel {s} keeps our fence and nothing says it is owed its own"
            ));
        }
        let answers = b.linked && matches!(b.kind, Kind::Good | Kind::Flapper);
        if answers && owed {
            sim.violate(format!(
                "I5: vessel {s} answers, and its own fence is still not back"
            ));
        }
    }
    // I6: the runs stored are the starts that answered Ok
    let (ok_runs, crashed) = {
        let w = lock(&sim.world);
        (w.ok_runs.clone(), w.crashed.clone())
    };
    for id in lock(&sim.ids).clone() {
        let runs = store.run_count(id).await.unwrap_or_default();
        let ok = ok_runs.get(&id).copied().unwrap_or_default();
        let cut = crashed.get(&id).copied().unwrap_or_default();
        if runs < ok || runs > ok + cut {
            sim.violate(format!(
                "I6: mission {id} has {runs} run(s) stored, {ok} start(s) answered Ok ({cut} cut off by a crash)"
            ));
        }
    }
    watcher.abort();
    if let Some(k) = lock(&sim.keeper).take() {
        k.abort();
    }
    m.kill();
    let violations = std::mem::take(&mut lock(&sim.world).violations);
    if std::env::var_os("SIM_TRACE").is_some() {
        for l in lock(&sim.fleet.trace).iter() {
            eprintln!("{l}");
        }
        for r in store.missions().await.unwrap_or_default() {
            eprintln!("mission {} {}: {:?}", r.id, r.state, r.error);
        }
        for id in 1..40 {
            if let Ok(Some(o)) = store.obligation(id).await {
                eprintln!("obligation: {o:?}");
            }
        }
    }
    store.close().await;
    clock.abort();
    drop(dir);
    (schedule, violations)
}

fn seeds() -> Vec<u64> {
    if let Some(s) = std::env::var("SIM_SEED").ok().and_then(|s| s.parse().ok()) {
        return vec![s];
    }
    let n: u64 = std::env::var("SIM_SEEDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(60);
    (0..n).collect()
}

/// `f` on a paused clock of its own.
fn paused<F: Future>(f: F) -> F::Output {
    tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .start_paused(true)
        .build()
        .expect("a runtime")
        .block_on(f)
}

/// One seed on a paused clock of its own. The clock jumps to the next
/// timer whenever every task waits; it must not while SQLite answers on
/// its own thread (it would jump straight to the next timeout and cut
/// every query off): a clock task keeps the runtime busy, and the clock
/// still, while the store has a query out, so a query takes no simulated
/// time, and otherwise lets it move on in steps of at most
/// [`CLOCK_STEP_MS`].
fn simulate(seed: u64) -> (Schedule, Vec<String>) {
    paused(run_seed(seed))
}

/// The longest jump of the simulated clock, ms.
const CLOCK_STEP_MS: u64 = 2;

/// The clock's keeper for `store` (see [`simulate`]).
fn hold_clock(store: Store) -> tokio::task::JoinHandle<()> {
    tokio::spawn(async move {
        loop {
            if store.busy() {
                tokio::task::yield_now().await;
            } else {
                tokio::time::sleep(Duration::from_millis(CLOCK_STEP_MS)).await;
            }
        }
    })
}

#[test]
fn the_control_plane_keeps_its_invariants_under_random_schedules() {
    let seeds = seeds();
    let began = std::time::Instant::now();
    let threads = std::thread::available_parallelism()
        .map_or(1, |n| n.get())
        .min(4);
    let next = Arc::new(std::sync::atomic::AtomicUsize::new(0));
    let failures = Arc::new(Mutex::new(Vec::new()));
    let seeds = Arc::new(seeds);
    let workers: Vec<_> = (0..threads)
        .map(|_| {
            let (next, failures, seeds) = (next.clone(), failures.clone(), seeds.clone());
            std::thread::spawn(move || {
                loop {
                    let i = next.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
                    let Some(&seed) = seeds.get(i) else { break };
                    let (schedule, v) = simulate(seed);
                    if !v.is_empty() {
                        lock(&failures).push((seed, schedule.to_string(), v));
                    }
                }
            })
        })
        .collect();
    for w in workers {
        w.join().expect("a simulation thread");
    }
    let failures = lock(&failures);
    eprintln!(
        "control-plane simulation: {} seeds in {:.1} s, {} failing",
        seeds.len(),
        began.elapsed().as_secs_f64(),
        failures.len()
    );
    if let Some((seed, schedule, v)) = failures.iter().min_by_key(|f| f.0) {
        let all: Vec<u64> = failures.iter().map(|f| f.0).collect();
        panic!(
            "seed {seed} broke an invariant (SIM_SEED={seed} to run it alone; failing seeds {all:?}):\n{}\nschedule:\n{schedule}",
            v.join("\n")
        );
    }
}

#[cfg(test)]
#[path = "dst_findings.rs"]
mod findings;
