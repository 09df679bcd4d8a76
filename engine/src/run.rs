//! Runs one case: prepares the sample, then dries it (desiccation) or pulls it (tensile
//! test), logging every broken bond, sampling the time series and taking snapshots.
//! Reports progress through a callback and stops when the cancel flag is set.

use std::time::Instant;

use glam::DVec2;
use rayon::prelude::*;

pub use crate::control::PackingStore;
use crate::control::{Control, EngineError, Stage};
use crate::laws::Material;
use crate::outcome::*;
use crate::sample::{Bottom, Prepared, SampleSpec, prepare};
use crate::scene::{Kind, Scene, SideWalls};
use crate::step::{
    BlockBreak, BlockCommon, BlockOutcome, BlockStep, MassScale, StepParams, Stepper, Strength,
};
use crate::world::{
    BONDED, BROKEN, Contact, JUST_BROKE_SHEAR, JUST_BROKE_TENSION, NEVER, Particles, STATE_MASK,
    World,
};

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

/// Runs one case.
pub fn run(scene: &Scene, ctrl: &Control) -> Result<Outcome, EngineError> {
    scene.validate()?;
    match scene.kind {
        Kind::Desiccation => dry(scene, ctrl),
        Kind::TensileTest => tensile_test(scene, ctrl),
    }
}

fn dry(scene: &Scene, ctrl: &Control) -> Result<Outcome, EngineError> {
    let mut d = Desiccation::new(scene, ctrl)?;
    let mut reported = 0;
    while d.advance()? {
        // Every thousand steps, counted so that a call taking several steps cannot skip one.
        if d.world.step / 1000 != reported {
            reported = d.world.step / 1000;
            ctrl.check_cancel()?;
            let f = (d.mat.w0 - d.w) / (d.mat.w0 - d.mat.wf);
            ctrl.report(Stage::Drying, f, d.w, &d.world, d.broken.all);
        }
    }
    Ok(d.finish())
}

/// The sample of a desiccation scene: the container of the paper, a base of fixed
/// particles (or a flat wall for rb = 0) bonded with factor d, optional bonded side walls.
pub fn desiccation_spec(scene: &Scene) -> SampleSpec {
    let rb = scene.base.particle_radius_mm * 1e-3;
    SampleSpec {
        length: scene.sample.length_mm * 1e-3,
        height: scene.sample.height_mm * 1e-3,
        bottom: if rb > 0.0 {
            Bottom::Particles(rb)
        } else {
            Bottom::Wall
        },
        // d = 0 means no soil-base bonds at all (not bonds of zero strength).
        bond_bottom: (scene.base.bond_factor > 0.0).then_some(scene.base.bond_factor),
        side_walls: match scene.walls.side {
            SideWalls::None => None,
            SideWalls::Bonded {
                bond_factor,
                friction,
            } => Some((bond_factor, friction)),
        },
        grips: None,
    }
}

/// A desiccation case in progress: the prepared sample drying one step at a time.
#[derive(Debug, Clone)]
pub struct Desiccation<'a> {
    scene: &'a Scene,
    mat: Material,
    /// Between two calls of `advance` the radii are those of the world's clock: under
    /// uniform drying each step sets them for the next one.
    pub world: World,
    pub stepper: Stepper,
    info: PackingInfo,
    packing_reused: bool,
    /// Per-particle loss rates (%/s) under an evaporation gradient; empty when uniform.
    rates: Vec<f64>,
    layers: Layers,
    v_bound: f64,
    rho0: f64,
    /// Current mean water content, %.
    w: f64,
    log: Vec<MicroCrack>,
    series: Vec<SeriesRow>,
    snapshots: Vec<Snapshot>,
    snapshot_targets: Vec<f64>,
    next_snapshot: usize,
    next_series: f64,
    dt: f64,
    dt_min: f64,
    dt_max: f64,
    broken: Broken,
    last_rebuilds: u64,
    /// Uniform drying: the factor s of the free particles' radii now (r = r0 s). Each step
    /// sets the radii of the next one (`StepParams::next_radius_factor`), so after a step
    /// they match the world's clock and the serial pass over them is skipped.
    radius_factor: Option<f64>,
    /// Steps to take one at a time before the next block (after a block was undone).
    plain_steps: usize,
    /// Reused buffers of `advance_block`: the planned steps, what their records need, and
    /// the breaks inside a block.
    block_steps: Vec<BlockStep>,
    block_records: Vec<StepRecord>,
    block_breaks: Vec<BlockBreak>,
    started: Instant,
    stage_started: Instant,
}

