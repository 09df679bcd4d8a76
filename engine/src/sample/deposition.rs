//! Gravity deposition: particles of random radius on a jittered grid (the grid method) settle
//! in a container until quasi-static. The packing is not a physical history, only a start for
//! the drying, so the protocol is chosen for speed where the packing's statistics allow:
//!
//! - **Compaction under boosted gravity.** The frictionless disks fall and compact under
//!   [`GRAVITY_BOOST`] times the scene's gravity. Rearrangement is driven by the weight, so it
//!   runs about sqrt(boost) times faster in time at the same step (the step is set by mass and
//!   stiffness, not by gravity).
//! - **Unloading in halvings.** Whenever the packing is settled to [`STAGE_RATIO`] at the
//!   current gravity, gravity halves, down to the scene's own. One jump from the boost to 1 g
//!   sets the frictionless packing creeping again (measured: as many steps as no boost).
//! - **Locked by friction at true gravity.** The last stage, at the scene's gravity, runs with
//!   [`LOCK_FRICTION`] on every contact, so that nothing slides while the overlaps relax; it
//!   ends on the scene's `numerics.settle_ratio`. The arrangement is the frictionless one of
//!   the compaction: friction only stops the creep of a packing already dense. Without the
//!   lock this stage alone took 30-80 thousand steps, with it 2-3 thousand (measured at 32 g).
//!
//! The protocol keeps the packing's statistics (area fraction, bonds per particle) of a
//! deposition at true gravity in about a ninth of its steps; docs/PERFORMANCE.md
//! ("Deposition") has the measurements and compares the cracks that grow from both
//! protocols over seeds (`cargo run --release -p mudcrack-engine --example deposit -- SEED`
//! measures one seed).

use glam::DVec2;

use crate::control::{Control, EngineError, PackingStore, Stage};
use crate::outcome::WallId;
use crate::rng::Rng;
use crate::scene::{Deposition, Scene};
use crate::step::{MassScale, StepParams, Stepper, Strength};
use crate::world::{Particles, Settled, Wall, World};

use super::{Bottom, SampleSpec};

/// Area fraction the grid generation aims for after settling; the surplus is trimmed off.
const GENERATED_AREA_FRACTION: f64 = 0.95;
/// Smallest local damping of the gravity deposition (PFC's default).
const DEPOSITION_DAMPING: f64 = 0.7;
/// Time step of the deposition, as a fraction of the critical step. Deposition is a fixed
/// protocol that makes a packing, not a part of the drying whose numerics a study varies:
/// `numerics.dt_safety` and `numerics.mass_scaling` act on the drying (or loading) alone, so
/// cases that differ only in them start from the same packing.
const DEPOSITION_DT_SAFETY: f64 = 0.8;
/// Verlet skin of the deposition, as a fraction of radius_min (the drying uses
/// `numerics.skin_ratio`). The staged protocol moves particles fast under its boosted
/// gravity: at 0.1 it rebuilt the neighbour lists every 10 steps, which took 43 % of its time
/// (measured at 32 g); at 0.5 and 16 g, every 67 steps and 12 % (baseline, seed 1).
const STAGED_SKIN_RATIO: f64 = 0.5;
/// The skin of the protocol at gravity, as in engine 0.2.0.
const AT_GRAVITY_SKIN_RATIO: f64 = 0.1;
/// Gravity of the compaction stage, in units of the scene's gravity. Overlaps grow with it:
/// on the baseline the bottom layer's weight strain is about 0.1 % at 1 g (rho g H / Ec =
/// 2,000 kg/m^3 * 9.81 * 0.03 m / 0.67 MPa), 3 % at 32 g. Higher boosts compact the packing
/// further (area fraction 0.852 at 128 g, against 0.845 at 1 g).
pub const GRAVITY_BOOST: f64 = 16.0;
/// The settle ratio that ends each boosted stage (gravity then halves).
pub const STAGE_RATIO: f64 = 0.01;
/// Friction of every contact in the last stage, at the scene's gravity.
pub const LOCK_FRICTION: f64 = 0.5;
/// Deposition gives up after this many steps.
const MAX_SETTLE_STEPS: u64 = 3_000_000;
/// The settle criterion is evaluated every this many steps.
const SETTLE_CHECK_EVERY: u64 = 200;

