//! A deterministic simulation of the control plane (in the manner of
//! FoundationDB's simulator and TigerBeetle's VOPR): the mission manager,
//! its control loops and a real SQLite store, on tokio's paused clock,
//! against in-process boats that include hostile ones — a boat that loops
//! the fence transfer, a silent one, one that vanishes when its mission
//! ends, ArduRover's flapping pre-arm — driven by a random schedule of
//! operator commands (start, a double start, pause, resume, abort, edit,
//! delete, go-to, rejoin, STOP ALL, RTL all) and faults (link drops, a
//! full disk — a real SQLITE_FULL —, a crash and restart). After every step, and every 100 ms of simulated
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
//! N seeds (default 200), `SIM_SEED=S` one. The SQLite store runs on its
//! own threads; the clock stands still while a query is out (see
//! [`simulate`]), so a seed reproduces its run.

use std::collections::BTreeMap;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use tokio::time::Instant;

use super::engage::StartOptions;
use super::fleet::Fleet;
use super::manager::Missions;
use crate::link::rover;
use crate::store::Store;
use crate::vocab::{Lifecycle, MissionState};

/// A boat GUIDED and armed with no mission's lease longer than this is an
/// orphan, s.
const ORPHAN_S: f64 = 6.0;
/// Every operation ends within this, s (a start's budget is 55 s).
const OP_BOUND_S: f64 = 70.0;

mod clock;
mod end;
mod fleet;
mod schedule;

