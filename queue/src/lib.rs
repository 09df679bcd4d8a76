//! mudcrack's job queue in SQLite: every SQL statement of the service lives here (the Slurm
//! executor's own tables in [`slurm`], the calibration jobs in [`calibrations`]).
//!
//! A case is a row of `jobs`. A worker claims one with a single `UPDATE ... RETURNING`
//! (highest priority, then oldest), holds it with a lease it renews by heartbeats, and
//! completes or fails it only while it still holds the lease: every write of a worker is
//! fenced by `WHERE id = ? AND lease_owner = ?`, and `rows_affected() == 0` means the lease
//! was lost (expired and reaped, or the case was cancelled), so the worker writes nothing.
//! The lease itself (renewal, release, expiry, a dead process's leases) is [`lease`]'s, one
//! implementation for cases and calibrations.
//!
//! Times are unix seconds passed in by the caller, so tests can move the clock.

use std::path::Path;
use std::str::FromStr;
use std::time::Duration;

use serde::Serialize;
use serde_json::Value;
use sqlx::sqlite::{SqliteConnectOptions, SqliteJournalMode, SqlitePoolOptions, SqliteSynchronous};
use sqlx::{Row, SqlitePool};
use utoipa::ToSchema;

pub mod calibrations;
pub mod lease;
pub mod slurm;

pub use lease::JobKind;

pub type Db = SqlitePool;

/// The database file inside the data directory.
pub const DB_FILE: &str = "mudcrack.sqlite";

/// Opens (creating if missing) the database of a data directory and applies migrations.
pub async fn open(data_dir: &Path) -> Result<Db, sqlx::Error> {
    std::fs::create_dir_all(data_dir).map_err(sqlx::Error::Io)?;
    let url = format!("sqlite://{}", data_dir.join(DB_FILE).display());
    // PRAGMAs are per connection: set them on the options, so every pooled connection has them.
    let opts = SqliteConnectOptions::from_str(&url)?
        .create_if_missing(true)
        .journal_mode(SqliteJournalMode::Wal)
        .synchronous(SqliteSynchronous::Normal)
        .busy_timeout(Duration::from_secs(10))
        .foreign_keys(true);
    let pool = SqlitePoolOptions::new()
        .max_connections(8)
        .connect_with(opts)
        .await?;
    sqlx::migrate!("../migrations").run(&pool).await?;
    Ok(pool)
}

/// Current unix time, s.
pub fn now() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}

// Where a case is in its life. Stored as its lowercase name (the `jobs.status` CHECK
// constraint lists the same five), and spelled so in JSON.
/// Where a service runs its cases: the in-process worker pool, or Slurm job arrays.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Serialize, serde::Deserialize, sqlx::Type, ToSchema,
)]
#[serde(rename_all = "lowercase")]
#[sqlx(rename_all = "lowercase")]
pub enum ExecutorKind {
    Pool,
    Slurm,
}

impl std::fmt::Display for ExecutorKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            ExecutorKind::Pool => "pool",
            ExecutorKind::Slurm => "slurm",
        })
    }
}

#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, serde::Deserialize, sqlx::Type, ToSchema,
)]
#[schema(as = Status)]
#[serde(rename_all = "lowercase")]
#[sqlx(rename_all = "lowercase")]
pub enum CaseStatus {
    Queued,
    Running,
    Done,
    Failed,
    Cancelled,
}

impl CaseStatus {
    pub const ALL: [CaseStatus; 5] = [
        CaseStatus::Queued,
        CaseStatus::Running,
        CaseStatus::Done,
        CaseStatus::Failed,
        CaseStatus::Cancelled,
    ];

    pub fn as_str(self) -> &'static str {
        match self {
            CaseStatus::Queued => "queued",
            CaseStatus::Running => "running",
            CaseStatus::Done => "done",
            CaseStatus::Failed => "failed",
            CaseStatus::Cancelled => "cancelled",
        }
    }

    /// Queued or running: the case may still change by itself.
    pub fn is_open(self) -> bool {
        matches!(self, CaseStatus::Queued | CaseStatus::Running)
    }
}

impl std::fmt::Display for CaseStatus {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

impl FromStr for CaseStatus {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        CaseStatus::ALL
            .into_iter()
            .find(|c| c.as_str() == s)
            .ok_or_else(|| "one of queued, running, done, failed, cancelled".to_string())
    }
}

/// A claimed case, as a worker needs it.
#[derive(Debug, Clone)]
pub struct Claimed {
    pub id: i64,
    pub scene: String,
    pub scene_hash: String,
    pub attempts: i64,
    pub max_attempts: i64,
}

// One case row as the API shows it (schema `Case`).
#[derive(Debug, Clone, Serialize, ToSchema)]
#[schema(as = Case)]
pub struct CaseRow {
    pub id: i64,
    pub sweep_id: i64,
    pub index: i64,
    pub point: i64,
    pub replicate: i64,
    /// The varied parameters' values by dotted name.
    #[schema(value_type = Object)]
    pub params: Value,
    pub seed: i64,
    pub scene_hash: String,
    pub engine_version: String,
    pub status: CaseStatus,
    /// Attempts charged: those that ended by themselves (done or failed) and the running one.
    pub attempts: i64,
    pub max_attempts: i64,
    /// Attempts cut short by the death of the process running them (kill -9, a crash, the
    /// OOM killer, a power loss, a Slurm node failure): not charged. At the service's
    /// --max-interruptions in a row the case fails.
    pub interruptions: i64,
    #[schema(minimum = 0, maximum = 1)]
    pub progress: f64,
    pub last_error: Option<String>,
    /// The identical case whose result this one reuses.
    pub reused_from: Option<i64>,
    pub result_dir: Option<String>,
    /// Case metrics (flat: numbers or null).
    #[schema(value_type = Option<Object>)]
    pub metrics: Option<Value>,
    /// The run's cost: particles, steps, dt, wall seconds.
    #[schema(value_type = Option<Object>)]
    pub cost: Option<Value>,
    pub created_at: f64,
    pub started_at: Option<f64>,
    pub finished_at: Option<f64>,
}

impl CaseRow {
    /// The case as its row of the sweep's cases table (`results.parquet`).
    pub fn table_row(&self) -> mudcrack_store::cases_table::CaseRow {
        mudcrack_store::cases_table::CaseRow {
            id: self.id,
            sweep_id: self.sweep_id,
            index: self.index,
            point: self.point,
            replicate: self.replicate,
            seed: self.seed,
            scene_hash: self.scene_hash.clone(),
            engine_version: self.engine_version.clone(),
            status: self.status.to_string(),
            attempts: self.attempts,
            interruptions: self.interruptions,
            reused_from: self.reused_from,
            last_error: self.last_error.clone(),
            metrics: self.metrics.clone(),
            cost: self.cost.clone(),
        }
    }
}

