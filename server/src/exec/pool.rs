//! The worker pool: N OS threads, each claiming cases from the queue and running them in
//! the engine, never on the async runtime's threads. How many engine threads a case gets is
//! the [`Split`]'s: by default it follows the case's size (one core for a small case, two
//! for a full-size one, from a budget of cores the workers share: [`super::cores`]), or
//! with `serve --workers N` each worker has its share of the threads for every case.
//! Each worker has rayon pools of its own, and not one pool for all: a rayon thread that waits
//! inside one case's parallel step takes up other jobs of its pool, so in a shared pool it
//! would run other cases' whole runs nested on its stack, and the waiting case would stall
//! until they had all finished. A case's results do not depend on its thread count
//! (`engine/tests/same_bits.rs`).
//!
//! A worker writes a case's files with [`mudcrack_store::case::write_case_dir`] into a temporary
//! directory, renames it to `DIR/cases/<id>`, and only then marks the job done (fenced by its
//! lease). A heartbeat task on the runtime renews the lease while the engine runs and while
//! the results are written; when the lease is lost (the case was cancelled, or reaped) it
//! sets the engine's cancel flag.
//! On shutdown running cases are cancelled and handed back to the queue, uncounted. A
//! process that dies without a shutdown leaves its leases behind; the reaper of any live
//! run on the data directory (this one's at start) gives them back uncharged as soon as
//! the dead run's lock is free (see [`crate::runs`]).
//! Every claim, progress report and end of a case is told to [`Events`] (never blocking).
//! Between cases a worker also runs the queued calibrations ([`crate::calibration::job`]).

use std::collections::HashMap;
use std::panic::AssertUnwindSafe;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use mudcrack_engine::{Control, EngineError, Progress, Scene, Stage};

use super::cores::{CoreBudget, Cores};
use crate::disk::{self, DiskWatch, WriteFailure};
use crate::events::Events;
use crate::queue::lease::{self, JobKind};
use crate::queue::{self, Claimant, Completion, Db};
use crate::runs::{self, ServerRun};
use mudcrack_store::case::{Summary, case_dir, metrics_of};
use mudcrack_store::packings::PackingDir;

/// How the pool gives its cases engine threads.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Split {
    /// `workers` workers, each running every case on its share of the engine threads
    /// (`serve --workers N`).
    Fixed { workers: usize },
    /// One worker per engine thread. A case estimated (`crate::estimate`) at `wide_from`
    /// free particles or more runs on [`WIDE_CASE_THREADS`] of them, a smaller one on one;
    /// the workers share the threads as a budget of cores.
    BySize { wide_from: f64 },
}

impl Default for Split {
    fn default() -> Split {
        Split::BySize {
            wide_from: WIDE_FROM_PARTICLES,
        }
    }
}

/// Engine threads of a case that [`Split::BySize`] shares. Two threads dried the baseline
/// case 1.9x as fast as one (docs/PERFORMANCE.md); more than two a case were not measured.
pub const WIDE_CASE_THREADS: usize = 2;

/// The free particles from which [`Split::BySize`] runs a case on [`WIDE_CASE_THREADS`]
/// threads. Whole cases on two threads against one (2-core AMD EPYC, 2026-12-24, engine
/// 0.5.0, docs/PERFORMANCE.md): 1.56x at 6,000 particles (67.5 x 30 mm, `mudcrack run`),
/// 1.58x at 4,000 (45 x 30 mm, cases of the service) and 1.86x at 8,000 (the baseline);
/// `mudcrack bench`'s steps alone promise more (1.83x at 4,000). One case per core keeps
/// both cores busy but may leave one idle for a whole case at a sweep's end; two threads a
/// case lose 1 - s/2 of its core time, s the speed-up. Two threads win a five-case sweep
/// only where s > 5/3 (its one-per-core end idles a core for one case in three rounds),
/// which holds at the baseline and not at 6,000: hence 7,000. Below, a mixed sweep of two
/// 1,300- and two 4,000-particle cases took 152 s one per core against 184 s with the
/// 4,000 ones on two threads, and small sweeps ran 14-21 % faster one per core.
pub const WIDE_FROM_PARTICLES: f64 = 7_000.0;

/// The engine threads [`Split::BySize`] gives a case of `scene`, of `total`.
pub fn case_threads(scene: &Scene, wide_from: f64, total: usize) -> usize {
    if crate::estimate::case(scene).particles >= wide_from {
        WIDE_CASE_THREADS.min(total).max(1)
    } else {
        1
    }
}

