//! `mudcrack export`, `mudcrack import-peer` and `mudcrack verify ...`: the engine checked
//! against another code on the same inputs (docs/VERIFICATION.md, `peers/yade/`).

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::Context;
use mudcrack_engine::Control;
use mudcrack_engine::exchange::{self, trace};
use mudcrack_engine::run::PackingStore;
use mudcrack_store::packings::PackingDir;
use mudcrack_store::peer::{self, PeerError};

use crate::common::{BadInput, EngineArgs, output_dir, scene_from};

#[derive(Debug, clap::Args)]
pub struct ExportArgs {
    /// A finished case directory (`run --out`, or a service case under `data/cases/`): its
    /// sample is prepared again from its scene. Without DIR: the scene of --scene and --set.
    #[arg(value_name = "DIR", conflicts_with_all = ["scene", "sets"])]
    dir: Option<PathBuf>,
    /// Scene JSON file (without DIR); default: the baseline scene.
    #[arg(long, value_name = "FILE")]
    scene: Option<PathBuf>,
    /// Override one scene parameter, as `run --set` (without DIR). Repeatable.
    #[arg(long = "set", value_name = "NAME=VALUE")]
    sets: Vec<String>,
    /// The JSON file to write.
    #[arg(long, value_name = "FILE")]
    out: PathBuf,
    #[command(flatten)]
    engine: EngineArgs,
}

#[derive(Debug, clap::Args)]
pub struct ImportArgs {
    /// The start state the other code ran (`mudcrack export`).
    #[arg(value_name = "START")]
    start: PathBuf,
    /// The other code's run: breaks.csv, end.csv and run.json (peers/yade/mudcrack_peer.py dry).
    #[arg(value_name = "RUN_DIR")]
    run: PathBuf,
    /// The case directory to make (must not exist).
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Import a run that stopped before the final water content (`mudcrack_peer.py
    /// --max-wall`, `--w-end`; refused without this). Its case ends at the run's w_end_pct,
    /// and `verify compare` reads it only down to there.
    #[arg(long)]
    stopped_early: bool,
}

#[derive(Debug, clap::Subcommand)]
pub enum VerifyCommand {
    /// Write the exact cases (two disks, a lattice, a drying bar) as JSON into DIR.
    Cases {
        #[arg(long, value_name = "DIR")]
        out: PathBuf,
        #[command(flatten)]
        engine: EngineArgs,
    },
    /// Step an exact case and write PREFIX_particles.csv and PREFIX_links.csv.
    Trace {
        #[arg(value_name = "CASE")]
        case: PathBuf,
        #[arg(long, value_name = "PREFIX")]
        out: PathBuf,
    },
    /// Compare two traces of an exact case (A, mudcrack's, gives the scales); exits 1 when
    /// a quantity differs by more than --tolerance relative, or a bond breaks at another step.
    Diff {
        #[arg(value_name = "CASE")]
        case: PathBuf,
        #[arg(value_name = "PREFIX_A")]
        a: PathBuf,
        #[arg(value_name = "PREFIX_B")]
        b: PathBuf,
        #[arg(long, value_name = "REL", default_value_t = 1e-9)]
        tolerance: f64,
        /// Compare the steps up to this one only.
        #[arg(long, value_name = "STEP")]
        until: Option<u64>,
    },
    /// Both codes' runs of every seed in DIR (peers/yade/compare.sh dry: DIR/seedK/mudcrack
    /// and DIR/seedK/yade), analysed alike: each figure's means and the paired difference
    /// with its 95 % seed-bootstrap interval, as a Markdown table (and JSON with --json).
    /// A seed whose peer run stopped early (`mudcrack_peer.py --max-wall`) is compared down
    /// to the water content it reached, on the figures defined there.
    Compare {
        #[arg(value_name = "DIR")]
        dir: PathBuf,
        /// Print the rows as JSON instead of the table.
        #[arg(long)]
        json: bool,
    },
    /// sigma_t and E of a mudcrack tensile case and of another code's curve (curve.csv, read
    /// by the same rules), as JSON.
    Tensile {
        #[arg(value_name = "CASE_DIR")]
        ours: PathBuf,
        #[arg(value_name = "RUN_DIR")]
        peer: PathBuf,
    },
}

fn packing_control(engine: &EngineArgs) -> anyhow::Result<Option<PackingDir>> {
    Ok(engine.packing_dir()?.map(PackingDir::new))
}

