//! `mudcrack analyse` (one case's crack analysis again, with other rules) and `mudcrack
//! reanalyse` (the current analysis applied to every case of a data directory).

use std::io::Write;
use std::path::PathBuf;

use anyhow::Context;
use mudcrack_engine::cracks::Crack;
use mudcrack_store::case;

use crate::DEFAULT_DATA_DIR;
use crate::common::bad_input;

#[derive(Debug, clap::Args)]
pub(crate) struct AnalyseArgs {
    /// Result directory of a finished desiccation `mudcrack run` (or a service case directory).
    #[arg(value_name = "DIR")]
    dir: PathBuf,
    /// Change a scene parameter (in practice a `cracks.*` threshold) before analysing.
    #[arg(long = "set", value_name = "NAME=VALUE")]
    sets: Vec<String>,
}

#[derive(Debug, clap::Args)]
pub(crate) struct ReanalyseArgs {
    /// Data directory of the service (its SQLite database and case directories).
    #[arg(long, value_name = "DIR", default_value = DEFAULT_DATA_DIR)]
    data: PathBuf,
}

pub(crate) fn analyse(args: &AnalyseArgs) -> anyhow::Result<()> {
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

pub(crate) fn reanalyse(args: &ReanalyseArgs) -> anyhow::Result<()> {
    let (rt, db) = crate::common::open_data_dir(&args.data)?;
    let totals = mudcrack_service::reanalyse::reanalyse_all(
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

/// The main cracks as a short table.
pub(crate) fn crack_table(cracks: &[Crack]) -> String {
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