/// What a micro-crack record of one step of a block needs (`micro_crack`).
#[derive(Debug, Clone, Copy)]
struct StepRecord {
    w: f64,
    radius_factor: f64,
    /// The world's clock after the step.
    time_after: f64,
}

/// Uniform drying at one water content (`Desiccation::uniform_state`).
#[derive(Debug, Clone, Copy)]
struct UniformState {
    /// Radius factor s (r = r0 s).
    s: f64,
    /// Bond stiffness Ec (Pa) and soil-soil strength Tn (N).
    ec: f64,
    tn: f64,
    scale: MassScale,
}

impl<'a> Desiccation<'a> {
    /// Prepares the sample (deposition, bonding); drying starts at `drying.w_initial_pct`.
    pub fn new(scene: &'a Scene, ctrl: &Control) -> Result<Self, EngineError> {
        let started = Instant::now();
        let prepared = prepare(scene, desiccation_spec(scene), ctrl)?;
        Ok(Self::from_prepared(scene, prepared, started))
    }

    /// Starts drying a sample prepared for `scene` (by [`prepare`] or
    /// [`crate::sample::finish`]); `started` is when the case began.
    pub fn from_prepared(scene: &'a Scene, prepared: Prepared, started: Instant) -> Self {
        let mat = Material::new(scene);
        let spec = desiccation_spec(scene);
        let Prepared {
            mut world,
            stepper,
            info,
            reused,
            ..
        } = prepared;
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
            world.particles.w = vec![mat.w0; world.particles.len()];
            s.iter().map(|&sk| c * (1.0 + grad * sk)).collect()
        } else {
            Vec::new()
        };
        let mut snapshot_targets: Vec<f64> = scene.numerics.snapshot_w_pct.clone();
        snapshot_targets.sort_by(|a, b| b.total_cmp(a));
        snapshot_targets.dedup();
        Desiccation {
            scene,
            layers: Layers::new(&world, info.mean_radius_m),
            v_bound: speed_bound(scene, spec.length.max(spec.height)),
            rho0: mat.density(mat.w0),
            w: mat.w0,
            next_series: mat.w0,
            mat,
            world,
            stepper,
            info,
            packing_reused: reused,
            rates,
            log: Vec::new(),
            series: Vec::new(),
            snapshots: Vec::new(),
            snapshot_targets,
            next_snapshot: 0,
            dt: 0.0,
            dt_min: f64::INFINITY,
            dt_max: 0.0,
            broken: Broken::default(),
            last_rebuilds: u64::MAX,
            radius_factor: None,
            plain_steps: 0,
            block_steps: Vec::new(),
            block_records: Vec::new(),
            block_breaks: Vec::new(),
            started,
            stage_started: Instant::now(),
        }
    }

    /// Mean water content now, %.
    pub fn w(&self) -> f64 {
        self.w
    }

    /// Mean water content at `time`, % (the drying schedule, down to the final one).
    fn w_at(&self, time: f64) -> f64 {
        let rate = self.scene.drying.rate_pct_per_s * self.scene.numerics.drying_speedup;
        (self.mat.w0 - rate * time).max(self.mat.wf)
    }

    /// Updates the water-content-dependent state, records what is due, and takes one
    /// step, **or several** (a time-skewed block, `Stepper::step_block`) where they give the
    /// same bits faster: a caller that looks at the state after every step must use
    /// [`Self::advance_until`]. Returns false (without stepping) once the final water
    /// content is reached.
    pub fn advance(&mut self) -> Result<bool, EngineError> {
        self.advance_until(u64::MAX)
    }

    /// As [`Self::advance`], never beyond step `last_step`: the world's step count after the
    /// call is at most `last_step` (`advance_until(world.step + 1)` takes exactly one step).
    /// Does nothing, and returns true, if the count is already there.
    pub fn advance_until(&mut self, last_step: u64) -> Result<bool, EngineError> {
        if self.world.step >= last_step {
            return Ok(true);
        }
        let w = self.w_at(self.world.time);
        self.w = w;
        let n_free = self.world.particles.n_free;
        // Shrinkage (Eq. 8) and density (Eq. 11) follow the water content. Uniform drying
        // scales all masses alike, so one factor replaces per-particle updates.
        let (uniform, scale) = if self.rates.is_empty() {
            let u = self.uniform_state(w);
            if self.radius_factor != Some(u.s) {
                let parts = &mut self.world.particles;
                for k in 0..n_free {
                    parts.radius[k] = parts.r0[k] * u.s;
                }
                self.radius_factor = Some(u.s);
            }
            let strength = Strength::Uniform { ec: u.ec, tn: u.tn };
            (Some(strength), u.scale)
        } else {
            self.update_particles_for_gradient();
            (None, MassScale::ONE)
        };
        let strength = uniform.unwrap_or(Strength::PerParticle(&self.mat));

        if w <= self.next_series + 1e-12 {
            let row = series_row(&self.world, &self.layers, w, self.dt, &self.broken, scale);
            self.series.push(row);
            // Step from the target, not from the sampled w (always a little below it), so
            // the sampling does not drift.
            let interval = self.scene.numerics.series_interval_pct;
            while self.next_series >= w - 1e-12 {
                self.next_series -= interval;
            }
        }
        while self.next_snapshot < self.snapshot_targets.len()
            && w <= self.snapshot_targets[self.next_snapshot] + 1e-12
        {
            self.snapshots.push(snapshot(&self.world, w));
            self.next_snapshot += 1;
        }
        if w <= self.mat.wf {
            // The end of drying is always in the series.
            if self.series.last().is_none_or(|r| r.step != self.world.step) {
                let row = series_row(&self.world, &self.layers, w, self.dt, &self.broken, scale);
                self.series.push(row);
            }
            return Ok(false);
        }
        if self.world.step >= self.scene.numerics.max_steps {
            return Err(EngineError::StepLimit(self.world.step));
        }
        // The critical step shrinks as Ec grows and masses fall; re-estimate it regularly
        // and after every neighbour rebuild.
        if self.world.step.is_multiple_of(100) || self.stepper.rebuilds != self.last_rebuilds {
            self.stepper.ensure_neighbours(&mut self.world);
            self.last_rebuilds = self.stepper.rebuilds;
            self.dt = self.scene.numerics.dt_safety
                * self.stepper.critical_dt(&mut self.world, strength, scale);
            self.dt_min = self.dt_min.min(self.dt);
            self.dt_max = self.dt_max.max(self.dt);
        }
        if self.plain_steps == 0 && self.radius_factor.is_some() && self.advance_block(w, last_step)
        {
            return Ok(true);
        }
        self.plain_steps = self.plain_steps.saturating_sub(1);
        let strength = uniform.unwrap_or(Strength::PerParticle(&self.mat));
        // Uniform drying: the radius factor of this step, and of the next from the clock as
        // the next call computes it (the step adds dt to the time), so the same bits.
        let step_radius_factor = self.radius_factor;
        let next_radius_factor = step_radius_factor
            .map(|_| self.mat.radius_factor(self.w_at(self.world.time + self.dt)));
        let params = StepParams {
            dt: self.dt,
            damping: self.scene.numerics.damping,
            strength,
            v_bound: self.v_bound,
            scale,
            next_radius_factor,
        };
        let stepped = self.stepper.step(&mut self.world, &params);
        self.radius_factor = stepped.as_ref().ok().and(next_radius_factor);
        let report = stepped.map_err(|f| EngineError::unstable(&self.world, w, f.to_string()))?;
        if report.breaks > 0 {
            log_breaks(
                &mut self.world,
                w,
                step_radius_factor,
                &mut self.log,
                &mut self.broken,
            );
        }
        Ok(true)
    }

    /// Uniform drying at water content `w`: the radius factor s, the bonds' Ec and Tn, and
    /// the factors on the stored masses (density times area, relative to the start).
    fn uniform_state(&self, w: f64) -> UniformState {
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

    /// Evaporation gradient: each particle's water content, radius and masses at the
    /// world's time.
    fn update_particles_for_gradient(&mut self) {
        let mat = &self.mat;
        let parts = &mut self.world.particles;
        let (ms, g) = (
            self.scene.numerics.mass_scaling,
            self.scene.numerics.gravity,
        );
        // In parallel: two exponentials per particle per step make this loop as long
        // as the contact kernel. Each particle's values depend on its own inputs only.
        let time = self.world.time;
        let n = self.rates.len();
        self.rates
            .par_iter()
            .zip(&parts.r0[..n])
            .zip(&mut parts.w[..n])
            .zip(&mut parts.radius[..n])
            .zip(&mut parts.inv_mass[..n])
            .zip(&mut parts.inv_inertia[..n])
            .zip(&mut parts.weight[..n])
            .with_min_len(1024)
            .for_each(
                |((((((&rk, &r0), w), radius), inv_mass), inv_inertia), weight)| {
                    let wk = mat.w0 - rk * time;
                    let r = r0 * mat.radius_factor(wk);
                    let m = mat.density(wk) * std::f64::consts::PI * r * r;
                    *w = wk;
                    *radius = r;
                    *inv_mass = 1.0 / (m * ms);
                    *inv_inertia = 2.0 / (m * r * r * ms);
                    *weight = m * g;
                },
            );
    }

    /// Under uniform drying, takes the steps from this one (whose water content is `w`,
    /// whose records are done and whose dt is set) up to, not including, the next step
    /// that has something else to do: a record (series row, snapshot, the end), a dt
    /// estimate, the step limit or `last_step`; at most `Stepper::block_steps`. Each
    /// step's values are computed as `advance` computes them, from the same clock. Returns
    /// false, with the world unchanged, if there is no room for two steps or the block was
    /// undone (then the next `plain_steps` steps are taken one at a time).
    fn advance_block(&mut self, w: f64, last_step: u64) -> bool {
        let most = self.stepper.block_steps(&self.world);
        let (dt, step0) = (self.dt, self.world.step);
        let (mut steps, mut records) = (
            std::mem::take(&mut self.block_steps),
            std::mem::take(&mut self.block_records),
        );
        steps.clear();
        records.clear();
        let mut time = self.world.time;
        let mut w_s = w;
        while steps.len() < most {
            let step = step0 + steps.len() as u64;
            if !steps.is_empty() {
                let due_snapshot = self.next_snapshot < self.snapshot_targets.len()
                    && w_s <= self.snapshot_targets[self.next_snapshot] + 1e-12;
                if w_s <= self.next_series + 1e-12
                    || due_snapshot
                    || w_s <= self.mat.wf
                    || step >= self.scene.numerics.max_steps
                    || step.is_multiple_of(100)
                {
                    break;
                }
            }
            if step >= last_step {
                break;
            }
            let u = self.uniform_state(w_s);
            let next_time = time + dt;
            steps.push(BlockStep {
                ec: u.ec,
                tn: u.tn,
                scale: u.scale,
                next_radius_factor: self.mat.radius_factor(self.w_at(next_time)),
            });
            records.push(StepRecord {
                w: w_s,
                radius_factor: u.s,
                time_after: next_time,
            });
            time = next_time;
            w_s = self.w_at(time);
        }
        let done = steps.len() >= 2 && self.run_block(&steps, &records);
        (self.block_steps, self.block_records) = (steps, records);
        done
    }

    /// Runs the planned block; logs its breaks. False if it was undone.
    fn run_block(&mut self, steps: &[BlockStep], records: &[StepRecord]) -> bool {
        let common = BlockCommon {
            dt: self.dt,
            damping: self.scene.numerics.damping,
            v_bound: self.v_bound,
        };
        let mut broke = std::mem::take(&mut self.block_breaks);
        broke.clear();
        let outcome = self
            .stepper
            .step_block(&mut self.world, common, steps, &mut broke);
        let done = match outcome {
            BlockOutcome::Undone { plain_steps } => {
                self.plain_steps = plain_steps;
                false
            }
            BlockOutcome::Done { breaks } => {
                for b in &broke {
                    let r = &records[b.step];
                    self.log.push(micro_crack(
                        &self.world.particles,
                        &b.contact,
                        (b.pos_i, b.pos_j),
                        Some(r.radius_factor),
                        r.w,
                        r.time_after,
                    ));
                    self.broken.count(&b.contact);
                }
                let (last, last_step) = (
                    records.last().expect("a block has steps"),
                    steps.last().expect("a block has steps"),
                );
                self.w = last.w;
                self.radius_factor = Some(last_step.next_radius_factor);
                if breaks > 0 {
                    log_breaks(
                        &mut self.world,
                        last.w,
                        Some(last.radius_factor),
                        &mut self.log,
                        &mut self.broken,
                    );
                }
                true
            }
        };
        self.block_breaks = broke;
        done
    }

    /// The outcome, with a final snapshot.
    pub fn finish(mut self) -> Outcome {
        if self
            .snapshots
            .last()
            .is_none_or(|s| s.step != self.world.step)
        {
            self.snapshots.push(snapshot(&self.world, self.w));
        }
        let stage_seconds = self.stage_started.elapsed().as_secs_f64();
        Outcome {
            packing: self.info,
            cost: Cost {
                packing_reused: self.packing_reused,
                ..cost(
                    &self.world,
                    &self.stepper,
                    &self.info,
                    self.dt_min,
                    self.dt_max,
                    self.started,
                    stage_seconds,
                )
            },
            microcracks: self.log,
            series: self.series,
            snapshots: self.snapshots,
            w_final_pct: self.w,
            tensile: None,
        }
    }
}

