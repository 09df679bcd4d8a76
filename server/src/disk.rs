//! The data directory's free space, and the errors that say a disk is full.
//!
//! A full disk is not the case's fault: a write that fails for want of space hands the case
//! back to the queue uncharged, as the death of its process does, and the workers claim
//! nothing while the free space is below a floor (`serve --min-free-mib`), resuming by
//! themselves when space returns. `/api/health` reports the free space and says `degraded`
//! while it is low.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

/// For this long after a write found the disk full, the space counts as low whatever the
/// floor says (with `--min-free-mib 0`, a quota, or a disk that fills between two checks), s.
/// Each case given back in a row for want of room doubles it, up to [`FULL_MEMORY_MAX_SECS`]:
/// where `statvfs` shows room that a write does not get (a quota, a floor smaller than one
/// case's files), a case is not recomputed every few seconds.
const FULL_MEMORY_SECS: f64 = 5.0;
const FULL_MEMORY_MAX_SECS: f64 = 300.0;

/// `serve --min-free-mib` unless given: room for a few dozen full-size cases (a baseline
/// case's directory holds 5-10 MB) and for SQLite's write-ahead log (a few MB).
pub const DEFAULT_MIN_FREE_MIB: u64 = 256;

/// The free space of a data directory against its floor.
#[derive(Debug, Clone)]
pub struct DiskWatch {
    dir: PathBuf,
    floor_bytes: u64,
    /// When a write last found the disk full (unix s, as f64 bits; 0: never).
    full_at: Arc<AtomicU64>,
    /// Cases given back for want of room since one was last written.
    no_room_in_row: Arc<AtomicU64>,
}

/// What [`DiskWatch::check`] found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Space {
    /// Bytes an unprivileged writer may still use; `None` when the file system does not say.
    pub free_bytes: Option<u64>,
    pub floor_bytes: u64,
    /// A write found the disk full within the last few seconds.
    pub recently_full: bool,
}

impl Space {
    /// Below the floor, or a write just found the disk full: workers claim nothing.
    pub fn is_low(&self) -> bool {
        self.recently_full || self.free_bytes.is_some_and(|f| f < self.floor_bytes)
    }
}

impl DiskWatch {
    pub fn new(dir: &Path, floor_bytes: u64) -> DiskWatch {
        DiskWatch {
            dir: dir.to_path_buf(),
            floor_bytes,
            full_at: Arc::new(AtomicU64::new(0)),
            no_room_in_row: Arc::new(AtomicU64::new(0)),
        }
    }

    /// Records that a case's results found no room (it is given back): as [`Self::note_full`],
    /// and the wait before the next claim doubles.
    pub fn note_no_room(&self) {
        self.no_room_in_row.fetch_add(1, Ordering::Relaxed);
        self.note_full();
    }

    /// Records that a case's results were written: the wait is short again.
    pub fn note_room(&self) {
        self.no_room_in_row.store(0, Ordering::Relaxed);
    }

    /// Records that a write found the disk full.
    pub fn note_full(&self) {
        self.full_at
            .store(crate::queue::now().to_bits(), Ordering::Relaxed);
    }

    /// The directory watched.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The free space now (one `statvfs`, microseconds).
    pub fn check(&self) -> Space {
        let free_bytes = rustix::fs::statvfs(&self.dir)
            .ok()
            .map(|s| s.f_bavail.saturating_mul(s.f_frsize));
        let full_at = f64::from_bits(self.full_at.load(Ordering::Relaxed));
        let in_row = self.no_room_in_row.load(Ordering::Relaxed).min(16) as i32;
        let memory = (FULL_MEMORY_SECS * 2f64.powi((in_row - 1).max(0))).min(FULL_MEMORY_MAX_SECS);
        Space {
            free_bytes,
            floor_bytes: self.floor_bytes,
            recently_full: full_at > 0.0 && crate::queue::now() - full_at < memory,
        }
    }
}

/// A write that failed: what went wrong, and whether for want of space (then the job waits
/// or goes back uncharged instead of failing).
#[derive(Debug)]
pub struct WriteFailure {
    pub text: String,
    pub disk_full: bool,
}