/// How the pool runs.
#[derive(Debug, Clone)]
pub struct WorkerConfig {
    pub split: Split,
    /// Threads of the engine in all: split among the workers (each at least one), or the
    /// budget of cores they share.
    pub engine_threads: usize,
    pub data_dir: PathBuf,
    /// Lease length, s; a worker renews it every `lease_secs / 3` (at most 1 s apart).
    pub lease_secs: f64,
    /// Idle wait between claims when the queue is empty.
    pub poll: Duration,
    /// This process's server run: it names the leases and the temporaries.
    pub run: Arc<ServerRun>,
    /// Interruptions in a row after which a case is failed.
    pub max_interruptions: i64,
    /// The data directory's free space: below its floor, workers claim nothing.
    pub disk: DiskWatch,
}

/// The cancel flags of the cases running in this process, by case id: a cancel through the
/// API sets the engine's flag at once (the heartbeat would find out within a second anyway).
#[derive(Debug, Clone, Default)]
pub struct RunningCases(Arc<Mutex<HashMap<i64, Arc<AtomicBool>>>>);

impl RunningCases {
    fn insert(&self, id: i64, flag: Arc<AtomicBool>) {
        self.lock().insert(id, flag);
    }

    fn remove(&self, id: i64) {
        self.lock().remove(&id);
    }

    /// Sets the cancel flag of each of `ids` that runs here.
    pub fn cancel(&self, ids: &[i64]) {
        let map = self.lock();
        for id in ids {
            if let Some(flag) = map.get(id) {
                flag.store(true, Ordering::SeqCst);
            }
        }
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, HashMap<i64, Arc<AtomicBool>>> {
        self.0.lock().unwrap_or_else(|e| e.into_inner())
    }
}

/// The running pool.
#[derive(Debug)]
pub struct WorkerPool {
    shutdown: Arc<AtomicBool>,
    threads: Vec<std::thread::JoinHandle<()>>,
}

impl WorkerPool {
    /// Starts the split's worker threads and the reaper task on the current runtime.
    pub fn start(
        db: Db,
        cfg: WorkerConfig,
        running: RunningCases,
        events: Events,
    ) -> std::io::Result<WorkerPool> {
        let rt = tokio::runtime::Handle::current();
        let shutdown = Arc::new(AtomicBool::new(false));
        std::fs::create_dir_all(cfg.data_dir.join("cases"))?;
        let engine_threads = cfg.engine_threads.max(1);
        let shares = match cfg.split {
            Split::Fixed { workers } => thread_shares(engine_threads, workers.max(1)),
            Split::BySize { .. } => vec![1; engine_threads],
        };
        // The cores the workers share under the size split (unused under fixed shares).
        let budget = CoreBudget::new(engine_threads);
        let mut threads = Vec::new();
        for (k, &share) in shares.iter().enumerate() {
            let pool = |n: usize| {
                rayon::ThreadPoolBuilder::new()
                    .num_threads(n)
                    .thread_name(move |t| format!("mudcrack-engine-{k}.{n}.{t}"))
                    .build()
                    .map_err(std::io::Error::other)
            };
            let engine = match cfg.split {
                Split::Fixed { .. } => Threads::Fixed(pool(share)?),
                Split::BySize { wide_from } => {
                    let wide = WIDE_CASE_THREADS.min(engine_threads);
                    Threads::BySize {
                        budget: budget.clone(),
                        one: pool(1)?,
                        wide: if wide > 1 { Some(pool(wide)?) } else { None },
                        wide_from,
                    }
                }
            };
            let w = Worker {
                db: db.clone(),
                cfg: cfg.clone(),
                engine,
                rt: rt.clone(),
                slot: k,
                // Unique per process: leases of an earlier (killed) process never match.
                owner: format!("{}-w{k}", cfg.run.id()),
                shutdown: shutdown.clone(),
                running: running.clone(),
                events: events.clone(),
                last_w: Default::default(),
            };
            threads.push(
                std::thread::Builder::new()
                    .name(format!("mudcrack-worker-{k}"))
                    .spawn(move || w.run())?,
            );
        }
        let (db2, stop, lease) = (db, shutdown.clone(), cfg.lease_secs);
        let (run, max_interruptions) = (cfg.run.clone(), cfg.max_interruptions);
        let disk = cfg.disk.clone();
        let reaped = events;
        rt.spawn(async move {
            let every = Duration::from_secs_f64((lease / 4.0).clamp(0.1, 10.0));
            let mut gate = ReapGate::new(lease);
            while !stop.load(Ordering::Relaxed) {
                // A dead process's cases first, uncharged; then the expired leases of live
                // workers that stopped renewing, charged.
                match runs::recover_dead_runs(&db2, &run, max_interruptions).await {
                    Ok(ids) => ids.iter().for_each(|&id| reaped.case(id)),
                    Err(e) => tracing::error!(error = %e, "recovering dead runs' cases failed"),
                }
                let now = queue::now();
                if gate.may_reap(now, disk.check().is_low()) {
                    for kind in JobKind::ALL {
                        match lease::reap(&db2, kind, now).await {
                            Ok(ids) if ids.is_empty() => {}
                            Ok(ids) if kind == JobKind::Case => {
                                tracing::warn!(cases = ?ids, "requeued cases whose lease expired");
                                ids.iter().for_each(|&id| reaped.case(id));
                            }
                            Ok(ids) => tracing::warn!(
                                calibrations = ?ids,
                                "requeued calibrations whose lease expired"
                            ),
                            Err(e) => {
                                if disk::sqlx_is_full(&e) {
                                    disk.note_full();
                                }
                                tracing::error!(error = %e, "reaper failed");
                            }
                        }
                    }
                }
                tokio::time::sleep(every).await;
            }
        });
        match cfg.split {
            Split::Fixed { .. } => tracing::info!(
                workers = threads.len(),
                engine_threads = ?shares,
                "worker pool started"
            ),
            Split::BySize { wide_from } => tracing::info!(
                workers = threads.len(),
                wide_from_particles = wide_from,
                "worker pool started: cases of {wide_from} particles or more on {} threads, \
                 smaller ones on one",
                WIDE_CASE_THREADS.min(engine_threads)
            ),
        }
        if threads.len() > engine_threads {
            tracing::warn!(
                "more workers than engine threads: each worker runs on a thread of its own, {} \
                 in all",
                threads.len()
            );
        }
        Ok(WorkerPool { shutdown, threads })
    }

