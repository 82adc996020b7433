//! What the operator console asks of the server (issue "The operator
//! console"): a go-to, HOLD or RTL takes a boat out of its mission until
//! the operator rejoins it (nothing acknowledged is then undone); "stop
//! all" holds every boat and pauses the mission; a low battery is an event
//! and, when asked, sends the boat home; coverage downloads that GIS
//! software places (checked with GDAL's own gdalinfo); an MBTiles file
//! served as the map's background.

mod common;

use std::net::SocketAddr;
use std::time::Duration;

use common::*;
use serde_json::{Value, json};
use usv_gcs::app::App;
use usv_gcs::geo::LatLon;
use usv_gcs::link::rover;
use usv_gcs::sim::{SimConfig, SimFleet};

const K: f64 = 10.0;

async fn events(http: SocketAddr, id: i64) -> Vec<Value> {
    mission_events(http, id).await
}

fn square(side: f64) -> Value {
    json!({"name": "square", "origin": {"lat": 22.5, "lon": 113.9},
        "area": {"type": "rectangle", "initial": side, "final": side, "growth": 0}})
}

async fn running(srv: &Server, n: usize, side: f64) -> (SimFleet, i64) {
    let http = srv.app.http_addr;
    let sim = boats(&srv.app, n, K).await;
    ready(&srv.app, n).await;
    let id = create_mission(http, &square(side)).await;
    start_mission(http, id).await;
    let missions = srv.app.missions.clone();
    wait_for("mission time past 2 s", 20.0, || {
        missions.status(id).is_some_and(|s| s.mission_time > 2.0)
    })
    .await;
    (sim, id)
}

fn metres(a: LatLon, b: LatLon) -> f64 {
    let (e, n) = usv_gcs::geo::LocalFrame::new(a).to_local(b);
    e.hypot(n)
}

