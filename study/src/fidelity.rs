//! `mudcrack fidelity`: speed against error of the numerics knobs.
//!
//! Every setting (a set of `numerics.*` overrides) runs the scene with each seed; the
//! errors are taken against the reference setting (conservative numerics) with the same
//! seed, so the packing is the same and only the numerics differ. Beside each error the
//! table gives the seed-to-seed spread of the reference, the noise a study sees anyway.
//! Each setting is also compared by the difference of its mean from the reference's, seed
//! by seed paired, with a 95 % bootstrap interval; the default fidelity is the fastest
//! setting whose every figure holds over at least ten seeds (see [`choose`]).
//!
//! Cases run `--jobs` at a time, one thread each, and are kept in `OUT/cases/LABEL/seedK`
//! (a re-run reuses a case whose scene is unchanged, unless `--rerun`). A case's time is its
//! drying stage's wall time on one core; with `--jobs 2` on two cores each case has a core. Deposition happens once per seed,
//! before the cases (all settings share the packing: deposition is a fixed protocol), and
//! is not counted in a setting's time.

use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

use anyhow::Context;
use mudcrack_engine::run::{PackingStore, desiccation_spec};
use mudcrack_engine::sample::{self, DepositionInputs};
use mudcrack_engine::{Control, Scene};
use mudcrack_store::case::{self, Summary};
use serde::Serialize;

use mudcrack_charts::{Chart, LegendAt, Marker, Scale, Series, Style};

#[derive(Debug, clap::Args)]
pub struct FidelityArgs {
    /// Scene JSON file; default: the baseline scene.
    #[arg(long, value_name = "FILE")]
    pub scene: Option<PathBuf>,
    /// Override one scene parameter for every setting. Repeatable.
    #[arg(long = "set", value_name = "NAME=VALUE")]
    pub sets: Vec<String>,
    #[arg(long, value_delimiter = ',', default_value = "1,2,3")]
    pub seeds: Vec<u64>,
    /// The settings to run, by label (see [`SETTINGS`]), beside the reference, which always
    /// runs; default: all.
    #[arg(long, value_delimiter = ',', value_name = "LABELS")]
    pub settings: Vec<String>,
    /// Cases run at once, one thread each.
    #[arg(long, default_value_t = 2)]
    pub jobs: usize,
    /// Output directory: the cases, fidelity.md, fidelity.json, fidelity.png.
    #[arg(long, value_name = "DIR", default_value = "out/fidelity")]
    pub out: PathBuf,
    /// Where settled packings are kept.
    #[arg(long, value_name = "DIR", default_value = "data/packings")]
    pub packings: PathBuf,
    /// Run every case again even if OUT holds it.
    #[arg(long)]
    pub rerun: bool,
    /// Particle-steps per timed repetition when measuring each setting's time per step.
    #[arg(long, default_value_t = 2.0e7)]
    pub work: f64,
}

/// Turns of the per-step timing (see [`fidelity`]).
const TIMING_ROUNDS: usize = 7;

/// The settings measured: a label and its overrides. The first is the reference.
pub const SETTINGS: &[(&str, &[&str])] = &[
    ("reference", &["numerics.dt_safety=0.4"]),
    ("dt_safety=0.6", &["numerics.dt_safety=0.6"]),
    ("dt_safety=0.8", &["numerics.dt_safety=0.8"]),
    ("dt_safety=1.0", &["numerics.dt_safety=1.0"]),
    (
        "skin_ratio=0.3",
        &["numerics.dt_safety=0.8", "numerics.skin_ratio=0.3"],
    ),
    (
        "mass_scaling=4",
        &["numerics.dt_safety=0.8", "numerics.mass_scaling=4"],
    ),
    (
        "drying_speedup=2",
        &["numerics.dt_safety=0.8", "numerics.drying_speedup=2"],
    ),
    (
        "drying_speedup=4",
        &["numerics.dt_safety=0.8", "numerics.drying_speedup=4"],
    ),
    (
        "drying_speedup=8",
        &["numerics.dt_safety=0.8", "numerics.drying_speedup=8"],
    ),
];

/// The seeds [`choose`] needs: with fewer, a difference of means is rarely told from zero,
/// and a setting would pass for want of evidence.
pub const SEEDS_TO_CHOOSE: usize = 10;

