//! The engine against another code (docs/VERIFICATION.md): the start-state export, the
//! import of another code's run, and, where YADE is installed (`apt-get install yade`), the
//! exact cases and a small drying and tensile test run by both codes.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::Duration;

use common::{config, spawn_app, tiny_base};
use serde_json::{Value, json};

fn mudcrack(args: &[&str]) -> Output {
    common::mudcrack_command()
        .args(args)
        .output()
        .expect("the mudcrack binary runs")
}

fn run_ok(args: &[&str]) -> Output {
    let out = mudcrack(args);
    assert!(
        out.status.success(),
        "mudcrack {args:?} failed: {}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

fn scratch(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR"))
        .join("mudcrack-verification")
        .join(name);
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn read_json(p: &Path) -> Value {
    serde_json::from_slice(&std::fs::read(p).unwrap()).unwrap()
}

/// An 8 x 4 mm bar dried to the end of the schedule 20 times faster than the paper: it
/// breaks soil-soil and soil-base bonds in under a second.
const BAR: [&str; 6] = [
    "--set",
    "sample.length_mm=8",
    "--set",
    "sample.height_mm=4",
    "--set",
    "numerics.drying_speedup=20",
];

fn run_bar(dir: &Path) -> PathBuf {
    let case = dir.join("mudcrack");
    let mut args = vec!["run", "--out", s(&case), "--threads", "1"];
    args.extend(BAR);
    run_ok(&args);
    case
}

/// mudcrack's own run written as another code's files (breaks.csv, end.csv, run.json):
/// its micro-cracks and its final snapshot.
fn own_run_as_peer(case: &Path, out: &Path) {
    std::fs::create_dir_all(out).unwrap();
    let summary = mudcrack_store::case::read_summary(case).unwrap();
    let log =
        mudcrack_store::results::read_microcracks(&case.join(mudcrack_store::results::MICROCRACKS))
            .unwrap();
    let mut breaks = String::from("time_s,w_pct,x_m,y_m,i,j,mode\n");
    for m in &log {
        breaks += &format!(
            "{:?},{:?},{:?},{:?},{},{},{}\n",
            m.time_s,
            m.w_pct,
            m.x_m,
            m.y_m,
            m.i,
            m.j,
            m.mode.as_str()
        );
    }
    std::fs::write(out.join("breaks.csv"), breaks).unwrap();
    let snaps = mudcrack_store::results::read_snapshots(
        &case.join(mudcrack_store::results::SNAPSHOTS),
        &case.join(mudcrack_store::results::SNAPSHOT_LINKS),
    )
    .unwrap();
    let last = snaps.last().unwrap();
    let mut end = String::from("id,x,y,radius,vx,vy\n");
    for p in &last.particles {
        end += &format!(
            "{},{:?},{:?},{:?},{:?},{:?}\n",
            p.id, p.x_m, p.y_m, p.radius_m, p.vx_m_s, p.vy_m_s
        );
    }
    std::fs::write(out.join("end.csv"), end).unwrap();
    let run = json!({
        "code": "mudcrack itself", "content_hash": summary.content_hash,
        "w_end_pct": summary.w_final_pct, "time_s": last.time_s, "steps": summary.cost.steps,
        "dt_min_s": summary.cost.dt_min_s, "dt_max_s": summary.cost.dt_max_s,
        "wall_seconds": summary.cost.wall_seconds, "complete": true,
    });
    std::fs::write(out.join("run.json"), run.to_string()).unwrap();
}

fn metrics(case: &Path) -> Value {
    serde_json::from_slice(&run_ok(&["analyse", s(case)]).stdout).unwrap()
}

#[test]
fn a_run_imported_as_another_codes_is_analysed_as_its_own() {
    // The import must hand the crack analysis exactly what it reads of a case: mudcrack's
    // own run, exported and imported as if another code had made it, analyses the same.
    let dir = scratch("round-trip");
    let case = run_bar(&dir);
    let start = dir.join("start.json");
    run_ok(&["export", s(&case), "--out", s(&start)]);
    let st = read_json(&start);
    let summary = read_json(&case.join("summary.json"));
    assert_eq!(st["format"], "mudcrack-start-state");
    assert_eq!(st["content_hash"], summary["content_hash"]);
    assert_eq!(st["packing"], summary["packing"]);
    assert_eq!(
        st["bonds"].as_array().unwrap().len() as u64,
        summary["packing"]["bonds"].as_u64().unwrap()
    );
    let peer = dir.join("own-run");
    own_run_as_peer(&case, &peer);
    let imported = dir.join("imported");
    run_ok(&["import-peer", s(&start), s(&peer), "--out", s(&imported)]);
    let (a, b) = (metrics(&case), metrics(&imported));
    assert!(
        a["microcracks_soil_soil"].as_u64().unwrap() + a["debonding"].as_u64().unwrap() > 5,
        "the bar breaks bonds: {a}"
    );
    // The cost is the other code's own; every crack figure must be the same.
    for key in [
        "main_cracks",
        "bottom_initiated_cracks",
        "minor_clusters",
        "microcracks_soil_soil",
        "microcracks_soil_soil_tension",
        "microcracks_soil_soil_shear",
        "debonding",
        "first_microcrack_w_pct",
        "first_debonding_w_pct",
        "mean_width_mm",
        "bottom_strain",
        "top_strain",
        "edge_curling_mm",
        "final_mean_radius_mm",
        "volumetric_strain",
        "cracks",
    ] {
        assert!(a.get(key).is_some(), "analyse prints {key}");
        assert_eq!(a.get(key), b.get(key), "{key}");
    }
    assert_eq!(
        read_json(&imported.join("peer.json"))["run"]["code"],
        "mudcrack itself"
    );
}

#[test]
fn a_peer_run_stopped_early_is_compared_down_to_the_water_content_it_reached() {
    // mudcrack's own run as a peer's that stopped half-way (as `mudcrack_peer.py --max-wall`
    // leaves it): its breaks down to the cut, run.json's w_end_pct at the cut. The
    // comparison reads both runs down to the cut only, so they agree exactly there, and
    // leaves out what the stopped run cannot tell: the end state and the later counts.
    let dir = scratch("cut-pair");
    let seed = dir.join("seed1");
    let case = run_bar(&seed);
    let start = seed.join("start.json");
    run_ok(&["export", s(&case), "--out", s(&start)]);
    let peer = seed.join("peer-run");
    own_run_as_peer(&case, &peer);
    let breaks = std::fs::read_to_string(peer.join("breaks.csv")).unwrap();
    let w_of = |line: &str| line.split(',').nth(1).unwrap().parse::<f64>().unwrap();
    let rows: Vec<&str> = breaks.lines().skip(1).collect();
    let w_cut = w_of(rows[rows.len() / 2]);
    let kept: Vec<&str> = rows.iter().copied().filter(|l| w_of(l) >= w_cut).collect();
    assert!(
        kept.len() < rows.len(),
        "the bar breaks bonds after the cut"
    );
    let header = breaks.lines().next().unwrap();
    std::fs::write(
        peer.join("breaks.csv"),
        format!("{header}\n{}\n", kept.join("\n")),
    )
    .unwrap();
    let mut run = read_json(&peer.join("run.json"));
    run["w_end_pct"] = json!(w_cut);
    run["complete"] = json!(false);
    std::fs::write(peer.join("run.json"), run.to_string()).unwrap();
    let imported = seed.join("yade");
    let import = ["import-peer", s(&start), s(&peer), "--out", s(&imported)];
    let refused = mudcrack(&import);
    assert!(!refused.status.success() && !imported.exists());
    assert!(
        String::from_utf8_lossy(&refused.stderr).contains("--stopped-early"),
        "the refusal says how to import it"
    );
    run_ok(&[&import[..], &["--stopped-early"]].concat());
    let out = run_ok(&["verify", "compare", s(&dir), "--json"]);
    let rows: Vec<Value> = serde_json::from_slice(&out.stdout).unwrap();
    let row = |name: &str| rows.iter().find(|r| r["figure"] == name);
    for name in [
        "first soil-soil micro-crack, w %",
        "soil-base bonds broken (debonding)",
        "shear breaks, share of soil-soil",
    ] {
        if let Some(r) = row(name) {
            assert_eq!(r["seeds"], 1, "{name}");
            assert_eq!(r["ours"], r["peer"], "{name}: {r}");
        }
    }
    assert!(row("first soil-soil micro-crack, w %").is_some());
    for name in [
        "main cracks",
        "edge curling, mm",
        "bottom strain at the end",
    ] {
        assert!(row(name).is_none(), "{name} is of the end state");
    }
    assert!(
        !rows
            .iter()
            .any(|r| r["figure"].as_str().unwrap().starts_with("radial")),
        "the radial figures are of the end state"
    );
}

#[test]
fn a_malformed_import_is_refused_naming_what_is_wrong_and_writes_nothing() {
    let dir = scratch("bad-import");
    let case = run_bar(&dir);
    let start = dir.join("start.json");
    run_ok(&["export", s(&case), "--out", s(&start)]);
    let good = dir.join("good");
    own_run_as_peer(&case, &good);
    let breaks = std::fs::read_to_string(good.join("breaks.csv")).unwrap();
    let first = breaks.lines().nth(1).unwrap().to_string();
    let fields: Vec<&str> = first.split(',').collect();
    let with = |i: usize, v: &str| {
        let mut f = fields.clone();
        f[i] = v;
        breaks.replacen(&first, &f.join(","), 1)
    };
    let run = std::fs::read_to_string(good.join("run.json")).unwrap();
    let cases: Vec<(&str, &str, String, &str)> = vec![
        ("mode", "breaks.csv", with(6, "twist"), "column mode"),
        ("pair", "breaks.csv", with(5, "99999"), "were not bonded"),
        ("number", "breaks.csv", with(1, "wet"), "column w_pct"),
        ("w", "breaks.csv", with(1, "40"), "breaks[0].w_pct"),
        (
            "twice",
            "breaks.csv",
            format!("{breaks}{first}\n"),
            "breaks a second time",
        ),
        (
            "column",
            "breaks.csv",
            breaks.replacen("mode", "kind", 1),
            "no column `mode`",
        ),
        (
            "hash",
            "run.json",
            run.replacen("\"content_hash\":\"", "\"content_hash\":\"0", 1),
            "content_hash",
        ),
        (
            "incomplete",
            "run.json",
            run.replace("\"complete\":true", "\"complete\":false"),
            "complete",
        ),
    ];
    for (name, file, text, says) in cases {
        let bad = dir.join(name);
        std::fs::create_dir_all(&bad).unwrap();
        for f in ["breaks.csv", "end.csv", "run.json"] {
            std::fs::copy(good.join(f), bad.join(f)).unwrap();
        }
        std::fs::write(bad.join(file), text).unwrap();
        let out_dir = dir.join(format!("{name}-case"));
        let out = mudcrack(&["import-peer", s(&start), s(&bad), "--out", s(&out_dir)]);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{name}: {err}");
        assert!(err.contains(says), "{name}: {err}");
        assert!(
            !out_dir.exists(),
            "{name}: {} was written",
            out_dir.display()
        );
    }
    // A final state that leaves out a soil particle.
    let bad = dir.join("short-end");
    std::fs::create_dir_all(&bad).unwrap();
    for f in ["breaks.csv", "run.json"] {
        std::fs::copy(good.join(f), bad.join(f)).unwrap();
    }
    let end = std::fs::read_to_string(good.join("end.csv")).unwrap();
    let second = end.lines().nth(1).unwrap();
    std::fs::write(
        bad.join("end.csv"),
        end.replacen(&format!("{second}\n"), "", 1),
    )
    .unwrap();
    let out_dir = dir.join("short-end-case");
    let out = mudcrack(&["import-peer", s(&start), s(&bad), "--out", s(&out_dir)]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("soil particle 0 is missing"), "{err}");
    assert!(!out_dir.exists());
    // The good run imports, and then the same directory is not overwritten.
    let out_dir = dir.join("good-case");
    run_ok(&["import-peer", s(&start), s(&good), "--out", s(&out_dir)]);
    let again = mudcrack(&["import-peer", s(&start), s(&good), "--out", s(&out_dir)]);
    assert_eq!(again.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&again.stderr).contains("exists already"));
}

#[test]
fn an_export_of_a_case_that_is_not_done_is_refused() {
    let dir = scratch("not-done");
    let half = dir.join("half");
    std::fs::create_dir_all(&half).unwrap();
    std::fs::write(half.join("microcracks.parquet"), b"").unwrap();
    let out_file = dir.join("start.json");
    let out = mudcrack(&["export", s(&half), "--out", s(&out_file)]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("summary.json") && err.contains("not done"),
        "{err}"
    );
    assert!(!out_file.exists());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_service_exports_a_done_cases_start_state_and_refuses_others() {
    let dir = scratch("service");
    let app = spawn_app(config(&dir, 1)).await;
    let id = app
        .submit(json!({"name": "export", "base": tiny_base(), "vary": {"seed": [1, 2]}}))
        .await;
    let (_, rows) = app.get_json(&format!("/api/sweeps/{id}/cases")).await;
    let second = rows[1]["id"].as_i64().unwrap();
    let (st, _) = app
        .post_json(&format!("/api/cases/{second}/cancel"), b"")
        .await;
    assert_eq!(st, 200);
    app.wait_finished(id, Duration::from_secs(120)).await;
    let (st, v) = app
        .get_json(&format!("/api/cases/{second}/start-state"))
        .await;
    assert_eq!((st, v["field"].as_str()), (409, Some("status")), "{v}");
    assert!(v["reason"].as_str().unwrap().contains("cancelled"), "{v}");
    let first = rows[0]["id"].as_i64().unwrap();
    let (st, start) = app
        .get_json(&format!("/api/cases/{first}/start-state"))
        .await;
    assert_eq!(st, 200, "{start}");
    let (_, case) = app.get_json(&format!("/api/cases/{first}")).await;
    assert_eq!(start["content_hash"], case["scene_hash"]);
    let summary = read_json(
        &dir.join(case["result_dir"].as_str().unwrap())
            .join("summary.json"),
    );
    assert_eq!(start["packing"], summary["packing"]);
    let (st, v) = app.get_json("/api/cases/999/start-state").await;
    assert_eq!((st, v["field"].as_str()), (404, Some("id")));
    app.stop().await.unwrap();
}

// --- with YADE -------------------------------------------------------------------------

fn peer_script() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../peers/yade/mudcrack_peer.py")
}

/// Runs the YADE peer script (in a network namespace of its own where one can be made:
/// YADE's launcher opens two ports), and checks that it succeeded.
fn yade(args: &[&str]) {
    let out = yade_output(args);
    assert!(
        out.status.success(),
        "yade {args:?}: {}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

fn yade_output(args: &[&str]) -> Output {
    let isolated = Command::new("unshare")
        .args(["-n", "true"])
        .status()
        .is_ok_and(|s| s.success());
    let mut cmd = if isolated {
        let mut c = Command::new("unshare");
        c.args(["-n", "yade"]);
        c
    } else {
        Command::new("yade")
    };
    cmd.args(["-j1", "-n", "-x"])
        .arg(peer_script())
        .args(args)
        .output()
        .expect("yade runs")
}

/// The exact cases, written by `mudcrack verify cases`, and each code's trace of `name`.
fn traces(dir: &Path, name: &str, yade_flags: &[&str]) -> (PathBuf, PathBuf, PathBuf) {
    let cases = dir.join("cases");
    if !cases.join(format!("{name}.json")).is_file() {
        run_ok(&["verify", "cases", "--out", s(&cases), "--threads", "1"]);
    }
    let case = cases.join(format!("{name}.json"));
    let ours = dir.join(format!("mudcrack-{name}"));
    run_ok(&["verify", "trace", s(&case), "--out", s(&ours)]);
    let peer = dir.join(format!("yade-{name}{}", yade_flags.len()));
    let mut args = vec!["trace", s(&case), s(&peer)];
    args.extend(yade_flags);
    yade(&args);
    (case, ours, peer)
}

fn diff(case: &Path, a: &Path, b: &Path, tolerance: &str) -> (Output, Value) {
    let out = mudcrack(&[
        "verify",
        "diff",
        s(case),
        s(a),
        s(b),
        "--tolerance",
        tolerance,
    ]);
    let d = serde_json::from_slice(&out.stdout).unwrap_or(Value::Null);
    (out, d)
}

fn rel(d: &Value, quantity: &str) -> f64 {
    d["quantities"]
        .as_array()
        .unwrap()
        .iter()
        .find(|q| q["quantity"] == quantity)
        .unwrap()["rel"]
        .as_f64()
        .unwrap()
}

#[test]
#[ignore = "needs YADE (Debian: apt-get install yade); then cargo test -- --include-ignored"]
fn two_bonded_disks_agree_with_yade_to_round_off_once_the_kinematics_are_the_same() {
    let dir = scratch("yade-two-disks");
    // With YADE's shear increment and rotation turned into mudcrack's (both conventions of
    // order gap / R, peers/yade/mudcrack_peer.py), every force agrees to round-off at
    // every one of the 7,000 steps, and both bonds break at the same step.
    let (case, ours, peer) = traces(&dir, "two-disks", &["--mudcrack-kinematics"]);
    let (out, d) = diff(&case, &ours, &peer, "1e-12");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(d["same_breaks"], 2, "{d}");
    // YADE's own shear increment scales the relative velocity by (R1 + R2) / d: the normal
    // force still agrees, the shear force is smaller by the bond's stretch over its length
    // (2 um over 0.6 mm: 0.33 %), and the shear break comes a few steps later.
    let raw = dir.join("yade-raw");
    yade(&["trace", s(&case), s(&raw)]);
    let (out, d) = diff(&case, &ours, &raw, "1e-12");
    assert!(!out.status.success());
    let breaks = d["breaks"].as_array().unwrap();
    assert_eq!(breaks.len(), 1, "{d}");
    assert_eq!(
        (breaks[0]["i"].as_u64(), breaks[0]["j"].as_u64()),
        (Some(0), Some(2))
    );
    assert!(
        breaks[0]["step_b"].as_u64() > breaks[0]["step_a"].as_u64(),
        "{d}"
    );
    // Up to the break, the normal forces are the same; compare before it.
    let lines = |p: &Path| std::fs::read_to_string(format!("{}_links.csv", s(p))).unwrap();
    let before = |text: String| -> Vec<(f64, f64)> {
        text.lines()
            .skip(1)
            .filter(|l| l.starts_with("2000,0,2,"))
            .map(|l| {
                let f: Vec<&str> = l.split(',').collect();
                (f[3].parse().unwrap(), f[4].parse().unwrap())
            })
            .collect()
    };
    let (a, b) = (before(lines(&ours))[0], before(lines(&raw))[0]);
    assert!((a.0 - b.0).abs() < 1e-12 * a.0.abs(), "{a:?} {b:?}");
    let shear_ratio = b.1 / a.1;
    assert!((0.995..0.998).contains(&shear_ratio), "{shear_ratio}");
}

#[test]
#[ignore = "needs YADE (Debian: apt-get install yade); then cargo test -- --include-ignored"]
fn an_undamped_lattice_agrees_with_yade_and_damping_amplifies_round_off() {
    let dir = scratch("yade-lattice");
    let (case, ours, peer) = traces(&dir, "lattice-undamped", &["--mudcrack-kinematics"]);
    let (out, d) = diff(&case, &ours, &peer, "1e-8");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(rel(&d, "displacement") < 1e-9, "{d}");
    // With local damping (sign(v)), round-off differences of a velocity near zero grow
    // while the lattice moves, well beyond round-off, and die out as it comes to rest.
    let (case, ours, peer) = traces(&dir, "lattice", &["--mudcrack-kinematics"]);
    let (_, d) = diff(&case, &ours, &peer, "1e-8");
    let worst = d["quantities"]
        .as_array()
        .unwrap()
        .iter()
        .map(|q| q["rel"].as_f64().unwrap())
        .fold(0.0, f64::max);
    assert!(worst > 1e-8 && worst < 1e-2, "{d}");
    let last = |p: &Path| {
        let text = std::fs::read_to_string(format!("{}_particles.csv", s(p))).unwrap();
        text.lines()
            .filter(|l| l.starts_with("3000,"))
            .map(|l| {
                l.split(',')
                    .skip(2)
                    .take(2)
                    .map(|x| x.parse::<f64>().unwrap())
                    .collect::<Vec<_>>()
            })
            .collect::<Vec<_>>()
    };
    for (p, q) in last(&ours).iter().zip(last(&peer)) {
        assert!((p[0] - q[0]).hypot(p[1] - q[1]) < 1e-15, "{p:?} {q:?}");
    }
}

#[test]
#[ignore = "needs YADE (Debian: apt-get install yade); then cargo test -- --include-ignored"]
fn a_small_tensile_test_and_a_small_drying_agree_with_yade() {
    let dir = scratch("yade-small");
    // The tensile test on one 20 x 10 mm specimen: YADE's own damping and refresh, the
    // same grips, stress and fit.
    let t = dir.join("tensile");
    run_ok(&[
        "run",
        "--out",
        s(&t),
        "--threads",
        "1",
        "--set",
        "kind=tensile_test",
        "--set",
        "drying.w_initial_pct=21.3",
        "--set",
        "tensile.length_mm=20",
        "--set",
        "tensile.width_mm=10",
    ]);
    let start = dir.join("tensile-start.json");
    run_ok(&["export", s(&t), "--out", s(&start)]);
    let run = dir.join("tensile-yade");
    yade(&["tensile", s(&start), s(&run)]);
    let v: Value =
        serde_json::from_slice(&run_ok(&["verify", "tensile", s(&t), s(&run)]).stdout).unwrap();
    for q in ["sigma_t", "e"] {
        let r = v["relative_difference"][q].as_f64().unwrap();
        assert!(r.abs() < 0.02, "{q}: {v}");
    }
    // A drying bar through YADE and back: the comparison table reads both.
    let seed = dir.join("dry").join("seed1");
    let case = run_bar(&seed);
    let start = seed.join("start.json");
    run_ok(&["export", s(&case), "--out", s(&start)]);
    let run = seed.join("yade-run");
    yade(&["dry", s(&start), s(&run)]);
    run_ok(&[
        "import-peer",
        s(&start),
        s(&run),
        "--out",
        s(&seed.join("yade")),
    ]);
    let table = run_ok(&["verify", "compare", s(&dir.join("dry"))]);
    let table = String::from_utf8_lossy(&table.stdout);
    assert!(
        table.contains("| first soil-soil micro-crack, w % | 1 |"),
        "{table}"
    );
    let (a, b) = (metrics(&case), metrics(&seed.join("yade")));
    // One seed of a fast drying: the codes break about as many bonds, first at about the
    // same water content.
    let broken =
        |m: &Value| m["microcracks_soil_soil"].as_f64().unwrap() + m["debonding"].as_f64().unwrap();
    let (na, nb) = (broken(&a), broken(&b));
    assert!((na - nb).abs() <= 0.5 * na.max(nb), "{na} {nb}");
    let (wa, wb) = (
        a["first_microcrack_w_pct"].as_f64().unwrap(),
        b["first_microcrack_w_pct"].as_f64().unwrap(),
    );
    assert!((wa - wb).abs() < 0.5, "{wa} {wb}");
}

#[test]
#[ignore = "needs YADE (Debian: apt-get install yade); then cargo test -- --include-ignored"]
fn a_yade_drying_stopped_and_resumed_from_its_checkpoint_ends_as_one_that_never_stopped() {
    // A full drying in YADE outlasts a sitting (docs/VERIFICATION.md, part d), so the peer
    // script saves checkpoints and goes on from the last one. The bar's 27,245 steps, once
    // straight through and once stopped twice: at step 10,000 (a checkpoint) and at 17,000
    // (between two: the resume repeats the steps from 15,000).
    let dir = scratch("yade-resume");
    let case = run_bar(&dir);
    let start = dir.join("start.json");
    run_ok(&["export", s(&case), "--out", s(&start)]);
    let (whole, parts) = (dir.join("whole"), dir.join("parts"));
    let every = ["--checkpoint-every", "5000"];
    yade(&[&["dry", s(&start), s(&whole)][..], &every].concat());
    yade(
        &[
            &["dry", s(&start), s(&parts), "--max-steps", "10000"][..],
            &every,
        ]
        .concat(),
    );
    let run = read_json(&parts.join("run.json"));
    assert_eq!(
        (run["complete"].as_bool(), run["steps"].as_u64()),
        (Some(false), Some(10000))
    );
    assert!(parts.join("checkpoint.json").is_file());
    assert!(parts.join("checkpoint-10000.yade.gz").is_file());
    assert!(
        !parts.join("checkpoint-5000.yade.gz").exists(),
        "older scenes are removed"
    );

    // A checkpoint of another refresh or checkpoint period is refused, naming it, and stays
    // as it was.
    let saved = std::fs::read(parts.join("checkpoint.json")).unwrap();
    for (flag, value, field) in [
        ("--every", "50", "refresh_every_steps is 100"),
        (
            "--checkpoint-every",
            "4000",
            "checkpoint_every_steps is 5000",
        ),
    ] {
        let out = yade_output(&["dry", s(&start), s(&parts), "--resume", flag, value]);
        let text = String::from_utf8_lossy(&out.stdout) + String::from_utf8_lossy(&out.stderr);
        assert!(text.contains(field), "{text}");
        assert_eq!(std::fs::read(parts.join("checkpoint.json")).unwrap(), saved);
        assert!(parts.join("checkpoint-10000.yade.gz").is_file());
    }

    let resume = ["dry", s(&start), s(&parts), "--resume"];
    yade(&[&resume[..], &every, &["--max-steps", "7000"]].concat());
    let run = read_json(&parts.join("run.json"));
    assert_eq!(
        (run["steps"].as_u64(), run["resumed"].as_u64()),
        (Some(17000), Some(1))
    );
    assert!(parts.join("checkpoint-15000.yade.gz").is_file());
    yade(&[&resume[..], &every].concat());
    let run = read_json(&parts.join("run.json"));
    let straight = read_json(&whole.join("run.json"));
    assert_eq!(run["complete"].as_bool(), Some(true));
    assert_eq!(run["resumed"].as_u64(), Some(2));
    assert_eq!(run["steps"], straight["steps"]);
    assert!(
        !parts.join("checkpoint.json").exists(),
        "a finished run keeps no checkpoint"
    );
    // The same bits: the same breaks and the same end state.
    for f in ["breaks.csv", "end.csv"] {
        let (a, b) = (
            std::fs::read_to_string(whole.join(f)).unwrap(),
            std::fs::read_to_string(parts.join(f)).unwrap(),
        );
        assert!(a == b, "{f} differs after the resume");
    }
}
