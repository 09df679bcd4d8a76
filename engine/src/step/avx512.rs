//! The eight-lane types of the step's kernels (`lanes::Lanes`), with AVX-512 (F), and the
//! kernels' entry points that run on them: one 512-bit register a value and one mask
//! register a mask, so the kernels that spill on AVX2's sixteen registers have thirty-two.
//!
//! The rules are those of `avx2`: each lane operation is one IEEE operation (addition,
//! multiplication, division, square root, fused multiply-add where the one-lane form fuses),
//! correctly rounded whatever the width; comparisons, minima and maxima follow the one-lane
//! `f64` form (`lanes`; VMINPD and VMAXPD keep the x86 rule with EVEX). So the kernels give
//! the bits of their one-lane form here too, tested below (`step::lane_checks`) wherever the
//! CPU has AVX-512: natively, or in an emulator (`engine/tests/avx512-emulated.sh`).
//!
//! `unsafe` is used as in `avx2`: the intrinsics inside the lane types' methods, the calls
//! into the `#[target_feature]` entry points after checking at run time that the CPU has
//! AVX-512 F (and AVX2 and FMA, which the tails and the rest of the step use), and unaligned
//! loads and stores of arrays whose length is checked just before.
#![allow(unsafe_code)]

use std::arch::x86_64::*;
use std::ops::{Add, Div, Mul, Neg, Sub};

use glam::DVec2;

use super::gradient::Anchor;
use super::{GradientLaws, Interface, Kinematics, LinkLoad, MotionContext, kernels};
use crate::lanes::{LaneMask, Lanes};
use crate::world::Contact;

/// True when this CPU can run the eight-lane kernels: AVX-512 F, AVX2 and FMA.
fn cpu_has_avx512() -> bool {
    std::arch::is_x86_feature_detected!("avx512f")
        && std::arch::is_x86_feature_detected!("avx2")
        && std::arch::is_x86_feature_detected!("fma")
}

entry_points!(F64x8, "avx512f,avx2,fma", cpu_has_avx512, "AVX-512 F");

/// Eight f64 lanes, lane 0 lowest.
#[derive(Clone, Copy)]
struct F64x8(__m512d);

/// Eight lane masks, bit l for lane l.
#[derive(Clone, Copy)]
struct M8(__mmask8);

// SAFETY of each `unsafe` block below: the lane types exist only inside the
// `#[target_feature(enable = "avx512f,...")]` entry points above, which run only after
// `cpu_has_avx512()`; the loads and stores touch arrays whose length the slice conversion
// just checked.
macro_rules! avx512 {
    ($e:expr) => {
        // SAFETY: see above.
        unsafe { $e }
    };
}

/// The sign bit of every lane, as integers (the bitwise operations of AVX-512 F are integer
/// ones; the floating-point forms need AVX-512 DQ).
#[inline(always)]
fn sign_bits() -> __m512i {
    avx512!(_mm512_set1_epi64(i64::MIN))
}

impl Add for F64x8 {
    type Output = Self;
    #[inline(always)]
    fn add(self, o: Self) -> Self {
        F64x8(avx512!(_mm512_add_pd(self.0, o.0)))
    }
}
impl Sub for F64x8 {
    type Output = Self;
    #[inline(always)]
    fn sub(self, o: Self) -> Self {
        F64x8(avx512!(_mm512_sub_pd(self.0, o.0)))
    }
}
impl Mul for F64x8 {
    type Output = Self;
    #[inline(always)]
    fn mul(self, o: Self) -> Self {
        F64x8(avx512!(_mm512_mul_pd(self.0, o.0)))
    }
}
impl Div for F64x8 {
    type Output = Self;
    #[inline(always)]
    fn div(self, o: Self) -> Self {
        F64x8(avx512!(_mm512_div_pd(self.0, o.0)))
    }
}
impl Neg for F64x8 {
    type Output = Self;
    /// The sign bit flipped, as `-x` on one f64.
    #[inline(always)]
    fn neg(self) -> Self {
        F64x8(avx512!(_mm512_castsi512_pd(_mm512_xor_si512(
            _mm512_castpd_si512(self.0),
            sign_bits()
        ))))
    }
}

impl LaneMask for M8 {
    #[inline(always)]
    fn and(self, o: Self) -> Self {
        M8(self.0 & o.0)
    }
    #[inline(always)]
    fn or(self, o: Self) -> Self {
        M8(self.0 | o.0)
    }
    #[inline(always)]
    fn and_not(self, o: Self) -> Self {
        M8(self.0 & !o.0)
    }
    #[inline(always)]
    fn bits(self) -> u32 {
        u32::from(self.0)
    }
}

