//! The block planner of a drying: from a step whose records are done and whose dt is
//! set, it plans the steps up to, not including, the next one that has something else to
//! do (a record, by asking the recorders; the end, the step limit or a dt estimate, by
//! asking the state; the caller's last step), at most `Stepper::block_steps`, and takes
//! them as one time-skewed block (`Stepper::step_block`). Each step's values are computed
//! as a plain step computes them, from the same clock, so the bits are those of single
//! steps.

use super::recorders::Recorders;
use super::state::State;
use crate::step::{BlockBreak, BlockOutcome, BlockStep, Stepper, UniformStep};
use crate::world::World;

/// The planner's reused buffers: the planned steps, what their records need, and the
/// breaks inside a block; and how many steps must be taken one at a time first.
#[derive(Debug, Clone, Default)]
pub(super) struct Planner {
    /// Steps to take one at a time before the next block (after a block was undone).
    plain_steps: usize,
    steps: Vec<BlockStep>,
    records: Vec<StepRecord>,
    breaks: Vec<BlockBreak>,
}

/// What a micro-crack of one step of a block needs (`CrackLog::bond_broke`).
#[derive(Debug, Clone, Copy)]
struct StepRecord {
    w: f64,
    /// Uniform drying: the step's radius factor (`None` under a gradient).
    radius_factor: Option<f64>,
    /// The world's clock at the step and after it.
    time: f64,
    time_after: f64,
}

impl Planner {
    /// Takes a block of steps from this one, never beyond step `last_step`, and logs its
    /// breaks. Returns false, with the world unchanged, if the steps since an undone block are not yet taken, there is no room for two steps or the
    /// block was undone: the caller then takes one plain step.
    pub fn advance(
        &mut self,
        world: &mut World,
        stepper: &mut Stepper,
        state: &mut State,
        recorders: &mut Recorders,
        last_step: u64,
    ) -> bool {
        self.steps.clear();
        self.records.clear();
        let gradient = state.gradient_at(world.time).is_some();
        if self.plain_steps == 0 && (state.radius_factor.is_some() || gradient) {
            let most = stepper.block_steps(world);
            let (mut time, mut w) = (world.time, state.w);
            while self.steps.len() < most {
                let step = world.step + self.steps.len() as u64;
                let first = self.steps.is_empty();
                if step >= last_step || (!first && (recorders.due(w) || state.due(step, w))) {
                    break;
                }
                let next_time = time + state.dt;
                // Under a gradient the step's laws are each particle's, from its time.
                let u = (!gradient).then(|| state.uniform(w));
                self.steps.push(BlockStep {
                    time,
                    uniform: u.map(|u| UniformStep {
                        ec: u.ec,
                        tn: u.tn,
                        scale: u.scale,
                        next_radius_factor: state.mat.radius_factor(state.w_at(next_time)),
                    }),
                });
                self.records.push(StepRecord {
                    w,
                    radius_factor: u.map(|u| u.s),
                    time,
                    time_after: next_time,
                });
                time = next_time;
                w = state.w_at(time);
            }
        }
        let done = self.steps.len() >= 2 && self.run(world, stepper, state, recorders);
        if !done {
            self.plain_steps = self.plain_steps.saturating_sub(1);
        }
        done
    }

    /// Runs the planned block; logs its breaks. False if it was undone.
    fn run(
        &mut self,
        world: &mut World,
        stepper: &mut Stepper,
        state: &mut State,
        recorders: &mut Recorders,
    ) -> bool {
        self.breaks.clear();
        let outcome =
            stepper.step_block(world, state.block_common(), &self.steps, &mut self.breaks);
        let breaks = match outcome {
            BlockOutcome::Undone { plain_steps } => {
                self.plain_steps = plain_steps;
                return false;
            }
            BlockOutcome::Done { breaks } => breaks,
        };
        let cracks = &mut recorders.cracks;
        let radii = |r: &StepRecord| state.step_radii(r.radius_factor, r.time);
        for b in &self.breaks {
            let (r, pos) = (&self.records[b.step], (b.pos_i, b.pos_j));
            cracks.bond_broke(
                &world.particles,
                &b.contact,
                pos,
                radii(r),
                r.w,
                r.time_after,
            );
        }
        let (last, last_step) = (
            self.records.last().expect("a block has steps"),
            self.steps.last().expect("a block has steps"),
        );
        if breaks > 0 {
            cracks.log_step(world, last.w, radii(last));
        }
        state.w = last.w;
        if let Some(u) = last_step.uniform {
            state.radius_factor = Some(u.next_radius_factor);
        }
        true
    }
}
