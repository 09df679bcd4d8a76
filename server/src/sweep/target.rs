//! Target sweeps: the spec's rules (`check_target`), the status read from a sweep's cases
//! (`status`, `GET /api/sweeps/{id}/target`), and the driver that adds the next point as the
//! earlier ones finish (`drive`). The search itself, which decides the next point and the
//! root, is `mudcrack_design::root_search`.

use std::collections::BTreeMap;
use std::time::Duration;

use serde::{Deserialize, Serialize};
use serde_json::Value;
use utoipa::ToSchema;

use super::{FieldError, Mode, Range, SweepSpec, Values, numeric_parameter};
use crate::events::Events;
use crate::queue::{self, CaseRow, CaseStatus, Db};
use mudcrack_design::root_search::{Observed, Sample, Settings, State, assess};

/// What a target sweep aims at.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct Goal {
    /// A scalar case metric by its column name in the tables (`metrics.first_main_crack_w_pct`).
    #[schema(schema_with = metric_schema)]
    pub metric: String,
    /// The value the metric's seed mean should reach.
    pub value: f64,
}

/// The metric's schema: one of the scalar case metrics, by column name.
fn metric_schema() -> utoipa::openapi::schema::Object {
    let names: Vec<String> = mudcrack_store::case::metric_names()
        .iter()
        .map(|n| format!("metrics.{n}"))
        .collect();
    utoipa::openapi::schema::ObjectBuilder::new()
        .schema_type(utoipa::openapi::schema::Type::String)
        .enum_values(Some(names))
        .description(Some(
            "A scalar case metric by its column name in the tables \
             (`metrics.first_main_crack_w_pct`).",
        ))
        .build()
}

/// The default budget of points.
const DEFAULT_BUDGET: u32 = 8;

impl SweepSpec {
    /// The rules of target mode, and that its fields appear in no other.
    pub(super) fn check_target(&self) -> Result<(), FieldError> {
        if self.mode != Mode::Target {
            let given = [
                ("target", self.target.is_some()),
                ("budget", self.budget.is_some()),
                ("tolerance", self.tolerance.is_some()),
            ];
            return match given.iter().find(|(_, g)| *g) {
                Some((field, _)) => Err(FieldError::new(*field, "is only used in target mode")),
                None => Ok(()),
            };
        }
        let Some(goal) = &self.target else {
            return Err(FieldError::new(
                "target",
                "target mode needs {\"metric\": \"metrics.<name>\", \"value\": <number>}",
            ));
        };
        let known = mudcrack_store::case::metric_names();
        match goal.metric.strip_prefix("metrics.") {
            Some(name) if known.contains(name) => {}
            _ => {
                let bare = goal.metric.trim_start_matches("metrics.");
                let hint = if known.contains(bare) {
                    format!("say metrics.{bare}")
                } else {
                    let list: Vec<String> = known.iter().map(|k| format!("metrics.{k}")).collect();
                    format!("the scalar metrics are {}", list.join(", "))
                };
                return Err(FieldError::new(
                    "target.metric",
                    format!("{:?} is not a scalar case metric; {hint}", goal.metric),
                ));
            }
        }
        if !goal.value.is_finite() {
            return Err(FieldError::new("target.value", "must be a finite number"));
        }
        if self.budget.is_some_and(|b| b < 3) {
            return Err(FieldError::new(
                "budget",
                "at least 3 points: the range's two ends and one between",
            ));
        }
        match self.tolerance {
            Some(t) if t > 0.0 && t.is_finite() => {}
            Some(_) => {
                return Err(FieldError::new(
                    "tolerance",
                    "must be above 0 (the widest interval of the root, in the factor's units)",
                ));
            }
            None => {
                return Err(FieldError::new(
                    "tolerance",
                    "target mode needs a tolerance above 0, in the factor's units",
                ));
            }
        }
        if self.replicates < 2 {
            return Err(FieldError::new(
                "replicates",
                "a target search needs at least 2 replicates a point for its interval",
            ));
        }
        if self.vary.len() != 1 {
            return Err(FieldError::new(
                "vary",
                format!(
                    "target mode varies exactly one factor, not {}",
                    self.vary.len()
                ),
            ));
        }
        let (name, values) = self.vary.iter().next().expect("one factor");
        let field = format!("vary.{name}");
        if name == "seed" {
            return Err(FieldError::new(
                field,
                "the seed is not a factor; its noise is measured with replicates",
            ));
        }
        let Values::Range(r) = values else {
            return Err(FieldError::new(
                field,
                "a target search varies a range {\"from\", \"to\"}, not a list",
            ));
        };
        if r.steps.is_some() {
            return Err(FieldError::new(
                format!("{field}.steps"),
                "is not used by a target search",
            ));
        }
        if r.from == r.to {
            return Err(FieldError::new(
                format!("{field}.to"),
                "a target search needs from != to",
            ));
        }
        if !numeric_parameter(name) {
            return Err(FieldError::new(
                field,
                "is not a real-valued parameter of the scene (an integer cannot be searched)",
            ));
        }
        Ok(())
    }

