//! Planner tick benchmarks (PLANNER.md §8): the bitset engine beside the
//! exhaustive O(vessels × cells) oracle, on the same ticks in the same run,
//! with peak heap memory; and a whole default `simulate` run.
//!
//! `cargo bench --bench planner` prints medians and ratios. Pass `quick` to
//! shorten every measurement (`cargo bench --bench planner -- quick`), and
//! `filter` to run only the ticks with the safety filter on, or a method's
//! name (`-- cells`) to run only its filter-on ticks; `small` with a name
//! runs only the five-boat scene (`-- central small`, for a profiler).

use std::alloc::{GlobalAlloc, Layout, System};
use std::hint::black_box;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use usv_gcs::planner::{
    Extent, FastMaps, MapEngine, Method, NaiveMaps, Observation, Planner, PlannerConfig,
};
use usv_gcs::simulate::{self, RunSpec};
use usv_gcs::vessel::Vessel;

/// Counts live and peak heap bytes.
struct Counting;
static LIVE: AtomicUsize = AtomicUsize::new(0);
static PEAK: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        let p = unsafe { System.alloc(l) };
        if !p.is_null() {
            let now = LIVE.fetch_add(l.size(), Ordering::Relaxed) + l.size();
            PEAK.fetch_max(now, Ordering::Relaxed);
        }
        p
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) };
        LIVE.fetch_sub(l.size(), Ordering::Relaxed);
    }
    unsafe fn alloc_zeroed(&self, l: Layout) -> *mut u8 {
        let p = unsafe { System.alloc_zeroed(l) };
        if !p.is_null() {
            let now = LIVE.fetch_add(l.size(), Ordering::Relaxed) + l.size();
            PEAK.fetch_max(now, Ordering::Relaxed);
        }
        p
    }
}

#[global_allocator]
static ALLOC: Counting = Counting;

fn reset_peak() {
    PEAK.store(LIVE.load(Ordering::Relaxed), Ordering::Relaxed);
}

fn peak_above(base: usize) -> usize {
    PEAK.load(Ordering::Relaxed).saturating_sub(base)
}

fn median(mut v: Vec<Duration>) -> Duration {
    v.sort();
    v[v.len() / 2]
}

/// A static square area of `side` m with `n` boats spread over it.
struct Scene {
    cfg: PlannerConfig,
    boats: Vec<Vessel>,
}

impl Scene {
    fn new(n: usize, side: f64) -> Self {
        let cfg = PlannerConfig {
            area_initial: Extent::square(side),
            area_final: Extent::square(side),
            growth: 0.0,
            ..PlannerConfig::default()
        };
        let params = cfg.vessel_params();
        let boats = simulate::initial_states(&cfg, n, 42)
            .into_iter()
            .map(|s| Vessel::new(params, s.x, s.y, s.vx, s.vy))
            .collect();
        Scene { cfg, boats }
    }

    fn observe(&self) -> Vec<Option<Observation>> {
        self.boats.iter().map(|b| Some(b.observation())).collect()
    }
}

/// Times `ticks` planner ticks (the vessel model runs between them, untimed).
fn run_ticks<E: MapEngine>(
    scene: &mut Scene,
    planner: &mut Planner<E>,
    t0: usize,
    ticks: usize,
) -> Vec<Duration> {
    let mut times = Vec::with_capacity(ticks);
    for k in t0..t0 + ticks {
        let t = k as f64 * scene.cfg.dt;
        let obs = scene.observe();
        let start = Instant::now();
        let g = black_box(planner.step(t, &obs)).to_vec();
        times.push(start.elapsed());
        for (b, g) in scene.boats.iter_mut().zip(g) {
            if let Some(g) = g {
                b.step(g.heading_rad, g.speed_mps);
            }
        }
    }
    times
}

fn mib(b: usize) -> f64 {
    b as f64 / (1024.0 * 1024.0)
}

