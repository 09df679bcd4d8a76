//! `mudcrack serve`: the HTTP API, the dashboard and the workers on a data directory.

use std::io::IsTerminal;
use std::path::PathBuf;
use std::time::Duration;

use anyhow::Context;
use mudcrack_service::exec::ExecutorConfig;
use mudcrack_service::exec::slurm::SlurmConfig;

use crate::DEFAULT_DATA_DIR;
use crate::common::output_dir;

#[derive(Debug, clap::Args)]
pub(crate) struct ServeArgs {
    /// Data directory: the SQLite database and each case's results (created if missing).
    #[arg(long, value_name = "DIR", default_value = DEFAULT_DATA_DIR)]
    data: PathBuf,
    /// Address to listen on. Anything but loopback needs MUDCRACK_TOKEN.
    #[arg(long, value_name = "ADDR", default_value = "127.0.0.1:8080")]
    bind: std::net::SocketAddr,
    /// Worker threads running cases, each one case at a time on its share of the engine
    /// threads (giving it turns the split by size off). Default: one per engine thread, and
    /// each case's threads follow its size: two for a case of 7,000 particles or more (the
    /// baseline has 8,000), one for a smaller one.
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u32).range(1..))]
    workers: Option<u32>,
    /// Threads of the engine in all: the cores the workers share, or with `--workers` split
    /// among them (each at least one). Default: the machine's cores.
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u32).range(1..))]
    engine_threads: Option<u32>,
    /// Lease of a running case, s: a case whose worker stops heartbeating is requeued after it.
    #[arg(long, value_name = "SECS", default_value_t = 30.0)]
    lease_secs: f64,
    /// A case whose process died while running it (kill -9, a crash, the OOM killer, a
    /// power loss) goes back to the queue without using up an attempt; after this many such
    /// interruptions in a row it is failed.
    #[arg(long, value_name = "K", default_value_t = mudcrack_service::serve::DEFAULT_MAX_INTERRUPTIONS,
          value_parser = clap::value_parser!(i64).range(1..))]
    max_interruptions: i64,
    /// Largest sweep accepted, cases.
    #[arg(long, value_name = "N", default_value_t = mudcrack_service::sweep::DEFAULT_MAX_CASES)]
    max_cases: usize,
    /// Free space of the data directory, MiB, below which no case is claimed (and
    /// /api/health says `degraded`); claiming resumes by itself when space returns. A write
    /// that finds the disk full hands its case back without charging the attempt.
    #[arg(long, value_name = "MIB", default_value_t = mudcrack_service::disk::DEFAULT_MIN_FREE_MIB)]
    min_free_mib: u64,
    /// The dashboard's static files, served at `/`. Default: the first `web/` with an
    /// index.html in the current directory, next to the binary or in one of its parent
    /// directories, else the source tree's `web/`.
    #[arg(long, value_name = "DIR")]
    web: Option<PathBuf>,
    #[command(flatten)]
    executor: ExecutorArgs,
}

/// Where `mudcrack serve` runs its cases.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub(crate) enum ExecutorKind {
    /// The in-process worker pool (`--workers`).
    #[default]
    Pool,
    /// Job arrays on a Slurm cluster (`--slurm-*`, `--shared-dir`).
    Slurm,
}

/// The `serve` flags of the executor (flattened into the command's own).
#[derive(Debug, Clone, clap::Args)]
pub(crate) struct ExecutorArgs {
    /// Where cases run: the in-process pool, or Slurm job arrays (see docs/SLURM.md).
    #[arg(long, value_enum, default_value_t = ExecutorKind::Pool)]
    executor: ExecutorKind,
    /// Slurm partition of the tasks (required with --executor slurm).
    #[arg(long, value_name = "P")]
    slurm_partition: Option<String>,
    /// Directory the service and every compute node see at the same path: the tasks'
    /// scenes and results (required with --executor slurm).
    #[arg(long, value_name = "DIR")]
    shared_dir: Option<PathBuf>,
    /// Slurm account to bill, if the cluster wants one.
    #[arg(long, value_name = "A")]
    slurm_account: Option<String>,
    /// Most tasks of one job array.
    #[arg(long, value_name = "N", default_value_t = 100)]
    slurm_array_size: usize,
    /// Most tasks of one array running at once (`--array=0-N%K`).
    #[arg(long, value_name = "K", default_value_t = 8)]
    slurm_throttle: usize,
    /// Time limit of a task, as sbatch --time takes it.
    #[arg(long, value_name = "T", default_value = "1:00:00")]
    slurm_time_limit: String,
    /// CPUs of a task; the engine runs as many threads.
    #[arg(long, value_name = "C", default_value_t = 1)]
    slurm_cpus_per_task: u32,
    /// The mudcrack binary the tasks run (a path the compute nodes see); default: this one.
    #[arg(long, value_name = "PATH")]
    slurm_binary: Option<PathBuf>,
    /// A job script of your own instead of the built-in one (see docs/SLURM.md).
    #[arg(long, value_name = "FILE")]
    slurm_job_script: Option<PathBuf>,
    /// Seconds between two looks at Slurm (squeue/scontrol).
    #[arg(long, value_name = "SECS", default_value_t = 5.0)]
    slurm_poll_secs: f64,
}

