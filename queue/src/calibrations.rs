//! The SQL of calibration jobs (`calibrations` table): submit, claim, record a round, end,
//! cancel, list and show. A calibration is claimed by one worker of one server run and held
//! with the same lease as a case; renewing, giving back, expiry and the recovery from a dead
//! run are [`super::lease`]'s, written once for both kinds of job.

use serde::Serialize;
use sqlx::Row;
use utoipa::ToSchema;

use super::{CaseStatus, Db};

// A calibration as listed and shown.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct CalibrationRow {
    pub id: i64,
    pub name: String,
    #[schema(inline)]
    pub status: CaseStatus,
    /// Rounds of tensile tests finished.
    pub rounds: i64,
    #[schema(required = true)]
    pub last_error: Option<String>,
    /// Unix time, s.
    pub created_at: f64,
    #[schema(required = true)]
    pub started_at: Option<f64>,
    #[schema(required = true)]
    pub finished_at: Option<f64>,
}

const COLUMNS: &str = "id, name, status, rounds, last_error, created_at, started_at, finished_at";

fn row_of(r: &sqlx::sqlite::SqliteRow) -> CalibrationRow {
    CalibrationRow {
        id: r.get("id"),
        name: r.get("name"),
        status: r.get("status"),
        rounds: r.get("rounds"),
        last_error: r.get("last_error"),
        created_at: r.get("created_at"),
        started_at: r.get("started_at"),
        finished_at: r.get("finished_at"),
    }
}

/// Stores a new queued calibration; returns its id.
pub async fn create(db: &Db, name: &str, spec: &str, now: f64) -> Result<i64, sqlx::Error> {
    let r = sqlx::query(
        "INSERT INTO calibrations (name, spec, created_at) VALUES (?1, ?2, ?3) RETURNING id",
    )
    .bind(name)
    .bind(spec)
    .bind(now)
    // Every row: see `queue::claim` (a failed autocommit goes unreported after the first).
    .fetch_all(db)
    .await?;
    r.first().map(|r| r.get(0)).ok_or(sqlx::Error::RowNotFound)
}

/// Claims the oldest queued calibration for worker `owner` of run `run`, leased until
/// `now + lease_secs`: its id and spec.
pub async fn claim(
    db: &Db,
    run: &str,
    owner: &str,
    lease_secs: f64,
    now: f64,
) -> Result<Option<(i64, String)>, sqlx::Error> {
    let r = sqlx::query(
        "UPDATE calibrations SET status = 'running', lease_run = ?1, lease_owner = ?2, \
             started_at = ?3, heartbeat_at = ?3, lease_expires = ?3 + ?4, rounds = 0 \
         WHERE id = (SELECT id FROM calibrations WHERE status = 'queued' ORDER BY id LIMIT 1) \
         RETURNING id, spec",
    )
    .bind(run)
    .bind(owner)
    .bind(now)
    .bind(lease_secs)
    // Every row: see `queue::claim` (a failed autocommit goes unreported after the first).
    .fetch_all(db)
    .await?;
    Ok(r.first().map(|r| (r.get("id"), r.get("spec"))))
}

/// Records that a round of tests ended; `false` if the worker no longer holds it.
pub async fn round_done(db: &Db, id: i64, owner: &str, rounds: i64) -> Result<bool, sqlx::Error> {
    let r = sqlx::query(
        "UPDATE calibrations SET rounds = ?3 \
         WHERE id = ?1 AND lease_owner = ?2 AND status = 'running'",
    )
    .bind(id)
    .bind(owner)
    .bind(rounds)
    .execute(db)
    .await?;
    Ok(r.rows_affected() == 1)
}

/// Ends a running calibration as done or failed, with its result (the best fit of a failed
/// one, if it got that far) and error; `false` if the worker no longer holds it.
pub async fn finish(
    db: &Db,
    id: i64,
    owner: &str,
    status: CaseStatus,
    result: Option<&str>,
    error: Option<&str>,
    now: f64,
) -> Result<bool, sqlx::Error> {
    let r = sqlx::query(
        "UPDATE calibrations SET status = ?3, result = ?4, last_error = ?5, finished_at = ?6, \
             lease_owner = NULL, lease_expires = NULL \
         WHERE id = ?1 AND lease_owner = ?2 AND status = 'running'",
    )
    .bind(id)
    .bind(owner)
    .bind(status)
    .bind(result)
    .bind(error)
    .bind(now)
    .execute(db)
    .await?;
    Ok(r.rows_affected() == 1)
}

/// Cancels a queued or running calibration; `false` if it had already ended (or is unknown).
pub async fn cancel(db: &Db, id: i64, now: f64) -> Result<bool, sqlx::Error> {
    let r = sqlx::query(
        "UPDATE calibrations SET status = 'cancelled', finished_at = ?2, lease_owner = NULL, \
             lease_expires = NULL \
         WHERE id = ?1 AND status IN ('queued', 'running')",
    )
    .bind(id)
    .bind(now)
    .execute(db)
    .await?;
    Ok(r.rows_affected() == 1)
}

/// Every calibration, newest first.
pub async fn list(db: &Db) -> Result<Vec<CalibrationRow>, sqlx::Error> {
    let sql = format!("SELECT {COLUMNS} FROM calibrations ORDER BY id DESC");
    let rows = sqlx::query(sqlx::AssertSqlSafe(sql)).fetch_all(db).await?;
    Ok(rows.iter().map(row_of).collect())
}

/// One calibration with its spec and result (JSON text).
pub async fn get(
    db: &Db,
    id: i64,
) -> Result<Option<(CalibrationRow, String, Option<String>)>, sqlx::Error> {
    let sql = format!("SELECT {COLUMNS}, spec, result FROM calibrations WHERE id = ?1");
    let r = sqlx::query(sqlx::AssertSqlSafe(sql))
        .bind(id)
        .fetch_optional(db)
        .await?;
    Ok(r.map(|r| (row_of(&r), r.get("spec"), r.get("result"))))
}