/// The reference and the settings of `labels` (all when empty), in [`SETTINGS`]' order; an
/// unknown label is an error naming it.
pub fn selected(labels: &[String]) -> anyhow::Result<Vec<(&'static str, &'static [&'static str])>> {
    for l in labels {
        anyhow::ensure!(
            SETTINGS.iter().any(|(known, _)| known == l),
            "--settings: no setting '{l}' (known: {})",
            SETTINGS.iter().map(|s| s.0).collect::<Vec<_>>().join(", ")
        );
    }
    Ok(SETTINGS
        .iter()
        .enumerate()
        .filter(|(k, (label, _))| *k == 0 || labels.is_empty() || labels.iter().any(|l| l == label))
        .map(|(_, s)| *s)
        .collect())
}

/// The metrics a study uses, with the tolerance the default must meet (None: its difference
/// of means need only have 0 inside its interval; see [`figure_holds`]).
pub const METRICS: &[(&str, Option<f64>)] = &[
    ("main cracks", Some(1.0)),
    ("mean |angle| deg", Some(10.0)),
    ("initiation w %", Some(0.5)),
    ("mean width mm", None),
    ("bonds broken", None),
];

fn metric_values(s: &Summary) -> [f64; 5] {
    let m = s.metrics.as_ref();
    let cracks = m.map(|m| m.cracks.as_slice()).unwrap_or(&[]);
    let angle = if cracks.is_empty() {
        0.0
    } else {
        cracks.iter().map(|c| c.angle_deg.abs()).sum::<f64>() / cracks.len() as f64
    };
    [
        m.map_or(0.0, |m| m.main_cracks as f64),
        angle,
        m.and_then(|m| m.first_microcrack_w_pct).unwrap_or(f64::NAN),
        m.and_then(|m| m.mean_width_mm).unwrap_or(0.0),
        s.microcracks.total as f64,
    ]
}

/// One setting's result.
#[derive(Debug, Clone, Serialize)]
pub struct SettingRow {
    pub label: String,
    pub overrides: Vec<String>,
    /// The drying's time on one core: mean steps over seeds times the measured time per
    /// step (`step_us`, one thread, the first seed's sample).
    pub seconds: f64,
    pub step_us: f64,
    pub steps: f64,
    /// Mean over seeds of the drying stage's wall seconds as the cases ran (`--jobs` at a
    /// time).
    pub case_seconds: f64,
    /// Per metric: mean over seeds of |value - reference value| (same seed).
    pub errors: Vec<f64>,
    /// Per metric: mean over seeds of the value.
    pub means: Vec<f64>,
    /// Per seed: the metric values.
    pub values: Vec<Vec<f64>>,
    /// The earlier per-seed rule, reported beside [`SettingRow::holds`] and not used by
    /// [`choose`]: within every tolerance and no error above the seed spread.
    pub acceptable: bool,
    /// Per metric: the mean over seeds of (setting - reference), over the seeds where both
    /// define it.
    pub difference: Vec<f64>,
    /// Per metric: the difference's 95 % interval, a seed bootstrap of the paired
    /// differences (`None`: too few seeds define it).
    pub interval: Vec<Option<(f64, f64)>>,
    /// Every metric holds ([`figure_holds`]).
    pub holds: bool,
    /// The share of the current setting's time per step that this one saves, turn by turn
    /// (`1 - this / current` in each timing turn): the mean over the turns and its 95 %
    /// bootstrap interval over them. `None` for the current setting itself, or with no
    /// current setting in the table.
    pub saving: Option<f64>,
    pub saving_interval: Option<(f64, f64)>,
}

/// The whole study.
#[derive(Debug, Clone, Serialize)]
pub struct FidelityReport {
    pub seeds: Vec<u64>,
    pub metrics: Vec<String>,
    /// Per metric: the sample standard deviation over seeds at the reference.
    pub seed_spread: Vec<f64>,
    pub rows: Vec<SettingRow>,
    pub chosen: Option<String>,
    /// The setting that is the scene's own numerics (the default, unless `--scene` or
    /// `--set` changed them), if the table has it.
    pub current: Option<String>,
    pub particles: u32,
    pub deposition_seconds: Vec<f64>,
}

/// Runs the study of `args` on `base`; `store` holds the settled packings (the caller's for
/// `args.packings`) and `cases` runs and keeps each case.
pub fn fidelity(
    args: &FidelityArgs,
    base: &Scene,
    store: &dyn PackingStore,
) -> anyhow::Result<FidelityReport> {
    anyhow::ensure!(
        args.seeds.len() >= 2,
        "--seeds: at least two, to show the seed spread"
    );
    let settings = selected(&args.settings)?;
    // One deposition per seed, in parallel, before any case.
    let scenes: Vec<Scene> = args
        .seeds
        .iter()
        .map(|&s| base.with("seed", s.into()))
        .collect::<Result<_, _>>()?;
    let deposition_seconds = on_workers(args.jobs, &scenes, |scene| -> anyhow::Result<f64> {
        let inputs = DepositionInputs::new(scene, &desiccation_spec(scene));
        let t = std::time::Instant::now();
        let (_, deposition) = sample::load_or_deposit(&inputs, Some(store), &Control::default())?;
        if deposition.is_none() {
            return Ok(0.0);
        }
        eprintln!(
            "seed {}: deposited in {:.0} s",
            scene.seed,
            t.elapsed().as_secs_f64()
        );
        Ok(t.elapsed().as_secs_f64())
    })?;

    // Every (setting, seed) case.
    let mut work = Vec::new();
    for (label, sets) in &settings {
        for scene in &scenes {
            let s = scene.with_assignments(sets.iter().copied())?;
            work.push((label.to_string(), s));
        }
    }
    let summaries = on_workers(
        args.jobs,
        &work,
        |(label, scene)| -> anyhow::Result<Summary> {
            let dir = args
                .out
                .join("cases")
                .join(label)
                .join(format!("seed{}", scene.seed));
            let summary = case::run_or_reuse(&dir, scene, store, args.rerun)
                .with_context(|| format!("{label}, seed {}", scene.seed))?;
            eprintln!(
                "{label:>18} seed {}: {:.1} s, {} main cracks",
                scene.seed,
                summary.cost.stage_seconds,
                summary.metrics.as_ref().map_or(0, |m| m.main_cracks)
            );
            Ok(summary)
        },
    )?;
    // The time of a setting: its steps times its cost per step, measured on one thread with
    // nothing else running (the cases themselves run two at a time, and their own wall
    // times are kept beside it).
    // Settings take turns, `TIMING_ROUNDS` times, and each keeps its fastest turn: the
    // machine's speed drifts (by up to a half within minutes here), and the drift only ever
    // slows a run, so the fastest turn is the closest to the setting's own cost; the turns
    // give every setting the same chances at the machine's fast moments. (The median, used
    // before, moved by a quarter between two settings that are the same computation.)
    let first = &scenes[0];
    let key = DepositionInputs::new(first, &desiccation_spec(first)).key();
    let settled = store.load(&key).context("the first seed's packing")?;
    let mut cases = Vec::new();
    for (_, sets) in &settings {
        let scene = first.with_assignments(sets.iter().copied())?;
        let prepared = sample::finish(&scene, desiccation_spec(&scene), settled.clone());
        cases.push((scene, prepared));
    }
    let mut per_step: Vec<Vec<f64>> = vec![Vec::new(); settings.len()];
    for _ in 0..TIMING_ROUNDS {
        for (k, (scene, prepared)) in cases.iter().enumerate() {
            // At most half of the setting's drying, so a small scene's run never ends inside.
            let max_steps = summaries[k * scenes.len()].cost.steps / 2;
            let (rates, case, _) =
                crate::bench::throughput(scene, prepared, 1, args.work, 1, max_steps, None)?;
            per_step[k].push(case.world.particles.n_free as f64 / rates[0]);
        }
    }
    // The setting that changes nothing of the scene's numerics: the current default.
    let current = cases
        .iter()
        .position(|(scene, _)| scene.numerics == first.numerics);
    let report = tabulate(
        args,
        &settings,
        &summaries,
        deposition_seconds,
        &per_step,
        current,
    );
    for row in &report.rows {
        eprintln!("{:>18}: {:.1} us per step", row.label, row.step_us);
    }
    write_outputs(&args.out, &report)?;
    Ok(report)
}

/// Runs `f` on every item, `jobs` items at a time, each on an OS thread of its own with a
/// one-thread rayon pool (so a case's wall time is one core's, and cases never nest inside
/// each other's pools); results in item order.
fn on_workers<T: Sync, R: Send>(
    jobs: usize,
    items: &[T],
    f: impl Fn(&T) -> anyhow::Result<R> + Sync,
) -> anyhow::Result<Vec<R>> {
    let next = AtomicUsize::new(0);
    let results: Mutex<Vec<Option<anyhow::Result<R>>>> =
        Mutex::new((0..items.len()).map(|_| None).collect());
    std::thread::scope(|s| {
        for _ in 0..jobs.clamp(1, items.len().max(1)) {
            s.spawn(|| {
                let pool = rayon::ThreadPoolBuilder::new()
                    .num_threads(1)
                    .build()
                    .expect("a one-thread pool");
                loop {
                    let k = next.fetch_add(1, Ordering::SeqCst);
                    if k >= items.len() {
                        break;
                    }
                    let r = pool.install(|| f(&items[k]));
                    results.lock().unwrap_or_else(|e| e.into_inner())[k] = Some(r);
                }
            });
        }
    });
    results
        .into_inner()
        .unwrap_or_else(|e| e.into_inner())
        .into_iter()
        .map(|r| r.expect("every item ran"))
        .collect()
}

fn tabulate(
    args: &FidelityArgs,
    settings: &[(&str, &[&str])],
    summaries: &[Summary],
    deposition_seconds: Vec<f64>,
    turns: &[Vec<f64>],
    current: Option<usize>,
) -> FidelityReport {
    let n_seeds = args.seeds.len();
    // Each setting's time per step: its fastest turn (see `fidelity`).
    let step_seconds: Vec<f64> = turns
        .iter()
        .map(|t| t.iter().copied().fold(f64::INFINITY, f64::min))
        .collect();
    let values: Vec<[f64; 5]> = summaries.iter().map(metric_values).collect();
    let reference = &values[..n_seeds];
    let seed_spread: Vec<f64> = (0..METRICS.len())
        .map(|m| {
            // Over the seeds where the metric exists (no micro-crack: no initiation w).
            let xs: Vec<f64> = reference
                .iter()
                .map(|v| v[m])
                .filter(|x| !x.is_nan())
                .collect();
            if xs.len() < 2 {
                return 0.0;
            }
            let mean = xs.iter().sum::<f64>() / xs.len() as f64;
            (xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (xs.len() - 1) as f64).sqrt()
        })
        .collect();
    let mut rows = Vec::new();
    for (s, (label, sets)) in settings.iter().enumerate() {
        let group = &values[s * n_seeds..(s + 1) * n_seeds];
        let cases = &summaries[s * n_seeds..(s + 1) * n_seeds];
        let errors: Vec<f64> = (0..METRICS.len())
            .map(|m| {
                group
                    .iter()
                    .zip(reference)
                    .map(|(v, r)| difference(v[m], r[m]))
                    .sum::<f64>()
                    / n_seeds as f64
            })
            .collect();
        let means = (0..METRICS.len())
            .map(|m| {
                let xs: Vec<f64> = group.iter().map(|v| v[m]).filter(|x| !x.is_nan()).collect();
                xs.iter().sum::<f64>() / xs.len().max(1) as f64
            })
            .collect();
        let compared: Vec<Paired> = (0..METRICS.len())
            .map(|m| paired(group, reference, m))
            .collect();
        let holds = compared
            .iter()
            .zip(METRICS)
            .all(|(p, (_, tol))| figure_holds(p.same_seeds, p.interval, *tol));
        let acceptable =
            errors
                .iter()
                .zip(METRICS)
                .zip(&seed_spread)
                .all(|((e, (_, tol)), spread)| {
                    e.is_finite() && tol.is_none_or(|t| *e <= t) && *e <= *spread
                });
        rows.push(SettingRow {
            label: label.to_string(),
            overrides: sets.iter().map(|s| s.to_string()).collect(),
            seconds: step_seconds[s] * steps_mean(cases),
            case_seconds: cases.iter().map(|c| c.cost.stage_seconds).sum::<f64>() / n_seeds as f64,
            step_us: step_seconds[s] * 1e6,
            steps: steps_mean(cases),
            errors,
            means,
            values: group.iter().map(|v| v.to_vec()).collect(),
            acceptable,
            difference: compared.iter().map(|c| c.difference).collect(),
            interval: compared.iter().map(|c| c.interval).collect(),
            holds,
            saving: None,
            saving_interval: None,
        });
    }
    if let Some(c) = current {
        for (s, row) in rows.iter_mut().enumerate() {
            if s != c {
                (row.saving, row.saving_interval) = saving(&turns[s], &turns[c]);
            }
        }
    }
    let chosen = if n_seeds >= SEEDS_TO_CHOOSE {
        choose(&rows, current).map(|r| r.label.clone())
    } else {
        None
    };
    FidelityReport {
        seeds: args.seeds.clone(),
        metrics: METRICS.iter().map(|m| m.0.to_string()).collect(),
        seed_spread,
        particles: summaries[0].cost.particles,
        current: current.map(|k| rows[k].label.clone()),
        rows,
        chosen,
        deposition_seconds,
    }
}

/// One figure of a setting holds against the reference when both define it in the same
/// seeds, and the 95 % interval of the difference of means contains 0 (no difference is seen)
/// and, where the figure has a tolerance, lies within it (a difference as large as the
/// tolerance would have been seen). The second part keeps a noisy setting, whose wide
/// interval contains 0 for want of evidence, from passing.
pub fn figure_holds(
    same_seeds: bool,
    interval: Option<(f64, f64)>,
    tolerance: Option<f64>,
) -> bool {
    same_seeds
        && interval.is_some_and(|(lo, hi)| {
            lo <= 0.0 && 0.0 <= hi && tolerance.is_none_or(|t| -t <= lo && hi <= t)
        })
}

/// One metric of a setting against the reference, seed by seed.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Paired {
    /// The mean difference over the seeds where both define the metric.
    difference: f64,
    /// Its 95 % interval (`None` from fewer than two seeds).
    interval: Option<(f64, f64)>,
    /// Both define it in the same seeds (no initiation in one and not the other).
    same_seeds: bool,
}

