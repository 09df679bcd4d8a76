//! Where queued cases run. An [`Executor`] takes cases from the queue in the database and
//! settles them there; the API and the executor meet in the database. Two exist: the
//! in-process worker pool ([`pool::WorkerPool`]) and job arrays on a Slurm cluster
//! ([`slurm::SlurmExecutor`]), which reaches Slurm only through a [`slurm::SlurmClient`].
//! The pool has one shortcut besides: a cancel through the API also sets the engine's cancel
//! flag of a case running in this process at once ([`pool::RunningCases`]), where Slurm's
//! rounds find the cancel in the database and scancel.

use std::future::Future;
use std::pin::Pin;

pub mod cores;
pub mod pool;
pub mod slurm;

/// Which executor `serve` starts.
#[derive(Debug, Clone, Default)]
pub enum ExecutorConfig {
    /// The in-process worker pool (`workers` OS threads).
    #[default]
    Pool,
    /// Job arrays on a Slurm cluster.
    Slurm(slurm::SlurmConfig),
}

/// A started executor.
pub trait Executor: std::fmt::Debug + Send {
    /// What `GET /api/health` calls it: `pool` or `slurm`.
    fn kind(&self) -> crate::queue::ExecutorKind;

    /// Most cases it runs at once: the divisor of a sweep's ETA.
    fn concurrency(&self) -> usize;

    /// Stops taking cases and returns once it has. What becomes of the cases it holds is
    /// its own: the pool hands them back to the queue, Slurm's arrays run on.
    fn shutdown(self: Box<Self>) -> Pin<Box<dyn Future<Output = ()> + Send>>;
}
