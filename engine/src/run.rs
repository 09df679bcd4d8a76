//! Runs one case: hands its scene to the driver of its kind, the drying
//! ([`crate::drying`]) or the tensile test ([`crate::tensile`]).

use crate::control::{Control, EngineError};
use crate::outcome::Outcome;
use crate::scene::{Kind, Scene};
use crate::{drying, tensile};

// The service and its benches name these through `run`.
pub use crate::control::PackingStore;
pub use crate::drying::{Desiccation, desiccation_spec};

/// Runs one case.
pub fn run(scene: &Scene, ctrl: &Control) -> Result<Outcome, EngineError> {
    scene.validate()?;
    match scene.kind {
        Kind::Desiccation => drying::dry(scene, ctrl),
        Kind::TensileTest => tensile::tensile_test(scene, ctrl),
    }
}