// A sweep row (schema `Sweep`).
#[derive(Debug, Clone, Serialize, ToSchema)]
#[schema(as = Sweep)]
pub struct SweepRow {
    pub id: i64,
    pub name: String,
    /// How the varied parameters are combined: `grid`, `zip`, `lhs`, or a sensitivity
    /// design, `morris` or `sobol` (whose indices `/sensitivity` serves).
    #[schema(example = "grid")]
    pub mode: String,
    pub varied: Vec<String>,
    pub priority: i64,
    pub case_count: i64,
    /// Unix time, s.
    pub created_at: f64,
}

// Cases of a sweep by status (schema `Counts`).
#[derive(Debug, Clone, Default, Serialize, PartialEq, Eq, ToSchema)]
#[schema(as = Counts)]
pub struct StatusCounts {
    pub queued: i64,
    pub running: i64,
    pub done: i64,
    pub failed: i64,
    pub cancelled: i64,
}

const CASE_COLUMNS: &str = "id, sweep_id, idx, point, replicate, params, seed, scene_hash, \
     engine_version, status, attempts, max_attempts, interruptions, progress, last_error, reused_from, \
     result_dir, metrics, cost, created_at, started_at, finished_at";

fn json_col(row: &sqlx::sqlite::SqliteRow, name: &str) -> Option<Value> {
    row.get::<Option<String>, _>(name)
        .and_then(|s| serde_json::from_str(&s).ok())
}

fn case_row(row: &sqlx::sqlite::SqliteRow) -> CaseRow {
    CaseRow {
        id: row.get("id"),
        sweep_id: row.get("sweep_id"),
        index: row.get("idx"),
        point: row.get("point"),
        replicate: row.get("replicate"),
        params: json_col(row, "params").unwrap_or(Value::Null),
        seed: row.get("seed"),
        scene_hash: row.get("scene_hash"),
        engine_version: row.get("engine_version"),
        status: row.get("status"),
        attempts: row.get("attempts"),
        max_attempts: row.get("max_attempts"),
        interruptions: row.get("interruptions"),
        progress: row.get("progress"),
        last_error: row.get("last_error"),
        reused_from: row.get("reused_from"),
        result_dir: row.get("result_dir"),
        // Stored by an earlier version, a metric may carry its old name.
        metrics: json_col(row, "metrics").map(|mut m| {
            mudcrack_store::case::upgrade_metric_names(&mut m);
            m
        }),
        cost: json_col(row, "cost"),
        created_at: row.get("created_at"),
        started_at: row.get("started_at"),
        finished_at: row.get("finished_at"),
    }
}

fn sweep_row(row: &sqlx::sqlite::SqliteRow) -> SweepRow {
    SweepRow {
        id: row.get("id"),
        name: row.get("name"),
        mode: row
            .get::<Option<String>, _>("mode")
            .unwrap_or_else(|| "grid".to_string()),
        varied: json_col(row, "varied")
            .and_then(|v| serde_json::from_value(v).ok())
            .unwrap_or_default(),
        priority: row.get("priority"),
        case_count: row.get("case_count"),
        created_at: row.get("created_at"),
    }
}

/// A sweep as it is stored (`sweep::SweepSpec::stored` makes it).
#[derive(Debug, Clone)]
pub struct NewSweep {
    pub name: String,
    /// The parsed spec as JSON, and the names of the varied parameters as a JSON list.
    pub spec_json: String,
    pub varied_json: String,
    pub priority: i64,
    pub max_attempts: i64,
}

/// One case of a new sweep as it is stored (`sweep::Case::stored` makes it).
#[derive(Debug, Clone)]
pub struct NewCase {
    pub index: i64,
    pub point: i64,
    pub replicate: i64,
    /// The canonical scene JSON, and the varied parameters' values as a JSON object.
    pub scene_json: String,
    pub params_json: String,
    pub scene_hash: String,
    pub seed: u64,
}

/// Stores a sweep and all its (already validated) cases in one transaction.
pub async fn create_sweep(
    db: &Db,
    spec: &NewSweep,
    cases: &[NewCase],
    now: f64,
) -> Result<i64, sqlx::Error> {
    // IMMEDIATE: take the write lock up front, so the transaction never fails half-way
    // on a read-to-write upgrade.
    let mut tx = db.begin_with("BEGIN IMMEDIATE").await?;
    let id: i64 = sqlx::query(
        "INSERT INTO sweeps (name, spec, varied, priority, case_count, created_at) \
         VALUES (?, ?, ?, ?, ?, ?) RETURNING id",
    )
    .bind(&spec.name)
    .bind(&spec.spec_json)
    .bind(&spec.varied_json)
    .bind(spec.priority)
    .bind(cases.len() as i64)
    .bind(now)
    .fetch_one(&mut *tx)
    .await?
    .get(0);
    for c in cases {
        insert_job(&mut tx, id, c, spec.priority, spec.max_attempts, now).await?;
    }
    tx.commit().await?;
    Ok(id)
}

/// Adds `cases` to sweep `sweep_id` if its case count is still `expected` (a target
/// search's next point), in one transaction, with the sweep's priority and attempts (`spec`,
/// as stored). False, with nothing stored, when the count has changed (someone added them
/// first, so a driver that runs twice adds a point once), when the sweep was cancelled, or
/// when one of its cases is queued or running (the next point is chosen from finished ones).
pub async fn append_cases(
    db: &Db,
    sweep_id: i64,
    expected: i64,
    spec: &NewSweep,
    cases: &[NewCase],
    now: f64,
) -> Result<bool, sqlx::Error> {
    let mut tx = db.begin_with("BEGIN IMMEDIATE").await?;
    // Checked in the same statement as the count, so that nothing that happened since the
    // caller read the sweep is missed: a cancel, or a failed case re-queued (the caller chose
    // its cases without it).
    let updated = sqlx::query(
        "UPDATE sweeps SET case_count = case_count + ?1 \
         WHERE id = ?2 AND case_count = ?3 AND cancelled_at IS NULL \
           AND NOT EXISTS (SELECT 1 FROM jobs WHERE sweep_id = ?2 \
                           AND status IN ('queued', 'running'))",
    )
    .bind(cases.len() as i64)
    .bind(sweep_id)
    .bind(expected)
    .execute(&mut *tx)
    .await?
    .rows_affected();
    if updated == 0 {
        return Ok(false);
    }
    for c in cases {
        insert_job(&mut tx, sweep_id, c, spec.priority, spec.max_attempts, now).await?;
    }
    tx.commit().await?;
    Ok(true)
}