/// The reproduction: a go-to during a mission was acknowledged and
/// 5 s later the mission's setpoints had taken the boat back. Now it
/// leaves the mission (status and an event), gets there, and only a rejoin
/// brings the mission's setpoints back.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_goto_takes_the_boat_out_of_its_mission_until_rejoined() {
    let srv = server(K).await;
    let http = srv.app.http_addr;
    let (sim, id) = running(&srv, 3, 60.0).await;
    let b2 = sim.boat(2).unwrap().clone();
    let here = b2.position();
    let there = usv_gcs::geo::LocalFrame::new(here).to_global(-25.0, -25.0);
    let r = post(
        http,
        "/api/v1/vessels/2/goto",
        &json!({"lat": there.lat, "lon": there.lon}),
    )
    .await;
    assert_eq!(r.status, 200, "{}", String::from_utf8_lossy(&r.body));
    let st = srv.app.missions.status(id).unwrap();
    let why = st.vessels[1].released.clone();
    assert_eq!(why.as_deref(), Some("operator: go-to"), "{:?}", st.vessels);
    // the event is stored through the write queue: polled for
    let is_it = |e: &Value| {
        e["kind"] == "vessel_released"
            && e["sysid"] == 2
            && e["detail"]["reason"] == "operator: go-to"
    };
    let mut ev = Vec::new();
    for _ in 0..100 {
        ev = events(http, id).await;
        if ev.iter().any(is_it) {
            break;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    assert!(ev.iter().any(is_it), "{ev:?}");
    // no mission setpoint after the go-to; the boat gets to the point
    let before = b2.with(|b| b.setpoints_received);
    wait_for("boat 2 at its go-to point", 30.0, || {
        metres(b2.position(), there) < 4.0
    })
    .await;
    assert_eq!(b2.with(|b| b.setpoints_received), before);
    assert_eq!(b2.mode(), rover::GUIDED);
    // the other two go on with the mission
    let b1 = sim.boat(1).unwrap().clone();
    let other = b1.with(|b| b.setpoints_received);
    wait_for("boat 1 still driven", 10.0, || {
        b1.with(|b| b.setpoints_received) > other + 5
    })
    .await;
    // HOLD on a boat in the mission takes it out too, with its reason
    let r = post(http, "/api/v1/vessels/3/mode", &json!({"mode": "HOLD"})).await;
    assert_eq!(r.status, 200, "{}", String::from_utf8_lossy(&r.body));
    let st = srv.app.missions.status(id).unwrap();
    assert_eq!(st.vessels[2].released.as_deref(), Some("operator: HOLD"));
    // the operator puts boat 2 back
    let r = post(
        http,
        &format!("/api/v1/missions/{id}/vessels/2/rejoin"),
        &json!({}),
    )
    .await;
    assert_eq!(r.status, 200, "{}", String::from_utf8_lossy(&r.body));
    wait_for("boat 2 driven again", 10.0, || {
        b2.with(|b| b.setpoints_received) > before + 5
    })
    .await;
    srv.app.stop().await;
}

/// "Stop all": every boat HOLDs, the mission pauses; a resume drives them
/// on (they never left the mission). "RTL all" sends every boat home and
/// takes it out.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn stop_all_holds_every_boat_and_pauses_and_rtl_all_sends_them_home() {
    let srv = server(K).await;
    let http = srv.app.http_addr;
    let (sim, id) = running(&srv, 3, 60.0).await;
    let r = post(http, "/api/v1/fleet/stop", &json!({})).await;
    assert_eq!(r.status, 200, "{}", String::from_utf8_lossy(&r.body));
    let out = r.json();
    assert_eq!(out["paused"], json!([id]), "{out}");
    assert_eq!(out["done"], json!([1, 2, 3]), "{out}");
    for i in 1..=3 {
        assert_eq!(sim.boat(i).unwrap().mode(), rover::HOLD);
    }
    let st = srv.app.missions.status(id).unwrap();
    assert_eq!(st.state, usv_gcs::vocab::MissionState::Paused);
    assert!(st.vessels.iter().all(|v| v.released.is_none()));
    let r = post(http, &format!("/api/v1/missions/{id}/resume"), &json!({})).await;
    assert_eq!(r.status, 200, "{}", String::from_utf8_lossy(&r.body));
    for i in 1..=3 {
        assert_eq!(sim.boat(i).unwrap().mode(), rover::GUIDED);
    }
    let r = post(http, "/api/v1/fleet/rtl", &json!({})).await;
    assert_eq!(r.status, 200, "{}", String::from_utf8_lossy(&r.body));
    for i in 1..=3 {
        assert_eq!(sim.boat(i).unwrap().mode(), rover::RTL);
    }
    let st = srv.app.missions.status(id).unwrap();
    assert!(
        st.vessels
            .iter()
            .all(|v| v.released.as_deref() == Some("operator: RTL all")),
        "{:?}",
        st.vessels
    );
    srv.app.stop().await;
}

