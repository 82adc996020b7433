//! `usv-gcs simulate` end to end, through the binary.

use std::process::Command;

use serde_json::Value;

fn simulate(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_usv-gcs"))
        .arg("simulate")
        .args(args)
        .output()
        .expect("run usv-gcs")
}

fn json_lines(out: &std::process::Output) -> Vec<Value> {
    assert!(
        out.status.success(),
        "stderr: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).expect("a JSON line"))
        .collect()
}

fn runs(lines: &[Value]) -> Vec<&Value> {
    lines.iter().filter(|v| v["kind"] == "run").collect()
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        (v[n / 2 - 1] + v[n / 2]) / 2.0
    }
}

#[test]
fn five_vessels_five_seeds_all_reach_99_percent() {
    let lines = json_lines(&simulate(&["--vessels", "5", "--seeds", "5", "--json"]));
    let rs = runs(&lines);
    assert_eq!(rs.len(), 5);
    for r in &rs {
        assert_eq!(r["completed"], true, "{r}");
        let t99 = r["t99"].as_f64().unwrap();
        assert!(t99 >= 20.0, "completion before the area is full: {t99}");
        assert!(r["final_coverage"].as_f64().unwrap() >= 0.99);
        for key in ["t30", "t45", "t60", "t75", "t90", "t99"] {
            assert!(r["milestones"][key].is_number(), "{key} missing in {r}");
        }
        for key in [
            "path_length_total",
            "overlap",
            "min_separation",
            "reselections",
            "rudder_saturation_share",
            "lower_bound",
        ] {
            assert!(r[key].is_number(), "{key} missing in {r}");
        }
    }
    let summary = lines.last().unwrap();
    assert_eq!(summary["kind"], "summary");
    assert_eq!(summary["methods"][0]["completed"], 5);
    assert!(summary["methods"][0]["milestones"]["t99"]["median"].is_number());
}

#[test]
fn ten_vessels_finish_sooner_than_two() {
    let t99 = |n: &str| {
        let lines = json_lines(&simulate(&["--vessels", n, "--seeds", "5", "--json"]));
        median(
            runs(&lines)
                .iter()
                .map(|r| r["t99"].as_f64().unwrap_or(f64::INFINITY))
                .collect(),
        )
    };
    let (two, ten) = (t99("2"), t99("10"));
    assert!(ten < two, "10 vessels {ten} s, 2 vessels {two} s");
}

