//! Every SQL statement of the Slurm executor (tables `slurm_arrays`, `slurm_tasks`, and its
//! writes to `jobs`).
//!
//! A submitted case is held by its task: `jobs.lease_owner = "slurm:<array>:<task>"` with no
//! lease expiry (the pool's reaper never touches it; Slurm, not a heartbeat, says whether it
//! lives). Every write of a task's outcome to its case is fenced by that owner, as a
//! worker's are by its lease, and marks the task settled in the same transaction: a task's
//! end is applied once, and a cancelled or re-queued case ignores its old task.

use serde::Serialize;
use sqlx::Row;
use utoipa::ToSchema;

use crate::{Db, backoff_secs};

/// The `jobs.lease_owner` of a case held by task `task` of array row `array`.
pub fn owner(array: i64, task: i64) -> String {
    format!("slurm:{array}:{task}")
}

/// A job array the executor recorded.
#[derive(Debug, Clone)]
pub struct ArrayRow {
    pub id: i64,
    pub dir: String,
    pub array_job_id: Option<i64>,
    pub task_count: i64,
}

/// What the service makes of a Slurm task's JobState (`exec::slurm::cli::task_state` maps
/// Slurm's names onto it), stored in `slurm_tasks.state` by its snake_case name.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Serialize, serde::Deserialize, sqlx::Type, ToSchema,
)]
#[serde(rename_all = "snake_case")]
#[sqlx(rename_all = "snake_case")]
pub enum TaskState {
    Pending,
    Running,
    Completed,
    Failed,
    Cancelled,
    TimedOut,
}

impl TaskState {
    pub fn is_live(self) -> bool {
        matches!(self, TaskState::Pending | TaskState::Running)
    }
}

/// An unsettled task and what its case looks like now.
#[derive(Debug, Clone)]
pub struct OpenTask {
    pub task_index: i64,
    pub case_id: i64,
    pub state: TaskState,
    /// The case is still held by this task (not cancelled, not re-queued).
    pub still_owned: bool,
}

// One task of a case, as `GET /api/cases/{id}` shows it (schema `SlurmTask`).
#[derive(Debug, Clone, Serialize, ToSchema)]
#[schema(as = SlurmTask)]
pub struct TaskView {
    /// Slurm's array job id; null until sbatch has answered.
    #[schema(required = true)]
    pub array_job_id: Option<i64>,
    /// SLURM_ARRAY_TASK_ID.
    pub task_index: i64,
    /// `<array_job_id>_<task_index>`, as squeue and scancel name it.
    #[schema(required = true)]
    pub job_id: Option<String>,
    /// The case's attempt this task ran.
    pub attempt: i64,
    /// Slurm's JobState mapped onto the service's task states.
    pub state: TaskState,
    /// Slurm's JobState as last seen (PENDING, RUNNING, COMPLETED, FAILED, OUT_OF_MEMORY, ...).
    #[schema(required = true)]
    pub slurm_state: Option<String>,
    /// Exit status of `mudcrack run` in the task.
    #[schema(required = true)]
    pub exit_code: Option<i64>,
    #[schema(required = true)]
    pub started_at: Option<f64>,
    #[schema(required = true)]
    pub ended_at: Option<f64>,
}

fn array_row(r: &sqlx::sqlite::SqliteRow) -> ArrayRow {
    ArrayRow {
        id: r.get("id"),
        dir: r.get("dir"),
        array_job_id: r.get("array_job_id"),
        task_count: r.get("task_count"),
    }
}

/// A claimed batch: its array row and `(task index, case id, scene JSON)` per task.
#[derive(Debug)]
pub struct Batch {
    pub array: ArrayRow,
    pub tasks: Vec<(i64, i64, String)>,
}

