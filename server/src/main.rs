//! `mudcrack`: run desiccation-cracking cases of the DEM engine from the command line.

use std::io::{IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Mutex;
use std::time::Duration;

use anyhow::Context;
use clap::{Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use mudcrack::case::{self, Summary};
use mudcrack::exec::ExecutorConfig;
use mudcrack::exec::slurm::SlurmConfig;
use mudcrack::packings::PackingDir;
use mudcrack_engine::calibrate::Options;
use mudcrack_engine::cracks::Crack;
use mudcrack_engine::render::RenderOptions;
use mudcrack_engine::run::PackingStore;
use mudcrack_engine::{Control, Progress, Scene, SceneError, Stage};

/// The data directory of `serve` and `reanalyse` unless `--data` says otherwise.
const DEFAULT_DATA_DIR: &str = "data";

#[derive(Debug, Parser)]
#[command(
    name = "mudcrack",
    version,
    about = "DEM simulation of soil desiccation cracking"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Print the default scene (the paper's baseline) as JSON.
    Scene,
    /// Run one case and write its results into a directory.
    Run(RunArgs),
    /// Start the HTTP API and the worker pool on a data directory.
    Serve(ServeArgs),
    /// Redraw the PNG pictures of a finished run from its Parquet files.
    Render(RenderArgs),
    /// Write the snapshots of a finished run as legacy VTK files (points and lines) into DIR/vtk.
    ExportVtk(ExportVtkArgs),
    /// Re-run the crack analysis of a finished run (other thresholds with --set cracks.NAME=V):
    /// the case metrics with the main cracks as JSON on stdout, a table of the main cracks on
    /// stderr; writes nothing.
    Analyse(AnalyseArgs),
    /// Apply the current crack analysis to every finished desiccation case of a data
    /// directory: rewrites each case's summary.json metrics and cracks.parquet and the
    /// metrics in the database (reused cases too). Safe while `serve` runs; a second run
    /// changes nothing.
    Reanalyse(ReanalyseArgs),
    /// Calibrate the bond laws (laws.tn, laws.ec) so that the direct tensile test gives a
    /// soil's laboratory strength and modulus (default: the paper's Eqs. 13-14): writes
    /// laws.json (for --scene or a sweep's base), calibration.json and fig7.png into --out.
    /// Exits 1 if the targets are not met within --tolerance (the best fit is written).
    Calibrate(CalibrateArgs),
    /// Write docs/REPRODUCTION.md and its pictures from the studies that
    /// examples/reproduce.sh collected.
    Report(mudcrack_study::report::ReportArgs),
    /// Measure the drying step's throughput (particle-steps/s) at several thread counts and
    /// sample sizes, on the real code path.
    Bench(mudcrack_study::bench::BenchArgs),
    /// Speed against error of the numerics settings on the scene (default: the baseline),
    /// over several seeds: a table, a JSON file and a PNG plot, and the chosen default.
    Fidelity(mudcrack_study::fidelity::FidelityArgs),
}

#[derive(Debug, clap::Args)]
struct AnalyseArgs {
    /// Result directory of a finished desiccation `mudcrack run` (or a service case directory).
    #[arg(value_name = "DIR")]
    dir: PathBuf,
    /// Change a scene parameter (in practice a `cracks.*` threshold) before analysing.
    #[arg(long = "set", value_name = "NAME=VALUE")]
    sets: Vec<String>,
}

#[derive(Debug, clap::Args)]
struct ReanalyseArgs {
    /// Data directory of the service (its SQLite database and case directories).
    #[arg(long, value_name = "DIR", default_value = DEFAULT_DATA_DIR)]
    data: PathBuf,
}

#[derive(Debug, clap::Args)]
struct RenderArgs {
    /// Result directory of a finished `mudcrack run` (or a service case directory).
    #[arg(value_name = "DIR")]
    dir: PathBuf,
    /// Redraw only the snapshot nearest to this mean water content, %; default: all.
    #[arg(long, value_name = "PCT")]
    w: Option<f64>,
    /// Width of the pictures, pixels (16..=16384).
    #[arg(long, value_name = "PX", default_value_t = RenderOptions::default().width_px)]
    width: u32,
}

#[derive(Debug, clap::Args)]
struct ExportVtkArgs {
    /// Result directory of a finished `mudcrack run` (or a service case directory).
    #[arg(value_name = "DIR")]
    dir: PathBuf,
}

#[derive(Debug, clap::Args)]
struct ServeArgs {
    /// Data directory: the SQLite database and each case's results (created if missing).
    #[arg(long, value_name = "DIR", default_value = DEFAULT_DATA_DIR)]
    data: PathBuf,
    /// Address to listen on. Anything but loopback needs MUDCRACK_TOKEN.
    #[arg(long, value_name = "ADDR", default_value = "127.0.0.1:8080")]
    bind: std::net::SocketAddr,
    /// Worker threads running cases; default: the machine's cores.
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u32).range(1..))]
    workers: Option<u32>,
    /// Threads of the engine, shared by the running cases: a case uses the threads the
    /// others leave idle, so the last case of a sweep runs on all of them; default: the
    /// machine's cores.
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u32).range(1..))]
    engine_threads: Option<u32>,
    /// Lease of a running case, s: a case whose worker stops heartbeating is requeued after it.
    #[arg(long, value_name = "SECS", default_value_t = 30.0)]
    lease_secs: f64,
    /// A case whose process died while running it (kill -9, a crash, the OOM killer, a
    /// power loss) goes back to the queue without using up an attempt; after this many such
    /// interruptions in a row it is failed.
    #[arg(long, value_name = "K", default_value_t = mudcrack::serve::DEFAULT_MAX_INTERRUPTIONS,
          value_parser = clap::value_parser!(i64).range(1..))]
    max_interruptions: i64,
    /// Largest sweep accepted, cases.
    #[arg(long, value_name = "N", default_value_t = mudcrack::sweep::DEFAULT_MAX_CASES)]
    max_cases: usize,
    /// The dashboard's static files, served at `/`. Default: the first `web/` with an
    /// index.html in the current directory, next to the binary or in one of its parent
    /// directories, else the source tree's `web/`.
    #[arg(long, value_name = "DIR")]
    web: Option<PathBuf>,
    #[command(flatten)]
    executor: ExecutorArgs,
}

