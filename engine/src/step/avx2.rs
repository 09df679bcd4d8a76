//! The contact kernel four contacts at a time, with AVX2.
//!
//! It does what the scalar `contact_kernel` does, operation for operation and in the same
//! order, on four lanes: IEEE addition, multiplication, division and square root are
//! correctly rounded whatever the vector width, nothing is fused (no FMA), and the branches
//! of the bond law become masks whose selected values are computed exactly as the scalar
//! branch computes them. So the bits are the same as the scalar kernel's (tested below and by
//! the reference cases), and the scalar kernel stays as the fallback for CPUs without AVX2
//! and for the last `len % 4` contacts.
//!
//! Why: most of the scalar kernel's work is the same arithmetic for every contact; four
//! lanes share the arithmetic, and the bond law's rare
//! events (a break, an overlap) leave the vector path through a mask test.
//!
//! `unsafe` is used for two things only: calling the `#[target_feature]` functions, after
//! checking at run time that the CPU has AVX2, and unaligned vector loads and stores of
//! `f64` arrays whose length is checked (or fixed by a type) just before.
#![allow(unsafe_code)]

use std::arch::x86_64::*;

use glam::DVec2;

use super::{Interface, Kinematics, LinkLoad, MotionContext, count_break, first_overlap};
use crate::world::{BONDED, BROKEN, Contact, JUST_BROKE_SHEAR, JUST_BROKE_TENSION, STATE_MASK};

/// True when this CPU can run the four-lane kernels.
fn cpu_has_avx2() -> bool {
    std::arch::is_x86_feature_detected!("avx2")
}

/// Whether the step takes the four-lane kernels: where the CPU has AVX2, unless the
/// environment sets `MUDCRACK_SCALAR=1`. Both give the same bits, so CI runs the engine's
/// tests once more on the scalar code with it, which a machine with AVX2 would never run.
pub(super) fn available() -> bool {
    static SCALAR_FORCED: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    let forced = *SCALAR_FORCED
        .get_or_init(|| std::env::var_os("MUDCRACK_SCALAR").is_some_and(|v| v == "1"));
    !forced && cpu_has_avx2()
}

/// The contact kernel on `contacts` (same contract as the scalar `contact_kernel`).
///
/// # Panics
/// If the CPU lacks AVX2 (check [`available`] first).
pub(super) fn contact_kernel<S>(
    kin: &Kinematics,
    contacts: &mut [Contact],
    force: &mut [LinkLoad],
    dt: f64,
    mats: Interface,
    strength: &S,
) -> (u32, Option<usize>)
where
    S: Fn(&Contact) -> (f64, f64),
{
    assert!(cpu_has_avx2(), "the four-lane kernel needs AVX2");
    // SAFETY: the CPU has AVX2 (checked above), the one requirement of `kernel`.
    unsafe { kernel(kin, contacts, force, dt, mats, strength) }
}

// The three macros below spell out their four lanes instead of calling a closure: a closure
// inside a `#[target_feature]` function is compiled as a separate function and called per
// lane.

/// Four values of an expression in the lane index `l`, lane 0 first.
macro_rules! each {
    ($l:ident => $e:expr) => {
        [
            {
                let $l = 0usize;
                $e
            },
            {
                let $l = 1usize;
                $e
            },
            {
                let $l = 2usize;
                $e
            },
            {
                let $l = 3usize;
                $e
            },
        ]
    };
}

/// Four f64 lanes from four scalars, lane 0 first.
macro_rules! lanes {
    ($l:ident => $e:expr) => {{
        let [a, b, c, d] = each!($l => $e);
        _mm256_set_pd(d, c, b, a)
    }};
}

/// A lane mask (all ones where true) from four booleans, lane 0 first.
macro_rules! mask {
    ($l:ident => $e:expr) => {{
        let [a, b, c, d] = each!($l => -(($e) as i64));
        _mm256_castsi256_pd(_mm256_set_epi64x(d, c, b, a))
    }};
}

