//! The driver of the direct tensile test (Fig. 5), the calibration scene whose strength and
//! modulus are compared with Eqs. 13-14.

use std::time::Instant;

use glam::DVec2;

use crate::control::{Control, EngineError, Stage};
use crate::drying::{CrackLog, StepRadii, cost, snapshot, speed_bound};
use crate::laws::Material;
use crate::outcome::{Outcome, TensileResult};
use crate::sample::{Bottom, Prepared, SampleSpec, prepare};
use crate::scene::Scene;
use crate::step::{MassScale, StepParams, Strength};
use crate::world::World;

/// The specimen of a tensile test (Fig. 5): deposited on a flat wall, unbonded to it, with
/// a grip of kinematic particles at either end.
pub fn tensile_spec(scene: &Scene) -> SampleSpec {
    let t = &scene.tensile;
    SampleSpec {
        length: t.length_mm * 1e-3,
        height: t.width_mm * 1e-3,
        bottom: Bottom::Wall,
        bond_bottom: None,
        side_walls: None,
        grips: Some(t.grip_mm * 1e-3),
    }
}

/// The direct tensile test of Fig. 5: a bonded specimen at constant water content, its end
/// regions (grips) pulled apart at a constant rate, without gravity. The stress is the
/// force the specimen exerts on the right grip over the width times the unit thickness.
pub(crate) fn tensile_test(scene: &Scene, ctrl: &Control) -> Result<Outcome, EngineError> {
    let started = Instant::now();
    let prepared = prepare(scene, tensile_spec(scene), ctrl)?;
    pull(scene, prepared, ctrl, started)
}

/// The stress-strain curve is sampled every this much nominal strain.
pub const STRAIN_STEP: f64 = 2e-5;

/// How the grips of a tensile test move: apart at the scene's nominal strain rate over the
/// gauge length (the specimen between the grips).
#[derive(Debug, Clone, Copy)]
pub struct GripMotion {
    /// Gauge length, m.
    pub gauge: f64,
    /// Speed of one grip relative to the other, m/s (each moves outward at half of it).
    pub speed: f64,
}

impl GripMotion {
    pub fn of(scene: &Scene) -> Self {
        let t = &scene.tensile;
        // In this order, for the bits of the curves computed before this type existed.
        let gauge = t.length_mm * 1e-3 - 2.0 * (t.grip_mm * 1e-3);
        GripMotion {
            gauge,
            speed: t.strain_rate_per_s * gauge,
        }
    }

    /// Sets the grips' velocities: the left grip is `n_free..right_grip_start`, the right
    /// one the rest.
    pub fn set(&self, world: &mut World, right_grip_start: usize) {
        let parts = &mut world.particles;
        for k in parts.n_free..parts.len() {
            parts.vel[k] = if k < right_grip_start {
                DVec2::new(-0.5 * self.speed, 0.0)
            } else {
                DVec2::new(0.5 * self.speed, 0.0)
            };
        }
    }
}

