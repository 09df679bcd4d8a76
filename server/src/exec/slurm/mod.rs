//! The Slurm executor (`mudcrack serve --executor slurm`): queued cases run on a cluster as
//! `sbatch` job arrays instead of in the service's own worker pool.
//!
//! One async task loops every `poll`:
//! 1. arrays recorded but never confirmed submitted (the service died around `sbatch`) are
//!    found by their job name in `squeue`, or submitted again;
//! 2. each submitted array with unsettled tasks is read with `scontrol show job`: a task
//!    whose case was cancelled (or re-queued) is `scancel`led; pending and running tasks are
//!    noted (a running task's case turns `running`); a finished task's end is applied to its
//!    case once: results moved from the shared directory into `data/cases/<id>` and the case
//!    marked done, or the attempt failed (exit code and stderr tail; retried while attempts
//!    remain), timed out, was interrupted (its node failed, or it was preempted: back to
//!    the queue uncharged), or was cancelled. A task Slurm has forgotten (purged after MinJobAge,
//!    there being no accounting to ask) is judged by the `exit_code` file it left;
//! 3. queued cases are claimed in batches of at most `array_size` and submitted as arrays of
//!    at most `throttle` running tasks (`--array=0-N%k`).
//!
//! All of it is driven by what the database and the shared directory hold, never by memory,
//! so a restarted service re-attaches to the arrays it had submitted. Tasks never write to
//! SQLite: each one's scene is a file, and its results are files (see `mudcrack-task.sh`).
//! Slurm is reached only through a [`SlurmClient`] ([`SlurmCommands`] in service), so the
//! rounds can be tested against a cluster in memory.
//! This module must never run a shell or put a user's input on a command line.

use std::collections::HashMap;
use std::ffi::OsString;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use std::sync::Arc;

use crate::disk::{DiskWatch, WriteFailure};
use crate::events::Events;
use crate::queue::slurm as db;
use crate::queue::{self, Db};
use crate::runs::{self, ServerRun};

pub mod cli;
mod client;
#[cfg(test)]
mod fake;

pub use client::{SlurmClient, SlurmCommands};

use crate::queue::slurm::TaskState;
use cli::CliError;

/// The job script template (written to `<shared-dir>/mudcrack-task.sh` at start).
pub const JOB_SCRIPT: &str = include_str!("mudcrack-task.sh");

/// The executor's configuration: `serve --slurm-*` flags.
#[derive(Debug, Clone)]
pub struct SlurmConfig {
    /// `--partition`.
    pub partition: String,
    /// `--account`, when the cluster bills one.
    pub account: Option<String>,
    /// A directory every compute node and the service see at the same path: the tasks'
    /// scenes and outputs. The service moves finished results into its data directory.
    pub shared_dir: PathBuf,
    /// Most tasks in one array (one `sbatch`); more queued cases make more arrays.
    pub array_size: usize,
    /// Most tasks of one array running at once (`%k` of `--array`).
    pub throttle: usize,
    /// `--time` of each task: minutes, or `[days-]hours:minutes:seconds` etc., as Slurm takes.
    pub time_limit: String,
    /// `--cpus-per-task`; the engine runs that many threads.
    pub cpus_per_task: u32,
    /// The `mudcrack` binary the tasks run: a path the compute nodes see.
    pub binary: PathBuf,
    /// A site's own job script instead of [`JOB_SCRIPT`] (same arguments, same files).
    pub job_script: Option<PathBuf>,
    /// Time between two looks at Slurm.
    pub poll: Duration,
    /// How long a finished task may lack its `exit_code` file (a shared filesystem's
    /// attribute cache lags) before it counts as lost.
    pub grace: Duration,
}

impl SlurmConfig {
    pub fn new(partition: String, shared_dir: PathBuf, binary: PathBuf) -> Self {
        SlurmConfig {
            partition,
            account: None,
            shared_dir,
            array_size: 100,
            throttle: 8,
            time_limit: "1:00:00".into(),
            cpus_per_task: 1,
            binary,
            job_script: None,
            poll: Duration::from_secs(5),
            grace: Duration::from_secs(30),
        }
    }

