//! The service end to end: real HTTP on a loopback port, a real SQLite file in a fresh
//! directory, real engine runs on tiny scenes (6 mm x 3 mm, dried to 25 %: about 50
//! particles, well under a second a case).

use std::collections::BTreeSet;
use std::path::Path;
use std::time::{Duration, Instant};

use arrow_array::{Array, Float64Array, Int64Array, StringArray};
use mudcrack_service::exec::pool::Split;
use mudcrack_service::queue::CaseStatus;
use mudcrack_service::serve;
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use serde_json::{Value, json};

mod common;
use common::*;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_three_case_sweep_runs_to_done_and_json_agrees_with_parquet() {
    let dir = scratch("three");
    let app = spawn_app(config(&dir, 2)).await;
    let id = app
        .submit(json!({"name": "basal radius", "base": tiny_base(),
               "vary": {"base.particle_radius_mm": [0.1, 0.3, 0.5]}}))
        .await;
    let status = app.wait_finished(id, Duration::from_secs(120)).await;
    assert_eq!(status["counts"]["done"], json!(3), "{status}");
    assert_eq!(status["progress"], json!(1.0));

    let (st, rows) = app.get_json(&format!("/api/sweeps/{id}/cases")).await;
    assert_eq!(st, 200);
    let rows = rows.as_array().unwrap().clone();
    assert_eq!(rows.len(), 3);
    for r in &rows {
        assert_eq!(r["status"], "done");
        let case_dir = dir.join(r["result_dir"].as_str().unwrap());
        assert!(case_dir.join("summary.json").is_file());
        assert!(r["metrics"]["microcracks_total"].is_u64());
        assert!(r["cost"]["steps"].as_u64().unwrap() > 0);
    }
    // Every metric a case has is listed, with its line, at /api/metrics; the list holds
    // nothing else but the tensile test's two.
    let (st, listed) = app.get_json("/api/metrics").await;
    assert_eq!(st, 200, "{listed}");
    let listed: std::collections::BTreeSet<String> = listed
        .as_array()
        .unwrap()
        .iter()
        .inspect(|m| {
            assert!(
                m["description"].as_str().is_some_and(|d| d.len() > 10),
                "{m}"
            )
        })
        .map(|m| m["name"].as_str().unwrap().to_string())
        .collect();
    let mut has: std::collections::BTreeSet<String> = rows[0]["metrics"]
        .as_object()
        .unwrap()
        .keys()
        .cloned()
        .collect();
    has.extend(["sigma_t_kpa".to_string(), "e_mpa".to_string()]);
    assert_eq!(listed, has);
    let (st, done_only) = app
        .get_json(&format!("/api/sweeps/{id}/cases?status=done"))
        .await;
    assert_eq!((st, done_only.as_array().unwrap().len()), (200, 3));

    let (st, bytes) = app
        .get_bytes(&format!("/api/sweeps/{id}/results.parquet"))
        .await;
    assert_eq!(st, 200);
    let reader = ParquetRecordBatchReaderBuilder::try_new(bytes::Bytes::from(bytes))
        .unwrap()
        .build()
        .unwrap();
    let batches: Vec<_> = reader.map(|b| b.unwrap()).collect();
    assert_eq!(batches.len(), 1);
    let b = &batches[0];
    assert_eq!(b.num_rows(), 3);
    let col = |name: &str| {
        b.column_by_name(name)
            .unwrap_or_else(|| panic!("no column {name}"))
            .clone()
    };
    let radius = col("base.particle_radius_mm");
    let radius = radius.as_any().downcast_ref::<Float64Array>().unwrap();
    let ids = col("case_id");
    let ids = ids.as_any().downcast_ref::<Int64Array>().unwrap();
    let hashes = col("scene_hash");
    let hashes = hashes.as_any().downcast_ref::<StringArray>().unwrap();
    let status = col("status");
    let status = status.as_any().downcast_ref::<StringArray>().unwrap();
    let total = col("metrics.microcracks_total");
    let total = total.as_any().downcast_ref::<Int64Array>().unwrap();
    // The crack metrics are columns of their own, typed, not a JSON string.
    let main = col("metrics.main_cracks");
    let main = main.as_any().downcast_ref::<Int64Array>().unwrap();
    let density = col("metrics.final_density_kg_m3");
    let density = density.as_any().downcast_ref::<Float64Array>().unwrap();
    for (i, r) in rows.iter().enumerate() {
        assert_eq!(main.value(i), r["metrics"]["main_cracks"].as_i64().unwrap());
        assert_eq!(
            density.value(i),
            r["metrics"]["final_density_kg_m3"].as_f64().unwrap()
        );
    }
    assert!(b.column_by_name("metrics.cracks").is_none());
    let steps = col("cost.steps");
    let steps = steps.as_any().downcast_ref::<Int64Array>().unwrap();
    // Base parameters are columns too, by their dotted names.
    let length = col("sample.length_mm");
    let length = length.as_any().downcast_ref::<Float64Array>().unwrap();
    for (i, r) in rows.iter().enumerate() {
        assert_eq!(ids.value(i), r["id"].as_i64().unwrap());
        assert_eq!(
            radius.value(i),
            r["params"]["base.particle_radius_mm"].as_f64().unwrap()
        );
        assert_eq!(hashes.value(i), r["scene_hash"].as_str().unwrap());
        assert_eq!(status.value(i), "done");
        assert_eq!(
            total.value(i),
            r["metrics"]["microcracks_total"].as_i64().unwrap()
        );
        assert_eq!(steps.value(i), r["cost"]["steps"].as_i64().unwrap());
        assert_eq!(length.value(i), 6.0);
        assert!(!total.is_null(i));
    }
    // The case's own tables are served as JSON.
    let case = rows[0]["id"].as_i64().unwrap();
    let (st, series) = app.get_json(&format!("/api/cases/{case}/timeseries")).await;
    assert_eq!(st, 200);
    assert!(!series.as_array().unwrap().is_empty());
    let (st, mc) = app
        .get_json(&format!("/api/cases/{case}/microcracks"))
        .await;
    assert_eq!(st, 200);
    assert_eq!(
        mc.as_array().unwrap().len() as u64,
        rows[0]["metrics"]["microcracks_total"].as_u64().unwrap()
    );
    let (st, one) = app.get_json(&format!("/api/cases/{case}")).await;
    assert_eq!(st, 200);
    assert_eq!(one["scene"]["sample"]["length_mm"], json!(6.0));
    case_result_routes_answer(&app, case, &rows[0]).await;
    // A finished case cannot be cancelled.
    let (st, v) = app
        .post_json(&format!("/api/cases/{case}/cancel"), b"")
        .await;
    assert_eq!((st, v["field"].as_str()), (409, Some("id")));
    app.stop().await.unwrap();
}

