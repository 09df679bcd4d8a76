//! `mudcrack`: parameter studies of soil desiccation cracking from the command line. This file
//! parses the command and hands it to its module: one file a command (or a family of them),
//! each with its arguments and its output. The work lives in the library crates: the engine,
//! the case store, the service and the study tools.

use std::process::ExitCode;

use clap::{Parser, Subcommand};

mod analyse;
mod calibrate;
mod common;
mod render;
mod run;
mod serve;
mod study;
mod target;
mod verify;

use common::BadInput;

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
    /// Print every case metric with a line on what it is, as Markdown (docs/METRICS.md).
    Metrics,
    /// Run one case and write its results into a directory.
    Run(run::RunArgs),
    /// Start the HTTP API and the worker pool on a data directory.
    Serve(serve::ServeArgs),
    /// Redraw the PNG pictures of a finished run from its Parquet files.
    Render(render::RenderArgs),
    /// Write the snapshots of a finished run as legacy VTK files (points and lines) into DIR/vtk.
    ExportVtk(render::ExportVtkArgs),
    /// Re-run the crack analysis of a finished run (other thresholds with --set cracks.NAME=V):
    /// the case metrics with the main cracks as JSON on stdout, a table of the main cracks on
    /// stderr; writes nothing.
    Analyse(analyse::AnalyseArgs),
    /// Apply the current crack analysis to every finished desiccation case of a data
    /// directory: rewrites each case's summary.json metrics and cracks.parquet and the
    /// metrics in the database (reused cases too). Safe while `serve` runs; a second run
    /// changes nothing.
    Reanalyse(analyse::ReanalyseArgs),
    /// Calibrate the bond laws (laws.tn, laws.ec) so that the direct tensile test gives a
    /// soil's laboratory strength and modulus (default: the paper's Eqs. 13-14): writes
    /// laws.json (for --scene or a sweep's base), calibration.json and fig7.png into --out.
    /// Exits 1 if the targets are not met within --tolerance (the best fit is written).
    Calibrate(calibrate::CalibrateArgs),
    /// Write docs/REPRODUCTION.md and its pictures from the studies that
    /// examples/reproduce.sh collected.
    Report(mudcrack_study::report::ReportArgs),
    /// Measure the drying step's throughput (particle-steps/s) at several thread counts and
    /// sample sizes, on the real code path.
    Bench(mudcrack_study::bench::BenchArgs),
    /// Speed against error of the numerics settings on the scene (default: the baseline),
    /// over several seeds: a table, a JSON file and a PNG plot, and the chosen default.
    Fidelity(mudcrack_study::fidelity::FidelityArgs),
    /// Write a case's start state (its prepared sample: particles, bonds, laws) as JSON for
    /// another DEM code (peers/yade/).
    Export(verify::ExportArgs),
    /// Read another code's run of a start state (broken bonds, final state) into a new case
    /// directory, which `analyse` measures as any case.
    ImportPeer(verify::ImportArgs),
    /// A target sweep's search from the data directory: its state, the estimate with its
    /// 95 % interval, and every point run (what `GET /api/sweeps/{id}/target` answers).
    Target(target::TargetArgs),
    /// The engine against another code: exact cases, their traces, and comparisons.
    #[command(subcommand)]
    Verify(verify::VerifyCommand),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    // `serve` writes to sockets and child processes: a broken pipe there is a real error.
    let quiet_on_closed_stdout = !matches!(cli.command, Command::Serve(_));
    let result = match cli.command {
        Command::Scene => run::print_scene(),
        Command::Metrics => {
            use std::io::Write;
            std::io::stdout()
                .write_all(mudcrack_store::case::metrics_markdown().as_bytes())
                .map_err(anyhow::Error::from)
        }
        Command::Run(args) => run::run(&args),
        Command::Serve(args) => serve::serve(args),
        Command::Render(args) => render::render(&args),
        Command::ExportVtk(args) => render::export_vtk(&args),
        Command::Analyse(args) => analyse::analyse(&args),
        Command::Reanalyse(args) => analyse::reanalyse(&args),
        Command::Calibrate(args) => calibrate::calibrate(&args),
        Command::Report(args) => study::report_cmd(&args),
        Command::Bench(args) => study::bench(&args),
        Command::Fidelity(args) => study::fidelity(&args),
        Command::Export(args) => verify::export(&args),
        Command::ImportPeer(args) => verify::import(&args),
        Command::Verify(cmd) => verify::verify(&cmd),
        Command::Target(args) => target::target(&args),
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

#[cfg(test)]
mod tests {
    use super::*;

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