/// The tensile test on a prepared specimen (`tensile_spec`; a test may hand it a packing of
/// its own): the grips move apart at the scene's strain rate until the stress has fallen
/// well below its peak. `started` is when the case began, for its cost.
pub fn pull(
    scene: &Scene,
    prepared: Prepared,
    ctrl: &Control,
    started: Instant,
) -> Result<Outcome, EngineError> {
    let mat = Material::new(scene);
    let t = &scene.tensile;
    let length = t.length_mm * 1e-3;
    let width = t.width_mm * 1e-3;
    let Prepared {
        mut world,
        mut stepper,
        info,
        right_grip_start,
        reused,
    } = prepared;
    let stage_started = Instant::now();
    let w = scene.drying.w_initial_pct;
    let rho = mat.density(w);
    world
        .particles
        .set_masses(&|_| rho, scene.numerics.mass_scaling, 0.0);
    let motion = GripMotion::of(scene);
    motion.set(&mut world, right_grip_start);
    let GripMotion { gauge, speed } = motion;
    let strength = Strength::Uniform {
        ec: mat.ec(w),
        tn: mat.tn(w),
    };
    let v_bound = speed_bound(scene, length.max(width)) + speed;
    let mut cracks = CrackLog::default();
    let mut curve: Vec<(f64, f64)> = vec![(0.0, 0.0)];
    let (mut peak, mut strain_at_peak) = (0.0f64, 0.0);
    let (mut dt, mut dt_min, mut dt_max) = (0.0, f64::INFINITY, 0.0f64);
    let mut last_rebuilds = u64::MAX;
    loop {
        if world.step >= scene.numerics.max_steps {
            return Err(EngineError::StepLimit(world.step));
        }
        if world.step.is_multiple_of(100) || stepper.rebuilds != last_rebuilds {
            stepper.ensure_neighbours(&mut world);
            last_rebuilds = stepper.rebuilds;
            dt = scene.numerics.dt_safety
                * stepper.critical_dt(&mut world, strength, MassScale::ONE);
            dt_min = dt_min.min(dt);
            dt_max = dt_max.max(dt);
        }
        let params = StepParams {
            dt,
            damping: scene.numerics.damping,
            strength,
            v_bound,
            scale: MassScale::ONE,
            next_radius_factor: None,
        };
        let report = stepper
            .step(&mut world, &params)
            .map_err(|f| EngineError::unstable(&world, w, f.to_string()))?;
        if report.breaks > 0 {
            cracks.log_step(&mut world, w, StepRadii::Stored);
        }
        let strain = speed * world.time / gauge;
        if strain >= curve.last().map_or(0.0, |c| c.0) + STRAIN_STEP {
            // Force on the right grip from the free particles: contacts (free i, grip j)
            // carry the force on j.
            let force: f64 = world
                .contacts
                .iter()
                .zip(stepper.loads())
                .filter(|(c, _)| {
                    c.j as usize >= right_grip_start && (c.i as usize) < world.particles.n_free
                })
                .map(|(_, l)| l.f.x)
                .sum();
            // The specimen pulls the grip back (-x): tensile stress is the negative.
            let stress_kpa = -force / (width * 1.0) / 1e3;
            curve.push((strain, stress_kpa));
            if stress_kpa > peak {
                peak = stress_kpa;
                strain_at_peak = strain;
            }
            if world.step % 1000 < 50 {
                ctrl.check_cancel()?;
                ctrl.report(
                    Stage::Loading,
                    strain / t.max_strain,
                    w,
                    &world,
                    cracks.broken.all,
                );
            }
            // Failure: bonds have broken and the stress has dropped well below its peak
            // (the start of the curve is noisy, so a drop alone is not failure).
            let failed = cracks.broken.all > 0
                && strain > strain_at_peak
                && stress_kpa < t.stop_fraction_of_peak * peak;
            if failed || strain >= t.max_strain {
                break;
            }
        }
    }
    let e_mpa = modulus_mpa(&curve, peak, strain_at_peak);
    let final_snapshot = snapshot(&world, w);
    Ok(Outcome {
        packing: info,
        microcracks: cracks.log,
        series: Vec::new(),
        snapshots: vec![final_snapshot],
        cost: cost(
            &world,
            &stepper,
            &info,
            reused,
            (dt_min, dt_max),
            started,
            stage_started,
        ),
        w_final_pct: w,
        tensile: Some(TensileResult {
            w_pct: w,
            sigma_t_kpa: peak,
            e_mpa,
            strain_at_peak,
            curve,
        }),
    })
}

/// The figures of a stress-strain curve ((nominal strain, stress kPa), in loading order):
/// the peak stress (kPa, its first occurrence), the strain there, and the modulus (MPa,
/// [`modulus_mpa`]). Another code's curve is read with this, as mudcrack's own.
pub fn curve_figures(curve: &[(f64, f64)]) -> (f64, f64, f64) {
    let (mut peak, mut strain_at_peak) = (0.0f64, 0.0);
    for &(strain, stress) in curve {
        if stress > peak {
            peak = stress;
            strain_at_peak = strain;
        }
    }
    (
        peak,
        strain_at_peak,
        modulus_mpa(curve, peak, strain_at_peak),
    )
}

/// Modulus, MPa: least-squares slope (with intercept) of the pre-peak curve between 10 % and
/// 50 % of the peak stress. The first points lag while the load spreads from the grips into
/// the specimen, so a line through the origin would read low.
pub fn modulus_mpa(curve: &[(f64, f64)], peak: f64, strain_at_peak: f64) -> f64 {
    let linear: Vec<(f64, f64)> = curve
        .iter()
        .copied()
        .filter(|c| c.0 <= strain_at_peak && c.1 >= 0.1 * peak && c.1 <= 0.5 * peak)
        .collect();
    slope(&linear) / 1e3
}

/// Least-squares slope of y on x; 0 for fewer than two distinct x.
fn slope(points: &[(f64, f64)]) -> f64 {
    let n = points.len() as f64;
    if points.len() < 2 {
        return 0.0;
    }
    let mx = points.iter().map(|p| p.0).sum::<f64>() / n;
    let my = points.iter().map(|p| p.1).sum::<f64>() / n;
    let sxy: f64 = points.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    let sxx: f64 = points.iter().map(|p| (p.0 - mx) * (p.0 - mx)).sum();
    if sxx > 0.0 { sxy / sxx } else { 0.0 }
}
