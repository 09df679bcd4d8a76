//! Settled packings on disk: `DIR/<key>.json`, one file per set of deposition inputs
//! (see `mudcrack_engine::sample::DepositionInputs`), so the cases of a sweep that share a
//! seed and a sample deposit once. JSON keeps every f64 exactly (serde_json's
//! `float_roundtrip`), so a reused packing gives the same bits as a fresh one.
//!
//! A file is written under a temporary name and renamed, so a reader never sees half of
//! one; two workers depositing the same packing at once both write it, and either copy
//! is the same. A file that does not parse is ignored (the case deposits afresh).

use std::path::PathBuf;

use mudcrack_engine::run::PackingStore;
use mudcrack_engine::sample::Settled;

#[derive(Debug, Clone)]
pub struct PackingDir {
    dir: PathBuf,
}

impl PackingDir {
    pub fn new(dir: impl Into<PathBuf>) -> Self {
        PackingDir { dir: dir.into() }
    }

    fn path(&self, key: &str) -> PathBuf {
        self.dir.join(format!("{key}.json"))
    }

    fn write(&self, key: &str, settled: &Settled) -> std::io::Result<()> {
        std::fs::create_dir_all(&self.dir)?;
        let tmp = self.dir.join(format!(
            ".{key}.{}.{:?}.tmp",
            std::process::id(),
            std::thread::current().id()
        ));
        let text = serde_json::to_vec(settled).map_err(std::io::Error::other)?;
        std::fs::write(&tmp, text)?;
        std::fs::rename(&tmp, self.path(key))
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
