//! The Slurm executor end to end on a real Slurm: the single-node cluster `.ci/slurm-up.sh`
//! starts (slurmctld, slurmd and munge on loopback). Real `sbatch` arrays run the real
//! `mudcrack run` on tiny scenes; the service is real HTTP on a real SQLite file.
//!
//! They are `#[ignore]`d, so a plain `cargo test` lists them as ignored with what they need;
//! `cargo test -- --include-ignored` runs them (as `.ci/run` does, after `.ci/slurm-up.sh` has
//! started a node and set `SLURM_CONF`), and without a cluster they fail. They share one node of two CPUs, so they take turns.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use mudcrack_service::exec::ExecutorConfig;
use mudcrack_service::exec::slurm::SlurmConfig;
use mudcrack_service::serve::ServeConfig;
use serde_json::{Value, json};

mod common;
use common::*;

/// One test at a time on the node.
static NODE: tokio::sync::Mutex<()> = tokio::sync::Mutex::const_new(());

fn partition() -> String {
    std::env::var("MUDCRACK_SLURM_PARTITION").unwrap_or_else(|_| "debug".into())
}

fn slurm_config(dir: &Path) -> SlurmConfig {
    let mut c = SlurmConfig::new(
        partition(),
        dir.join("shared"),
        PathBuf::from(env!("CARGO_BIN_EXE_mudcrack")),
    );
    c.array_size = 4;
    c.throttle = 2;
    c.time_limit = "10".into();
    c.poll = Duration::from_millis(300);
    c.grace = Duration::from_secs(10);
    c
}

fn service_config(dir: &Path, slurm: SlurmConfig) -> ServeConfig {
    let mut cfg = config(dir, 1);
    cfg.executor = ExecutorConfig::Slurm(slurm);
    cfg
}

async fn case(app: &Api, id: i64) -> Value {
    let (st, v) = app.get_json(&format!("/api/cases/{id}")).await;
    assert_eq!(st, 200, "{v}");
    v
}

async fn cases(app: &Api, sweep: i64) -> Vec<Value> {
    let (st, v) = app.get_json(&format!("/api/sweeps/{sweep}/cases")).await;
    assert_eq!(st, 200, "{v}");
    v.as_array().unwrap().clone()
}

fn scontrol(job_id: &str) -> String {
    let out = std::process::Command::new("scontrol")
        .args(["show", "job", "--oneliner", job_id])
        .output()
        .expect("scontrol runs");
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// The value of `key=` in an scontrol line.
fn field<'a>(line: &'a str, key: &str) -> Option<&'a str> {
    line.split_whitespace()
        .find_map(|w| w.strip_prefix(key)?.strip_prefix('='))
}

/// A tiny sweep of `n` cases over the bond factor.
fn sweep_spec(name: &str, n: usize) -> Value {
    let values: Vec<f64> = (0..n).map(|k| 0.5 + 0.25 * k as f64).collect();
    json!({"name": name, "base": tiny_base(), "vary": {"base.bond_factor": values}})
}