impl ExecutorArgs {
    /// The executor these flags ask for, or what is wrong with them.
    pub(crate) fn config(&self) -> Result<ExecutorConfig, String> {
        if self.executor == ExecutorKind::Pool {
            return Ok(ExecutorConfig::Pool);
        }
        let partition = self
            .slurm_partition
            .clone()
            .ok_or("--executor slurm needs --slurm-partition")?;
        let shared = self
            .shared_dir
            .clone()
            .ok_or("--executor slurm needs --shared-dir")?;
        let shared = std::path::absolute(&shared)
            .map_err(|e| format!("--shared-dir {}: {e}", shared.display()))?;
        let binary = match &self.slurm_binary {
            Some(b) => b.clone(),
            None => std::env::current_exe()
                .and_then(|e| e.canonicalize())
                .map_err(|e| format!("cannot find this binary's path (--slurm-binary): {e}"))?,
        };
        if !(self.slurm_poll_secs.is_finite() && self.slurm_poll_secs > 0.0) {
            return Err("--slurm-poll-secs must be positive".into());
        }
        let mut c = SlurmConfig::new(partition, shared, binary);
        c.account = self.slurm_account.clone();
        c.array_size = self.slurm_array_size;
        c.throttle = self.slurm_throttle;
        c.time_limit = self.slurm_time_limit.clone();
        c.cpus_per_task = self.slurm_cpus_per_task;
        c.job_script = self.slurm_job_script.clone();
        c.poll = Duration::from_secs_f64(self.slurm_poll_secs);
        c.check()?;
        Ok(ExecutorConfig::Slurm(c))
    }
}

pub(crate) fn serve(args: ServeArgs) -> anyhow::Result<()> {
    // Before anything starts: a data directory that cannot hold the database fails here
    // with one line, not deep in SQLite's open.
    output_dir("--data", &args.data)?;
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| "info,sqlx=warn".into()),
        )
        .with_writer(std::io::stderr)
        // Escape codes in a log file or a pipe are noise.
        .with_ansi(log_colour())
        .init();
    if !(args.lease_secs.is_finite() && args.lease_secs > 0.0) {
        anyhow::bail!("--lease-secs must be positive");
    }
    let mut cfg = mudcrack_service::serve::ServeConfig::new(args.data);
    cfg.bind = args.bind;
    if let Some(n) = args.workers {
        cfg.split = mudcrack_service::exec::pool::Split::Fixed {
            workers: n as usize,
        };
    }
    if let Some(n) = args.engine_threads {
        cfg.engine_threads = n as usize;
    }
    cfg.lease_secs = args.lease_secs;
    cfg.max_interruptions = args.max_interruptions;
    cfg.max_cases = args.max_cases;
    cfg.min_free_bytes = args.min_free_mib.saturating_mul(1 << 20);
    cfg.token = std::env::var("MUDCRACK_TOKEN").ok();
    cfg.executor = args.executor.config().map_err(anyhow::Error::msg)?;
    if let Some(web) = args.web {
        anyhow::ensure!(
            web.join("index.html").is_file(),
            "--web {}: no index.html there",
            web.display()
        );
        cfg.web = Some(web);
    }
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .context("cannot start the async runtime")?;
    rt.block_on(mudcrack_service::serve::serve(
        cfg,
        mudcrack_service::serve::shutdown_signal(),
    ))?;
    Ok(())
}

/// Whether log lines on stderr may be coloured.
pub(crate) fn log_colour() -> bool {
    colour_allowed(
        std::io::stderr().is_terminal(),
        std::env::var_os("NO_COLOR").as_deref(),
    )
}

/// Colour only on a terminal, and never with `NO_COLOR` set to anything but the empty
/// string (https://no-color.org).
pub(crate) fn colour_allowed(terminal: bool, no_color: Option<&std::ffi::OsStr>) -> bool {
    terminal && no_color.is_none_or(|v| v.is_empty())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::ffi::OsStr;

    #[test]
    fn colour_needs_a_terminal_and_no_no_color() {
        assert!(colour_allowed(true, None));
        // An empty NO_COLOR does not count (no-color.org).
        assert!(colour_allowed(true, Some(OsStr::new(""))));
        assert!(!colour_allowed(true, Some(OsStr::new("1"))));
        assert!(!colour_allowed(true, Some(OsStr::new("false"))));
        assert!(!colour_allowed(false, None));
    }
}