/// x and y of four `DVec2`s: each is one 128-bit load, then two lane inserts and two
/// unpacks turn rows into columns (instead of 16 scalar loads and inserts).
macro_rules! columns {
    ($v:expr, $idx:expr) => {{
        let row = |k: usize| _mm_set_pd($v[$idx[k]].y, $v[$idx[k]].x);
        let (r0, r1, r2, r3) = (row(0), row(1), row(2), row(3));
        let lo = _mm256_insertf128_pd::<1>(_mm256_castpd128_pd256(r0), r2);
        let hi = _mm256_insertf128_pd::<1>(_mm256_castpd128_pd256(r1), r3);
        (_mm256_unpacklo_pd(lo, hi), _mm256_unpackhi_pd(lo, hi))
    }};
}

/// The four lanes of `v` stored in field `$f` of four structs.
macro_rules! scatter {
    ($v:expr, $dst:expr, $f:ident) => {{
        let lo = _mm256_castpd256_pd128($v);
        let hi = _mm256_extractf128_pd::<1>($v);
        $dst[0].$f = _mm_cvtsd_f64(lo);
        $dst[1].$f = _mm_cvtsd_f64(_mm_unpackhi_pd(lo, lo));
        $dst[2].$f = _mm_cvtsd_f64(hi);
        $dst[3].$f = _mm_cvtsd_f64(_mm_unpackhi_pd(hi, hi));
    }};
}

// The loads of four contacts are twelve f64s, [fx fy fs] four times (`LinkLoad` is
// `repr(C)`), written as three 256-bit stores.
const _: () = assert!(std::mem::size_of::<LinkLoad>() == 24);
const _: () = assert!(std::mem::offset_of!(LinkLoad, fs) == 16);
const _: () = assert!(std::mem::offset_of!(DVec2, y) == 8);

