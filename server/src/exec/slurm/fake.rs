//! The Slurm executor's rounds against a cluster in memory: [`FakeCluster`] records what is
//! submitted and cancelled, lets a test say what each task does, and leaves in the shared
//! directory what `mudcrack-task.sh` would (`out/` from a real engine run, `stderr`,
//! `exit_code`). The rounds are driven one [`Machine::tick`] at a time, so nothing waits
//! on a timer but the grace period.

use std::collections::{BTreeMap, HashMap};
use std::ffi::OsString;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use serde_json::json;

use super::cli::{CliError, TaskInfo};
use super::{Machine, SlurmClient, SlurmConfig, db};
use crate::events::{Closer, Events};
use crate::queue::slurm::TaskState;
use crate::queue::{self, CaseRow, Db};
use crate::runs::ServerRun;
use crate::sweep::SweepSpec;

/// Array job ids start here, as a cluster's would not at 1.
const FIRST_JOB: i64 = 7001;

#[derive(Debug)]
struct Array {
    job: i64,
    name: String,
    dir: PathBuf,
    tasks: BTreeMap<i64, TaskInfo>,
    /// Purged by the controller: `scontrol` and `squeue` no longer know it.
    forgotten: bool,
}

#[derive(Debug, Default)]
struct Cluster {
    arrays: Vec<Array>,
    /// The next `sbatch` submits, but its answer is lost (a client timeout).
    lose_next_answer: bool,
    scancelled: Vec<(i64, i64)>,
}

/// A cluster in memory; clones share it.
#[derive(Debug, Clone, Default)]
struct FakeCluster(Arc<Mutex<Cluster>>);

fn arg<'a>(args: &'a [String], key: &str) -> &'a str {
    args.iter()
        .find_map(|a| a.strip_prefix(key))
        .unwrap_or_else(|| panic!("sbatch without {key}: {args:?}"))
}

fn info(state: &str, exit_code: Option<i64>) -> TaskInfo {
    TaskInfo {
        state: state.into(),
        exit_code,
        signal: exit_code.map(|_| 0),
        reason: None,
    }
}

impl FakeCluster {
    fn lock(&self) -> std::sync::MutexGuard<'_, Cluster> {
        self.0.lock().unwrap()
    }

    /// `(job id, job name, tasks)` of every array submitted, in order.
    fn submissions(&self) -> Vec<(i64, String, usize)> {
        let c = self.lock();
        c.arrays
            .iter()
            .map(|a| (a.job, a.name.clone(), a.tasks.len()))
            .collect()
    }

    fn last_job(&self) -> i64 {
        self.lock()
            .arrays
            .last()
            .expect("an array was submitted")
            .job
    }

    fn scancelled(&self) -> Vec<(i64, i64)> {
        self.lock().scancelled.clone()
    }

    fn task_dir(&self, job: i64, task: i64) -> PathBuf {
        let c = self.lock();
        let a = c.arrays.iter().find(|a| a.job == job).expect("known job");
        a.dir.join(task.to_string())
    }

    fn set(&self, job: i64, task: i64, state: TaskInfo) {
        let mut c = self.lock();
        let a = c
            .arrays
            .iter_mut()
            .find(|a| a.job == job)
            .expect("known job");
        assert!(a.tasks.contains_key(&task), "no task {task} in {job}");
        a.tasks.insert(task, state);
    }

    fn run(&self, job: i64, task: i64) {
        self.set(job, task, info("RUNNING", Some(0)));
    }

    fn forget(&self, job: i64) {
        let mut c = self.lock();
        c.arrays
            .iter_mut()
            .find(|a| a.job == job)
            .unwrap()
            .forgotten = true;
    }

    /// What the job script leaves when `mudcrack run` succeeds: the engine runs the task's
    /// scene, its results go to `out.tmp/` and are renamed `out/`, then `exit_code` 0.
    fn complete(&self, job: i64, task: i64) {
        let dir = self.task_dir(job, task);
        let text = std::fs::read_to_string(dir.join("scene.json")).expect("the scene is written");
        let scene = mudcrack_engine::Scene::from_json(&text).unwrap();
        let outcome = mudcrack_engine::run(&scene, &Default::default()).unwrap();
        mudcrack_store::case::write_case_dir(&dir.join("out.tmp"), &scene, &outcome).unwrap();
        std::fs::rename(dir.join("out.tmp"), dir.join("out")).unwrap();
        std::fs::write(dir.join("stderr"), "").unwrap();
        std::fs::write(dir.join("exit_code"), "0\n").unwrap();
        self.set(job, task, info("COMPLETED", Some(0)));
    }

    /// What the job script leaves when `mudcrack run` exits with `code`.
    fn fail(&self, job: i64, task: i64, code: i64, stderr: &str) {
        let dir = self.task_dir(job, task);
        assert!(dir.join("scene.json").is_file());
        std::fs::write(dir.join("stderr"), stderr).unwrap();
        std::fs::write(dir.join("exit_code"), format!("{code}\n")).unwrap();
        self.set(job, task, info("FAILED", Some(code)));
    }
}

