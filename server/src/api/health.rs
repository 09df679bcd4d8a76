//! `GET /api/health`: the database answers, and the engine version.

use axum::Json;
use axum::extract::State;
use serde::Serialize;
use serde_json::json;
use utoipa::ToSchema;
use utoipa::openapi::schema::Object;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use super::schemas::constant;
use super::{ApiError, AppState};

pub fn router() -> OpenApiRouter<AppState> {
    OpenApiRouter::new().routes(routes!(health))
}

#[derive(Serialize, ToSchema)]
struct Health {
    #[schema(schema_with = ok)]
    status: &'static str,
    engine_version: &'static str,
    mudcrack_version: &'static str,
    /// Cases run at once: the pool's workers, or the Slurm arrays' throttle.
    #[schema(value_type = i64)]
    workers: usize,
    executor: crate::queue::ExecutorKind,
    sweeps: i64,
    cases: i64,
}

fn ok() -> Object {
    constant(json!("ok"))
}

#[utoipa::path(
    get,
    path = "/api/health",
    operation_id = "health",
    summary = "The database answers; versions, worker count, row counts.",
    responses((status = 200, description = "Healthy.", body = inline(Health))),
)]
async fn health(State(s): State<AppState>) -> Result<Json<Health>, ApiError> {
    let (sweeps, cases) = crate::queue::row_counts(&s.db).await?;
    Ok(Json(Health {
        status: "ok",
        engine_version: mudcrack_engine::ENGINE_VERSION,
        mudcrack_version: env!("CARGO_PKG_VERSION"),
        workers: s.workers,
        executor: s.executor,
        sweeps,
        cases,
    }))
}