#[target_feature(enable = "avx2")]
fn kernel<S>(
    kin: &Kinematics,
    contacts: &mut [Contact],
    force: &mut [LinkLoad],
    dt: f64,
    mats: Interface,
    strength: &S,
) -> (u32, Option<usize>)
where
    S: Fn(&Contact) -> (f64, f64),
{
    let n = kin.pos.len();
    let (pos, vel, omega, radius) = (kin.pos, &kin.vel[..n], &kin.omega[..n], &kin.radius[..n]);
    let len = contacts.len().min(force.len());
    let full = len - len % 4;
    let mut breaks = 0u32;
    let mut overlap = None;

    let zero = _mm256_setzero_pd();
    let sign = _mm256_set1_pd(-0.0);
    let half = _mm256_set1_pd(0.5);
    let two = _mm256_set1_pd(2.0);
    let one = _mm256_set1_pd(1.0);
    let dt4 = _mm256_set1_pd(dt);

    for k in (0..full).step_by(4) {
        let cs: &mut [Contact; 4] = (&mut contacts[k..k + 4]).try_into().expect("4 contacts");
        let ii = each!(l => cs[l].i as usize);
        let jj = each!(l => cs[l].j as usize);
        for l in 0..4 {
            assert!(
                ii[l] < n && jj[l] < n,
                "contact {} names a particle beyond {n}",
                k + l
            );
        }
        let (ri, rj) = (lanes!(l => radius[ii[l]]), lanes!(l => radius[jj[l]]));

        // d_ij = pos[j] - pos[i]; dist2 = dx dx + dy dy; rsum = ri + rj.
        let ((pix, piy), (pjx, pjy)) = (columns!(pos, ii), columns!(pos, jj));
        let (dx, dy) = (_mm256_sub_pd(pjx, pix), _mm256_sub_pd(pjy, piy));
        let rsum = _mm256_add_pd(ri, rj);
        let dist2 = _mm256_add_pd(_mm256_mul_pd(dx, dx), _mm256_mul_pd(dy, dy));
        // The scalar kernel skips a contact that is not bonded and not touching
        // (`state != BONDED && dist2 >= rsum^2`); NGE is true where that test is false,
        // NaN included.
        let bonded_exact = mask!(l => cs[l].state == BONDED);
        let touching = _mm256_cmp_pd::<_CMP_NGE_UQ>(dist2, _mm256_mul_pd(rsum, rsum));
        let active = _mm256_or_pd(bonded_exact, touching);
        if _mm256_movemask_pd(active) == 0 {
            for (c, out) in cs.iter_mut().zip(&mut force[k..k + 4]) {
                c.fnorm = 0.0;
                c.fs = 0.0;
                *out = LinkLoad::default();
            }
            continue;
        }

        let dist = _mm256_sqrt_pd(dist2);
        let inv = _mm256_div_pd(one, _mm256_mul_pd(dist, rsum));
        let nscale = _mm256_mul_pd(rsum, inv);
        let (nx, ny) = (_mm256_mul_pd(dx, nscale), _mm256_mul_pd(dy, nscale));
        // t = (-n.y, n.x)
        let (tx, ty) = (_mm256_xor_pd(ny, sign), nx);
        let gap = _mm256_sub_pd(dist, rsum);
        // rmin = if ri < rj { ri } else { rj }: exactly MINPD's rule.
        let rmin = _mm256_min_pd(ri, rj);
        let deep = _mm256_cmp_pd::<_CMP_LT_OQ>(gap, _mm256_mul_pd(_mm256_xor_pd(half, sign), rmin));
        let deep = _mm256_movemask_pd(_mm256_and_pd(deep, active));
        if deep != 0 {
            first_overlap(&mut overlap, k + deep.trailing_zeros() as usize);
        }

        // vt = (vel[j] - vel[i]) . t - (omega[i] ri + omega[j] rj)
        let ((vix, viy), (vjx, vjy)) = (columns!(vel, ii), columns!(vel, jj));
        let (dvx, dvy) = (_mm256_sub_pd(vjx, vix), _mm256_sub_pd(vjy, viy));
        let spin = _mm256_add_pd(
            _mm256_mul_pd(lanes!(l => omega[ii[l]]), ri),
            _mm256_mul_pd(lanes!(l => omega[jj[l]]), rj),
        );
        let vt = _mm256_sub_pd(
            _mm256_add_pd(_mm256_mul_pd(dvx, tx), _mm256_mul_pd(dvy, ty)),
            spin,
        );

        let props = each!(l => {
            let (ec, tn) = strength(&cs[l]);
            if cs[l].soil_base {
                (ec, mats.d * tn, mats.mu_base)
            } else {
                (ec, tn, mats.mu_soil)
            }
        });
        let ec = lanes!(l => props[l].0);
        let tn = lanes!(l => props[l].1);
        let mu = lanes!(l => props[l].2);
        // kn = 2 rmin ec (dist inv), evaluated left to right as in the scalar kernel.
        let kn = _mm256_mul_pd(
            _mm256_mul_pd(_mm256_mul_pd(two, rmin), ec),
            _mm256_mul_pd(dist, inv),
        );

        // link_force: fs_trial = fs_old - kn (vt dt).
        let fs_old = lanes!(l => cs[l].fs);
        let fs_trial = _mm256_sub_pd(fs_old, _mm256_mul_pd(kn, _mm256_mul_pd(vt, dt4)));
        // Bonded: Fn = kn (gap - gap_ref); a break in tension if Fn > Tn, else in shear if
        // |fs_trial| > Tn.
        let bonded = mask!(l => cs[l].state & STATE_MASK == BONDED);
        let gap_ref = lanes!(l => cs[l].gap_ref);
        let fn_bond = _mm256_mul_pd(kn, _mm256_sub_pd(gap, gap_ref));
        let over_t = _mm256_cmp_pd::<_CMP_GT_OQ>(fn_bond, tn);
        let over_s = _mm256_cmp_pd::<_CMP_GT_OQ>(_mm256_andnot_pd(sign, fs_trial), tn);
        let broke_t = _mm256_and_pd(bonded, over_t);
        let broke_s = _mm256_andnot_pd(over_t, _mm256_and_pd(bonded, over_s));
        let intact = _mm256_andnot_pd(_mm256_or_pd(over_t, over_s), bonded);
        // Coulomb (unbonded, or a bond broken in shear): nothing if gap >= 0, else
        // Fn = kn gap, |Fs| <= -mu Fn: fs_trial.clamp(-limit, limit) as MAXPD then MINPD.
        let apart = _mm256_cmp_pd::<_CMP_GE_OQ>(gap, zero);
        let fn_c = _mm256_mul_pd(kn, gap);
        let limit = _mm256_mul_pd(_mm256_xor_pd(mu, sign), fn_c);
        let fs_c = _mm256_min_pd(limit, _mm256_max_pd(_mm256_xor_pd(limit, sign), fs_trial));
        let (fn_c, fs_c) = (
            _mm256_blendv_pd(fn_c, zero, apart),
            _mm256_blendv_pd(fs_c, zero, apart),
        );
        // Select per lane: intact bond, else Coulomb unless broken in tension (zero).
        let coulomb = _mm256_andnot_pd(_mm256_or_pd(intact, broke_t), active);
        let fnorm = _mm256_blendv_pd(_mm256_and_pd(fn_c, coulomb), fn_bond, intact);
        let fs = _mm256_blendv_pd(_mm256_and_pd(fs_c, coulomb), fs_trial, intact);

        let broke_t = _mm256_movemask_pd(broke_t);
        let broke_s = _mm256_movemask_pd(broke_s);
        if (broke_t | broke_s) != 0 {
            for (l, c) in cs.iter_mut().enumerate() {
                if broke_t & (1 << l) != 0 {
                    c.state = BROKEN | JUST_BROKE_TENSION;
                    count_break(&mut breaks);
                } else if broke_s & (1 << l) != 0 {
                    c.state = BROKEN | JUST_BROKE_SHEAR;
                    count_break(&mut breaks);
                }
            }
        }

        // Load on j: f = -fnorm n + fs t; zero (not -0) where the scalar kernel skips.
        let neg_fn = _mm256_xor_pd(fnorm, sign);
        let fx = _mm256_add_pd(_mm256_mul_pd(neg_fn, nx), _mm256_mul_pd(fs, tx));
        let fy = _mm256_add_pd(_mm256_mul_pd(neg_fn, ny), _mm256_mul_pd(fs, ty));
        let (fx, fy) = (_mm256_and_pd(fx, active), _mm256_and_pd(fy, active));
        scatter!(fnorm, cs, fnorm);
        scatter!(fs, cs, fs);
        // Columns fx, fy, fs to rows [fx0 fy0 fs0 fx1 | fy1 fs1 fx2 fy2 | fs2 fx3 fy3 fs3].
        let xy = _mm256_unpacklo_pd(fx, fy); // [fx0 fy0 | fx2 fy2]
        let sx = _mm256_unpacklo_pd(fs, _mm256_permute_pd::<0b0101>(fx)); // [fs0 fx1 | fs2 fx3]
        let ys = _mm256_unpackhi_pd(fy, fs); // [fy1 fs1 | fy3 fs3]
        let rows = [
            _mm256_permute2f128_pd::<0x20>(xy, sx),
            _mm256_blend_pd::<0b1100>(ys, xy),
            _mm256_permute2f128_pd::<0x31>(sx, ys),
        ];
        let out = force[k..k + 4].as_mut_ptr().cast::<f64>();
        // SAFETY: `out` points at four `LinkLoad`s, 12 contiguous f64 (layout asserted
        // above); the stores are unaligned.
        unsafe {
            for (r, row) in rows.into_iter().enumerate() {
                _mm256_storeu_pd(out.add(4 * r), row);
            }
        }
    }
    let (b, o) = super::contact_kernel(
        kin,
        &mut contacts[full..len],
        &mut force[full..len],
        dt,
        mats,
        strength,
    );
    if let Some(o) = o {
        first_overlap(&mut overlap, full + o);
    }
    (breaks + b, overlap)
}

