//! A full disk, for real: the service's data directory on a tmpfs of a few MiB, filled by a
//! sweep, then grown with `mount -o remount,size=...`. The cases that found no room go back
//! to the queue uncharged, nothing is claimed while space is low, `/api/health` says
//! `degraded` meanwhile, and once there is room again every case ends done on its first
//! attempt, with no temporary left and the database sound.
//!
//! Mounting needs root (CI runs as root): the tests are `#[ignore]`d, so a plain `cargo test`
//! lists them as ignored with what they need, and `cargo test -- --include-ignored` runs them.
//! Where even root cannot mount (a container without CAP_SYS_ADMIN), each prints
//! `skipped: cannot mount a tmpfs ...` with the reason and returns.

use std::path::{Path, PathBuf};
use std::process::{Child, Command};
use std::time::{Duration, Instant};

use serde_json::{Value, json};

mod common;
use common::*;

/// The tmpfs while full, and after it is grown. The empty database with its write-ahead
/// log takes about 0.2 MiB; each case of the sweep below writes about 0.6 MiB (its PNGs
/// mostly) and a packing of a few KiB, so 3 MiB holds three or four of the ten cases.
const FULL_MIB: u64 = 3;
const GROWN_MIB: u64 = 64;

/// The service's floor in the first test, MiB: below it nothing is claimed.
const FLOOR_MIB: u64 = 1;

/// The mounted tmpfs, unmounted (lazily, so a process still holding a file cannot keep it)
/// when dropped, so a failing assertion leaves no mount behind.
struct Tmpfs(PathBuf);

impl Tmpfs {
    fn mount(at: &Path, mib: u64) -> Result<Tmpfs, String> {
        std::fs::create_dir_all(at).unwrap();
        let out = Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={mib}m"), "tmpfs"])
            .arg(at)
            .output()
            .map_err(|e| format!("cannot run mount: {e}"))?;
        if !out.status.success() {
            return Err(String::from_utf8_lossy(&out.stderr).trim().to_string());
        }
        Ok(Tmpfs(at.to_path_buf()))
    }

    /// The tmpfs, or `None` after printing why the test is skipped.
    fn mount_or_skip(at: &Path, mib: u64) -> Option<Tmpfs> {
        match Tmpfs::mount(at, mib) {
            Ok(t) => Some(t),
            Err(why) => {
                eprintln!("skipped: cannot mount a tmpfs at {} ({why})", at.display());
                None
            }
        }
    }

    fn resize(&self, mib: u64) {
        let out = Command::new("mount")
            .args(["-o", &format!("remount,size={mib}m")])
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
        let _ = Command::new("umount").arg("-l").arg(&self.0).status();
    }
}

/// The server process, killed when dropped.
struct Server(Child);

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// What a run of [`fill_then_grow`] saw.
struct Filled {
    /// `/api/health` as it last said `degraded` before the sweep stood still on the full
    /// disk.
    health: Value,
    /// Lines of the service's log.
    log: String,
}

impl Filled {
    fn count(&self, what: &str) -> usize {
        self.log.lines().filter(|l| l.contains(what)).count()
    }
}

