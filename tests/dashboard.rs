//! The browser dashboard in a real headless Chromium: runs `web/tests/dashboard.test.mjs`
//! (Node's test runner, playwright-core, Debian's /usr/bin/chromium) against this build's
//! `mudcrack serve`.
//!
//! It needs Node, Chromium and `npm ci --prefix web/tests`, which `.ci/run` provides: it is
//! `#[ignore]`d, listed as such by a plain `cargo test`, and run by `--include-ignored`. Screenshots go to
//! `test-artifacts/dashboard/`.

use std::path::Path;
use std::process::Command;

#[test]
#[ignore = "needs node, /usr/bin/chromium and `npm ci --prefix web/tests`; then cargo test -- --include-ignored"]
fn dashboard_in_headless_chromium() {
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
        .expect("node runs (install nodejs)");
    assert!(
        status.success(),
        "the dashboard browser test failed ({status}); screenshots in test-artifacts/dashboard/"
    );
}
