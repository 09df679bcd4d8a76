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

use arrow_array::{
    Array, ArrayRef, BooleanArray, Float64Array, RecordBatch, StringArray, UInt32Array, UInt64Array,
};
use arrow_schema::{Field, Schema};
use mudcrack_engine::cracks::Crack;
use mudcrack_engine::outcome::{
    BreakMode, LinkKind, LinkSnapshot, LinkState, MicroCrack, ParticleState, SeriesRow, Snapshot,
};
use parquet::arrow::ArrowWriter;
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use parquet::basic::Compression;
use parquet::file::properties::WriterProperties;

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

/// Writes one table; the schema is taken from the columns (all non-null).
fn write_table(path: &Path, columns: Vec<(&str, ArrayRef)>) -> Result<(), ResultsError> {
    write_table_nullable(path, columns, &[])
}

/// Writes one table whose columns named in `nullable` may hold nulls.
fn write_table_nullable(
    path: &Path,
    columns: Vec<(&str, ArrayRef)>,
    nullable: &[&str],
) -> Result<(), ResultsError> {
    let fields: Vec<Field> = columns
        .iter()
        .map(|(name, a)| Field::new(*name, a.data_type().clone(), nullable.contains(name)))
        .collect();
    let schema = Arc::new(Schema::new(fields));
    let arrays = columns.into_iter().map(|(_, a)| a).collect();
    let batch =
        RecordBatch::try_new(schema.clone(), arrays).map_err(|e| ResultsError::format(path, e))?;
    let props = WriterProperties::builder()
        .set_compression(Compression::SNAPPY)
        .build();
    write_atomic(path, |file| {
        let mut w = ArrowWriter::try_new(file, schema, Some(props))
            .map_err(|e| ResultsError::format(path, e))?;
        w.write(&batch).map_err(|e| ResultsError::format(path, e))?;
        w.close().map_err(|e| ResultsError::format(path, e))?;
        Ok(())
    })
}

fn f64s<T>(rows: &[T], f: impl Fn(&T) -> f64) -> ArrayRef {
    Arc::new(Float64Array::from_iter_values(rows.iter().map(f)))
}

fn opt_f64s<T>(rows: &[T], f: impl Fn(&T) -> Option<f64>) -> ArrayRef {
    Arc::new(Float64Array::from(rows.iter().map(f).collect::<Vec<_>>()))
}

fn u32s<T>(rows: &[T], f: impl Fn(&T) -> u32) -> ArrayRef {
    Arc::new(UInt32Array::from_iter_values(rows.iter().map(f)))
}

fn u64s<T>(rows: &[T], f: impl Fn(&T) -> u64) -> ArrayRef {
    Arc::new(UInt64Array::from_iter_values(rows.iter().map(f)))
}

fn strs<T>(rows: &[T], f: impl Fn(&T) -> &'static str) -> ArrayRef {
    Arc::new(StringArray::from_iter_values(rows.iter().map(f)))
}

fn bools<T>(rows: &[T], f: impl Fn(&T) -> bool) -> ArrayRef {
    Arc::new(BooleanArray::from_iter(rows.iter().map(|r| Some(f(r)))))
}

/// Reads every record batch of a table and hands each, with typed column access, to `rows`.
fn read_table(
    path: &Path,
    mut rows: impl FnMut(&Columns) -> Result<(), ResultsError>,
) -> Result<(), ResultsError> {
    let file = File::open(path).map_err(|e| ResultsError::io(path, e))?;
    let reader = ParquetRecordBatchReaderBuilder::try_new(file)
        .and_then(|b| b.build())
        .map_err(|e| ResultsError::format(path, e))?;
    for batch in reader {
        let batch = batch.map_err(|e| ResultsError::format(path, e))?;
        rows(&Columns { batch, path })?;
    }
    Ok(())
}

/// One record batch, its columns looked up by name and type.
struct Columns<'a> {
    batch: RecordBatch,
    path: &'a Path,
}

