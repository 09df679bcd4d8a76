//! Server-sent events, the OpenAPI document and the dashboard's static files, end to end:
//! real HTTP on a loopback port, a real SQLite file, real engine runs on tiny scenes.

use std::collections::{BTreeMap, BTreeSet};
use std::time::{Duration, Instant};

use serde_json::{Value, json};

mod common;
use common::*;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn events_follow_a_tiny_sweep_to_done() {
    let dir = scratch("events");
    let app = spawn_app(config(&dir, 2)).await;
    let mut sse = app.events("/api/events").await;
    let id = app
        .submit(json!({"name": "events", "base": tiny_base(),
               "vary": {"base.particle_radius_mm": [0.1, 0.3, 0.5]}}))
        .await;
    let t0 = Instant::now();
    let mut last_status: BTreeMap<i64, String> = BTreeMap::new();
    let mut seen_running = BTreeSet::new();
    let mut last_progress: BTreeMap<i64, f64> = BTreeMap::new();
    let mut sweep_events = Vec::new();
    let mut ws = Vec::new();
    loop {
        let left = Duration::from_secs(120).saturating_sub(t0.elapsed());
        let e = sse
            .next(left)
            .await
            .unwrap_or_else(|| panic!("no more events; cases {last_status:?}"));
        let v = e.json();
        match e.event.as_str() {
            "case" => {
                assert_eq!(v["sweep_id"], json!(id), "{v}");
                let case = v["id"].as_i64().unwrap();
                let p = v["progress"].as_f64().unwrap();
                assert!((0.0..=1.0).contains(&p), "{v}");
                let status = v["status"].as_str().unwrap().to_string();
                assert!(
                    ["queued", "running", "done"].contains(&status.as_str()),
                    "{v}"
                );
                if status == "running" {
                    seen_running.insert(case);
                    // Progress of a running case never goes back.
                    let before = last_progress.insert(case, p).unwrap_or(0.0);
                    assert!(p >= before, "{v}: progress went back from {before}");
                }
                if let Some(w) = v["w"].as_f64() {
                    ws.push(w);
                }
                last_status.insert(case, status);
            }
            "sweep" => {
                assert_eq!(v["id"], json!(id), "{v}");
                assert_eq!(v["case_count"], json!(3), "{v}");
                let c = &v["counts"];
                let total: i64 = ["queued", "running", "done", "failed", "cancelled"]
                    .iter()
                    .map(|k| c[*k].as_i64().unwrap())
                    .sum();
                assert_eq!(total, 3, "{v}");
                let finished = v["finished"] == json!(true);
                sweep_events.push(v);
                // A sweep event reads the database after the case events of its batch, so
                // it may say finished before the last case's own "done" event (that case
                // ended between the two reads); that event follows in the next batch.
                let all_done = last_status.len() == 3 && last_status.values().all(|s| s == "done");
                if finished && all_done {
                    break;
                }
            }
            "lagged" => panic!("a lone subscriber lagged: {v}"),
            other => panic!("unexpected event {other}: {v}"),
        }
    }
    let last = sweep_events.last().unwrap();
    assert_eq!(last["progress"], json!(1.0), "{last}");
    assert_eq!(last["counts"]["done"], json!(3), "{last}");
    // Sweep progress never goes back.
    let ps: Vec<f64> = sweep_events
        .iter()
        .map(|v| v["progress"].as_f64().unwrap())
        .collect();
    assert!(ps.windows(2).all(|w| w[1] >= w[0]), "{ps:?}");
    // ... and moves while cases run, not only when they end.
    assert!(ps.iter().any(|&p| p > 0.0 && p < 1.0), "{ps:?}");
    // Every case was seen running (claimed) and then done.
    assert_eq!(last_status.len(), 3, "{last_status:?}");
    assert!(last_status.values().all(|s| s == "done"), "{last_status:?}");
    assert_eq!(seen_running.len(), 3, "{seen_running:?}");
    // The water content reported lies between the tiny scene's initial and final values.
    assert!(!ws.is_empty());
    assert!(ws.iter().all(|&w| (24.9..=26.3).contains(&w)), "{ws:?}");

    // A late subscriber of the finished sweep gets its state at once.
    let mut late = app.events(&format!("/api/events?sweep={id}")).await;
    let e = late.next(Duration::from_secs(5)).await.unwrap();
    assert_eq!(e.event, "sweep");
    assert_eq!(e.json()["progress"], json!(1.0));
    // A sweep that does not exist, or a bad query: JSON errors, not a stream.
    let (st, v) = app.get_json("/api/events?sweep=999").await;
    assert_eq!((st, v["field"].as_str()), (404, Some("sweep")), "{v}");
    let (st, v) = app.get_json("/api/events?colour=red").await;
    assert_eq!((st, v["field"].as_str()), (400, Some("query")), "{v}");

    // Open event streams do not hold the shutdown.
    tokio::time::timeout(Duration::from_secs(20), app.stop())
        .await
        .expect("shutdown is not held by event streams")
        .unwrap();
    assert!(sse.next(Duration::from_secs(5)).await.is_none());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_cancelled_sweep_is_announced() {
    let dir = scratch("events-cancel");
    // No workers run a case here: the queue holds them.
    let mut cfg = config(&dir, 1);
    cfg.poll = Duration::from_secs(3600);
    let app = spawn_app(cfg).await;
    let mut sse = app.events("/api/events").await;
    let id = app
        .submit(json!({"name": "c", "base": tiny_base(), "priority": -1,
               "vary": {"base.bond_factor": {"from": 1, "to": 4, "steps": 40}}}))
        .await;
    let (st, _) = app
        .post_json(&format!("/api/sweeps/{id}/cancel"), b"")
        .await;
    assert_eq!(st, 200);
    let t0 = Instant::now();
    loop {
        let e = sse
            .next(Duration::from_secs(20))
            .await
            .expect("a sweep event");
        let v = e.json();
        if e.event == "sweep" && v["finished"] == json!(true) {
            assert_eq!(v["id"], json!(id));
            assert_eq!(v["counts"]["cancelled"], json!(40), "{v}");
            break;
        }
        assert!(t0.elapsed() < Duration::from_secs(20));
    }
    app.stop().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_openapi_document_lists_every_route_and_each_answers() {
    let dir = scratch("openapi");
    let app = spawn_app(config(&dir, 1)).await;
    let r = app.request("GET", "/api/openapi.json", None, &[]).await;
    assert_eq!(r.status, 200);
    let kind = r.header("content-type");
    assert!(kind.starts_with("application/json"), "{kind}");
    let doc: Value = serde_json::from_slice(&r.body).expect("the document is JSON");
    assert!(doc["openapi"].as_str().unwrap().starts_with("3.1"), "{doc}");
    let paths = doc["paths"].as_object().unwrap();
    let post = &paths["/api/sweeps"]["post"];
    assert!(post["requestBody"]["content"]["application/json"]["schema"].is_object());
    for code in ["201", "400", "413", "422"] {
        assert!(
            post["responses"][code].is_object(),
            "POST /api/sweeps {code}"
        );
    }
    let error = &doc["components"]["schemas"]["Error"];
    assert_eq!(error["required"], json!(["error", "field", "reason"]));
    // Every documented operation is routed: it answers, and never with the router's own
    // "no such route" (field `path`) or 405.
    let mut n = 0;
    for (path, item) in paths {
        for method in item.as_object().unwrap().keys() {
            let mut p = path.replace("{id}", "999999");
            if p == "/api/events" {
                // A stream never ends; an unknown sweep makes it answer at once.
                p.push_str("?sweep=999999");
            }
            let m = method.to_uppercase();
            let r = app.request(&m, &p, Some(b""), &[]).await;
            let (st, v) = (r.status, r.json());
            assert!(st != 405 && v["field"] != "path", "{m} {p}: {st} {v}");
            assert!(st < 500, "{m} {p}: {st} {v}");
            n += 1;
        }
    }
    assert!(n >= 14, "{n} operations");
    // A method the path does not have: 405 with the JSON error body, as schemathesis's
    // unsupported-method calls expect of every refusal here.
    let r = app.request("DELETE", "/api/sweeps", None, &[]).await;
    let (st, v) = (r.status, r.json());
    assert_eq!((st, &v["field"]), (405, &json!("method")), "{v}");
    app.stop().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_dashboard_is_served_at_the_root() {
    let dir = scratch("web");
    let app = spawn_app(config(&dir, 1)).await;
    let index = std::fs::read(concat!(env!("CARGO_MANIFEST_DIR"), "/../web/index.html")).unwrap();
    for path in ["/", "/index.html"] {
        let r = app.request("GET", path, None, &[]).await;
        assert_eq!(r.status, 200, "{path}");
        let kind = r.header("content-type");
        assert!(kind.starts_with("text/html"), "{path}: {kind}");
        assert_eq!(r.body, index, "{path}");
        assert!(String::from_utf8_lossy(&r.body).contains("/api/sweeps"));
    }
    // Missing files, escapes out of web/ and unknown API paths: JSON 404s. Sent verbatim:
    // reqwest, like a browser, resolves `..` and `%2e%2e` segments before sending, and an
    // attacker's client need not.
    for path in [
        "/nothing.js",
        "/../Cargo.toml",
        "/..%2F..%2FCargo.toml",
        "/%2e%2e/Cargo.toml",
        "/api/nothing",
        "/api/sweeps/1/nothing",
    ] {
        let (st, v) = get_verbatim(app.addr, path).await;
        assert_eq!(
            (st, v["field"].as_str()),
            (404, Some("path")),
            "{path}: {v}"
        );
    }
    app.stop().await.unwrap();

    // Without a web directory the API still runs; `/` is a JSON 404.
    let mut cfg = config(&scratch("no-web"), 1);
    cfg.web = None;
    let app = spawn_app(cfg).await;
    let (st, v) = app.get_json("/").await;
    assert_eq!((st, v["field"].as_str()), (404, Some("path")), "{v}");
    let (st, _) = app.get_json("/api/health").await;
    assert_eq!(st, 200);
    app.stop().await.unwrap();
}

/// GET `path` exactly as written, over a raw socket; status and the body as JSON (`Null`
/// when it is not JSON). The answers here are short and have a Content-Length.
async fn get_verbatim(addr: std::net::SocketAddr, path: &str) -> (u16, Value) {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let mut s = tokio::net::TcpStream::connect(addr).await.unwrap();
    let req = format!("GET {path} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n\r\n");
    s.write_all(req.as_bytes()).await.unwrap();
    let mut buf = Vec::new();
    s.read_to_end(&mut buf).await.unwrap();
    let text = String::from_utf8_lossy(&buf);
    let (head, body) = text.split_once("\r\n\r\n").expect("a complete response");
    assert!(!head.to_lowercase().contains("chunked"), "{head}");
    let status = head.split_whitespace().nth(1).unwrap().parse().unwrap();
    (status, serde_json::from_str(body).unwrap_or(Value::Null))
}