impl F64x8 {
    /// Two vectors of four rows (x, y) each, as `[r0 r2 r4 r6]` and `[r1 r3 r5 r7]` of
    /// 128 bits, to columns: the unpacks pair lane k of both within each 128-bit block,
    /// so x and y come out in the rows' order.
    #[inline(always)]
    fn columns(rows: [__m128d; 8]) -> (Self, Self) {
        avx512!({
            let pair =
                |a: __m128d, b: __m128d| _mm256_insertf128_pd::<1>(_mm256_castpd128_pd256(a), b);
            let join =
                |lo: __m256d, hi: __m256d| _mm512_insertf64x4::<1>(_mm512_castpd256_pd512(lo), hi);
            let [r0, r1, r2, r3, r4, r5, r6, r7] = rows;
            let even = join(pair(r0, r2), pair(r4, r6));
            let odd = join(pair(r1, r3), pair(r5, r7));
            (
                F64x8(_mm512_unpacklo_pd(even, odd)),
                F64x8(_mm512_unpackhi_pd(even, odd)),
            )
        })
    }

    /// Lanes picked from `a` (indices 0-7) and `b` (8-15), lane l from `idx[l]`.
    #[inline(always)]
    fn pick(a: __m512d, idx: [i64; 8], b: __m512d) -> __m512d {
        avx512!({
            let [i0, i1, i2, i3, i4, i5, i6, i7] = idx;
            let idx = _mm512_setr_epi64(i0, i1, i2, i3, i4, i5, i6, i7);
            _mm512_permutex2var_pd(a, idx, b)
        })
    }
}

// Four `LinkLoad`s are twelve f64s and eight are twenty-four, [fx fy fs] eight times
// (`LinkLoad` is `repr(C)`, its layout asserted in `avx2`); eight `DVec2`s are sixteen f64s.
const _: () = assert!(std::mem::size_of::<LinkLoad>() == 24);
const _: () = assert!(std::mem::size_of::<DVec2>() == 16);

impl Lanes for F64x8 {
    const N: usize = 8;
    type Mask = M8;
    type Idx = [usize; 8];

