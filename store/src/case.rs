//! One case's result directory: `summary.json`, the Parquet tables of [`crate::results`],
//! and for a desiccation case `cracks.parquet` and two PNG pictures per snapshot.
//!
//! `summary.json` is written last, so its presence means the directory is complete.
//! [`render_pictures`] and [`export_vtk`] redraw pictures and write VTK files from the
//! files of a finished directory alone (`mudcrack render`, `mudcrack export-vtk`).

use std::path::{Path, PathBuf};

use mudcrack_engine::cracks::{self, CaseMetrics};
use mudcrack_engine::outcome::{
    BreakMode, Cost, LinkKind, MicroCrack, PackingInfo, Snapshot, TensileResult,
};
use mudcrack_engine::render::{self, RenderOptions};
use mudcrack_engine::{ENGINE_VERSION, Kind, Outcome, Scene};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use serde_json::{Value, json};

use crate::results::{self, ImageKind, ResultsError};

/// Where `mudcrack export-vtk` writes, inside a case directory.
pub const VTK_DIR: &str = "vtk";

pub const SUMMARY: &str = "summary.json";

pub use mudcrack_engine::laws::{paper_e_mpa, paper_sigma_t_kpa};

/// `summary.json`: what was run and what came out, without the bulky tables.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// Version of the `mudcrack` binary that wrote this directory.
    pub mudcrack_version: String,
    pub engine_version: String,
    /// [`Scene::content_hash`]: the canonical scene and the engine version.
    pub content_hash: String,
    pub scene: Scene,
    pub packing: PackingInfo,
    pub cost: Cost,
    /// Mean water content reached, %.
    pub w_final_pct: f64,
    pub microcracks: MicroCrackCounts,
    /// Rows of `timeseries.parquet`.
    pub series_rows: usize,
    /// Mean water content of each snapshot in `snapshots.parquet`, in file order.
    pub snapshot_w_pct: Vec<f64>,
    /// Tensile tests only.
    pub tensile: Option<TensileSummary>,
    /// Desiccation cases only: the crack metrics of the final snapshot
    /// (`mudcrack_engine::cracks::analyse`), with the main cracks (also in `cracks.parquet`).
    #[serde(default)]
    pub metrics: Option<CaseMetrics>,
    /// The files of this directory, `summary.json` last.
    pub files: Vec<String>,
}

/// Broken bonds, counted by mode and by kind.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct MicroCrackCounts {
    pub total: u64,
    pub tension: u64,
    pub shear: u64,
    pub soil_soil: u64,
    /// Debonding along the base interface (not cracks).
    pub soil_base: u64,
    pub soil_wall: u64,
    /// The earliest break: time, water content, contact point, mode, kind.
    pub first: Option<MicroCrack>,
}

impl MicroCrackCounts {
    pub fn of(log: &[MicroCrack]) -> Self {
        let mut c = MicroCrackCounts {
            // The engine logs breaks in step order, so the first entry is the earliest.
            first: log.first().copied(),
            ..Default::default()
        };
        for m in log {
            c.total += 1;
            match m.mode {
                BreakMode::Tension => c.tension += 1,
                BreakMode::Shear => c.shear += 1,
            }
            match m.kind {
                LinkKind::SoilSoil => c.soil_soil += 1,
                LinkKind::SoilBase => c.soil_base += 1,
                LinkKind::SoilWall => c.soil_wall += 1,
            }
        }
        c
    }
}

/// The engine's tensile result beside the paper's calibration laws at the same w.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TensileSummary {
    #[serde(flatten)]
    pub result: TensileResult,
    /// Eq. 13 at `w_pct`, kPa.
    pub paper_sigma_t_kpa: f64,
    /// Eq. 14 at `w_pct`, MPa.
    pub paper_e_mpa: f64,
}

impl Summary {
    pub fn new(
        scene: &Scene,
        outcome: &Outcome,
        metrics: Option<CaseMetrics>,
        files: Vec<String>,
    ) -> Self {
        Summary {
            mudcrack_version: env!("CARGO_PKG_VERSION").to_string(),
            engine_version: ENGINE_VERSION.to_string(),
            content_hash: scene.content_hash(),
            scene: scene.clone(),
            packing: outcome.packing,
            cost: outcome.cost,
            w_final_pct: outcome.w_final_pct,
            microcracks: MicroCrackCounts::of(&outcome.microcracks),
            series_rows: outcome.series.len(),
            snapshot_w_pct: outcome.snapshots.iter().map(|s| s.w_pct).collect(),
            tensile: outcome.tensile.clone().map(|t| TensileSummary {
                paper_sigma_t_kpa: paper_sigma_t_kpa(t.w_pct),
                paper_e_mpa: paper_e_mpa(t.w_pct),
                result: t,
            }),
            metrics,
            files,
        }
    }
}

