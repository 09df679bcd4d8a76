//! The names of temporaries: a file or directory being written carries the writer's run
//! (a server run's id, or `pid<N>` for a process with none), so that a restarted service can
//! tell what a dead run left half-written from what a live one is still writing.

/// The name of a temporary written for run `run`: `.<stem>.<run>.tmp`.
pub fn name(stem: &str, run: &str) -> String {
    format!(".{stem}.{run}.tmp")
}

/// The run id in a temporary's name (see [`name`]).
pub fn run_of(name: &str) -> Option<&str> {
    let inner = name.strip_prefix('.')?.strip_suffix(".tmp")?;
    inner.rsplit_once('.').map(|(_, run)| run)
}
