//! The `mudcrack` binary end to end, on scenes small enough to run in about a second.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use mudcrack_engine::Scene;
use mudcrack_store::case::{self, Summary};
use mudcrack_store::results;

/// A 6 mm x 3 mm bar (about 50 soil particles) dried to the end of the schedule: it breaks
/// bonds of both modes, soil-soil and soil-base, within a second.
const TINY: [&str; 2] = ["sample.length_mm=6", "sample.height_mm=3"];
const TINY_W_FINAL: &str = "drying.w_final_pct=16.4";

fn mudcrack(args: &[&str]) -> Output {
    common::mudcrack_command()
        .args(args)
        .output()
        .expect("the mudcrack binary runs")
}

/// A fresh, empty directory under cargo's per-target scratch directory.
fn scratch(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR"))
        .join("mudcrack-cli")
        .join(name);
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn run_ok(args: &[&str]) -> Output {
    let out = mudcrack(args);
    assert!(
        out.status.success(),
        "mudcrack {args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

fn sets<'a>(assignments: &[&'a str]) -> Vec<&'a str> {
    assignments.iter().flat_map(|a| ["--set", a]).collect()
}

fn no_temporary_files(dir: &Path) {
    for e in std::fs::read_dir(dir).unwrap() {
        let name = e.unwrap().file_name();
        assert!(
            !name.to_string_lossy().ends_with(".tmp"),
            "{name:?} left behind"
        );
    }
}

#[test]
fn desiccation_case_writes_consistent_results() {
    let dir = scratch("desiccation");
    // Half of the scene from a file, half from --set: both paths must compose.
    let scene_file = dir.join("scene.json");
    let from_file = Scene::default().with_assignments(TINY).unwrap();
    std::fs::write(&scene_file, from_file.canonical_json()).unwrap();
    let out_dir = dir.join("out");
    let mut args = vec!["run", "--scene", scene_file.to_str().unwrap()];
    args.extend(sets(&[TINY_W_FINAL]));
    args.extend(["--threads", "1", "--out", out_dir.to_str().unwrap()]);
    run_ok(&args);

    let s: Summary = case::read_summary(&out_dir).unwrap();
    let expected = from_file.with_assignments([TINY_W_FINAL]).unwrap();
    assert_eq!(s.scene, expected);
    assert_eq!(s.content_hash, expected.content_hash());
    assert_eq!(s.engine_version, mudcrack_engine::ENGINE_VERSION);
    assert_eq!(s.cost.threads, 1);
    assert!(s.tensile.is_none());
    assert!((s.w_final_pct - 16.4).abs() < 1e-9);
    assert!(s.packing.soil_particles > 20 && s.packing.bonds_per_particle > 2.0);

    let m = &s.microcracks;
    assert!(m.total > 0, "the tiny case is meant to break bonds");
    assert_eq!(m.tension + m.shear, m.total);
    assert_eq!(m.soil_soil + m.soil_base + m.soil_wall, m.total);

    let log = results::read_microcracks(&out_dir.join(results::MICROCRACKS)).unwrap();
    assert_eq!(log.len() as u64, m.total);
    assert_eq!(m.first.as_ref(), log.first());
    let tension = log.iter().filter(|c| c.mode.as_str() == "tension").count() as u64;
    assert_eq!(tension, m.tension);
    let base = log
        .iter()
        .filter(|c| c.kind.as_str() == "soil_base")
        .count() as u64;
    assert_eq!(base, m.soil_base);

    let series = results::read_timeseries(&out_dir.join(results::TIMESERIES)).unwrap();
    assert_eq!(series.len(), s.series_rows);
    assert!(series.len() > 50);
    assert!(
        series
            .windows(2)
            .all(|r| r[0].bonds_broken <= r[1].bonds_broken)
    );
    assert!(series.last().unwrap().bonds_broken <= m.total);

    let snaps = results::read_snapshots(
        &out_dir.join(results::SNAPSHOTS),
        &out_dir.join(results::SNAPSHOT_LINKS),
    )
    .unwrap();
    let snap_w: Vec<f64> = snaps.iter().map(|s| s.w_pct).collect();
    assert_eq!(snap_w, s.snapshot_w_pct);
    assert_eq!(snaps.len(), expected.numerics.snapshot_w_pct.len());
    for snap in &snaps {
        assert_eq!(snap.particles.len() as u32, s.cost.particles);
        assert!(!snap.links.is_empty());
    }
    // By the last snapshot every logged break shows as a broken link.
    let last = snaps.last().unwrap();
    let broken = last
        .links
        .iter()
        .filter(|l| l.state.as_str() == "broken")
        .count() as u64;
    assert_eq!(broken, m.total);

    assert!(!out_dir.join(results::STRESS_STRAIN).exists());
    let mut files: Vec<String> = std::fs::read_dir(&out_dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    files.sort();
    let mut listed = s.files.clone();
    listed.sort();
    assert_eq!(files, listed);
    no_temporary_files(&out_dir);

    // The thread count must not change the result (DESIGN.md: bit-identical).
    let out2 = dir.join("out2");
    let mut args = vec!["run", "--scene", scene_file.to_str().unwrap()];
    args.extend(sets(&[TINY_W_FINAL]));
    args.extend(["--threads", "2", "--out", out2.to_str().unwrap()]);
    run_ok(&args);
    let log2 = results::read_microcracks(&out2.join(results::MICROCRACKS)).unwrap();
    assert_eq!(log2, log);
}

#[test]
fn tensile_test_reports_strength_beside_the_paper() {
    let dir = scratch("tensile");
    let mut args = vec!["run"];
    args.extend(sets(&[
        "kind=tensile_test",
        "tensile.length_mm=6",
        "tensile.width_mm=3",
        "tensile.grip_mm=1",
    ]));
    args.extend(["--out", dir.to_str().unwrap()]);
    let out = run_ok(&args);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("sigma_t"), "{stdout}");
    assert!(stdout.contains("Eq. 13: 26.40 kPa"), "{stdout}");
    assert!(stdout.contains("Eq. 14: 0.930 MPa"), "{stdout}");

    let s = case::read_summary(&dir).unwrap();
    let t = s.tensile.expect("a tensile summary");
    assert_eq!(t.result.w_pct, 26.2);
    assert!(t.result.sigma_t_kpa > 0.0 && t.result.e_mpa > 0.0);
    assert_eq!(t.paper_sigma_t_kpa, case::paper_sigma_t_kpa(26.2));
    let curve = results::read_stress_strain(&dir.join(results::STRESS_STRAIN)).unwrap();
    assert_eq!(curve, t.result.curve);
    let peak = curve.iter().map(|c| c.1).fold(f64::MIN, f64::max);
    assert_eq!(peak, t.result.sigma_t_kpa);
    assert!(s.files.iter().any(|f| f == results::STRESS_STRAIN));
    no_temporary_files(&dir);
}