    /// Refuses a configuration Slurm would refuse later, naming the flag.
    pub fn check(&self) -> Result<(), String> {
        // Names Slurm accepts, and never an option (a leading '-').
        let name_ok = |s: &str| {
            !s.is_empty()
                && !s.starts_with('-')
                && s.chars()
                    .all(|c| c.is_ascii_alphanumeric() || "_-.".contains(c))
        };
        if !name_ok(&self.partition) {
            return Err(format!(
                "--slurm-partition {:?}: letters, digits, '_', '-' and '.' only",
                self.partition
            ));
        }
        if let Some(a) = &self.account
            && !name_ok(a)
        {
            return Err(format!(
                "--slurm-account {a:?}: letters, digits, '_', '-' and '.' only"
            ));
        }
        let t = &self.time_limit;
        if t.is_empty()
            || t.len() > 20
            || !t
                .chars()
                .all(|c| c.is_ascii_digit() || c == ':' || c == '-')
            || !t.starts_with(|c: char| c.is_ascii_digit())
        {
            return Err(format!(
                "--slurm-time-limit {t:?}: minutes or [days-]hours:minutes:seconds"
            ));
        }
        if !(1..=1_000_000).contains(&self.array_size) {
            return Err("--slurm-array-size: 1 to 1000000 tasks".into());
        }
        if self.throttle == 0 {
            return Err("--slurm-throttle: at least 1".into());
        }
        if self.cpus_per_task == 0 {
            return Err("--slurm-cpus-per-task: at least 1".into());
        }
        if !self.binary.is_absolute() {
            return Err(format!(
                "--slurm-binary {}: must be an absolute path the compute nodes see",
                self.binary.display()
            ));
        }
        Ok(())
    }

    /// The arguments of `sbatch` for an array of `n` tasks in `dir` named `name`.
    pub fn sbatch_args(&self, name: &str, n: usize, dir: &Path) -> Vec<OsString> {
        let mut a: Vec<OsString> = vec![
            "--parsable".into(),
            format!("--job-name=mudcrack-{name}").into(),
            format!("--array={}", cli::array_spec(n, self.throttle)).into(),
            format!("--partition={}", self.partition).into(),
        ];
        if let Some(acc) = &self.account {
            a.push(format!("--account={acc}").into());
        }
        a.extend([
            format!("--time={}", self.time_limit).into(),
            format!("--cpus-per-task={}", self.cpus_per_task).into(),
            // The service retries failed attempts itself, counting them.
            "--no-requeue".into(),
            // The service's environment (MUDCRACK_TOKEN above all) stays out of the jobs.
            "--export=NONE".into(),
        ]);
        let mut chdir = OsString::from("--chdir=");
        chdir.push(dir);
        a.push(chdir);
        // Relative to --chdir, so a '%' in the shared directory's path is never expanded.
        a.push("--output=slurm-%a.out".into());
        a.push(self.shared_dir.join("mudcrack-task.sh").into());
        a.push(dir.into());
        a.push(self.binary.clone().into());
        a
    }
}