/// Where `mudcrack serve` runs its cases.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
enum ExecutorKind {
    /// The in-process worker pool (`--workers`).
    #[default]
    Pool,
    /// Job arrays on a Slurm cluster (`--slurm-*`, `--shared-dir`).
    Slurm,
}

/// The `serve` flags of the executor (flattened into the command's own).
#[derive(Debug, Clone, clap::Args)]
struct ExecutorArgs {
    /// Where cases run: the in-process pool, or Slurm job arrays (see docs/SLURM.md).
    #[arg(long, value_enum, default_value_t = ExecutorKind::Pool)]
    executor: ExecutorKind,
    /// Slurm partition of the tasks (required with --executor slurm).
    #[arg(long, value_name = "P")]
    slurm_partition: Option<String>,
    /// Directory the service and every compute node see at the same path: the tasks'
    /// scenes and results (required with --executor slurm).
    #[arg(long, value_name = "DIR")]
    shared_dir: Option<PathBuf>,
    /// Slurm account to bill, if the cluster wants one.
    #[arg(long, value_name = "A")]
    slurm_account: Option<String>,
    /// Most tasks of one job array.
    #[arg(long, value_name = "N", default_value_t = 100)]
    slurm_array_size: usize,
    /// Most tasks of one array running at once (`--array=0-N%K`).
    #[arg(long, value_name = "K", default_value_t = 8)]
    slurm_throttle: usize,
    /// Time limit of a task, as sbatch --time takes it.
    #[arg(long, value_name = "T", default_value = "1:00:00")]
    slurm_time_limit: String,
    /// CPUs of a task; the engine runs as many threads.
    #[arg(long, value_name = "C", default_value_t = 1)]
    slurm_cpus_per_task: u32,
    /// The mudcrack binary the tasks run (a path the compute nodes see); default: this one.
    #[arg(long, value_name = "PATH")]
    slurm_binary: Option<PathBuf>,
    /// A job script of your own instead of the built-in one (see docs/SLURM.md).
    #[arg(long, value_name = "FILE")]
    slurm_job_script: Option<PathBuf>,
    /// Seconds between two looks at Slurm (squeue/scontrol).
    #[arg(long, value_name = "SECS", default_value_t = 5.0)]
    slurm_poll_secs: f64,
}