/// Runs with one bad `--set` and returns stderr, checking nothing was written.
fn rejected(bad: &str) -> String {
    let dir = scratch(&format!("bad-{}", bad.replace(['=', '.'], "_")));
    let out_dir = dir.join("out");
    let mut args = vec!["run"];
    args.extend(sets(&[TINY[0], TINY[1], bad]));
    args.extend(["--out", out_dir.to_str().unwrap()]);
    let out = mudcrack(&args);
    assert!(!out.status.success(), "{bad} was accepted");
    assert!(!out_dir.exists(), "{bad}: nothing may be written");
    String::from_utf8_lossy(&out.stderr).into_owned()
}

#[test]
fn unknown_parameter_is_rejected_by_name() {
    let err = rejected("sample.lenght_mm=6");
    assert!(
        err.contains(
            "sample.lenght_mm: is not a scene parameter (did you mean `sample.length_mm`?)"
        ),
        "{err}"
    );
}

#[test]
fn final_water_content_above_initial_is_rejected() {
    let err = rejected("drying.w_final_pct=30");
    assert!(err.contains("drying.w_final_pct: must be below"), "{err}");
}

#[test]
fn malformed_assignment_is_rejected() {
    let err = rejected("seed");
    assert!(err.contains("expected name=value"), "{err}");
}

#[test]
fn scene_prints_the_default_scene() {
    let out = run_ok(&["scene"]);
    let text = String::from_utf8(out.stdout).unwrap();
    assert_eq!(Scene::from_json(&text).unwrap(), Scene::default());
    // Pretty: one field a line, so a user can edit it into a scene file.
    assert!(text.lines().count() > 50);
}

