//! Live progress of cases and sweeps, for `GET /api/events`.
//!
//! Workers and API handlers report that something changed ([`Events::case`],
//! [`Events::sweep`]): a non-blocking send to an unbounded channel, so a worker never waits
//! on a client. One hub task drains that channel, coalesces what arrived together (about ten
//! batches a second at most), reads the committed state from the database and broadcasts
//! [`Event`]s on a bounded `tokio::sync::broadcast` channel. A slow subscriber that falls more
//! than [`CAPACITY`] events behind skips the ones it missed (it is told how many) and never
//! holds anyone back. With no subscriber the hub reads nothing.

use std::collections::{BTreeSet, HashMap};
use std::time::Duration;

use serde::Serialize;
use tokio::sync::{broadcast, mpsc, watch};
use utoipa::ToSchema;

use crate::queue::{self, CaseStatus, Db, StatusCounts};

/// Events a subscriber may fall behind by before it skips.
pub const CAPACITY: usize = 1024;

// A case's state: sent when a worker claims it, as its progress moves, and when it ends
// (done, failed, back in the queue, cancelled).
#[derive(Debug, Clone, Serialize, PartialEq, ToSchema)]
pub struct CaseEvent {
    pub id: i64,
    pub sweep_id: i64,
    pub status: CaseStatus,
    // Fraction done.
    #[schema(minimum = 0, maximum = 1)]
    pub progress: f64,
    /// Mean water content the engine has reached, %.
    // Null when not known here.
    #[schema(required = true)]
    pub w: Option<f64>,
}

// A sweep's state: sent after any of its cases changed, and after bulk changes (created,
// cancelled, failed cases re-queued).
#[derive(Debug, Clone, Serialize, PartialEq, ToSchema)]
pub struct SweepEvent {
    pub id: i64,
    pub counts: StatusCounts,
    pub case_count: i64,
    // Fraction of the sweep done (running cases count by their progress).
    #[schema(minimum = 0, maximum = 1)]
    pub progress: f64,
    // No case is queued or running.
    pub finished: bool,
}

/// What subscribers receive.
#[derive(Debug, Clone, PartialEq)]
pub enum Event {
    Case(CaseEvent),
    Sweep(SweepEvent),
}

impl Event {
    /// The SSE event name.
    pub fn name(&self) -> &'static str {
        match self {
            Event::Case(_) => "case",
            Event::Sweep(_) => "sweep",
        }
    }

    pub fn sweep_id(&self) -> i64 {
        match self {
            Event::Case(c) => c.sweep_id,
            Event::Sweep(s) => s.id,
        }
    }

    pub fn json(&self) -> String {
        let v = match self {
            Event::Case(c) => serde_json::to_string(c),
            Event::Sweep(s) => serde_json::to_string(s),
        };
        v.unwrap_or_else(|_| "{}".into())
    }
}

#[derive(Debug, Clone, PartialEq)]
enum Change {
    /// A case changed: to `status` when the sender knows it (else read from the database);
    /// a worker also says its live progress and water content.
    Case {
        id: i64,
        status: Option<CaseStatus>,
        progress: Option<f64>,
        w: Option<f64>,
    },
    Sweep(i64),
}

impl Change {
    /// A progress report of a running case, no change of state.
    fn is_live(&self) -> bool {
        matches!(
            self,
            Change::Case {
                status: None,
                progress: Some(_),
                ..
            }
        )
    }
}

/// The sending side, cloned into every worker and handler.
#[derive(Debug, Clone)]
pub struct Events {
    tx: broadcast::Sender<Event>,
    changes: mpsc::UnboundedSender<Change>,
    closed: watch::Receiver<bool>,
}

/// Ends the subscribers' streams (so a graceful shutdown is not held open by them).
#[derive(Debug)]
pub struct Closer(watch::Sender<bool>);

impl Closer {
    pub fn close(&self) {
        self.0.send_replace(true);
    }
}

impl Events {
    /// Starts the hub task on the current runtime.
    pub fn start(db: Db) -> (Events, Closer) {
        let (tx, _) = broadcast::channel(CAPACITY);
        let (changes, rx) = mpsc::unbounded_channel();
        let (close, closed) = watch::channel(false);
        tokio::spawn(hub(db, rx, tx.clone(), closed.clone()));
        (
            Events {
                tx,
                changes,
                closed,
            },
            Closer(close),
        )
    }

    /// Case `id` changed state (read from the database).
    pub fn case(&self, id: i64) {
        self.send(Change::Case {
            id,
            status: None,
            progress: None,
            w: None,
        });
    }

    /// A worker claimed case `id`.
    pub fn claimed(&self, id: i64) {
        self.send(Change::Case {
            id,
            status: Some(CaseStatus::Running),
            progress: Some(0.0),
            w: None,
        });
    }