impl Columns<'_> {
    fn len(&self) -> usize {
        self.batch.num_rows()
    }

    fn get<A: Array + 'static>(&self, name: &str) -> Result<&A, ResultsError> {
        let col = self
            .batch
            .column_by_name(name)
            .ok_or_else(|| ResultsError::format(self.path, format!("no column `{name}`")))?;
        col.as_any().downcast_ref::<A>().ok_or_else(|| {
            ResultsError::format(
                self.path,
                format!("column `{name}` has type {}", col.data_type()),
            )
        })
    }

    /// An enum column: `as_str` spells each of `all`.
    fn enums<T: Copy>(
        &self,
        name: &str,
        all: &[T],
        as_str: fn(T) -> &'static str,
    ) -> Result<Vec<T>, ResultsError> {
        let col: &StringArray = self.get(name)?;
        col.iter()
            .map(|s| {
                let s = s.unwrap_or("");
                all.iter()
                    .copied()
                    .find(|&v| as_str(v) == s)
                    .ok_or_else(|| {
                        ResultsError::format(
                            self.path,
                            format!("column `{name}`: unknown value `{s}`"),
                        )
                    })
            })
            .collect()
    }
}

const MODES: [BreakMode; 2] = [BreakMode::Tension, BreakMode::Shear];
const KINDS: [LinkKind; 3] = [LinkKind::SoilSoil, LinkKind::SoilBase, LinkKind::SoilWall];
const STATES: [LinkState; 3] = [LinkState::Bonded, LinkState::Broken, LinkState::Contact];

/// Writes `microcracks.parquet` (schema in the module docs).
pub fn write_microcracks(path: &Path, rows: &[MicroCrack]) -> Result<(), ResultsError> {
    write_table(
        path,
        vec![
            ("time_s", f64s(rows, |r| r.time_s)),
            ("w_pct", f64s(rows, |r| r.w_pct)),
            ("w_bond_pct", f64s(rows, |r| r.w_bond_pct)),
            ("x_m", f64s(rows, |r| r.x_m)),
            ("y_m", f64s(rows, |r| r.y_m)),
            ("bond_angle_rad", f64s(rows, |r| r.bond_angle_rad)),
            ("mode", strs(rows, |r| r.mode.as_str())),
            ("kind", strs(rows, |r| r.kind.as_str())),
            ("i", u32s(rows, |r| r.i)),
            ("j", u32s(rows, |r| r.j)),
        ],
    )
}

pub fn read_microcracks(path: &Path) -> Result<Vec<MicroCrack>, ResultsError> {
    let mut out = Vec::new();
    read_table(path, |c| {
        let time: &Float64Array = c.get("time_s")?;
        let w: &Float64Array = c.get("w_pct")?;
        let w_bond: &Float64Array = c.get("w_bond_pct")?;
        let x: &Float64Array = c.get("x_m")?;
        let y: &Float64Array = c.get("y_m")?;
        let angle: &Float64Array = c.get("bond_angle_rad")?;
        let mode = c.enums("mode", &MODES, BreakMode::as_str)?;
        let kind = c.enums("kind", &KINDS, LinkKind::as_str)?;
        let i: &UInt32Array = c.get("i")?;
        let j: &UInt32Array = c.get("j")?;
        out.extend((0..c.len()).map(|r| MicroCrack {
            time_s: time.value(r),
            w_pct: w.value(r),
            w_bond_pct: w_bond.value(r),
            x_m: x.value(r),
            y_m: y.value(r),
            bond_angle_rad: angle.value(r),
            mode: mode[r],
            kind: kind[r],
            i: i.value(r),
            j: j.value(r),
        }));
        Ok(())
    })?;
    Ok(out)
}

/// Writes `timeseries.parquet` (schema in the module docs).
pub fn write_timeseries(path: &Path, rows: &[SeriesRow]) -> Result<(), ResultsError> {
    write_table(
        path,
        vec![
            ("w_pct", f64s(rows, |r| r.w_pct)),
            ("time_s", f64s(rows, |r| r.time_s)),
            ("step", u64s(rows, |r| r.step)),
            ("bonds_broken", u64s(rows, |r| r.bonds_broken)),
            ("base_bonds_broken", u64s(rows, |r| r.base_bonds_broken)),
            ("kinetic_energy_j", f64s(rows, |r| r.kinetic_energy_j)),
            ("max_bond_tension_n", f64s(rows, |r| r.max_bond_tension_n)),
            ("mean_radius_m", f64s(rows, |r| r.mean_radius_m)),
            ("bottom_strain", f64s(rows, |r| r.bottom_strain)),
            ("top_strain", f64s(rows, |r| r.top_strain)),
            ("dt_s", f64s(rows, |r| r.dt_s)),
        ],
    )
}

