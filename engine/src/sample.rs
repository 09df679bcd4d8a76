//! Sample preparation: the grid method (particles of random radius on a jittered grid),
//! gravity deposition in a container until quasi-static, trimming to the sample height,
//! memory ordering by columns, and bonding of the touching pairs.

use glam::DVec2;

use crate::control::{Control, EngineError, PackingStore, Stage};
use crate::outcome::{PackingInfo, WallId};
use crate::rng::Rng;
use crate::scene::Scene;
use crate::step::{MassScale, StepParams, Stepper, Strength};
/// Deposition settles a packing; where its type lives, stores can name it too.
pub use crate::world::Settled;
use crate::world::{BONDED, Particles, Wall, World};

/// The bottom of the container.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub enum Bottom {
    /// A row of fixed base particles of this radius (m), their tops at y = 0.
    Particles(f64),
    /// A flat wall at y = 0.
    Wall,
}

/// What the sample is for.
#[derive(Debug, Clone, Copy)]
pub struct SampleSpec {
    pub length: f64,
    pub height: f64,
    pub bottom: Bottom,
    /// Bond the soil to the bottom (base particles or flat wall) with this factor d.
    pub bond_bottom: Option<f64>,
    /// Keep bonded side walls: (bond factor, friction).
    pub side_walls: Option<(f64, f64)>,
    /// Tensile test: particles within this distance (m) of either end become the grips,
    /// kinematic and ordered after the free particles (left grip, then right grip).
    pub grips: Option<f64>,
}

/// A bonded sample ready to dry or to pull.
#[derive(Debug, Clone)]
pub struct Prepared {
    pub world: World,
    pub stepper: Stepper,
    pub info: PackingInfo,
    /// For a tensile sample: the first index of the right grip (the left grip is
    /// `n_free..right_grip_start`).
    pub right_grip_start: usize,
    /// The settled packing came from a [`crate::control::PackingStore`].
    pub reused: bool,
}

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
/// `numerics.skin_ratio`).
const DEPOSITION_SKIN_RATIO: f64 = 0.1;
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
            bottom: spec.bottom,
            friction: scene.sample.deposition_friction,
            density: mat.density(w0),
            ec: mat.ec(w0),
            gravity: scene.numerics.gravity,
            dt_safety: DEPOSITION_DT_SAFETY,
            // Preparation is the same whatever the drying's numerics: undamped deposition
            // would never settle, so it takes at least PFC's default damping.
            damping: scene.numerics.damping.max(DEPOSITION_DAMPING),
            skin_ratio: DEPOSITION_SKIN_RATIO,
            settle_ratio: scene.numerics.settle_ratio,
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

