//! The README's example sweep, run as a user would (its JSON, taken from the README, posted
//! to a real service), against what the README says it gives: the bonds each case breaks
//! and how many of the three cases form a main crack. When the engine changes what the
//! example gives, this fails until the README says it.

use std::time::Duration;

use serde_json::Value;

mod common;
use common::*;

fn readme() -> String {
    std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../README.md")).unwrap()
}

/// The spec of the README's first `curl ... /api/sweeps ... -d '{...}'`.
fn example_spec(readme: &str) -> Value {
    let start = readme
        .find("localhost:8080/api/sweeps -H 'content-type: application/json' -d '")
        .expect("the README's example sweep");
    let body = &readme[start..];
    let body = &body[body.find("-d '").unwrap() + 4..];
    let body = &body[..body.find("}'").expect("the end of the example's JSON") + 1];
    serde_json::from_str(body).unwrap_or_else(|e| panic!("{e}: {body}"))
}

/// What the README says of the example: "each case breaks A-B bonds" and "N of the three
/// form(s) a main crack".
fn claims(readme: &str) -> ((u64, u64), usize) {
    let flat = readme.split_whitespace().collect::<Vec<_>>().join(" ");
    let after = &flat[flat.find("each case breaks ").expect("the bonds claim") + 17..];
    let range = after.split(' ').next().unwrap();
    let (lo, hi) = range.split_once('-').expect("a range A-B");
    let cracked = flat
        .split(" of the three form")
        .next()
        .and_then(|before| before.rsplit(' ').next())
        .expect("the main-crack claim");
    let n = ["none", "one", "two", "three"]
        .iter()
        .position(|w| *w == cracked)
        .unwrap_or_else(|| panic!("{cracked:?} is not a count"));
    ((lo.parse().unwrap(), hi.parse().unwrap()), n)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_readme_example_sweep_gives_what_the_readme_says() {
    let text = readme();
    let spec = example_spec(&text);
    let ((lo, hi), cracked) = claims(&text);
    let dir = scratch("readme");
    let app = spawn_app(config(&dir, 2)).await;
    let id = app.submit(spec).await;
    let status = app.wait_finished(id, Duration::from_secs(300)).await;
    assert_eq!(status["counts"]["done"], serde_json::json!(3), "{status}");
    let (_, rows) = app.get_json(&format!("/api/sweeps/{id}/cases")).await;
    let rows = rows.as_array().unwrap();
    let bonds: Vec<u64> = rows
        .iter()
        .map(|r| r["metrics"]["microcracks_total"].as_u64().unwrap())
        .collect();
    let mains = rows
        .iter()
        .filter(|r| r["metrics"]["main_cracks"].as_u64().unwrap() > 0)
        .count();
    println!("bonds broken {bonds:?}, cases with a main crack {mains}");
    assert!(
        bonds.iter().all(|b| (lo..=hi).contains(b)),
        "the README says {lo}-{hi} bonds; the example broke {bonds:?}"
    );
    assert_eq!(
        mains, cracked,
        "the README says {cracked} of the three form a main crack"
    );
    app.stop().await.unwrap();
}
