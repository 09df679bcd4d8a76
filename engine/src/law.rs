//! The contact law: the PFC linear contact bond while bonded, the linear Coulomb contact once
//! broken or never bonded. Written once (`bond_law`), over a lane type (`crate::lanes`), as
//! pure functions of the geometry and the contact's history: the step's kernels call it on
//! one contact or on several at once, the wall contacts through `link_force`.

use crate::lanes::{LaneMask, Lanes};
use crate::world::{BONDED, BROKEN, JUST_BROKE_SHEAR, JUST_BROKE_TENSION, STATE_MASK};

/// Material properties of one contact at this step.
#[derive(Debug, Clone, Copy)]
pub struct LinkProps {
    /// Normal stiffness kn (= shear stiffness ks), N/m.
    pub kn: f64,
    /// Tensile (= shear) bond strength, N.
    pub tn: f64,
    /// Coulomb friction coefficient once unbonded.
    pub mu: f64,
}

/// Updated forces of one contact.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinkForce {
    /// Normal force, N: positive = tension (attracts), negative = compression.
    pub fnorm: f64,
    /// Shear force along the tangent, N.
    pub fs: f64,
    /// New state (with a JUST_BROKE bit if the bond broke now).
    pub state: u8,
}

/// Applies the force-displacement law to one contact (the wall contacts, and the tests).
///
/// `gap` is the surface gap (negative = overlap), `gap_ref` the bond's stress-free gap,
/// `dus` the shear displacement increment of this step (relative tangential velocity *
/// dt), `fs_old` the shear force of the previous step.
#[inline(always)]
pub fn link_force(
    state: u8,
    gap: f64,
    gap_ref: f64,
    dus: f64,
    fs_old: f64,
    p: LinkProps,
) -> LinkForce {
    let bonded = state & STATE_MASK == BONDED;
    let law = bond_law(true, bonded, gap, gap_ref, dus, fs_old, p.kn, p.tn, p.mu);
    let state = if law.broke_tension {
        BROKEN | JUST_BROKE_TENSION
    } else if law.broke_shear {
        BROKEN | JUST_BROKE_SHEAR
    } else {
        state
    };
    LinkForce {
        fnorm: law.fnorm,
        fs: law.fs,
        state,
    }
}

/// What the law gives for N contacts at once (`Lanes`).
#[derive(Clone, Copy)]
pub(crate) struct LawOut<L: Lanes> {
    pub fnorm: L,
    pub fs: L,
    pub broke_tension: L::Mask,
    pub broke_shear: L::Mask,
}

