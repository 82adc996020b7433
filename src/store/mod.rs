//! SQLite storage (sqlx, runtime-checked queries, so a fresh checkout builds
//! without a database). It knows rows — ids, JSON text, blobs — not mission
//! types; `mission` converts.
//!
//! Operator actions (create, update, state changes) are written and
//! committed before the caller answers. High-rate writes (track points,
//! events, coverage snapshots) go through one writer task that batches them
//! into transactions; [`Store::flush`] waits until everything queued so far
//! is committed.

use std::path::Path;
use std::str::FromStr;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use serde::Serialize;
use sqlx::sqlite::{
    SqliteConnectOptions, SqliteJournalMode, SqlitePool, SqlitePoolOptions, SqliteSynchronous,
};
use sqlx::{Row, Sqlite, Transaction};
use thiserror::Error;
use tokio::sync::{mpsc, oneshot, watch};

#[derive(Debug, Error)]
pub enum StoreError {
    #[error("database: {0}")]
    Db(#[from] sqlx::Error),
    #[error("database migration: {0}")]
    Migrate(#[from] sqlx::migrate::MigrateError),
    #[error("database writer stopped")]
    WriterGone,
}

/// Milliseconds since the Unix epoch.
pub fn now_ms() -> i64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_millis() as i64)
        .unwrap_or(0)
}

#[derive(Clone, Debug, Serialize)]
pub struct MissionRow {
    pub id: i64,
    pub name: String,
    pub spec: String,
    pub state: String,
    pub error: Option<String>,
    pub created_ms: i64,
    pub updated_ms: i64,
}

#[derive(Clone, Debug, Serialize)]
pub struct RunRow {
    pub id: i64,
    pub mission_id: i64,
    pub started_ms: i64,
    pub ended_ms: Option<i64>,
    pub state: String,
    pub vessels: String,
    pub report: Option<String>,
}

#[derive(Clone, Debug)]
pub struct SnapshotRow {
    pub run_id: i64,
    pub created_ms: i64,
    pub mission_time: f64,
    pub covered: i64,
    pub active: i64,
    pub maps: Vec<u8>,
    pub state: String,
}

#[derive(Clone, Debug, Serialize)]
pub struct TrackRow {
    pub sysid: i64,
    pub mission_time: f64,
    pub time_ms: i64,
    pub lat: f64,
    pub lon: f64,
    pub heading_deg: Option<f64>,
    pub speed_mps: Option<f64>,
}

#[derive(Clone, Debug, Serialize)]
pub struct EventRow {
    pub id: i64,
    pub time_ms: i64,
    pub mission_id: Option<i64>,
    pub run_id: Option<i64>,
    pub mission_time: Option<f64>,
    pub sysid: Option<i64>,
    pub kind: String,
    pub detail: serde_json::Value,
}

#[derive(Clone, Debug, Serialize)]
pub struct VesselRow {
    pub sysid: i64,
    pub vehicle_type: i64,
    pub autopilot: i64,
    pub address: String,
    pub first_seen_ms: i64,
    pub last_seen_ms: i64,
}

/// A queued write.
#[derive(Debug)]
pub enum Write {
    Event {
        mission_id: Option<i64>,
        run_id: Option<i64>,
        mission_time: Option<f64>,
        sysid: Option<i64>,
        kind: String,
        detail: serde_json::Value,
    },
    Track {
        run_id: i64,
        sysid: i64,
        mission_time: f64,
        lat: f64,
        lon: f64,
        heading_deg: Option<f64>,
        speed_mps: Option<f64>,
    },
    Snapshot(SnapshotRow),
    VesselSeen {
        sysid: i64,
        vehicle_type: i64,
        autopilot: i64,
        address: String,
    },
    Flush(oneshot::Sender<()>),
}

/// The store's health as seen by its writer.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct StoreHealth {
    pub ok: bool,
    pub last_error: Option<String>,
}

#[derive(Clone)]
pub struct Store {
    pool: SqlitePool,
    tx: mpsc::UnboundedSender<Write>,
    health: watch::Receiver<StoreHealth>,
    fail: std::sync::Arc<std::sync::atomic::AtomicBool>,
}

