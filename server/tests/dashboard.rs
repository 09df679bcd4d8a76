//! The browser dashboard in a real headless Chromium: runs `web/tests/dashboard.test.mjs`
//! (Node's test runner, playwright-core, Debian's /usr/bin/chromium) against this build's
//! `mudcrack serve`.
//!
//! It needs Node, Chromium and `npm ci --prefix web/tests`, which `.ci/run` provides; it runs
//! only when `MUDCRACK_BROWSER_TESTS=1` and is skipped (passing) otherwise. Screenshots go to
//! `test-artifacts/dashboard/`.

use std::path::Path;
use std::process::Command;

#[test]
fn dashboard_in_headless_chromium() {
    if std::env::var("MUDCRACK_BROWSER_TESTS").as_deref() != Ok("1") {
        eprintln!(
            "skipped: the browser test of the dashboard runs with MUDCRACK_BROWSER_TESTS=1 \
             (needs node, /usr/bin/chromium and `npm ci --prefix web/tests`; .ci/run sets it up)"
        );
        return;
    }
    let root = Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("the workspace root");
    let status = Command::new("node")
        .args([
            "--test",
            "--test-reporter=spec",
            "web/tests/dashboard.test.mjs",
        ])
        .current_dir(root)
        .env("MUDCRACK_BIN", env!("CARGO_BIN_EXE_mudcrack"))
        .status()
        .expect("node runs (install nodejs, or unset MUDCRACK_BROWSER_TESTS)");
    assert!(
        status.success(),
        "the dashboard browser test failed ({status}); screenshots in test-artifacts/dashboard/"
    );
}