pub fn read_timeseries(path: &Path) -> Result<Vec<SeriesRow>, ResultsError> {
    let mut out = Vec::new();
    read_table(path, |c| {
        let w: &Float64Array = c.get("w_pct")?;
        let time: &Float64Array = c.get("time_s")?;
        let step: &UInt64Array = c.get("step")?;
        let broken: &UInt64Array = c.get("bonds_broken")?;
        let base_broken: &UInt64Array = c.get("base_bonds_broken")?;
        let ke: &Float64Array = c.get("kinetic_energy_j")?;
        let tension: &Float64Array = c.get("max_bond_tension_n")?;
        let radius: &Float64Array = c.get("mean_radius_m")?;
        let bottom: &Float64Array = c.get("bottom_strain")?;
        let top: &Float64Array = c.get("top_strain")?;
        let dt: &Float64Array = c.get("dt_s")?;
        out.extend((0..c.len()).map(|r| SeriesRow {
            w_pct: w.value(r),
            time_s: time.value(r),
            step: step.value(r),
            bonds_broken: broken.value(r),
            base_bonds_broken: base_broken.value(r),
            kinetic_energy_j: ke.value(r),
            max_bond_tension_n: tension.value(r),
            mean_radius_m: radius.value(r),
            bottom_strain: bottom.value(r),
            top_strain: top.value(r),
            dt_s: dt.value(r),
        }));
        Ok(())
    })?;
    Ok(out)
}

/// Writes `snapshots.parquet` (particles) and `snapshot_links.parquet` (schemas in the
/// module docs).
pub fn write_snapshots(
    particles_path: &Path,
    links_path: &Path,
    snapshots: &[Snapshot],
) -> Result<(), ResultsError> {
    let parts: Vec<(&Snapshot, &ParticleState)> = snapshots
        .iter()
        .flat_map(|s| s.particles.iter().map(move |p| (s, p)))
        .collect();
    write_table(
        particles_path,
        vec![
            ("w_pct", f64s(&parts, |(s, _)| s.w_pct)),
            ("time_s", f64s(&parts, |(s, _)| s.time_s)),
            ("step", u64s(&parts, |(s, _)| s.step)),
            ("id", u32s(&parts, |(_, p)| p.id)),
            ("x_m", f64s(&parts, |(_, p)| p.x_m)),
            ("y_m", f64s(&parts, |(_, p)| p.y_m)),
            ("radius_m", f64s(&parts, |(_, p)| p.radius_m)),
            ("vx_m_s", f64s(&parts, |(_, p)| p.vx_m_s)),
            ("vy_m_s", f64s(&parts, |(_, p)| p.vy_m_s)),
            ("fixed", bools(&parts, |(_, p)| p.fixed)),
        ],
    )?;
    let links: Vec<(&Snapshot, &LinkSnapshot)> = snapshots
        .iter()
        .flat_map(|s| s.links.iter().map(move |l| (s, l)))
        .collect();
    write_table(
        links_path,
        vec![
            ("w_pct", f64s(&links, |(s, _)| s.w_pct)),
            ("time_s", f64s(&links, |(s, _)| s.time_s)),
            ("step", u64s(&links, |(s, _)| s.step)),
            ("i", u32s(&links, |(_, l)| l.i)),
            ("j", u32s(&links, |(_, l)| l.j)),
            ("kind", strs(&links, |(_, l)| l.kind.as_str())),
            ("state", strs(&links, |(_, l)| l.state.as_str())),
            ("normal_force_n", f64s(&links, |(_, l)| l.normal_force_n)),
            ("shear_force_n", f64s(&links, |(_, l)| l.shear_force_n)),
            ("gap_m", f64s(&links, |(_, l)| l.gap_m)),
        ],
    )
}

