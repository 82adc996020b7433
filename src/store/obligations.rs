//! What the ground station owes boats (I5): written before the change it
//! undoes is sent, kept until met or waived, so neither a failed try nor
//! a restart forgets it.

use serde::Serialize;
use sqlx::Row;

use super::{Store, StoreError, now_ms};

/// One thing owed to a boat.
#[derive(Clone, Debug, Serialize, utoipa::ToSchema)]
pub struct ObligationRow {
    pub id: i64,
    pub sysid: u8,
    /// What is owed: `fence` (its own geofence back).
    pub kind: String,
    /// What to put back (for `fence`: the boat's own fence, as JSON).
    #[serde(skip)]
    pub payload: String,
    pub mission_id: Option<i64>,
    pub run_id: Option<i64>,
    pub created_ms: i64,
    pub tries: i64,
    pub last_try_ms: Option<i64>,
    pub last_error: Option<String>,
}

const OPEN: &str = "met_ms IS NULL AND waived_ms IS NULL";

fn row(r: &sqlx::sqlite::SqliteRow) -> ObligationRow {
    ObligationRow {
        id: r.get("id"),
        sysid: r.get::<i64, _>("sysid").clamp(0, 255) as u8,
        kind: r.get("kind"),
        payload: r.get("payload"),
        mission_id: r.get("mission_id"),
        run_id: r.get("run_id"),
        created_ms: r.get("created_ms"),
        tries: r.get("tries"),
        last_try_ms: r.get("last_try_ms"),
        last_error: r.get("last_error"),
    }
}

impl Store {
    /// Writes down that each of `owed` (boat, what to put back) is owed
    /// `kind` (`fence`: its own fence; `mode`: its mode and arming as a
    /// start found them) by `mission_id`, committed before the call
    /// returns; an older open obligation of the same kind and boat is
    /// carried into the new one.
    pub async fn owe(
        &self,
        kind: &str,
        mission_id: i64,
        owed: &[(u8, String)],
    ) -> Result<Vec<i64>, StoreError> {
        let mut tx = self.pool.begin().await?;
        let now = now_ms();
        let mut ids = Vec::with_capacity(owed.len());
        for (sysid, payload) in owed {
            sqlx::query(&format!(
                "UPDATE obligations SET met_ms = ?, last_error = 'carried into a new start' WHERE sysid = ? AND kind = ? AND {OPEN}"
            ))
            .bind(now)
            .bind(*sysid as i64)
            .bind(kind)
            .execute(&mut *tx)
            .await?;
            let r = sqlx::query(
                "INSERT INTO obligations (sysid, kind, payload, mission_id, created_ms) VALUES (?, ?, ?, ?, ?)",
            )
            .bind(*sysid as i64)
            .bind(kind)
            .bind(payload)
            .bind(mission_id)
            .bind(now)
            .execute(&mut *tx)
            .await?;
            ids.push(r.last_insert_rowid());
        }
        tx.commit().await?;
        Ok(ids)
    }

    /// Every open obligation, oldest first.
    pub async fn open_obligations(&self) -> Result<Vec<ObligationRow>, StoreError> {
        let rows = sqlx::query(&format!(
            "SELECT * FROM obligations WHERE {OPEN} ORDER BY id"
        ))
        .fetch_all(&self.pool)
        .await?;
        Ok(rows.iter().map(row).collect())
    }

    /// One obligation (open or not).
    pub async fn obligation(&self, id: i64) -> Result<Option<ObligationRow>, StoreError> {
        let r = sqlx::query("SELECT * FROM obligations WHERE id = ?")
            .bind(id)
            .fetch_optional(&self.pool)
            .await?;
        Ok(r.as_ref().map(row))
    }

    /// A try at an open obligation: met (`error` None) or not, and why.
    /// Whether it was open.
    pub async fn obligation_tried(&self, id: i64, error: Option<&str>) -> Result<bool, StoreError> {
        let now = now_ms();
        let r = sqlx::query(&format!(
            "UPDATE obligations SET tries = tries + 1, last_try_ms = ?, last_error = ?, met_ms = ? WHERE id = ? AND {OPEN}"
        ))
        .bind(now)
        .bind(error)
        .bind(error.is_none().then_some(now))
        .bind(id)
        .execute(&self.pool)
        .await?;
        Ok(r.rows_affected() == 1)
    }

    /// An operator gives an open obligation up; the row as it was, if it
    /// was open.
    pub async fn waive_obligation(
        &self,
        id: i64,
        by: &str,
    ) -> Result<Option<ObligationRow>, StoreError> {
        let Some(o) = self.obligation(id).await? else {
            return Ok(None);
        };
        let r = sqlx::query(&format!(
            "UPDATE obligations SET waived_ms = ?, waived_by = ? WHERE id = ? AND {OPEN}"
        ))
        .bind(now_ms())
        .bind(by)
        .bind(id)
        .execute(&self.pool)
        .await?;
        Ok((r.rows_affected() == 1).then_some(o))
    }

    /// The run that now owes what a start wrote down.
    pub async fn owed_by_run(&self, ids: &[i64], run_id: i64) -> Result<(), StoreError> {
        for id in ids {
            sqlx::query("UPDATE obligations SET run_id = ? WHERE id = ?")
                .bind(run_id)
                .bind(id)
                .execute(&self.pool)
                .await?;
        }
        Ok(())
    }
}