    /// The budget of points (default 8).
    pub fn budget(&self) -> u32 {
        self.budget.unwrap_or(DEFAULT_BUDGET)
    }

    /// The factor of a target sweep and its range.
    fn target_factor(&self) -> Option<(&String, Range)> {
        match self.vary.iter().next()? {
            (name, Values::Range(r)) if self.mode == Mode::Target => Some((name, *r)),
            _ => None,
        }
    }

    /// The parameters of the point at u of the factor's range.
    pub(crate) fn target_point(&self, u: f64) -> BTreeMap<String, Value> {
        let (name, r) = self.target_factor().expect("a checked target spec");
        // The ends as given: exp(ln 75) is 74.99999999999997.
        let x = match u {
            0.0 => r.from,
            1.0 => r.to,
            _ => r.at(u),
        };
        BTreeMap::from([(name.clone(), Value::from(x))])
    }
}

impl Range {
    /// The position in [0, 1] of value x (the inverse of [`Range::at`]).
    fn u_of(&self, x: f64) -> f64 {
        if self.log {
            (x / self.from).ln() / (self.to / self.from).ln()
        } else {
            (x - self.from) / (self.to - self.from)
        }
    }
}

/// The search's estimate in the factor's units.
#[derive(Debug, Clone, PartialEq, Serialize, ToSchema)]
#[schema(as = TargetEstimate)]
pub struct Estimate {
    pub value: f64,
    /// The 95 % interval (low, high).
    pub ci: [f64; 2],
}

/// One point of the search as the API shows it.
#[derive(Debug, Clone, PartialEq, Serialize, ToSchema)]
#[schema(as = TargetSearchPoint)]
pub struct TargetPoint {
    /// The sweep's point index.
    pub point: i64,
    /// The factor's value.
    pub value: f64,
    /// The seed mean of the metric and its 95 % interval; null unless every replicate is
    /// done with a value.
    pub mean: Option<f64>,
    pub ci: Option<[f64; 2]>,
    /// Replicates done with a value, done with the metric undefined, and failed.
    pub defined: usize,
    pub undefined: usize,
    pub failed: usize,
    /// The point's cases, by replicate.
    pub cases: Vec<i64>,
}

/// `GET /api/sweeps/{id}/target`: the search so far.
#[derive(Debug, Clone, PartialEq, Serialize, ToSchema)]
pub struct TargetStatus {
    pub sweep_id: i64,
    pub factor: String,
    /// The factor's range is searched in its logarithm.
    pub log: bool,
    pub metric: String,
    pub target: f64,
    pub budget: u32,
    pub tolerance: f64,
    /// `running` while cases are queued or running, or a next point is due.
    pub state: State,
    /// The root and its 95 % interval, in the factor's units; null until the means of two
    /// neighbouring points straddle the target.
    pub estimate: Option<Estimate>,
    /// The points in the order the search added them.
    pub points: Vec<TargetPoint>,
    /// What the search did and why (points left out, the end values of a target not
    /// bracketed, ...).
    pub notes: Vec<String>,
    /// Cases of the sweep not finished yet.
    pub open_cases: usize,
}

