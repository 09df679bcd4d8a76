//! `/api/sweeps/{id}/target`: the noisy root search of a target sweep
//! ([`crate::sweep::target`]), on the cases finished so far.

use axum::Json;
use axum::extract::{Path, State};

use super::openapi::{NotFound, NotTarget};
use super::params::SweepId;
use super::{ApiError, AppState, parse_id};
use crate::sweep::target::{self, TargetStatus};

#[utoipa::path(
    get,
    path = "/api/sweeps/{id}/target",
    operation_id = "getSweepTarget",
    summary = "The search of a target sweep: its state (running, converged, not_bracketed, \
        not_monotone, budget_spent, cancelled), the factor's value at which the metric's seed \
        mean reaches the target with its 95 % interval, and every point run with its mean, \
        interval and cases.",
    params(SweepId),
    responses(
        (status = 200, description = "The search so far.", body = TargetStatus),
        (status = 404, response = NotFound),
        (status = 409, response = NotTarget),
    ),
)]
pub async fn json(
    State(s): State<AppState>,
    Path(raw): Path<String>,
) -> Result<Json<TargetStatus>, ApiError> {
    let id = parse_id(&raw, "id")?;
    let t = target::load(&s.db, id)
        .await
        .map_err(ApiError::internal)?
        .ok_or_else(|| ApiError::not_found("id", format!("no sweep {id}")))?;
    let (status, _) = target::status(id, &t.spec, &t.cases, t.cancelled).ok_or_else(|| {
        ApiError::conflict(
            "mode",
            format!("sweep {id} is not a target sweep (mode {:?})", t.spec.mode),
        )
    })?;
    Ok(Json(status))
}
