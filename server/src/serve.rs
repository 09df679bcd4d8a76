//! `mudcrack serve`: the database, the worker pool and the HTTP API in one process.

use std::future::Future;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

use crate::api::{self, AppState};
use crate::events::Events;
use crate::exec::pool::{RunningCases, Split, WorkerConfig, WorkerPool};
use crate::exec::slurm::{SlurmCommands, SlurmExecutor};
use crate::exec::{Executor, ExecutorConfig};
use crate::queue;
use crate::runs::{self, ServerRun};

/// Everything `serve` needs; [`ServeConfig::new`] gives the defaults.
#[derive(Debug, Clone)]
pub struct ServeConfig {
    pub data_dir: PathBuf,
    pub bind: SocketAddr,
    /// How cases get engine threads: by default by their size ([`Split::BySize`]).
    pub split: Split,
    /// Threads of the engine in all: the cores the workers share, or split among them.
    pub engine_threads: usize,
    pub lease_secs: f64,
    /// Interruptions in a row (the process died while running the case) after which a
    /// case is failed.
    pub max_interruptions: i64,
    pub max_cases: usize,
    /// Required (and enforced on mutating routes) when `bind` is not loopback.
    pub token: Option<String>,
    pub poll: Duration,
    /// The dashboard's static files, served at `/`; `None` serves none.
    pub web: Option<PathBuf>,
    pub executor: ExecutorConfig,
    /// Free space of the data directory below which nothing is claimed, bytes.
    pub min_free_bytes: u64,
}

impl ServeConfig {
    pub fn new(data_dir: PathBuf) -> Self {
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        ServeConfig {
            data_dir,
            bind: SocketAddr::from(([127, 0, 0, 1], 8080)),
            split: Split::default(),
            engine_threads: cores,
            lease_secs: 30.0,
            max_interruptions: DEFAULT_MAX_INTERRUPTIONS,
            max_cases: crate::sweep::DEFAULT_MAX_CASES,
            token: None,
            poll: Duration::from_millis(200),
            web: find_web_dir(),
            executor: ExecutorConfig::Pool,
            min_free_bytes: crate::disk::DEFAULT_MIN_FREE_MIB << 20,
        }
    }
}

/// `--max-interruptions` unless given.
pub const DEFAULT_MAX_INTERRUPTIONS: i64 = 5;

