//! The service side of mudcrack: result files of a case (Parquet tables and
//! `summary.json`), sweeps, the SQLite job queue, the worker pool and the HTTP API.
//! The `mudcrack` binary's commands are built on this library.

pub mod api;
pub mod calibration;
pub mod case;
pub mod cases_table;
pub mod estimate;
pub mod events;
pub mod exec;
pub mod packings;
pub mod queue;
pub mod reanalyse;
pub mod results;
pub mod runs;
pub mod sensitivity;
pub mod serve;
pub mod sweep;