    /// Cancels running cases, hands them back to the queue and waits for the workers.
    pub async fn shutdown(self) {
        self.shutdown.store(true, Ordering::SeqCst);
        let threads = self.threads;
        let _ = tokio::task::spawn_blocking(move || {
            for t in threads {
                let _ = t.join();
            }
        })
        .await;
        tracing::info!("worker pool stopped");
    }
}

impl crate::exec::Executor for WorkerPool {
    fn kind(&self) -> crate::queue::ExecutorKind {
        crate::queue::ExecutorKind::Pool
    }

    fn concurrency(&self) -> usize {
        self.threads.len()
    }

    fn shutdown(
        self: Box<Self>,
    ) -> std::pin::Pin<Box<dyn std::future::Future<Output = ()> + Send>> {
        Box::pin(WorkerPool::shutdown(*self))
    }
}

/// A worker's engine threads.
enum Threads {
    /// Its share, for every case.
    Fixed(rayon::ThreadPool),
    /// A pool of one thread, and one of [`WIDE_CASE_THREADS`] (`None` on a one-core
    /// budget) for a case of `wide_from` particles or more: the one that matches the cores
    /// the worker holds of `budget`.
    BySize {
        budget: Arc<CoreBudget>,
        one: rayon::ThreadPool,
        wide: Option<rayon::ThreadPool>,
        wide_from: f64,
    },
}

impl Threads {
    /// The pool to run on while holding `cores` (`None` under [`Threads::Fixed`]).
    fn pool(&self, cores: Option<&Cores>) -> &rayon::ThreadPool {
        match self {
            Threads::Fixed(pool) => pool,
            Threads::BySize { one, wide, .. } => match (cores, wide) {
                (Some(c), Some(wide)) if c.count() > 1 => wide,
                _ => one,
            },
        }
    }
}

struct Worker {
    db: Db,
    cfg: WorkerConfig,
    /// The engine's threads of this worker's cases.
    engine: Threads,
    rt: tokio::runtime::Handle,
    /// The worker's number in the pool.
    slot: usize,
    owner: String,
    shutdown: Arc<AtomicBool>,
    running: RunningCases,
    events: Events,
    /// The mean water content the last run reached, %.
    last_w: std::cell::Cell<Option<f64>>,
}

impl Worker {
    fn run(self) {
        let mut waiting_for_space = false;
        while !self.shutdown.load(Ordering::SeqCst) {
            let space = self.cfg.disk.check();
            if space.is_low() {
                if !waiting_for_space {
                    tracing::warn!(
                        free_bytes = space.free_bytes,
                        floor_bytes = space.floor_bytes,
                        "the data directory is low on space: claiming nothing until it has more"
                    );
                    waiting_for_space = true;
                }
                self.idle(self.cfg.poll.max(Duration::from_secs(1)));
                continue;
            }
            if waiting_for_space {
                tracing::info!(free_bytes = space.free_bytes, "space again: claiming");
                waiting_for_space = false;
            }
            // Calibrations first: one is a handful of tensile tests that a user waits for.
            // Under the size split they run on the cores free now, two where both are (its
            // tests run in parallel); they wait for none (their lease is not renewed yet).
            let core = match &self.engine {
                Threads::Fixed(_) => None,
                Threads::BySize { budget, .. } => {
                    match budget.take_one(|| self.shutdown.load(Ordering::SeqCst)) {
                        Some(mut c) => {
                            c.try_widen(WIDE_CASE_THREADS);
                            Some(c)
                        }
                        None => continue,
                    }
                }
            };
            let lent = crate::calibration::job::Worker {
                db: &self.db,
                rt: &self.rt,
                engine: self.engine.pool(core.as_ref()),
                data_dir: &self.cfg.data_dir,
                run: self.cfg.run.id(),
                owner: &self.owner,
                lease_secs: self.cfg.lease_secs,
                shutdown: &self.shutdown,
                disk: &self.cfg.disk,
            };
            match crate::calibration::job::claim_and_run(&lent) {
                Ok(true) => continue,
                Ok(false) => {}
                Err(e) => {
                    if disk::sqlx_is_full(&e) {
                        self.cfg.disk.note_full();
                    }
                    tracing::error!(error = %e, "claiming a calibration failed");
                }
            }
            drop(core);
            // Then a case: under the size split, on the turn to claim and a core of its own.
            let (turn, cores) = match &self.engine {
                Threads::Fixed(_) => (None, None),
                Threads::BySize { budget, .. } => {
                    let turn = budget.turn();
                    match budget.take_one(|| self.shutdown.load(Ordering::SeqCst)) {
                        Some(c) => (Some(turn), Some(c)),
                        None => continue,
                    }
                }
            };
            let by = Claimant {
                run: self.cfg.run.id(),
                owner: &self.owner,
            };
            let claimed = self.rt.block_on(queue::claim(
                &self.db,
                by,
                self.cfg.lease_secs,
                queue::now(),
            ));
            match claimed {
                Ok(Some(job)) => {
                    let id = job.id;
                    self.events.claimed(id);
                    self.last_w.set(None);
                    self.run_job(job, cores, turn);
                    // Done, failed, back in the queue, or cancelled: the final state.
                    self.events.ended(id, self.last_w.get());
                }
                Ok(None) => {
                    drop((turn, cores));
                    self.idle(self.cfg.poll)
                }
                Err(e) => {
                    drop((turn, cores));
                    if disk::sqlx_is_full(&e) {
                        self.cfg.disk.note_full();
                    }
                    tracing::error!(error = %e, "claim failed");
                    self.idle(self.cfg.poll.max(Duration::from_millis(500)));
                }
            }
        }
    }