/// Why the service cannot start.
#[derive(Debug, thiserror::Error)]
pub enum ServeError {
    #[error(
        "bound to {0}, which is not loopback: set MUDCRACK_TOKEN (mutating routes will need it)"
    )]
    NoToken(SocketAddr),
    #[error("cannot open the database: {0}")]
    Db(#[from] sqlx::Error),
    #[error("{0}")]
    Io(#[from] std::io::Error),
    #[error(transparent)]
    Slurm(#[from] crate::exec::slurm::StartError),
}

/// A started service: its address; `stop` ends it gracefully.
#[derive(Debug)]
pub struct Running {
    pub addr: SocketAddr,
    stop: tokio::sync::oneshot::Sender<()>,
    done: tokio::task::JoinHandle<Result<(), ServeError>>,
}

impl Running {
    /// Stops accepting requests, hands running cases back to the queue, waits.
    pub async fn stop(self) -> Result<(), ServeError> {
        let _ = self.stop.send(());
        self.done.await.map_err(std::io::Error::other)?
    }
}

/// Binds and starts everything; returns once the service listens.
pub async fn start(cfg: ServeConfig) -> Result<Running, ServeError> {
    let token = cfg.token.clone().filter(|t| !t.is_empty());
    if !cfg.bind.ip().is_loopback() && token.is_none() {
        return Err(ServeError::NoToken(cfg.bind));
    }
    let db = queue::open(&cfg.data_dir).await?;
    let run = Arc::new(ServerRun::start(&cfg.data_dir)?);
    recover_at_start(&db, &run, &cfg).await?;
    let listener = tokio::net::TcpListener::bind(cfg.bind).await?;
    let addr = listener.local_addr()?;
    let running = RunningCases::default();
    let (events, closer) = Events::start(db.clone());
    let disk = crate::disk::DiskWatch::new(&cfg.data_dir, cfg.min_free_bytes);
    let executor: Box<dyn Executor> = match &cfg.executor {
        ExecutorConfig::Pool => Box::new(WorkerPool::start(
            db.clone(),
            WorkerConfig {
                split: cfg.split,
                engine_threads: cfg.engine_threads,
                data_dir: cfg.data_dir.clone(),
                lease_secs: cfg.lease_secs,
                poll: cfg.poll,
                run: run.clone(),
                max_interruptions: cfg.max_interruptions,
                disk: disk.clone(),
            },
            running.clone(),
            events.clone(),
        )?),
        ExecutorConfig::Slurm(sc) => Box::new(
            SlurmExecutor::start(
                db.clone(),
                sc.clone(),
                disk.clone(),
                run.clone(),
                cfg.max_interruptions,
                events.clone(),
                SlurmCommands,
            )
            .await?,
        ),
    };
    // Target sweeps grow as their points finish: one driver for all of them.
    let (_, closed) = events.subscribe();
    tokio::spawn(crate::sweep::target::drive(
        db.clone(),
        events.clone(),
        cfg.poll,
        closed,
    ));
    let state = AppState {
        db: db.clone(),
        data_dir: cfg.data_dir.clone(),
        max_cases: cfg.max_cases,
        // Loopback: no token needed; elsewhere it is required above.
        token: if addr.ip().is_loopback() {
            None
        } else {
            token.map(Arc::from)
        },
        workers: executor.concurrency().max(1),
        executor: executor.kind(),
        running,
        events,
        web: cfg.web.clone(),
        disk,
    };
    let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
    let done = tokio::spawn(async move {
        axum::serve(listener, api::app(state))
            .with_graceful_shutdown(async move {
                let _ = stopped.await;
                // Event streams never end by themselves: end them, or shutdown waits forever.
                closer.close();
            })
            .await?;
        executor.shutdown().await;
        db.close().await;
        Ok(())
    });
    match &cfg.web {
        Some(web) => tracing::info!(web = %web.display(), "dashboard at http://{addr}/"),
        None => tracing::warn!("no web/ directory found: no dashboard (see --web)"),
    }
    // The address itself goes to stdout once (`serve`), where scripts read it.
    tracing::info!(%addr, data = %cfg.data_dir.display(), "service started");
    Ok(Running { addr, stop, done })
}

/// What killed processes left on the data directory, cleared before anything runs: their
/// cases go back to the queue at once and uncharged (no waiting for their leases to
/// expire), and their temporary case and calibration directories and half-written packings
/// are removed.
async fn recover_at_start(
    db: &queue::Db,
    run: &ServerRun,
    cfg: &ServeConfig,
) -> Result<(), ServeError> {
    let recovered = runs::recover_dead_runs(db, run, cfg.max_interruptions).await?;
    let mut removed = 0;
    for sub in ["cases", "packings", "calibrations"] {
        removed += runs::sweep_temporaries(&cfg.data_dir.join(sub), &cfg.data_dir, run).len();
    }
    run.remove_dead_locks();
    if !recovered.is_empty() || removed > 0 {
        tracing::warn!(
            cases = recovered.len(),
            temporaries = removed,
            "recovered from a process that died: cases requeued uncharged, temporaries removed"
        );
    }
    Ok(())
}

/// Runs until `signal` resolves, then shuts down gracefully.
pub async fn serve(cfg: ServeConfig, signal: impl Future<Output = ()>) -> Result<(), ServeError> {
    let running = start(cfg).await?;
    // The address on stdout, for scripts and tests that bind port 0. A closed stdout (the
    // reader went away) must not stop the service, as `println!` would by panicking.
    {
        use std::io::Write;
        let mut out = std::io::stdout().lock();
        if writeln!(out, "listening on {}", running.addr)
            .and_then(|()| out.flush())
            .is_err()
        {
            tracing::warn!("stdout is closed: the address is only in this log");
        }
    }
    signal.await;
    tracing::info!("shutting down");
    running.stop().await
}

/// Resolves on ctrl-c or SIGTERM.
pub async fn shutdown_signal() {
    let ctrl_c = async {
        let _ = tokio::signal::ctrl_c().await;
    };
    #[cfg(unix)]
    let term = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(_) => std::future::pending::<()>().await,
        }
    };
    #[cfg(not(unix))]
    let term = std::future::pending::<()>();
    tokio::select! {
        _ = ctrl_c => {},
        _ = term => {},
    }
}

/// The dashboard directory when `--web` is not given: the first directory holding an
/// `index.html` of `./web`, the `web/` of the source tree this binary was built from (when it
/// is still there), then `web/` or `share/mudcrack/web/` in the binary's directory or one of
/// its ancestors (`/usr/local/bin/mudcrack` finds `/usr/local/share/mudcrack/web`).
pub fn find_web_dir() -> Option<PathBuf> {
    let has_index = |d: &Path| d.join("index.html").is_file();
    let mut candidates = vec![
        PathBuf::from("web"),
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../web"),
    ];
    if let Some(exe) = std::env::current_exe()
        .ok()
        .and_then(|e| e.canonicalize().ok())
    {
        let dirs = exe.ancestors().skip(1);
        candidates.extend(dirs.flat_map(|d| [d.join("web"), d.join("share/mudcrack/web")]));
    }
    candidates
        .into_iter()
        .find(|d| has_index(d))
        .map(|d| d.canonicalize().unwrap_or(d))
}
