//! SQLite storage (sqlx, runtime-checked queries, so a fresh checkout builds
//! without a database). It knows rows — ids, JSON text, blobs — not mission
//! types; `mission` converts.
//!
//! Operator actions (create, update, state changes) are written and
//! committed before the caller answers. High-rate writes (track points,
//! events, coverage snapshots) go through one writer task that batches them
//! into transactions; [`Store::flush`] waits until everything queued so far
//! is committed.

mod missions;
mod obligations;
mod rows;
mod telemetry;
mod writer;

use std::path::Path;
use std::str::FromStr;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use serde::Serialize;
use sqlx::Row;
use sqlx::sqlite::{
    SqliteConnectOptions, SqliteJournalMode, SqlitePool, SqlitePoolOptions, SqliteSynchronous,
};
use thiserror::Error;
use tokio::sync::{mpsc, oneshot, watch};

pub use obligations::ObligationRow;
pub use rows::{EventRow, MissionRow, RunRow, SnapshotRow, TrackRow, VesselRow};
pub use writer::Write;

#[derive(Debug, Error)]
pub enum StoreError {
    #[error("database: {0}")]
    Db(#[from] sqlx::Error),
    #[error("database migration: {0}")]
    Migrate(#[from] sqlx::migrate::MigrateError),
    #[error("database writer stopped")]
    WriterGone,
    #[error("the database takes no writes now ({0} rows wait): try again")]
    Backlog(usize),
    #[error("{0}")]
    Foreign(String),
}

/// How long [`Store::flush`] waits for the writer at most, s.
const FLUSH_WAIT_S: f64 = 5.0;

/// Milliseconds since the Unix epoch.
pub fn now_ms() -> i64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_millis() as i64)
        .unwrap_or(0)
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
    /// One fault change at a time: two, each holding part of the pool
    /// while it waits for the rest, would wait for each other for good.
    fault_change: std::sync::Arc<tokio::sync::Mutex<()>>,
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

/// Whether the file at `path` is ours to write: missing, empty, or an
/// SQLite database with our migrations table (or no tables at all). Read
/// only, before anything is written: a foreign database given as `--db`
/// got our migrations table and its file mode changed before the first
/// migration failed on "table missions already exists".
async fn check_ours(path: &Path) -> Result<(), StoreError> {
    use sqlx::Connection;
    match std::fs::metadata(path) {
        Ok(m) if m.len() > 0 => {}
        _ => return Ok(()),
    }
    let unopenable = |e: sqlx::Error| {
        StoreError::Foreign(format!(
            "{}: not a database this server can open: {e}",
            path.display()
        ))
    };
    let opts = SqliteConnectOptions::new().filename(path).read_only(true);
    let mut conn = sqlx::SqliteConnection::connect_with(&opts)
        .await
        .map_err(unopenable)?;
    let tables: Vec<String> =
        sqlx::query_scalar("SELECT name FROM sqlite_master WHERE type = 'table'")
            .fetch_all(&mut conn)
            .await
            .map_err(unopenable)?;
    let _ = conn.close().await;
    if tables.is_empty() || tables.iter().any(|t| t == "_sqlx_migrations") {
        return Ok(());
    }
    let shown: Vec<String> = tables.iter().take(5).map(|t| format!("{t:?}")).collect();
    Err(StoreError::Foreign(format!(
        "{} is another program's database (tables {}{}), not a usv-gcs one: nothing was written to it; give --db a new file or one this server made",
        path.display(),
        shown.join(", "),
        if tables.len() > 5 { ", …" } else { "" }
    )))
}

/// Link events (of no mission) kept at most; older ones are pruned.
pub const MAX_LINK_EVENTS: i64 = 100_000;

/// How many snapshots to keep per run (older ones are pruned).
const KEEP_SNAPSHOTS: i64 = 3;

impl Store {
    /// Opens (creating if needed) the database file and applies migrations.
    pub async fn open(path: &Path) -> Result<Store, StoreError> {
        Self::open_with(path, Duration::from_secs(30)).await
    }

    /// [`Store::open`] with how long a query may wait for a connection
    /// (the simulation tests run on a paused clock that jumps ahead while
    /// SQLite works on its own threads: they wait without limit).
    pub async fn open_with(path: &Path, acquire_timeout: Duration) -> Result<Store, StoreError> {
        if let Some(dir) = path.parent()
            && !dir.as_os_str().is_empty()
        {
            let _ = std::fs::create_dir_all(dir);
        }
        check_ours(path).await?;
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
            .acquire_timeout(acquire_timeout)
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
        tokio::spawn(writer::writer(pool.clone(), rx, htx));
        Ok(Store {
            pool,
            tx,
            health: hrx,
            fault,
            fault_change: Default::default(),
        })
    }

    /// The pool, for tests that write what no code path would (a stored
    /// spec an older version wrote).
    #[cfg(test)]
    pub fn pool_for_tests(&self) -> &SqlitePool {
        &self.pool
    }

    /// Whether a query is under way now (a connection is out of the
    /// pool): the simulation tests hold their paused clock still while
    /// SQLite works, so that a query takes no simulated time.
    pub fn busy(&self) -> bool {
        self.pool.size() as usize > self.pool.num_idle()
    }

    pub fn health(&self) -> StoreHealth {
        self.health.borrow().clone()
    }

    /// Fault rehearsal with real SQLite errors: sets (or with
    /// `Fault::default()` clears) the fault on every connection. It waits
    /// until it holds every connection of the pool, so no write is under
    /// way while it changes.
    pub async fn set_fault(&self, f: Fault) -> Result<(), StoreError> {
        let _one = self.fault_change.lock().await;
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

    /// Waits until everything queued before it is written, at most
    /// [`FLUSH_WAIT_S`]: on a full disk the writer retries for as long as
    /// it takes, and no caller may wait on it for good.
    pub async fn flush(&self) -> Result<(), StoreError> {
        let (tx, rx) = oneshot::channel();
        self.tx
            .send(Write::Flush(tx))
            .map_err(|_| StoreError::WriterGone)?;
        match tokio::time::timeout(Duration::from_secs_f64(FLUSH_WAIT_S), rx).await {
            Ok(r) => r.map_err(|_| StoreError::WriterGone),
            Err(_) => Err(StoreError::Backlog(self.health().backlog)),
        }
    }

    pub async fn close(&self) {
        let _ = self.flush().await;
        self.pool.close().await;
    }
}

#[cfg(test)]
#[path = "tests.rs"]
mod tests;