/// Writes the tables and then `summary.json` into `dir` (created if missing).
pub fn write_case_dir(
    dir: &Path,
    scene: &Scene,
    outcome: &Outcome,
) -> Result<Summary, ResultsError> {
    std::fs::create_dir_all(dir).map_err(|e| ResultsError::Io {
        path: dir.to_path_buf(),
        source: e,
    })?;
    let mut files = vec![
        results::MICROCRACKS,
        results::TIMESERIES,
        results::SNAPSHOTS,
        results::SNAPSHOT_LINKS,
    ];
    results::write_microcracks(&dir.join(results::MICROCRACKS), &outcome.microcracks)?;
    results::write_timeseries(&dir.join(results::TIMESERIES), &outcome.series)?;
    results::write_snapshots(
        &dir.join(results::SNAPSHOTS),
        &dir.join(results::SNAPSHOT_LINKS),
        &outcome.snapshots,
    )?;
    let metrics = match scene.kind {
        Kind::Desiccation => {
            let m = cracks::analyse(scene, outcome);
            results::write_cracks(&dir.join(results::CRACKS), &m.cracks)?;
            files.push(results::CRACKS);
            Some(m)
        }
        Kind::TensileTest => {
            remove_if_present(&dir.join(results::CRACKS))?;
            None
        }
    };
    remove_pictures(dir)?;
    let pictures = if metrics.is_some() {
        write_all_pictures(dir, scene, outcome)?
    } else {
        Vec::new()
    };
    let curve_path = dir.join(results::STRESS_STRAIN);
    match &outcome.tensile {
        Some(t) => {
            results::write_stress_strain(&curve_path, &t.curve)?;
            files.push(results::STRESS_STRAIN);
        }
        // A curve left by an earlier tensile run in the same directory would not belong
        // to this case.
        None => remove_if_present(&curve_path)?,
    }
    files.push(SUMMARY);
    let mut names: Vec<String> = files.iter().map(|f| f.to_string()).collect();
    let summary_name = names.pop();
    names.extend(pictures);
    names.extend(summary_name);
    let summary = Summary::new(scene, outcome, metrics, names);
    write_summary(dir, &summary)?;
    Ok(summary)
}

/// Writes `summary.json` into `dir` (to a temporary name, then renamed).
fn write_summary(dir: &Path, summary: &Summary) -> Result<(), ResultsError> {
    let json = serde_json::to_vec_pretty(summary).expect("a Summary always serialises");
    results::write_bytes(&dir.join(SUMMARY), &json)
}

/// Removes `path` if it exists.
fn remove_if_present(path: &Path) -> Result<(), ResultsError> {
    match std::fs::remove_file(path) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => Err(ResultsError::Io {
            path: path.to_path_buf(),
            source: e,
        }),
        _ => Ok(()),
    }
}

/// Removes the pictures of an earlier run in the same directory: they would not belong to
/// this case.
fn remove_pictures(dir: &Path) -> Result<(), ResultsError> {
    let entries = std::fs::read_dir(dir).map_err(|e| ResultsError::Io {
        path: dir.to_path_buf(),
        source: e,
    })?;
    for e in entries.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        let ours = ImageKind::ALL
            .iter()
            .any(|k| name.starts_with(&format!("{}_w", k.as_str())));
        if ours && name.ends_with(".png") {
            remove_if_present(&e.path())?;
        }
    }
    Ok(())
}

/// `write_pictures` of every snapshot of a case's outcome, with the default rendering.
fn write_all_pictures(
    dir: &Path,
    scene: &Scene,
    outcome: &Outcome,
) -> Result<Vec<String>, ResultsError> {
    let all: Vec<usize> = (0..outcome.snapshots.len()).collect();
    write_pictures(
        dir,
        scene,
        &outcome.packing,
        &outcome.microcracks,
        &outcome.snapshots,
        &all,
        &RenderOptions::default(),
    )
}