/// A boat whose battery runs low is an event in its mission, once; with
/// `battery_rtl` it is taken out and sent home while the others go on.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_low_battery_is_an_event_and_sends_the_boat_home_when_asked() {
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = config(dir.path().join("t.db"), "127.0.0.1:0".parse().unwrap(), K);
    cfg.battery.low_pct = 60.0;
    cfg.battery.rtl = true;
    let app = App::start(cfg).await.unwrap();
    let http = app.http_addr;
    let mut sc = SimConfig::new(1, app.mavlink_addr.unwrap());
    sc.speedup = K;
    // a small battery: 20 A at full throttle empties 40 mAh in about 7 s
    sc.params.push(("BATT_CAPACITY".into(), 40.0));
    let _low = SimFleet::spawn(sc).await.unwrap();
    let mut sc = SimConfig::new(1, app.mavlink_addr.unwrap());
    sc.speedup = K;
    sc.first_sysid = 2;
    let _ok = SimFleet::spawn(sc).await.unwrap();
    ready(&app, 2).await;
    let id = create_mission(http, &square(60.0)).await;
    start_mission(http, id).await;
    let mut found = Vec::new();
    for _ in 0..400 {
        found = events(http, id)
            .await
            .into_iter()
            .filter(|e| e["kind"] == "battery_low")
            .collect();
        if !found.is_empty() {
            break;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    assert_eq!(found.len(), 1, "{found:?}");
    assert_eq!(found[0]["sysid"], 1);
    assert_eq!(found[0]["detail"]["sent_home"], true, "{found:?}");
    let link = app.link.clone();
    wait_for("boat 1 in RTL", 5.0, || {
        link.vehicle(1).is_some_and(|v| v.mode == rover::RTL)
    })
    .await;
    let st = app.missions.status(id).unwrap();
    assert!(
        st.vessels[0]
            .released
            .as_deref()
            .unwrap()
            .starts_with("battery low")
    );
    assert!(st.vessels[1].released.is_none());
    // once per crossing: still one event a while later
    tokio::time::sleep(Duration::from_millis(1500)).await;
    let n = events(http, id)
        .await
        .iter()
        .filter(|e| e["kind"] == "battery_low")
        .count();
    assert_eq!(n, 1);
    app.stop().await;
}

/// The coverage as a GeoTIFF that GDAL reads as WGS 84 with the area's
/// corners where they are, and the covered cells as GeoJSON polygons.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn coverage_downloads_are_placed_by_gis_software() {
    let srv = server(K).await;
    let http = srv.app.http_addr;
    let (_sim, id) = running(&srv, 3, 40.0).await;
    let missions = srv.app.missions.clone();
    wait_for("some coverage", 20.0, || {
        missions
            .status(id)
            .is_some_and(|s| s.coverage.of_final > 0.1)
    })
    .await;
    let r = post(http, &format!("/api/v1/missions/{id}/abort"), &json!({})).await;
    assert_eq!(r.status, 200);
    let cells = get(http, &format!("/api/v1/missions/{id}/coverage.geojson")).await;
    assert_eq!(cells.status, 200);
    assert_eq!(cells.header("content-type"), Some("application/geo+json"));
    let fc = cells.json();
    let features = fc["features"].as_array().unwrap();
    assert!(!features.is_empty());
    for f in features {
        for c in f["geometry"]["coordinates"][0].as_array().unwrap() {
            let p = LatLon::new(c[1].as_f64().unwrap(), c[0].as_f64().unwrap());
            // every covered cell is inside the 40 m square (its grid's margin aside)
            assert!(metres(LatLon::new(22.5, 113.9), p) < 40.0, "{c}");
        }
    }
    after_the_end(http, id).await;
    let rle = get(http, &format!("/api/v1/missions/{id}/coverage"))
        .await
        .json();
    let tif = get(http, &format!("/api/v1/missions/{id}/coverage.tif")).await;
    assert_eq!(tif.status, 200);
    assert_eq!(tif.header("content-type"), Some("image/tiff"));
    let path = srv.dir.path().join("coverage.tif");
    std::fs::write(&path, &tif.body).unwrap();
    let Some(info) = gdalinfo(&path) else {
        srv.app.stop().await;
        return;
    };
    let size = &info["size"];
    assert_eq!(size[0], rle["nx"], "{info}");
    assert_eq!(size[1], rle["ny"], "{info}");
    let wkt = info["coordinateSystem"]["wkt"].as_str().unwrap_or_default();
    assert!(wkt.contains("WGS 84") && wkt.contains("4326"), "{wkt}");
    assert_eq!(info["bands"].as_array().unwrap().len(), 4);
    // the corners as GDAL computes them, against the grid's own
    let frame = usv_gcs::geo::LocalFrame::new(LatLon::new(22.5, 113.9));
    let (x0, y0) = (rle["x0_m"].as_f64().unwrap(), rle["y0_m"].as_f64().unwrap());
    let cell = rle["cell_m"].as_f64().unwrap();
    let (nx, ny) = (rle["nx"].as_f64().unwrap(), rle["ny"].as_f64().unwrap());
    for (name, x, y) in [
        ("upperLeft", x0, y0 + ny * cell),
        ("lowerRight", x0 + nx * cell, y0),
    ] {
        let c = &info["cornerCoordinates"][name];
        let gdal = LatLon::new(c[1].as_f64().unwrap(), c[0].as_f64().unwrap());
        let ours = frame.to_global(x, y);
        assert!(metres(ours, gdal) < 0.05, "{name}: {c} vs {ours:?}");
    }
    srv.app.stop().await;
}

