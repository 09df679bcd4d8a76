//! One case's result directory: `summary.json` and the Parquet tables of [`crate::results`].
//!
//! `summary.json` is written last, so its presence means the directory is complete.

use std::path::Path;

use mudcrack_engine::outcome::{BreakMode, Cost, LinkKind, MicroCrack, PackingInfo, TensileResult};
use mudcrack_engine::{ENGINE_VERSION, Outcome, Scene};
use serde::{Deserialize, Serialize};

use crate::results::{self, ResultsError};

pub const SUMMARY: &str = "summary.json";

/// The paper's macroscopic tensile strength, Eq. 13: 680.143 exp(-0.124 w) kPa.
pub fn paper_sigma_t_kpa(w_pct: f64) -> f64 {
    680.143 * (-0.124 * w_pct).exp()
}

/// The paper's macroscopic modulus, Eq. 14: 0.736 + 229.3 exp(-0.270 w) MPa.
pub fn paper_e_mpa(w_pct: f64) -> f64 {
    0.736 + 229.3 * (-0.270 * w_pct).exp()
}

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
    pub fn new(scene: &Scene, outcome: &Outcome, files: Vec<String>) -> Self {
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
    let curve_path = dir.join(results::STRESS_STRAIN);
    match &outcome.tensile {
        Some(t) => {
            results::write_stress_strain(&curve_path, &t.curve)?;
            files.push(results::STRESS_STRAIN);
        }
        // A curve left by an earlier tensile run in the same directory would not belong
        // to this case.
        None => match std::fs::remove_file(&curve_path) {
            Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
                return Err(ResultsError::Io {
                    path: curve_path,
                    source: e,
                });
            }
            _ => {}
        },
    }
    files.push(SUMMARY);
    let summary = Summary::new(
        scene,
        outcome,
        files.iter().map(|f| f.to_string()).collect(),
    );
    let path = dir.join(SUMMARY);
    let json = serde_json::to_vec_pretty(&summary).expect("a Summary always serialises");
    results::write_atomic(&path, |mut file| {
        use std::io::Write;
        file.write_all(&json).map_err(|e| ResultsError::Io {
            path: path.clone(),
            source: e,
        })
    })?;
    Ok(summary)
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_laws_at_the_baseline() {
        // Eq. 13 at 26.2 %: 680.143 exp(-3.2488) = 680.143 * 0.038826 = 26.41 kPa.
        assert!((paper_sigma_t_kpa(26.2) - 26.41).abs() < 0.01);
        // Eq. 14 at 26.2 %: 0.736 + 229.3 exp(-7.074) = 0.736 + 229.3 * 8.4722e-4 = 0.930 MPa.
        assert!((paper_e_mpa(26.2) - 0.930).abs() < 0.001);
    }
}