const PNG_SIGNATURE: &[u8] = b"\x89PNG\r\n\x1a\n";

/// The PNG files of a directory by name, with their bytes.
fn pngs(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut out: Vec<(String, Vec<u8>)> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "png"))
        .map(|p| {
            let name = p.file_name().unwrap().to_string_lossy().into_owned();
            (name, std::fs::read(&p).unwrap())
        })
        .collect();
    out.sort();
    out
}

/// Runs an 8 x 4 mm bar to the end of drying on one thread into `scratch(name)/out`.
fn run_8x4(name: &str) -> (PathBuf, PathBuf, Output) {
    let dir = scratch(name);
    let out_dir = dir.join("out");
    let mut args = vec!["run"];
    args.extend(sets(&[
        "sample.length_mm=8",
        "sample.height_mm=4",
        TINY_W_FINAL,
    ]));
    args.extend(["--threads", "1", "--out", out_dir.to_str().unwrap()]);
    let out = run_ok(&args);
    (dir, out_dir, out)
}

#[test]
fn desiccation_case_writes_cracks_and_pictures_that_render_reproduces() {
    let (dir, out_dir, out) = run_8x4("pictures");
    let stdout = String::from_utf8_lossy(&out.stdout);

    let s = case::read_summary(&out_dir).unwrap();
    let m = s
        .metrics
        .as_ref()
        .expect("a desiccation case has crack metrics");
    assert_eq!(m.main_cracks as usize, m.cracks.len());
    assert!(
        stdout.contains(&format!("{} main cracks", m.main_cracks)),
        "{stdout}"
    );
    if !m.cracks.is_empty() {
        assert!(stdout.contains("angle deg"), "{stdout}");
    }
    let cracks = results::read_cracks(&out_dir.join(results::CRACKS)).unwrap();
    assert_eq!(cracks, m.cracks);

    // Two pictures per snapshot, listed in the summary, valid PNGs.
    let before = pngs(&out_dir);
    let tags = results::snapshot_tags(&s.snapshot_w_pct);
    assert_eq!(before.len(), 2 * tags.len());
    for tag in &tags {
        for kind in results::ImageKind::ALL {
            let name = kind.file_name(tag);
            let (_, bytes) = before.iter().find(|(n, _)| *n == name).expect(&name);
            assert!(bytes.len() > PNG_SIGNATURE.len() && bytes.starts_with(PNG_SIGNATURE));
            assert!(s.files.contains(&name), "{name} not listed");
        }
    }
    assert!(s.files.iter().any(|f| f == results::CRACKS));
    no_temporary_files(&out_dir);

    // `render` redraws the same bytes from the Parquet files alone.
    for (name, _) in &before {
        std::fs::remove_file(out_dir.join(name)).unwrap();
    }
    run_ok(&["render", out_dir.to_str().unwrap()]);
    assert_eq!(pngs(&out_dir), before);

    // --w picks the nearest snapshot only; --width changes the picture.
    let last = tags.last().unwrap();
    let forces = results::ImageKind::Forces.file_name(last);
    std::fs::remove_file(out_dir.join(&forces)).unwrap();
    run_ok(&[
        "render",
        out_dir.to_str().unwrap(),
        "--w",
        "10",
        "--width",
        "300",
    ]);
    let small = std::fs::read(out_dir.join(&forces)).unwrap();
    assert!(small.starts_with(PNG_SIGNATURE));
    assert_ne!(
        &small,
        &before.iter().find(|(n, _)| *n == forces).unwrap().1
    );
    let first = results::ImageKind::Cracks.file_name(&tags[0]);
    assert_eq!(
        std::fs::read(out_dir.join(&first)).unwrap(),
        before.iter().find(|(n, _)| *n == first).unwrap().1,
        "only the nearest snapshot is redrawn"
    );

    let bad = mudcrack(&["render", out_dir.to_str().unwrap(), "--width", "3"]);
    assert_eq!(bad.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("--width"));
    let missing = mudcrack(&["render", dir.join("nothing").to_str().unwrap()]);
    assert!(!missing.status.success());
    assert!(String::from_utf8_lossy(&missing.stderr).contains("summary.json"));
}

