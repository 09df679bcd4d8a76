//! Exact cases: a start state stepped with a fixed time step and the scene's laws, every
//! free particle and every bond or touching contact recorded after every step. Another
//! code given the same case must give the same numbers to round-off; where it does not,
//! the step that differs first points at the cause.
//!
//! The step is the engine's own (`Stepper::step`); what the drying driver adds around it
//! is written out here in its simplest form: at the start of each step the water content
//! of the clock, the radii and masses that follow it, and one Ec and Tn for every bond.
//! The time step is fixed (the drivers re-estimate it), so that both codes step alike.

use glam::DVec2;
use serde::{Deserialize, Serialize};

use super::{ExchangeError, StartState};
use crate::laws::Material;
use crate::outcome::LinkState;
use crate::step::{MassScale, StepParams, Stepper, Strength};
use crate::world::{BONDED, BROKEN, STATE_MASK};

/// A start state and how to step it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExactCase {
    pub name: String,
    /// What the case checks, and the numbers a hand derivation gives.
    pub description: String,
    pub protocol: Protocol,
    pub start: StartState,
}

/// How an exact case is stepped.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Protocol {
    /// The fixed time step, s.
    pub dt_s: f64,
    pub steps: u64,
    /// Dry on the scene's schedule (uniform drying): each step starts at w(t) with its
    /// radii, masses, Ec and Tn. Otherwise the laws stay at the initial water content.
    pub drying: bool,
    /// Velocities given to kinematic particles (grips, base) at the start of a step.
    #[serde(default)]
    pub moves: Vec<Move>,
    /// Record every this many steps (1: every step).
    pub record_every: u64,
}

/// From step `at_step` on, kinematic particle `particle` moves at (vx, vy) m/s.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Move {
    pub at_step: u64,
    pub particle: u32,
    pub vx: f64,
    pub vy: f64,
}

/// A free particle after step `step`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TraceParticle {
    pub step: u64,
    pub id: u32,
    pub x: f64,
    pub y: f64,
    pub vx: f64,
    pub vy: f64,
    pub omega: f64,
}

/// A bond (intact or broken) or a touching contact after step `step`: the forces that
/// step computed.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TraceLink {
    pub step: u64,
    pub i: u32,
    pub j: u32,
    /// Normal force, N: positive = tension.
    pub fn_n: f64,
    /// Shear force on j along t = perp(n), N.
    pub fs_n: f64,
    pub state: LinkState,
}

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Trace {
    pub particles: Vec<TraceParticle>,
    pub links: Vec<TraceLink>,
}

/// Why an exact case could not be run.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TraceError {
    #[error(transparent)]
    Input(#[from] ExchangeError),
    #[error("step {step}: {cause}")]
    Unstable { step: u64, cause: String },
}

impl Protocol {
    pub fn validate(&self, start: &StartState) -> Result<(), ExchangeError> {
        if !(self.dt_s.is_finite() && self.dt_s > 0.0) {
            return Err(ExchangeError::new("protocol.dt_s", "must be positive"));
        }
        if self.record_every == 0 {
            return Err(ExchangeError::new(
                "protocol.record_every",
                "must be at least 1",
            ));
        }
        if self.drying && start.model.evaporation_gradient > 0.0 {
            return Err(ExchangeError::new(
                "protocol.drying",
                "exact cases dry uniformly (the scene has an evaporation gradient)",
            ));
        }
        let n_free = start
            .particles
            .iter()
            .filter(|p| p.role == super::Role::Soil)
            .count() as u32;
        for (k, m) in self.moves.iter().enumerate() {
            if m.particle < n_free || m.particle as usize >= start.particles.len() {
                return Err(ExchangeError::new(
                    format!("protocol.moves[{k}].particle"),
                    "must name a kinematic particle (a grip or the base)",
                ));
            }
            if !(m.vx.is_finite() && m.vy.is_finite()) {
                return Err(ExchangeError::new(
                    format!("protocol.moves[{k}]"),
                    "velocities must be finite",
                ));
            }
        }
        Ok(())
    }
}