/// Metric `m` of a setting's seeds against the reference's.
fn paired(group: &[[f64; 5]], reference: &[[f64; 5]], m: usize) -> Paired {
    let mut diffs = Vec::new();
    let mut same_seeds = true;
    for (v, r) in group.iter().zip(reference) {
        match (v[m].is_nan(), r[m].is_nan()) {
            (false, false) => diffs.push(v[m] - r[m]),
            (true, true) => {}
            _ => same_seeds = false,
        }
    }
    if diffs.is_empty() {
        // Defined nowhere (no seed initiates): nothing differs.
        return Paired {
            difference: 0.0,
            interval: Some((0.0, 0.0)),
            same_seeds,
        };
    }
    // One seed's bootstrap is the difference itself, a point: no interval.
    let interval = (diffs.len() >= 2)
        .then(|| crate::verify::paired_interval(&diffs))
        .flatten();
    Paired {
        difference: diffs.iter().sum::<f64>() / diffs.len() as f64,
        interval,
        same_seeds,
    }
}

/// The share of `current`'s time that `setting` saves, turn by turn (the two lists are the
/// same turns): the mean and its 95 % bootstrap interval over the turns. The turns pair the
/// settings in time, so the machine's drift, which moves both, largely cancels.
fn saving(setting: &[f64], current: &[f64]) -> (Option<f64>, Option<(f64, f64)>) {
    let shares: Vec<f64> = setting
        .iter()
        .zip(current)
        .map(|(s, c)| 1.0 - s / c)
        .collect();
    if shares.is_empty() {
        return (None, None);
    }
    let mean = shares.iter().sum::<f64>() / shares.len() as f64;
    (Some(mean), crate::verify::paired_interval(&shares))
}

