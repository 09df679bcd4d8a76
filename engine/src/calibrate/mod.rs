//! Calibration of the bond laws (Eqs. 15-16) to a soil's laboratory laws (Eqs. 13-14, Fig. 7):
//! find `laws.tn` and `laws.ec` such that the direct tensile test gives the target tensile
//! strength and modulus at each water content.
//!
//! A few tensile tests suffice because, for a given packing, the test's strength is
//! proportional to the bond strength Tn and its modulus to the bond modulus Ec: bonds break
//! when their force reaches Tn, and the response before the peak is linear in the stiffness.
//! On one packing of a 20 x 10 mm specimen (w = 21.3 %), doubling Tn multiplies sigma_t by
//! 2.001 and E by 1.002; doubling Ec multiplies E by 1.998 and sigma_t by 0.998
//! (`engine/tests/calibration.rs`). So each iteration:
//!
//! 1. runs the tensile test at every target water content for every seed, with the current
//!    laws, and takes the mean over the seeds;
//! 2. moves each law's value at each w by the ratio target / measured (the secant through
//!    the origin, exact for a proportional response), raised to a power (1 at first) that
//!    halves at a point whose misfit changed sign without shrinking: a step that overshot by
//!    more than it corrected. That damping is the fallback where the response is not
//!    proportional;
//! 3. fits the law form `offset + scale exp(-rate w)` to the new values ([`fit`]).
//!
//! It stops when every mean is within the tolerance of its target (3 % by default) with the
//! fitted laws themselves, or at the iteration limit with the best laws seen.
//!
//! **Fixed packings.** Ec also sets the contact stiffness of the deposition, so a case with
//! other laws settles to another packing of the same recipe: another draw of the seed's
//! noise (a 20 x 10 mm specimen at w = 21.3 % reads sigma_t 9.5-10.9 kPa over seeds 1-3, a
//! standard deviation of 7 %). Redrawn at
//! every iteration, that noise would keep the steps from converging. So the iterations pull
//! the packings deposited with the start laws, one per (w, seed), held fixed; then a last
//! round, the `check`, runs the calibrated laws as ordinary `tensile_test` cases, with the
//! packings the cases will deposit, and reports their residuals beside the fit's. Every
//! test is deterministic, so the result is the same bits whatever the thread count.

pub mod fit;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use std::collections::HashMap;
use std::sync::Mutex;
use std::time::Instant;

use crate::control::{Control, EngineError, PackingStore};
use crate::sample::{DepositionInputs, finish, load_or_deposit};
use crate::scene::{ExpLaw, Kind, Laws, Scene};
use crate::tensile::{pull, tensile_spec};
use crate::world::Settled;

/// What the tensile test must give at one water content.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TargetPoint {
    pub w_pct: f64,
    /// Macroscopic tensile strength, kPa (Eq. 13).
    pub sigma_t_kpa: f64,
    /// Macroscopic modulus, MPa (Eq. 14).
    pub e_mpa: f64,
}

/// The laboratory's laws, as the user gives them. Written as the variant's fields alone;
/// read by the caller, who tells the two shapes apart by `points`.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(untagged)]
pub enum Targets {
    /// In the laws' own form, evaluated at `w_pct` (default: five water contents evenly
    /// from the scene's `drying.w_final_pct` to `drying.w_initial_pct`).
    Laws {
        /// sigma_t(w) in kPa (Eq. 13: offset 0, scale 680.143, rate 0.124).
        sigma_t_kpa: ExpLaw,
        /// E(w) in MPa (Eq. 14: offset 0.736, scale 229.3, rate 0.270).
        e_mpa: ExpLaw,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        w_pct: Option<Vec<f64>>,
    },
    /// A table of laboratory points.
    Table { points: Vec<TargetPoint> },
}

impl Targets {
    /// The paper's laboratory laws, Eqs. 13-14.
    pub fn paper() -> Targets {
        Targets::Laws {
            sigma_t_kpa: ExpLaw {
                offset: 0.0,
                scale: 680.143,
                rate: 0.124,
            },
            e_mpa: ExpLaw {
                offset: 0.736,
                scale: 229.3,
                rate: 0.270,
            },
            w_pct: None,
        }
    }

