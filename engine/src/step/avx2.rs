//! The four-lane types of the step's kernels (`lanes::Lanes`), with AVX2, and the kernels'
//! entry points that run on them.
//!
//! Each lane operation is one AVX instruction on four f64: IEEE addition, multiplication,
//! division, square root and fused multiply-add (`Lanes::mul_add`, one rounding, the FMA
//! instruction; `f64::mul_add` on one lane) are correctly rounded whatever the vector width,
//! nothing is fused that the one-lane form does not fuse, and the comparisons, minima and
//! maxima are those of the one-lane `f64` form (`lanes`). So the kernels, written once over the lane type (`kernels`), give the bits of
//! their one-lane form on any lane type (tested below on drawn contacts and particles, and by
//! the reference cases).
//!
//! `unsafe` is used for three things only: the AVX intrinsics inside the lane types'
//! methods, the calls into the `#[target_feature]` entry points after checking at run time
//! that the CPU has AVX2 and FMA, and unaligned vector loads and stores of `f64` arrays whose length
//! is checked (or fixed by a type) just before. The lane types are private to this module
//! and made only inside the entry points, so no lane operation runs on a CPU without AVX2.
#![allow(unsafe_code)]

use std::arch::x86_64::*;
use std::ops::{Add, Div, Mul, Neg, Sub};

use glam::DVec2;

use super::gradient::Anchor;
use super::{GradientLaws, Interface, Kinematics, LinkLoad, MotionContext, kernels};
use crate::lanes::{LaneMask, Lanes};
use crate::world::Contact;

/// True when this CPU can run the vector kernels: AVX2 and FMA (every x86-64 CPU with
/// AVX2 that the project has met has FMA too).
fn cpu_has_avx2_fma() -> bool {
    std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
}

/// Lanes of the vector kernels on this CPU: 4 where it has AVX2 and FMA, 1 without or when the
/// environment sets `MUDCRACK_SCALAR=1`. Both give the same bits, so CI runs the engine's
/// tests once more on the scalar code with it, which a machine with AVX2 would never run.
pub(super) fn lanes() -> usize {
    static LANES: std::sync::OnceLock<usize> = std::sync::OnceLock::new();
    *LANES.get_or_init(|| {
        let scalar = std::env::var_os("MUDCRACK_SCALAR").is_some_and(
            #[inline(always)]
            |v| v == "1",
        );
        if scalar || !cpu_has_avx2_fma() { 1 } else { 4 }
    })
}

/// The contact kernel on `contacts` (the contract of `kernels::contact_kernel`), four
/// contacts at a time.
///
/// # Panics
/// If the CPU lacks AVX2 or FMA (check [`lanes`] first).
pub(super) fn contact_kernel<S>(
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
    assert!(cpu_has_avx2_fma(), "the vector kernels need AVX2 and FMA");
    // SAFETY: the CPU has AVX2 and FMA (checked above), the one requirement.
    unsafe { contacts4(kin, contacts, force, dt, mats, strength) }
}

#[target_feature(enable = "avx2,fma")]
fn contacts4<S>(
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
    kernels::contact_kernel::<F64x4, S>(kin, contacts, force, dt, mats, strength)
}

/// `MotionContext::integrate_lanes` four particles at a time: the same contract and the
/// same bits as on one.
///
/// # Panics
/// If the CPU lacks AVX2 or FMA (check [`lanes`] first).
#[allow(clippy::too_many_arguments)]
pub(super) fn integrate_chunk(
    ctx: &MotionContext,
    base: usize,
    force: &[LinkLoad],
    pos: &mut [DVec2],
    vel: &mut [DVec2],
    omega: &mut [f64],
    radius: &mut [f64],
    factor: &mut [DVec2],
) -> (f64, f64, Option<(u32, f64)>) {
    assert!(
        cpu_has_avx2_fma(),
        "the vector integration needs AVX2 and FMA"
    );
    // SAFETY: the CPU has AVX2 and FMA (checked above), the one requirement.
    unsafe { integrate4(ctx, base, force, pos, vel, omega, radius, factor) }
}

