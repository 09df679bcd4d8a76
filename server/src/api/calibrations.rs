//! `/api/calibrations`: submit a calibration of the bond laws ([`crate::calibration`]), list
//! them, one with its result (the laws block, the residuals of every round and the check),
//! its Fig. 7-style plot, and cancel one. The pool's workers run them between cases.

use axum::Json;
use axum::body::Bytes;
use axum::extract::rejection::BytesRejection;
use axum::extract::{Path, State};
use axum::http::{StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde_json::{Value, json};
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use super::cases::Cancelled;
use super::openapi::{BadRequest, Invalid, NotDone, NotFound, NotPool, TooLarge, Unauthorized};
use super::params::CalibrationId;
use super::schemas::Calibration;
use super::{ApiError, AppState, parse_id};
use crate::calibration::CalibrationSpec;
use crate::calibration::job::calibration_dir;
use crate::queue::{self, CaseStatus, calibrations as sql};

pub fn router() -> OpenApiRouter<AppState> {
    OpenApiRouter::new()
        .routes(routes!(create, list))
        .routes(routes!(show))
        .routes(routes!(plot))
        .routes(routes!(cancel))
}

#[utoipa::path(
    post,
    path = "/api/calibrations",
    operation_id = "createCalibration",
    summary = "Queue a calibration of the bond laws to target tensile strengths and moduli; the \
        pool's workers run it between cases.",
    security((), ("bearer" = [])),
    request_body = super::schemas::CalibrationBody,
    responses(
        (status = 201, description = "The calibration, queued.", body = Calibration),
        (status = 400, response = BadRequest),
        (status = 401, response = Unauthorized),
        (status = 409, response = NotPool),
        (status = 413, response = TooLarge),
        (status = 422, response = Invalid),
    ),
)]
async fn create(
    State(s): State<AppState>,
    body: Result<Bytes, BytesRejection>,
) -> Result<Response, ApiError> {
    let body = body?;
    let spec = CalibrationSpec::parse(&body).map_err(invalid)?;
    spec.resolve().map_err(invalid)?;
    if s.executor != crate::queue::ExecutorKind::Pool {
        return Err(ApiError::conflict(
            "executor",
            format!(
                "calibrations run on the in-process worker pool; this service runs its cases \
                 on {} (run `mudcrack calibrate` instead, or a service with --executor pool)",
                s.executor
            ),
        ));
    }
    let text = serde_json::to_string(&spec).map_err(ApiError::internal)?;
    let id = sql::create(&s.db, &spec.name, &text, queue::now()).await?;
    tracing::info!(calibration = id, name = %spec.name, "calibration queued");
    Ok((StatusCode::CREATED, Json(view(&s, id).await?)).into_response())
}

/// A spec's field error as a 422 (400 for a body that is not a JSON object).
fn invalid(e: crate::sweep::FieldError) -> ApiError {
    let (status, error) = if e.field == "body" {
        (StatusCode::BAD_REQUEST, "malformed request")
    } else {
        (StatusCode::UNPROCESSABLE_ENTITY, "invalid calibration")
    };
    ApiError::new(status, error, e.field, e.reason)
}

#[utoipa::path(
    get,
    path = "/api/calibrations",
    operation_id = "listCalibrations",
    summary = "All calibrations, newest first.",
    responses((status = 200, description = "The calibrations.", body = Vec<sql::CalibrationRow>)),
)]
async fn list(State(s): State<AppState>) -> Result<Json<Vec<sql::CalibrationRow>>, ApiError> {
    Ok(Json(sql::list(&s.db).await?))
}

/// A calibration: its row, spec, result (`null` until it ends; a failed one may have its
/// best fit), the laws block ready for a sweep's `base`, and links.
async fn view(s: &AppState, id: i64) -> Result<Value, ApiError> {
    let (row, spec, result) = sql::get(&s.db, id)
        .await?
        .ok_or_else(|| ApiError::not_found("id", format!("no calibration {id}")))?;
    let spec: Value = serde_json::from_str(&spec).map_err(ApiError::internal)?;
    let result: Option<Value> = result
        .map(|r| serde_json::from_str(&r))
        .transpose()
        .map_err(ApiError::internal)?;
    let mut v = serde_json::to_value(&row).map_err(ApiError::internal)?;
    v["max_rounds"] = spec["max_iterations"].clone();
    // The `base` entries that a sweep takes to run on these laws.
    v["base"] = match &result {
        Some(r) => laws_as_base(&r["laws"]),
        None => Value::Null,
    };
    v["spec"] = spec;
    v["links"] = json!({
        "self": format!("/api/calibrations/{id}"),
        "plot": format!("/api/calibrations/{id}/plot.png"),
    });
    v["result"] = result.unwrap_or(Value::Null);
    Ok(v)
}

