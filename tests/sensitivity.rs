//! Sensitivity studies end to end: a tiny Morris sweep through the HTTP API, run to done by
//! the real worker pool on small scenes, read at `/api/sweeps/{id}/sensitivity` as JSON
//! and Parquet; and the specs that must be refused, naming the field, storing nothing.

mod common;

use std::time::Duration;

use arrow_array::{Array, Float64Array, StringArray};
use common::*;
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use serde_json::{Value, json};

fn morris_spec() -> Value {
    json!({
        "name": "tiny morris",
        "base": tiny_base(),
        "mode": "morris",
        "vary": {
            "base.bond_factor": {"from": 0.5, "to": 2.0, "log": true},
            "drying.alpha": {"from": 0.07, "to": 0.1},
        },
        "trajectories": 3,
        "design_seed": 5,
        "replicates": 2,
    })
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_tiny_morris_sweep_runs_to_done_and_its_sensitivity_has_every_index() {
    let dir = scratch("sensitivity-morris");
    let app = spawn_app(config(&dir, 2)).await;
    let (st, created) = app
        .post_json("/api/sweeps", morris_spec().to_string().as_bytes())
        .await;
    assert_eq!(st, 201, "{created}");
    // r (D + 1) points, each with 2 replicates.
    assert_eq!(created["case_count"], json!(3 * 3 * 2));
    let id = created["id"].as_i64().unwrap();

    // Read while it runs: the answer counts what is done.
    let (st, early) = app.get_json(&format!("/api/sweeps/{id}/sensitivity")).await;
    assert_eq!(st, 200, "{early}");
    assert!(early["cases_done"].as_u64().unwrap() <= 18);

    let status = app.wait_finished(id, Duration::from_secs(300)).await;
    assert_eq!(status["counts"]["done"], json!(18), "{status}");

    let metric = "metrics.microcracks_total";
    let (st, v) = app
        .get_json(&format!("/api/sweeps/{id}/sensitivity?metric={metric}"))
        .await;
    assert_eq!(st, 200, "{v}");
    assert_eq!(v["mode"], json!("morris"));
    assert_eq!(v["factors"], json!(["base.bond_factor", "drying.alpha"]));
    assert_eq!(
        (v["cases"].as_u64(), v["cases_done"].as_u64()),
        (Some(18), Some(18))
    );
    assert_eq!(v["design"]["trajectories"], json!(3));
    assert_eq!(v["design"]["levels"], json!(4));
    let m = &v["metrics"].as_array().unwrap()[..];
    assert_eq!(m.len(), 1);
    assert_eq!(m[0]["metric"], json!(metric));
    assert_eq!(m[0]["cases_with_value"], json!(18));
    // Two replicates per point: the seeds' scatter is measured, so there is a floor.
    assert!(m[0]["noise_floor"].as_f64().unwrap() >= 0.0, "{}", m[0]);
    // Each entry names its factor, in the order of the top-level list.
    let named: Vec<&Value> = m[0]["factors"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| &f["factor"])
        .collect();
    assert_eq!(
        named,
        v["factors"].as_array().unwrap().iter().collect::<Vec<_>>()
    );
    for f in m[0]["factors"].as_array().unwrap() {
        assert_eq!(f["effects"], json!(3), "one effect per trajectory: {f}");
        let mu_star = f["mu_star"]["value"].as_f64().unwrap();
        assert!(mu_star >= f["mu"]["value"].as_f64().unwrap().abs() - 1e-12);
        let ci = f["mu_star"]["ci"].as_array().unwrap();
        assert!(ci[0].as_f64().unwrap() <= mu_star && mu_star <= ci[1].as_f64().unwrap());
        assert!(f["above_noise"].is_boolean(), "{f}");
    }

    // Every scalar metric without `metric`.
    let (st, all) = app.get_json(&format!("/api/sweeps/{id}/sensitivity")).await;
    assert_eq!(st, 200);
    let names: Vec<&str> = all["metrics"]
        .as_array()
        .unwrap()
        .iter()
        .map(|m| m["metric"].as_str().unwrap())
        .collect();
    assert!(
        names.contains(&metric) && names.contains(&"metrics.main_cracks"),
        "{names:?}"
    );

    // The Parquet form: three rows (mu, mu_star, sigma) per factor and metric, agreeing with
    // the JSON.
    let (st, bytes) = app
        .get_bytes(&format!(
            "/api/sweeps/{id}/sensitivity.parquet?metric={metric}"
        ))
        .await;
    assert_eq!(st, 200);
    let batch = ParquetRecordBatchReaderBuilder::try_new(bytes::Bytes::from(bytes))
        .unwrap()
        .build()
        .unwrap()
        .next()
        .unwrap()
        .unwrap();
    assert_eq!(batch.num_rows(), 6);
    let col = |n: &str| batch.column_by_name(n).unwrap().clone();
    let index = col("index");
    let index = index.as_any().downcast_ref::<StringArray>().unwrap();
    let value = col("value");
    let value = value.as_any().downcast_ref::<Float64Array>().unwrap();
    let first_mu_star = (0..6).find(|&r| index.value(r) == "mu_star").unwrap();
    let json_mu_star = m[0]["factors"][0]["mu_star"]["value"].as_f64().unwrap();
    assert_eq!(value.value(first_mu_star), json_mu_star);
    assert!(!col("noise_floor").is_null(first_mu_star));

    // Errors name what is wrong.
    let (st, e) = app
        .get_json(&format!("/api/sweeps/{id}/sensitivity?metric=metrics.nope"))
        .await;
    assert_eq!((st, e["field"].as_str()), (422, Some("metric")), "{e}");
    let grid = app
        .submit(json!({"name": "grid", "base": tiny_base(), "vary": {"base.bond_factor": [1.0]}}))
        .await;
    let (st, e) = app
        .get_json(&format!("/api/sweeps/{grid}/sensitivity"))
        .await;
    assert_eq!((st, e["field"].as_str()), (409, Some("mode")), "{e}");
    let (st, e) = app.get_json("/api/sweeps/9999/sensitivity").await;
    assert_eq!((st, e["field"].as_str()), (404, Some("id")), "{e}");
    app.stop().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_sensitivity_specs_get_a_422_naming_the_field_and_store_nothing() {
    let dir = scratch("sensitivity-bad");
    let mut cfg = config(&dir, 1);
    cfg.max_cases = 50;
    let app = spawn_app(cfg).await;
    let with = |patch: Value| {
        let mut s = morris_spec();
        for (k, v) in patch.as_object().unwrap() {
            s[k] = v.clone();
        }
        s
    };
    let bad = [
        (
            with(json!({"vary": {"base.bond_factor": {"from": 2.0, "to": 0.5}}})),
            422,
            "vary.base.bond_factor.to",
        ),
        (
            with(json!({"vary": {"base.bond_factor": {"from": 0.0, "to": 2.0, "log": true}}})),
            422,
            "vary.base.bond_factor.from",
        ),
        (
            with(json!({"mode": "sobol", "trajectories": null, "n": 6})),
            422,
            "n",
        ),
        (
            with(json!({"vary": {"base.layout": {"from": 0, "to": 1}}})),
            422,
            "vary.base.layout",
        ),
        (with(json!({"levels": 5})), 422, "levels"),
        // 3 x 10 trajectories x 2 replicates = 60 cases, past this server's --max-cases 50.
        (with(json!({"trajectories": 10})), 413, "vary"),
    ];
    for (spec, status, field) in bad {
        let (st, e) = app
            .post_json("/api/sweeps", spec.to_string().as_bytes())
            .await;
        assert_eq!(
            (st, e["field"].as_str()),
            (status, Some(field)),
            "{spec}: {e}"
        );
    }
    let (st, sweeps) = app.get_json("/api/sweeps").await;
    assert_eq!((st, sweeps), (200, json!([])), "nothing stored");
    app.stop().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "needs a Python (MUDCRACK_PYTHON, else python3); then cargo test -- --include-ignored"]
async fn the_table_script_ranks_a_finished_morris_sweep() {
    let dir = scratch("sensitivity-script");
    let app = spawn_app(config(&dir, 2)).await;
    let id = app.submit(morris_spec()).await;
    app.wait_finished(id, Duration::from_secs(300)).await;
    let metric = "metrics.microcracks_total";
    // The example script turns the answer into ranked Markdown tables.
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let out = std::process::Command::new(
        std::env::var("MUDCRACK_PYTHON").unwrap_or_else(|_| "python3".into()),
    )
    .arg(root.join("examples/sensitivity_table.py"))
    .arg(app.url())
    .arg(id.to_string())
    .arg(metric)
    .output()
    .expect("python3 runs");
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{text}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(text.contains("18 of 18 cases done"), "{text}");
    assert_eq!(
        text.lines()
            .filter(|l| l.starts_with("| 1 |") || l.starts_with("| 2 |"))
            .count(),
        2,
        "{text}"
    );

    app.stop().await.unwrap();
}
