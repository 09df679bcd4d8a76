//! The sensitivity of a stored `morris` or `sobol` sweep (which factor drives a metric): its
//! design rebuilt from the spec, its done cases' metrics as the outputs,
//! `mudcrack_design::indices` on every scalar metric.
//! Computed on the cases done so far, with their count, so a running study can be read.

use std::collections::{BTreeMap, BTreeSet};
use std::sync::Arc;

use arrow_array::{ArrayRef, BooleanArray, Float64Array, Int64Array, StringArray};
use serde::Serialize;
use serde_json::Value;

use crate::queue::{CaseRow, CaseStatus};
use crate::sweep::{Mode, SweepSpec};
use mudcrack_design::indices::{self, Estimate, MorrisResult, SobolResult};

/// Why a sweep's sensitivity cannot be read.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SensitivityError {
    #[error("the sweep's mode is {0}; sensitivity needs a morris or sobol sweep")]
    NotASensitivityStudy(String),
    #[error("no done case has the metric {metric}; known: {known}")]
    UnknownMetric { metric: String, known: String },
    /// The design rebuilt from the spec is not the one the cases ran (a release changed
    /// how designs are drawn): reading them as that design would mislabel every effect.
    #[error("case {case} ran other parameters than the design's point {point} says")]
    DesignChanged { case: i64, point: i64 },
}

/// The answer of `GET /api/sweeps/{id}/sensitivity`.
#[derive(Debug, Clone, Serialize)]
pub struct Sensitivity {
    pub sweep: i64,
    pub mode: Mode,
    /// The factors, in the design's order (by name).
    pub factors: Vec<String>,
    pub cases: usize,
    pub cases_done: usize,
    pub replicates: u32,
    pub design: Value,
    pub metrics: Vec<MetricSensitivity>,
}

#[derive(Debug, Clone, Serialize)]
pub struct MetricSensitivity {
    pub metric: String,
    /// Done cases with a value of this metric (a width is undefined without a crack).
    pub cases_with_value: usize,
    #[serde(flatten)]
    pub result: MetricResult,
}

#[derive(Debug, Clone, Serialize)]
#[serde(untagged)]
pub enum MetricResult {
    Morris(MorrisResult),
    Sobol(SobolResult),
}

/// The sensitivity of every scalar metric of `cases`, or of `metric` alone.
pub fn analyse(
    sweep: i64,
    spec: &SweepSpec,
    cases: &[CaseRow],
    metric: Option<&str>,
) -> Result<Sensitivity, SensitivityError> {
    let (morris, sobol) = (spec.morris_design(), spec.sobol_design());
    if morris.is_none() && sobol.is_none() {
        let mode = serde_json::to_value(spec.mode).unwrap_or(Value::Null);
        return Err(SensitivityError::NotASensitivityStudy(
            mode.as_str().unwrap_or("?").to_string(),
        ));
    }
    let points = spec.points();
    for c in cases {
        let expected = usize::try_from(c.point).ok().and_then(|p| points.get(p));
        if !expected.is_some_and(|e| same_point(e, &c.params)) {
            return Err(SensitivityError::DesignChanged {
                case: c.id,
                point: c.point,
            });
        }
    }
    let done: Vec<&CaseRow> = cases
        .iter()
        .filter(|c| c.status == CaseStatus::Done)
        .collect();
    let scalars: Vec<BTreeMap<String, f64>> = done.iter().map(|c| scalar_metrics(c)).collect();
    let known: BTreeSet<&String> = scalars.iter().flat_map(|m| m.keys()).collect();
    let names: Vec<String> = match metric {
        Some(m) if known.contains(&m.to_string()) || done.is_empty() => vec![m.to_string()],
        Some(m) => {
            return Err(SensitivityError::UnknownMetric {
                metric: m.to_string(),
                known: known
                    .iter()
                    .map(|s| s.as_str())
                    .collect::<Vec<_>>()
                    .join(", "),
            });
        }
        None => known.iter().map(|s| s.to_string()).collect(),
    };
    let replicates = spec.replicates as usize;
    // The factors in the design's order: every index entry names its own.
    let factors = spec.varied();
    let mut metrics = Vec::with_capacity(names.len());
    for name in names {
        let mut outputs = vec![vec![None; replicates]; points.len()];
        let mut with_value = 0;
        for (c, m) in done.iter().zip(&scalars) {
            if let (Some(v), Ok(p), Ok(r)) = (
                m.get(&name),
                usize::try_from(c.point),
                usize::try_from(c.replicate),
            ) && r < replicates
            {
                outputs[p][r] = Some(*v);
                with_value += 1;
            }
        }
        let result = match (&morris, &sobol) {
            (Some(d), _) => MetricResult::Morris(indices::morris(d, &outputs, &factors)),
            (_, Some(d)) => MetricResult::Sobol(indices::sobol(d, &outputs, &factors)),
            _ => unreachable!("checked above"),
        };
        metrics.push(MetricSensitivity {
            metric: name,
            cases_with_value: with_value,
            result,
        });
    }
    let design = match (&morris, &sobol) {
        (Some(d), _) => serde_json::json!({
            "trajectories": d.trajectories.len(),
            "levels": spec.levels.unwrap_or(crate::sweep::DEFAULT_MORRIS_LEVELS),
            "delta": d.delta,
            "design_seed": spec.design_seed,
        }),
        (_, Some(d)) => serde_json::json!({
            "n": d.n,
            "second_order": d.second_order,
            "design_seed": spec.design_seed,
        }),
        _ => Value::Null,
    };
    Ok(Sensitivity {
        sweep,
        mode: spec.mode,
        factors,
        cases: cases.len(),
        cases_done: done.len(),
        replicates: spec.replicates,
        design,
        metrics,
    })
}

