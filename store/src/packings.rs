//! Settled packings on disk: `DIR/<key>.json`, one file per set of deposition inputs
//! (see `mudcrack_engine::sample::DepositionInputs`), so the cases of a sweep that share a
//! seed and a sample deposit once. JSON keeps every f64 exactly (serde_json's
//! `float_roundtrip`), so a reused packing gives the same bits as a fresh one.
//!
//! A file is written under a temporary name and renamed, so a reader never sees half of
//! one; two workers depositing the same packing at once both write it, and either copy
//! is the same. A file that does not parse is ignored (the case deposits afresh). The
//! temporary's name carries the writer's server run (see [`crate::temporary`]), so a restarted
//! service removes what a killed one left half-written.

use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};

use mudcrack_engine::run::PackingStore;
use mudcrack_engine::sample::Settled;

#[derive(Debug, Clone)]
pub struct PackingDir {
    dir: PathBuf,
    /// The writer's run id in temporary names.
    run: String,
}

/// Tells apart the temporaries of one process's concurrent writes.
static NEXT_TEMPORARY: AtomicU64 = AtomicU64::new(0);

impl PackingDir {
    /// A store written by a process with no server run (the CLI): its temporaries are
    /// tagged with its pid, which no run's lock file names.
    pub fn new(dir: impl Into<PathBuf>) -> Self {
        Self::for_run(dir, &format!("pid{}", std::process::id()))
    }

    /// A store written by the server run `run`.
    pub fn for_run(dir: impl Into<PathBuf>, run: &str) -> Self {
        PackingDir {
            dir: dir.into(),
            run: run.to_string(),
        }
    }

    fn path(&self, key: &str) -> PathBuf {
        self.dir.join(format!("{key}.json"))
    }

    fn write(&self, key: &str, settled: &Settled) -> std::io::Result<()> {
        std::fs::create_dir_all(&self.dir)?;
        let n = NEXT_TEMPORARY.fetch_add(1, Ordering::Relaxed);
        let tmp = self
            .dir
            .join(crate::temporary::name(&format!("{key}.{n}"), &self.run));
        let text = serde_json::to_vec(settled).map_err(std::io::Error::other)?;
        // A write cut short (a full disk) leaves no half-written temporary behind.
        let written =
            std::fs::write(&tmp, text).and_then(|()| std::fs::rename(&tmp, self.path(key)));
        if written.is_err() {
            let _ = std::fs::remove_file(&tmp);
        }
        written
    }
}

impl PackingStore for PackingDir {
    fn load(&self, key: &str) -> Option<Settled> {
        let bytes = std::fs::read(self.path(key)).ok()?;
        match serde_json::from_slice(&bytes) {
            Ok(s) => Some(s),
            Err(e) => {
                tracing::warn!(key, error = %e, "ignoring a damaged stored packing");
                None
            }
        }
    }

    fn save(&self, key: &str, settled: &Settled) {
        if let Err(e) = self.write(key, settled) {
            tracing::warn!(key, dir = %self.dir.display(), error = %e, "could not store a packing");
        }
    }
}
