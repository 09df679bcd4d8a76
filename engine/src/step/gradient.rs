//! Drying under an evaporation gradient, inside the step's kernels.
//!
//! Each free particle k loses water at its own rate: w_k(t) = w0 - rate_k t (`drying::state`
//! draws the rates). Its radius (Eq. 8), its masses (Eq. 11) and the laws of its bonds (Eqs.
//! 15-16, at the mean w of the two particles) follow its w, so they change every step for
//! every particle. Until engine 0.4.0 a pass of their own set w, radius and masses before
//! each step, and every contact evaluated two exponentials at its bond's w: a gradient case
//! cost 2.2-2.8x a uniform one (docs/PERFORMANCE.md). Now:
//!
//! - **The next step's values are written by the integration**, as uniform drying writes its
//!   radii (`StepParams::next_radius_factor`): once the integration has used a particle's
//!   radius, it writes the radius and the law factors (below) of the next step's time, while
//!   the particle is in that core's cache. So no pass of its own, and time-skewed blocks
//!   (`skewed`) run under a gradient as under uniform drying.
//! - **The masses are computed where they are used**, in the integration, from the step's w
//!   and radius (one division a particle since 0.6.0, two before), instead of being stored
//!   and read back. The
//!   particles' stored masses stay those of the start; the time step and the kinetic energy
//!   of the series compute each particle's own the same way.
//! - **One exponential per particle and law, not per bond.** A law offset + scale e^(-c w)
//!   at a bond's w = (w_i + w_j) / 2 has e^(-c w) = e^(-c w_i / 2) e^(-c w_j / 2): each
//!   particle carries h = e^(-c w / 2) of both laws (`Stepper::law_factor`), and a bond
//!   multiplies its two particles' factors (a soil-base bond, whose w is its soil
//!   particle's, squares that one's). Equal in real arithmetic; in floating point the two
//!   forms differ by a few units in the last place, which is why engine 0.4.0's gradient
//!   dryings differ in their bits from 0.3.1's. Uniform drying is untouched: its bits are
//!   0.3.1's.
//! - **The exponentials are the project's own** (`lanes::exp`), on the kernels' lanes.
//! - **The law and radius factors grow from an anchor** (engine 0.6.0). A particle's w falls
//!   linearly in time, so between an anchor time t_a and t each factor changes by a known
//!   amount: h(t) = h(t_a) e^y with y = (c / 2) rate (t - t_a), and R/R0(t) = R/R0(t_a) e^y
//!   with y = -shrink rate (t - t_a). The anchors are the exact exponentials, set for all
//!   particles once per anchor period (`Anchors`: a few hundred steps of the baseline), and
//!   e^y is a polynomial of degree 4, since |y| stays below `ANCHOR_SPAN`. The three
//!   exponentials a particle took every step were most of the gradient's extra cost
//!   (docs/PERFORMANCE.md). The anchor times are a grid fixed by the scene, so each value is
//!   still a function of the particle's rate and the time alone.
//! - **Fused multiply-adds** (`Lanes::mul_add`, one rounding on every lane type) in the
//!   exponentials, the particles' w, their density and the bond laws: the gradient's bits
//!   changed again in engine 0.5.0, and it ran about 1.1x as fast (docs/PERFORMANCE.md).
//!   The uniform drying's code has none: its bits are those of 0.4.0.
//!
//! Every value is computed by the functions below, on any lane type, from the particle's
//! rate and the step's time alone: the integration's next-step values, the stepper's fill
//! at the start (`Stepper::fill_gradient`) and the micro-crack log's radii and water
//! contents of a past step are the same bits.

use glam::DVec2;

use super::kernels::BondLaws;
use crate::lanes::{LaneMask, Lanes, exp, exp_small};
use crate::scene::Scene;
use crate::world::Contact;

