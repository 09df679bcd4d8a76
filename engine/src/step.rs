//! One explicit time step, in a fixed order of stages:
//! neighbours (rebuilt only when a particle has moved half the Verlet skin) -> wall forces
//! (serial, few; they read only positions and velocities) -> contact and bond forces (in
//! parallel, one contact at a time) -> per-particle sum in a fixed order, damping and
//! integration (in parallel over particles). The last two stages are the two phases of one
//! parallel region per step (`crate::phases`).
//!
//! Determinism: every parallel stage writes only its own slots and reduces only with
//! order-free operations (integer sums, max, min, or), so the bits do not depend on the
//! thread count. A single step allocates nothing outside neighbour rebuilds; a block of steps
//! (`skewed`) allocates its list of stages.

use std::sync::Mutex;
use std::sync::atomic::{AtomicU32, AtomicUsize, Ordering};
use std::time::Instant;

use glam::DVec2;

use crate::law::{LinkProps, link_force};
use crate::laws::{kn_ball_ball, kn_ball_wall};
use crate::phases;
use crate::world::{
    BONDED, Contact, JUST_BROKE_SHEAR, JUST_BROKE_TENSION, NEVER, STATE_MASK, World,
};

#[cfg(target_arch = "x86_64")]
#[macro_use]
mod entry_points;
#[cfg(target_arch = "x86_64")]
use entry_points::Vector;
#[cfg(target_arch = "x86_64")]
mod avx2;
#[cfg(target_arch = "x86_64")]
mod avx512;
mod gradient;
mod grid;
mod kernels;
#[cfg(all(test, target_arch = "x86_64"))]
mod lane_checks;
mod skewed;

pub use gradient::{Gradient, GradientLaws};
pub use skewed::{
    BlockBreak, BlockCommon, BlockOutcome, BlockShape, BlockStats, BlockStep, UniformStep,
};

/// How many contacts (or particles) the step's kernels take at once on this machine: 8 where
/// the CPU has AVX-512 F, 4 where it has AVX2 and FMA, 1 on the scalar code (neither, or
/// `MUDCRACK_SCALAR=1`); `MUDCRACK_AVX512=0` keeps a CPU with AVX-512 on four. All give the
/// same bits (`kernels`).
pub fn kernel_lanes() -> usize {
    #[cfg(target_arch = "x86_64")]
    return avx2::lanes();
    #[cfg(not(target_arch = "x86_64"))]
    1
}

// Chunks of the two phases of a step (`crate::phases`): a thread that finishes its last
// chunk waits for the others' last ones, so a chunk should be a few microseconds of work
// (512 contacts or 256 particles: about 5 us at the measured 10-20 ns per contact or
// particle), far more than the two atomic operations
// that claim and count it. Sizes do not change the results.
const CONTACT_CHUNK: usize = 512;
const PARTICLE_CHUNK: usize = 256;

/// What the contact kernel writes of each contact (the lane types store it).
pub use crate::lanes::LinkLoad;

/// How bond stiffness and strength are evaluated this step.
#[derive(Debug, Clone, Copy)]
pub enum Strength<'a> {
    /// One water content for the whole sample: Ec (Pa) and soil-soil Tn (N).
    Uniform { ec: f64, tn: f64 },
    /// Per-particle water content (evaporation gradient): a bond uses the mean w of its
    /// two particles, a soil-base or wall bond the soil particle's w (`gradient`).
    Gradient(Gradient<'a>),
}

/// Settings of one step.
#[derive(Debug, Clone, Copy)]
pub struct StepParams<'a> {
    pub dt: f64,
    pub damping: f64,
    pub strength: Strength<'a>,
    /// A soil particle faster than this (m/s) means the integration has gone unstable.
    pub v_bound: f64,
    /// Uniform drying scales every soil particle's mass alike; the factors apply to the
    /// stored per-particle values (1 when those are updated per particle).
    pub scale: MassScale,
    /// Uniform drying: the radius factor s of the next step. The integration, once it has
    /// used a free particle's radius, sets it to r0 s, so the radii are current when the
    /// next step starts without a serial pass over them (`None`: radii stay as they are).
    pub next_radius_factor: Option<f64>,
}

/// Factors on the stored inverse mass, inverse inertia and weight of every free particle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MassScale {
    pub inv_mass: f64,
    pub inv_inertia: f64,
    pub weight: f64,
}

impl MassScale {
    pub const ONE: MassScale = MassScale {
        inv_mass: 1.0,
        inv_inertia: 1.0,
        weight: 1.0,
    };
}

