//! What runs leave behind — snapshots, tracks, events, the vessels heard —
//! and keeping it bounded.

use std::time::Duration;

use sqlx::Row;

use super::{
    EventRow, MAX_LINK_EVENTS, SnapshotRow, Store, StoreError, TrackRow, VesselRow, now_ms,
};

impl Store {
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

    /// The boats a run's events leave out of it, as written now (a caller
    /// that needs what is queued flushes first): for each boat whose last
    /// `vessel_released` came after its last `vessel_rejoined`, the reason.
    pub async fn out_of_run(&self, run_id: i64) -> Result<Vec<(u8, String)>, StoreError> {
        let rows = sqlx::query(
            "SELECT sysid, kind, detail FROM events WHERE run_id = ? AND sysid IS NOT NULL AND kind IN ('vessel_released', 'vessel_rejoined') ORDER BY id",
        )
        .bind(run_id)
        .fetch_all(&self.pool)
        .await?;
        let mut out: Vec<(u8, String)> = Vec::new();
        for r in rows {
            let Ok(sysid) = u8::try_from(r.get::<i64, _>("sysid")) else {
                continue;
            };
            out.retain(|(s, _)| *s != sysid);
            if r.get::<String, _>("kind") == "vessel_released" {
                let detail: String = r.get("detail");
                let reason = serde_json::from_str::<serde_json::Value>(&detail)
                    .ok()
                    .and_then(|d| d["reason"].as_str().map(str::to_string))
                    .unwrap_or_else(|| "taken out".into());
                out.push((sysid, reason));
            }
        }
        Ok(out)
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