fn cost(
    world: &World,
    stepper: &Stepper,
    info: &PackingInfo,
    dt_min: f64,
    dt_max: f64,
    started: Instant,
    stage_seconds: f64,
) -> Cost {
    Cost {
        particles: world.particles.len() as u32,
        bonds: info.bonds,
        steps: world.step,
        dt_min_s: if dt_min.is_finite() { dt_min } else { 0.0 },
        dt_max_s: dt_max,
        wall_seconds: started.elapsed().as_secs_f64(),
        stage_seconds,
        particle_steps_per_s: world.particles.n_free as f64 * world.step as f64
            / stage_seconds.max(1e-9),
        neighbour_rebuilds: stepper.rebuilds,
        threads: rayon::current_num_threads() as u32,
        rebuild_seconds: stepper.stats.rebuild_s,
        contact_seconds: stepper.stats.contacts_s,
        wall_force_seconds: stepper.stats.walls_s,
        integrate_seconds: stepper.stats.integrate_s,
        block_seconds: stepper.stats.blocks_s,
        packing_reused: false,
    }
}

/// Counts of broken bonds so far.
#[derive(Debug, Clone, Default)]
struct Broken {
    all: u64,
    base: u64,
}

impl Broken {
    fn count(&mut self, c: &Contact) {
        self.all += 1;
        self.base += c.soil_base as u64;
    }
}