    #[inline(always)]
    fn splat(x: f64) -> Self {
        F64x8(avx512!(_mm512_set1_pd(x)))
    }
    #[inline(always)]
    fn from_fn(mut f: impl FnMut(usize) -> f64) -> Self {
        let v = [f(0), f(1), f(2), f(3), f(4), f(5), f(6), f(7)];
        Self::load(&v)
    }
    #[inline(always)]
    fn from_fn2(mut f: impl FnMut(usize) -> (f64, f64)) -> (Self, Self) {
        let v = [f(0), f(1), f(2), f(3), f(4), f(5), f(6), f(7)];
        (Self::load(&v.map(|p| p.0)), Self::load(&v.map(|p| p.1)))
    }
    #[inline(always)]
    fn from_fn3(mut f: impl FnMut(usize) -> (f64, f64, f64)) -> (Self, Self, Self) {
        let v = [f(0), f(1), f(2), f(3), f(4), f(5), f(6), f(7)];
        (
            Self::load(&v.map(|p| p.0)),
            Self::load(&v.map(|p| p.1)),
            Self::load(&v.map(|p| p.2)),
        )
    }
    #[inline(always)]
    fn mask_from_fn(mut f: impl FnMut(usize) -> bool) -> M8 {
        let mut m = 0u8;
        for l in 0..8 {
            m |= u8::from(f(l)) << l;
        }
        M8(m)
    }
    #[inline(always)]
    fn idx_from_fn(mut f: impl FnMut(usize) -> usize) -> [usize; 8] {
        [f(0), f(1), f(2), f(3), f(4), f(5), f(6), f(7)]
    }
    #[inline(always)]
    fn gather(v: &[f64], idx: [usize; 8]) -> Self {
        Self::from_fn(
            #[inline(always)]
            |l| v[idx[l]],
        )
    }
    /// Each row is one 128-bit load, as on four lanes.
    #[inline(always)]
    fn gather_xy(v: &[DVec2], idx: [usize; 8]) -> (Self, Self) {
        let row = |k: usize| avx512!(_mm_set_pd(v[k].y, v[k].x));
        Self::columns(idx.map(row))
    }
    #[inline(always)]
    fn load(v: &[f64]) -> Self {
        let v: &[f64; 8] = v[..8].try_into().expect("eight values");
        F64x8(avx512!(_mm512_loadu_pd(v.as_ptr())))
    }
    #[inline(always)]
    fn store(self, v: &mut [f64]) {
        let v: &mut [f64; 8] = (&mut v[..8]).try_into().expect("eight values");
        avx512!(_mm512_storeu_pd(v.as_mut_ptr(), self.0));
    }
    #[inline(always)]
    fn load_xy(v: &[DVec2]) -> (Self, Self) {
        let v: &[DVec2; 8] = v[..8].try_into().expect("eight vectors");
        let p = v.as_ptr().cast::<f64>();
        // [x0 y0 x1 y1 x2 y2 x3 y3] and [x4 y4 .. x7 y7]: the even values are x, the odd y.
        let (a, b) = avx512!((_mm512_loadu_pd(p), _mm512_loadu_pd(p.add(8))));
        (
            F64x8(Self::pick(a, [0, 2, 4, 6, 8, 10, 12, 14], b)),
            F64x8(Self::pick(a, [1, 3, 5, 7, 9, 11, 13, 15], b)),
        )
    }
    #[inline(always)]
    fn store_xy(x: Self, y: Self, v: &mut [DVec2]) {
        let v: &mut [DVec2; 8] = (&mut v[..8]).try_into().expect("eight vectors");
        let p = v.as_mut_ptr().cast::<f64>();
        let lo = Self::pick(x.0, [0, 8, 1, 9, 2, 10, 3, 11], y.0); // [x0 y0 .. x3 y3]
        let hi = Self::pick(x.0, [4, 12, 5, 13, 6, 14, 7, 15], y.0); // [x4 y4 .. x7 y7]
        avx512!({
            _mm512_storeu_pd(p, lo);
            _mm512_storeu_pd(p.add(8), hi);
        })
    }
    /// Columns fx, fy, fs to the rows [fx0 fy0 fs0 fx1 fy1 fs1 fx2 fy2 | fs2 fx3 fy3 fs3 fx4
    /// fy4 fs4 fx5 | fy5 fs5 fx6 fy6 fs6 fx7 fy7 fs7]: each store first interleaves fx and
    /// fy (the places of fs left as lane 0), then puts the fs values in those places.
    #[inline(always)]
    fn store_loads(fx: Self, fy: Self, fs: Self, out: &mut [LinkLoad]) {
        let out: &mut [LinkLoad; 8] = (&mut out[..8]).try_into().expect("eight loads");
        let p = out.as_mut_ptr().cast::<f64>();
        let (fx, fy, fs) = (fx.0, fy.0, fs.0);
        let xy0 = Self::pick(fx, [0, 8, 0, 1, 9, 0, 2, 10], fy);
        let row0 = Self::pick(xy0, [0, 1, 8, 3, 4, 9, 6, 7], fs);
        let xy1 = Self::pick(fx, [0, 3, 11, 0, 4, 12, 0, 5], fy);
        let row1 = Self::pick(xy1, [10, 1, 2, 11, 4, 5, 12, 7], fs);
        let xy2 = Self::pick(fx, [13, 0, 6, 14, 0, 7, 15, 0], fy);
        let row2 = Self::pick(xy2, [0, 13, 2, 3, 14, 5, 6, 15], fs);
        avx512!({
            _mm512_storeu_pd(p, row0);
            _mm512_storeu_pd(p.add(8), row1);
            _mm512_storeu_pd(p.add(16), row2);
        })
    }
    #[inline(always)]
    fn for_each(self, mut f: impl FnMut(usize, f64)) {
        let mut a = [0.0; 8];
        self.store(&mut a);
        for (l, x) in a.into_iter().enumerate() {
            f(l, x);
        }
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        F64x8(avx512!(_mm512_sqrt_pd(self.0)))
    }
    #[inline(always)]
    fn abs(self) -> Self {
        F64x8(avx512!(_mm512_castsi512_pd(_mm512_andnot_si512(
            sign_bits(),
            _mm512_castpd_si512(self.0)
        ))))
    }
    #[inline(always)]
    fn copysign(self, sign: Self) -> Self {
        avx512!({
            let s = sign_bits();
            F64x8(_mm512_castsi512_pd(_mm512_or_si512(
                _mm512_andnot_si512(s, _mm512_castpd_si512(self.0)),
                _mm512_and_si512(s, _mm512_castpd_si512(sign.0)),
            )))
        })
    }
    #[inline(always)]
    fn min(self, o: Self) -> Self {
        F64x8(avx512!(_mm512_min_pd(self.0, o.0)))
    }
    #[inline(always)]
    fn max(self, o: Self) -> Self {
        F64x8(avx512!(_mm512_max_pd(self.0, o.0)))
    }
    #[inline(always)]
    fn lt(self, o: Self) -> M8 {
        M8(avx512!(_mm512_cmp_pd_mask::<_CMP_LT_OQ>(self.0, o.0)))
    }
    #[inline(always)]
    fn gt(self, o: Self) -> M8 {
        M8(avx512!(_mm512_cmp_pd_mask::<_CMP_GT_OQ>(self.0, o.0)))
    }
    #[inline(always)]
    fn ge(self, o: Self) -> M8 {
        M8(avx512!(_mm512_cmp_pd_mask::<_CMP_GE_OQ>(self.0, o.0)))
    }
    #[inline(always)]
    fn eq(self, o: Self) -> M8 {
        M8(avx512!(_mm512_cmp_pd_mask::<_CMP_EQ_OQ>(self.0, o.0)))
    }
    #[inline(always)]
    fn not_ge(self, o: Self) -> M8 {
        M8(avx512!(_mm512_cmp_pd_mask::<_CMP_NGE_UQ>(self.0, o.0)))
    }
    #[inline(always)]
    fn not_le(self, o: Self) -> M8 {
        M8(avx512!(_mm512_cmp_pd_mask::<_CMP_NLE_UQ>(self.0, o.0)))
    }
    /// blend(k, b, a) takes a where k is set.
    #[inline(always)]
    fn select(mask: M8, a: Self, b: Self) -> Self {
        F64x8(avx512!(_mm512_mask_blend_pd(mask.0, b.0, a.0)))
    }
    /// Zeroing: +0 (all bits clear) where the mask is not set, as `avx2`'s AND.
    #[inline(always)]
    fn keep(self, mask: M8) -> Self {
        F64x8(avx512!(_mm512_maskz_mov_pd(mask.0, self.0)))
    }
    /// As on four lanes: k + 1.5 * 2^52 holds k in the low bits of its significand; k + 1023
    /// shifted into the exponent field is 2^k.
    #[inline(always)]
    fn exp2i(self) -> Self {
        avx512!({
            let shift = _mm512_set1_pd(6_755_399_441_055_744.0);
            let k = _mm512_sub_epi64(
                _mm512_castpd_si512(_mm512_add_pd(self.0, shift)),
                _mm512_castpd_si512(shift),
            );
            let e = _mm512_slli_epi64::<52>(_mm512_add_epi64(k, _mm512_set1_epi64(1023)));
            F64x8(_mm512_castsi512_pd(e))
        })
    }
    #[inline(always)]
    fn mul_add(self, a: Self, b: Self) -> Self {
        F64x8(avx512!(_mm512_fmadd_pd(self.0, a.0, b.0)))
    }
}