/// How many snapshots to keep per run (older ones are pruned).
const KEEP_SNAPSHOTS: i64 = 3;

impl Store {
    /// Opens (creating if needed) the database file and applies migrations.
    pub async fn open(path: &Path) -> Result<Store, StoreError> {
        if let Some(dir) = path.parent()
            && !dir.as_os_str().is_empty()
        {
            let _ = std::fs::create_dir_all(dir);
        }
        let opts = SqliteConnectOptions::from_str("sqlite://")?
            .filename(path)
            .create_if_missing(true)
            .journal_mode(SqliteJournalMode::Wal)
            .synchronous(SqliteSynchronous::Normal)
            .foreign_keys(true)
            .busy_timeout(Duration::from_secs(5));
        let pool = SqlitePoolOptions::new()
            .max_connections(4)
            .connect_with(opts)
            .await?;
        sqlx::migrate!("./migrations").run(&pool).await?;
        let (tx, rx) = mpsc::unbounded_channel();
        let (htx, hrx) = watch::channel(StoreHealth {
            ok: true,
            last_error: None,
        });
        let fail = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        tokio::spawn(writer(pool.clone(), rx, htx, fail.clone()));
        Ok(Store {
            pool,
            tx,
            health: hrx,
            fail,
        })
    }

    pub fn health(&self) -> StoreHealth {
        self.health.borrow().clone()
    }

    /// Fault rehearsal: while set, every batch the writer commits fails as
    /// on a full or read-only disk (queued rows are kept and retried).
    pub fn inject_write_failure(&self, on: bool) {
        self.fail.store(on, std::sync::atomic::Ordering::SeqCst);
    }

    /// Queues a write for the batching writer.
    pub fn queue(&self, w: Write) {
        let _ = self.tx.send(w);
    }

    /// Waits until everything queued before this call is committed.
    pub async fn flush(&self) -> Result<(), StoreError> {
        let (tx, rx) = oneshot::channel();
        self.tx
            .send(Write::Flush(tx))
            .map_err(|_| StoreError::WriterGone)?;
        rx.await.map_err(|_| StoreError::WriterGone)
    }

    pub async fn close(&self) {
        let _ = self.flush().await;
        self.pool.close().await;
    }

    // ------------------------------------------------------------ missions

    pub async fn insert_mission(&self, name: &str, spec: &str) -> Result<i64, StoreError> {
        let now = now_ms();
        let r = sqlx::query("INSERT INTO missions (name, spec, state, created_ms, updated_ms) VALUES (?, ?, 'draft', ?, ?)")
            .bind(name)
            .bind(spec)
            .bind(now)
            .bind(now)
            .execute(&self.pool)
            .await?;
        Ok(r.last_insert_rowid())
    }

    /// Replaces a draft's spec; false if the mission is not a draft (or absent).
    pub async fn update_draft(&self, id: i64, name: &str, spec: &str) -> Result<bool, StoreError> {
        let r = sqlx::query("UPDATE missions SET name = ?, spec = ?, updated_ms = ? WHERE id = ? AND state = 'draft'")
            .bind(name)
            .bind(spec)
            .bind(now_ms())
            .bind(id)
            .execute(&self.pool)
            .await?;
        Ok(r.rows_affected() == 1)
    }

    /// Deletes a draft; false if the mission is not a draft (or absent).
    pub async fn delete_draft(&self, id: i64) -> Result<bool, StoreError> {
        let r = sqlx::query("DELETE FROM missions WHERE id = ? AND state = 'draft'")
            .bind(id)
            .execute(&self.pool)
            .await?;
        Ok(r.rows_affected() == 1)
    }

    /// Moves a mission to `state` if it is in one of `from`; returns whether it did.
    pub async fn transition(
        &self,
        id: i64,
        from: &[&str],
        state: &str,
        error: Option<&str>,
    ) -> Result<bool, StoreError> {
        let placeholders = vec!["?"; from.len()].join(", ");
        let sql = format!(
            "UPDATE missions SET state = ?, error = ?, updated_ms = ? WHERE id = ? AND state IN ({placeholders})"
        );
        let mut q = sqlx::query(&sql)
            .bind(state)
            .bind(error)
            .bind(now_ms())
            .bind(id);
        for f in from {
            q = q.bind(*f);
        }
        Ok(q.execute(&self.pool).await?.rows_affected() == 1)
    }