/// What one step observed.
#[derive(Debug, Clone, Copy, Default)]
pub struct StepReport {
    /// Bonds that broke this step (their contacts carry a JUST_BROKE bit).
    pub breaks: u32,
    pub max_speed: f64,
}

/// Why a step could not be completed.
#[derive(Debug, Clone, PartialEq)]
pub enum StepFault {
    /// A velocity was non-finite or beyond the bound.
    Velocity { particle: u32, speed: f64 },
    /// Two particles overlapped by more than half the smaller radius.
    Overlap { i: u32, j: u32 },
}

impl std::fmt::Display for StepFault {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            StepFault::Velocity { particle, speed } => {
                write!(f, "particle {particle} reached speed {speed:.3e} m/s")
            }
            StepFault::Overlap { i, j } => {
                write!(
                    f,
                    "particles {i} and {j} overlap by more than half a radius"
                )
            }
        }
    }
}

/// Wall-clock seconds spent in each stage of the step, summed over the run.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct StepStats {
    pub steps: u64,
    pub rebuild_s: f64,
    pub contacts_s: f64,
    pub walls_s: f64,
    pub integrate_s: f64,
    /// Time-skewed blocks (`step_block`), their contacts and integration together.
    #[serde(default)]
    pub blocks_s: f64,
}

/// Reusable buffers of the step pipeline. Never serialised; a `World` plus a fresh
/// `Stepper` continues a run with the same bits.
#[derive(Debug, Clone, Default)]
pub struct Stepper {
    /// Verlet skin, m.
    pub skin: f64,
    pub rebuilds: u64,
    pub stats: StepStats,
    /// Tiles and steps of a time-skewed block (`step_block`; `None`: the shape for the
    /// pool's threads, `BlockShape::for_threads`), and how blocks went.
    pub block: Option<BlockShape>,
    pub block_stats: BlockStats,
    needs_rebuild: bool,
    /// The largest j - i of a contact between two free particles (`step_block`).
    skew: usize,
    /// The state before a block, and each of its steps' reductions.
    snapshot: skewed::Snapshot,
    found: Vec<skewed::StepFound>,
    /// A block's stages (contacts, particles) and the step of each.
    stages: Vec<(std::ops::Range<usize>, std::ops::Range<usize>)>,
    stage_step: Vec<usize>,
    /// Every particle's position at the last rebuild, against which its displacement calls
    /// for the next one; NaN for a particle that has left the sample (`left_below`), whose
    /// displacement is then NaN and never calls for one: every maximum of the displacements
    /// takes a new one as its first operand, `d.max(running)`, which keeps the running
    /// maximum where `d` is NaN (x86's MAXPD rule, `Lanes::max`; `f64::max` either way
    /// round). Tested in the integration check of `step::lane_checks`, lanes and scalar.
    pos_at_build: Vec<DVec2>,
    /// A free particle whose centre lies below this height (m) and that has no intact bond
    /// has left the sample: it fell off the end of the base and nothing below stops it. From
    /// the next rebuild on it has no particle contacts but its broken bonds, and its motion
    /// calls for no rebuild; it falls on as before (wall contacts are kept as for any
    /// particle: a wall is a half-plane, and none lies below the base). `None`: no particle
    /// leaves (the deposition, the tensile test). Set by the desiccation case (`drying`).
    pub left_below: Option<f64>,
    /// Which particles had left the sample at the last rebuild (`left_below`).
    left: Vec<bool>,
    grid: grid::Grid,
    new_contacts: Vec<Contact>,
    /// Force of every contact this step, in contact order (the contact kernel's output).
    force: Vec<LinkLoad>,
    /// Contacts are sorted by `i`: those of particle p as `i` are
    /// `i_start[p]..i_start[p + 1]`; those of p as `j` are listed (by contact index) in
    /// `j_list[j_start[p]..j_start[p + 1]]`, in contact order.
    i_start: Vec<u32>,
    j_start: Vec<u32>,
    j_list: Vec<u32>,
    ext_force: Vec<DVec2>,
    ext_torque: Vec<f64>,
    /// Per-particle stiffness sums of the time-step estimate.
    stiffness: Vec<f64>,
    /// Evaporation gradient: every particle's law factors (`gradient`), and the time whose
    /// radii and law factors the free particles have (`None`: not set yet).
    law_factor: Vec<DVec2>,
    gradient_time: Option<f64>,
    /// Evaporation gradient: the law and radius factors at the anchor times of the next steps.
    anchors: gradient::Anchors,
}

