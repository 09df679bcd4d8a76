//! `mudcrack target SWEEP`: a target sweep's search as the service reads it
//! (`GET /api/sweeps/{id}/target`), from the data directory, printed as a table.

use std::io::Write;
use std::path::PathBuf;

use mudcrack_service::sweep::target::{self, TargetStatus};

use crate::DEFAULT_DATA_DIR;
use crate::common::BadInput;

#[derive(Debug, clap::Args)]
pub(crate) struct TargetArgs {
    /// The sweep's id.
    sweep: i64,
    /// Data directory of the service (its SQLite database).
    #[arg(long, value_name = "DIR", default_value = DEFAULT_DATA_DIR)]
    data: PathBuf,
    /// Print the answer of `GET /api/sweeps/{id}/target` as JSON instead of the table.
    #[arg(long)]
    json: bool,
}

pub(crate) fn target(args: &TargetArgs) -> anyhow::Result<()> {
    let (rt, db) = crate::common::open_data_dir(&args.data)?;
    let status = rt.block_on(async {
        let t = target::load(&db, args.sweep)
            .await?
            .ok_or_else(|| BadInput(format!("no sweep {}", args.sweep)))?;
        db.close().await;
        target::status(args.sweep, &t.spec, &t.cases, t.cancelled)
            .map(|(s, _)| s)
            .ok_or_else(|| {
                anyhow::Error::from(BadInput(format!(
                    "sweep {} is not a target sweep (mode {:?})",
                    args.sweep, t.spec.mode
                )))
            })
    })?;
    let mut out = std::io::stdout().lock();
    if args.json {
        writeln!(out, "{}", serde_json::to_string_pretty(&status)?)?;
    } else {
        write!(out, "{}", table(&status))?;
    }
    Ok(())
}

/// The search as text: the state and estimate, the points by factor value, the notes.
fn table(t: &TargetStatus) -> String {
    let num = |v: f64| format!("{v:.4}");
    let mut s = format!(
        "sweep {}: {} = {} at {}\nstate: {}\nestimate: {}\n",
        t.sweep_id,
        t.metric,
        t.target,
        t.factor,
        // The API's name of the state (`budget_spent`), not the Rust variant's.
        serde_json::to_value(t.state)
            .ok()
            .and_then(|v| v.as_str().map(str::to_string))
            .unwrap_or_default(),
        t.estimate.as_ref().map_or("none".to_string(), |e| format!(
            "{} (95 % interval {} to {})",
            num(e.value),
            num(e.ci[0]),
            num(e.ci[1])
        ))
    );
    s += &format!(
        "{} of {} points, tolerance {}, {} case(s) still to finish\n\n",
        t.points.len(),
        t.budget,
        t.tolerance,
        t.open_cases
    );
    s += &format!(
        "{:>6} {:>14} {:>12} {:>25} {:>8} {:>10} {:>7}\n",
        "point", "value", "mean", "95 % interval", "defined", "undefined", "failed"
    );
    let mut points = t.points.clone();
    points.sort_by(|a, b| a.value.total_cmp(&b.value));
    for p in &points {
        let mean = p.mean.map_or("-".to_string(), num);
        let ci = p.ci.map_or("-".to_string(), |[l, h]| {
            format!("{} to {}", num(l), num(h))
        });
        s += &format!(
            "{:>6} {:>14} {:>12} {:>25} {:>8} {:>10} {:>7}\n",
            p.point,
            num(p.value),
            mean,
            ci,
            p.defined,
            p.undefined,
            p.failed
        );
    }
    for n in &t.notes {
        s += &format!("note: {n}\n");
    }
    s
}
