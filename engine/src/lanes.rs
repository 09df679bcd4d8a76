//! A lane type: N f64 values that the step's kernels work on at once, with the operations
//! the contact law and the integration need and nothing more. `f64` is the one-lane type;
//! `step::avx2` has the four-lane ones and `step::avx512` the eight-lane ones.
//!
//! Why one trait: the law and the integration are written once (`kernels`), over any lane
//! type, so the scalar fallback, the tail of a run and the vector kernels cannot drift
//! apart. The bits are the same on every lane type because each operation below is one IEEE
//! operation, correctly rounded whatever the vector width, and none is fused; branches are
//! masks, and every selected value is computed by the same operations as on one lane.

use std::ops::{Add, Div, Mul, Neg, Sub};

use glam::DVec2;

/// The load one contact puts on its `j` particle this step: the force (on `i` it is the
/// negative) and the shear force, whose torque is -R fs on either particle. The lane types
/// write it ([`Lanes::store_loads`]); `#[repr(C)]` fixes the layout their stores assume.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
#[repr(C)]
pub struct LinkLoad {
    pub f: DVec2,
    pub fs: f64,
}

/// N booleans, one per lane.
pub(crate) trait LaneMask: Copy {
    fn and(self, other: Self) -> Self;
    fn or(self, other: Self) -> Self;
    /// `self & !other`: true where self is and other is not.
    fn and_not(self, other: Self) -> Self;
    /// Bit l set where lane l is true.
    fn bits(self) -> u32;
}

/// N f64 values. Every comparison is IEEE's: false when either side is NaN, except the
/// `not_*` ones, which are true then.
pub(crate) trait Lanes:
    Copy
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
{
    const N: usize;
    type Mask: LaneMask;
    /// The N lanes' indices into a particle array.
    type Idx: Copy;

    fn splat(x: f64) -> Self;
    /// Lane l is `f(l)`; `f` is called once per lane, lane 0 first.
    fn from_fn(f: impl FnMut(usize) -> f64) -> Self;
    /// Two or three lane values from one call per lane (for values computed together).
    fn from_fn2(f: impl FnMut(usize) -> (f64, f64)) -> (Self, Self);
    fn from_fn3(f: impl FnMut(usize) -> (f64, f64, f64)) -> (Self, Self, Self);
    fn mask_from_fn(f: impl FnMut(usize) -> bool) -> Self::Mask;
    fn idx_from_fn(f: impl FnMut(usize) -> usize) -> Self::Idx;
    /// `v[idx[l]]` in lane l.
    fn gather(v: &[f64], idx: Self::Idx) -> Self;
    /// x and y of `v[idx[l]]` in lane l.
    fn gather_xy(v: &[DVec2], idx: Self::Idx) -> (Self, Self);
    /// The first N values of `v`, and the inverse.
    fn load(v: &[f64]) -> Self;
    fn store(self, v: &mut [f64]);
    /// x and y of the first N vectors of `v`, and the inverse.
    fn load_xy(v: &[DVec2]) -> (Self, Self);
    fn store_xy(x: Self, y: Self, v: &mut [DVec2]);
    /// The first N loads of `out`: `f = (fx, fy)` and `fs`, lane l into `out[l]`.
    fn store_loads(fx: Self, fy: Self, fs: Self, out: &mut [LinkLoad]);
    /// Calls `f(l, lane l)` for every lane, lane 0 first.
    fn for_each(self, f: impl FnMut(usize, f64));

    fn sqrt(self) -> Self;
    fn abs(self) -> Self;
    /// `self` with the sign of `sign`.
    fn copysign(self, sign: Self) -> Self;
    /// `if self < other { self } else { other }`, per lane (x86's MINPD rule).
    fn min(self, other: Self) -> Self;
    /// `if self > other { self } else { other }`, per lane (x86's MAXPD rule).
    fn max(self, other: Self) -> Self;
    fn lt(self, other: Self) -> Self::Mask;
    fn gt(self, other: Self) -> Self::Mask;
    fn ge(self, other: Self) -> Self::Mask;
    fn eq(self, other: Self) -> Self::Mask;
    /// `!(self >= other)`: true where NaN.
    fn not_ge(self, other: Self) -> Self::Mask;
    /// `!(self <= other)`: true where NaN.
    fn not_le(self, other: Self) -> Self::Mask;
    /// `a` where the mask is true, else `b`.
    fn select(mask: Self::Mask, a: Self, b: Self) -> Self;
    /// `self` where the mask is true, else +0.
    fn keep(self, mask: Self::Mask) -> Self;
    /// 2^k for lanes that hold integers k with |k| <= 1022: exact, the exponent field set
    /// directly (for [`exp`]).
    fn exp2i(self) -> Self;
    /// `self * a + b` rounded once (fused multiply-add): the same bits on every lane type.
    fn mul_add(self, a: Self, b: Self) -> Self;
}