/// Reads both snapshot tables back into snapshots, in file order; rows of one snapshot
/// share its `step`.
pub fn read_snapshots(
    particles_path: &Path,
    links_path: &Path,
) -> Result<Vec<Snapshot>, ResultsError> {
    let mut out: Vec<Snapshot> = Vec::new();
    read_table(particles_path, |c| {
        let w: &Float64Array = c.get("w_pct")?;
        let time: &Float64Array = c.get("time_s")?;
        let step: &UInt64Array = c.get("step")?;
        let id: &UInt32Array = c.get("id")?;
        let x: &Float64Array = c.get("x_m")?;
        let y: &Float64Array = c.get("y_m")?;
        let radius: &Float64Array = c.get("radius_m")?;
        let vx: &Float64Array = c.get("vx_m_s")?;
        let vy: &Float64Array = c.get("vy_m_s")?;
        let fixed: &BooleanArray = c.get("fixed")?;
        for r in 0..c.len() {
            if out.last().is_none_or(|s| s.step != step.value(r)) {
                out.push(Snapshot {
                    w_pct: w.value(r),
                    time_s: time.value(r),
                    step: step.value(r),
                    particles: Vec::new(),
                    links: Vec::new(),
                });
            }
            let snap = out.last_mut().expect("pushed above");
            snap.particles.push(ParticleState {
                id: id.value(r),
                x_m: x.value(r),
                y_m: y.value(r),
                radius_m: radius.value(r),
                vx_m_s: vx.value(r),
                vy_m_s: vy.value(r),
                fixed: fixed.value(r),
            });
        }
        Ok(())
    })?;
    read_table(links_path, |c| {
        let step: &UInt64Array = c.get("step")?;
        let i: &UInt32Array = c.get("i")?;
        let j: &UInt32Array = c.get("j")?;
        let kind = c.enums("kind", &KINDS, LinkKind::as_str)?;
        let state = c.enums("state", &STATES, LinkState::as_str)?;
        let fnorm: &Float64Array = c.get("normal_force_n")?;
        let fs: &Float64Array = c.get("shear_force_n")?;
        let gap: &Float64Array = c.get("gap_m")?;
        for r in 0..c.len() {
            let snap = out
                .iter_mut()
                .find(|s| s.step == step.value(r))
                .ok_or_else(|| {
                    ResultsError::format(
                        links_path,
                        format!("step {} has no snapshot of particles", step.value(r)),
                    )
                })?;
            snap.links.push(LinkSnapshot {
                i: i.value(r),
                j: j.value(r),
                kind: kind[r],
                state: state[r],
                normal_force_n: fnorm.value(r),
                shear_force_n: fs.value(r),
                gap_m: gap.value(r),
            });
        }
        Ok(())
    })?;
    Ok(out)
}

/// Writes `cracks.parquet` (schema in the module docs).
pub fn write_cracks(path: &Path, rows: &[Crack]) -> Result<(), ResultsError> {
    write_table_nullable(
        path,
        vec![
            ("id", u32s(rows, |r| r.id)),
            ("initiation_time_s", f64s(rows, |r| r.initiation_time_s)),
            ("initiation_w_pct", f64s(rows, |r| r.initiation_w_pct)),
            ("initiation_x_m", f64s(rows, |r| r.initiation_x_m)),
            ("initiation_y_m", f64s(rows, |r| r.initiation_y_m)),
            ("bottom_initiated", bools(rows, |r| r.bottom_initiated)),
            ("angle_deg", f64s(rows, |r| r.angle_deg)),
            ("ends_angle_deg", f64s(rows, |r| r.ends_angle_deg)),
            ("height_fraction", f64s(rows, |r| r.height_fraction)),
            ("length_mm", f64s(rows, |r| r.length_mm)),
            ("mean_width_mm", opt_f64s(rows, |r| r.mean_width_mm)),
            ("max_width_mm", opt_f64s(rows, |r| r.max_width_mm)),
            ("microcracks", u32s(rows, |r| r.microcracks)),
            ("tension_breaks", u32s(rows, |r| r.tension_breaks)),
            ("shear_breaks", u32s(rows, |r| r.shear_breaks)),
            ("bottom_x_m", f64s(rows, |r| r.bottom_x_m)),
            ("bottom_y_m", f64s(rows, |r| r.bottom_y_m)),
            ("top_x_m", f64s(rows, |r| r.top_x_m)),
            ("top_y_m", f64s(rows, |r| r.top_y_m)),
        ],
        &["mean_width_mm", "max_width_mm"],
    )
}

