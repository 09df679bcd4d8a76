//! `mudcrack calibrate`: the bond laws fitted to a soil's tensile strength and modulus.

use std::io::Write;
use std::path::PathBuf;

use anyhow::Context;
use mudcrack_engine::Control;
use mudcrack_engine::calibrate::Options;
use mudcrack_engine::run::PackingStore;
use mudcrack_store::packings::PackingDir;

use crate::common::{BadInput, EngineArgs, output_dir, scene_from};

#[derive(Debug, clap::Args)]
pub(crate) struct CalibrateArgs {
    /// Scene JSON file of the cases to calibrate for: its tensile specimen (`tensile.*`),
    /// packing recipe (`sample.*`), numerics and start laws; default: the baseline scene.
    #[arg(long, value_name = "FILE")]
    scene: Option<PathBuf>,
    /// Override one scene parameter, as `run --set`. Repeatable.
    #[arg(long = "set", value_name = "NAME=VALUE")]
    sets: Vec<String>,
    /// Targets as a CSV table with columns w_pct, sigma_t_kpa, e_mpa; default: Eqs. 13-14.
    #[arg(long, value_name = "FILE")]
    targets: Option<PathBuf>,
    /// Water contents of the default targets (Eqs. 13-14), %, comma-separated; default: five
    /// from drying.w_final_pct to drying.w_initial_pct.
    #[arg(
        long,
        value_name = "W,...",
        value_delimiter = ',',
        conflicts_with = "targets"
    )]
    w: Option<Vec<f64>>,
    /// Seeds (packings) of the tensile tests at each water content, comma-separated;
    /// default 1,2,3.
    #[arg(long, value_name = "S,...", value_delimiter = ',')]
    seeds: Option<Vec<u64>>,
    /// Largest accepted relative misfit of either quantity at any water content.
    #[arg(long, value_name = "FRACTION", default_value_t = Options::default().tolerance)]
    tolerance: f64,
    /// Rounds of tensile tests before giving up (the first measures the start laws).
    #[arg(long, value_name = "N", default_value_t = Options::default().max_iterations)]
    max_iterations: usize,
    /// Directory for laws.json, calibration.json and fig7.png (created if missing).
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    #[command(flatten)]
    engine: EngineArgs,
}

pub(crate) fn calibrate(args: &CalibrateArgs) -> anyhow::Result<()> {
    use mudcrack_engine::calibrate::{Targets, calibrate};
    use mudcrack_service::calibration::{self, CalibrationSpec};
    // Everything is checked before any test runs or any file is written.
    let scene = scene_from(args.scene.as_deref(), &args.sets)?;
    let targets = match (&args.targets, &args.w) {
        (Some(path), _) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("cannot read {}", path.display()))?;
            calibration::targets_from_csv(&text).map_err(|e| {
                BadInput(format!(
                    "--targets {}: {}: {}",
                    path.display(),
                    e.field,
                    e.reason
                ))
            })?
        }
        (None, w) => match Targets::paper() {
            Targets::Laws {
                sigma_t_kpa, e_mpa, ..
            } => Targets::Laws {
                sigma_t_kpa,
                e_mpa,
                w_pct: w.clone(),
            },
            table => table,
        },
    };
    let spec = CalibrationSpec {
        targets,
        seeds: args
            .seeds
            .clone()
            .unwrap_or_else(|| Options::default().seeds),
        tolerance: args.tolerance,
        max_iterations: args.max_iterations,
        ..CalibrationSpec::default()
    };
    let resolved = spec
        .resolve_on(scene)
        .map_err(|e| BadInput(format!("{}: {}", e.field, e.reason)))?;
    output_dir("--out", &args.out)?;
    let packing_dir = args.engine.packing_dir()?;
    let store = packing_dir.as_ref().map(PackingDir::new);
    let pool = args.engine.pool()?;
    let ctrl = Control {
        packings: store.as_ref().map(|s| s as &dyn PackingStore),
        ..Control::default()
    };
    let (n_w, n_seeds) = (resolved.targets.len(), resolved.options.seeds.len());
    let mut out = std::io::stdout();
    writeln!(
        out,
        "calibrating laws.tn and laws.ec: {n_w} water contents x {n_seeds} seeds per round, tolerance {} %",
        100.0 * resolved.options.tolerance
    )?;
    let started = std::time::Instant::now();
    let mut log_error = None;
    let cal = pool.install(|| {
        calibrate(&resolved.scene, &resolved.targets, &resolved.options, &ctrl, &mut |it| {
            let misfits = it
                .points
                .iter()
                .map(|p| format!("{:+.1}/{:+.1}", 100.0 * p.residual_sigma_t, 100.0 * p.residual_e))
                .collect::<Vec<_>>()
                .join(" ");
            let line = writeln!(
                out,
                "round {}: worst misfit {:.2} % ({:.0} s); sigma_t/E misfit % by w: {misfits}\n  tn = {:.4} + {:.4} exp(-{:.5} w) N, ec = {:.4} + {:.4} exp(-{:.5} w) MPa",
                it.index,
                100.0 * it.worst_residual,
                started.elapsed().as_secs_f64(),
                it.laws.tn.offset, it.laws.tn.scale, it.laws.tn.rate,
                it.laws.ec.offset, it.laws.ec.scale, it.laws.ec.rate,
            );
            if let Err(e) = line {
                log_error.get_or_insert(e);
            }
        })
    });
    if let Some(e) = log_error {
        return Err(e.into());
    }
    let cal = cal?;
    calibration::write_dir(&args.out, &cal)?;
    writeln!(
        out,
        "\n{}\n{} tensile tests in {:.0} s; the check runs the calibrated laws on the packings \
         the cases will deposit\n{}\nwritten: {}/laws.json, calibration.json, fig7.png",
        calibration::residual_table(&cal),
        cal.tests,
        started.elapsed().as_secs_f64(),
        serde_json::to_string(&calibration::laws_json(&cal))?,
        args.out.display()
    )?;
    let check = cal.check.worst_residual;
    if check > cal.options.tolerance {
        writeln!(
            out,
            "note: the check (the calibrated laws on the packings the cases deposit) misses by up \
             to {:.1} %, beyond the tolerance: that is the packing's seed noise, which more seeds \
             (--seeds) average down",
            100.0 * check
        )?;
    }
    if !cal.converged {
        anyhow::bail!(
            "the targets were not met within {} % in {} rounds: the best fit (round {}, worst misfit {:.2} %) is written",
            100.0 * cal.options.tolerance,
            cal.iterations.len(),
            cal.best,
            100.0 * cal.fitted().worst_residual
        );
    }
    Ok(())
}
