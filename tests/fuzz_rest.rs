//! A bounded fuzz run over every REST route that takes a body (mode, goto,
//! mission upload, draft replacement): random bytes, random JSON, and valid
//! bodies mutated (a value replaced, a key dropped or added, cut short, a
//! byte flipped), with random upload query strings. Each request must get
//! an answer in time, never a 5xx, and a refused one (4xx) must come as a
//! JSON error and leave the missions and runs tables as they were. The run
//! is seeded (`USV_GCS_FUZZ_SEED`) and sized (`USV_GCS_FUZZ_CASES` per route)
//! so a finding can be replayed.

mod common;

use std::time::Duration;

use common::*;
use rand_chacha::ChaCha8Rng;
use rand_chacha::rand_core::{RngCore, SeedableRng};
use serde_json::{Value, json};

struct Gen(ChaCha8Rng);

impl Gen {
    fn below(&mut self, n: u64) -> u64 {
        self.0.next_u64() % n.max(1)
    }

    fn chance(&mut self, pct: u64) -> bool {
        self.below(100) < pct
    }

    fn string(&mut self) -> String {
        const PIECES: &[&str] = &[
            "",
            "GUIDED",
            "HOLD",
            "rectangle",
            "polygon",
            "Feature",
            "FeatureCollection",
            "Polygon",
            "paper",
            "shared",
            "lawnmower",
            "\u{0}",
            "é",
            "😀",
            "\"",
            "\\",
            "NaN",
            "1e309",
            "-0",
            "null",
            "{",
            "[",
            "Mission",
            "lat",
            "lon",
        ];
        let n = self.below(4);
        (0..n)
            .map(|_| PIECES[self.below(PIECES.len() as u64) as usize])
            .collect()
    }

    fn number(&mut self) -> Value {
        match self.below(8) {
            0 => json!(0),
            1 => json!(-1),
            2 => json!(u64::MAX),
            3 => json!(i64::MIN),
            4 => json!(1e300),
            5 => json!(-1e-300),
            6 => json!(self.below(1000) as f64 / 7.0 - 50.0),
            _ => json!(self.below(256)),
        }
    }

    fn value(&mut self, depth: u32) -> Value {
        let k = if depth == 0 {
            self.below(4)
        } else {
            self.below(6)
        };
        match k {
            0 => Value::Null,
            1 => json!(self.chance(50)),
            2 => self.number(),
            3 => json!(self.string()),
            4 => Value::Array((0..self.below(5)).map(|_| self.value(depth - 1)).collect()),
            _ => {
                let mut m = serde_json::Map::new();
                for _ in 0..self.below(5) {
                    m.insert(self.string(), self.value(depth - 1));
                }
                Value::Object(m)
            }
        }
    }

    /// Replaces, drops or adds one thing somewhere in `v`.
    fn mutate(&mut self, v: &mut Value) {
        match v {
            Value::Object(m) if !m.is_empty() && self.chance(70) => {
                let keys: Vec<String> = m.keys().cloned().collect();
                let key = keys[self.below(keys.len() as u64) as usize].clone();
                match self.below(4) {
                    0 => {
                        m.remove(&key);
                    }
                    1 => {
                        let s = self.string();
                        let x = self.value(2);
                        m.insert(s, x);
                    }
                    _ => {
                        if let Some(inner) = m.get_mut(&key) {
                            self.mutate(inner);
                        }
                    }
                }
            }
            Value::Array(a) if !a.is_empty() && self.chance(70) => {
                let i = self.below(a.len() as u64) as usize;
                if self.chance(20) {
                    a.remove(i);
                } else {
                    self.mutate(&mut a[i]);
                }
            }
            _ => *v = self.value(2),
        }
    }

    fn bytes(&mut self) -> Vec<u8> {
        (0..self.below(600))
            .map(|_| self.0.next_u64() as u8)
            .collect()
    }

    /// One body for a route whose valid bodies look like `samples`.
    fn body(&mut self, samples: &[Value]) -> Vec<u8> {
        let base = samples[self.below(samples.len() as u64) as usize].clone();
        match self.below(10) {
            0 => self.bytes(),
            1 => self.value(4).to_string().into_bytes(),
            2 => {
                let mut b = base.to_string().into_bytes();
                let cut = self.below(b.len() as u64) as usize;
                b.truncate(cut);
                b
            }
            3 => {
                let mut b = base.to_string().into_bytes();
                let i = self.below(b.len() as u64) as usize;
                b[i] ^= 1 << self.below(8);
                b
            }
            _ => {
                let mut v = base;
                for _ in 0..1 + self.below(3) {
                    self.mutate(&mut v);
                }
                v.to_string().into_bytes()
            }
        }
    }