/// Claims up to `max` queued cases into a new array row whose directory is `dir`, in one
/// transaction. A case whose identical twin (same scene hash) is already done reuses its
/// result instead; one whose twin is in flight waits; of twins queued together one goes.
/// Returns the batch (`None` when nothing was claimed) and the ids of the reused cases.
pub async fn claim_batch(
    db: &Db,
    max: usize,
    dir: &str,
    now: f64,
) -> Result<(Option<Batch>, Vec<i64>), sqlx::Error> {
    let mut tx = db.begin_with("BEGIN IMMEDIATE").await?;
    let rows = sqlx::query(
        "SELECT j.id, j.scene, j.scene_hash FROM jobs j \
         WHERE j.status = 'queued' AND j.lease_owner IS NULL AND j.run_after <= ?1 \
           AND NOT EXISTS (SELECT 1 FROM jobs r WHERE r.scene_hash = j.scene_hash \
                           AND r.id <> j.id AND (r.status = 'running' OR r.lease_owner IS NOT NULL)) \
         ORDER BY j.priority DESC, j.interruptions_in_row, j.id LIMIT ?2",
    )
    .bind(now)
    // Twins and reuses are skipped below: look a little further than `max`.
    .bind((max * 2 + 8) as i64)
    .fetch_all(&mut *tx)
    .await?;
    let mut picked: Vec<(i64, String)> = Vec::new();
    let mut hashes = std::collections::HashSet::new();
    let mut reused = Vec::new();
    for r in &rows {
        if picked.len() >= max {
            break;
        }
        let id: i64 = r.get("id");
        let hash: String = r.get("scene_hash");
        let twin = sqlx::query(
            "SELECT id, result_dir, metrics, cost FROM jobs \
             WHERE scene_hash = ? AND status = 'done' AND id <> ? AND result_dir IS NOT NULL \
             ORDER BY id LIMIT 1",
        )
        .bind(&hash)
        .bind(id)
        .fetch_optional(&mut *tx)
        .await?;
        if let Some(t) = twin {
            sqlx::query(
                "UPDATE jobs SET status = 'done', attempts = attempts + 1, started_at = ?1, \
                     finished_at = ?1, progress = 1, last_error = NULL, result_dir = ?2, \
                     metrics = ?3, cost = ?4, reused_from = ?5 WHERE id = ?6",
            )
            .bind(now)
            .bind(t.get::<String, _>("result_dir"))
            .bind(t.get::<Option<String>, _>("metrics"))
            .bind(t.get::<Option<String>, _>("cost"))
            .bind(t.get::<i64, _>("id"))
            .bind(id)
            .execute(&mut *tx)
            .await?;
            reused.push(id);
            continue;
        }
        if hashes.insert(hash) {
            picked.push((id, r.get("scene")));
        }
    }
    if picked.is_empty() {
        tx.commit().await?;
        return Ok((None, reused));
    }
    let array_id: i64 = sqlx::query(
        "INSERT INTO slurm_arrays (dir, task_count, created_at) VALUES (?, ?, ?) RETURNING id",
    )
    .bind(dir)
    .bind(picked.len() as i64)
    .bind(now)
    .fetch_one(&mut *tx)
    .await?
    .get(0);
    let mut tasks = Vec::new();
    for (k, (id, scene)) in picked.into_iter().enumerate() {
        let k = k as i64;
        let attempt: i64 = sqlx::query(
            "UPDATE jobs SET attempts = attempts + 1, lease_owner = ?1, lease_expires = NULL, \
                 lease_run = NULL, heartbeat_at = NULL, started_at = ?2, progress = 0 \
             WHERE id = ?3 RETURNING attempts",
        )
        .bind(owner(array_id, k))
        .bind(now)
        .bind(id)
        .fetch_one(&mut *tx)
        .await?
        .get(0);
        sqlx::query(
            "INSERT INTO slurm_tasks (array_id, task_index, case_id, attempt) VALUES (?, ?, ?, ?)",
        )
        .bind(array_id)
        .bind(k)
        .bind(id)
        .bind(attempt)
        .execute(&mut *tx)
        .await?;
        tasks.push((k, id, scene));
    }
    tx.commit().await?;
    let array = ArrayRow {
        id: array_id,
        dir: dir.to_string(),
        array_job_id: None,
        task_count: tasks.len() as i64,
    };
    Ok((Some(Batch { array, tasks }), reused))
}