/// `MotionContext::integrate_chunk` four particles at a time: the force sums stay scalar
/// (their lengths differ from particle to particle), then gravity, damping, the
/// integration and the bound checks run on four lanes, with the scalar code's operations in
/// its order. Same contract and same bits as the scalar version.
///
/// # Panics
/// If the CPU lacks AVX2 (check [`available`] first).
pub(super) fn integrate_chunk(
    ctx: &MotionContext,
    base: usize,
    force: &[LinkLoad],
    pos: &mut [DVec2],
    vel: &mut [DVec2],
    omega: &mut [f64],
    radius: &[f64],
) -> (f64, f64, Option<(u32, f64)>) {
    assert!(cpu_has_avx2(), "the four-lane integration needs AVX2");
    // SAFETY: the CPU has AVX2 (checked above), the one requirement of `integrate`.
    unsafe { integrate(ctx, base, force, pos, vel, omega, radius) }
}

/// Four `DVec2`s (two 256-bit rows) as columns x and y.
macro_rules! to_columns {
    ($rows:expr) => {{
        let (a, b) = $rows; // [x0 y0 x1 y1], [x2 y2 x3 y3]
        let lo = _mm256_permute2f128_pd::<0x20>(a, b); // [x0 y0 x2 y2]
        let hi = _mm256_permute2f128_pd::<0x31>(a, b); // [x1 y1 x3 y3]
        (_mm256_unpacklo_pd(lo, hi), _mm256_unpackhi_pd(lo, hi))
    }};
}

