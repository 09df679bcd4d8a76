//! `mudcrack scene` and `mudcrack run`: one case, with a progress bar, its results into a
//! directory and a summary of them on stdout.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::Duration;

use anyhow::Context;
use indicatif::{ProgressBar, ProgressStyle};
use mudcrack_engine::run::PackingStore;
use mudcrack_engine::{Control, Progress, Scene, Stage};
use mudcrack_store::case::{self, Summary};
use mudcrack_store::packings::PackingDir;

use crate::analyse::crack_table;
use crate::common::{EngineArgs, output_dir, scene_from};

#[derive(Debug, clap::Args)]
pub(crate) struct RunArgs {
    /// Scene JSON file (missing fields take their defaults); default: the baseline scene.
    #[arg(long, value_name = "FILE")]
    scene: Option<PathBuf>,
    /// Override one scene parameter by its dotted name, e.g. `base.bond_factor=0.1`
    /// (value parsed as JSON, else taken as a string). Repeatable.
    #[arg(long = "set", value_name = "NAME=VALUE")]
    sets: Vec<String>,
    /// Directory for summary.json and the Parquet tables (created if missing).
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    #[command(flatten)]
    engine: EngineArgs,
}

pub(crate) fn load_scene(args: &RunArgs) -> anyhow::Result<Scene> {
    scene_from(args.scene.as_deref(), &args.sets)
}

pub(crate) fn run(args: &RunArgs) -> anyhow::Result<()> {
    // Validate everything before any work or any file: bad input leaves nothing behind.
    let scene = load_scene(args)?;
    // Then the output directories, still before the simulation.
    output_dir("--out", &args.out)?;
    let packing_dir = args.engine.packing_dir()?;
    let pool = args.engine.pool()?;

    let bar = ProgressBar::new(1000);
    bar.set_style(
        ProgressStyle::with_template(
            // Short enough for an 80-column terminal: a wrapped bar redraws as a scroll.
            "{prefix:>10} [{bar:24}] {percent:>3}%  w {msg}  ETA {eta}",
        )
        .expect("a valid template")
        .progress_chars("=> "),
    );
    bar.set_prefix("starting");
    bar.enable_steady_tick(Duration::from_millis(500));
    let stage = Mutex::new(None::<Stage>);
    let on_progress = |p: &Progress| {
        let mut current = stage.lock().unwrap_or_else(|e| e.into_inner());
        if *current != Some(p.stage) {
            // Each stage has its own pace: restart the bar so the ETA is the stage's.
            *current = Some(p.stage);
            bar.reset();
            bar.set_prefix(stage_name(p.stage));
        }
        bar.set_message(format!("{:.2} %  {} broken", p.w_pct, p.bonds_broken));
        bar.set_position((p.fraction.clamp(0.0, 1.0) * 1000.0) as u64);
    };
    let packings = packing_dir.as_ref().map(PackingDir::new);
    let ctrl = Control {
        cancel: None,
        progress: Some(&on_progress),
        packings: packings.as_ref().map(|p| p as &dyn PackingStore),
    };
    let outcome = pool.install(|| mudcrack_engine::run(&scene, &ctrl));
    bar.finish_and_clear();
    let outcome = outcome.context("the case failed")?;

    // The pictures are drawn in parallel, on the case's threads too.
    let summary = pool
        .install(|| case::write_case_dir(&args.out, &scene, &outcome))
        .with_context(|| format!("cannot write results into {}", args.out.display()))?;
    report(&summary, &args.out)?;
    let kept = match (&packing_dir, outcome.cost.packing_reused) {
        (Some(dir), true) => format!("packing reused from {}", dir.display()),
        (Some(dir), false) => format!("packing deposited and kept in {}", dir.display()),
        (None, _) => "packing deposited (no packing cache)".to_string(),
    };
    writeln!(std::io::stdout().lock(), "{kept}")?;
    Ok(())
}

pub(crate) fn stage_name(stage: Stage) -> &'static str {
    match stage {
        Stage::Depositing => "depositing",
        Stage::Drying => "drying",
        Stage::Loading => "loading",
    }
}

pub(crate) fn report(s: &Summary, out_dir: &Path) -> std::io::Result<()> {
    let mut out = std::io::stdout().lock();
    let p = &s.packing;
    writeln!(
        out,
        "{} soil + {} base particles, {:.2} bonds per particle, area fraction {:.3}",
        p.soil_particles, p.base_particles, p.bonds_per_particle, p.area_fraction
    )?;
    let m = &s.microcracks;
    writeln!(
        out,
        "{} micro-cracks ({} tension, {} shear; {} soil-base), final w {:.2} %",
        m.total, m.tension, m.shear, m.soil_base, s.w_final_pct
    )?;
    if let Some(f) = &m.first {
        writeln!(
            out,
            "first broken bond ({}) at t = {:.4} s, w = {:.2} %, (x, y) = ({:.2}, {:.2}) mm",
            f.kind.as_str(),
            f.time_s,
            f.w_pct,
            f.x_m * 1e3,
            f.y_m * 1e3
        )?;
    }
    if let Some(c) = &s.metrics
        && let (Some(w), Some(x), Some(y)) = (
            c.first_microcrack_w_pct,
            c.first_microcrack_x_m,
            c.first_microcrack_y_m,
        )
    {
        writeln!(
            out,
            "first soil-soil micro-crack at w = {w:.2} %, (x, y) = ({:.2}, {:.2}) mm",
            x * 1e3,
            y * 1e3
        )?;
    }
    if let Some(c) = &s.metrics {
        writeln!(
            out,
            "{} main cracks ({} from the base), {} minor clusters",
            c.main_cracks, c.bottom_initiated_cracks, c.minor_clusters
        )?;
        if !c.cracks.is_empty() {
            write!(out, "{}", crack_table(&c.cracks))?;
        }
    }
    if let Some(t) = &s.tensile {
        writeln!(
            out,
            "tensile test at w = {:.2} %: sigma_t = {:.2} kPa (paper Eq. 13: {:.2} kPa), \
             E = {:.3} MPa (paper Eq. 14: {:.3} MPa)",
            t.result.w_pct,
            t.result.sigma_t_kpa,
            t.paper_sigma_t_kpa,
            t.result.e_mpa,
            t.paper_e_mpa
        )?;
    }
    let threads = s.cost.threads;
    writeln!(
        out,
        "{} steps in {:.1} s on {threads} thread{}; results in {}",
        s.cost.steps,
        s.cost.wall_seconds,
        if threads == 1 { "" } else { "s" },
        out_dir.display()
    )
}

pub(crate) fn print_scene() -> anyhow::Result<()> {
    let text = serde_json::to_string_pretty(&Scene::default())?;
    writeln!(std::io::stdout().lock(), "{text}")?;
    Ok(())
}