/// Everything gravity deposition depends on, and nothing else: two scenes with equal
/// inputs settle to the same bits, so a settled packing is stored and reused under the
/// hash of these inputs (see [`crate::control::PackingStore`]).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct DepositionInputs {
    pub engine: &'static str,
    pub seed: u64,
    pub radius_min: f64,
    pub radius_max: f64,
    pub length: f64,
    pub height: f64,
    pub bottom: Bottom,
    pub friction: f64,
    /// Density (kg/m^3) and contact modulus Ec (Pa) at the initial water content.
    pub density: f64,
    pub ec: f64,
    pub gravity: f64,
    pub dt_safety: f64,
    pub damping: f64,
    pub skin_ratio: f64,
    pub settle_ratio: f64,
    /// The staged protocol of the module's header: boost, stage ratio, lock friction.
    pub gravity_boost: f64,
    pub stage_ratio: f64,
    pub lock_friction: f64,
    /// Initial water content, %: only reported in errors (density and Ec carry its effect).
    pub w_initial_pct: f64,
    /// The speed that counts as a blow-up during deposition, m/s.
    pub v_bound: f64,
}

impl DepositionInputs {
    pub fn new(scene: &Scene, spec: &SampleSpec) -> Self {
        let mat = crate::laws::Material::new(scene);
        let w0 = scene.drying.w_initial_pct;
        DepositionInputs {
            engine: crate::ENGINE_VERSION,
            seed: scene.seed,
            radius_min: scene.sample.radius_min_mm * 1e-3,
            radius_max: scene.sample.radius_max_mm * 1e-3,
            length: spec.length,
            height: spec.height,
            // The settled layer settles on the flat floor, so it shares the flat base's
            // packings.
            bottom: match spec.bottom {
                Bottom::SettledLayer => Bottom::Wall,
                b => b,
            },
            friction: scene.sample.deposition_friction,
            density: mat.density(w0),
            ec: mat.ec(w0),
            gravity: scene.numerics.gravity,
            dt_safety: DEPOSITION_DT_SAFETY,
            // Preparation is the same whatever the drying's numerics: undamped deposition
            // would never settle, so it takes at least PFC's default damping.
            damping: scene.numerics.damping.max(DEPOSITION_DAMPING),
            skin_ratio: match scene.sample.deposition {
                Deposition::Staged => STAGED_SKIN_RATIO,
                Deposition::AtGravity => AT_GRAVITY_SKIN_RATIO,
            },
            settle_ratio: scene.numerics.settle_ratio,
            gravity_boost: match scene.sample.deposition {
                Deposition::Staged => {
                    compaction_boost(spec.bottom, scene.sample.radius_min_mm * 1e-3)
                }
                Deposition::AtGravity => 1.0,
            },
            stage_ratio: STAGE_RATIO,
            lock_friction: LOCK_FRICTION,
            w_initial_pct: w0,
            v_bound: deposition_speed_bound(scene, spec.length.max(spec.height)),
        }
    }

    /// Hex SHA-256 of the inputs: the name of a stored packing.
    pub fn key(&self) -> String {
        use sha2::{Digest, Sha256};
        let json = serde_json::to_vec(self).expect("deposition inputs serialise");
        Sha256::digest(json)
            .iter()
            .map(|b| format!("{b:02x}"))
            .collect()
    }
}

