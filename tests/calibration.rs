//! Calibration jobs end to end: submitted over HTTP, run to their end by the real worker pool
//! on a tiny tensile specimen, read back with their laws, misfits and plot; the laws used as
//! a sweep's `base`; the inputs that must be refused (naming the field, storing nothing); the
//! targets the laws cannot meet (a failed job that keeps its best fit); a cancel; and a
//! calibration whose process died going back to the queue.

mod common;

use std::time::{Duration, Instant};

use common::*;
use mudcrack_service::queue::{self, CaseStatus, calibrations};
use serde_json::{Value, json};

/// A 6 x 3 mm specimen (50 particles): a tensile test takes well under a second.
fn tiny_specimen() -> Value {
    json!({"tensile.length_mm": 6, "tensile.width_mm": 3, "tensile.grip_mm": 1})
}

/// Submits a calibration, which must be accepted (201); its body.
async fn submit_calibration(app: &Api, spec: &Value) -> Value {
    let (st, created) = app
        .post_json("/api/calibrations", spec.to_string().as_bytes())
        .await;
    assert_eq!(st, 201, "{created}");
    created
}

/// The calibration's plot: its status and bytes.
async fn plot(app: &Api, id: i64) -> (u16, Vec<u8>) {
    let path = format!("/api/calibrations/{id}/plot.png");
    app.get_bytes(&path).await
}

