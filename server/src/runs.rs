//! Server runs: which process holds a lease, and whether that process still lives.
//!
//! Each start of `serve` is a *run* with an id of its own (`<pid>-<start time, µs, hex>`).
//! The run holds an exclusive lock on `DATA/runs/<id>.lock` for as long as the process
//! lives. The kernel drops that lock when the process ends, however it ends (exit, panic,
//! `kill -9`, the OOM killer), so a run whose lock file can be locked by someone else is
//! dead, at once and for certain, with no timeout to wait for. That is what lets a restart
//! give a dead run's cases back to the queue uncharged (see `queue::lease::recover_dead_run`)
//! instead of waiting for their leases to run out and charging them an attempt.
//!
//! A power loss ends every process and every lock alike. Locks are `flock`s: sound on a
//! local file system; on NFS they depend on the server's lock manager, so keep the data
//! directory local (the embedded default), as SQLite wants anyway.
//!
//! Temporary files and directories written on behalf of a run carry its id as the last
//! dot-separated part of their name before `.tmp` (`.14.w1.<run>.tmp`), so
//! [`sweep_temporaries`] can tell a dead writer's leftovers from a live writer's work.

use std::fs::{File, TryLockError};
use std::io;
use std::path::{Path, PathBuf};
use std::time::Duration;

use crate::queue::{self, JobKind, lease};

/// The directory of the runs' lock files inside a data directory.
const RUNS_DIR: &str = "runs";

/// A temporary whose writer has no lock file at all (a CLI run writing packings into the
/// data directory, or a file of an older version) is removed only once it is this old: a
/// write in progress never takes that long between two touches of the file.
const UNOWNED_TEMPORARY_AGE: Duration = Duration::from_secs(60);

/// This process's run: its id and the lock that proves it lives.
#[derive(Debug)]
pub struct ServerRun {
    id: String,
    data_dir: PathBuf,
    /// Held for the life of the process; never read.
    _lock: File,
}

impl ServerRun {
    /// Starts a run on `data_dir`: a new id, and its lock file created and locked.
    pub fn start(data_dir: &Path) -> io::Result<ServerRun> {
        let dir = data_dir.join(RUNS_DIR);
        std::fs::create_dir_all(&dir)?;
        let micros = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_micros());
        let id = format!("{}-{micros:x}", std::process::id());
        // Locked before it appears under its name: another server starting at this moment
        // must never see the file unlocked and take this run for dead.
        let unnamed = dir.join(format!(".{id}.lock.new"));
        let lock = File::create(&unnamed)?;
        lock.lock()?;
        std::fs::rename(&unnamed, lock_path(data_dir, &id))?;
        Ok(ServerRun {
            id,
            data_dir: data_dir.to_path_buf(),
            _lock: lock,
        })
    }

    pub fn id(&self) -> &str {
        &self.id
    }

    /// Whether run `id` of this data directory is dead. This run is alive; a run whose lock
    /// is held is alive; a run whose lock file can be locked, or is gone, is dead.
    pub fn is_dead(&self, id: &str) -> bool {
        id != self.id && liveness(&self.data_dir, id) != Liveness::Alive
    }

    /// Removes the lock files of dead runs (once nothing refers to them any more).
    pub fn remove_dead_locks(&self) {
        let Ok(entries) = std::fs::read_dir(self.data_dir.join(RUNS_DIR)) else {
            return;
        };
        for e in entries.flatten() {
            let name = e.file_name().to_string_lossy().into_owned();
            if let Some(id) = name.strip_suffix(".lock")
                && self.is_dead(id)
            {
                let _ = std::fs::remove_file(e.path());
            }
        }
    }
}

/// Gives back the running jobs of every server run that has died, cases uncharged (see
/// [`crate::queue::lease::recover_dead_run`]); returns the cases' ids. Cheap: one query, and a lock
/// attempt per run that holds leases.
pub async fn recover_dead_runs(
    db: &crate::queue::Db,
    me: &ServerRun,
    max_in_row: i64,
) -> Result<Vec<i64>, sqlx::Error> {
    let mut ids = Vec::new();
    for run in lease::leased_runs(db).await? {
        if !me.is_dead(&run) {
            continue;
        }
        for kind in JobKind::ALL {
            let back = lease::recover_dead_run(db, kind, &run, max_in_row, queue::now()).await?;
            if back.is_empty() {
                continue;
            }
            match kind {
                JobKind::Case => {
                    tracing::warn!(
                        run,
                        cases = ?back,
                        "the process running these cases died: back in the queue, attempts \
                         not charged"
                    );
                    ids.extend(back);
                }
                JobKind::Calibration => tracing::warn!(
                    run,
                    calibrations = ?back,
                    "the process running these calibrations died: back in the queue"
                ),
            }
        }
    }
    Ok(ids)
}