/// Columns x and y back to two rows of `DVec2`s (the inverse of `to_columns`).
macro_rules! to_rows {
    ($x:expr, $y:expr) => {{
        let lo = _mm256_unpacklo_pd($x, $y); // [x0 y0 x2 y2]
        let hi = _mm256_unpackhi_pd($x, $y); // [x1 y1 x3 y3]
        (
            _mm256_permute2f128_pd::<0x20>(lo, hi),
            _mm256_permute2f128_pd::<0x31>(lo, hi),
        )
    }};
}

#[target_feature(enable = "avx2")]
fn integrate(
    ctx: &MotionContext,
    base: usize,
    force: &[LinkLoad],
    pos: &mut [DVec2],
    vel: &mut [DVec2],
    omega: &mut [f64],
    radius: &[f64],
) -> (f64, f64, Option<(u32, f64)>) {
    let len = pos.len();
    let full = len - len % 4;
    let r = base..base + len;
    let (radius, inv_mass, inv_inertia) = (
        &radius[..len],
        &ctx.inv_mass[r.clone()],
        &ctx.inv_inertia[r.clone()],
    );
    let (weight, at_build) = (&ctx.weight[r.clone()], &ctx.pos_at_build[r.clone()]);
    let (i_start, j_start) = (
        &ctx.i_start[base..=base + len],
        &ctx.j_start[base..=base + len],
    );
    let (vel, omega) = (&mut vel[..len], &mut omega[..len]);
    let s = ctx.scale;
    let sign = _mm256_set1_pd(-0.0);
    let zero = _mm256_setzero_pd();
    let dt = _mm256_set1_pd(ctx.dt);
    let alpha = _mm256_set1_pd(ctx.alpha);
    let bound2 = _mm256_set1_pd(ctx.bound2);
    let (s_weight, s_mass, s_inertia) = (
        _mm256_set1_pd(s.weight),
        _mm256_set1_pd(s.inv_mass),
        _mm256_set1_pd(s.inv_inertia),
    );
    let (mut max_v2, mut max_disp2) = (zero, zero);
    let mut fault: Option<(u32, f64)> = None;
    for k in (0..full).step_by(4) {
        let sums = each!(l => super::load_sum(force, i_start, j_start, ctx.j_list, k + l));
        // f + (0, -weight * scale): the x component gets + 0.0 too (it turns -0 into +0).
        let mut fx = _mm256_add_pd(lanes!(l => sums[l].0.x), zero);
        let w = lanes!(l => weight[k + l]);
        let mut fy = _mm256_add_pd(
            lanes!(l => sums[l].0.y),
            _mm256_mul_pd(_mm256_xor_pd(w, sign), s_weight),
        );
        let rad = lanes!(l => radius[k + l]);
        let mut torque = _mm256_mul_pd(_mm256_xor_pd(rad, sign), lanes!(l => sums[l].1));
        if ctx.has_walls {
            fx = _mm256_add_pd(fx, lanes!(l => ctx.ext_force[base + k + l].x));
            fy = _mm256_add_pd(fy, lanes!(l => ctx.ext_force[base + k + l].y));
            torque = _mm256_add_pd(torque, lanes!(l => ctx.ext_torque[base + k + l]));
        }
        let (vx, vy) = to_columns!(load_rows(&vel[k..k + 4]));
        let om = load(&omega[k..k + 4]);
        let (fdx, fdy, td) = (
            damp(fx, vx, alpha),
            damp(fy, vy, alpha),
            damp(torque, om, alpha),
        );
        // vn = v + fd (inv_mass scale dt)
        let gain = _mm256_mul_pd(_mm256_mul_pd(lanes!(l => inv_mass[k + l]), s_mass), dt);
        let vnx = _mm256_add_pd(vx, _mm256_mul_pd(fdx, gain));
        let vny = _mm256_add_pd(vy, _mm256_mul_pd(fdy, gain));
        let (px, py) = to_columns!(load_rows(&pos[k..k + 4]));
        let px = _mm256_add_pd(px, _mm256_mul_pd(vnx, dt));
        let py = _mm256_add_pd(py, _mm256_mul_pd(vny, dt));
        let spin_gain = _mm256_mul_pd(
            _mm256_mul_pd(lanes!(l => inv_inertia[k + l]), s_inertia),
            dt,
        );
        let om = _mm256_add_pd(om, _mm256_mul_pd(td, spin_gain));

        store_rows(&mut vel[k..k + 4], to_rows!(vnx, vny));
        store_rows(&mut pos[k..k + 4], to_rows!(px, py));
        store(&mut omega[k..k + 4], om);

        let v2 = _mm256_add_pd(_mm256_mul_pd(vnx, vnx), _mm256_mul_pd(vny, vny));
        // Beyond the bound, NaN included (NLE is true for unordered).
        let beyond = _mm256_movemask_pd(_mm256_cmp_pd::<_CMP_NLE_UQ>(v2, bound2));
        if beyond != 0 {
            let v2 = to_array(v2);
            for (l, &v2) in v2.iter().enumerate() {
                if beyond & (1 << l) != 0 {
                    super::first_fault(&mut fault, (base + k + l) as u32, v2);
                }
            }
        }
        // MAXPD(a, b) is `if a > b { a } else { b }`: the scalar running maximum's rule,
        // per lane; the lanes are reduced below (a maximum does not depend on the order).
        max_v2 = _mm256_max_pd(v2, max_v2);
        let ax = lanes!(l => at_build[k + l].x);
        let ay = lanes!(l => at_build[k + l].y);
        let (ddx, ddy) = (_mm256_sub_pd(px, ax), _mm256_sub_pd(py, ay));
        let disp2 = _mm256_add_pd(_mm256_mul_pd(ddx, ddx), _mm256_mul_pd(ddy, ddy));
        max_disp2 = _mm256_max_pd(disp2, max_disp2);
    }
    let (tail_disp2, tail_v2, tail_fault) = ctx.integrate_chunk(
        base + full,
        force,
        &mut pos[full..],
        &mut vel[full..],
        &mut omega[full..],
        &radius[full..],
    );
    (
        most(max_disp2, tail_disp2),
        most(max_v2, tail_v2),
        fault.or(tail_fault),
    )
}

