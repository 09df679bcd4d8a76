//! `/api/sweeps`: submit a sweep, list sweeps, a sweep's status and cases, its cases table
//! as Parquet, its sensitivity indices (`morris`, `sobol`; [`super::sensitivity`]), cancel it,
//! retry its failed cases.

use axum::Json;
use axum::body::Bytes;
use axum::extract::rejection::BytesRejection;
use axum::extract::{Path, Query, State};
use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};
use serde::{Deserialize, Serialize};
use utoipa::openapi::path::{Parameter, ParameterIn};
use utoipa::{IntoParams, ToSchema};
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use super::openapi::{BadRequest, Invalid, NotFound, TooLarge, Unauthorized};
use super::params::SweepId;
use super::{ApiError, AppState, parse_id};
use mudcrack_store::cases_table;

use crate::queue::{self, CaseRow, CaseStatus, StatusCounts, SweepRow};
use crate::sweep::SweepSpec;

pub fn router() -> OpenApiRouter<AppState> {
    OpenApiRouter::new()
        .routes(routes!(create, list))
        .routes(routes!(show))
        .routes(routes!(cases))
        .routes(routes!(parquet))
        .routes(routes!(super::sensitivity::json))
        .routes(routes!(super::sensitivity::parquet))
        .routes(routes!(super::target::json))
        .routes(routes!(cancel))
        .routes(routes!(retry_failed))
}

// A sweep with its counts by status, progress and ETA.
#[derive(Debug, Serialize, ToSchema)]
pub struct SweepStatus {
    #[serde(flatten)]
    sweep: SweepRow,
    counts: StatusCounts,
    #[schema(minimum = 0, maximum = 1)]
    progress: f64,
    #[schema(required = true)]
    eta_seconds: Option<f64>,
    /// No case is queued or running (and a target sweep's search has ended).
    finished: bool,
}

// The answer to a new sweep: its status, and what it will cost.
#[derive(Debug, Serialize, ToSchema)]
pub struct SweepCreated {
    #[serde(flatten)]
    status: SweepStatus,
    estimate: SweepEstimate,
    /// What the sweep may not mean to do, e.g. cases of the paper's full-size sample (what a
    /// sweep without `base` runs): each takes minutes to hours. Empty when none.
    warnings: Vec<String>,
}

/// What the sweep's cases will cost, estimated from their scenes without running: particles
/// from the sample's area, steps from the drying (or loading) time over the time step of the
/// smallest particle, at a measured rate per worker (docs/PERFORMANCE.md). Deposition, result
/// files and cases reused from earlier sweeps are not counted.
#[derive(Debug, Serialize, ToSchema)]
pub struct SweepEstimate {
    /// Sum over the cases of free particles times steps.
    #[schema(value_type = f64)]
    particle_steps: u64,
    /// Compute time of the cases one after another on one engine thread, s.
    seconds: f64,
    /// Time with this service's workers running cases side by side (at least the longest
    /// case), s; null under Slurm.
    #[schema(required = true)]
    wall_seconds: Option<f64>,
    /// How the numbers were made.
    note: String,
}

#[utoipa::path(
    post,
    path = "/api/sweeps",
    operation_id = "createSweep",
    summary = "Submit a sweep: every case is validated, then all are stored in one transaction.",
    security((), ("bearer" = [])),
    request_body = super::schemas::SweepBody,
    responses(
        (status = 201, description = "The sweep, with its case count and status, what it will \
            cost and warnings about what may not be meant (full-size cases).",
            body = SweepCreated),
        (status = 400, response = BadRequest),
        (status = 401, response = Unauthorized),
        (status = 413, response = TooLarge),
        (status = 422, response = Invalid),
    ),
)]
async fn create(
    State(s): State<AppState>,
    body: Result<Bytes, BytesRejection>,
) -> Result<Response, ApiError> {
    let body = body?;
    let max = s.max_cases;
    // Parsing and validating up to `max_cases` scenes is CPU work: off the runtime.
    let workers = (s.executor == crate::queue::ExecutorKind::Pool).then_some(s.workers);
    let (spec, cases, cost) = tokio::task::spawn_blocking(move || {
        let spec = SweepSpec::parse(&body)?;
        let cases = spec.expand(max)?;
        let cost = sweep_estimate(&spec, &cases, workers);
        Ok::<_, crate::sweep::FieldError>((spec, cases, cost))
    })
    .await
    .map_err(ApiError::internal)??;
    let id = crate::sweep::create(&s.db, &spec, &cases, queue::now()).await?;
    tracing::info!(sweep = id, cases = cases.len(), name = %spec.name, "sweep created");
    s.events.sweep(id);
    let body = SweepCreated {
        status: status_of(&s, id).await?,
        estimate: cost.estimate,
        warnings: cost.warnings,
    };
    Ok((StatusCode::CREATED, Json(body)).into_response())
}