/// A tiny case's VTK files: the case directory and, per snapshot, a file and the particle
/// count it must hold (the arguments of `check_vtk.py`).
fn vtk_case(name: &str) -> (PathBuf, Vec<String>) {
    let dir = scratch(name);
    let mut args = vec!["run"];
    args.extend(sets(&[TINY[0], TINY[1], "drying.w_final_pct=24"]));
    args.extend(["--out", dir.to_str().unwrap()]);
    run_ok(&args);
    let s = case::read_summary(&dir).unwrap();
    let out = run_ok(&["export-vtk", dir.to_str().unwrap()]);
    let listed = String::from_utf8_lossy(&out.stdout).lines().count();
    let tags = results::snapshot_tags(&s.snapshot_w_pct);
    assert_eq!(listed, tags.len());
    let mut py_args = Vec::new();
    for tag in &tags {
        let path = dir.join(case::VTK_DIR).join(format!("snapshot_{tag}.vtk"));
        let text = std::fs::read_to_string(&path).unwrap();
        assert!(text.starts_with("# vtk DataFile"), "{}", path.display());
        py_args.push(path.to_string_lossy().into_owned());
        py_args.push(s.cost.particles.to_string());
    }
    no_temporary_files(&dir.join(case::VTK_DIR));
    (dir, py_args)
}

#[test]
fn export_vtk_writes_one_file_per_snapshot() {
    vtk_case("vtk");
}

#[test]
#[ignore = "needs a Python with meshio (MUDCRACK_PYTHON, else python3); then cargo test -- --include-ignored"]
fn export_vtk_files_open_in_meshio() {
    // As a ParaView script would read them.
    let (_, py_args) = vtk_case("vtk-meshio");
    let python = std::env::var("MUDCRACK_PYTHON").unwrap_or_else(|_| "python3".into());
    let out = Command::new(&python)
        .arg(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../tests/check_vtk.py"
        ))
        .args(&py_args)
        .output()
        .unwrap_or_else(|e| panic!("{python} does not start: {e}"));
    assert!(
        out.status.success(),
        "meshio check failed: {}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn analyse_recomputes_the_metrics_with_other_thresholds() {
    let (_, out_dir, _) = run_8x4("analyse");
    let stored = case::read_summary(&out_dir).unwrap().metrics.unwrap();
    // stdout is the JSON alone (for `| jq`); the table goes to stderr.
    let metrics_of = |out: &Output| -> serde_json::Value {
        serde_json::from_slice(&out.stdout).expect("stdout is one JSON document")
    };
    // With the case's own thresholds it reproduces what the run stored.
    let same = run_ok(&["analyse", out_dir.to_str().unwrap()]);
    assert!(String::from_utf8_lossy(&same.stderr).contains("angle deg"));
    let same = metrics_of(&same);
    assert_eq!(same["main_cracks"], stored.main_cracks);
    assert_eq!(same["microcracks_soil_soil"], stored.microcracks_soil_soil);
    // A length threshold no cluster can reach leaves no main crack; the breaks stay.
    let none = run_ok(&[
        "analyse",
        out_dir.to_str().unwrap(),
        "--set",
        "cracks.main_min_length_diameters=1000",
    ]);
    let none = metrics_of(&none);
    assert_eq!(none["main_cracks"], 0);
    assert_eq!(none["microcracks_soil_soil"], stored.microcracks_soil_soil);
    // A misspelt threshold is bad input, naming it.
    let bad = mudcrack(&[
        "analyse",
        out_dir.to_str().unwrap(),
        "--set",
        "cracks.link=3",
    ]);
    assert_eq!(bad.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("cracks.link"));
}