impl Stepper {
    pub fn new(skin: f64) -> Self {
        Stepper {
            skin,
            needs_rebuild: true,
            ..Default::default()
        }
    }

    /// The load of every contact at the last step, in the order of `World::contacts`.
    pub fn loads(&self) -> &[LinkLoad] {
        &self.force
    }

    /// Forces a neighbour rebuild before the next step (after particles were added,
    /// removed or reordered).
    pub fn invalidate(&mut self) {
        self.needs_rebuild = true;
        self.gradient_time = None;
        // The anchors follow the particles' order.
        self.anchors = gradient::Anchors::default();
    }

    /// Rebuilds now if needed, so the contact list is current.
    pub fn ensure_neighbours(&mut self, world: &mut World) {
        if self.needs_rebuild {
            self.rebuild(world);
        }
    }

    /// Advances the world by one step.
    pub fn step(&mut self, world: &mut World, p: &StepParams) -> Result<StepReport, StepFault> {
        let t0 = Instant::now();
        self.ensure_neighbours(world);
        if let Strength::Gradient(g) = p.strength {
            self.fill_gradient(world, &g);
            // The integration overwrites the radii and law factors: of no known time until
            // the step succeeds (a failed step leaves them half-written).
            self.gradient_time = None;
        }
        let t1 = Instant::now();
        let mut breaks = 0;
        if !world.walls.is_empty() {
            breaks += self.wall_forces(world, p);
        }
        let t2 = Instant::now();
        let motion = self.forces_and_motion(world, p);
        let t4 = Instant::now();
        let st = &mut self.stats;
        st.steps += 1;
        st.rebuild_s += (t1 - t0).as_secs_f64();
        st.walls_s += (t2 - t1).as_secs_f64();
        // The calling thread's view of the two phases (it ends the first when all of the
        // first phase's chunks are done).
        let t3 = motion.contacts_done.unwrap_or(t2);
        st.contacts_s += (t3 - t2).as_secs_f64();
        st.integrate_s += (t4 - t3).as_secs_f64();
        if let Some(k) = motion.first_overlap {
            let c = world.contacts[k];
            return Err(StepFault::Overlap { i: c.i, j: c.j });
        }
        if let Some((particle, speed)) = motion.fault {
            return Err(StepFault::Velocity { particle, speed });
        }
        breaks += motion.breaks;
        let max_disp2 = motion.max_disp2;
        let max_speed = motion.max_v2.sqrt();
        if let Strength::Gradient(g) = p.strength {
            // The integration set the radii and law factors of the next step's time.
            self.gradient_time = Some(g.time + p.dt);
        }
        world.time += p.dt;
        world.step += 1;
        let half_skin = 0.5 * self.skin;
        if max_disp2 > half_skin * half_skin {
            self.needs_rebuild = true;
        }
        Ok(StepReport { breaks, max_speed })
    }

