//! The lease a worker holds on a job while it runs it, written once for both kinds of job:
//! cases (rows of `jobs`) and calibrations (rows of `calibrations`).
//!
//! A claim sets `status = 'running'`, the owner (a worker of one server run), the run, and
//! an expiry that the worker renews ([`renew`]) at least every third of the lease. Every
//! write of the worker is fenced by `id = ? AND lease_owner = ? AND status = 'running'`;
//! `false` back from a fenced write means the lease is lost (cancelled, reaped, recovered),
//! and the worker stops and writes nothing. A lease ends in one of three ways besides the
//! job's own end, each the same for both kinds:
//! - [`release`]: the worker gives the job back (its service is shutting down, or the
//!   job's results found no room on the disk);
//! - [`recover_dead_run`]: the process that held it died, which its run's lock file tells at
//!   once (the service's `runs`); the job goes back uncharged;
//! - [`reap`]: the lease ran out while its process lives (a hung engine, a stalled disk).
//!
//! What differs between the kinds is only what each of these does to the job's own counters:
//! a case counts attempts and interruptions (and fails when they are used up), a calibration
//! starts its rounds again. That is [`JobKind`]'s part.
//!
//! Why one lease over two tables rather than calibrations as rows of `jobs`: a case row is a
//! scene of a sweep (sweep, point, replicate, scene hash, a result directory reused by its
//! twins), a calibration is a search over many tensile tests with a result of its own. Folding
//! them into one table would leave half the columns null for each kind and every case query
//! filtering the other kind out; the part they share is the lease, so the lease is shared.

use sqlx::Row;

use super::Db;

/// Ends a job's lease-renewing task when dropped: the task watches the flag, and the guard
/// sets it when the job's work ends, a panic's unwinding included.
#[derive(Debug)]
pub struct StopRenewal(pub std::sync::Arc<std::sync::atomic::AtomicBool>);

impl Drop for StopRenewal {
    fn drop(&mut self) {
        self.0.store(true, std::sync::atomic::Ordering::SeqCst);
    }
}

/// The two kinds of job a worker leases.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JobKind {
    Case,
    Calibration,
}

impl JobKind {
    pub const ALL: [JobKind; 2] = [JobKind::Case, JobKind::Calibration];

    fn table(self) -> &'static str {
        match self {
            JobKind::Case => "jobs",
            JobKind::Calibration => "calibrations",
        }
    }

    /// What a release does to the job besides ending the lease: a case's attempt is not
    /// charged, a calibration starts its rounds again.
    fn released(self) -> &'static str {
        match self {
            JobKind::Case => "status = 'queued', attempts = max(attempts - 1, 0), progress = 0",
            JobKind::Calibration => "status = 'queued', started_at = NULL, rounds = 0",
        }
    }

    /// The whole SET of a job whose process died, the lease's end included. A case binds
    /// `?2` the most interruptions in a row, `?3` the time, `?4` its last error (see
    /// [`INTERRUPTED_SET`]); a calibration binds `?2` its last error.
    fn interrupted(self) -> &'static str {
        match self {
            JobKind::Case => INTERRUPTED_SET,
            JobKind::Calibration => {
                "status = 'queued', started_at = NULL, rounds = 0, last_error = ?2, \
                 lease_owner = NULL, lease_expires = NULL, lease_run = NULL"
            }
        }
    }

    /// What an expired lease does to the job: `?1` is the time. A case's attempt is charged
    /// (it may have hung the worker), a calibration starts again.
    fn expired(self) -> &'static str {
        match self {
            JobKind::Case => {
                "status = CASE WHEN attempts >= max_attempts THEN 'failed' ELSE 'queued' END, \
                 finished_at = CASE WHEN attempts >= max_attempts THEN ?1 ELSE NULL END, \
                 last_error = 'lease expired (worker lost)', interruptions_in_row = 0"
            }
            JobKind::Calibration => {
                "status = 'queued', started_at = NULL, rounds = 0, \
                 last_error = 'lease expired (worker lost)'"
            }
        }
    }
}

/// The lease columns, cleared when a lease ends. `lease_run` too: a case given back still
/// naming its last server run would be taken for that run's when it is found dead, even
/// while a Slurm task runs it (see `slurm::claim_batch`).
const ENDED: &str = "lease_owner = NULL, lease_expires = NULL, lease_run = NULL";