impl LaneMask for bool {
    #[inline(always)]
    fn and(self, other: Self) -> Self {
        self & other
    }
    #[inline(always)]
    fn or(self, other: Self) -> Self {
        self | other
    }
    #[inline(always)]
    fn and_not(self, other: Self) -> Self {
        self & !other
    }
    #[inline(always)]
    fn bits(self) -> u32 {
        u32::from(self)
    }
}

impl Lanes for f64 {
    const N: usize = 1;
    type Mask = bool;
    type Idx = usize;

    #[inline(always)]
    fn splat(x: f64) -> Self {
        x
    }
    #[inline(always)]
    fn from_fn(mut f: impl FnMut(usize) -> f64) -> Self {
        f(0)
    }
    #[inline(always)]
    fn from_fn2(mut f: impl FnMut(usize) -> (f64, f64)) -> (Self, Self) {
        f(0)
    }
    #[inline(always)]
    fn from_fn3(mut f: impl FnMut(usize) -> (f64, f64, f64)) -> (Self, Self, Self) {
        f(0)
    }
    #[inline(always)]
    fn mask_from_fn(mut f: impl FnMut(usize) -> bool) -> bool {
        f(0)
    }
    #[inline(always)]
    fn idx_from_fn(mut f: impl FnMut(usize) -> usize) -> usize {
        f(0)
    }
    #[inline(always)]
    fn gather(v: &[f64], idx: usize) -> Self {
        v[idx]
    }
    #[inline(always)]
    fn gather_xy(v: &[DVec2], idx: usize) -> (Self, Self) {
        (v[idx].x, v[idx].y)
    }
    #[inline(always)]
    fn load(v: &[f64]) -> Self {
        v[0]
    }
    #[inline(always)]
    fn store(self, v: &mut [f64]) {
        v[0] = self;
    }
    #[inline(always)]
    fn load_xy(v: &[DVec2]) -> (Self, Self) {
        (v[0].x, v[0].y)
    }
    #[inline(always)]
    fn store_xy(x: Self, y: Self, v: &mut [DVec2]) {
        v[0] = DVec2::new(x, y);
    }
    #[inline(always)]
    fn store_loads(fx: Self, fy: Self, fs: Self, out: &mut [LinkLoad]) {
        out[0] = LinkLoad {
            f: DVec2::new(fx, fy),
            fs,
        };
    }
    #[inline(always)]
    fn for_each(self, mut f: impl FnMut(usize, f64)) {
        f(0, self);
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        f64::sqrt(self)
    }
    #[inline(always)]
    fn abs(self) -> Self {
        f64::abs(self)
    }
    #[inline(always)]
    fn copysign(self, sign: Self) -> Self {
        f64::copysign(self, sign)
    }
    // Not `f64::min`/`max`: their NaN rule differs from the vector instructions'.
    #[inline(always)]
    fn min(self, other: Self) -> Self {
        if self < other { self } else { other }
    }
    #[inline(always)]
    fn max(self, other: Self) -> Self {
        if self > other { self } else { other }
    }
    #[inline(always)]
    fn lt(self, other: Self) -> bool {
        self < other
    }
    #[inline(always)]
    fn gt(self, other: Self) -> bool {
        self > other
    }
    #[inline(always)]
    fn ge(self, other: Self) -> bool {
        self >= other
    }
    #[inline(always)]
    fn eq(self, other: Self) -> bool {
        self == other
    }
    // Written as `partial_cmp` (clippy's rule for negated comparisons): None is NaN.
    #[inline(always)]
    fn not_ge(self, other: Self) -> bool {
        matches!(
            self.partial_cmp(&other),
            Some(std::cmp::Ordering::Less) | None
        )
    }
    #[inline(always)]
    fn not_le(self, other: Self) -> bool {
        matches!(
            self.partial_cmp(&other),
            Some(std::cmp::Ordering::Greater) | None
        )
    }
    #[inline(always)]
    fn select(mask: bool, a: Self, b: Self) -> Self {
        if mask { a } else { b }
    }
    #[inline(always)]
    fn keep(self, mask: bool) -> Self {
        if mask { self } else { 0.0 }
    }
    #[inline(always)]
    fn exp2i(self) -> Self {
        // Wrapping: a lane outside `exp`'s range (k infinite or NaN) makes garbage here,
        // which `exp` replaces.
        f64::from_bits(((self as i64).wrapping_add(1023) as u64) << 52)
    }
    #[inline(always)]
    fn mul_add(self, a: Self, b: Self) -> Self {
        f64::mul_add(self, a, b)
    }
}

