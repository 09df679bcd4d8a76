//! Crash recovery end to end: the real binary killed with SIGKILL at random moments and
//! restarted on the same data directory, and a cases directory that cannot be written.
//! A killed process's cases go back to the queue at start-up, uncharged, without waiting
//! for their leases (which are made far longer than the test here); what it left half
//! written is removed; the SQLite file stays sound.

use std::collections::BTreeSet;
use std::path::Path;
use std::process::Child;
use std::time::Duration;

use serde_json::{Value, json};

mod common;
use common::*;

/// Kills of the server during the sweep.
const KILLS: usize = 8;

/// A 15 mm x 5 mm bar dried to 22 %: about a second a case on one core, long enough for a
/// kill to land in the middle of one.
fn second_long_base() -> Value {
    json!({"sample.length_mm": 15, "sample.height_mm": 5, "drying.w_final_pct": 22})
}

/// The binary on port 0 with two workers and a lease of ten minutes: a case that only the
/// lease's expiry could recover would stall the test far past its limit. The kills come
/// faster than the first cases (which deposit the packings) can finish, so one case may be
/// cut by every kill: `--max-interruptions` is above the kill count here, and its own limit
/// is tested in `queue`'s unit tests.
fn spawn(dir: &Path) -> (Server, Api) {
    let log = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(dir.with_extension("log"))
        .unwrap();
    let mut cmd = common::mudcrack_command();
    cmd.args(["serve", "--bind", "127.0.0.1:0", "--workers", "2"])
        .args(["--lease-secs", "600"])
        .args(["--max-interruptions", &(KILLS + 1).to_string()])
        .arg("--data")
        .arg(dir)
        .env("RUST_LOG", "warn")
        .stderr(log);
    let (child, app) = start_binary(cmd);
    (Server(child), app)
}

