//! The exact cases both codes run step by step (docs/VERIFICATION.md, part a): two bonded
//! disks pulled apart, sheared and pushed back; a small lattice settling under gravity on
//! an unbonded base; a real sample of a few hundred particles drying. Each is small enough
//! to record every step (or every few) in both codes.

use glam::DVec2;

use super::StartState;
use super::trace::{ExactCase, Move, Protocol};
use crate::control::{Control, EngineError};
use crate::drying::desiccation_spec;
use crate::laws::Material;
use crate::outcome::PackingInfo;
use crate::sample::prepare;
use crate::scene::Scene;
use crate::step::{MassScale, Strength};
use crate::world::{BONDED, Contact, Particles, World};

/// Radius of the disks of the synthetic cases, m (the soil's mean).
const R: f64 = 0.3e-3;

/// All exact cases, in the order VERIFICATION.md lists them. The drying bar deposits a
/// packing (a few seconds), through `ctrl`'s packing store if it has one.
pub fn all(ctrl: &Control) -> Result<Vec<ExactCase>, EngineError> {
    let (lattice, bar) = (lattice(), drying_bar(ctrl)?);
    Ok(vec![
        two_disks(),
        without_damping(&lattice),
        lattice,
        without_damping(&bar),
        bar,
    ])
}

/// `case` with no local damping (its name gains `-undamped`): the damping takes sign(v),
/// which turns round-off of a velocity near zero into a difference of 70 % of the force,
/// so damped cases agree only as long as no velocity sits within round-off of zero.
fn without_damping(case: &ExactCase) -> ExactCase {
    let mut c = case.clone();
    c.name.push_str("-undamped");
    c.description.push_str(", without damping");
    c.start.scene.numerics.damping = 0.0;
    c.start.model.damping = 0.0;
    c.start.content_hash = c.start.scene.content_hash();
    c
}

/// A scene for the synthetic cases: the baseline's laws, at w0 throughout.
fn synthetic_scene(gravity: f64, bond_factor: f64) -> Scene {
    let mut scene = Scene::default();
    scene.numerics.gravity = gravity;
    scene.base.bond_factor = bond_factor;
    scene
}

/// The start state of a hand-built world whose particles are `parts` (soil first, then
/// grips, then base) and whose links are `contacts` (bonded or not).
fn start_of(scene: &Scene, mut parts: Particles, mut contacts: Vec<Contact>) -> StartState {
    let rho = Material::new(scene).density(scene.drying.w_initial_pct);
    parts.set_masses(&|_| rho, 1.0, scene.numerics.gravity);
    contacts.sort_by_key(|c| (c.i, c.j));
    let soil: Vec<usize> = (0..parts.len()).filter(|&k| !parts.is_base[k]).collect();
    let (lo, hi) = parts
        .pos
        .iter()
        .fold((DVec2::INFINITY, DVec2::NEG_INFINITY), |(lo, hi), &p| {
            (lo.min(p), hi.max(p))
        });
    let bonds = contacts.iter().filter(|c| c.state == BONDED).count() as u32;
    let soil_base = contacts
        .iter()
        .filter(|c| c.state == BONDED && c.soil_base)
        .count() as u32;
    let info = PackingInfo {
        soil_particles: soil.len() as u32,
        base_particles: (parts.len() - soil.len()) as u32,
        bonds,
        soil_base_bonds: soil_base,
        wall_bonds: 0,
        bonds_per_particle: 2.0 * (bonds - soil_base) as f64 / soil.len().max(1) as f64,
        area_fraction: 0.0,
        length_m: hi.x - lo.x + 2.0 * R,
        height_m: hi.y + R,
        mean_radius_m: R,
        settle_steps: 0,
        settle_ratio: 0.0,
    };
    let world = World {
        particles: parts,
        contacts,
        friction_soil: scene.soil.friction,
        friction_base: scene.base.friction,
        base_bond_factor: scene.base.bond_factor,
        ..Default::default()
    };
    let skin = scene.numerics.skin_ratio * scene.sample.radius_min_mm * 1e-3;
    StartState::of_world(scene, &world, &info, skin, 0)
}