    fn mission_row(r: &sqlx::sqlite::SqliteRow) -> MissionRow {
        MissionRow {
            id: r.get("id"),
            name: r.get("name"),
            spec: r.get("spec"),
            state: r.get("state"),
            error: r.get("error"),
            created_ms: r.get("created_ms"),
            updated_ms: r.get("updated_ms"),
        }
    }

    pub async fn mission(&self, id: i64) -> Result<Option<MissionRow>, StoreError> {
        let r = sqlx::query("SELECT * FROM missions WHERE id = ?")
            .bind(id)
            .fetch_optional(&self.pool)
            .await?;
        Ok(r.as_ref().map(Self::mission_row))
    }

    pub async fn missions(&self) -> Result<Vec<MissionRow>, StoreError> {
        let rows = sqlx::query("SELECT * FROM missions ORDER BY id")
            .fetch_all(&self.pool)
            .await?;
        Ok(rows.iter().map(Self::mission_row).collect())
    }

    pub async fn missions_in(&self, state: &str) -> Result<Vec<MissionRow>, StoreError> {
        let rows = sqlx::query("SELECT * FROM missions WHERE state = ? ORDER BY id")
            .bind(state)
            .fetch_all(&self.pool)
            .await?;
        Ok(rows.iter().map(Self::mission_row).collect())
    }

    // ---------------------------------------------------------------- runs

    pub async fn insert_run(&self, mission_id: i64, vessels: &str) -> Result<i64, StoreError> {
        let r = sqlx::query(
            "INSERT INTO runs (mission_id, started_ms, state, vessels) VALUES (?, ?, 'running', ?)",
        )
        .bind(mission_id)
        .bind(now_ms())
        .bind(vessels)
        .execute(&self.pool)
        .await?;
        Ok(r.last_insert_rowid())
    }

    pub async fn end_run(&self, run_id: i64, state: &str, report: &str) -> Result<(), StoreError> {
        sqlx::query("UPDATE runs SET ended_ms = ?, state = ?, report = ? WHERE id = ?")
            .bind(now_ms())
            .bind(state)
            .bind(report)
            .bind(run_id)
            .execute(&self.pool)
            .await?;
        Ok(())
    }

    pub async fn set_run_state(&self, run_id: i64, state: &str) -> Result<(), StoreError> {
        sqlx::query("UPDATE runs SET state = ? WHERE id = ?")
            .bind(state)
            .bind(run_id)
            .execute(&self.pool)
            .await?;
        Ok(())
    }

    pub async fn latest_run(&self, mission_id: i64) -> Result<Option<RunRow>, StoreError> {
        let r = sqlx::query("SELECT * FROM runs WHERE mission_id = ? ORDER BY id DESC LIMIT 1")
            .bind(mission_id)
            .fetch_optional(&self.pool)
            .await?;
        Ok(r.map(|r| RunRow {
            id: r.get("id"),
            mission_id: r.get("mission_id"),
            started_ms: r.get("started_ms"),
            ended_ms: r.get("ended_ms"),
            state: r.get("state"),
            vessels: r.get("vessels"),
            report: r.get("report"),
        }))
    }

    pub async fn latest_snapshot(&self, run_id: i64) -> Result<Option<SnapshotRow>, StoreError> {
        let r = sqlx::query(
            "SELECT * FROM snapshots WHERE run_id = ? ORDER BY mission_time DESC, id DESC LIMIT 1",
        )
        .bind(run_id)
        .fetch_optional(&self.pool)
        .await?;
        Ok(r.map(|r| SnapshotRow {
            run_id: r.get("run_id"),
            created_ms: r.get("created_ms"),
            mission_time: r.get("mission_time"),
            covered: r.get("covered"),
            active: r.get("active"),
            maps: r.get("maps"),
            state: r.get("state"),
        }))
    }

