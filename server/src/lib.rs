//! mudcrack's service: sweeps and their designs, the executors (the in-process worker pool,
//! Slurm), calibration jobs, the event stream and the HTTP API. A case's files are the
//! store's (`mudcrack-store`) and its row in SQLite the queue's (`mudcrack-queue`); the
//! command line (`cli/`) wires this library to the engine, the store and the study tools.

pub mod api;
pub mod calibration;
pub mod disk;
pub mod estimate;
pub mod events;
pub mod exec;
/// The job queue is its own crate, so the storage layer cannot reach up into the API or the
/// executors; `crate::queue` names it here.
pub use mudcrack_queue as queue;
pub mod reanalyse;
pub mod runs;
pub mod schema_kit;
pub mod serve;
pub mod sweep;