/// The compaction's gravity boost on `bottom`: [`GRAVITY_BOOST`], less on a row of base
/// particles smaller than the soil's smallest ones (`soil_rmin`, m).
///
/// The engine refuses an overlap beyond half the smaller radius of a contact (`step.rs`). A
/// soil particle resting on the base row carries the weight of the column above it, boosted,
/// and more in a force chain: its overlap is F / kn with F proportional to the boost and
/// kn = 2 rb Ec / (r + rb), nearly proportional to rb when rb < r. Against the limit rb / 2
/// the overlap grows as boost / rb^2. At rb = 0.1 mm and 16 g two of seeds 1-5 crossed it (a
/// soil particle on the base, at steps 18,234 and 20,329 of the deposition); so below
/// rb = soil_rmin the boost falls as (rb / soil_rmin)^2, which keeps the ratio of the
/// smallest base the full boost is used on (rb = soil_rmin), down to the scene's own gravity:
/// 2.2 times at rb = 0.1 mm under the baseline's 0.27 mm soil.
pub fn compaction_boost(bottom: Bottom, soil_rmin: f64) -> f64 {
    match bottom {
        Bottom::Particles { radius, .. } if radius < soil_rmin => {
            (GRAVITY_BOOST * (radius / soil_rmin).powi(2)).max(1.0)
        }
        _ => GRAVITY_BOOST,
    }
}

/// The blow-up speed of gravity deposition: as [`crate::drying::speed_bound`], at the initial water
/// content (nothing has shrunk yet, and no bond exists).
fn deposition_speed_bound(scene: &Scene, size: f64) -> f64 {
    let mat = crate::laws::Material::new(scene);
    let w0 = scene.drying.w_initial_pct;
    let rmin = scene.sample.radius_min_mm * 1e-3;
    let m_min = mat.density(w0) * std::f64::consts::PI * rmin * rmin;
    let release = mat.tn(w0) / (mat.ec(w0) * m_min).sqrt();
    let fall = (2.0 * scene.numerics.gravity.max(9.81) * size).sqrt();
    100.0 * fall.max(release)
}

/// The settled packing of `inputs`: the one in `store` when it has it (then no stepper),
/// else deposited now, saved to `store`, and returned with the deposition's stepper (its
/// rebuilds and stage times).
pub fn load_or_deposit(
    inputs: &DepositionInputs,
    store: Option<&dyn PackingStore>,
    ctrl: &Control,
) -> Result<(Settled, Option<Stepper>), EngineError> {
    let key = inputs.key();
    if let Some(settled) = store.and_then(|s| s.load(&key)) {
        return Ok((settled, None));
    }
    let (settled, deposition) = deposit(inputs, ctrl)?;
    if let Some(store) = store {
        store.save(&key, &settled);
    }
    Ok((settled, Some(deposition)))
}

