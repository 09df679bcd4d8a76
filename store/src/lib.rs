//! mudcrack's case store: a case's result directory (`summary.json` and its Parquet tables),
//! the settled packings that cases share, and the files exchanged with another DEM code. The
//! service and the study tools both read results through it.
//!
//! It does file I/O only: no async runtime, no database, no HTTP.

pub mod case;
pub mod cases_table;
pub mod packings;
pub mod peer;
pub mod results;
pub mod temporary;
