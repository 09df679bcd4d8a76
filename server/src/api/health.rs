//! `GET /api/health`: the database answers, and the engine version.

use axum::extract::State;
use axum::routing::get;
use axum::{Json, Router};
use serde_json::{Value, json};

use super::{ApiError, AppState};

pub fn router() -> Router<AppState> {
    Router::new().route("/", get(health))
}

async fn health(State(s): State<AppState>) -> Result<Json<Value>, ApiError> {
    let (sweeps, cases) = crate::queue::row_counts(&s.db).await?;
    Ok(Json(json!({
        "status": "ok",
        "engine_version": mudcrack_engine::ENGINE_VERSION,
        "mudcrack_version": env!("CARGO_PKG_VERSION"),
        "workers": s.workers,
        "executor": s.executor,
        "sweeps": sweeps,
        "cases": cases,
    })))
}