/// One picture drawn in memory: its file name and its PNG bytes.
type Drawn = (String, Result<Vec<u8>, render::RenderError>);

/// Draws both pictures of each snapshot of `which` (indices into `snapshots`) into `dir`,
/// its main cracks found in that snapshot; returns the file names written.
pub fn write_pictures(
    dir: &Path,
    scene: &Scene,
    packing: &PackingInfo,
    log: &[MicroCrack],
    snapshots: &[Snapshot],
    which: &[usize],
    opts: &RenderOptions,
) -> Result<Vec<String>, ResultsError> {
    let ws: Vec<f64> = snapshots.iter().map(|s| s.w_pct).collect();
    let tags = results::snapshot_tags(&ws);
    // Each picture is drawn on its own (a baseline case has 14, 0.1-0.3 s each), so they
    // are drawn in parallel; the files are written in order afterwards.
    let drawn: Vec<Vec<Drawn>> = which
        .par_iter()
        .map(|&k| {
            let snap = &snapshots[k];
            let found = cracks::find_cracks(log, snap, packing, &scene.cracks);
            ImageKind::ALL
                .par_iter()
                .map(|kind| {
                    let png = match kind {
                        ImageKind::Cracks => {
                            render::render_cracks(snap, packing, &found.cracks, opts)
                        }
                        ImageKind::Forces => render::render_forces(snap, packing, opts),
                    };
                    (kind.file_name(&tags[k]), png)
                })
                .collect()
        })
        .collect();
    let mut names = Vec::new();
    for (name, png) in drawn.into_iter().flatten() {
        let path = dir.join(&name);
        let png = png.map_err(|e| ResultsError::Format {
            path: path.clone(),
            reason: e.to_string(),
        })?;
        results::write_bytes(&path, &png)?;
        names.push(name);
    }
    Ok(names)
}

/// A finished case directory read back: its summary, micro-crack log and snapshots.
#[derive(Debug, Clone)]
pub struct CaseFiles {
    pub summary: Summary,
    pub microcracks: Vec<MicroCrack>,
    pub snapshots: Vec<Snapshot>,
}

/// Reads the summary, `microcracks.parquet` and both snapshot tables of a case directory.
pub fn read_case_files(dir: &Path) -> Result<CaseFiles, ResultsError> {
    let summary = read_summary(dir)?;
    let microcracks = results::read_microcracks(&dir.join(results::MICROCRACKS))?;
    let snapshots = results::read_snapshots(
        &dir.join(results::SNAPSHOTS),
        &dir.join(results::SNAPSHOT_LINKS),
    )?;
    Ok(CaseFiles {
        summary,
        microcracks,
        snapshots,
    })
}

/// Re-runs the crack analysis of a finished desiccation case from its files, with the
/// case's scene changed by `assignments` (e.g. `cracks.link_diameters=3`), so a study can
/// try other crack thresholds without re-running the DEM. Writes nothing.
pub fn reanalyse(dir: &Path, scene: &Scene) -> Result<CaseMetrics, ResultsError> {
    let (_, outcome) = read_outcome(dir)?;
    Ok(cracks::analyse(scene, &outcome))
}

/// A case whose stored analysis was brought up to date by [`store_reanalysis`].
#[derive(Debug, Clone)]
pub struct Reanalysed {
    /// The metrics `summary.json` held before.
    pub before: Option<CaseMetrics>,
    /// The summary as stored now.
    pub summary: Summary,
    /// Whether a file was rewritten (`false`: they already held this analysis).
    pub wrote: bool,
}

/// Re-runs the crack analysis of a finished desiccation case with `scene` and stores it in
/// the case's own files: `cracks.parquet`, then the `metrics` of `summary.json`, each to a
/// temporary name and renamed over the old file (a reader sees one or the other, whole). A
/// file that already holds this analysis is left alone, so a second call writes nothing.
/// When a file changed, the case's pictures are redrawn (they outline the main cracks).
pub fn store_reanalysis(dir: &Path, scene: &Scene) -> Result<Reanalysed, ResultsError> {
    let (mut summary, outcome) = read_outcome(dir)?;
    let metrics = cracks::analyse(scene, &outcome);
    let mut wrote = false;
    let cracks_path = dir.join(results::CRACKS);
    let stored_cracks = results::read_cracks(&cracks_path).ok();
    if !same_json(&stored_cracks.as_ref(), &Some(&metrics.cracks)) {
        results::write_cracks(&cracks_path, &metrics.cracks)?;
        wrote = true;
    }
    let before = summary.metrics.replace(metrics);
    if !same_json(&before, &summary.metrics) {
        write_summary(dir, &summary)?;
        wrote = true;
    }
    if wrote {
        // The crack pictures outline the main cracks: redraw them with the new analysis.
        write_all_pictures(dir, scene, &outcome)?;
    }
    Ok(Reanalysed {
        before,
        summary,
        wrote,
    })
}

