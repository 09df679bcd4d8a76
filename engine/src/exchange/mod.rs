//! What mudcrack exchanges with another DEM code that runs the same model (YADE,
//! `peers/yade/`), so that an engine error can be told from a choice of the model:
//!
//! - [`StartState`]: a case's prepared sample as plain JSON (every particle with its role,
//!   every bond with its reference gap, the touching unbonded pairs, the walls) with the
//!   scene's laws written out in SI, so a reader needs none of mudcrack's code;
//! - [`trace`]: an exact case (a start state and a [`trace::Protocol`]) stepped with a fixed
//!   time step, every particle and link recorded at every step, for step-by-step
//!   comparisons;
//! - [`peer`]: another code's run of a start state (its broken bonds and final state) read
//!   back into an [`crate::Outcome`], so that mudcrack's own crack analysis measures both
//!   codes the same way.
//!
//! Like the rest of the engine, no I/O: the callers read and write the files.

pub mod cases;
pub mod peer;
pub mod trace;

use glam::DVec2;
use serde::{Deserialize, Serialize};

use crate::control::{Control, EngineError};
use crate::laws::Material;
use crate::outcome::{LinkKind, PackingInfo, WallId};
use crate::sample::Prepared;
use crate::scene::{ExpLaw, Kind, Scene};
use crate::world::{BONDED, Contact, NEVER, Particles, Wall, WallContact, World};

/// Prepares `scene`'s sample as its case does (a stored packing or a deposition, then the
/// bonds) and exports it.
pub fn start_state(scene: &Scene, ctrl: &Control) -> Result<StartState, EngineError> {
    scene.validate()?;
    let spec = match scene.kind {
        Kind::Desiccation => crate::drying::desiccation_spec(scene),
        Kind::TensileTest => crate::tensile::tensile_spec(scene),
    };
    let prepared = crate::sample::prepare(scene, spec, ctrl)?;
    Ok(StartState::of(scene, &prepared))
}

/// The `format` field of a start state.
pub const FORMAT: &str = "mudcrack-start-state";
/// Bumped when a field changes meaning; a reader refuses another version.
pub const FORMAT_VERSION: u32 = 1;

/// A prepared sample as another code reads it: SI units (m, kg, s, N, Pa), water contents
/// in percent, disks of thickness `model.thickness_m`. Particle ids are mudcrack's: free
/// soil particles first, then the kinematic grips of a tensile test, then the fixed base.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StartState {
    /// [`FORMAT`].
    pub format: String,
    /// [`FORMAT_VERSION`].
    pub format_version: u32,
    /// The engine that prepared the sample.
    pub engine_version: String,
    /// The scene's content hash ([`Scene::content_hash`]): the case this state starts.
    pub content_hash: String,
    pub scene: Scene,
    /// The packing as the case's summary states it.
    pub packing: PackingInfo,
    pub model: Model,
    pub particles: Vec<StartParticle>,
    /// Intact bonds between two particles.
    pub bonds: Vec<StartBond>,
    /// Pairs that touch (surface gap <= 0) without a bond: frictional contacts from the
    /// first step (soil-base pairs when d = 0).
    pub contacts: Vec<StartContact>,
    pub walls: Vec<StartWall>,
    /// Intact bonds between a particle and a wall.
    pub wall_bonds: Vec<StartWallBond>,
}