    /// Waits up to `d`, waking early on shutdown.
    fn idle(&self, d: Duration) {
        let t0 = std::time::Instant::now();
        while t0.elapsed() < d && !self.shutdown.load(Ordering::SeqCst) {
            std::thread::sleep(d.min(Duration::from_millis(50)));
        }
    }

    /// Runs a claimed case on the cores it holds (`None` under [`Threads::Fixed`]), first
    /// widened to what its size asks for; the turn to claim is given back once it holds them.
    fn run_job(
        &self,
        job: queue::Claimed,
        mut cores: Option<Cores>,
        turn: Option<std::sync::MutexGuard<'_, ()>>,
    ) {
        let id = job.id;
        let span = tracing::info_span!("case", id, attempt = job.attempts);
        let _enter = span.enter();
        // Identical scene already computed: reuse its result.
        match self
            .rt
            .block_on(queue::done_twin(&self.db, &job.scene_hash, id))
        {
            Ok(Some(twin)) => {
                // It needs no cores; the next worker may claim meanwhile.
                drop((turn, cores));
                let done = Completion {
                    result_dir: &twin.result_dir,
                    metrics: twin.metrics.as_deref().unwrap_or("{}"),
                    cost: twin.cost.as_deref().unwrap_or("{}"),
                    reused_from: Some(twin.id),
                };
                self.finish(id, &done);
                tracing::info!(
                    reused_from = twin.id,
                    "identical case already computed: reused"
                );
                return;
            }
            Ok(None) => {}
            Err(e) => tracing::warn!(error = %e, "twin lookup failed; running the case"),
        }
        let scene = match Scene::from_json(&job.scene) {
            Ok(s) => s,
            Err(e) => {
                drop((turn, cores));
                return self.fail(id, &format!("stored scene is invalid: {e}"));
            }
        };

        let cancel = Arc::new(AtomicBool::new(false));
        let progress = Arc::new(AtomicU64::new(0f64.to_bits()));
        let water = Arc::new(AtomicU64::new(f64::NAN.to_bits()));
        let finished = Arc::new(AtomicBool::new(false));
        self.running.insert(id, cancel.clone());
        let beat = self.rt.spawn(heartbeat_loop(
            self.db.clone(),
            id,
            self.owner.clone(),
            self.cfg.lease_secs,
            cancel.clone(),
            Live {
                progress: progress.clone(),
                water: water.clone(),
                events: self.events.clone(),
                disk: self.cfg.disk.clone(),
            },
            finished.clone(),
            self.shutdown.clone(),
        ));
        let stop_beat = lease::StopRenewal(finished);
        let on_progress = |p: &Progress| {
            let f = p.fraction.clamp(0.0, 1.0);
            let overall = match p.stage {
                Stage::Depositing => 0.1 * f,
                _ => 0.1 + 0.9 * f,
            };
            progress.store(overall.to_bits(), Ordering::Relaxed);
            water.store(p.w_pct.to_bits(), Ordering::Relaxed);
        };
        // The cases of a sweep that share a seed and a sample deposit once.
        let packings = PackingDir::for_run(self.cfg.data_dir.join("packings"), self.cfg.run.id());
        let ctrl = Control {
            cancel: Some(&cancel),
            progress: Some(&on_progress),
            packings: Some(&packings),
        };
        // The lease is renewed meanwhile, and a cancel or a shutdown ends the wait.
        let ready = match (&self.engine, cores.as_mut()) {
            (
                Threads::BySize {
                    wide_from, budget, ..
                },
                Some(c),
            ) => {
                let want = case_threads(&scene, *wide_from, budget.total());
                if want > c.count() {
                    tracing::debug!(cores = want, "waiting for cores");
                }
                c.widen(want, || {
                    cancel.load(Ordering::SeqCst) || self.shutdown.load(Ordering::SeqCst)
                })
            }
            _ => true,
        };
        drop(turn);
        let pool = self.engine.pool(cores.as_ref());
        if ready {
            tracing::info!(threads = pool.current_num_threads(), "running");
        }
        let result = if ready {
            std::panic::catch_unwind(AssertUnwindSafe(|| {
                pool.install(|| mudcrack_engine::run(&scene, &ctrl))
            }))
        } else {
            Ok(Err(EngineError::Cancelled))
        };
        let w = f64::from_bits(water.load(Ordering::Relaxed));
        self.last_w.set(w.is_finite().then_some(w));
        self.running.remove(id);
        // The heartbeat goes on while the results are written, so that a write that takes
        // longer than a lease does not lose a finished case. A run that ended as the service
        // began to shut down is written all the same: the lease is still held (the rename
        // checks it), and its result is kept. A write that panics fails the case, and the
        // heartbeat stops either way.
        let rel = case_dir(id);
        let shutting_down = self.shutdown.load(Ordering::SeqCst);
        let written = match &result {
            Ok(Ok(outcome)) if shutting_down || !cancel.load(Ordering::SeqCst) => {
                Some(std::panic::catch_unwind(AssertUnwindSafe(|| {
                    self.write_results(pool, id, &rel, &scene, outcome, &progress)
                })))
            }
            _ => None,
        };
        drop(stop_beat);
        let _ = self.rt.block_on(beat);

        match result {
            Err(_) => self.fail(id, "the engine panicked"),
            Ok(Err(EngineError::Cancelled)) => {
                if self.shutdown.load(Ordering::SeqCst) {
                    let released = self.rt.block_on(lease::release(
                        &self.db,
                        JobKind::Case,
                        id,
                        &self.owner,
                        None,
                    ));
                    match released {
                        Ok(_) => tracing::info!("shutting down: case back in the queue"),
                        Err(e) => tracing::error!(error = %e, "cannot release the case"),
                    }
                } else {
                    tracing::info!("cancelled (or lease lost): nothing written");
                }
            }
            Ok(Err(e)) => self.fail(id, &e.to_string()),
            Ok(Ok(_)) => match written {
                None => {
                    tracing::info!("cancelled (or lease lost) as the run ended: nothing written")
                }
                Some(Err(_)) => self.fail(id, "writing the results panicked"),
                Some(Ok(Ok(None))) => {
                    tracing::warn!("lease lost before the rename: results discarded")
                }
                Some(Ok(Ok(Some(summary)))) => {
                    let (metrics, cost) = metrics_of(&summary);
                    let done = Completion {
                        result_dir: &rel,
                        metrics: &metrics.to_string(),
                        cost: &cost.to_string(),
                        reused_from: None,
                    };
                    self.finish(id, &done);
                }
                Some(Ok(Err(e))) if e.disk_full => self.give_back(id, &e.text),
                Some(Ok(Err(e))) => self.fail(id, &format!("cannot write results: {}", e.text)),
            },
        }
    }