impl SlurmClient for FakeCluster {
    async fn version(&self) -> Result<String, CliError> {
        Ok("slurm 0.0-fake".into())
    }

    async fn sbatch(&self, args: &[OsString]) -> Result<i64, CliError> {
        let args: Vec<String> = args
            .iter()
            .map(|a| a.to_string_lossy().into_owned())
            .collect();
        let name = arg(&args, "--job-name=").to_string();
        let dir = PathBuf::from(arg(&args, "--chdir="));
        // `--array=0-N%k`
        let last: i64 = arg(&args, "--array=0-")
            .split('%')
            .next()
            .unwrap()
            .parse()
            .unwrap();
        let mut c = self.lock();
        let job = FIRST_JOB + c.arrays.len() as i64;
        let tasks = (0..=last).map(|k| (k, info("PENDING", Some(0)))).collect();
        c.arrays.push(Array {
            job,
            name,
            dir,
            tasks,
            forgotten: false,
        });
        if std::mem::take(&mut c.lose_next_answer) {
            return Err(CliError::Timeout {
                program: "sbatch".into(),
            });
        }
        Ok(job)
    }

    async fn find_array(&self, name: &str) -> Result<Option<i64>, CliError> {
        let c = self.lock();
        Ok(c.arrays
            .iter()
            .find(|a| a.name == name && !a.forgotten)
            .map(|a| a.job))
    }

    async fn tasks(&self, job: i64) -> Result<HashMap<i64, TaskInfo>, CliError> {
        let c = self.lock();
        Ok(c.arrays
            .iter()
            .find(|a| a.job == job && !a.forgotten)
            .map(|a| a.tasks.clone().into_iter().collect())
            .unwrap_or_default())
    }

    async fn scancel(&self, job: i64, tasks: &[i64]) -> Result<(), CliError> {
        let mut c = self.lock();
        c.scancelled.extend(tasks.iter().map(|&t| (job, t)));
        if let Some(a) = c.arrays.iter_mut().find(|a| a.job == job) {
            for t in tasks {
                a.tasks.insert(*t, info("CANCELLED", None));
            }
        }
        Ok(())
    }
}

/// A data directory, its queue holding one sweep of `n` tiny cases, and a cluster.
struct Setup {
    dir: PathBuf,
    db: Db,
    events: Events,
    _closer: Closer,
    cluster: FakeCluster,
    cases: Vec<i64>,
}

/// Interruptions in a row after which a case is failed.
const MAX_INTERRUPTIONS: i64 = 2;