/// Waits for `child` at most `limit`; kills it and fails if it is still running then.
fn wait_within(mut child: std::process::Child, limit: std::time::Duration) -> Output {
    let t0 = std::time::Instant::now();
    while child.try_wait().unwrap().is_none() {
        if t0.elapsed() > limit {
            let _ = child.kill();
            panic!("still running after {limit:?}");
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    child.wait_with_output().unwrap()
}

#[test]
fn an_output_path_that_cannot_be_written_fails_before_any_work_saying_so_once() {
    use std::process::Stdio;
    let dir = scratch("out-is-a-file");
    let file = dir.join("results");
    std::fs::write(&file, "not a directory").unwrap();
    let below_file = file.join("sub");
    let cases: [(Vec<&str>, &str); 4] = [
        // The full-size baseline (minutes): only a check before the run answers in time.
        (
            vec!["run", "--out", file.to_str().unwrap()],
            "exists and is not a directory",
        ),
        (
            vec!["run", "--out", below_file.to_str().unwrap()],
            "os error",
        ),
        (
            vec![
                "serve",
                "--data",
                file.to_str().unwrap(),
                "--bind",
                "127.0.0.1:0",
            ],
            "exists and is not a directory",
        ),
        (
            vec![
                "serve",
                "--data",
                below_file.to_str().unwrap(),
                "--bind",
                "127.0.0.1:0",
            ],
            "os error",
        ),
    ];
    for (args, reason) in cases {
        let child = common::mudcrack_command()
            .args(&args)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let out = wait_within(child, std::time::Duration::from_secs(20));
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {stderr}");
        let flag = args[1];
        assert_eq!(stderr.lines().count(), 1, "{args:?}: one line: {stderr}");
        assert!(stderr.starts_with(&format!("error: {flag} ")), "{stderr}");
        assert_eq!(
            stderr.matches(reason).count(),
            1,
            "{args:?}: once: {stderr}"
        );
    }
    // Nothing was made of the file.
    assert_eq!(std::fs::read_to_string(&file).unwrap(), "not a directory");
}

/// Runs `mudcrack args` with the read end of its stdout already closed (as `| head -1`
/// closes it once it has its line; closing before the first write makes the broken pipe
/// certain, where reading a line first would race the child's writes into the pipe's
/// buffer) and returns its exit and stderr.
fn with_stdout_closed(args: &[&str]) -> (std::process::ExitStatus, String) {
    use std::process::Stdio;
    let mut child = common::mudcrack_command()
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take());
    let out = child.wait_with_output().unwrap();
    (
        out.status,
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn a_closed_stdout_ends_quietly() {
    let (status, stderr) = with_stdout_closed(&["scene"]);
    assert!(status.success(), "{status}: {stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(stderr.is_empty(), "{stderr}");

    // A run whose report cannot be printed still writes its results.
    let dir = scratch("closed-stdout");
    let mut args = vec!["run"];
    args.extend(sets(&[TINY[0], TINY[1], "drying.w_final_pct=25"]));
    args.extend(["--out", dir.to_str().unwrap()]);
    let (status, stderr) = with_stdout_closed(&args);
    assert!(status.success(), "{status}: {stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(case::read_summary(&dir).is_ok());
    // So do the commands that list what they wrote.
    let (status, stderr) = with_stdout_closed(&["export-vtk", dir.to_str().unwrap()]);
    assert!(status.success() && !stderr.contains("panicked"), "{stderr}");
    let (status, stderr) = with_stdout_closed(&["analyse", dir.to_str().unwrap()]);
    assert!(status.success() && !stderr.contains("panicked"), "{stderr}");
}

#[test]
fn log_lines_into_a_file_carry_no_colour_codes() {
    use std::io::BufRead;
    use std::process::Stdio;
    let dir = scratch("log-colour");
    let log = dir.join("serve.log");
    let mut child = common::mudcrack_command()
        .args(["serve", "--bind", "127.0.0.1:0", "--workers", "1", "--data"])
        .arg(dir.join("data"))
        // Not NO_COLOR's doing: a file is not a terminal.
        .env_remove("NO_COLOR")
        .env("RUST_LOG", "info")
        .stdout(Stdio::piped())
        .stderr(std::fs::File::create(&log).unwrap())
        .spawn()
        .unwrap();
    let mut line = String::new();
    std::io::BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    assert!(line.starts_with("listening on"), "{line:?}");
    child.kill().unwrap();
    child.wait().unwrap();
    let text = std::fs::read_to_string(&log).unwrap();
    // The startup lines are written before the address is printed; the address is said once,
    // on stdout, and the log names it as a field.
    let addr = line.trim().strip_prefix("listening on ").unwrap();
    assert!(text.contains("service started"), "{text}");
    assert!(text.contains(&format!("addr={addr}")), "{text}");
    assert!(!text.contains("listening on"), "{text}");
    assert!(text.contains("INFO"), "{text}");
    assert!(!text.contains("\x1b["), "{text:?}");
}

#[test]
fn run_says_thread_in_the_singular_and_render_says_what_it_replaced() {
    let dir = scratch("replaced");
    let mut args = vec!["run"];
    args.extend(sets(&[TINY[0], TINY[1], "drying.w_final_pct=25"]));
    args.extend(["--threads", "1", "--out", dir.to_str().unwrap()]);
    let out = run_ok(&args);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains(" on 1 thread; results in "), "{stdout}");

    let out = run_ok(&["render", dir.to_str().unwrap(), "--width", "300"]);
    let listed: Vec<String> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(String::from)
        .collect();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!listed.is_empty());
    // Every picture existed (run drew it at 1800 px): each is named as replaced.
    for path in &listed {
        assert!(
            stderr.contains(&format!("replaced {path} (was 1800 px wide)")),
            "{path}: {stderr}"
        );
    }
    assert_eq!(stderr.lines().count(), listed.len(), "{stderr}");
}

/// A 6 x 3 mm tensile specimen: each test of a calibration takes well under a second.
const TINY_SPECIMEN: [&str; 3] = [
    "tensile.length_mm=6",
    "tensile.width_mm=3",
    "tensile.grip_mm=1",
];

#[test]
fn calibrate_meets_csv_targets_and_writes_the_laws_for_run() {
    let dir = scratch("calibrate");
    let csv = dir.join("lab.csv");
    // Eq. 13 and Eq. 14 at three water contents, as a laboratory table.
    std::fs::write(
        &csv,
        "# Eqs. 13-14\nw_pct,sigma_t_kpa,e_mpa\n16.4,89.01,3.473\n21.3,48.48,1.465\n26.2,26.41,0.930\n",
    )
    .unwrap();
    let out_dir = dir.join("out");
    let mut args = vec![
        "calibrate",
        "--targets",
        csv.to_str().unwrap(),
        "--seeds",
        "1",
    ];
    args.extend(sets(&TINY_SPECIMEN));
    args.extend(["--out", out_dir.to_str().unwrap(), "--no-packing-cache"]);
    let out = run_ok(&args);
    let text = String::from_utf8_lossy(&out.stdout);
    // Every round is printed, then the misfits.
    assert!(text.contains("round 0: worst misfit"), "{text}");
    assert!(text.contains("| w (%) | sigma_t target (kPa)"), "{text}");
    for f in ["laws.json", "calibration.json", "fig7.png"] {
        assert!(out_dir.join(f).is_file(), "{f}");
    }
    let cal: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out_dir.join("calibration.json")).unwrap()).unwrap();
    assert_eq!(cal["converged"], serde_json::json!(true));
    assert!(cal["iterations"][0]["worst_residual"].as_f64().unwrap() > 0.5);
    // laws.json is a scene file: a tensile test on it gives the calibrated strength.
    let laws = out_dir.join("laws.json");
    let run_dir = dir.join("run");
    let mut args = vec!["run", "--scene", laws.to_str().unwrap()];
    let w = "drying.w_initial_pct=21.3";
    args.extend(sets(&TINY_SPECIMEN));
    args.extend(["--set", "kind=tensile_test", "--set", w, "--set", "seed=1"]);
    args.extend(["--out", run_dir.to_str().unwrap(), "--no-packing-cache"]);
    run_ok(&args);
    let summary: Summary =
        serde_json::from_slice(&std::fs::read(run_dir.join("summary.json")).unwrap()).unwrap();
    let sigma = summary.tensile.unwrap().result.sigma_t_kpa;
    let check = cal["check"]["points"][1]["sigma_t_kpa"]["mean"]
        .as_f64()
        .unwrap();
    assert_eq!(sigma, check, "the check at 21.3 % is this very case");
}

#[test]
fn calibrate_refuses_bad_targets_naming_them_and_writes_nothing() {
    let dir = scratch("calibrate-bad");
    let csv = dir.join("lab.csv");
    std::fs::write(
        &csv,
        "w_pct,sigma_t_kpa,e_mpa\n16.4,89,3.5\n21.3,-48,1.5\n26.2,26,0.9\n",
    )
    .unwrap();
    let out_dir = dir.join("out");
    let args = [
        "calibrate",
        "--targets",
        csv.to_str().unwrap(),
        "--out",
        out_dir.to_str().unwrap(),
    ];
    let out = mudcrack(&args);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("targets.points[1].sigma_t_kpa"), "{err}");
    assert!(!out_dir.exists());
    // Too few water contents for three unknowns per law.
    let out = mudcrack(&[
        "calibrate",
        "--w",
        "16.4,26.2",
        "--out",
        out_dir.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("targets.w_pct"));
    assert!(!out_dir.exists());
}

/// `examples/tension_profile.py` on a tiny case: the first snapshot, at t = 0, is taken before
/// the first step has computed a force, so every layer's sigma_xx reads 0 (a column read
/// wrongly, the gap say, would not); once the bar has dried, shrinkage against the base puts
/// the soil above it in tension (some layer above 0.5 kPa: about 1-6 kPa here at w = 24.5 %).
#[test]
#[ignore = "needs a Python with pyarrow (MUDCRACK_PYTHON, else python3); then cargo test -- --include-ignored"]
fn tension_profile_reads_the_snapshots() {
    let text = tension_profile_of_a_tiny_run("tension-profile", &[]);
    // Per snapshot, wettest first: a heading, the layer numbers, then the two regions'
    // rows: the soil-base links' value and layers 0-3.
    let blocks: Vec<Vec<f64>> = text
        .split("w = ")
        .skip(1)
        .map(|block| {
            block
                .lines()
                .filter(|l| l.starts_with("  middle") || l.starts_with("  edges"))
                .flat_map(|l| {
                    l.split_whitespace()
                        .skip(1)
                        .map(|v| v.parse::<f64>().unwrap())
                })
                .collect()
        })
        .collect();
    // The two asked for and the final state's.
    assert_eq!(blocks.len(), 3, "{text}");
    assert!(blocks.iter().all(|b| b.len() == 2 * 5), "{text}");
    assert!(
        blocks[0].iter().all(|&v| v == 0.0),
        "stress before drying\n{text}"
    );
    assert!(
        blocks[1].iter().any(|&v| v > 0.5),
        "no tension after drying\n{text}"
    );
    // The horizontal bonds of the middle half, per snapshot: how many in layers 0-3, and how
    // far their gaps opened since the first snapshot (0 there by definition; shrinkage against
    // the base opens them).
    let row = |name: &str| -> Vec<Vec<f64>> {
        text.lines()
            .filter(|l| l.trim_start().starts_with(name))
            .map(|l| {
                l.split_whitespace()
                    .skip(1)
                    .map(|v| v.parse::<f64>().unwrap())
                    .collect()
            })
            .collect()
    };
    let (bonds, opened) = (row("h-bonds"), row("h-open"));
    assert_eq!((bonds.len(), opened.len()), (3, 3), "{text}");
    // A layer without a horizontal bond (a tiny bar has some) has no mean: nan.
    assert!(
        bonds[0].len() == 4 && bonds[0].iter().sum::<f64>() >= 4.0,
        "{text}"
    );
    assert!(opened[0].iter().all(|&v| v == 0.0 || v.is_nan()), "{text}");
    assert!(opened[1].iter().any(|&v| v > 0.0), "{text}");
}

/// Runs a tiny bar dried to w = 24 % with snapshots at 26.2 and 24.5 % (and `extra` scene
/// settings), then `examples/tension_profile.py` on it over 4 layers; returns its output.
fn tension_profile_of_a_tiny_run(name: &str, extra: &[&str]) -> String {
    let dir = scratch(name);
    let mut settings = vec![
        TINY[0],
        TINY[1],
        "drying.w_final_pct=24",
        "numerics.snapshot_w_pct=[26.2,24.5]",
    ];
    settings.extend_from_slice(extra);
    let mut args = vec!["run"];
    args.extend(sets(&settings));
    args.extend(["--threads", "1", "--out", dir.to_str().unwrap()]);
    run_ok(&args);
    let python = std::env::var("MUDCRACK_PYTHON").unwrap_or_else(|_| "python3".into());
    let out = Command::new(&python)
        .arg(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../examples/tension_profile.py"
        ))
        .arg(&dir)
        .arg("4")
        .output()
        .unwrap_or_else(|e| panic!("{python} does not start: {e}"));
    let text = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        out.status.success(),
        "{text}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    text
}

