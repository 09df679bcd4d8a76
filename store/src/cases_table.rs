//! A sweep's cases table as Parquet: one row per case.
//!
//! Columns, in order:
//! - `case_id`, `sweep_id`, `index`, `point`, `replicate` (Int64), `seed` (UInt64),
//!   `scene_hash`, `engine_version`, `status` (Utf8), `attempts`, `interruptions` (Int64:
//!   attempts charged, and attempts cut short by the death of the process, not charged),
//!   `reused_from` (Int64, null unless the result was reused from an identical case),
//!   `last_error` (Utf8, nullable);
//! - every scene parameter by its dotted name (`base.particle_radius_mm`, `drying.w_final_pct`,
//!   ...; the seed is the `seed` column above): Int64 when every value is an integer,
//!   Float64 when every value is a number, Boolean when every value is a boolean, else Utf8
//!   (strings as they are, other values as JSON); null where a case leaves an optional
//!   parameter unset;
//! - `metrics.<name>` for every case metric and `cost.<name>` for every cost field, typed
//!   the same way (counts Int64, the rest Float64, flags Boolean; a nested object's fields
//!   by dotted name); null until the case is done or where a metric is undefined (no main
//!   crack: no width). The metrics are those of `case::metrics_of`: for a desiccation
//!   case every scalar of the engine's `CaseMetrics` (`metrics.main_cracks`,
//!   `metrics.bottom_initiated_cracks`, `metrics.mean_width_mm`, `metrics.edge_curling_mm`,
//!   ...).

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;
use std::sync::Arc;

use arrow_array::{
    Array, ArrayRef, BooleanArray, Float64Array, Int64Array, RecordBatch, StringArray, UInt64Array,
};
use arrow_schema::{Field, Schema};
use mudcrack_engine::scene::flatten_json;
use parquet::arrow::ArrowWriter;
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use serde_json::Value;

use crate::results::ResultsError;

/// One case of a sweep as its row of the table shows it (the service's queue holds more).
#[derive(Debug, Clone, PartialEq)]
pub struct CaseRow {
    pub id: i64,
    pub sweep_id: i64,
    pub index: i64,
    pub point: i64,
    pub replicate: i64,
    pub seed: i64,
    pub scene_hash: String,
    pub engine_version: String,
    /// The case's status by its name (`queued`, `running`, `done`, `failed`, `cancelled`).
    pub status: String,
    pub attempts: i64,
    pub interruptions: i64,
    pub reused_from: Option<i64>,
    pub last_error: Option<String>,
    /// Case metrics and cost (JSON objects), until the case is done `None`.
    pub metrics: Option<Value>,
    pub cost: Option<Value>,
}