    /// The target points, checked: every number finite, strengths and moduli positive, at
    /// least 3 distinct water contents (each law has three unknowns). Errors name the field
    /// under `targets`.
    pub fn points(&self, scene: &Scene) -> Result<Vec<TargetPoint>, CalibrationError> {
        let points = match self {
            Targets::Table { points } => points.clone(),
            Targets::Laws {
                sigma_t_kpa,
                e_mpa,
                w_pct,
            } => {
                for (name, law) in [("sigma_t_kpa", sigma_t_kpa), ("e_mpa", e_mpa)] {
                    for (part, v) in [
                        ("offset", law.offset),
                        ("scale", law.scale),
                        ("rate", law.rate),
                    ] {
                        if !v.is_finite() {
                            return Err(CalibrationError::input(
                                format!("targets.{name}.{part}"),
                                "must be a finite number",
                            ));
                        }
                    }
                }
                let ws = w_pct
                    .clone()
                    .unwrap_or_else(|| default_water_contents(scene));
                ws.iter()
                    .map(|&w| TargetPoint {
                        w_pct: w,
                        sigma_t_kpa: sigma_t_kpa.eval(w),
                        e_mpa: e_mpa.eval(w),
                    })
                    .collect()
            }
        };
        let field = |k: usize, f: &str| match self {
            Targets::Table { .. } => format!("targets.points[{k}].{f}"),
            Targets::Laws { .. } if f == "w_pct" => format!("targets.w_pct[{k}]"),
            Targets::Laws { .. } => format!("targets.{f}"),
        };
        for (k, p) in points.iter().enumerate() {
            if !(p.w_pct.is_finite() && p.w_pct > 0.0 && p.w_pct < 100.0) {
                return Err(CalibrationError::input(
                    field(k, "w_pct"),
                    "must be a water content in (0, 100) %",
                ));
            }
            for (f, v) in [("sigma_t_kpa", p.sigma_t_kpa), ("e_mpa", p.e_mpa)] {
                if !(v.is_finite() && v > 0.0) {
                    return Err(CalibrationError::input(
                        field(k, f),
                        format!("must be positive and finite (is {v} at w = {} %)", p.w_pct),
                    ));
                }
            }
        }
        let mut ws: Vec<f64> = points.iter().map(|p| p.w_pct).collect();
        ws.sort_by(f64::total_cmp);
        ws.dedup();
        if ws.len() < UNKNOWNS_PER_LAW {
            return Err(CalibrationError::input(
                name_of_points(self),
                format!(
                    "{} distinct water contents given; each law has {UNKNOWNS_PER_LAW} unknowns \
                     (offset, scale, rate), so at least {UNKNOWNS_PER_LAW} are needed",
                    ws.len()
                ),
            ));
        }
        if points.len() > MAX_TARGETS {
            return Err(CalibrationError::input(
                name_of_points(self),
                format!(
                    "{} water contents; at most {MAX_TARGETS} (each costs a tensile test per seed per round)",
                    points.len()
                ),
            ));
        }
        if ws.len() != points.len() {
            return Err(CalibrationError::input(
                name_of_points(self),
                "two targets share a water content",
            ));
        }
        Ok(points)
    }
}

fn name_of_points(t: &Targets) -> &'static str {
    match t {
        Targets::Table { .. } => "targets.points",
        Targets::Laws { .. } => "targets.w_pct",
    }
}

/// Each law `offset + scale exp(-rate w)` has three parameters.
pub const UNKNOWNS_PER_LAW: usize = 3;

/// Most target water contents of one calibration.
pub const MAX_TARGETS: usize = 100;

/// Five water contents from the end of drying to its start, as the paper's Fig. 7 spans,
/// rounded to 1e-4 % so that they read as typed (16.4, 18.85, 21.3, 23.75, 26.2).
pub fn default_water_contents(scene: &Scene) -> Vec<f64> {
    let (lo, hi) = (scene.drying.w_final_pct, scene.drying.w_initial_pct);
    (0..5)
        .map(|k| ((lo + (hi - lo) * k as f64 / 4.0) * 1e4).round() / 1e4)
        .collect()
}

/// How hard to try.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Options {
    /// Seeds of the tensile tests at each water content (their packings). Default 1, 2, 3.
    pub seeds: Vec<u64>,
    /// Largest accepted |mean / target - 1| of either quantity at any water content, on the
    /// fixed packings. Default 0.03.
    pub tolerance: f64,
    /// Iterations (rounds of tests) before giving up; the first measures the start laws.
    /// Default 8.
    pub max_iterations: usize,
}