/// The scenes of an array's tasks, to (re)write its task directories.
pub async fn array_scenes(db: &Db, array: i64) -> Result<Vec<(i64, String)>, sqlx::Error> {
    let rows = sqlx::query(
        "SELECT t.task_index, j.scene FROM slurm_tasks t JOIN jobs j ON j.id = t.case_id \
         WHERE t.array_id = ? ORDER BY t.task_index",
    )
    .bind(array)
    .fetch_all(db)
    .await?;
    Ok(rows
        .iter()
        .map(|r| (r.get("task_index"), r.get("scene")))
        .collect())
}

pub async fn set_array_job_id(
    db: &Db,
    array: i64,
    job_id: i64,
    now: f64,
) -> Result<(), sqlx::Error> {
    sqlx::query("UPDATE slurm_arrays SET array_job_id = ?, submitted_at = ? WHERE id = ?")
        .bind(job_id)
        .bind(now)
        .bind(array)
        .execute(db)
        .await?;
    Ok(())
}

/// Arrays recorded but not known to be submitted (the service died around sbatch).
pub async fn unsubmitted_arrays(db: &Db) -> Result<Vec<ArrayRow>, sqlx::Error> {
    let rows = sqlx::query(
        "SELECT id, dir, array_job_id, task_count FROM slurm_arrays \
         WHERE array_job_id IS NULL \
           AND EXISTS (SELECT 1 FROM slurm_tasks t WHERE t.array_id = slurm_arrays.id \
                       AND t.settled = 0) \
         ORDER BY id",
    )
    .fetch_all(db)
    .await?;
    Ok(rows.iter().map(array_row).collect())
}

/// The directories of arrays whose every task has ended (been settled).
pub async fn settled_array_dirs(db: &Db) -> Result<Vec<String>, sqlx::Error> {
    let rows = sqlx::query(
        "SELECT dir FROM slurm_arrays a \
         WHERE NOT EXISTS (SELECT 1 FROM slurm_tasks t WHERE t.array_id = a.id AND t.settled = 0) \
         ORDER BY id",
    )
    .fetch_all(db)
    .await?;
    Ok(rows.iter().map(|r| r.get(0)).collect())
}

/// Submitted arrays with a task whose end has not been applied yet.
pub async fn open_arrays(db: &Db) -> Result<Vec<ArrayRow>, sqlx::Error> {
    let rows = sqlx::query(
        "SELECT a.id, a.dir, a.array_job_id, a.task_count FROM slurm_arrays a \
         WHERE a.array_job_id IS NOT NULL \
           AND EXISTS (SELECT 1 FROM slurm_tasks t WHERE t.array_id = a.id AND t.settled = 0) \
         ORDER BY a.id",
    )
    .fetch_all(db)
    .await?;
    Ok(rows.iter().map(array_row).collect())
}

/// The unsettled tasks of an array, each with whether its case is still held by it.
pub async fn open_tasks(db: &Db, array: i64) -> Result<Vec<OpenTask>, sqlx::Error> {
    let rows = sqlx::query(
        "SELECT t.task_index, t.case_id, t.state, j.lease_owner, j.status FROM slurm_tasks t \
         JOIN jobs j ON j.id = t.case_id \
         WHERE t.array_id = ? AND t.settled = 0 ORDER BY t.task_index",
    )
    .bind(array)
    .fetch_all(db)
    .await?;
    Ok(rows
        .iter()
        .map(|r| {
            let idx: i64 = r.get("task_index");
            let lease: Option<String> = r.get("lease_owner");
            let status: crate::CaseStatus = r.get("status");
            OpenTask {
                task_index: idx,
                case_id: r.get("case_id"),
                state: r.get("state"),
                still_owned: lease.as_deref() == Some(owner(array, idx).as_str())
                    && status.is_open(),
            }
        })
        .collect())
}

