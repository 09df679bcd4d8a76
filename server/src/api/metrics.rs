//! `GET /api/metrics`: every scalar metric a case can have, with what it is
//! ([`mudcrack_store::case::METRICS`], the table docs/METRICS.md is written from).

use axum::Json;
use serde::Serialize;
use utoipa::ToSchema;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use super::AppState;

pub fn router() -> OpenApiRouter<AppState> {
    OpenApiRouter::new().routes(routes!(metrics))
}

/// One metric.
#[derive(Serialize, ToSchema)]
#[schema(as = MetricLine)]
struct MetricLine {
    /// As in a case's `metrics` and, prefixed `metrics.`, in the tables.
    name: &'static str,
    /// What it counts or measures, with its unit.
    description: &'static str,
}

#[utoipa::path(
    get,
    path = "/api/metrics",
    operation_id = "list_metrics",
    summary = "Every scalar metric of a case, with a line on what it is.",
    responses((status = 200, description = "The metrics, in the order the docs list them.", body = Vec<MetricLine>)),
)]
async fn metrics() -> Json<Vec<MetricLine>> {
    Json(
        mudcrack_store::case::METRICS
            .iter()
            .map(|&(name, description)| MetricLine { name, description })
            .collect(),
    )
}