/// Equal as JSON: how the values are stored, and NaN (stored as null) equals itself.
fn same_json<T: Serialize>(a: &T, b: &T) -> bool {
    serde_json::to_value(a).ok() == serde_json::to_value(b).ok()
}

/// A finished case read back from its directory: its summary and the outcome the crack
/// analysis needs (the tables, the packing, the cost; no tensile result).
fn read_outcome(dir: &Path) -> Result<(Summary, Outcome), ResultsError> {
    let c = read_case_files(dir)?;
    let series = results::read_timeseries(&dir.join(results::TIMESERIES))?;
    let outcome = Outcome {
        packing: c.summary.packing,
        microcracks: c.microcracks,
        series,
        snapshots: c.snapshots,
        cost: c.summary.cost,
        w_final_pct: c.summary.w_final_pct,
        tensile: None,
    };
    Ok((c.summary, outcome))
}

/// Redraws the pictures of a finished case from its files: the snapshot nearest to `w`
/// (all snapshots when `None`). Returns the paths written.
pub fn render_pictures(
    dir: &Path,
    w: Option<f64>,
    opts: &RenderOptions,
) -> Result<Vec<PathBuf>, ResultsError> {
    let c = read_case_files(dir)?;
    let which: Vec<usize> = match w {
        None => (0..c.snapshots.len()).collect(),
        Some(w) => {
            let ws: Vec<f64> = c.snapshots.iter().map(|s| s.w_pct).collect();
            results::nearest_snapshot(&ws, w).into_iter().collect()
        }
    };
    let names = write_pictures(
        dir,
        &c.summary.scene,
        &c.summary.packing,
        &c.microcracks,
        &c.snapshots,
        &which,
        opts,
    )?;
    Ok(names.into_iter().map(|n| dir.join(n)).collect())
}

/// Writes every snapshot of a finished case as a legacy VTK file (points and lines), `DIR/vtk/snapshot_<tag>.vtk`
/// (`snapshot_w24.50.vtk`; tags of [`results::snapshot_tags`]). Returns the paths written.
pub fn export_vtk(dir: &Path) -> Result<Vec<PathBuf>, ResultsError> {
    let c = read_case_files(dir)?;
    let out = dir.join(VTK_DIR);
    std::fs::create_dir_all(&out).map_err(|e| ResultsError::Io {
        path: out.clone(),
        source: e,
    })?;
    let ws: Vec<f64> = c.snapshots.iter().map(|s| s.w_pct).collect();
    let mut paths = Vec::new();
    for (snap, tag) in c.snapshots.iter().zip(results::snapshot_tags(&ws)) {
        let path = out.join(format!("snapshot_{tag}.vtk"));
        let text = mudcrack_engine::vtk::snapshot_vtk(snap, &c.summary.packing);
        results::write_bytes(&path, text.as_bytes())?;
        paths.push(path);
    }
    Ok(paths)
}

