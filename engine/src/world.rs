//! The serialisable state of a simulation: particles (structure of arrays), contacts and
//! bonds with their force history, walls, and the clock. Scratch buffers live in
//! `step::Stepper`, never here.

use glam::DVec2;
use serde::{Deserialize, Serialize};

use crate::outcome::{LinkKind, WallId};

/// Contact state: never bonded, intact bond, or broken bond.
pub const NEVER: u8 = 0;
pub const BONDED: u8 = 1;
pub const BROKEN: u8 = 2;
/// Set by the force kernel on the step a bond breaks, with the mode; cleared once logged.
pub const JUST_BROKE_TENSION: u8 = 0x10;
pub const JUST_BROKE_SHEAR: u8 = 0x20;
pub const STATE_MASK: u8 = 0x0f;

/// Particles as structure of arrays, indexed by `u32` ids. The first `n_free` particles
/// move under forces; the rest are kinematic (the fixed base, or the grips of a tensile
/// test) and move only with their prescribed velocity.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct Particles {
    pub pos: Vec<DVec2>,
    pub vel: Vec<DVec2>,
    pub omega: Vec<f64>,
    /// Radius at the initial water content, m.
    pub r0: Vec<f64>,
    /// Current radius, m.
    pub radius: Vec<f64>,
    /// 1 / (mass * mass_scaling), 1/kg.
    pub inv_mass: Vec<f64>,
    /// 1 / (moment of inertia * mass_scaling).
    pub inv_inertia: Vec<f64>,
    /// Weight (real mass * g), N, acting in -y.
    pub weight: Vec<f64>,
    /// Base particles (soil-base links) are flagged; soil particles are not.
    pub is_base: Vec<bool>,
    /// Number of force-driven particles (they come first).
    pub n_free: usize,
}

impl Particles {
    pub fn len(&self) -> usize {
        self.pos.len()
    }

    pub fn is_empty(&self) -> bool {
        self.pos.is_empty()
    }

    pub fn push(&mut self, pos: DVec2, r0: f64, is_base: bool) {
        self.pos.push(pos);
        self.vel.push(DVec2::ZERO);
        self.omega.push(0.0);
        self.r0.push(r0);
        self.radius.push(r0);
        self.inv_mass.push(0.0);
        self.inv_inertia.push(0.0);
        self.weight.push(0.0);
        self.is_base.push(is_base);
    }

    /// Keeps the particles listed in `order`, in that order (a trim and a reordering).
    pub fn reorder(&mut self, order: &[usize]) {
        fn pick<T: Copy>(v: &[T], order: &[usize]) -> Vec<T> {
            order.iter().map(|&k| v[k]).collect()
        }
        self.pos = pick(&self.pos, order);
        self.vel = pick(&self.vel, order);
        self.omega = pick(&self.omega, order);
        self.r0 = pick(&self.r0, order);
        self.radius = pick(&self.radius, order);
        self.inv_mass = pick(&self.inv_mass, order);
        self.inv_inertia = pick(&self.inv_inertia, order);
        self.weight = pick(&self.weight, order);
        self.is_base = pick(&self.is_base, order);
    }

    /// Sets masses from density (kg/m^3) for disks of unit thickness: m = rho pi R^2 t,
    /// I = m R^2 / 2; inertial mass scaled, weight not.
    pub fn set_masses(&mut self, rho: &dyn Fn(usize) -> f64, mass_scaling: f64, g: f64) {
        for k in 0..self.len() {
            let r = self.radius[k];
            let m = rho(k) * std::f64::consts::PI * r * r;
            self.inv_mass[k] = 1.0 / (m * mass_scaling);
            self.inv_inertia[k] = 2.0 / (m * r * r * mass_scaling);
            self.weight[k] = m * g;
        }
    }
}

/// A ball-ball contact or bond; its force history stays with it (LAMMPS-style).
#[derive(Debug, Clone, Copy, Default, Serialize, Deserialize)]
pub struct Contact {
    pub i: u32,
    pub j: u32,
    /// NEVER, BONDED or BROKEN, plus the JUST_BROKE bits.
    pub state: u8,
    /// True when one of the pair is a base particle.
    pub soil_base: bool,
    /// Shear force along t = perp(n), N (force on j; on i it is opposite).
    pub fs: f64,
    /// Normal force, N: positive = tension.
    pub fnorm: f64,
    /// Surface gap at which the bond carries no normal force, m.
    pub gap_ref: f64,
}