    /// Writes a finished case's directory `rel`, fenced by its lease: `None` if the lease
    /// was lost before the rename (nothing kept). A renewal the full database cannot take
    /// waits for room: the lease is not lost, and the results are kept.
    fn write_results(
        &self,
        pool: &rayon::ThreadPool,
        id: i64,
        rel: &str,
        scene: &Scene,
        outcome: &mudcrack_engine::Outcome,
        progress: &AtomicU64,
    ) -> Result<Option<Summary>, WriteFailure> {
        let still_mine = || {
            let p = f64::from_bits(progress.load(Ordering::Relaxed));
            let lease = self.cfg.lease_secs;
            let renewed = self.while_disk_full(|| {
                lease::renew(
                    &self.db,
                    JobKind::Case,
                    id,
                    &self.owner,
                    lease,
                    queue::now(),
                    Some(p),
                )
            });
            matches!(renewed, Ok(true))
        };
        let tmp = runs::temporary_name(&format!("{id}.w{}", self.slot), self.cfg.run.id());
        write_dir(
            pool,
            &self.cfg.data_dir,
            rel,
            &tmp,
            scene,
            outcome,
            still_mine,
        )
    }

    fn finish(&self, id: i64, done: &Completion<'_>) {
        let completed =
            self.while_disk_full(|| queue::complete(&self.db, id, &self.owner, done, queue::now()));
        match completed {
            Ok(true) => {
                self.cfg.disk.note_room();
                tracing::info!("done");
            }
            Ok(false) => tracing::warn!("lease lost before completion: result not recorded"),
            Err(e) => tracing::error!(error = %e, "cannot record completion"),
        }
    }