const PNG_SIGNATURE: &[u8] = b"\x89PNG\r\n\x1a\n";

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "needs a Python with pyarrow (MUDCRACK_PYTHON, else python3); then cargo test -- --include-ignored"]
async fn results_parquet_opens_in_pyarrow() {
    // As a user's notebook would open it.
    let dir = scratch("pyarrow");
    let app = spawn_app(config(&dir, 2)).await;
    let id = app
        .submit(json!({"name": "pyarrow", "base": tiny_base(),
               "vary": {"base.particle_radius_mm": [0.1, 0.3]}}))
        .await;
    app.wait_finished(id, Duration::from_secs(120)).await;
    let (_, rows) = app.get_json(&format!("/api/sweeps/{id}/cases")).await;
    let (_, raw) = app
        .get_bytes(&format!("/api/sweeps/{id}/results.parquet"))
        .await;
    std::fs::write(dir.join("results.parquet"), raw).unwrap();
    std::fs::write(dir.join("cases.json"), rows.to_string()).unwrap();
    let python = std::env::var("MUDCRACK_PYTHON").unwrap_or_else(|_| "python3".into());
    let out = std::process::Command::new(&python)
        .arg(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../tests/check_parquet.py"
        ))
        .arg(dir.join("results.parquet"))
        .arg(dir.join("cases.json"))
        .output()
        .unwrap_or_else(|e| panic!("{python} does not start: {e}"));
    assert!(
        out.status.success(),
        "pyarrow check failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    app.stop().await.unwrap();
}