/// The assignments of an interrupted attempt of a case, shared with the Slurm executor's node
/// failures: `?2` is the most interruptions in a row, `?3` the time, `?4` the last error of
/// a case that goes back to the queue. The claim's `attempts + 1` is undone. SQLite
/// evaluates every SET expression on the row as it was, so `interruptions_in_row + 1` is the
/// count including this interruption throughout.
pub(crate) const INTERRUPTED_SET: &str = "\
    interruptions = interruptions + 1, \
    interruptions_in_row = interruptions_in_row + 1, \
    attempts = max(attempts - 1, 0), \
    status = CASE WHEN interruptions_in_row + 1 >= ?2 THEN 'failed' ELSE 'queued' END, \
    finished_at = CASE WHEN interruptions_in_row + 1 >= ?2 THEN ?3 ELSE NULL END, \
    last_error = CASE WHEN interruptions_in_row + 1 >= ?2 \
        THEN 'interrupted ' || (interruptions_in_row + 1) || \
             ' times: the process died while running it each time' \
        ELSE ?4 END, \
    run_after = ?3, progress = 0, lease_owner = NULL, lease_expires = NULL, lease_run = NULL";

/// The last error of a case given back to the queue by an interruption.
pub const INTERRUPTED: &str =
    "interrupted: the process running it died (not counted as an attempt)";

/// The last error of a calibration given back to the queue by an interruption.
const CALIBRATION_INTERRUPTED: &str =
    "interrupted: the process running it died (started again from round 1)";

/// Renews the lease on job `id` of worker `owner` until `now + lease_secs`, recording a
/// case's progress (a calibration counts its rounds instead); `false` when the lease is lost.
pub async fn renew(
    db: &Db,
    kind: JobKind,
    id: i64,
    owner: &str,
    lease_secs: f64,
    now: f64,
    progress: Option<f64>,
) -> Result<bool, sqlx::Error> {
    // A calibration has no progress column: it counts its rounds.
    let progress = progress.filter(|_| kind == JobKind::Case);
    let progress_set = if progress.is_some() {
        ", progress = ?5"
    } else {
        ""
    };
    let sql = format!(
        "UPDATE {} SET heartbeat_at = ?1, lease_expires = ?1 + ?2{progress_set} \
         WHERE id = ?3 AND lease_owner = ?4 AND status = 'running'",
        kind.table()
    );
    let query = sqlx::query(sqlx::AssertSqlSafe(sql))
        .bind(now)
        .bind(lease_secs)
        .bind(id)
        .bind(owner);
    let query = match progress {
        Some(p) => query.bind(p),
        None => query,
    };
    let r = query.execute(db).await?;
    Ok(r.rows_affected() == 1)
}

/// Gives a running job back to the queue, uncharged: its worker is shutting down, or could
/// not write the job's results for want of disk space (`reason` then becomes its last
/// error). `false` if the worker no longer held it.
pub async fn release(
    db: &Db,
    kind: JobKind,
    id: i64,
    owner: &str,
    reason: Option<&str>,
) -> Result<bool, sqlx::Error> {
    let sql = format!(
        "UPDATE {} SET {}, {ENDED}, last_error = coalesce(?3, last_error) \
         WHERE id = ?1 AND lease_owner = ?2 AND status = 'running'",
        kind.table(),
        kind.released()
    );
    let r = sqlx::query(sqlx::AssertSqlSafe(sql))
        .bind(id)
        .bind(owner)
        .bind(reason)
        .execute(db)
        .await?;
    Ok(r.rows_affected() == 1)
}

/// Jobs whose lease expired, back to the queue (a case whose attempts are used up fails);
/// returns their ids.
///
/// This charges a case's attempt: it is meant for a worker that lives but stopped renewing
/// (a hung engine, a stalled disk). The leases of a process that died are given back
/// uncharged by [`recover_dead_run`] first, as soon as the death is known.
pub async fn reap(db: &Db, kind: JobKind, now: f64) -> Result<Vec<i64>, sqlx::Error> {
    let sql = format!(
        "UPDATE {} SET {}, {ENDED} WHERE status = 'running' AND lease_expires < ?1 RETURNING id",
        kind.table(),
        kind.expired()
    );
    let rows = sqlx::query(sqlx::AssertSqlSafe(sql))
        .bind(now)
        .fetch_all(db)
        .await?;
    Ok(rows.iter().map(|r| r.get(0)).collect())
}

/// The server runs whose workers hold leases, of either kind of job.
pub async fn leased_runs(db: &Db) -> Result<Vec<String>, sqlx::Error> {
    let rows = sqlx::query(
        "SELECT lease_run FROM jobs WHERE status = 'running' AND lease_run IS NOT NULL \
         UNION \
         SELECT lease_run FROM calibrations WHERE status = 'running' AND lease_run IS NOT NULL \
         ORDER BY 1",
    )
    .fetch_all(db)
    .await?;
    Ok(rows.iter().map(|r| r.get(0)).collect())
}