pub fn read_cracks(path: &Path) -> Result<Vec<Crack>, ResultsError> {
    let mut out = Vec::new();
    read_table(path, |c| {
        let id: &UInt32Array = c.get("id")?;
        let t0: &Float64Array = c.get("initiation_time_s")?;
        let w0: &Float64Array = c.get("initiation_w_pct")?;
        let x0: &Float64Array = c.get("initiation_x_m")?;
        let y0: &Float64Array = c.get("initiation_y_m")?;
        let bottom: &BooleanArray = c.get("bottom_initiated")?;
        let angle: &Float64Array = c.get("angle_deg")?;
        // Files written before engine 0.3.0 lack it: their cracks read the axis's angle
        // until `mudcrack reanalyse` rewrites them.
        let ends_angle: Option<&Float64Array> = c.get("ends_angle_deg").ok();
        let height: &Float64Array = c.get("height_fraction")?;
        let length: &Float64Array = c.get("length_mm")?;
        let mean_w: &Float64Array = c.get("mean_width_mm")?;
        let max_w: &Float64Array = c.get("max_width_mm")?;
        let n: &UInt32Array = c.get("microcracks")?;
        let nt: &UInt32Array = c.get("tension_breaks")?;
        let ns: &UInt32Array = c.get("shear_breaks")?;
        let bx: &Float64Array = c.get("bottom_x_m")?;
        let by: &Float64Array = c.get("bottom_y_m")?;
        let tx: &Float64Array = c.get("top_x_m")?;
        let ty: &Float64Array = c.get("top_y_m")?;
        let opt = |a: &Float64Array, r: usize| (!a.is_null(r)).then(|| a.value(r));
        out.extend((0..c.len()).map(|r| Crack {
            id: id.value(r),
            initiation_time_s: t0.value(r),
            initiation_w_pct: w0.value(r),
            initiation_x_m: x0.value(r),
            initiation_y_m: y0.value(r),
            bottom_initiated: bottom.value(r),
            angle_deg: angle.value(r),
            ends_angle_deg: ends_angle.map_or(angle.value(r), |a| a.value(r)),
            height_fraction: height.value(r),
            length_mm: length.value(r),
            mean_width_mm: opt(mean_w, r),
            max_width_mm: opt(max_w, r),
            microcracks: n.value(r),
            tension_breaks: nt.value(r),
            shear_breaks: ns.value(r),
            bottom_x_m: bx.value(r),
            bottom_y_m: by.value(r),
            top_x_m: tx.value(r),
            top_y_m: ty.value(r),
        }));
        Ok(())
    })?;
    Ok(out)
}

/// Writes `stress_strain.parquet` from (nominal strain, stress kPa) pairs.
pub fn write_stress_strain(path: &Path, curve: &[(f64, f64)]) -> Result<(), ResultsError> {
    write_table(
        path,
        vec![
            ("strain", f64s(curve, |c| c.0)),
            ("stress_kpa", f64s(curve, |c| c.1)),
        ],
    )
}

pub fn read_stress_strain(path: &Path) -> Result<Vec<(f64, f64)>, ResultsError> {
    let mut out = Vec::new();
    read_table(path, |c| {
        let strain: &Float64Array = c.get("strain")?;
        let stress: &Float64Array = c.get("stress_kpa")?;
        out.extend((0..c.len()).map(|r| (strain.value(r), stress.value(r))));
        Ok(())
    })?;
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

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

    #[test]
    fn cracks_round_trip() {
        let d = dir("cracks");
        let crack = |id: u32, width: Option<f64>| Crack {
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
        };
        let rows = vec![crack(1, Some(0.12)), crack(2, None)];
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
    fn reader_names_a_missing_column() {
        let d = dir("bad");
        let p = d.join("curve.parquet");
        write_stress_strain(&p, &[(0.0, 0.0)]).unwrap();
        let err = read_microcracks(&p).unwrap_err().to_string();
        assert!(err.contains("no column `time_s`"), "{err}");
        std::fs::remove_dir_all(d).unwrap();
    }
}
