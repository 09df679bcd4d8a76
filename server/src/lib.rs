//! mudcrack's service: sweeps and their designs, the SQLite job queue, the executors (the
//! in-process worker pool, Slurm), calibration jobs, the event stream and the HTTP API. A
//! case's files are the store's (`mudcrack-store`); the command line (`cli/`) wires this
//! library to the engine, the store and the study tools.

pub mod api;
pub mod calibration;
pub mod disk;
pub mod estimate;
pub mod events;
pub mod exec;
pub mod queue;
pub mod reanalyse;
pub mod runs;
pub mod schema_kit;
pub mod serve;
pub mod sweep;