impl Default for Options {
    fn default() -> Self {
        Options {
            seeds: vec![1, 2, 3],
            tolerance: 0.03,
            max_iterations: 8,
        }
    }
}

impl Options {
    pub fn validate(&self) -> Result<(), CalibrationError> {
        if self.seeds.is_empty() || self.seeds.len() > 64 {
            return Err(CalibrationError::input("seeds", "give 1 to 64 seeds"));
        }
        let mut s = self.seeds.clone();
        s.sort_unstable();
        s.dedup();
        if s.len() != self.seeds.len() {
            return Err(CalibrationError::input("seeds", "a seed is repeated"));
        }
        if !(self.tolerance > 0.0 && self.tolerance < 1.0) {
            return Err(CalibrationError::input("tolerance", "must be in (0, 1)"));
        }
        if !(1..=50).contains(&self.max_iterations) {
            return Err(CalibrationError::input("max_iterations", "must be 1 to 50"));
        }
        Ok(())
    }
}

/// Mean and spread over the seeds of one quantity.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Spread {
    pub mean: f64,
    /// Sample standard deviation (0 for one seed).
    pub sd: f64,
    pub min: f64,
    pub max: f64,
}

impl Spread {
    fn of(values: &[f64]) -> Spread {
        let n = values.len() as f64;
        let mean = values.iter().sum::<f64>() / n;
        let var = if values.len() > 1 {
            values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0)
        } else {
            0.0
        };
        Spread {
            mean,
            sd: var.sqrt(),
            min: values.iter().copied().fold(f64::INFINITY, f64::min),
            max: values.iter().copied().fold(f64::NEG_INFINITY, f64::max),
        }
    }
}

/// The tests of one iteration at one water content.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PointResult {
    pub target: TargetPoint,
    /// The laws' values used at this w: Tn in N, Ec in MPa.
    pub tn_n: f64,
    pub ec_mpa: f64,
    pub sigma_t_kpa: Spread,
    pub e_mpa: Spread,
    /// mean / target - 1.
    pub residual_sigma_t: f64,
    pub residual_e: f64,
}

/// One round of tests with one pair of laws.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Iteration {
    /// 0 for the start laws.
    pub index: usize,
    pub laws: Laws,
    pub points: Vec<PointResult>,
    /// Largest |residual| of either quantity.
    pub worst_residual: f64,
}

/// The calibration's outcome: the best laws seen and every iteration that led there.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Calibration {
    pub targets: Vec<TargetPoint>,
    pub options: Options,
    /// The iteration with the smallest worst residual (the last, if it converged).
    pub best: usize,
    pub laws: Laws,
    pub converged: bool,
    /// Tensile tests run, the check's included.
    pub tests: usize,
    /// The iterations, on the packings deposited with the start laws.
    pub iterations: Vec<Iteration>,
    /// The calibrated laws as ordinary tensile-test cases, each on the packing it deposits
    /// with these laws: the residuals a study's cases will see.
    pub check: Iteration,
}

impl Calibration {
    /// The iteration of the start laws (the "before" points of Fig. 7).
    pub fn start(&self) -> &Iteration {
        &self.iterations[0]
    }

    /// The round of the returned laws, on the fixed packings (the fit; the plot's "after"
    /// points are the `check`).
    pub fn fitted(&self) -> &Iteration {
        &self.iterations[self.best]
    }
}

/// Why a calibration did not run to its end.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CalibrationError {
    #[error("{field}: {reason}")]
    Input { field: String, reason: String },
    #[error("the tensile test at w = {w_pct} %, seed {seed}, failed: {error}")]
    Test {
        w_pct: f64,
        seed: u64,
        error: EngineError,
    },
    #[error("cancelled")]
    Cancelled,
}

impl CalibrationError {
    pub fn input(field: impl Into<String>, reason: impl Into<String>) -> Self {
        CalibrationError::Input {
            field: field.into(),
            reason: reason.into(),
        }
    }
}