    fn query(&mut self) -> String {
        const KEYS: &[&str] = &[
            "name",
            "method",
            "guidance",
            "fleet",
            "initial_scale",
            "growth_rate",
            "colour",
        ];
        if self.chance(60) {
            return String::new();
        }
        let mut q = Vec::new();
        for _ in 0..1 + self.below(3) {
            let k = KEYS[self.below(KEYS.len() as u64) as usize];
            let v = match self.below(4) {
                0 => self.number().to_string(),
                1 => "1,2,x".to_string(),
                2 => "%ZZ%00".to_string(),
                _ => self.string().bytes().map(|b| format!("%{b:02X}")).collect(),
            };
            q.push(format!("{k}={v}"));
        }
        format!("?{}", q.join("&"))
    }
}

async fn table(srv: &Server, name: &str) -> i64 {
    srv.app
        .store
        .counts()
        .await
        .unwrap()
        .into_iter()
        .find(|(t, _)| t == name)
        .unwrap()
        .1
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn rest_bodies_never_crash_and_refusals_change_nothing() {
    let seed: u64 = std::env::var("USV_GCS_FUZZ_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(0x5eed);
    let cases: u64 = std::env::var("USV_GCS_FUZZ_CASES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(150);
    let srv = server(5.0).await;
    let http = srv.app.http_addr;
    let _sim = boats(&srv.app, 1, 5.0).await;
    let link = srv.app.link.clone();
    wait_for("the boat with a position", 20.0, || {
        link.vehicle(1).is_some_and(|v| v.position.is_some())
    })
    .await;
    let spec = json!({"name": "fuzz", "origin": {"lat": 22.5, "lon": 113.9},
        "area": {"type": "rectangle", "initial": 30, "final": 50, "growth": 1.0},
        "method": "shared", "fleet": [1], "planner": {"d_s": 5.0}});
    let geojson = square_feature(22.5, 113.9, 40.0, json!({"name": "sq", "growth": 0.5}));
    let plan = json!({"fileType": "Plan", "version": 1, "groundStation": "QGroundControl",
        "mission": {"items": [], "plannedHomePosition": [22.5, 113.9, 0]},
        "geoFence": {"polygons": [{"inclusion": true, "polygon": [[22.5, 113.9], [22.5003, 113.9], [22.5003, 113.9003], [22.5, 113.9003]]}]},
        "rallyPoints": {"points": []}});
    let draft = post(http, "/api/v1/missions", &spec).await;
    assert_eq!(
        draft.status,
        201,
        "{}",
        String::from_utf8_lossy(&draft.body)
    );
    let draft_id = draft.json()["id"].as_i64().unwrap();
    let uploads = vec![spec, geojson, plan];
    let routes: Vec<(&str, String, Vec<Value>, bool)> = vec![
        (
            "POST",
            "/api/v1/vessels/1/mode".into(),
            vec![json!({"mode": "GUIDED"}), json!({"mode": 4})],
            false,
        ),
        (
            "POST",
            "/api/v1/vessels/1/goto".into(),
            vec![json!({"lat": 22.5001, "lon": 113.9001, "speed_mps": 1.0})],
            false,
        ),
        ("POST", "/api/v1/missions".into(), uploads.clone(), true),
        ("PUT", format!("/api/v1/missions/{draft_id}"), uploads, true),
    ];
    let mut g = Gen(ChaCha8Rng::seed_from_u64(seed));
    let mut created = 0;
    let missions0 = table(&srv, "missions").await;
    let mut statuses = std::collections::BTreeMap::new();
    for (method, path, samples, upload) in &routes {
        for case in 0..cases {
            let body = g.body(samples);
            let path = if *upload {
                format!("{path}{}", g.query())
            } else {
                path.clone()
            };
            let (m0, r0) = (table(&srv, "missions").await, table(&srv, "runs").await);
            let r = tokio::time::timeout(
                Duration::from_secs(20),
                request(http, method, &path, Some(&body)),
            )
            .await
            .unwrap_or_else(|_| {
                panic!(
                    "seed {seed} case {case}: {method} {path} hung on {:?}",
                    String::from_utf8_lossy(&body)
                )
            });
            let what = || {
                format!(
                    "seed {seed} case {case}: {method} {path} {:?}",
                    String::from_utf8_lossy(&body)
                )
            };
            *statuses.entry(r.status).or_insert(0) += 1;
            assert!(
                r.status < 500,
                "{} -> {}: {}",
                what(),
                r.status,
                String::from_utf8_lossy(&r.body)
            );
            if r.status >= 400 {
                let e = r.json();
                assert!(
                    e["error"]["code"].is_string() && e["error"]["message"].is_string(),
                    "{} -> {e}",
                    what()
                );
                assert_eq!(
                    (table(&srv, "missions").await, table(&srv, "runs").await),
                    (m0, r0),
                    "{}: a refused request changed the store",
                    what()
                );
            } else if r.status == 201 {
                created += 1;
            }
        }
    }
    assert_eq!(table(&srv, "missions").await, missions0 + created);
    assert_eq!(get(http, "/api/v1/health").await.status, 200);
    // the draft is still a valid mission whatever was accepted into it
    assert_eq!(
        get(http, &format!("/api/v1/missions/{draft_id}"))
            .await
            .status,
        200
    );
    eprintln!("statuses over {} requests: {statuses:?}", cases * 4);
}