#[test]
fn methods_side_by_side_in_the_table() {
    let out = simulate(&[
        "--vessels",
        "3",
        "--seeds",
        "2",
        "--method",
        "paper,shared,lawnmower",
        "--static",
        "30",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8_lossy(&out.stdout);
    let header = text
        .lines()
        .find(|l| l.starts_with("median"))
        .expect("table header");
    for m in ["paper", "shared", "lawnmower"] {
        assert!(header.contains(m), "{header}");
    }
    assert!(text.contains("lower bound"), "{text}");
    assert!(text.contains("time to 99 %"), "{text}");
}

#[test]
fn init_file_repeats_a_run_exactly() {
    let dir = std::env::temp_dir().join(format!("usv-gcs-init-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let first = json_lines(&simulate(&["--vessels", "3", "--seeds", "4..5", "--json"]));
    let r = runs(&first)[0];
    let init = dir.join("init.json");
    std::fs::write(&init, r["init"].to_string()).unwrap();
    let again = json_lines(&simulate(&["--init", init.to_str().unwrap(), "--json"]));
    let r2 = runs(&again)[0];
    assert_eq!(r["t99"], r2["t99"]);
    assert_eq!(r["path_length_total"], r2["path_length_total"]);
    // and a trace of it
    let trace = dir.join("trace.csv");
    let out = simulate(&[
        "--init",
        init.to_str().unwrap(),
        "--trace",
        trace.to_str().unwrap(),
    ]);
    assert!(out.status.success());
    let text = std::fs::read_to_string(&trace).unwrap();
    assert!(text.starts_with("run,method,seed,t,coverage,vessel,x,y"));
    assert!(text.lines().count() > 100);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn bad_flags_exit_2_with_a_message() {
    for (args, needle) in [
        (vec!["--set", "h_a=1.5"], "h_a"),
        (vec!["--set", "d_s=0"], "d_s"),
        (vec!["--set", "nonsense=1"], "nonsense"),
        (vec!["--set", "k1"], "NAME=VALUE"),
        (vec!["--set", "cell=0.0001"], "cell"),
        (vec!["--vessels", "0"], "vessels"),
        (vec!["--method", "spiral"], "spiral"),
        (vec!["--area", "60:50"], "area_initial"),
        (vec!["--static", "-3"], "static"),
        (vec!["--seeds", "abc"], "seed"),
        (vec!["--init", "/nonexistent/init.json"], "--init"),
        (vec!["--max-time", "0"], "max-time"),
    ] {
        let out = simulate(&args);
        assert_eq!(
            out.status.code(),
            Some(2),
            "{args:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(needle), "{args:?}: {err}");
        assert!(!err.contains("panicked"), "{args:?}: {err}");
    }
}

/// The standard suite (one seed, to stay quick): every method at every
/// point, the table, the checks and both plots written.
#[test]
fn the_standard_suite_writes_its_table_and_plots() {
    let dir = tempfile::tempdir().unwrap();
    let out = simulate(&[
        "--suite",
        "standard",
        "--seeds",
        "1",
        "--out",
        dir.path().to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "stderr: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    let md = std::fs::read_to_string(dir.path().join("suite.md")).unwrap();
    // 3 scenarios × 6 fleet sizes × 5 methods
    let rows = md
        .lines()
        .filter(|l| {
            ["| static50 |", "| dyn0.5 |", "| dyn1.0 |"]
                .iter()
                .any(|p| l.starts_with(p))
        })
        .count();
    assert_eq!(rows, 90, "{md}");
    for m in ["paper", "shared", "lawnmower", "cells", "central"] {
        assert!(md.contains(&format!("| {m} |")), "{m} missing");
    }
    assert!(stdout.contains("on average"), "{stdout}");
    assert!(stdout.contains("multi-boat runs ≥ 3 m apart"), "{stdout}");
    let json: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("suite.json")).unwrap())
            .unwrap();
    assert_eq!(json["cells"].as_array().unwrap().len(), 90);
    for f in ["t99.svg", "coverage.svg"] {
        let svg = std::fs::read_to_string(dir.path().join(f)).unwrap();
        assert!(svg.starts_with("<svg") && svg.contains("<polyline"), "{f}");
        assert!(
            svg.contains("central") && svg.contains("paper"),
            "{f} legend"
        );
    }
    // (--out without --suite writes the table and the runs: see
    // the_world_and_the_upload_choices_run_headless_and_out_writes_the_files)
}

/// `--area-file` (issue 14 §5): a concave area from a GeoJSON file, planned
/// as the server plans it, boats starting in the water; every run reports
/// its time outside the outline and how far out, and the table shows them.
/// (The figures are what the planner does today; boats staying in by
/// construction is the rest of issue 14.)
#[test]
fn an_area_file_is_run_and_time_outside_the_water_reported() {
    let file = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/fixtures/concave-bay.geojson"
    );
    let args = [
        "--area-file",
        file,
        "-n",
        "3",
        "--method",
        "central,paper",
        "--seeds",
        "2",
    ];
    let out = simulate(&[&args[..], &["--json", "--max-time", "400"]].concat());
    let lines = json_lines(&out);
    let rs = runs(&lines);
    assert_eq!(rs.len(), 4);
    for r in &rs {
        let o = &r["outside_water"];
        let share = o["share"].as_f64().expect("the share outside");
        assert!((0.0..=1.0).contains(&share), "{o}");
        assert!(o["max_m"].as_f64().unwrap() >= 0.0);
    }
    let table = simulate(&[&args[..], &["--max-time", "400"]].concat());
    assert!(table.status.success());
    let text = String::from_utf8_lossy(&table.stdout);
    assert!(text.contains("time outside the water [%]"), "{text}");
    assert!(text.contains("concave-bay.geojson"), "{text}");
    // a rectangle run has neither
    let plain = simulate(&["-n", "2", "--seeds", "1"]);
    assert!(!String::from_utf8_lossy(&plain.stdout).contains("outside the water"));
    // a file that is not an area is refused with the reason
    let bad = simulate(&[
        "--area-file",
        concat!(env!("CARGO_MANIFEST_DIR"), "/Cargo.toml"),
    ]);
    assert_eq!(bad.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("--area-file"));
}

/// Issue 14, found measuring the real-water suite: in the harbour `.plan`
/// (5 boats, lawnmower, seed 1) a boat at a lane end at full speed was given
/// its next waypoint behind it; the shore filter re-chose every tick between
/// turning left and right (a turn near 180° flips side with a degree of
/// heading), the boat kept turning the way it was, and sailed 3.9 m onto
/// the land. Every method's boats now stay on the water there, and the
/// trace says how far off the water each boat is at each tick.
#[test]
fn a_turn_at_a_lane_end_stays_in_the_harbour() {
    every_tick_on_the_water("harbour-keep-out.plan", "5", "lawnmower", "600");
}

/// From the water suite: on QGroundControl's own KML polygon (a Google
/// Earth export), `cells` with 3 boats, seed 1, ran a boat at full speed at
/// an aim 3 m short of the shore (only the way to the aim was checked);
/// there the next aim was behind it, and turning at full speed it sailed
/// 6.4 m onto the land at 320 s, then stayed 3 m ashore to the end (off the
/// water the shore read 0 in every direction: no way back was better than
/// another). Every command now leaves a stop on the water after it, and a
/// boat off the water is taken back.
#[test]
fn a_boat_turning_to_an_aim_behind_it_stays_in_the_kml_polygon() {
    every_tick_on_the_water("exported/qgc-GoodPolygon.kml", "3", "cells", "330");
}

/// A real lake as OpenStreetMap has it (Ballaleshwar Lake, way 54228760,
/// 9.5 ha, concave, exported to GeoJSON by another project): every tick
/// of every boat on the water.
#[test]
fn a_real_osm_lake_is_sailed_without_leaving_the_water() {
    every_tick_on_the_water(
        "exported/osm-ballaleshwar-lake.geojson",
        "3",
        "central",
        "150",
    );
}

/// Runs one seed of `method` with `n` boats on a fixture and checks every
/// tick of its trace: every boat on the water.
fn every_tick_on_the_water(fixture: &str, n: &str, method: &str, max_time: &str) {
    let file = format!("{}/tests/fixtures/{fixture}", env!("CARGO_MANIFEST_DIR"));
    let dir = tempfile::tempdir().unwrap();
    let trace = dir.path().join("trace.jsonl");
    let out = simulate(&[
        "--area-file",
        &file,
        "-n",
        n,
        "--seeds",
        "1",
        "--method",
        method,
        "--max-time",
        max_time,
        "--json",
        "--trace",
        trace.to_str().unwrap(),
    ]);
    let lines = json_lines(&out);
    let rs = runs(&lines);
    assert_eq!(rs.len(), 1);
    let o = &rs[0]["outside_water"];
    assert_eq!(o["max_m"].as_f64(), Some(0.0), "{o}");
    let text = std::fs::read_to_string(&trace).unwrap();
    let mut ticks = 0;
    for l in text.lines() {
        let v: Value = serde_json::from_str(l).unwrap();
        for b in v["vessels"].as_array().unwrap() {
            let off = b["off_water_m"]
                .as_f64()
                .expect("off_water_m in a water trace");
            assert!(off == 0.0, "t = {}: {b}", v["t"]);
        }
        ticks += 1;
    }
    assert!(ticks > 1000, "{ticks} ticks");
}

/// What `serve`/`sim` can run, headless: a current, gusts, a boat lost at a
/// time, the upload's feature of a collection, and `--out` without a suite.
#[test]
fn the_world_and_the_upload_choices_run_headless_and_out_writes_the_files() {
    let dir = tempfile::tempdir().unwrap();
    let fixture = format!(
        "{}/tests/fixtures/island-lake.geojson",
        env!("CARGO_MANIFEST_DIR")
    );
    let out = simulate(&[
        "--area-file",
        &fixture,
        "--feature",
        "0",
        "-n",
        "4",
        "--method",
        "central",
        "--seeds",
        "2",
        "--current",
        "0.2@45",
        "--gusts",
        "0.2",
        "--lose",
        "2@20",
        "--max-time",
        "40",
        "--out",
        dir.path().to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let table = String::from_utf8_lossy(&out.stdout);
    assert!(
        table.contains("current 0.20 m/s; gusts 0.2 m/s; boat 2 lost at 20 s"),
        "{table}"
    );
    assert_eq!(
        std::fs::read_to_string(dir.path().join("simulate.md")).unwrap(),
        table
    );
    let lines = std::fs::read_to_string(dir.path().join("runs.jsonl")).unwrap();
    let kinds: Vec<Value> = lines
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(kinds.iter().filter(|v| v["kind"] == "run").count(), 2);
    assert_eq!(kinds.last().unwrap()["kind"], "summary");
    // a feature that is not there, a boat that is not there, a current
    // that cannot be: usage errors, nothing written
    for bad in [
        vec!["--area-file", fixture.as_str(), "--feature", "7"],
        vec!["-n", "3", "--lose", "4@10"],
        vec!["--current", "5@0"],
        vec!["--gusts", "-1"],
        vec!["--feature", "0"],
    ] {
        let o = simulate(&bad);
        assert_eq!(
            o.status.code(),
            Some(2),
            "{bad:?}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
    }
}