/// `gdalinfo -json` of a file, or None when GDAL is not installed (and the
/// test run does not require it: `tests/run` installs gdal-bin).
fn gdalinfo(path: &std::path::Path) -> Option<Value> {
    match std::process::Command::new("gdalinfo")
        .arg("-json")
        .arg(path)
        .output()
    {
        Ok(o) => {
            assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
            Some(serde_json::from_slice(&o.stdout).unwrap())
        }
        Err(e) => {
            assert!(
                std::env::var_os("USV_GCS_REQUIRE_PEERS").is_none(),
                "gdalinfo: {e} (tests/run installs gdal-bin)"
            );
            eprintln!("skipped: gdalinfo not installed");
            None
        }
    }
}

/// An MBTiles file (made here, as the README's recipe makes one) is the
/// map's background: `/api/v1/console` names it, `/tiles/{z}/{x}/{y}` serves
/// its tiles north-up (MBTiles rows count from the south), and what it
/// lacks or cannot be is a 404.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_mbtiles_file_is_the_maps_background() {
    use sqlx::Connection;
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("lake.mbtiles");
    let opts = sqlx::sqlite::SqliteConnectOptions::new()
        .filename(&file)
        .create_if_missing(true);
    let mut db = sqlx::SqliteConnection::connect_with(&opts).await.unwrap();
    for q in [
        "CREATE TABLE metadata (name TEXT, value TEXT)",
        "CREATE TABLE tiles (zoom_level INTEGER, tile_column INTEGER, tile_row INTEGER, tile_data BLOB)",
        "INSERT INTO metadata VALUES ('format', 'png'), ('minzoom', '1'), ('maxzoom', '3'), ('bounds', '113.8,22.4,114.0,22.6'), ('attribution', '© test')",
    ] {
        sqlx::query(q).execute(&mut db).await.unwrap();
    }
    // z 1, the north-west tile: x 0, y 0 — row 1 counted from the south
    sqlx::query("INSERT INTO tiles VALUES (1, 0, 1, ?)")
        .bind(&b"\x89PNG north-west"[..])
        .execute(&mut db)
        .await
        .unwrap();
    db.close().await.unwrap();
    let mut cfg = config(dir.path().join("t.db"), "127.0.0.1:0".parse().unwrap(), K);
    cfg.tiles = Some(
        usv_gcs::api::tiles::TileSource::parse(file.to_str().unwrap(), String::new()).unwrap(),
    );
    let app = App::start(cfg).await.unwrap();
    let http = app.http_addr;
    let info = get(http, "/api/v1/console").await.json();
    assert_eq!(info["battery_low_pct"], 25.0);
    let map = &info["map"];
    assert_eq!(map["tiles"], "/tiles/{z}/{x}/{y}", "{map}");
    assert_eq!(map["attribution"], "© test");
    assert_eq!(map["min_zoom"], 1);
    assert_eq!(map["max_zoom"], 3);
    assert_eq!(map["bounds"], json!([113.8, 22.4, 114.0, 22.6]));
    // the tile route carries no token, as an <img> cannot
    let t = request_as(http, "GET", "/tiles/1/0/0.png", None, None).await;
    assert_eq!(t.status, 200);
    assert_eq!(t.header("content-type"), Some("image/png"));
    assert_eq!(t.body, b"\x89PNG north-west");
    // a tile the file lacks is empty; what is no tile is not found
    let r = request_as(http, "GET", "/tiles/1/0/1", None, None).await;
    assert_eq!(r.status, 204);
    for missing in [
        "/tiles/1/2/0",
        "/tiles/30/0/0",
        "/tiles/99999999999/0/0",
        "/tiles/a/b/c",
        "/tiles/-1/0/0",
    ] {
        let r = request_as(http, "GET", missing, None, None).await;
        assert_eq!(r.status, 404, "{missing}");
    }
    app.stop().await;
    // a missing file or a database without tiles is refused at the start
    let mut cfg = config(dir.path().join("t2.db"), "127.0.0.1:0".parse().unwrap(), K);
    cfg.tiles = Some(
        usv_gcs::api::tiles::TileSource::parse("/nonexistent/x.mbtiles", String::new()).unwrap(),
    );
    assert!(App::start(cfg).await.is_err());
}