fn lock_path(data_dir: &Path, id: &str) -> PathBuf {
    data_dir.join(RUNS_DIR).join(format!("{id}.lock"))
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Liveness {
    Alive,
    Dead,
    /// No lock file: the writer never had one, or its file was already removed.
    Unknown,
}

fn liveness(data_dir: &Path, id: &str) -> Liveness {
    // Run ids are `<digits>-<hex>`: anything else (a path, say) is no run of ours.
    let well_formed = !id.is_empty() && id.chars().all(|c| c.is_ascii_alphanumeric() || c == '-');
    if !well_formed {
        return Liveness::Unknown;
    }
    let Ok(file) = File::open(lock_path(data_dir, id)) else {
        return Liveness::Unknown;
    };
    // Our own `flock` on a second open file is refused too, so this run reads as alive.
    match file.try_lock() {
        Ok(()) => Liveness::Dead,
        Err(TryLockError::WouldBlock) => Liveness::Alive,
        // Locks unsupported here: assume alive, the lease expiry still applies.
        Err(TryLockError::Error(_)) => Liveness::Alive,
    }
}

pub use mudcrack_store::temporary::name as temporary_name;
use mudcrack_store::temporary::run_of as temporary_run;

/// Removes the temporaries (`.*.tmp`, files or directories) in `dir` that no live run is
/// writing: those of dead runs at once, those without a run's lock file once they are older
/// than a minute. Returns the paths removed; each is logged.
pub fn sweep_temporaries(dir: &Path, data_dir: &Path, me: &ServerRun) -> Vec<PathBuf> {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return Vec::new();
    };
    let mut removed = Vec::new();
    for e in entries.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        if !(name.starts_with('.') && name.ends_with(".tmp")) {
            continue;
        }
        let stale = match temporary_run(&name) {
            Some(run) if run == me.id() => false,
            Some(run) => match liveness(data_dir, run) {
                Liveness::Alive => false,
                Liveness::Dead => true,
                Liveness::Unknown => older_than(&e.path(), UNOWNED_TEMPORARY_AGE),
            },
            None => older_than(&e.path(), UNOWNED_TEMPORARY_AGE),
        };
        if !stale {
            continue;
        }
        let path = e.path();
        let gone = if path.is_dir() {
            std::fs::remove_dir_all(&path)
        } else {
            std::fs::remove_file(&path)
        };
        match gone {
            Ok(()) => {
                tracing::info!(path = %path.display(), "removed a killed attempt's temporary");
                removed.push(path);
            }
            Err(err) => tracing::warn!(path = %path.display(), error = %err, "cannot remove"),
        }
    }
    removed
}

fn older_than(path: &Path, age: Duration) -> bool {
    std::fs::symlink_metadata(path)
        .and_then(|m| m.modified())
        .ok()
        .and_then(|t| t.elapsed().ok())
        .is_some_and(|a| a > age)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("mudcrack-runs-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn a_run_is_alive_while_its_lock_is_held_and_dead_once_dropped() {
        let data = scratch("alive");
        let me = ServerRun::start(&data).unwrap();
        let other = ServerRun::start(&data).unwrap();
        let other_id = other.id().to_string();
        assert_ne!(me.id(), other_id);
        assert!(!me.is_dead(me.id()));
        assert!(!me.is_dead(&other_id), "its lock is held");
        // Dropping the run closes its file: the lock goes, as it would when the process died.
        drop(other);
        assert!(me.is_dead(&other_id));
        assert!(
            me.is_dead("123-abc"),
            "a run with no lock file is not alive"
        );
        me.remove_dead_locks();
        assert!(!lock_path(&data, &other_id).exists());
        assert!(lock_path(&data, me.id()).exists());
        drop(me);
        std::fs::remove_dir_all(&data).unwrap();
    }

    #[test]
    fn temporaries_of_dead_runs_go_and_those_of_live_runs_stay() {
        let data = scratch("temps");
        let dir = data.join("cases");
        std::fs::create_dir_all(&dir).unwrap();
        let me = ServerRun::start(&data).unwrap();
        let live = ServerRun::start(&data).unwrap();
        let dead = ServerRun::start(&data).unwrap();
        let dead_id = dead.id().to_string();
        drop(dead);
        for run in [me.id(), live.id(), dead_id.as_str()] {
            std::fs::create_dir_all(dir.join(temporary_name("7.w0", run))).unwrap();
        }
        // No lock file and new: a writer we cannot see may be busy with it.
        std::fs::write(dir.join(".9.unknown.tmp"), b"x").unwrap();
        std::fs::write(dir.join("keep.json"), b"{}").unwrap();
        let removed = sweep_temporaries(&dir, &data, &me);
        assert_eq!(removed, vec![dir.join(temporary_name("7.w0", &dead_id))]);
        assert!(dir.join(temporary_name("7.w0", me.id())).exists());
        assert!(dir.join(temporary_name("7.w0", live.id())).exists());
        assert!(dir.join(".9.unknown.tmp").exists());
        assert!(dir.join("keep.json").exists());
        drop((me, live));
        std::fs::remove_dir_all(&data).unwrap();
    }

    #[test]
    fn the_run_is_the_last_part_of_a_temporarys_name() {
        assert_eq!(
            temporary_run(".14.w1.20201-662c1cb.tmp"),
            Some("20201-662c1cb")
        );
        assert_eq!(temporary_run(".key.tmp"), None);
        assert_eq!(temporary_run("14.tmp"), None);
        assert_eq!(temporary_run(".x.tmp.bak"), None);
    }
}