/// PFC's local damping (`super::damp`) on four lanes: f where v == 0, else
/// f - (alpha |f|) carried to the sign of v.
#[target_feature(enable = "avx2")]
fn damp(f: __m256d, v: __m256d, alpha: __m256d) -> __m256d {
    let sign = _mm256_set1_pd(-0.0);
    let a = _mm256_mul_pd(alpha, _mm256_andnot_pd(sign, f));
    let a = _mm256_or_pd(_mm256_andnot_pd(sign, a), _mm256_and_pd(sign, v));
    let is_zero = _mm256_cmp_pd::<_CMP_EQ_OQ>(v, _mm256_setzero_pd());
    _mm256_blendv_pd(_mm256_sub_pd(f, a), f, is_zero)
}

/// The largest of `tail` and the four lanes of `v`, by the scalar running maximum's rule.
#[target_feature(enable = "avx2")]
fn most(v: __m256d, tail: f64) -> f64 {
    to_array(v)
        .into_iter()
        .fold(tail, |m, x| if x > m { x } else { m })
}

/// The four lanes of `v`, lane 0 first.
#[target_feature(enable = "avx2")]
fn to_array(v: __m256d) -> [f64; 4] {
    let mut a = [0.0; 4];
    store(&mut a, v);
    a
}

/// Four f64 from the front of `s` (at least four long).
#[target_feature(enable = "avx2")]
fn load(s: &[f64]) -> __m256d {
    let s: &[f64; 4] = s[..4].try_into().expect("four values");
    // SAFETY: an unaligned load of four f64 from a [f64; 4].
    unsafe { _mm256_loadu_pd(s.as_ptr()) }
}

