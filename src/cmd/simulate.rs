//! `usv-gcs simulate`: the planner headless, faster than real time, with
//! the paper's metrics; `--suite standard` runs the whole suite.

use std::io::{IsTerminal, Write};
use std::path::PathBuf;

use anyhow::Context;
use clap::Args;
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use usv_gcs::planner::{Method, PlannerConfig};
use usv_gcs::simulate::{self, RunSpec};

use super::{Failure, usage};

#[derive(Args)]
pub struct SimulateArgs {
    /// Number of vessels.
    #[arg(long, short = 'n', value_parser = clap::value_parser!(u32).range(1..=1000))]
    vessels: Option<u32>,
    /// Seeds: a count K runs K seeds, 1 to K (`--seeds 21` is seeds 1..=21,
    /// not seed 21); a list (`21,35`) or a range (`10..20`, `10..=19`;
    /// one seed: `21..22` or `21..=21`). (default 1; for --suite, a count K
    /// runs seeds 1..=K, default 20)
    #[arg(long, value_parser = parse_seeds)]
    seeds: Option<Seeds>,
    /// Real water: the area from a file in any format the API takes (our
    /// JSON, GeoJSON, a QGroundControl .plan), planned as the server would
    /// (its planner settings, then --set); the table adds the time boats
    /// spent outside the outline and how far out they went.
    #[arg(long, value_name = "FILE", conflicts_with_all = ["static_side", "area", "growth", "config"])]
    area_file: Option<PathBuf>,
    /// With --area-file: which feature of a FeatureCollection (or inclusion
    /// polygon of a .plan) is the area, from 0, as the upload's `feature`.
    #[arg(long, requires = "area_file")]
    feature: Option<usize>,
    /// With --area-file: which part of a MultiPolygon, from 0, as the
    /// upload's `part`.
    #[arg(long, requires = "area_file")]
    part: Option<usize>,
    /// Water current SPEED@TO: m/s and the compass direction it flows to
    /// (`0.3@90` flows east at 0.3 m/s); the boats drift with it.
    #[arg(long, value_name = "SPEED@TO", value_parser = simulate::world::parse_current)]
    current: Option<(f64, f64)>,
    /// Wind gusts pushing the boats: standard deviation, m/s (correlation
    /// time 20 s), as the built-in boats' `--gusts`.
    #[arg(long, value_name = "M/S", default_value_t = 0.0)]
    gusts: f64,
    /// A boat lost at a time, BOAT@T (`3@40`: boat 3's link is lost at
    /// 40 s): the planner hears no more of it and keeps clear of where it
    /// may be; it stops and keeps station (an autopilot at its GUIDED destination or in LOITER).
    #[arg(long, value_name = "BOAT@T", value_parser = simulate::world::parse_lost)]
    lose: Option<(usize, f64)>,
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
    /// static 50 m and growing 30→50 m at 0.5 and 1.0 m/s, 20 seeds), or
    /// `water` (every method on six real-water files, n ∈ {3,5}, 8 seeds:
    /// time and distance outside the water, closest to the edge), or `wide`
    /// (every method on 52 fixed points of fleets 1–30, squares, 1:4
    /// rectangles, real water, d_s 3–10 m, d_c 5–40 m, growth 0–2 m/s,
    /// 3 seeds: the live default's margin at each point).
    /// Or `noise` (every method, n ∈ {3, 5}, static 50 m and growing
    /// 30→50 m at 0.5 m/s, position error σ = 0, 0.5, 2 m, 10 seeds:
    /// claimed against true coverage).
    /// Or `liveness` (central and cells, 4 boats, on seven areas none of
    /// the planner was tuned on — generated polygons, a bent river, real
    /// outlines — with exact, standard and degraded receivers, calm and
    /// with a current, gusts and a boat lost at 30 s; 6 seeds, 504 runs
    /// less the starts a server refuses because the receivers leave too
    /// little water, which are listed: the runs stuck, ashore and under 3 m).
    #[arg(long, value_parser = ["standard", "water", "wide", "noise", "liveness"])]
    suite: Option<String>,
    /// Where the files are written: a suite's (standard: suite.md,
    /// suite.json, t99.svg, coverage.svg; water: water.md, water.json;
    /// wide: wide.md, wide.json); without --suite, simulate.md (the table)
    /// and runs.jsonl (one JSON object per run, then the summary).
    #[arg(long, value_name = "DIR")]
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
    /// How the boats' receivers err: `none`, `rtk`, `standard` (1 m),
    /// `degraded` (3 m), or σ in metres with an optional correlation time
    /// (`0.5`, `2:30`). The planner is told the estimates and claims
    /// coverage for their accuracy; the table adds the true coverage.
    #[arg(long, default_value = "none", value_parser = usv_gcs::gnss::Gnss::parse)]
    gnss: usv_gcs::gnss::Gnss,
}