impl ExecutorArgs {
    /// The executor these flags ask for, or what is wrong with them.
    fn config(&self) -> Result<ExecutorConfig, String> {
        if self.executor == ExecutorKind::Pool {
            return Ok(ExecutorConfig::Pool);
        }
        let partition = self
            .slurm_partition
            .clone()
            .ok_or("--executor slurm needs --slurm-partition")?;
        let shared = self
            .shared_dir
            .clone()
            .ok_or("--executor slurm needs --shared-dir")?;
        let shared = std::path::absolute(&shared)
            .map_err(|e| format!("--shared-dir {}: {e}", shared.display()))?;
        let binary = match &self.slurm_binary {
            Some(b) => b.clone(),
            None => std::env::current_exe()
                .and_then(|e| e.canonicalize())
                .map_err(|e| format!("cannot find this binary's path (--slurm-binary): {e}"))?,
        };
        if !(self.slurm_poll_secs.is_finite() && self.slurm_poll_secs > 0.0) {
            return Err("--slurm-poll-secs must be positive".into());
        }
        let mut c = SlurmConfig::new(partition, shared, binary);
        c.account = self.slurm_account.clone();
        c.array_size = self.slurm_array_size;
        c.throttle = self.slurm_throttle;
        c.time_limit = self.slurm_time_limit.clone();
        c.cpus_per_task = self.slurm_cpus_per_task;
        c.job_script = self.slurm_job_script.clone();
        c.poll = Duration::from_secs_f64(self.slurm_poll_secs);
        c.check()?;
        Ok(ExecutorConfig::Slurm(c))
    }
}

#[derive(Debug, clap::Args)]
struct RunArgs {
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

/// The engine's threads and packing store, as `run` and `calibrate` take them.
#[derive(Debug, clap::Args)]
struct EngineArgs {
    /// Worker threads of the engine (results do not depend on it); default: all cores.
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u32).range(1..))]
    threads: Option<u32>,
    /// Keep settled packings in DIR and reuse them: cases that share the seed and the
    /// sample (not the base radius) skip the deposition, with the same results. Default:
    /// the user's cache, `$XDG_CACHE_HOME/mudcrack/packings` (else `~/.cache/...`).
    #[arg(long, value_name = "DIR")]
    packings: Option<PathBuf>,
    /// Neither read nor keep packings: deposit afresh and store nothing.
    #[arg(long, conflicts_with = "packings")]
    no_packing_cache: bool,
}

impl EngineArgs {
    /// The rayon pool of `--threads`.
    fn pool(&self) -> anyhow::Result<rayon::ThreadPool> {
        rayon::ThreadPoolBuilder::new()
            .num_threads(self.threads.unwrap_or(0) as usize)
            .build()
            .context("cannot start the engine's threads")
    }

    /// The packing directory of `--packings DIR` / `--no-packing-cache`, else the user's
    /// cache.
    fn packing_dir(&self) -> anyhow::Result<Option<PathBuf>> {
        Ok(match (&self.packings, self.no_packing_cache) {
            (Some(dir), _) => {
                output_dir("--packings", dir)?;
                Some(dir.clone())
            }
            (None, true) => None,
            // The default cache is only a saving: one that cannot be written is skipped, not
            // an error.
            (None, false) => {
                packing_cache_dir().filter(|dir| match output_dir("the packing cache", dir) {
                    Ok(()) => true,
                    Err(e) => {
                        eprintln!("warning: {e}; running without a packing cache");
                        false
                    }
                })
            }
        })
    }
}