/// The force-displacement law on N contacts at once, the one statement of it: every kernel
/// calls this, on one lane or on several.
///
/// PFC semantics: while bonded, Fn = kn (gap - gap_ref) in tension and compression, shear
/// is incremental with no friction limit. Tension beyond Tn breaks the bond and zeroes both
/// forces; shear beyond Ts = Tn breaks it and the contact continues under the linear
/// Coulomb law (Eqs. 5, 6): compression only, |Fs| <= mu |Fn|. The branches are masks; each
/// lane's result is what the branch taken for it computes. Lanes not `active` (no bond and
/// no touch: the kernels skip them) get zero forces.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
pub(crate) fn bond_law<L: Lanes>(
    active: L::Mask,
    bonded: L::Mask,
    gap: L,
    gap_ref: L,
    dus: L,
    fs_old: L,
    kn: L,
    tn: L,
    mu: L,
) -> LawOut<L> {
    let fs_trial = fs_old - kn * dus;
    // Bonded: Fn = kn (gap - gap_ref); a break in tension if Fn > Tn, else in shear if
    // |fs_trial| > Tn.
    let fn_bond = kn * (gap - gap_ref);
    let over_t = fn_bond.gt(tn);
    let over_s = fs_trial.abs().gt(tn);
    let broke_tension = bonded.and(over_t);
    let broke_shear = bonded.and(over_s).and_not(over_t);
    let intact = bonded.and_not(over_t.or(over_s));
    // Coulomb (unbonded, or a bond broken in shear): nothing if gap >= 0, else Fn = kn gap
    // (negative: compression) and the shear clamped to [-limit, limit], limit = -mu Fn.
    let apart = gap.ge(L::splat(0.0));
    let fn_c = kn * gap;
    let limit = -mu * fn_c;
    let fs_c = limit.min((-limit).max(fs_trial));
    let zero = L::splat(0.0);
    let (fn_c, fs_c) = (L::select(apart, zero, fn_c), L::select(apart, zero, fs_c));
    // Per lane: an intact bond, else Coulomb unless broken in tension (zero).
    let coulomb = active.and_not(intact.or(broke_tension));
    LawOut {
        fnorm: L::select(intact, fn_bond, fn_c.keep(coulomb)),
        fs: L::select(intact, fs_trial, fs_c.keep(coulomb)),
        broke_tension,
        broke_shear,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::NEVER;

    const P: LinkProps = LinkProps {
        kn: 1.0e6,
        tn: 5.0,
        mu: 0.25,
    };

    #[test]
    fn bond_carries_tension_below_tn() {
        // gap 4 um over gap_ref 0: Fn = 1e6 * 4e-6 = 4 N < 5 N.
        let f = link_force(BONDED, 4e-6, 0.0, 0.0, 0.0, P);
        assert!((f.fnorm - 4.0).abs() < 1e-9);
        assert_eq!(f.state, BONDED);
    }

    #[test]
    fn bond_breaks_in_tension_and_zeroes_forces() {
        // 5.1 um stretch: 5.1 N > Tn = 5 N -> break, both forces zero.
        let f = link_force(BONDED, 5.1e-6, 0.0, 0.0, 3.0, P);
        assert_eq!(f.state, BROKEN | JUST_BROKE_TENSION);
        assert_eq!((f.fnorm, f.fs), (0.0, 0.0));
    }

    #[test]
    fn bond_breaks_in_shear_then_obeys_coulomb() {
        // Overlap 1 um: Fn = -1 N. Shear trial 4.9 - 1e6 * (-0.2e-6) = 5.1 N > 5 N: break.
        // The contact then caps shear at mu |Fn| = 0.25 N.
        let f = link_force(BONDED, -1e-6, 0.0, -0.2e-6, 4.9, P);
        assert_eq!(f.state, BROKEN | JUST_BROKE_SHEAR);
        assert!((f.fnorm + 1.0).abs() < 1e-9);
        assert!((f.fs - 0.25).abs() < 1e-12);
    }

    #[test]
    fn no_friction_limit_while_bonded() {
        // Bonded, no normal force, shear 4.9 N: far above mu |Fn| = 0, still carried.
        let f = link_force(BONDED, 0.0, 0.0, -4.9e-6, 0.0, P);
        assert!((f.fs - 4.9).abs() < 1e-9);
    }

    #[test]
    fn coulomb_limit_and_no_tension_when_unbonded() {
        // Overlap 2 um: Fn = -2 N, limit 0.5 N; a trial of 1 N slides at 0.5 N.
        let f = link_force(NEVER, -2e-6, 0.0, -1e-6, 0.0, P);
        assert!((f.fnorm + 2.0).abs() < 1e-9);
        assert!((f.fs - 0.5).abs() < 1e-12);
        // Below the limit the shear spring is elastic: 0.3 N stays.
        let f = link_force(NEVER, -2e-6, 0.0, -0.3e-6, 0.0, P);
        assert!((f.fs - 0.3).abs() < 1e-9);
        // Separated: nothing, history reset.
        let f = link_force(BROKEN, 1e-7, 0.0, 0.0, 0.4, P);
        assert_eq!((f.fnorm, f.fs), (0.0, 0.0));
    }
}