/// Builds the Parquet file of `rows`; `scenes` holds each case's scene JSON by case id.
pub fn to_parquet(rows: &[CaseRow], scenes: &[(i64, String)]) -> Result<Vec<u8>, String> {
    let scene_of: BTreeMap<i64, &str> = scenes.iter().map(|(i, s)| (*i, s.as_str())).collect();
    let mut params: Vec<BTreeMap<String, Value>> = Vec::with_capacity(rows.len());
    let mut seeds = Vec::with_capacity(rows.len());
    for r in rows {
        let scene: Value = scene_of
            .get(&r.id)
            .and_then(|s| serde_json::from_str(s).ok())
            .unwrap_or(Value::Null);
        let mut flat: BTreeMap<String, Value> = flatten_json(&scene).into_iter().collect();
        seeds.push(
            flat.remove("seed")
                .and_then(|v| v.as_u64())
                .unwrap_or(r.seed as u64),
        );
        params.push(flat);
    }
    let mut cols: Vec<(String, ArrayRef)> = vec![
        ("case_id".into(), ints(rows, |r| Some(r.id))),
        ("sweep_id".into(), ints(rows, |r| Some(r.sweep_id))),
        ("index".into(), ints(rows, |r| Some(r.index))),
        ("point".into(), ints(rows, |r| Some(r.point))),
        ("replicate".into(), ints(rows, |r| Some(r.replicate))),
        ("seed".into(), Arc::new(UInt64Array::from(seeds))),
        (
            "scene_hash".into(),
            strs(rows, |r| Some(r.scene_hash.clone())),
        ),
        (
            "engine_version".into(),
            strs(rows, |r| Some(r.engine_version.clone())),
        ),
        ("status".into(), strs(rows, |r| Some(r.status.clone()))),
        ("attempts".into(), ints(rows, |r| Some(r.attempts))),
        (
            "interruptions".into(),
            ints(rows, |r| Some(r.interruptions)),
        ),
        ("reused_from".into(), ints(rows, |r| r.reused_from)),
        ("last_error".into(), strs(rows, |r| r.last_error.clone())),
    ];
    let names: BTreeSet<&String> = params.iter().flat_map(|p| p.keys()).collect();
    for name in names {
        let values: Vec<Option<&Value>> = params.iter().map(|p| p.get(name)).collect();
        cols.push((name.clone(), json_column(&values)));
    }
    for (prefix, get) in [
        (
            "metrics",
            (|r: &CaseRow| r.metrics.as_ref()) as fn(&CaseRow) -> Option<&Value>,
        ),
        ("cost", |r: &CaseRow| r.cost.as_ref()),
    ] {
        // Nested objects become dotted columns too: every number its own column.
        let flat: Vec<BTreeMap<String, Value>> = rows
            .iter()
            .map(|r| match get(r) {
                Some(v @ Value::Object(_)) => flatten_json(v).into_iter().collect(),
                _ => BTreeMap::new(),
            })
            .collect();
        let keys: BTreeSet<&String> = flat.iter().flat_map(|o| o.keys()).collect();
        for k in keys {
            let values: Vec<Option<&Value>> = flat.iter().map(|m| m.get(k.as_str())).collect();
            cols.push((format!("{prefix}.{k}"), json_column(&values)));
        }
    }
    columns_to_parquet(cols)
}

/// One Parquet file of named, nullable columns of equal length, in this order.
pub fn columns_to_parquet(cols: Vec<(String, ArrayRef)>) -> Result<Vec<u8>, String> {
    let fields: Vec<Field> = cols
        .iter()
        .map(|(n, a)| Field::new(n, a.data_type().clone(), true))
        .collect();
    let schema = Arc::new(Schema::new(fields));
    let batch = RecordBatch::try_new(schema.clone(), cols.into_iter().map(|(_, a)| a).collect())
        .map_err(|e| e.to_string())?;
    let mut buf = Vec::new();
    let mut w = ArrowWriter::try_new(&mut buf, schema, None).map_err(|e| e.to_string())?;
    w.write(&batch).map_err(|e| e.to_string())?;
    w.close().map_err(|e| e.to_string())?;
    Ok(buf)
}

fn ints(rows: &[CaseRow], f: impl Fn(&CaseRow) -> Option<i64>) -> ArrayRef {
    Arc::new(Int64Array::from(rows.iter().map(f).collect::<Vec<_>>()))
}

fn strs(rows: &[CaseRow], f: impl Fn(&CaseRow) -> Option<String>) -> ArrayRef {
    Arc::new(StringArray::from(rows.iter().map(f).collect::<Vec<_>>()))
}