#[derive(Debug, clap::Args)]
struct CalibrateArgs {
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

/// Where `run` keeps packings unless told otherwise: the XDG cache directory
/// (`$XDG_CACHE_HOME`, else `$HOME/.cache`), `mudcrack/packings` in it; `None` when neither
/// variable is set (absolute).
fn packing_cache_dir() -> Option<PathBuf> {
    let absolute = |v: std::ffi::OsString| Some(PathBuf::from(v)).filter(|p| p.is_absolute());
    let base = std::env::var_os("XDG_CACHE_HOME")
        .and_then(absolute)
        .or_else(|| {
            std::env::var_os("HOME")
                .and_then(absolute)
                .map(|h| h.join(".cache"))
        })?;
    Some(base.join("mudcrack").join("packings"))
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    // `serve` writes to sockets and child processes: a broken pipe there is a real error.
    let quiet_on_closed_stdout = !matches!(cli.command, Command::Serve(_));
    let result = match cli.command {
        Command::Scene => print_scene(),
        Command::Run(args) => run(&args),
        Command::Serve(args) => serve(args),
        Command::Render(args) => render(&args),
        Command::ExportVtk(args) => export_vtk(&args),
        Command::Analyse(args) => analyse(&args),
        Command::Reanalyse(args) => reanalyse(&args),
        Command::Calibrate(args) => calibrate(&args),
        Command::Report(args) => report_cmd(&args),
        Command::Bench(args) => scene_from(args.scene.as_deref(), &args.sets).and_then(|scene| {
            output_dir("--packings", &args.packings)?;
            let store = PackingDir::new(&args.packings);
            mudcrack_study::bench::bench(&args, &scene, &store).map(|_| ())
        }),
        Command::Fidelity(args) => {
            scene_from(args.scene.as_deref(), &args.sets).and_then(|scene| {
                output_dir("--out", &args.out)?;
                output_dir("--packings", &args.packings)?;
                let store = PackingDir::new(&args.packings);
                let report = mudcrack_study::fidelity::fidelity(&args, &scene, &store, &CaseDirs)?;
                write!(
                    std::io::stdout().lock(),
                    "{}",
                    mudcrack_study::fidelity::markdown(&report)
                )?;
                Ok(())
            })
        }
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        // `mudcrack scene | head -1`: the reader has what it wanted; exit as if done, as
        // `cat` does under a shell that ignores SIGPIPE. Rust ignores SIGPIPE, so the write
        // fails with EPIPE instead of killing the process; every write to stdout here goes
        // through `writeln!` and `?` (never `println!`, which panics on that error) so the
        // error reaches this point, after any result files were written.
        Err(e) if quiet_on_closed_stdout && is_broken_pipe(&e) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {}", error_chain(&e));
            // Bad input is a usage error (as clap's own), a failed run is not.
            if e.downcast_ref::<BadInput>().is_some() {
                ExitCode::from(2)
            } else {
                ExitCode::FAILURE
            }
        }
    }
}

/// True when the error comes from writing to a pipe whose reader has gone.
fn is_broken_pipe(e: &anyhow::Error) -> bool {
    e.chain().any(|c| {
        c.downcast_ref::<std::io::Error>()
            .is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe)
    })
}

/// The error and its causes, `a: b: c`, each said once. The library's errors include their
/// source in their own message (the service stores that one line as a case's `last_error`),
/// so anyhow's `{:#}` would print the OS error twice: a cause whose text already ends the
/// line so far is skipped.
fn error_chain(e: &anyhow::Error) -> String {
    let mut line = String::new();
    for cause in e.chain() {
        let text = cause.to_string();
        if line.ends_with(&text) {
            continue;
        }
        if !line.is_empty() {
            line.push_str(": ");
        }
        line.push_str(&text);
    }
    line
}

/// Checks, before any work, that results can be written into the directory `dir` (given
/// by `flag`), creating it if missing: a path that is a file, or a directory that cannot be
/// created or written, would otherwise fail only after the whole computation.
fn output_dir(flag: &str, dir: &Path) -> anyhow::Result<()> {
    let shown = dir.display();
    if dir.exists() && !dir.is_dir() {
        return Err(BadInput(format!("{flag} {shown}: exists and is not a directory")).into());
    }
    std::fs::create_dir_all(dir)
        .map_err(|e| BadInput(format!("{flag} {shown}: cannot create the directory: {e}")))?;
    // Permissions (or a read-only file system) only show when writing: try, and clean up.
    let probe = dir.join(format!(".mudcrack-write-check.{}", std::process::id()));
    std::fs::File::create(&probe)
        .map_err(|e| BadInput(format!("{flag} {shown}: cannot write into it: {e}")))?;
    let _ = std::fs::remove_file(&probe);
    Ok(())
}