/// Gives back the running jobs of the dead server run `run`: each attempt was cut short by
/// the death of its process. A case's attempt is not charged (the claim's `attempts + 1` is
/// undone) and it is claimable at once; its interruption is counted, and at `max_in_row`
/// interruptions in a row it fails instead, since a case that kills its process every time
/// would otherwise be retried for ever. A calibration starts again. Returns the ids.
pub async fn recover_dead_run(
    db: &Db,
    kind: JobKind,
    run: &str,
    max_in_row: i64,
    now: f64,
) -> Result<Vec<i64>, sqlx::Error> {
    let sql = format!(
        "UPDATE {} SET {} WHERE status = 'running' AND lease_run = ?1 RETURNING id",
        kind.table(),
        kind.interrupted()
    );
    let query = sqlx::query(sqlx::AssertSqlSafe(sql)).bind(run);
    let query = match kind {
        JobKind::Case => query.bind(max_in_row.max(1)).bind(now).bind(INTERRUPTED),
        JobKind::Calibration => query.bind(CALIBRATION_INTERRUPTED),
    };
    let rows = query.fetch_all(db).await?;
    Ok(rows.iter().map(|r| r.get(0)).collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::temp_db;
    use crate::{CaseStatus, calibrations};

    async fn status(db: &Db, id: i64) -> (CaseStatus, i64, Option<String>) {
        let (row, _, _) = calibrations::get(db, id).await.unwrap().unwrap();
        (row.status, row.rounds, row.last_error)
    }

    // A calibration's lease behaves as a case's: renewed while held, refused once lost,
    // reaped when it runs out, given back at once when its run dies.
    #[tokio::test]
    async fn a_calibration_holds_the_same_lease_as_a_case() {
        let db = temp_db("lease-calibration").await;
        let cal = JobKind::Calibration;
        let id = calibrations::create(&db, "c", "{}", 0.0).await.unwrap();
        let (got, _) = calibrations::claim(&db, "r1", "a", 10.0, 100.0)
            .await
            .unwrap()
            .unwrap();
        assert_eq!(got, id);
        assert!(calibrations::round_done(&db, id, "a", 2).await.unwrap());
        // Renewed at 105: holds until 115, so nothing is reaped at 112.
        assert!(
            renew(&db, cal, id, "a", 10.0, 105.0, Some(0.5))
                .await
                .unwrap()
        );
        assert!(reap(&db, cal, 112.0).await.unwrap().is_empty());
        assert!(!renew(&db, cal, id, "b", 10.0, 106.0, None).await.unwrap());
        assert_eq!(leased_runs(&db).await.unwrap(), vec!["r1".to_string()]);
        // Expired at 115: back in the queue, rounds from the start; the old worker's writes
        // are refused.
        assert_eq!(reap(&db, cal, 116.0).await.unwrap(), vec![id]);
        let (s, rounds, error) = status(&db, id).await;
        assert_eq!((s, rounds), (CaseStatus::Queued, 0));
        assert_eq!(error.as_deref(), Some("lease expired (worker lost)"));
        assert!(!renew(&db, cal, id, "a", 10.0, 117.0, None).await.unwrap());
        assert!(!calibrations::round_done(&db, id, "a", 3).await.unwrap());
        // Claimed by run r2, whose process dies: given back at once, not waiting for expiry.
        calibrations::claim(&db, "r2", "b", 600.0, 120.0)
            .await
            .unwrap()
            .unwrap();
        assert!(
            recover_dead_run(&db, cal, "r1", 5, 121.0)
                .await
                .unwrap()
                .is_empty()
        );
        assert_eq!(
            recover_dead_run(&db, cal, "r2", 5, 121.0).await.unwrap(),
            vec![id]
        );
        let (s, _, error) = status(&db, id).await;
        assert_eq!(s, CaseStatus::Queued);
        assert_eq!(error.as_deref(), Some(CALIBRATION_INTERRUPTED));
        assert!(leased_runs(&db).await.unwrap().is_empty());
        // Claimed again and released on shutdown: queued, its lease gone.
        calibrations::claim(&db, "r3", "c", 10.0, 130.0)
            .await
            .unwrap()
            .unwrap();
        assert!(!release(&db, cal, id, "a", None).await.unwrap());
        assert!(release(&db, cal, id, "c", Some("full")).await.unwrap());
        assert_eq!(status(&db, id).await.0, CaseStatus::Queued);
        assert_eq!(status(&db, id).await.2.as_deref(), Some("full"));
        assert!(reap(&db, cal, 1e9).await.unwrap().is_empty());
    }
}