/// Steps `case` and records it.
pub fn run(case: &ExactCase) -> Result<Trace, TraceError> {
    case.protocol.validate(&case.start)?;
    let start = &case.start;
    let p = &case.protocol;
    let model = &start.model;
    let mut world = start.world()?;
    let mut stepper = Stepper::new(model.skin_m);
    let mat = Material::new(&start.scene);
    let gravity = start.gravity();
    let mut trace = Trace::default();
    for step in 0..p.steps {
        for m in p.moves.iter().filter(|m| m.at_step == step) {
            world.particles.vel[m.particle as usize] = DVec2::new(m.vx, m.vy);
        }
        let w = if p.drying {
            (model.w_initial_pct - model.drying_rate_pct_per_s * world.time).max(model.w_final_pct)
        } else {
            model.w_initial_pct
        };
        if p.drying {
            let s = mat.radius_factor(w);
            let parts = &mut world.particles;
            for k in 0..parts.n_free {
                parts.radius[k] = parts.r0[k] * s;
            }
            let rho = mat.density(w);
            parts.set_masses(&|_| rho, model.mass_scaling, gravity);
        }
        let params = StepParams {
            dt: p.dt_s,
            damping: model.damping,
            strength: Strength::Uniform {
                ec: mat.ec(w),
                tn: mat.tn(w),
            },
            v_bound: f64::INFINITY,
            scale: MassScale::ONE,
            next_radius_factor: None,
        };
        stepper
            .step(&mut world, &params)
            .map_err(|f| TraceError::Unstable {
                step,
                cause: f.to_string(),
            })?;
        let record = world.step.is_multiple_of(p.record_every);
        for c in &mut world.contacts {
            c.state &= STATE_MASK;
        }
        if !record {
            continue;
        }
        let parts = &world.particles;
        for k in 0..parts.n_free {
            trace.particles.push(TraceParticle {
                step: world.step,
                id: k as u32,
                x: parts.pos[k].x,
                y: parts.pos[k].y,
                vx: parts.vel[k].x,
                vy: parts.vel[k].y,
                omega: parts.omega[k],
            });
        }
        for c in &world.contacts {
            let state = match c.state {
                BONDED => LinkState::Bonded,
                BROKEN => LinkState::Broken,
                _ if c.fnorm != 0.0 => LinkState::Contact,
                _ => continue,
            };
            trace.links.push(TraceLink {
                step: world.step,
                i: c.i,
                j: c.j,
                fn_n: c.fnorm,
                fs_n: c.fs,
                state,
            });
        }
    }
    Ok(trace)
}

/// How far one quantity of two traces lies apart: the largest difference, the scale it is
/// relative to (the largest magnitude in the first trace), and where it occurred.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct QuantityDiff {
    pub quantity: String,
    pub max_abs: f64,
    pub scale: f64,
    /// max_abs / scale (0 when both are 0).
    pub rel: f64,
    pub at_step: u64,
    /// The particle (`"7"`) or link (`"3-9"`) of the largest difference.
    pub at: String,
}

/// A bond that breaks at different steps in the two traces (`None`: it does not break).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BreakDiff {
    pub i: u32,
    pub j: u32,
    pub step_a: Option<u64>,
    pub step_b: Option<u64>,
}

/// Two traces of one exact case compared.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TraceDiff {
    /// Steps recorded in both.
    pub steps: usize,
    /// Particle records in one trace only.
    pub unmatched_particles: usize,
    /// Bonds that break in both traces, at the same step.
    pub same_breaks: usize,
    pub quantities: Vec<QuantityDiff>,
    pub breaks: Vec<BreakDiff>,
}

impl TraceDiff {
    /// The largest relative difference of any quantity.
    pub fn worst(&self) -> f64 {
        self.quantities.iter().map(|q| q.rel).fold(0.0, f64::max)
    }
}

/// Running maximum of one quantity's difference.
struct Worst {
    quantity: &'static str,
    max_abs: f64,
    scale: f64,
    at_step: u64,
    at: String,
}

impl Worst {
    fn new(quantity: &'static str) -> Self {
        Worst {
            quantity,
            max_abs: 0.0,
            scale: 0.0,
            at_step: 0,
            at: String::new(),
        }
    }

    fn see(&mut self, diff: f64, magnitude: f64, step: u64, at: impl FnOnce() -> String) {
        self.scale = self.scale.max(magnitude);
        // NaN is the worst of all.
        if diff > self.max_abs || (diff.is_nan() && !self.max_abs.is_nan()) {
            self.max_abs = diff;
            self.at_step = step;
            self.at = at();
        }
    }

    fn done(self) -> QuantityDiff {
        let rel = if self.max_abs == 0.0 {
            0.0
        } else {
            self.max_abs / self.scale
        };
        QuantityDiff {
            quantity: self.quantity.to_string(),
            max_abs: self.max_abs,
            scale: self.scale,
            rel,
            at_step: self.at_step,
            at: self.at,
        }
    }
}