/// The search's reading of a target sweep's cases, and the u of the point to add next (when
/// every case has finished and the search goes on). None for a sweep in another mode.
/// `cancelled`: the sweep was cancelled, whether or not a case of it was open then.
pub fn status(
    sweep_id: i64,
    spec: &SweepSpec,
    cases: &[CaseRow],
    cancelled: bool,
) -> Option<(TargetStatus, Option<f64>)> {
    let (factor, range) = spec.target_factor()?;
    let goal = spec.target.as_ref()?;
    let metric = goal.metric.trim_start_matches("metrics.");
    // A sweep stored before a metric was renamed aims at it under its new name (the cases'
    // metrics are read under today's names).
    let metric = mudcrack_store::case::RENAMED_METRICS
        .iter()
        .find(|(old, _)| *old == metric)
        .map_or(metric, |(_, new)| *new);
    let mut by_point: BTreeMap<i64, Vec<&CaseRow>> = BTreeMap::new();
    for c in cases {
        by_point.entry(c.point).or_default().push(c);
    }
    let open_cases = cases.iter().filter(|c| c.status.is_open()).count();
    let cancelled = cancelled || cases.iter().any(|c| c.status == CaseStatus::Cancelled);
    let mut observed = Vec::with_capacity(by_point.len());
    let mut shown = Vec::with_capacity(by_point.len());
    for (&point, rows) in &mut by_point {
        rows.sort_by_key(|c| c.replicate);
        let x = rows[0]
            .params
            .get(factor)
            .and_then(Value::as_f64)
            .unwrap_or(f64::NAN);
        let samples = rows
            .iter()
            .map(|c| match c.status {
                CaseStatus::Done => match c.metrics.as_ref().and_then(|m| m.get(metric)) {
                    Some(v) if v.is_number() => Sample::Value(v.as_f64().unwrap_or(f64::NAN)),
                    _ => Sample::Undefined,
                },
                _ => Sample::Failed,
            })
            .collect();
        // Snap the ends, which the inverse may miss by a rounding.
        let u = range.u_of(x);
        let u = if u.abs() < 1e-9 {
            0.0
        } else if (u - 1.0).abs() < 1e-9 {
            1.0
        } else {
            u
        };
        observed.push(Observed { u, samples });
        shown.push((point, x, rows.iter().map(|c| c.id).collect::<Vec<_>>()));
    }
    let x_of_u = |u: f64| range.at(u);
    let settings = Settings {
        target: goal.value,
        budget: spec.budget() as usize,
        tolerance: spec.tolerance.unwrap_or(0.0),
        x_of_u: &x_of_u,
    };
    // A point still running is not a point the search can read yet.
    let finished: Vec<usize> = (0..observed.len())
        .filter(|&i| {
            let (point, _, _) = &shown[i];
            by_point[point].iter().all(|c| !c.status.is_open())
        })
        .collect();
    let a = assess(
        &finished
            .iter()
            .map(|&i| observed[i].clone())
            .collect::<Vec<_>>(),
        &settings,
    );
    let mut points: Vec<TargetPoint> = shown
        .iter()
        .map(|(point, x, ids)| TargetPoint {
            point: *point,
            value: *x,
            mean: None,
            ci: None,
            defined: 0,
            undefined: 0,
            failed: 0,
            cases: ids.clone(),
        })
        .collect();
    for (&i, st) in finished.iter().zip(&a.points) {
        let p = &mut points[i];
        p.mean = st.mean;
        p.ci = st.ci;
        (p.defined, p.undefined, p.failed) = (st.defined, st.undefined, st.failed);
    }
    let (state, next) = if cancelled {
        (State::Cancelled, None)
    } else if open_cases > 0 {
        (State::Running, None)
    } else {
        (a.state, a.next_u)
    };
    let estimate = a.estimate_u.map(|(r, [l, h])| {
        let (xl, xh) = (range.at(l), range.at(h));
        Estimate {
            value: range.at(r),
            ci: [xl.min(xh), xl.max(xh)],
        }
    });
    let st = TargetStatus {
        sweep_id,
        factor: factor.clone(),
        log: range.log,
        metric: goal.metric.clone(),
        target: goal.value,
        budget: spec.budget(),
        tolerance: settings.tolerance,
        state,
        estimate,
        points,
        notes: a.notes,
        open_cases,
    };
    Some((st, next))
}