    fn fail(&self, id: i64, error: &str) {
        tracing::warn!(error, "case failed");
        let failed =
            self.while_disk_full(|| queue::fail(&self.db, id, &self.owner, error, queue::now()));
        match failed {
            Ok(true) => {}
            Ok(false) => tracing::warn!("lease lost: failure not recorded"),
            Err(e) => tracing::error!(error = %e, "cannot record failure"),
        }
    }

    /// The case's results could not be written for want of space: back to the queue, the
    /// attempt not charged (its temporary directory is already gone).
    fn give_back(&self, id: i64, error: &str) {
        self.cfg.disk.note_no_room();
        tracing::warn!(
            error,
            "the disk is full: case back in the queue, attempt not charged"
        );
        let reason = format!("the disk was full ({error}): given back, not counted as an attempt");
        let released = self.while_disk_full(|| {
            lease::release(&self.db, JobKind::Case, id, &self.owner, Some(&reason))
        });
        match released {
            Ok(true) => {}
            Ok(false) => tracing::warn!("lease lost before the case was given back"),
            Err(e) => tracing::error!(error = %e, "cannot give the case back"),
        }
    }

    /// `op`, tried again every second while the database says the disk is full, until it
    /// is written or the service shuts down: so a full disk ends no case in a wrong state
    /// (the reaper waits while space is low, so the lease is not taken meanwhile). Other
    /// errors are returned at once.
    fn while_disk_full<T, F>(&self, op: impl Fn() -> F) -> Result<T, sqlx::Error>
    where
        F: std::future::Future<Output = Result<T, sqlx::Error>>,
    {
        let mut told = false;
        loop {
            match self.rt.block_on(op()) {
                Err(e) if disk::sqlx_is_full(&e) && !self.shutdown.load(Ordering::SeqCst) => {
                    self.cfg.disk.note_full();
                    if !told {
                        tracing::warn!(error = %e, "the database's disk is full: waiting for space");
                        told = true;
                    }
                    self.idle(Duration::from_secs(1));
                }
                other => return other,
            }
        }
    }
}

/// Says when the reaper may requeue expired leases. A lease expires when its worker stopped
/// renewing it, but also when the whole process was stopped (SIGSTOP, a suspended laptop, a
/// paused VM): then its own workers' leases ran out while none of its threads could run, and
/// on resume the reaper may wake before the heartbeats. A round that comes more than a lease
/// after the one before shows such a stall (the rounds are a quarter lease apart); the reaper
/// then waits one lease, in which every live worker renews (a worker renews every third of
/// a lease), so that only the leases of workers that are really stuck are reaped.
#[derive(Debug)]
struct ReapGate {
    lease: f64,
    last_round: Option<f64>,
    hold_until: f64,
}

impl ReapGate {
    fn new(lease: f64) -> ReapGate {
        ReapGate {
            lease,
            last_round: None,
            hold_until: f64::NEG_INFINITY,
        }
    }

