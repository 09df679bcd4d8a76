//! What a case will cost, from its scene alone, without depositing or running anything:
//! the free particles it steps and the steps of its drying (or loading), hence
//! particle-steps, and seconds at a measured rate.
//!
//! Both counts are approximations; `POST /api/sweeps` answers them so a user sees a
//! mistaken full-size sweep before it occupies the workers for hours.
//! - Particles: the sample's area times the packing's area fraction over the mean disk
//!   area. The fraction is the baseline's: 8,034 free particles in 90 x 30 mm of radii
//!   0.27-0.33 mm (docs/PERFORMANCE.md) give 0.844.
//! - Steps: the engine's time step is `dt_safety` times the critical step of the stiffest,
//!   lightest particle, which shrinks as the disks shrink and Ec grows with drying. Here
//!   that particle is one of radius `radius_min` (times the shrinkage factor) whose contacts
//!   add up to [`STIFFEST_CONTACTS`] times Ec; the steps are the drying time integrated over
//!   that time step. Contact counts are only known after deposition, so the constant is
//!   fitted to the baseline's measured count.
//! - Deposition is left out (a packing is stored and reused by every case that shares the
//!   seed and the sample), as are the crack analysis and the result files (about a second).

use mudcrack_engine::laws::Material;
use mudcrack_engine::{Kind, Scene};
use serde::Serialize;

/// Area fraction of the settled packing: the baseline's 8,034 free particles
/// (docs/PERFORMANCE.md, "the case takes 440,433 steps of 8,034 free particles") over
/// 90 x 30 mm / (pi * E[r^2]) for radii uniform in 0.27-0.33 mm.
pub const AREA_FRACTION: f64 = 0.844;

/// Stiffness of the stiffest particle in units of Ec: fitted so that the estimate gives the
/// baseline's 587,234 steps at dt_safety 0.6 (docs/PERFORMANCE.md, "The baseline case at
/// the default"); a particle with five or six bonded neighbours.
pub const STIFFEST_CONTACTS: f64 = 5.55;

/// Particle-steps per second of one thread (docs/PERFORMANCE.md, the N-scaling: 40.4-42.0 M
/// on one thread from 8 k to 512 k particles, best of 5; medians 39-40 M). A case runs on
/// one thread or two (`exec::pool::Split`); counting one thread a worker, with a worker per
/// thread, keeps this a floor of the time, not a promise, as do the machine's drift (by up
/// to a half) and the fixed costs per step of small samples.
pub const PARTICLE_STEPS_PER_SECOND: f64 = 40.0e6;

/// Intervals of water content over which the step count is integrated.
const INTERVALS: usize = 200;

/// The estimated cost of one case.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct CaseEstimate {
    /// Free (stepped) particles.
    pub particles: f64,
    pub steps: f64,
    pub particle_steps: f64,
    /// At [`PARTICLE_STEPS_PER_SECOND`], on one worker.
    pub seconds: f64,
}

/// The cost of one case (see the module documentation for how it is approximated).
pub fn case(scene: &Scene) -> CaseEstimate {
    let s = &scene.sample;
    let (area_m2, w0, wf) = match scene.kind {
        Kind::Desiccation => (
            s.length_mm * s.height_mm * 1e-6,
            scene.drying.w_initial_pct,
            scene.drying.w_final_pct,
        ),
        // The tensile test holds w constant (w_initial) and the grips are not stepped.
        Kind::TensileTest => {
            let t = &scene.tensile;
            let gauge = (t.length_mm - 2.0 * t.grip_mm).max(0.0);
            let w = scene.drying.w_initial_pct;
            (gauge * t.width_mm * 1e-6, w, w)
        }
    };
    let (rmin, rmax) = (s.radius_min_mm * 1e-3, s.radius_max_mm * 1e-3);
    let mean_area = std::f64::consts::PI * (rmin * rmin + rmin * rmax + rmax * rmax) / 3.0;
    let particles = (AREA_FRACTION * area_m2 / mean_area).round();

    let mat = Material::new(scene);
    let n = &scene.numerics;
    // The critical step of a disk of radius r, mass rho pi r^2 (unit thickness, scaled)
    // and stiffness K: the rotational one, sqrt(I / (K r^2)) = sqrt(m / (2 K)), is the
    // smaller (`Stepper::critical_dt`).
    let dt_at = |w: f64, r0: f64| {
        let r = r0 * mat.radius_factor(w);
        let m = mat.density(w) * std::f64::consts::PI * r * r * n.mass_scaling;
        n.dt_safety * (m / (2.0 * STIFFEST_CONTACTS * mat.ec(w))).sqrt()
    };
    let steps = match scene.kind {
        Kind::Desiccation => {
            let rate = scene.drying.rate_pct_per_s * n.drying_speedup;
            let dw = (w0 - wf) / INTERVALS as f64;
            (0..INTERVALS)
                .map(|i| dw / rate / dt_at(w0 - (i as f64 + 0.5) * dw, rmin))
                .sum::<f64>()
        }
        // The pull runs at most to max_strain (it stops earlier, once the stress has
        // fallen well below its peak): the upper bound.
        Kind::TensileTest => {
            let t = &scene.tensile;
            t.max_strain / t.strain_rate_per_s / dt_at(w0, rmin)
        }
    };
    let steps = steps.min(n.max_steps as f64).ceil();
    let particle_steps = particles * steps;
    CaseEstimate {
        particles,
        steps,
        particle_steps,
        seconds: particle_steps / PARTICLE_STEPS_PER_SECOND,
    }
}

