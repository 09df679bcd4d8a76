//! `GET /api/health`: the database answers, the data directory has room, and the versions.

use axum::Json;
use axum::extract::State;
use serde::Serialize;
use utoipa::ToSchema;
use utoipa::openapi::schema::Object;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use super::{ApiError, AppState};
use crate::schema_kit::of;
use utoipa::openapi::Type;

pub fn router() -> OpenApiRouter<AppState> {
    OpenApiRouter::new().routes(routes!(health))
}

#[derive(Serialize, ToSchema)]
struct Health {
    /// `ok`, or `degraded` while the data directory is low on space (`disk.low`): no case is
    /// claimed then.
    #[schema(schema_with = status)]
    status: &'static str,
    engine_version: &'static str,
    mudcrack_version: &'static str,
    /// Cases run at once: the pool's workers, or the Slurm arrays' throttle.
    #[schema(value_type = i64)]
    workers: usize,
    executor: crate::queue::ExecutorKind,
    sweeps: i64,
    cases: i64,
    #[schema(inline)]
    disk: DiskHealth,
}

/// The data directory's free space.
#[derive(Serialize, ToSchema)]
struct DiskHealth {
    /// Bytes still free for the service; null when the file system does not say.
    #[schema(required = true)]
    free_bytes: Option<u64>,
    /// Below this (`serve --min-free-mib`) no case is claimed.
    min_free_bytes: u64,
    /// `free_bytes` is below `min_free_bytes`, or a write found the disk full in the last
    /// few seconds.
    low: bool,
}

fn status() -> Object {
    of(Type::String)
        .enum_values(Some(["ok", "degraded"]))
        .build()
}

#[utoipa::path(
    get,
    path = "/api/health",
    operation_id = "health",
    summary = "The database answers; free space, versions, worker count, row counts.",
    responses((status = 200, description = "Serving (`degraded`: low on disk space).", body = inline(Health))),
)]
async fn health(State(s): State<AppState>) -> Result<Json<Health>, ApiError> {
    let (sweeps, cases) = crate::queue::row_counts(&s.db).await?;
    let space = s.disk.check();
    Ok(Json(Health {
        status: if space.is_low() { "degraded" } else { "ok" },
        engine_version: mudcrack_engine::ENGINE_VERSION,
        mudcrack_version: env!("CARGO_PKG_VERSION"),
        workers: s.workers,
        executor: s.executor,
        sweeps,
        cases,
        disk: DiskHealth {
            free_bytes: space.free_bytes,
            min_free_bytes: space.floor_bytes,
            low: space.is_low(),
        },
    }))
}
