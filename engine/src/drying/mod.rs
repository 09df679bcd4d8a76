//! The drying driver: a desiccation case from its prepared sample to its outcome, in three
//! parts beside the world and its stepper:
//! - `state`: the water content on the schedule and what follows it (radii, masses, bond
//!   laws), the time step, one plain step;
//! - `recorders`: the time series, the snapshots and the micro-crack log, which observe
//!   the steps and say at which water content their next record is due;
//! - `planner`: takes the steps up to the next one the recorders or the state must see as
//!   one time-skewed block.
//!
//! Each `advance` runs them in this order: the state follows the clock; the recorders take
//! what is due (and the end); the state re-estimates dt if due; the planner takes a block,
//! or the state one step; the crack log records the breaks. Like the whole engine, it does
//! no I/O.

mod planner;
mod recorders;
mod state;

use std::time::Instant;

pub(crate) use recorders::{CrackLog, Masses, StepRadii, cost, peer_records, snapshot};
pub use state::{DT_EVERY, speed_bound};

use crate::control::{Control, EngineError, Stage};
use crate::outcome::{Outcome, PackingInfo};
use crate::sample::{Bottom, Prepared, SampleSpec, prepare};
use crate::scene::{BaseLayout, Scene, SideWalls};
use crate::step::Stepper;
use crate::world::World;
use planner::Planner;
use recorders::Recorders;
use state::State;

/// Dries a desiccation scene, reporting progress and watching the cancel flag.
pub(crate) fn dry(scene: &Scene, ctrl: &Control) -> Result<Outcome, EngineError> {
    let mut d = Desiccation::new(scene, ctrl)?;
    let mut reported = 0;
    while d.advance()? {
        // Every thousand steps, counted so that a call taking several steps cannot skip one.
        if d.world.step / 1000 != reported {
            reported = d.world.step / 1000;
            ctrl.check_cancel()?;
            let (mat, w) = (&d.state.mat, d.state.w);
            let f = (mat.w0 - w) / (mat.w0 - mat.wf);
            let broken = d.recorders.cracks.broken.all;
            ctrl.report(Stage::Drying, f, w, &d.world, broken);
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
        bottom: match scene.base.layout {
            BaseLayout::SettledLayer => Bottom::SettledLayer,
            BaseLayout::Row if rb > 0.0 => Bottom::Particles {
                radius: rb,
                gap: scene.base.gap_ratio * rb,
            },
            BaseLayout::Row => Bottom::Wall,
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
    /// Between two calls of `advance` the radii are those of the world's clock: each step
    /// sets them for the next one (under a gradient with the particles' law factors, kept in
    /// the stepper).
    pub world: World,
    pub stepper: Stepper,
    state: State<'a>,
    recorders: Recorders,
    planner: Planner,
    info: PackingInfo,
    packing_reused: bool,
    started: Instant,
    stage_started: Instant,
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
        let Prepared {
            mut world,
            mut stepper,
            info,
            reused,
            ..
        } = prepared;
        stepper.left_below = Some(floor_of_the_sample(&world, info.mean_radius_m));
        Desiccation {
            state: State::new(scene, &mut world, &desiccation_spec(scene)),
            recorders: Recorders::new(scene, &world, info.mean_radius_m),
            planner: Planner::default(),
            world,
            stepper,
            info,
            packing_reused: reused,
            started,
            stage_started: Instant::now(),
        }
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
        let (world, stepper) = (&mut self.world, &mut self.stepper);
        let now = self.state.follow_clock(world);
        let (w, dt) = (self.state.w, self.state.dt);
        let end = w <= self.state.mat.wf;
        let masses = match self.state.gradient_at(world.time) {
            Some(g) => Masses::Gradient(g),
            None => Masses::Scaled(now.scale),
        };
        self.recorders.record(world, w, dt, masses, end);
        if end {
            return Ok(false);
        }
        if world.step >= self.state.scene.numerics.max_steps {
            return Err(EngineError::StepLimit(world.step));
        }
        let (state, recorders, planner) = (&mut self.state, &mut self.recorders, &mut self.planner);
        state.update_dt(world, stepper, now);
        if planner.advance(world, stepper, state, recorders, last_step) {
            return Ok(true);
        }
        let step_time = world.time;
        let (report, step_radius_factor) = state.step(world, stepper, now)?;
        if report.breaks > 0 {
            let radii = state.step_radii(step_radius_factor, step_time);
            recorders.cracks.log_step(world, w, radii);
        }
        Ok(true)
    }

    /// The outcome, with a final snapshot.
    pub fn finish(self) -> Outcome {
        let (microcracks, series, snapshots) = self.recorders.finish(&self.world, self.state.w);
        let dt = (self.state.dt_min, self.state.dt_max);
        let (info, reused) = (self.info, self.packing_reused);
        Outcome {
            packing: info,
            cost: cost(
                &self.world,
                &self.stepper,
                &info,
                reused,
                dt,
                self.started,
                self.stage_started,
            ),
            microcracks,
            series,
            snapshots,
            w_final_pct: self.state.w,
            tensile: None,
        }
    }
}

/// The height below which a free particle has left the sample (`Stepper::left_below`): the
/// crack analysis's margin, `cracks::LEFT_MARGIN_DIAMETERS` mean diameters D (the packing's,
/// as there), below the base's lowest point (y = 0 on a flat base), so that a particle that
/// has left by this rule is one the analysis leaves out of the geometry. A corner particle
/// thrown off the end of the base falls for the rest of the run; without this it moved half a
/// Verlet skin every few steps, and case 213 of the radial ablation (engine 0.3.1) rebuilt its
/// neighbour list 175,862 times instead of about 2,000.
fn floor_of_the_sample(world: &World, mean_radius: f64) -> f64 {
    let parts = &world.particles;
    let base_bottom = (parts.n_free..parts.len())
        .map(|k| parts.pos[k].y - parts.radius[k])
        .fold(0.0, f64::min);
    base_bottom - crate::cracks::LEFT_MARGIN_DIAMETERS * 2.0 * mean_radius
}