#[allow(clippy::too_many_arguments)]
#[target_feature(enable = "avx2,fma")]
fn integrate4(
    ctx: &MotionContext,
    base: usize,
    force: &[LinkLoad],
    pos: &mut [DVec2],
    vel: &mut [DVec2],
    omega: &mut [f64],
    radius: &mut [f64],
    factor: &mut [DVec2],
) -> (f64, f64, Option<(u32, f64)>) {
    ctx.integrate_lanes::<F64x4>(base, force, pos, vel, omega, radius, factor)
}

/// `GradientLaws::set_particles` from particle 0, four particles at a time: the same bits as
/// on one.
///
/// # Panics
/// If the CPU lacks AVX2 or FMA (check [`lanes`] first).
pub(super) fn set_gradient_particles(
    laws: &GradientLaws,
    time: f64,
    anchor: &Anchor,
    rates: &[f64],
    r0: &[f64],
    radius: &mut [f64],
    factor: &mut [DVec2],
) {
    assert!(cpu_has_avx2_fma(), "the vector kernels need AVX2 and FMA");
    // SAFETY: the CPU has AVX2 and FMA (checked above), the one requirement.
    unsafe { set_gradient4(laws, time, anchor, rates, r0, radius, factor) }
}

#[target_feature(enable = "avx2,fma")]
fn set_gradient4(
    laws: &GradientLaws,
    time: f64,
    anchor: &Anchor,
    rates: &[f64],
    r0: &[f64],
    radius: &mut [f64],
    factor: &mut [DVec2],
) {
    laws.set_particles::<F64x4>(time, anchor, 0, rates, r0, radius, factor);
}

/// Four f64 lanes, lane 0 lowest.
#[derive(Clone, Copy)]
struct F64x4(__m256d);

/// Four lane masks: all ones where true.
#[derive(Clone, Copy)]
struct M4(__m256d);

// Every method below runs one AVX instruction (or a few for gathers and stores). SAFETY of
// each `unsafe` block: the lane types exist only inside the `#[target_feature(enable =
// "avx2")]` entry points above, which run only after `cpu_has_avx2_fma()`; the loads and stores
// touch arrays whose length the slice conversion just checked.
macro_rules! avx {
    ($e:expr) => {
        // SAFETY: see above.
        unsafe { $e }
    };
}

impl Add for F64x4 {
    type Output = Self;
    #[inline(always)]
    fn add(self, o: Self) -> Self {
        F64x4(avx!(_mm256_add_pd(self.0, o.0)))
    }
}
impl Sub for F64x4 {
    type Output = Self;
    #[inline(always)]
    fn sub(self, o: Self) -> Self {
        F64x4(avx!(_mm256_sub_pd(self.0, o.0)))
    }
}
impl Mul for F64x4 {
    type Output = Self;
    #[inline(always)]
    fn mul(self, o: Self) -> Self {
        F64x4(avx!(_mm256_mul_pd(self.0, o.0)))
    }
}
impl Div for F64x4 {
    type Output = Self;
    #[inline(always)]
    fn div(self, o: Self) -> Self {
        F64x4(avx!(_mm256_div_pd(self.0, o.0)))
    }
}
impl Neg for F64x4 {
    type Output = Self;
    /// The sign bit flipped, as `-x` on one f64.
    #[inline(always)]
    fn neg(self) -> Self {
        F64x4(avx!(_mm256_xor_pd(self.0, _mm256_set1_pd(-0.0))))
    }
}

impl LaneMask for M4 {
    #[inline(always)]
    fn and(self, o: Self) -> Self {
        M4(avx!(_mm256_and_pd(self.0, o.0)))
    }
    #[inline(always)]
    fn or(self, o: Self) -> Self {
        M4(avx!(_mm256_or_pd(self.0, o.0)))
    }
    #[inline(always)]
    fn and_not(self, o: Self) -> Self {
        // andnot(a, b) is !a & b.
        M4(avx!(_mm256_andnot_pd(o.0, self.0)))
    }
    #[inline(always)]
    fn bits(self) -> u32 {
        avx!(_mm256_movemask_pd(self.0)) as u32
    }
}

// The loads of four contacts are twelve f64s, [fx fy fs] four times (`LinkLoad` is
// `repr(C)`), written as three 256-bit stores; four `DVec2`s are eight f64s.
const _: () = assert!(std::mem::size_of::<LinkLoad>() == 24);
const _: () = assert!(std::mem::offset_of!(LinkLoad, fs) == 16);
const _: () = assert!(std::mem::offset_of!(DVec2, y) == 8);
const _: () = assert!(std::mem::size_of::<DVec2>() == 16);