/// Whether a case's stored parameters are the design point's. Numbers agree to 1e-9
/// relative: a log range's values come from `ln` and `exp`, which another platform's maths
/// library may round differently, and an older release put Morris's grid values a few ulps
/// off depending on the direction a trajectory reached them.
fn same_point(expected: &BTreeMap<String, Value>, stored: &Value) -> bool {
    let Some(stored) = stored.as_object() else {
        return false;
    };
    expected.len() == stored.len()
        && expected
            .iter()
            .all(|(k, e)| match (e.as_f64(), stored.get(k)) {
                (Some(a), Some(v)) => v
                    .as_f64()
                    .is_some_and(|b| (a - b).abs() <= 1e-9 * a.abs().max(b.abs()).max(1e-300)),
                (None, Some(v)) => e == v,
                (_, None) => false,
            })
}

/// A case's finite numeric metrics as `metrics.<name>` (flags and undefined ones left out).
fn scalar_metrics(c: &CaseRow) -> BTreeMap<String, f64> {
    let Some(Value::Object(m)) = &c.metrics else {
        return BTreeMap::new();
    };
    m.iter()
        .filter(|(_, v)| v.is_number())
        .filter_map(|(k, v)| {
            Some((
                format!("metrics.{k}"),
                v.as_f64().filter(|x| x.is_finite())?,
            ))
        })
        .collect()
}

/// One row of the long table: an index of a factor (or a pair) for a metric.
struct Row {
    metric: String,
    index: &'static str,
    factor: String,
    factor2: Option<String>,
    estimate: Estimate,
    units: i64,
    noise_floor: Option<f64>,
    above_noise: Option<bool>,
}

