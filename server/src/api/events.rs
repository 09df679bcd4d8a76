//! `GET /api/events`: server-sent events of case and sweep progress.
//!
//! Events: `case` (a [`CaseEvent`](crate::events::CaseEvent) as JSON), `sweep` (a
//! [`SweepEvent`](crate::events::SweepEvent)), and `lagged` (`{"skipped": n}`: this client fell
//! behind and missed n events; refetch what it shows). `?sweep=ID` keeps only one sweep's.
//! On connect, a `sweep` event of every unfinished sweep (or of the one asked for) tells the
//! current state. A comment every 15 s keeps idle connections open.

use std::convert::Infallible;
use std::time::Duration;

use axum::extract::rejection::QueryRejection;
use axum::extract::{Query, State};
use axum::http::StatusCode;
use axum::response::Sse;
use axum::response::sse::{Event as SseEvent, KeepAlive};
use futures_util::stream::{self, Stream, StreamExt};
use serde::Deserialize;
use tokio::sync::broadcast::error::RecvError;
use utoipa::IntoParams;
use utoipa::openapi::path::{Parameter, ParameterIn};
use utoipa::openapi::schema::Type;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use super::{ApiError, AppState};
use crate::events::{Event, sweep_event, until_closed};
use crate::queue;

pub fn router() -> OpenApiRouter<AppState> {
    OpenApiRouter::new().routes(routes!(events))
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct EventsQuery {
    sweep: Option<i64>,
}

impl IntoParams for EventsQuery {
    fn into_params(_: impl Fn() -> Option<ParameterIn>) -> Vec<Parameter> {
        vec![super::params::query_parameter(
            "sweep",
            "Only the events of this sweep.",
            super::schemas::of(Type::Integer),
        )]
    }
}

fn sse(e: &Event) -> SseEvent {
    SseEvent::default().event(e.name()).data(e.json())
}

#[utoipa::path(
    get,
    path = "/api/events",
    operation_id = "events",
    summary = "Server-sent events of case and sweep progress.",
    description = "A `text/event-stream`. Event `case`: data is a CaseEvent (when a worker \
        claims a case, as its progress moves, at most 4 times a second, and when it ends or is \
        cancelled). Event `sweep`: data is a SweepEvent (after any of its cases changed, and \
        after it was created, cancelled or its failed cases re-queued); on connect one for \
        every unfinished sweep (or for the sweep asked for). Event `lagged`: data \
        `{\"skipped\": n}`, this client fell behind and missed n events. Comments keep the \
        connection alive every 15 s.",
    params(EventsQuery),
    responses(
        (status = 200, description = "The event stream.", content(
            (String = "text/event-stream", extensions(("x-events" = json!({
                "case": {"$ref": "#/components/schemas/CaseEvent"},
                "sweep": {"$ref": "#/components/schemas/SweepEvent"},
            })))),
        )),
        (status = 400, response = super::openapi::BadRequest),
        (status = 404, response = super::openapi::NotFound),
    ),
)]
async fn events(
    State(s): State<AppState>,
    q: Result<Query<EventsQuery>, QueryRejection>,
) -> Result<Sse<impl Stream<Item = Result<SseEvent, Infallible>>>, ApiError> {
    let Query(q) =
        q.map_err(|e| ApiError::new(StatusCode::BAD_REQUEST, "bad query", "query", e.body_text()))?;
    let filter = q.sweep;
    // Subscribe first, then read the current state: nothing falls between the two.
    let (rx, closed) = s.events.subscribe();
    let ids: Vec<i64> = match filter {
        Some(id) => {
            if queue::get_sweep(&s.db, id).await?.is_none() {
                return Err(ApiError::not_found("sweep", format!("no sweep {id}")));
            }
            vec![id]
        }
        None => queue::list_sweeps(&s.db)
            .await?
            .into_iter()
            .map(|r| r.id)
            .collect(),
    };
    let mut initial = Vec::new();
    for id in ids {
        if let Some(e) = sweep_event(&s.db, id, &Default::default()).await?
            && (!e.finished || filter.is_some())
        {
            initial.push(Ok(sse(&Event::Sweep(e))));
        }
    }
    let live = stream::unfold((rx, closed), move |(mut rx, mut closed)| async move {
        loop {
            let got = tokio::select! {
                r = rx.recv() => r,
                _ = until_closed(&mut closed) => return None,
            };
            let item = match got {
                Ok(e) if filter.is_none_or(|id| e.sweep_id() == id) => sse(&e),
                Ok(_) => continue,
                Err(RecvError::Lagged(n)) => SseEvent::default()
                    .event("lagged")
                    .data(format!("{{\"skipped\":{n}}}")),
                Err(RecvError::Closed) => return None,
            };
            return Some((Ok(item), (rx, closed)));
        }
    });
    Ok(Sse::new(stream::iter(initial).chain(live))
        .keep_alive(KeepAlive::new().interval(Duration::from_secs(15))))
}
