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

use axum::Json;
use axum::extract::{Path, Query, State};
use axum::http::{StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde::Serialize;
use serde_json::{Value, json};
use utoipa::openapi::path::{Parameter, ParameterIn};
use utoipa::openapi::schema::{Object, Type};
use utoipa::{IntoParams, ToSchema};
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use super::openapi::{BadRequest, Invalid, NotDone, NotFound, Unauthorized};
use super::params::CaseId;
use super::schemas::{constant, of};
use super::{ApiError, AppState, parse_id};
use crate::queue::slurm::TaskView;
use crate::queue::{self, CaseRow, CaseStatus};
use mudcrack_store::case;
use mudcrack_store::results::{self, ImageKind};

pub fn router() -> OpenApiRouter<AppState> {
    OpenApiRouter::new()
        .routes(routes!(show))
        .routes(routes!(cracks))
        .routes(routes!(snapshot))
        .routes(routes!(image))
        .routes(routes!(microcracks))
        .routes(routes!(timeseries))
        .routes(routes!(start_state))
        .routes(routes!(cancel))
}

/// The `w` of the snapshot and picture routes (read by [`snapshot_query`]).
fn w_parameter() -> Parameter {
    super::params::query_parameter(
        "w",
        "Mean water content, %: the snapshot nearest to it (default: the final one).",
        of(Type::Number),
    )
}

struct SnapshotParams;

impl IntoParams for SnapshotParams {
    fn into_params(_: impl Fn() -> Option<ParameterIn>) -> Vec<Parameter> {
        vec![w_parameter()]
    }
}

struct ImageParams;

impl IntoParams for ImageParams {
    fn into_params(_: impl Fn() -> Option<ParameterIn>) -> Vec<Parameter> {
        let kinds = of(Type::String).enum_values(Some(["cracks", "forces"]));
        vec![
            w_parameter(),
            super::params::query_parameter("kind", "Which picture (default cracks).", kinds),
        ]
    }
}

// One case as `GET /api/cases/{id}` shows it.
#[derive(Serialize, ToSchema)]
struct CaseDetail {
    #[serde(flatten)]
    row: CaseRow,
    /// The case's full scene, runnable with `mudcrack run --scene`.
    #[schema(value_type = Object)]
    scene: Value,
    /// Mean water content of each snapshot, %, in drying order (the values `/snapshot?w=` and
    /// `/image.png?w=` pick from); empty until the case is done.
    #[schema(required = false)]
    snapshot_w_pct: Vec<f64>,
    /// The Slurm array tasks that ran the case, one per attempt, oldest first (`serve
    /// --executor slurm`); empty under the in-process pool.
    #[schema(required = false)]
    slurm_tasks: Vec<TaskView>,
}

async fn load(s: &AppState, raw: &str) -> Result<(CaseRow, String), ApiError> {
    let id = parse_id(raw, "id")?;
    queue::get_case(&s.db, id)
        .await?
        .ok_or_else(|| ApiError::not_found("id", format!("no case {id}")))
}

#[utoipa::path(
    get,
    path = "/api/cases/{id}",
    operation_id = "getCase",
    summary = "One case: its full scene, status, progress, metrics, `last_error`.",
    params(CaseId),
    responses(
        (status = 200, description = "The case.", body = inline(CaseDetail)),
        (status = 404, response = NotFound),
    ),
)]
async fn show(
    State(s): State<AppState>,
    Path(raw): Path<String>,
) -> Result<Json<CaseDetail>, ApiError> {
    // The Slurm tasks that ran it, one per attempt (empty under the in-process pool), read
    // before the case: a task and its case turn running in one transaction, so a task seen
    // running here is never shown beside a case still queued.
    let slurm_tasks = crate::queue::slurm::case_tasks(&s.db, parse_id(&raw, "id")?).await?;
    let (row, scene) = load(&s, &raw).await?;
    let scene: Value = serde_json::from_str(&scene).map_err(ApiError::internal)?;
    // The snapshots' water contents, for `/snapshot?w=` and `/image.png?w=` (the dashboard's
    // slider); empty until the case is done.
    let mut snapshot_w_pct = Vec::new();
    if let (CaseStatus::Done, Some(dir)) = (row.status, &row.result_dir) {
        let dir = s.data_dir.join(dir);
        if let Ok(summary) = blocking(move || case::read_summary(&dir)).await {
            snapshot_w_pct = summary.snapshot_w_pct;
        }
    }
    Ok(Json(CaseDetail {
        row,
        scene,
        snapshot_w_pct,
        slurm_tasks,
    }))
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

#[utoipa::path(
    get,
    path = "/api/cases/{id}/cracks",
    operation_id = "getCaseCracks",
    summary = "The main cracks of a done desiccation case (its cracks Parquet table as JSON rows).",
    params(CaseId),
    responses(
        (status = 200, description = "One row per main crack.", body = Vec<Object>),
        (status = 404, response = NotFound),
    ),
)]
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