    /// Whether a round at wall-clock time `now` (s) may reap. While the data directory is
    /// low on space (`disk_low`) heartbeats may fail to be written, so nothing is reaped then,
    /// nor for one lease after.
    fn may_reap(&mut self, now: f64, disk_low: bool) -> bool {
        let gap = self.last_round.map_or(0.0, |last| now - last);
        if gap > self.lease {
            tracing::warn!(
                stalled_secs = gap,
                "the process was stopped for longer than a lease: reaping waits one lease"
            );
            self.hold_until = now + self.lease;
        }
        if disk_low {
            self.hold_until = self.hold_until.max(now + self.lease);
        }
        self.last_round = Some(now);
        now >= self.hold_until
    }
}

/// A running case's live progress, for the heartbeat and the events.
struct Live {
    progress: Arc<AtomicU64>,
    water: Arc<AtomicU64>,
    events: Events,
    /// A heartbeat that finds the disk full says so here (the reaper then waits).
    disk: DiskWatch,
}

/// Live progress events of a running case: at most this often.
const PROGRESS_EVERY: f64 = 0.25;

#[allow(clippy::too_many_arguments)]
async fn heartbeat_loop(
    db: Db,
    id: i64,
    owner: String,
    lease_secs: f64,
    cancel: Arc<AtomicBool>,
    live: Live,
    finished: Arc<AtomicBool>,
    shutdown: Arc<AtomicBool>,
) {
    // At least once a second: progress stays fresh and a cancel reaches the engine quickly.
    let every = (lease_secs / 3.0).clamp(0.05, 1.0);
    let tick = Duration::from_millis(50);
    let mut since = 0.0;
    let (mut since_event, mut sent) = (0.0, 0.0);
    while !finished.load(Ordering::SeqCst) {
        if shutdown.load(Ordering::SeqCst) {
            cancel.store(true, Ordering::SeqCst);
        }
        tokio::time::sleep(tick).await;
        since += tick.as_secs_f64();
        since_event += tick.as_secs_f64();
        let p = f64::from_bits(live.progress.load(Ordering::Relaxed));
        if since_event >= PROGRESS_EVERY && p != sent {
            let w = f64::from_bits(live.water.load(Ordering::Relaxed));
            live.events.progress(id, p, w.is_finite().then_some(w));
            (since_event, sent) = (0.0, p);
        }
        if since < every {
            continue;
        }
        since = 0.0;
        let renewed = lease::renew(
            &db,
            JobKind::Case,
            id,
            &owner,
            lease_secs,
            queue::now(),
            Some(p),
        );
        match renewed.await {
            Ok(true) => {}
            Ok(false) => {
                tracing::info!(id, "lease lost (cancelled or reaped): stopping the engine");
                cancel.store(true, Ordering::SeqCst);
                return;
            }
            Err(e) => {
                if disk::sqlx_is_full(&e) {
                    live.disk.note_full();
                }
                tracing::warn!(id, error = %e, "heartbeat failed");
            }
        }
    }
}

/// The engine threads of each of `workers` workers: `engine_threads` split as evenly as it
/// goes, at least one each.
fn thread_shares(engine_threads: usize, workers: usize) -> Vec<usize> {
    (0..workers)
        .map(|k| (engine_threads / workers + usize::from(k < engine_threads % workers)).max(1))
        .collect()
}

/// Writes the case directory under a temporary name and renames it to `data/rel` if
/// `still_mine()` (the lease is still held) after the write; `None` if not (nothing kept).
/// The files are drawn and written on the worker's engine pool (`pool`), not on rayon's global
/// pool.
fn write_dir(
    pool: &rayon::ThreadPool,
    data: &Path,
    rel: &str,
    tmp_name: &str,
    scene: &Scene,
    outcome: &mudcrack_engine::Outcome,
    still_mine: impl Fn() -> bool,
) -> Result<Option<Summary>, WriteFailure> {
    let target = data.join(rel);
    let tmp = target.with_file_name(tmp_name);
    let _ = std::fs::remove_dir_all(&tmp);
    let summary = match pool.install(|| mudcrack_store::case::write_case_dir(&tmp, scene, outcome))
    {
        Ok(s) => s,
        Err(e) => {
            let _ = std::fs::remove_dir_all(&tmp);
            return Err(WriteFailure::of_results(&e));
        }
    };
    if !still_mine() {
        let _ = std::fs::remove_dir_all(&tmp);
        return Ok(None);
    }
    // A directory left by an attempt that never completed is replaced.
    let placed = match std::fs::remove_dir_all(&target) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => Err(e),
        _ => std::fs::rename(&tmp, &target),
    };
    if let Err(e) = placed {
        let _ = std::fs::remove_dir_all(&tmp);
        return Err(WriteFailure::io(e.to_string(), &e));
    }
    Ok(Some(summary))
}

