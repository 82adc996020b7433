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

use crate::vocab::MissionState;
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
    pub state: MissionState,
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
    pub state: MissionState,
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

#[derive(Clone, Debug, Serialize, utoipa::ToSchema)]
pub struct EventRow {
    pub id: i64,
    pub time_ms: i64,
    pub mission_id: Option<i64>,
    pub run_id: Option<i64>,
    pub mission_time: Option<f64>,
    pub sysid: Option<i64>,
    pub kind: String,
    #[schema(value_type = Object)]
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
#[derive(Clone, Debug, Default, PartialEq, Serialize, utoipa::ToSchema)]
pub struct StoreHealth {
    pub ok: bool,
    pub last_error: Option<String>,
    /// Queued rows waiting to be written.
    pub backlog: usize,
    /// Rows that can never be written (a constraint they break), dropped
    /// so that the rest is written; each is logged.
    pub dropped_rows: u64,
    pub last_dropped: Option<String>,
    /// High-rate rows dropped because the backlog was over its bound while
    /// the database could not be written.
    pub shed_rows: u64,
}

/// A real SQLite fault to rehearse (tests, `usv-gcs` fault drills): set on
/// every connection of the pool, present and future.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Fault {
    /// `PRAGMA max_page_count`: the database cannot grow past this many
    /// pages (SQLITE_FULL, as on a full disk).
    pub max_pages: Option<u64>,
    /// `PRAGMA query_only`: every write fails (SQLITE_READONLY).
    pub read_only: bool,
}

impl Fault {
    /// A full disk: the database may not grow past `pages`.
    pub fn full(pages: u64) -> Self {
        Fault {
            max_pages: Some(pages),
            read_only: false,
        }
    }

    /// A read-only disk.
    pub fn read_only() -> Self {
        Fault {
            max_pages: None,
            read_only: true,
        }
    }
}

#[derive(Clone)]
pub struct Store {
    pool: SqlitePool,
    tx: mpsc::UnboundedSender<Write>,
    health: watch::Receiver<StoreHealth>,
    fault: std::sync::Arc<std::sync::Mutex<Fault>>,
}

/// Connections in the pool.
const MAX_CONNECTIONS: u32 = 4;

/// The pragmas of a fault (or of none: the defaults back).
fn fault_pragmas(f: Fault) -> [String; 2] {
    [
        format!(
            "PRAGMA max_page_count = {}",
            f.max_pages.unwrap_or(1_073_741_823)
        ),
        format!("PRAGMA query_only = {}", u8::from(f.read_only)),
    ]
}

/// The database file and its WAL and shared-memory files are private:
/// created 0600, and made 0600 if an older version left them readable.
fn make_private(path: &Path) {
    #[cfg(unix)]
    {
        use std::os::unix::fs::{OpenOptionsExt, PermissionsExt};
        let _ = std::fs::OpenOptions::new()
            .write(true)
            .create(true)
            .truncate(false)
            .mode(0o600)
            .open(path);
        for suffix in ["", "-wal", "-shm", "-journal"] {
            let mut p = path.as_os_str().to_owned();
            p.push(suffix);
            let p = std::path::PathBuf::from(p);
            if p.exists() {
                let _ = std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o600));
            }
        }
    }
    #[cfg(not(unix))]
    let _ = path;
}