use clock::{open_store, paused};
#[cfg(test)]
use fleet::FLAP_S;
use fleet::{FenceOn, Kind, SimFleet, lock};
use schedule::{Op, Schedule, spec};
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
        let began = Instant::now();
        let bound = Duration::from_secs_f64(OP_BOUND_S);
        let label = format!("{op:?}");
        let work = self.clone().perform(op);
        match tokio::time::timeout(bound, work).await {
            Ok(()) => {}
            Err(_) => self.violate(format!(
                "I4: {label} did not end within {OP_BOUND_S} s (began at {:.2} s)",
                began.duration_since(self.started).as_secs_f64()
            )),
        }
    }

    /// One operation of the schedule.
    async fn perform(self: Arc<Self>, op: Op) {
        let (m, me) = (self.m(), &self);
        match op {
            Op::Start {
                m: i,
                partial,
                wait,
            } => {
                let opts = StartOptions {
                    partial,
                    wait_s: wait,
                };
                me.starts(&m, i, opts, 1).await;
            }
            Op::DoubleStart { m: i } => {
                let opts = StartOptions {
                    partial: false,
                    wait_s: 5.0,
                };
                me.starts(&m, i, opts, 2).await;
            }
            Op::Pause { m: i } => {
                let _ = m.pause(me.mission(i)).await;
            }
            Op::Resume { m: i } => {
                me.driven();
                let _ = m.resume(me.mission(i)).await;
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
            Op::GoTo { boat } => me.go_to(&m, boat).await,
            Op::Rejoin { m: i, boat } => {
                me.driven();
                if m.rejoin(me.mission(i), boat).await.is_ok() {
                    lock(&me.world).operators.retain(|b| *b != boat);
                }
            }
            Op::StopAll | Op::RtlAll => me.stop(&m, matches!(op, Op::RtlAll)).await,
            Op::LinkDrop { boat, secs } => {
                me.fleet.set_link(boat, false);
                // the radio comes back whether or not we crashed
                let fleet = me.fleet.clone();
                tokio::spawn(async move {
                    tokio::time::sleep(Duration::from_secs_f64(secs)).await;
                    fleet.set_link(boat, true);
                });
            }
            Op::DiskFull { secs, every_write } => {
                let _ = me.full(Some(every_write)).await;
                // the disk stays full across a crash of ours
                let me = me.clone();
                tokio::spawn(async move {
                    tokio::time::sleep(Duration::from_secs_f64(secs)).await;
                    let _ = me.full(None).await;
                });
            }
            Op::Restart => {}
        }
    }

    /// STOP ALL (or RTL all), checked: within 2 s, every boat that
    /// answers stopped (I3).
    async fn stop(&self, m: &Missions, rtl: bool) {
        {
            let mut w = lock(&self.world);
            w.stop_began = Some(Instant::now());
            w.driven_since_stop = false;
            w.stop_answered = None;
        }
        let up: Vec<u8> = (1..=5).filter(|s| self.fleet.reachable(*s)).collect();
        let t0 = Instant::now();
        let out = if rtl {
            m.stop_all(rover::RTL, Some("operator: RTL all")).await
        } else {
            m.stop_all(rover::HOLD, None).await
        };
        let took = t0.elapsed().as_secs_f64();
        if took > 2.0 {
            self.violate(format!("I3: STOP ALL answered after {took:.2} s"));
        }
        for (s, why) in &out.failed {
            let answers = self.fleet.kind(*s) != Some(Kind::Silent);
            // one lost while it was stopped could not be
            if answers && up.contains(s) && self.fleet.reachable(*s) {
                self.violate(format!("I3: STOP ALL did not stop vessel {s}: {why}"));
            }
        }
        let mut w = lock(&self.world);
        if !w.driven_since_stop {
            w.stop_answered = Some(Instant::now());
        }
        if rtl {
            // every boat is out of its mission now: RTL is theirs
            w.operators.extend(out.done.iter().copied());
        }
    }

    /// `n` starts of mission `i` at once: at most one may answer Ok (I1),
    /// and each that does is a run (I6).
    async fn starts(&self, m: &Missions, i: usize, opts: StartOptions, n: i64) {
        let id = self.mission(i);
        self.driven();
        *lock(&self.world).starting.entry(id).or_default() += n;
        let ok = if n == 1 {
            m.act(id, Lifecycle::Start, opts).await.is_ok() as i64
        } else {
            let (a, b) = tokio::join!(m.start(id, opts), m.start(id, opts));
            a.is_ok() as i64 + b.is_ok() as i64
        };
        {
            let mut w = lock(&self.world);
            *w.starting.entry(id).or_default() -= n;
            *w.ok_runs.entry(id).or_default() += ok;
        }
        if ok > 1 {
            self.violate(format!(
                "I1: {ok} of {n} starts of mission {id} answered Ok"
            ));
        }
    }

    /// The disk full (`Some(every_write)`, see [`Op::DiskFull`]) or not.
    async fn full(&self, on: Option<bool>) -> Result<(), crate::store::StoreError> {
        use crate::store::Fault;
        let f = match on {
            Some(true) => Fault::read_only(),
            Some(false) => Fault::full(self.store.page_count().await?),
            None => Fault::default(),
        };
        self.store.set_fault(f).await
    }

    /// An operator's go-to: the boat out of its mission, then GUIDED.
    async fn go_to(&self, m: &Missions, boat: u8) {
        let fleet: Fleet = Arc::new(self.fleet.clone());
        let go = fleet.set_mode(boat, rover::GUIDED);
        if let Ok((_, Ok(()))) = m.outside(boat, "operator: go-to", go).await {
            lock(&self.world).operators.push(boat);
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
        let m = manager(&self.fleet, &self.store);
        if let Err(e) = m.recover().await {
            self.violate(format!("recovery failed: {e}"));
        }
        *lock(&self.keeper) = Some(tokio::spawn(m.clone().keep_promises()));
        // boats an operator sent somewhere stay theirs across the restart
        *lock(&self.missions) = m;
    }
}

/// Runs one seed; the violations found.
async fn run_seed(seed: u64) -> (Schedule, Vec<String>) {
    let schedule = Schedule::of(seed);
    let (dir, store, clock) = open_store().await;
    let sim = setup(&schedule, store.clone()).await;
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
    sim.wind_down().await;
    sim.verdict().await;
    watcher.abort();
    if let Some(k) = lock(&sim.keeper).take() {
        k.abort();
    }
    sim.m().kill();
    let violations = std::mem::take(&mut lock(&sim.world).violations);
    if std::env::var_os("SIM_TRACE").is_some() {
        sim.trace().await;
    }
    store.close().await;
    clock.abort();
    drop(dir);
    (schedule, violations)
}

/// A manager of the simulated fleet over `store`, its loops on this
/// runtime, at speed-up 1.
fn manager(fleet: &Arc<SimFleet>, store: &Store) -> Missions {
    let port: Fleet = Arc::new(fleet.clone());
    Missions::on(
        port,
        store.clone(),
        1.0,
        tokio::runtime::Handle::current(),
        None,
    )
}

/// The world of one schedule: its fleet, a manager, three drafts.
async fn setup(schedule: &Schedule, store: Store) -> Arc<Sim> {
    let fleet = SimFleet::new(&schedule.kinds);
    let m = manager(&fleet, &store);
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
    Arc::new(Sim {
        fleet,
        store,
        missions: Mutex::new(m.clone()),
        keeper: Mutex::new(Some(tokio::spawn(m.clone().keep_promises()))),
        ids: Mutex::new(ids),
        specs,
        world: Mutex::new(World::default()),
        started: Instant::now(),
        unleased: Mutex::new(BTreeMap::new()),
    })
}

fn seeds() -> Vec<u64> {
    if let Some(s) = std::env::var("SIM_SEED").ok().and_then(|s| s.parse().ok()) {
        return vec![s];
    }
    let n: u64 = std::env::var("SIM_SEEDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(200);
    (0..n).collect()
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

#[test]
fn the_control_plane_keeps_its_invariants_under_random_schedules() {
    let failures = run_seeds(seeds());
    if let Some((seed, schedule, v)) = failures.first() {
        let all: Vec<u64> = failures.iter().map(|f| f.0).collect();
        panic!(
            "seed {seed} broke an invariant (SIM_SEED={seed} to run it alone; failing seeds {all:?}):\n{}\nschedule:\n{schedule}",
            v.join("\n")
        );
    }
}

/// Seed 5614 of the 10 000: a full disk cleared twice at once (its own
/// timer and the end of the schedule) held all of the store's connections
/// between the two changes, and the simulation (its clock held while a
/// connection is out) never ended.
#[test]
fn seed_5614_two_fault_changes_at_once_both_end() {
    let failures = run_seeds(vec![5614]);
    assert!(failures.is_empty(), "{failures:?}");
}

mod findings;
mod runner;
use runner::run_seeds;
