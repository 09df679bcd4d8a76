//! The step's two kernels, written once over a lane type (`lanes::Lanes`): the contact
//! kernel (geometry, then the law of `law::bond_law`) and the integration (force sums,
//! gravity, damping, central differences). `f64` runs them one contact or particle at a
//! time; the vector types of `avx2` and `avx512` run N at a time with the same bits, and
//! leave the last `len % N` to `f64`.
//!
//! Every expression keeps the operations and their order of the one-lane form, so a lane
//! type changes only how many contacts share each instruction.

use glam::DVec2;

use super::{Interface, Kinematics, LinkLoad, MotionContext, count_break, first_overlap};
use crate::lanes::{LaneMask, Lanes, most};
use crate::law::bond_law;
use crate::world::{BONDED, BROKEN, Contact, JUST_BROKE_SHEAR, JUST_BROKE_TENSION, STATE_MASK};

/// Ec (Pa) and Tn (N, soil-soil) of the contacts the kernel takes at once.
pub(super) trait BondLaws {
    /// The laws of contacts `cs` (the first N), whose particles are `ii` and `jj`, and which
    /// are soil-base where `soil_base` is true.
    fn laws<L: Lanes>(&self, cs: &[Contact], ii: L::Idx, jj: L::Idx, soil_base: L::Mask) -> (L, L);
}

/// One Ec and Tn for every bond: uniform drying.
#[derive(Debug, Clone, Copy)]
pub(super) struct UniformLaws {
    pub ec: f64,
    pub tn: f64,
}

impl BondLaws for UniformLaws {
    #[inline(always)]
    fn laws<L: Lanes>(&self, _: &[Contact], _: L::Idx, _: L::Idx, _: L::Mask) -> (L, L) {
        (L::splat(self.ec), L::splat(self.tn))
    }
}

/// Any law of one contact at a time (the tests draw their own).
impl<F: Fn(&Contact) -> (f64, f64)> BondLaws for F {
    #[inline(always)]
    fn laws<L: Lanes>(&self, cs: &[Contact], _: L::Idx, _: L::Idx, _: L::Mask) -> (L, L) {
        L::from_fn2(
            #[inline(always)]
            |l| self(&cs[l]),
        )
    }
}

/// The force-displacement law on a run of contacts, N at a time and the rest one at a time;
/// `strength` gives (Ec, Tn) of a contact. Returns the breaks and the index (in `contacts`)
/// of the first contact whose particles overlap by more than half the smaller radius.
#[inline(always)]
pub(super) fn contact_kernel<L: Lanes, S>(
    kin: &Kinematics,
    contacts: &mut [Contact],
    force: &mut [LinkLoad],
    dt: f64,
    mats: Interface,
    strength: &S,
) -> (u32, Option<usize>)
where
    S: BondLaws,
{
    let len = contacts.len().min(force.len());
    let full = len - len % L::N;
    let mut breaks = 0u32;
    let mut overlap = None;
    for k in (0..full).step_by(L::N) {
        let (cs, out) = (&mut contacts[k..k + L::N], &mut force[k..k + L::N]);
        contacts_at::<L, S>(
            kin,
            cs,
            out,
            k,
            dt,
            mats,
            strength,
            &mut breaks,
            &mut overlap,
        );
    }
    for k in full..len {
        let (cs, out) = (&mut contacts[k..k + 1], &mut force[k..k + 1]);
        contacts_at::<f64, S>(
            kin,
            cs,
            out,
            k,
            dt,
            mats,
            strength,
            &mut breaks,
            &mut overlap,
        );
    }
    (breaks, overlap)
}