/// Whether log lines on stderr may be coloured.
fn log_colour() -> bool {
    colour_allowed(
        std::io::stderr().is_terminal(),
        std::env::var_os("NO_COLOR").as_deref(),
    )
}

/// Colour only on a terminal, and never with `NO_COLOR` set to anything but the empty
/// string (https://no-color.org).
fn colour_allowed(terminal: bool, no_color: Option<&std::ffi::OsStr>) -> bool {
    terminal && no_color.is_none_or(|v| v.is_empty())
}

/// A scene that cannot be run, described for the user: `<where>: <field>: <reason>`.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
struct BadInput(String);

fn bad_input(source: &str, e: SceneError) -> anyhow::Error {
    // The engine leaves `field` empty when serde does not say which field was wrong.
    let message = if e.field.is_empty() {
        format!("{source}: {}", e.reason)
    } else {
        format!("{source}: {e}")
    };
    BadInput(message).into()
}

fn print_scene() -> anyhow::Result<()> {
    let text = serde_json::to_string_pretty(&Scene::default())?;
    writeln!(std::io::stdout().lock(), "{text}")?;
    Ok(())
}

fn load_scene(args: &RunArgs) -> anyhow::Result<Scene> {
    scene_from(args.scene.as_deref(), &args.sets)
}

/// The scene of a `--scene FILE` (default: the baseline) with `--set` overrides.
fn scene_from(file: Option<&std::path::Path>, sets: &[String]) -> anyhow::Result<Scene> {
    let base = match file {
        None => Scene::default(),
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("cannot read {}", path.display()))?;
            Scene::from_json(&text)
                .map_err(|e| bad_input(&format!("invalid scene file {}", path.display()), e))?
        }
    };
    let scene = base
        .with_assignments(sets.iter().map(String::as_str))
        .map_err(|e| bad_input("invalid --set", e))?;
    Ok(scene)
}

fn calibrate(args: &CalibrateArgs) -> anyhow::Result<()> {
    use mudcrack::calibration::{self, CalibrationSpec};
    use mudcrack_engine::calibrate::{Targets, calibrate};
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

fn run(args: &RunArgs) -> anyhow::Result<()> {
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

fn serve(args: ServeArgs) -> anyhow::Result<()> {
    // Before anything starts: a data directory that cannot hold the database fails here
    // with one line, not deep in SQLite's open.
    output_dir("--data", &args.data)?;
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| "info,sqlx=warn".into()),
        )
        .with_writer(std::io::stderr)
        // Escape codes in a log file or a pipe are noise.
        .with_ansi(log_colour())
        .init();
    if !(args.lease_secs.is_finite() && args.lease_secs > 0.0) {
        anyhow::bail!("--lease-secs must be positive");
    }
    let mut cfg = mudcrack::serve::ServeConfig::new(args.data);
    cfg.bind = args.bind;
    if let Some(n) = args.workers {
        cfg.workers = n as usize;
    }
    if let Some(n) = args.engine_threads {
        cfg.engine_threads = n as usize;
    }
    cfg.lease_secs = args.lease_secs;
    cfg.max_interruptions = args.max_interruptions;
    cfg.max_cases = args.max_cases;
    cfg.token = std::env::var("MUDCRACK_TOKEN").ok();
    cfg.executor = args.executor.config().map_err(anyhow::Error::msg)?;
    if let Some(web) = args.web {
        anyhow::ensure!(
            web.join("index.html").is_file(),
            "--web {}: no index.html there",
            web.display()
        );
        cfg.web = Some(web);
    }
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .context("cannot start the async runtime")?;
    rt.block_on(mudcrack::serve::serve(
        cfg,
        mudcrack::serve::shutdown_signal(),
    ))?;
    Ok(())
}

