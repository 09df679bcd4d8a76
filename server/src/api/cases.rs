//! `/api/cases/{id}`: one case (scene, status, progress, metrics, last_error), its main cracks,
//! micro-cracks and time series (from its Parquet tables), a snapshot's particles and links
//! (`/snapshot?w=`), a snapshot's stored picture (`/image.png?w=&kind=cracks|forces`), and
//! cancelling it.
//!
//! The result routes answer 404 (field `id`) for an unknown case or one that is not done;
//! `w` picks the snapshot nearest to that mean water content (default: the final one), and
//! a `w` that is not a finite number is a 400 naming `w`, an unknown `kind` a 422 naming
//! `kind`, any other query parameter a 400 naming it.

use std::path::PathBuf;

use axum::extract::{Path, Query, State};
use axum::http::{StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use axum::{Json, Router};
use serde_json::{Value, json};

use super::{ApiError, AppState, parse_id};
use crate::case;
use crate::queue::{self, CaseRow, CaseStatus};
use crate::results::{self, ImageKind};

pub fn router() -> Router<AppState> {
    Router::new()
        .route("/{id}", get(show))
        .route("/{id}/cracks", get(cracks))
        .route("/{id}/microcracks", get(microcracks))
        .route("/{id}/timeseries", get(timeseries))
        .route("/{id}/snapshot", get(snapshot))
        .route("/{id}/image.png", get(image))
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
    // The snapshots' water contents, for `/snapshot?w=` and `/image.png?w=` (the dashboard's
    // slider); empty until the case is done.
    let mut ws = Vec::new();
    if let (CaseStatus::Done, Some(dir)) = (row.status, &row.result_dir) {
        let dir = s.data_dir.join(dir);
        if let Ok(summary) = blocking(move || case::read_summary(&dir)).await {
            ws = summary.snapshot_w_pct;
        }
    }
    v["snapshot_w_pct"] = json!(ws);
    // The Slurm tasks that ran it, one per attempt (empty under the in-process pool).
    v["slurm_tasks"] = json!(crate::queue::slurm::case_tasks(&s.db, row.id).await?);
    Ok(Json(v))
}

/// The result directory of a done case.
async fn done_dir(s: &AppState, raw: &str) -> Result<std::path::PathBuf, ApiError> {
    let (row, _) = load(s, raw).await?;
    match (row.status, &row.result_dir) {
        (CaseStatus::Done, Some(dir)) => Ok(s.data_dir.join(dir)),
        (status, _) => Err(ApiError::not_found(
            "id",
            format!("case {} is {status}: no results yet", row.id),
        )),
    }
}

/// Runs blocking file work off the async runtime; its failures are internal.
async fn blocking<T: Send + 'static>(
    f: impl FnOnce() -> Result<T, results::ResultsError> + Send + 'static,
) -> Result<T, ApiError> {
    tokio::task::spawn_blocking(f)
        .await
        .map_err(ApiError::internal)?
        .map_err(ApiError::internal)
}

async fn cracks(
    State(s): State<AppState>,
    Path(raw): Path<String>,
) -> Result<Json<Value>, ApiError> {
    let dir = done_dir(&s, &raw).await?;
    let path = dir.join(results::CRACKS);
    if !tokio::fs::try_exists(&path).await.unwrap_or(false) {
        return Err(ApiError::not_found(
            "id",
            "this case has no crack table (not a desiccation case)",
        ));
    }
    let rows = blocking(move || results::read_cracks(&path)).await?;
    Ok(Json(
        serde_json::to_value(rows).map_err(ApiError::internal)?,
    ))
}

/// The query of the snapshot and image routes, checked by hand so every bad parameter is
/// answered with the JSON error body naming it.
struct SnapshotQuery {
    w: Option<f64>,
    kind: ImageKind,
}

