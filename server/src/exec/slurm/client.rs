//! What the Slurm executor asks of a cluster, as a trait: [`SlurmCommands`] runs Slurm's
//! command-line clients, and the tests run the executor against a cluster in memory.

use std::collections::HashMap;
use std::ffi::OsString;
use std::future::Future;

use super::cli::{self, CliError, TaskInfo};

/// A Slurm cluster, as the executor sees it.
pub trait SlurmClient: Send + Sync + 'static {
    /// The clients' version; fails when they are missing or cannot reach the controller.
    fn version(&self) -> impl Future<Output = Result<String, CliError>> + Send;

    /// Submits an array with the arguments of [`super::SlurmConfig::sbatch_args`]; its job
    /// id. [`CliError::Failed`] means Slurm refused it; any other error leaves open whether
    /// it was submitted.
    fn sbatch(&self, args: &[OsString]) -> impl Future<Output = Result<i64, CliError>> + Send;

    /// The job id of this user's array named `name` (`mudcrack-<dir name>`), in any state.
    fn find_array(&self, name: &str) -> impl Future<Output = Result<Option<i64>, CliError>> + Send;

    /// The tasks of array `job` Slurm still knows, by task index; empty once it has
    /// forgotten the array.
    fn tasks(
        &self,
        job: i64,
    ) -> impl Future<Output = Result<HashMap<i64, TaskInfo>, CliError>> + Send;

    /// Ends tasks `tasks` of array `job`.
    fn scancel(&self, job: i64, tasks: &[i64])
    -> impl Future<Output = Result<(), CliError>> + Send;
}

/// The real cluster: `sbatch`, `squeue`, `scontrol` and `scancel`, each spawned with an
/// argument vector (see [`cli::run`]).
#[derive(Debug, Clone, Copy, Default)]
pub struct SlurmCommands;

impl SlurmClient for SlurmCommands {
    async fn version(&self) -> Result<String, CliError> {
        cli::run("sbatch", &["--version".into()]).await
    }

    async fn sbatch(&self, args: &[OsString]) -> Result<i64, CliError> {
        let out = cli::run("sbatch", args).await?;
        cli::parse_sbatch(&out).ok_or(CliError::Unexpected {
            program: "sbatch".into(),
            output: out,
        })
    }

    async fn find_array(&self, name: &str) -> Result<Option<i64>, CliError> {
        let out = cli::run(
            "squeue",
            &[
                "--noheader".into(),
                "--me".into(),
                "--states=all".into(),
                format!("--name={name}").into(),
                "--format=%F".into(),
            ],
        )
        .await?;
        Ok(out.lines().find_map(|l| l.trim().parse::<i64>().ok()))
    }

    async fn tasks(&self, job: i64) -> Result<HashMap<i64, TaskInfo>, CliError> {
        let args = [
            "show".into(),
            "job".into(),
            "--oneliner".into(),
            job.to_string().into(),
        ];
        match cli::run("scontrol", &args).await {
            Ok(out) => Ok(cli::parse_scontrol(&out, job)),
            // Purged after MinJobAge, and there is no accounting to ask.
            Err(e) if cli::is_unknown_job(&e) => Ok(HashMap::new()),
            Err(e) => Err(e),
        }
    }

    async fn scancel(&self, job: i64, tasks: &[i64]) -> Result<(), CliError> {
        let ids: Vec<OsString> = tasks.iter().map(|t| format!("{job}_{t}").into()).collect();
        cli::run("scancel", &ids).await.map(drop)
    }
}