/// Two bond factors, two replicates (seeds 1 and 2) of an 8 mm x 4 mm bar dried to 22 %:
/// a few seconds a case, and it breaks bonds (about six micro-cracks), so the comparison
/// with the pool compares cracks, not only intact packings.
fn cracking_spec() -> Value {
    json!({"name": "slurm vs pool",
           "base": {"sample.length_mm": 8, "sample.height_mm": 4, "drying.w_final_pct": 22},
           "vary": {"base.bond_factor": [0.5, 1.0]}, "replicates": 2})
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "needs a Slurm node: eval \"$(bash .ci/slurm-up.sh)\", then cargo test -- --include-ignored"]
async fn a_sweep_runs_as_throttled_arrays_and_equals_the_in_process_pool() {
    let _node = NODE.lock().await;
    let dir = scratch("slurm-sweep");
    let mut slurm = slurm_config(&dir);
    slurm.array_size = 3;
    let app = spawn_app(service_config(&dir, slurm)).await;
    let (_, health) = app.get_json("/api/health").await;
    assert_eq!(health["executor"], "slurm", "{health}");
    // Four cases in arrays of at most three: two arrays, each --array=0-N%2.
    let id = app.submit(cracking_spec()).await;
    let mut seen: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    let t0 = Instant::now();
    loop {
        for c in cases(&app, id).await {
            let one = case(&app, c["id"].as_i64().unwrap()).await;
            for t in one["slurm_tasks"].as_array().unwrap() {
                if let Some(job) = t["job_id"].as_str() {
                    seen.entry(job.to_string())
                        .or_default()
                        .insert(format!("{}/{}", t["state"], one["status"]));
                }
            }
        }
        let (_, s) = app.get_json(&format!("/api/sweeps/{id}")).await;
        if s["finished"] == json!(true) {
            break;
        }
        assert!(t0.elapsed() < Duration::from_secs(180), "{s}");
        tokio::time::sleep(Duration::from_millis(150)).await;
    }
    let elapsed = t0.elapsed();
    let rows = cases(&app, id).await;
    let mut arrays = BTreeSet::new();
    for r in &rows {
        assert_eq!(r["status"], "done", "{r}");
        assert_eq!(r["attempts"], json!(1), "{r}");
        let one = case(&app, r["id"].as_i64().unwrap()).await;
        let tasks = one["slurm_tasks"].as_array().unwrap();
        assert_eq!(tasks.len(), 1, "{one}");
        assert_eq!(tasks[0]["state"], "completed", "{one}");
        assert_eq!(tasks[0]["slurm_state"], "COMPLETED", "{one}");
        assert_eq!(tasks[0]["exit_code"], json!(0), "{one}");
        arrays.insert(tasks[0]["array_job_id"].as_i64().unwrap());
        // The results were moved into the data directory, none left in the shared one.
        let d = dir.join(r["result_dir"].as_str().unwrap());
        assert!(d.join("summary.json").is_file(), "{}", d.display());
    }
    assert_eq!(arrays.len(), 2, "four cases, arrays of three: {arrays:?}");
    for a in &arrays {
        // Slurm itself shows the throttle (finished arrays stay in scontrol for MinJobAge).
        let shown = scontrol(&a.to_string());
        let line = shown.lines().next().unwrap_or_default();
        assert_eq!(field(line, "ArrayTaskThrottle"), Some("2"), "{shown}");
        assert_eq!(
            field(line, "Partition"),
            Some(partition().as_str()),
            "{shown}"
        );
    }
    println!("slurm sweep: arrays {arrays:?} in {elapsed:.1?}; states seen per task: {seen:?}");
    let all: BTreeSet<&str> = seen
        .values()
        .flatten()
        .map(|s| s.split('/').next().unwrap())
        .collect();
    assert!(all.contains("\"completed\""), "{seen:?}");
    app.stop().await.unwrap();

    // The same sweep on the in-process pool: the same scenes, seeds and metrics.
    let pool_dir = scratch("slurm-sweep-pool");
    let pool = spawn_app(config(&pool_dir, 2)).await;
    let pid = pool.submit(cracking_spec()).await;
    pool.wait_finished(pid, Duration::from_secs(120)).await;
    let pool_rows = cases(&pool, pid).await;
    pool.stop().await.unwrap();
    assert_eq!(pool_rows.len(), rows.len());
    let mut cracked = false;
    for (s, p) in rows.iter().zip(&pool_rows) {
        assert_eq!(p["status"], "done", "{p}");
        assert_eq!(s["index"], p["index"]);
        assert_eq!(s["seed"], p["seed"]);
        assert_eq!(s["scene_hash"], p["scene_hash"]);
        assert_eq!(s["params"], p["params"]);
        // Every metric to the last bit (the engine is deterministic for any thread count),
        // but the wall time, which is the machine's and not the model's.
        let without_wall = |m: &Value| {
            let mut m = m.as_object().expect("metrics").clone();
            assert!(m.remove("wall_seconds").is_some(), "{m:?}");
            m
        };
        assert_eq!(
            without_wall(&s["metrics"]),
            without_wall(&p["metrics"]),
            "case {}",
            s["index"]
        );
        assert!(s["metrics"].as_object().unwrap().len() > 30);
        cracked |= s["metrics"]["microcracks_total"].as_u64().unwrap() > 0;
        assert_eq!(s["cost"]["steps"], p["cost"]["steps"]);
        println!(
            "case {}: seed {} bond_factor {} microcracks {} main cracks {} (slurm = pool)",
            s["index"],
            s["seed"],
            s["params"]["base.bond_factor"],
            s["metrics"]["microcracks_total"],
            s["metrics"]["main_cracks"]
        );
    }
    assert!(
        cracked,
        "no case broke a bond: the comparison would be weak"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "needs a Slurm node: eval \"$(bash .ci/slurm-up.sh)\", then cargo test -- --include-ignored"]
async fn a_failing_task_shows_its_exit_code_and_stderr_and_is_retried() {
    let _node = NODE.lock().await;
    let dir = scratch("slurm-fail");
    let app = spawn_app(service_config(&dir, slurm_config(&dir))).await;
    // numerics.max_steps = 100 cannot finish: `mudcrack run` exits 1 in the task.
    let id = app
        .submit(
            json!({"name": "fail", "base": tiny_base(), "max_attempts": 2,
               "vary": {"numerics.max_steps": [100, 50_000_000]}}),
        )
        .await;
    let s = app.wait_finished(id, Duration::from_secs(180)).await;
    assert_eq!(
        (s["counts"]["done"].as_i64(), s["counts"]["failed"].as_i64()),
        (Some(1), Some(1)),
        "{s}"
    );
    let rows = cases(&app, id).await;
    let failed = case(&app, rows[0]["id"].as_i64().unwrap()).await;
    assert_eq!(failed["status"], "failed", "{failed}");
    assert_eq!(failed["attempts"], json!(2), "{failed}");
    let tasks = failed["slurm_tasks"].as_array().unwrap();
    assert_eq!(tasks.len(), 2, "one task per attempt: {failed}");
    for (k, t) in tasks.iter().enumerate() {
        assert_eq!(t["attempt"], json!(k + 1), "{t}");
        assert_eq!(t["state"], "failed", "{t}");
        assert_eq!(t["slurm_state"], "FAILED", "{t}");
        assert_eq!(t["exit_code"], json!(1), "{t}");
    }
    // Two different arrays: the retry was a new submission after the backoff.
    assert_ne!(tasks[0]["array_job_id"], tasks[1]["array_job_id"]);
    let error = failed["last_error"].as_str().unwrap();
    assert!(
        error.contains("FAILED: exit code 1") && error.contains("stderr: error:"),
        "{error}"
    );
    assert!(
        error.contains("step"),
        "the engine's reason, from stderr: {error}"
    );
    println!("failed case: tasks {tasks:?}; last_error: {error}");
    let done = case(&app, rows[1]["id"].as_i64().unwrap()).await;
    assert_eq!(done["status"], "done", "{done}");
    // Calibrations run on the in-process pool only: refused here, naming why, not stored.
    let (st, v) = app.post_json("/api/calibrations", b"{}").await;
    assert_eq!((st, v["field"].as_str()), (409, Some("executor")), "{v}");
    let (_, list) = app.get_json("/api/calibrations").await;
    assert_eq!(list, json!([]));
    app.stop().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "needs a Slurm node: eval \"$(bash .ci/slurm-up.sh)\", then cargo test -- --include-ignored"]
async fn cancelling_a_running_case_cancels_its_slurm_task() {
    let _node = NODE.lock().await;
    let dir = scratch("slurm-cancel");
    let app = spawn_app(service_config(&dir, slurm_config(&dir))).await;
    // A 20 mm x 6 mm bar dried to the end takes about 15 s: long enough to catch running.
    let id = app
        .submit(json!({"name": "long", "base": {"sample.length_mm": 20, "sample.height_mm": 6}}))
        .await;
    let case_id = cases(&app, id).await[0]["id"].as_i64().unwrap();
    let t0 = Instant::now();
    let job_id = loop {
        let c = case(&app, case_id).await;
        let t = &c["slurm_tasks"][0];
        if t["state"] == "running" {
            assert_eq!(c["status"], "running", "{c}");
            break t["job_id"].as_str().unwrap().to_string();
        }
        assert!(t0.elapsed() < Duration::from_secs(60), "{c}");
        tokio::time::sleep(Duration::from_millis(100)).await;
    };
    let line = scontrol(&job_id);
    assert_eq!(field(&line, "JobState"), Some("RUNNING"), "{line}");
    let (st, v) = app
        .post_json(&format!("/api/cases/{case_id}/cancel"), b"")
        .await;
    assert_eq!(st, 200, "{v}");
    // Slurm itself says the task was cancelled, within a few polls.
    let t1 = Instant::now();
    loop {
        let line = scontrol(&job_id);
        if field(&line, "JobState") == Some("CANCELLED") {
            println!(
                "cancelled {job_id} in {:.1?}: {}",
                t1.elapsed(),
                line.trim()
            );
            break;
        }
        assert!(t1.elapsed() < Duration::from_secs(20), "{line}");
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    let c = case(&app, case_id).await;
    assert_eq!(c["status"], "cancelled", "{c}");
    assert_eq!(c["slurm_tasks"][0]["state"], "cancelled", "{c}");
    assert!(c["metrics"].is_null());
    assert!(!dir.join("cases").join(case_id.to_string()).exists());
    app.stop().await.unwrap();
}

/// Starts `mudcrack serve --executor slurm` on `dir`; returns it and a client of it.
fn spawn_slurm_binary(dir: &Path, log: &str) -> (std::process::Child, Api) {
    let log = std::fs::File::create(dir.join(log)).unwrap();
    let mut cmd = common::mudcrack_command();
    cmd.args(["serve", "--bind", "127.0.0.1:0", "--executor", "slurm"])
        .args(["--slurm-partition", &partition()])
        .arg("--shared-dir")
        .arg(dir.join("shared"))
        .args(["--slurm-array-size", "3", "--slurm-throttle", "2"])
        .args(["--slurm-time-limit", "10", "--slurm-cpus-per-task", "1"])
        .args(["--slurm-poll-secs", "0.3"])
        .arg("--data")
        .arg(dir)
        .env("RUST_LOG", "info,sqlx=warn")
        .stderr(log);
    start_binary(cmd)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "needs a Slurm node: eval \"$(bash .ci/slurm-up.sh)\", then cargo test -- --include-ignored"]
async fn killed_and_restarted_mid_sweep_every_case_is_done_once() {
    let _node = NODE.lock().await;
    let dir = scratch("slurm-kill");
    let (mut child, app) = spawn_slurm_binary(&dir, "serve-1.log");
    let id = app.submit(sweep_spec("kill", 8)).await;
    // Kill it once some, but not all, cases are done: the others pending or running in
    // Slurm, some of them finishing while no service watches.
    let t0 = Instant::now();
    loop {
        let (_, v) = app.get_json(&format!("/api/sweeps/{id}")).await;
        if v["counts"]["done"].as_i64().unwrap() >= 2 {
            assert_eq!(v["finished"], json!(false), "finished too soon: {v}");
            break;
        }
        assert!(t0.elapsed() < Duration::from_secs(120), "{v}");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
    // Let tasks end while the service is down.
    tokio::time::sleep(Duration::from_secs(3)).await;

    let (mut child, app) = spawn_slurm_binary(&dir, "serve-2.log");
    let status = app.wait_finished(id, Duration::from_secs(180)).await;
    assert_eq!(status["counts"]["done"], json!(8), "{status}");
    let rows = cases(&app, id).await;
    assert_eq!(rows.len(), 8);
    let mut jobs = BTreeSet::new();
    for r in &rows {
        assert_eq!(r["status"], "done", "{r}");
        // Computed once: one attempt, one Slurm task, its own results.
        assert_eq!(r["attempts"], json!(1), "{r}");
        assert!(r["reused_from"].is_null());
        let one = case(&app, r["id"].as_i64().unwrap()).await;
        let tasks = one["slurm_tasks"].as_array().unwrap();
        assert_eq!(tasks.len(), 1, "{one}");
        assert_eq!(tasks[0]["state"], "completed", "{one}");
        assert!(jobs.insert(tasks[0]["job_id"].as_str().unwrap().to_string()));
        let d = dir.join(r["result_dir"].as_str().unwrap());
        assert!(d.join("summary.json").is_file(), "{}", d.display());
    }
    println!("killed and restarted: 8 cases done once, by tasks {jobs:?}");
    let (_, health) = app.get_json("/api/health").await;
    assert_eq!(health["cases"], json!(8));
    child.kill().unwrap();
    child.wait().unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "needs a Slurm node: eval \"$(bash .ci/slurm-up.sh)\", then cargo test -- --include-ignored"]
async fn an_array_recorded_but_not_confirmed_is_attached_once_or_submitted() {
    let _node = NODE.lock().await;
    use mudcrack_service::queue::slurm as db;
    let dir = scratch("slurm-recover");
    let slurm = slurm_config(&dir);
    // As a service killed mid-submission leaves it: two cases claimed into two arrays; the
    // first one's sbatch ran but its job id was never stored, the second never ran sbatch.
    let store = mudcrack_service::queue::open(&dir).await.unwrap();
    let spec = mudcrack_service::sweep::SweepSpec::from_value(sweep_spec("recover", 2)).unwrap();
    let sweep = mudcrack_service::sweep::create(&store, &spec, &spec.expand(10).unwrap(), 0.0)
        .await
        .unwrap();
    let shared = slurm.shared_dir.join("arrays");
    std::fs::create_dir_all(&shared).unwrap();
    std::fs::write(
        slurm.shared_dir.join("mudcrack-task.sh"),
        mudcrack_service::exec::slurm::JOB_SCRIPT,
    )
    .unwrap();
    let now = mudcrack_service::queue::now();
    let first = shared.join(format!("recover-a-{}", std::process::id()));
    let second = shared.join(format!("recover-b-{}", std::process::id()));
    let (a, _) = db::claim_batch(&store, 1, &first.to_string_lossy(), now)
        .await
        .unwrap();
    let a = a.unwrap();
    let (b, _) = db::claim_batch(&store, 1, &second.to_string_lossy(), now)
        .await
        .unwrap();
    assert!(b.is_some());
    for (k, _, scene) in &a.tasks {
        std::fs::create_dir_all(first.join(k.to_string())).unwrap();
        std::fs::write(first.join(format!("{k}/scene.json")), scene).unwrap();
    }
    let name = first.file_name().unwrap().to_string_lossy().to_string();
    let out = std::process::Command::new("sbatch")
        .args(slurm.sbatch_args(&name, 1, &first))
        .output()
        .unwrap();
    assert!(out.status.success(), "{out:?}");
    let by_hand: i64 = String::from_utf8_lossy(&out.stdout).trim().parse().unwrap();
    store.close().await;

    let app = spawn_app(service_config(&dir, slurm)).await;
    let status = app.wait_finished(sweep, Duration::from_secs(120)).await;
    assert_eq!(status["counts"]["done"], json!(2), "{status}");
    let rows = cases(&app, sweep).await;
    let first_case = case(&app, rows[0]["id"].as_i64().unwrap()).await;
    // Attached to the array submitted by hand, not submitted again.
    assert_eq!(first_case["slurm_tasks"][0]["array_job_id"], json!(by_hand));
    assert_eq!(first_case["attempts"], json!(1));
    let listed = std::process::Command::new("squeue")
        .args(["--noheader", "--states=all", "--format=%F"])
        .arg(format!("--name=mudcrack-{name}"))
        .output()
        .unwrap();
    let ids: BTreeSet<String> = String::from_utf8_lossy(&listed.stdout)
        .lines()
        .map(|l| l.trim().to_string())
        .collect();
    assert_eq!(ids, BTreeSet::from([by_hand.to_string()]), "one array only");
    let second_case = case(&app, rows[1]["id"].as_i64().unwrap()).await;
    let t = &second_case["slurm_tasks"][0];
    assert_eq!(t["state"], "completed", "{second_case}");
    assert_ne!(t["array_job_id"], json!(by_hand));
    println!(
        "recovered: attached to {by_hand}, submitted {} for the array never sent",
        t["array_job_id"]
    );
    app.stop().await.unwrap();
}