#[derive(Clone)]
pub struct Seeds(Vec<u64>);

fn parse_seeds(s: &str) -> Result<Seeds, String> {
    simulate::parse_seeds(s).map(Seeds)
}

/// A suite's output directory (made), seed count and progress bar.
fn suite_setup(a: &SimulateArgs, seeds: u64) -> Result<(PathBuf, u64, ProgressBar), Failure> {
    let out_dir = a.out.clone().unwrap_or_else(|| PathBuf::from("suite"));
    std::fs::create_dir_all(&out_dir).with_context(|| format!("--out {}", out_dir.display()))?;
    let seeds = a.seeds.as_ref().map_or(seeds, |s| s.0.len() as u64);
    Ok((out_dir, seeds, suite_bar()))
}

/// Writes one of a suite's files into its output directory.
fn write_in(dir: &std::path::Path, name: &str, text: &str) -> Result<(), Failure> {
    let p = dir.join(name);
    std::fs::write(&p, text).with_context(|| format!("writing {}", p.display()))?;
    Ok(())
}

fn suite_bar() -> ProgressBar {
    let bar = ProgressBar::new(0);
    if !std::io::stderr().is_terminal() {
        bar.set_draw_target(ProgressDrawTarget::hidden());
    }
    bar.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} runs, {elapsed} (eta {eta})")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    bar
}

/// A suite's table and figures written as `<name>.md` and `<name>.json`
/// in the output directory, and the table printed.
fn write_suite(
    out_dir: &std::path::Path,
    name: &str,
    md: &str,
    json: Result<String, serde_json::Error>,
    runs: usize,
    wall_s: f64,
) -> Result<(), Failure> {
    write_in(out_dir, &format!("{name}.md"), md)?;
    write_in(
        out_dir,
        &format!("{name}.json"),
        &json.context("serialising the suite")?,
    )?;
    let out = std::io::stdout();
    let mut out = out.lock();
    writeln!(
        out,
        "{md}\n{runs} runs in {wall_s:.0} s; wrote {name}.md, {name}.json to {}",
        out_dir.display()
    )
    .context("stdout")?;
    Ok(())
}

/// A suite's progress callbacks, as its `run` takes them.
type Progress<'a> = (&'a (dyn Fn() + Sync), &'a mut dyn FnMut(usize));

