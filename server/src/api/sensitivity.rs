//! `/api/sweeps/{id}/sensitivity[.parquet]`: the Morris or Sobol indices of a sensitivity
//! sweep ([`crate::sweep::sensitivity`]), on the cases done so far.

use axum::Json;
use axum::extract::rejection::QueryRejection;
use axum::extract::{Path, Query, State};
use axum::http::StatusCode;
use axum::response::Response;

use super::openapi::{BadRequest, Invalid, NotFound, NotSensitivity};
use super::params::{SensitivityQuery, SweepId};
use super::{ApiError, AppState, parse_id};
use crate::queue;
use crate::sweep::SweepSpec;
use crate::sweep::sensitivity::{self, Sensitivity, SensitivityError};

async fn compute(
    s: &AppState,
    raw: &str,
    q: Result<Query<SensitivityQuery>, QueryRejection>,
) -> Result<Sensitivity, ApiError> {
    let Query(q) =
        q.map_err(|e| ApiError::new(StatusCode::BAD_REQUEST, "bad query", "query", e.body_text()))?;
    let id = parse_id(raw, "id")?;
    let spec = queue::sweep_spec(&s.db, id)
        .await?
        .ok_or_else(|| ApiError::not_found("id", format!("no sweep {id}")))?;
    let spec: SweepSpec = serde_json::from_str(&spec).map_err(ApiError::internal)?;
    let cases = queue::sweep_cases(&s.db, id, None).await?;
    // Thousands of bootstrap resamples per index: CPU work, off the runtime.
    tokio::task::spawn_blocking(move || {
        sensitivity::analyse(id, &spec, &cases, q.metric.as_deref())
    })
    .await
    .map_err(ApiError::internal)?
    .map_err(|e| match e {
        SensitivityError::NotASensitivityStudy(_) => ApiError::conflict("mode", e.to_string()),
        SensitivityError::UnknownMetric { .. } => ApiError::new(
            StatusCode::UNPROCESSABLE_ENTITY,
            "unknown metric",
            "metric",
            e.to_string(),
        ),
        SensitivityError::DesignChanged { .. } => ApiError::conflict("design_seed", e.to_string()),
    })
}

#[utoipa::path(
    get,
    path = "/api/sweeps/{id}/sensitivity",
    operation_id = "getSweepSensitivity",
    summary = "Sensitivity indices of a morris or sobol sweep on the cases done so far: Morris's \
        mu, mu* and sigma, or Sobol's S1, ST (and S2), each with a 95 % bootstrap interval, and \
        the noise floor the seeds' scatter alone gives (from the replicates).",
    params(SweepId, SensitivityQuery),
    responses(
        (status = 200, description = "The indices, per metric.", body = Sensitivity),
        (status = 400, response = BadRequest),
        (status = 404, response = NotFound),
        (status = 409, response = NotSensitivity),
        (status = 422, response = Invalid),
    ),
)]
pub async fn json(
    State(s): State<AppState>,
    Path(raw): Path<String>,
    q: Result<Query<SensitivityQuery>, QueryRejection>,
) -> Result<Json<Sensitivity>, ApiError> {
    Ok(Json(compute(&s, &raw, q).await?))
}

#[utoipa::path(
    get,
    path = "/api/sweeps/{id}/sensitivity.parquet",
    operation_id = "getSweepSensitivityParquet",
    summary = "The sensitivity as a long Parquet table: metric, index (mu, mu_star, sigma; s1, \
        st, s2), factor, factor2, value, ci_low, ci_high, units, noise_floor, above_noise, \
        cases_done.",
    params(SweepId, SensitivityQuery),
    responses(
        (status = 200, description = "The Parquet file.", content(
            (inline(super::schemas::ParquetFile) = "application/vnd.apache.parquet"),
        )),
        (status = 400, response = BadRequest),
        (status = 404, response = NotFound),
        (status = 409, response = NotSensitivity),
        (status = 422, response = Invalid),
    ),
)]
pub async fn parquet(
    State(s): State<AppState>,
    Path(raw): Path<String>,
    q: Result<Query<SensitivityQuery>, QueryRejection>,
) -> Result<Response, ApiError> {
    let result = compute(&s, &raw, q).await?;
    let bytes = tokio::task::spawn_blocking(move || sensitivity::to_parquet(&result))
        .await
        .map_err(ApiError::internal)?
        .map_err(ApiError::internal)?;
    Ok(super::parquet_download(bytes, "sensitivity.parquet"))
}