fn bond(parts: &Particles, i: u32, j: u32) -> Contact {
    let mut c = Contact::new(i, j, parts.is_base[i as usize] || parts.is_base[j as usize]);
    c.state = BONDED;
    let gap = (parts.pos[j as usize] - parts.pos[i as usize]).length()
        - parts.radius[i as usize]
        - parts.radius[j as usize];
    c.gap_ref = gap.max(0.0);
    c
}

/// Two pairs of bonded disks, each a moving disk (kinematic, ids 0 and 1) bonded to a fixed
/// one (base, ids 2 and 3), no gravity, so that the bond law alone sets the forces. Steps of
/// 2 us; kn = Ec(26.2 %) = 0.670 MN/m for equal disks, Tn = Ts = 5.84 N (Table 2).
/// - Pair 0-2: disk 0 pulls away (+x, 2 nm a step) for 1,000 steps (Fn = kn x 2 um =
///   1.34 N), then moves sideways (+y, 4 nm a step): Fs grows by kn x 4 nm = 2.68 mN a step
///   and the bond breaks in shear when |Fs| > Ts, 5.84 N / 2.68 mN = 2,180 steps later
///   (step 3,180). The disks, 2 um apart, then carry nothing until disk 0 comes back
///   (-x, 4 nm, and +y, 2 nm a step, from step 3,500): after 500 steps they touch, and the
///   contact is frictional: Fn grows by 2.68 mN a step, the shear trial by 1.34 mN, more
///   than mu = 0.25 of Fn allows, so it slides at |Fs| = mu |Fn|.
/// - Pair 1-3: disk 1 pulls away (+x, 2 nm a step) until the bond breaks in tension, Fn >
///   Tn at a stretch of 5.84 N / kn = 8.72 um (step 4,360), then from step 5,000 comes back
///   (-x, 6 nm a step) and touches again 1,667 steps later, a fresh contact in compression.
fn two_disks() -> ExactCase {
    let scene = synthetic_scene(0.0, 1.0);
    let mut parts = Particles::default();
    let far = DVec2::new(10e-3, 0.0);
    parts.push(DVec2::new(2.0 * R, 0.0), R, false);
    parts.push(far + DVec2::new(2.0 * R, 0.0), R, false);
    parts.push(DVec2::ZERO, R, true);
    parts.push(far, R, true);
    parts.n_free = 0;
    let contacts = vec![bond(&parts, 0, 2), bond(&parts, 1, 3)];
    let start = start_of(&scene, parts, contacts);
    let mv = |at_step, particle, vx, vy| Move {
        at_step,
        particle,
        vx,
        vy,
    };
    ExactCase {
        name: "two-disks".into(),
        description: "two bonded pairs under prescribed motion: the bond law (Eqs. 1-6), a \
                      break in shear, a break in tension, Coulomb sliding after a break, a \
                      fresh contact"
            .into(),
        protocol: Protocol {
            dt_s: 2e-6,
            steps: 7000,
            drying: false,
            moves: vec![
                mv(0, 0, 1e-3, 0.0),
                mv(1000, 0, 0.0, 2e-3),
                mv(3500, 0, -2e-3, 1e-3),
                mv(0, 1, 1e-3, 0.0),
                mv(5000, 1, -3e-3, 0.0),
            ],
            record_every: 1,
        },
        start,
    }
}