/// What [`status`] reads of sweep `id` (None: no such sweep).
#[derive(Debug)]
pub struct Loaded {
    pub spec: SweepSpec,
    pub cases: Vec<CaseRow>,
    /// The sweep was cancelled (perhaps between two points, with no case open).
    pub cancelled: bool,
}

pub async fn load(db: &Db, id: i64) -> Result<Option<Loaded>, AdvanceError> {
    let Some(spec) = queue::sweep_spec(db, id).await? else {
        return Ok(None);
    };
    Ok(Some(Loaded {
        spec: serde_json::from_str(&spec)?,
        cases: queue::sweep_cases(db, id, None).await?,
        cancelled: queue::sweep_cancelled(db, id).await?,
    }))
}

/// Adds the next point of target sweep `id` when its cases have all finished and the
/// search goes on. True when it added one.
pub async fn advance(db: &Db, id: i64) -> Result<bool, AdvanceError> {
    let Some(Loaded {
        spec,
        cases,
        cancelled,
    }) = load(db, id).await?
    else {
        return Ok(false);
    };
    // A cancel after this read is caught by `append_cases`, in the statement that appends.
    let Some((_, Some(u))) = status(id, &spec, &cases, cancelled) else {
        return Ok(false);
    };
    let point = cases.iter().map(|c| c.point).max().map_or(0, |p| p + 1) as usize;
    let first_index = cases.iter().map(|c| c.index).max().map_or(0, |i| i + 1) as usize;
    let params = spec.target_point(u);
    let new = spec.point_cases(&spec.base_doc()?, point, &params, first_index)?;
    let rows: Vec<_> = new.iter().map(super::Case::stored).collect();
    let stored = spec.stored();
    Ok(queue::append_cases(db, id, cases.len() as i64, &stored, &rows, queue::now()).await?)
}

