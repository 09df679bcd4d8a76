//! Several steps in one pass over the sample (time skewing), with the bits of the same
//! steps taken one at a time, on any number of threads.
//!
//! Why: once a sample's state (about 560 bytes per particle) outgrows the caches, a step
//! streams all of it from memory and costs 2.7x as much per particle as in a small sample
//! (docs/PERFORMANCE.md). A block of K steps walks the sample in tiles of particles instead,
//! and takes each tile through all K steps while it is in cache, so the state streams once
//! per K steps.
//!
//! The schedule. Particles are in column order, so every contact (i, j), i < j, between
//! two free particles has j - i <= `skew` (measured at each rebuild). Step s of tile t
//! integrates the particles `hi(t - 1, s)..hi(t, s)` with `hi(t, s) = (t + 1) L - s skew`
//! (clamped to the free particles; the last tile reaches their end), after the contact
//! kernel of the contacts whose i is in that range. This order is valid, with one copy of
//! the state:
//! - a contact's step-s kernel needs both particles after step s - 1: i < hi(t, s) <=
//!   hi(t, s - 1), and j <= i + skew < hi(t, s - 1), so tiles up to t have done both;
//! - and before step s: both are in this tile's step-s range or a later tile's, integrated
//!   after this kernel;
//! - a particle's step-s integration needs all of its contacts' step-s loads: those where
//!   it is i are this tile's, those where it is j have a smaller i, in this tile or an
//!   earlier one; and a contact's load slot is overwritten at step s only after both of its
//!   particles have used it at step s - 1.
//!
//! Every contact and every particle goes through the same operations on the same inputs as
//! in `Stepper::step`, so the bits are the same; only the order between different contacts
//! and particles changes. The threads of the pool share each stage (a tile's step: its
//! contacts, then its particles) in chunks, and a stage starts once the one before it is
//! done (`phases::phase_pairs`), so the order above holds on any number of threads. The
//! per-step reductions (largest displacement, the first fault and overlap) are max/min,
//! order-free. A bond that breaks at step s is seen, with its particles' positions after
//! step s, by its own step-s + 1 kernel pass (the positions are those until then), and
//! handed to the caller as `step::BlockBreak`.
//!
//! What a block cannot know until its end is whether a step would have asked for a rebuild
//! (a particle past half the skin) or failed. So the block keeps a copy of the state it
//! changes, and if step s would have done either, it puts the state back and tells the
//! caller to take steps 0..=s one at a time (`BlockOutcome::Undone`).

use std::sync::Mutex;
use std::time::Instant;

use glam::DVec2;

use super::{
    CONTACT_CHUNK, Gradient, GradientLaws, GradientStep, Interface, Kinematics, MassScale,
    MotionContext, PARTICLE_CHUNK, Stepper, fastest_kernel, kernels, lowest_id,
};
use crate::phases;
use crate::world::{Contact, JUST_BROKE_SHEAR, JUST_BROKE_TENSION, STATE_MASK, World};

/// Particles per tile and the most steps per block. A tile and the `steps * skew` particles
/// behind it stay in the cache while the tile takes its steps: on one thread, in the
/// baseline's columns, 2,048 + 16 x 116 = about 3,900 particles, 2.2 MB at about 560 bytes
/// each. The sizes do not change the results.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BlockShape {
    pub tile: usize,
    pub steps: usize,
}

impl BlockShape {
    /// The shape for `threads` threads, measured on this machine (`mudcrack bench --sizes
    /// 16,64 --threads 1,2 --block TILE,STEPS`, docs/PERFORMANCE.md): on one thread 2,048
    /// particles and 16 steps was the fastest of 1,024-4,096 and 8-32; on two, 4,096 and 32
    /// of 2,048-8,192 and 16-32 (larger stages, fewer waits between them, and the two
    /// cores' caches). More threads than two were not measured and get the two-thread shape.
    pub fn for_threads(threads: usize) -> Self {
        let k = threads.clamp(1, 2);
        BlockShape {
            tile: 2048 * k,
            steps: 16 * k,
        }
    }
}