/// The constants of a gradient drying's per-particle laws, from its scene.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GradientLaws {
    w0: f64,
    /// alpha / (w0 - wf): Eq. 8 is R / R0 = exp(-shrink (w0 - w)).
    shrink: f64,
    /// Eq. 11 with x = w / 100: rho = (1 + x) / (solid + x / rho_w), solid = 1 / (Gs rho_w).
    solid: f64,
    /// 1 / the mass scaling.
    inv_mass_scaling: f64,
    gravity: f64,
    /// Eq. 16 (Ec in MPa) and Eq. 15 (Tn in N): offset + scale e^(-rate w).
    ec_offset: f64,
    ec_scale: f64,
    ec_half_rate: f64,
    tn_offset: f64,
    tn_scale: f64,
    tn_half_rate: f64,
    /// Time between two anchor times, s: `ANCHOR_SPAN` over the fastest growth of a particle's
    /// law or radius factor.
    anchor_period: f64,
}

/// The fields of `GradientLaws` (`GradientLaws::bits`).
const LAW_FIELDS: usize = 12;

/// The largest exponent y of a factor's growth from its anchor. The polynomial of
/// degree 4 leaves out y^5 / 120 + ... < 8.4e-18 of e^y, under a tenth of a unit in the
/// last place.
const ANCHOR_SPAN: f64 = 1e-3;

/// 1 / rho_w, m^3/kg.
const INV_RHO_WATER: f64 = 1.0 / crate::laws::RHO_WATER;

impl GradientLaws {
    pub fn new(scene: &Scene) -> Self {
        let d = &scene.drying;
        let (ec, tn) = (&scene.laws.ec, &scene.laws.tn);
        GradientLaws {
            w0: d.w_initial_pct,
            shrink: scene.alpha() / (d.w_initial_pct - d.w_final_pct),
            solid: 1.0 / (d.specific_gravity * crate::laws::RHO_WATER),
            inv_mass_scaling: 1.0 / scene.numerics.mass_scaling,
            gravity: scene.numerics.gravity,
            ec_offset: ec.offset,
            ec_scale: ec.scale,
            ec_half_rate: 0.5 * ec.rate,
            tn_offset: tn.offset,
            tn_scale: tn.scale,
            tn_half_rate: 0.5 * tn.rate,
            anchor_period: {
                // The fastest particle loses c (1 + g) %/s with c at most the schedule's rate
                // (`drying::state`: c = rate / (1 + g mean(s)), s in [0, 1]).
                let fastest = d.rate_pct_per_s
                    * scene.numerics.drying_speedup
                    * (1.0 + d.evaporation_gradient);
                let shrink = scene.alpha() / (d.w_initial_pct - d.w_final_pct);
                // Magnitudes: a law's rate is not checked for sign.
                let growth = (0.5 * ec.rate.abs().max(tn.rate.abs())).max(shrink.abs()) * fastest;
                if growth > 0.0 {
                    ANCHOR_SPAN / growth
                } else {
                    f64::INFINITY
                }
            },
        }
    }

    /// Every field's bits (a NaN equals itself here).
    fn bits(&self) -> [u64; LAW_FIELDS] {
        [
            self.w0,
            self.shrink,
            self.solid,
            self.inv_mass_scaling,
            self.gravity,
            self.ec_offset,
            self.ec_scale,
            self.ec_half_rate,
            self.tn_offset,
            self.tn_scale,
            self.tn_half_rate,
            self.anchor_period,
        ]
        .map(f64::to_bits)
    }

    /// The anchor period that holds `time`, and its start (the anchor time), s.
    fn anchor_of(&self, time: f64) -> (i64, f64) {
        if self.anchor_period.is_finite() {
            let index = (time / self.anchor_period).floor() as i64;
            (index, index as f64 * self.anchor_period)
        } else {
            (0, 0.0)
        }
    }

    /// Water content (%) of particles losing `rate` %/s, at `time`.
    #[inline(always)]
    pub(crate) fn w<L: Lanes>(&self, rate: L, time: f64) -> L {
        (-rate).mul_add(L::splat(time), L::splat(self.w0))
    }

    /// Eq. 8: R / R0 at water content `w`.
    #[inline(always)]
    pub(crate) fn radius_factor<L: Lanes>(&self, w: L) -> L {
        // Its exponent is small (alpha times the share of the drying done: 0.13 at most for
        // the baseline), so no range reduction; the same bits as `exp` (`lanes::exp_small`).
        exp_small(L::splat(-self.shrink) * (L::splat(self.w0) - w))
    }