/// The server process, killed when dropped, so a failing assertion leaves no server behind.
struct Server(Child);

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// xorshift64: the kill moments are pseudo-random, and the same on every run.
fn uniform(state: &mut u64) -> f64 {
    *state ^= *state << 13;
    *state ^= *state >> 7;
    *state ^= *state << 17;
    (*state >> 11) as f64 / (1u64 << 53) as f64
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn killed_at_random_moments_every_case_is_done_once_and_no_attempt_is_charged() {
    let dir = scratch("kill-random");
    let (mut child, mut app) = spawn(&dir);
    // 4 x 3 points x 2 seeds: 24 distinct scenes, so no result is reused.
    let spec = json!({"name": "kills", "base": second_long_base(), "replicates": 2,
                      "vary": {"base.bond_factor": [0.5, 1.0, 2.0, 4.0],
                               "drying.alpha": [0.8, 1.0, 1.2]}});
    let id = app.submit(spec).await;
    let mut rng = 0x2545_f491_4f6c_dd1d_u64;
    for kill in 0..KILLS {
        let wait = 0.3 + 2.2 * uniform(&mut rng);
        tokio::time::sleep(Duration::from_secs_f64(wait)).await;
        let (_, v) = app.get_json(&format!("/api/sweeps/{id}")).await;
        assert_eq!(
            v["finished"],
            json!(false),
            "the sweep finished after {kill} kills: its cases are too short to be cut"
        );
        drop(child); // SIGKILL: no shutdown, no release of leases
        (child, app) = spawn(&dir);
    }
    let status = app.wait_finished(id, Duration::from_secs(300)).await;
    assert_eq!(status["counts"]["done"], json!(24), "{status}");
    let (_, rows) = app.get_json(&format!("/api/sweeps/{id}/cases")).await;
    let rows = rows.as_array().unwrap();
    let idx: BTreeSet<i64> = rows.iter().map(|r| r["index"].as_i64().unwrap()).collect();
    assert_eq!(idx.len(), 24, "no case twice");
    let mut interruptions = 0;
    for r in rows {
        assert_eq!(r["status"], "done", "{r}");
        // Done by the one attempt that ran to its end: no kill was charged.
        assert_eq!(r["attempts"], json!(1), "{r}");
        assert!(r["reused_from"].is_null(), "{r}");
        let own = format!("cases/{}", r["id"]);
        assert_eq!(r["result_dir"], json!(own), "{r}");
        assert!(dir.join(&own).join("summary.json").is_file(), "{own}");
        interruptions += r["interruptions"].as_i64().unwrap();
        let (_, case) = app.get_json(&format!("/api/cases/{}", r["id"])).await;
        assert_eq!(case["interruptions"], r["interruptions"], "{case}");
    }
    // Each kill stopped the cases running then (two workers); some at least were cut.
    assert!(
        interruptions >= (KILLS / 2) as i64,
        "only {interruptions} interruptions in {KILLS} kills"
    );
    let term = std::process::Command::new("kill")
        .args(["-TERM", &child.0.id().to_string()])
        .status()
        .unwrap();
    assert!(term.success());
    assert!(child.0.wait().unwrap().success());
    for sub in ["cases", "packings"] {
        let left = temporaries(&dir.join(sub));
        assert!(left.is_empty(), "{sub}/ still holds {left:?}");
    }
    assert_eq!(integrity_check(&dir).await, "ok");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_unwritable_cases_directory_fails_the_case_with_the_os_error_and_nothing_else() {
    let dir = scratch("unwritable");
    let app = spawn_app(config(&dir, 1)).await;
    // Mode bits do not stop root (CI runs as root): a file where the directory should be
    // makes every write below it fail with ENOTDIR, as a read-only mount or a full disk
    // makes them fail with their own error.
    std::fs::remove_dir_all(dir.join("cases")).unwrap();
    std::fs::write(dir.join("cases"), b"not a directory").unwrap();
    let id = app
        .submit(json!({"name": "ro", "base": tiny_base(), "max_attempts": 1}))
        .await;
    let status = app.wait_finished(id, Duration::from_secs(120)).await;
    assert_eq!(status["counts"]["failed"], json!(1), "{status}");
    let (_, rows) = app.get_json(&format!("/api/sweeps/{id}/cases")).await;
    let error = rows[0]["last_error"].as_str().unwrap().to_string();
    assert!(
        error.starts_with("cannot write results") && error.contains("os error"),
        "{error}"
    );
    // The service is up and answering, and the database took no harm.
    let (st, health) = app.get_json("/api/health").await;
    assert_eq!(st, 200, "{health}");
    assert_eq!(integrity_check(&dir).await, "ok");
    // Once the directory is back, the failed case runs to done.
    std::fs::remove_file(dir.join("cases")).unwrap();
    std::fs::create_dir(dir.join("cases")).unwrap();
    let (st, v) = app
        .post_json(&format!("/api/sweeps/{id}/retry-failed"), b"")
        .await;
    assert_eq!(st, 200, "{v}");
    let status = app.wait_finished(id, Duration::from_secs(120)).await;
    assert_eq!(status["counts"]["done"], json!(1), "{status}");
    app.stop().await.unwrap();
}

/// Stops the whole process with `signal` (`-STOP`, `-CONT`).
fn signal(child: &Child, signal: &str) {
    let st = std::process::Command::new("kill")
        .args([signal, &child.id().to_string()])
        .status()
        .unwrap();
    assert!(st.success(), "kill {signal}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_process_stopped_longer_than_its_lease_does_not_charge_its_own_running_cases() {
    // SIGSTOP (a suspended laptop, a paused VM) for 2.5 leases: on resume every lease of the
    // process's own live workers has expired. Its reaper must not take them for hung
    // workers (which charges an attempt, and fails the case after three such pauses).
    let dir = scratch("sigstop");
    let mut cmd = common::mudcrack_command();
    cmd.args(["serve", "--bind", "127.0.0.1:0", "--workers", "1"])
        // As in `service.rs`: short, but long enough that a heartbeat delayed on a loaded
        // 2-core machine does not lose the lease by itself.
        .args(["--lease-secs", "3"])
        .arg("--data")
        .arg(&dir)
        .env("RUST_LOG", "warn")
        .stderr(std::process::Stdio::null());
    let (child, app) = start_binary(cmd);
    let child = Server(child);
    let spec = json!({"name": "stops", "base": second_long_base(), "replicates": 6});
    let id = app.submit(spec).await;
    let mut pauses = 0;
    while pauses < 3 {
        let (_, v) = app.get_json(&format!("/api/sweeps/{id}")).await;
        if v["finished"] == json!(true) {
            break;
        }
        if v["counts"]["running"].as_i64().unwrap_or(0) == 0 {
            tokio::time::sleep(Duration::from_millis(20)).await;
            continue;
        }
        signal(&child.0, "-STOP");
        tokio::time::sleep(Duration::from_millis(7500)).await;
        signal(&child.0, "-CONT");
        pauses += 1;
        // Let the resumed case run on a while before the next pause.
        tokio::time::sleep(Duration::from_millis(500)).await;
    }
    assert!(pauses >= 2, "the sweep ended after {pauses} pauses");
    let status = app.wait_finished(id, Duration::from_secs(120)).await;
    assert_eq!(status["counts"]["done"], json!(6), "{status}");
    let (_, rows) = app.get_json(&format!("/api/sweeps/{id}/cases")).await;
    for r in rows.as_array().unwrap() {
        assert_eq!(r["attempts"], json!(1), "{r}");
        assert!(r["last_error"].is_null(), "{r}");
    }
}
