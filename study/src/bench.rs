//! `mudcrack bench`: throughput of the drying step on the real code path
//! (`Desiccation::advance`), at several thread counts and sample sizes.
//!
//! Sizes are made from one settled packing of the scene (deposited once, then kept in the
//! packing store): a fraction below 1 keeps the part of the sample at x < fraction *
//! length, a whole number k lays k copies side by side. Every size has the scene's local
//! structure (bonds per particle, contacts per particle), so the time per particle-step
//! tells how the step scales with the particle count alone.

use std::io::Write;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;
use mudcrack_engine::run::{Desiccation, PackingStore, desiccation_spec};
use mudcrack_engine::sample::{self, DepositionInputs};
use mudcrack_engine::step::BlockShape;
use mudcrack_engine::{Control, Scene};
use serde::Serialize;

#[derive(Debug, clap::Args)]
pub struct BenchArgs {
    /// Scene JSON file; default: the baseline scene.
    #[arg(long, value_name = "FILE")]
    pub scene: Option<PathBuf>,
    /// Override one scene parameter, e.g. `numerics.skin_ratio=0.2`. Repeatable.
    #[arg(long = "set", value_name = "NAME=VALUE")]
    pub sets: Vec<String>,
    /// Thread counts to measure.
    #[arg(long, value_delimiter = ',', default_value = "1,2")]
    pub threads: Vec<usize>,
    /// Sample sizes, as multiples of the scene's sample length (below 1: a window of it).
    #[arg(long, value_delimiter = ',', default_value = "1")]
    pub sizes: Vec<f64>,
    /// Particle-steps per timed repetition (the step count follows from the size).
    #[arg(long, default_value_t = 5.0e7)]
    pub work: f64,
    /// Timed repetitions per measurement; the table gives the best and the median.
    #[arg(long, default_value_t = 3)]
    pub repeats: usize,
    /// Where settled packings are kept (shared with `serve --data DIR`).
    #[arg(long, value_name = "DIR", default_value = "data/packings")]
    pub packings: PathBuf,
    /// Particles per tile and steps per block of the time-skewed steps
    /// (`TILE,STEPS`; STEPS 0 takes one step at a time); default: the engine's.
    #[arg(long, value_delimiter = ',', value_name = "TILE,STEPS")]
    pub block: Option<Vec<usize>>,
    /// Also write the rows as JSON to FILE.
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
}

/// One measurement.
#[derive(Debug, Clone, Serialize)]
pub struct BenchRow {
    pub size: f64,
    pub particles: usize,
    pub contacts: usize,
    pub threads: usize,
    pub steps: u64,
    /// Particle-steps per second: best repetition, and median.
    pub best: f64,
    pub median: f64,
    /// Nanoseconds per particle-step at the median.
    pub ns_per_particle_step: f64,
    /// Steps taken in time-skewed blocks, of all steps of the case so far.
    pub blocked_fraction: f64,
}