/// The mode of a bond that just broke, from its JUST_BROKE bits.
fn break_mode(state: u8) -> BreakMode {
    if state & JUST_BROKE_TENSION != 0 {
        BreakMode::Tension
    } else {
        BreakMode::Shear
    }
}

/// The radius particle `k` had in a step whose uniform radius factor was
/// `step_radius_factor` (see `log_breaks`).
fn step_radius(parts: &Particles, k: usize, step_radius_factor: Option<f64>) -> f64 {
    match step_radius_factor {
        Some(s) if k < parts.n_free => parts.r0[k] * s,
        _ => parts.radius[k],
    }
}

/// Particle `k`'s water content: its own under a gradient, else the mean `w`.
fn water_of(parts: &Particles, k: usize, w: f64) -> f64 {
    parts.w.get(k).copied().unwrap_or(w)
}

/// The micro-crack of ball-ball bond `c` that just broke, at the end of its step (time
/// `time`, mean water content `w`): its particles at `pos` (i's, j's), with the radii
/// that step used (`step_radius_factor`: see `log_breaks`).
fn micro_crack(
    parts: &Particles,
    c: &Contact,
    (pos_i, pos_j): (DVec2, DVec2),
    step_radius_factor: Option<f64>,
    w: f64,
    time: f64,
) -> MicroCrack {
    let radius = |k: usize| step_radius(parts, k, step_radius_factor);
    let w_of = |k: usize| water_of(parts, k, w);
    let (i, j) = (c.i as usize, c.j as usize);
    let d = pos_j - pos_i;
    let dist = d.length();
    let n = d / dist;
    let (ri, rj) = (radius(i), radius(j));
    let gap = dist - ri - rj;
    let point = pos_i + n * (ri + 0.5 * gap);
    let w_bond = if c.soil_base {
        if parts.is_base[i] { w_of(j) } else { w_of(i) }
    } else {
        0.5 * (w_of(i) + w_of(j))
    };
    MicroCrack {
        time_s: time,
        w_pct: w,
        w_bond_pct: w_bond,
        x_m: point.x,
        y_m: point.y,
        bond_angle_rad: n.y.atan2(n.x),
        mode: break_mode(c.state),
        kind: c.kind(),
        i: c.i,
        j: c.j,
    }
}