fn steps_mean(cases: &[Summary]) -> f64 {
    cases.iter().map(|c| c.cost.steps as f64).sum::<f64>() / cases.len() as f64
}

/// |a - b|, where a metric missing in both (NaN) agrees and missing in one is an infinite
/// error.
fn difference(a: f64, b: f64) -> f64 {
    match (a.is_nan(), b.is_nan()) {
        (true, true) => 0.0,
        (false, false) => (a - b).abs(),
        _ => f64::INFINITY,
    }
}

/// A setting replaces the current one (`rows[current]`, when it holds) only if the saving's
/// interval over the timing turns lies above this share of the current setting's time:
/// below it, the gain is of the order of the timing's own scatter (settings that are the
/// same computation have measured 0-2 % apart, and the ratio of two settings moved by 5
/// points over four timing runs of one table), and does not pay for a change of the
/// default, which makes every stored case stale. The interval, not one figure, so that a
/// saving near the threshold gives the same choice on every run (session 23's table chose
/// skin_ratio 0.3, saving 5-10 %, in one timing run of four).
pub const MIN_GAIN: f64 = 0.10;

/// The fastest setting other than the reference whose every figure holds
/// ([`figure_holds`]), unless the current setting holds and that one's saving is not shown
/// to exceed [`MIN_GAIN`] (its interval over the turns, else its one figure); the reference
/// only if nothing else holds. The caller asks only with at least
/// [`SEEDS_TO_CHOOSE`] seeds.
///
/// The per-seed rule of earlier tables (every mean |error| at most the seed spread) is
/// reported beside it, not used: it asks a setting to give each seed's cracks again, while a
/// study needs its means, and two independent draws of one distribution differ by 1.13
/// standard deviations on average, so a setting that merely reshuffles the cracks fails it.
pub fn choose(rows: &[SettingRow], current: Option<usize>) -> Option<&SettingRow> {
    let fastest = rows
        .iter()
        .skip(1)
        .filter(|r| r.holds)
        .min_by(|a, b| a.seconds.total_cmp(&b.seconds));
    let current = current.map(|k| &rows[k]).filter(|c| c.holds);
    let clearly_saves = |f: &SettingRow, c: &SettingRow| match f.saving_interval {
        Some((lo, _)) => lo >= MIN_GAIN,
        None => f.seconds <= (1.0 - MIN_GAIN) * c.seconds,
    };
    match (fastest, current) {
        (Some(f), Some(c)) if !std::ptr::eq(f, c) && !clearly_saves(f, c) => Some(c),
        (Some(f), _) => Some(f),
        (None, _) => rows.first(),
    }
}