async fn insert_job(
    tx: &mut sqlx::Transaction<'_, sqlx::Sqlite>,
    sweep_id: i64,
    c: &NewCase,
    priority: i64,
    max_attempts: i64,
    now: f64,
) -> Result<(), sqlx::Error> {
    sqlx::query(
        "INSERT INTO jobs (sweep_id, idx, point, replicate, scene, params, scene_hash, \
         engine_version, seed, priority, max_attempts, created_at) \
         VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
    )
    .bind(sweep_id)
    .bind(c.index)
    .bind(c.point)
    .bind(c.replicate)
    .bind(&c.scene_json)
    .bind(&c.params_json)
    .bind(&c.scene_hash)
    .bind(mudcrack_engine::ENGINE_VERSION)
    // SQLite integers are signed 64-bit: store the seed's bits.
    .bind(c.seed as i64)
    .bind(priority)
    .bind(max_attempts)
    .bind(now)
    .execute(&mut **tx)
    .await?;
    Ok(())
}

/// The ids of the sweeps in target mode (`sweep::target` drives them).
pub async fn target_sweeps(db: &Db) -> Result<Vec<i64>, sqlx::Error> {
    let rows = sqlx::query("SELECT id FROM sweeps WHERE json_extract(spec, '$.mode') = 'target'")
        .fetch_all(db)
        .await?;
    Ok(rows.iter().map(|r| r.get(0)).collect())
}

/// Who claims a case: a worker `owner` of the server run `run` (the service's `runs` module).
#[derive(Debug, Clone, Copy)]
pub struct Claimant<'a> {
    pub run: &'a str,
    pub owner: &'a str,
}

/// Claims the next case: highest priority, then the fewest interruptions in a row, then
/// oldest; never a case whose identical twin (same scene hash) is running, so identical
/// cases are computed once. Interrupted cases go behind fresh ones: a machine that keeps
/// restarting spreads its interruptions over the sweep instead of cutting the same cases
/// until they reach `--max-interruptions`, and a case that kills its process is retried
/// after the others.
pub async fn claim(
    db: &Db,
    by: Claimant<'_>,
    lease_secs: f64,
    now: f64,
) -> Result<Option<Claimed>, sqlx::Error> {
    let row = sqlx::query(
        "UPDATE jobs SET status = 'running', attempts = attempts + 1, lease_owner = ?1, \
             lease_run = ?4, lease_expires = ?2 + ?3, heartbeat_at = ?2, started_at = ?2, \
             progress = 0 \
         WHERE id IN ( \
             SELECT j.id FROM jobs j \
             WHERE j.status = 'queued' AND j.run_after <= ?2 \
               AND NOT EXISTS (SELECT 1 FROM jobs r \
                               WHERE r.scene_hash = j.scene_hash AND r.status = 'running') \
             ORDER BY j.priority DESC, j.interruptions_in_row, j.id LIMIT 1) \
         RETURNING id, scene, scene_hash, attempts, max_attempts",
    )
    .bind(by.owner)
    .bind(now)
    .bind(lease_secs)
    .bind(by.run)
    // Every row, not the first: the autocommit of an `UPDATE ... RETURNING` happens when the
    // statement runs to its end, and a commit that fails there (SQLITE_FULL) would go
    // unreported after the first row, leaving a claim the database never stored.
    .fetch_all(db)
    .await?
    .into_iter()
    .next();
    Ok(row.map(|r| Claimed {
        id: r.get("id"),
        scene: r.get("scene"),
        scene_hash: r.get("scene_hash"),
        attempts: r.get("attempts"),
        max_attempts: r.get("max_attempts"),
    }))
}

/// A done case whose result another case of the same scene can reuse.
#[derive(Debug, Clone, PartialEq)]
pub struct Twin {
    pub id: i64,
    pub result_dir: String,
    /// JSON text, as the twin stored them.
    pub metrics: Option<String>,
    pub cost: Option<String>,
}

/// A done case of the same scene hash (other than `id`).
pub async fn done_twin(db: &Db, scene_hash: &str, id: i64) -> Result<Option<Twin>, sqlx::Error> {
    let row = sqlx::query(
        "SELECT id, result_dir, metrics, cost FROM jobs \
         WHERE scene_hash = ? AND status = 'done' AND id <> ? AND result_dir IS NOT NULL \
         ORDER BY id LIMIT 1",
    )
    .bind(scene_hash)
    .bind(id)
    .fetch_optional(db)
    .await?;
    Ok(row.map(|r| Twin {
        id: r.get("id"),
        result_dir: r.get("result_dir"),
        metrics: r.get("metrics"),
        cost: r.get("cost"),
    }))
}

/// What a finished run hands to [`complete`].
#[derive(Debug, Clone)]
pub struct Completion<'a> {
    pub result_dir: &'a str,
    pub metrics: &'a str,
    pub cost: &'a str,
    pub reused_from: Option<i64>,
}

/// Marks a case done, fenced by its lease; `false` (and nothing written) if the lease is lost.
/// A case reusing another's result takes that case's metrics and cost as they are now (so
/// a `mudcrack reanalyse` since the twin was looked up is not undone), falling back to
/// those of `done`.
pub async fn complete(
    db: &Db,
    id: i64,
    owner: &str,
    done: &Completion<'_>,
    now: f64,
) -> Result<bool, sqlx::Error> {
    let r = sqlx::query(
        "UPDATE jobs SET status = 'done', lease_owner = NULL, lease_expires = NULL, \
             finished_at = ?1, progress = 1, last_error = NULL, result_dir = ?2, \
             interruptions_in_row = 0, \
             metrics = coalesce((SELECT t.metrics FROM jobs t WHERE t.id = ?5), ?3), \
             cost = coalesce((SELECT t.cost FROM jobs t WHERE t.id = ?5), ?4), \
             reused_from = ?5 \
         WHERE id = ?6 AND lease_owner = ?7 AND status = 'running'",
    )
    .bind(now)
    .bind(done.result_dir)
    .bind(done.metrics)
    .bind(done.cost)
    .bind(done.reused_from)
    .bind(id)
    .bind(owner)
    .execute(db)
    .await?;
    Ok(r.rows_affected() == 1)
}

/// A done case's stored result, as `mudcrack reanalyse` reads it.
#[derive(Debug, Clone)]
pub struct DoneResult {
    pub id: i64,
    pub scene: String,
    pub result_dir: String,
    pub reused_from: Option<i64>,
}