/// Measures every size and thread count of `args`; the packing comes from `store` (the
/// caller's store for `args.packings`), deposited and kept there if it is not yet.
pub fn bench(
    args: &BenchArgs,
    scene: &Scene,
    store: &dyn PackingStore,
) -> anyhow::Result<Vec<BenchRow>> {
    let block = match args.block.as_deref() {
        None => None,
        Some(&[tile, steps]) => Some(BlockShape { tile, steps }),
        Some(other) => anyhow::bail!("--block: TILE,STEPS, two numbers, not {other:?}"),
    };
    let spec = desiccation_spec(scene);
    let t = Instant::now();
    let (settled, deposition) = sample::load_or_deposit(
        &DepositionInputs::new(scene, &spec),
        Some(store),
        &Control::default(),
    )?;
    if deposition.is_some() {
        eprintln!(
            "depositing the packing took {:.0} s (kept in {} for the next run)",
            t.elapsed().as_secs_f64(),
            args.packings.display()
        );
    }
    let mut rows = Vec::new();
    for &size in &args.sizes {
        anyhow::ensure!(
            size > 0.0 && (size < 1.0 || size.fract() == 0.0),
            "--sizes: {size} is neither a fraction below 1 nor a whole number"
        );
        let (sized, length) = if size < 1.0 {
            (settled.window(size * spec.length), size * spec.length)
        } else {
            (
                settled.tiled(size as usize, spec.length),
                size * spec.length,
            )
        };
        let sized_scene = scene.with("sample.length_mm", (length * 1e3).into())?;
        let prepared = sample::finish(&sized_scene, desiccation_spec(&sized_scene), sized);
        for &threads in &args.threads {
            let (rates, case, steps) = throughput(
                &sized_scene,
                &prepared,
                threads,
                args.work,
                args.repeats,
                u64::MAX,
                block,
            )?;
            let median = rates[rates.len() / 2];
            let n = case.world.particles.n_free;
            let row = BenchRow {
                size,
                particles: n,
                contacts: case.world.contacts.len(),
                threads,
                steps,
                best: *rates.last().expect("one repetition"),
                median,
                ns_per_particle_step: 1e9 / median,
                blocked_fraction: case.stepper.block_stats.steps as f64
                    / case.world.step.max(1) as f64,
            };
            // Not println!: it panics on a closed stdout (`bench | head`).
            writeln!(
                std::io::stdout().lock(),
                "{:>6} x  {:>8} particles  {:>8} contacts  {} thread(s)  {:>6} steps  best {:>6.2} M/s  median {:>6.2} M/s  {:>6.1} ns/particle-step  {:>3.0} % in blocks",
                row.size,
                row.particles,
                row.contacts,
                row.threads,
                row.steps,
                row.best / 1e6,
                row.median / 1e6,
                row.ns_per_particle_step,
                100.0 * row.blocked_fraction
            )?;
            rows.push(row);
        }
    }
    if let Some(path) = &args.json {
        std::fs::write(path, serde_json::to_vec_pretty(&rows)?)
            .with_context(|| format!("cannot write {}", path.display()))?;
    }
    Ok(rows)
}

/// Particle-steps per second of the drying of `prepared` (for `scene`) on `threads`
/// threads: `repeats` timed runs of about `work` particle-steps each (at most `max_steps`
/// steps) after a warm-up, sorted; the case as it was left; and the steps per run. `block`
/// replaces the engine's shape of time-skewed blocks.
pub fn throughput<'a>(
    scene: &'a Scene,
    prepared: &sample::Prepared,
    threads: usize,
    work: f64,
    repeats: usize,
    max_steps: u64,
    block: Option<BlockShape>,
) -> anyhow::Result<(Vec<f64>, Desiccation<'a>, u64)> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .context("a thread pool")?;
    let mut case = Desiccation::from_prepared(scene, prepared.clone(), Instant::now());
    case.stepper.block = block;
    let n = case.world.particles.n_free;
    let steps = ((work / n as f64).ceil() as u64).clamp(10, max_steps.max(10));
    let mut rates = pool.install(|| -> anyhow::Result<Vec<f64>> {
        // Warm-up: the first snapshot, the first rebuild, caches.
        let mut take = |count: u64| -> anyhow::Result<()> {
            let last = case.world.step + count;
            while case.world.step < last {
                anyhow::ensure!(
                    case.advance_until(last)?,
                    "the drying ended inside the benchmark"
                );
            }
            Ok(())
        };
        take(20)?;
        let mut rates = Vec::new();
        for _ in 0..repeats.max(1) {
            let t = Instant::now();
            take(steps)?;
            rates.push(n as f64 * steps as f64 / t.elapsed().as_secs_f64());
        }
        Ok(rates)
    })?;
    rates.sort_by(f64::total_cmp);
    Ok((rates, case, steps))
}