/// Why [`run_or_reuse`] has no case to give.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error(transparent)]
    Engine(#[from] mudcrack_engine::EngineError),
    #[error(transparent)]
    Results(#[from] ResultsError),
}

/// The case of `scene` in `dir`: the one kept there if it ran the same scene (same content
/// hash) and `rerun` is false, else run now and written there.
pub fn run_or_reuse(
    dir: &Path,
    scene: &Scene,
    packings: &dyn mudcrack_engine::run::PackingStore,
    rerun: bool,
) -> Result<Summary, RunError> {
    if !rerun
        && let Ok(s) = read_summary(dir)
        && s.content_hash == scene.content_hash()
    {
        return Ok(s);
    }
    let ctrl = mudcrack_engine::Control {
        packings: Some(packings),
        ..mudcrack_engine::Control::default()
    };
    let outcome = mudcrack_engine::run(scene, &ctrl)?;
    Ok(write_case_dir(dir, scene, &outcome)?)
}

/// Reads `summary.json` of a case directory.
pub fn read_summary(dir: &Path) -> Result<Summary, ResultsError> {
    let path = dir.join(SUMMARY);
    let text = std::fs::read(&path).map_err(|e| ResultsError::Io {
        path: path.clone(),
        source: e,
    })?;
    serde_json::from_slice(&text).map_err(|e| ResultsError::Format {
        path,
        reason: e.to_string(),
    })
}

/// Where a case's results live, relative to the data directory.
pub fn case_dir(id: i64) -> String {
    format!("cases/{id}")
}

/// The case metrics and cost stored with the job (JSON objects, flat, numbers or null).
///
/// A desiccation case's metrics are every scalar field of its
/// `mudcrack_engine::cracks::CaseMetrics` by its own name (the crack list goes to
/// `cracks.parquet`, not here), plus the micro-crack counts by kind of the summary
/// (`microcracks_total`, ..., which count debonding too) and `soil_particles`. Where both
/// name a quantity (`first_microcrack_w_pct`, ...), the crack metric's definition wins: the
/// first soil-soil break, debonding excluded.
pub fn metrics_of(s: &Summary) -> (Value, Value) {
    let (metrics, cost) = metrics_and_cost(s);
    debug_assert!(
        metrics
            .as_object()
            .is_some_and(|m| m.keys().all(|k| metric_names().contains(k.as_str()))),
        "metric_names() lists every metric of metrics_of"
    );
    (metrics, cost)
}

/// Every scalar metric a case can have, as `metrics_of` stores it (without the `metrics.`
/// prefix of the tables), with what it counts or measures: the one table the dashboard
/// (`GET /api/metrics`), the target sweeps' check and docs/METRICS.md (`mudcrack metrics`)
/// all read. Counts of broken bonds say which bonds: `microcracks_total*` count every break,
/// debonding included; `microcracks_soil_soil*` only the breaks inside the soil.
pub const METRICS: &[(&str, &str)] = &[
    (
        "main_cracks",
        "main cracks: linked soil-soil micro-cracks at least cracks.main_min_length_diameters long, in the final state",
    ),
    (
        "bottom_initiated_cracks",
        "main cracks whose first micro-crack lies within cracks.base_band_diameters of the base",
    ),
    (
        "minor_clusters",
        "linked soil-soil micro-cracks too short to be a main crack",
    ),
    (
        "mean_width_mm",
        "mean over the main cracks of each crack's mean opening (surface gap across its broken bonds), mm",
    ),
    (
        "max_width_mm",
        "largest opening across any main crack's broken bonds, mm",
    ),
    (
        "first_main_crack_w_pct",
        "mean water content at the initiation of the first main crack, % (the paper's Fig. 8: 24.5)",
    ),
    (
        "second_main_crack_w_pct",
        "mean water content at the initiation of the second main crack, % (the paper's Fig. 8: 24.1)",
    ),
    (
        "first_microcrack_w_pct",
        "mean water content at the first soil-soil micro-crack, % (a tensile test: at its first break of any kind)",
    ),
    (
        "first_microcrack_time_s",
        "time of the first soil-soil micro-crack, s (a tensile test: of its first break)",
    ),
    (
        "first_microcrack_x_m",
        "x of the first soil-soil micro-crack's contact point, m",
    ),
    (
        "first_microcrack_y_m",
        "y of the first soil-soil micro-crack's contact point, m",
    ),
    (
        "first_debonding_w_pct",
        "mean water content at the first break of a soil-base bond, %",
    ),
    (
        "microcracks_total",
        "broken bonds of every kind: soil-soil, soil-base and soil-wall",
    ),
    (
        "microcracks_total_tension",
        "broken bonds of every kind that broke in tension",
    ),
    (
        "microcracks_total_shear",
        "broken bonds of every kind that broke in shear",
    ),
    (
        "microcracks_soil_soil",
        "broken soil-soil bonds: the micro-cracks inside the soil",
    ),
    (
        "microcracks_soil_soil_tension",
        "broken soil-soil bonds that broke in tension",
    ),
    (
        "microcracks_soil_soil_shear",
        "broken soil-soil bonds that broke in shear",
    ),
    (
        "microcracks_soil_base",
        "broken soil-base bonds (debonding along the base)",
    ),
    (
        "microcracks_soil_wall",
        "broken soil-wall bonds (bonded side walls only)",
    ),
    ("debonding", "broken soil-base plus soil-wall bonds"),
    (
        "wall_debonding",
        "broken soil-wall bonds (as microcracks_soil_wall, from the crack analysis)",
    ),
    (
        "bottom_strain",
        "horizontal strain of the bottom layer at the end (negative: shortened)",
    ),
    (
        "top_strain",
        "horizontal strain of the top layer at the end (negative: shortened)",
    ),
    (
        "edge_curling_mm",
        "uplift of the bottom corners between the first and the final snapshot, mean of both sides, mm",
    ),
    ("left_curling_mm", "uplift of the left bottom corner, mm"),
    ("right_curling_mm", "uplift of the right bottom corner, mm"),
    (
        "final_mean_radius_mm",
        "mean soil particle radius at the end, mm",
    ),
    (
        "volumetric_strain",
        "1 - final over initial area of the soil disks (Eq. 9 under uniform drying)",
    ),
    (
        "final_density_kg_m3",
        "saturated density at the final mean water content (Eq. 11), kg/m^3",
    ),
    ("w_final_pct", "mean water content at the end, %"),
    (
        "soil_particles",
        "soil particles of the sample (base particles not counted)",
    ),
    ("particles", "particles in the run, base particles included"),
    (
        "bonds_per_particle",
        "soil-soil bonds per soil particle at the start (2 x bonds / particles)",
    ),
    (
        "area_fraction",
        "soil disks' area over the sample's area at the start",
    ),
    ("steps", "time steps of the run"),
    ("dt_min_s", "smallest time step of the run, s"),
    ("dt_max_s", "largest time step of the run, s"),
    ("wall_seconds", "wall-clock time of the run, s"),
    (
        "sigma_t_kpa",
        "tensile test: tensile strength, the peak of the stress on the grips, kPa",
    ),
    (
        "e_mpa",
        "tensile test: Young's modulus, the slope between 10 and 50 % of the peak, MPa",
    ),
];

/// Metric names of earlier versions, and what each is called now: stored results keep the
/// old names, and [`upgrade_metric_names`] reads them under the new ones.
pub const RENAMED_METRICS: &[(&str, &str)] = &[
    ("microcracks", "microcracks_soil_soil"),
    ("tension_microcracks", "microcracks_soil_soil_tension"),
    ("shear_microcracks", "microcracks_soil_soil_shear"),
    ("microcracks_tension", "microcracks_total_tension"),
    ("microcracks_shear", "microcracks_total_shear"),
];

/// Renames the metrics of an earlier version in `metrics` (an object of a stored case) to
/// today's names; a metric stored under both keeps today's value.
pub fn upgrade_metric_names(metrics: &mut Value) {
    let Value::Object(m) = metrics else { return };
    for (old, new) in RENAMED_METRICS {
        if let Some(v) = m.remove(*old) {
            m.entry(new.to_string()).or_insert(v);
        }
    }
}

/// The one-line description of a metric (today's name), if it is one.
pub fn metric_description(name: &str) -> Option<&'static str> {
    METRICS.iter().find(|(n, _)| *n == name).map(|(_, d)| *d)
}