/// Every done case with a result directory, by id.
pub async fn done_results(db: &Db) -> Result<Vec<DoneResult>, sqlx::Error> {
    let rows = sqlx::query(
        "SELECT id, scene, result_dir, reused_from FROM jobs \
         WHERE status = 'done' AND result_dir IS NOT NULL ORDER BY id",
    )
    .fetch_all(db)
    .await?;
    Ok(rows
        .iter()
        .map(|r| DoneResult {
            id: r.get("id"),
            scene: r.get("scene"),
            result_dir: r.get("result_dir"),
            reused_from: r.get("reused_from"),
        })
        .collect())
}

/// A case whose metrics [`set_result_metrics`] changed.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct MetricsChange {
    pub id: i64,
    pub reused_from: Option<i64>,
    /// The metrics it held before.
    pub before: Option<String>,
}

/// Stores `metrics` on every done case whose results are in `result_dir` (the case that
/// computed them and those that reuse them), in one transaction. Returns the cases whose
/// metrics changed; a case that already holds `metrics` is not written.
pub async fn set_result_metrics(
    db: &Db,
    result_dir: &str,
    metrics: &str,
) -> Result<Vec<MetricsChange>, sqlx::Error> {
    let mut tx = db.begin_with("BEGIN IMMEDIATE").await?;
    let rows = sqlx::query(
        "SELECT id, reused_from, metrics FROM jobs \
         WHERE result_dir = ?1 AND status = 'done' AND metrics IS NOT ?2 ORDER BY id",
    )
    .bind(result_dir)
    .bind(metrics)
    .fetch_all(&mut *tx)
    .await?;
    sqlx::query(
        "UPDATE jobs SET metrics = ?2 \
         WHERE result_dir = ?1 AND status = 'done' AND metrics IS NOT ?2",
    )
    .bind(result_dir)
    .bind(metrics)
    .execute(&mut *tx)
    .await?;
    tx.commit().await?;
    Ok(rows
        .iter()
        .map(|r| MetricsChange {
            id: r.get("id"),
            reused_from: r.get("reused_from"),
            before: r.get("metrics"),
        })
        .collect())
}

/// Backoff before retry `attempts` (1-based): 2, 4, 8 ... s, at most 60 s.
pub fn backoff_secs(attempts: i64) -> f64 {
    2f64.powi(attempts.clamp(1, 6) as i32).min(60.0)
}

/// Records a failed attempt, fenced: back to the queue after a backoff while attempts
/// remain, else failed. `false` if the lease is lost.
pub async fn fail(
    db: &Db,
    id: i64,
    owner: &str,
    error: &str,
    now: f64,
) -> Result<bool, sqlx::Error> {
    let r = sqlx::query(
        "UPDATE jobs SET \
             status = CASE WHEN attempts >= max_attempts THEN 'failed' ELSE 'queued' END, \
             finished_at = CASE WHEN attempts >= max_attempts THEN ?1 ELSE NULL END, \
             run_after = ?1 + min(60, 2 << (min(max(attempts, 1), 6) - 1)), \
             lease_owner = NULL, lease_expires = NULL, lease_run = NULL, last_error = ?2, \
             interruptions_in_row = 0 \
         WHERE id = ?3 AND lease_owner = ?4 AND status = 'running'",
    )
    .bind(now)
    .bind(error)
    .bind(id)
    .bind(owner)
    .execute(db)
    .await?;
    Ok(r.rows_affected() == 1)
}

/// Cancels the queued and running cases of a sweep; returns their ids.
pub async fn cancel_sweep(db: &Db, sweep_id: i64, now: f64) -> Result<Vec<i64>, sqlx::Error> {
    let mut tx = db.begin_with("BEGIN IMMEDIATE").await?;
    // The sweep itself is marked too, so that no case is appended to it afterwards.
    sqlx::query("UPDATE sweeps SET cancelled_at = coalesce(cancelled_at, ?) WHERE id = ?")
        .bind(now)
        .bind(sweep_id)
        .execute(&mut *tx)
        .await?;
    let rows = sqlx::query(
        "UPDATE jobs SET status = 'cancelled', lease_owner = NULL, lease_expires = NULL, \
             finished_at = ? \
         WHERE sweep_id = ? AND status IN ('queued', 'running') RETURNING id",
    )
    .bind(now)
    .bind(sweep_id)
    .fetch_all(&mut *tx)
    .await?;
    tx.commit().await?;
    Ok(rows.iter().map(|r| r.get(0)).collect())
}

/// Whether sweep `id` was cancelled (false for a sweep that does not exist).
pub async fn sweep_cancelled(db: &Db, id: i64) -> Result<bool, sqlx::Error> {
    let at: Option<Option<f64>> =
        sqlx::query_scalar("SELECT cancelled_at FROM sweeps WHERE id = ?")
            .bind(id)
            .fetch_optional(db)
            .await?;
    Ok(matches!(at, Some(Some(_))))
}

/// Cancels one case if it is queued or running; `false` if it had already finished.
pub async fn cancel_case(db: &Db, id: i64, now: f64) -> Result<bool, sqlx::Error> {
    let r = sqlx::query(
        "UPDATE jobs SET status = 'cancelled', lease_owner = NULL, lease_expires = NULL, \
             finished_at = ? \
         WHERE id = ? AND status IN ('queued', 'running')",
    )
    .bind(now)
    .bind(id)
    .execute(db)
    .await?;
    Ok(r.rows_affected() == 1)
}

/// Re-queues only the failed cases of a sweep (fresh attempts); returns how many.
pub async fn retry_failed(db: &Db, sweep_id: i64) -> Result<u64, sqlx::Error> {
    let r = sqlx::query(
        "UPDATE jobs SET status = 'queued', attempts = 0, interruptions_in_row = 0, \
             run_after = 0, finished_at = NULL, last_error = NULL, progress = 0 \
         WHERE sweep_id = ? AND status = 'failed'",
    )
    .bind(sweep_id)
    .execute(db)
    .await?;
    Ok(r.rows_affected())
}

pub async fn get_sweep(db: &Db, id: i64) -> Result<Option<SweepRow>, sqlx::Error> {
    let row = sqlx::query(
        "SELECT id, name, json_extract(spec, '$.mode') AS mode, varied, priority, case_count, \
         created_at FROM sweeps WHERE id = ?",
    )
    .bind(id)
    .fetch_optional(db)
    .await?;
    Ok(row.as_ref().map(sweep_row))
}