fn write_outputs(out: &Path, r: &FidelityReport) -> anyhow::Result<()> {
    std::fs::create_dir_all(out)?;
    std::fs::write(out.join("fidelity.json"), serde_json::to_vec_pretty(r)?)?;
    std::fs::write(out.join("fidelity.md"), markdown(r))?;
    std::fs::write(out.join("fidelity.png"), chart(r).to_png()?)?;
    Ok(())
}

/// The table: one row per setting, each error beside the seed spread.
pub fn markdown(r: &FidelityReport) -> String {
    let mut s = String::new();
    s.push_str(&format!(
        "Seeds {:?}; {} particles; errors are mean |setting - reference| over the seeds \
         (same seed, same packing); the last row is the reference's seed-to-seed standard \
         deviation. Drying s = mean steps x the time per step measured on one thread alone \
         (the fastest of {TIMING_ROUNDS} turns over all settings); 'saving' = the share of the \
         current setting's time per step it saves, the mean over the turns and its 95 % \
         interval; 'as run' = the cases' own drying wall time, run several at a time.\n\n",
        r.seeds, r.particles
    ));
    s.push_str(&header(
        &[
            "setting",
            "drying s (1 core)",
            "us/step",
            "saving",
            "steps",
            "as run s",
        ],
        &r.metrics,
        " err",
        Some("within (per seed)"),
    ));
    for row in &r.rows {
        let saving = match (row.saving, row.saving_interval) {
            (Some(m), Some((lo, hi))) => format!(
                "{:+.1} % [{:+.1}, {:+.1}]",
                m * 100.0,
                lo * 100.0,
                hi * 100.0
            ),
            (Some(m), None) => format!("{:+.1} %", m * 100.0),
            _ => String::new(),
        };
        s.push_str(&format!(
            "| {} | {:.1} | {:.0} | {saving} | {:.0} | {:.0} |",
            row.label, row.seconds, row.step_us, row.steps, row.case_seconds
        ));
        for e in &row.errors {
            s.push_str(&format!(" {e:.3} |"));
        }
        s.push_str(if row.acceptable {
            " yes |\n"
        } else {
            " no |\n"
        });
    }
    s.push_str("| seed spread (reference) | | | | | |");
    for e in &r.seed_spread {
        s.push_str(&format!(" {e:.3} |"));
    }
    s.push_str(" |\n\nMeans over seeds:\n\n");
    s.push_str(&header(&["setting"], &r.metrics, "", None));
    for row in &r.rows {
        s.push_str(&format!("| {} |", row.label));
        for v in &row.means {
            s.push_str(&format!(" {v:.3} |"));
        }
        s.push('\n');
    }
    s.push_str(
        "\nDifference of means from the reference (setting - reference, seed by seed paired) \
         and its 95 % seed-bootstrap interval; a figure holds when the interval contains 0 and, \
         where the figure has a tolerance, lies within it:\n\n",
    );
    s.push_str(&header(&["setting"], &r.metrics, "", Some("holds")));
    for row in r.rows.iter().skip(1) {
        s.push_str(&format!("| {} |", row.label));
        for (d, i) in row.difference.iter().zip(&row.interval) {
            match i {
                Some((lo, hi)) => s.push_str(&format!(" {d:+.3} [{lo:+.3}, {hi:+.3}] |")),
                None => s.push_str(&format!(" {d:+.3} [-] |")),
            }
        }
        s.push_str(if row.holds { " yes |\n" } else { " no |\n" });
    }
    // `choose` falls back on the reference, so nothing is chosen only from too few seeds.
    let chosen = match &r.chosen {
        Some(c) => format!("**{c}**"),
        None => format!(
            "none: the rule needs at least {SEEDS_TO_CHOOSE} seeds (this table has {})",
            r.seeds.len()
        ),
    };
    let current = r.current.as_deref().unwrap_or("not in the table");
    s.push_str(&format!(
        "\nChosen (the fastest setting whose every figure holds, with crack count +-1, angle \
         +-10 deg, initiation w +-0.5 %; the current setting, {current}, stays unless the \
         interval of that one's saving lies above {:.0} %): {chosen}\n",
        MIN_GAIN * 100.0
    ));
    s
}