pub fn export(args: &ExportArgs) -> anyhow::Result<()> {
    let packings = packing_control(&args.engine)?;
    let ctrl = Control {
        packings: packings.as_ref().map(|p| p as &dyn PackingStore),
        ..Default::default()
    };
    let pool = args.engine.pool()?;
    let start = match &args.dir {
        Some(dir) => pool
            .install(|| peer::start_state_of_case(dir, &ctrl))
            .map_err(bad_peer_input)?,
        None => {
            let scene = scene_from(args.scene.as_deref(), &args.sets)?;
            pool.install(|| exchange::start_state(&scene, &ctrl))
                .context("cannot prepare the sample")?
        }
    };
    peer::write_json(&args.out, &start)?;
    writeln!(
        std::io::stdout().lock(),
        "{}: {} particles, {} bonds ({} soil-base), case {}",
        args.out.display(),
        start.particles.len(),
        start.bonds.len(),
        start.packing.soil_base_bonds,
        &start.content_hash[..12]
    )?;
    Ok(())
}

/// Input errors of the exchange files are the user's (exit 2 with the field named).
fn bad_peer_input(e: PeerError) -> anyhow::Error {
    match e {
        PeerError::Input { .. } | PeerError::Exchange(_) => BadInput(e.to_string()).into(),
        other => other.into(),
    }
}

pub fn import(args: &ImportArgs) -> anyhow::Result<()> {
    let start = peer::read_start_state(&args.start).map_err(bad_peer_input)?;
    let summary =
        peer::import(&start, &args.run, &args.out, args.stopped_early).map_err(bad_peer_input)?;
    let m = summary.metrics.as_ref();
    writeln!(
        std::io::stdout().lock(),
        "{}: {} broken bonds ({} soil-base), {} main cracks",
        args.out.display(),
        summary.microcracks.total,
        summary.microcracks.soil_base,
        m.map_or(0, |m| m.main_cracks)
    )?;
    Ok(())
}

pub fn verify(cmd: &VerifyCommand) -> anyhow::Result<()> {
    match cmd {
        VerifyCommand::Cases { out, engine } => {
            output_dir("--out", out)?;
            let packings = packing_control(engine)?;
            let ctrl = Control {
                packings: packings.as_ref().map(|p| p as &dyn PackingStore),
                ..Default::default()
            };
            let cases = engine
                .pool()?
                .install(|| exchange::cases::all(&ctrl))
                .context("cannot prepare the exact cases")?;
            for c in &cases {
                let path = out.join(format!("{}.json", c.name));
                peer::write_json(&path, c)?;
                println!("{}", path.display());
            }
            Ok(())
        }
        VerifyCommand::Trace { case, out } => {
            let c = read_case(case)?;
            let t = trace::run(&c).map_err(|e| match e {
                trace::TraceError::Input(e) => BadInput(format!("{}: {e}", case.display())).into(),
                other => anyhow::Error::from(other),
            })?;
            if let Some(dir) = out.parent().filter(|p| !p.as_os_str().is_empty()) {
                output_dir("--out", dir)?;
            }
            let (a, b) = peer::write_trace(out, &t)?;
            println!("{}\n{}", a.display(), b.display());
            Ok(())
        }
        VerifyCommand::Diff {
            case,
            a,
            b,
            tolerance,
            until,
        } => {
            let c = read_case(case)?;
            let ta = peer::read_trace(a).map_err(bad_peer_input)?;
            let tb = peer::read_trace(b).map_err(bad_peer_input)?;
            let d = trace::diff_until(&c, &ta, &tb, until.unwrap_or(u64::MAX));
            let mut err = std::io::stderr().lock();
            writeln!(
                err,
                "{}: {} steps compared, {} particle records unmatched, {} bonds break at the same step, {} do not",
                c.name,
                d.steps,
                d.unmatched_particles,
                d.same_breaks,
                d.breaks.len()
            )?;
            writeln!(
                err,
                "{:<14} {:>12} {:>12} {:>10}  where",
                "quantity", "max |diff|", "scale", "relative"
            )?;
            for q in &d.quantities {
                writeln!(
                    err,
                    "{:<14} {:>12.3e} {:>12.3e} {:>10.2e}  step {} at {}",
                    q.quantity, q.max_abs, q.scale, q.rel, q.at_step, q.at
                )?;
            }
            for b in d.breaks.iter().take(10) {
                writeln!(
                    err,
                    "bond {}-{} breaks at step {:?} and {:?}",
                    b.i, b.j, b.step_a, b.step_b
                )?;
            }
            drop(err);
            println!("{}", serde_json::to_string_pretty(&d)?);
            let same = d.worst() <= *tolerance && d.breaks.is_empty() && d.unmatched_particles == 0;
            if !same {
                anyhow::bail!(
                    "the traces differ: worst relative difference {:.2e} (tolerance {tolerance:.0e}), {} bonds break at other steps",
                    d.worst(),
                    d.breaks.len()
                );
            }
            Ok(())
        }
        VerifyCommand::Compare { dir, json } => {
            let pairs = seed_pairs(dir)?;
            if pairs.is_empty() {
                return Err(BadInput(format!(
                    "{}: no seedK directory with both mudcrack/ and yade/ done",
                    dir.display()
                ))
                .into());
            }
            let rows = mudcrack_study::verify::compare(&pairs);
            if *json {
                println!("{}", serde_json::to_string_pretty(&rows)?);
            } else {
                print!("{}", mudcrack_study::verify::markdown(&rows, "YADE"));
            }
            Ok(())
        }
        VerifyCommand::Tensile { ours, peer: run } => {
            let summary = mudcrack_store::case::read_summary(ours)
                .with_context(|| format!("cannot read the case in {}", ours.display()))?;
            let t = summary
                .tensile
                .ok_or_else(|| BadInput(format!("{}: not a tensile test", ours.display())))?;
            let curve = read_curve(&run.join("curve.csv")).map_err(bad_peer_input)?;
            let (peak, strain_at_peak, e_mpa) = mudcrack_engine::tensile::curve_figures(&curve);
            let out = serde_json::json!({
                "w_pct": t.result.w_pct,
                "mudcrack": {"sigma_t_kpa": t.result.sigma_t_kpa, "e_mpa": t.result.e_mpa,
                             "strain_at_peak": t.result.strain_at_peak},
                "peer": {"sigma_t_kpa": peak, "e_mpa": e_mpa, "strain_at_peak": strain_at_peak},
                "relative_difference": {"sigma_t": peak / t.result.sigma_t_kpa - 1.0,
                                        "e": e_mpa / t.result.e_mpa - 1.0},
            });
            println!("{}", serde_json::to_string_pretty(&out)?);
            Ok(())
        }
    }
}