/// A column of JSON values: Int64 if all are integers (of i64 range), Float64 if all are
/// numbers (or none is present), Boolean if all are booleans, else
/// Utf8; missing and null values are null.
fn json_column(values: &[Option<&Value>]) -> ArrayRef {
    let present = || values.iter().flatten().filter(|v| !v.is_null());
    // A column with no value yet (a width of cases without a main crack, all metrics of
    // queued cases) is Float64, the type of every optional metric.
    if present().next().is_some() && present().all(|v| v.is_i64()) {
        Arc::new(Int64Array::from(
            values
                .iter()
                .map(|v| v.and_then(Value::as_i64))
                .collect::<Vec<_>>(),
        ))
    } else if present().all(|v| v.is_number()) {
        Arc::new(Float64Array::from(
            values
                .iter()
                .map(|v| v.and_then(Value::as_f64))
                .collect::<Vec<_>>(),
        ))
    } else if present().all(|v| v.is_boolean()) {
        Arc::new(BooleanArray::from(
            values
                .iter()
                .map(|v| v.and_then(Value::as_bool))
                .collect::<Vec<_>>(),
        ))
    } else {
        Arc::new(StringArray::from(
            values
                .iter()
                .map(|v| match v {
                    None | Some(Value::Null) => None,
                    Some(Value::String(s)) => Some(s.clone()),
                    Some(other) => Some(other.to_string()),
                })
                .collect::<Vec<_>>(),
        ))
    }
}

/// One cell of a cases table, read back.
#[derive(Debug, Clone, PartialEq)]
pub enum Cell {
    Null,
    Num(f64),
    Bool(bool),
    Str(String),
}

/// A cases table (any Parquet file of flat columns) read back: its columns, and its rows by
/// column name.
#[derive(Debug, Clone, Default)]
pub struct Table {
    pub columns: BTreeSet<String>,
    pub rows: Vec<BTreeMap<String, Cell>>,
}

/// Reads a cases table (as `to_parquet` writes it, or any file of flat columns).
pub fn read(path: &Path) -> Result<Table, ResultsError> {
    let io = |e: std::io::Error| ResultsError::Io {
        path: path.to_path_buf(),
        source: e,
    };
    let format = |e: parquet::errors::ParquetError| ResultsError::Format {
        path: path.to_path_buf(),
        reason: e.to_string(),
    };
    let builder = ParquetRecordBatchReaderBuilder::try_new(std::fs::File::open(path).map_err(io)?)
        .map_err(format)?;
    // From the schema, so that a table without rows has its columns too. A metric column
    // of an earlier version reads under today's name (dropped if today's is there too).
    let stored: BTreeSet<String> = builder
        .schema()
        .fields()
        .iter()
        .map(|f| f.name().clone())
        .collect();
    let name_of = |stored_name: &str| -> Option<String> {
        let today = today_name(stored_name);
        (today == stored_name || !stored.contains(&today)).then_some(today)
    };
    let columns = stored.iter().filter_map(|c| name_of(c)).collect();
    let mut rows = Vec::new();
    for batch in builder.build().map_err(format)? {
        let b = batch.map_err(|e| ResultsError::Format {
            path: path.to_path_buf(),
            reason: e.to_string(),
        })?;
        let schema = b.schema();
        let mut out = vec![BTreeMap::new(); b.num_rows()];
        for (i, field) in schema.fields().iter().enumerate() {
            let Some(name) = name_of(field.name()) else {
                continue;
            };
            let col = b.column(i);
            for (r, row) in out.iter_mut().enumerate() {
                row.insert(name.clone(), cell(col.as_ref(), r));
            }
        }
        rows.extend(out);
    }
    Ok(Table { columns, rows })
}

/// A column's name today: `metrics.<old>` of a renamed metric becomes `metrics.<new>`.
fn today_name(column: &str) -> String {
    column
        .strip_prefix("metrics.")
        .and_then(|m| {
            crate::case::RENAMED_METRICS
                .iter()
                .find(|(old, _)| *old == m)
        })
        .map_or_else(|| column.to_string(), |(_, new)| format!("metrics.{new}"))
}