impl Contact {
    pub fn new(i: u32, j: u32, soil_base: bool) -> Self {
        Contact {
            i,
            j,
            soil_base,
            ..Default::default()
        }
    }

    pub fn base_state(&self) -> u8 {
        self.state & STATE_MASK
    }

    pub fn kind(&self) -> LinkKind {
        if self.soil_base {
            LinkKind::SoilBase
        } else {
            LinkKind::SoilSoil
        }
    }
}

/// A flat wall: the half-plane `(x - point) . normal >= 0` is inside the domain.
#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
pub struct Wall {
    pub id: WallId,
    pub point: DVec2,
    pub normal: DVec2,
    /// Tn(soil-wall) = factor * Tn(soil-soil).
    pub bond_factor: f64,
    pub friction: f64,
}

impl Wall {
    pub fn kind(&self) -> LinkKind {
        match self.id {
            WallId::Base => LinkKind::SoilBase,
            _ => LinkKind::SoilWall,
        }
    }
}

/// A particle-wall contact or bond.
#[derive(Debug, Clone, Copy, Default, Serialize, Deserialize)]
pub struct WallContact {
    pub p: u32,
    /// Index into `World::walls`.
    pub wall: u8,
    pub state: u8,
    pub fs: f64,
    pub fnorm: f64,
    pub gap_ref: f64,
}

/// Everything that defines the state of a simulation at one instant.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct World {
    pub particles: Particles,
    /// Sorted by (i, j).
    pub contacts: Vec<Contact>,
    pub walls: Vec<Wall>,
    /// Sorted by (p, wall).
    pub wall_contacts: Vec<WallContact>,
    pub time: f64,
    pub step: u64,
    /// Coulomb friction of soil-soil and soil-base ball contacts.
    pub friction_soil: f64,
    pub friction_base: f64,
    /// Tn(soil-base) / Tn(soil-soil) (Eq. 17's d).
    pub base_bond_factor: f64,
}

/// A packing settled under gravity, before trimming and bonding: what deposition makes and
/// a `PackingStore` keeps.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct Settled {
    pub particles: Particles,
    pub walls: Vec<Wall>,
    pub steps: u64,
    pub ratio: f64,
}

impl Settled {
    /// `copies` of this packing side by side, each shifted by `length` (m) from the one
    /// before: a sample `copies` times as long with the same local structure, for measuring
    /// how the cost of a step grows with the particle count. Base particles are copied
    /// too; a flat base wall already spans any length.
    pub fn tiled(&self, copies: usize, length: f64) -> Settled {
        let src = &self.particles;
        let mut parts = Particles::default();
        // Free particles first, then the kinematic ones, as the engine requires.
        for fixed in [false, true] {
            for c in 0..copies {
                let dx = DVec2::new(c as f64 * length, 0.0);
                for k in 0..src.len() {
                    if (k >= src.n_free) == fixed {
                        parts.push(src.pos[k] + dx, src.r0[k], src.is_base[k]);
                        let q = parts.len() - 1;
                        parts.radius[q] = src.radius[k];
                        parts.vel[q] = src.vel[k];
                        parts.omega[q] = src.omega[k];
                        parts.inv_mass[q] = src.inv_mass[k];
                        parts.inv_inertia[q] = src.inv_inertia[k];
                        parts.weight[q] = src.weight[k];
                    }
                }
            }
            if !fixed {
                parts.n_free = parts.len();
            }
        }
        Settled {
            particles: parts,
            walls: self.walls.clone(),
            steps: self.steps,
            ratio: self.ratio,
        }
    }

    /// The part of this packing with centres at x < `length` (m): a shorter sample.
    pub fn window(&self, length: f64) -> Settled {
        let src = &self.particles;
        let keep: Vec<usize> = (0..src.len()).filter(|&k| src.pos[k].x < length).collect();
        let mut particles = src.clone();
        particles.reorder(&keep);
        particles.n_free = keep.iter().filter(|&&k| k < src.n_free).count();
        Settled {
            particles,
            walls: self.walls.clone(),
            steps: self.steps,
            ratio: self.ratio,
        }
    }
}