/// Runs a suite with a progress bar (`default_seeds` unless `--seeds`),
/// then writes NAME.md and NAME.json into the output directory.
fn suite_files<R: serde::Serialize>(
    a: &SimulateArgs,
    name: &str,
    default_seeds: u64,
    run: impl FnOnce(u64, Progress<'_>) -> Result<R, usv_gcs::simulate::SimulateError>,
    figures: impl Fn(&R) -> (String, usize, f64),
) -> Result<(), Failure> {
    let (out_dir, seeds, bar) = suite_setup(a, default_seeds)?;
    let r = run(seeds, (&|| bar.inc(1), &mut |n| bar.set_length(n as u64)))?;
    bar.finish_and_clear();
    let (md, runs, wall_s) = figures(&r);
    let json = serde_json::to_string_pretty(&r);
    write_suite(&out_dir, name, &md, json, runs, wall_s)
}

/// `--suite water`: water.md and water.json in the output directory.
fn water_suite_cmd(a: &SimulateArgs) -> Result<(), Failure> {
    suite_files(
        a,
        "water",
        8,
        |seeds, (inc, len)| usv_gcs::suite::water::run(&Method::ALL, seeds, inc, len),
        |r| (r.markdown(), r.cells.iter().map(|c| c.runs).sum(), r.wall_s),
    )
}

/// `--suite wide`: wide.md and wide.json in the output directory.
fn wide_suite_cmd(a: &SimulateArgs, base: &PlannerConfig) -> Result<(), Failure> {
    suite_files(
        a,
        "wide",
        3,
        |seeds, (inc, len)| usv_gcs::suite::wide::run(base, &Method::ALL, seeds, inc, len),
        |r| {
            let runs = r.rows.iter().flat_map(|row| &row.entries).map(|e| e.runs);
            (r.markdown(), runs.sum(), r.wall_s)
        },
    )
}

/// `--suite liveness`: liveness.md and liveness.json in the output directory.
fn liveness_suite_cmd(a: &SimulateArgs) -> Result<(), Failure> {
    suite_files(
        a,
        "liveness",
        6,
        |seeds, (inc, len)| usv_gcs::suite::liveness::run(seeds, inc, len),
        |r| (r.markdown(), r.rows.iter().map(|c| c.runs).sum(), r.wall_s),
    )
}

/// `--suite noise`: noise.md and noise.json in the output directory.
fn noise_suite_cmd(a: &SimulateArgs, base: &PlannerConfig) -> Result<(), Failure> {
    suite_files(
        a,
        "noise",
        10,
        |seeds, (inc, len)| usv_gcs::suite::noise::run(base, &Method::ALL, seeds, inc, len),
        |r| (r.markdown(), r.cells.iter().map(|c| c.runs).sum(), r.wall_s),
    )
}

fn suite_cmd(a: &SimulateArgs, base: &PlannerConfig) -> Result<(), Failure> {
    match a.suite.as_deref() {
        Some("noise") => return noise_suite_cmd(a, base),
        Some("water") => return water_suite_cmd(a),
        Some("wide") => return wide_suite_cmd(a, base),
        Some("liveness") => return liveness_suite_cmd(a),
        _ => {}
    }
    let (out_dir, seeds, bar) = suite_setup(a, 20)?;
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
    let write = |name: &str, text: &str| write_in(&out_dir, name, text);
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

pub fn run(a: SimulateArgs) -> Result<(), Failure> {
    let (cfg, water) = match &a.area_file {
        Some(path) => {
            let (cfg, w) = water(&a, path)?;
            (cfg, Some(std::sync::Arc::new(w)))
        }
        None => (scenario(&a)?, None),
    };
    if !(a.max_time.is_finite() && a.max_time > 0.0) {
        return Err(usage(format!("--max-time {}: must be > 0 s", a.max_time)));
    }
    let (init, vessels) = initial(&a)?;
    if a.suite.is_some() {
        return suite_cmd(&a, &cfg);
    }
    let mut methods = a.method.clone();
    methods.dedup();
    let seeds: Vec<u64> = a.seeds.as_ref().map_or(vec![1], |s| s.0.clone());
    let (max_time, trace) = (a.max_time, a.trace.is_some());
    let world = world(&a, vessels)?;
    let specs: Vec<RunSpec> = methods
        .iter()
        .flat_map(|&m| {
            let (cfg, init, water) = (&cfg, &init, &water);
            seeds.iter().map(move |&seed| RunSpec {
                method: m,
                seed,
                vessels,
                cfg: cfg.clone(),
                init: init.clone(),
                max_time,
                trace,
                water: water.clone(),
                gnss: a.gnss,
                deadline: None,
                world,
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
        write_trace(path, &runs)?;
    }
    let results: Vec<_> = runs.into_iter().map(|(r, _)| r).collect();
    report(&a, &cfg, vessels, seeds.len(), &results)
}

/// The current, gusts and lost boat of the runs.
fn world(a: &SimulateArgs, vessels: usize) -> Result<simulate::World, Failure> {
    if !(a.gusts.is_finite() && (0.0..=2.0).contains(&a.gusts)) {
        return Err(usage(format!("--gusts {}: must be in [0, 2] m/s", a.gusts)));
    }
    if let Some((i, _)) = a.lose
        && i >= vessels
    {
        return Err(usage(format!(
            "--lose {}@…: there are {vessels} boats",
            i + 1
        )));
    }
    Ok(simulate::World {
        current: a.current.unwrap_or((0.0, 0.0)),
        gust_mps: a.gusts,
        lost: a.lose,
    })
}

/// A mission area from a file, as the server resolves it (with the
/// upload's feature and part), with `--set` over its planner settings.
fn water(
    a: &SimulateArgs,
    path: &std::path::Path,
) -> Result<(PlannerConfig, simulate::Water), Failure> {
    let bytes =
        std::fs::read(path).map_err(|e| usage(format!("--area-file {}: {e}", path.display())))?;
    let opts = usv_gcs::mission::spec::UploadOptions {
        feature: a.feature,
        part: a.part,
        ..Default::default()
    };
    let spec = usv_gcs::mission::spec::parse_upload(&bytes, &opts)
        .map_err(|e| usage(format!("--area-file {}: {e}", path.display())))?;
    let mut resolved = spec
        .resolve()
        .map_err(|e| usage(format!("--area-file {}: {e}", path.display())))?;
    apply_set(&mut resolved.cfg, &a.set)?;
    let water = simulate::Water::of(&resolved).ok_or_else(|| {
        usage(format!(
            "--area-file {}: not a polygon area",
            path.display()
        ))
    })?;
    Ok((resolved.cfg.clone(), water))
}

fn apply_set(cfg: &mut PlannerConfig, set: &[String]) -> Result<(), Failure> {
    for kv in set {
        let (k, v) = kv
            .split_once('=')
            .ok_or_else(|| usage(format!("--set {kv:?}: expected NAME=VALUE, e.g. k1=0.05")))?;
        cfg.set(k.trim(), v.trim())
            .map_err(|e| usage(format!("--set {kv}: {e}")))?;
    }
    Ok(())
}

/// The planner settings and scenario: defaults < --config < --static /
/// --area / --growth < --set.
fn scenario(a: &SimulateArgs) -> Result<PlannerConfig, Failure> {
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
    apply_set(&mut cfg, &a.set)?;
    Ok(cfg)
}

/// The initial states from --init (if given) and the number of vessels.
fn initial(a: &SimulateArgs) -> Result<(Option<Vec<simulate::InitialState>>, usize), Failure> {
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
    Ok((init, vessels))
}

fn write_trace(
    path: &std::path::Path,
    runs: &[(simulate::RunResult, Vec<simulate::TraceTick>)],
) -> Result<(), Failure> {
    let csv = path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("csv"));
    let f = std::fs::File::create(path).with_context(|| format!("--trace {}", path.display()))?;
    let mut w = std::io::BufWriter::new(f);
    simulate::write_trace(&mut w, csv, runs)
        .with_context(|| format!("--trace {}", path.display()))?;
    w.flush()
        .with_context(|| format!("--trace {}", path.display()))?;
    Ok(())
}

/// The runs and their summary: JSON lines, or the table; with `--out`,
/// both written into that directory too (simulate.md, runs.jsonl).
fn report(
    a: &SimulateArgs,
    cfg: &PlannerConfig,
    vessels: usize,
    seeds: usize,
    results: &[simulate::RunResult],
) -> Result<(), Failure> {
    let summary = simulate::summarize(results);
    let mut lines = String::new();
    for r in results {
        let mut v = serde_json::to_value(r).context("serialising a run")?;
        v["kind"] = "run".into();
        lines.push_str(&format!("{v}\n"));
    }
    let v = serde_json::json!({ "kind": "summary", "config": cfg, "methods": summary });
    lines.push_str(&format!("{v}\n"));
    let table = format!(
        "{}\n\n{}",
        headline(a, cfg, vessels, seeds),
        simulate::table(&summary)
    );
    if let Some(dir) = &a.out {
        std::fs::create_dir_all(dir).with_context(|| format!("--out {}", dir.display()))?;
        write_in(dir, "simulate.md", &table)?;
        write_in(dir, "runs.jsonl", &lines)?;
    }
    let out = std::io::stdout();
    let mut out = out.lock();
    let text = if a.json { &lines } else { &table };
    write!(out, "{text}").context("stdout")?;
    Ok(())
}

/// The table's first line: the fleet, seeds, scenario and world.
fn headline(a: &SimulateArgs, cfg: &PlannerConfig, vessels: usize, seeds: usize) -> String {
    let scenario = if let Some(f) = &a.area_file {
        format!(
            "the area of {} ({:.0}×{:.0} m across)",
            f.display(),
            cfg.area_final.w,
            cfg.area_final.h
        )
    } else if cfg.growth == 0.0 {
        format!("static {}×{} m", cfg.area_final.w, cfg.area_final.h)
    } else {
        format!(
            "growing {}×{} → {}×{} m at {} m/s",
            cfg.area_initial.w, cfg.area_initial.h, cfg.area_final.w, cfg.area_final.h, cfg.growth
        )
    };
    let mut world = String::new();
    if let Some((e, n)) = a.current {
        world.push_str(&format!("; current {:.2} m/s", e.hypot(n)));
    }
    if a.gusts > 0.0 {
        world.push_str(&format!("; gusts {} m/s", a.gusts));
    }
    if let Some((i, t)) = a.lose {
        world.push_str(&format!("; boat {} lost at {t} s", i + 1));
    }
    format!(
        "usv-gcs simulate: {vessels} vessels, {seeds} seed(s), {scenario}; cell {} m, d_s {} m, d_c {} m{world}",
        cfg.cell, cfg.d_s, cfg.d_c
    )
}