/// Calibrates `base.laws` to `targets`. `base` gives everything else of the test: the
/// tensile specimen (`tensile.*`), the packing recipe (`sample.*`) and the numerics. Each
/// iteration is handed to `on_iteration` as it ends. Tests run in parallel on the current
/// rayon pool; `ctrl` carries the cancel flag and the packing store.
pub fn calibrate(
    base: &Scene,
    targets: &[TargetPoint],
    options: &Options,
    ctrl: &Control,
    on_iteration: &mut dyn FnMut(&Iteration),
) -> Result<Calibration, CalibrationError> {
    options.validate()?;
    let start = base.laws.clone();
    let packings = Packings {
        memory: Mutex::default(),
        outer: ctrl.packings,
    };
    let fixed = Control {
        cancel: ctrl.cancel,
        progress: ctrl.progress,
        packings: Some(&packings),
    };
    let mut laws = start.clone();
    let mut iterations: Vec<Iteration> = Vec::new();
    // Step exponent per point and law (1: the full ratio step), halved on an overshoot.
    let mut power = vec![[1.0f64; 2]; targets.len()];
    loop {
        let on = Packing::DepositedWith(&start);
        let it = measure(base, &laws, on, targets, options, &fixed, iterations.len())?;
        on_iteration(&it);
        if let Some(prev) = iterations.last() {
            for (k, (now, before)) in it.points.iter().zip(&prev.points).enumerate() {
                let pairs = [
                    (now.residual_sigma_t, before.residual_sigma_t),
                    (now.residual_e, before.residual_e),
                ];
                for (q, (r, r0)) in pairs.into_iter().enumerate() {
                    if r * r0 < 0.0 && r.abs() >= r0.abs() {
                        power[k][q] *= 0.5;
                    }
                }
            }
        }
        let done = it.worst_residual <= options.tolerance;
        iterations.push(it);
        if done || iterations.len() >= options.max_iterations {
            break;
        }
        let last = iterations.last().expect("one iteration at least");
        // Each law's value at each w times (target / measured)^power: q 0 is Tn against
        // sigma_t, q 1 Ec against E.
        let stepped = |q: usize, of: fn(&PointResult) -> (f64, f64, f64)| -> Vec<(f64, f64)> {
            last.points
                .iter()
                .zip(&power)
                .map(|(p, pw)| {
                    let (value, target, measured) = of(p);
                    (p.target.w_pct, value * (target / measured).powf(pw[q]))
                })
                .collect()
        };
        let tn = stepped(0, |p| (p.tn_n, p.target.sigma_t_kpa, p.sigma_t_kpa.mean));
        let ec = stepped(1, |p| (p.ec_mpa, p.target.e_mpa, p.e_mpa.mean));
        // No law when a measured strength or modulus is 0 (nothing carried load: no ratio);
        // none the scene refuses (the fit keeps the parameters in the scene's ranges, but
        // Ec(w) must also be positive). Either way the best round so far is the answer.
        let next = fit::fit_exp_law(&tn)
            .zip(fit::fit_exp_law(&ec))
            .map(|(tn, ec)| Laws { tn, ec })
            .filter(|l| {
                let scene = Scene {
                    laws: l.clone(),
                    ..base.clone()
                };
                scene.validate().is_ok()
            });
        match next {
            Some(next) => laws = next,
            None => break,
        }
    }
    let best = iterations
        .iter()
        .enumerate()
        .min_by(|a, b| a.1.worst_residual.total_cmp(&b.1.worst_residual))
        .map(|(k, _)| k)
        .expect("one iteration at least");
    let laws = iterations[best].laws.clone();
    let check = measure(
        base,
        &laws,
        Packing::OfTheCase,
        targets,
        options,
        ctrl,
        iterations.len(),
    )?;
    Ok(Calibration {
        targets: targets.to_vec(),
        options: options.clone(),
        best,
        converged: iterations[best].worst_residual <= options.tolerance,
        laws,
        tests: (iterations.len() + 1) * targets.len() * options.seeds.len(),
        iterations,
        check,
    })
}

/// The scene of one tensile test: `base` at constant water content `w`, with `laws`.
pub fn tensile_scene(base: &Scene, laws: &Laws, w_pct: f64, seed: u64) -> Scene {
    let mut s = base.clone();
    s.kind = Kind::TensileTest;
    s.drying.w_initial_pct = w_pct;
    s.seed = seed;
    s.laws = laws.clone();
    s
}

