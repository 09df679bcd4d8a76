//! `mudcrack reanalyse`: the current crack analysis applied to the stored cases of a data
//! directory.
//!
//! A case's metrics are computed once, when it finishes, and stored three times: in its
//! `summary.json` (`metrics`), in its `cracks.parquet`, and in `jobs.metrics` (through
//! [`mudcrack_store::case::metrics_of`]). After the analysis changes they are stale. This re-runs
//! the analysis of every done desiccation case from its files, with the job's stored scene
//! (the crack rules are part of it), and stores the result in all three places: the files
//! by [`case::store_reanalysis`], then the jobs that point at the directory (the case that
//! computed it and those that reuse it) in one transaction.
//!
//! Safe beside a running service: only done cases are read (a case in progress has no
//! result directory yet, and a done case's directory is never written again by the
//! service), each file is replaced by a rename, and SQLite's WAL lets the service go on.
//! Nothing that already holds the current analysis is written, so a second run changes
//! nothing. Tensile tests have no crack metrics and are skipped.

use std::collections::BTreeMap;
use std::path::Path;

use mudcrack_engine::{Kind, Scene};

use crate::queue::{self, Db, DoneResult};
use mudcrack_store::case;

/// One case whose stored metrics changed.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Change {
    pub job: i64,
    /// The case whose result it reuses.
    pub reused_from: Option<i64>,
    /// Main cracks as stored before (`None`: no metrics, or no count in them) and now.
    pub before: Option<u64>,
    pub after: u64,
}

/// What a run did, counted in cases (jobs).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Totals {
    /// Done cases with a result directory.
    pub done: usize,
    pub tensile_skipped: usize,
    pub changed: usize,
    pub unchanged: usize,
    pub failed: usize,
}

/// Re-analyses every done desiccation case of the database `db` of `data_dir`, calling
/// `on_change` for each case whose stored metrics changed and `on_error` for each result
/// directory that could not be re-analysed (its cases are left as they were).
pub fn reanalyse_all(
    rt: &tokio::runtime::Runtime,
    db: &Db,
    data_dir: &Path,
    mut on_change: impl FnMut(&Change),
    mut on_error: impl FnMut(&str, &anyhow::Error),
) -> Result<Totals, sqlx::Error> {
    let done = rt.block_on(queue::done_results(db))?;
    let mut totals = Totals {
        done: done.len(),
        ..Totals::default()
    };
    for (dir, jobs) in by_result_dir(done) {
        let scene = match owner_scene(&dir, &jobs) {
            Ok(scene) => scene,
            Err(e) => {
                on_error(&dir, &e);
                totals.failed += jobs.len();
                continue;
            }
        };
        if scene.kind == Kind::TensileTest {
            totals.tensile_skipped += jobs.len();
            continue;
        }
        match reanalyse_dir(rt, db, data_dir, &dir, &scene, &jobs) {
            Ok(changes) => {
                changes.iter().for_each(&mut on_change);
                totals.changed += changes.len();
                // A case that finished reusing the directory since `jobs` was read is
                // updated too: one more changed, none unchanged.
                totals.unchanged += jobs.len().saturating_sub(changes.len());
            }
            Err(e) => {
                on_error(&dir, &e);
                totals.failed += jobs.len();
            }
        }
    }
    Ok(totals)
}

/// The done cases grouped by result directory (a reused case shares its twin's), in order
/// of their first case.
fn by_result_dir(done: Vec<DoneResult>) -> Vec<(String, Vec<DoneResult>)> {
    let mut groups: BTreeMap<String, Vec<DoneResult>> = BTreeMap::new();
    for d in done {
        groups.entry(d.result_dir.clone()).or_default().push(d);
    }
    let mut groups: Vec<_> = groups.into_iter().collect();
    groups.sort_by_key(|(_, jobs)| jobs[0].id);
    groups
}

/// The case that computed a directory's result (the others reuse it), or the first case
/// when none of them did.
fn owner(jobs: &[DoneResult]) -> &DoneResult {
    jobs.iter()
        .find(|j| j.reused_from.is_none())
        .unwrap_or(&jobs[0])
}

/// The scene of a directory's owner (reusing cases have the same scene hash, so the same
/// scene).
fn owner_scene(dir: &str, jobs: &[DoneResult]) -> anyhow::Result<Scene> {
    let owner = owner(jobs);
    Scene::from_json(&owner.scene)
        .map_err(|e| anyhow::anyhow!("stored scene of case {} ({dir}) is invalid: {e}", owner.id))
}

/// Brings one result directory and its cases' metrics up to date; returns the cases that
/// changed.
fn reanalyse_dir(
    rt: &tokio::runtime::Runtime,
    db: &Db,
    data_dir: &Path,
    dir: &str,
    scene: &Scene,
    jobs: &[DoneResult],
) -> anyhow::Result<Vec<Change>> {
    let stored = case::store_reanalysis(&data_dir.join(dir), scene)?;
    let after = stored
        .summary
        .metrics
        .as_ref()
        .map_or(0, |m| u64::from(m.main_cracks));
    let metrics = mudcrack_store::case::metrics_of(&stored.summary)
        .0
        .to_string();
    let updated = rt.block_on(queue::set_result_metrics(db, dir, &metrics))?;
    let mut changes: Vec<Change> = updated
        .iter()
        .map(|c| Change {
            job: c.id,
            reused_from: c.reused_from,
            before: c.before.as_deref().and_then(main_cracks_of),
            after,
        })
        .collect();
    // Files rewritten while the database already agreed: still a change, of the case that
    // owns the directory.
    if changes.is_empty() && stored.wrote {
        let owner = owner(jobs);
        changes.push(Change {
            job: owner.id,
            reused_from: owner.reused_from,
            before: stored.before.map(|m| u64::from(m.main_cracks)),
            after,
        });
    }
    Ok(changes)
}

/// `main_cracks` of a stored `jobs.metrics` object.
fn main_cracks_of(metrics: &str) -> Option<u64> {
    serde_json::from_str::<serde_json::Value>(metrics).ok()?["main_cracks"].as_u64()
}