impl F64x4 {
    /// Columns x and y of four rows (x, y); each row is one 128-bit value.
    #[inline(always)]
    fn columns(r0: __m128d, r1: __m128d, r2: __m128d, r3: __m128d) -> (Self, Self) {
        avx!({
            let lo = _mm256_insertf128_pd::<1>(_mm256_castpd128_pd256(r0), r2);
            let hi = _mm256_insertf128_pd::<1>(_mm256_castpd128_pd256(r1), r3);
            (
                F64x4(_mm256_unpacklo_pd(lo, hi)),
                F64x4(_mm256_unpackhi_pd(lo, hi)),
            )
        })
    }
}

impl Lanes for F64x4 {
    const N: usize = 4;
    type Mask = M4;
    type Idx = [usize; 4];

    #[inline(always)]
    fn splat(x: f64) -> Self {
        F64x4(avx!(_mm256_set1_pd(x)))
    }
    #[inline(always)]
    fn from_fn(mut f: impl FnMut(usize) -> f64) -> Self {
        let (a, b, c, d) = (f(0), f(1), f(2), f(3));
        F64x4(avx!(_mm256_set_pd(d, c, b, a)))
    }
    #[inline(always)]
    fn from_fn2(mut f: impl FnMut(usize) -> (f64, f64)) -> (Self, Self) {
        let [a, b, c, d] = [f(0), f(1), f(2), f(3)];
        avx!((
            F64x4(_mm256_set_pd(d.0, c.0, b.0, a.0)),
            F64x4(_mm256_set_pd(d.1, c.1, b.1, a.1)),
        ))
    }
    #[inline(always)]
    fn from_fn3(mut f: impl FnMut(usize) -> (f64, f64, f64)) -> (Self, Self, Self) {
        let [a, b, c, d] = [f(0), f(1), f(2), f(3)];
        avx!((
            F64x4(_mm256_set_pd(d.0, c.0, b.0, a.0)),
            F64x4(_mm256_set_pd(d.1, c.1, b.1, a.1)),
            F64x4(_mm256_set_pd(d.2, c.2, b.2, a.2)),
        ))
    }
    #[inline(always)]
    fn mask_from_fn(mut f: impl FnMut(usize) -> bool) -> M4 {
        let [a, b, c, d] = [f(0), f(1), f(2), f(3)].map(
            #[inline(always)]
            |x| -(x as i64),
        );
        M4(avx!(_mm256_castsi256_pd(_mm256_set_epi64x(d, c, b, a))))
    }
    #[inline(always)]
    fn idx_from_fn(mut f: impl FnMut(usize) -> usize) -> [usize; 4] {
        [f(0), f(1), f(2), f(3)]
    }
    #[inline(always)]
    fn gather(v: &[f64], idx: [usize; 4]) -> Self {
        Self::from_fn(
            #[inline(always)]
            |l| v[idx[l]],
        )
    }
    /// Each vector is one 128-bit load, then two lane inserts and two unpacks turn rows into
    /// columns (instead of eight scalar loads and inserts).
    #[inline(always)]
    fn gather_xy(v: &[DVec2], idx: [usize; 4]) -> (Self, Self) {
        let [a, b, c, d] = idx;
        avx!(Self::columns(
            _mm_set_pd(v[a].y, v[a].x),
            _mm_set_pd(v[b].y, v[b].x),
            _mm_set_pd(v[c].y, v[c].x),
            _mm_set_pd(v[d].y, v[d].x),
        ))
    }
    #[inline(always)]
    fn load(v: &[f64]) -> Self {
        let v: &[f64; 4] = v[..4].try_into().expect("four values");
        F64x4(avx!(_mm256_loadu_pd(v.as_ptr())))
    }
    #[inline(always)]
    fn store(self, v: &mut [f64]) {
        let v: &mut [f64; 4] = (&mut v[..4]).try_into().expect("four values");
        avx!(_mm256_storeu_pd(v.as_mut_ptr(), self.0));
    }
    #[inline(always)]
    fn load_xy(v: &[DVec2]) -> (Self, Self) {
        let v: &[DVec2; 4] = v[..4].try_into().expect("four vectors");
        let p = v.as_ptr().cast::<f64>();
        avx!({
            let (a, b) = (_mm256_loadu_pd(p), _mm256_loadu_pd(p.add(4))); // [x0 y0 x1 y1], [x2 y2 x3 y3]
            let lo = _mm256_permute2f128_pd::<0x20>(a, b); // [x0 y0 x2 y2]
            let hi = _mm256_permute2f128_pd::<0x31>(a, b); // [x1 y1 x3 y3]
            (
                F64x4(_mm256_unpacklo_pd(lo, hi)),
                F64x4(_mm256_unpackhi_pd(lo, hi)),
            )
        })
    }
    #[inline(always)]
    fn store_xy(x: Self, y: Self, v: &mut [DVec2]) {
        let v: &mut [DVec2; 4] = (&mut v[..4]).try_into().expect("four vectors");
        let p = v.as_mut_ptr().cast::<f64>();
        avx!({
            let lo = _mm256_unpacklo_pd(x.0, y.0); // [x0 y0 x2 y2]
            let hi = _mm256_unpackhi_pd(x.0, y.0); // [x1 y1 x3 y3]
            _mm256_storeu_pd(p, _mm256_permute2f128_pd::<0x20>(lo, hi));
            _mm256_storeu_pd(p.add(4), _mm256_permute2f128_pd::<0x31>(lo, hi));
        })
    }
    /// Columns fx, fy, fs to rows [fx0 fy0 fs0 fx1 | fy1 fs1 fx2 fy2 | fs2 fx3 fy3 fs3].
    #[inline(always)]
    fn store_loads(fx: Self, fy: Self, fs: Self, out: &mut [LinkLoad]) {
        let out: &mut [LinkLoad; 4] = (&mut out[..4]).try_into().expect("four loads");
        let p = out.as_mut_ptr().cast::<f64>();
        avx!({
            let (fx, fy, fs) = (fx.0, fy.0, fs.0);
            let xy = _mm256_unpacklo_pd(fx, fy); // [fx0 fy0 | fx2 fy2]
            let sx = _mm256_unpacklo_pd(fs, _mm256_permute_pd::<0b0101>(fx)); // [fs0 fx1 | fs2 fx3]
            let ys = _mm256_unpackhi_pd(fy, fs); // [fy1 fs1 | fy3 fs3]
            _mm256_storeu_pd(p, _mm256_permute2f128_pd::<0x20>(xy, sx));
            _mm256_storeu_pd(p.add(4), _mm256_blend_pd::<0b1100>(ys, xy));
            _mm256_storeu_pd(p.add(8), _mm256_permute2f128_pd::<0x31>(sx, ys));
        })
    }
    #[inline(always)]
    fn for_each(self, mut f: impl FnMut(usize, f64)) {
        let mut a = [0.0; 4];
        self.store(&mut a);
        for (l, x) in a.into_iter().enumerate() {
            f(l, x);
        }
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        F64x4(avx!(_mm256_sqrt_pd(self.0)))
    }
    #[inline(always)]
    fn abs(self) -> Self {
        F64x4(avx!(_mm256_andnot_pd(_mm256_set1_pd(-0.0), self.0)))
    }
    #[inline(always)]
    fn copysign(self, sign: Self) -> Self {
        avx!({
            let s = _mm256_set1_pd(-0.0);
            F64x4(_mm256_or_pd(
                _mm256_andnot_pd(s, self.0),
                _mm256_and_pd(s, sign.0),
            ))
        })
    }
    #[inline(always)]
    fn min(self, o: Self) -> Self {
        F64x4(avx!(_mm256_min_pd(self.0, o.0)))
    }
    #[inline(always)]
    fn max(self, o: Self) -> Self {
        F64x4(avx!(_mm256_max_pd(self.0, o.0)))
    }
    #[inline(always)]
    fn lt(self, o: Self) -> M4 {
        M4(avx!(_mm256_cmp_pd::<_CMP_LT_OQ>(self.0, o.0)))
    }
    #[inline(always)]
    fn gt(self, o: Self) -> M4 {
        M4(avx!(_mm256_cmp_pd::<_CMP_GT_OQ>(self.0, o.0)))
    }
    #[inline(always)]
    fn ge(self, o: Self) -> M4 {
        M4(avx!(_mm256_cmp_pd::<_CMP_GE_OQ>(self.0, o.0)))
    }
    #[inline(always)]
    fn eq(self, o: Self) -> M4 {
        M4(avx!(_mm256_cmp_pd::<_CMP_EQ_OQ>(self.0, o.0)))
    }
    #[inline(always)]
    fn not_ge(self, o: Self) -> M4 {
        M4(avx!(_mm256_cmp_pd::<_CMP_NGE_UQ>(self.0, o.0)))
    }
    #[inline(always)]
    fn not_le(self, o: Self) -> M4 {
        M4(avx!(_mm256_cmp_pd::<_CMP_NLE_UQ>(self.0, o.0)))
    }
    #[inline(always)]
    fn select(mask: M4, a: Self, b: Self) -> Self {
        F64x4(avx!(_mm256_blendv_pd(b.0, a.0, mask.0)))
    }
    #[inline(always)]
    fn keep(self, mask: M4) -> Self {
        F64x4(avx!(_mm256_and_pd(self.0, mask.0)))
    }
    /// k + 1.5 * 2^52 holds k in the low bits of its significand (its exponent is that of
    /// 2^52 for |k| < 2^51), so the difference of the two bit patterns is k as an integer;
    /// k + 1023 shifted into the exponent field is 2^k.
    #[inline(always)]
    fn exp2i(self) -> Self {
        avx!({
            let shift = _mm256_set1_pd(6_755_399_441_055_744.0);
            let k = _mm256_sub_epi64(
                _mm256_castpd_si256(_mm256_add_pd(self.0, shift)),
                _mm256_castpd_si256(shift),
            );
            let e = _mm256_slli_epi64::<52>(_mm256_add_epi64(k, _mm256_set1_epi64x(1023)));
            F64x4(_mm256_castsi256_pd(e))
        })
    }
    #[inline(always)]
    fn mul_add(self, a: Self, b: Self) -> Self {
        F64x4(avx!(_mm256_fmadd_pd(self.0, a.0, b.0)))
    }
}