/// Which packing a test pulls.
#[derive(Debug, Clone, Copy)]
pub enum Packing<'a> {
    /// The one these laws deposit (the iterations: the start laws, held fixed).
    DepositedWith(&'a Laws),
    /// The one the case deposits with its own laws: an ordinary `tensile_test` case.
    OfTheCase,
}

/// One tensile test of `scene` (its `kind` taken as `tensile_test`) on `packing`: `sigma_t`
/// (kPa) and `E` (MPa).
pub fn tensile(scene: &Scene, packing: Packing, ctrl: &Control) -> Result<(f64, f64), EngineError> {
    let scene = &Scene {
        kind: Kind::TensileTest,
        ..scene.clone()
    };
    scene.validate()?;
    let out = match packing {
        Packing::OfTheCase => crate::run(scene, ctrl)?,
        Packing::DepositedWith(laws) => {
            let depositing = Scene {
                laws: laws.clone(),
                ..scene.clone()
            };
            let spec = tensile_spec(scene);
            let inputs = DepositionInputs::new(&depositing, &spec);
            let (settled, _) = load_or_deposit(&inputs, ctrl.packings, ctrl)?;
            pull(scene, finish(scene, spec, settled), ctrl, Instant::now())?
        }
    };
    let t = out.tensile.expect("a tensile test returns its result");
    Ok((t.sigma_t_kpa, t.e_mpa))
}

/// The packings of one calibration: in memory for its iterations, and in the caller's
/// store (if any) for the next calibration and the cases.
struct Packings<'a> {
    memory: Mutex<HashMap<String, Settled>>,
    outer: Option<&'a dyn PackingStore>,
}

impl PackingStore for Packings<'_> {
    fn load(&self, key: &str) -> Option<Settled> {
        let kept = self
            .memory
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .get(key)
            .cloned();
        if kept.is_some() {
            return kept;
        }
        let stored = self.outer.and_then(|o| o.load(key))?;
        self.memory
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .insert(key.to_owned(), stored.clone());
        Some(stored)
    }

    fn save(&self, key: &str, settled: &Settled) {
        self.memory
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .insert(key.to_owned(), settled.clone());
        if let Some(o) = self.outer {
            o.save(key, settled);
        }
    }
}

/// Runs every (water content, seed) test with `laws`.
fn measure(
    base: &Scene,
    laws: &Laws,
    packing: Packing,
    targets: &[TargetPoint],
    options: &Options,
    ctrl: &Control,
    index: usize,
) -> Result<Iteration, CalibrationError> {
    let jobs: Vec<(usize, u64)> = (0..targets.len())
        .flat_map(|k| options.seeds.iter().map(move |&s| (k, s)))
        .collect();
    let results: Vec<Result<(f64, f64), CalibrationError>> = jobs
        .par_iter()
        .map(|&(k, seed)| {
            let w = targets[k].w_pct;
            let scene = tensile_scene(base, laws, w, seed);
            let fail = |error| match error {
                EngineError::Cancelled => CalibrationError::Cancelled,
                error => CalibrationError::Test {
                    w_pct: w,
                    seed,
                    error,
                },
            };
            tensile(&scene, packing, ctrl).map_err(fail)
        })
        .collect();
    let results = results.into_iter().collect::<Result<Vec<_>, _>>()?;
    let n = options.seeds.len();
    let points: Vec<PointResult> = targets
        .iter()
        .enumerate()
        .map(|(k, target)| {
            let mine = &results[k * n..(k + 1) * n];
            let sigma = Spread::of(&mine.iter().map(|r| r.0).collect::<Vec<_>>());
            let e = Spread::of(&mine.iter().map(|r| r.1).collect::<Vec<_>>());
            PointResult {
                target: *target,
                tn_n: laws.tn.eval(target.w_pct),
                ec_mpa: laws.ec.eval(target.w_pct),
                residual_sigma_t: sigma.mean / target.sigma_t_kpa - 1.0,
                residual_e: e.mean / target.e_mpa - 1.0,
                sigma_t_kpa: sigma,
                e_mpa: e,
            }
        })
        .collect();
    let worst_residual = points
        .iter()
        .flat_map(|p| [p.residual_sigma_t.abs(), p.residual_e.abs()])
        .fold(0.0, f64::max);
    Ok(Iteration {
        index,
        laws: laws.clone(),
        points,
        worst_residual: if worst_residual.is_nan() {
            f64::INFINITY
        } else {
            worst_residual
        },
    })
}
