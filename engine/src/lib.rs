//! mudcrack's DEM engine: the 2D bonded-disk desiccation model of the paper
//! (bottom-initiated radial desiccation cracking; PFC2D linear contact bond model).
//!
//! The engine does no I/O: no files, no network, no async runtime. A caller hands it a
//! [`Scene`], and gets back an [`Outcome`] (micro-crack log, time series, snapshots, cost);
//! it watches progress and cancels through [`Control`]. Results are bit-identical for the
//! same scene and seed, whatever the thread count of the rayon pool it runs in.

pub mod calibrate;
pub mod control;
pub mod cracks;
pub mod drying;
pub mod exchange;
pub mod lanes;
pub mod law;
pub mod laws;
pub mod outcome;
pub mod phases;
pub mod render;
pub mod rng;
pub mod run;
pub mod sample;
pub mod scene;
pub mod step;
pub mod tensile;
pub mod vtk;
pub mod world;

pub use control::{Control, EngineError, Progress, Stage};
pub use outcome::Outcome;
pub use run::run;
pub use scene::{Kind, Scene, SceneError};

/// Version of the engine; part of every case's content hash, so a changed engine never
/// reuses results of an older one.
pub const ENGINE_VERSION: &str = concat!("mudcrack-engine ", env!("CARGO_PKG_VERSION"));