/// `examples/tension_profile.py` on a flat base (rb = 0): no fixed particle marks the base's
/// top (the wall is the plane y = 0). The script failed there (no fixed particle to take the
/// top from: a ValueError), which this test catches. The script also skips the wall's links
/// (a soil-base link's `j` is then the wall's index, not a particle's; wall links are vertical
/// and add nothing to sigma_xx); this tiny bar does not tell that apart (the wrong pairing
/// moves its layer 0 from 7.8 to 9.6 kPa, no bound separates the two), so only the crash, the
/// table's shape and the tension of the dried soil are checked.
#[test]
#[ignore = "needs a Python with pyarrow (MUDCRACK_PYTHON, else python3); then cargo test -- --include-ignored"]
fn tension_profile_reads_a_flat_base() {
    let text =
        tension_profile_of_a_tiny_run("tension-profile-flat", &["base.particle_radius_mm=0"]);
    let rows: Vec<Vec<f64>> = text
        .lines()
        .filter(|l| l.starts_with("  middle") || l.starts_with("  edges"))
        .map(|l| {
            l.split_whitespace()
                .skip(1)
                .map(|v| v.parse::<f64>().unwrap())
                .collect()
        })
        .collect();
    // Two regions in each of the three snapshots (the two asked for and the final state).
    assert_eq!(rows.len(), 6, "{text}");
    assert!(rows.iter().all(|r| r.len() == 5 && r[0] == 0.0), "{text}");
    assert!(
        rows[2..].iter().any(|r| r[1..].iter().any(|&v| v > 0.5)),
        "no tension after drying\n{text}"
    );
}