    /// Cell-grid neighbour search with a Verlet skin, merged with the old contact list so
    /// that shear history carries over and bonds (intact or broken) are never dropped.
    pub fn rebuild(&mut self, world: &mut World) {
        self.rebuilds += 1;
        self.needs_rebuild = false;
        let parts = &world.particles;
        let n = parts.len();
        let n_free = parts.n_free;
        let skin = self.skin;
        // A particle that has left the sample is in no cell (nor in the grid's extent: it
        // may be metres below), so it is no one's candidate and has none; its old contacts
        // that are not bonds (intact or broken) go with the merge below.
        self.mark_left(parts, &world.contacts, &world.wall_contacts);
        self.grid.build(&parts.pos, &parts.radius, skin, &self.left);
        let candidates =
            self.grid
                .candidates_of_free(&parts.pos, &parts.radius, n_free, skin, &self.left);

        // New list in (i, j) order, merged with the old one.
        let old = std::mem::take(&mut world.contacts);
        self.new_contacts.clear();
        let mut o = 0usize;
        for i in 0..n {
            let candidates = if i < n_free {
                candidates.of(i)
            } else {
                &[][..]
            };
            // Merge old contacts of i (sorted by j) with the candidates.
            let mut k = 0usize;
            while o < old.len() && old[o].i as usize == i {
                let oc = old[o];
                while k < candidates.len() && candidates[k] < oc.j {
                    self.new_contacts
                        .push(fresh_contact(parts, i as u32, candidates[k]));
                    k += 1;
                }
                let in_candidates = k < candidates.len() && candidates[k] == oc.j;
                if in_candidates {
                    k += 1;
                }
                if in_candidates || oc.base_state() != NEVER {
                    self.new_contacts.push(oc);
                }
                o += 1;
            }
            for &j in &candidates[k..] {
                self.new_contacts.push(fresh_contact(parts, i as u32, j));
            }
        }
        world.contacts = std::mem::replace(&mut self.new_contacts, old);

        // Wall contacts: the few particles within a skin of a wall, bonds kept.
        if !world.walls.is_empty() {
            let old = std::mem::take(&mut world.wall_contacts);
            let mut merged = Vec::with_capacity(old.len() + 16);
            let mut o = 0usize;
            for p in 0..n_free {
                for (w, wall) in world.walls.iter().enumerate() {
                    while o < old.len() && ((old[o].p as usize, old[o].wall as usize) < (p, w)) {
                        o += 1;
                    }
                    let existing =
                        (o < old.len() && old[o].p as usize == p && old[o].wall as usize == w)
                            .then(|| old[o]);
                    let gap = (parts.pos[p] - wall.point).dot(wall.normal) - parts.radius[p];
                    match existing {
                        Some(wc) if wc.state != NEVER || gap < skin => merged.push(wc),
                        None if gap < skin => merged.push(crate::world::WallContact {
                            p: p as u32,
                            wall: w as u8,
                            ..Default::default()
                        }),
                        _ => {}
                    }
                }
            }
            world.wall_contacts = merged;
            // Stale entries of particles that left the wall list must not linger.
            self.ext_force.clear();
            self.ext_force.resize(n, DVec2::ZERO);
            self.ext_torque.clear();
            self.ext_torque.resize(n, 0.0);
        }

        // Per-particle ranges for the force sums, in contact order.
        let contacts = &world.contacts;
        self.i_start.clear();
        self.i_start.resize(n + 1, 0);
        self.j_start.clear();
        self.j_start.resize(n + 1, 0);
        for c in contacts {
            self.i_start[c.i as usize + 1] += 1;
            self.j_start[c.j as usize + 1] += 1;
        }
        for k in 0..n {
            self.i_start[k + 1] += self.i_start[k];
            self.j_start[k + 1] += self.j_start[k];
        }
        self.j_list.clear();
        self.j_list.resize(contacts.len(), 0);
        let mut fill = self.j_start.clone();
        for (k, c) in contacts.iter().enumerate() {
            let slot = &mut fill[c.j as usize];
            self.j_list[*slot as usize] = k as u32;
            *slot += 1;
        }
        self.force.clear();
        self.force.resize(contacts.len(), LinkLoad::default());
        self.pos_at_build.clear();
        self.pos_at_build.extend_from_slice(&parts.pos);
        for (at, _) in self
            .pos_at_build
            .iter_mut()
            .zip(&self.left)
            .filter(|(_, l)| **l)
        {
            *at = DVec2::NAN;
        }
        self.skew = skewed::skew_of(contacts, n_free);
    }

    /// Marks the free particles that have left the sample (`left_below`): below the floor,
    /// with no intact bond in `contacts` (the list before this rebuild) or to a wall. Nothing
    /// in the sample can reach them; what the rule drops is a collision of one with another
    /// fallen particle or piece below the base.
    fn mark_left(
        &mut self,
        parts: &crate::world::Particles,
        contacts: &[Contact],
        wall_contacts: &[crate::world::WallContact],
    ) {
        self.left.clear();
        self.left.resize(parts.len(), false);
        let Some(floor) = self.left_below else {
            return;
        };
        let n_free = parts.n_free;
        // Almost always nothing is below the floor, and the bonds need not be looked at.
        if !parts.pos[..n_free].iter().any(|x| x.y < floor) {
            return;
        }
        let mut has_bond = vec![false; parts.len()];
        for c in contacts.iter().filter(|c| c.base_state() == BONDED) {
            has_bond[c.i as usize] = true;
            has_bond[c.j as usize] = true;
        }
        for wc in wall_contacts
            .iter()
            .filter(|w| w.state & STATE_MASK == BONDED)
        {
            has_bond[wc.p as usize] = true;
        }
        let free = parts.pos[..n_free].iter().zip(&has_bond);
        for (left, (x, bonded)) in self.left.iter_mut().zip(free) {
            *left = x.y < floor && !bonded;
        }
    }

    /// How many free particles had left the sample at the last rebuild (`left_below`).
    pub fn left_sample(&self) -> usize {
        self.left.iter().filter(|&&l| l).count()
    }