/// Records a live (pending or running) Slurm state of a task; when it first runs, its case
/// turns `running` (started now). Returns whether the case changed.
pub async fn note_live(
    db: &Db,
    array: i64,
    task: i64,
    case: i64,
    state: TaskState,
    slurm_state: &str,
    now: f64,
) -> Result<bool, sqlx::Error> {
    let mut tx = db.begin_with("BEGIN IMMEDIATE").await?;
    sqlx::query(
        "UPDATE slurm_tasks SET state = ?1, slurm_state = ?2, \
             started_at = CASE WHEN ?1 = 'running' THEN coalesce(started_at, ?3) END \
         WHERE array_id = ?4 AND task_index = ?5 AND settled = 0",
    )
    .bind(state)
    .bind(slurm_state)
    .bind(now)
    .bind(array)
    .bind(task)
    .execute(&mut *tx)
    .await?;
    let mut changed = false;
    if state == TaskState::Running {
        changed = sqlx::query(
            "UPDATE jobs SET status = 'running', started_at = ?1 \
             WHERE id = ?2 AND lease_owner = ?3 AND status = 'queued'",
        )
        .bind(now)
        .bind(case)
        .bind(owner(array, task))
        .execute(&mut *tx)
        .await?
        .rows_affected()
            == 1;
    }
    tx.commit().await?;
    Ok(changed)
}