fn snapshot_query(
    q: Result<Query<Vec<(String, String)>>, axum::extract::rejection::QueryRejection>,
    allow_kind: bool,
) -> Result<SnapshotQuery, ApiError> {
    let Query(q) =
        q.map_err(|e| ApiError::new(StatusCode::BAD_REQUEST, "bad query", "query", e.body_text()))?;
    let mut out = SnapshotQuery {
        w: None,
        kind: ImageKind::Cracks,
    };
    for (k, v) in &q {
        match k.as_str() {
            "w" => {
                let w = v.trim().parse::<f64>().ok().filter(|w| w.is_finite());
                out.w = Some(w.ok_or_else(|| {
                    ApiError::new(
                        StatusCode::BAD_REQUEST,
                        "bad query",
                        "w",
                        format!("`{v}` is not a water content (a finite number, %)"),
                    )
                })?);
            }
            "kind" if allow_kind => {
                out.kind = ImageKind::parse(v).ok_or_else(|| {
                    ApiError::new(
                        StatusCode::UNPROCESSABLE_ENTITY,
                        "bad query",
                        "kind",
                        "one of cracks, forces",
                    )
                })?;
            }
            other => {
                return Err(ApiError::new(
                    StatusCode::BAD_REQUEST,
                    "bad query",
                    other,
                    "unknown query parameter",
                ));
            }
        }
    }
    Ok(out)
}

/// The index of the snapshot nearest to `w` (the final one without `w`), and the summary's
/// snapshot water contents.
async fn pick_snapshot(dir: PathBuf, w: Option<f64>) -> Result<(usize, Vec<f64>), ApiError> {
    let summary = blocking(move || case::read_summary(&dir)).await?;
    let ws = summary.snapshot_w_pct;
    let k = match w {
        Some(w) => results::nearest_snapshot(&ws, w),
        None => ws.len().checked_sub(1),
    }
    .ok_or_else(|| ApiError::not_found("w", "this case has no snapshot"))?;
    Ok((k, ws))
}

async fn snapshot(
    State(s): State<AppState>,
    Path(raw): Path<String>,
    q: Result<Query<Vec<(String, String)>>, axum::extract::rejection::QueryRejection>,
) -> Result<Json<Value>, ApiError> {
    let q = snapshot_query(q, false)?;
    let dir = done_dir(&s, &raw).await?;
    let (k, _) = pick_snapshot(dir.clone(), q.w).await?;
    let mut snaps = blocking(move || {
        results::read_snapshots(
            &dir.join(results::SNAPSHOTS),
            &dir.join(results::SNAPSHOT_LINKS),
        )
    })
    .await?;
    if k >= snaps.len() {
        return Err(ApiError::internal(format!(
            "snapshot {k} is in the summary but not in the tables"
        )));
    }
    let snap = snaps.swap_remove(k);
    Ok(Json(
        serde_json::to_value(snap).map_err(ApiError::internal)?,
    ))
}

async fn image(
    State(s): State<AppState>,
    Path(raw): Path<String>,
    q: Result<Query<Vec<(String, String)>>, axum::extract::rejection::QueryRejection>,
) -> Result<Response, ApiError> {
    let q = snapshot_query(q, true)?;
    let dir = done_dir(&s, &raw).await?;
    let (k, ws) = pick_snapshot(dir.clone(), q.w).await?;
    let name = q.kind.file_name(&results::snapshot_tags(&ws)[k]);
    let bytes = match tokio::fs::read(dir.join(&name)).await {
        Ok(b) => b,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            return Err(ApiError::not_found(
                "id",
                "this case has no pictures (not a desiccation case)",
            ));
        }
        Err(e) => return Err(ApiError::internal(e)),
    };
    Ok((
        [
            (header::CONTENT_TYPE, "image/png".to_string()),
            (
                header::CONTENT_DISPOSITION,
                format!("inline; filename=\"{name}\""),
            ),
        ],
        bytes,
    )
        .into_response())
}

async fn microcracks(
    State(s): State<AppState>,
    Path(raw): Path<String>,
) -> Result<Json<Value>, ApiError> {
    let dir = done_dir(&s, &raw).await?;
    let rows = blocking(move || results::read_microcracks(&dir.join(results::MICROCRACKS))).await?;
    Ok(Json(
        serde_json::to_value(rows).map_err(ApiError::internal)?,
    ))
}

async fn timeseries(
    State(s): State<AppState>,
    Path(raw): Path<String>,
) -> Result<Json<Value>, ApiError> {
    let dir = done_dir(&s, &raw).await?;
    let rows = blocking(move || results::read_timeseries(&dir.join(results::TIMESERIES))).await?;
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
        Ok(Json(json!({"id": row.id, "status": CaseStatus::Cancelled})))
    } else {
        Err(ApiError::conflict(
            "id",
            format!("case {} is already {}", row.id, row.status),
        ))
    }
}
