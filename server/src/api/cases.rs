//! `/api/cases/{id}`: one case (scene, status, progress, metrics, error), its micro-cracks
//! and time series (from its Parquet tables), and cancelling it.

use axum::extract::{Path, State};
use axum::routing::{get, post};
use axum::{Json, Router};
use serde_json::{Value, json};

use super::{ApiError, AppState, parse_id};
use crate::queue::{self, CaseRow};
use crate::results;

pub fn router() -> Router<AppState> {
    Router::new()
        .route("/{id}", get(show))
        .route("/{id}/microcracks", get(microcracks))
        .route("/{id}/timeseries", get(timeseries))
        .route("/{id}/cancel", post(cancel))
}

async fn load(s: &AppState, raw: &str) -> Result<(CaseRow, String), ApiError> {
    let id = parse_id(raw, "id")?;
    queue::get_case(&s.db, id)
        .await?
        .ok_or_else(|| ApiError::not_found("id", format!("no case {id}")))
}

async fn show(State(s): State<AppState>, Path(raw): Path<String>) -> Result<Json<Value>, ApiError> {
    let (row, scene) = load(&s, &raw).await?;
    let scene: Value = serde_json::from_str(&scene).map_err(ApiError::internal)?;
    let mut v = serde_json::to_value(&row).map_err(ApiError::internal)?;
    v["scene"] = scene;
    Ok(Json(v))
}

/// The result directory of a done case.
async fn done_dir(s: &AppState, raw: &str) -> Result<std::path::PathBuf, ApiError> {
    let (row, _) = load(s, raw).await?;
    match (row.status.as_str(), &row.result_dir) {
        ("done", Some(dir)) => Ok(s.data_dir.join(dir)),
        (status, _) => Err(ApiError::conflict(
            "id",
            format!("case {} is {status}: no results yet", row.id),
        )),
    }
}

async fn microcracks(
    State(s): State<AppState>,
    Path(raw): Path<String>,
) -> Result<Json<Value>, ApiError> {
    let dir = done_dir(&s, &raw).await?;
    let rows = tokio::task::spawn_blocking(move || {
        results::read_microcracks(&dir.join(results::MICROCRACKS))
    })
    .await
    .map_err(ApiError::internal)?
    .map_err(ApiError::internal)?;
    Ok(Json(
        serde_json::to_value(rows).map_err(ApiError::internal)?,
    ))
}

async fn timeseries(
    State(s): State<AppState>,
    Path(raw): Path<String>,
) -> Result<Json<Value>, ApiError> {
    let dir = done_dir(&s, &raw).await?;
    let rows = tokio::task::spawn_blocking(move || {
        results::read_timeseries(&dir.join(results::TIMESERIES))
    })
    .await
    .map_err(ApiError::internal)?
    .map_err(ApiError::internal)?;
    Ok(Json(
        serde_json::to_value(rows).map_err(ApiError::internal)?,
    ))
}

async fn cancel(
    State(s): State<AppState>,
    Path(raw): Path<String>,
) -> Result<Json<Value>, ApiError> {
    let (row, _) = load(&s, &raw).await?;
    if queue::cancel_case(&s.db, row.id, queue::now()).await? {
        s.running.cancel(&[row.id]);
        s.events.case(row.id);
        Ok(Json(json!({"id": row.id, "status": "cancelled"})))
    } else {
        Err(ApiError::conflict(
            "id",
            format!("case {} is already {}", row.id, row.status),
        ))
    }
}