/// Before a start: the draft rehearsed from where the boats are (the
/// planner headless, a few runs, the lawnmower beside it); a draft whose
/// area is far from the boats is refused naming them, as its start would
/// be; a running mission is not rehearsed.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_draft_is_rehearsed_from_where_its_boats_are() {
    let srv = server(K).await;
    let http = srv.app.http_addr;
    let _sim = boats(&srv.app, 3, K).await;
    ready(&srv.app, 3).await;
    let id = create_mission(http, &growing_spec("rehearsed")).await;
    let r = post(http, &format!("/api/v1/missions/{id}/estimate"), &json!({})).await;
    assert_eq!(r.status, 200, "{}", String::from_utf8_lossy(&r.body));
    let e = r.json();
    assert_eq!(e["boats"], json!([1, 2, 3]), "{e}");
    let plan = &e["plan"];
    assert_eq!(plan["completed"], 3, "{plan}");
    let t99 = plan["t99_s"]["median"].as_f64().unwrap();
    assert!(t99 > 20.0 && t99 < 600.0, "{t99}");
    assert!(plan["t99_s"]["min"].as_f64().unwrap() <= t99);
    assert_eq!(plan["path_m"].as_array().unwrap().len(), 3);
    let curve = plan["curve"].as_array().unwrap();
    // a sample each whole second up to the median run's end
    assert!(curve.len() as f64 >= t99.floor(), "{plan}");
    assert!(curve.last().unwrap().as_f64().unwrap() >= 95.0, "{plan}");
    assert_eq!(e["lawnmower"]["method"], "lawnmower", "{e}");
    assert!(e["lawnmower"]["t99_s"]["median"].as_f64().is_some());
    // nothing was started or stored by it
    let m = get(http, &format!("/api/v1/missions/{id}")).await.json();
    assert_eq!(m["state"], "draft");
    // an area 40 km from the boats: refused, naming every boat
    let mut far = growing_spec("far away");
    far["origin"] = json!({"lat": 22.86, "lon": 113.9});
    let far_id = create_mission(http, &far).await;
    let r = post(
        http,
        &format!("/api/v1/missions/{far_id}/estimate"),
        &json!({}),
    )
    .await;
    assert_eq!(r.status, 409);
    let msg = r.error_message();
    assert!(
        msg.contains("vessel 1 is 3") && msg.contains("vessel 3"),
        "{msg}"
    );
    start_mission(http, id).await;
    let r = post(http, &format!("/api/v1/missions/{id}/estimate"), &json!({})).await;
    assert_eq!(r.status, 409);
    srv.app.stop().await;
}

/// An ended mission stays viewable (its replay: area, cells in cover order
/// with their times, every boat's track), can be archived out of the list
/// and back, and deleted with all it recorded.
async fn after_the_end(http: SocketAddr, id: i64) {
    let r = get(http, &format!("/api/v1/missions/{id}/replay")).await;
    assert_eq!(r.status, 200, "{}", String::from_utf8_lossy(&r.body));
    let rp = r.json();
    assert_eq!(rp["meta"]["id"], id);
    assert_eq!(rp["state"], "aborted");
    let times: Vec<f64> = rp["times"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t.as_f64().unwrap())
        .collect();
    assert!(!times.is_empty());
    assert!(
        times.windows(2).all(|w| w[0] <= w[1]),
        "cells in the order they were covered"
    );
    assert_eq!(rp["cells"].as_array().unwrap().len(), times.len());
    let tracks = rp["tracks"].as_array().unwrap();
    assert_eq!(tracks.len(), 3, "{tracks:?}");
    for t in tracks {
        assert!(t["t"].as_array().unwrap().len() >= 2, "{t}");
        assert_eq!(
            t["t"].as_array().unwrap().len(),
            t["lat"].as_array().unwrap().len()
        );
    }
    let listed = |v: &Value| v.as_array().unwrap().iter().any(|m| m["id"] == id);
    let r = post(http, &format!("/api/v1/missions/{id}/archive"), &json!({})).await;
    assert_eq!(r.status, 200, "{}", String::from_utf8_lossy(&r.body));
    assert!(r.json()["archived_ms"].is_i64());
    assert!(!listed(&get(http, "/api/v1/missions").await.json()));
    assert!(listed(
        &get(http, "/api/v1/missions?archived=true").await.json()
    ));
    let r = post(
        http,
        &format!("/api/v1/missions/{id}/unarchive"),
        &json!({}),
    )
    .await;
    assert_eq!(r.status, 200);
    assert!(listed(&get(http, "/api/v1/missions").await.json()));
}

