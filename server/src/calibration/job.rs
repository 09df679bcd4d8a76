//! A calibration job on a worker of the pool: claimed from the `calibrations` table, run on
//! the engine's threads, its files written to `DIR/calibrations/<id>` (under a temporary
//! name, then renamed) before it is marked ended. A cancel through the API or a shutdown
//! stops the engine within a second; on shutdown the job goes back to the queue, and if the
//! process dies the next run's recovery gives it back (see [`crate::runs`]). The job holds
//! the lease a case holds ([`crate::queue::lease`]), renewed by the watch below.

use std::panic::AssertUnwindSafe;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use mudcrack_engine::Control;
use mudcrack_engine::calibrate::{Calibration, CalibrationError, calibrate};

use super::CalibrationSpec;
use crate::disk;
use crate::queue::calibrations as sql;
use crate::queue::lease::{self, JobKind};
use crate::queue::{self, CaseStatus, Db};
use mudcrack_store::packings::PackingDir;

/// A calibration's directory, relative to the data directory.
pub fn calibration_dir(id: i64) -> PathBuf {
    Path::new("calibrations").join(id.to_string())
}

/// What a worker lends a calibration job.
#[derive(Debug)]
pub struct Worker<'a> {
    pub db: &'a Db,
    pub rt: &'a tokio::runtime::Handle,
    pub engine: &'a rayon::ThreadPool,
    pub data_dir: &'a Path,
    pub run: &'a str,
    pub owner: &'a str,
    /// Lease length, s (the service's, as for cases).
    pub lease_secs: f64,
    pub shutdown: &'a Arc<AtomicBool>,
    /// Where a write that finds the disk full says so (the reaper then waits).
    pub disk: &'a disk::DiskWatch,
}

/// Claims the oldest queued calibration and runs it to its end; `false` if none was queued.
pub fn claim_and_run(w: &Worker) -> Result<bool, sqlx::Error> {
    let Some((id, spec)) =
        w.rt.block_on(sql::claim(w.db, w.run, w.owner, w.lease_secs, queue::now()))?
    else {
        return Ok(false);
    };
    let span = tracing::info_span!("calibration", id);
    let _enter = span.enter();
    tracing::info!("running");
    // A panic anywhere in the job (the engine, the plot, the files) ends it as failed; the
    // worker thread lives on.
    if std::panic::catch_unwind(AssertUnwindSafe(|| run(w, id, &spec))).is_err() {
        end(
            w,
            id,
            CaseStatus::Failed,
            None,
            Some("the calibration panicked"),
        );
    }
    Ok(true)
}

fn run(w: &Worker, id: i64, spec: &str) {
    let resolved = match CalibrationSpec::parse(spec.as_bytes()).and_then(|s| s.resolve()) {
        Ok(r) => r,
        Err(e) => {
            let why = format!("stored spec is invalid: {}: {}", e.field, e.reason);
            return end(w, id, CaseStatus::Failed, None, Some(&why));
        }
    };
    let cancel = Arc::new(AtomicBool::new(false));
    let finished = Arc::new(AtomicBool::new(false));
    // Ends the watch below when this function returns, a panic's unwinding included.
    let _stop_watch = lease::StopRenewal(finished.clone());
    // Every 200 ms a shutdown stops the engine; the lease is renewed as a case's is, at least
    // every third of it and once a second, and a lost one (a cancel through the API, an
    // expiry) stops the engine too.
    let watch = w.rt.spawn({
        let (db, owner, lease_secs) = (w.db.clone(), w.owner.to_string(), w.lease_secs);
        let disk = w.disk.clone();
        let (cancel, finished, shutdown) = (cancel.clone(), finished.clone(), w.shutdown.clone());
        async move {
            let tick = Duration::from_millis(200);
            let every = Duration::from_secs_f64((lease_secs / 3.0).clamp(0.2, 1.0));
            let mut since = Duration::ZERO;
            while !finished.load(Ordering::SeqCst) {
                tokio::time::sleep(tick).await;
                since += tick;
                if shutdown.load(Ordering::SeqCst) {
                    cancel.store(true, Ordering::SeqCst);
                }
                if since < every {
                    continue;
                }
                since = Duration::ZERO;
                let renewed = lease::renew(
                    &db,
                    JobKind::Calibration,
                    id,
                    &owner,
                    lease_secs,
                    queue::now(),
                    None,
                );
                match renewed.await {
                    Ok(false) => cancel.store(true, Ordering::SeqCst),
                    Err(e) if disk::sqlx_is_full(&e) => disk.note_full(),
                    _ => {}
                }
            }
        }
    });
    let packings = PackingDir::for_run(w.data_dir.join("packings"), w.run);
    let ctrl = Control {
        cancel: Some(&cancel),
        progress: None,
        packings: Some(&packings),
    };
    let mut rounds = 0;
    let result = w.engine.install(|| {
        calibrate(
            &resolved.scene,
            &resolved.targets,
            &resolved.options,
            &ctrl,
            &mut |it| {
                rounds += 1;
                tracing::info!(round = it.index, worst = it.worst_residual, "round done");
                let _ = w.rt.block_on(sql::round_done(w.db, id, w.owner, rounds));
            },
        )
    });
    finished.store(true, Ordering::SeqCst);
    let _ = w.rt.block_on(watch);
    match result {
        Err(CalibrationError::Cancelled) if w.shutdown.load(Ordering::SeqCst) => {
            let released = retried(w, || {
                lease::release(w.db, JobKind::Calibration, id, w.owner, None)
            });
            match released {
                Ok(_) => tracing::info!("shutting down: calibration back in the queue"),
                Err(e) => tracing::error!(error = %e, "cannot release the calibration"),
            }
        }
        Err(CalibrationError::Cancelled) => tracing::info!("cancelled: nothing written"),
        Err(e) => end(w, id, CaseStatus::Failed, None, Some(&e.to_string())),
        Ok(cal) => {
            let json = match serde_json::to_string(&cal) {
                Ok(j) => j,
                Err(e) => return end(w, id, CaseStatus::Failed, None, Some(&e.to_string())),
            };
            let rel = calibration_dir(id);
            let target = w.data_dir.join(&rel);
            let tmp = target.with_file_name(crate::runs::temporary_name(&id.to_string(), w.run));
            // A full disk costs the calibration nothing: its result waits in memory for
            // space, its lease renewed meanwhile (a cancel ends the wait).
            let mut told = false;
            let written = loop {
                let written = write_files(&tmp, &target, &cal);
                match &written {
                    Err(e) if e.disk_full && !w.shutdown.load(Ordering::SeqCst) => {
                        w.disk.note_full();
                        if !told {
                            tracing::warn!(error = %e.text, "no space for the files: waiting");
                            told = true;
                        }
                        std::thread::sleep(Duration::from_secs(1));
                        let renewed = w.rt.block_on(lease::renew(
                            w.db,
                            JobKind::Calibration,
                            id,
                            w.owner,
                            w.lease_secs,
                            queue::now(),
                            None,
                        ));
                        if matches!(renewed, Ok(false)) {
                            tracing::info!("cancelled while waiting for space: nothing written");
                            return;
                        }
                    }
                    _ => break written,
                }
            };
            match written {
                Ok(()) => {}
                Err(e) if e.disk_full => {
                    // Shutting down with the disk still full: back in the queue.
                    let reason = format!("the disk was full ({}): given back", e.text);
                    let _ = w.rt.block_on(lease::release(
                        w.db,
                        JobKind::Calibration,
                        id,
                        w.owner,
                        Some(&reason),
                    ));
                    return;
                }
                Err(e) => {
                    let why = format!("cannot write the calibration's files: {}", e.text);
                    return end(w, id, CaseStatus::Failed, Some(&json), Some(&why));
                }
            }
            if cal.converged {
                end(w, id, CaseStatus::Done, Some(&json), None);
            } else {
                let why = format!(
                    "the targets were not met within {} % in {} rounds; the best fit (round {}) \
                     misses by {:.2} %",
                    100.0 * cal.options.tolerance,
                    cal.iterations.len(),
                    cal.best,
                    100.0 * cal.fitted().worst_residual
                );
                end(w, id, CaseStatus::Failed, Some(&json), Some(&why));
            }
        }
    }
}