/// `{"tn": {"offset", ...}, "ec": {...}}` as dotted `base` entries: `{"laws.tn.offset": ..}`.
fn laws_as_base(laws: &Value) -> Value {
    let mut base = serde_json::Map::new();
    for law in ["tn", "ec"] {
        for part in ["offset", "scale", "rate"] {
            base.insert(format!("laws.{law}.{part}"), laws[law][part].clone());
        }
    }
    Value::Object(base)
}

#[utoipa::path(
    get,
    path = "/api/calibrations/{id}",
    operation_id = "getCalibration",
    summary = "A calibration: its status, spec and result (the laws block, the misfits of every \
        round and the check), and the laws as a sweep's `base`.",
    params(CalibrationId),
    responses(
        (status = 200, description = "The calibration.", body = Calibration),
        (status = 404, response = NotFound),
    ),
)]
async fn show(State(s): State<AppState>, Path(raw): Path<String>) -> Result<Json<Value>, ApiError> {
    let id = parse_id(&raw, "id")?;
    Ok(Json(view(&s, id).await?))
}

// The plot of a finished calibration (its file), else of its targets alone.
#[utoipa::path(
    get,
    path = "/api/calibrations/{id}/plot.png",
    operation_id = "getCalibrationPlot",
    summary = "The Fig. 7-style plot: tensile strength and modulus against water content, the \
        targets, the tests with the start laws and with the calibrated laws (until it ends, the \
        targets alone).",
    params(CalibrationId),
    responses(
        (status = 200, description = "A PNG.", content((inline(super::schemas::Png) = "image/png"))),
        (status = 404, response = NotFound),
    ),
)]
async fn plot(State(s): State<AppState>, Path(raw): Path<String>) -> Result<Response, ApiError> {
    let id = parse_id(&raw, "id")?;
    let Some((_, spec, _)) = sql::get(&s.db, id).await? else {
        return Err(ApiError::not_found("id", format!("no calibration {id}")));
    };
    let path = s.data_dir.join(calibration_dir(id)).join("fig7.png");
    let bytes = match tokio::fs::read(&path).await {
        Ok(bytes) => bytes,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            tokio::task::spawn_blocking(move || {
                let resolved = CalibrationSpec::parse(spec.as_bytes())
                    .and_then(|s| s.resolve())
                    .map_err(|e| anyhow::anyhow!("stored spec: {}: {}", e.field, e.reason))?;
                crate::calibration::plot::targets_png(&resolved.targets)
            })
            .await
            .map_err(ApiError::internal)?
            .map_err(ApiError::internal)?
        }
        Err(e) => return Err(ApiError::internal(e)),
    };
    Ok(([(header::CONTENT_TYPE, "image/png")], bytes).into_response())
}

// Cancels a queued or running calibration (a running one stops within a second, and nothing
// of it is kept); 409 for one that has already ended, as for a case.
#[utoipa::path(
    post,
    path = "/api/calibrations/{id}/cancel",
    operation_id = "cancelCalibration",
    summary = "Cancel a queued or running calibration (a running one stops within a second; \
        nothing is written).",
    security((), ("bearer" = [])),
    params(CalibrationId),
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
    let id = parse_id(&raw, "id")?;
    let Some((row, _, _)) = sql::get(&s.db, id).await? else {
        return Err(ApiError::not_found("id", format!("no calibration {id}")));
    };
    if sql::cancel(&s.db, id, queue::now()).await? {
        Ok(Json(Cancelled {
            id,
            status: CaseStatus::Cancelled,
        }))
    } else {
        Err(ApiError::conflict(
            "id",
            format!("calibration {id} is already {}", row.status),
        ))
    }
}