    /// R / R0 at `time` of a particle losing `rate` %/s: its anchor's, grown (the same bits
    /// as the step's, `set_at`).
    fn radius_factor_at(&self, rate: f64, time: f64) -> f64 {
        let t_a = self.anchor_of(time).1;
        let anchor = self.radius_factor::<f64>(self.w(rate, t_a));
        anchor * grow(rate * (-self.shrink * (time - t_a)))
    }

    /// The law factors (h of Ec's law, h of Tn's) at water content `w`: e^(-c w / 2).
    #[inline(always)]
    fn law_factors<L: Lanes>(&self, w: L) -> (L, L) {
        (
            exp(L::splat(-self.ec_half_rate) * w),
            exp(L::splat(-self.tn_half_rate) * w),
        )
    }

    /// Inverse inertial mass, inverse moment of inertia and weight of disks of unit
    /// thickness with water content `w` and radius `r` (Eq. 11; m = rho pi r^2, I = m r^2 / 2;
    /// the inertial masses scaled, the weight not), as `Particles::set_masses` has them.
    ///
    /// One division (engine 0.6.0; two before): rho = a / b with a = 1 + x, b = solid + x /
    /// rho_w, so m = p / b with p = a pi r^2. With z = 1 / (p b r^2): m = p^2 r^2 z,
    /// 1 / m = b^2 r^2 z and 1 / (m r^2) = b^2 z.
    #[inline(always)]
    pub(crate) fn masses<L: Lanes>(&self, w: L, r: L) -> (L, L, L) {
        let x = w * L::splat(0.01);
        let a = L::splat(1.0) + x;
        let b = x.mul_add(L::splat(INV_RHO_WATER), L::splat(self.solid));
        let r2 = r * r;
        let p = a * L::splat(std::f64::consts::PI) * r2;
        let z = L::splat(1.0) / (p * b * r2);
        let (bbz, pp) = (b * b * z, p * p);
        let scale = L::splat(self.inv_mass_scaling);
        (
            bbz * r2 * scale,
            L::splat(2.0) * bbz * scale,
            pp * r2 * z * L::splat(self.gravity),
        )
    }

    /// Ec (Pa) and Tn (N) of bonds whose two particles have the law factors `(ae, at)` and
    /// `(be, bt)` (of Ec's law and of Tn's).
    #[inline(always)]
    fn laws_of<L: Lanes>(&self, (ae, at): (L, L), (be, bt): (L, L)) -> (L, L) {
        (
            L::splat(self.ec_scale).mul_add(ae * be, L::splat(self.ec_offset)) * L::splat(1.0e6),
            L::splat(self.tn_scale).mul_add(at * bt, L::splat(self.tn_offset)),
        )
    }

    /// Ec and Tn at the water content of a particle with the law factors `f` (its wall
    /// bond's, and its own for the time step).
    #[inline(always)]
    pub(super) fn particle_laws(&self, f: DVec2) -> (f64, f64) {
        self.laws_of::<f64>((f.x, f.y), (f.x, f.y))
    }

