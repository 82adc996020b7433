//! Missions and their runs: the operator's writes, committed before the
//! caller answers.

use sqlx::{Row, Sqlite, Transaction};

use super::rows::parse_state;
use super::{MissionRow, RunRow, Store, StoreError, now_ms};
use crate::vocab::MissionState;

impl Store {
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
            archived_ms: None,
        })
    }

    /// Replaces a draft's spec; false if the mission is not a draft (or absent).
    pub async fn update_draft(&self, id: i64, name: &str, spec: &str) -> Result<bool, StoreError> {
        // updated_ms only grows: a start compares it to know it runs the
        // version it checked, even when two changes share a millisecond
        let r = sqlx::query("UPDATE missions SET name = ?, spec = ?, updated_ms = MAX(?, updated_ms + 1) WHERE id = ? AND state = 'draft'")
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

    /// Deletes an ended mission (completed, aborted or failed) with all it
    /// recorded (runs, snapshots, tracks and events go with it); whether
    /// it did.
    pub async fn delete_ended(&self, id: i64) -> Result<bool, StoreError> {
        self.flush().await?;
        // not while one of its runs owes a boat its own fence (I5)
        let r = sqlx::query(
            "DELETE FROM missions WHERE id = ? AND state IN ('completed', 'aborted', 'failed') \
             AND NOT EXISTS (SELECT 1 FROM obligations o WHERE o.mission_id = missions.id AND o.met_ms IS NULL AND o.waived_ms IS NULL)",
        )
        .bind(id)
        .execute(&self.pool)
        .await?;
        Ok(r.rows_affected() == 1)
    }

    /// Archives (or with `false` restores) an ended mission; whether it did.
    pub async fn archive(&self, id: i64, archived: bool) -> Result<bool, StoreError> {
        let at = archived.then(now_ms);
        let r = sqlx::query(
            "UPDATE missions SET archived_ms = ? WHERE id = ? AND state IN ('completed', 'aborted', 'failed')",
        )
        .bind(at)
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
            archived_ms: r.get("archived_ms"),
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
    /// is inserted (with the boats' own fences to put back at its end),
    /// together or not at all. None: the mission was no longer a draft.
    ///
    /// `version` is the `updated_ms` of the draft the start checked: a
    /// draft changed since is not started (None). `met`: obligations the
    /// start wrote that the run takes over (closed in the same commit).
    pub async fn start_run(
        &self,
        mission_id: i64,
        vessels: &str,
        fences: &str,
        version: i64,
        met: &[i64],
    ) -> Result<Option<i64>, StoreError> {
        let mut tx = self.pool.begin().await?;
        let current: Option<i64> =
            sqlx::query_scalar("SELECT updated_ms FROM missions WHERE id = ? AND state = 'draft'")
                .bind(mission_id)
                .fetch_optional(&mut *tx)
                .await?;
        if current != Some(version) || !to_running(&mut tx, mission_id, MissionState::Draft).await?
        {
            tx.rollback().await?;
            return Ok(None);
        }
        let r = sqlx::query(
            "INSERT INTO runs (mission_id, started_ms, state, vessels, fences) VALUES (?, ?, 'running', ?, ?)",
        )
        .bind(mission_id)
        .bind(now_ms())
        .bind(vessels)
        .bind(fences)
        .execute(&mut *tx)
        .await?;
        // the run has the boats now: what the start owed them is its own
        let now = now_ms();
        for id in met {
            sqlx::query("UPDATE obligations SET met_ms = ? WHERE id = ? AND met_ms IS NULL")
                .bind(now)
                .bind(id)
                .execute(&mut *tx)
                .await?;
        }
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

    /// How many runs a mission has had.
    pub async fn run_count(&self, mission_id: i64) -> Result<i64, StoreError> {
        Ok(
            sqlx::query_scalar("SELECT COUNT(*) FROM runs WHERE mission_id = ?")
                .bind(mission_id)
                .fetch_one(&self.pool)
                .await?,
        )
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
            fences: r.get("fences"),
        }))
    }
}

/// Moves a mission from `from` to `running` inside a transaction; false if
/// it was not in `from`.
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