/// Runs a ten-case sweep on a tmpfs of [`FULL_MIB`] with the service's floor at `floor_mib`,
/// waits until the sweep stands still (every worker idle or waiting, several leases long),
/// grows the tmpfs and waits for the end. Asserts what holds whatever the floor: nothing is
/// charged or failed while full; at the end every case is done on attempt 1 without an
/// interruption, no temporary is left and the database is sound.
async fn fill_then_grow(name: &str, floor_mib: u64) -> Option<Filled> {
    let dir = scratch(name);
    let data = dir.join("data");
    let tmpfs = Tmpfs::mount_or_skip(&data, FULL_MIB)?;
    let log = std::fs::File::create(dir.join("serve.log")).unwrap();
    let mut cmd = mudcrack_command();
    // A short lease: were the cases whose heartbeats cannot be written while the disk is
    // full reaped, they would be charged an attempt within seconds.
    cmd.args(["serve", "--bind", "127.0.0.1:0", "--workers", "2"])
        .args([
            "--lease-secs",
            "3",
            "--min-free-mib",
            &floor_mib.to_string(),
        ])
        .arg("--data")
        .arg(&data)
        .env("RUST_LOG", "warn")
        .stderr(log);
    let (child, app) = start_binary(cmd);
    let server = Server(child);

    let id = app
        .submit(json!({
            "name": "full disk",
            "base": tiny_base(),
            "vary": {"seed": [1, 2, 3, 4, 5, 6, 7, 8, 9, 10]},
            "max_attempts": 3
        }))
        .await;

    // The disk fills: health says degraded, and the sweep stops gaining done cases for 8 s
    // (several leases) after that.
    let t0 = Instant::now();
    let (mut done, mut since) = (-1, Instant::now());
    let mut degraded: Option<Value> = None;
    let health = loop {
        let (st, h) = app.get_json("/api/health").await;
        assert_eq!(st, 200, "{h}");
        let (_, s) = app.get_json(&format!("/api/sweeps/{id}")).await;
        assert!(
            s["finished"] != json!(true),
            "the sweep finished on {FULL_MIB} MiB: {s}"
        );
        assert_eq!(s["counts"]["failed"], json!(0), "{s}");
        if h["status"] == json!("degraded") {
            degraded = Some(h);
        }
        let now_done = s["counts"]["done"].as_i64().unwrap();
        if now_done != done {
            (done, since) = (now_done, Instant::now());
        } else if let Some(h) = degraded
            .as_ref()
            .filter(|_| since.elapsed() > Duration::from_secs(8))
        {
            println!("while full: health {h}\nsweep {s}");
            break h.clone();
        }
        assert!(
            t0.elapsed() < Duration::from_secs(180),
            "the disk never filled: {s}"
        );
        tokio::time::sleep(Duration::from_millis(200)).await;
    };
    let (_, rows) = app.get_json(&format!("/api/sweeps/{id}/cases")).await;
    for r in rows.as_array().unwrap() {
        assert!(r["attempts"].as_i64().unwrap() <= 1, "{r}");
    }

    // Room again: the workers resume by themselves.
    tmpfs.resize(GROWN_MIB);
    let status = app.wait_finished(id, Duration::from_secs(180)).await;
    let (_, after) = app.get_json("/api/health").await;
    assert_eq!(after["status"], json!("ok"), "{after}");
    let (_, rows) = app.get_json(&format!("/api/sweeps/{id}/cases")).await;
    let rows: Vec<Value> = rows.as_array().unwrap().clone();
    let ends: Vec<String> = rows
        .iter()
        .map(|r| {
            format!(
                "case {} {}: attempts {}, interruptions {}",
                r["id"],
                r["status"].as_str().unwrap_or(""),
                r["attempts"],
                r["interruptions"],
            )
        })
        .collect();
    println!("at the end: {status}\n{}", ends.join("\n"));
    assert_eq!(status["counts"]["done"], json!(10), "{status}");
    for r in &rows {
        assert_eq!(r["attempts"], json!(1), "{r}");
        assert_eq!(r["interruptions"], json!(0), "{r}");
    }

    drop(server);
    for sub in ["cases", "packings"] {
        let left = temporaries(&data.join(sub));
        assert!(left.is_empty(), "{sub}/ still holds {left:?}");
    }
    assert_eq!(integrity_check(&data).await, "ok");
    drop(tmpfs);
    let filled = Filled {
        health,
        log: std::fs::read_to_string(dir.join("serve.log")).unwrap(),
    };
    println!(
        "the log: {} cases handed back by a full disk, {} database writes waiting for space, \
         {} waits for space before claiming",
        filled.count(HANDED_BACK),
        filled.count("the database's disk is full: waiting for space"),
        filled.count(NOT_CLAIMING)
    );
    Some(filled)
}

/// What the service logs when a case's results find no room, and when it stops claiming.
const HANDED_BACK: &str = "case back in the queue, attempt not charged";
const NOT_CLAIMING: &str = "low on space: claiming nothing";

// With a floor, the workers stop claiming before the disk is quite full, and health says so.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "needs root to mount a tmpfs: run as root with cargo test -- --include-ignored"]
async fn below_the_floor_nothing_is_claimed_and_health_says_degraded() {
    let Some(filled) = fill_then_grow("disk-floor", FLOOR_MIB).await else {
        return;
    };
    let h = &filled.health;
    assert_eq!(h["status"], json!("degraded"), "{h}");
    assert_eq!(h["disk"]["low"], json!(true), "{h}");
    assert!(
        h["disk"]["free_bytes"].as_u64().unwrap() < FLOOR_MIB << 20,
        "{h}"
    );
    assert_eq!(h["disk"]["min_free_bytes"], json!(FLOOR_MIB << 20), "{h}");
    assert!(filled.count(NOT_CLAIMING) >= 1, "{}", filled.log);
}