    fn wall_forces(&mut self, world: &mut World, p: &StepParams) -> u32 {
        let parts = &world.particles;
        for wc in &world.wall_contacts {
            self.ext_force[wc.p as usize] = DVec2::ZERO;
            self.ext_torque[wc.p as usize] = 0.0;
        }
        let mut breaks = 0;
        for wc in &mut world.wall_contacts {
            let wall = &world.walls[wc.wall as usize];
            let k = wc.p as usize;
            let r = parts.radius[k];
            let gap = (parts.pos[k] - wall.point).dot(wall.normal) - r;
            if wc.state != BONDED && gap >= 0.0 {
                wc.fnorm = 0.0;
                wc.fs = 0.0;
                continue;
            }
            let n = wall.normal;
            let t = DVec2::new(-n.y, n.x);
            let vt = parts.vel[k].dot(t) - parts.omega[k] * r;
            let (ec, tn) = match p.strength {
                Strength::Uniform { ec, tn } => (ec, tn),
                Strength::Gradient(g) => g.laws.particle_laws(self.law_factor[k]),
            };
            let props = LinkProps {
                kn: kn_ball_wall(ec),
                tn: tn * wall.bond_factor,
                mu: wall.friction,
            };
            let lf = link_force(wc.state, gap, wc.gap_ref, vt * p.dt, wc.fs, props);
            if lf.state & (JUST_BROKE_TENSION | JUST_BROKE_SHEAR) != 0 {
                breaks += 1;
            }
            wc.state = lf.state;
            wc.fnorm = lf.fnorm;
            wc.fs = lf.fs;
            self.ext_force[k] += -lf.fnorm * n + lf.fs * t;
            self.ext_torque[k] += -r * lf.fs;
        }
        breaks
    }

    /// The contact forces, then each free particle's sum of them in adjacency order, gravity,
    /// local non-viscous damping and the integration (central differences): the two phases
    /// of one parallel region (see `crate::phases`). Kinematic particles then move with their
    /// prescribed velocity.
    fn forces_and_motion(&mut self, world: &mut World, p: &StepParams) -> Motion {
        let World {
            particles: parts,
            contacts,
            walls,
            friction_soil,
            friction_base,
            base_bond_factor,
            ..
        } = world;
        let crate::world::Particles {
            pos,
            vel,
            omega,
            r0,
            radius,
            inv_mass,
            inv_inertia,
            weight,
            is_base,
            n_free,
            ..
        } = parts;
        let n_free = *n_free;
        // Under uniform drying the law factors are not read, but the phases take a slice of
        // every particle.
        self.law_factor.resize(pos.len(), DVec2::ONE);
        if let Strength::Gradient(g) = p.strength {
            self.anchors.forget_before(g.laws, g.time);
            self.anchors.ensure(&Gradient {
                time: g.time + p.dt,
                ..g
            });
        }
        let n_contacts = contacts.len();
        let mats = Interface {
            mu_soil: *friction_soil,
            mu_base: *friction_base,
            d: *base_bond_factor,
        };
        let ctx = MotionContext {
            dt: p.dt,
            alpha: p.damping,
            scale: p.scale,
            bound2: p.v_bound * p.v_bound,
            has_walls: !walls.is_empty(),
            ext_force: &self.ext_force,
            ext_torque: &self.ext_torque,
            pos_at_build: &self.pos_at_build,
            r0,
            next_radius_factor: p.next_radius_factor,
            gradient: match p.strength {
                Strength::Gradient(g) => Some(GradientStep {
                    now: g,
                    next_time: g.time + p.dt,
                    anchor: self.anchors.of(g.laws, g.time + p.dt),
                }),
                Strength::Uniform { .. } => None,
            },
            inv_mass,
            inv_inertia,
            weight,
            i_start: &self.i_start,
            j_start: &self.j_start,
            j_list: &self.j_list,
        };
        let is_base = &is_base[..];
        let breaks = AtomicU32::new(0);
        let first_overlap = AtomicUsize::new(usize::MAX);
        let reduced = Mutex::new((0.0f64, 0.0f64, None));
        let contacts_done = phases::two_phases(
            (pos, vel, omega, radius, &mut self.law_factor),
            n_free,
            PARTICLE_CHUNK,
            (contacts, &mut self.force[..n_contacts]),
            n_contacts,
            CONTACT_CHUNK,
            |(pos, vel, omega, radius, factor), r, (cs, out)| {
                let kin = Kinematics {
                    pos,
                    vel,
                    omega,
                    radius,
                };
                // One kernel per strength mode, so the inner loop has no mode branch.
                let (b, overlap) = match p.strength {
                    Strength::Uniform { ec, tn } => {
                        fastest_kernel(&kin, cs, out, p.dt, mats, &kernels::UniformLaws { ec, tn })
                    }
                    Strength::Gradient(g) => {
                        let bonds = g.laws.bonds(factor, is_base);
                        fastest_kernel(&kin, cs, out, p.dt, mats, &bonds)
                    }
                };
                breaks.fetch_add(b, Ordering::Relaxed);
                if let Some(k) = overlap {
                    first_overlap.fetch_min(r.start + k, Ordering::Relaxed);
                }
            },
            |(_, force), r, (pos, vel, omega, radius, factor)| {
                let m =
                    ctx.fastest_integrate_chunk(r.start, force, pos, vel, omega, radius, factor);
                let mut red = reduced.lock().expect("no panic holds the lock");
                *red = (red.0.max(m.0), red.1.max(m.1), lowest_id(red.2, m.2));
            },
        );

        let (mut max_disp2, max_v2, fault) = reduced.into_inner().expect("no panic");
        // Kinematic particles (base: at rest; tensile grips: prescribed velocity).
        let (pos_fixed, vel_fixed) = (&mut pos[n_free..], &vel[n_free..]);
        for (k, (x, v)) in pos_fixed.iter_mut().zip(vel_fixed).enumerate() {
            if *v != DVec2::ZERO {
                *x += *v * p.dt;
                max_disp2 = max_disp2.max((*x - self.pos_at_build[n_free + k]).length_squared());
            }
        }
        let first_overlap = first_overlap.into_inner();
        Motion {
            breaks: breaks.into_inner(),
            first_overlap: (first_overlap != usize::MAX).then_some(first_overlap),
            max_disp2,
            max_v2,
            fault,
            contacts_done,
        }
    }

