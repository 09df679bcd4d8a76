//! Parquet tables of one case, and their readers.
//!
//! Every column is non-null unless its table says otherwise; units are in the column names; enums are stored as their
//! snake_case strings (the same spelling as in the scene and summary JSON). Each file is
//! written to `<name>.tmp` beside its final name and renamed into place, so a reader never
//! sees a half-written table.
//!
//! Tables (one file each):
//!
//! `microcracks.parquet`: one row per broken bond, in the order they broke.
//!
//! | column           | type   | unit / meaning                                          |
//! |------------------|--------|---------------------------------------------------------|
//! | `time_s`         | f64    | simulated time of the break, s                          |
//! | `w_pct`          | f64    | mean water content of the sample, %                     |
//! | `w_bond_pct`     | f64    | mean water content of the bond's two particles, %       |
//! | `x_m`, `y_m`     | f64    | contact point, m (x from the left end, y up from base)  |
//! | `bond_angle_rad` | f64    | bond direction i -> j, rad from +x                      |
//! | `mode`           | string | `tension` or `shear`                                    |
//! | `kind`           | string | `soil_soil`, `soil_base` or `soil_wall`                 |
//! | `i`              | u32    | particle id                                             |
//! | `j`              | u32    | particle id, or wall id (0 base, 1 left, 2 right)       |
//!
//! `timeseries.parquet`: one row per `numerics.series_interval_pct` of mean water content.
//!
//! | column               | type | unit / meaning                                     |
//! |----------------------|------|----------------------------------------------------|
//! | `w_pct`              | f64  | mean water content, %                              |
//! | `time_s`             | f64  | simulated time, s                                  |
//! | `step`               | u64  | step number of the drying stage                    |
//! | `bonds_broken`       | u64  | bonds broken so far, all kinds                     |
//! | `base_bonds_broken`  | u64  | soil-base bonds broken so far (debonding)          |
//! | `kinetic_energy_j`   | f64  | kinetic energy of the soil, J per m of thickness   |
//! | `max_bond_tension_n` | f64  | largest tension in an intact bond, N               |
//! | `mean_radius_m`      | f64  | mean soil particle radius, m                       |
//! | `bottom_strain`      | f64  | horizontal strain of the bottom layer, -           |
//! | `top_strain`         | f64  | horizontal strain of the top layer, -              |
//! | `dt_s`               | f64  | time step in use, s                                |
//!
//! `snapshots.parquet`: one row per particle per snapshot; a snapshot is the rows of one `step`.
//!
//! | column           | type | unit / meaning                                  |
//! |------------------|------|-------------------------------------------------|
//! | `w_pct`          | f64  | mean water content of the snapshot, %           |
//! | `time_s`         | f64  | simulated time of the snapshot, s               |
//! | `step`           | u64  | step of the snapshot (identifies it)            |
//! | `id`             | u32  | particle id                                     |
//! | `x_m`, `y_m`     | f64  | centre, m                                       |
//! | `radius_m`       | f64  | radius, m                                       |
//! | `vx_m_s`, `vy_m_s` | f64 | velocity, m/s                                  |
//! | `fixed`          | bool | true for the fixed base (or grip) particles     |
//!
//! `snapshot_links.parquet`: one row per bond or touching contact per snapshot.
//!
//! | column           | type   | unit / meaning                                    |
//! |------------------|--------|---------------------------------------------------|
//! | `w_pct`          | f64    | mean water content of the snapshot, %             |
//! | `time_s`         | f64    | simulated time of the snapshot, s                 |
//! | `step`           | u64    | step of the snapshot                              |
//! | `i`              | u32    | particle id                                       |
//! | `j`              | u32    | particle id, or wall id (0 base, 1 left, 2 right) |
//! | `kind`           | string | `soil_soil`, `soil_base` or `soil_wall`           |
//! | `state`          | string | `bonded`, `broken` or `contact`                   |
//! | `normal_force_n` | f64    | normal force, N (positive = tension)              |
//! | `shear_force_n`  | f64    | shear force, N                                    |
//! | `gap_m`          | f64    | surface gap, m (negative = overlap)               |
//!
//! `cracks.parquet` (desiccation cases): one row per main crack of the final snapshot, by id
//! (the fields of `mudcrack_engine::cracks::Crack`; the rules are in that module's docs).
//!
//! | column                 | type | unit / meaning                                          |
//! |------------------------|------|---------------------------------------------------------|
//! | `id`                   | u32  | 1, 2, ... in order of initiation                        |
//! | `initiation_time_s`    | f64  | time of the crack's first micro-crack, s                |
//! | `initiation_w_pct`     | f64  | mean water content then, %                              |
//! | `initiation_x_m`, `initiation_y_m` | f64 | point of the first micro-crack, m           |
//! | `bottom_initiated`     | bool | the first micro-crack lies in the band above the base   |
//! | `angle_deg`            | f64  | from vertical, positive leaning right going up, degrees |
//! | `ends_angle_deg`       | f64  | the same, of the line joining its lowest and highest micro-cracks |
//! | `height_fraction`      | f64  | highest point over the sample's thickness, 0..1         |
//! | `length_mm`            | f64  | extent along the principal axis, mm                     |
//! | `mean_width_mm`        | f64  | mean surface gap across its broken bonds, mm; nullable  |
//! | `max_width_mm`         | f64  | largest such gap, mm; nullable                          |
//! | `microcracks`          | u32  | micro-cracks in the crack                               |
//! | `tension_breaks`, `shear_breaks` | u32 | of them, by mode                              |
//! | `bottom_x_m`, `bottom_y_m`, `top_x_m`, `top_y_m` | f64 | ends of the outline, m        |
//!
//! Pictures (desiccation cases), per snapshot, named by [`snapshot_tags`]:
//! `cracks_w<w>.png` (crack pattern) and `forces_w<w>.png` (force chains), `<w>` the
//! snapshot's mean water content with two decimals (`cracks_w24.50.png`).
//!
//! `stress_strain.parquet` (tensile tests only): the curve of Fig. 5.
//!
//! | column       | type | unit / meaning                         |
//! |--------------|------|----------------------------------------|
//! | `strain`     | f64  | nominal strain of the gauge length, -  |
//! | `stress_kpa` | f64  | tensile stress, kPa                    |