fn render(args: &RenderArgs) -> anyhow::Result<()> {
    if let Some(w) = args.w
        && !w.is_finite()
    {
        return Err(BadInput("--w: must be a finite water content".into()).into());
    }
    if !(16..=16384).contains(&args.width) {
        return Err(BadInput("--width: must be 16..=16384 pixels".into()).into());
    }
    // A missing case directory fails at once on its summary.json; an existing one must
    // take the pictures before they are drawn.
    if args.dir.is_dir() {
        output_dir("DIR", &args.dir)?;
    }
    let opts = RenderOptions {
        width_px: args.width,
        ..RenderOptions::default()
    };
    // The pictures `run` drew are overwritten in place (the case's files are found by
    // their names): say which, and how wide they were, so a redraw at another width is
    // not a surprise.
    let before = png_widths(&args.dir);
    let paths = case::render_pictures(&args.dir, args.w, &opts)
        .with_context(|| format!("cannot render the case in {}", args.dir.display()))?;
    let mut err = std::io::stderr().lock();
    for p in &paths {
        if let Some(old) = before.iter().find(|(q, _)| q == p).map(|(_, w)| *w) {
            let was = old.map_or_else(String::new, |w| format!(" (was {w} px wide)"));
            let _ = writeln!(err, "replaced {}{was}", p.display());
        }
    }
    print_paths(&paths)
}

fn analyse(args: &AnalyseArgs) -> anyhow::Result<()> {
    let summary = case::read_summary(&args.dir)
        .with_context(|| format!("cannot read the case in {}", args.dir.display()))?;
    let scene = summary
        .scene
        .with_assignments(args.sets.iter().map(String::as_str))
        .map_err(|e| bad_input("invalid --set", e))?;
    let m = case::reanalyse(&args.dir, &scene)
        .with_context(|| format!("cannot analyse the case in {}", args.dir.display()))?;
    // The JSON alone on stdout, for `| jq`; the table for the reader on stderr.
    eprint!("{}", crack_table(&m.cracks));
    writeln!(
        std::io::stdout().lock(),
        "{}",
        serde_json::to_string_pretty(&m)?
    )?;
    Ok(())
}

fn reanalyse(args: &ReanalyseArgs) -> anyhow::Result<()> {
    // Opening creates a missing database: a mistyped --data must not leave an empty one.
    let db_file = args.data.join(mudcrack::queue::DB_FILE);
    if !db_file.is_file() {
        return Err(BadInput(format!("--data: no database {}", db_file.display())).into());
    }
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("cannot start the async runtime")?;
    let db = rt
        .block_on(mudcrack::queue::open(&args.data))
        .context("cannot open the database")?;
    let totals = mudcrack::reanalyse::reanalyse_all(
        &rt,
        &db,
        &args.data,
        |c| {
            let before = c.before.map_or_else(|| "-".to_string(), |n| n.to_string());
            let reuse = c
                .reused_from
                .map_or_else(String::new, |twin| format!(" (reuses case {twin})"));
            // A closed stdout must not stop the reanalysis halfway: the summary line
            // below reports it once the work is done.
            let _ = writeln!(
                std::io::stdout().lock(),
                "case {}: main cracks {before} -> {}{reuse}",
                c.job,
                c.after
            );
        },
        |dir, e| eprintln!("error: cannot reanalyse {dir}: {e:#}"),
    )
    .context("cannot read the cases")?;
    rt.block_on(db.close());
    writeln!(
        std::io::stdout().lock(),
        "{} done cases: {} changed, {} unchanged, {} tensile skipped, {} failed",
        totals.done,
        totals.changed,
        totals.unchanged,
        totals.tensile_skipped,
        totals.failed
    )?;
    anyhow::ensure!(
        totals.failed == 0,
        "{} cases could not be reanalysed",
        totals.failed
    );
    Ok(())
}

fn report_cmd(args: &mudcrack_study::report::ReportArgs) -> anyhow::Result<()> {
    let out = mudcrack_study::report::run(args)?;
    let mut stdout = std::io::stdout().lock();
    for (study, v) in &out.verdicts {
        writeln!(stdout, "{study}: {}", v.text())?;
    }
    writeln!(stdout, "wrote {}", out.markdown.display())?;
    drop(stdout);
    print_paths(&out.images)
}