/// What a task's end does to its case.
#[derive(Debug, Clone)]
pub enum Outcome<'a> {
    /// Results ingested into `result_dir` (relative to the data directory).
    Done {
        result_dir: &'a str,
        metrics: &'a str,
        cost: &'a str,
    },
    /// The attempt failed: back to the queue after a backoff while attempts remain.
    Failed { error: &'a str },
    /// The task's process died through no fault of the case (its node failed, it was
    /// preempted): back to the queue at once, the attempt not charged, unless the case has
    /// now been interrupted `max_in_row` times in a row.
    Interrupted { error: &'a str, max_in_row: i64 },
    /// Cancelled in Slurm by someone else than the service: the case is cancelled.
    Cancelled { error: &'a str },
    /// The case no longer belongs to the task (cancelled or re-queued): only the task ends.
    Orphaned,
}

/// Applies a task's end: the task is settled with `state` and `exit_code`, and its case
/// updated as `outcome` says, fenced by the task's ownership, in one transaction. Returns
/// whether the case changed (false: it had been cancelled or re-queued meanwhile).
#[allow(clippy::too_many_arguments)]
pub async fn settle(
    db: &Db,
    array: i64,
    task: i64,
    case: i64,
    state: TaskState,
    slurm_state: Option<&str>,
    exit_code: Option<i64>,
    outcome: Outcome<'_>,
    now: f64,
) -> Result<bool, sqlx::Error> {
    let mut tx = db.begin_with("BEGIN IMMEDIATE").await?;
    let settled = sqlx::query(
        "UPDATE slurm_tasks SET settled = 1, state = ?1, slurm_state = coalesce(?2, slurm_state), \
             exit_code = ?3, ended_at = ?4 \
         WHERE array_id = ?5 AND task_index = ?6 AND settled = 0",
    )
    .bind(state)
    .bind(slurm_state)
    .bind(exit_code)
    .bind(now)
    .bind(array)
    .bind(task)
    .execute(&mut *tx)
    .await?
    .rows_affected();
    if settled == 0 {
        // Already applied (by an earlier tick): nothing more, ever.
        tx.commit().await?;
        return Ok(false);
    }
    let me = owner(array, task);
    let fence = "WHERE id = ? AND lease_owner = ? AND status IN ('queued', 'running')";
    let changed = match outcome {
        Outcome::Done {
            result_dir,
            metrics,
            cost,
        } => {
            let sql = format!(
                "UPDATE jobs SET status = 'done', lease_owner = NULL, finished_at = ?, \
                     progress = 1, last_error = NULL, result_dir = ?, metrics = ?, cost = ?, \
                     reused_from = NULL, interruptions_in_row = 0 {fence}"
            );
            sqlx::query(sqlx::AssertSqlSafe(sql))
                .bind(now)
                .bind(result_dir)
                .bind(metrics)
                .bind(cost)
                .bind(case)
                .bind(&me)
                .execute(&mut *tx)
                .await?
        }
        Outcome::Failed { error } => {
            // The same backoff as the pool's: 2, 4, 8 ... s after attempt 1, 2, 3 ...
            let attempts: i64 = sqlx::query("SELECT attempts FROM jobs WHERE id = ?")
                .bind(case)
                .fetch_one(&mut *tx)
                .await?
                .get(0);
            sqlx::query(
                "UPDATE jobs SET \
                     status = CASE WHEN attempts >= max_attempts THEN 'failed' ELSE 'queued' END, \
                     finished_at = CASE WHEN attempts >= max_attempts THEN ?1 ELSE NULL END, \
                     run_after = ?1 + ?2, progress = 0, lease_owner = NULL, last_error = ?3, \
                     interruptions_in_row = 0 \
                 WHERE id = ?4 AND lease_owner = ?5 AND status IN ('queued', 'running')",
            )
            .bind(now)
            .bind(backoff_secs(attempts))
            .bind(error)
            .bind(case)
            .bind(&me)
            .execute(&mut *tx)
            .await?
        }
        Outcome::Interrupted { error, max_in_row } => {
            let sql = format!(
                "UPDATE jobs SET {} \
                 WHERE id = ?1 AND lease_owner = ?5 AND status IN ('queued', 'running')",
                crate::lease::INTERRUPTED_SET
            );
            sqlx::query(sqlx::AssertSqlSafe(sql))
                .bind(case)
                .bind(max_in_row.max(1))
                .bind(now)
                .bind(error)
                .bind(&me)
                .execute(&mut *tx)
                .await?
        }
        Outcome::Cancelled { error } => {
            let sql = format!(
                "UPDATE jobs SET status = 'cancelled', lease_owner = NULL, finished_at = ?, \
                     last_error = ? {fence}"
            );
            sqlx::query(sqlx::AssertSqlSafe(sql))
                .bind(now)
                .bind(error)
                .bind(case)
                .bind(&me)
                .execute(&mut *tx)
                .await?
        }
        Outcome::Orphaned => {
            tx.commit().await?;
            return Ok(false);
        }
    };
    tx.commit().await?;
    Ok(changed.rows_affected() == 1)
}

/// The Slurm tasks that ran (or run) a case, oldest first.
pub async fn case_tasks(db: &Db, case: i64) -> Result<Vec<TaskView>, sqlx::Error> {
    let rows = sqlx::query(
        "SELECT a.array_job_id, t.task_index, t.attempt, t.state, t.slurm_state, t.exit_code, \
             t.started_at, t.ended_at \
         FROM slurm_tasks t JOIN slurm_arrays a ON a.id = t.array_id \
         WHERE t.case_id = ? ORDER BY t.array_id, t.task_index",
    )
    .bind(case)
    .fetch_all(db)
    .await?;
    Ok(rows
        .iter()
        .map(|r| {
            let array_job_id: Option<i64> = r.get("array_job_id");
            let task_index: i64 = r.get("task_index");
            TaskView {
                array_job_id,
                task_index,
                job_id: array_job_id.map(|a| format!("{a}_{task_index}")),
                attempt: r.get("attempt"),
                state: r.get("state"),
                slurm_state: r.get("slurm_state"),
                exit_code: r.get("exit_code"),
                started_at: r.get("started_at"),
                ended_at: r.get("ended_at"),
            }
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    async fn one_case(name: &str) -> crate::testing::TempDb {
        let db = crate::testing::temp_db(&format!("slurm-{name}")).await;
        crate::testing::one_case_sweep(&db, "s").await;
        db
    }

    async fn submit_and_end(db: &Db, outcome: Outcome<'_>, now: f64) -> crate::CaseRow {
        let (batch, _) = claim_batch(db, 10, "/shared/arrays/a", now).await.unwrap();
        let batch = batch.expect("the case is claimable");
        let (task, case, _) = batch.tasks[0].clone();
        assert!(
            settle(
                db,
                batch.array.id,
                task,
                case,
                TaskState::Failed,
                Some("NODE_FAIL"),
                None,
                outcome,
                now
            )
            .await
            .unwrap()
        );
        crate::get_case(db, case).await.unwrap().unwrap().0
    }

    #[tokio::test]
    async fn a_node_failure_gives_the_case_back_uncharged_and_at_once() {
        let db = one_case("node-fail").await;
        let interrupted = Outcome::Interrupted {
            error: "node failed",
            max_in_row: 2,
        };
        let row = submit_and_end(&db, interrupted.clone(), 1.0).await;
        assert_eq!(
            (row.status.as_str(), row.attempts, row.interruptions),
            ("queued", 0, 1)
        );
        assert_eq!(row.last_error.as_deref(), Some("node failed"));
        // Claimable in the same second; the second node failure in a row fails it.
        let row = submit_and_end(&db, interrupted, 1.0).await;
        assert_eq!(
            (row.status.as_str(), row.attempts, row.interruptions),
            ("failed", 0, 2)
        );
        assert_eq!(
            row.last_error.as_deref(),
            Some("interrupted 2 times: the process died while running it each time")
        );
    }

    #[tokio::test]
    async fn a_case_a_dead_server_run_gave_back_is_not_taken_from_its_slurm_task() {
        let db = one_case("dead-run").await;
        // Server run r1's worker fails an attempt: the case goes back to the queue.
        let by = crate::Claimant {
            run: "r1",
            owner: "w1",
        };
        let c = crate::claim(&db, by, 10.0, 1.0).await.unwrap().unwrap();
        assert!(crate::fail(&db, c.id, "w1", "boom", 2.0).await.unwrap());
        // A later run hands it to a Slurm task, which starts.
        let (batch, _) = claim_batch(&db, 10, "/shared/arrays/a", 100.0)
            .await
            .unwrap();
        let batch = batch.expect("the case is claimable after its backoff");
        let (task, case, _) = batch.tasks[0].clone();
        let running = note_live(
            &db,
            batch.array.id,
            task,
            case,
            TaskState::Running,
            "RUNNING",
            101.0,
        );
        assert!(running.await.unwrap());
        // r1 is found dead: nothing of it runs any more, so nothing is given back.
        assert!(crate::lease::leased_runs(&db).await.unwrap().is_empty());
        let taken = crate::lease::recover_dead_run(&db, crate::JobKind::Case, "r1", 3, 102.0);
        assert!(taken.await.unwrap().is_empty());
        let row = crate::get_case(&db, case).await.unwrap().unwrap().0;
        assert_eq!((row.status.as_str(), row.interruptions), ("running", 0));
    }

    #[tokio::test]
    async fn a_failed_task_is_charged() {
        let db = one_case("task-failed").await;
        let row = submit_and_end(
            &db,
            Outcome::Failed {
                error: "exit code 1",
            },
            1.0,
        )
        .await;
        assert_eq!(
            (row.status.as_str(), row.attempts, row.interruptions),
            ("queued", 1, 0)
        );
    }
}
