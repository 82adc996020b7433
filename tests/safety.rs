//! Boats always safe, against the real server and link: STOP ALL under
//! the worst the issue measured — a pymavlink boat that loops the fence
//! transfer (and floods STATUSTEXT) while its mission's end waits on it,
//! and two estimates of a buoy field at once — answers within 2 s with
//! every boat holding; and the fence looper's obligation is kept.

mod common;

use std::path::PathBuf;
use std::process::Stdio;
use std::time::{Duration, Instant};

use common::*;
use serde_json::{Value, json};
use tokio::process::Command;
use usv_gcs::link::rover;

/// A polygon of water at the test origin with `n` buoys to keep clear of
/// (keep-out circles), the fence on.
fn buoy_field(n: usize) -> Value {
    let (lat, lon): (f64, f64) = (22.5, 113.9);
    let d = 25.0 / 111_320.0;
    let dl = 25.0 / (111_320.0 * lat.to_radians().cos());
    let ring = vec![
        [lon - dl, lat - d],
        [lon + dl, lat - d],
        [lon + dl, lat + d],
        [lon - dl, lat + d],
    ];
    let side = (n as f64).sqrt().ceil() as usize;
    let buoys: Vec<Value> = (0..n)
        .map(|i| {
            let (r, c) = ((i / side) as f64, (i % side) as f64);
            let f = |k: f64| -0.8 + 1.6 * (k + 0.5) / side as f64;
            json!({"type": "circle", "center": [lon + f(c) * dl, lat + f(r) * d + 5.0 / 111_320.0], "radius_m": 0.2})
        })
        .collect();
    json!({"name": "buoys", "origin": {"lat": lat, "lon": lon}, "fence": true,
        "area": {"type": "polygon", "coordinates": ring, "keep_out": buoys}})
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn stop_all_answers_at_once_under_a_fence_looper_two_estimates_and_a_flood() {
    let Some(py) = python() else { return };
    let srv = server(1.0).await;
    let http = srv.app.http_addr;
    let port = srv.app.mavlink_addr.unwrap().port();
    let _boats = boats(&srv.app, 3, 1.0).await;
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/peers/fence_looper.py");
    let _looper = Command::new(&py)
        .arg(&script)
        .args([&port.to_string(), "9", "22.5", "113.9", "200", "240"])
        .stdout(Stdio::null())
        .stderr(Stdio::inherit())
        .kill_on_drop(true)
        .spawn()
        .expect("the looper");
    ready(&srv.app, 4).await;
    // a mission over the three built-in boats and the looper: it takes our
    // fence, then loops the transfer that would put its own back
    let id = create_mission(
        http,
        &json!({"name": "with a looper", "origin": {"lat": 22.5, "lon": 113.9}, "fence": true,
            "fleet": [1, 2, 3, 9],
            "area": {"type": "rectangle", "initial": 80, "final": 80, "growth": 0}}),
    )
    .await;
    start_mission(http, id).await;
    let buoys = create_mission(http, &buoy_field(100)).await;
    tokio::time::sleep(Duration::from_secs(2)).await;
    let r = post(http, &format!("/api/v1/missions/{id}/abort"), &json!({})).await;
    assert_eq!(r.status, 200, "{}", String::from_utf8_lossy(&r.body));
    // two estimates of the buoy field at once, on the heavy pool
    let est =
        |h| async move { post(h, &format!("/api/v1/missions/{buoys}/estimate"), &json!({})).await };
    let e1 = tokio::spawn(est(http));
    let e2 = tokio::spawn(est(http));
    tokio::time::sleep(Duration::from_millis(500)).await;
    let t0 = Instant::now();
    let r = post(http, "/api/v1/fleet/stop", &json!({})).await;
    let took = t0.elapsed().as_secs_f64();
    println!(
        "STOP ALL answered in {:.0} ms: {}",
        took * 1000.0,
        String::from_utf8_lossy(&r.body)
    );
    assert_eq!(r.status, 200);
    assert!(took < 2.0, "STOP ALL took {took:.2} s");
    let done = r.json()["done"].clone();
    assert_eq!(done, json!([1, 2, 3, 9]), "{}", r.json());
    let link = srv.app.link.clone();
    for s in [1, 2, 3, 9] {
        assert_eq!(
            link.vehicle(s).unwrap().mode,
            rover::HOLD,
            "vessel {s} holds"
        );
    }
    // the run's end gives up on the looper at its deadline; the boat's own
    // fence stays owed, on its row and at /obligations
    wait_for("the run to end", 60.0, || !srv.app.missions.is_active(id)).await;
    let owed = get(http, "/api/v1/obligations").await.json();
    let owed = owed.as_array().unwrap();
    assert!(
        owed.iter().any(|o| o["sysid"] == 9 && o["kind"] == "fence"),
        "{owed:?}"
    );
    let r = request(http, "DELETE", &format!("/api/v1/missions/{id}"), None).await;
    assert_eq!(r.status, 409, "{}", String::from_utf8_lossy(&r.body));
    assert!(
        r.error_message()
            .contains("vessel 9 is owed its own geofence"),
        "{}",
        r.error_message()
    );
    let _ = e1.await;
    let _ = e2.await;
}