    pub async fn tracks(&self, run_id: i64) -> Result<Vec<TrackRow>, StoreError> {
        let rows =
            sqlx::query("SELECT * FROM track_points WHERE run_id = ? ORDER BY sysid, mission_time")
                .bind(run_id)
                .fetch_all(&self.pool)
                .await?;
        Ok(rows
            .iter()
            .map(|r| TrackRow {
                sysid: r.get("sysid"),
                mission_time: r.get("mission_time"),
                time_ms: r.get("time_ms"),
                lat: r.get("lat"),
                lon: r.get("lon"),
                heading_deg: r.get("heading_deg"),
                speed_mps: r.get("speed_mps"),
            })
            .collect())
    }

    pub async fn events(
        &self,
        mission_id: Option<i64>,
        after_id: i64,
        limit: i64,
    ) -> Result<Vec<EventRow>, StoreError> {
        let rows = match mission_id {
            Some(m) => {
                sqlx::query("SELECT * FROM events WHERE mission_id = ? AND id > ? ORDER BY id LIMIT ?")
                    .bind(m)
                    .bind(after_id)
                    .bind(limit)
                    .fetch_all(&self.pool)
                    .await?
            }
            None => {
                sqlx::query("SELECT * FROM (SELECT * FROM events WHERE id > ? ORDER BY id DESC LIMIT ?) ORDER BY id")
                    .bind(after_id)
                    .bind(limit)
                    .fetch_all(&self.pool)
                    .await?
            }
        };
        Ok(rows
            .iter()
            .map(|r| EventRow {
                id: r.get("id"),
                time_ms: r.get("time_ms"),
                mission_id: r.get("mission_id"),
                run_id: r.get("run_id"),
                mission_time: r.get("mission_time"),
                sysid: r.get("sysid"),
                kind: r.get("kind"),
                detail: serde_json::from_str(r.get::<&str, _>("detail"))
                    .unwrap_or(serde_json::Value::Null),
            })
            .collect())
    }

    pub async fn vessels_seen(&self) -> Result<Vec<VesselRow>, StoreError> {
        let rows = sqlx::query("SELECT * FROM vessels ORDER BY sysid")
            .fetch_all(&self.pool)
            .await?;
        Ok(rows
            .iter()
            .map(|r| VesselRow {
                sysid: r.get("sysid"),
                vehicle_type: r.get("vehicle_type"),
                autopilot: r.get("autopilot"),
                address: r.get("address"),
                first_seen_ms: r.get("first_seen_ms"),
                last_seen_ms: r.get("last_seen_ms"),
            })
            .collect())
    }

    /// Row counts per table (for tests and diagnostics).
    pub async fn counts(&self) -> Result<Vec<(String, i64)>, StoreError> {
        let mut out = Vec::new();
        for t in [
            "missions",
            "runs",
            "vessels",
            "snapshots",
            "track_points",
            "events",
        ] {
            let n: i64 = sqlx::query(&format!("SELECT COUNT(*) AS n FROM {t}"))
                .fetch_one(&self.pool)
                .await?
                .get("n");
            out.push((t.to_string(), n));
        }
        Ok(out)
    }
}