/// Link events (of no mission) kept at most; older ones are pruned.
pub const MAX_LINK_EVENTS: i64 = 100_000;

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
        make_private(path);
        let opts = SqliteConnectOptions::from_str("sqlite://")?
            .filename(path)
            .create_if_missing(true)
            .journal_mode(SqliteJournalMode::Wal)
            .synchronous(SqliteSynchronous::Normal)
            .foreign_keys(true)
            .busy_timeout(Duration::from_secs(5));
        let fault = std::sync::Arc::new(std::sync::Mutex::new(Fault::default()));
        let on_connect = fault.clone();
        let pool = SqlitePoolOptions::new()
            .max_connections(MAX_CONNECTIONS)
            .after_connect(move |conn, _| {
                let f = *on_connect.lock().unwrap_or_else(|p| p.into_inner());
                Box::pin(async move {
                    if f != Fault::default() {
                        for q in fault_pragmas(f) {
                            sqlx::query(&q).execute(&mut *conn).await?;
                        }
                    }
                    Ok(())
                })
            })
            // No connection goes back to the pool inside a transaction: one
            // left open after a failed write (a full disk can fail the
            // rollback too) would hold the write lock ("database is
            // locked" for everyone) and swallow later writes uncommitted.
            .after_release(|conn, _| {
                Box::pin(async move {
                    match sqlx::query("ROLLBACK").execute(&mut *conn).await {
                        Ok(_) => {
                            tracing::warn!("a database connection came back inside a transaction: rolled back");
                            Ok(true)
                        }
                        Err(e) if e.to_string().contains("no transaction is active") => Ok(true),
                        Err(e) => {
                            tracing::warn!(error = %e, "a database connection could not be rolled back: closed");
                            Ok(false)
                        }
                    }
                })
            })
            .connect_with(opts)
            .await?;
        sqlx::migrate!("./migrations").run(&pool).await?;
        make_private(path);
        let (tx, rx) = mpsc::unbounded_channel();
        let (htx, hrx) = watch::channel(StoreHealth {
            ok: true,
            ..Default::default()
        });
        tokio::spawn(writer(pool.clone(), rx, htx));
        Ok(Store {
            pool,
            tx,
            health: hrx,
            fault,
        })
    }

    pub fn health(&self) -> StoreHealth {
        self.health.borrow().clone()
    }

    /// Fault rehearsal with real SQLite errors: sets (or with
    /// `Fault::default()` clears) the fault on every connection. It waits
    /// until it holds every connection of the pool, so no write is under
    /// way while it changes.
    pub async fn set_fault(&self, f: Fault) -> Result<(), StoreError> {
        *self.fault.lock().unwrap_or_else(|p| p.into_inner()) = f;
        let mut held = Vec::new();
        for _ in 0..MAX_CONNECTIONS {
            held.push(self.pool.acquire().await?);
        }
        for conn in &mut held {
            for q in fault_pragmas(f) {
                sqlx::query(&q).execute(&mut **conn).await?;
            }
        }
        Ok(())
    }

    /// Pages the database file has now.
    pub async fn page_count(&self) -> Result<u64, StoreError> {
        let n: i64 = sqlx::query("PRAGMA page_count")
            .fetch_one(&self.pool)
            .await?
            .get(0);
        Ok(n as u64)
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

    /// Inserts a draft and its `created` event in one transaction: the
    /// event can never be queued for a mission that is deleted before it
    /// is written. Returns the row as committed.
    pub async fn insert_mission(&self, name: &str, spec: &str) -> Result<MissionRow, StoreError> {
        let now = now_ms();
        let mut tx = self.pool.begin().await?;
        let r = sqlx::query("INSERT INTO missions (name, spec, state, created_ms, updated_ms) VALUES (?, ?, 'draft', ?, ?)")
            .bind(name)
            .bind(spec)
            .bind(now)
            .bind(now)
            .execute(&mut *tx)
            .await?;
        let id = r.last_insert_rowid();
        sqlx::query(
            "INSERT INTO events (time_ms, mission_id, kind, detail) VALUES (?, ?, 'created', ?)",
        )
        .bind(now)
        .bind(id)
        .bind(serde_json::json!({"name": name}).to_string())
        .execute(&mut *tx)
        .await?;
        tx.commit().await?;
        Ok(MissionRow {
            id,
            name: name.to_string(),
            spec: spec.to_string(),
            state: MissionState::Draft,
            error: None,
            created_ms: now,
            updated_ms: now,
        })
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
    /// Whatever was queued before is written first, so no queued row of
    /// the mission is left to fail its foreign key after the delete.
    pub async fn delete_draft(&self, id: i64) -> Result<bool, StoreError> {
        self.flush().await?;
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
        from: &[MissionState],
        state: MissionState,
        error: Option<&str>,
    ) -> Result<bool, StoreError> {
        let placeholders = vec!["?"; from.len()].join(", ");
        let sql = format!(
            "UPDATE missions SET state = ?, error = ?, updated_ms = ? WHERE id = ? AND state IN ({placeholders})"
        );
        let mut q = sqlx::query(&sql)
            .bind(state.as_str())
            .bind(error)
            .bind(now_ms())
            .bind(id);
        for f in from {
            q = q.bind(f.as_str());
        }
        Ok(q.execute(&self.pool).await?.rows_affected() == 1)
    }

    fn mission_row(r: &sqlx::sqlite::SqliteRow) -> MissionRow {
        MissionRow {
            id: r.get("id"),
            name: r.get("name"),
            spec: r.get("spec"),
            state: parse_state(r.get("state")),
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

    pub async fn missions_in(&self, state: MissionState) -> Result<Vec<MissionRow>, StoreError> {
        let rows = sqlx::query("SELECT * FROM missions WHERE state = ? ORDER BY id")
            .bind(state.as_str())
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

    /// Starts a run: the mission goes from `draft` to `running` and its run
    /// is inserted, together or not at all. None: the mission was no longer
    /// a draft.
    pub async fn start_run(
        &self,
        mission_id: i64,
        vessels: &str,
    ) -> Result<Option<i64>, StoreError> {
        let mut tx = self.pool.begin().await?;
        if !to_running(&mut tx, mission_id, MissionState::Draft).await? {
            tx.rollback().await?;
            return Ok(None);
        }
        let r = sqlx::query(
            "INSERT INTO runs (mission_id, started_ms, state, vessels) VALUES (?, ?, 'running', ?)",
        )
        .bind(mission_id)
        .bind(now_ms())
        .bind(vessels)
        .execute(&mut *tx)
        .await?;
        tx.commit().await?;
        Ok(Some(r.last_insert_rowid()))
    }

    /// Resumes an interrupted run: mission and run back to `running`
    /// together. False: the mission was no longer interrupted.
    pub async fn resume_run(&self, mission_id: i64, run_id: i64) -> Result<bool, StoreError> {
        let mut tx = self.pool.begin().await?;
        if !to_running(&mut tx, mission_id, MissionState::Interrupted).await? {
            tx.rollback().await?;
            return Ok(false);
        }
        sqlx::query("UPDATE runs SET state = 'running' WHERE id = ?")
            .bind(run_id)
            .execute(&mut *tx)
            .await?;
        tx.commit().await?;
        Ok(true)
    }

    pub async fn end_run(
        &self,
        run_id: i64,
        state: MissionState,
        report: &str,
    ) -> Result<(), StoreError> {
        sqlx::query("UPDATE runs SET ended_ms = ?, state = ?, report = ? WHERE id = ?")
            .bind(now_ms())
            .bind(state.as_str())
            .bind(report)
            .bind(run_id)
            .execute(&self.pool)
            .await?;
        Ok(())
    }

    pub async fn set_run_state(&self, run_id: i64, state: MissionState) -> Result<(), StoreError> {
        sqlx::query("UPDATE runs SET state = ? WHERE id = ?")
            .bind(state.as_str())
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
            state: parse_state(r.get("state")),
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

    /// Keeps the tables bounded: link events (those of no mission) past the
    /// newest [`MAX_LINK_EVENTS`] are deleted, and with a `retention`,
    /// track points of runs that ended longer ago and events older than it
    /// of missions that are over (or of none). Returns the rows deleted.
    pub async fn prune(&self, retention: Option<Duration>) -> Result<u64, StoreError> {
        let mut n = sqlx::query(
            "DELETE FROM events WHERE mission_id IS NULL AND id <= (SELECT id FROM events WHERE mission_id IS NULL ORDER BY id DESC LIMIT 1 OFFSET ?)",
        )
        .bind(MAX_LINK_EVENTS)
        .execute(&self.pool)
        .await?
        .rows_affected();
        if let Some(r) = retention {
            let cutoff = now_ms() - r.as_millis() as i64;
            n += sqlx::query("DELETE FROM track_points WHERE run_id IN (SELECT id FROM runs WHERE ended_ms IS NOT NULL AND ended_ms < ?)")
                .bind(cutoff)
                .execute(&self.pool)
                .await?
                .rows_affected();
            n += sqlx::query("DELETE FROM events WHERE time_ms < ? AND (mission_id IS NULL OR mission_id IN (SELECT id FROM missions WHERE state IN ('completed', 'aborted', 'failed')))")
                .bind(cutoff)
                .execute(&self.pool)
                .await?
                .rows_affected();
        }
        Ok(n)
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

/// Moves a mission from `from` to `running` inside a transaction; false if
/// it was not in `from`.
/// A stored state word; one this version does not know (written by hand,
/// or by a newer version) reads as failed, so nothing acts on it.
fn parse_state(word: String) -> MissionState {
    word.parse().unwrap_or_else(|e| {
        tracing::error!(error = %e, "stored mission state");
        MissionState::Failed
    })
}

async fn to_running(
    tx: &mut Transaction<'_, Sqlite>,
    mission_id: i64,
    from: MissionState,
) -> Result<bool, sqlx::Error> {
    let moved = sqlx::query(
        "UPDATE missions SET state = 'running', error = NULL, updated_ms = ? WHERE id = ? AND state = ?",
    )
    .bind(now_ms())
    .bind(mission_id)
    .bind(from.as_str())
    .execute(&mut **tx)
    .await?
    .rows_affected();
    Ok(moved == 1)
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

/// Whether an error is the row's own fault (a constraint it breaks, a
/// value SQLite cannot take): writing it again can never succeed. Anything
/// else (full, read-only, locked, I/O) may pass and is retried.
fn permanent(e: &sqlx::Error) -> bool {
    match e {
        sqlx::Error::Database(d) => {
            let code = d.code().and_then(|c| c.parse::<i32>().ok()).unwrap_or(0);
            // SQLITE_TOOBIG, SQLITE_CONSTRAINT, SQLITE_MISMATCH, SQLITE_RANGE
            matches!(code & 0xff, 18 | 19 | 20 | 25)
        }
        sqlx::Error::Encode(_) | sqlx::Error::TypeNotFound { .. } => true,
        _ => false,
    }
}

/// Writes `rows` in one transaction. On failure: which row failed (None:
/// the transaction itself), and the error. The connection of a failed
/// batch is closed, not returned to the pool.
async fn write_batch(
    pool: &SqlitePool,
    rows: &[Write],
) -> Result<(), (Option<usize>, sqlx::Error)> {
    let mut conn = pool.acquire().await.map_err(|e| (None, e))?;
    let result = async {
        let mut tx = sqlx::Connection::begin(&mut *conn)
            .await
            .map_err(|e| (None, e))?;
        for (k, w) in rows.iter().enumerate() {
            if let Err(e) = apply(&mut tx, w).await {
                let _ = tx.rollback().await;
                return Err((Some(k), e));
            }
        }
        tx.commit().await.map_err(|e| (None, e))
    }
    .await;
    if result.is_err() {
        let _ = conn.close().await;
    }
    result
}

fn describe(w: &Write) -> String {
    match w {
        Write::Event {
            kind, mission_id, ..
        } => format!("event {kind} of mission {mission_id:?}"),
        Write::Track { run_id, sysid, .. } => {
            format!("track point of vessel {sysid} in run {run_id}")
        }
        Write::Snapshot(s) => format!("snapshot of run {}", s.run_id),
        Write::VesselSeen { sysid, .. } => format!("vessel {sysid} seen"),
        Write::Flush(_) => "flush".into(),
    }
}

/// The one writer: batches whatever is queued into a transaction. A row
/// that can never be written is logged, counted in the health and dropped,
/// and the rest of its batch is written at once. Any other failure (a full
/// or read-only disk, a lock) is retried with back-off (0.25 s doubling to
/// 5 s) until it passes; meanwhile the health says so and nothing queued
/// is dropped unless the backlog passes its bound (then the oldest track
/// points go first, counted). Flushes complete only once everything before
/// them is committed.
async fn writer(
    pool: SqlitePool,
    mut rx: mpsc::UnboundedReceiver<Write>,
    health: watch::Sender<StoreHealth>,
) {
    const BATCH: usize = 2000;
    const MAX_BACKLOG: usize = 200_000;
    let mut backlog: std::collections::VecDeque<Write> = std::collections::VecDeque::new();
    let mut h = health.borrow().clone();
    let mut backoff = Duration::from_millis(250);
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
            let Some(i) = backlog
                .iter()
                .position(|w| matches!(w, Write::Track { .. }))
            else {
                break;
            };
            backlog.remove(i);
            h.shed_rows += 1;
        }
        let n = backlog.len().min(BATCH);
        let mut batch: Vec<Write> = backlog.drain(..n).collect();
        match write_batch(&pool, &batch).await {
            Ok(()) => {
                for w in batch {
                    if let Write::Flush(done) = w {
                        let _ = done.send(());
                    }
                }
                backoff = Duration::from_millis(250);
                h.ok = true;
                h.last_error = None;
            }
            Err((Some(k), e)) if permanent(&e) => {
                // drop the bad row, keep the rest (and every flush) in order
                let bad = batch.remove(k);
                tracing::error!(error = %e, row = %describe(&bad), "a row that can never be written was dropped");
                h.dropped_rows += 1;
                h.last_dropped = Some(format!("{}: {e}", describe(&bad)));
                for w in batch.into_iter().rev() {
                    backlog.push_front(w);
                }
            }
            Err((_, e)) => {
                tracing::error!(error = %e, backlog = backlog.len() + batch.len(), retry_in_ms = backoff.as_millis() as u64, "database write failed; retrying");
                for w in batch.into_iter().rev() {
                    backlog.push_front(w);
                }
                h.ok = false;
                h.last_error = Some(e.to_string());
                h.backlog = backlog.len();
                let _ = health.send(h.clone());
                tokio::time::sleep(backoff).await;
                backoff = (backoff * 2).min(Duration::from_secs(5));
                continue;
            }
        }
        h.backlog = backlog.len();
        if *health.borrow() != h {
            let _ = health.send(h.clone());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn event(mission_id: Option<i64>, kind: &str) -> Write {
        Write::Event {
            mission_id,
            run_id: None,
            mission_time: None,
            sysid: None,
            kind: kind.into(),
            detail: serde_json::json!({}),
        }
    }

    async fn count(store: &Store, table: &str) -> i64 {
        store
            .counts()
            .await
            .unwrap()
            .into_iter()
            .find(|(t, _)| t == table)
            .unwrap()
            .1
    }

    fn track(run_id: i64, k: usize) -> Write {
        Write::Track {
            run_id,
            sysid: 1,
            mission_time: k as f64,
            lat: 22.5,
            lon: 113.9,
            heading_deg: None,
            speed_mps: None,
        }
    }

    fn queue_tracks(store: &Store, run: i64, n: usize) {
        for k in 0..n {
            store.queue(track(run, k));
        }
    }

    async fn flush_in_time(store: &Store) {
        tokio::time::timeout(Duration::from_secs(10), store.flush())
            .await
            .expect("the writer went on")
            .unwrap();
    }

    /// A row that breaks its foreign key (an event of a mission deleted
    /// before the event was written) is dropped and counted; the rows after
    /// it are written.
    #[tokio::test]
    async fn a_row_that_can_never_be_written_does_not_stop_the_others() {
        let dir = tempfile::tempdir().unwrap();
        let store = Store::open(&dir.path().join("t.db")).await.unwrap();
        let m = store.insert_mission("m", "{}").await.unwrap();
        store.queue(event(Some(m.id + 1000), "orphan"));
        store.queue(event(Some(m.id), "good"));
        store.queue(event(None, "also good"));
        flush_in_time(&store).await;
        // created (in the insert's transaction) + the two good ones
        assert_eq!(count(&store, "events").await, 3);
        let h = store.health();
        assert!(h.ok, "{h:?}");
        assert_eq!(h.dropped_rows, 1);
        assert!(h.last_dropped.unwrap().contains("orphan"));
        // the race of the issue: create and delete at once, then a mission
        // whose rows must all be written
        for _ in 0..20 {
            let d = store.insert_mission("gone", "{}").await.unwrap();
            assert!(store.delete_draft(d.id).await.unwrap());
        }
        let run = store.insert_run(m.id, "[1]").await.unwrap();
        queue_tracks(&store, run, 100);
        flush_in_time(&store).await;
        assert_eq!(count(&store, "track_points").await, 100);
        assert_eq!(store.health().dropped_rows, 1);
    }

    /// A real SQLITE_FULL (the database may not grow): creates fail and
    /// are not half-committed, queued rows wait; when room comes back the
    /// writer resumes by itself and writes the backlog.
    #[tokio::test]
    async fn a_full_database_recovers_by_itself_and_loses_nothing() {
        let dir = tempfile::tempdir().unwrap();
        let store = Store::open(&dir.path().join("t.db")).await.unwrap();
        let m = store.insert_mission("m", "{}").await.unwrap();
        let run = store.insert_run(m.id, "[1]").await.unwrap();
        let pages = store.page_count().await.unwrap();
        store.set_fault(Fault::full(pages)).await.unwrap();
        // larger than a page: a create needs new pages
        let big = "x".repeat(20_000);
        queue_tracks(&store, run, 2000);
        store.queue(Write::Event {
            mission_id: Some(m.id),
            run_id: Some(run),
            mission_time: None,
            sysid: None,
            kind: "big".into(),
            detail: serde_json::json!({ "pad": big }),
        });
        let deadline = std::time::Instant::now() + Duration::from_secs(10);
        while store.health().ok {
            assert!(std::time::Instant::now() < deadline, "never full");
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        assert!(store.health().last_error.unwrap().contains("full"));
        for _ in 0..5 {
            assert!(store.insert_mission(&big, &big).await.is_err());
        }
        assert_eq!(
            store.missions().await.unwrap().len(),
            1,
            "nothing half-committed"
        );
        store.set_fault(Fault::default()).await.unwrap();
        flush_in_time(&store).await;
        let h = store.health();
        assert!(
            h.ok && h.backlog == 0 && h.dropped_rows == 0 && h.shed_rows == 0,
            "{h:?}"
        );
        assert_eq!(count(&store, "track_points").await, 2000);
        let again = store.insert_mission("after", "{}").await.unwrap();
        assert_eq!(
            store.mission(again.id).await.unwrap().unwrap().name,
            "after"
        );
        // and read-only, the same way
        store.set_fault(Fault::read_only()).await.unwrap();
        store.queue(event(Some(m.id), "while read-only"));
        let deadline = std::time::Instant::now() + Duration::from_secs(10);
        while store.health().ok {
            assert!(std::time::Instant::now() < deadline, "never refused");
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        assert!(store.insert_mission("no", "{}").await.is_err());
        store.set_fault(Fault::default()).await.unwrap();
        flush_in_time(&store).await;
        assert!(store.health().ok);
    }

    #[tokio::test]
    async fn prune_bounds_link_events_and_applies_the_retention() {
        let dir = tempfile::tempdir().unwrap();
        let store = Store::open(&dir.path().join("t.db")).await.unwrap();
        let done = store.insert_mission("done", "{}").await.unwrap();
        let live = store.insert_mission("live", "{}").await.unwrap();
        let run = store.insert_run(done.id, "[1]").await.unwrap();
        store.queue(track(run, 0));
        store.queue(event(Some(live.id), "kept: mission not over"));
        store.queue(event(None, "link"));
        flush_in_time(&store).await;
        store
            .end_run(run, MissionState::Completed, "{}")
            .await
            .unwrap();
        store
            .transition(
                done.id,
                &[MissionState::Draft],
                MissionState::Completed,
                None,
            )
            .await
            .unwrap();
        // nothing is old enough yet
        assert_eq!(
            store.prune(Some(Duration::from_secs(3600))).await.unwrap(),
            0
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
        let n = store.prune(Some(Duration::from_millis(1))).await.unwrap();
        // the track point, the link event, the finished mission's created event
        assert_eq!(n, 3);
        assert_eq!(count(&store, "track_points").await, 0);
        let left: Vec<String> = store
            .events(None, 0, 100)
            .await
            .unwrap()
            .into_iter()
            .map(|e| e.kind)
            .collect();
        assert_eq!(left, vec!["created", "kept: mission not over"]);
    }

    #[cfg(unix)]
    #[tokio::test]
    async fn database_files_are_private() {
        use std::os::unix::fs::PermissionsExt;
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("t.db");
        std::fs::write(&path, b"").unwrap();
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o644)).unwrap();
        let store = Store::open(&path).await.unwrap();
        store.insert_mission("m", "{}").await.unwrap();
        for suffix in ["", "-wal", "-shm"] {
            let p = dir.path().join(format!("t.db{suffix}"));
            let mode = std::fs::metadata(&p).unwrap().permissions().mode() & 0o777;
            assert_eq!(mode, 0o600, "{}", p.display());
        }
    }
}