#[cfg(test)]
mod tests {
    //! The four-lane code against the one-lane code, bit for bit, on contacts and particles
    //! drawn to visit every branch: bonds intact and breaking in tension and in shear,
    //! touching and separated unbonded contacts, soil-base contacts, deep overlaps, zero and
    //! non-zero velocities and spins, speeds beyond the bound, and lengths that are not a
    //! multiple of the lanes.
    use super::*;
    use crate::rng::Rng;
    use crate::step::{Gradient, GradientStep, MassScale};
    use crate::world::{BONDED, BROKEN, NEVER, Particles};

    /// `n` particles 1 mm apart in a row of rows, jittered so that neighbours overlap,
    /// touch or stand apart; a third of the velocities and spins are exactly zero.
    fn particles(rng: &mut Rng, n: usize) -> Particles {
        let mut p = Particles::default();
        for k in 0..n {
            let x = (k % 16) as f64 * 1.0e-3 + (rng.uniform() - 0.5) * 0.3e-3;
            let y = (k / 16) as f64 * 1.0e-3 + (rng.uniform() - 0.5) * 0.3e-3;
            p.push(
                DVec2::new(x, y),
                0.4e-3 + 0.2e-3 * rng.uniform(),
                k % 7 == 0,
            );
        }
        for k in 0..n {
            let moving = rng.uniform() > 0.33;
            let v = |rng: &mut Rng| {
                if moving {
                    (rng.uniform() - 0.5) * 1e-3
                } else {
                    0.0
                }
            };
            p.vel[k] = DVec2::new(v(rng), v(rng));
            p.omega[k] = v(rng) * 10.0;
        }
        p.set_masses(&|_| 2000.0, 1.0, 9.81);
        p
    }

