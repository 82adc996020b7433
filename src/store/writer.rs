//! The writer task: high-rate rows (tracks, events, snapshots, vessels
//! heard) queued, batched into transactions, retried while the database
//! cannot be written, and a row that can never be written dropped (and
//! logged) so the rest is.

use std::time::Duration;

use sqlx::sqlite::SqlitePool;
use sqlx::{Sqlite, Transaction};
use tokio::sync::{mpsc, oneshot, watch};

use super::{KEEP_SNAPSHOTS, SnapshotRow, StoreHealth, now_ms};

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

// Long on purpose: one arm per kind of queued row, each its SQL: the table reads best whole.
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
pub(super) async fn writer(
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