    /// The laws of the bonds between particles with the law factors `factor`, for the
    /// contact kernel.
    pub(super) fn bonds<'a>(&'a self, factor: &'a [DVec2], is_base: &'a [bool]) -> Bonds<'a> {
        Bonds {
            laws: self,
            factor,
            is_base,
        }
    }

    /// Sets the radii and law factors of particles `base..base + radius.len()` at `time`:
    /// R = R0 R/R0(w) and the factors of w, grown from `anchor` (the anchor of `time`), N at
    /// a time and the rest one at a time.
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    pub(super) fn set_particles<L: Lanes>(
        &self,
        time: f64,
        anchor: &Anchor,
        base: usize,
        rates: &[f64],
        r0: &[f64],
        radius: &mut [f64],
        factor: &mut [DVec2],
    ) {
        debug_assert_eq!(
            self.anchor_of(time).0,
            anchor.index,
            "the anchor of {time} s"
        );
        // The same for every particle: the exponents' time factors.
        let since = time - anchor.time;
        let growth = [
            -self.shrink * since,
            self.ec_half_rate * since,
            self.tn_half_rate * since,
        ];
        let len = radius.len().min(factor.len());
        let full = len - len % L::N;
        for k in (0..full).step_by(L::N) {
            self.set_at::<L>(growth, anchor, base, k, rates, r0, radius, factor);
        }
        for k in full..len {
            self.set_at::<f64>(growth, anchor, base, k, rates, r0, radius, factor);
        }
    }

    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    fn set_at<L: Lanes>(
        &self,
        [gr, ge, gt]: [f64; 3],
        anchor: &Anchor,
        base: usize,
        k: usize,
        rates: &[f64],
        r0: &[f64],
        radius: &mut [f64],
        factor: &mut [DVec2],
    ) {
        let q = base + k;
        let rate = L::load(&rates[q..]);
        let s = L::load(&anchor.radius_factor[q..]) * grow(rate * L::splat(gr));
        (L::load(&r0[q..]) * s).store(&mut radius[k..]);
        let (he, ht) = L::load_xy(&anchor.h[q..]);
        let (ec, tn) = (
            he * grow(rate * L::splat(ge)),
            ht * grow(rate * L::splat(gt)),
        );
        L::store_xy(ec, tn, &mut factor[k..]);
    }

    /// Every particle's anchors at anchor time `time`, exact (`lanes::exp`): the law
    /// factors, and R / R0.
    fn anchor_factors(&self, time: f64, rates: &[f64]) -> (Vec<DVec2>, Vec<f64>) {
        rates
            .iter()
            .map(|&rate| {
                let w = self.w::<f64>(rate, time);
                let (e, t) = self.law_factors::<f64>(w);
                (DVec2::new(e, t), self.radius_factor::<f64>(w))
            })
            .unzip()
    }
}

/// e^y for |y| <= `ANCHOR_SPAN`: its Taylor polynomial of degree 4, in Horner's form with
/// fused multiply-adds.
#[inline(always)]
fn grow<L: Lanes>(y: L) -> L {
    let p = L::splat(1.0 / 24.0).mul_add(y, L::splat(1.0 / 6.0));
    let p = p.mul_add(y, L::splat(0.5));
    let p = p.mul_add(y, L::splat(1.0));
    p.mul_add(y, L::splat(1.0))
}

/// Every free particle's law factors and R / R0 at one anchor time.
#[derive(Debug, Clone)]
pub(super) struct Anchor {
    index: i64,
    time: f64,
    h: Vec<DVec2>,
    radius_factor: Vec<f64>,
}

/// The anchors a stepper keeps: those of the anchor times its next steps need (a single
/// step's and the next one's; up to one per step of a block, where the anchor period is
/// shorter than a block), for one gradient's laws and rates.
///
/// Where the period is shorter than a step (a drying hundreds of times faster than the
/// baseline), every step computes a new anchor, one particle at a time: correct, but slower
/// than 0.5.0's every-step exponentials on the kernels' lanes.
#[derive(Debug, Clone, Default)]
pub(super) struct Anchors {
    /// Whose anchors these are: the laws (their bits) and the rates (where they are and how
    /// many). A stepper moved to another drying is told by `Stepper::invalidate`, as for
    /// its law factors; this catches the rest.
    of_gradient: Option<([u64; LAW_FIELDS], usize, usize)>,
    kept: Vec<Anchor>,
}

impl Anchors {
    /// Drops the anchors of the periods before that of `time`.
    pub(super) fn forget_before(&mut self, laws: &GradientLaws, time: f64) {
        let index = laws.anchor_of(time).0;
        self.kept.retain(|a| a.index >= index);
    }

    /// Makes sure the anchor of `g.time` is kept, computing it if not.
    pub(super) fn ensure(&mut self, g: &Gradient) {
        let whose = (g.laws.bits(), g.rates.as_ptr() as usize, g.rates.len());
        if self.of_gradient != Some(whose) {
            *self = Anchors {
                of_gradient: Some(whose),
                kept: Vec::new(),
            };
        }
        let (index, time) = g.laws.anchor_of(g.time);
        if self.kept.iter().any(|a| a.index == index) {
            return;
        }
        let (h, radius_factor) = g.laws.anchor_factors(time, g.rates);
        self.kept.push(Anchor {
            index,
            time,
            h,
            radius_factor,
        });
    }