/// True for a desiccation scene of the paper's full-size sample (90 x 30 mm): the
/// default, and what a sweep without `base` runs.
pub fn is_full_size(scene: &Scene) -> bool {
    let d = mudcrack_engine::scene::Sample::default();
    scene.kind == Kind::Desiccation
        && scene.sample.length_mm >= d.length_mm
        && scene.sample.height_mm >= d.height_mm
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_baseline_estimate_is_its_measured_cost() {
        let e = case(&Scene::default());
        // docs/PERFORMANCE.md: 587,234 steps of 8,034 free particles at dt_safety 0.6.
        assert!((e.steps - 587_234.0).abs() < 0.01 * 587_234.0, "{e:?}");
        assert!((e.particles - 8_034.0).abs() < 0.01 * 8_034.0, "{e:?}");
        assert!(
            (e.seconds - 8_034.0 * 587_234.0 / 40e6).abs() < 3.0,
            "{e:?}"
        );
        assert!(is_full_size(&Scene::default()));
    }

    #[test]
    fn cost_follows_size_time_step_and_drying_time() {
        let base = Scene::default();
        let e = case(&base);
        // A third of the length and of the height: a ninth of the particles, same steps.
        let small = base
            .with_assignments(["sample.length_mm=30", "sample.height_mm=10"])
            .unwrap();
        let s = case(&small);
        assert!(
            (s.particles / e.particles - 1.0 / 9.0).abs() < 0.01,
            "{s:?}"
        );
        assert_eq!(s.steps, e.steps);
        assert!(!is_full_size(&small));
        // Half the time step, twice the steps; twice the drying rate, half of them.
        let fine = case(&base.with("numerics.dt_safety", 0.3.into()).unwrap());
        assert!((fine.steps / e.steps - 2.0).abs() < 1e-3, "{fine:?}");
        let fast = case(&base.with("drying.rate_pct_per_s", 10.0.into()).unwrap());
        assert!((fast.steps / e.steps - 0.5).abs() < 1e-3, "{fast:?}");
        // Drying only to 25 % takes far fewer steps than to 16.4 %.
        let short = case(&base.with("drying.w_final_pct", 25.0.into()).unwrap());
        assert!(short.steps < 0.2 * e.steps, "{short:?}");
        // The step cap bounds the count.
        let capped = case(&base.with("numerics.max_steps", 1000.into()).unwrap());
        assert_eq!(capped.steps, 1000.0);
    }

    #[test]
    fn a_tensile_test_counts_its_gauge_and_pull() {
        let t = Scene::default()
            .with("kind", "tensile_test".into())
            .unwrap();
        let e = case(&t);
        assert!(!is_full_size(&t));
        // 90 x 50 mm of gauge: 0.844 * 4500 mm^2 / 0.2837 mm^2 = 13,390 particles.
        assert!((e.particles - 13_390.0).abs() < 20.0, "{e:?}");
        assert!(e.steps > 0.0 && e.steps.is_finite());
    }
}