/// `v` into the first four f64 of `s`.
#[target_feature(enable = "avx2")]
fn store(s: &mut [f64], v: __m256d) {
    let s: &mut [f64; 4] = (&mut s[..4]).try_into().expect("four values");
    // SAFETY: an unaligned store of four f64 into a [f64; 4].
    unsafe { _mm256_storeu_pd(s.as_mut_ptr(), v) }
}

/// The first four `DVec2`s of `s` as two rows [x0 y0 x1 y1], [x2 y2 x3 y3].
#[target_feature(enable = "avx2")]
fn load_rows(s: &[DVec2]) -> (__m256d, __m256d) {
    let s: &[DVec2; 4] = s[..4].try_into().expect("four vectors");
    let p = s.as_ptr().cast::<f64>();
    // SAFETY: four `DVec2`s are eight contiguous f64 (`repr(C)`, asserted above); the
    // loads are unaligned.
    unsafe { (_mm256_loadu_pd(p), _mm256_loadu_pd(p.add(4))) }
}

/// Two rows into the first four `DVec2`s of `s` (the inverse of `load_rows`).
#[target_feature(enable = "avx2")]
fn store_rows(s: &mut [DVec2], (a, b): (__m256d, __m256d)) {
    let s: &mut [DVec2; 4] = (&mut s[..4]).try_into().expect("four vectors");
    let p = s.as_mut_ptr().cast::<f64>();
    // SAFETY: as in `load_rows`.
    unsafe {
        _mm256_storeu_pd(p, a);
        _mm256_storeu_pd(p.add(4), b);
    }
}

#[cfg(test)]
mod tests {
    //! The four-lane code against the scalar code, bit for bit, on contacts and particles
    //! drawn to visit every branch: bonds intact and breaking in tension and in shear,
    //! touching and separated unbonded contacts, soil-base contacts, deep overlaps, zero and
    //! non-zero velocities and spins, speeds beyond the bound, and lengths that are not a
    //! multiple of four.
    use super::*;
    use crate::rng::Rng;
    use crate::step::MassScale;
    use crate::world::{NEVER, Particles};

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
    fn four_lane_kernel_gives_the_scalar_bits() {
        if !cpu_has_avx2() {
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
            let strength = |c: &Contact| (ec * (1.0 + 1e-3 * c.i as f64), tn);
            let (mut a, mut b) = (cs.clone(), cs.clone());
            let (mut fa, mut fb) = (
                vec![LinkLoad::default(); a.len()],
                vec![LinkLoad::default(); b.len()],
            );
            let ra = super::super::contact_kernel(&kin, &mut a, &mut fa, 1e-5, mats, &strength);
            let rb = contact_kernel(&kin, &mut b, &mut fb, 1e-5, mats, &strength);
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
            seen.0 += ra.0;
            seen.1 += usize::from(ra.1.is_some());
        }
        // The draw must have visited the rare branches, or the comparison proves little.
        assert!(
            seen.0 > 20 && seen.1 > 3,
            "breaks and overlaps seen: {seen:?}"
        );
    }

    #[test]
    fn four_lane_integration_gives_the_scalar_bits() {
        if !cpu_has_avx2() {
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
            super::super::contact_kernel(&kin, &mut cs, &mut loads, 1e-5, mats, &|_| (4e6, 1.0));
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
                .map(|_| DVec2::new(rng.uniform() - 0.5, rng.uniform() - 0.5))
                .collect();
            let ext_torque: Vec<f64> = (0..n).map(|_| rng.uniform() - 0.5).collect();
            let at_build: Vec<DVec2> = parts.pos.iter().map(|p| *p * 0.999).collect();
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
                next_radius_factor: None,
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
            let ra = ctx.integrate_chunk(
                base,
                &loads,
                &mut pa[base..],
                &mut va[base..],
                &mut oa[base..],
                &parts.radius[base..],
            );
            let rb = integrate_chunk(
                &ctx,
                base,
                &loads,
                &mut pb[base..],
                &mut vb[base..],
                &mut ob[base..],
                &parts.radius[base..],
            );
            assert!(
                same_bits(ra.0, rb.0) && same_bits(ra.1, rb.1),
                "maxima, round {round}"
            );
            assert_eq!(
                ra.2.map(|f| f.0),
                rb.2.map(|f| f.0),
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