/// Moves the bonds that broke in the last step into the micro-crack log, at the geometry
/// of its end: the positions it reached and the radii it used. `step_radius_factor` is
/// that step's s if the drying is uniform (the step has already set the free particles'
/// radii for the next one).
fn log_breaks(
    world: &mut World,
    w: f64,
    step_radius_factor: Option<f64>,
    log: &mut Vec<MicroCrack>,
    broken: &mut Broken,
) {
    let parts = &world.particles;
    let just = JUST_BROKE_TENSION | JUST_BROKE_SHEAR;
    for c in world.contacts.iter_mut().filter(|c| c.state & just != 0) {
        let pos = (parts.pos[c.i as usize], parts.pos[c.j as usize]);
        log.push(micro_crack(
            parts,
            c,
            pos,
            step_radius_factor,
            w,
            world.time,
        ));
        broken.count(c);
        c.state &= STATE_MASK;
    }
    let radius = |k: usize| step_radius(parts, k, step_radius_factor);
    let w_of = |k: usize| water_of(parts, k, w);
    for wc in world
        .wall_contacts
        .iter_mut()
        .filter(|c| c.state & just != 0)
    {
        let wall = &world.walls[wc.wall as usize];
        let k = wc.p as usize;
        let point = parts.pos[k] - wall.normal * radius(k);
        let kind = wall.kind();
        log.push(MicroCrack {
            time_s: world.time,
            w_pct: w,
            w_bond_pct: w_of(k),
            x_m: point.x,
            y_m: point.y,
            bond_angle_rad: wall.normal.y.atan2(wall.normal.x),
            mode: break_mode(wc.state),
            kind,
            i: wc.p,
            j: wall.id as u32,
        });
        broken.all += 1;
        broken.base += (kind == LinkKind::SoilBase) as u64;
        wc.state &= STATE_MASK;
    }
}