#[test]
fn the_pattern_laws_run_as_a_scene_and_are_the_pattern_studys_base() {
    // examples/studies/laws-pattern.json is a scene file (--scene) holding the laws that the
    // baseline-pattern study sets through its base: both must give the same scene.
    let studies = Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples/studies");
    let dir = scratch("laws-pattern");
    let out = dir.join("out");
    let mut args = vec!["run", "--scene"];
    let laws = studies.join("laws-pattern.json");
    args.push(laws.to_str().unwrap());
    args.extend(sets(&TINY));
    args.extend(sets(&["drying.w_final_pct=25"]));
    args.extend(["--threads", "1", "--out", out.to_str().unwrap()]);
    run_ok(&args);
    let s: Summary = case::read_summary(&out).unwrap();

    let study: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(studies.join("baseline-pattern.json")).unwrap(),
    )
    .unwrap();
    let mut doc = Scene::default().to_value();
    for (name, value) in study["base"].as_object().unwrap() {
        mudcrack_engine::scene::set_dotted(&mut doc, name, value.clone()).unwrap();
    }
    let from_study = Scene::from_value(doc).unwrap();
    assert_eq!(s.scene.laws, from_study.laws);
    assert_ne!(s.scene.laws, Scene::default().laws);
}

#[test]
fn each_study_at_k_star_is_its_printed_law_study_on_the_pattern_laws() {
    // examples/studies/<study>-pattern.json must stay <study>.json with only the baseline
    // pattern's strength scale added to its base (and its name marked), or its report
    // section would compare unlike studies.
    let studies = Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples/studies");
    let read = |name: &str| -> serde_json::Value {
        let text = std::fs::read_to_string(studies.join(format!("{name}.json"))).unwrap();
        serde_json::from_str(&text).unwrap()
    };
    let scale = read("baseline-pattern")["base"]["laws.tn.scale"].clone();
    assert!(scale.is_number());
    let mut seen = 0;
    for entry in std::fs::read_dir(&studies).unwrap() {
        let path = entry.unwrap().path();
        let stem = path.file_stem().unwrap().to_str().unwrap().to_string();
        let Some(printed) = stem.strip_suffix("-pattern") else {
            continue;
        };
        if path.extension().is_none_or(|e| e != "json")
            || printed == "baseline"
            || printed == "laws"
        {
            continue;
        }
        let at_k = read(&stem);
        let mut expected = read(printed);
        expected["base"]["laws.tn.scale"] = scale.clone();
        expected["name"] = format!("{} at k* = 1.7", expected["name"].as_str().unwrap()).into();
        assert_eq!(at_k, expected, "{stem}.json");
        seen += 1;
    }
    assert_eq!(seen, 5, "the five studies at k*");
}
