//! Target sweeps end to end: a tiny search through the HTTP API, grown by the service's
//! driver point by point and run by the real worker pool until it converges, read at
//! `/api/sweeps/{id}/target`; and the specs that must be refused, naming the field, storing
//! nothing.

mod common;

use std::time::{Duration, Instant};

use common::*;
use serde_json::{Value, json};

/// The final water content as a function of `drying.w_final_pct`: every seed stops at the
/// value it is given, so the root of `w_final_pct = 25.4` is 25.4 exactly. The search's
/// statistics are tested on noisy functions in `mudcrack_design::root_search`; this tests the plumbing
/// (the driver, the queue, the endpoint) on a root known by construction.
fn target_spec() -> Value {
    json!({
        "name": "tiny target",
        "base": {"sample.length_mm": 6, "sample.height_mm": 3},
        "mode": "target",
        "vary": {"drying.w_final_pct": {"from": 25.0, "to": 26.0}},
        "target": {"metric": "metrics.w_final_pct", "value": 25.4},
        "replicates": 2,
        "budget": 6,
        "tolerance": 0.05,
    })
}

async fn wait_search(app: &Api, id: i64, limit: Duration) -> Value {
    let t0 = Instant::now();
    loop {
        let (st, v) = app.get_json(&format!("/api/sweeps/{id}/target")).await;
        assert_eq!(st, 200, "{v}");
        if v["state"] != json!("running") {
            return v;
        }
        assert!(t0.elapsed() < limit, "search {id} did not end: {v}");
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_tiny_target_sweep_grows_point_by_point_and_converges_on_its_root() {
    let dir = scratch("target-converges");
    let app = spawn_app(config(&dir, 2)).await;
    let (st, created) = app
        .post_json("/api/sweeps", target_spec().to_string().as_bytes())
        .await;
    assert_eq!(st, 201, "{created}");
    // The range's two ends first, two replicates each.
    assert_eq!(created["case_count"], json!(4));
    let id = created["id"].as_i64().unwrap();

    let t = wait_search(&app, id, Duration::from_secs(300)).await;
    assert_eq!(t["state"], json!("converged"), "{t}");
    assert_eq!(t["factor"], json!("drying.w_final_pct"));
    let est = t["estimate"]["value"].as_f64().unwrap();
    assert!((est - 25.4).abs() < 1e-6, "{t}");
    let ci: Vec<f64> = serde_json::from_value(t["estimate"]["ci"].clone()).unwrap();
    assert!(ci[0] <= est && est <= ci[1] && ci[1] - ci[0] < 0.05, "{t}");
    // The ends, then at least one point the driver added; never past the budget.
    let points = t["points"].as_array().unwrap();
    assert!((3..=6).contains(&points.len()), "{t}");
    assert_eq!(points[0]["value"], json!(25.0));
    assert_eq!(points[1]["value"], json!(26.0));
    for p in points {
        assert_eq!(p["cases"].as_array().unwrap().len(), 2, "{p}");
        // Every seed stops at the point's value: its mean is the value.
        let (x, m) = (p["value"].as_f64().unwrap(), p["mean"].as_f64().unwrap());
        assert!((x - m).abs() < 1e-9, "{p}");
    }
    let s = app.wait_finished(id, Duration::from_secs(60)).await;
    assert_eq!(s["case_count"], json!(2 * points.len()), "{s}");
    assert_eq!(s["counts"]["done"], s["case_count"], "{s}");

    app.stop().await.unwrap();
    // The CLI prints the same search from the data directory.
    let out = mudcrack_command()
        .args(["target", &id.to_string(), "--data"])
        .arg(&dir)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{text}");
    assert!(
        text.contains("state: converged") && text.contains("estimate: 25.4000"),
        "{text}"
    );
    // The search is in the cases alone: a service started again on the data directory
    // reads the same answer and adds nothing.
    let app = spawn_app(config(&dir, 1)).await;
    tokio::time::sleep(Duration::from_millis(600)).await;
    let (st, again) = app.get_json(&format!("/api/sweeps/{id}/target")).await;
    assert_eq!((st, &again), (200, &t));

    // Another mode's sweep has no search.
    let grid = app
        .submit(json!({"name": "grid", "base": tiny_base(),
                       "vary": {"drying.alpha": [0.08]}}))
        .await;
    let (st, e) = app.get_json(&format!("/api/sweeps/{grid}/target")).await;
    assert_eq!((st, e["field"].as_str()), (409, Some("mode")), "{e}");
    app.stop().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_target_specs_are_refused_naming_the_field_and_store_nothing() {
    let dir = scratch("target-refused");
    let app = spawn_app(config(&dir, 1)).await;
    let with = |patch: Value| {
        let mut s = target_spec();
        for (k, v) in patch.as_object().unwrap() {
            s[k] = v.clone();
        }
        s
    };
    let factor = |v: Value| json!({"vary": {"drying.w_final_pct": v}});
    let bad = [
        (
            with(
                json!({"vary": {"drying.w_final_pct": {"from": 25, "to": 26},
                                 "drying.alpha": {"from": 0.07, "to": 0.1}}}),
            ),
            "vary",
        ),
        (with(factor(json!([25.0, 26.0]))), "vary.drying.w_final_pct"),
        (
            with(factor(json!({"from": 25, "to": 26, "steps": 3}))),
            "vary.drying.w_final_pct.steps",
        ),
        (
            with(factor(json!({"from": 25, "to": 25}))),
            "vary.drying.w_final_pct.to",
        ),
        (
            with(json!({"vary": {"seed": {"from": 1, "to": 9}}})),
            "vary.seed",
        ),
        (
            with(json!({"vary": {"numerics.max_steps": {"from": 10, "to": 1000}}})),
            "vary.numerics.max_steps",
        ),
        (
            with(json!({"target": {"metric": "metrics.nonsense", "value": 1}})),
            "target.metric",
        ),
        // The crack list is not a scalar; a bare name lacks the tables' prefix.
        (
            with(json!({"target": {"metric": "metrics.cracks", "value": 1}})),
            "target.metric",
        ),
        (
            with(json!({"target": {"metric": "w_final_pct", "value": 1}})),
            "target.metric",
        ),
        (with(json!({"target": null})), "target"),
        (with(json!({"budget": 2})), "budget"),
        (with(json!({"tolerance": 0})), "tolerance"),
        (with(json!({"tolerance": -1})), "tolerance"),
        (with(json!({"replicates": 1})), "replicates"),
        // Target fields in another mode.
        (with(json!({"mode": "grid"})), "target"),
    ];
    for (spec, field) in bad {
        let (st, e) = app
            .post_json("/api/sweeps", spec.to_string().as_bytes())
            .await;
        assert_eq!((st, e["field"].as_str()), (422, Some(field)), "{spec}: {e}");
    }
    let (st, sweeps) = app.get_json("/api/sweeps").await;
    assert_eq!((st, sweeps), (200, json!([])), "nothing stored");
    app.stop().await.unwrap();
}