async fn setup(name: &str, n: usize, max_attempts: i64) -> Setup {
    let dir = std::env::temp_dir().join(format!("mudcrack-fake-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let db = queue::open(&dir).await.unwrap();
    // 6 mm x 3 mm dried to 25 %: about 50 particles, a fraction of a second a case.
    let factors: Vec<f64> = (0..n).map(|k| 0.5 + 0.25 * k as f64).collect();
    let spec = SweepSpec::from_value(json!({
        "name": name,
        "base": {"sample.length_mm": 6, "sample.height_mm": 3, "drying.w_final_pct": 25},
        "vary": {"base.bond_factor": factors},
        "max_attempts": max_attempts,
    }))
    .unwrap();
    let sweep = crate::sweep::create(&db, &spec, &spec.expand(10).unwrap(), 0.0)
        .await
        .unwrap();
    let cases = queue::sweep_cases(&db, sweep, None).await.unwrap();
    let cases: Vec<i64> = cases.iter().map(|c| c.id).collect();
    assert_eq!(cases.len(), n);
    let (events, closer) = Events::start(db.clone());
    Setup {
        dir,
        db,
        events,
        _closer: closer,
        cluster: FakeCluster::default(),
        cases,
    }
}

// A failed test's directory is kept, to be looked at.
impl Drop for Setup {
    fn drop(&mut self) {
        if !std::thread::panicking() {
            let _ = std::fs::remove_dir_all(&self.dir);
        }
    }
}

impl Setup {
    /// A freshly started executor on this data directory: nothing in memory from any
    /// earlier one, as after a restart of the service.
    async fn executor(&self, grace: Duration) -> Machine<FakeCluster> {
        let mut cfg = SlurmConfig::new(
            "debug".into(),
            self.dir.join("shared"),
            PathBuf::from("/opt/mudcrack/bin/mudcrack"),
        );
        cfg.grace = grace;
        Machine::prepare(
            self.db.clone(),
            cfg,
            crate::disk::DiskWatch::new(&self.dir, 0),
            Arc::new(ServerRun::start(&self.dir).unwrap()),
            MAX_INTERRUPTIONS,
            self.events.clone(),
            self.cluster.clone(),
        )
        .await
        .unwrap()
    }

    async fn case(&self, id: i64) -> CaseRow {
        queue::get_case(&self.db, id).await.unwrap().unwrap().0
    }

    /// `(status, attempts charged, interruptions)` of a case.
    async fn state(&self, id: i64) -> (String, i64, i64) {
        let c = self.case(id).await;
        (c.status.to_string(), c.attempts, c.interruptions)
    }

    /// Makes the retry backoff of the failed attempts have passed.
    async fn skip_backoff(&self) {
        sqlx::query("UPDATE jobs SET run_after = 0")
            .execute(&self.db)
            .await
            .unwrap();
    }
}

async fn tick(m: &mut Machine<FakeCluster>) {
    m.tick().await.expect("a round");
}

fn st(status: &str, attempts: i64, interruptions: i64) -> (String, i64, i64) {
    (status.to_string(), attempts, interruptions)
}

#[tokio::test]
async fn a_failing_task_is_charged_retried_and_failed_after_max_attempts() {
    let s = setup("fail", 1, 2).await;
    let case = s.cases[0];
    let mut ex = s.executor(Duration::from_secs(30)).await;
    tick(&mut ex).await;
    let first = s.cluster.last_job();
    s.cluster
        .fail(first, 0, 3, "warming up\nboom: the scene exploded\n");
    tick(&mut ex).await;
    assert_eq!(s.state(case).await, st("queued", 1, 0));
    let err = s.case(case).await.last_error.unwrap();
    assert!(
        err.contains(&format!("Slurm task {first}_0 FAILED: exit code 3"))
            && err.ends_with("stderr: warming up\nboom: the scene exploded"),
        "{err}"
    );
    // Not before its backoff.
    tick(&mut ex).await;
    assert_eq!(s.cluster.submissions().len(), 1);
    s.skip_backoff().await;
    tick(&mut ex).await;
    let second = s.cluster.last_job();
    assert_ne!(first, second, "retried as a new array");
    assert_eq!(s.state(case).await, st("queued", 2, 0));
    s.cluster.fail(second, 0, 3, "boom again");
    tick(&mut ex).await;
    assert_eq!(s.state(case).await, st("failed", 2, 0));
    s.skip_backoff().await;
    tick(&mut ex).await;
    assert_eq!(
        s.cluster.submissions().len(),
        2,
        "a failed case is not submitted"
    );
    let tasks = db::case_tasks(&s.db, case).await.unwrap();
    let seen: Vec<_> = tasks
        .iter()
        .map(|t| (t.array_job_id, t.attempt, t.state, t.exit_code))
        .collect();
    assert_eq!(
        seen,
        [
            (Some(first), 1, TaskState::Failed, Some(3)),
            (Some(second), 2, TaskState::Failed, Some(3))
        ]
    );
}

#[tokio::test]
async fn a_task_slurm_forgot_is_judged_by_its_exit_code_file_or_failed_after_the_grace() {
    let grace = Duration::from_millis(300);
    let s = setup("forgotten", 3, 1).await;
    let mut ex = s.executor(grace).await;
    tick(&mut ex).await;
    let job = s.cluster.last_job();
    assert_eq!(s.cluster.submissions()[0].2, 3);
    // Task 0 succeeded, task 1 failed, task 2 died leaving nothing; then the controller
    // purged the array.
    s.cluster.complete(job, 0);
    s.cluster.fail(job, 1, 4, "bad");
    s.cluster.run(job, 2);
    s.cluster.forget(job);
    tick(&mut ex).await;
    assert_eq!(s.state(s.cases[0]).await, st("done", 1, 0));
    let done = s.case(s.cases[0]).await;
    assert_eq!(
        done.result_dir.as_deref(),
        Some(&*format!("cases/{}", s.cases[0]))
    );
    assert!(
        s.dir
            .join("cases")
            .join(s.cases[0].to_string())
            .join("summary.json")
            .is_file()
    );
    assert_eq!(s.state(s.cases[1]).await, st("failed", 1, 0));
    let err = s.case(s.cases[1]).await.last_error.unwrap();
    assert!(
        err.starts_with(&format!("Slurm task {job}_1: exit code 4")),
        "{err}"
    );
    // No file yet: the shared filesystem may lag; within the grace the task stays open.
    assert_eq!(s.state(s.cases[2]).await.0, "queued");
    tokio::time::sleep(grace + Duration::from_millis(50)).await;
    tick(&mut ex).await;
    assert_eq!(s.state(s.cases[2]).await, st("failed", 1, 0));
    let err = s.case(s.cases[2]).await.last_error.unwrap();
    assert!(err.contains("ended without an exit status"), "{err}");
    assert_eq!(s.cluster.submissions().len(), 1);
}

#[tokio::test]
async fn a_restarted_executor_finishes_the_array_it_finds_without_submitting_again() {
    let s = setup("restart", 2, 2).await;
    let mut ex = s.executor(Duration::from_secs(30)).await;
    tick(&mut ex).await;
    let job = s.cluster.last_job();
    s.cluster.run(job, 0);
    s.cluster.run(job, 1);
    tick(&mut ex).await;
    assert_eq!(s.state(s.cases[0]).await, st("running", 1, 0));
    s.cluster.complete(job, 0);
    drop(ex);
    // The service died with task 0 over and task 1 running; a new one starts.
    let mut ex = s.executor(Duration::from_secs(30)).await;
    tick(&mut ex).await;
    assert_eq!(s.state(s.cases[0]).await, st("done", 1, 0));
    assert_eq!(s.state(s.cases[1]).await, st("running", 1, 0));
    s.cluster.complete(job, 1);
    tick(&mut ex).await;
    tick(&mut ex).await;
    for &c in &s.cases {
        assert_eq!(s.state(c).await, st("done", 1, 0), "case {c}");
        assert_eq!(db::case_tasks(&s.db, c).await.unwrap().len(), 1);
    }
    assert_eq!(s.cluster.submissions().len(), 1);
}

#[tokio::test]
async fn an_sbatch_answer_lost_is_found_by_the_arrays_name_not_submitted_twice() {
    let s = setup("lost-answer", 1, 2).await;
    let mut ex = s.executor(Duration::from_secs(30)).await;
    s.cluster.0.lock().unwrap().lose_next_answer = true;
    assert!(ex.tick().await.is_err(), "the round sees sbatch time out");
    drop(ex);
    let mut ex = s.executor(Duration::from_secs(30)).await;
    tick(&mut ex).await;
    let subs = s.cluster.submissions();
    assert_eq!(subs.len(), 1, "{subs:?}");
    let tasks = db::case_tasks(&s.db, s.cases[0]).await.unwrap();
    assert_eq!(tasks[0].array_job_id, Some(subs[0].0));
    s.cluster.complete(subs[0].0, 0);
    tick(&mut ex).await;
    assert_eq!(s.state(s.cases[0]).await, st("done", 1, 0));
}

#[tokio::test]
async fn a_case_cancelled_through_the_queue_has_its_task_scancelled_and_stays_cancelled() {
    let s = setup("cancel", 2, 2).await;
    let mut ex = s.executor(Duration::from_secs(30)).await;
    tick(&mut ex).await;
    let job = s.cluster.last_job();
    s.cluster.run(job, 0);
    s.cluster.run(job, 1);
    tick(&mut ex).await;
    assert!(
        queue::cancel_case(&s.db, s.cases[0], queue::now())
            .await
            .unwrap()
    );
    tick(&mut ex).await;
    assert_eq!(s.cluster.scancelled(), [(job, 0)]);
    // Slurm reports it cancelled (by the service's scancel): nothing more happens to it.
    tick(&mut ex).await;
    tick(&mut ex).await;
    assert_eq!(s.cluster.scancelled(), [(job, 0)], "scancelled once");
    assert_eq!(s.state(s.cases[0]).await, st("cancelled", 1, 0));
    let tasks = db::case_tasks(&s.db, s.cases[0]).await.unwrap();
    assert_eq!(tasks[0].state, TaskState::Cancelled);
    // Its neighbour in the array runs on.
    s.cluster.complete(job, 1);
    tick(&mut ex).await;
    assert_eq!(s.state(s.cases[1]).await, st("done", 1, 0));
    assert_eq!(s.state(s.cases[0]).await.0, "cancelled");
    assert_eq!(
        s.cluster.submissions().len(),
        1,
        "the cancelled case is not resubmitted"
    );
}

#[tokio::test]
async fn a_node_failure_requeues_the_case_uncharged_and_counts_an_interruption() {
    let s = setup("node-fail", 1, 1).await;
    let mut ex = s.executor(Duration::from_secs(30)).await;
    tick(&mut ex).await;
    let first = s.cluster.last_job();
    s.cluster.run(first, 0);
    tick(&mut ex).await;
    // The node died: the job script never wrote its exit_code.
    s.cluster.set(first, 0, info("NODE_FAIL", Some(0)));
    tick(&mut ex).await;
    // Back in the queue at once and submitted again in the same round, uncharged: with
    // max_attempts 1 a charged attempt would have failed it.
    let second = s.cluster.last_job();
    assert_ne!(first, second);
    assert_eq!(s.state(s.cases[0]).await, st("queued", 1, 1));
    let err = s.case(s.cases[0]).await.last_error.unwrap();
    assert!(
        err.contains("NODE_FAIL") && err.contains("not counted"),
        "{err}"
    );
    s.cluster.complete(second, 0);
    tick(&mut ex).await;
    assert_eq!(s.state(s.cases[0]).await, st("done", 1, 1));
    // MAX_INTERRUPTIONS node failures in a row fail a case.
    let s = setup("node-fails", 1, 1).await;
    let mut ex = s.executor(Duration::from_secs(30)).await;
    tick(&mut ex).await;
    for _ in 0..MAX_INTERRUPTIONS {
        s.cluster
            .set(s.cluster.last_job(), 0, info("NODE_FAIL", Some(0)));
        tick(&mut ex).await;
    }
    assert_eq!(
        s.state(s.cases[0]).await,
        st("failed", 0, MAX_INTERRUPTIONS)
    );
    assert_eq!(s.cluster.submissions().len(), MAX_INTERRUPTIONS as usize);
}

/// A tmpfs of `kib` KiB mounted at a directory, unmounted (lazily) when dropped.
struct Tmpfs(PathBuf);

impl Tmpfs {
    /// Needs root; `None` after saying why not.
    fn mount(at: &std::path::Path, kib: u64) -> Option<Tmpfs> {
        std::fs::create_dir_all(at).unwrap();
        let out = std::process::Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={kib}k"), "tmpfs"])
            .arg(at)
            .output();
        match out {
            Ok(o) if o.status.success() => Some(Tmpfs(at.to_path_buf())),
            Ok(o) => {
                let why = String::from_utf8_lossy(&o.stderr);
                eprintln!(
                    "skipped: cannot mount a tmpfs at {} ({})",
                    at.display(),
                    why.trim()
                );
                None
            }
            Err(e) => {
                eprintln!("skipped: cannot run mount ({e})");
                None
            }
        }
    }

    fn resize(&self, kib: u64) {
        let out = std::process::Command::new("mount")
            .args(["-o", &format!("remount,size={kib}k")])
            .arg(&self.0)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        let _ = std::process::Command::new("umount")
            .arg("-l")
            .arg(&self.0)
            .status();
    }
}

// The cases directory on a file system of its own, too small for a case: the completed
// task's results cannot be copied in. The task waits unsettled, its results kept, the case
// uncharged and not submitted again; once there is room the next round ingests them.
#[tokio::test]
#[ignore = "needs root to mount a tmpfs: run as root with cargo test -- --include-ignored"]
async fn a_completed_task_whose_results_find_no_room_waits_and_is_ingested_later() {
    let s = setup("ingest-full", 1, 1).await;
    // 64 KiB: a case's directory holds about 0.6 MiB. Another file system than the shared
    // directory's, so the results are copied (a rename across them is not possible).
    let Some(cases) = Tmpfs::mount(&s.dir.join("cases"), 64) else {
        return;
    };
    let mut ex = s.executor(Duration::from_secs(30)).await;
    tick(&mut ex).await;
    let job = s.cluster.last_job();
    s.cluster.complete(job, 0);
    for _ in 0..3 {
        tick(&mut ex).await;
    }
    // Still the submitted attempt (Slurm went from pending to completed): not settled, not
    // charged again, no error, no result.
    let c = s.case(s.cases[0]).await;
    assert_eq!(s.state(s.cases[0]).await, st("queued", 1, 0));
    assert_eq!((c.last_error, c.result_dir), (None, None));
    assert_eq!(db::open_arrays(&s.db).await.unwrap().len(), 1);
    assert_eq!(s.cluster.submissions().len(), 1);
    let left: Vec<_> = std::fs::read_dir(s.dir.join("cases"))
        .unwrap()
        .flatten()
        .collect();
    assert!(left.is_empty(), "the cases directory holds {left:?}");
    assert!(ex.disk.check().is_low(), "the full disk is noted");
    cases.resize(64 * 1024);
    tick(&mut ex).await;
    assert_eq!(s.state(s.cases[0]).await, st("done", 1, 0));
    let summary = s
        .dir
        .join("cases")
        .join(s.cases[0].to_string())
        .join("summary.json");
    assert!(summary.is_file());
    drop(ex);
    drop(cases);
}

#[tokio::test]
async fn start_writes_the_job_script_and_shutdown_stops_the_rounds() {
    let s = setup("start", 1, 1).await;
    let mut cfg = SlurmConfig::new(
        "debug".into(),
        s.dir.join("shared"),
        PathBuf::from("/opt/mudcrack/bin/mudcrack"),
    );
    cfg.poll = Duration::from_millis(20);
    let ex = super::SlurmExecutor::start(
        s.db.clone(),
        cfg,
        crate::disk::DiskWatch::new(&s.dir, 0),
        Arc::new(ServerRun::start(&s.dir).unwrap()),
        MAX_INTERRUPTIONS,
        s.events.clone(),
        s.cluster.clone(),
    )
    .await
    .unwrap();
    let script = std::fs::read_to_string(s.dir.join("shared/mudcrack-task.sh")).unwrap();
    assert_eq!(script, super::JOB_SCRIPT);
    let t0 = std::time::Instant::now();
    while s.cluster.submissions().is_empty() {
        assert!(t0.elapsed() < Duration::from_secs(10), "never submitted");
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    crate::exec::Executor::shutdown(Box::new(ex)).await;
    let job = s.cluster.last_job();
    s.cluster.complete(job, 0);
    tokio::time::sleep(Duration::from_millis(100)).await;
    assert_eq!(
        s.state(s.cases[0]).await.0,
        "queued",
        "no round after shutdown"
    );
}
