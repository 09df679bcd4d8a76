//! One explicit time step, in a fixed order of stages:
//! neighbours (rebuilt only when a particle has moved half the Verlet skin) -> contact and
//! bond forces (in parallel, one contact at a time) -> wall forces (serial, few) -> per-
//! particle sum in a fixed order, damping and integration (in parallel over particles).
//!
//! Determinism: every parallel stage writes only its own slots and reduces only with
//! order-free operations (integer sums, max, or), so the bits do not depend on the thread
//! count. No allocation happens outside neighbour rebuilds.

use std::time::Instant;

use glam::DVec2;
use rayon::prelude::*;

use crate::contact::{LinkProps, link_force};
use crate::laws::{Material, kn_ball_ball, kn_ball_wall};
use crate::world::{BONDED, Contact, JUST_BROKE_SHEAR, JUST_BROKE_TENSION, NEVER, World};

const CONTACT_CHUNK: usize = 2048;
const PARTICLE_CHUNK: usize = 1024;

/// The load one contact puts on its `j` particle this step: the force (on `i` it is the
/// negative) and the shear force, whose torque is -R fs on either particle.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct LinkLoad {
    pub f: DVec2,
    pub fs: f64,
}

/// How bond stiffness and strength are evaluated this step.
#[derive(Debug, Clone, Copy)]
pub enum Strength<'a> {
    /// One water content for the whole sample: Ec (Pa) and soil-soil Tn (N).
    Uniform { ec: f64, tn: f64 },
    /// Per-particle water content (evaporation gradient): a bond uses the mean w of its
    /// two particles, a soil-base or wall bond the soil particle's w.
    PerParticle(&'a Material),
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
}

/// Reusable buffers of the step pipeline. Never serialised; a `World` plus a fresh
/// `Stepper` continues a run with the same bits.
#[derive(Debug, Clone, Default)]
pub struct Stepper {
    /// Verlet skin, m.
    pub skin: f64,
    pub rebuilds: u64,
    pub stats: StepStats,
    needs_rebuild: bool,
    pos_at_build: Vec<DVec2>,
    cell_start: Vec<u32>,
    cell_items: Vec<u32>,
    candidates: Vec<u32>,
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
        let t1 = Instant::now();
        let mut breaks = contact_forces(world, &mut self.force, p)?;
        let t2 = Instant::now();
        if !world.walls.is_empty() {
            breaks += self.wall_forces(world, p);
        }
        let t3 = Instant::now();
        let (max_disp2, max_speed) = self.integrate(world, p)?;
        let t4 = Instant::now();
        let st = &mut self.stats;
        st.steps += 1;
        st.rebuild_s += (t1 - t0).as_secs_f64();
        st.contacts_s += (t2 - t1).as_secs_f64();
        st.walls_s += (t3 - t2).as_secs_f64();
        st.integrate_s += (t4 - t3).as_secs_f64();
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
        let rmax = parts.radius.iter().copied().fold(0.0, f64::max);
        let cell = 2.0 * rmax + skin;
        let (mut lo, mut hi) = (DVec2::splat(f64::INFINITY), DVec2::splat(f64::NEG_INFINITY));
        for &x in &parts.pos {
            lo = lo.min(x);
            hi = hi.max(x);
        }
        let nx = (((hi.x - lo.x) / cell) as usize + 1).max(1);
        let ny = (((hi.y - lo.y) / cell) as usize + 1).max(1);
        let cell_of = |x: DVec2| -> (usize, usize) {
            (
                (((x.x - lo.x) / cell) as usize).min(nx - 1),
                (((x.y - lo.y) / cell) as usize).min(ny - 1),
            )
        };
        // Counting sort of particles by cell.
        self.cell_start.clear();
        self.cell_start.resize(nx * ny + 1, 0);
        for &x in &parts.pos {
            let (cx, cy) = cell_of(x);
            self.cell_start[cy * nx + cx + 1] += 1;
        }
        for k in 0..nx * ny {
            self.cell_start[k + 1] += self.cell_start[k];
        }
        self.cell_items.clear();
        self.cell_items.resize(n, 0);
        let mut fill = self.cell_start.clone();
        for (k, &x) in parts.pos.iter().enumerate() {
            let (cx, cy) = cell_of(x);
            let slot = &mut fill[cy * nx + cx];
            self.cell_items[*slot as usize] = k as u32;
            *slot += 1;
        }

