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
use std::sync::Arc;

use arrow_array::{
    ArrayRef, BooleanArray, Float64Array, Int64Array, RecordBatch, StringArray, UInt64Array,
};
use arrow_schema::{Field, Schema};
use mudcrack_engine::scene::flatten_json;
use parquet::arrow::ArrowWriter;
use serde_json::Value;

use crate::queue::CaseRow;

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
        ("status".into(), strs(rows, |r| Some(r.status.to_string()))),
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::queue::CaseStatus;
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
            params: json!({}),
            seed: 7,
            scene_hash: format!("h{id}"),
            engine_version: "e".into(),
            status: if metrics.is_some() {
                CaseStatus::Done
            } else {
                CaseStatus::Queued
            },
            attempts: 1,
            max_attempts: 3,
            interruptions: 0,
            progress: 1.0,
            last_error: None,
            reused_from: None,
            result_dir: None,
            metrics,
            cost: None,
            created_at: 0.0,
            started_at: None,
            finished_at: None,
        }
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
        let batch = ParquetRecordBatchReaderBuilder::try_new(axum::body::Bytes::from(bytes))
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