#[utoipa::path(
    get,
    path = "/api/cases/{id}/snapshot",
    operation_id = "getCaseSnapshot",
    summary = "One snapshot of a done case: its particles and links.",
    params(CaseId, SnapshotParams),
    responses(
        (status = 200, description = "The snapshot.", body = Object),
        (status = 400, response = BadRequest),
        (status = 404, response = NotFound),
    ),
)]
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

#[utoipa::path(
    get,
    path = "/api/cases/{id}/image.png",
    operation_id = "getCaseImage",
    summary = "A snapshot's stored picture: the crack pattern or the force chains.",
    params(CaseId, ImageParams),
    responses(
        (status = 200, description = "A PNG.", content((inline(super::schemas::Png) = "image/png"))),
        (status = 400, response = BadRequest),
        (status = 404, response = NotFound),
        (status = 422, response = Invalid),
    ),
)]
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

#[utoipa::path(
    get,
    path = "/api/cases/{id}/microcracks",
    operation_id = "getCaseMicrocracks",
    summary = "The broken bonds of a done case (its microcracks Parquet table as JSON rows).",
    params(CaseId),
    responses(
        (status = 200, description = "One row per broken bond: time, water content, contact \
            point, direction, mode, particles.", body = Vec<Object>),
        (status = 404, response = NotFound),
        (status = 409, response = NotDone),
    ),
)]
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

#[utoipa::path(
    get,
    path = "/api/cases/{id}/timeseries",
    operation_id = "getCaseTimeseries",
    summary = "The time series of a done case (its timeseries Parquet table as JSON rows).",
    params(CaseId),
    responses(
        (status = 200, description = "One row per recorded step.", body = Vec<Object>),
        (status = 404, response = NotFound),
        (status = 409, response = NotDone),
    ),
)]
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

#[utoipa::path(
    get,
    path = "/api/cases/{id}/start-state",
    operation_id = "getCaseStartState",
    summary = "The start state of a done case: its prepared sample (every particle, every bond \
        with its reference gap, the base) and its laws in SI, as JSON for another DEM code \
        (`mudcrack export`; peers/yade/mudcrack_peer.py reads it).",
    params(CaseId),
    responses(
        (status = 200, description = "The start state (`format` mudcrack-start-state, \
            `format_version` 1).", body = Object),
        (status = 404, response = NotFound),
        (status = 409, response = NotDone),
    ),
)]
async fn start_state(
    State(s): State<AppState>,
    Path(raw): Path<String>,
) -> Result<Json<Value>, ApiError> {
    let (row, _) = load(&s, &raw).await?;
    let dir = match (row.status, &row.result_dir) {
        (CaseStatus::Done, Some(dir)) => s.data_dir.join(dir),
        (status, _) => {
            return Err(ApiError::conflict(
                "status",
                format!(
                    "case {} is {status}: its start state is exported once it is done",
                    row.id
                ),
            ));
        }
    };
    // The sample is prepared again from the case's scene: from the stored packing (a
    // fraction of a second), or by a deposition as long as the case's own.
    let packings = s.data_dir.join("packings");
    let start = tokio::task::spawn_blocking(move || {
        let store = mudcrack_store::packings::PackingDir::new(packings);
        let ctrl = mudcrack_engine::Control {
            packings: Some(&store),
            ..Default::default()
        };
        mudcrack_store::peer::start_state_of_case(&dir, &ctrl)
    })
    .await
    .map_err(ApiError::internal)?
    .map_err(|e| match e {
        // The reason, without the data directory's paths.
        mudcrack_store::peer::PeerError::Input { reason, .. } => ApiError::conflict("id", reason),
        other => ApiError::internal(other),
    })?;
    Ok(Json(
        serde_json::to_value(start).map_err(ApiError::internal)?,
    ))
}

// The answer of a cancel (of a case or a calibration): the id, and `cancelled`.
#[derive(Debug, Serialize, ToSchema)]
pub struct Cancelled {
    pub id: i64,
    #[schema(schema_with = cancelled)]
    pub status: CaseStatus,
}

fn cancelled() -> Object {
    constant(json!(CaseStatus::Cancelled))
}

#[utoipa::path(
    post,
    path = "/api/cases/{id}/cancel",
    operation_id = "cancelCase",
    summary = "Cancel a queued or running case; a running engine stops within a second and \
        writes nothing.",
    security((), ("bearer" = [])),
    params(CaseId),
    responses(
        (status = 200, description = "Cancelled.", body = inline(Cancelled)),
        (status = 401, response = Unauthorized),
        (status = 404, response = NotFound),
        (status = 409, response = NotDone),
    ),
)]
async fn cancel(
    State(s): State<AppState>,
    Path(raw): Path<String>,
) -> Result<Json<Cancelled>, ApiError> {
    let (row, _) = load(&s, &raw).await?;
    if queue::cancel_case(&s.db, row.id, queue::now()).await? {
        s.running.cancel(&[row.id]);
        s.events.case(row.id);
        Ok(Json(Cancelled {
            id: row.id,
            status: CaseStatus::Cancelled,
        }))
    } else {
        Err(ApiError::conflict(
            "id",
            format!("case {} is already {}", row.id, row.status),
        ))
    }
}