    /// The anchor of `time` (`ensure` first).
    ///
    /// # Panics
    /// If `ensure` did not make it.
    pub(super) fn of(&self, laws: &GradientLaws, time: f64) -> &Anchor {
        let index = laws.anchor_of(time).0;
        self.kept
            .iter()
            .find(|a| a.index == index)
            .expect("the anchor of a step is ensured before it")
    }
}

/// The bond laws under a gradient, on N contacts at once (the contact kernel) or one
/// (`Bonds::of`): at the mean w of a bond's particles, or its soil particle's for a
/// soil-base bond.
#[derive(Debug, Clone, Copy)]
pub(super) struct Bonds<'a> {
    laws: &'a GradientLaws,
    factor: &'a [DVec2],
    is_base: &'a [bool],
}

impl BondLaws for Bonds<'_> {
    #[inline(always)]
    fn laws<L: Lanes>(&self, cs: &[Contact], ii: L::Idx, jj: L::Idx, soil_base: L::Mask) -> (L, L) {
        let ((ei, ti), (ej, tj)) = (L::gather_xy(self.factor, ii), L::gather_xy(self.factor, jj));
        // A bond multiplies its particles' factors (i's by j's); a soil-base bond its soil
        // particle's by themselves.
        let base_i = if soil_base.bits() == 0 {
            soil_base
        } else {
            soil_base.and(L::mask_from_fn(
                #[inline(always)]
                |l| self.is_base[cs[l].i as usize],
            ))
        };
        let (ae, at) = (L::select(base_i, ej, ei), L::select(base_i, tj, ti));
        let (be, bt) = (L::select(soil_base, ae, ej), L::select(soil_base, at, tj));
        self.laws.laws_of((ae, at), (be, bt))
    }
}

impl Bonds<'_> {
    /// Ec and Tn of contact `c`, as the contact kernel has them.
    #[inline(always)]
    pub(super) fn of(&self, c: &Contact) -> (f64, f64) {
        let (i, j) = (c.i as usize, c.j as usize);
        self.laws::<f64>(std::slice::from_ref(c), i, j, c.soil_base)
    }
}

/// What a step under an evaporation gradient needs beyond the laws: every free particle's
/// loss rate and the step's time.
#[derive(Debug, Clone, Copy)]
pub struct Gradient<'a> {
    pub laws: &'a GradientLaws,
    /// %/s, one per free particle.
    pub rates: &'a [f64],
    /// The step's time, s: the particles' radii and law factors are those of this time.
    pub time: f64,
}