/// The model's laws and numerics written out, so that a reader needs neither the scene's
/// defaults nor mudcrack's code. Every equation is in `equations`, in words.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Model {
    /// Disk thickness t, m (PFC2D's convention: 1).
    pub thickness_m: f64,
    pub w_initial_pct: f64,
    pub w_final_pct: f64,
    /// The mean water content falls at this rate (drying speed-up included), %/s.
    pub drying_rate_pct_per_s: f64,
    /// Shrinkage parameter alpha (Eq. 8), given or from Eqs. 10 and 12.
    pub alpha: f64,
    pub specific_gravity: f64,
    pub water_density_kg_m3: f64,
    /// Tn(w) = offset + scale exp(-rate w), N (Eq. 15).
    pub tn_n: ExpLaw,
    /// Ec(w) = offset + scale exp(-rate w), MPa (Eq. 16).
    pub ec_mpa: ExpLaw,
    /// Eq. 17's d: Tn(soil-base) = d Tn(soil-soil).
    pub base_bond_factor: f64,
    pub friction_soil: f64,
    pub friction_base: f64,
    /// Evaporation gradient g (0: uniform drying).
    pub evaporation_gradient: f64,
    /// The height the gradient's normalised height s = y / height_m refers to, m.
    pub height_m: f64,
    pub length_m: f64,
    pub damping: f64,
    pub dt_safety: f64,
    /// dt is re-estimated every this many steps, and after every neighbour rebuild.
    pub dt_every_steps: u64,
    /// Verlet skin of the neighbour list, m: the critical step sums kn over every pair
    /// within R1 + R2 + skin (and every bond).
    pub skin_m: f64,
    pub gravity_m_s2: f64,
    /// Inertial masses are multiplied by this (the weight is not).
    pub mass_scaling: f64,
    /// A tensile test's grips (`None` for a desiccation case).
    pub tensile: Option<TensileGrips>,
    /// The model, equation by equation.
    pub equations: Vec<String>,
}

/// The grips of a tensile test: particles `first_grip..right_grip_start` are the left grip,
/// `right_grip_start..` up to the base (none in a tensile test) the right one; each moves at
/// its particles' velocity.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TensileGrips {
    pub right_grip_start: u32,
    /// Stress = x-force of the free particles on the right grip / (width_m * thickness).
    pub width_m: f64,
    /// Nominal strain = grip separation change / gauge_m.
    pub gauge_m: f64,
    /// Each grip moves outward at half this speed, m/s.
    pub speed_m_s: f64,
    /// The curve is sampled every this much nominal strain.
    pub strain_step: f64,
    /// The test stops once bonds have broken and the stress is below this fraction of the
    /// peak, or at `max_strain`.
    pub stop_fraction_of_peak: f64,
    pub max_strain: f64,
}