fn case(label: &str, n: usize, side: f64, lockstep: usize, steady: usize) {
    // Same ticks for both engines: two identical scenes from the same start
    // (the engines give identical guidance, so the boats move identically).
    let mut sf = Scene::new(n, side);
    let mut sn = Scene::new(n, side);
    let cells = (side / sf.cfg.cell).powi(2) as usize;
    let mut fast: Planner<FastMaps> = Planner::new(sf.cfg.clone(), Method::Paper, n).unwrap();
    let mut fast_times = Vec::new();
    let mut naive_times = Vec::new();
    let base = LIVE.load(Ordering::Relaxed);
    let mut naive: Planner<NaiveMaps> = Planner::new(sn.cfg.clone(), Method::Paper, n).unwrap();
    let naive_mem = LIVE.load(Ordering::Relaxed).saturating_sub(base);
    for k in 0..lockstep {
        fast_times.extend(run_ticks(&mut sf, &mut fast, k, 1));
        naive_times.extend(run_ticks(&mut sn, &mut naive, k, 1));
    }
    drop(naive);
    // tick 0 (first sensing, every pair new) is not typical: leave it out
    let fm = median(fast_times[1..].to_vec());
    let nm = median(naive_times[1..].to_vec());
    // the fast engine alone, further into the run, with its peak memory
    let live_before = LIVE.load(Ordering::Relaxed);
    let mut sf2 = Scene::new(n, side);
    reset_peak();
    let mut fast2: Planner<FastMaps> = Planner::new(sf2.cfg.clone(), Method::Paper, n).unwrap();
    run_ticks(&mut sf2, &mut fast2, 0, 50);
    let steady_times = run_ticks(&mut sf2, &mut fast2, 50, steady);
    let fast_peak = peak_above(live_before);
    let cov = fast2.coverage();
    println!(
        "{label}: {n} vessels, {side}×{side} m, {cells} cells\n  \
         same {} ticks:   fast median {:>10.1?}   naive median {:>10.1?}   naive/fast = {:.0}×\n  \
         fast, ticks 50..{}: median {:>10.1?} (min {:.1?}, max {:.1?}); coverage {:.1} %\n  \
         peak heap: fast {:.1} MiB, naive maps {:.1} MiB",
        lockstep - 1,
        fm,
        nm,
        nm.as_secs_f64() / fm.as_secs_f64(),
        50 + steady,
        median(steady_times.clone()),
        steady_times.iter().min().unwrap(),
        steady_times.iter().max().unwrap(),
        cov.of_final * 100.0,
        mib(fast_peak),
        mib(naive_mem),
    );
}

/// The same scene with the paper's method, the safety filter off and on, in
/// lockstep (the filter changes the guidance, so each planner steers its own
/// boats); and the methods beyond the paper on the same scene.
fn with_filter(label: &str, n: usize, side: f64, ticks: usize, others: bool) {
    let mut off = Scene::new(n, side);
    let mut on = Scene::new(n, side);
    on.cfg.safety = Some(true);
    let mut p_off: Planner<FastMaps> = Planner::new(off.cfg.clone(), Method::Paper, n).unwrap();
    let mut p_on: Planner<FastMaps> = Planner::new(on.cfg.clone(), Method::Paper, n).unwrap();
    let (mut t_off, mut t_on) = (Vec::new(), Vec::new());
    for k in 0..ticks {
        t_off.extend(run_ticks(&mut off, &mut p_off, k, 1));
        t_on.extend(run_ticks(&mut on, &mut p_on, k, 1));
    }
    let (a, b) = (median(t_off[1..].to_vec()), median(t_on[1..].to_vec()));
    let interventions: u64 = (0..n).map(|i| p_on.vessel(i).safety_interventions).sum();
    println!(
        "{label} paper + safety filter, {ticks} ticks: off {a:>10.1?}   on {b:>10.1?}   on/off = {:.2}×   ({interventions} interventions)",
        b.as_secs_f64() / a.as_secs_f64()
    );
    if !others {
        return;
    }
    others_with_filter(label, n, side, ticks, &[]);
}

/// The methods beyond the paper with the filter on (only those in `only`,
/// when it names any).
fn others_with_filter(label: &str, n: usize, side: f64, ticks: usize, only: &[Method]) {
    for m in [
        Method::Shared,
        Method::Lawnmower,
        Method::Cells,
        Method::Central,
    ] {
        if !only.is_empty() && !only.contains(&m) {
            continue;
        }
        let mut sc = Scene::new(n, side);
        sc.cfg.safety = Some(true);
        let mut p: Planner<FastMaps> = Planner::new(sc.cfg.clone(), m, n).unwrap();
        let t = run_ticks(&mut sc, &mut p, 0, ticks);
        println!(
            "{label} {m} (filter on), {ticks} ticks: median {:>10.1?}",
            median(t[1..].to_vec())
        );
    }
}