    /// Critical time step estimate (PFC style): min over free particles of
    /// sqrt(m / K) and sqrt(I / (K R^2)) with K the sum of the normal stiffnesses of its
    /// listed contacts (ks = kn); for disks I = m R^2 / 2, so the rotational one rules.
    /// A particle with no contact counts one equal-radius contact, so the first collision
    /// of a falling particle is resolved.
    pub fn critical_dt(&mut self, world: &mut World, strength: Strength, scale: MassScale) -> f64 {
        self.ensure_neighbours(world);
        if let Strength::Gradient(g) = strength {
            self.fill_gradient(world, &g);
        }
        let parts = &world.particles;
        let (ktot, factor) = (&mut self.stiffness, &self.law_factor);
        ktot.clear();
        ktot.resize(parts.n_free, 0.0);
        let ec_of = |c: &Contact| match strength {
            Strength::Uniform { ec, .. } => ec,
            Strength::Gradient(g) => g.laws.bonds(factor, &parts.is_base).of(c).0,
        };
        for c in &world.contacts {
            let kn = kn_ball_ball(
                parts.radius[c.i as usize],
                parts.radius[c.j as usize],
                ec_of(c),
            );
            for q in [c.i as usize, c.j as usize] {
                if q < parts.n_free {
                    ktot[q] += kn;
                }
            }
        }
        for wc in &world.wall_contacts {
            let ec = match strength {
                Strength::Uniform { ec, .. } => ec,
                Strength::Gradient(g) => {
                    let f = factor[wc.p as usize];
                    g.laws.particle_laws(f).0
                }
            };
            ktot[wc.p as usize] += kn_ball_wall(ec);
        }
        let mut dt2 = f64::INFINITY;
        for (q, &k) in ktot.iter().enumerate() {
            let r = parts.radius[q];
            // The particle's own Ec, and its masses as the integration has them.
            let (ec_self, inv_mass, inv_inertia) = match strength {
                Strength::Uniform { ec, .. } => (ec, parts.inv_mass[q], parts.inv_inertia[q]),
                Strength::Gradient(g) => {
                    let (inv_mass, inv_inertia, _) = g.laws.masses::<f64>(g.w(q), r);
                    (g.laws.particle_laws(factor[q]).0, inv_mass, inv_inertia)
                }
            };
            let k = k.max(ec_self);
            let tran = 1.0 / (inv_mass * scale.inv_mass * k);
            let rot = 1.0 / (inv_inertia * scale.inv_inertia * k * r * r);
            dt2 = dt2.min(tran).min(rot);
        }
        dt2.sqrt()
    }
}