fn export_vtk(args: &ExportVtkArgs) -> anyhow::Result<()> {
    // Only in a case directory (else reading fails at once, and leaves no `vtk/` behind).
    if args.dir.join(case::SUMMARY).is_file() {
        output_dir("the VTK directory", &args.dir.join(case::VTK_DIR))?;
    }
    let paths = case::export_vtk(&args.dir)
        .with_context(|| format!("cannot export the case in {}", args.dir.display()))?;
    print_paths(&paths)
}

/// One path a line (a closed stdout ends it: `main` exits quietly, the files are written).
fn print_paths(paths: &[PathBuf]) -> anyhow::Result<()> {
    let mut out = std::io::stdout().lock();
    for p in paths {
        writeln!(out, "{}", p.display())?;
    }
    Ok(())
}

/// The PNG files of a directory with their widths (from the header; `None` if unreadable).
fn png_widths(dir: &Path) -> Vec<(PathBuf, Option<u32>)> {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return Vec::new();
    };
    entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "png"))
        .map(|p| {
            // The signature (8 bytes), IHDR's length and type (8), then the width (4, BE).
            let mut head = [0u8; 24];
            let width = std::fs::File::open(&p)
                .and_then(|mut f| std::io::Read::read_exact(&mut f, &mut head))
                .ok()
                .map(|()| u32::from_be_bytes([head[16], head[17], head[18], head[19]]));
            (p, width)
        })
        .collect()
}

/// The main cracks as a short table.
fn crack_table(cracks: &[Crack]) -> String {
    let mut t = String::from("crack  angle deg  init w %  height  mean width mm  from base\n");
    for c in cracks {
        let width = c
            .mean_width_mm
            .map_or_else(|| "-".to_string(), |w| format!("{w:.4}"));
        t.push_str(&format!(
            "{:>5}  {:>9.1}  {:>8.2}  {:>6.2}  {:>13}  {}\n",
            c.id,
            c.angle_deg,
            c.initiation_w_pct,
            c.height_fraction,
            width,
            if c.bottom_initiated { "yes" } else { "no" }
        ));
    }
    t
}

fn stage_name(stage: Stage) -> &'static str {
    match stage {
        Stage::Depositing => "depositing",
        Stage::Drying => "drying",
        Stage::Loading => "loading",
    }
}

fn report(s: &Summary, out_dir: &Path) -> std::io::Result<()> {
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

/// Fidelity's cases as the service's case directories.
struct CaseDirs;

impl mudcrack_study::fidelity::CaseStore for CaseDirs {
    fn run_or_reuse(
        &self,
        dir: &Path,
        scene: &Scene,
        packings: &dyn PackingStore,
        rerun: bool,
    ) -> anyhow::Result<mudcrack_study::fidelity::CaseRecord> {
        let s = case::run_or_reuse(dir, scene, packings, rerun)?;
        Ok(mudcrack_study::fidelity::CaseRecord {
            metrics: s.metrics,
            bonds_broken: s.microcracks.total,
            cost: s.cost,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::ffi::OsStr;

    #[test]
    fn colour_needs_a_terminal_and_no_no_color() {
        assert!(colour_allowed(true, None));
        // An empty NO_COLOR does not count (no-color.org).
        assert!(colour_allowed(true, Some(OsStr::new(""))));
        assert!(!colour_allowed(true, Some(OsStr::new("1"))));
        assert!(!colour_allowed(true, Some(OsStr::new("false"))));
        assert!(!colour_allowed(false, None));
    }

    #[test]
    fn a_cause_already_in_the_message_is_said_once() {
        let io = std::io::Error::new(std::io::ErrorKind::NotFound, "No such file");
        // As the library's errors do: the source in the message, and as the source.
        #[derive(Debug, thiserror::Error)]
        #[error("x.parquet: {source}")]
        struct Wrapped {
            source: std::io::Error,
        }
        let e = anyhow::Error::new(Wrapped { source: io }).context("cannot read the case");
        assert_eq!(
            error_chain(&e),
            "cannot read the case: x.parquet: No such file"
        );
        let plain = anyhow::anyhow!("inner").context("outer");
        assert_eq!(error_chain(&plain), "outer: inner");
    }
}