use std::fs::File;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use arrow_schema::{DataType, Field, FieldRef, SchemaRef};
use mudcrack_engine::cracks::Crack;
use mudcrack_engine::outcome::{
    LinkKind, LinkSnapshot, LinkState, MicroCrack, ParticleState, SeriesRow, Snapshot,
};
use parquet::arrow::ArrowWriter;
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use parquet::basic::Compression;
use parquet::file::properties::WriterProperties;
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use serde_arrow::schema::{SchemaLike, TracingOptions};

pub const MICROCRACKS: &str = "microcracks.parquet";
pub const TIMESERIES: &str = "timeseries.parquet";
pub const SNAPSHOTS: &str = "snapshots.parquet";
pub const SNAPSHOT_LINKS: &str = "snapshot_links.parquet";
pub const STRESS_STRAIN: &str = "stress_strain.parquet";
pub const CRACKS: &str = "cracks.parquet";

/// The two pictures of a snapshot.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ImageKind {
    Cracks,
    Forces,
}

impl ImageKind {
    pub const ALL: [ImageKind; 2] = [ImageKind::Cracks, ImageKind::Forces];

    pub fn as_str(self) -> &'static str {
        match self {
            ImageKind::Cracks => "cracks",
            ImageKind::Forces => "forces",
        }
    }

    pub fn parse(s: &str) -> Option<ImageKind> {
        Self::ALL.into_iter().find(|k| k.as_str() == s)
    }

    /// The file name of this picture of the snapshot tagged `tag` (see [`snapshot_tags`]).
    pub fn file_name(self, tag: &str) -> String {
        format!("{}_{tag}.png", self.as_str())
    }
}

/// The tag of each snapshot in file names, from their water contents in order: `w24.50`;
/// a snapshot whose two-decimal water content repeats an earlier one's gets its index
/// appended (`w24.50-3`), so no picture overwrites another.
pub fn snapshot_tags(w_pct: &[f64]) -> Vec<String> {
    let mut tags: Vec<String> = Vec::with_capacity(w_pct.len());
    for (k, w) in w_pct.iter().enumerate() {
        let tag = format!("w{w:.2}");
        if tags.contains(&tag) {
            tags.push(format!("{tag}-{k}"));
        } else {
            tags.push(tag);
        }
    }
    tags
}

/// The index of the snapshot nearest in water content to `w` (the first of equals).
pub fn nearest_snapshot(w_pct: &[f64], w: f64) -> Option<usize> {
    (0..w_pct.len()).reduce(|a, b| {
        if (w_pct[b] - w).abs() < (w_pct[a] - w).abs() {
            b
        } else {
            a
        }
    })
}