#[cfg(test)]
mod tests {
    //! The eight-lane code against the one-lane code, bit for bit (`step::lane_checks`).
    use super::Width;
    use crate::step::lane_checks;

    #[test]
    #[cfg_attr(
        not(build_cpu_avx512),
        ignore = "this CPU lacks AVX-512 F: the eight-lane kernels cannot run here \
            (engine/tests/avx512-emulated.sh runs them in an emulator)"
    )]
    fn eight_lane_kernel_gives_the_scalar_bits() {
        lane_checks::kernel_gives_the_scalar_bits::<Width>();
    }

    #[test]
    #[cfg_attr(
        not(build_cpu_avx512),
        ignore = "this CPU lacks AVX-512 F: the eight-lane kernels cannot run here \
            (engine/tests/avx512-emulated.sh runs them in an emulator)"
    )]
    fn eight_lane_integration_gives_the_scalar_bits() {
        lane_checks::integration_gives_the_scalar_bits::<Width>();
    }

    #[test]
    #[cfg_attr(
        not(build_cpu_avx512),
        ignore = "this CPU lacks AVX-512 F: the eight-lane kernels cannot run here \
            (engine/tests/avx512-emulated.sh runs them in an emulator)"
    )]
    fn eight_lane_exp_gives_the_scalar_bits() {
        lane_checks::exp_gives_the_scalar_bits::<Width>();
    }
}
