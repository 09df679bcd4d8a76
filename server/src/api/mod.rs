//! The HTTP API: one module per resource, each with `router() -> OpenApiRouter<AppState>`
//! (its routes and their OpenAPI operations, see [`openapi`]); [`app`] assembles them, so
//! tests can serve it on any listener. Paths outside `/api` are the dashboard's static files
//! (from [`AppState::web`]).
//!
//! Errors are one type, [`ApiError`], answered as `{"error", "field", "reason"}` with
//! 400/401/404/405/409/413/422; internal failures are logged once and answered 500 without
//! their details.

use std::path::PathBuf;
use std::sync::Arc;

use axum::extract::rejection::BytesRejection;
use axum::extract::{DefaultBodyLimit, Request, State};
use axum::handler::HandlerWithoutStateExt;
use axum::http::{Method, StatusCode, header};
use axum::middleware::{self, Next};
use axum::response::{IntoResponse, Response};
use axum::routing::any;
use axum::{Json, Router};
use serde::Serialize;
use tower_http::services::ServeDir;
use utoipa::ToSchema;
use utoipa_axum::router::OpenApiRouter;

use crate::queue::Db;
use crate::sweep::FieldError;

pub mod calibrations;
pub mod cases;
pub mod events;
pub mod health;
pub mod metrics;
pub mod openapi;
pub mod params;
pub mod schemas;
pub mod sensitivity;
pub mod sweeps;
pub mod target;

/// Largest request body accepted, bytes.
pub const BODY_LIMIT: usize = 1 << 20;

/// What every handler shares.
#[derive(Debug, Clone)]
pub struct AppState {
    pub db: Db,
    pub data_dir: PathBuf,
    /// Largest sweep accepted, cases.
    pub max_cases: usize,
    /// When set, mutating routes need `Authorization: Bearer <token>`.
    pub token: Option<Arc<str>>,
    pub workers: usize,
    /// Where cases run.
    pub executor: crate::queue::ExecutorKind,
    /// Cancel flags of the engine runs of this process.
    pub running: crate::exec::pool::RunningCases,
    /// Progress events of cases and sweeps, for `/api/events`.
    pub events: crate::events::Events,
    /// The dashboard's static files, served at `/`.
    pub web: Option<PathBuf>,
    /// The data directory's free space, for `/api/health`.
    pub disk: crate::disk::DiskWatch,
}

/// Every documented route, with its operation in the OpenAPI document.
pub fn router() -> OpenApiRouter<AppState> {
    OpenApiRouter::with_openapi(<openapi::ApiDoc as utoipa::OpenApi>::openapi())
        .merge(sweeps::router())
        .merge(cases::router())
        .merge(calibrations::router())
        .merge(health::router())
        .merge(metrics::router())
        .merge(events::router())
        .merge(openapi::router())
}

/// The whole API, and the dashboard.
pub fn app(state: AppState) -> Router {
    let (api, _) = router().split_for_parts();
    let api = api
        // Unknown API paths answer JSON, never a static file.
        .route("/api", any(no_route))
        .route("/api/{*rest}", any(no_route));
    let api = match &state.web {
        Some(dir) => api.fallback_service(
            ServeDir::new(dir)
                .append_index_html_on_directories(true)
                .not_found_service(no_route.into_service()),
        ),
        None => api.fallback(no_route),
    };
    api.layer(middleware::from_fn(method_not_allowed))
        .layer(middleware::from_fn_with_state(state.clone(), require_token))
        .layer(DefaultBodyLimit::max(BODY_LIMIT))
        .with_state(state)
}

async fn no_route() -> ApiError {
    ApiError::not_found("path", "no such route")
}

/// The router answers a known path with an unknown method by an empty 405: give it the JSON
/// error body every other refusal has. (The method router adds its `Allow` header to what
/// this layer answers, so the header stays.)
async fn method_not_allowed(req: Request, next: Next) -> Response {
    let method = req.method().clone();
    let res = next.run(req).await;
    if res.status() != StatusCode::METHOD_NOT_ALLOWED
        || res.headers().contains_key(header::CONTENT_TYPE)
    {
        return res;
    }
    ApiError::new(
        StatusCode::METHOD_NOT_ALLOWED,
        "method not allowed",
        "method",
        format!("{method} is not allowed on this path (see the Allow header)"),
    )
    .into_response()
}