fn cell(a: &dyn Array, r: usize) -> Cell {
    if a.is_null(r) {
        return Cell::Null;
    }
    let any = a.as_any();
    if let Some(x) = any.downcast_ref::<Float64Array>() {
        Cell::Num(x.value(r))
    } else if let Some(x) = any.downcast_ref::<Int64Array>() {
        Cell::Num(x.value(r) as f64)
    } else if let Some(x) = any.downcast_ref::<UInt64Array>() {
        Cell::Num(x.value(r) as f64)
    } else if let Some(x) = any.downcast_ref::<BooleanArray>() {
        Cell::Bool(x.value(r))
    } else if let Some(x) = any.downcast_ref::<StringArray>() {
        Cell::Str(x.value(r).to_string())
    } else {
        Cell::Null
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use arrow_array::Array;
    use arrow_schema::DataType;
    use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
    use serde_json::json;

    fn row(id: i64, metrics: Option<Value>) -> CaseRow {
        CaseRow {
            id,
            sweep_id: 1,
            index: id - 1,
            point: id - 1,
            replicate: 0,
            seed: 7,
            scene_hash: format!("h{id}"),
            engine_version: "e".into(),
            status: if metrics.is_some() { "done" } else { "queued" }.into(),
            attempts: 1,
            interruptions: 0,
            last_error: None,
            reused_from: None,
            metrics,
            cost: None,
        }
    }

    #[test]
    fn a_table_of_an_earlier_version_reads_under_todays_metric_names() {
        let rows = [
            row(1, Some(json!({"microcracks": 9, "tension_microcracks": 8}))),
            // Both names stored: today's column is kept, the old one dropped.
            row(
                2,
                Some(json!({"microcracks_total_shear": 3, "microcracks_shear": 1})),
            ),
        ];
        let path =
            std::env::temp_dir().join(format!("mudcrack-old-names-{}.parquet", std::process::id()));
        std::fs::write(&path, to_parquet(&rows, &[]).unwrap()).unwrap();
        let table = read(&path).unwrap();
        let _ = std::fs::remove_file(&path);
        for gone in [
            "metrics.microcracks",
            "metrics.tension_microcracks",
            "metrics.microcracks_shear",
        ] {
            assert!(!table.columns.contains(gone), "{gone}");
        }
        assert_eq!(
            table.rows[0]["metrics.microcracks_soil_soil"],
            Cell::Num(9.0)
        );
        assert_eq!(
            table.rows[0]["metrics.microcracks_soil_soil_tension"],
            Cell::Num(8.0)
        );
        assert_eq!(
            table.rows[1]["metrics.microcracks_total_shear"],
            Cell::Num(3.0)
        );
    }

    #[test]
    fn metrics_are_typed_columns_of_their_own() {
        let rows = [
            row(
                1,
                Some(
                    json!({"main_cracks": 2, "mean_width_mm": 0.12, "never": null,
                            "nested": {"a": 1.5}}),
                ),
            ),
            row(
                2,
                Some(json!({"main_cracks": 0, "mean_width_mm": null, "never": null})),
            ),
            row(3, None),
        ];
        let bytes = to_parquet(&rows, &[]).unwrap();
        let batch = ParquetRecordBatchReaderBuilder::try_new(bytes::Bytes::from(bytes))
            .unwrap()
            .build()
            .unwrap()
            .next()
            .unwrap()
            .unwrap();
        let ty = |name: &str| batch.column_by_name(name).unwrap().data_type().clone();
        assert_eq!(ty("metrics.main_cracks"), DataType::Int64);
        assert_eq!(ty("metrics.mean_width_mm"), DataType::Float64);
        assert_eq!(ty("metrics.never"), DataType::Float64);
        assert_eq!(ty("metrics.nested.a"), DataType::Float64);
        assert!(batch.column_by_name("metrics.nested").is_none());
        let main = batch.column_by_name("metrics.main_cracks").unwrap();
        let main = main.as_any().downcast_ref::<Int64Array>().unwrap();
        assert_eq!(
            (main.value(0), main.value(1), main.is_null(2)),
            (2, 0, true)
        );
    }
}