/// A 400 × 300 m lake at 0.5 m cells (a wavy 240-vertex shore, two
/// islands, a keep-out circle), resolved as an upload is, with 10 boats in
/// its water: median and p99 tick of `method` (the shore filter runs every
/// tick, as on any water), and the tick budget at the default dt.
fn real_water(method: Method, ticks: usize) {
    use usv_gcs::geo::{LatLon, LocalFrame};
    let frame = LocalFrame::new(LatLon::new(47.0, 8.0));
    let lonlat = |e: f64, n: f64| {
        let g = frame.to_global(e, n);
        [g.lon, g.lat]
    };
    let shore: Vec<[f64; 2]> = (0..240)
        .map(|k| {
            let a = k as f64 * std::f64::consts::TAU / 240.0;
            let r = 1.0 + 0.06 * (5.0 * a).sin() + 0.03 * (13.0 * a).cos();
            lonlat(200.0 * r * a.cos(), 150.0 * r * a.sin())
        })
        .collect();
    let island = |cx: f64, cy: f64, r: f64| -> Vec<[f64; 2]> {
        (0..40)
            .map(|k| {
                let a = k as f64 * std::f64::consts::TAU / 40.0;
                lonlat(cx + r * a.cos(), cy + 0.7 * r * a.sin())
            })
            .collect()
    };
    let body = serde_json::json!({
        "name": "bench lake",
        "method": method,
        "area": {
            "type": "polygon",
            "coordinates": shore,
            "holes": [island(-80.0, 20.0, 25.0), island(90.0, -30.0, 18.0)],
            "keep_out": [{"type": "circle", "center": lonlat(20.0, 70.0), "radius_m": 12.0}],
        },
    });
    let spec: usv_gcs::mission::spec::MissionSpec = serde_json::from_value(body).unwrap();
    let resolved = spec.resolve().unwrap();
    let n = 10;
    let water = simulate::Water::of(&resolved).unwrap();
    let params = resolved.cfg.vessel_params();
    let boats = water
        .initial_states(n, 42)
        .into_iter()
        .map(|s| Vessel::new(params, s.x, s.y, s.vx, s.vy))
        .collect();
    let mut scene = Scene {
        cfg: resolved.cfg.clone(),
        boats,
    };
    let built = Instant::now();
    let mut p: Planner<FastMaps> =
        Planner::with_area(resolved.cfg.clone(), method, resolved.area(), n);
    let setup = built.elapsed();
    let mut t = run_ticks(&mut scene, &mut p, 0, ticks);
    t.remove(0);
    t.sort();
    let p99 = t[(t.len() * 99 / 100).min(t.len() - 1)];
    let cells = p.area().geom.cells();
    println!(
        "400 m lake, 0.5 m cells ({cells} cells), 10 boats, {method}: median {:>9.1?}  p99 {:>9.1?} over {ticks} ticks (tick {:.0} ms; planner built in {setup:.1?})",
        median(t.clone()),
        p99,
        resolved.cfg.dt * 1e3,
    );
}

fn whole_run(reps: usize) {
    let spec = RunSpec {
        max_time: 600.0,
        ..RunSpec::new(Method::Paper, 1, 5, PlannerConfig::default())
    };
    let mut times = Vec::new();
    let mut t99 = None;
    for _ in 0..reps {
        let start = Instant::now();
        let (r, _) = simulate::run(black_box(&spec)).unwrap();
        times.push(start.elapsed());
        t99 = r.t99;
    }
    println!(
        "whole default simulate run (5 vessels, growing 30→50 m, seed 1, t99 = {:.1} s simulated): median {:.1?} over {reps} runs",
        t99.unwrap_or(f64::NAN),
        median(times)
    );
}

fn main() {
    let quick = std::env::args().any(|a| a == "quick");
    let s = |full: usize, q: usize| if quick { q } else { full };
    // `filter`: only the per-method ticks with the safety filter on
    let only_filter = std::env::args().any(|a| a == "filter");
    // a method's name (`cells`, `central`, ...): only its filter-on ticks
    let only: Vec<Method> = std::env::args()
        .filter_map(|a| serde_json::from_value(serde_json::Value::String(a)).ok())
        .collect();
    println!("planner tick = growth + sense + merge + target selection + control, all vessels\n");
    // `small`: only the five-boat scenes (for profiling the tick budget)
    let small = std::env::args().any(|a| a == "small");
    if !only.is_empty() {
        others_with_filter("(a)", 5, 50.0, s(600, 100), &only);
        if small {
            return;
        }
        others_with_filter("(b)", 20, 200.0, s(600, 100), &only);
        others_with_filter("(c)", 100, 1000.0, s(300, 50), &only);
        return;
    }
    if !only_filter {
        case("(a)", 5, 50.0, s(301, 31), s(600, 100));
        case("(b)", 20, 200.0, s(61, 11), s(600, 100));
        case("(c)", 100, 1000.0, s(6, 3), s(300, 50));
        println!();
    }
    with_filter("(a)", 5, 50.0, s(600, 100), true);
    with_filter("(b)", 20, 200.0, s(600, 100), true);
    with_filter("(c)", 100, 1000.0, s(300, 50), true);
    if only_filter {
        return;
    }
    println!();
    for m in [Method::Paper, Method::Central] {
        real_water(m, s(600, 60));
    }
    whole_run(s(20, 3));
}