/// The crack, snapshot and picture routes of a done desiccation case, good and bad.
async fn case_result_routes_answer(app: &Api, case: i64, row: &Value) {
    let metrics = &row["metrics"];
    let main = metrics["main_cracks"]
        .as_u64()
        .expect("main_cracks is a metric");
    assert!(metrics["bottom_initiated_cracks"].as_u64().unwrap() <= main);
    assert!(metrics["final_density_kg_m3"].as_f64().unwrap() > 1000.0);
    assert!(
        metrics.get("cracks").is_none(),
        "the crack list is a table, not a metric"
    );
    let (st, cracks) = app.get_json(&format!("/api/cases/{case}/cracks")).await;
    assert_eq!(st, 200, "{cracks}");
    assert_eq!(cracks.as_array().unwrap().len() as u64, main);

    let ws = [26.2, 25.0];
    for (w, expect) in [("26.3", ws[0]), ("24", ws[1])] {
        let (st, snap) = app
            .get_json(&format!("/api/cases/{case}/snapshot?w={w}"))
            .await;
        assert_eq!(st, 200, "{snap}");
        assert!(
            (snap["w_pct"].as_f64().unwrap() - expect).abs() < 1e-9,
            "{w}: {snap}"
        );
        assert!(!snap["particles"].as_array().unwrap().is_empty());
        assert!(!snap["links"].as_array().unwrap().is_empty());
        assert!(snap["particles"][0]["radius_m"].as_f64().unwrap() > 0.0);
    }
    // No w: the final snapshot.
    let (st, snap) = app.get_json(&format!("/api/cases/{case}/snapshot")).await;
    assert_eq!((st, snap["w_pct"].as_f64()), (200, Some(25.0)));

    for query in [
        "?w=25&kind=forces",
        "?w=26.2&kind=cracks",
        "",
        "?kind=forces",
    ] {
        let (st, png) = app
            .get_bytes(&format!("/api/cases/{case}/image.png{query}"))
            .await;
        assert_eq!(st, 200, "{query}: {}", String::from_utf8_lossy(&png));
        assert!(png.len() > 100 && png.starts_with(PNG_SIGNATURE), "{query}");
    }
    for (query, status, field) in [
        ("image.png?kind=heat", 422, "kind"),
        ("image.png?w=abc&kind=forces", 400, "w"),
        ("image.png?w=NaN", 400, "w"),
        ("snapshot?w=", 400, "w"),
        ("snapshot?kind=forces", 400, "kind"),
        ("snapshot?colour=red", 400, "colour"),
    ] {
        let (st, v) = app.get_json(&format!("/api/cases/{case}/{query}")).await;
        assert_eq!(
            (st, v["field"].as_str()),
            (status, Some(field)),
            "{query}: {v}"
        );
        assert!(v["reason"].is_string(), "{v}");
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_inputs_get_4xx_naming_the_field_and_store_nothing() {
    let dir = scratch("bad");
    let mut cfg = config(&dir, 1);
    cfg.max_cases = 10_000;
    let app = spawn_app(cfg).await;
    let thousand: Vec<u32> = (1..=1000).collect();
    let corpus: Vec<(Vec<u8>, u16, &str)> = vec![
        (b"{".to_vec(), 400, "body"),
        (b"not json".to_vec(), 400, "body"),
        (b"[1, 2]".to_vec(), 400, "body"),
        (br#"{"name": 5}"#.to_vec(), 422, "name"),
        (br#"{"base": {}}"#.to_vec(), 422, "name"),
        (
            br#"{"name": "x", "replicates": "two"}"#.to_vec(),
            422,
            "replicates",
        ),
        (br#"{"name": "x", "colour": "red"}"#.to_vec(), 422, "colour"),
        (br#"{"name": "x", "mode": "spiral"}"#.to_vec(), 422, "mode"),
        (
            br#"{"name": "x", "base": {"drying.w_final_pct": 30}}"#.to_vec(),
            422,
            "base.drying.w_final_pct",
        ),
        (
            br#"{"name": "x", "base": {"sample.lenght_mm": 3}}"#.to_vec(),
            422,
            "base.sample.lenght_mm",
        ),
        (
            br#"{"name": "x", "base": {"sample.length_mm": "long"}}"#.to_vec(),
            422,
            "base.sample.length_mm",
        ),
        (
            br#"{"name": "x", "vary": {"drying.w_final_pct": [20, 27]}}"#.to_vec(),
            422,
            "vary.drying.w_final_pct",
        ),
        (
            json!({"name": "huge", "vary": {
                "base.bond_factor": thousand, "base.particle_radius_mm": thousand}})
            .to_string()
            .into_bytes(),
            413,
            "vary",
        ),
        (vec![b' '; 2 << 20], 413, "body"),
    ];
    for (body, status, field) in &corpus {
        let (st, v) = app.post_json("/api/sweeps", body).await;
        let shown = String::from_utf8_lossy(&body[..body.len().min(80)]).to_string();
        assert_eq!(st, *status, "{shown}: {v}");
        assert_eq!(v["field"].as_str(), Some(*field), "{shown}: {v}");
        assert!(v["error"].is_string() && v["reason"].is_string(), "{v}");
    }
    // A misspelt name is answered with the parameter it is nearest to.
    let (_, v) = app
        .post_json(
            "/api/sweeps",
            br#"{"name": "x", "vary": {"base.bond_factr": [1, 2]}}"#,
        )
        .await;
    assert_eq!(v["field"], "vary.base.bond_factr", "{v}");
    assert!(
        v["reason"]
            .as_str()
            .unwrap()
            .contains("did you mean `base.bond_factor`?"),
        "{v}"
    );
    for path in [
        "/api/sweeps/99",
        "/api/sweeps/99/cases",
        "/api/sweeps/99/results.parquet",
        "/api/sweeps/abc",
        "/api/sweeps/-1",
        "/api/cases/99",
        "/api/cases/99/microcracks",
        "/api/cases/99/cracks",
        "/api/cases/99/snapshot?w=20",
        "/api/cases/99/image.png?w=20&kind=forces",
        "/api/cases/0/image.png",
        "/api/cases/..%2F..%2Fetc%2Fpasswd/timeseries",
        "/api/nothing",
    ] {
        let (st, v) = app.get_json(path).await;
        assert_eq!(st, 404, "{path}: {v}");
        assert!(v["field"].is_string(), "{path}: {v}");
    }
    for path in [
        "/api/sweeps/99/cancel",
        "/api/sweeps/99/retry-failed",
        "/api/cases/99/cancel",
    ] {
        let (st, v) = app.post_json(path, b"").await;
        assert_eq!((st, v["field"].as_str()), (404, Some("id")), "{path}: {v}");
    }
    let (st, v) = app.get_json("/api/sweeps/1/cases?colour=red").await;
    assert_eq!(st, 400, "{v}");
    // Nothing of it was stored.
    let (_, health) = app.get_json("/api/health").await;
    assert_eq!(
        (health["sweeps"].as_i64(), health["cases"].as_i64()),
        (Some(0), Some(0))
    );
    app.stop().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn identical_cases_are_computed_once() {
    let dir = scratch("twins");
    let app = spawn_app(config(&dir, 2)).await;
    // Two identical points in one sweep cannot be what the spec means: refused.
    let twins = json!({"name": "twins", "base": tiny_base(),
                       "vary": {"base.bond_factor": [1.0, 1, 2.0]}});
    let (st, v) = app
        .post_json("/api/sweeps", twins.to_string().as_bytes())
        .await;
    assert_eq!(
        (st, v["field"].as_str()),
        (422, Some("vary.base.bond_factor")),
        "{v}"
    );
    // The same sweep three times, submitted together: each scene runs once.
    let spec = json!({"name": "twins", "base": tiny_base(),
                      "vary": {"base.bond_factor": [1.0, 2.0]}});
    let a = app.submit(spec.clone()).await;
    let b = app.submit(spec.clone()).await;
    let c = app.submit(spec).await;
    for id in [a, b, c] {
        app.wait_finished(id, Duration::from_secs(120)).await;
    }
    let mut rows = Vec::new();
    for id in [a, b, c] {
        let (_, v) = app.get_json(&format!("/api/sweeps/{id}/cases")).await;
        rows.extend(v.as_array().unwrap().clone());
    }
    assert_eq!(rows.len(), 6);
    assert!(rows.iter().all(|r| r["status"] == "done"));
    let hashes: BTreeSet<&str> = rows
        .iter()
        .map(|r| r["scene_hash"].as_str().unwrap())
        .collect();
    let computed: Vec<&Value> = rows.iter().filter(|r| r["reused_from"].is_null()).collect();
    // Two distinct scenes: two engine runs, two result directories; four reuses.
    assert_eq!(hashes.len(), 2);
    assert_eq!(computed.len(), 2, "{rows:?}");
    let dirs = std::fs::read_dir(dir.join("cases"))
        .unwrap()
        .filter(|e| {
            !e.as_ref()
                .unwrap()
                .file_name()
                .to_string_lossy()
                .starts_with('.')
        })
        .count();
    assert_eq!(dirs, 2);
    for r in &rows {
        let twin = rows
            .iter()
            .find(|c| c["scene_hash"] == r["scene_hash"] && c["reused_from"].is_null())
            .unwrap();
        assert_eq!(r["metrics"], twin["metrics"]);
        assert_eq!(r["result_dir"], twin["result_dir"]);
    }
    app.stop().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_case_gives_the_same_results_on_its_workers_share_of_the_threads() {
    // One worker with all three engine threads, then two workers with one each: the case
    // runs on three threads, then on one (its cost says so), with the same metrics.
    let mut metrics = Vec::new();
    for (name, workers, engine_threads, threads) in [("three", 1, 3, 3), ("split", 2, 2, 1)] {
        let dir = scratch(name);
        let mut cfg = config(&dir, workers);
        cfg.engine_threads = engine_threads;
        let app = spawn_app(cfg).await;
        let id = app
            .submit(json!({"name": "one", "base": tiny_base()}))
            .await;
        app.wait_finished(id, Duration::from_secs(120)).await;
        let (_, rows) = app.get_json(&format!("/api/sweeps/{id}/cases")).await;
        let row = &rows[0];
        assert_eq!(row["status"], "done", "{row}");
        assert_eq!(row["cost"]["threads"], json!(threads), "{row}");
        let mut m = row["metrics"].clone();
        m.as_object_mut().unwrap().remove("wall_seconds");
        metrics.push(m);
        app.stop().await.unwrap();
    }
    assert_eq!(metrics[0], metrics[1]);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn by_default_small_cases_run_side_by_side_and_large_ones_on_both_cores() {
    // The default split on two engine threads: two small cases (far under the 7,000
    // particles) run at once, one thread each. With the threshold at zero every case counts
    // as large: each runs on both threads, one after the other, with the same metrics.
    let mut seen = Vec::new();
    for (name, wide_from, threads) in [("by-size", None, 1), ("all-large", Some(0.0), 2)] {
        let dir = scratch(name);
        let mut cfg = serve::ServeConfig::new(dir.clone());
        cfg.bind = "127.0.0.1:0".parse().unwrap();
        cfg.poll = Duration::from_millis(50);
        cfg.engine_threads = 2;
        if let Some(wide_from) = wide_from {
            cfg.split = Split::BySize { wide_from };
        }
        let app = spawn_app(cfg).await;
        let base = json!({"sample.length_mm": 12, "sample.height_mm": 4, "drying.w_final_pct": 24});
        let id = app
            .submit(json!({"name": name, "base": base, "vary": {"seed": [1, 2]}}))
            .await;
        app.wait_finished(id, Duration::from_secs(300)).await;
        let (_, rows) = app.get_json(&format!("/api/sweeps/{id}/cases")).await;
        let rows = rows.as_array().unwrap().clone();
        let mut spans = Vec::new();
        for row in &rows {
            assert_eq!(row["status"], "done", "{row}");
            assert_eq!(row["cost"]["threads"], json!(threads), "{row}");
            spans.push((
                row["started_at"].as_f64().unwrap(),
                row["finished_at"].as_f64().unwrap(),
            ));
        }
        spans.sort_by(|a, b| a.0.total_cmp(&b.0));
        if threads == 1 {
            // The second was claimed before the first had finished: they ran at once.
            assert!(spans[1].0 < spans[0].1, "{spans:?}");
        } else {
            // The second was not even claimed until the first had given back its cores.
            assert!(spans[1].0 >= spans[0].1, "{spans:?}");
        }
        let mut metrics: Vec<Value> = rows.iter().map(|r| r["metrics"].clone()).collect();
        metrics
            .iter_mut()
            .for_each(|m| drop(m.as_object_mut().unwrap().remove("wall_seconds")));
        seen.push(metrics);
        app.stop().await.unwrap();
    }
    assert_eq!(seen[0], seen[1]);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn two_workers_given_one_engine_thread_finish_both_cases_on_the_first_attempt() {
    // Two workers, one engine thread asked for, leases of half a second: each worker gets a
    // thread of its own, and both cases finish on their first attempt. With one engine pool
    // shared by the workers and a heartbeat that ended with the run, the case that ran first
    // waited to write its files until the other's run (about two seconds, four leases) gave
    // the thread back, its lease ran out, and the finished case was discarded and run again
    // until its attempts were spent. (The heartbeat through the write is not what this test
    // tells apart any more: no write here waits longer than a lease.)
    let dir = scratch("write-waits");
    let mut cfg = config(&dir, 2);
    cfg.engine_threads = 1;
    cfg.lease_secs = 0.5;
    let app = spawn_app(cfg).await;
    let base = json!({"sample.length_mm": 12, "sample.height_mm": 4, "drying.w_final_pct": 24});
    let id = app
        .submit(json!({"name": "two", "base": base, "vary": {"seed": [1, 2]}}))
        .await;
    app.wait_finished(id, Duration::from_secs(300)).await;
    let (_, rows) = app.get_json(&format!("/api/sweeps/{id}/cases")).await;
    for row in rows.as_array().unwrap() {
        assert_eq!(row["status"], "done", "{row}");
        assert_eq!(row["attempts"], 1, "{row}");
    }
    app.stop().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_seed_sweep_runs_the_seeds_asked_for_and_says_what_it_costs() {
    let dir = scratch("seeds");
    let app = spawn_app(config(&dir, 2)).await;
    let spec = json!({"name": "seeds", "base": tiny_base(), "vary": {"seed": [11, 12, 13]}});
    let (st, created) = app
        .post_json("/api/sweeps", spec.to_string().as_bytes())
        .await;
    assert_eq!(st, 201, "{created}");
    let est = &created["estimate"];
    // Three cases of about 50 particles: some particle-steps, well under a minute.
    assert!(est["particle_steps"].as_f64().unwrap() > 1e5, "{est}");
    let seconds = est["seconds"].as_f64().unwrap();
    assert!(seconds < 60.0, "{est}");
    assert!(est["wall_seconds"].as_f64().unwrap() <= seconds, "{est}");
    assert!(
        est["note"].as_str().unwrap().contains("approximate"),
        "{est}"
    );
    assert_eq!(created["warnings"], json!([]));
    let id = created["id"].as_i64().unwrap();
    app.wait_finished(id, Duration::from_secs(120)).await;
    let (_, rows) = app.get_json(&format!("/api/sweeps/{id}/cases")).await;
    let rows = rows.as_array().unwrap();
    let seeds: Vec<i64> = rows.iter().map(|r| r["seed"].as_i64().unwrap()).collect();
    assert_eq!(seeds, [11, 12, 13]);
    for r in rows {
        assert_eq!(r["status"], "done", "{r}");
        let (_, case) = app.get_json(&format!("/api/cases/{}", r["id"])).await;
        assert_eq!(case["scene"]["seed"], r["params"]["seed"], "{case}");
    }
    let hashes: BTreeSet<&str> = rows
        .iter()
        .map(|r| r["scene_hash"].as_str().unwrap())
        .collect();
    assert_eq!(hashes.len(), 3);

    // Replicates add to each seed: 11+1 is 12, a case of seed 12 twice.
    let twins = json!({"name": "x", "base": tiny_base(), "vary": {"seed": [11, 12]},
                       "replicates": 2});
    let (st, v) = app
        .post_json("/api/sweeps", twins.to_string().as_bytes())
        .await;
    assert_eq!((st, v["field"].as_str()), (422, Some("vary.seed")), "{v}");

    // Without a base every case is the full-size baseline: the answer says so. (Cancelled
    // at once: it is not meant to run here.)
    let (st, full) = app.post_json("/api/sweeps", br#"{"name": "full"}"#).await;
    assert_eq!(st, 201, "{full}");
    let (st, _) = app
        .post_json(&format!("/api/sweeps/{}/cancel", full["id"]), b"")
        .await;
    assert_eq!(st, 200);
    let warning = full["warnings"][0].as_str().unwrap_or_default();
    assert!(warning.contains("no `base`"), "{full}");
    assert!(warning.contains("full-size"), "{full}");
    // One baseline case: its 8,034 particles times 587,234 steps, within a few per cent.
    let ps = full["estimate"]["particle_steps"].as_f64().unwrap();
    assert!((ps / (8_034.0 * 587_234.0) - 1.0).abs() < 0.03, "{full}");
    app.stop().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn cancel_stops_a_sweep_and_retry_failed_touches_only_failed_cases() {
    let dir = scratch("cancel");
    let mut cfg = config(&dir, 1);
    // No worker may pick the cases up before the cancel: a slow poll and a long first wait.
    cfg.poll = Duration::from_secs(30);
    let app = spawn_app(cfg).await;
    // Let the single worker find the queue empty and go to sleep.
    tokio::time::sleep(Duration::from_millis(300)).await;
    let id = app
        .submit(json!({"name": "c", "base": tiny_base(), "vary": {"base.bond_factor": [1, 2, 3]}}))
        .await;
    let (st, v) = app
        .post_json(&format!("/api/sweeps/{id}/cancel"), b"")
        .await;
    assert_eq!((st, v["cancelled"].as_u64()), (200, Some(3)), "{v}");
    let (_, s) = app.get_json(&format!("/api/sweeps/{id}")).await;
    assert_eq!(s["counts"]["cancelled"], json!(3), "{s}");
    let (st, v) = app
        .post_json(&format!("/api/sweeps/{id}/retry-failed"), b"")
        .await;
    assert_eq!((st, v["requeued"].as_u64()), (200, Some(0)), "{v}");
    app.stop().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn off_loopback_the_service_needs_a_token() {
    let dir = scratch("token");
    let mut cfg = config(&dir, 1);
    cfg.bind = "0.0.0.0:0".parse().unwrap();
    assert!(matches!(
        serve::start(cfg.clone()).await,
        Err(serve::ServeError::NoToken(_))
    ));
    cfg.token = Some("s3cret".into());
    // Bound to all interfaces; the client reaches it on loopback.
    let app = spawn_app(cfg).await;
    let spec = json!({"name": "t", "base": tiny_base()}).to_string();
    let (st, _) = app.post_json("/api/sweeps", spec.as_bytes()).await;
    assert_eq!(st, 401);
    let r = app
        .request(
            "POST",
            "/api/sweeps",
            Some(spec.as_bytes()),
            &[("Authorization", "Bearer wrong")],
        )
        .await;
    assert_eq!(r.status, 401);
    let r = app
        .request(
            "POST",
            "/api/sweeps",
            Some(spec.as_bytes()),
            &[("Authorization", "Bearer s3cret")],
        )
        .await;
    assert_eq!(r.status, 201);
    // Reading needs no token.
    let (st, _) = app.get_json("/api/sweeps").await;
    assert_eq!(st, 200);
    app.stop().await.unwrap();
}

/// Starts the real binary on port 0 and returns it with a client of the address it printed.
fn spawn_binary(dir: &Path) -> (std::process::Child, Api) {
    let mut cmd = common::mudcrack_command();
    cmd.args([
        "serve",
        "--bind",
        "127.0.0.1:0",
        "--workers",
        "1",
        // Short enough that a killed worker's case is reaped soon after the restart,
        // long enough that a heartbeat delayed on a loaded 2-core CI machine (engine
        // threads busy) does not lose the lease and burn the case's attempts.
        "--lease-secs",
        "3",
    ])
    .arg("--data")
    .arg(dir)
    .env("RUST_LOG", "warn")
    .stderr(std::process::Stdio::null());
    start_binary(cmd)
}

/// Starts the real binary on `scratch(name)`, submits an eight-case tiny sweep and waits
/// (up to 60 s) until `ready` holds for the sweep's status.
async fn binary_with_sweep(
    name: &str,
    ready: impl Fn(&Value) -> bool,
) -> (std::path::PathBuf, std::process::Child, Api, i64) {
    let dir = scratch(name);
    let (child, app) = spawn_binary(&dir);
    let values: Vec<f64> = (0..8).map(|k| 0.5 + 0.25 * k as f64).collect();
    let id = app
        .submit(json!({"name": name, "base": tiny_base(), "vary": {"base.bond_factor": values}}))
        .await;
    let t0 = Instant::now();
    loop {
        let (_, v) = app.get_json(&format!("/api/sweeps/{id}")).await;
        if ready(&v) {
            break;
        }
        assert!(t0.elapsed() < Duration::from_secs(60), "{v}");
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    (dir, child, app, id)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn kill_9_mid_sweep_then_restart_ends_with_every_case_done_once() {
    // Kill it once some, but not all, cases are done.
    let (dir, mut child, app, id) =
        binary_with_sweep("kill9", |v| v["counts"]["done"].as_i64().unwrap() >= 2).await;
    let (_, v) = app.get_json(&format!("/api/sweeps/{id}")).await;
    assert!(
        v["finished"] == json!(false),
        "the sweep finished too soon: {v}"
    );
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();

    let (mut child, app) = spawn_binary(&dir);
    let status = app.wait_finished(id, Duration::from_secs(120)).await;
    assert_eq!(status["counts"]["done"], json!(8), "{status}");
    let (_, rows) = app.get_json(&format!("/api/sweeps/{id}/cases")).await;
    let rows = rows.as_array().unwrap();
    assert_eq!(rows.len(), 8);
    let idx: BTreeSet<i64> = rows.iter().map(|r| r["index"].as_i64().unwrap()).collect();
    assert_eq!(idx.len(), 8, "no case duplicated");
    for r in rows {
        assert_eq!(r["status"], "done", "{r}");
        assert!(r["reused_from"].is_null());
        let d = dir.join(r["result_dir"].as_str().unwrap());
        assert!(d.join("summary.json").is_file(), "{}", d.display());
    }
    let (_, health) = app.get_json("/api/health").await;
    assert_eq!(health["cases"], json!(8));
    child.kill().unwrap();
    child.wait().unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sigterm_hands_running_cases_back_to_the_queue() {
    let (dir, mut child, _, id) =
        binary_with_sweep("sigterm", |v| v["counts"]["running"].as_i64().unwrap() >= 1).await;
    let term = std::process::Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(term.success());
    let exit = child.wait().unwrap();
    assert!(exit.success(), "{exit:?}");
    // Nothing is left running and no attempt was spent on the interrupted case.
    let db = mudcrack_service::queue::open(&dir).await.unwrap();
    let rows = mudcrack_service::queue::sweep_cases(&db, id, None)
        .await
        .unwrap();
    assert_eq!(rows.len(), 8);
    for r in &rows {
        assert!(
            r.status == CaseStatus::Done || r.status == CaseStatus::Queued,
            "{r:?}"
        );
        if r.status == CaseStatus::Queued {
            assert_eq!(r.attempts, 0, "{r:?}");
        }
    }
    assert!(rows.iter().any(|r| r.status == CaseStatus::Queued));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn concurrent_submitters_and_readers_while_workers_run() {
    let dir = scratch("concurrent");
    let app = spawn_app(config(&dir, 2)).await;
    let mut tasks = Vec::new();
    for k in 0..8 {
        let app = app.api.clone();
        tasks.push(tokio::spawn(async move {
            let spec = json!({"name": format!("c{k}"), "base": tiny_base(),
                              "vary": {"base.bond_factor": [1.0 + k as f64, 0.5]}});
            let id = app.submit(spec).await;
            for _ in 0..10 {
                let (st, v) = app.get_json(&format!("/api/sweeps/{id}")).await;
                assert_eq!(st, 200, "{v}");
                let (st, v) = app.get_json("/api/sweeps").await;
                assert_eq!(st, 200, "{v}");
            }
            id
        }));
    }
    let mut ids = Vec::new();
    for t in tasks {
        ids.push(t.await.unwrap());
    }
    for id in ids {
        let s = app.wait_finished(id, Duration::from_secs(120)).await;
        assert_eq!(s["counts"]["done"], json!(2), "{s}");
    }
    app.stop().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn cancelling_a_running_case_stops_the_engine_and_writes_nothing() {
    let dir = scratch("cancel-running");
    let app = spawn_app(config(&dir, 1)).await;
    // A 20 mm x 6 mm bar dried to the end takes about 15 s: long enough to catch running.
    let long = app
        .submit(json!({"name": "long", "base": {"sample.length_mm": 20, "sample.height_mm": 6}}))
        .await;
    let (_, cases) = app.get_json(&format!("/api/sweeps/{long}/cases")).await;
    let case = cases[0]["id"].as_i64().unwrap();
    let t0 = Instant::now();
    loop {
        let (_, c) = app.get_json(&format!("/api/cases/{case}")).await;
        if c["status"] == "running" {
            break;
        }
        assert!(t0.elapsed() < Duration::from_secs(30), "{c}");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    let (st, v) = app
        .post_json(&format!("/api/cases/{case}/cancel"), b"")
        .await;
    assert_eq!(st, 200, "{v}");
    // The single worker is free again at once: a tiny sweep behind it finishes quickly.
    let tiny = app
        .submit(json!({"name": "tiny", "base": tiny_base()}))
        .await;
    let t1 = Instant::now();
    app.wait_finished(tiny, Duration::from_secs(30)).await;
    assert!(t1.elapsed() < Duration::from_secs(8), "{:?}", t1.elapsed());
    let (_, c) = app.get_json(&format!("/api/cases/{case}")).await;
    assert_eq!(c["status"], "cancelled", "{c}");
    assert!(c["metrics"].is_null());
    assert!(!dir.join("cases").join(case.to_string()).exists());
    // A case that is not done has no results to serve.
    for route in ["cracks", "snapshot", "image.png", "microcracks"] {
        let (st, v) = app.get_json(&format!("/api/cases/{case}/{route}")).await;
        assert_eq!((st, v["field"].as_str()), (404, Some("id")), "{route}: {v}");
    }
    app.stop().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_large_case_waits_for_the_second_core_and_a_cancel_ends_the_wait() {
    // The size split on two cores, large from 500 particles: a 20 x 6 mm bar (about 350
    // particles, some 15 s) runs on one core; a 30 x 10 mm bar (about 900) claimed beside
    // it waits for the other, shown as running at progress 0, and is cancelled there.
    let dir = scratch("wait-for-cores");
    let mut cfg = config(&dir, 1);
    cfg.split = Split::BySize { wide_from: 500.0 };
    cfg.engine_threads = 2;
    let app = spawn_app(cfg).await;
    let case_of = |sweep: i64| {
        let app = &app;
        async move {
            let (_, cases) = app.get_json(&format!("/api/sweeps/{sweep}/cases")).await;
            cases[0]["id"].as_i64().unwrap()
        }
    };
    let small = app
        .submit(json!({"name": "small", "base": {"sample.length_mm": 20, "sample.height_mm": 6}}))
        .await;
    let small_case = case_of(small).await;
    let limit = Duration::from_secs(30);
    app.wait_case_status(small_case, "running", limit).await;
    let large = app
        .submit(json!({"name": "large", "base": {"sample.length_mm": 30, "sample.height_mm": 10}}))
        .await;
    let large_case = case_of(large).await;
    let waiting = app.wait_case_status(large_case, "running", limit).await;
    // Still waiting a second later: the small case holds the other core.
    tokio::time::sleep(Duration::from_secs(1)).await;
    let (_, c) = app.get_json(&format!("/api/cases/{large_case}")).await;
    assert_eq!(
        (c["status"].as_str(), c["progress"].as_f64()),
        (Some("running"), Some(0.0)),
        "{c} {waiting}"
    );
    let (_, s) = app.get_json(&format!("/api/cases/{small_case}")).await;
    assert_eq!(s["status"], "running", "{s}");
    let (st, v) = app
        .post_json(&format!("/api/cases/{large_case}/cancel"), b"")
        .await;
    assert_eq!(st, 200, "{v}");
    let c = app
        .wait_case_status(large_case, "cancelled", Duration::from_secs(10))
        .await;
    assert!(c["metrics"].is_null(), "{c}");
    // The small case runs on, on its one thread, to the end.
    app.wait_finished(small, Duration::from_secs(120)).await;
    let (_, s) = app.get_json(&format!("/api/cases/{small_case}")).await;
    assert_eq!(
        (s["status"].as_str(), &s["cost"]["threads"]),
        (Some("done"), &json!(1)),
        "{s}"
    );
    assert!(!dir.join("cases").join(large_case.to_string()).exists());
    app.stop().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn retry_failed_reruns_only_the_failed_cases() {
    let dir = scratch("retry");
    let app = spawn_app(config(&dir, 1)).await;
    // numerics.max_steps = 100 cannot finish: that case fails, the other is done.
    let id = app
        .submit(json!({"name": "r", "base": tiny_base(), "max_attempts": 1,
               "vary": {"numerics.max_steps": [100, 50_000_000]}}))
        .await;
    let s = app.wait_finished(id, Duration::from_secs(60)).await;
    assert_eq!(
        (s["counts"]["done"].as_i64(), s["counts"]["failed"].as_i64()),
        (Some(1), Some(1)),
        "{s}"
    );
    let (_, before) = app.get_json(&format!("/api/sweeps/{id}/cases")).await;
    assert!(
        before[0]["last_error"].as_str().unwrap().contains("step"),
        "{before}"
    );
    let (st, v) = app
        .post_json(&format!("/api/sweeps/{id}/retry-failed"), b"")
        .await;
    assert_eq!((st, v["requeued"].as_u64()), (200, Some(1)), "{v}");
    let s = app.wait_finished(id, Duration::from_secs(60)).await;
    assert_eq!(s["counts"]["failed"], json!(1), "{s}");
    let (_, after) = app.get_json(&format!("/api/sweeps/{id}/cases")).await;
    // The failed case ran once more; the done one was not touched.
    assert_eq!(after[0]["attempts"], json!(1));
    assert_ne!(after[0]["finished_at"], before[0]["finished_at"]);
    assert_eq!(after[1], before[1]);
    let (_, health) = app.get_json("/api/health").await;
    assert_eq!(health["cases"], json!(2), "no duplicates");
    app.stop().await.unwrap();
}