impl WriteFailure {
    /// An I/O error, described by `text`.
    pub fn io(text: String, e: &std::io::Error) -> WriteFailure {
        WriteFailure {
            text,
            disk_full: io_is_full(e),
        }
    }

    /// A failure that has nothing to do with space.
    pub fn other(text: String) -> WriteFailure {
        WriteFailure {
            text,
            disk_full: false,
        }
    }

    /// A failure of a case directory's writers: Parquet's and the PNG encoder's errors carry
    /// the OS's only as text.
    pub fn of_results(e: &mudcrack_store::results::ResultsError) -> WriteFailure {
        use mudcrack_store::results::ResultsError;
        let text = e.to_string();
        let disk_full = match e {
            ResultsError::Io { source, .. } => io_is_full(source),
            ResultsError::Format { .. } => text_says_full(&text),
        };
        WriteFailure { text, disk_full }
    }

    /// An `anyhow` chain: full if any I/O error in it, or its text, says so.
    pub fn of_anyhow(e: &anyhow::Error) -> WriteFailure {
        let text = format!("{e:#}");
        let disk_full = e
            .chain()
            .any(|c| c.downcast_ref::<std::io::Error>().is_some_and(io_is_full))
            || text_says_full(&text);
        WriteFailure { text, disk_full }
    }
}

/// Whether an I/O error says the disk is full (ENOSPC) or a quota is used up (EDQUOT).
pub fn io_is_full(e: &std::io::Error) -> bool {
    const ENOSPC: i32 = 28;
    const EDQUOT: i32 = 122;
    e.kind() == std::io::ErrorKind::StorageFull
        || e.kind() == std::io::ErrorKind::QuotaExceeded
        || matches!(e.raw_os_error(), Some(ENOSPC | EDQUOT))
}

/// Whether a database error says the disk is full: SQLite's SQLITE_FULL (code 13, "database
/// or disk is full", also given for a full write-ahead log), or the OS's ENOSPC under it.
pub fn sqlx_is_full(e: &sqlx::Error) -> bool {
    const SQLITE_FULL: &str = "13";
    match e {
        sqlx::Error::Database(d) => {
            // Extended result codes keep the primary code in the low byte.
            let primary = d
                .code()
                .and_then(|c| c.parse::<i64>().ok())
                .map(|c| (c & 0xff).to_string());
            primary.as_deref() == Some(SQLITE_FULL) || text_says_full(d.message())
        }
        sqlx::Error::Io(io) => io_is_full(io),
        other => text_says_full(&other.to_string()),
    }
}

/// Whether an error's text says the disk is full: for errors that carry the OS's error only
/// as text (Parquet and PNG writers wrap it so).
pub fn text_says_full(s: &str) -> bool {
    s.contains("No space left on device")
        || s.contains("os error 28")
        || s.contains("Disk quota exceeded")
        || s.contains("os error 122")
        || s.contains("database or disk is full")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_full_disk_is_told_from_other_errors() {
        assert!(io_is_full(&std::io::Error::from_raw_os_error(28)));
        assert!(io_is_full(&std::io::Error::from(
            std::io::ErrorKind::StorageFull
        )));
        assert!(!io_is_full(&std::io::Error::from_raw_os_error(13)));
        // As Parquet's writer reports it.
        assert!(text_says_full(
            "External: No space left on device (os error 28)"
        ));
        assert!(!text_says_full("Permission denied (os error 13)"));
        assert!(sqlx_is_full(&sqlx::Error::Io(
            std::io::Error::from_raw_os_error(28)
        )));
        assert!(!sqlx_is_full(&sqlx::Error::RowNotFound));
    }

    #[test]
    fn the_space_is_low_only_below_a_known_floor() {
        let dir = std::env::temp_dir();
        let space = DiskWatch::new(&dir, 0).check();
        assert!(space.free_bytes.is_some());
        assert!(!space.is_low());
        assert!(DiskWatch::new(&dir, u64::MAX).check().is_low());
        let unknown = Space {
            free_bytes: None,
            floor_bytes: u64::MAX,
            recently_full: false,
        };
        assert!(!unknown.is_low());
        // A write that found the disk full makes it low for a while, floor or not.
        let watch = DiskWatch::new(&dir, 0);
        watch.note_full();
        assert!(watch.check().is_low());
    }
}
