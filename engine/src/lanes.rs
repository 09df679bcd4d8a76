//! A lane type: N f64 values that the step's kernels work on at once, with the operations
//! the contact law and the integration need and nothing more. `f64` is the one-lane type;
//! `avx2` has the four-lane ones.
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