/// Counts of blocks: taken, undone (`BlockOutcome::Undone`), their steps, and the breaks
/// handed over inside them.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct BlockStats {
    pub done: u64,
    pub undone: u64,
    pub steps: u64,
    pub breaks_handed_over: u64,
}

/// What changes from one step of a block to the next.
#[derive(Debug, Clone, Copy)]
pub struct BlockStep {
    /// The step's time, s (under a gradient, the particles' own laws follow it).
    pub time: f64,
    /// Uniform drying's laws of the step; `None` under a gradient (`BlockCommon::gradient`).
    pub uniform: Option<UniformStep>,
}

/// A step of uniform drying in a block.
#[derive(Debug, Clone, Copy)]
pub struct UniformStep {
    /// Bond stiffness Ec (Pa) and soil-soil strength Tn (N) at the step's water content.
    pub ec: f64,
    pub tn: f64,
    pub scale: MassScale,
    /// The radius factor of the next step (`StepParams::next_radius_factor`).
    pub next_radius_factor: f64,
}

/// What every step of a block shares.
#[derive(Debug, Clone, Copy)]
pub struct BlockCommon<'a> {
    pub dt: f64,
    pub damping: f64,
    pub v_bound: f64,
    /// Evaporation gradient: its laws and every free particle's loss rate (`None`: uniform).
    pub gradient: Option<(&'a GradientLaws, &'a [f64])>,
}

/// A bond that broke at step `step` of a block (not its last): the contact as the step
/// left it (with its JUST_BROKE bit), its index, and its particles' positions after the
/// step. The contact itself has had the bit cleared, as `run` does after a plain step.
#[derive(Debug, Clone, Copy)]
pub struct BlockBreak {
    pub step: usize,
    pub index: usize,
    pub contact: Contact,
    pub pos_i: DVec2,
    pub pos_j: DVec2,
}

/// How a block ended.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum BlockOutcome {
    /// All its steps are done. Bonds that broke at the last step carry their JUST_BROKE
    /// bits (`breaks` of them), as after `Stepper::step`.
    Done { breaks: u32 },
    /// Step `plain_steps - 1` would have needed a rebuild before the next step, or failed:
    /// the world is as before the block; take `plain_steps` steps one at a time. The loads
    /// (`Stepper::loads`) are the undone block's until the next step.
    Undone { plain_steps: usize },
}

/// The part of the state a block changes, as it was before the block.
#[derive(Debug, Clone, Default)]
pub(super) struct Snapshot {
    pos: Vec<DVec2>,
    vel: Vec<DVec2>,
    omega: Vec<f64>,
    radius: Vec<f64>,
    law_factor: Vec<DVec2>,
    contacts: Vec<Contact>,
}

impl Snapshot {
    fn take(&mut self, world: &World, law_factor: &[DVec2]) {
        let p = &world.particles;
        let n = p.n_free;
        copy_into(&mut self.pos, &p.pos[..n]);
        copy_into(&mut self.vel, &p.vel[..n]);
        copy_into(&mut self.omega, &p.omega[..n]);
        copy_into(&mut self.radius, &p.radius[..n]);
        copy_into(&mut self.law_factor, &law_factor[..n]);
        copy_into(&mut self.contacts, &world.contacts);
    }

    fn restore(&self, world: &mut World, law_factor: &mut [DVec2]) {
        let p = &mut world.particles;
        let n = p.n_free;
        p.pos[..n].copy_from_slice(&self.pos);
        p.vel[..n].copy_from_slice(&self.vel);
        p.omega[..n].copy_from_slice(&self.omega);
        p.radius[..n].copy_from_slice(&self.radius);
        law_factor[..n].copy_from_slice(&self.law_factor);
        world.contacts.copy_from_slice(&self.contacts);
    }
}