/// A table's heading and rule: the `lead` columns, a column per metric (its name and
/// `suffix`), and the `last` column if any.
fn header(lead: &[&str], metrics: &[String], suffix: &str, last: Option<&str>) -> String {
    let mut cols: Vec<String> = lead.iter().map(|c| c.to_string()).collect();
    cols.extend(metrics.iter().map(|m| format!("{m}{suffix}")));
    cols.extend(last.map(str::to_string));
    format!("| {} |\n|{}\n", cols.join(" | "), "---|".repeat(cols.len()))
}

/// Error over the seed spread against wall time, one series per metric.
pub fn chart(r: &FidelityReport) -> Chart {
    let mut chart = Chart::new(
        "speed against error (baseline)",
        "drying wall time per case, s (1 thread)",
        "error / seed-to-seed spread",
    );
    chart.x.scale = Scale::Log10;
    chart.legend = LegendAt::TopRight;
    let markers = [
        Marker::Circle,
        Marker::Square,
        Marker::Triangle,
        Marker::Cross,
    ];
    for (m, name) in r.metrics.iter().enumerate() {
        let spread = r.seed_spread[m].max(1e-12);
        let points = r
            .rows
            .iter()
            .skip(1)
            .map(|row| (row.seconds, row.errors[m] / spread))
            .filter(|p| p.1.is_finite());
        chart.series.push(
            Series::new(name.clone(), Style::Markers)
                .with_points(points)
                .marker(markers[m % markers.len()]),
        );
    }
    let (lo, hi) = r
        .rows
        .iter()
        .fold((f64::INFINITY, 0.0f64), |(lo, hi), row| {
            (lo.min(row.seconds), hi.max(row.seconds))
        });
    chart.series.push(
        Series::new("= seed spread", Style::Line)
            .with_points([(lo, 1.0), (hi, 1.0)])
            .dashed(),
    );
    chart
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(label: &str, seconds: f64, holds: bool) -> SettingRow {
        SettingRow {
            label: label.into(),
            overrides: Vec::new(),
            seconds,
            step_us: 0.0,
            steps: 0.0,
            case_seconds: 0.0,
            errors: Vec::new(),
            means: Vec::new(),
            values: Vec::new(),
            acceptable: false,
            difference: Vec::new(),
            interval: Vec::new(),
            holds,
            saving: None,
            saving_interval: None,
        }
    }

    #[test]
    fn a_figure_holds_only_with_zero_inside_an_interval_within_its_tolerance() {
        // Unbiased and precise: holds.
        assert!(figure_holds(true, Some((-0.4, 0.6)), Some(1.0)));
        // Unbiased but too noisy to show the difference is within 1: does not hold.
        assert!(!figure_holds(true, Some((-1.3, 1.1)), Some(1.0)));
        // Precise but biased: does not hold, with or without a tolerance.
        assert!(!figure_holds(true, Some((0.1, 0.3)), Some(1.0)));
        assert!(!figure_holds(true, Some((0.1, 0.3)), None));
        // No tolerance: zero inside is enough.
        assert!(figure_holds(true, Some((-30.0, 20.0)), None));
        // Defined in other seeds than the reference's, or without an interval: never.
        assert!(!figure_holds(false, Some((-0.1, 0.1)), Some(1.0)));
        assert!(!figure_holds(true, None, None));
    }

    #[test]
    fn paired_differences_are_taken_seed_by_seed_where_both_define_them() {
        let reference = [
            [3.0, 10.0, 25.0, 0.4, 100.0],
            [5.0, 20.0, f64::NAN, 0.5, 110.0],
        ];
        let setting = [
            [4.0, 10.0, 25.1, 0.4, 90.0],
            [6.0, 20.0, f64::NAN, 0.5, 100.0],
        ];
        // Both seeds one crack more: a mean of +1 and a point interval at +1.
        let p = paired(&setting, &reference, 0);
        assert_eq!(
            (p.difference, p.interval, p.same_seeds),
            (1.0, Some((1.0, 1.0)), true)
        );
        // Initiation w: one seed defines it in both, the other in neither; one difference
        // is no interval.
        let p = paired(&setting, &reference, 2);
        assert!((p.difference - 0.1).abs() < 1e-12 && p.interval.is_none() && p.same_seeds);
        // Defined by the setting where the reference is not: not the same seeds.
        let mut other = setting;
        other[1][2] = 25.0;
        assert!(!paired(&other, &reference, 2).same_seeds);
    }

    #[test]
    fn the_choice_is_the_fastest_setting_that_holds_else_the_reference() {
        let rows = [
            row("reference", 100.0, true),
            row("fast", 20.0, false),
            row("middle", 60.0, true),
            row("slow", 80.0, true),
        ];
        assert_eq!(choose(&rows, None).unwrap().label, "middle");
        // The current setting stays unless the fastest saves a tenth of its time.
        assert_eq!(choose(&rows, Some(3)).unwrap().label, "middle");
        let close = [
            row("reference", 100.0, true),
            row("current", 60.0, true),
            row("faster", 55.0, true),
        ];
        assert_eq!(choose(&close, Some(1)).unwrap().label, "current");
        assert_eq!(choose(&close, None).unwrap().label, "faster");
        let none = [row("reference", 100.0, true), row("fast", 20.0, false)];
        assert_eq!(choose(&none, None).unwrap().label, "reference");
        // With timing turns, the saving's interval decides: a saving of 8-12 % is not
        // shown to exceed the tenth, one of 11-15 % is.
        let mut turns = close.clone();
        turns[2].saving_interval = Some((0.08, 0.12));
        assert_eq!(choose(&turns, Some(1)).unwrap().label, "current");
        turns[2].saving_interval = Some((0.11, 0.15));
        assert_eq!(choose(&turns, Some(1)).unwrap().label, "faster");
    }

    #[test]
    fn the_saving_is_taken_turn_by_turn() {
        // The machine slowed in the second turn; the setting saved a fifth in both.
        let (mean, interval) = saving(&[8.0, 12.0], &[10.0, 15.0]);
        assert!((mean.unwrap() - 0.2).abs() < 1e-12);
        let (lo, hi) = interval.unwrap();
        assert!((lo - 0.2).abs() < 1e-12 && (hi - 0.2).abs() < 1e-12);
        assert_eq!(saving(&[], &[]), (None, None));
    }

    #[test]
    fn settings_are_the_reference_and_those_named_in_table_order() {
        let picked = selected(&["drying_speedup=2".into(), "dt_safety=0.8".into()]).unwrap();
        let labels: Vec<&str> = picked.iter().map(|s| s.0).collect();
        assert_eq!(labels, ["reference", "dt_safety=0.8", "drying_speedup=2"]);
        assert_eq!(selected(&[]).unwrap().len(), SETTINGS.len());
        let err = selected(&["dt_safety=0.7".into()]).unwrap_err().to_string();
        assert!(
            err.contains("--settings: no setting 'dt_safety=0.7'"),
            "{err}"
        );
    }
}