/// The name of every scalar metric a case can have (as `metrics_of` stores them, without
/// the `metrics.` prefix of the tables): what a target sweep may aim at.
pub fn metric_names() -> &'static std::collections::BTreeSet<String> {
    static NAMES: std::sync::OnceLock<std::collections::BTreeSet<String>> =
        std::sync::OnceLock::new();
    NAMES.get_or_init(|| METRICS.iter().map(|(n, _)| n.to_string()).collect())
}

/// [`METRICS`] as a Markdown table: docs/METRICS.md is this (`mudcrack metrics`).
pub fn metrics_markdown() -> String {
    let mut out = String::from(
        "# Case metrics\n\n\
         Every scalar metric of a case, as the API, the Parquet tables (`metrics.<name>`) and \
         the dashboard name it. Written by `mudcrack metrics` from the table in \
         store/src/case.rs; a test checks that this file is that table.\n\n\
         | metric | what it is |\n|---|---|\n",
    );
    for (name, what) in METRICS {
        out.push_str(&format!("| `{name}` | {what} |\n"));
    }
    out.push_str("\nRenamed (stored results keep the old name; it is read as the new one):\n\n");
    for (old, new) in RENAMED_METRICS {
        out.push_str(&format!("- `{old}` is now `{new}`\n"));
    }
    out
}