impl Gradient<'_> {
    /// Particle k's water content at the step's time, %.
    pub fn w(&self, k: usize) -> f64 {
        self.laws.w::<f64>(self.rates[k], self.time)
    }

    /// Free particle k's radius at the step's time, as the step used it.
    pub fn radius(&self, r0: f64, k: usize) -> f64 {
        r0 * self.laws.radius_factor_at(self.rates[k], self.time)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::laws::Material;

    /// Distance in units in the last place between two finite doubles of one sign.
    fn ulps(a: f64, b: f64) -> u64 {
        a.to_bits().abs_diff(b.to_bits())
    }

    #[test]
    fn factors_grown_from_their_anchors_are_the_exponentials_to_a_few_units_in_the_last_place() {
        // The baseline at g = 0.3 (anchor period 1.14 ms), and a fast drying (speed-up 20,
        // g = 1, alpha 1: 37 us, about ten steps). Rates from the slowest to the fastest particle's;
        // times over several anchor periods, on both sides of their boundaries.
        for sets in [
            &["drying.evaporation_gradient=0.3"][..],
            &[
                "drying.evaporation_gradient=1",
                "numerics.drying_speedup=20",
                "drying.alpha=1",
            ],
        ] {
            let scene = Scene::default()
                .with_assignments(sets.iter().copied())
                .unwrap();
            let laws = GradientLaws::new(&scene);
            let c = scene.drying.rate_pct_per_s * scene.numerics.drying_speedup;
            let g = scene.drying.evaporation_gradient;
            let rates: Vec<f64> = (0..8)
                .map(|k| c * (1.0 + g * k as f64 / 7.0) / (1.0 + 0.5 * g))
                .collect();
            let r0 = vec![2e-4; rates.len()];
            let period = laws.anchor_period;
            assert!(period > 0.0 && period.is_finite(), "{period}");
            let mut anchors = Anchors::default();
            let mut worst = [0u64; 3];
            for n in 0..400 {
                // Up to 8 anchor periods, ending 1e-9 of a period before or after a boundary.
                let time =
                    (n / 2) as f64 * 0.04 * period + if n % 2 == 0 { 1e-9 } else { -1e-9 } * period;
                let time = time.abs();
                let grad = Gradient {
                    laws: &laws,
                    rates: &rates,
                    time,
                };
                anchors.forget_before(&laws, time);
                anchors.ensure(&grad);
                let (mut radius, mut factor) =
                    (vec![0.0; rates.len()], vec![DVec2::ZERO; rates.len()]);
                laws.set_particles::<f64>(
                    time,
                    anchors.of(&laws, time),
                    0,
                    &rates,
                    &r0,
                    &mut radius,
                    &mut factor,
                );
                for k in 0..rates.len() {
                    let w = laws.w::<f64>(rates[k], time);
                    let (e, t) = laws.law_factors::<f64>(w);
                    let s = laws.radius_factor::<f64>(w);
                    worst[0] = worst[0].max(ulps(radius[k], r0[k] * s));
                    worst[1] = worst[1].max(ulps(factor[k].x, e));
                    worst[2] = worst[2].max(ulps(factor[k].y, t));
                    // The micro-crack log's radius is the step's, to the bit.
                    assert_eq!(grad.radius(r0[k], k).to_bits(), radius[k].to_bits());
                }
            }
            // Each side rounds w, the exponent c w / 2 (its rounding alone is 1-2 units of
            // h, the exponent being 1.5-3.5), the exponential and a product or two: they were
            // at most 8 units apart here (Ec's factor), where a slip of the anchor or of the
            // polynomial would be millions.
            assert!(
                worst.iter().all(|&u| u <= 16),
                "{sets:?}: radius, Ec and Tn factors {worst:?} ulps apart"
            );
        }
    }

    #[test]
    fn the_gradient_laws_are_the_papers_laws() {
        // Each per-particle form against the scalar laws of `laws` (which the paper's Table 2
        // checks): equal within a few units in the last place, as the module says.
        let scene = Scene::default();
        let (g, m) = (GradientLaws::new(&scene), Material::new(&scene));
        let close = |a: f64, b: f64| ((a - b) / b).abs() < 1e-14;
        for w in [26.2, 24.0, 21.3, 16.4, 12.0] {
            assert!(
                close(g.radius_factor::<f64>(w), m.radius_factor(w)),
                "R/R0 at {w}"
            );
            let h = g.law_factors::<f64>(w);
            let (ec, tn) = g.particle_laws(DVec2::new(h.0, h.1));
            assert!(close(ec, m.ec(w)) && close(tn, m.tn(w)), "laws at {w}");
            // A bond between particles at w and w - 2 has the laws of w - 1.
            let h2 = g.law_factors::<f64>(w - 2.0);
            let (ec, tn) = g.laws_of::<f64>(h, h2);
            assert!(
                close(ec, m.ec(w - 1.0)) && close(tn, m.tn(w - 1.0)),
                "bond at {w}"
            );
            // Masses of a disk of 0.3 mm: rho pi r^2 and its inverse, I = m r^2 / 2.
            let r = 3e-4;
            let mass = m.density(w) * std::f64::consts::PI * r * r;
            let (inv_m, inv_i, weight) = g.masses::<f64>(w, r);
            let ms = scene.numerics.mass_scaling;
            assert!(close(inv_m, 1.0 / (mass * ms)), "mass at {w}");
            assert!(close(inv_i, 2.0 / (mass * r * r * ms)), "inertia at {w}");
            assert!(
                close(weight, mass * scene.numerics.gravity),
                "weight at {w}"
            );
        }
    }
}