/// A triangular lattice of 5 rows of 7 equal disks, bonded to each other, resting
/// unbonded (d = 0) on a row of 9 fixed base disks, every pair overlapping by 6 nm (less the
/// jitter below) at the start; gravity and damping 0.7 for 3,000 steps. The lattice settles onto the base:
/// the weight of a column of 5 disks, 5 x 2008 kg/m^3 x pi R^2 x 9.81 = 0.0279 N, over kn
/// = Ec(26.2 %) = 0.67 MN/m is an overlap of about 40 nm, reached in a few hundred steps.
fn lattice() -> ExactCase {
    let scene = synthetic_scene(9.81, 0.0);
    let pitch = 2.0 * R * (1.0 - 1e-5);
    let row = pitch * 3f64.sqrt() / 2.0;
    let mut parts = Particles::default();
    let (rows, cols, base) = (5usize, 7usize, 9usize);
    // Each free disk is moved by up to 1 nm (the overlaps are 6 nm): a perfect lattice has
    // torques and some forces that cancel to exactly 0 in one code and to 1e-19 in the
    // other, and local damping, which takes sign(v), damps the second only (see
    // docs/VERIFICATION.md). Off the symmetry, no velocity sits at round-off.
    let mut rng = crate::rng::Rng::new(7);
    let mut jitter = || 1e-9 * (2.0 * rng.uniform() - 1.0);
    for r in 0..rows {
        for c in 0..cols {
            let x = pitch * (c as f64 + 0.5 + 0.5 * (r % 2) as f64) + jitter();
            let y = row * (r as f64 + 1.0) + jitter();
            parts.push(DVec2::new(x, y), R, false);
        }
    }
    parts.n_free = parts.len();
    for b in 0..base {
        parts.push(DVec2::new(pitch * b as f64, 0.0), R, true);
    }
    let n = parts.len() as u32;
    let mut contacts = Vec::new();
    for i in 0..n {
        for j in i + 1..n {
            let d = (parts.pos[j as usize] - parts.pos[i as usize]).length();
            // Base particles do not touch each other in mudcrack (only pairs with a free
            // particle are listed).
            if d < 2.0 * R && !parts.is_base[i as usize] {
                let c = if parts.is_base[j as usize] {
                    Contact::new(i, j, true)
                } else {
                    bond(&parts, i, j)
                };
                contacts.push(c);
            }
        }
    }
    ExactCase {
        name: "lattice".into(),
        description: "a bonded triangular lattice settling under gravity on an unbonded \
                      base: weight, damping, compression and Coulomb friction at the base"
            .into(),
        protocol: Protocol {
            dt_s: 4e-6,
            steps: 3000,
            drying: false,
            moves: Vec::new(),
            record_every: 1,
        },
        start: start_of(&scene, parts, contacts),
    }
}

/// A real sample, 14 x 6 mm (about 250 particles), deposited and bonded as any case, dried
/// at 25 times the paper's rate for 4,000 steps at a fixed step (the scene's rule at the
/// start): w falls from 26.2 % by about 2.5 %, past the first breaks. Recorded every 20
/// steps.
fn drying_bar(ctrl: &Control) -> Result<ExactCase, EngineError> {
    let mut scene = Scene::default();
    scene.sample.length_mm = 14.0;
    scene.sample.height_mm = 6.0;
    scene.numerics.drying_speedup = 25.0;
    scene.validate()?;
    let mut prepared = prepare(&scene, desiccation_spec(&scene), ctrl)?;
    let mat = Material::new(&scene);
    let w0 = scene.drying.w_initial_pct;
    let dt = scene.numerics.dt_safety
        * prepared.stepper.critical_dt(
            &mut prepared.world,
            Strength::Uniform {
                ec: mat.ec(w0),
                tn: mat.tn(w0),
            },
            MassScale::ONE,
        );
    // The step must stay stable while Ec grows: Ec(23.7 %) = 0.833 MPa is 1.24 times
    // Ec(26.2 %) = 0.670 MPa, so the critical step shrinks to 1/sqrt(1.24) = 0.90 of the
    // start's (the masses change by under 4 %), and 0.6 of the start's step stays below
    // 0.67 of it.
    Ok(ExactCase {
        name: "drying-bar".into(),
        description: "a deposited 14 x 6 mm sample drying (uniformly, 25 times faster than \
                      the paper) from 26.2 % for 4,000 steps: shrinkage, Eqs. 8, 11, 15 and \
                      16 at every step, breaks of a real packing"
            .into(),
        protocol: Protocol {
            dt_s: dt,
            steps: 4000,
            drying: true,
            moves: Vec::new(),
            record_every: 20,
        },
        start: StartState::of(&scene, &prepared),
    })
}
