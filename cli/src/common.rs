//! What the commands share: their bad-input error, the scene of `--scene` and `--set`, the
//! engine's threads and packing store, and the check of an output directory.

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::Context;
use mudcrack_engine::{Scene, SceneError};

/// A scene that cannot be run, described for the user: `<where>: <field>: <reason>`.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub(crate) struct BadInput(pub(crate) String);

pub(crate) fn bad_input(source: &str, e: SceneError) -> anyhow::Error {
    // The engine leaves `field` empty when serde does not say which field was wrong.
    let message = if e.field.is_empty() {
        format!("{source}: {}", e.reason)
    } else {
        format!("{source}: {e}")
    };
    BadInput(message).into()
}

/// Checks, before any work, that results can be written into the directory `dir` (given
/// by `flag`), creating it if missing: a path that is a file, or a directory that cannot be
/// created or written, would otherwise fail only after the whole computation.
pub(crate) fn output_dir(flag: &str, dir: &Path) -> anyhow::Result<()> {
    let shown = dir.display();
    if dir.exists() && !dir.is_dir() {
        return Err(BadInput(format!("{flag} {shown}: exists and is not a directory")).into());
    }
    std::fs::create_dir_all(dir)
        .map_err(|e| BadInput(format!("{flag} {shown}: cannot create the directory: {e}")))?;
    // Permissions (or a read-only file system) only show when writing: try, and clean up.
    let probe = dir.join(format!(".mudcrack-write-check.{}", std::process::id()));
    std::fs::File::create(&probe)
        .map_err(|e| BadInput(format!("{flag} {shown}: cannot write into it: {e}")))?;
    let _ = std::fs::remove_file(&probe);
    Ok(())
}

/// The scene of a `--scene FILE` (default: the baseline) with `--set` overrides.
pub(crate) fn scene_from(file: Option<&std::path::Path>, sets: &[String]) -> anyhow::Result<Scene> {
    let base = match file {
        None => Scene::default(),
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("cannot read {}", path.display()))?;
            Scene::from_json(&text)
                .map_err(|e| bad_input(&format!("invalid scene file {}", path.display()), e))?
        }
    };
    let scene = base
        .with_assignments(sets.iter().map(String::as_str))
        .map_err(|e| bad_input("invalid --set", e))?;
    Ok(scene)
}

/// The engine's threads and packing store, as `run` and `calibrate` take them.
#[derive(Debug, clap::Args)]
pub(crate) struct EngineArgs {
    /// Worker threads of the engine (results do not depend on it); default: all cores.
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u32).range(1..))]
    threads: Option<u32>,
    /// Keep settled packings in DIR and reuse them: cases that share the seed and the
    /// sample (not the base radius) skip the deposition, with the same results. Default:
    /// the user's cache, `$XDG_CACHE_HOME/mudcrack/packings` (else `~/.cache/...`).
    #[arg(long, value_name = "DIR")]
    packings: Option<PathBuf>,
    /// Neither read nor keep packings: deposit afresh and store nothing.
    #[arg(long, conflicts_with = "packings")]
    no_packing_cache: bool,
}

impl EngineArgs {
    /// The rayon pool of `--threads`.
    pub(crate) fn pool(&self) -> anyhow::Result<rayon::ThreadPool> {
        rayon::ThreadPoolBuilder::new()
            .num_threads(self.threads.unwrap_or(0) as usize)
            .build()
            .context("cannot start the engine's threads")
    }

    /// The packing directory of `--packings DIR` / `--no-packing-cache`, else the user's
    /// cache.
    pub(crate) fn packing_dir(&self) -> anyhow::Result<Option<PathBuf>> {
        Ok(match (&self.packings, self.no_packing_cache) {
            (Some(dir), _) => {
                output_dir("--packings", dir)?;
                Some(dir.clone())
            }
            (None, true) => None,
            // The default cache is only a saving: one that cannot be written is skipped, not
            // an error.
            (None, false) => {
                packing_cache_dir().filter(|dir| match output_dir("the packing cache", dir) {
                    Ok(()) => true,
                    Err(e) => {
                        eprintln!("warning: {e}; running without a packing cache");
                        false
                    }
                })
            }
        })
    }
}

/// Where `run` keeps packings unless told otherwise: the XDG cache directory
/// (`$XDG_CACHE_HOME`, else `$HOME/.cache`), `mudcrack/packings` in it; `None` when neither
/// variable is set (absolute).
pub(crate) fn packing_cache_dir() -> Option<PathBuf> {
    let absolute = |v: std::ffi::OsString| Some(PathBuf::from(v)).filter(|p| p.is_absolute());
    let base = std::env::var_os("XDG_CACHE_HOME")
        .and_then(absolute)
        .or_else(|| {
            std::env::var_os("HOME")
                .and_then(absolute)
                .map(|h| h.join(".cache"))
        })?;
    Some(base.join("mudcrack").join("packings"))
}

/// One path a line (a closed stdout ends it: `main` exits quietly, the files are written).
pub(crate) fn print_paths(paths: &[PathBuf]) -> anyhow::Result<()> {
    let mut out = std::io::stdout().lock();
    for p in paths {
        writeln!(out, "{}", p.display())?;
    }
    Ok(())
}

/// The service's database in `data`, on a runtime of this thread: refused when `data` has
/// none, since opening creates a missing database and a mistyped --data must not leave an
/// empty one.
pub(crate) fn open_data_dir(
    data: &Path,
) -> anyhow::Result<(tokio::runtime::Runtime, mudcrack_service::queue::Db)> {
    let db_file = data.join(mudcrack_service::queue::DB_FILE);
    if !db_file.is_file() {
        return Err(BadInput(format!("--data: no database {}", db_file.display())).into());
    }
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("cannot start the async runtime")?;
    let db = rt
        .block_on(mudcrack_service::queue::open(data))
        .context("cannot open the database")?;
    Ok((rt, db))
}
