//! `mudcrack reanalyse` end to end: tiny cases run by the service on a real SQLite file,
//! their stored metrics spoilt, then the real binary run beside the still running service.

use std::path::{Path, PathBuf};
use std::process::Output;
use std::time::{Duration, SystemTime};

use mudcrack_store::case::{self, Summary};
use mudcrack_store::results;
use serde_json::{Value, json};

mod common;
use common::*;

/// An 8 x 4 mm bar dried to the end, which breaks bonds in about a second, with crack
/// thresholds low enough for its short clusters to be main cracks: the reanalysis must use
/// the case's own rules (under the defaults it has none).
fn cracking_base() -> Value {
    json!({"sample.length_mm": 8, "sample.height_mm": 4, "drying.w_final_pct": 16.4,
           "cracks.main_min_length_diameters": 1, "cracks.main_min_rise_diameters": 0.5})
}

async fn run_sweep(app: &Api, name: &str, base: Value) -> Value {
    let id = app.submit(json!({"name": name, "base": base})).await;
    app.wait_finished(id, Duration::from_secs(120)).await;
    let (st, cases) = app.get_json(&format!("/api/sweeps/{id}/cases")).await;
    assert_eq!(st, 200, "{cases}");
    assert_eq!(cases[0]["status"], "done", "{cases}");
    cases[0].clone()
}

async fn reanalyse(dir: &Path) -> Output {
    let dir = dir.to_path_buf();
    let out = tokio::task::spawn_blocking(move || {
        common::mudcrack_command()
            .arg("reanalyse")
            .arg("--data")
            .arg(dir)
            .output()
            .unwrap()
    })
    .await
    .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

async fn stored_metrics(app: &Api, id: i64) -> Value {
    let (st, case) = app.get_json(&format!("/api/cases/{id}")).await;
    assert_eq!(st, 200, "{case}");
    case["metrics"].clone()
}

fn modified(path: PathBuf) -> SystemTime {
    std::fs::metadata(path).unwrap().modified().unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn reanalyse_restores_stale_metrics_and_a_second_run_changes_nothing() {
    let data = scratch("reanalyse");
    let app = spawn_app(config(&data, 1)).await;
    // A desiccation case, the same case again (it reuses the first one's directory) and a
    // tensile test.
    let first = run_sweep(&app, "first", cracking_base()).await;
    let again = run_sweep(&app, "again", cracking_base()).await;
    let tensile = run_sweep(
        &app,
        "tensile",
        json!({"kind": "tensile_test", "tensile.length_mm": 6, "tensile.width_mm": 3,
               "tensile.grip_mm": 1}),
    )
    .await;
    let (a, b, t) = (
        first["id"].as_i64().unwrap(),
        again["id"].as_i64().unwrap(),
        tensile["id"].as_i64().unwrap(),
    );
    assert_eq!(again["reused_from"], json!(a));
    let case_dir = data.join(first["result_dir"].as_str().unwrap());
    let summary: Summary = case::read_summary(&case_dir).unwrap();
    let cracks_path = case_dir.join(results::CRACKS);
    let cracks = results::read_cracks(&cracks_path).unwrap();
    let main = summary.metrics.as_ref().unwrap().main_cracks;
    assert!(
        main > 0 && !cracks.is_empty(),
        "the case is meant to have main cracks"
    );
    assert_eq!(first["metrics"]["main_cracks"], json!(main));

    // Spoil all three stores: the database (every case, the tensile one too), the summary's
    // metrics and the crack table.
    let db = mudcrack_service::queue::open(&data).await.unwrap();
    sqlx::query("UPDATE jobs SET metrics = json_set(metrics, '$.main_cracks', 99)")
        .execute(&db)
        .await
        .unwrap();
    let mut spoilt = serde_json::to_value(&summary).unwrap();
    spoilt["metrics"]["main_cracks"] = json!(99);
    spoilt["metrics"]["cracks"] = json!([]);
    std::fs::write(case_dir.join(case::SUMMARY), spoilt.to_string()).unwrap();
    std::fs::write(&cracks_path, b"not parquet").unwrap();
    // The crack pictures outline the main cracks, so they are redrawn too.
    let picture = std::fs::read_dir(&case_dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| {
            p.file_name()
                .unwrap()
                .to_string_lossy()
                .starts_with("cracks_w")
        })
        .expect("a crack picture");
    std::fs::remove_file(&picture).unwrap();

    // While the service runs: each desiccation case is reported and restored.
    let out = reanalyse(&data).await;
    let stdout = String::from_utf8_lossy(&out.stdout);
    let lines: Vec<&str> = stdout.lines().collect();
    assert_eq!(
        lines,
        [
            format!("case {a}: main cracks 99 -> {main}"),
            format!("case {b}: main cracks 99 -> {main} (reuses case {a})"),
            "3 done cases: 2 changed, 0 unchanged, 1 tensile skipped, 0 failed".to_string(),
        ],
        "{stdout}"
    );
    assert_eq!(case::read_summary(&case_dir).unwrap(), summary);
    assert_eq!(results::read_cracks(&cracks_path).unwrap(), cracks);
    assert!(picture.is_file(), "{} redrawn", picture.display());
    assert_eq!(stored_metrics(&app, a).await, first["metrics"]);
    assert_eq!(stored_metrics(&app, b).await, first["metrics"]);
    // The tensile case is not touched (it has no crack metrics to recompute).
    assert_eq!(stored_metrics(&app, t).await["main_cracks"], json!(99));

    // A second run finds everything current and writes nothing.
    let written = (
        modified(case_dir.join(case::SUMMARY)),
        modified(cracks_path.clone()),
    );
    let out = reanalyse(&data).await;
    assert_eq!(
        String::from_utf8_lossy(&out.stdout),
        "3 done cases: 0 changed, 2 unchanged, 1 tensile skipped, 0 failed\n"
    );
    assert_eq!(
        (
            modified(case_dir.join(case::SUMMARY)),
            modified(cracks_path)
        ),
        written
    );
    no_temporaries(&case_dir);
    db.close().await;
    app.stop().await.unwrap();
}

#[test]
fn reanalyse_without_a_database_is_refused_and_creates_none() {
    let data = scratch("reanalyse-missing");
    let out = common::mudcrack_command()
        .args(["reanalyse", "--data"])
        .arg(data.join("typo"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("no database"));
    assert!(!data.join("typo").exists());
}

fn no_temporaries(dir: &Path) {
    for e in std::fs::read_dir(dir).unwrap() {
        let name = e.unwrap().file_name();
        assert!(!name.to_string_lossy().ends_with(".tmp"), "{name:?} left");
    }
}