/// `dst` becomes a copy of `src`, reusing its allocation.
fn copy_into<T: Copy>(dst: &mut Vec<T>, src: &[T]) {
    dst.clear();
    dst.extend_from_slice(src);
}

/// One step's reductions over all tiles.
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct StepFound {
    max_disp2: f64,
    fault: Option<(u32, f64)>,
    first_overlap: Option<usize>,
    breaks: u32,
    /// Breaks of this step already handed over as `BlockBreak`s.
    seen: u32,
}

impl Stepper {
    /// `block`, or the shape for the current pool's threads.
    fn block_shape(&self) -> BlockShape {
        self.block
            .unwrap_or_else(|| BlockShape::for_threads(rayon::current_num_threads()))
    }

    /// The most steps a block may take now (0: none): `block.steps`, fewer if the skew of a
    /// whole block would outgrow a tile (a taller sample has longer columns). Blocks need a
    /// scene without walls (their forces are a serial stage of `step`), kinematic particles
    /// at rest, a current contact list, and a sample of at least three tiles (on one thread
    /// the baseline's 8,034 particles take blocks, 10 % faster; on two, whose tiles are
    /// twice as long, they take single steps, which share 8 k particles better than blocks'
    /// small stages: docs/PERFORMANCE.md).
    pub fn block_steps(&self, world: &World) -> usize {
        let parts = &world.particles;
        let BlockShape { tile, steps } = self.block_shape();
        let steps = steps.min(tile / self.skew.max(1));
        let fits =
            !self.needs_rebuild && world.walls.is_empty() && steps >= 2 && parts.n_free >= 3 * tile;
        if fits && parts.vel[parts.n_free..].iter().all(|&v| v == DVec2::ZERO) {
            steps
        } else {
            0
        }
    }

    /// Takes `steps.len()` steps of drying (at most `block_steps`) in tiles, on the current
    /// rayon pool; see the module comment. Bonds that break before the last step are
    /// appended to `broke`, by step and then in contact order (the order `run` logs them
    /// in after plain steps).
    pub fn step_block(
        &mut self,
        world: &mut World,
        common: BlockCommon,
        steps: &[BlockStep],
        broke: &mut Vec<BlockBreak>,
    ) -> BlockOutcome {
        assert!(
            (1..=self.block_steps(world)).contains(&steps.len()),
            "a block of {} steps where {} are possible",
            steps.len(),
            self.block_steps(world)
        );
        assert!(
            steps
                .iter()
                .all(|s| s.uniform.is_some() == common.gradient.is_none()),
            "every step of a block has uniform laws, or the block has a gradient"
        );
        let t0 = Instant::now();
        if let Some((laws, rates)) = common.gradient {
            let time = steps[0].time;
            self.fill_gradient(world, &super::Gradient { laws, rates, time });
        }
        self.law_factor.resize(world.particles.len(), DVec2::ONE);
        self.snapshot.take(world, &self.law_factor);
        let broke_before = broke.len();
        self.found.clear();
        self.found.resize(steps.len(), StepFound::default());
        self.run_tiles(world, common, steps, broke);

        // The first step that would have failed, or asked for a rebuild before the next.
        let half_skin = 0.5 * self.skin;
        let last = steps.len() - 1;
        let stop = self.found.iter().enumerate().find(|(s, f)| {
            f.fault.is_some()
                || f.first_overlap.is_some()
                || (*s < last && f.max_disp2 > half_skin * half_skin)
        });
        self.stats.blocks_s += t0.elapsed().as_secs_f64();
        if let Some((s, _)) = stop {
            self.snapshot.restore(world, &mut self.law_factor);
            broke.truncate(broke_before);
            self.block_stats.undone += 1;
            return BlockOutcome::Undone { plain_steps: s + 1 };
        }
        broke[broke_before..].sort_by_key(|b| (b.step, b.index));
        let stats = &mut self.block_stats;
        stats.done += 1;
        stats.steps += steps.len() as u64;
        stats.breaks_handed_over += (broke.len() - broke_before) as u64;
        for _ in steps {
            world.time += common.dt;
        }
        world.step += steps.len() as u64;
        self.stats.steps += steps.len() as u64;
        if common.gradient.is_some() {
            // The block's last integration set the radii and law factors of this time.
            self.gradient_time = Some(steps[last].time + common.dt);
        }
        if self.found[last].max_disp2 > half_skin * half_skin {
            self.needs_rebuild = true;
        }
        BlockOutcome::Done {
            breaks: self.found[last].breaks,
        }
    }

