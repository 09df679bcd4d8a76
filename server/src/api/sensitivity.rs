//! `/api/sweeps/{id}/sensitivity[.parquet]`: the Morris or Sobol indices of a sensitivity
//! sweep ([`crate::sensitivity::study`]), on the cases done so far.

use axum::Json;
use axum::extract::rejection::QueryRejection;
use axum::extract::{Path, Query, State};
use axum::http::StatusCode;
use axum::response::Response;
use serde::Deserialize;

use super::{ApiError, AppState, parse_id};
use crate::queue;
use crate::sensitivity::study::{self, Sensitivity, SensitivityError};
use crate::sweep::SweepSpec;

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensitivityQuery {
    /// One metric (`metrics.main_cracks`); every scalar metric when absent.
    metric: Option<String>,
}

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
    tokio::task::spawn_blocking(move || study::analyse(id, &spec, &cases, q.metric.as_deref()))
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
            SensitivityError::DesignChanged { .. } => {
                ApiError::conflict("design_seed", e.to_string())
            }
        })
}

pub async fn json(
    State(s): State<AppState>,
    Path(raw): Path<String>,
    q: Result<Query<SensitivityQuery>, QueryRejection>,
) -> Result<Json<Sensitivity>, ApiError> {
    Ok(Json(compute(&s, &raw, q).await?))
}

pub async fn parquet(
    State(s): State<AppState>,
    Path(raw): Path<String>,
    q: Result<Query<SensitivityQuery>, QueryRejection>,
) -> Result<Response, ApiError> {
    let result = compute(&s, &raw, q).await?;
    let bytes = tokio::task::spawn_blocking(move || study::to_parquet(&result))
        .await
        .map_err(ApiError::internal)?
        .map_err(ApiError::internal)?;
    Ok(super::parquet_download(bytes, "sensitivity.parquet"))
}