/// The law on the N contacts `cs` (number `k` onwards), their loads into `out`.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn contacts_at<L: Lanes, S>(
    kin: &Kinematics,
    cs: &mut [Contact],
    out: &mut [LinkLoad],
    k: usize,
    dt: f64,
    mats: Interface,
    strength: &S,
    breaks: &mut u32,
    overlap: &mut Option<usize>,
) where
    S: BondLaws,
{
    // All four arrays cut to one length, so that the checks of i and j below let the
    // compiler drop the bounds checks of the loads.
    let n = kin.pos.len();
    let (pos, vel, omega, radius) = (kin.pos, &kin.vel[..n], &kin.omega[..n], &kin.radius[..n]);
    let (cs, out) = (&mut cs[..L::N], &mut out[..L::N]);
    let ii = L::idx_from_fn(
        #[inline(always)]
        |l| {
            let i = cs[l].i as usize;
            assert!(i < n, "contact {} names a particle beyond {n}", k + l);
            i
        },
    );
    let jj = L::idx_from_fn(
        #[inline(always)]
        |l| {
            let j = cs[l].j as usize;
            assert!(j < n, "contact {} names a particle beyond {n}", k + l);
            j
        },
    );
    let (ri, rj) = (L::gather(radius, ii), L::gather(radius, jj));
    let ((pix, piy), (pjx, pjy)) = (L::gather_xy(pos, ii), L::gather_xy(pos, jj));
    let (dx, dy) = (pjx - pix, pjy - piy);
    let rsum = ri + rj;
    let dist2 = dx * dx + dy * dy;
    // A contact that is neither bonded nor touching carries nothing (NaN counts as
    // touching, so that it reaches the checks).
    let bonded_exact = L::mask_from_fn(
        #[inline(always)]
        |l| cs[l].state == BONDED,
    );
    let active = bonded_exact.or(dist2.not_ge(rsum * rsum));
    if active.bits() == 0 {
        for (c, o) in cs.iter_mut().zip(out.iter_mut()) {
            c.fnorm = 0.0;
            c.fs = 0.0;
            *o = LinkLoad::default();
        }
        return;
    }
    let dist = dist2.sqrt();
    // One division for both 1 / dist (the normal) and 1 / rsum (the stiffness).
    let inv = L::splat(1.0) / (dist * rsum);
    let nscale = rsum * inv;
    let (nx, ny) = (dx * nscale, dy * nscale);
    // t = (-n.y, n.x)
    let (tx, ty) = (-ny, nx);
    let gap = dist - rsum;
    let rmin = ri.min(rj);
    let deep = gap.lt(L::splat(-0.5) * rmin).and(active).bits();
    if deep != 0 {
        first_overlap(overlap, k + deep.trailing_zeros() as usize);
    }
    // Tangential velocity of j's contact point relative to i's: for i the point is at
    // +R_i n and moves with omega_i R_i t; for j at -R_j n, -omega_j R_j t.
    let ((vix, viy), (vjx, vjy)) = (L::gather_xy(vel, ii), L::gather_xy(vel, jj));
    let spin = L::gather(omega, ii) * ri + L::gather(omega, jj) * rj;
    let vt = ((vjx - vix) * tx + (vjy - viy) * ty) - spin;

    let soil_base = L::mask_from_fn(
        #[inline(always)]
        |l| cs[l].soil_base,
    );
    let (ec, tn) = strength.laws::<L>(cs, ii, jj, soil_base);
    let tn = L::select(soil_base, L::splat(mats.d) * tn, tn);
    let mu = L::select(soil_base, L::splat(mats.mu_base), L::splat(mats.mu_soil));
    // kn_ball_ball: 2 min(R) Ec / (R_i + R_j).
    let kn = L::splat(2.0) * rmin * ec * (dist * inv);
    let bonded = L::mask_from_fn(
        #[inline(always)]
        |l| cs[l].state & STATE_MASK == BONDED,
    );
    let gap_ref = L::from_fn(
        #[inline(always)]
        |l| cs[l].gap_ref,
    );
    let fs_old = L::from_fn(
        #[inline(always)]
        |l| cs[l].fs,
    );
    let law = bond_law(
        active,
        bonded,
        gap,
        gap_ref,
        vt * L::splat(dt),
        fs_old,
        kn,
        tn,
        mu,
    );

    let (broke_t, broke_s) = (law.broke_tension.bits(), law.broke_shear.bits());
    if (broke_t | broke_s) != 0 {
        for (l, c) in cs.iter_mut().enumerate() {
            if broke_t & (1 << l) != 0 {
                c.state = BROKEN | JUST_BROKE_TENSION;
                count_break(breaks);
            } else if broke_s & (1 << l) != 0 {
                c.state = BROKEN | JUST_BROKE_SHEAR;
                count_break(breaks);
            }
        }
    }
    law.fnorm.for_each(
        #[inline(always)]
        |l, x| cs[l].fnorm = x,
    );
    law.fs.for_each(
        #[inline(always)]
        |l, x| cs[l].fs = x,
    );
    // Force on j: tension (fnorm > 0) pulls j back along -n; shear along t; zero (not -0)
    // where the contact is skipped. Torque on either particle: lever R n (or -R n) crossed
    // with the shear force on it gives -R fs for both.
    let neg_fn = -law.fnorm;
    let fx = (neg_fn * nx + law.fs * tx).keep(active);
    let fy = (neg_fn * ny + law.fs * ty).keep(active);
    L::store_loads(fx, fy, law.fs, out);
}