/// Compares trace `b` with trace `a` of `case` (the scales are `a`'s) over the steps up to
/// `last_step`: displacements from the start, velocities, spins, normal and shear forces (a
/// link recorded in one trace only counts as zero force in the other), and the step at which
/// each bond breaks.
pub fn diff_until(case: &ExactCase, a: &Trace, b: &Trace, last_step: u64) -> TraceDiff {
    use std::collections::{BTreeMap, BTreeSet};
    let start = &case.start.particles;
    let pb: BTreeMap<(u64, u32), &TraceParticle> =
        b.particles.iter().map(|p| ((p.step, p.id), p)).collect();
    let (mut disp, mut vel, mut spin) = (
        Worst::new("displacement"),
        Worst::new("velocity"),
        Worst::new("spin"),
    );
    // The steps both traces recorded (a step with no link and no free particle records
    // nothing, in either).
    let recorded = |t: &Trace| -> BTreeSet<u64> {
        let p = t.particles.iter().map(|p| p.step);
        p.chain(t.links.iter().map(|l| l.step)).collect()
    };
    let steps: BTreeSet<u64> = recorded(a)
        .intersection(&recorded(b))
        .copied()
        .filter(|&s| s <= last_step)
        .collect();
    let mut matched = 0usize;
    for p in a.particles.iter().filter(|p| p.step <= last_step) {
        let Some(q) = pb.get(&(p.step, p.id)) else {
            continue;
        };
        matched += 1;
        let s = start.get(p.id as usize);
        let (x0, y0) = s.map_or((0.0, 0.0), |s| (s.x, s.y));
        let id = || p.id.to_string();
        disp.see(
            (p.x - q.x).hypot(p.y - q.y),
            (p.x - x0).hypot(p.y - y0),
            p.step,
            id,
        );
        vel.see(
            (p.vx - q.vx).hypot(p.vy - q.vy),
            p.vx.hypot(p.vy),
            p.step,
            id,
        );
        spin.see((p.omega - q.omega).abs(), p.omega.abs(), p.step, id);
    }
    let within = |t: &Trace| t.particles.iter().filter(|p| p.step <= last_step).count();
    let unmatched_particles = within(a) + within(b) - 2 * matched;
    type Key = (u64, u32, u32);
    let la: BTreeMap<Key, &TraceLink> = a.links.iter().map(|l| ((l.step, l.i, l.j), l)).collect();
    let lb: BTreeMap<Key, &TraceLink> = b.links.iter().map(|l| ((l.step, l.i, l.j), l)).collect();
    let (mut fnorm, mut fshear) = (Worst::new("normal force"), Worst::new("shear force"));
    let keys: BTreeSet<Key> = la.keys().chain(lb.keys()).copied().collect();
    for &(step, i, j) in keys.iter().filter(|k| steps.contains(&k.0)) {
        let (fa, sa) = la
            .get(&(step, i, j))
            .map_or((0.0, 0.0), |l| (l.fn_n, l.fs_n));
        let (fb, sb) = lb
            .get(&(step, i, j))
            .map_or((0.0, 0.0), |l| (l.fn_n, l.fs_n));
        let at = || format!("{i}-{j}");
        fnorm.see((fa - fb).abs(), fa.abs(), step, at);
        fshear.see((sa - sb).abs(), sa.abs(), step, at);
    }
    // The first recorded step at which each bond of the start is no longer bonded.
    let first_break = |t: &Trace| -> BTreeMap<(u32, u32), u64> {
        let bonded: BTreeSet<(u64, u32, u32)> = t
            .links
            .iter()
            .filter(|l| l.state == LinkState::Bonded)
            .map(|l| (l.step, l.i, l.j))
            .collect();
        let mut out = BTreeMap::new();
        for bnd in &case.start.bonds {
            if let Some(&s) = steps
                .iter()
                .find(|&&s| !bonded.contains(&(s, bnd.i, bnd.j)))
            {
                out.insert((bnd.i, bnd.j), s);
            }
        }
        out
    };
    let (ba, bb) = (first_break(a), first_break(b));
    let mut breaks = Vec::new();
    let mut same_breaks = 0;
    for bnd in &case.start.bonds {
        let key = (bnd.i, bnd.j);
        let (sa, sb) = (ba.get(&key).copied(), bb.get(&key).copied());
        if sa == sb {
            same_breaks += sa.is_some() as usize;
        } else {
            breaks.push(BreakDiff {
                i: bnd.i,
                j: bnd.j,
                step_a: sa,
                step_b: sb,
            });
        }
    }
    TraceDiff {
        steps: steps.len(),
        unmatched_particles,
        same_breaks,
        quantities: vec![
            disp.done(),
            vel.done(),
            spin.done(),
            fnorm.done(),
            fshear.done(),
        ],
        breaks,
    }
}