fn read_case(path: &Path) -> anyhow::Result<trace::ExactCase> {
    let c: trace::ExactCase = peer::read_json(path).map_err(bad_peer_input)?;
    c.start
        .validate()
        .map_err(|e| BadInput(format!("{}: start.{e}", path.display())))?;
    Ok(c)
}

fn read_curve(path: &Path) -> Result<Vec<(f64, f64)>, PeerError> {
    let text = std::fs::read_to_string(path).map_err(|source| PeerError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let mut curve = Vec::new();
    for (k, line) in text.lines().skip(1).enumerate() {
        let bad = || PeerError::Input {
            file: path.display().to_string(),
            reason: format!("row {}: expected strain,stress_kpa", k + 1),
        };
        let (a, b) = line.split_once(',').ok_or_else(bad)?;
        curve.push((
            a.trim().parse().map_err(|_| bad())?,
            b.trim().parse().map_err(|_| bad())?,
        ));
    }
    Ok(curve)
}

/// The seeds of a comparison directory whose two runs are both done, in seed order: each
/// run analysed with the current crack rules, from its own files.
fn seed_pairs(
    dir: &Path,
) -> anyhow::Result<Vec<(mudcrack_study::verify::Run, mudcrack_study::verify::Run)>> {
    let mut seeds: Vec<(u64, PathBuf)> = std::fs::read_dir(dir)
        .with_context(|| format!("cannot read {}", dir.display()))?
        .filter_map(|e| e.ok())
        .filter_map(|e| {
            let name = e.file_name().to_string_lossy().into_owned();
            let seed = name.strip_prefix("seed")?.parse().ok()?;
            Some((seed, e.path()))
        })
        .filter(|(_, p)| {
            p.join("mudcrack/summary.json").is_file() && p.join("yade/summary.json").is_file()
        })
        .collect();
    seeds.sort();
    let run = |d: PathBuf| -> anyhow::Result<mudcrack_study::verify::Run> {
        let summary = mudcrack_store::case::read_summary(&d)?;
        let metrics = mudcrack_store::case::reanalyse(&d, &summary.scene)
            .with_context(|| format!("cannot analyse {}", d.display()))?;
        let microcracks = mudcrack_store::results::read_microcracks(
            &d.join(mudcrack_store::results::MICROCRACKS),
        )?;
        // A peer run given a wall-time limit stops above the schedule's end (`run.json`'s
        // w_end_pct); mudcrack's own runs dry to it.
        let stopped = summary.w_final_pct > summary.scene.drying.w_final_pct + 1e-6;
        Ok(mudcrack_study::verify::Run {
            length_mm: summary.scene.sample.length_mm,
            stopped_at_pct: stopped.then_some(summary.w_final_pct),
            metrics,
            microcracks,
        })
    };
    seeds
        .into_iter()
        .map(|(_, p)| Ok((run(p.join("mudcrack"))?, run(p.join("yade"))?)))
        .collect()
}