impl MotionContext<'_> {
    /// Integrates the free particles `base..base + pos.len()` (their positions, velocities,
    /// spins, radii and law factors are the slices given), N at a time and the rest one at a
    /// time; then sets their radii (and under a gradient their law factors) for the next
    /// step (`fastest_integrate_chunk`). Returns the chunk's largest squared displacement
    /// since the last rebuild, largest squared speed, and first particle beyond the bound.
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    pub(super) fn integrate_lanes<L: Lanes>(
        &self,
        base: usize,
        force: &[LinkLoad],
        pos: &mut [DVec2],
        vel: &mut [DVec2],
        omega: &mut [f64],
        radius: &mut [f64],
        factor: &mut [DVec2],
    ) -> (f64, f64, Option<(u32, f64)>) {
        let len = pos.len();
        let full = len - len % L::N;
        let (mut max_disp2, mut max_v2) = (L::splat(0.0), L::splat(0.0));
        let mut fault = None;
        for k in (0..full).step_by(L::N) {
            let (d, v) =
                self.particles_at::<L>(base, k, force, pos, vel, omega, &*radius, &mut fault);
            // The new value first: where it is NaN (a particle that has left the sample,
            // `Stepper::pos_at_build`) the running maximum stays.
            max_disp2 = d.max(max_disp2);
            max_v2 = v.max(max_v2);
        }
        let (mut tail_disp2, mut tail_v2) = (0.0f64, 0.0f64);
        for k in full..len {
            let (d, v) =
                self.particles_at::<f64>(base, k, force, pos, vel, omega, &*radius, &mut fault);
            tail_disp2 = d.max(tail_disp2);
            tail_v2 = v.max(tail_v2);
        }
        if let Some(s) = self.next_radius_factor {
            let r0 = &self.r0[base..base + radius.len()];
            for (r, &r0) in radius.iter_mut().zip(r0) {
                *r = r0 * s;
            }
        }
        if let Some(g) = &self.gradient {
            let (laws, rates) = (g.now.laws, g.now.rates);
            laws.set_particles::<L>(g.next_time, g.anchor, base, rates, self.r0, radius, factor);
        }
        // A maximum does not depend on the order of its terms.
        (most(max_disp2, tail_disp2), most(max_v2, tail_v2), fault)
    }

    /// The N particles `base + k..`: their sums of contact loads in adjacency order,
    /// gravity, local damping, and the central-difference update. Returns their squared
    /// displacements since the last rebuild and squared speeds.
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    fn particles_at<L: Lanes>(
        &self,
        base: usize,
        k: usize,
        force: &[LinkLoad],
        pos: &mut [DVec2],
        vel: &mut [DVec2],
        omega: &mut [f64],
        radius: &[f64],
        fault: &mut Option<(u32, f64)>,
    ) -> (L, L) {
        let q = base + k;
        let r = q..q + L::N;
        // The force sums stay one particle at a time: their lengths differ.
        let (sx, sy, shear_sum) = L::from_fn3(
            #[inline(always)]
            |l| {
                let (f, s) = super::load_sum(force, self.i_start, self.j_start, self.j_list, q + l);
                (f.x, f.y, s)
            },
        );
        let s = self.scale;
        // Uniform drying scales the stored masses; under a gradient they follow the
        // particle's own w and radius at this step.
        let (neg_weight, inv_mass, inv_inertia) = match &self.gradient {
            None => (
                -L::load(&self.weight[r.clone()]) * L::splat(s.weight),
                L::load(&self.inv_mass[r.clone()]) * L::splat(s.inv_mass),
                L::load(&self.inv_inertia[r.clone()]) * L::splat(s.inv_inertia),
            ),
            Some(g) => {
                let w = g.now.laws.w(L::load(&g.now.rates[q..]), g.now.time);
                let (inv_mass, inv_inertia, weight) = g.now.laws.masses(w, L::load(&radius[k..]));
                (-weight, inv_mass, inv_inertia)
            }
        };
        // f + (0, -weight * scale): the x component gets + 0.0 too (it turns -0 into +0).
        let mut fx = sx + L::splat(0.0);
        let mut fy = sy + neg_weight;
        // Both ends of a contact feel the torque -R fs (see `contacts_at`).
        let mut torque = -L::load(&radius[k..]) * shear_sum;
        if self.has_walls {
            let (ex, ey) = L::load_xy(&self.ext_force[r.clone()]);
            fx = fx + ex;
            fy = fy + ey;
            torque = torque + L::load(&self.ext_torque[r.clone()]);
        }
        let alpha = L::splat(self.alpha);
        let dt = L::splat(self.dt);
        let (vx, vy) = L::load_xy(&vel[k..]);
        let om = L::load(&omega[k..]);
        let (fdx, fdy, td) = (
            damp(fx, vx, alpha),
            damp(fy, vy, alpha),
            damp(torque, om, alpha),
        );
        let gain = inv_mass * dt;
        let (vnx, vny) = (vx + fdx * gain, vy + fdy * gain);
        let (px, py) = L::load_xy(&pos[k..]);
        let (px, py) = (px + vnx * dt, py + vny * dt);
        let spin_gain = inv_inertia * dt;
        L::store_xy(vnx, vny, &mut vel[k..]);
        L::store_xy(px, py, &mut pos[k..]);
        (om + td * spin_gain).store(&mut omega[k..]);

        let v2 = vnx * vnx + vny * vny;
        // Beyond the bound, NaN included.
        let beyond = v2.not_le(L::splat(self.bound2)).bits();
        if beyond != 0 {
            v2.for_each(
                #[inline(always)]
                |l, v2| {
                    if beyond & (1 << l) != 0 {
                        super::first_fault(fault, (q + l) as u32, v2);
                    }
                },
            );
        }
        let (ax, ay) = L::load_xy(&self.pos_at_build[r]);
        let (ddx, ddy) = (px - ax, py - ay);
        (ddx * ddx + ddy * ddy, v2)
    }
}

/// PFC's local non-viscous damping of one force component: F - alpha |F| sign(v), with
/// sign(0) = 0. (alpha |F|) carried to the sign of v is the same bits as the product with
/// sign(v) = +-1, without the integer round trip.
#[inline(always)]
fn damp<L: Lanes>(f: L, v: L, alpha: L) -> L {
    let zero = v.eq(L::splat(0.0));
    L::select(zero, f, f - (alpha * f.abs()).copysign(v))
}
