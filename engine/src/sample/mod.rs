//! Sample preparation: deposition (the grid method, then gravity in a container; see
//! [`deposition`]), trimming to the sample height, memory ordering by columns, and bonding of
//! the touching pairs.

pub mod deposition;
pub use deposition::{DepositionInputs, compaction_boost, deposit, load_or_deposit};

use glam::DVec2;

use crate::control::{Control, EngineError};
use crate::outcome::{PackingInfo, WallId};
use crate::scene::Scene;
use crate::step::Stepper;
/// Deposition settles a packing; where its type lives, stores can name it too.
pub use crate::world::Settled;
use crate::world::{BONDED, Wall, World};

/// The bottom of the container.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub enum Bottom {
    /// A row of fixed base particles of this radius (m), their tops at y = 0, with this
    /// surface gap (m) between neighbours.
    Particles { radius: f64, gap: f64 },
    /// A flat wall at y = 0.
    Wall,
    /// The soil settles on a flat wall; its bottom layer then becomes the fixed base
    /// ([`crate::scene::BaseLayout::SettledLayer`]).
    SettledLayer,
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

/// Trims a settled packing to the sample, orders it in memory, sets the walls of the
/// stage that follows and bonds the touching pairs.
pub fn finish(scene: &Scene, spec: SampleSpec, settled: Settled) -> Prepared {
    let rmin = scene.sample.radius_min_mm * 1e-3;
    let (settle_steps, settle_ratio) = (settled.steps, settled.ratio);
    let mut world = World {
        particles: settled.particles,
        walls: settled.walls,
        ..Default::default()
    };
    let mut stepper = Stepper::new(scene.numerics.skin_ratio * rmin);
    if spec.bottom == Bottom::SettledLayer {
        fix_bottom_layer(&mut world, rmin);
    }
    let right_grip_start = trim_and_order(&mut world, scene, &spec);
    start_at_rest(&mut world, scene);
    set_stage_walls(&mut world, scene, &spec);
    stepper.invalidate();
    stepper.ensure_neighbours(&mut world);
    let bonds = bond_touching_pairs(&mut world, scene, &spec);
    let parts = &world.particles;
    let soil: Vec<usize> = (0..parts.len()).filter(|&k| !parts.is_base[k]).collect();
    let soil_area: f64 = soil
        .iter()
        .map(|&k| std::f64::consts::PI * parts.radius[k] * parts.radius[k])
        .sum();
    let mean_radius = soil.iter().map(|&k| parts.radius[k]).sum::<f64>() / soil.len() as f64;
    let info = PackingInfo {
        soil_particles: soil.len() as u32,
        base_particles: (parts.len() - soil.len()) as u32,
        bonds: bonds.soil_soil + bonds.soil_base + bonds.wall,
        soil_base_bonds: bonds.soil_base,
        wall_bonds: bonds.wall,
        bonds_per_particle: 2.0 * bonds.soil_soil as f64 / soil.len() as f64,
        area_fraction: soil_area / (spec.length * spec.height),
        length_m: spec.length,
        height_m: spec.height,
        mean_radius_m: mean_radius,
        settle_steps,
        settle_ratio,
    };
    Prepared {
        world,
        stepper,
        info,
        right_grip_start,
        reused: false,
    }
}

/// Trims the packing to the sample height (particle centres at most `height` above the
/// base) and orders it: free soil by columns of 2 R_max cells, left to right and each column
/// bottom to top; then grips, then base particles. Returns the first index of the right grip.
///
/// In a layer much longer than it is thick, this keeps every contact's two particles within
/// about two columns of each other in memory (the baseline: at most 84-116 places apart,
/// where a Morton curve gave up to 3,795), which is what the time-skewed steps need
/// (`step::Stepper::step_block`); a neighbour's data is as near in memory as along a Morton
/// curve.
fn trim_and_order(world: &mut World, scene: &Scene, spec: &SampleSpec) -> usize {
    let rmax = scene.sample.radius_max_mm * 1e-3;
    let parts = &world.particles;
    let column_cell = 2.0 * rmax;
    let mut keyed: Vec<(u8, (u32, u32), usize)> = (0..parts.len())
        .filter(|&k| parts.is_base[k] || parts.pos[k].y <= spec.height)
        .map(|k| {
            let x = parts.pos[k];
            let group = if parts.is_base[k] {
                3
            } else {
                match spec.grips {
                    Some(gl) if x.x < gl => 1,
                    Some(gl) if x.x > spec.length - gl => 2,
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
    right_grip_start
}

/// The stage that follows starts at rest, at time 0, with no contacts, and with the masses
/// of its initial water content. (The deposition used real masses; the stage may scale them.)
fn start_at_rest(world: &mut World, scene: &Scene) {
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
}

/// Walls of the drying stage: the container's side walls go (the sample has detached)
/// unless bonded side walls are asked for; a flat base stays, unless the settled layer on it
/// has become the base. A tensile specimen has no walls (its grips hold it).
fn set_stage_walls(world: &mut World, scene: &Scene, spec: &SampleSpec) {
    world
        .walls
        .retain(|w| w.id == WallId::Base && spec.bottom != Bottom::SettledLayer);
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
            point: DVec2::new(spec.length, 0.0),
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
}

/// Bonds made by [`bond_touching_pairs`].
struct BondCounts {
    soil_soil: u32,
    /// To base particles or to a flat base.
    soil_base: u32,
    /// To bonded side walls.
    wall: u32,
}

/// Bonds the pairs whose surface gap is at most `bond_gap_ratio` times the smaller radius
/// (a particle and a wall: its radius). A bond is stress-free at its gap if open; an overlap
/// (from the weight above) keeps its compression.
fn bond_touching_pairs(world: &mut World, scene: &Scene, spec: &SampleSpec) -> BondCounts {
    let ratio_b = scene.sample.bond_gap_ratio;
    let parts = &world.particles;
    let mut n = BondCounts {
        soil_soil: 0,
        soil_base: 0,
        wall: 0,
    };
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
            if c.soil_base {
                n.soil_base += 1;
            } else {
                n.soil_soil += 1;
            }
        }
    }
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
            if wall.id == WallId::Base {
                n.soil_base += 1;
            } else {
                n.wall += 1;
            }
        }
    }
    n
}

/// The bottom layer of a packing settled on a flat floor becomes the fixed base: the soil
/// particles whose lowest point lies within half a smallest radius of the floor. Everything
/// then moves down by the layer's mean top, so that the base's tops lie about y = 0 as a
/// row's do, and the soil keeps its thickness above them.
fn fix_bottom_layer(world: &mut World, rmin: f64) {
    let parts = &mut world.particles;
    let layer: Vec<usize> = (0..parts.len())
        .filter(|&k| !parts.is_base[k] && parts.pos[k].y - parts.radius[k] <= 0.5 * rmin)
        .collect();
    if layer.is_empty() {
        return;
    }
    let top = layer
        .iter()
        .map(|&k| parts.pos[k].y + parts.radius[k])
        .sum::<f64>()
        / layer.len() as f64;
    for &k in &layer {
        parts.is_base[k] = true;
    }
    for p in &mut parts.pos {
        p.y -= top;
    }
}