/// The spec a sweep was submitted with, as stored (JSON of the parsed `SweepSpec`).
pub async fn sweep_spec(db: &Db, id: i64) -> Result<Option<String>, sqlx::Error> {
    sqlx::query_scalar("SELECT spec FROM sweeps WHERE id = ?")
        .bind(id)
        .fetch_optional(db)
        .await
}

pub async fn list_sweeps(db: &Db) -> Result<Vec<SweepRow>, sqlx::Error> {
    let rows = sqlx::query(
        "SELECT id, name, json_extract(spec, '$.mode') AS mode, varied, priority, case_count, \
         created_at FROM sweeps ORDER BY id",
    )
    .fetch_all(db)
    .await?;
    Ok(rows.iter().map(sweep_row).collect())
}

/// Counts of a sweep's cases by status, the sum of their progress, and the mean wall time
/// of its finished (computed, not reused) cases.
pub async fn sweep_counts(
    db: &Db,
    sweep_id: i64,
    now: f64,
) -> Result<(StatusCounts, f64, Option<f64>), sqlx::Error> {
    let rows = sqlx::query(
        "SELECT status, count(*) AS n, total(progress) AS p FROM jobs WHERE sweep_id = ? \
         GROUP BY status",
    )
    .bind(sweep_id)
    .fetch_all(db)
    .await?;
    let mut c = StatusCounts::default();
    let mut progress = 0.0;
    for r in &rows {
        let n: i64 = r.get("n");
        match r.get::<CaseStatus, _>("status") {
            CaseStatus::Queued => c.queued = n,
            CaseStatus::Running => {
                c.running = n;
                progress += r.get::<f64, _>("p");
            }
            CaseStatus::Done => c.done = n,
            CaseStatus::Failed => c.failed = n,
            CaseStatus::Cancelled => c.cancelled = n,
        }
    }
    let mean: Option<f64> = sqlx::query(
        "SELECT avg(finished_at - started_at) AS m FROM jobs \
         WHERE sweep_id = ? AND status = 'done' AND reused_from IS NULL",
    )
    .bind(sweep_id)
    .fetch_one(db)
    .await?
    .get("m");
    // Before any case has finished, a running case's elapsed time over its progress
    // estimates a case's duration (once it is 5 % in, so the estimate is not noise).
    let mean = match mean {
        Some(m) => Some(m),
        None => sqlx::query(
            "SELECT avg((?2 - started_at) / progress) AS m FROM jobs \
             WHERE sweep_id = ?1 AND status = 'running' AND progress >= 0.05",
        )
        .bind(sweep_id)
        .bind(now)
        .fetch_one(db)
        .await?
        .get("m"),
    };
    Ok((c, progress, mean))
}

/// Fraction of a sweep done, 0-1: finished cases count 1, running ones their progress.
pub fn sweep_progress(counts: &StatusCounts, running_progress: f64, case_count: i64) -> f64 {
    let total = case_count.max(1) as f64;
    let finished = (counts.done + counts.failed + counts.cancelled) as f64;
    ((finished + running_progress) / total).min(1.0)
}

/// Counts of a sweep's cases by status and its running cases with their stored progress,
/// from one read: two reads could see a case running in the first and done in the second,
/// and count it nowhere (a sweep's progress then went back in its events).
pub async fn sweep_tally(
    db: &Db,
    sweep_id: i64,
) -> Result<(StatusCounts, Vec<(i64, f64)>), sqlx::Error> {
    let rows = sqlx::query("SELECT id, status, progress FROM jobs WHERE sweep_id = ?")
        .bind(sweep_id)
        .fetch_all(db)
        .await?;
    let mut counts = StatusCounts::default();
    let mut running = Vec::new();
    for r in &rows {
        match r.get::<CaseStatus, _>("status") {
            CaseStatus::Queued => counts.queued += 1,
            CaseStatus::Running => {
                counts.running += 1;
                running.push((r.get("id"), r.get("progress")));
            }
            CaseStatus::Done => counts.done += 1,
            CaseStatus::Failed => counts.failed += 1,
            CaseStatus::Cancelled => counts.cancelled += 1,
        }
    }
    Ok((counts, running))
}

/// A case's sweep, status and stored progress.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CaseBrief {
    pub sweep_id: i64,
    pub status: CaseStatus,
    pub progress: f64,
}

pub async fn case_brief(db: &Db, id: i64) -> Result<Option<CaseBrief>, sqlx::Error> {
    let row = sqlx::query("SELECT sweep_id, status, progress FROM jobs WHERE id = ?")
        .bind(id)
        .fetch_optional(db)
        .await?;
    Ok(row.map(|r| CaseBrief {
        sweep_id: r.get("sweep_id"),
        status: r.get("status"),
        progress: r.get("progress"),
    }))
}

/// The cases of a sweep in expansion order, optionally of one status.
pub async fn sweep_cases(
    db: &Db,
    sweep_id: i64,
    status: Option<CaseStatus>,
) -> Result<Vec<CaseRow>, sqlx::Error> {
    let sql = format!(
        "SELECT {CASE_COLUMNS} FROM jobs WHERE sweep_id = ? AND (?2 IS NULL OR status = ?2) \
         ORDER BY idx"
    );
    let rows = sqlx::query(sqlx::AssertSqlSafe(sql))
        .bind(sweep_id)
        .bind(status)
        .fetch_all(db)
        .await?;
    Ok(rows.iter().map(case_row).collect())
}

/// One case and its full scene JSON.
pub async fn get_case(db: &Db, id: i64) -> Result<Option<(CaseRow, String)>, sqlx::Error> {
    let sql = format!("SELECT {CASE_COLUMNS}, scene FROM jobs WHERE id = ?");
    let row = sqlx::query(sqlx::AssertSqlSafe(sql))
        .bind(id)
        .fetch_optional(db)
        .await?;
    Ok(row.map(|r| (case_row(&r), r.get("scene"))))
}

/// The full scene JSON of each case of a sweep, by case id.
pub async fn sweep_scenes(db: &Db, sweep_id: i64) -> Result<Vec<(i64, String)>, sqlx::Error> {
    let rows = sqlx::query("SELECT id, scene FROM jobs WHERE sweep_id = ? ORDER BY idx")
        .bind(sweep_id)
        .fetch_all(db)
        .await?;
    Ok(rows.iter().map(|r| (r.get("id"), r.get("scene"))).collect())
}

/// Number of rows of both tables (tests check that bad input stores nothing).
pub async fn row_counts(db: &Db) -> Result<(i64, i64), sqlx::Error> {
    let s: i64 = sqlx::query("SELECT count(*) FROM sweeps")
        .fetch_one(db)
        .await?
        .get(0);
    let j: i64 = sqlx::query("SELECT count(*) FROM jobs")
        .fetch_one(db)
        .await?
        .get(0);
    Ok((s, j))
}

