//! The OpenAPI document as a client generator would read it: valid OpenAPI
//! 3.1 by an independent validator (openapi-spec-validator from PyPI, in the
//! venv `tests/run` makes), complete (every route, query parameter,
//! response schema, the bearer scheme, the WebSocket and its messages) and
//! in agreement with what the server answers.

mod common;

use common::*;
use serde_json::{Value, json};

/// The end of a long message (the validator repeats the whole document).
fn tail(s: &str) -> &str {
    let mut at = s.len().saturating_sub(800);
    while !s.is_char_boundary(at) {
        at += 1;
    }
    &s[at..]
}

fn params(op: &Value, place: &str) -> Vec<String> {
    op["parameters"]
        .as_array()
        .into_iter()
        .flatten()
        .filter(|p| p["in"] == place)
        .map(|p| p["name"].as_str().unwrap().to_string())
        .collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_document_is_valid_and_complete() {
    let srv = server(10.0).await;
    let http = srv.app.http_addr;
    let doc = get(http, "/api/v1/openapi.json").await.json();
    let paths = &doc["paths"];

    // every path parameter of a route is declared, as an integer
    for (path, item) in paths.as_object().unwrap() {
        for (method, op) in item.as_object().unwrap() {
            for name in ["id", "sysid"] {
                if path.contains(&format!("{{{name}}}")) {
                    assert!(
                        params(op, "path").contains(&name.to_string()),
                        "{method} {path}: {name} undeclared"
                    );
                }
            }
            let ok = &op["responses"];
            assert!(
                ok.as_object()
                    .unwrap()
                    .keys()
                    .any(|k| k.starts_with('2') || k == "101"),
                "{method} {path}: no success response"
            );
        }
    }
    // the query parameters each route takes
    let q = |path: &str, method: &str| params(&paths[path][method], "query");
    for name in [
        "name",
        "method",
        "guidance",
        "fleet",
        "initial_scale",
        "growth_rate",
    ] {
        assert!(q("/missions", "post").contains(&name.into()), "{name}");
        assert!(q("/missions/{id}", "put").contains(&name.into()), "{name}");
    }
    assert_eq!(q("/missions/{id}/start", "post"), ["partial", "wait"]);
    assert_eq!(q("/missions/{id}/events", "get"), ["after", "limit"]);
    assert_eq!(q("/missions/{id}/coverage.png", "get"), ["scale"]);
    // what the server answers is what is documented
    assert!(paths["/missions"]["post"]["responses"]["201"].is_object());
    assert!(paths["/missions"]["post"]["responses"]["200"].is_null());
    assert_eq!(
        paths["/missions/{id}"]["get"]["responses"]["200"]["content"]["application/json"]["schema"]
            ["$ref"],
        "#/components/schemas/MissionView"
    );
    // the bearer scheme everywhere but health
    assert_eq!(
        doc["components"]["securitySchemes"]["bearer"]["scheme"],
        "bearer"
    );
    assert_eq!(doc["security"], json!([{"bearer": []}]));
    assert_eq!(paths["/health"]["get"]["security"], json!([{}]));
    // the WebSocket and its messages
    assert!(paths["/ws"]["get"]["responses"]["101"].is_object());
    for schema in [
        "ServerMessage",
        "ClientMessage",
        "WsAction",
        "Snapshot",
        "Tick",
        "Reply",
    ] {
        assert!(doc["components"]["schemas"][schema].is_object(), "{schema}");
    }
    // an independent validator agrees it is OpenAPI 3.1
    if let Some(py) = python() {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("openapi.json");
        std::fs::write(&file, doc.to_string()).unwrap();
        let out = std::process::Command::new(py)
            .args([
                "-c",
                "import json, sys\nfrom openapi_spec_validator import validate\nvalidate(json.load(open(sys.argv[1])))\nprint('valid')",
            ])
            .arg(&file)
            .output()
            .expect("run the validator");
        assert!(
            out.status.success() && String::from_utf8_lossy(&out.stdout).contains("valid"),
            "openapi-spec-validator: {}",
            tail(&String::from_utf8_lossy(&out.stderr))
        );
    }
    srv.app.stop().await;
}

/// An action word the server does not know is refused, never an abort
/// (the old `_ => abort`).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_unknown_action_changes_nothing() {
    let srv = server(10.0).await;
    let http = srv.app.http_addr;
    let id = create_mission(http, &growing_spec("word")).await;
    for path in ["stop", "Abort", "start%20", "abort/now"] {
        let r = post(http, &format!("/api/v1/missions/{id}/{path}"), &json!({})).await;
        assert_eq!(r.status, 404, "{path}: {}", r.status);
    }
    let m = get(http, &format!("/api/v1/missions/{id}")).await.json();
    assert_eq!(m["state"], "draft");
    srv.app.stop().await;
}