/// The largest of `tail` and the lanes of `v`, by the scalar running maximum's rule (a NaN
/// never replaces the maximum).
#[inline(always)]
pub(crate) fn most<L: Lanes>(v: L, tail: f64) -> f64 {
    let mut m = tail;
    v.for_each(
        #[inline(always)]
        |_, x| {
            if x > m {
                m = x;
            }
        },
    );
    m
}

/// Where [`exp`] computes e^x itself: |x| <= 700, so that 2^k stays a normal number.
const EXP_RANGE: f64 = 700.0;

/// 1/n! for n = 0..=13, the Taylor coefficients of [`exp`]'s polynomial.
const INV_FACTORIAL: [f64; 14] = [
    1.0,
    1.0,
    1.0 / 2.0,
    1.0 / 6.0,
    1.0 / 24.0,
    1.0 / 120.0,
    1.0 / 720.0,
    1.0 / 5040.0,
    1.0 / 40320.0,
    1.0 / 362880.0,
    1.0 / 3628800.0,
    1.0 / 39916800.0,
    1.0 / 479001600.0,
    1.0 / 6227020800.0,
];

/// e^x on N lanes, with the same bits on every lane type (and so on every machine: it does
/// not call the C library, whose `exp` differs between its versions and between CPUs with and
/// without FMA).
///
/// Why the project has its own: under an evaporation gradient every particle needed three
/// exponentials a step until engine 0.6.0, and still needs them at each anchor time
/// (`step::gradient`; docs/PERFORMANCE.md); the C library's take one value at a time.
///
/// Cody and Waite's reduction: x = k ln 2 + r with k = round(x / ln 2) and |r| <= ln 2 / 2,
/// ln 2 split in a high part of 32 significant bits (fdlibm's `ln2HI`, so k ln2_hi is exact
/// for |k| < 2^21) and the rest; then e^r by its Taylor polynomial of degree 13 in Horner's
/// form, every step a fused multiply-add (`Lanes::mul_add`: half the operations of a
/// multiplication and an addition, and one rounding; engine 0.5.0) (the first term left out is r^14 / 14! < 4.3e-18 at |r| = 0.347, below a twentieth
/// of a unit in the last place), and e^x = 2^k e^r. Within 1 unit in the last place of the C
/// library's value on the drying's arguments (-10 to 1), within 2 over the whole range
/// (`exp_is_within_one_unit_in_the_last_place_on_the_dryings_arguments`). Outside |x| <= 700, and for NaN, a lane takes the C library's value.
#[inline(always)]
pub(crate) fn exp<L: Lanes>(x: L) -> L {
    // 1.5 * 2^52: adding it rounds a value below 2^51 to an integer, ties to even.
    const SHIFT: f64 = 6_755_399_441_055_744.0;
    // fdlibm's ln2_hi (the low 21 bits of its significand zero) and ln2_lo.
    const LN2_HI: f64 = f64::from_bits(0x3fe6_2e42_fee0_0000);
    const LN2_LO: f64 = f64::from_bits(0x3dea_39ef_3579_3c76);
    let k = x.mul_add(L::splat(std::f64::consts::LOG2_E), L::splat(SHIFT)) - L::splat(SHIFT);
    let r = (-k).mul_add(L::splat(LN2_LO), (-k).mul_add(L::splat(LN2_HI), x));
    let y = taylor(r) * k.exp2i();
    let outside = x.abs().not_le(L::splat(EXP_RANGE)).bits();
    if outside != 0 {
        return exp_outside_range(x, y, outside);
    }
    y
}