/// What `POST /api/sweeps` says a sweep will cost, beside the sweep.
struct SweepCost {
    estimate: SweepEstimate,
    warnings: Vec<String>,
}

/// The sum of the cases' estimates (`crate::estimate`), and warnings for what the user
/// may not have meant: full-size cases. `workers`: the pool's, `None` under Slurm (where
/// the cluster decides how many run at once).
fn sweep_estimate(
    spec: &SweepSpec,
    cases: &[crate::sweep::Case],
    workers: Option<usize>,
) -> SweepCost {
    let each: Vec<crate::estimate::CaseEstimate> = cases
        .iter()
        .map(|c| crate::estimate::case(&c.scene))
        .collect();
    let particle_steps: f64 = each.iter().map(|e| e.particle_steps).sum();
    let seconds: f64 = each.iter().map(|e| e.seconds).sum();
    let longest = each.iter().map(|e| e.seconds).fold(0.0, f64::max);
    // Cases run one per worker: the sweep takes at least its longest case.
    let wall = workers.map(|n| (seconds / n.max(1) as f64).max(longest));
    let full_size = cases
        .iter()
        .filter(|c| crate::estimate::is_full_size(&c.scene))
        .count();
    let mut warnings = Vec::new();
    if full_size > 0 {
        let per_case = each
            .iter()
            .zip(cases)
            .filter(|(_, c)| crate::estimate::is_full_size(&c.scene))
            .map(|(e, _)| e.seconds)
            .fold(0.0, f64::max);
        let why = if spec.base.is_empty() {
            "no `base` was given, so "
        } else {
            ""
        };
        warnings.push(format!(
            "{why}{full_size} of {} cases run the paper's full-size sample (90 x 30 mm, about \
             8,000 particles): about {} each on one thread; set e.g. \
             \"sample.length_mm\": 15, \"sample.height_mm\": 5 in `base` for a quick study",
            cases.len(),
            duration(per_case)
        ));
    }
    let estimate = SweepEstimate {
        // A whole number: a count, not a measurement.
        particle_steps: particle_steps.round() as u64,
        seconds: seconds.round(),
        wall_seconds: wall.map(f64::round),
        note: format!(
            "approximate: particles from the sample's area, steps from the drying time over \
             the time step of the smallest particle (fitted to the baseline's measured count), \
             at {:.0} M particle-steps/s per worker (docs/PERFORMANCE.md); `seconds` on one \
             worker, `wall_seconds` over this service's workers (null under Slurm); the \
             deposition (once per seed and sample), result files and cases reused from \
             earlier sweeps are not counted",
            crate::estimate::PARTICLE_STEPS_PER_SECOND / 1e6
        ),
    };
    SweepCost { estimate, warnings }
}

/// Seconds for a person: `45 s`, `12 min`, `3.5 h`.
fn duration(secs: f64) -> String {
    if secs < 90.0 {
        format!("{secs:.0} s")
    } else if secs < 5400.0 {
        format!("{:.0} min", secs / 60.0)
    } else {
        format!("{:.1} h", secs / 3600.0)
    }
}