fn metrics_and_cost(s: &Summary) -> (Value, Value) {
    let m = &s.microcracks;
    let first = m.first.as_ref();
    let mut metrics = json!({
        "microcracks_total": m.total,
        "microcracks_total_tension": m.tension,
        "microcracks_total_shear": m.shear,
        "microcracks_soil_soil": m.soil_soil,
        "microcracks_soil_base": m.soil_base,
        "microcracks_soil_wall": m.soil_wall,
        "first_microcrack_w_pct": first.map(|f| f.w_pct),
        "first_microcrack_time_s": first.map(|f| f.time_s),
        "w_final_pct": s.w_final_pct,
        "soil_particles": s.packing.soil_particles,
        "bonds_per_particle": s.packing.bonds_per_particle,
        "area_fraction": s.packing.area_fraction,
    });
    if let Some(Value::Object(crack_metrics)) = s
        .metrics
        .as_ref()
        .and_then(|m| serde_json::to_value(m).ok())
    {
        for (k, v) in crack_metrics {
            // The soil-soil count of the whole log, not of the analysed snapshot's time (the
            // two agree when the analysed snapshot is the last, as `run` writes it).
            if k == "microcracks_soil_soil" {
                continue;
            }
            if v.is_number() || v.is_null() || v.is_boolean() {
                metrics[k.as_str()] = v;
            }
        }
    }
    if let Some(t) = &s.tensile {
        metrics["sigma_t_kpa"] = json!(t.result.sigma_t_kpa);
        metrics["e_mpa"] = json!(t.result.e_mpa);
    }
    let cost = serde_json::to_value(s.cost).unwrap_or(Value::Null);
    (metrics, cost)
}

#[cfg(test)]
mod metric_table_tests {
    use super::*;

    #[test]
    fn every_crack_metric_has_a_line_and_no_old_name_is_listed() {
        let crack = serde_json::to_value(CaseMetrics::default()).unwrap();
        for (k, v) in crack.as_object().unwrap() {
            if v.is_number() || v.is_null() || v.is_boolean() {
                assert!(
                    metric_description(k).is_some(),
                    "{k} has no line in METRICS"
                );
            }
        }
        for (old, new) in RENAMED_METRICS {
            assert!(metric_description(old).is_none(), "{old} is listed");
            assert!(metric_description(new).is_some(), "{new} is not listed");
        }
        let names: std::collections::BTreeSet<_> = METRICS.iter().map(|(n, _)| n).collect();
        assert_eq!(names.len(), METRICS.len(), "a metric is listed twice");
    }

    #[test]
    fn a_stored_case_reads_under_the_new_names() {
        let mut old = json!({"microcracks": 9, "tension_microcracks": 8, "microcracks_shear": 2,
                             "main_cracks": 1});
        upgrade_metric_names(&mut old);
        assert_eq!(
            old,
            json!({"microcracks_soil_soil": 9, "microcracks_soil_soil_tension": 8,
                   "microcracks_total_shear": 2, "main_cracks": 1})
        );
        // Stored under both (a metric renamed, the old key still there): today's wins.
        let mut both = json!({"microcracks": 1, "microcracks_soil_soil": 9});
        upgrade_metric_names(&mut both);
        assert_eq!(both, json!({"microcracks_soil_soil": 9}));
        // A summary.json of an earlier version reads too.
        let mut earlier = serde_json::to_value(CaseMetrics::default()).unwrap();
        let fields = earlier.as_object_mut().unwrap();
        fields.remove("microcracks_soil_soil");
        fields.remove("microcracks_soil_soil_shear");
        fields.insert("microcracks".into(), json!(9));
        fields.insert("shear_microcracks".into(), json!(1));
        let m: CaseMetrics = serde_json::from_value(earlier).unwrap();
        assert_eq!(
            (m.microcracks_soil_soil, m.microcracks_soil_soil_shear),
            (9, 1)
        );
    }

    #[test]
    fn docs_metrics_md_is_the_table() {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../docs/METRICS.md");
        let doc = std::fs::read_to_string(path).unwrap_or_default();
        assert!(
            doc == metrics_markdown(),
            "docs/METRICS.md is not the metric table: run `mudcrack metrics > docs/METRICS.md`"
        );
    }
}