    /// The tiles of one block, each through all of its steps: one stage (contact kernel,
    /// then integration) per tile and step, in that order, as one parallel region
    /// (`phases::phase_pairs`): the threads share each stage's chunks, and a stage starts
    /// once all of the one before it is done, so the order is the serial one.
    fn run_tiles(
        &mut self,
        world: &mut World,
        common: BlockCommon,
        steps: &[BlockStep],
        broke: &mut Vec<BlockBreak>,
    ) {
        let World {
            particles: parts,
            contacts,
            friction_soil,
            friction_base,
            base_bond_factor,
            ..
        } = world;
        let mats = Interface {
            mu_soil: *friction_soil,
            mu_base: *friction_base,
            d: *base_bond_factor,
        };
        let n = parts.n_free;
        let n_contacts = contacts.len();
        let (tile, skew) = (self.block_shape().tile, self.skew);
        let tiles = (n + (steps.len() - 1) * skew).div_ceil(tile);
        // The end of tile t's particles at step s.
        let hi = |t: usize, s: usize| {
            if t + 1 >= tiles {
                n
            } else {
                ((t + 1) * tile).saturating_sub(s * skew).min(n)
            }
        };
        // Each stage's contacts and particles, and its step.
        let (stages, stage_step) = (&mut self.stages, &mut self.stage_step);
        stages.clear();
        stage_step.clear();
        for t in 0..tiles {
            for s in 0..steps.len() {
                let (lo, end) = (if t == 0 { 0 } else { hi(t - 1, s) }, hi(t, s));
                let first = self.i_start[lo] as usize;
                // The last tile also takes any contact whose i is not free (a rebuild makes
                // none, but a list may hold them).
                let beyond = if t + 1 == tiles {
                    n_contacts
                } else {
                    self.i_start[end] as usize
                };
                if first < beyond || lo < end {
                    stages.push((first..beyond, lo..end));
                    stage_step.push(s);
                }
            }
        }
        if let Some((laws, rates)) = common.gradient {
            self.anchors.forget_before(laws, steps[0].time);
            for step in steps {
                let time = step.time + common.dt;
                self.anchors.ensure(&Gradient { laws, rates, time });
            }
        }
        let anchors = &self.anchors;
        let ctxs: Vec<MotionContext> = steps
            .iter()
            .map(|step| MotionContext {
                dt: common.dt,
                alpha: common.damping,
                scale: step.uniform.map_or(MassScale::ONE, |u| u.scale),
                bound2: common.v_bound * common.v_bound,
                has_walls: false,
                ext_force: &[],
                ext_torque: &[],
                pos_at_build: &self.pos_at_build,
                r0: &parts.r0,
                next_radius_factor: step.uniform.map(|u| u.next_radius_factor),
                gradient: common.gradient.map(|(laws, rates)| GradientStep {
                    now: Gradient {
                        laws,
                        rates,
                        time: step.time,
                    },
                    next_time: step.time + common.dt,
                    anchor: anchors.of(laws, step.time + common.dt),
                }),
                inv_mass: &parts.inv_mass,
                inv_inertia: &parts.inv_inertia,
                weight: &parts.weight,
                i_start: &self.i_start,
                j_start: &self.j_start,
                j_list: &self.j_list,
            })
            .collect();
        let found = Mutex::new(&mut self.found);
        let broke = Mutex::new(broke);
        let stage_step = &self.stage_step[..];
        // One thread takes each stage whole: the chunks' claims and locks cost it 5 % at
        // 512 k particles (measured against a plain loop over the stages).
        let (particle_chunk, contact_chunk) = if rayon::current_num_threads() == 1 {
            (n.max(1), n_contacts.max(1))
        } else {
            (PARTICLE_CHUNK, CONTACT_CHUNK)
        };
        let is_base = &parts.is_base[..];
        phases::phase_pairs(
            (
                &mut parts.pos,
                &mut parts.vel,
                &mut parts.omega,
                &mut parts.radius,
                &mut self.law_factor,
            ),
            particle_chunk,
            (contacts, &mut self.force[..n_contacts]),
            contact_chunk,
            &self.stages,
            |(pos, vel, omega, radius, factor), r, (cs, out), k| {
                let s = stage_step[k];
                // Bonds that broke at the step before: this is the last moment their
                // particles are where that step left them. The counts of the earlier stages
                // are complete, so none is missed when all are seen.
                let unseen = s > 0 && {
                    let f = found.lock().expect("no panic holds the lock");
                    f[s - 1].seen < f[s - 1].breaks
                };
                if unseen {
                    let mut b = broke.lock().expect("no panic holds the lock");
                    let seen = hand_over_breaks(pos, cs, r.start, s - 1, &mut b);
                    found.lock().expect("no panic holds the lock")[s - 1].seen += seen;
                }
                let kin = Kinematics {
                    pos,
                    vel,
                    omega,
                    radius,
                };
                let (breaks, overlap) = match (steps[s].uniform, common.gradient) {
                    (Some(u), _) => {
                        let laws = kernels::UniformLaws { ec: u.ec, tn: u.tn };
                        fastest_kernel(&kin, cs, out, common.dt, mats, &laws)
                    }
                    (None, gradient) => {
                        let (laws, _) = gradient.expect("checked at the block's start");
                        let bonds = laws.bonds(factor, is_base);
                        fastest_kernel(&kin, cs, out, common.dt, mats, &bonds)
                    }
                };
                let mut f = found.lock().expect("no panic holds the lock");
                let f = &mut f[s];
                f.breaks += breaks;
                if let Some(o) = overlap {
                    let o = r.start + o;
                    f.first_overlap = Some(f.first_overlap.map_or(o, |x| x.min(o)));
                }
            },
            |(_, force), r, (pos, vel, omega, radius, factor), k| {
                let s = stage_step[k];
                let (disp2, _, fault) = ctxs[s]
                    .fastest_integrate_chunk(r.start, force, pos, vel, omega, radius, factor);
                let mut f = found.lock().expect("no panic holds the lock");
                let f = &mut f[s];
                f.max_disp2 = f.max_disp2.max(disp2);
                f.fault = lowest_id(f.fault, fault);
            },
        );
    }
}

/// Hands over the contacts `contacts` (the first is number `first`) that broke at step
/// `step` (their particles are after that step and before the next), clearing their
/// JUST_BROKE bits. Returns how many.
#[cold]
#[inline(never)]
fn hand_over_breaks(
    pos: &[DVec2],
    contacts: &mut [Contact],
    first: usize,
    step: usize,
    broke: &mut Vec<BlockBreak>,
) -> u32 {
    let mut seen = 0;
    for (k, c) in contacts.iter_mut().enumerate() {
        if c.state & (JUST_BROKE_TENSION | JUST_BROKE_SHEAR) != 0 {
            broke.push(BlockBreak {
                step,
                index: first + k,
                contact: *c,
                pos_i: pos[c.i as usize],
                pos_j: pos[c.j as usize],
            });
            c.state &= STATE_MASK;
            seen += 1;
        }
    }
    seen
}

/// The largest j - i of the contacts between two free particles.
pub(super) fn skew_of(contacts: &[Contact], n_free: usize) -> usize {
    contacts
        .iter()
        .filter(|c| (c.j as usize) < n_free)
        .map(|c| (c.j - c.i) as usize)
        .max()
        .unwrap_or(0)
}