/// The soil particles of the bottom and top layers (two mean radii thick) at the start of
/// drying, with their initial x, for the layers' horizontal strains.
#[derive(Debug, Clone)]
struct Layers {
    bottom: Vec<(u32, f64)>,
    top: Vec<(u32, f64)>,
}

impl Layers {
    fn new(world: &World, mean_r: f64) -> Self {
        let parts = &world.particles;
        let soil = || (0..parts.len()).filter(|&k| !parts.is_base[k]);
        let y_top = soil()
            .map(|k| parts.pos[k].y)
            .fold(f64::NEG_INFINITY, f64::max);
        let y_bot = soil().map(|k| parts.pos[k].y).fold(f64::INFINITY, f64::min);
        let pick = |keep: &dyn Fn(f64) -> bool| -> Vec<(u32, f64)> {
            soil()
                .filter(|&k| keep(parts.pos[k].y))
                .map(|k| (k as u32, parts.pos[k].x))
                .collect()
        };
        Layers {
            bottom: pick(&|y| y < y_bot + 2.0 * mean_r),
            top: pick(&|y| y > y_top - 2.0 * mean_r),
        }
    }
}

/// Horizontal strain of a layer: the least-squares slope of current x against initial x,
/// minus one. Unlike the span between the outermost particles it is not thrown by one
/// particle rolling off a corner; a crack's opening counts as the layer's extension.
fn layer_strain(world: &World, layer: &[(u32, f64)]) -> f64 {
    let n = layer.len() as f64;
    if layer.len() < 2 {
        return 0.0;
    }
    let pos = &world.particles.pos;
    let mean0 = layer.iter().map(|e| e.1).sum::<f64>() / n;
    let mean = layer.iter().map(|e| pos[e.0 as usize].x).sum::<f64>() / n;
    let (mut sxy, mut sxx) = (0.0, 0.0);
    for &(k, x0) in layer {
        sxy += (x0 - mean0) * (pos[k as usize].x - mean);
        sxx += (x0 - mean0) * (x0 - mean0);
    }
    sxy / sxx - 1.0
}