impl Stepper {
    /// PFC's equilibrium "ratio": mean unbalanced force on the free particles (contacts,
    /// walls and weight, before damping) over the mean force of the active contacts.
    /// Serial; called every few hundred steps.
    pub fn unbalanced_ratio(&self, world: &World, scale: MassScale) -> f64 {
        let parts = &world.particles;
        let mut unbalanced = 0.0;
        for q in 0..parts.n_free {
            let (sum, _) = load_sum(&self.force, &self.i_start, &self.j_start, &self.j_list, q);
            let mut f = sum + DVec2::new(0.0, -parts.weight[q] * scale.weight);
            if !world.walls.is_empty() {
                f += self.ext_force[q];
            }
            unbalanced += f.length();
        }
        let (mut total, mut active) = (0.0, 0usize);
        for l in &self.force {
            if l.f != DVec2::ZERO {
                total += l.f.length();
                active += 1;
            }
        }
        for wc in &world.wall_contacts {
            if wc.fnorm != 0.0 || wc.fs != 0.0 {
                total += wc.fnorm.hypot(wc.fs);
                active += 1;
            }
        }
        if active == 0 || total == 0.0 {
            return f64::INFINITY;
        }
        (unbalanced / parts.n_free.max(1) as f64) / (total / active as f64)
    }
}

/// The contact force and shear force sums on particle q: minus the loads of the contacts
/// where q is `i`, plus those where q is `j`, each in contact order. `i_start` and
/// `j_start` may be sub-slices starting at any particle; q counts from there.
#[inline(always)]
fn load_sum(
    force: &[LinkLoad],
    i_start: &[u32],
    j_start: &[u32],
    j_list: &[u32],
    q: usize,
) -> (DVec2, f64) {
    let mut f = DVec2::ZERO;
    let mut fs = 0.0;
    for l in &force[i_start[q] as usize..i_start[q + 1] as usize] {
        f -= l.f;
        fs += l.fs;
    }
    for &k in &j_list[j_start[q] as usize..j_start[q + 1] as usize] {
        let l = &force[k as usize];
        f += l.f;
        fs += l.fs;
    }
    (f, fs)
}

/// Of two faults, the one of the lowest particle id, whatever the reduction order.
fn lowest_id(a: Option<(u32, f64)>, b: Option<(u32, f64)>) -> Option<(u32, f64)> {
    match (a, b) {
        (Some(x), Some(y)) => Some(if x.0 <= y.0 { x } else { y }),
        (x, y) => x.or(y),
    }
}

fn fresh_contact(parts: &crate::world::Particles, i: u32, j: u32) -> Contact {
    Contact::new(i, j, parts.is_base[i as usize] || parts.is_base[j as usize])
}

/// What the contact kernel reads of the particles: slices, not `&Vec`s, so the loop keeps
/// each array's pointer and length in registers instead of reloading them at every contact.
struct Kinematics<'a> {
    pos: &'a [DVec2],
    vel: &'a [DVec2],
    omega: &'a [f64],
    radius: &'a [f64],
}

/// What the two phases of a step found.
struct Motion {
    breaks: u32,
    /// Index of the first contact (in contact order) whose particles overlap too much.
    first_overlap: Option<usize>,
    /// Largest squared displacement since the last rebuild, and largest squared speed.
    max_disp2: f64,
    max_v2: f64,
    /// The lowest particle beyond the speed bound, with its speed.
    fault: Option<(u32, f64)>,
    /// When the calling thread saw the contact phase done (`crate::phases::two_phases`).
    contacts_done: Option<Instant>,
}

/// The read-only inputs of the integration phase.
struct MotionContext<'a> {
    dt: f64,
    alpha: f64,
    scale: MassScale,
    bound2: f64,
    has_walls: bool,
    ext_force: &'a [DVec2],
    ext_torque: &'a [f64],
    pos_at_build: &'a [DVec2],
    r0: &'a [f64],
    next_radius_factor: Option<f64>,
    /// Evaporation gradient: the masses come from each particle's w and radius, and the
    /// integration sets the next step's radii and law factors (`gradient`).
    gradient: Option<GradientStep<'a>>,
    inv_mass: &'a [f64],
    inv_inertia: &'a [f64],
    weight: &'a [f64],
    i_start: &'a [u32],
    j_start: &'a [u32],
    j_list: &'a [u32],
}

/// A step under an evaporation gradient: its time and laws, and the next step's time and
/// its anchor.
#[derive(Debug, Clone, Copy)]
struct GradientStep<'a> {
    now: Gradient<'a>,
    next_time: f64,
    anchor: &'a gradient::Anchor,
}