/// What a particle is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Role {
    /// Moves under forces.
    Soil,
    /// Kinematic: moves at its velocity (a tensile test's grips).
    Grip,
    /// Fixed base particle (does not shrink).
    Base,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StartParticle {
    pub id: u32,
    pub role: Role,
    pub x: f64,
    pub y: f64,
    /// Radius at the initial water content, m.
    pub r0: f64,
    /// Radius now, m (r0 at the start of a case).
    pub radius: f64,
    pub vx: f64,
    pub vy: f64,
    pub omega: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StartBond {
    pub i: u32,
    pub j: u32,
    pub kind: LinkKind,
    /// Surface gap at which the bond carries no normal force, m: Fn = kn (gap - gap_ref).
    pub gap_ref: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StartContact {
    pub i: u32,
    pub j: u32,
    pub kind: LinkKind,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StartWall {
    pub id: WallId,
    /// A point of the wall and its unit normal into the domain, m.
    pub point: [f64; 2],
    pub normal: [f64; 2],
    /// Tn(soil-wall) = bond_factor * Tn(soil-soil).
    pub bond_factor: f64,
    pub friction: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StartWallBond {
    pub particle: u32,
    pub wall: WallId,
    pub gap_ref: f64,
}

/// A start state that cannot be used, naming the offending field.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{field}: {reason}")]
pub struct ExchangeError {
    pub field: String,
    pub reason: String,
}

impl ExchangeError {
    pub fn new(field: impl Into<String>, reason: impl Into<String>) -> Self {
        ExchangeError {
            field: field.into(),
            reason: reason.into(),
        }
    }
}

/// The equations of [`Model::equations`].
const EQUATIONS: &[&str] = &[
    "disks of thickness t: mass m = rho pi R^2 t, moment of inertia I = m R^2 / 2",
    "w(t) = max(w_initial - rate t, w_final) (uniform drying: one w for every soil particle)",
    "R = r0 exp(-alpha (w_initial - w) / (w_initial - w_final)) for soil; base particles keep r0",
    "rho = (1 + w/100) / (1/(Gs rho_w) + (w/100)/rho_w)",
    "ball-ball kn = ks = 2 min(R1, R2) t Ec(w) / (R1 + R2); ball-wall kn = ks = 2 t Ec(w)",
    "bonded: Fn = kn (gap - gap_ref), tension positive, no friction limit; shear incremental dFs = -ks dus",
    "a bond breaks when Fn > Tn (then both forces are 0) or else when |Fs| > Ts = Tn (then Coulomb)",
    "soil-base bonds: Tn = d Tn(w); wall bonds: Tn = wall.bond_factor Tn(w)",
    "unbonded or broken: Fn = kn gap if gap < 0 else 0 (compression only), |Fs| <= mu |Fn|",
    "a bond takes w from its particles' mean (its soil particle's for soil-base)",
    "dus = dt [(vj - vi) . t - (omega_i Ri + omega_j Rj)], t = (-ny, nx), n from i to j; torque -R Fs on both",
    "local damping: F_k -= damping |F_k| sign(v_k) per component and for the moment, v at the half step",
    "central differences: v += F_damped dt / (m mass_scaling); x += v dt; weight m g on the real mass, damped with the rest",
    "dt = dt_safety min over free particles of sqrt(m/K), sqrt(I/(K R^2)), K = sum of kn over listed pairs (at least Ec)",
];

impl StartState {
    /// The start state of `prepared`, a sample of `scene` as its driver begins it (a tensile
    /// test's grips moving).
    pub fn of(scene: &Scene, prepared: &Prepared) -> Self {
        Self::of_world(
            scene,
            &prepared.world,
            &prepared.info,
            prepared.stepper.skin,
            prepared.right_grip_start,
        )
    }

    /// The start state of `world`, a sample of `scene` whose packing `info` describes,
    /// stepped with a Verlet skin of `skin` m (`right_grip_start`: see [`Prepared`]).
    pub fn of_world(
        scene: &Scene,
        world: &World,
        info: &PackingInfo,
        skin: f64,
        right_grip_start: usize,
    ) -> Self {
        let mut world = world.clone();
        let tensile = (scene.kind == Kind::TensileTest).then(|| {
            let motion = crate::tensile::GripMotion::of(scene);
            motion.set(&mut world, right_grip_start);
            TensileGrips {
                right_grip_start: right_grip_start as u32,
                width_m: scene.tensile.width_mm * 1e-3,
                gauge_m: motion.gauge,
                speed_m_s: motion.speed,
                strain_step: crate::tensile::STRAIN_STEP,
                stop_fraction_of_peak: scene.tensile.stop_fraction_of_peak,
                max_strain: scene.tensile.max_strain,
            }
        });
        let p = &world.particles;
        let particles = (0..p.len())
            .map(|k| StartParticle {
                id: k as u32,
                role: if k < p.n_free {
                    Role::Soil
                } else if p.is_base[k] {
                    Role::Base
                } else {
                    Role::Grip
                },
                x: p.pos[k].x,
                y: p.pos[k].y,
                r0: p.r0[k],
                radius: p.radius[k],
                vx: p.vel[k].x,
                vy: p.vel[k].y,
                omega: p.omega[k],
            })
            .collect();
        let gap = |c: &Contact| {
            let (i, j) = (c.i as usize, c.j as usize);
            (p.pos[j] - p.pos[i]).length() - p.radius[i] - p.radius[j]
        };
        let bonds = world
            .contacts
            .iter()
            .filter(|c| c.base_state() == BONDED)
            .map(|c| StartBond {
                i: c.i,
                j: c.j,
                kind: c.kind(),
                gap_ref: c.gap_ref,
            })
            .collect();
        let contacts = world
            .contacts
            .iter()
            .filter(|c| c.base_state() == NEVER && gap(c) <= 0.0)
            .map(|c| StartContact {
                i: c.i,
                j: c.j,
                kind: c.kind(),
            })
            .collect();
        let walls = world
            .walls
            .iter()
            .map(|w| StartWall {
                id: w.id,
                point: w.point.to_array(),
                normal: w.normal.to_array(),
                bond_factor: w.bond_factor,
                friction: w.friction,
            })
            .collect();
        let wall_bonds = world
            .wall_contacts
            .iter()
            .filter(|wc| wc.state == BONDED)
            .map(|wc| StartWallBond {
                particle: wc.p,
                wall: world.walls[wc.wall as usize].id,
                gap_ref: wc.gap_ref,
            })
            .collect();
        StartState {
            format: FORMAT.to_string(),
            format_version: FORMAT_VERSION,
            engine_version: crate::ENGINE_VERSION.to_string(),
            content_hash: scene.content_hash(),
            scene: scene.clone(),
            packing: *info,
            model: Model::of(scene, &world, info, skin, tensile),
            particles,
            bonds,
            contacts,
            walls,
            wall_bonds,
        }
    }

    /// Checks what [`Self::world`] relies on: the format, contiguous ids in role order,
    /// positive radii, finite numbers, links between existing particles with i < j.
    pub fn validate(&self) -> Result<(), ExchangeError> {
        if self.format != FORMAT {
            return Err(ExchangeError::new(
                "format",
                format!("must be \"{FORMAT}\""),
            ));
        }
        if self.format_version != FORMAT_VERSION {
            return Err(ExchangeError::new(
                "format_version",
                format!("must be {FORMAT_VERSION}"),
            ));
        }
        self.scene
            .validate()
            .map_err(|e| ExchangeError::new(format!("scene.{}", e.field), e.reason))?;
        let n = self.particles.len() as u32;
        if n == 0 {
            return Err(ExchangeError::new("particles", "must not be empty"));
        }
        let mut last_role = Role::Soil;
        for (k, p) in self.particles.iter().enumerate() {
            let field = |name: &str| format!("particles[{k}].{name}");
            if p.id != k as u32 {
                return Err(ExchangeError::new(field("id"), format!("must be {k}")));
            }
            if role_rank(p.role) < role_rank(last_role) {
                return Err(ExchangeError::new(
                    field("role"),
                    "soil particles come first, then grips, then the base",
                ));
            }
            last_role = p.role;
            for (name, v) in [
                ("x", p.x),
                ("y", p.y),
                ("vx", p.vx),
                ("vy", p.vy),
                ("omega", p.omega),
            ] {
                if !v.is_finite() {
                    return Err(ExchangeError::new(field(name), "must be finite"));
                }
            }
            for (name, v) in [("r0", p.r0), ("radius", p.radius)] {
                if !(v.is_finite() && v > 0.0) {
                    return Err(ExchangeError::new(field(name), "must be positive"));
                }
            }
        }
        let pair = |field: String, i: u32, j: u32| -> Result<(), ExchangeError> {
            if i >= j || j >= n {
                return Err(ExchangeError::new(
                    field,
                    format!("needs i < j < {n} (particles), got {i}, {j}"),
                ));
            }
            Ok(())
        };
        for (k, b) in self.bonds.iter().enumerate() {
            pair(format!("bonds[{k}]"), b.i, b.j)?;
            if !b.gap_ref.is_finite() || b.gap_ref < 0.0 {
                return Err(ExchangeError::new(
                    format!("bonds[{k}].gap_ref"),
                    "must be finite and >= 0",
                ));
            }
        }
        for (k, c) in self.contacts.iter().enumerate() {
            pair(format!("contacts[{k}]"), c.i, c.j)?;
        }
        for (k, b) in self.wall_bonds.iter().enumerate() {
            if b.particle >= n {
                return Err(ExchangeError::new(
                    format!("wall_bonds[{k}].particle"),
                    format!("must be below {n}"),
                ));
            }
            if !self.walls.iter().any(|w| w.id == b.wall) {
                return Err(ExchangeError::new(
                    format!("wall_bonds[{k}].wall"),
                    "names no wall of `walls`",
                ));
            }
        }
        Ok(())
    }

    /// The world this state describes, ready to step: masses at the initial water content,
    /// bonds and touching pairs listed (a neighbour rebuild adds the rest).
    pub fn world(&self) -> Result<World, ExchangeError> {
        self.validate()?;
        let mut parts = Particles::default();
        for p in &self.particles {
            parts.push(DVec2::new(p.x, p.y), p.r0, p.role == Role::Base);
            let k = parts.len() - 1;
            parts.radius[k] = p.radius;
            parts.vel[k] = DVec2::new(p.vx, p.vy);
            parts.omega[k] = p.omega;
        }
        parts.n_free = self
            .particles
            .iter()
            .filter(|p| p.role == Role::Soil)
            .count();
        let rho = Material::new(&self.scene).density(self.model.w_initial_pct);
        parts.set_masses(&|_| rho, self.model.mass_scaling, self.gravity());
        let is_base = parts.is_base.clone();
        let mut contacts: Vec<Contact> =
            self.bonds
                .iter()
                .map(|b| {
                    let mut c =
                        Contact::new(b.i, b.j, is_base[b.i as usize] || is_base[b.j as usize]);
                    c.state = BONDED;
                    c.gap_ref = b.gap_ref;
                    c
                })
                .chain(self.contacts.iter().map(|c| {
                    Contact::new(c.i, c.j, is_base[c.i as usize] || is_base[c.j as usize])
                }))
                .collect();
        contacts.sort_by_key(|c| (c.i, c.j));
        if let Some(w) = contacts
            .windows(2)
            .find(|w| (w[0].i, w[0].j) == (w[1].i, w[1].j))
        {
            return Err(ExchangeError::new(
                "contacts",
                format!("the pair {}-{} is listed twice", w[0].i, w[0].j),
            ));
        }
        let walls: Vec<Wall> = self
            .walls
            .iter()
            .map(|w| Wall {
                id: w.id,
                point: DVec2::from_array(w.point),
                normal: DVec2::from_array(w.normal),
                bond_factor: w.bond_factor,
                friction: w.friction,
            })
            .collect();
        let mut wall_contacts: Vec<WallContact> = self
            .wall_bonds
            .iter()
            .map(|b| WallContact {
                p: b.particle,
                wall: walls.iter().position(|w| w.id == b.wall).unwrap_or(0) as u8,
                state: BONDED,
                gap_ref: b.gap_ref,
                ..Default::default()
            })
            .collect();
        wall_contacts.sort_by_key(|wc| (wc.p, wc.wall));
        Ok(World {
            particles: parts,
            contacts,
            walls,
            wall_contacts,
            time: 0.0,
            step: 0,
            friction_soil: self.model.friction_soil,
            friction_base: self.model.friction_base,
            base_bond_factor: self.model.base_bond_factor,
        })
    }

    /// The gravitational acceleration the particles feel, m/s^2: none in a tensile test.
    pub fn gravity(&self) -> f64 {
        match self.scene.kind {
            Kind::Desiccation => self.model.gravity_m_s2,
            Kind::TensileTest => 0.0,
        }
    }

    /// The kind of the link between particles `i` and `j` of this state.
    pub fn link_kind(&self, i: u32, j: u32) -> LinkKind {
        let base = |k: u32| {
            self.particles
                .get(k as usize)
                .is_some_and(|p| p.role == Role::Base)
        };
        if base(i) || base(j) {
            LinkKind::SoilBase
        } else {
            LinkKind::SoilSoil
        }
    }
}

fn role_rank(r: Role) -> u8 {
    match r {
        Role::Soil => 0,
        Role::Grip => 1,
        Role::Base => 2,
    }
}

impl Model {
    fn of(
        scene: &Scene,
        world: &World,
        info: &PackingInfo,
        skin: f64,
        tensile: Option<TensileGrips>,
    ) -> Self {
        let d = &scene.drying;
        let n = &scene.numerics;
        Model {
            thickness_m: 1.0,
            w_initial_pct: d.w_initial_pct,
            w_final_pct: d.w_final_pct,
            drying_rate_pct_per_s: d.rate_pct_per_s * n.drying_speedup,
            alpha: scene.alpha(),
            specific_gravity: d.specific_gravity,
            water_density_kg_m3: crate::laws::RHO_WATER,
            tn_n: scene.laws.tn,
            ec_mpa: scene.laws.ec,
            base_bond_factor: world.base_bond_factor,
            friction_soil: world.friction_soil,
            friction_base: world.friction_base,
            evaporation_gradient: d.evaporation_gradient,
            height_m: info.height_m,
            length_m: info.length_m,
            damping: n.damping,
            dt_safety: n.dt_safety,
            dt_every_steps: crate::drying::DT_EVERY,
            skin_m: skin,
            gravity_m_s2: n.gravity,
            mass_scaling: n.mass_scaling,
            tensile,
            equations: EQUATIONS.iter().map(|s| s.to_string()).collect(),
        }
    }
}