/// e^x without the reduction, where it is not needed: for |x| <= 0.34 (below ln 2 / 2, so
/// that `exp`'s k rounds to 0 and its r is x itself) this is `exp`'s Taylor polynomial of x,
/// times 2^0: the same bits as [`exp`], in a third fewer operations. Lanes beyond take `exp`.
#[inline(always)]
pub(crate) fn exp_small<L: Lanes>(x: L) -> L {
    let outside = x.abs().not_le(L::splat(0.34)).bits();
    if outside != 0 {
        return exp(x);
    }
    taylor(x)
}

/// e^r for |r| <= ln 2 / 2: the Taylor polynomial of degree 13 in Horner's form.
#[inline(always)]
fn taylor<L: Lanes>(r: L) -> L {
    let mut p = L::splat(INV_FACTORIAL[13]);
    for &c in INV_FACTORIAL[..13].iter().rev() {
        p = p.mul_add(r, L::splat(c));
    }
    p
}

/// The lanes of `outside` (bits) from the C library's `exp` of `x`, the rest from `y`.
#[cold]
#[inline(never)]
fn exp_outside_range<L: Lanes>(x: L, y: L, outside: u32) -> L {
    let (mut xs, mut ys) = ([0.0; 8], [0.0; 8]);
    x.for_each(|l, v| xs[l] = v);
    y.for_each(|l, v| ys[l] = v);
    L::from_fn(|l| {
        if outside & (1 << l) != 0 {
            xs[l].exp()
        } else {
            ys[l]
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    /// Distance in units in the last place between two finite doubles of one sign.
    fn ulps(a: f64, b: f64) -> u64 {
        a.to_bits().abs_diff(b.to_bits())
    }

    #[test]
    fn exp_is_within_one_unit_in_the_last_place_on_the_dryings_arguments() {
        // The C library's exp is within 0.51 ulp of e^x (glibc's claim). On the drying's
        // arguments (-10..1: the laws' -c w / 2 and Eq. 8's exponent) this one is within 1 ulp
        // of it; over the whole range within 2 (measured; the largest differences are
        // printed). Estrin's scheme, tried for its shorter chain, was 2 ulp off on the
        // drying's arguments and no faster.
        let mut rng = Rng::new(3);
        let mut worst = [0, 0];
        for k in 0..300_000 {
            // The drying's arguments, then the whole range, then near its edges.
            let (x, most) = match k % 3 {
                0 => (-10.0 + 11.0 * rng.uniform(), 1),
                1 => ((rng.uniform() - 0.5) * 2.0 * EXP_RANGE, 2),
                _ => (
                    (EXP_RANGE - rng.uniform()) * if k % 2 == 0 { 1.0 } else { -1.0 },
                    2,
                ),
            };
            let d = ulps(exp::<f64>(x), x.exp());
            assert!(
                d <= most,
                "exp({x:e}): {:e} against {:e}",
                exp::<f64>(x),
                x.exp()
            );
            let w = &mut worst[usize::from(most == 2)];
            *w = (*w).max(d);
        }
        // Exact where it must be, and the C library's value outside the range.
        assert_eq!(exp::<f64>(0.0), 1.0);
        assert_eq!(exp::<f64>(-0.0), 1.0);
        for x in [
            -745.0,
            -701.0,
            701.0,
            709.0,
            710.0,
            f64::INFINITY,
            f64::NEG_INFINITY,
        ] {
            assert_eq!(exp::<f64>(x).to_bits(), x.exp().to_bits(), "exp({x})");
        }
        assert!(exp::<f64>(f64::NAN).is_nan());
        eprintln!("largest differences from the C library: {worst:?} ulp (drying, all)");
    }

    #[test]
    fn exp_small_gives_the_bits_of_exp() {
        let mut rng = Rng::new(4);
        for k in 0..100_000 {
            // Inside its range, at its edges, and beyond (where it takes `exp`).
            let x = match k % 3 {
                0 => (rng.uniform() - 0.5) * 0.68,
                1 => 0.34 * if k % 2 == 0 { 1.0 } else { -1.0 },
                _ => (rng.uniform() - 0.5) * 4.0,
            };
            assert_eq!(
                exp_small::<f64>(x).to_bits(),
                exp::<f64>(x).to_bits(),
                "x = {x:e}"
            );
        }
    }

    #[test]
    fn exp2i_is_the_power_of_two() {
        for k in -1022..=1022 {
            assert_eq!((k as f64).exp2i(), 2f64.powi(k), "2^{k}");
        }
    }
}
