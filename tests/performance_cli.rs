//! `mudcrack bench`, `mudcrack fidelity`, packing reuse and `examples/time_study.py`, end to
//! end through the binary on scenes of a few dozen particles.

mod common;

use std::path::{Path, PathBuf};
use std::process::Output;

use mudcrack_store::case;

const TINY: [&str; 3] = [
    "--set=sample.length_mm=6",
    "--set=sample.height_mm=3",
    "--set=drying.w_final_pct=25.0",
];

fn mudcrack(args: &[&str]) -> Output {
    mudcrack_with_cache(args, &scratch_cache())
}

/// The fidelity report in `out`.
fn fidelity_report(out: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(out.join("fidelity.json")).unwrap()).unwrap()
}

/// Runs mudcrack expecting it to fail; its standard error.
fn mudcrack_fails(args: &[&str]) -> String {
    let out = mudcrack_output(args, &scratch_cache());
    assert!(!out.status.success(), "mudcrack {args:?} succeeded");
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// The default packing cache of these runs: a directory of the tests', not the user's.
fn scratch_cache() -> PathBuf {
    Path::new(env!("CARGO_TARGET_TMPDIR")).join("mudcrack-perf-cache")
}

/// Runs mudcrack with `cache_home` as its cache, whatever its exit status.
fn mudcrack_output(args: &[&str], cache_home: &Path) -> Output {
    common::mudcrack_command()
        .args(args)
        .env("XDG_CACHE_HOME", cache_home)
        .output()
        .expect("the mudcrack binary runs")
}

fn mudcrack_with_cache(args: &[&str], cache_home: &Path) -> Output {
    let out = mudcrack_output(args, cache_home);
    assert!(
        out.status.success(),
        "mudcrack {args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

fn scratch(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR"))
        .join("mudcrack-performance")
        .join(name);
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn path(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn files_in(dir: &Path) -> usize {
    std::fs::read_dir(dir).map_or(0, |d| d.count())
}

#[test]
fn bench_measures_every_size_and_thread_count_from_one_deposition() {
    let dir = scratch("bench");
    let (packings, json) = (dir.join("packings"), dir.join("rows.json"));
    let mut args = vec!["bench"];
    args.extend(TINY);
    let rest = [
        "--sizes=0.5,1,3",
        "--threads=1,2",
        "--work=2e4",
        "--repeats=1",
        "--packings",
        path(&packings),
        "--json",
        path(&json),
    ];
    args.extend(rest);
    let first = mudcrack(&args);
    assert!(String::from_utf8_lossy(&first.stderr).contains("depositing"));
    assert_eq!(files_in(&packings), 1, "one packing for all sizes");
    let rows: Vec<serde_json::Value> =
        serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    assert_eq!(rows.len(), 6);
    let particles = |k: usize| rows[k]["particles"].as_f64().unwrap();
    // Three copies side by side hold three times the particles; half the length about half.
    assert_eq!(particles(4), 3.0 * particles(2));
    assert!((0.3..0.7).contains(&(particles(0) / particles(2))));
    for r in &rows {
        assert!(r["median"].as_f64().unwrap() > 0.0);
        assert!(r["best"].as_f64().unwrap() >= r["median"].as_f64().unwrap());
    }
    // A second run finds the packing.
    let second = mudcrack(&args);
    assert!(!String::from_utf8_lossy(&second.stderr).contains("depositing"));
}

#[test]
fn run_with_packings_reuses_the_deposition_with_the_same_results() {
    let dir = scratch("packings");
    let packings = dir.join("packings");
    let run = |name: &str, extra: &[&str], store: bool| {
        let out = dir.join(name);
        let mut args = vec!["run", "--threads=1", "--out", path(&out)];
        args.extend(TINY);
        args.extend(extra);
        if store {
            args.extend(["--packings", path(&packings)]);
        } else {
            args.push("--no-packing-cache");
        }
        mudcrack(&args);
        case::read_summary(&out).unwrap()
    };
    let plain = run("plain", &[], false);
    let first = run("first", &[], true);
    let other = run("other", &["--set=base.bond_factor=2"], true);
    let again = run("again", &[], true);
    assert!(!plain.cost.packing_reused && !first.cost.packing_reused);
    assert!(other.cost.packing_reused && again.cost.packing_reused);
    assert_eq!(files_in(&packings), 1);
    for s in [&first, &again] {
        assert_eq!(s.packing, plain.packing);
        assert_eq!(s.microcracks, plain.microcracks);
        assert_eq!(s.cost.steps, plain.cost.steps);
    }
}

#[test]
fn run_keeps_packings_in_the_user_cache_unless_told_not_to() {
    let dir = scratch("user-cache");
    let cache_home = dir.join("cache");
    let cache = cache_home.join("mudcrack").join("packings");
    let run = |name: &str, extra: &[&str]| {
        let out = dir.join(name);
        let mut args = vec!["run", "--threads=1", "--out", path(&out)];
        args.extend(TINY);
        args.extend(extra);
        let printed = mudcrack_with_cache(&args, &cache_home);
        let said = String::from_utf8_lossy(&printed.stdout)
            .lines()
            .last()
            .map(str::to_string);
        (case::read_summary(&out).unwrap(), said.unwrap_or_default())
    };
    let (none, said) = run("none", &["--no-packing-cache"]);
    assert!(!none.cost.packing_reused);
    assert_eq!(said, "packing deposited (no packing cache)");
    assert!(!cache.exists(), "--no-packing-cache stored a packing");
    let (first, said) = run("first", &[]);
    assert!(!first.cost.packing_reused);
    assert_eq!(
        said,
        format!("packing deposited and kept in {}", cache.display())
    );
    assert_eq!(files_in(&cache), 1);
    // The second run with the same seed and sample skips its deposition.
    let (second, said) = run("second", &[]);
    assert!(second.cost.packing_reused);
    assert_eq!(said, format!("packing reused from {}", cache.display()));
    assert_eq!(second.microcracks, none.microcracks);
    assert_eq!(second.packing, none.packing);
}

#[test]
fn fidelity_writes_the_table_the_plot_and_a_choice() {
    let dir = scratch("fidelity");
    let (out, packings) = (dir.join("out"), dir.join("packings"));
    let mut args = vec!["fidelity", "--seeds=1,2", "--jobs=2"];
    // Dried further than the other tests, so that bonds break and the errors mean something.
    args.extend(&TINY[..2]);
    args.push("--set=drying.w_final_pct=21");
    args.extend(["--out", path(&out), "--packings", path(&packings)]);
    let printed = mudcrack(&args);
    let table = std::fs::read_to_string(out.join("fidelity.md")).unwrap();
    assert_eq!(String::from_utf8_lossy(&printed.stdout), table);
    for (label, _) in mudcrack_study::fidelity::SETTINGS {
        assert!(table.contains(&format!("| {label} |")), "{label} missing");
    }
    // Two seeds are too few for the rule to choose.
    assert!(table.contains("Chosen"));
    assert!(
        table.contains("the rule needs at least 10 seeds"),
        "{table}"
    );
    assert!(table.contains("Difference of means"));
    assert!(fidelity_report(&out)["chosen"].is_null());
    let png = std::fs::read(out.join("fidelity.png")).unwrap();
    assert!(png.starts_with(b"\x89PNG"));
    let report = fidelity_report(&out);
    let rows = report["rows"].as_array().unwrap();
    assert_eq!(rows.len(), mudcrack_study::fidelity::SETTINGS.len());
    // The reference has no error against itself; a faster setting takes fewer steps.
    assert!(
        rows[0]["errors"]
            .as_array()
            .unwrap()
            .iter()
            .all(|e| e == 0.0)
    );
    let steps = |k: usize| rows[k]["steps"].as_f64().unwrap();
    assert!(steps(0) > steps(1) && steps(1) > steps(7));
    // The saving against the current setting (the default's numerics), turn by turn: none
    // for the current setting itself, a mean inside its interval for every other.
    let current = report["current"].as_str().unwrap();
    for row in rows {
        if row["label"] == current {
            assert!(
                row["saving"].is_null() && row["saving_interval"].is_null(),
                "{row}"
            );
        } else {
            let mean = row["saving"].as_f64().unwrap();
            let (lo, hi) = (
                row["saving_interval"][0].as_f64().unwrap(),
                row["saving_interval"][1].as_f64().unwrap(),
            );
            assert!(lo <= mean && mean <= hi && mean < 1.0, "{row}");
        }
    }
    assert_eq!(files_in(&packings), 2, "one deposition per seed");
    let broken = rows[0]["means"][4].as_f64().unwrap();
    assert!(broken > 0.0, "the reference breaks bonds");
    // A re-run reuses every case (and deposits nothing): the same results, bit for bit (the
    // time per step is measured afresh).
    let again = mudcrack(&args);
    let report2 = fidelity_report(&out);
    for (a, b) in rows.iter().zip(report2["rows"].as_array().unwrap()) {
        for field in [
            "values",
            "errors",
            "means",
            "steps",
            "case_seconds",
            "acceptable",
            "difference",
            "interval",
            "holds",
        ] {
            assert!(
                a[field] == b[field],
                "a re-run changed {field} of {}",
                a["label"]
            );
        }
    }
    assert!(!String::from_utf8_lossy(&again.stderr).contains("deposited"));
    // The reference holds against itself: every difference and interval is 0.
    assert_eq!(rows[0]["holds"], true);
    assert!(
        rows[0]["interval"]
            .as_array()
            .unwrap()
            .iter()
            .all(|i| i == &serde_json::json!([0.0, 0.0]))
    );

    // A subset runs the reference and the named settings only, reusing their cases.
    let kept = out.join("cases/dt_safety=0.8/seed1/summary.json");
    let written = std::fs::metadata(&kept).unwrap().modified().unwrap();
    let mut subset = args.clone();
    subset.push("--settings=dt_safety=0.8,drying_speedup=8");
    let sub = mudcrack(&subset);
    assert!(!String::from_utf8_lossy(&sub.stderr).contains("deposited"));
    let report3 = fidelity_report(&out);
    let labels: Vec<&str> = report3["rows"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["label"].as_str().unwrap())
        .collect();
    assert_eq!(labels, ["reference", "dt_safety=0.8", "drying_speedup=8"]);
    assert_eq!(report3["rows"][1]["values"], rows[2]["values"]);
    assert_eq!(
        std::fs::metadata(&kept).unwrap().modified().unwrap(),
        written,
        "the subset ran a case it had"
    );

    // An unknown label is an error that names it, before any case runs.
    let mut bad = args.clone();
    bad.push("--settings=dt_safety=0.7");
    let out_bad = mudcrack_fails(&bad);
    assert!(
        out_bad.contains("--settings: no setting 'dt_safety=0.7'"),
        "{out_bad}"
    );
}

/// Runs `examples/time_study.py` (the bar's measurement: a fresh service on an empty data
/// directory, the study timed from submission to finished) with `args` on the binary under
/// test.
fn time_study(args: &[&str]) -> Output {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples/time_study.py");
    std::process::Command::new(
        std::env::var("MUDCRACK_PYTHON").unwrap_or_else(|_| "python3".into()),
    )
    .arg(script)
    .arg(concat!("--bin=", env!("CARGO_BIN_EXE_mudcrack")))
    .args(args)
    .env("XDG_CACHE_HOME", scratch_cache())
    .output()
    .expect("python3 runs")
}

#[test]
#[ignore = "needs a Python (MUDCRACK_PYTHON, else python3); then cargo test -- --include-ignored"]
fn time_study_times_a_study_from_an_empty_data_directory() {
    let dir = scratch("time-study");
    let (data, json) = (dir.join("data"), dir.join("time.json"));
    let small = [
        "--small",
        "--set=sample.length_mm=6",
        "--replicates=2",
        "--serve-arg=--workers",
        "--serve-arg=1",
    ];
    let mut args = small.to_vec();
    let (data_arg, json_arg) = (
        format!("--data={}", path(&data)),
        format!("--json={}", path(&json)),
    );
    args.extend([data_arg.as_str(), json_arg.as_str()]);
    let out = time_study(&args);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let t: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    let rows = t["rows"].as_array().unwrap();
    assert_eq!(t["cases"], 2);
    assert_eq!(rows.len(), 2);
    let mut case_sum = 0.0;
    for r in rows {
        assert_eq!(r["status"], "done", "{r}");
        // Each seed deposits its own packing: from an empty directory none is reused.
        assert_eq!(r["packing_reused"], false, "{r}");
        assert!(r["steps"].as_u64().unwrap() > 0, "{r}");
        let wall = r["wall_seconds"].as_f64().unwrap();
        assert!(
            wall > 0.0 && wall <= t["wall_seconds"].as_f64().unwrap(),
            "{r}"
        );
        case_sum += wall;
    }
    assert!((t["case_wall_seconds"].as_f64().unwrap() - case_sum).abs() < 1e-9);
    // One worker: the cases ran one after the other inside the study's time.
    assert!(case_sum <= t["wall_seconds"].as_f64().unwrap(), "{t}");
    assert!(t["study"].as_str().unwrap().starts_with("[small] baseline"));
    assert!(stdout.contains("2 cases in"), "{stdout}");
    // The directory given is kept, with the service's database in it.
    assert!(data.join("mudcrack.sqlite").is_file());

    // A data directory that is not empty is refused: the bar starts from an empty one.
    let again = time_study(&args);
    assert!(!again.status.success());
    let err = String::from_utf8_lossy(&again.stderr);
    assert!(err.contains("not empty"), "{err}");
    // A spec the service refuses: its error, naming the field, and nothing left running.
    let bad = time_study(&["--small", "--replicates=0"]);
    assert!(!bad.status.success());
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(
        err.contains("HTTP 4") && err.contains("replicates"),
        "{err}"
    );

    // Without --data the directory is a temporary one, removed afterwards.
    let json2 = format!("--json={}", path(&dir.join("time2.json")));
    let mut args2 = small.to_vec();
    args2.push(&json2);
    let out2 = time_study(&args2);
    assert!(
        out2.status.success(),
        "{}",
        String::from_utf8_lossy(&out2.stderr)
    );
    let t2: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("time2.json")).unwrap()).unwrap();
    let serve: Vec<&str> = t2["serve"]
        .as_array()
        .unwrap()
        .iter()
        .map(|a| a.as_str().unwrap())
        .collect();
    let at = serve.iter().position(|a| *a == "--data").unwrap();
    assert!(!Path::new(serve[at + 1]).exists(), "{serve:?}");
    assert_eq!(serve[serve.len() - 2..], ["--workers", "1"]);
}