#[utoipa::path(
    get,
    path = "/api/sweeps",
    operation_id = "listSweeps",
    summary = "All sweeps, oldest first.",
    responses((status = 200, description = "The sweeps.", body = Vec<SweepRow>)),
)]
async fn list(State(s): State<AppState>) -> Result<Json<Vec<SweepRow>>, ApiError> {
    Ok(Json(queue::list_sweeps(&s.db).await?))
}

async fn load(s: &AppState, raw: &str) -> Result<SweepRow, ApiError> {
    let id = parse_id(raw, "id")?;
    queue::get_sweep(&s.db, id)
        .await?
        .ok_or_else(|| ApiError::not_found("id", format!("no sweep {id}")))
}

/// The sweep with its counts by status, progress (0-1) and an ETA in seconds.
async fn status_of(s: &AppState, id: i64) -> Result<SweepStatus, ApiError> {
    let sweep = queue::get_sweep(&s.db, id)
        .await?
        .ok_or_else(|| ApiError::not_found("id", format!("no sweep {id}")))?;
    let (counts, running_progress, mean_secs) =
        queue::sweep_counts(&s.db, id, queue::now()).await?;
    let progress = queue::sweep_progress(&counts, running_progress, sweep.case_count);
    let remaining = counts.queued as f64 + counts.running as f64 - running_progress;
    // Cases at once: as many as run now, else the most the executor runs (the pool's size
    // split runs one full-size case on two cores where it would run two small ones).
    let at_once = match counts.running {
        0 => s.workers,
        n => n as usize,
    };
    let eta = match (remaining > 0.0, mean_secs) {
        (false, _) => Some(0.0),
        (true, Some(m)) => Some(m * remaining / at_once.max(1) as f64),
        (true, None) => None,
    };
    let mut finished = counts.queued + counts.running == 0;
    // A target search between two points has no case open, yet is not finished.
    if finished && sweep.mode == "target" {
        finished = target_search_ended(s, id).await?;
    }
    Ok(SweepStatus {
        sweep,
        counts,
        progress,
        eta_seconds: eta,
        finished,
    })
}

/// Whether target sweep `id`'s search has reached a final state.
async fn target_search_ended(s: &AppState, id: i64) -> Result<bool, ApiError> {
    let Some(t) = crate::sweep::target::load(&s.db, id)
        .await
        .map_err(ApiError::internal)?
    else {
        return Ok(true);
    };
    Ok(
        crate::sweep::target::status(id, &t.spec, &t.cases, t.cancelled)
            .is_none_or(|(t, _)| t.state.is_final()),
    )
}

#[utoipa::path(
    get,
    path = "/api/sweeps/{id}",
    operation_id = "getSweep",
    summary = "A sweep with its counts by status, progress and ETA.",
    params(SweepId),
    responses(
        (status = 200, description = "The sweep's status.", body = SweepStatus),
        (status = 404, response = NotFound),
    ),
)]
async fn show(
    State(s): State<AppState>,
    Path(raw): Path<String>,
) -> Result<Json<SweepStatus>, ApiError> {
    let sweep = load(&s, &raw).await?;
    Ok(Json(status_of(&s, sweep.id).await?))
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct CasesQuery {
    status: Option<String>,
}

impl IntoParams for CasesQuery {
    fn into_params(_: impl Fn() -> Option<ParameterIn>) -> Vec<Parameter> {
        vec![super::params::query_parameter(
            "status",
            "Only cases of this status.",
            super::schemas::refer("Status"),
        )]
    }
}

/// The `status` filter of a sweep's cases: one of the five, or a 422 naming it.
fn status_filter(raw: Option<&str>) -> Result<Option<CaseStatus>, ApiError> {
    raw.map(|st| {
        st.parse::<CaseStatus>().map_err(|why| {
            ApiError::new(StatusCode::UNPROCESSABLE_ENTITY, "bad query", "status", why)
        })
    })
    .transpose()
}

#[utoipa::path(
    get,
    path = "/api/sweeps/{id}/cases",
    operation_id = "listSweepCases",
    summary = "The cases of a sweep in expansion order: parameters, status, metrics, cost.",
    params(SweepId, CasesQuery),
    responses(
        (status = 200, description = "The case rows.", body = Vec<queue::CaseRow>),
        (status = 400, response = BadRequest),
        (status = 404, response = NotFound),
        (status = 422, response = Invalid),
    ),
)]
async fn cases(
    State(s): State<AppState>,
    Path(raw): Path<String>,
    q: Result<Query<CasesQuery>, axum::extract::rejection::QueryRejection>,
) -> Result<Json<Vec<queue::CaseRow>>, ApiError> {
    let Query(q) =
        q.map_err(|e| ApiError::new(StatusCode::BAD_REQUEST, "bad query", "query", e.body_text()))?;
    let sweep = load(&s, &raw).await?;
    let status = status_filter(q.status.as_deref())?;
    Ok(Json(queue::sweep_cases(&s.db, sweep.id, status).await?))
}

