//! The entry points through which the step runs its kernels on one vector lane type, written
//! once for every width (`avx2`'s four lanes, `avx512`'s eight): the trait [`Vector`] names
//! them, and `entry_points!` implements it for a lane type. Each entry point checks the CPU,
//! then calls a `#[target_feature]` function that runs the generic kernel on the lane type, so
//! that the intrinsics inline into it. The step dispatches on it (`step::kernel_lanes`), and
//! the tests of every width run the same checks through it (`step::lane_checks`).

use glam::DVec2;

use super::gradient::Anchor;
use super::{GradientLaws, Interface, Kinematics, LinkLoad, MotionContext, kernels};
use crate::world::Contact;

/// One vector width's entry points.
pub(super) trait Vector {
    /// The instructions the width needs, in the tests' messages ("AVX2 and FMA").
    #[cfg(test)]
    const NAME: &'static str;
    const LANES: usize;
    /// Whether this CPU can run the width.
    fn available() -> bool;
    /// The contact kernel on `contacts` (the contract of `kernels::contact_kernel`), `LANES`
    /// contacts at a time.
    ///
    /// # Panics
    /// If the CPU lacks the width's instructions (check `step::kernel_lanes` first).
    fn contact_kernel<S: kernels::BondLaws>(
        kin: &Kinematics,
        contacts: &mut [Contact],
        force: &mut [LinkLoad],
        dt: f64,
        mats: Interface,
        strength: &S,
    ) -> (u32, Option<usize>);
    /// `MotionContext::integrate_lanes` `LANES` particles at a time: the same contract and
    /// the same bits as on one. Panics as `contact_kernel`.
    #[allow(clippy::too_many_arguments)]
    fn integrate_chunk(
        ctx: &MotionContext,
        base: usize,
        force: &[LinkLoad],
        pos: &mut [DVec2],
        vel: &mut [DVec2],
        omega: &mut [f64],
        radius: &mut [f64],
        factor: &mut [DVec2],
    ) -> (f64, f64, Option<(u32, f64)>);
    /// `GradientLaws::set_particles` from particle 0, `LANES` particles at a time: the same
    /// bits as on one. Panics as `contact_kernel`.
    fn set_gradient_particles(
        laws: &GradientLaws,
        time: f64,
        anchor: &Anchor,
        rates: &[f64],
        r0: &[f64],
        radius: &mut [f64],
        factor: &mut [DVec2],
    );
    /// `lanes::exp` on `LANES` values (for its tests).
    #[cfg(test)]
    fn exp(x: &[f64]) -> Vec<f64>;
}

/// In a lane type's module: `entry_points!(LaneType, "features", cpu_check, "CPU names")`
/// makes its `Width`. The module must allow `unsafe_code` and import what the signatures name.
macro_rules! entry_points {
    ($lanes:ty, $features:tt, $cpu_has:path, $needs:tt) => {
        /// This module's width (`entry_points::Vector`).
        pub(super) struct Width;

        impl super::entry_points::Vector for Width {
            #[cfg(test)]
            const NAME: &'static str = $needs;
            const LANES: usize = <$lanes as Lanes>::N;
            fn available() -> bool {
                $cpu_has()
            }
            fn contact_kernel<S: kernels::BondLaws>(
                kin: &Kinematics,
                contacts: &mut [Contact],
                force: &mut [LinkLoad],
                dt: f64,
                mats: Interface,
                strength: &S,
            ) -> (u32, Option<usize>) {
                assert!($cpu_has(), concat!("the vector kernels need ", $needs));
                // SAFETY: the CPU has the features (checked above), the one requirement.
                unsafe { contacts_on_lanes(kin, contacts, force, dt, mats, strength) }
            }
            fn integrate_chunk(
                ctx: &MotionContext,
                base: usize,
                force: &[LinkLoad],
                pos: &mut [DVec2],
                vel: &mut [DVec2],
                omega: &mut [f64],
                radius: &mut [f64],
                factor: &mut [DVec2],
            ) -> (f64, f64, Option<(u32, f64)>) {
                assert!($cpu_has(), concat!("the vector integration needs ", $needs));
                // SAFETY: the CPU has the features (checked above), the one requirement.
                unsafe { integrate_on_lanes(ctx, base, force, pos, vel, omega, radius, factor) }
            }
            fn set_gradient_particles(
                laws: &GradientLaws,
                time: f64,
                anchor: &Anchor,
                rates: &[f64],
                r0: &[f64],
                radius: &mut [f64],
                factor: &mut [DVec2],
            ) {
                assert!($cpu_has(), concat!("the vector kernels need ", $needs));
                // SAFETY: the CPU has the features (checked above), the one requirement.
                unsafe { set_gradient_on_lanes(laws, time, anchor, rates, r0, radius, factor) }
            }
            #[cfg(test)]
            fn exp(x: &[f64]) -> Vec<f64> {
                assert!($cpu_has(), concat!("exp on these lanes needs ", $needs));
                assert_eq!(x.len(), Self::LANES, "one value a lane");
                // SAFETY: the CPU has the features (asserted above).
                unsafe { exp_on_lanes(x) }
            }
        }

        #[target_feature(enable = $features)]
        fn contacts_on_lanes<S>(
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
            kernels::contact_kernel::<$lanes, S>(kin, contacts, force, dt, mats, strength)
        }

        #[allow(clippy::too_many_arguments)]
        #[target_feature(enable = $features)]
        fn integrate_on_lanes(
            ctx: &MotionContext,
            base: usize,
            force: &[LinkLoad],
            pos: &mut [DVec2],
            vel: &mut [DVec2],
            omega: &mut [f64],
            radius: &mut [f64],
            factor: &mut [DVec2],
        ) -> (f64, f64, Option<(u32, f64)>) {
            ctx.integrate_lanes::<$lanes>(base, force, pos, vel, omega, radius, factor)
        }

        #[target_feature(enable = $features)]
        fn set_gradient_on_lanes(
            laws: &GradientLaws,
            time: f64,
            anchor: &Anchor,
            rates: &[f64],
            r0: &[f64],
            radius: &mut [f64],
            factor: &mut [DVec2],
        ) {
            laws.set_particles::<$lanes>(time, anchor, 0, rates, r0, radius, factor);
        }

        #[cfg(test)]
        #[target_feature(enable = $features)]
        fn exp_on_lanes(x: &[f64]) -> Vec<f64> {
            let mut y = vec![0.0; x.len()];
            crate::lanes::exp(<$lanes>::load(x)).store(&mut y);
            y
        }
    };
}
