//! What a driver shares with its caller: progress reports, the cancel flag, the store of
//! settled packings, and the errors that end a case. The engine does no I/O: the caller
//! decides where reports go and where packings live.

use std::sync::atomic::{AtomicBool, Ordering};

use crate::scene::SceneError;
use crate::world::{Settled, World};

/// Why a case did not finish.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EngineError {
    #[error("invalid scene: {0}")]
    Scene(#[from] SceneError),
    #[error("unstable at step {step} (t = {time_s:.6} s, w = {w_pct:.3} %): {cause}")]
    Unstable {
        step: u64,
        time_s: f64,
        w_pct: f64,
        cause: String,
    },
    #[error("gravity deposition did not settle within {steps} steps (ratio {ratio:.3e})")]
    DidNotSettle { steps: u64, ratio: f64 },
    #[error("step limit of {0} steps reached (numerics.max_steps)")]
    StepLimit(u64),
    #[error("cancelled")]
    Cancelled,
}

impl EngineError {
    pub(crate) fn unstable(world: &World, w_pct: f64, cause: String) -> Self {
        EngineError::Unstable {
            step: world.step,
            time_s: world.time,
            w_pct,
            cause,
        }
    }
}

/// Which part of a case is running.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Stage {
    Depositing,
    Drying,
    Loading,
}

/// A progress report.
#[derive(Debug, Clone, Copy, serde::Serialize)]
pub struct Progress {
    pub stage: Stage,
    /// Fraction of the stage done, 0..1.
    pub fraction: f64,
    pub w_pct: f64,
    pub step: u64,
    pub time_s: f64,
    pub bonds_broken: u64,
}

/// Where settled packings are kept between cases. Deposition is the same for every case
/// that shares the seed and the sample (most points of a sweep over the interface, the
/// drying or the walls), and costs as much as the drying; a store lets them share it.
/// The engine does no I/O: the caller decides where packings live.
pub trait PackingStore: Sync {
    /// The packing stored under `key`, if any (a damaged entry is `None`).
    fn load(&self, key: &str) -> Option<Settled>;
    /// Stores a packing; failures are the store's to report, the run goes on.
    fn save(&self, key: &str, settled: &Settled);
}

/// How a caller watches and stops a run.
#[derive(Default)]
pub struct Control<'a> {
    pub cancel: Option<&'a AtomicBool>,
    pub progress: Option<&'a (dyn Fn(&Progress) + Sync)>,
    pub packings: Option<&'a dyn PackingStore>,
}

impl std::fmt::Debug for Control<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Control")
            .field("cancel", &self.cancel)
            .field("progress", &self.progress.is_some())
            .field("packings", &self.packings.is_some())
            .finish()
    }
}

impl Control<'_> {
    pub(crate) fn check_cancel(&self) -> Result<(), EngineError> {
        match self.cancel {
            Some(c) if c.load(Ordering::Relaxed) => Err(EngineError::Cancelled),
            _ => Ok(()),
        }
    }

    pub(crate) fn report(&self, stage: Stage, fraction: f64, w: f64, world: &World, broken: u64) {
        if let Some(cb) = self.progress {
            cb(&Progress {
                stage,
                fraction,
                w_pct: w,
                step: world.step,
                time_s: world.time,
                bonds_broken: broken,
            });
        }
    }
}