#[cfg(test)]
mod tests {
    use super::ReapGate;

    #[test]
    fn full_size_cases_run_on_two_threads_and_small_ones_on_one() {
        use super::{WIDE_FROM_PARTICLES, case_threads};
        use mudcrack_engine::Scene;
        // The baseline (90 x 30 mm, about 8,000 particles) and a small bar (10 x 3 mm,
        // about 90).
        let baseline = Scene::default();
        let mut bar = Scene::default();
        bar.sample.length_mm = 10.0;
        bar.sample.height_mm = 3.0;
        assert_eq!(case_threads(&baseline, WIDE_FROM_PARTICLES, 2), 2);
        assert_eq!(case_threads(&bar, WIDE_FROM_PARTICLES, 2), 1);
        // Never more than the pool has, and two at most where more were not measured.
        assert_eq!(case_threads(&baseline, WIDE_FROM_PARTICLES, 1), 1);
        assert_eq!(case_threads(&baseline, WIDE_FROM_PARTICLES, 8), 2);
        // A quarter of the baseline (about 2,000 particles) and three quarters (about 6,000)
        // are below the threshold.
        for length_mm in [22.5, 67.5] {
            let mut part = Scene::default();
            part.sample.length_mm = length_mm;
            assert_eq!(
                case_threads(&part, WIDE_FROM_PARTICLES, 2),
                1,
                "{length_mm} mm"
            );
        }
    }

    #[test]
    fn engine_threads_are_split_among_the_workers() {
        assert_eq!(super::thread_shares(2, 2), vec![1, 1]);
        assert_eq!(super::thread_shares(3, 2), vec![2, 1]);
        assert_eq!(super::thread_shares(4, 1), vec![4]);
        // Fewer threads than workers: one each all the same.
        assert_eq!(super::thread_shares(1, 2), vec![1, 1]);
    }

    #[test]
    fn the_reaper_waits_one_lease_after_the_process_was_stopped() {
        let mut gate = ReapGate::new(2.0);
        // Rounds a quarter lease apart reap.
        assert!(gate.may_reap(100.0, false));
        assert!(gate.may_reap(100.5, false));
        assert!(gate.may_reap(101.0, false));
        // Stopped for 5 s (more than the lease): the next lease (to 108) is left to the
        // heartbeats, then reaping goes on.
        assert!(!gate.may_reap(106.0, false));
        assert!(!gate.may_reap(106.5, false));
        assert!(!gate.may_reap(107.9, false));
        assert!(gate.may_reap(108.0, false));
        // A gap of exactly a lease is not a stall.
        assert!(gate.may_reap(110.0, false));
    }

    #[test]
    fn the_reaper_waits_while_the_disk_is_low_and_one_lease_after() {
        let mut gate = ReapGate::new(2.0);
        assert!(gate.may_reap(100.0, false));
        assert!(!gate.may_reap(100.5, true));
        assert!(!gate.may_reap(101.0, true));
        // Space again at 101.5: heartbeats get a lease (to 103) to be written first.
        assert!(!gate.may_reap(101.5, false));
        assert!(!gate.may_reap(102.9, false));
        assert!(gate.may_reap(103.0, false));
    }
}