#[utoipa::path(
    get,
    path = "/api/sweeps/{id}/results.parquet",
    operation_id = "getSweepParquet",
    summary = "The sweep's cases table as Parquet: one row per case, every parameter a column by \
        its dotted name, metrics and cost.",
    params(SweepId),
    responses(
        (status = 200, description = "The Parquet file.", content(
            (inline(super::schemas::ParquetFile) = "application/vnd.apache.parquet"),
        )),
        (status = 404, response = NotFound),
    ),
)]
async fn parquet(State(s): State<AppState>, Path(raw): Path<String>) -> Result<Response, ApiError> {
    let sweep = load(&s, &raw).await?;
    let rows = queue::sweep_cases(&s.db, sweep.id, None).await?;
    let scenes = queue::sweep_scenes(&s.db, sweep.id).await?;
    let rows: Vec<_> = rows.iter().map(CaseRow::table_row).collect();
    let bytes = tokio::task::spawn_blocking(move || cases_table::to_parquet(&rows, &scenes))
        .await
        .map_err(ApiError::internal)?
        .map_err(ApiError::internal)?;
    Ok(super::parquet_download(bytes, "results.parquet"))
}

#[derive(Serialize, ToSchema)]
struct Cancelled {
    id: i64,
    #[schema(value_type = i64)]
    cancelled: usize,
}

#[utoipa::path(
    post,
    path = "/api/sweeps/{id}/cancel",
    operation_id = "cancelSweep",
    summary = "Cancel the queued and running cases of a sweep; a target sweep adds no point after it.",
    security((), ("bearer" = [])),
    params(SweepId),
    responses(
        (status = 200, description = "How many cases were cancelled.", body = inline(Cancelled)),
        (status = 401, response = Unauthorized),
        (status = 404, response = NotFound),
    ),
)]
async fn cancel(
    State(s): State<AppState>,
    Path(raw): Path<String>,
) -> Result<Json<Cancelled>, ApiError> {
    let sweep = load(&s, &raw).await?;
    let ids = queue::cancel_sweep(&s.db, sweep.id, queue::now()).await?;
    s.running.cancel(&ids);
    s.events.sweep(sweep.id);
    Ok(Json(Cancelled {
        id: sweep.id,
        cancelled: ids.len(),
    }))
}

#[derive(Serialize, ToSchema)]
struct Requeued {
    id: i64,
    #[schema(value_type = i64)]
    requeued: u64,
}

#[utoipa::path(
    post,
    path = "/api/sweeps/{id}/retry-failed",
    operation_id = "retryFailed",
    summary = "Re-queue only the failed cases of a sweep, with fresh attempts.",
    security((), ("bearer" = [])),
    params(SweepId),
    responses(
        (status = 200, description = "How many cases were re-queued.", body = inline(Requeued)),
        (status = 401, response = Unauthorized),
        (status = 404, response = NotFound),
    ),
)]
async fn retry_failed(
    State(s): State<AppState>,
    Path(raw): Path<String>,
) -> Result<Json<Requeued>, ApiError> {
    let sweep = load(&s, &raw).await?;
    let requeued = queue::retry_failed(&s.db, sweep.id).await?;
    s.events.sweep(sweep.id);
    Ok(Json(Requeued {
        id: sweep.id,
        requeued,
    }))
}
