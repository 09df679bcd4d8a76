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

use super::entry_points::Vector;
use super::gradient::Anchor;
use super::{GradientLaws, Interface, Kinematics, LinkLoad, MotionContext, kernels};
use crate::lanes::{LaneMask, Lanes};
use crate::world::Contact;

/// True when this CPU can run the vector kernels: AVX2 and FMA (every x86-64 CPU with
/// AVX2 that the project has met has FMA too).
fn cpu_has_avx2_fma() -> bool {
    std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
}

/// Lanes of the vector kernels on this CPU: 8 where it has AVX-512 F (`avx512`), 4 where it
/// has AVX2 and FMA, 1 without or when the environment sets `MUDCRACK_SCALAR=1`;
/// `MUDCRACK_AVX512=0` stops at 4. All give the same bits, so CI runs the engine's tests once
/// more on the scalar code, which a machine with AVX2 would never run, and the two switches
/// let one machine time the widths against each other.
pub(super) fn lanes() -> usize {
    static LANES: std::sync::OnceLock<usize> = std::sync::OnceLock::new();
    *LANES.get_or_init(|| {
        let set = |name: &str, value: &str| std::env::var_os(name).is_some_and(|v| v == value);
        if set("MUDCRACK_SCALAR", "1") || !Width::available() {
            1
        } else if !set("MUDCRACK_AVX512", "0") && super::avx512::Width::available() {
            super::avx512::Width::LANES
        } else {
            Width::LANES
        }
    })
}

entry_points!(F64x4, "avx2,fma", cpu_has_avx2_fma, "AVX2 and FMA");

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
    //! The four-lane code against the one-lane code, bit for bit (`step::lane_checks`).
    use super::Width;
    use crate::step::lane_checks;

    #[test]
    #[cfg_attr(
        not(build_cpu_avx2),
        ignore = "this CPU lacks AVX2 or FMA: the four-lane kernels cannot run here"
    )]
    fn four_lane_kernel_gives_the_scalar_bits() {
        lane_checks::kernel_gives_the_scalar_bits::<Width>();
    }

    #[test]
    #[cfg_attr(
        not(build_cpu_avx2),
        ignore = "this CPU lacks AVX2 or FMA: the four-lane kernels cannot run here"
    )]
    fn four_lane_integration_gives_the_scalar_bits() {
        lane_checks::integration_gives_the_scalar_bits::<Width>();
    }

    #[test]
    #[cfg_attr(
        not(build_cpu_avx2),
        ignore = "this CPU lacks AVX2 or FMA: the four-lane kernels cannot run here"
    )]
    fn four_lane_exp_gives_the_scalar_bits() {
        lane_checks::exp_gives_the_scalar_bits::<Width>();
    }
}
