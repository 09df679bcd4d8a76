//! The physics of a drying beside its world: the mean water content on the schedule and
//! what follows it (radii, Eq. 8; masses, Eq. 11; bond stiffness and strength, Eqs. 15-16),
//! the time step, and one plain step under them.

use super::recorders::StepRadii;
use crate::control::EngineError;
use crate::laws::Material;
use crate::sample::SampleSpec;
use crate::scene::{Kind, Scene};
use crate::step::{
    BlockCommon, Gradient, GradientLaws, MassScale, StepParams, StepReport, Stepper, Strength,
};
use crate::world::World;

/// The critical step shrinks as Ec grows and masses fall: it is re-estimated every this
/// many steps, and after every neighbour rebuild.
pub const DT_EVERY: u64 = 100;

/// Everything of a drying's physics that is not in its world.
#[derive(Debug, Clone)]
pub(super) struct State<'a> {
    pub scene: &'a Scene,
    pub mat: Material,
    /// Evaporation gradient: its laws, and every free particle's loss rate (%/s; empty when
    /// uniform). The step sets the particles' radii and laws from them (`step::gradient`).
    gradient: Option<GradientLaws>,
    rates: Vec<f64>,
    /// Density at the start, to which uniform drying's mass factors are relative.
    rho0: f64,
    v_bound: f64,
    /// Current mean water content, %.
    pub w: f64,
    /// Uniform drying: the factor s of the free particles' radii now (r = r0 s). Each step
    /// sets the radii of the next one (`StepParams::next_radius_factor`), so after a step
    /// they match the world's clock and the serial pass over them is skipped.
    pub radius_factor: Option<f64>,
    /// The time step, and the smallest and largest so far (for the cost).
    pub dt: f64,
    pub dt_min: f64,
    pub dt_max: f64,
    /// The stepper's rebuilds at the last estimate of dt.
    last_rebuilds: u64,
}

/// What the water content makes of the next step: the bonds' laws and the mass factors.
#[derive(Debug, Clone, Copy)]
pub(super) struct Conditions {
    /// Uniform drying: one Ec and Tn for all bonds; `None`: per particle.
    uniform: Option<Strength<'static>>,
    pub scale: MassScale,
}

/// Uniform drying at one water content (`State::uniform`).
#[derive(Debug, Clone, Copy)]
pub(super) struct UniformState {
    /// Radius factor s (r = r0 s).
    pub s: f64,
    /// Bond stiffness Ec (Pa) and soil-soil strength Tn (N).
    pub ec: f64,
    pub tn: f64,
    pub scale: MassScale,
}

impl<'a> State<'a> {
    /// The state at the start of drying of `world`, a sample made to `spec`; under an
    /// evaporation gradient, gives its particles their own water content.
    pub fn new(scene: &'a Scene, world: &mut World, spec: &SampleSpec) -> Self {
        let mat = Material::new(scene);
        let n_free = world.particles.n_free;
        let rate = scene.drying.rate_pct_per_s * scene.numerics.drying_speedup;
        // Evaporation gradient: a soil particle's loss rate grows linearly with its height
        // s in [0, 1] at the start of drying, rate_k = c (1 + g s_k), with c chosen so that
        // the particles' mean rate equals the schedule's.
        let grad = scene.drying.evaporation_gradient;
        let rates: Vec<f64> = if grad > 0.0 {
            let s: Vec<f64> = (0..n_free)
                .map(|k| (world.particles.pos[k].y / spec.height).clamp(0.0, 1.0))
                .collect();
            let mean_s = s.iter().sum::<f64>() / n_free as f64;
            let c = rate / (1.0 + grad * mean_s);
            s.iter().map(|&sk| c * (1.0 + grad * sk)).collect()
        } else {
            Vec::new()
        };
        State {
            scene,
            gradient: (grad > 0.0).then(|| GradientLaws::new(scene)),
            rates,
            rho0: mat.density(mat.w0),
            v_bound: speed_bound(scene, spec.length.max(spec.height)),
            w: mat.w0,
            mat,
            radius_factor: None,
            dt: 0.0,
            dt_min: f64::INFINITY,
            dt_max: 0.0,
            last_rebuilds: u64::MAX,
        }
    }

    /// Mean water content at `time`, % (the drying schedule, down to the final one).
    pub fn w_at(&self, time: f64) -> f64 {
        let rate = self.scene.drying.rate_pct_per_s * self.scene.numerics.drying_speedup;
        (self.mat.w0 - rate * time).max(self.mat.wf)
    }

    /// Sets the water content to the world's clock, and the radii and masses that follow
    /// it. Uniform drying scales all masses alike, so one factor replaces per-particle
    /// updates; under a gradient the step sets each particle's own (`step::gradient`).
    pub fn follow_clock(&mut self, world: &mut World) -> Conditions {
        self.w = self.w_at(world.time);
        if self.gradient.is_some() {
            return Conditions {
                uniform: None,
                scale: MassScale::ONE,
            };
        }
        let u = self.uniform(self.w);
        if self.radius_factor != Some(u.s) {
            let parts = &mut world.particles;
            for k in 0..parts.n_free {
                parts.radius[k] = parts.r0[k] * u.s;
            }
            self.radius_factor = Some(u.s);
        }
        Conditions {
            uniform: Some(Strength::Uniform { ec: u.ec, tn: u.tn }),
            scale: u.scale,
        }
    }