/// The sensitivity as a long Parquet table, one row per metric, index and factor:
/// `metric`, `index` (mu, mu_star, sigma; or s1, st, s2), `factor`, `factor2` (the pair's
/// second factor of an s2, else null), `value`, `ci_low`, `ci_high` (null without an
/// interval), `units` (effects or sample rows used), `noise_floor` (on mu_star and st rows),
/// `above_noise`, and `cases_done`.
pub fn to_parquet(s: &Sensitivity) -> Result<Vec<u8>, String> {
    let mut rows = Vec::new();
    for m in &s.metrics {
        match &m.result {
            MetricResult::Morris(r) => {
                for (f, ix) in s.factors.iter().zip(&r.factors) {
                    for (index, e, floor) in [
                        ("mu", ix.mu, None),
                        ("mu_star", ix.mu_star, r.noise_floor),
                        ("sigma", ix.sigma, None),
                    ] {
                        rows.push(Row {
                            metric: m.metric.clone(),
                            index,
                            factor: f.clone(),
                            factor2: None,
                            estimate: e,
                            units: ix.effects as i64,
                            noise_floor: floor,
                            above_noise: floor.and(ix.above_noise),
                        });
                    }
                }
            }
            MetricResult::Sobol(r) => {
                for (f, ix) in s.factors.iter().zip(&r.factors) {
                    for (index, e, floor) in [("s1", ix.s1, None), ("st", ix.st, r.noise_floor)] {
                        rows.push(Row {
                            metric: m.metric.clone(),
                            index,
                            factor: f.clone(),
                            factor2: None,
                            estimate: e,
                            units: ix.rows as i64,
                            noise_floor: floor,
                            above_noise: floor.and(ix.above_noise),
                        });
                    }
                }
                for (i, k, e) in &r.second_order {
                    rows.push(Row {
                        metric: m.metric.clone(),
                        index: "s2",
                        factor: s.factors[*i].clone(),
                        factor2: Some(s.factors[*k].clone()),
                        estimate: *e,
                        units: r.factors[*i].rows as i64,
                        noise_floor: None,
                        above_noise: None,
                    });
                }
            }
        }
    }
    let finite = |x: f64| x.is_finite().then_some(x);
    let floats = |f: &dyn Fn(&Row) -> Option<f64>| -> ArrayRef {
        Arc::new(Float64Array::from(rows.iter().map(f).collect::<Vec<_>>()))
    };
    let cols: Vec<(&str, ArrayRef)> = vec![
        (
            "metric",
            Arc::new(StringArray::from_iter_values(
                rows.iter().map(|r| &r.metric),
            )),
        ),
        (
            "index",
            Arc::new(StringArray::from_iter_values(rows.iter().map(|r| r.index))),
        ),
        (
            "factor",
            Arc::new(StringArray::from_iter_values(
                rows.iter().map(|r| &r.factor),
            )),
        ),
        (
            "factor2",
            Arc::new(StringArray::from(
                rows.iter().map(|r| r.factor2.clone()).collect::<Vec<_>>(),
            )),
        ),
        ("value", floats(&|r| finite(r.estimate.value))),
        (
            "ci_low",
            floats(&|r| r.estimate.ci.and_then(|c| finite(c[0]))),
        ),
        (
            "ci_high",
            floats(&|r| r.estimate.ci.and_then(|c| finite(c[1]))),
        ),
        (
            "units",
            Arc::new(Int64Array::from_iter_values(rows.iter().map(|r| r.units))),
        ),
        ("noise_floor", floats(&|r| r.noise_floor)),
        (
            "above_noise",
            Arc::new(BooleanArray::from(
                rows.iter().map(|r| r.above_noise).collect::<Vec<_>>(),
            )),
        ),
        (
            "cases_done",
            Arc::new(Int64Array::from_iter_values(
                rows.iter().map(|_| s.cases_done as i64),
            )),
        ),
    ];
    mudcrack_store::cases_table::columns_to_parquet(
        cols.into_iter().map(|(n, a)| (n.to_string(), a)).collect(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    /// The rows the queue would hold for `spec`, done, with `metric(params)` as
    /// `metrics.y` (plus the replicate, to give the seeds a scatter).
    fn done_rows(spec: &SweepSpec, y: impl Fn(&Value) -> f64) -> Vec<CaseRow> {
        spec.expand(10_000)
            .unwrap()
            .into_iter()
            .map(|c| {
                let params = serde_json::to_value(&c.params).unwrap();
                CaseRow {
                    id: c.index as i64 + 1,
                    sweep_id: 1,
                    index: c.index as i64,
                    point: c.point as i64,
                    replicate: c.replicate as i64,
                    seed: c.scene.seed as i64,
                    scene_hash: c.hash,
                    engine_version: String::new(),
                    status: CaseStatus::Done,
                    attempts: 1,
                    max_attempts: 3,
                    interruptions: 0,
                    progress: 1.0,
                    last_error: None,
                    reused_from: None,
                    result_dir: None,
                    metrics: Some(json!({
                        "y": y(&params) + 0.01 * c.replicate as f64,
                        "flag": true,
                    })),
                    cost: None,
                    params,
                    created_at: 0.0,
                    started_at: None,
                    finished_at: None,
                }
            })
            .collect()
    }

    fn spec(v: Value) -> SweepSpec {
        SweepSpec::from_value(v).unwrap()
    }

    #[test]
    fn a_sobol_sweep_is_read_back_through_its_stored_design() {
        // y = 4 d + alpha-free: d carries all the variance, alpha none.
        let s = spec(json!({
            "name": "s", "mode": "sobol", "n": 64, "replicates": 2,
            "base": {"sample.length_mm": 6, "sample.height_mm": 3},
            "vary": {"base.bond_factor": {"from": 0.5, "to": 2.0},
                     "drying.alpha": {"from": 0.07, "to": 0.1}},
        }));
        let rows = done_rows(&s, |p| 4.0 * p["base.bond_factor"].as_f64().unwrap());
        let r = analyse(1, &s, &rows, Some("metrics.y")).unwrap();
        assert_eq!((r.cases, r.cases_done), (64 * 4 * 2, 64 * 4 * 2));
        assert_eq!(r.factors, vec!["base.bond_factor", "drying.alpha"]);
        let MetricResult::Sobol(ix) = &r.metrics[0].result else {
            panic!("a sobol result")
        };
        let (d, alpha) = (&ix.factors[0], &ix.factors[1]);
        assert!(
            (d.s1.value - 1.0).abs() < 0.05 && (d.st.value - 1.0).abs() < 0.05,
            "{d:?}"
        );
        assert!(alpha.st.value.abs() < 1e-12, "{alpha:?}");
        // The replicates differ by a constant: no noise in any difference, a floor of 0,
        // and d above it.
        assert_eq!(ix.noise_floor, Some(0.0));
        assert_eq!(d.above_noise, Some(true));
        // Flags are not scalar metrics; every number is.
        let all = analyse(1, &s, &rows, None).unwrap();
        let names: Vec<&str> = all.metrics.iter().map(|m| m.metric.as_str()).collect();
        assert_eq!(names, vec!["metrics.y"]);
        assert!(!to_parquet(&all).unwrap().is_empty());
    }

    #[test]
    fn cases_of_another_design_and_other_sweeps_are_refused() {
        let s = spec(json!({
            "name": "m", "mode": "morris", "trajectories": 2,
            "base": {"sample.length_mm": 6, "sample.height_mm": 3},
            "vary": {"base.bond_factor": {"from": 0.5, "to": 2.0}},
        }));
        let mut rows = done_rows(&s, |_| 1.0);
        assert!(analyse(1, &s, &rows, None).is_ok());
        assert!(matches!(
            analyse(1, &s, &rows, Some("metrics.nope")),
            Err(SensitivityError::UnknownMetric { .. })
        ));
        // A few ulps off is the same point; a different value is another design.
        let d = rows[1].params["base.bond_factor"].as_f64().unwrap();
        rows[1].params["base.bond_factor"] = json!(d * (1.0 + 1e-15));
        assert!(analyse(1, &s, &rows, None).is_ok());
        rows[1].params["base.bond_factor"] = json!(d * 1.001);
        assert_eq!(
            analyse(1, &s, &rows, None).unwrap_err(),
            SensitivityError::DesignChanged { case: 2, point: 1 }
        );
        let grid = spec(json!({"name": "g", "vary": {"base.bond_factor": [1.0, 2.0]}}));
        assert!(matches!(
            analyse(1, &grid, &[], None),
            Err(SensitivityError::NotASensitivityStudy(m)) if m == "grid"
        ));
    }
}