/// Why the executor cannot start.
#[derive(Debug, thiserror::Error)]
pub enum StartError {
    #[error("slurm executor: {0}")]
    Config(String),
    #[error("slurm executor: {0}")]
    Io(#[from] std::io::Error),
    #[error("slurm executor: is Slurm installed and SLURM_CONF right? {0}")]
    Cli(#[from] CliError),
}

/// The running executor; [`SlurmExecutor::shutdown`] stops watching, and leaves the arrays
/// running: a restarted service picks them up.
#[derive(Debug)]
pub struct SlurmExecutor {
    throttle: usize,
    stop: tokio::sync::watch::Sender<bool>,
    task: tokio::task::JoinHandle<()>,
}

impl SlurmExecutor {
    /// Starts watching `client`'s cluster: the rounds of the module's doc, every `cfg.poll`.
    /// `data` is the data directory, with the free space below which no case is submitted.
    pub async fn start<C: SlurmClient>(
        db: Db,
        cfg: SlurmConfig,
        data: DiskWatch,
        run: Arc<ServerRun>,
        max_interruptions: i64,
        events: Events,
        client: C,
    ) -> Result<SlurmExecutor, StartError> {
        let mut m = Machine::prepare(db, cfg, data, run, max_interruptions, events, client).await?;
        let throttle = m.cfg.throttle;
        let (stop, mut stopped) = tokio::sync::watch::channel(false);
        let task = tokio::spawn(async move {
            loop {
                if let Err(e) = m.tick().await {
                    tracing::error!(error = %e, "slurm executor: a round failed; trying again");
                }
                tokio::select! {
                    _ = tokio::time::sleep(m.cfg.poll) => {}
                    _ = stopped.changed() => break,
                }
                if *stopped.borrow() {
                    break;
                }
            }
        });
        Ok(SlurmExecutor {
            throttle,
            stop,
            task,
        })
    }

    /// Stops after the current round; submitted arrays keep running in Slurm.
    pub async fn shutdown(self) {
        let _ = self.stop.send(true);
        let _ = self.task.await;
        tracing::info!("slurm executor stopped; its arrays run on");
    }
}

impl crate::exec::Executor for SlurmExecutor {
    fn kind(&self) -> crate::queue::ExecutorKind {
        crate::queue::ExecutorKind::Slurm
    }

    /// An array runs at most `throttle` tasks at once.
    fn concurrency(&self) -> usize {
        self.throttle
    }

    fn shutdown(
        self: Box<Self>,
    ) -> std::pin::Pin<Box<dyn std::future::Future<Output = ()> + Send>> {
        Box::pin(SlurmExecutor::shutdown(*self))
    }
}

/// A round's failure (logged; the next round tries again).
#[derive(Debug, thiserror::Error)]
enum TickError {
    #[error(transparent)]
    Db(#[from] sqlx::Error),
    #[error(transparent)]
    Cli(#[from] CliError),
    #[error(transparent)]
    Io(#[from] std::io::Error),
}

/// The state machine: one [`Machine::tick`] is one round of the module's doc.
struct Machine<C> {
    db: Db,
    cfg: SlurmConfig,
    data_dir: PathBuf,
    /// The data directory's free space: below its floor no case is submitted, and a
    /// completed task whose results find no room waits in its directory.
    disk: DiskWatch,
    /// This process's server run: the in-process pool's leases of dead runs are recovered,
    /// and temporaries named, by it.
    run: Arc<ServerRun>,
    max_interruptions: i64,
    events: Events,
    client: C,
    /// Finished tasks whose `exit_code` file has not appeared yet, since when.
    ended_without_file: HashMap<(i64, i64), Instant>,
}

/// What a finished task left in its directory.
#[derive(Debug, Default)]
struct TaskFiles {
    exit_code: Option<i64>,
    stderr_tail: String,
}

fn read_task_files(task_dir: &Path) -> TaskFiles {
    let exit_code = std::fs::read_to_string(task_dir.join("exit_code"))
        .ok()
        .and_then(|s| s.trim().parse().ok());
    TaskFiles {
        exit_code,
        stderr_tail: tail(&task_dir.join("stderr"), 10, 2000),
    }
}

/// The last `lines` lines of a file, at most `max` bytes.
fn tail(path: &Path, lines: usize, max: usize) -> String {
    let Ok(bytes) = std::fs::read(path) else {
        return String::new();
    };
    let start = bytes.len().saturating_sub(max);
    let text = String::from_utf8_lossy(&bytes[start..]);
    let all: Vec<&str> = text.lines().collect();
    all[all.len().saturating_sub(lines)..].join("\n")
}

fn write_executable(path: &Path, text: &str) -> std::io::Result<()> {
    let tmp = path.with_extension(format!("tmp{}", std::process::id()));
    std::fs::write(&tmp, text)?;
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(&tmp, std::fs::Permissions::from_mode(0o755))?;
    }
    std::fs::rename(&tmp, path)
}

/// Writes each task's `scene.json` (under a temporary name, then renamed).
fn write_scenes(dir: &Path, scenes: &[(i64, String)]) -> std::io::Result<()> {
    for (k, scene) in scenes {
        let d = dir.join(k.to_string());
        std::fs::create_dir_all(&d)?;
        let tmp = d.join(".scene.json.tmp");
        std::fs::write(&tmp, scene)?;
        std::fs::rename(&tmp, d.join("scene.json"))?;
    }
    Ok(())
}

/// Moves a task's `out/` to `data_dir/cases/<case>` (renamed when on the same filesystem,
/// else copied through the temporary `tmp_name` beside it and renamed) and reads its
/// summary. Re-running it after a crash between the move and the database write finds the
/// results already in place.
fn ingest_files(
    src: &Path,
    data_dir: &Path,
    case: i64,
    tmp_name: &str,
) -> Result<mudcrack_store::case::Summary, WriteFailure> {
    let rel = mudcrack_store::case::case_dir(case);
    let target = data_dir.join(&rel);
    if src.is_dir() {
        match std::fs::remove_dir_all(&target) {
            Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
                return Err(WriteFailure::io(e.to_string(), &e));
            }
            _ => {}
        }
        if let Err(e) = std::fs::rename(src, &target) {
            if e.kind() != std::io::ErrorKind::CrossesDevices {
                return Err(WriteFailure::io(
                    format!("cannot move {}: {e}", src.display()),
                    &e,
                ));
            }
            let tmp = target.with_file_name(tmp_name);
            let _ = std::fs::remove_dir_all(&tmp);
            let copied = copy_dir(src, &tmp).and_then(|()| std::fs::rename(&tmp, &target));
            if let Err(e) = copied {
                // A copy cut short (a full disk) leaves no temporary behind.
                let _ = std::fs::remove_dir_all(&tmp);
                return Err(WriteFailure::io(
                    format!("cannot copy {}: {e}", src.display()),
                    &e,
                ));
            }
            let _ = std::fs::remove_dir_all(src);
        }
    } else if !target.join("summary.json").is_file() {
        return Err(WriteFailure::other(format!(
            "the task left no results in {}",
            src.display()
        )));
    }
    mudcrack_store::case::read_summary(&target)
        .map_err(|e| WriteFailure::other(format!("cannot read its summary: {e}")))
}

/// Removes what killed tasks left in the task directories of arrays whose tasks have all
/// ended (the job script's `out.tmp/` and `exit_code.tmp`, a half-written scene). Directories
/// this database does not know are left alone: another service may share the directory.
async fn remove_settled_temporaries(db: &Db, shared_dir: &Path) {
    let dirs = match db::settled_array_dirs(db).await {
        Ok(d) => d,
        Err(e) => {
            tracing::warn!(error = %e, "cannot list the ended arrays");
            return;
        }
    };
    let arrays = shared_dir.join("arrays");
    let removed = tokio::task::spawn_blocking(move || {
        let mut removed = 0;
        for dir in dirs.iter().map(PathBuf::from) {
            // Only under this service's shared directory.
            if !dir.starts_with(&arrays) {
                continue;
            }
            let Ok(tasks) = std::fs::read_dir(&dir) else {
                continue;
            };
            for task in tasks.flatten().map(|t| t.path()) {
                for name in ["out.tmp", "exit_code.tmp", ".scene.json.tmp"] {
                    let p = task.join(name);
                    let gone = if p.is_dir() {
                        std::fs::remove_dir_all(&p)
                    } else {
                        std::fs::remove_file(&p)
                    };
                    if gone.is_ok() {
                        tracing::info!(path = %p.display(), "removed a killed task's temporary");
                        removed += 1;
                    }
                }
            }
        }
        removed
    })
    .await
    .unwrap_or(0);
    if removed > 0 {
        tracing::warn!(
            removed,
            "removed temporaries of ended arrays from the shared directory"
        );
    }
}

fn copy_dir(src: &Path, dst: &Path) -> std::io::Result<()> {
    std::fs::create_dir_all(dst)?;
    for e in std::fs::read_dir(src)? {
        let e = e?;
        if e.file_type()?.is_dir() {
            copy_dir(&e.path(), &dst.join(e.file_name()))?;
        } else {
            std::fs::copy(e.path(), dst.join(e.file_name()))?;
        }
    }
    Ok(())
}

impl<C: SlurmClient> Machine<C> {
    /// Checks the configuration and the clients, writes the job script and clears what
    /// killed tasks of ended arrays left behind: all a first round needs.
    async fn prepare(
        db: Db,
        mut cfg: SlurmConfig,
        disk: DiskWatch,
        run: Arc<ServerRun>,
        max_interruptions: i64,
        events: Events,
        client: C,
    ) -> Result<Machine<C>, StartError> {
        cfg.check().map_err(StartError::Config)?;
        let data_dir = disk.dir().to_path_buf();
        std::fs::create_dir_all(cfg.shared_dir.join("arrays"))?;
        std::fs::create_dir_all(data_dir.join("cases"))?;
        cfg.shared_dir = cfg.shared_dir.canonicalize()?;
        let script = match &cfg.job_script {
            Some(p) => std::fs::read_to_string(p).map_err(|e| {
                StartError::Config(format!("--slurm-job-script {}: {e}", p.display()))
            })?,
            None => JOB_SCRIPT.to_string(),
        };
        write_executable(&cfg.shared_dir.join("mudcrack-task.sh"), &script)?;
        // Fail at start, not at the first case, when the clients are missing.
        let version = client.version().await?;
        tracing::info!(
            partition = %cfg.partition,
            shared_dir = %cfg.shared_dir.display(),
            array_size = cfg.array_size,
            throttle = cfg.throttle,
            "slurm executor started ({})",
            version.trim()
        );
        remove_settled_temporaries(&db, &cfg.shared_dir).await;
        Ok(Machine {
            db,
            cfg,
            data_dir,
            disk,
            run,
            max_interruptions,
            events,
            client,
            ended_without_file: HashMap::new(),
        })
    }

    async fn tick(&mut self) -> Result<(), TickError> {
        // Cases an earlier in-process pool left running on this database: those of a dead
        // process go back at once and uncharged, others when their lease runs out (Slurm's
        // cases have none).
        for id in runs::recover_dead_runs(&self.db, &self.run, self.max_interruptions).await? {
            self.events.case(id);
        }
        for id in queue::lease::reap(&self.db, queue::JobKind::Case, queue::now()).await? {
            self.events.case(id);
        }
        for a in db::unsubmitted_arrays(&self.db).await? {
            self.recover(&a).await?;
        }
        for a in db::open_arrays(&self.db).await? {
            self.poll_array(&a).await?;
        }
        if self.disk.check().is_low() {
            return Ok(());
        }
        self.submit_queued().await
    }

    fn job_name(a: &db::ArrayRow) -> String {
        Path::new(&a.dir)
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| a.id.to_string())
    }

    /// Writes an array's scenes, submits it and records its job id. A refusal by `sbatch`
    /// (a wrong partition, say) fails the attempt of each of its cases, with the reason.
    async fn submit(&self, a: &db::ArrayRow) -> Result<(), TickError> {
        let dir = PathBuf::from(&a.dir);
        let scenes = db::array_scenes(&self.db, a.id).await?;
        let d = dir.clone();
        tokio::task::spawn_blocking(move || write_scenes(&d, &scenes))
            .await
            .map_err(std::io::Error::other)??;
        let args = self
            .cfg
            .sbatch_args(&Self::job_name(a), a.task_count as usize, &dir);
        match self.client.sbatch(&args).await {
            Ok(job) => {
                db::set_array_job_id(&self.db, a.id, job, queue::now()).await?;
                tracing::info!(
                    array_job_id = job,
                    tasks = a.task_count,
                    "submitted {job}: --array={}",
                    cli::array_spec(a.task_count as usize, self.cfg.throttle)
                );
                Ok(())
            }
            Err(e @ CliError::Failed { .. }) => {
                let error = format!("sbatch refused the array: {e}");
                tracing::error!(%error);
                for t in db::open_tasks(&self.db, a.id).await? {
                    let outcome = if t.still_owned {
                        db::Outcome::Failed { error: &error }
                    } else {
                        db::Outcome::Orphaned
                    };
                    db::settle(
                        &self.db,
                        a.id,
                        t.task_index,
                        t.case_id,
                        TaskState::Failed,
                        None,
                        None,
                        outcome,
                        queue::now(),
                    )
                    .await?;
                    self.events.case(t.case_id);
                }
                Ok(())
            }
            // Timed out, could not run or printed no job id: sbatch may or may not have
            // submitted; the next round looks the array up by its name before submitting it again.
            Err(e) => Err(e.into()),
        }
    }

    /// An array recorded without a job id: attach to it if Slurm has it, else submit it.
    async fn recover(&self, a: &db::ArrayRow) -> Result<(), TickError> {
        let name = format!("mudcrack-{}", Self::job_name(a));
        match self.client.find_array(&name).await? {
            Some(job) => {
                tracing::warn!(array_job_id = job, "re-attached to array {name}");
                db::set_array_job_id(&self.db, a.id, job, queue::now()).await?;
                Ok(())
            }
            None => {
                tracing::warn!("array {name} was never submitted: submitting it now");
                self.submit(a).await
            }
        }
    }

    async fn submit_queued(&self) -> Result<(), TickError> {
        loop {
            let name = format!("{:x}-{}", (queue::now() * 1e6) as u64, std::process::id());
            let dir = self.cfg.shared_dir.join("arrays").join(&name);
            let (batch, reused) = db::claim_batch(
                &self.db,
                self.cfg.array_size,
                &dir.to_string_lossy(),
                queue::now(),
            )
            .await?;
            for id in reused {
                tracing::info!(case = id, "identical case already computed: reused");
                self.events.case(id);
            }
            let Some(batch) = batch else {
                return Ok(());
            };
            self.submit(&batch.array).await?;
            for (_, id, _) in &batch.tasks {
                self.events.case(*id);
            }
        }
    }

    async fn poll_array(&mut self, a: &db::ArrayRow) -> Result<(), TickError> {
        let Some(job) = a.array_job_id else {
            return Ok(());
        };
        let tasks = db::open_tasks(&self.db, a.id).await?;
        // Cancelled or re-queued cases: end their tasks in Slurm.
        let orphans: Vec<&db::OpenTask> = tasks.iter().filter(|t| !t.still_owned).collect();
        if !orphans.is_empty() {
            let ids: Vec<i64> = orphans.iter().map(|t| t.task_index).collect();
            // A task that ended meanwhile makes scancel complain; it is over either way.
            match self.client.scancel(job, &ids).await {
                Ok(()) => {
                    tracing::info!(array_job_id = job, tasks = ?ids, "scancel of cancelled cases")
                }
                Err(e) => tracing::warn!(error = %e, "scancel"),
            }
            for t in &orphans {
                db::settle(
                    &self.db,
                    a.id,
                    t.task_index,
                    t.case_id,
                    TaskState::Cancelled,
                    None,
                    None,
                    db::Outcome::Orphaned,
                    queue::now(),
                )
                .await?;
                self.events.case(t.case_id);
            }
        }
        let shown = self.client.tasks(job).await?;
        for t in tasks.iter().filter(|t| t.still_owned) {
            let info = shown.get(&t.task_index);
            let state = info.map(|i| cli::task_state(&i.state));
            match (state, info) {
                (Some(s), Some(i)) if s.is_live() => {
                    if s != t.state
                        && db::note_live(
                            &self.db,
                            a.id,
                            t.task_index,
                            t.case_id,
                            s,
                            &i.state,
                            queue::now(),
                        )
                        .await?
                    {
                        self.events.case(t.case_id);
                    }
                }
                (Some(s), Some(i)) => self.finish(a, job, t, Some(s), Some(i)).await?,
                // Slurm has forgotten it: the files tell.
                _ => self.finish(a, job, t, None, None).await?,
            }
        }
        Ok(())
    }

    /// Applies the end of a task: `state` from Slurm, or `None` when Slurm no longer knows
    /// the task and its `exit_code` file decides.
    async fn finish(
        &mut self,
        a: &db::ArrayRow,
        job: i64,
        t: &db::OpenTask,
        state: Option<TaskState>,
        info: Option<&cli::TaskInfo>,
    ) -> Result<(), TickError> {
        let task_dir = Path::new(&a.dir).join(t.task_index.to_string());
        let files = {
            let d = task_dir.clone();
            tokio::task::spawn_blocking(move || read_task_files(&d))
                .await
                .map_err(std::io::Error::other)?
        };
        if self.awaits_exit_file((a.id, t.task_index), &files, state, info) {
            return Ok(());
        }
        let end = TaskEnd {
            array: a.id,
            task: t.task_index,
            case: t.case_id,
            job_id: format!("{job}_{}", t.task_index),
            slurm_state: info.map(|i| i.state.clone()),
            exit_code: files.exit_code.or(info.and_then(|i| i.exit_code)),
        };
        let state = state.unwrap_or(match files.exit_code {
            Some(0) => TaskState::Completed,
            _ => TaskState::Failed,
        });
        let slurm_state = end.slurm_state.as_deref();
        let with_stderr = |mut e: String| {
            if !files.stderr_tail.is_empty() {
                e.push_str("; stderr: ");
                e.push_str(&files.stderr_tail);
            }
            e
        };
        let (stored, error) = match state {
            TaskState::Completed => match self.ingest(&end, &task_dir).await? {
                Ingested::Done => return Ok(()),
                Ingested::NoSpace(e) => {
                    self.disk.note_full();
                    // Left unsettled: the next round tries again, the results kept meanwhile.
                    tracing::warn!(case = end.case, error = %e, "no space to ingest: waiting");
                    return Ok(());
                }
                Ingested::Failed(e) => (TaskState::Failed, e),
            },
            TaskState::TimedOut => (
                TaskState::TimedOut,
                with_stderr(format!(
                    "Slurm task {} timed out ({}; --slurm-time-limit {})",
                    end.job_id,
                    slurm_state.unwrap_or("TIMEOUT"),
                    self.cfg.time_limit
                )),
            ),
            TaskState::Cancelled => {
                let error = format!(
                    "Slurm task {} was cancelled outside the service (scancel or an \
                     administrator)",
                    end.job_id
                );
                let outcome = db::Outcome::Cancelled { error: &error };
                self.settle(&end, TaskState::Cancelled, outcome).await?;
                tracing::warn!(case = end.case, %error);
                return Ok(());
            }
            _ if slurm_state.is_some_and(cli::is_interruption) => {
                let error = format!("{}: interrupted, not counted as an attempt", end.failure());
                let outcome = db::Outcome::Interrupted {
                    error: &error,
                    max_in_row: self.max_interruptions,
                };
                self.settle(&end, TaskState::Failed, outcome).await?;
                tracing::warn!(case = end.case, %error);
                return Ok(());
            }
            _ => (TaskState::Failed, with_stderr(end.failure())),
        };
        self.settle(&end, stored, db::Outcome::Failed { error: &error })
            .await?;
        tracing::warn!(case = end.case, %error, "attempt failed");
        Ok(())
    }

    /// Whether to wait for the `exit_code` file of a task that ran its script to the end: the
    /// shared filesystem may show it a moment late (up to `--slurm-grace`). A task whose node
    /// failed or that was preempted was killed with its script, and never writes one.
    fn awaits_exit_file(
        &mut self,
        key: (i64, i64),
        files: &TaskFiles,
        state: Option<TaskState>,
        info: Option<&cli::TaskInfo>,
    ) -> bool {
        let interrupted = info.is_some_and(|i| cli::is_interruption(&i.state));
        let runs_script_end = !interrupted
            && matches!(
                state,
                None | Some(TaskState::Completed) | Some(TaskState::Failed)
            );
        if files.exit_code.is_none() && runs_script_end {
            let since = *self
                .ended_without_file
                .entry(key)
                .or_insert_with(Instant::now);
            if since.elapsed() < self.cfg.grace {
                return true;
            }
        }
        self.ended_without_file.remove(&key);
        false
    }

    /// Moves a completed task's results into its case's directory and records the case done.
    async fn ingest(&self, end: &TaskEnd, task_dir: &Path) -> Result<Ingested, TickError> {
        let src = task_dir.join("out");
        let (data, case) = (self.data_dir.clone(), end.case);
        let tmp = runs::temporary_name(&format!("{case}.ingest"), self.run.id());
        let ingested = tokio::task::spawn_blocking(move || ingest_files(&src, &data, case, &tmp))
            .await
            .map_err(std::io::Error::other)?;
        let summary = match ingested {
            Ok(summary) => summary,
            Err(e) if e.disk_full => return Ok(Ingested::NoSpace(e.text)),
            Err(e) => {
                let why = format!("Slurm task {} completed but {}", end.job_id, e.text);
                return Ok(Ingested::Failed(why));
            }
        };
        let (metrics, cost) = mudcrack_store::case::metrics_of(&summary);
        let rel = mudcrack_store::case::case_dir(case);
        let outcome = db::Outcome::Done {
            result_dir: &rel,
            metrics: &metrics.to_string(),
            cost: &cost.to_string(),
        };
        let changed = self.settle(end, TaskState::Completed, outcome).await?;
        tracing::info!(case, job_id = %end.job_id, changed, "done: results ingested");
        Ok(Ingested::Done)
    }

    /// Settles the task as `stored` and its case as `outcome` says ([`db::settle`]), and
    /// tells the case's watchers; whether the case changed.
    async fn settle(
        &self,
        end: &TaskEnd,
        stored: TaskState,
        outcome: db::Outcome<'_>,
    ) -> Result<bool, TickError> {
        let exit_code = match outcome {
            db::Outcome::Done { .. } => Some(0),
            _ => end.exit_code,
        };
        let changed = db::settle(
            &self.db,
            end.array,
            end.task,
            end.case,
            stored,
            end.slurm_state.as_deref(),
            exit_code,
            outcome,
            queue::now(),
        )
        .await?;
        self.events.case(end.case);
        Ok(changed)
    }
}

/// What became of a completed task's results.
enum Ingested {
    /// In the case's directory, and the case done.
    Done,
    /// Not moved for want of space: the task waits, unsettled.
    NoSpace(String),
    /// Not usable: the attempt failed, with this reason.
    Failed(String),
}

/// A task that has ended, as `Machine::finish` applies it.
struct TaskEnd {
    array: i64,
    task: i64,
    case: i64,
    /// `JOB_TASK`, as Slurm names it.
    job_id: String,
    /// Slurm's state name, if Slurm still knows the task.
    slurm_state: Option<String>,
    exit_code: Option<i64>,
}

impl TaskEnd {
    /// What Slurm and the exit code say of a task that failed.
    fn failure(&self) -> String {
        let job_id = &self.job_id;
        match (self.slurm_state.as_deref(), self.exit_code) {
            (Some(s), Some(c)) => format!("Slurm task {job_id} {s}: exit code {c}"),
            (Some(s), None) => format!("Slurm task {job_id} {s}"),
            (None, Some(c)) => format!("Slurm task {job_id}: exit code {c}"),
            (None, None) => format!(
                "Slurm task {job_id} ended without an exit status (killed, or its node failed) \
                 and Slurm no longer knows it"
            ),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg() -> SlurmConfig {
        SlurmConfig::new(
            "debug".into(),
            PathBuf::from("/shared/mud"),
            PathBuf::from("/opt/mudcrack/bin/mudcrack"),
        )
    }

    #[test]
    fn sbatch_gets_one_argument_per_option_and_the_script_last() {
        let mut c = cfg();
        c.account = Some("soil-lab".into());
        c.throttle = 3;
        c.cpus_per_task = 2;
        c.time_limit = "0:30:00".into();
        let args = c.sbatch_args("a1", 10, Path::new("/shared/mud/arrays/a1"));
        let args: Vec<String> = args
            .iter()
            .map(|a| a.to_string_lossy().into_owned())
            .collect();
        assert_eq!(
            args,
            [
                "--parsable",
                "--job-name=mudcrack-a1",
                "--array=0-9%3",
                "--partition=debug",
                "--account=soil-lab",
                "--time=0:30:00",
                "--cpus-per-task=2",
                "--no-requeue",
                "--export=NONE",
                "--chdir=/shared/mud/arrays/a1",
                "--output=slurm-%a.out",
                "/shared/mud/mudcrack-task.sh",
                "/shared/mud/arrays/a1",
                "/opt/mudcrack/bin/mudcrack",
            ]
        );
    }

    #[test]
    fn a_configuration_slurm_would_refuse_is_refused_naming_the_flag() {
        assert_eq!(cfg().check(), Ok(()));
        for (change, flag) in [
            (
                Box::new(|c: &mut SlurmConfig| c.partition = "--wrap=rm".into())
                    as Box<dyn Fn(&mut SlurmConfig)>,
                "--slurm-partition",
            ),
            (
                Box::new(|c: &mut SlurmConfig| c.partition = "a b".into()),
                "--slurm-partition",
            ),
            (
                Box::new(|c: &mut SlurmConfig| c.account = Some(String::new())),
                "--slurm-account",
            ),
            (
                Box::new(|c: &mut SlurmConfig| c.time_limit = "1h".into()),
                "--slurm-time-limit",
            ),
            (
                Box::new(|c: &mut SlurmConfig| c.array_size = 0),
                "--slurm-array-size",
            ),
            (
                Box::new(|c: &mut SlurmConfig| c.throttle = 0),
                "--slurm-throttle",
            ),
            (
                Box::new(|c: &mut SlurmConfig| c.cpus_per_task = 0),
                "--slurm-cpus-per-task",
            ),
            (
                Box::new(|c: &mut SlurmConfig| c.binary = "mudcrack".into()),
                "--slurm-binary",
            ),
        ] {
            let mut c = cfg();
            change(&mut c);
            let e = c.check().unwrap_err();
            assert!(e.starts_with(flag), "{flag}: {e}");
        }
        for ok in ["30", "1:00:00", "2-12", "2-12:30:00"] {
            let mut c = cfg();
            c.time_limit = ok.into();
            assert_eq!(c.check(), Ok(()), "{ok}");
        }
    }

    #[test]
    fn the_stderr_tail_is_its_last_lines() {
        let dir = std::env::temp_dir().join(format!("mudcrack-tail-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("stderr");
        let text: String = (1..=30).map(|k| format!("line {k}\n")).collect();
        std::fs::write(&p, text).unwrap();
        assert_eq!(tail(&p, 2, 2000), "line 29\nline 30");
        assert_eq!(tail(&dir.join("none"), 2, 2000), "");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
