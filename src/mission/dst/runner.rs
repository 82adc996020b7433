//! The control-plane simulation's runner: seeds on the machine's cores,
//! with a watchdog for a seed that never ends.

use std::sync::{Arc, Mutex};
use std::time::Duration;

use super::fleet::lock;
use super::schedule::Schedule;
use super::simulate;

/// A seed that runs longer than this in real time is a wait that never
/// ends, s: a seed takes well under a second, and its clock jumps over
/// every timer, so only a wait on something that never comes runs long.
const SEED_WALL_S: f64 = 120.0;

/// What one worker runs: its seed and since when (None once it is done).
type Running = Option<(u64, std::time::Instant)>;

/// Runs `seeds` on the machine's cores; the failing seeds (seed, schedule,
/// violations), least first. A seed still running after [`SEED_WALL_S`]
/// of real time is a failure of its own: its thread is left behind (it
/// cannot be stopped) and named — before, such a seed held the whole run
/// for hours with nothing said (seed 5614: two fault changes, each holding
/// part of the store's pool while it waited for the rest).
pub(super) fn run_seeds(seeds: Vec<u64>) -> Vec<(u64, String, Vec<String>)> {
    let began = std::time::Instant::now();
    let threads = std::thread::available_parallelism()
        .map_or(1, |n| n.get())
        .min(4);
    let next = Arc::new(std::sync::atomic::AtomicUsize::new(0));
    let failures = Arc::new(Mutex::new(Vec::new()));
    let seeds = Arc::new(seeds);
    // per worker: the seed it runs and since when, None once it is done
    let current: Arc<Mutex<Vec<Running>>> = Arc::new(Mutex::new(vec![None; threads]));
    let left = Arc::new(std::sync::atomic::AtomicUsize::new(threads));
    for w in 0..threads {
        let (next, failures, seeds) = (next.clone(), failures.clone(), seeds.clone());
        let (current, left) = (current.clone(), left.clone());
        std::thread::spawn(move || {
            loop {
                let i = next.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
                let Some(&seed) = seeds.get(i) else { break };
                // a long run says where it is
                if i > 0 && i % 1000 == 0 {
                    eprintln!(
                        "control-plane simulation: seed {seed}, {:.0} s",
                        began.elapsed().as_secs_f64()
                    );
                }
                lock(&current)[w] = Some((seed, std::time::Instant::now()));
                let (schedule, v) = simulate(seed);
                if !v.is_empty() {
                    lock(&failures).push((seed, schedule.to_string(), v));
                }
            }
            lock(&current)[w] = None;
            left.fetch_sub(1, std::sync::atomic::Ordering::SeqCst);
        });
    }
    // the watchdog: poll the workers until all are done or one is stuck
    let mut stuck = Vec::new();
    while left.load(std::sync::atomic::Ordering::SeqCst) > 0 {
        std::thread::sleep(Duration::from_millis(200));
        stuck = lock(&current)
            .iter()
            .flatten()
            .filter(|(_, since)| since.elapsed().as_secs_f64() > SEED_WALL_S)
            .map(|&(seed, since)| (seed, since.elapsed().as_secs_f64()))
            .collect();
        if !stuck.is_empty() {
            break;
        }
    }
    let mut out = std::mem::take(&mut *lock(&failures));
    for (seed, secs) in stuck {
        out.push((
            seed,
            Schedule::of(seed).to_string(),
            vec![format!(
                "I4: the seed has run {secs:.0} s of real time and not ended: a wait that never ends"
            )],
        ));
    }
    out.sort_by_key(|f| f.0);
    eprintln!(
        "control-plane simulation: {} seeds in {:.1} s, {} failing",
        seeds.len(),
        began.elapsed().as_secs_f64(),
        out.len()
    );
    out
}
