//! Issue 32 §2, in a process of its own: it measures the process's peak
//! memory, which no other test may share.

mod common;

use common::*;

const K: f64 = 10.0;

/// §2: a Feature of 500 KB of properties and 150 000 empty MultiPolygon
/// parts (962 KB) asked for some 75 GB, a copy of the properties a part,
/// and the server aborted ("memory allocation … failed", exit 134); the
/// GeometryCollection of 13 000 empty polygons the same. An empty Polygon
/// was a 500 quoting the panic ("index out of bounds"). Each is now a 422
/// that names what was found, the peak memory stays small, and nothing is
/// stored.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bomb_uploads_are_refused_in_bounded_memory_and_never_quote_a_panic() {
    let srv = server(K).await;
    let http = srv.app.http_addr;
    let before = proc_mib("VmHWM");
    let junk = "x".repeat(500_000);
    let mut parts = String::from("[]");
    for _ in 1..150_000 {
        parts.push_str(",[]");
    }
    let multi = format!(
        r#"{{"type":"Feature","properties":{{"junk":"{junk}"}},"geometry":{{"type":"MultiPolygon","coordinates":[{parts}]}}}}"#
    );
    let member = r#"{"type":"Polygon","coordinates":[[]]}"#;
    let members = vec![member; 13_000].join(",");
    let collection = format!(
        r#"{{"type":"Feature","properties":{{"junk":"{junk}"}},"geometry":{{"type":"GeometryCollection","geometries":[{members}]}}}}"#
    );
    let empty = r#"{"type":"Polygon","coordinates":[]}"#.to_string();
    for (what, body, says) in [
        (
            "150 000 empty parts",
            &multi,
            "empty MultiPolygon part ×150000",
        ),
        (
            "13 000 polygons",
            &collection,
            "13000 polygons in the upload",
        ),
        ("an empty Polygon", &empty, "empty Polygon"),
    ] {
        assert!(
            body.len() < usv_gcs::api::MAX_BODY,
            "{what}: {} B",
            body.len()
        );
        let r = request(http, "POST", "/api/v1/missions", Some(body.as_bytes())).await;
        let text = String::from_utf8_lossy(&r.body);
        assert_eq!(r.status, 422, "{what}: {text}");
        assert!(text.contains(says), "{what}: {text}");
        assert!(text.len() < 2_000, "{what}: a {} B answer", text.len());
        for leak in ["panick", "index out of bounds", ".rs:"] {
            assert!(!text.contains(leak), "{what}: {text}");
        }
    }
    let peak = proc_mib("VmHWM");
    println!("peak RSS {before:.0} MiB before the bombs, {peak:.0} MiB after");
    assert!(
        peak < before + 300.0,
        "peak RSS {before:.0} → {peak:.0} MiB"
    );
    assert_eq!(missions_count(http).await, 0);
    srv.app.stop().await;
}

async fn missions_count(http: std::net::SocketAddr) -> usize {
    let r = request(http, "GET", "/api/v1/missions", None).await;
    assert_eq!(r.status, 200);
    r.json().as_array().unwrap().len()
}
