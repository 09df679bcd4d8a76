//! The service side of mudcrack: result files of a case (Parquet tables and
//! `summary.json`). The `mudcrack` binary's commands are built on this library.

pub mod case;
pub mod results;