    /// Case `id` runs here: its live progress (0-1) and mean water content (%).
    pub fn progress(&self, id: i64, progress: f64, w: Option<f64>) {
        self.send(Change::Case {
            id,
            status: None,
            progress: Some(progress),
            w,
        });
    }

    /// Case `id` ran here and changed state (read from the database); `w`: the water
    /// content it reached.
    pub fn ended(&self, id: i64, w: Option<f64>) {
        self.send(Change::Case {
            id,
            status: None,
            progress: None,
            w,
        });
    }

    fn send(&self, c: Change) {
        // Fails only when the hub has stopped (the service is shutting down).
        let _ = self.changes.send(c);
    }

    /// Many cases of sweep `id` changed at once: one sweep event.
    pub fn sweep(&self, id: i64) {
        let _ = self.changes.send(Change::Sweep(id));
    }

    /// A new subscription, and a flag that turns true when the service stops.
    pub fn subscribe(&self) -> (broadcast::Receiver<Event>, watch::Receiver<bool>) {
        (self.tx.subscribe(), self.closed.clone())
    }
}

/// Resolves when the service stops (the flag turns true, or its sender is gone).
pub async fn until_closed(closed: &mut watch::Receiver<bool>) {
    let _ = closed.wait_for(|&c| c).await;
}

async fn hub(
    db: Db,
    mut rx: mpsc::UnboundedReceiver<Change>,
    tx: broadcast::Sender<Event>,
    mut closed: watch::Receiver<bool>,
) {
    // Live progress of the running cases reported, by case id: sweep events count it.
    let mut live = HashMap::new();
    loop {
        let first = tokio::select! {
            c = rx.recv() => c,
            _ = until_closed(&mut closed) => None,
        };
        let Some(first) = first else { return };
        // Progress reports of a case in a row are merged (the last wins); changes of
        // state are all kept, in order.
        let mut batch = vec![first];
        while let Ok(c) = rx.try_recv() {
            let merge = matches!(
                (batch.last(), &c),
                (Some(last @ Change::Case { id: a, .. }), Change::Case { id: b, .. })
                    if a == b && last.is_live() && c.is_live()
            );
            if merge && let Some(last) = batch.last_mut() {
                *last = c;
            } else {
                batch.push(c);
            }
        }
        if tx.receiver_count() == 0 {
            live.clear();
        } else if let Err(e) = publish(&db, &tx, batch, &mut live).await {
            tracing::warn!(error = %e, "cannot publish events");
        }
        // Coalesce whatever arrives meanwhile into the next batch.
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

async fn publish(
    db: &Db,
    tx: &broadcast::Sender<Event>,
    batch: Vec<Change>,
    live_progress: &mut HashMap<i64, f64>,
) -> Result<(), sqlx::Error> {
    let mut sweeps = BTreeSet::new();
    for c in batch {
        let (id, known, live, w) = match c {
            Change::Case {
                id,
                status,
                progress,
                w,
            } => (id, status, progress, w),
            Change::Sweep(id) => {
                sweeps.insert(id);
                continue;
            }
        };
        let Some(queue::CaseBrief {
            sweep_id,
            status: stored_status,
            progress: stored,
        }) = queue::case_brief(db, id).await?
        else {
            continue;
        };
        let status = known.unwrap_or(stored_status);
        // A running case's live progress is fresher than the last heartbeat's.
        let progress = match (status, live) {
            (CaseStatus::Running, Some(p)) => p,
            _ => stored,
        };
        if status == CaseStatus::Running {
            live_progress.insert(id, progress);
        } else {
            live_progress.remove(&id);
        }
        let _ = tx.send(Event::Case(CaseEvent {
            id,
            sweep_id,
            status,
            progress,
            w,
        }));
        sweeps.insert(sweep_id);
    }
    for id in sweeps {
        if let Some(e) = sweep_event(db, id, live_progress).await? {
            let _ = tx.send(Event::Sweep(e));
        }
    }
    Ok(())
}

/// The current state of sweep `id`, as its event shows it; `live`: progress of running
/// cases fresher than their last heartbeat's, by case id.
pub async fn sweep_event(
    db: &Db,
    id: i64,
    live: &HashMap<i64, f64>,
) -> Result<Option<SweepEvent>, sqlx::Error> {
    let Some(sweep) = queue::get_sweep(db, id).await? else {
        return Ok(None);
    };
    let (counts, running) = queue::sweep_tally(db, id).await?;
    let running_progress = running
        .into_iter()
        .map(|(case, p)| live.get(&case).map_or(p, |&l| l.max(p)))
        .sum();
    Ok(Some(SweepEvent {
        id,
        progress: queue::sweep_progress(&counts, running_progress, sweep.case_count),
        finished: counts.queued + counts.running == 0,
        counts,
        case_count: sweep.case_count,
    }))
}