fn series_row(
    world: &World,
    layers: &Layers,
    w: f64,
    dt: f64,
    broken: &Broken,
    scale: MassScale,
) -> SeriesRow {
    let p = &world.particles;
    let mut ke = 0.0;
    let mut rsum = 0.0;
    let mut n_soil = 0usize;
    for k in 0..p.len() {
        if p.is_base[k] {
            continue;
        }
        rsum += p.radius[k];
        n_soil += 1;
        if k < p.n_free {
            // Kinetic energy with the inertial (possibly scaled) mass.
            let m = 1.0 / (p.inv_mass[k] * scale.inv_mass);
            let i = 1.0 / (p.inv_inertia[k] * scale.inv_inertia);
            ke += 0.5 * m * p.vel[k].length_squared() + 0.5 * i * p.omega[k] * p.omega[k];
        }
    }
    let max_tension = world
        .contacts
        .iter()
        .filter(|c| c.base_state() == BONDED)
        .map(|c| c.fnorm)
        .fold(0.0, f64::max);
    SeriesRow {
        w_pct: w,
        time_s: world.time,
        step: world.step,
        bonds_broken: broken.all,
        base_bonds_broken: broken.base,
        kinetic_energy_j: ke,
        max_bond_tension_n: max_tension,
        mean_radius_m: rsum / n_soil.max(1) as f64,
        bottom_strain: layer_strain(world, &layers.bottom),
        top_strain: layer_strain(world, &layers.top),
        dt_s: dt,
    }
}