async fn wait_ended(app: &Api, id: i64, limit: Duration) -> Value {
    let t0 = Instant::now();
    loop {
        let (st, v) = app.get_json(&format!("/api/calibrations/{id}")).await;
        assert_eq!(st, 200, "{v}");
        if !matches!(v["status"].as_str(), Some("queued" | "running")) {
            return v;
        }
        assert!(t0.elapsed() < limit, "calibration {id} still open: {v}");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_calibration_runs_to_done_and_its_laws_feed_a_sweep() {
    let dir = scratch("calibration-done");
    let app = spawn_app(config(&dir, 2)).await;
    // The paper's Eqs. 13-14 at three water contents, one seed: the printed bond laws give
    // a fifth of Eq. 13's strength (docs/REPRODUCTION.md, section 1), so the laws must move.
    let spec = json!({
        "name": "Eqs. 13-14, tiny",
        "base": tiny_specimen(),
        "targets": {
            "sigma_t_kpa": {"offset": 0, "scale": 680.143, "rate": 0.124},
            "e_mpa": {"offset": 0.736, "scale": 229.3, "rate": 0.27},
            "w_pct": [16.4, 21.3, 26.2],
        },
        "seeds": [1],
    });
    let created = submit_calibration(&app, &spec).await;
    // A free worker may have claimed it already.
    assert!(
        matches!(created["status"].as_str(), Some("queued" | "running")),
        "{created}"
    );
    assert_eq!(created["result"], Value::Null);
    let id = created["id"].as_i64().unwrap();

    let v = wait_ended(&app, id, Duration::from_secs(300)).await;
    assert_eq!(v["status"], json!("done"), "{v}");
    let result = &v["result"];
    assert_eq!(result["converged"], json!(true));
    let rounds = result["iterations"].as_array().unwrap();
    assert_eq!(v["rounds"].as_u64(), Some(rounds.len() as u64));
    // The start laws miss sigma_t by far; the returned ones within the tolerance.
    assert!(
        rounds[0]["worst_residual"].as_f64().unwrap() > 0.5,
        "{}",
        rounds[0]
    );
    let best = result["best"].as_u64().unwrap() as usize;
    assert!(rounds[best]["worst_residual"].as_f64().unwrap() <= 0.03);
    // Three tests a round, the check's included.
    assert_eq!(
        result["tests"].as_u64(),
        Some(3 * (rounds.len() as u64 + 1))
    );
    // Bonds about five times the printed Eq. 15 at every w.
    let tn_scale = result["laws"]["tn"]["scale"].as_f64().unwrap();
    assert!(tn_scale > 2.0 * 150.623, "{}", result["laws"]);
    // The laws as a sweep's `base`: a tensile sweep on them is accepted and runs.
    let base = v["base"].as_object().unwrap().clone();
    assert_eq!(base["laws.tn.scale"], result["laws"]["tn"]["scale"]);
    let mut sweep_base = base.clone();
    sweep_base.extend(tiny_specimen().as_object().unwrap().clone());
    sweep_base.insert("kind".into(), json!("tensile_test"));
    sweep_base.insert("drying.w_initial_pct".into(), json!(21.3));
    let sweep = app
        .submit(json!({"name": "on calibrated laws", "base": sweep_base}))
        .await;
    let s = app.wait_finished(sweep, Duration::from_secs(120)).await;
    assert_eq!(s["counts"]["done"], json!(1), "{s}");

    // The plot is a PNG, linked from the calibration.
    assert_eq!(
        v["links"]["plot"],
        json!(format!("/api/calibrations/{id}/plot.png"))
    );
    let (st, png) = plot(&app, id).await;
    assert_eq!(st, 200);
    assert!(png.starts_with(b"\x89PNG"));
    // The files of the calibration are in its directory.
    let files = dir.join("calibrations").join(id.to_string());
    for f in ["calibration.json", "laws.json", "fig7.png"] {
        assert!(files.join(f).is_file(), "{f}");
    }
    let (st, list) = app.get_json("/api/calibrations").await;
    assert_eq!(st, 200);
    assert_eq!(list[0]["id"], json!(id));
    assert_eq!(list[0]["status"], json!("done"));
    app.stop().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_calibrations_are_refused_naming_the_field_and_store_nothing() {
    let dir = scratch("calibration-refused");
    let app = spawn_app(config(&dir, 1)).await;
    let points = |p: Value| json!({"base": tiny_specimen(), "targets": {"points": p}});
    let cases: Vec<(Value, u16, &str)> = vec![
        // A negative target.
        (
            points(json!([
                {"w_pct": 16.4, "sigma_t_kpa": 80, "e_mpa": 3},
                {"w_pct": 21.3, "sigma_t_kpa": -5, "e_mpa": 1.5},
                {"w_pct": 26.2, "sigma_t_kpa": 26, "e_mpa": 0.9},
            ])),
            422,
            "targets.points[1].sigma_t_kpa",
        ),
        // Fewer points than the three unknowns of a law.
        (
            points(json!([
                {"w_pct": 16.4, "sigma_t_kpa": 80, "e_mpa": 3},
                {"w_pct": 26.2, "sigma_t_kpa": 26, "e_mpa": 0.9},
            ])),
            422,
            "targets.points",
        ),
        // A law that overflows to infinity over the water contents: not finite.
        (
            json!({"targets": {
                "sigma_t_kpa": {"offset": 0, "scale": 1e300, "rate": -40},
                "e_mpa": {"offset": 0.736, "scale": 229.3, "rate": 0.27}}}),
            422,
            "targets.sigma_t_kpa",
        ),
        (
            json!({"targets": {"sigma_t_kpa": {"offset": 0, "scale": 1, "rate": 0}}}),
            422,
            "targets.e_mpa",
        ),
        // More water contents than a calibration takes.
        (
            json!({"targets": {
                "sigma_t_kpa": {"offset": 0, "scale": 680.143, "rate": 0.124},
                "e_mpa": {"offset": 0.736, "scale": 229.3, "rate": 0.27},
                "w_pct": (0..101).map(|k| 10.0 + 0.1 * k as f64).collect::<Vec<_>>()}}),
            422,
            "targets.w_pct",
        ),
        (json!({"seeds": [1, 1]}), 422, "seeds"),
        (
            json!({"base": {"tensile.grip_mm": 80}}),
            422,
            "base.tensile.grip_mm",
        ),
        (json!({"colour": "red"}), 422, "colour"),
        (json!([1, 2]), 400, "body"),
    ];
    for (body, status, field) in cases {
        let (st, v) = app
            .post_json("/api/calibrations", body.to_string().as_bytes())
            .await;
        assert_eq!(
            (st, v["field"].as_str()),
            (status, Some(field)),
            "{body} -> {v}"
        );
        assert!(v["reason"].as_str().is_some_and(|r| !r.is_empty()), "{v}");
    }
    let (_, list) = app.get_json("/api/calibrations").await;
    assert_eq!(list, json!([]));
    let (st, v) = app.get_json("/api/calibrations/7").await;
    assert_eq!((st, v["field"].as_str()), (404, Some("id")));
    assert_eq!(plot(&app, 7).await.0, 404);
    app.stop().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn targets_the_laws_cannot_meet_end_failed_with_the_best_fit() {
    let dir = scratch("calibration-unmet");
    let app = spawn_app(config(&dir, 1)).await;
    // A strength that rises and falls with w: no law offset + scale exp(-rate w) passes
    // through these, whatever the tests give.
    let spec = json!({
        "base": tiny_specimen(),
        "targets": {"points": [
            {"w_pct": 16.4, "sigma_t_kpa": 20, "e_mpa": 3},
            {"w_pct": 21.3, "sigma_t_kpa": 60, "e_mpa": 1.5},
            {"w_pct": 26.2, "sigma_t_kpa": 10, "e_mpa": 0.9},
        ]},
        "seeds": [1],
        "max_iterations": 3,
    });
    let id = submit_calibration(&app, &spec).await["id"]
        .as_i64()
        .unwrap();
    let v = wait_ended(&app, id, Duration::from_secs(300)).await;
    assert_eq!(v["status"], json!("failed"), "{v}");
    assert!(
        v["last_error"].as_str().unwrap().contains("not met"),
        "{}",
        v["last_error"]
    );
    let result = &v["result"];
    assert_eq!(result["converged"], json!(false));
    assert_eq!(result["iterations"].as_array().unwrap().len(), 3);
    // The best fit and its misfits are kept, and so is the plot.
    assert!(result["laws"]["tn"]["scale"].as_f64().unwrap() > 0.0);
    assert!(result["check"]["points"][1]["residual_sigma_t"].is_number());
    assert_eq!(plot(&app, id).await.0, 200);
    app.stop().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_cancelled_calibration_stops_and_writes_nothing() {
    let dir = scratch("calibration-cancel");
    let app = spawn_app(config(&dir, 1)).await;
    // The full-size specimen (100 x 50 mm): minutes of tests, so it is running when cancelled.
    let id = submit_calibration(&app, &json!({})).await["id"]
        .as_i64()
        .unwrap();
    let t0 = Instant::now();
    loop {
        let (_, v) = app.get_json(&format!("/api/calibrations/{id}")).await;
        if v["status"] == json!("running") {
            break;
        }
        assert!(t0.elapsed() < Duration::from_secs(30), "{v}");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let (st, v) = app
        .post_json(&format!("/api/calibrations/{id}/cancel"), b"")
        .await;
    assert_eq!((st, v["status"].clone()), (200, json!("cancelled")), "{v}");
    let v = wait_ended(&app, id, Duration::from_secs(10)).await;
    assert_eq!(v["status"], json!("cancelled"));
    // The worker is free again: a sweep runs.
    let sweep = app
        .submit(json!({"name": "after", "base": tiny_base()}))
        .await;
    let s = app.wait_finished(sweep, Duration::from_secs(120)).await;
    assert_eq!(s["counts"]["done"], json!(1), "{s}");
    assert!(!dir.join("calibrations").join(id.to_string()).exists());
    // Once ended, a cancel is a conflict, as for a case.
    let (st, v) = app
        .post_json(&format!("/api/calibrations/{id}/cancel"), b"")
        .await;
    assert_eq!((st, v["field"].as_str()), (409, Some("id")), "{v}");
    app.stop().await.unwrap();
}

#[tokio::test]
async fn a_calibration_of_a_dead_process_goes_back_to_the_queue() {
    let dir = scratch("calibration-dead-run");
    let db = queue::open(&dir).await.unwrap();
    let id = calibrations::create(&db, "c", "{}", 1.0).await.unwrap();
    // Claimed by a run that has no lock file: a process that died.
    let claimed = calibrations::claim(&db, "1-dead", "1-dead-w0", 600.0, 2.0)
        .await
        .unwrap();
    assert_eq!(claimed.map(|c| c.0), Some(id));
    let me = mudcrack_service::runs::ServerRun::start(&dir).unwrap();
    mudcrack_service::runs::recover_dead_runs(&db, &me, 3)
        .await
        .unwrap();
    let (row, _, _) = calibrations::get(&db, id).await.unwrap().unwrap();
    assert_eq!(row.status, CaseStatus::Queued);
    // And a live run's is left alone.
    calibrations::claim(&db, me.id(), "w0", 600.0, 3.0)
        .await
        .unwrap();
    mudcrack_service::runs::recover_dead_runs(&db, &me, 3)
        .await
        .unwrap();
    let (row, _, _) = calibrations::get(&db, id).await.unwrap().unwrap();
    assert_eq!(row.status, CaseStatus::Running);
}