    /// Contacts between nearby pairs, in (i, j) order, with random states and histories.
    fn contacts(rng: &mut Rng, parts: &Particles) -> Vec<Contact> {
        let n = parts.len();
        let mut out = Vec::new();
        for i in 0..n {
            for j in i + 1..n {
                if (parts.pos[j] - parts.pos[i]).length() > 1.6e-3 {
                    continue;
                }
                let mut c = Contact::new(i as u32, j as u32, parts.is_base[i] || parts.is_base[j]);
                c.state = match rng.next_u64() % 4 {
                    0 => NEVER,
                    1 => BROKEN,
                    _ => BONDED,
                };
                // Shear histories from 1 mN to 1 kN, so that both Coulomb limits and
                // both shear-break directions are met.
                c.fs = (rng.uniform() - 0.5) * 10f64.powf(6.0 * rng.uniform() - 3.0);
                c.gap_ref = (rng.uniform() - 0.5) * 0.4e-3;
                out.push(c);
            }
        }
        out
    }

    fn same_bits(a: f64, b: f64) -> bool {
        a.to_bits() == b.to_bits()
    }

    #[test]
    #[cfg_attr(
        not(build_cpu_avx2),
        ignore = "this CPU lacks AVX2 or FMA: the four-lane kernels cannot run here"
    )]
    fn four_lane_kernel_gives_the_scalar_bits() {
        kernel_gives_the_scalar_bits();
    }

    #[test]
    #[cfg_attr(
        not(build_cpu_avx2),
        ignore = "this CPU lacks AVX2 or FMA: the four-lane kernels cannot run here"
    )]
    fn four_lane_integration_gives_the_scalar_bits() {
        integration_gives_the_scalar_bits();
    }

    fn kernel_gives_the_scalar_bits() {
        if !cpu_has_avx2_fma() {
            // Built where there was AVX2 but run without it, or run with --include-ignored.
            eprintln!("no AVX2 on this CPU: nothing to compare");
            return;
        }
        let mut rng = Rng::new(7);
        let mut seen = (0u32, 0usize);
        for round in 0..20 {
            let parts = particles(&mut rng, 61 + round);
            let kin = Kinematics {
                pos: &parts.pos,
                vel: &parts.vel,
                omega: &parts.omega,
                radius: &parts.radius,
            };
            let cs = contacts(&mut rng, &parts);
            let mats = Interface {
                mu_soil: 0.25,
                mu_base: 0.45,
                d: 0.5 + rng.uniform(),
            };
            // Stiff enough that some bonds break, weak enough that some hold.
            let ec = 2.0e6 + 4.0e6 * rng.uniform();
            let tn = 0.5 + rng.uniform();
            let ra = if round % 2 == 0 {
                let strength = |c: &Contact| (ec * (1.0 + 1e-3 * c.i as f64), tn);
                compare_kernels(&kin, &cs, mats, &strength, round)
            } else {
                // The gradient's bond laws (Ec 0.5 + 200.3 h_i h_j MPa: 2-6 MPa for these
                // factors; Tn 150.6 g_i g_j N), from drawn law factors.
                let laws = GradientLaws::new(&crate::scene::Scene::default());
                let factor: Vec<DVec2> = (0..parts.len())
                    .map(|_| DVec2::new(0.1 + 0.07 * rng.uniform(), 0.07 + 0.03 * rng.uniform()))
                    .collect();
                let bonds = laws.bonds(&factor, &parts.is_base);
                compare_kernels(&kin, &cs, mats, &bonds, round)
            };
            seen.0 += ra.0;
            seen.1 += usize::from(ra.1.is_some());
        }
        // The draw must have visited the rare branches, or the comparison proves little.
        assert!(
            seen.0 > 20 && seen.1 > 3,
            "breaks and overlaps seen: {seen:?}"
        );
    }

    /// Runs the contact kernel on one lane and on four, and asserts the same bits.
    fn compare_kernels<S: kernels::BondLaws>(
        kin: &Kinematics,
        cs: &[Contact],
        mats: Interface,
        strength: &S,
        round: usize,
    ) -> (u32, Option<usize>) {
        let (mut a, mut b) = (cs.to_vec(), cs.to_vec());
        let (mut fa, mut fb) = (
            vec![LinkLoad::default(); a.len()],
            vec![LinkLoad::default(); b.len()],
        );
        let ra = kernels::contact_kernel::<f64, _>(kin, &mut a, &mut fa, 1e-5, mats, strength);
        let rb = contact_kernel(kin, &mut b, &mut fb, 1e-5, mats, strength);
        assert_eq!(ra, rb, "breaks and first overlap, round {round}");
        for (k, ((ca, cb), (la, lb))) in a.iter().zip(&b).zip(fa.iter().zip(&fb)).enumerate() {
            assert_eq!(ca.state, cb.state, "state of contact {k}, round {round}");
            for (x, y) in [
                (ca.fnorm, cb.fnorm),
                (ca.fs, cb.fs),
                (la.f.x, lb.f.x),
                (la.f.y, lb.f.y),
                (la.fs, lb.fs),
            ] {
                assert!(
                    same_bits(x, y),
                    "contact {k}, round {round}: {x:e} against {y:e}"
                );
            }
        }
        ra
    }

    #[target_feature(enable = "avx2,fma")]
    fn exp4(x: [f64; 4]) -> [f64; 4] {
        let mut y = [0.0; 4];
        crate::lanes::exp(F64x4::load(&x)).store(&mut y);
        y
    }

    #[test]
    #[cfg_attr(
        not(build_cpu_avx2),
        ignore = "this CPU lacks AVX2 or FMA: the four-lane kernels cannot run here"
    )]
    fn four_lane_exp_gives_the_scalar_bits() {
        if !cpu_has_avx2_fma() {
            // Built where there was AVX2 but run without it, or run with --include-ignored.
            eprintln!("no AVX2 on this CPU: nothing to compare");
            return;
        }
        let mut rng = Rng::new(5);
        for k in 0..50_000 {
            // Mostly the drying's arguments; every fifth group has a lane outside the range.
            let mut x = [0.0; 4].map(|_| -12.0 + 14.0 * rng.uniform());
            if k % 5 == 0 {
                x[k % 4] = [-745.0, 705.0, f64::NAN, -1e4][k % 4];
            }
            // SAFETY: the CPU has AVX2 (checked above).
            let y = unsafe { exp4(x) };
            for l in 0..4 {
                let one = crate::lanes::exp::<f64>(x[l]);
                assert!(
                    same_bits(y[l], one) || (one.is_nan() && y[l].is_nan()),
                    "exp({:e}): {:e} against {:e}",
                    x[l],
                    y[l],
                    one
                );
            }
        }
    }

    fn integration_gives_the_scalar_bits() {
        if !cpu_has_avx2_fma() {
            // Built where there was AVX2 but run without it, or run with --include-ignored.
            eprintln!("no AVX2 on this CPU: nothing to compare");
            return;
        }
        let mut rng = Rng::new(11);
        for round in 0..20 {
            let n = 61 + round;
            let parts = particles(&mut rng, n);
            let kin = Kinematics {
                pos: &parts.pos,
                vel: &parts.vel,
                omega: &parts.omega,
                radius: &parts.radius,
            };
            let mut cs = contacts(&mut rng, &parts);
            let mats = Interface {
                mu_soil: 0.25,
                mu_base: 0.45,
                d: 1.0,
            };
            let mut loads = vec![LinkLoad::default(); cs.len()];
            let uniform = kernels::UniformLaws { ec: 4e6, tn: 1.0 };
            kernels::contact_kernel::<f64, _>(&kin, &mut cs, &mut loads, 1e-5, mats, &uniform);
            // The per-particle ranges of the force sums, as `Stepper::rebuild` makes them.
            let (mut i_start, mut j_start) = (vec![0u32; n + 1], vec![0u32; n + 1]);
            for c in &cs {
                i_start[c.i as usize + 1] += 1;
                j_start[c.j as usize + 1] += 1;
            }
            for k in 0..n {
                i_start[k + 1] += i_start[k];
                j_start[k + 1] += j_start[k];
            }
            let mut j_list = vec![0u32; cs.len()];
            let mut fill = j_start.clone();
            for (k, c) in cs.iter().enumerate() {
                j_list[fill[c.j as usize] as usize] = k as u32;
                fill[c.j as usize] += 1;
            }
            let walls = round % 2 == 1;
            let ext_force: Vec<DVec2> = (0..n)
                .map(
                    #[inline(always)]
                    |_| DVec2::new(rng.uniform() - 0.5, rng.uniform() - 0.5),
                )
                .collect();
            let ext_torque: Vec<f64> = (0..n)
                .map(
                    #[inline(always)]
                    |_| rng.uniform() - 0.5,
                )
                .collect();
            // In even rounds every fifth particle has left the sample (`Stepper::left_below`):
            // NaN where it was at the rebuild, so its displacement must be passed over.
            let at_build: Vec<DVec2> = parts
                .pos
                .iter()
                .enumerate()
                .map(
                    #[inline(always)]
                    |(k, p)| {
                        if round % 2 == 0 && k % 5 == 2 {
                            DVec2::NAN
                        } else {
                            *p * 0.999
                        }
                    },
                )
                .collect();
            let laws = GradientLaws::new(&crate::scene::Scene::default());
            let rates: Vec<f64> = (0..n).map(|_| 0.4 + 0.2 * rng.uniform()).collect();
            let next = Gradient {
                laws: &laws,
                rates: &rates,
                time: 20.0 + 1e-5,
            };
            let mut anchors = super::super::gradient::Anchors::default();
            anchors.ensure(&next);
            let ctx = MotionContext {
                dt: 1e-5,
                alpha: 0.7,
                scale: MassScale {
                    inv_mass: 0.9,
                    inv_inertia: 0.8,
                    weight: 1.1,
                },
                // Low enough that some particles are beyond it.
                bound2: 0.02 * 0.02,
                has_walls: walls,
                ext_force: &ext_force,
                ext_torque: &ext_torque,
                pos_at_build: &at_build,
                r0: &parts.r0,
                // Every third round dries under a gradient: masses from each particle's w,
                // and the next step's radii and law factors written after the integration.
                next_radius_factor: (round % 3 == 1).then_some(0.97),
                gradient: (round % 3 == 2).then_some(GradientStep {
                    now: Gradient {
                        laws: &laws,
                        rates: &rates,
                        time: 20.0,
                    },
                    next_time: next.time,
                    anchor: anchors.of(&laws, next.time),
                }),
                inv_mass: &parts.inv_mass,
                inv_inertia: &parts.inv_inertia,
                weight: &parts.weight,
                i_start: &i_start,
                j_start: &j_start,
                j_list: &j_list,
            };
            // A chunk that starts past particle 0, as the phases hand them out.
            let base = 3;
            let (mut pa, mut va, mut oa) =
                (parts.pos.clone(), parts.vel.clone(), parts.omega.clone());
            let (mut pb, mut vb, mut ob) = (pa.clone(), va.clone(), oa.clone());
            let (mut radius_a, mut radius_b) = (parts.radius.clone(), parts.radius.clone());
            let (mut factor_a, mut factor_b) = (vec![DVec2::ONE; n], vec![DVec2::ONE; n]);
            let ra = ctx.integrate_lanes::<f64>(
                base,
                &loads,
                &mut pa[base..],
                &mut va[base..],
                &mut oa[base..],
                &mut radius_a[base..],
                &mut factor_a[base..],
            );
            let rb = integrate_chunk(
                &ctx,
                base,
                &loads,
                &mut pb[base..],
                &mut vb[base..],
                &mut ob[base..],
                &mut radius_b[base..],
                &mut factor_b[base..],
            );
            assert!(
                same_bits(ra.0, rb.0) && same_bits(ra.1, rb.1),
                "maxima, round {round}"
            );
            // The largest displacement is that of the particles still in the sample.
            let in_sample = (base..n)
                .filter(|&k| !at_build[k].x.is_nan())
                .map(|k| {
                    let d = pa[k] - at_build[k];
                    d.x * d.x + d.y * d.y
                })
                .fold(0.0, f64::max);
            assert!(
                same_bits(ra.0, in_sample),
                "round {round}: {:e} against {in_sample:e}",
                ra.0
            );
            assert_eq!(
                ra.2.map(
                    #[inline(always)]
                    |f| f.0
                ),
                rb.2.map(
                    #[inline(always)]
                    |f| f.0
                ),
                "first fault, round {round}"
            );
            assert!(
                ra.2.is_some(),
                "round {round} must see a speed beyond the bound"
            );
            for k in 0..n {
                for (x, y) in [
                    (pa[k].x, pb[k].x),
                    (pa[k].y, pb[k].y),
                    (va[k].x, vb[k].x),
                    (va[k].y, vb[k].y),
                    (oa[k], ob[k]),
                    (radius_a[k], radius_b[k]),
                    (factor_a[k].x, factor_b[k].x),
                    (factor_a[k].y, factor_b[k].y),
                ] {
                    assert!(
                        same_bits(x, y),
                        "particle {k}, round {round}: {x:e} against {y:e}"
                    );
                }
            }
        }
    }
}