// Without a floor, the writes themselves find the disk full: the cases go back uncharged,
// and for a few seconds after each such write nothing is claimed and health says degraded.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "needs root to mount a tmpfs: run as root with cargo test -- --include-ignored"]
async fn a_write_that_finds_the_disk_full_hands_its_case_back_uncharged() {
    let Some(filled) = fill_then_grow("disk-no-floor", 0).await else {
        return;
    };
    let h = &filled.health;
    assert_eq!(h["status"], json!("degraded"), "{h}");
    assert_eq!(h["disk"]["min_free_bytes"], json!(0), "{h}");
    assert!(filled.count(HANDED_BACK) >= 1, "{}", filled.log);
}

// A calibration whose files find the disk full keeps its result and waits for room: it ends
// done, with its files, once there is space, not failed and not started again.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "needs root to mount a tmpfs: run as root with cargo test -- --include-ignored"]
async fn a_calibration_waits_for_room_to_write_its_files() {
    let dir = scratch("disk-calibration");
    let data = dir.join("data");
    let Some(tmpfs) = Tmpfs::mount_or_skip(&data, 8) else {
        return;
    };
    let log_path = dir.join("serve.log");
    let mut cmd = mudcrack_command();
    cmd.args(["serve", "--bind", "127.0.0.1:0", "--workers", "1"])
        .args(["--lease-secs", "3", "--min-free-mib", "0"])
        .arg("--data")
        .arg(&data)
        .env("RUST_LOG", "warn")
        .stderr(std::fs::File::create(&log_path).unwrap());
    let (child, app) = start_binary(cmd);
    let server = Server(child);
    // A few rounds of three tests on a 6 x 3 mm specimen: seconds.
    let spec = json!({
        "name": "full disk",
        "base": {"tensile.length_mm": 6, "tensile.width_mm": 3, "tensile.grip_mm": 1},
        "targets": {
            "sigma_t_kpa": {"offset": 0, "scale": 680.143, "rate": 0.124},
            "e_mpa": {"offset": 0.736, "scale": 229.3, "rate": 0.27},
            "w_pct": [16.4, 21.3, 26.2],
        },
        "seeds": [1],
    });
    let (st, created) = app
        .post_json("/api/calibrations", spec.to_string().as_bytes())
        .await;
    assert_eq!(st, 201, "{created}");
    let id = created["id"].as_i64().unwrap();
    let t0 = Instant::now();
    loop {
        let (_, v) = app.get_json(&format!("/api/calibrations/{id}")).await;
        if v["status"] == json!("running") {
            break;
        }
        assert!(t0.elapsed() < Duration::from_secs(60), "never claimed: {v}");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    // Fill the disk while it runs: one file as large as the free space.
    let free = mudcrack_service::disk::DiskWatch::new(&data, 0)
        .check()
        .free_bytes;
    let filler = data.join("filler");
    let _ = std::fs::write(&filler, vec![0u8; free.unwrap() as usize]);
    // A submission now stores nothing and says why.
    let (st, refused) = app
        .post_json("/api/calibrations", spec.to_string().as_bytes())
        .await;
    assert_eq!(
        (st, refused["error"].as_str()),
        (507, Some("disk full")),
        "{refused}"
    );
    let t0 = Instant::now();
    while !std::fs::read_to_string(&log_path)
        .unwrap()
        .contains("no space for the files: waiting")
    {
        let (_, v) = app.get_json(&format!("/api/calibrations/{id}")).await;
        assert_eq!(v["status"], json!("running"), "{v}");
        assert!(t0.elapsed() < Duration::from_secs(180), "never waited: {v}");
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    let (_, health) = app.get_json("/api/health").await;
    assert_eq!(health["status"], json!("degraded"), "{health}");
    std::fs::remove_file(&filler).unwrap();
    let v = loop {
        let (_, v) = app.get_json(&format!("/api/calibrations/{id}")).await;
        if !matches!(v["status"].as_str(), Some("queued" | "running")) {
            break v;
        }
        assert!(t0.elapsed() < Duration::from_secs(300), "still open: {v}");
        tokio::time::sleep(Duration::from_millis(200)).await;
    };
    assert!(
        matches!(v["status"].as_str(), Some("done" | "failed")) && v["result"].is_object(),
        "{v}"
    );
    // Ended by its targets, not by the disk: its files are there, no temporary is left,
    // and only the one calibration was stored.
    if let Some(e) = v["last_error"].as_str() {
        assert!(!e.contains("space") && !e.contains("full"), "{e}");
    }
    let files = data.join("calibrations").join(id.to_string());
    assert!(files.join("calibration.json").is_file());
    assert!(temporaries(&data.join("calibrations")).is_empty());
    let (_, list) = app.get_json("/api/calibrations").await;
    assert_eq!(list.as_array().unwrap().len(), 1, "{list}");
    drop(server);
    drop(tmpfs);
}