/// Particles and links (intact and broken bonds, touching contacts) with their forces.
fn snapshot(world: &World, w: f64) -> Snapshot {
    let p = &world.particles;
    let particles = (0..p.len())
        .map(|k| ParticleState {
            id: k as u32,
            x_m: p.pos[k].x,
            y_m: p.pos[k].y,
            radius_m: p.radius[k],
            vx_m_s: p.vel[k].x,
            vy_m_s: p.vel[k].y,
            fixed: k >= p.n_free,
        })
        .collect();
    let mut links = Vec::new();
    for c in &world.contacts {
        let state = match c.base_state() {
            BONDED => LinkState::Bonded,
            BROKEN => LinkState::Broken,
            _ if c.fnorm != 0.0 => LinkState::Contact,
            _ => continue,
        };
        let (i, j) = (c.i as usize, c.j as usize);
        let gap = (p.pos[j] - p.pos[i]).length() - p.radius[i] - p.radius[j];
        links.push(LinkSnapshot {
            i: c.i,
            j: c.j,
            kind: c.kind(),
            state,
            normal_force_n: c.fnorm,
            shear_force_n: c.fs,
            gap_m: gap,
        });
    }
    for wc in &world.wall_contacts {
        let state = match wc.state & STATE_MASK {
            BONDED => LinkState::Bonded,
            BROKEN => LinkState::Broken,
            NEVER if wc.fnorm != 0.0 => LinkState::Contact,
            _ => continue,
        };
        let wall = &world.walls[wc.wall as usize];
        let k = wc.p as usize;
        links.push(LinkSnapshot {
            i: wc.p,
            j: wall.id as u32,
            kind: wall.kind(),
            state,
            normal_force_n: wc.fnorm,
            shear_force_n: wc.fs,
            gap_m: (p.pos[k] - wall.point).dot(wall.normal) - p.radius[k],
        });
    }
    Snapshot {
        w_pct: w,
        time_s: world.time,
        step: world.step,
        particles,
        links,
    }
}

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
fn tensile_test(scene: &Scene, ctrl: &Control) -> Result<Outcome, EngineError> {
    let started = Instant::now();
    let prepared = prepare(scene, tensile_spec(scene), ctrl)?;
    pull(scene, prepared, ctrl, started)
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
    let grip = t.grip_mm * 1e-3;
    let Prepared {
        mut world,
        mut stepper,
        info,
        right_grip_start,
        reused,
    } = prepared;
    let stage_started = Instant::now();
    let w = scene.drying.w_initial_pct;
    let gauge = length - 2.0 * grip;
    let speed = t.strain_rate_per_s * gauge;
    {
        let parts = &mut world.particles;
        let n = parts.len();
        let rho = mat.density(w);
        parts.set_masses(&|_| rho, scene.numerics.mass_scaling, 0.0);
        for k in parts.n_free..n {
            parts.vel[k] = if k < right_grip_start {
                DVec2::new(-0.5 * speed, 0.0)
            } else {
                DVec2::new(0.5 * speed, 0.0)
            };
        }
    }
    let strength = Strength::Uniform {
        ec: mat.ec(w),
        tn: mat.tn(w),
    };
    let v_bound = speed_bound(scene, length.max(width)) + speed;
    let mut log = Vec::new();
    let mut broken = Broken::default();
    let mut curve: Vec<(f64, f64)> = vec![(0.0, 0.0)];
    let (mut peak, mut strain_at_peak) = (0.0f64, 0.0);
    let (mut dt, mut dt_min, mut dt_max) = (0.0, f64::INFINITY, 0.0f64);
    let mut last_rebuilds = u64::MAX;
    let strain_step = 2e-5;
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
            log_breaks(&mut world, w, None, &mut log, &mut broken);
        }
        let strain = speed * world.time / gauge;
        if strain >= curve.last().map_or(0.0, |c| c.0) + strain_step {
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
                ctrl.report(Stage::Loading, strain / t.max_strain, w, &world, broken.all);
            }
            // Failure: bonds have broken and the stress has dropped well below its peak
            // (the start of the curve is noisy, so a drop alone is not failure).
            let failed = broken.all > 0
                && strain > strain_at_peak
                && stress_kpa < t.stop_fraction_of_peak * peak;
            if failed || strain >= t.max_strain {
                break;
            }
        }
    }
    // Modulus: least-squares slope (with intercept) of the pre-peak curve between 10 % and
    // 50 % of the peak stress. The first points lag while the load spreads from the grips
    // into the specimen, so a line through the origin would read low.
    let linear: Vec<(f64, f64)> = curve
        .iter()
        .copied()
        .filter(|c| c.0 <= strain_at_peak && c.1 >= 0.1 * peak && c.1 <= 0.5 * peak)
        .collect();
    let e_mpa = slope(&linear) / 1e3;
    let final_snapshot = snapshot(&world, w);
    let stage_seconds = stage_started.elapsed().as_secs_f64();
    Ok(Outcome {
        packing: info,
        microcracks: log,
        series: Vec::new(),
        snapshots: vec![final_snapshot],
        cost: Cost {
            packing_reused: reused,
            ..cost(
                &world,
                &stepper,
                &info,
                dt_min,
                dt_max,
                started,
                stage_seconds,
            )
        },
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