async fn require_token(State(state): State<AppState>, req: Request, next: Next) -> Response {
    let mutating = !matches!(*req.method(), Method::GET | Method::HEAD | Method::OPTIONS);
    if let (true, Some(token)) = (mutating, &state.token) {
        let given = req
            .headers()
            .get(header::AUTHORIZATION)
            .and_then(|v| v.to_str().ok())
            .and_then(|v| v.strip_prefix("Bearer "));
        if given != Some(token) {
            return ApiError::new(
                StatusCode::UNAUTHORIZED,
                "unauthorized",
                "authorization",
                "a bearer token (MUDCRACK_TOKEN) is required",
            )
            .into_response();
        }
    }
    next.run(req).await
}

/// A Parquet file as a download named `file_name`.
pub fn parquet_download(bytes: Vec<u8>, file_name: &str) -> Response {
    let disposition = format!("attachment; filename=\"{file_name}\"");
    (
        [
            (
                header::CONTENT_TYPE,
                "application/vnd.apache.parquet".to_string(),
            ),
            (header::CONTENT_DISPOSITION, disposition),
        ],
        bytes,
    )
        .into_response()
}

/// An error answer.
#[derive(Debug)]
pub struct ApiError {
    pub status: StatusCode,
    pub error: &'static str,
    pub field: String,
    pub reason: String,
}

impl ApiError {
    pub fn new(
        status: StatusCode,
        error: &'static str,
        field: impl Into<String>,
        reason: impl Into<String>,
    ) -> Self {
        ApiError {
            status,
            error,
            field: field.into(),
            reason: reason.into(),
        }
    }

    pub fn not_found(field: &str, reason: impl Into<String>) -> Self {
        Self::new(StatusCode::NOT_FOUND, "not found", field, reason)
    }

    pub fn conflict(field: &str, reason: impl Into<String>) -> Self {
        Self::new(StatusCode::CONFLICT, "conflict", field, reason)
    }

    /// An internal failure: logged here, hidden from the client.
    pub fn internal(e: impl std::fmt::Display) -> Self {
        tracing::error!(error = %e, "internal error");
        Self::new(
            StatusCode::INTERNAL_SERVER_ERROR,
            "internal error",
            "",
            "see the server log",
        )
    }
}

impl From<sqlx::Error> for ApiError {
    fn from(e: sqlx::Error) -> Self {
        if crate::disk::sqlx_is_full(&e) {
            // A transaction that fails for want of space stores nothing.
            tracing::warn!(error = %e, "a request found the database's disk full");
            return Self::new(
                StatusCode::INSUFFICIENT_STORAGE,
                "disk full",
                "",
                "the data directory's disk is full: nothing was stored; try again when there \
                 is room",
            );
        }
        ApiError::internal(e)
    }
}

impl From<FieldError> for ApiError {
    fn from(e: FieldError) -> Self {
        let (status, error) = if e.too_large {
            (StatusCode::PAYLOAD_TOO_LARGE, "too many cases")
        } else if e.field == "body" {
            (StatusCode::BAD_REQUEST, "malformed request")
        } else {
            (StatusCode::UNPROCESSABLE_ENTITY, "invalid sweep")
        };
        ApiError::new(status, error, e.field, e.reason)
    }
}

impl From<BytesRejection> for ApiError {
    fn from(e: BytesRejection) -> Self {
        let status = e.status();
        let error = if status == StatusCode::PAYLOAD_TOO_LARGE {
            "body too large"
        } else {
            "bad body"
        };
        ApiError::new(status, error, "body", e.body_text())
    }
}

// The body of every refusal (schema `Error`).
#[derive(Serialize, ToSchema)]
#[schema(as = Error)]
struct ErrorBody {
    /// What kind of error, e.g. `invalid sweep`, `not found`.
    error: &'static str,
    /// The field at fault by its dotted path (`base.drying.w_final_pct`), or `body`, `query`,
    /// `id`, `path`, `method` (405: a method the path does not have), `authorization`; empty
    /// for internal errors.
    field: String,
    reason: String,
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let body = ErrorBody {
            error: self.error,
            field: self.field,
            reason: self.reason,
        };
        (self.status, Json(body)).into_response()
    }
}

/// Parses a path id: not a positive integer is a 404 (no such resource), naming `field`.
pub fn parse_id(raw: &str, field: &str) -> Result<i64, ApiError> {
    raw.parse::<i64>()
        .ok()
        .filter(|&id| id > 0)
        .ok_or_else(|| ApiError::not_found(field, format!("`{raw}` is not an id")))
}