/// Generates particles on a jittered grid and lets them settle under gravity until the
/// mean unbalanced force is a small fraction of the mean contact force.
pub fn deposit(inp: &DepositionInputs, ctrl: &Control) -> Result<(Settled, Stepper), EngineError> {
    let (rmin, rmax) = (inp.radius_min, inp.radius_max);
    let (length, height) = (inp.length, inp.height);
    let mut rng = Rng::new(inp.seed);

    // Grid method: cells a little wider than the largest particle; enough rows that the
    // settled packing overfills the height.
    let mean_r2 = (rmin * rmin + rmin * rmax + rmax * rmax) / 3.0;
    let mean_area = std::f64::consts::PI * mean_r2;
    let n_gen = (GENERATED_AREA_FRACTION * length * height / mean_area).ceil() as usize;
    let cell = 2.05 * rmax;
    let cols = ((length / cell).floor() as usize).max(1);
    let cell_x = length / cols as f64;
    let mut parts = Particles::default();
    for k in 0..n_gen {
        let (col, row) = (k % cols, k / cols);
        let r = rmin + (rmax - rmin) * rng.uniform();
        let slack_x = (0.5 * cell_x - r).max(0.0);
        let slack_y = (0.5 * cell - r).max(0.0);
        let x = (col as f64 + 0.5) * cell_x + slack_x * (2.0 * rng.uniform() - 1.0);
        let y = (row as f64 + 0.5) * cell + slack_y * (2.0 * rng.uniform() - 1.0);
        parts.push(DVec2::new(x, y), r, false);
    }
    let n_soil = parts.len();
    let mut walls = vec![
        Wall {
            id: WallId::Left,
            point: DVec2::ZERO,
            normal: DVec2::X,
            bond_factor: 0.0,
            friction: 0.0,
        },
        Wall {
            id: WallId::Right,
            point: DVec2::new(length, 0.0),
            normal: -DVec2::X,
            bond_factor: 0.0,
            friction: 0.0,
        },
    ];
    match inp.bottom {
        Bottom::Particles { radius: rb, gap } => {
            let nb = ((length / (2.0 * rb + gap)).floor() as usize).max(1);
            let spacing = length / nb as f64;
            for b in 0..nb {
                parts.push(DVec2::new((b as f64 + 0.5) * spacing, -rb), rb, true);
            }
        }
        Bottom::Wall | Bottom::SettledLayer => walls.push(Wall {
            id: WallId::Base,
            point: DVec2::ZERO,
            normal: DVec2::Y,
            bond_factor: 0.0,
            friction: inp.friction,
        }),
    }
    parts.n_free = n_soil;
    parts.set_masses(&|_| inp.density, 1.0, inp.gravity);

    let mut world = World {
        particles: parts,
        walls,
        friction_soil: inp.friction,
        friction_base: inp.friction,
        base_bond_factor: 1.0,
        ..Default::default()
    };
    let mut stepper = Stepper::new(inp.skin_ratio * rmin);
    // No bond exists yet, so the strength never matters; Ec sets the stiffness.
    let strength = Strength::Uniform {
        ec: inp.ec,
        tn: 0.0,
    };
    // PFC's "ratio" criterion, at each stage's gravity.
    let mut dt = 0.0;
    let mut boost = inp.gravity_boost.max(1.0);
    let v_bound = inp.v_bound * boost.sqrt();
    let ratio = loop {
        if world.step.is_multiple_of(100) {
            dt = inp.dt_safety * stepper.critical_dt(&mut world, strength, MassScale::ONE);
        }
        let scale = MassScale {
            weight: boost,
            ..MassScale::ONE
        };
        let params = StepParams {
            dt,
            damping: inp.damping,
            strength,
            v_bound,
            scale,
            next_radius_factor: None,
        };
        stepper
            .step(&mut world, &params)
            .map_err(|f| EngineError::unstable(&world, inp.w_initial_pct, f.to_string()))?;
        if world.step.is_multiple_of(SETTLE_CHECK_EVERY) {
            let ratio = stepper.unbalanced_ratio(&world, scale);
            ctrl.check_cancel()?;
            // Progress on a log scale from ratio 1 down to the target ratio, over the stages:
            // each boosted stage counts as one step of that scale.
            let goal = if boost > 1.0 {
                inp.stage_ratio
            } else {
                inp.settle_ratio
            };
            let stages_left = boost.log2().ceil();
            let stage_fraction = (ratio.max(goal).ln() / goal.ln()).clamp(0.0, 1.0);
            let stages = inp.gravity_boost.max(1.0).log2().ceil() + 1.0;
            let fraction = ((stages - 1.0 - stages_left) + stage_fraction) / stages;
            ctrl.report(Stage::Depositing, fraction, inp.w_initial_pct, &world, 0);
            let settled_enough = world.step > 2 * SETTLE_CHECK_EVERY;
            if boost > 1.0 {
                if ratio < inp.stage_ratio && settled_enough {
                    boost = (0.5 * boost).max(1.0);
                    if boost == 1.0 {
                        let mu = inp.lock_friction.max(inp.friction);
                        world.friction_soil = mu;
                        world.friction_base = mu;
                    }
                }
            } else if ratio < inp.settle_ratio && settled_enough {
                break ratio;
            }
            if world.step >= MAX_SETTLE_STEPS {
                return Err(EngineError::DidNotSettle {
                    steps: world.step,
                    ratio,
                });
            }
        }
    };
    let settled = Settled {
        particles: world.particles,
        walls: world.walls,
        steps: world.step,
        ratio,
    };
    Ok((settled, stepper))
}