        // New list in (i, j) order, merged with the old one.
        let old = std::mem::take(&mut world.contacts);
        self.new_contacts.clear();
        let mut o = 0usize;
        for i in 0..n {
            self.candidates.clear();
            if i < n_free {
                let xi = parts.pos[i];
                let ri = parts.radius[i];
                let (cx, cy) = cell_of(xi);
                for yy in cy.saturating_sub(1)..=(cy + 1).min(ny - 1) {
                    for xx in cx.saturating_sub(1)..=(cx + 1).min(nx - 1) {
                        let c = yy * nx + xx;
                        let (a, b) = (self.cell_start[c] as usize, self.cell_start[c + 1] as usize);
                        for &j in &self.cell_items[a..b] {
                            let j = j as usize;
                            if j <= i {
                                continue;
                            }
                            let reach = ri + parts.radius[j] + skin;
                            if (parts.pos[j] - xi).length_squared() < reach * reach {
                                self.candidates.push(j as u32);
                            }
                        }
                    }
                }
                self.candidates.sort_unstable();
            }
            // Merge old contacts of i (sorted by j) with the candidates.
            let mut k = 0usize;
            while o < old.len() && old[o].i as usize == i {
                let oc = old[o];
                while k < self.candidates.len() && self.candidates[k] < oc.j {
                    self.new_contacts
                        .push(fresh_contact(parts, i as u32, self.candidates[k]));
                    k += 1;
                }
                let in_candidates = k < self.candidates.len() && self.candidates[k] == oc.j;
                if in_candidates {
                    k += 1;
                }
                if in_candidates || oc.base_state() != NEVER {
                    self.new_contacts.push(oc);
                }
                o += 1;
            }
            for &j in &self.candidates[k..] {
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
                Strength::PerParticle(m) => (m.ec(parts.w[k]), m.tn(parts.w[k])),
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

    /// Sums each free particle's contact forces in adjacency order, applies gravity and
    /// local non-viscous damping, and integrates (central differences). Returns the largest
    /// squared displacement since the last rebuild and the largest speed.
    fn integrate(&mut self, world: &mut World, p: &StepParams) -> Result<(f64, f64), StepFault> {
        let World {
            particles: parts,
            walls,
            ..
        } = world;
        let n_free = parts.n_free;
        let has_walls = !walls.is_empty();
        let (dt, alpha) = (p.dt, p.damping);
        let scale = p.scale;
        let bound2 = p.v_bound * p.v_bound;
        let force = &self.force[..];
        let i_start = &self.i_start[..];
        let j_start = &self.j_start[..];
        let j_list = &self.j_list[..];
        let ext_force = &self.ext_force;
        let ext_torque = &self.ext_torque;
        let pos_at_build = &self.pos_at_build;
        let radius = &parts.radius;
        let inv_mass = &parts.inv_mass;
        let inv_inertia = &parts.inv_inertia;
        let weight = &parts.weight;

        let (pos_free, pos_fixed) = parts.pos.split_at_mut(n_free);
        let (vel_free, vel_fixed) = parts.vel.split_at_mut(n_free);
        let result = pos_free
            .par_chunks_mut(PARTICLE_CHUNK)
            .zip(vel_free.par_chunks_mut(PARTICLE_CHUNK))
            .zip(parts.omega[..n_free].par_chunks_mut(PARTICLE_CHUNK))
            .enumerate()
            .map(|(chunk, ((pos, vel), omega))| {
                let base = chunk * PARTICLE_CHUNK;
                let len = pos.len();
                // The chunk's own slices, all of its length, so the loop indexes without
                // bounds checks.
                let r = base..base + len;
                let (radius, inv_mass, inv_inertia) = (
                    &radius[r.clone()],
                    &inv_mass[r.clone()],
                    &inv_inertia[r.clone()],
                );
                let (weight, at_build) = (&weight[r.clone()], &pos_at_build[r.clone()]);
                let (i_start, j_start) = (&i_start[base..=base + len], &j_start[base..=base + len]);
                let (vel, omega) = (&mut vel[..len], &mut omega[..len]);
                let mut max_disp2 = 0.0f64;
                let mut max_v2 = 0.0f64;
                let mut fault: Option<(u32, f64)> = None;
                for k in 0..len {
                    let (f, shear_sum) = load_sum(force, i_start, j_start, j_list, k);
                    let mut f = f + DVec2::new(0.0, -weight[k] * scale.weight);
                    // Both ends of a contact feel the torque -R fs (see contact_forces).
                    let mut torque = -radius[k] * shear_sum;
                    if has_walls {
                        f += ext_force[base + k];
                        torque += ext_torque[base + k];
                    }
                    let v = vel[k];
                    let fd = DVec2::new(damp(f.x, v.x, alpha), damp(f.y, v.y, alpha));
                    let td = damp(torque, omega[k], alpha);
                    let vn = v + fd * (inv_mass[k] * scale.inv_mass * dt);
                    vel[k] = vn;
                    pos[k] += vn * dt;
                    omega[k] += td * (inv_inertia[k] * scale.inv_inertia * dt);
                    let v2 = vn.length_squared();
                    // NaN fails every comparison: it must count as beyond the bound.
                    let within = v2 <= bound2;
                    if !within && fault.is_none() {
                        fault = Some(((base + k) as u32, v2.sqrt()));
                    }
                    max_v2 = max_v2.max(v2);
                    max_disp2 = max_disp2.max((pos[k] - at_build[k]).length_squared());
                }
                (max_disp2, max_v2, fault)
            })
            .reduce(
                || (0.0, 0.0, None),
                |a, b| (a.0.max(b.0), a.1.max(b.1), lowest_id(a.2, b.2)),
            );
        let (mut max_disp2, max_v2, fault) = result;
        if let Some((particle, speed)) = fault {
            return Err(StepFault::Velocity { particle, speed });
        }
        // Kinematic particles (base: at rest; tensile grips: prescribed velocity).
        for (k, (x, v)) in pos_fixed.iter_mut().zip(vel_fixed.iter()).enumerate() {
            if *v != DVec2::ZERO {
                *x += *v * dt;
                max_disp2 = max_disp2.max((*x - pos_at_build[n_free + k]).length_squared());
            }
        }
        Ok((max_disp2, max_v2.sqrt()))
    }

    /// Critical time step estimate (PFC style): min over free particles of
    /// sqrt(m / K) and sqrt(I / (K R^2)) with K the sum of the normal stiffnesses of its
    /// listed contacts (ks = kn); for disks I = m R^2 / 2, so the rotational one rules.
    /// A particle with no contact counts one equal-radius contact, so the first collision
    /// of a falling particle is resolved.
    pub fn critical_dt(&mut self, world: &mut World, strength: Strength, scale: MassScale) -> f64 {
        self.ensure_neighbours(world);
        let parts = &world.particles;
        let ktot = &mut self.stiffness;
        ktot.clear();
        ktot.resize(parts.n_free, 0.0);
        let ec_of = |c: &Contact| match strength {
            Strength::Uniform { ec, .. } => ec,
            Strength::PerParticle(m) => m.ec(bond_w(parts, c)),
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
                Strength::PerParticle(m) => m.ec(parts.w[wc.p as usize]),
            };
            ktot[wc.p as usize] += kn_ball_wall(ec);
        }
        let mut dt2 = f64::INFINITY;
        for (q, &k) in ktot.iter().enumerate() {
            let ec_self = match strength {
                Strength::Uniform { ec, .. } => ec,
                Strength::PerParticle(m) => m.ec(parts.w[q]),
            };
            let k = k.max(ec_self);
            let r = parts.radius[q];
            let tran = 1.0 / (parts.inv_mass[q] * scale.inv_mass * k);
            let rot = 1.0 / (parts.inv_inertia[q] * scale.inv_inertia * k * r * r);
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

/// PFC's local non-viscous damping of one force component: F - alpha |F| sign(v), with
/// sign(0) = 0. (alpha |F|) carried to the sign of v is the same bits as the product with
/// sign(v) = +-1, without the integer round trip.
#[inline(always)]
fn damp(f: f64, v: f64, alpha: f64) -> f64 {
    if v == 0.0 {
        f
    } else {
        f - (alpha * f.abs()).copysign(v)
    }
}

fn fresh_contact(parts: &crate::world::Particles, i: u32, j: u32) -> Contact {
    Contact::new(i, j, parts.is_base[i as usize] || parts.is_base[j as usize])
}

/// Water content of a bond under an evaporation gradient: the mean of its two particles,
/// or the soil particle's own for a soil-base bond.
#[inline(always)]
fn bond_w(parts: &crate::world::Particles, c: &Contact) -> f64 {
    let (wi, wj) = (parts.w[c.i as usize], parts.w[c.j as usize]);
    if c.soil_base {
        if parts.is_base[c.i as usize] { wj } else { wi }
    } else {
        0.5 * (wi + wj)
    }
}

/// Force of every contact (parallel over fixed-size chunks) into `force`. Returns the
/// number of bonds that broke.
fn contact_forces(
    world: &mut World,
    force: &mut [LinkLoad],
    p: &StepParams,
) -> Result<u32, StepFault> {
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
    let parts = &*parts;
    let dt = p.dt;
    // One kernel per strength mode, so the inner loop has no mode branch.
    let (breaks, overlap) = match p.strength {
        Strength::Uniform { ec, tn } => {
            chunked_kernel(parts, contacts, force, dt, mats, |_| (ec, tn))
        }
        Strength::PerParticle(m) => chunked_kernel(parts, contacts, force, dt, mats, |c| {
            let w = bond_w(parts, c);
            (m.ec(w), m.tn(w))
        }),
    };
    if overlap {
        // Rare: find the first offending pair, in contact order, for the message.
        let c = contacts
            .iter()
            .find(|c| {
                let (i, j) = (c.i as usize, c.j as usize);
                let (ri, rj) = (parts.radius[i], parts.radius[j]);
                (parts.pos[j] - parts.pos[i]).length() - ri - rj < -0.5 * ri.min(rj)
            })
            .expect("an overlapping pair was seen");
        return Err(StepFault::Overlap { i: c.i, j: c.j });
    }
    Ok(breaks)
}

/// Friction and strength factor of the soil-soil and soil-base contacts.
#[derive(Debug, Clone, Copy)]
struct Interface {
    mu_soil: f64,
    mu_base: f64,
    d: f64,
}

/// Runs [`contact_kernel`] over fixed-size chunks in parallel: (breaks, any overlap).
#[inline(always)]
fn chunked_kernel<S>(
    parts: &crate::world::Particles,
    contacts: &mut [Contact],
    force: &mut [LinkLoad],
    dt: f64,
    mats: Interface,
    strength: S,
) -> (u32, bool)
where
    S: Fn(&Contact) -> (f64, f64) + Sync,
{
    contacts
        .par_chunks_mut(CONTACT_CHUNK)
        .zip(force.par_chunks_mut(CONTACT_CHUNK))
        .map(|(cs, fs)| contact_kernel(parts, cs, fs, dt, mats, &strength))
        .reduce(|| (0, false), |a, b| (a.0 + b.0, a.1 | b.1))
}

/// The force-displacement law on a run of contacts; `strength` gives (Ec, Tn) of a
/// contact. Returns the breaks and whether two particles overlapped by more than half the
/// smaller radius.
#[inline(always)]
fn contact_kernel<S>(
    parts: &crate::world::Particles,
    contacts: &mut [Contact],
    force: &mut [LinkLoad],
    dt: f64,
    mats: Interface,
    strength: &S,
) -> (u32, bool)
where
    S: Fn(&Contact) -> (f64, f64),
{
    // Slices, not `&Vec`s: the loop then keeps each array's pointer and length in
    // registers instead of reloading them through the `Particles` at every contact.
    let (pos, vel, omega, radius) = (
        &parts.pos[..],
        &parts.vel[..],
        &parts.omega[..],
        &parts.radius[..],
    );
    let mut breaks = 0u32;
    let mut overlap = false;
    for (c, out) in contacts.iter_mut().zip(force.iter_mut()) {
        let (i, j) = (c.i as usize, c.j as usize);
        let d_ij = pos[j] - pos[i];
        let (ri, rj) = (radius[i], radius[j]);
        let rsum = ri + rj;
        let dist2 = d_ij.length_squared();
        if c.state != BONDED && dist2 >= rsum * rsum {
            c.fnorm = 0.0;
            c.fs = 0.0;
            *out = LinkLoad::default();
            continue;
        }
        let dist = dist2.sqrt();
        // One division for both 1 / dist (the normal) and 1 / rsum (the stiffness).
        let inv = 1.0 / (dist * rsum);
        let n = d_ij * (rsum * inv);
        let t = DVec2::new(-n.y, n.x);
        let gap = dist - rsum;
        let rmin = ri.min(rj);
        overlap |= gap < -0.5 * rmin;
        // Tangential velocity of j's contact point relative to i's: for i the point is at
        // +R_i n and moves with omega_i R_i t; for j at -R_j n, -omega_j R_j t.
        let vt = (vel[j] - vel[i]).dot(t) - (omega[i] * ri + omega[j] * rj);
        let (ec, tn) = strength(c);
        let props = LinkProps {
            // kn_ball_ball: 2 min(R) Ec / (R_i + R_j).
            kn: 2.0 * rmin * ec * (dist * inv),
            tn: if c.soil_base { mats.d * tn } else { tn },
            mu: if c.soil_base {
                mats.mu_base
            } else {
                mats.mu_soil
            },
        };
        let lf = link_force(c.state, gap, c.gap_ref, vt * dt, c.fs, props);
        breaks += (lf.state & (JUST_BROKE_TENSION | JUST_BROKE_SHEAR) != 0) as u32;
        c.state = lf.state;
        c.fnorm = lf.fnorm;
        c.fs = lf.fs;
        // Force on j: tension (fnorm > 0) pulls j back along -n; shear along t. Torque on
        // either particle: lever R n (or -R n) crossed with the shear force on it gives
        // -R fs for both.
        *out = LinkLoad {
            f: -lf.fnorm * n + lf.fs * t,
            fs: lf.fs,
        };
    }
    (breaks, overlap)
}