pub fn prepare(scene: &Scene, spec: SampleSpec, ctrl: &Control) -> Result<Prepared, EngineError> {
    let inputs = DepositionInputs::new(scene, &spec);
    let (settled, deposition) = load_or_deposit(&inputs, ctrl.packings, ctrl)?;
    let mut p = finish(scene, spec, settled);
    match deposition {
        None => p.reused = true,
        Some(deposition) => {
            // The case's cost counts the deposition it did.
            p.stepper.rebuilds += deposition.rebuilds;
            p.stepper.stats = deposition.stats;
        }
    }
    Ok(p)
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
        Bottom::Particles(rb) => {
            let nb = ((length / (2.0 * rb)).floor() as usize).max(1);
            let spacing = length / nb as f64;
            for b in 0..nb {
                parts.push(DVec2::new((b as f64 + 0.5) * spacing, -rb), rb, true);
            }
        }
        Bottom::Wall => walls.push(Wall {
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
    // PFC's "ratio" criterion.
    let mut dt = 0.0;
    let ratio = loop {
        if world.step.is_multiple_of(100) {
            dt = inp.dt_safety * stepper.critical_dt(&mut world, strength, MassScale::ONE);
        }
        let params = StepParams {
            dt,
            damping: inp.damping,
            strength,
            v_bound: inp.v_bound,
            scale: MassScale::ONE,
            next_radius_factor: None,
        };
        stepper
            .step(&mut world, &params)
            .map_err(|f| EngineError::unstable(&world, inp.w_initial_pct, f.to_string()))?;
        if world.step.is_multiple_of(SETTLE_CHECK_EVERY) {
            let ratio = stepper.unbalanced_ratio(&world, MassScale::ONE);
            ctrl.check_cancel()?;
            // Progress on a log scale from ratio 1 down to the target ratio.
            let goal = inp.settle_ratio;
            let fraction = (ratio.max(goal).ln() / goal.ln()).clamp(0.0, 1.0);
            ctrl.report(Stage::Depositing, fraction, inp.w_initial_pct, &world, 0);
            if ratio < inp.settle_ratio && world.step > 2 * SETTLE_CHECK_EVERY {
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

/// Trims a settled packing to the sample, orders it in memory, sets the walls of the
/// stage that follows and bonds the touching pairs.
pub fn finish(scene: &Scene, spec: SampleSpec, settled: Settled) -> Prepared {
    let rmin = scene.sample.radius_min_mm * 1e-3;
    let rmax = scene.sample.radius_max_mm * 1e-3;
    let (length, height) = (spec.length, spec.height);
    let settle_steps = settled.steps;
    let ratio = settled.ratio;
    let mut world = World {
        particles: settled.particles,
        walls: settled.walls,
        ..Default::default()
    };
    let mut stepper = Stepper::new(scene.numerics.skin_ratio * rmin);

    // Trim to the sample height (particle centres at most `height` above the base) and
    // order: free soil by columns of 2 R_max cells, left to right and each column bottom
    // to top; then grips, then base particles. In a layer much longer than it is thick,
    // this keeps every contact's two particles within about two columns of each other in
    // memory (the baseline: at most 84-116 places apart, where a Morton curve gave up to
    // 3,795), which is what the time-skewed steps need (`step::Stepper::step_block`); a
    // neighbour's data is as near in memory as along a Morton curve.
    let parts = &world.particles;
    let column_cell = 2.0 * rmax;
    let mut keyed: Vec<(u8, (u32, u32), usize)> = (0..parts.len())
        .filter(|&k| parts.is_base[k] || parts.pos[k].y <= height)
        .map(|k| {
            let x = parts.pos[k];
            let group = if parts.is_base[k] {
                3
            } else {
                match spec.grips {
                    Some(gl) if x.x < gl => 1,
                    Some(gl) if x.x > length - gl => 2,
                    _ => 0,
                }
            };
            let cx = (x.x / column_cell).max(0.0) as u32;
            let cy = ((x.y + 2.0 * rmax) / column_cell).max(0.0) as u32;
            (group, (cx, cy), k)
        })
        .collect();
    keyed.sort_unstable();
    let order: Vec<usize> = keyed.iter().map(|&(_, _, k)| k).collect();
    let n_free = keyed.iter().filter(|e| e.0 == 0).count();
    let right_grip_start = n_free + keyed.iter().filter(|e| e.0 == 1).count();
    world.particles.reorder(&order);
    world.particles.n_free = n_free;
    // The deposition used real masses; the stage that follows may scale them.
    let rho0 = crate::laws::Material::new(scene).density(scene.drying.w_initial_pct);
    world.particles.set_masses(
        &|_| rho0,
        scene.numerics.mass_scaling,
        scene.numerics.gravity,
    );
    world
        .particles
        .vel
        .iter_mut()
        .for_each(|v| *v = DVec2::ZERO);
    world.particles.omega.iter_mut().for_each(|w| *w = 0.0);
    world.contacts.clear();
    world.wall_contacts.clear();
    world.time = 0.0;
    world.step = 0;

    // Walls of the drying stage: the container's side walls go (the sample has detached)
    // unless bonded side walls are asked for; a flat base stays.
    world.walls.retain(|w| w.id == WallId::Base);
    if let Some((factor, friction)) = spec.side_walls {
        world.walls.push(Wall {
            id: WallId::Left,
            point: DVec2::ZERO,
            normal: DVec2::X,
            bond_factor: factor,
            friction,
        });
        world.walls.push(Wall {
            id: WallId::Right,
            point: DVec2::new(length, 0.0),
            normal: -DVec2::X,
            bond_factor: factor,
            friction,
        });
    }
    if spec.grips.is_some() {
        world.walls.clear();
    }
    for w in &mut world.walls {
        if w.id == WallId::Base {
            w.bond_factor = spec.bond_bottom.unwrap_or(0.0);
            w.friction = scene.base.friction;
        }
    }
    world.base_bond_factor = spec.bond_bottom.unwrap_or(0.0);
    world.friction_soil = scene.soil.friction;
    world.friction_base = scene.base.friction;
    stepper.invalidate();
    stepper.ensure_neighbours(&mut world);

    // Bonds: pairs whose surface gap is at most bond_gap_ratio * the smaller radius. The
    // bond is stress-free at its gap if open; an overlap (from the weight above) keeps its
    // compression.
    let ratio_b = scene.sample.bond_gap_ratio;
    let parts = &world.particles;
    let (mut bonds, mut soil_soil, mut soil_base) = (0u32, 0u32, 0u32);
    for c in &mut world.contacts {
        let (i, j) = (c.i as usize, c.j as usize);
        let (ri, rj) = (parts.radius[i], parts.radius[j]);
        let gap = (parts.pos[j] - parts.pos[i]).length() - ri - rj;
        if c.soil_base && spec.bond_bottom.is_none() {
            continue;
        }
        if gap <= ratio_b * ri.min(rj) {
            c.state = BONDED;
            c.gap_ref = gap.max(0.0);
            bonds += 1;
            if c.soil_base {
                soil_base += 1;
            } else {
                soil_soil += 1;
            }
        }
    }
    let mut wall_bonds = 0u32;
    for wc in &mut world.wall_contacts {
        let wall = &world.walls[wc.wall as usize];
        if wall.bond_factor <= 0.0 && !(wall.id == WallId::Base && spec.bond_bottom.is_some()) {
            continue;
        }
        let k = wc.p as usize;
        let r = parts.radius[k];
        let gap = (parts.pos[k] - wall.point).dot(wall.normal) - r;
        if gap <= ratio_b * r {
            wc.state = BONDED;
            wc.gap_ref = gap.max(0.0);
            bonds += 1;
            if wall.id == WallId::Base {
                soil_base += 1;
            } else {
                wall_bonds += 1;
            }
        }
    }
    let soil: Vec<usize> = (0..parts.len()).filter(|&k| !parts.is_base[k]).collect();
    let soil_area: f64 = soil
        .iter()
        .map(|&k| std::f64::consts::PI * parts.radius[k] * parts.radius[k])
        .sum();
    let mean_radius = soil.iter().map(|&k| parts.radius[k]).sum::<f64>() / soil.len() as f64;
    let info = PackingInfo {
        soil_particles: soil.len() as u32,
        base_particles: (parts.len() - soil.len()) as u32,
        bonds,
        soil_base_bonds: soil_base,
        wall_bonds,
        bonds_per_particle: 2.0 * soil_soil as f64 / soil.len() as f64,
        area_fraction: soil_area / (length * height),
        length_m: length,
        height_m: height,
        mean_radius_m: mean_radius,
        settle_steps,
        settle_ratio: ratio,
    };
    Prepared {
        world,
        stepper,
        info,
        right_grip_start,
        reused: false,
    }
}