#[derive(Debug, thiserror::Error)]
pub enum AdvanceError {
    #[error(transparent)]
    Db(#[from] sqlx::Error),
    #[error("stored spec: {0}")]
    Spec(#[from] serde_json::Error),
    #[error("next point: {0:?}")]
    Point(FieldError),
}

impl From<FieldError> for AdvanceError {
    fn from(e: FieldError) -> Self {
        AdvanceError::Point(e)
    }
}

/// Drives every target sweep of the service until `closed` turns true: every `poll`, each
/// target sweep whose cases have all finished gets its next point. State lives only in the
/// stored cases, so a restarted service picks a search up where it stood, and a point is
/// added once however often this runs ([`queue::append_cases`]).
pub async fn drive(
    db: Db,
    events: Events,
    poll: Duration,
    mut closed: tokio::sync::watch::Receiver<bool>,
) {
    // The last error of each sweep, so that one that persists is logged once, not at every
    // poll.
    let mut failing: BTreeMap<i64, String> = BTreeMap::new();
    loop {
        tokio::select! {
            _ = tokio::time::sleep(poll) => {}
            _ = closed.changed() => return,
        }
        if *closed.borrow() {
            return;
        }
        let ids = match queue::target_sweeps(&db).await {
            Ok(ids) => ids,
            Err(e) => {
                tracing::warn!(error = %e, "target sweeps: cannot list");
                continue;
            }
        };
        for id in ids {
            match advance(&db, id).await {
                Ok(added) => {
                    failing.remove(&id);
                    if added {
                        tracing::info!(sweep = id, "target search: next point added");
                        events.sweep(id);
                    }
                }
                Err(e) => {
                    let e = e.to_string();
                    if failing.get(&id) != Some(&e) {
                        tracing::warn!(sweep = id, error = %e, "target search cannot go on");
                        failing.insert(id, e);
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec() -> SweepSpec {
        SweepSpec::parse(
            br#"{"name": "t", "mode": "target", "replicates": 3, "tolerance": 5,
                 "base": {"sample.length_mm": 6, "sample.height_mm": 3},
                 "vary": {"laws.tn.scale": {"from": 75, "to": 750, "log": true}},
                 "target": {"metric": "metrics.first_main_crack_w_pct", "value": 24.5}}"#,
        )
        .unwrap()
    }

    #[test]
    fn a_target_sweep_starts_with_both_ends_on_paired_seeds() {
        let s = spec();
        assert_eq!(s.budget(), 8);
        let cases = s.expand(100).unwrap();
        assert_eq!(cases.len(), 6);
        let x = |c: &super::super::Case| c.params["laws.tn.scale"].as_f64().unwrap();
        assert_eq!((x(&cases[0]), x(&cases[3])), (75.0, 750.0));
        // Replicate k of every point on the same seed: the pairing of the search.
        let seeds: Vec<u64> = cases.iter().map(|c| c.scene.seed).collect();
        assert_eq!(seeds[..3], seeds[3..]);
        // The budget bounds the sweep: 8 points x 3 replicates past a limit of 20.
        assert_eq!(s.expand(20).unwrap_err().field, "vary");
    }

    #[tokio::test]
    async fn a_search_cancelled_between_points_adds_no_point() {
        let dir =
            std::env::temp_dir().join(format!("mudcrack-target-cancel-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let db = queue::open(&dir).await.unwrap();
        let s = spec();
        let cases: Vec<_> = s
            .expand(100)
            .unwrap()
            .iter()
            .map(super::super::Case::stored)
            .collect();
        let id = queue::create_sweep(&db, &s.stored(), &cases, 0.0)
            .await
            .unwrap();
        // Both ends done, on either side of the target: the search would go on.
        let by = queue::Claimant {
            run: "r1",
            owner: "w",
        };
        while let Some(c) = queue::claim(&db, by, 60.0, 1.0).await.unwrap() {
            let (row, _) = queue::get_case(&db, c.id).await.unwrap().unwrap();
            let w = if row.params["laws.tn.scale"].as_f64().unwrap() < 100.0 {
                24.0
            } else {
                25.0
            };
            let metrics = format!(r#"{{"first_main_crack_w_pct": {w}}}"#);
            let done = queue::Completion {
                result_dir: "cases/x",
                metrics: &metrics,
                cost: "{}",
                reused_from: None,
            };
            assert!(queue::complete(&db, c.id, "w", &done, 2.0).await.unwrap());
        }
        let t = load(&db, id).await.unwrap().unwrap();
        assert!(!t.cancelled);
        let (_, next) = status(id, &t.spec, &t.cases, false).unwrap();
        assert!(next.is_some(), "the search goes on before the cancel");
        // The cancel finds no case open, but the search ends there.
        assert!(queue::cancel_sweep(&db, id, 3.0).await.unwrap().is_empty());
        let t = load(&db, id).await.unwrap().unwrap();
        let (st, next) = status(id, &t.spec, &t.cases, t.cancelled).unwrap();
        assert_eq!((st.state, next), (State::Cancelled, None));
        assert!(!advance(&db, id).await.unwrap());
        assert_eq!(
            queue::get_sweep(&db, id).await.unwrap().unwrap().case_count,
            6
        );
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_non_finite_target_value_is_refused() {
        // JSON cannot carry one, but a spec built in code can.
        let mut s = spec();
        s.target.as_mut().unwrap().value = f64::INFINITY;
        assert_eq!(s.check_target().unwrap_err().field, "target.value");
    }
}