    /// The bonds' laws of a step at `time`.
    fn strength(&self, now: Conditions, time: f64) -> Strength<'_> {
        now.uniform
            .or_else(|| self.gradient_at(time).map(Strength::Gradient))
            .expect("uniform drying or a gradient")
    }

    /// The radii and water contents of a step at `time` for the micro-crack log: uniform
    /// drying's radius factor of the step, if it had one, else the gradient's.
    pub fn step_radii(&self, radius_factor: Option<f64>, time: f64) -> StepRadii<'_> {
        match (radius_factor, self.gradient_at(time)) {
            (Some(s), _) => StepRadii::Uniform(s),
            (None, Some(g)) => StepRadii::Gradient(g),
            (None, None) => StepRadii::Stored,
        }
    }

    /// Under an evaporation gradient, its laws at `time` (`None`: uniform drying).
    pub fn gradient_at(&self, time: f64) -> Option<Gradient<'_>> {
        let laws = self.gradient.as_ref()?;
        Some(Gradient {
            laws,
            rates: &self.rates,
            time,
        })
    }

    /// Whether the step `step`, at water content `w`, has something to do before it other
    /// than recording: the end of drying, the step limit, an estimate of dt.
    pub fn due(&self, step: u64, w: f64) -> bool {
        w <= self.mat.wf || step >= self.scene.numerics.max_steps || step.is_multiple_of(DT_EVERY)
    }

    /// Re-estimates dt when it is due.
    pub fn update_dt(&mut self, world: &mut World, stepper: &mut Stepper, now: Conditions) {
        if world.step.is_multiple_of(DT_EVERY) || stepper.rebuilds != self.last_rebuilds {
            stepper.ensure_neighbours(world);
            self.last_rebuilds = stepper.rebuilds;
            let strength = self.strength(now, world.time);
            self.dt =
                self.scene.numerics.dt_safety * stepper.critical_dt(world, strength, now.scale);
            self.dt_min = self.dt_min.min(self.dt);
            self.dt_max = self.dt_max.max(self.dt);
        }
    }

    /// Takes one step; returns its report and, under uniform drying, the radius factor it
    /// used (the step has already set the free particles' radii for the next one).
    pub fn step(
        &mut self,
        world: &mut World,
        stepper: &mut Stepper,
        now: Conditions,
    ) -> Result<(StepReport, Option<f64>), EngineError> {
        // Uniform drying: the radius factor of this step, and of the next from the clock as
        // the next call computes it (the step adds dt to the time), so the same bits.
        let step_radius_factor = self.radius_factor;
        let next_radius_factor =
            step_radius_factor.map(|_| self.mat.radius_factor(self.w_at(world.time + self.dt)));
        let params = StepParams {
            dt: self.dt,
            damping: self.scene.numerics.damping,
            strength: self.strength(now, world.time),
            v_bound: self.v_bound,
            scale: now.scale,
            next_radius_factor,
        };
        let stepped = stepper.step(world, &params);
        self.radius_factor = stepped.as_ref().ok().and(next_radius_factor);
        let report = stepped.map_err(|f| EngineError::unstable(world, self.w, f.to_string()))?;
        Ok((report, step_radius_factor))
    }

    /// Uniform drying at water content `w`: the radius factor s, the bonds' Ec and Tn, and
    /// the factors on the stored masses (density times area, relative to the start).
    pub fn uniform(&self, w: f64) -> UniformState {
        let mat = &self.mat;
        let s = mat.radius_factor(w);
        let q = mat.density(w) / self.rho0 * s * s;
        UniformState {
            s,
            ec: mat.ec(w),
            tn: mat.tn(w),
            scale: MassScale {
                inv_mass: 1.0 / q,
                inv_inertia: 1.0 / (q * s * s),
                weight: q,
            },
        }
    }

    /// What every step of a block shares (`planner`).
    pub fn block_common(&self) -> BlockCommon<'_> {
        BlockCommon {
            dt: self.dt,
            damping: self.scene.numerics.damping,
            v_bound: self.v_bound,
            gradient: self.gradient.as_ref().map(|g| (g, &self.rates[..])),
        }
    }
}

/// Speed beyond which the integration is taken to have gone unstable, m/s: 100 times the
/// larger of the free-fall speed over the sample's size and the elastic release speed of
/// the strongest bond on the lightest particle (Tn / sqrt(kn m)). Real motions in these
/// scenes stay well under 1 m/s; a numerical blow-up grows exponentially past any bound.
pub fn speed_bound(scene: &Scene, size: f64) -> f64 {
    let mat = Material::new(scene);
    let rmin = scene.sample.radius_min_mm * 1e-3;
    let (w0, wf) = (scene.drying.w_initial_pct, scene.drying.w_final_pct);
    // A tensile test keeps w0 and the radii; drying shrinks the radii down to wf.
    let (w_lo, shrink) = match scene.kind {
        Kind::Desiccation => (wf, mat.radius_factor(wf)),
        Kind::TensileTest => (w0, 1.0),
    };
    let m_min = mat.density(w0) * std::f64::consts::PI * (rmin * shrink).powi(2);
    let tn_max = mat.tn(w_lo).max(mat.tn(w0));
    let release = tn_max / (mat.ec(scene.drying.w_initial_pct) * m_min).sqrt();
    let fall = (2.0 * scene.numerics.gravity.max(9.81) * size).sqrt();
    100.0 * fall.max(release)
}