/// Deleting: a running mission refuses; an ended one goes with its
/// events; a draft can be deleted as before.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_ended_mission_is_deleted_with_what_it_recorded_a_running_one_is_not() {
    let srv = server(K).await;
    let http = srv.app.http_addr;
    let (_sim, id) = running(&srv, 2, 40.0).await;
    let r = request(http, "DELETE", &format!("/api/v1/missions/{id}"), None).await;
    assert_eq!(r.status, 409, "{}", String::from_utf8_lossy(&r.body));
    let r = post(http, &format!("/api/v1/missions/{id}/archive"), &json!({})).await;
    assert_eq!(r.status, 409, "a running mission is not archived");
    let r = post(http, &format!("/api/v1/missions/{id}/abort"), &json!({})).await;
    assert_eq!(r.status, 200);
    assert!(!events(http, id).await.is_empty());
    let r = request(http, "DELETE", &format!("/api/v1/missions/{id}"), None).await;
    assert_eq!(r.status, 204, "{}", String::from_utf8_lossy(&r.body));
    assert_eq!(
        get(http, &format!("/api/v1/missions/{id}")).await.status,
        404
    );
    assert_eq!(
        get(http, &format!("/api/v1/missions/{id}/events"))
            .await
            .status,
        404
    );
    srv.app.stop().await;
    // nothing of it is left in the file
    let db = sqlx::SqlitePool::connect(&format!(
        "sqlite://{}",
        srv.dir.path().join("test.db").display()
    ))
    .await
    .unwrap();
    for table in ["events", "runs"] {
        let q = format!("SELECT COUNT(*) FROM {table} WHERE mission_id = ?");
        let rows: i64 = sqlx::query_scalar(&q)
            .bind(id)
            .fetch_one(&db)
            .await
            .unwrap();
        assert_eq!(rows, 0, "{table}");
    }
}

/// A boat taken out by a go-to stays out across a server restart: the
/// restart does not LOITER it, and the resume does not take it back; the
/// others are engaged again.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_boat_taken_out_stays_out_across_a_restart() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("restart.db");
    let app = App::start(config(db.clone(), "127.0.0.1:0".parse().unwrap(), K))
        .await
        .unwrap();
    let mav = app.mavlink_addr.unwrap();
    let sim = boats(&app, 3, K).await;
    ready(&app, 3).await;
    let id = create_mission(app.http_addr, &square(60.0)).await;
    start_mission(app.http_addr, id).await;
    let b2 = sim.boat(2).unwrap().clone();
    let there = usv_gcs::geo::LocalFrame::new(b2.position()).to_global(-20.0, 0.0);
    let r = post(
        app.http_addr,
        "/api/v1/vessels/2/goto",
        &json!({"lat": there.lat, "lon": there.lon}),
    )
    .await;
    assert_eq!(r.status, 200);
    app.store.flush().await.unwrap();
    app.crash().await;
    let app = restart(&db, mav, K).await;
    wait_for("the mission's boats LOITER after the restart", 20.0, || {
        [1, 3]
            .iter()
            .all(|&i| sim.boat(i).unwrap().mode() == rover::LOITER)
    })
    .await;
    assert_eq!(b2.mode(), rover::GUIDED, "the go-to boat is left alone");
    let r = post(
        app.http_addr,
        &format!("/api/v1/missions/{id}/resume"),
        &json!({}),
    )
    .await;
    assert_eq!(r.status, 200, "{}", String::from_utf8_lossy(&r.body));
    let st = app.missions.status(id).unwrap();
    assert_eq!(st.vessels[1].released.as_deref(), Some("operator: go-to"));
    assert!(st.vessels[0].released.is_none() && st.vessels[2].released.is_none());
    let before = b2.with(|b| b.setpoints_received);
    let b1 = sim.boat(1).unwrap().clone();
    let other = b1.with(|b| b.setpoints_received);
    wait_for("boat 1 driven again", 10.0, || {
        b1.with(|b| b.setpoints_received) > other + 5
    })
    .await;
    assert_eq!(b2.with(|b| b.setpoints_received), before);
    app.stop().await;
}