async fn apply(tx: &mut Transaction<'_, Sqlite>, w: &Write) -> Result<(), sqlx::Error> {
    match w {
        Write::Event {
            mission_id,
            run_id,
            mission_time,
            sysid,
            kind,
            detail,
        } => {
            sqlx::query("INSERT INTO events (time_ms, mission_id, run_id, mission_time, sysid, kind, detail) VALUES (?, ?, ?, ?, ?, ?, ?)")
                .bind(now_ms())
                .bind(mission_id)
                .bind(run_id)
                .bind(mission_time)
                .bind(sysid)
                .bind(kind)
                .bind(detail.to_string())
                .execute(&mut **tx)
                .await?;
        }
        Write::Track {
            run_id,
            sysid,
            mission_time,
            lat,
            lon,
            heading_deg,
            speed_mps,
        } => {
            sqlx::query("INSERT INTO track_points (run_id, sysid, mission_time, time_ms, lat, lon, heading_deg, speed_mps) VALUES (?, ?, ?, ?, ?, ?, ?, ?)")
                .bind(run_id)
                .bind(sysid)
                .bind(mission_time)
                .bind(now_ms())
                .bind(lat)
                .bind(lon)
                .bind(heading_deg)
                .bind(speed_mps)
                .execute(&mut **tx)
                .await?;
        }
        Write::Snapshot(s) => {
            sqlx::query("INSERT INTO snapshots (run_id, created_ms, mission_time, covered, active, maps, state) VALUES (?, ?, ?, ?, ?, ?, ?)")
                .bind(s.run_id)
                .bind(s.created_ms)
                .bind(s.mission_time)
                .bind(s.covered)
                .bind(s.active)
                .bind(&s.maps)
                .bind(&s.state)
                .execute(&mut **tx)
                .await?;
            sqlx::query("DELETE FROM snapshots WHERE run_id = ? AND id NOT IN (SELECT id FROM snapshots WHERE run_id = ? ORDER BY mission_time DESC, id DESC LIMIT ?)")
                .bind(s.run_id)
                .bind(s.run_id)
                .bind(KEEP_SNAPSHOTS)
                .execute(&mut **tx)
                .await?;
        }
        Write::VesselSeen {
            sysid,
            vehicle_type,
            autopilot,
            address,
        } => {
            let now = now_ms();
            sqlx::query(
                "INSERT INTO vessels (sysid, vehicle_type, autopilot, address, first_seen_ms, last_seen_ms) VALUES (?, ?, ?, ?, ?, ?)
                 ON CONFLICT(sysid) DO UPDATE SET vehicle_type = excluded.vehicle_type, autopilot = excluded.autopilot,
                 address = excluded.address, last_seen_ms = excluded.last_seen_ms",
            )
            .bind(sysid)
            .bind(vehicle_type)
            .bind(autopilot)
            .bind(address)
            .bind(now)
            .bind(now)
            .execute(&mut **tx)
            .await?;
        }
        Write::Flush(_) => {}
    }
    Ok(())
}

/// The one writer: batches whatever is queued into a transaction. A failed
/// batch is retried (the database may come back); while it fails the health
/// says so, and nothing queued is dropped unless the queue grows past a
/// bound (then the oldest high-rate rows go first and an error is kept).
async fn writer(
    pool: SqlitePool,
    mut rx: mpsc::UnboundedReceiver<Write>,
    health: watch::Sender<StoreHealth>,
    fail: std::sync::Arc<std::sync::atomic::AtomicBool>,
) {
    const BATCH: usize = 2000;
    const MAX_BACKLOG: usize = 200_000;
    let mut backlog: std::collections::VecDeque<Write> = std::collections::VecDeque::new();
    loop {
        if backlog.is_empty() {
            match rx.recv().await {
                Some(w) => backlog.push_back(w),
                None => return,
            }
        }
        while let Ok(w) = rx.try_recv() {
            backlog.push_back(w);
        }
        while backlog.len() > MAX_BACKLOG {
            backlog.pop_front();
        }
        let n = backlog.len().min(BATCH);
        let result: Result<(), sqlx::Error> = async {
            if fail.load(std::sync::atomic::Ordering::SeqCst) {
                return Err(sqlx::Error::Io(std::io::Error::other(
                    "database or disk is full (injected fault)",
                )));
            }
            let mut tx = pool.begin().await?;
            for w in backlog.iter().take(n) {
                apply(&mut tx, w).await?;
            }
            tx.commit().await
        }
        .await;
        match result {
            Ok(()) => {
                for w in backlog.drain(..n) {
                    if let Write::Flush(done) = w {
                        let _ = done.send(());
                    }
                }
                if !health.borrow().ok {
                    let _ = health.send(StoreHealth {
                        ok: true,
                        last_error: None,
                    });
                }
            }
            Err(e) => {
                tracing::error!(error = %e, "database write failed; retrying");
                let _ = health.send(StoreHealth {
                    ok: false,
                    last_error: Some(e.to_string()),
                });
                tokio::time::sleep(Duration::from_millis(500)).await;
            }
        }
    }
}