/// A fresh database and sweeps and cases as the service would store them, for the tests of
/// this crate (the service's own tests store real expanded sweeps).
#[cfg(test)]
mod testing {
    use super::*;

    /// An empty database in a temporary directory of its own, `name` unique per test; the
    /// directory goes when the test drops it (open handles keep working on unlinked files).
    pub async fn temp_db(name: &str) -> TempDb {
        let dir =
            std::env::temp_dir().join(format!("mudcrack-queue-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let db = open(&dir).await.unwrap();
        TempDb { db, dir }
    }

    /// A test's database and the directory that holds it.
    pub struct TempDb {
        db: Db,
        dir: std::path::PathBuf,
    }

    impl std::ops::Deref for TempDb {
        type Target = Db;
        fn deref(&self) -> &Db {
            &self.db
        }
    }

    impl Drop for TempDb {
        fn drop(&mut self) {
            let _ = std::fs::remove_dir_all(&self.dir);
        }
    }

    /// A sweep of at most two attempts a case, priority 0.
    pub fn sweep() -> NewSweep {
        NewSweep {
            name: "q".into(),
            spec_json: r#"{"name":"q"}"#.into(),
            varied_json: "[]".into(),
            priority: 0,
            max_attempts: 2,
        }
    }

    /// Case 0 of point 0 whose scene hashes as `hash`.
    pub fn case(hash: &str) -> NewCase {
        NewCase {
            index: 0,
            point: 0,
            replicate: 0,
            scene_json: "{}".into(),
            params_json: "{}".into(),
            scene_hash: hash.into(),
            seed: 1,
        }
    }

    /// A stored sweep of one case whose scene hashes as `hash`.
    pub async fn one_case_sweep(db: &Db, hash: &str) -> i64 {
        create_sweep(db, &sweep(), &[case(hash)], 0.0)
            .await
            .unwrap()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    // Two sweeps whose cases hash alike are twins.
    use crate::testing::{one_case_sweep, temp_db};
    use JobKind::Case;
    use serde_json::json;

    /// Worker `owner` of the server run "r1".
    fn by(owner: &str) -> Claimant<'_> {
        Claimant { run: "r1", owner }
    }

    fn done<'a>() -> Completion<'a> {
        Completion {
            result_dir: "cases/1",
            metrics: "{}",
            cost: "{}",
            reused_from: None,
        }
    }

    #[tokio::test]
    async fn cases_are_appended_once_to_a_sweep_whose_count_is_as_expected() {
        let db = temp_db("append").await;
        let stored = NewSweep {
            priority: 7,
            ..testing::sweep()
        };
        let sweep = create_sweep(&db, &stored, &[testing::case("one")], 0.0)
            .await
            .unwrap();
        // The first point is finished before the next is added.
        let first = claim(&db, by("a"), 10.0, 1.0).await.unwrap().unwrap();
        assert!(complete(&db, first.id, "a", &done(), 1.0).await.unwrap());
        let more = NewCase {
            index: 1,
            point: 1,
            ..testing::case("other")
        };
        assert!(
            append_cases(&db, sweep, 1, &stored, std::slice::from_ref(&more), 1.0)
                .await
                .unwrap()
        );
        // A second driver that read the same count adds nothing.
        assert!(
            !append_cases(&db, sweep, 1, &stored, &[more], 1.0)
                .await
                .unwrap()
        );
        let cases = sweep_cases(&db, sweep, None).await.unwrap();
        assert_eq!(cases.len(), 2);
        assert_eq!((cases[1].point, cases[1].max_attempts), (1, 2));
        assert_eq!(get_sweep(&db, sweep).await.unwrap().unwrap().case_count, 2);
        // The appended case is claimed as any other.
        assert!(claim(&db, by("a"), 10.0, 2.0).await.unwrap().is_some());
    }

    #[tokio::test]
    async fn no_case_is_appended_while_one_is_open_or_once_the_sweep_is_cancelled() {
        let db = temp_db("append-guard").await;
        let sweep = one_case_sweep(&db, "one").await;
        let more = NewCase {
            index: 1,
            point: 1,
            ..testing::case("two")
        };
        let stored = testing::sweep();
        let append = || append_cases(&db, sweep, 1, &stored, std::slice::from_ref(&more), 1.0);
        // Its one case is queued, then running: the next point would be chosen without it.
        assert!(!append().await.unwrap());
        let first = claim(&db, by("a"), 10.0, 1.0).await.unwrap().unwrap();
        assert!(!append().await.unwrap());
        assert!(complete(&db, first.id, "a", &done(), 2.0).await.unwrap());
        // Finished, then cancelled between points: the cancel stops nothing running, but
        // marks the sweep, and no point is added after it.
        assert!(!sweep_cancelled(&db, sweep).await.unwrap());
        assert!(cancel_sweep(&db, sweep, 3.0).await.unwrap().is_empty());
        assert!(sweep_cancelled(&db, sweep).await.unwrap());
        assert!(!append().await.unwrap());
        assert_eq!(get_sweep(&db, sweep).await.unwrap().unwrap().case_count, 1);
        assert!(!sweep_cancelled(&db, sweep + 1).await.unwrap());
    }

    #[tokio::test]
    async fn mean_case_time_is_estimated_from_running_cases_before_any_finishes() {
        let db = temp_db("eta").await;
        let sweep = one_case_sweep(&db, "r0.3").await;
        let a = claim(&db, by("a"), 10.0, 100.0).await.unwrap().unwrap();
        // 4 % in after 4 s: too early to estimate.
        assert!(
            lease::renew(&db, Case, a.id, "a", 10.0, 104.0, Some(0.04))
                .await
                .unwrap()
        );
        assert_eq!(sweep_counts(&db, sweep, 104.0).await.unwrap().2, None);
        // 25 % in after 10 s: a case takes about 10 / 0.25 = 40 s.
        assert!(
            lease::renew(&db, Case, a.id, "a", 10.0, 110.0, Some(0.25))
                .await
                .unwrap()
        );
        let mean = sweep_counts(&db, sweep, 110.0).await.unwrap().2.unwrap();
        assert!((mean - 40.0).abs() < 1e-9, "{mean}");
        // Once a case is done, its real duration is used: 100 -> 150 = 50 s.
        assert!(complete(&db, a.id, "a", &done(), 150.0).await.unwrap());
        let mean = sweep_counts(&db, sweep, 160.0).await.unwrap().2.unwrap();
        assert!((mean - 50.0).abs() < 1e-9, "{mean}");
    }

    #[tokio::test]
    async fn a_tally_counts_every_case_once_with_the_running_ones_progress() {
        let db = temp_db("tally").await;
        let two = [
            testing::case("r0.1"),
            NewCase {
                index: 1,
                point: 1,
                ..testing::case("r0.3")
            },
        ];
        let sweep = create_sweep(&db, &testing::sweep(), &two, 0.0)
            .await
            .unwrap();
        let a = claim(&db, by("a"), 10.0, 100.0).await.unwrap().unwrap();
        assert!(
            lease::renew(&db, Case, a.id, "a", 10.0, 104.0, Some(0.4))
                .await
                .unwrap()
        );
        let (counts, running) = sweep_tally(&db, sweep).await.unwrap();
        assert_eq!((counts.queued, counts.running, counts.done), (1, 1, 0));
        assert_eq!(running, vec![(a.id, 0.4)]);
        // Once done it counts among the done and no longer among the running.
        assert!(complete(&db, a.id, "a", &done(), 150.0).await.unwrap());
        let (counts, running) = sweep_tally(&db, sweep).await.unwrap();
        assert_eq!((counts.queued, counts.running, counts.done), (1, 0, 1));
        assert!(running.is_empty());
        // (1 done + 0 running) / 2 cases.
        assert_eq!(sweep_progress(&counts, 0.0, 2), 0.5);
    }

    #[tokio::test]
    async fn a_stale_workers_completion_is_refused() {
        let db = temp_db("stale").await;
        one_case_sweep(&db, "r0.3").await;
        let a = claim(&db, by("a"), 10.0, 100.0).await.unwrap().unwrap();
        assert!(claim(&db, by("b"), 10.0, 100.0).await.unwrap().is_none());
        // Worker a is stuck: its lease (expiring at 110) runs out and the reaper requeues.
        assert_eq!(lease::reap(&db, Case, 111.0).await.unwrap().len(), 1);
        let b = claim(&db, by("b"), 10.0, 112.0).await.unwrap().unwrap();
        assert_eq!(a.id, b.id);
        assert_eq!(b.attempts, 2);
        // a wakes up: its heartbeat and completion are refused, nothing is written.
        assert!(
            !lease::renew(&db, Case, a.id, "a", 10.0, 113.0, Some(0.5))
                .await
                .unwrap()
        );
        assert!(!complete(&db, a.id, "a", &done(), 113.0).await.unwrap());
        assert!(!fail(&db, a.id, "a", "x", 113.0).await.unwrap());
        let (row, _) = get_case(&db, a.id).await.unwrap().unwrap();
        assert_eq!(row.status, CaseStatus::Running);
        assert!(row.metrics.is_none());
        // b holds the lease and completes.
        assert!(
            lease::renew(&db, Case, b.id, "b", 10.0, 114.0, Some(0.5))
                .await
                .unwrap()
        );
        assert!(complete(&db, b.id, "b", &done(), 115.0).await.unwrap());
        let (row, _) = get_case(&db, a.id).await.unwrap().unwrap();
        assert_eq!(row.status, CaseStatus::Done);
        assert_eq!(row.result_dir.as_deref(), Some("cases/1"));
    }

    #[tokio::test]
    async fn failures_back_off_then_fail_and_retry_failed_requeues_only_them() {
        let db = temp_db("retry").await;
        let sweep = one_case_sweep(&db, "r0.3").await;
        let other = one_case_sweep(&db, "r0.5").await;
        let c = claim(&db, by("w"), 10.0, 0.0).await.unwrap().unwrap();
        assert!(fail(&db, c.id, "w", "boom", 1.0).await.unwrap());
        // Backoff after attempt 1 is 2 s: the other sweep's case is claimed first.
        let d = claim(&db, by("w"), 10.0, 1.5).await.unwrap().unwrap();
        assert_ne!(d.id, c.id);
        assert!(complete(&db, d.id, "w", &done(), 2.0).await.unwrap());
        assert!(claim(&db, by("w"), 10.0, 2.5).await.unwrap().is_none());
        let c2 = claim(&db, by("w"), 10.0, 3.5).await.unwrap().unwrap();
        assert_eq!((c2.id, c2.attempts), (c.id, 2));
        assert!(fail(&db, c.id, "w", "boom again", 4.0).await.unwrap());
        let (row, _) = get_case(&db, c.id).await.unwrap().unwrap();
        assert_eq!(row.status, CaseStatus::Failed);
        assert_eq!(row.last_error.as_deref(), Some("boom again"));
        assert_eq!(retry_failed(&db, other).await.unwrap(), 0);
        assert_eq!(retry_failed(&db, sweep).await.unwrap(), 1);
        assert_eq!(retry_failed(&db, sweep).await.unwrap(), 0);
        assert_eq!(row_counts(&db).await.unwrap(), (2, 2));
    }

    #[tokio::test]
    async fn a_reused_case_takes_its_twins_metrics_as_they_are_when_it_completes() {
        let db = temp_db("reuse").await;
        one_case_sweep(&db, "r0.3").await;
        one_case_sweep(&db, "r0.3").await;
        let (old, new) = (r#"{"main_cracks":1}"#, r#"{"main_cracks":2}"#);
        let a = claim(&db, by("w"), 10.0, 0.0).await.unwrap().unwrap();
        let first = Completion {
            metrics: old,
            ..done()
        };
        assert!(complete(&db, a.id, "w", &first, 1.0).await.unwrap());
        let b = claim(&db, by("w"), 10.0, 2.0).await.unwrap().unwrap();
        let twin = done_twin(&db, &b.scene_hash, b.id).await.unwrap().unwrap();
        assert_eq!((twin.id, twin.metrics.as_deref()), (a.id, Some(old)));
        let dir = &twin.result_dir;
        // `mudcrack reanalyse` stores new metrics between the lookup and the completion.
        let changed = set_result_metrics(&db, dir, new).await.unwrap();
        let before = MetricsChange {
            id: a.id,
            reused_from: None,
            before: Some(old.to_string()),
        };
        assert_eq!(changed, vec![before]);
        let reused = Completion {
            result_dir: dir,
            metrics: twin.metrics.as_deref().unwrap(),
            cost: twin.cost.as_deref().unwrap(),
            reused_from: Some(twin.id),
        };
        assert!(complete(&db, b.id, "w", &reused, 3.0).await.unwrap());
        let (row, _) = get_case(&db, b.id).await.unwrap().unwrap();
        assert_eq!(row.metrics, Some(json!({"main_cracks": 2})));
        // Both hold them now: storing them again changes nothing.
        assert!(set_result_metrics(&db, dir, new).await.unwrap().is_empty());
    }

    #[tokio::test]
    async fn identical_cases_never_run_at_once_and_cancel_fences_the_worker() {
        let db = temp_db("twins").await;
        one_case_sweep(&db, "r0.3").await;
        one_case_sweep(&db, "r0.3").await;
        let a = claim(&db, by("a"), 10.0, 0.0).await.unwrap().unwrap();
        // The twin waits while a runs.
        assert!(claim(&db, by("b"), 10.0, 0.0).await.unwrap().is_none());
        assert!(cancel_case(&db, a.id, 1.0).await.unwrap());
        assert!(
            !lease::renew(&db, Case, a.id, "a", 10.0, 1.0, Some(0.1))
                .await
                .unwrap()
        );
        assert!(!complete(&db, a.id, "a", &done(), 1.0).await.unwrap());
        let b = claim(&db, by("b"), 10.0, 1.0).await.unwrap().unwrap();
        assert!(done_twin(&db, &b.scene_hash, b.id).await.unwrap().is_none());
        assert!(!cancel_case(&db, a.id, 2.0).await.unwrap());
    }

    #[tokio::test]
    async fn an_interruption_is_not_charged_and_the_case_is_claimable_at_once() {
        let db = temp_db("interrupted").await;
        one_case_sweep(&db, "r0.3").await;
        let a = claim(&db, by("a"), 600.0, 100.0).await.unwrap().unwrap();
        assert_eq!(a.attempts, 1);
        assert_eq!(
            lease::leased_runs(&db).await.unwrap(),
            vec!["r1".to_string()]
        );
        // Another run's leases are not touched.
        assert!(
            lease::recover_dead_run(&db, Case, "r2", 5, 101.0)
                .await
                .unwrap()
                .is_empty()
        );
        // Run r1 died long before its 600 s lease runs out.
        assert_eq!(
            lease::recover_dead_run(&db, Case, "r1", 5, 101.0)
                .await
                .unwrap(),
            vec![a.id]
        );
        let (row, _) = get_case(&db, a.id).await.unwrap().unwrap();
        assert_eq!(
            (row.status.as_str(), row.attempts, row.interruptions),
            ("queued", 0, 1)
        );
        assert_eq!(row.last_error.as_deref(), Some(lease::INTERRUPTED));
        assert!(lease::leased_runs(&db).await.unwrap().is_empty());
        // No backoff: claimable in the same second; the new attempt is attempt 1 again.
        let again = claim(&db, by("b"), 600.0, 101.0).await.unwrap().unwrap();
        assert_eq!((again.id, again.attempts), (a.id, 1));
        assert!(complete(&db, a.id, "b", &done(), 102.0).await.unwrap());
        let (row, _) = get_case(&db, a.id).await.unwrap().unwrap();
        assert_eq!(
            (row.status.as_str(), row.attempts, row.interruptions),
            ("done", 1, 1)
        );
    }

    #[tokio::test]
    async fn an_interrupted_case_waits_behind_fresh_ones() {
        let db = temp_db("interrupted-last").await;
        one_case_sweep(&db, "r0.3").await;
        one_case_sweep(&db, "r0.5").await;
        let first = claim(&db, by("w"), 600.0, 0.0).await.unwrap().unwrap();
        assert_eq!(first.id, 1);
        lease::recover_dead_run(&db, Case, "r1", 5, 0.0)
            .await
            .unwrap();
        let next = claim(&db, by("w"), 600.0, 0.0).await.unwrap().unwrap();
        assert_eq!(next.id, 2, "the fresh case goes first");
        let last = claim(&db, by("v"), 600.0, 0.0).await.unwrap().unwrap();
        assert_eq!(last.id, 1);
    }

    #[tokio::test]
    async fn a_case_interrupted_k_times_in_a_row_fails_with_its_reason() {
        let db = temp_db("always-interrupted").await;
        one_case_sweep(&db, "r0.3").await;
        for k in 1..=3 {
            let c = claim(&db, by("w"), 600.0, k as f64).await.unwrap().unwrap();
            assert_eq!(c.attempts, 1, "interruption {k} was charged");
            lease::recover_dead_run(&db, Case, "r1", 3, k as f64)
                .await
                .unwrap();
        }
        let (row, _) = get_case(&db, 1).await.unwrap().unwrap();
        assert_eq!(
            (row.status.as_str(), row.attempts, row.interruptions),
            ("failed", 0, 3)
        );
        assert_eq!(
            row.last_error.as_deref(),
            Some("interrupted 3 times: the process died while running it each time")
        );
        assert!(claim(&db, by("w"), 600.0, 10.0).await.unwrap().is_none());
    }

    #[tokio::test]
    async fn a_failure_of_the_case_itself_is_charged_and_ends_the_run_of_interruptions() {
        let db = temp_db("charged").await;
        one_case_sweep(&db, "r0.3").await; // max_attempts 2
        claim(&db, by("w"), 600.0, 0.0).await.unwrap().unwrap();
        lease::recover_dead_run(&db, Case, "r1", 2, 0.0)
            .await
            .unwrap();
        let c = claim(&db, by("w"), 600.0, 0.0).await.unwrap().unwrap();
        assert!(
            fail(&db, c.id, "w", "the engine panicked", 1.0)
                .await
                .unwrap()
        );
        let (row, _) = get_case(&db, c.id).await.unwrap().unwrap();
        assert_eq!(
            (row.status.as_str(), row.attempts, row.interruptions),
            ("queued", 1, 1)
        );
        // The failure reset the row of interruptions: one more is not the second in a row.
        let c = claim(&db, by("w"), 600.0, 10.0).await.unwrap().unwrap();
        assert_eq!(c.attempts, 2);
        lease::recover_dead_run(&db, Case, "r1", 2, 10.0)
            .await
            .unwrap();
        let (row, _) = get_case(&db, c.id).await.unwrap().unwrap();
        assert_eq!(
            (row.status.as_str(), row.attempts, row.interruptions),
            ("queued", 1, 2)
        );
        // The second charged failure uses up max_attempts 2.
        let c = claim(&db, by("w"), 600.0, 10.0).await.unwrap().unwrap();
        assert!(
            fail(&db, c.id, "w", "the engine panicked", 11.0)
                .await
                .unwrap()
        );
        let (row, _) = get_case(&db, c.id).await.unwrap().unwrap();
        assert_eq!((row.status.as_str(), row.attempts), ("failed", 2));
    }
}