/// Records the end of a calibration. Cancelled meanwhile: its files, if any were written,
/// are removed, so a cancelled calibration has none. Unrecordable (the database refuses
/// every try): given back to the queue if that works, so it does not stay `running`.
fn end(w: &Worker, id: i64, status: CaseStatus, result: Option<&str>, error: Option<&str>) {
    if let Some(e) = error {
        tracing::warn!(error = e, "calibration failed");
    }
    let now = queue::now();
    match retried(w, || {
        sql::finish(w.db, id, w.owner, status, result, error, now)
    }) {
        Ok(true) => tracing::info!(%status, "calibration ended"),
        Ok(false) => {
            tracing::warn!("calibration no longer held (cancelled): end not recorded");
            let _ = std::fs::remove_dir_all(w.data_dir.join(calibration_dir(id)));
        }
        Err(e) => {
            tracing::error!(error = %e, "cannot record the calibration's end; giving it back");
            let _ = w.rt.block_on(lease::release(
                w.db,
                JobKind::Calibration,
                id,
                w.owner,
                None,
            ));
        }
    }
}

/// Writes a calibration's files under `tmp` and renames them to `target`; a write cut
/// short leaves no temporary.
fn write_files(tmp: &Path, target: &Path, cal: &Calibration) -> Result<(), disk::WriteFailure> {
    let written = super::write_dir(tmp, cal).and_then(|()| {
        match std::fs::remove_dir_all(target) {
            Err(e) if e.kind() != std::io::ErrorKind::NotFound => return Err(e.into()),
            _ => {}
        }
        Ok(std::fs::rename(tmp, target)?)
    });
    written.map_err(|e| {
        let _ = std::fs::remove_dir_all(tmp);
        disk::WriteFailure::of_anyhow(&e)
    })
}

/// `op` tried up to 5 times, 0.2 s, 0.4 s, ... apart (a busy database), and every second
/// for as long as the database says the disk is full (until shutdown).
fn retried<T, F>(w: &Worker, op: impl Fn() -> F) -> Result<T, sqlx::Error>
where
    F: std::future::Future<Output = Result<T, sqlx::Error>>,
{
    let mut wait = Duration::from_millis(200);
    let mut tries = 0;
    loop {
        match w.rt.block_on(op()) {
            Ok(v) => return Ok(v),
            Err(e) if disk::sqlx_is_full(&e) && !w.shutdown.load(Ordering::SeqCst) => {
                w.disk.note_full();
                tracing::warn!(error = %e, "the database's disk is full: waiting for space");
                std::thread::sleep(Duration::from_secs(1));
            }
            Err(e) if tries >= 4 => return Err(e),
            Err(e) => {
                tracing::warn!(error = %e, "database write failed; retrying");
                std::thread::sleep(wait);
                wait *= 2;
                tries += 1;
            }
        }
    }
}