/// Writes bytes (a picture, a VTK file) atomically.
pub fn write_bytes(path: &Path, bytes: &[u8]) -> Result<(), ResultsError> {
    write_atomic(path, |mut file| {
        use std::io::Write;
        file.write_all(bytes).map_err(|e| ResultsError::io(path, e))
    })
}

/// A table that could not be written or read.
#[derive(Debug, thiserror::Error)]
pub enum ResultsError {
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// Parquet/Arrow failures and tables that lack a column or hold a bad value.
    #[error("{}: {reason}", path.display())]
    Format { path: PathBuf, reason: String },
}

impl ResultsError {
    fn io(path: &Path, source: std::io::Error) -> Self {
        ResultsError::Io {
            path: path.to_path_buf(),
            source,
        }
    }

    fn format(path: &Path, reason: impl ToString) -> Self {
        ResultsError::Format {
            path: path.to_path_buf(),
            reason: reason.to_string(),
        }
    }
}

/// Writes a file through `write`, to `<path>.tmp` first, synced, then renamed over `path`.
pub fn write_atomic(
    path: &Path,
    write: impl FnOnce(&File) -> Result<(), ResultsError>,
) -> Result<(), ResultsError> {
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    let tmp = PathBuf::from(tmp);
    let result = (|| {
        let file = File::create(&tmp).map_err(|e| ResultsError::io(&tmp, e))?;
        write(&file)?;
        file.sync_all().map_err(|e| ResultsError::io(&tmp, e))?;
        std::fs::rename(&tmp, path).map_err(|e| ResultsError::io(path, e))
    })();
    if result.is_err() {
        // Best effort: a leftover temporary file is harmless but untidy.
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

/// The Arrow fields of a table whose rows are `T`, traced from `T`'s serde shape: one column
/// per field, in declaration order, `Option` fields nullable. Two choices differ from
/// serde_arrow's defaults, so that the files keep the types they have always had (and that
/// pyarrow reads as `string`): strings are `Utf8`, not `LargeUtf8`, and unit enums (`mode`,
/// `kind`, `state`) are `Utf8` columns of their serde names (`soil_base`), not dictionaries.
fn fields<T: DeserializeOwned>() -> Result<Vec<FieldRef>, serde_arrow::Error> {
    let options = TracingOptions::default()
        .strings_as_large_utf8(false)
        .enums_without_data_as_strings(true);
    let fields = Vec::<FieldRef>::from_type::<T>(options)?;
    Ok(fields
        .into_iter()
        .map(|f| match f.data_type() {
            DataType::Dictionary(_, _) => {
                Arc::new(Field::new(f.name(), DataType::Utf8, f.is_nullable()))
            }
            _ => f,
        })
        .collect())
}

/// Writes `rows` as one table, its columns those of [`fields`].
fn write_rows<T: Serialize + DeserializeOwned>(
    path: &Path,
    rows: &[T],
) -> Result<(), ResultsError> {
    let batch = fields::<T>()
        .and_then(|fields| serde_arrow::to_record_batch(&fields, &rows))
        .map_err(|e| ResultsError::format(path, e))?;
    let props = WriterProperties::builder()
        .set_compression(Compression::SNAPPY)
        .build();
    write_atomic(path, |file| {
        let mut w = ArrowWriter::try_new(file, batch.schema(), Some(props))
            .map_err(|e| ResultsError::format(path, e))?;
        w.write(&batch).map_err(|e| ResultsError::format(path, e))?;
        w.close().map_err(|e| ResultsError::format(path, e))?;
        Ok(())
    })
}

/// Reads every row of a table, and the file's schema (for the readers of columns that older
/// files lack). Columns are matched to `T`'s fields by name: extra columns are ignored, and a
/// missing one is an error unless `T` gives it a serde default.
fn read_rows_and_schema<T: DeserializeOwned>(
    path: &Path,
) -> Result<(SchemaRef, Vec<T>), ResultsError> {
    let file = File::open(path).map_err(|e| ResultsError::io(path, e))?;
    let builder = ParquetRecordBatchReaderBuilder::try_new(file)
        .map_err(|e| ResultsError::format(path, e))?;
    let schema = builder.schema().clone();
    let reader = builder.build().map_err(|e| ResultsError::format(path, e))?;
    let mut rows = Vec::new();
    // The reader hands out batches of at most 1024 rows.
    for batch in reader {
        let batch = batch.map_err(|e| ResultsError::format(path, e))?;
        let batch_rows: Vec<T> =
            serde_arrow::from_record_batch(&batch).map_err(|e| ResultsError::format(path, e))?;
        rows.extend(batch_rows);
    }
    Ok((schema, rows))
}

fn read_rows<T: DeserializeOwned>(path: &Path) -> Result<Vec<T>, ResultsError> {
    Ok(read_rows_and_schema(path)?.1)
}

/// Writes `microcracks.parquet` (schema in the module docs): the columns are the fields of
/// [`MicroCrack`].
pub fn write_microcracks(path: &Path, rows: &[MicroCrack]) -> Result<(), ResultsError> {
    write_rows(path, rows)
}

pub fn read_microcracks(path: &Path) -> Result<Vec<MicroCrack>, ResultsError> {
    read_rows(path)
}

/// Writes `timeseries.parquet` (schema in the module docs): the columns are the fields of
/// [`SeriesRow`].
pub fn write_timeseries(path: &Path, rows: &[SeriesRow]) -> Result<(), ResultsError> {
    write_rows(path, rows)
}

pub fn read_timeseries(path: &Path) -> Result<Vec<SeriesRow>, ResultsError> {
    read_rows(path)
}

/// A row of `snapshots.parquet`: a particle, with its snapshot's fields repeated.
#[derive(Serialize, Deserialize)]
struct ParticleRow {
    w_pct: f64,
    time_s: f64,
    step: u64,
    id: u32,
    x_m: f64,
    y_m: f64,
    radius_m: f64,
    vx_m_s: f64,
    vy_m_s: f64,
    fixed: bool,
}

/// A row of `snapshot_links.parquet`: a link, with its snapshot's fields repeated.
#[derive(Serialize, Deserialize)]
struct LinkRow {
    w_pct: f64,
    time_s: f64,
    step: u64,
    i: u32,
    j: u32,
    kind: LinkKind,
    state: LinkState,
    normal_force_n: f64,
    shear_force_n: f64,
    gap_m: f64,
}

/// Writes `snapshots.parquet` (particles) and `snapshot_links.parquet` (schemas in the
/// module docs).
pub fn write_snapshots(
    particles_path: &Path,
    links_path: &Path,
    snapshots: &[Snapshot],
) -> Result<(), ResultsError> {
    let particles: Vec<ParticleRow> = snapshots
        .iter()
        .flat_map(|s| {
            s.particles.iter().map(|p| ParticleRow {
                w_pct: s.w_pct,
                time_s: s.time_s,
                step: s.step,
                id: p.id,
                x_m: p.x_m,
                y_m: p.y_m,
                radius_m: p.radius_m,
                vx_m_s: p.vx_m_s,
                vy_m_s: p.vy_m_s,
                fixed: p.fixed,
            })
        })
        .collect();
    write_rows(particles_path, &particles)?;
    let links: Vec<LinkRow> = snapshots
        .iter()
        .flat_map(|s| {
            s.links.iter().map(|l| LinkRow {
                w_pct: s.w_pct,
                time_s: s.time_s,
                step: s.step,
                i: l.i,
                j: l.j,
                kind: l.kind,
                state: l.state,
                normal_force_n: l.normal_force_n,
                shear_force_n: l.shear_force_n,
                gap_m: l.gap_m,
            })
        })
        .collect();
    write_rows(links_path, &links)
}

/// Reads both snapshot tables back into snapshots, in file order; rows of one snapshot
/// share its `step`.
pub fn read_snapshots(
    particles_path: &Path,
    links_path: &Path,
) -> Result<Vec<Snapshot>, ResultsError> {
    let mut out: Vec<Snapshot> = Vec::new();
    for r in read_rows::<ParticleRow>(particles_path)? {
        if out.last().is_none_or(|s| s.step != r.step) {
            out.push(Snapshot {
                w_pct: r.w_pct,
                time_s: r.time_s,
                step: r.step,
                particles: Vec::new(),
                links: Vec::new(),
            });
        }
        let snap = out.last_mut().expect("pushed above");
        snap.particles.push(ParticleState {
            id: r.id,
            x_m: r.x_m,
            y_m: r.y_m,
            radius_m: r.radius_m,
            vx_m_s: r.vx_m_s,
            vy_m_s: r.vy_m_s,
            fixed: r.fixed,
        });
    }
    for r in read_rows::<LinkRow>(links_path)? {
        let snap = out.iter_mut().find(|s| s.step == r.step).ok_or_else(|| {
            ResultsError::format(
                links_path,
                format!("step {} has no snapshot of particles", r.step),
            )
        })?;
        snap.links.push(LinkSnapshot {
            i: r.i,
            j: r.j,
            kind: r.kind,
            state: r.state,
            normal_force_n: r.normal_force_n,
            shear_force_n: r.shear_force_n,
            gap_m: r.gap_m,
        });
    }
    Ok(out)
}

/// Writes `cracks.parquet` (schema in the module docs): the columns are the fields of
/// [`Crack`], the two widths nullable.
pub fn write_cracks(path: &Path, rows: &[Crack]) -> Result<(), ResultsError> {
    write_rows(path, rows)
}

pub fn read_cracks(path: &Path) -> Result<Vec<Crack>, ResultsError> {
    let (schema, mut cracks) = read_rows_and_schema::<Crack>(path)?;
    // Files written before engine 0.3.0 lack `ends_angle_deg` (serde fills in NaN): their
    // cracks read the axis's angle until `mudcrack reanalyse` rewrites them.
    if schema.column_with_name("ends_angle_deg").is_none() {
        for c in &mut cracks {
            c.ends_angle_deg = c.angle_deg;
        }
    }
    Ok(cracks)
}

/// A row of `stress_strain.parquet`.
#[derive(Serialize, Deserialize)]
struct CurvePoint {
    strain: f64,
    stress_kpa: f64,
}

/// Writes `stress_strain.parquet` from (nominal strain, stress kPa) pairs.
pub fn write_stress_strain(path: &Path, curve: &[(f64, f64)]) -> Result<(), ResultsError> {
    let rows: Vec<CurvePoint> = curve
        .iter()
        .map(|&(strain, stress_kpa)| CurvePoint { strain, stress_kpa })
        .collect();
    write_rows(path, &rows)
}

pub fn read_stress_strain(path: &Path) -> Result<Vec<(f64, f64)>, ResultsError> {
    let rows: Vec<CurvePoint> = read_rows(path)?;
    Ok(rows.into_iter().map(|p| (p.strain, p.stress_kpa)).collect())
}

#[cfg(test)]
mod tests {
    use arrow_array::{RecordBatch, StringArray};
    use mudcrack_engine::outcome::BreakMode;

    use super::*;

    const KINDS: [LinkKind; 3] = [LinkKind::SoilSoil, LinkKind::SoilBase, LinkKind::SoilWall];
    const STATES: [LinkState; 3] = [LinkState::Bonded, LinkState::Broken, LinkState::Contact];

    fn dir(name: &str) -> PathBuf {
        let d =
            std::env::temp_dir().join(format!("mudcrack-results-{name}-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn crack(k: u32, mode: BreakMode, kind: LinkKind) -> MicroCrack {
        MicroCrack {
            time_s: 0.01 * k as f64,
            w_pct: 26.2 - 0.05 * k as f64,
            w_bond_pct: 26.1,
            x_m: 1e-3 * k as f64,
            y_m: 2e-4,
            bond_angle_rad: -1.5,
            mode,
            kind,
            i: k,
            j: k + 7,
        }
    }

    #[test]
    fn microcracks_round_trip() {
        let d = dir("mc");
        let rows = vec![
            crack(0, BreakMode::Tension, LinkKind::SoilSoil),
            crack(1, BreakMode::Shear, LinkKind::SoilBase),
            crack(2, BreakMode::Tension, LinkKind::SoilWall),
        ];
        let p = d.join(MICROCRACKS);
        write_microcracks(&p, &rows).unwrap();
        assert_eq!(read_microcracks(&p).unwrap(), rows);
        // An empty log is still a valid table with the full schema.
        write_microcracks(&p, &[]).unwrap();
        assert!(read_microcracks(&p).unwrap().is_empty());
        assert!(!d.join("microcracks.parquet.tmp").exists());
        std::fs::remove_dir_all(d).unwrap();
    }

    #[test]
    fn timeseries_round_trip() {
        let d = dir("ts");
        let rows: Vec<SeriesRow> = (0..3000)
            .map(|k| SeriesRow {
                w_pct: 26.2 - 1e-3 * k as f64,
                time_s: 1e-4 * k as f64,
                step: 10 * k,
                bonds_broken: k / 7,
                base_bonds_broken: k / 50,
                kinetic_energy_j: 1e-9 * k as f64,
                max_bond_tension_n: 0.5,
                mean_radius_m: 3e-4,
                bottom_strain: -1e-5 * k as f64,
                top_strain: -2e-5 * k as f64,
                dt_s: 1e-7,
            })
            .collect();
        let p = d.join(TIMESERIES);
        write_timeseries(&p, &rows).unwrap();
        // More rows than one read batch: the reader must join batches.
        assert_eq!(read_timeseries(&p).unwrap(), rows);
        std::fs::remove_dir_all(d).unwrap();
    }

    #[test]
    fn snapshots_round_trip() {
        let d = dir("snap");
        let snap = |step: u64, n: u32, links: usize| Snapshot {
            w_pct: 26.2 - step as f64 * 1e-3,
            time_s: step as f64 * 1e-6,
            step,
            particles: (0..n)
                .map(|id| ParticleState {
                    id,
                    x_m: id as f64 * 6e-4,
                    y_m: 3e-4,
                    radius_m: 3e-4,
                    vx_m_s: 1e-3,
                    vy_m_s: -1e-3,
                    fixed: id == 0,
                })
                .collect(),
            links: (0..links)
                .map(|k| LinkSnapshot {
                    i: k as u32,
                    j: k as u32 + 1,
                    kind: KINDS[k % 3],
                    state: STATES[k % 3],
                    normal_force_n: 0.1 * k as f64 - 0.2,
                    shear_force_n: 0.01,
                    gap_m: -1e-7,
                })
                .collect(),
        };
        // The middle snapshot has no links: it must still come back.
        let snaps = vec![snap(0, 5, 4), snap(100, 5, 0), snap(250, 4, 6)];
        let (pp, lp) = (d.join(SNAPSHOTS), d.join(SNAPSHOT_LINKS));
        write_snapshots(&pp, &lp, &snaps).unwrap();
        assert_eq!(read_snapshots(&pp, &lp).unwrap(), snaps);
        std::fs::remove_dir_all(d).unwrap();
    }

    #[test]
    fn stress_strain_round_trip() {
        let d = dir("ss");
        let curve = vec![(0.0, 0.0), (2e-5, 1.5), (4e-5, 2.9), (6e-5, 1.2)];
        let p = d.join(STRESS_STRAIN);
        write_stress_strain(&p, &curve).unwrap();
        assert_eq!(read_stress_strain(&p).unwrap(), curve);
        std::fs::remove_dir_all(d).unwrap();
    }

    fn crack_row(id: u32, width: Option<f64>) -> Crack {
        Crack {
            id,
            initiation_time_s: 0.4 * id as f64,
            initiation_w_pct: 24.5 - 0.1 * id as f64,
            initiation_x_m: 0.045,
            initiation_y_m: 1e-4,
            bottom_initiated: id == 1,
            angle_deg: -61.0 + id as f64,
            ends_angle_deg: -60.0 + id as f64,
            height_fraction: 0.8,
            length_mm: 20.5,
            mean_width_mm: width,
            max_width_mm: width.map(|w| 2.0 * w),
            microcracks: 40 + id,
            tension_breaks: 38,
            shear_breaks: 2 + id,
            bottom_x_m: 0.044,
            bottom_y_m: 0.0,
            top_x_m: 0.046,
            top_y_m: 0.024,
        }
    }

    #[test]
    fn cracks_round_trip() {
        let d = dir("cracks");
        let rows = vec![crack_row(1, Some(0.12)), crack_row(2, None)];
        let p = d.join(CRACKS);
        write_cracks(&p, &rows).unwrap();
        assert_eq!(read_cracks(&p).unwrap(), rows);
        write_cracks(&p, &[]).unwrap();
        assert!(read_cracks(&p).unwrap().is_empty());
        std::fs::remove_dir_all(d).unwrap();
    }

    #[test]
    fn snapshot_tags_are_unique_and_nearest_is_found() {
        let ws = [26.2, 24.5, 24.502, 16.4];
        assert_eq!(
            snapshot_tags(&ws),
            ["w26.20", "w24.50", "w24.50-2", "w16.40"]
        );
        assert_eq!(ImageKind::Cracks.file_name("w24.50"), "cracks_w24.50.png");
        assert_eq!(nearest_snapshot(&ws, 20.0), Some(3));
        assert_eq!(nearest_snapshot(&ws, 30.0), Some(0));
        assert_eq!(nearest_snapshot(&ws, 24.5), Some(1));
        assert_eq!(nearest_snapshot(&[], 24.5), None);
    }

    #[test]
    fn reader_names_the_file_and_a_missing_column() {
        let d = dir("bad");
        let p = d.join("curve.parquet");
        write_stress_strain(&p, &[(0.0, 0.0)]).unwrap();
        let err = read_microcracks(&p).unwrap_err().to_string();
        assert!(err.starts_with(&p.display().to_string()), "{err}");
        assert!(err.contains("missing field `time_s`"), "{err}");
        std::fs::remove_dir_all(d).unwrap();
    }

    /// The batch of a table as Arrow sees it, without the serde layer.
    fn raw_batch(path: &Path) -> RecordBatch {
        let file = File::open(path).unwrap();
        let mut reader = ParquetRecordBatchReaderBuilder::try_new(file)
            .unwrap()
            .build()
            .unwrap();
        reader.next().unwrap().unwrap()
    }

    /// Writes `batch` as a Parquet file, as an older version (or another tool) might have.
    fn write_raw(path: &Path, batch: &RecordBatch) {
        let file = File::create(path).unwrap();
        let mut w = ArrowWriter::try_new(file, batch.schema(), None).unwrap();
        w.write(batch).unwrap();
        w.close().unwrap();
    }

    fn strings(batch: &RecordBatch, name: &str) -> Vec<String> {
        let col = batch.column_by_name(name).unwrap();
        let col = col.as_any().downcast_ref::<StringArray>().unwrap();
        col.iter().map(|s| s.unwrap().to_string()).collect()
    }

    /// Users open these files with pyarrow and the readers of older files expect these
    /// columns: a change of a name, its order, its type or its nullability (say, by a new
    /// serde attribute on an engine type) must be deliberate, and fail here first.
    #[test]
    fn schemas_are_pinned() {
        use DataType::{Boolean, Float64, UInt32, UInt64, Utf8};
        let d = dir("schema");
        let pinned = |file: &str, columns: &[(&str, DataType)], nullable: &[&str]| {
            let p = d.join(file);
            let reader = ParquetRecordBatchReaderBuilder::try_new(File::open(&p).unwrap()).unwrap();
            let expected: Vec<Field> = columns
                .iter()
                .map(|(name, t)| Field::new(*name, t.clone(), nullable.contains(name)))
                .collect();
            let found: Vec<Field> = reader
                .schema()
                .fields()
                .iter()
                .map(|f| f.as_ref().clone())
                .collect();
            assert_eq!(found, expected, "{file}");
        };

        write_microcracks(
            &d.join(MICROCRACKS),
            &[crack(0, BreakMode::Tension, LinkKind::SoilSoil)],
        )
        .unwrap();
        pinned(
            MICROCRACKS,
            &[
                ("time_s", Float64),
                ("w_pct", Float64),
                ("w_bond_pct", Float64),
                ("x_m", Float64),
                ("y_m", Float64),
                ("bond_angle_rad", Float64),
                ("mode", Utf8),
                ("kind", Utf8),
                ("i", UInt32),
                ("j", UInt32),
            ],
            &[],
        );

        write_timeseries(&d.join(TIMESERIES), &[]).unwrap();
        pinned(
            TIMESERIES,
            &[
                ("w_pct", Float64),
                ("time_s", Float64),
                ("step", UInt64),
                ("bonds_broken", UInt64),
                ("base_bonds_broken", UInt64),
                ("kinetic_energy_j", Float64),
                ("max_bond_tension_n", Float64),
                ("mean_radius_m", Float64),
                ("bottom_strain", Float64),
                ("top_strain", Float64),
                ("dt_s", Float64),
            ],
            &[],
        );

        write_snapshots(&d.join(SNAPSHOTS), &d.join(SNAPSHOT_LINKS), &[]).unwrap();
        pinned(
            SNAPSHOTS,
            &[
                ("w_pct", Float64),
                ("time_s", Float64),
                ("step", UInt64),
                ("id", UInt32),
                ("x_m", Float64),
                ("y_m", Float64),
                ("radius_m", Float64),
                ("vx_m_s", Float64),
                ("vy_m_s", Float64),
                ("fixed", Boolean),
            ],
            &[],
        );
        pinned(
            SNAPSHOT_LINKS,
            &[
                ("w_pct", Float64),
                ("time_s", Float64),
                ("step", UInt64),
                ("i", UInt32),
                ("j", UInt32),
                ("kind", Utf8),
                ("state", Utf8),
                ("normal_force_n", Float64),
                ("shear_force_n", Float64),
                ("gap_m", Float64),
            ],
            &[],
        );

        write_cracks(&d.join(CRACKS), &[]).unwrap();
        pinned(
            CRACKS,
            &[
                ("id", UInt32),
                ("initiation_time_s", Float64),
                ("initiation_w_pct", Float64),
                ("initiation_x_m", Float64),
                ("initiation_y_m", Float64),
                ("bottom_initiated", Boolean),
                ("angle_deg", Float64),
                ("ends_angle_deg", Float64),
                ("height_fraction", Float64),
                ("length_mm", Float64),
                ("mean_width_mm", Float64),
                ("max_width_mm", Float64),
                ("microcracks", UInt32),
                ("tension_breaks", UInt32),
                ("shear_breaks", UInt32),
                ("bottom_x_m", Float64),
                ("bottom_y_m", Float64),
                ("top_x_m", Float64),
                ("top_y_m", Float64),
            ],
            &["mean_width_mm", "max_width_mm"],
        );

        write_stress_strain(&d.join(STRESS_STRAIN), &[]).unwrap();
        pinned(
            STRESS_STRAIN,
            &[("strain", Float64), ("stress_kpa", Float64)],
            &[],
        );
        std::fs::remove_dir_all(d).unwrap();
    }

    /// The enum columns hold the snake_case spellings of the scene and summary JSON.
    #[test]
    fn enums_are_stored_as_their_names() {
        let d = dir("enums");
        let p = d.join(MICROCRACKS);
        let rows = [
            crack(0, BreakMode::Tension, LinkKind::SoilSoil),
            crack(1, BreakMode::Shear, LinkKind::SoilBase),
            crack(2, BreakMode::Tension, LinkKind::SoilWall),
        ];
        write_microcracks(&p, &rows).unwrap();
        let batch = raw_batch(&p);
        assert_eq!(strings(&batch, "mode"), ["tension", "shear", "tension"]);
        assert_eq!(
            strings(&batch, "kind"),
            ["soil_soil", "soil_base", "soil_wall"]
        );

        let link = |state| LinkSnapshot {
            i: 1,
            j: 0,
            kind: LinkKind::SoilBase,
            state,
            normal_force_n: 0.0,
            shear_force_n: 0.0,
            gap_m: 0.0,
        };
        let snap = Snapshot {
            w_pct: 20.0,
            time_s: 1.0,
            step: 7,
            particles: Vec::new(),
            links: vec![
                link(LinkState::Bonded),
                link(LinkState::Broken),
                link(LinkState::Contact),
            ],
        };
        let (pp, lp) = (d.join(SNAPSHOTS), d.join(SNAPSHOT_LINKS));
        write_snapshots(&pp, &lp, &[snap]).unwrap();
        assert_eq!(
            strings(&raw_batch(&lp), "state"),
            ["bonded", "broken", "contact"]
        );

        // A spelling the engine does not know is an error that names the file and the value.
        let mut columns = batch.columns().to_vec();
        let mode = batch.schema().index_of("mode").unwrap();
        columns[mode] = Arc::new(StringArray::from(vec!["tension", "peel", "shear"]));
        write_raw(&p, &RecordBatch::try_new(batch.schema(), columns).unwrap());
        let err = read_microcracks(&p).unwrap_err().to_string();
        assert!(err.starts_with(&p.display().to_string()), "{err}");
        assert!(err.contains("peel"), "{err}");
        std::fs::remove_dir_all(d).unwrap();
    }

    /// A `cracks.parquet` written before engine 0.3.0 has no `ends_angle_deg`: it still reads,
    /// each crack's ends angle that of its axis.
    #[test]
    fn old_cracks_without_ends_angle_read_the_axis_angle() {
        let d = dir("old-cracks");
        let p = d.join(CRACKS);
        let mut rows = vec![crack_row(1, Some(0.12)), crack_row(2, None)];
        write_cracks(&p, &rows).unwrap();
        let batch = raw_batch(&p);
        let keep: Vec<usize> = (0..batch.num_columns())
            .filter(|&k| batch.schema().field(k).name() != "ends_angle_deg")
            .collect();
        write_raw(&p, &batch.project(&keep).unwrap());

        for r in &mut rows {
            r.ends_angle_deg = r.angle_deg;
        }
        assert_eq!(read_cracks(&p).unwrap(), rows);
        std::fs::remove_dir_all(d).unwrap();
    }
}