impl MotionContext<'_> {
    /// `integrate_lanes` on the kernels' lanes (`kernel_lanes`); all give the same bits.
    /// It also sets the chunk's radii for the next step, while the chunk is in this core's
    /// cache: the same product r0 s, in the same bits, as a serial pass between the steps if
    /// the drying is uniform (`StepParams::next_radius_factor`), or each particle's radius and
    /// law factors at the next step's time under a gradient.
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    fn fastest_integrate_chunk(
        &self,
        base: usize,
        force: &[LinkLoad],
        pos: &mut [DVec2],
        vel: &mut [DVec2],
        omega: &mut [f64],
        radius: &mut [f64],
        factor: &mut [DVec2],
    ) -> (f64, f64, Option<(u32, f64)>) {
        match kernel_lanes() {
            1 => self.integrate_lanes::<f64>(base, force, pos, vel, omega, radius, factor),
            #[cfg(target_arch = "x86_64")]
            8 => avx512::Width::integrate_chunk(self, base, force, pos, vel, omega, radius, factor),
            #[cfg(target_arch = "x86_64")]
            _ => avx2::Width::integrate_chunk(self, base, force, pos, vel, omega, radius, factor),
            #[cfg(not(target_arch = "x86_64"))]
            _ => unreachable!("one lane without x86-64"),
        }
    }
}

impl Stepper {
    /// Evaporation gradient: sets the free particles' radii and law factors at the step's
    /// time `g.time` unless they are of that time already (a step sets them for the next
    /// one; this is the first step, or a fresh stepper).
    fn fill_gradient(&mut self, world: &mut World, g: &Gradient) {
        let parts = &mut world.particles;
        if self.gradient_time == Some(g.time) && self.law_factor.len() == parts.len() {
            return;
        }
        self.law_factor.resize(parts.len(), DVec2::ONE);
        self.anchors.ensure(g);
        let anchor = self.anchors.of(g.laws, g.time);
        let n = parts.n_free;
        let (radius, factor) = (&mut parts.radius[..n], &mut self.law_factor[..n]);
        match kernel_lanes() {
            1 => g
                .laws
                .set_particles::<f64>(g.time, anchor, 0, g.rates, &parts.r0, radius, factor),
            #[cfg(target_arch = "x86_64")]
            8 => avx512::Width::set_gradient_particles(
                g.laws, g.time, anchor, g.rates, &parts.r0, radius, factor,
            ),
            #[cfg(target_arch = "x86_64")]
            _ => avx2::Width::set_gradient_particles(
                g.laws, g.time, anchor, g.rates, &parts.r0, radius, factor,
            ),
            #[cfg(not(target_arch = "x86_64"))]
            _ => unreachable!("one lane without x86-64"),
        }
        self.gradient_time = Some(g.time);
    }
}

/// Friction and strength factor of the soil-soil and soil-base contacts.
#[derive(Debug, Clone, Copy)]
struct Interface {
    mu_soil: f64,
    mu_base: f64,
    d: f64,
}

// The step's rare events, out of line: a branch that is never taken, where the compiler's
// branch-free form costs instructions and a spilled register on every contact.
#[cold]
#[inline(never)]
fn first_overlap(overlap: &mut Option<usize>, k: usize) {
    overlap.get_or_insert(k);
}

#[cold]
#[inline(never)]
fn first_fault(fault: &mut Option<(u32, f64)>, particle: u32, v2: f64) {
    fault.get_or_insert((particle, v2.sqrt()));
}

#[cold]
#[inline(never)]
fn count_break(breaks: &mut u32) {
    *breaks += 1;
}

/// The contact kernel on the kernels' lanes (`kernel_lanes`); all give the same bits.
#[inline(always)]
fn fastest_kernel<S>(
    kin: &Kinematics,
    contacts: &mut [Contact],
    force: &mut [LinkLoad],
    dt: f64,
    mats: Interface,
    strength: &S,
) -> (u32, Option<usize>)
where
    S: kernels::BondLaws,
{
    match kernel_lanes() {
        1 => kernels::contact_kernel::<f64, S>(kin, contacts, force, dt, mats, strength),
        #[cfg(target_arch = "x86_64")]
        8 => avx512::Width::contact_kernel(kin, contacts, force, dt, mats, strength),
        #[cfg(target_arch = "x86_64")]
        _ => avx2::Width::contact_kernel(kin, contacts, force, dt, mats, strength),
        #[cfg(not(target_arch = "x86_64"))]
        _ => unreachable!("one lane without x86-64"),
    }
}
