//! The reproduction chain end to end on tiny scenes: the real `mudcrack serve` binary on a
//! loopback port, `examples/reproduce.sh --small` submitting all eight studies with curl,
//! waiting and collecting, then `mudcrack report` writing the Markdown and its PNGs.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};

use mudcrack_service::sweep::SweepSpec;
use mudcrack_study::report::{At, Claim, STUDIES, value_label};

/// Kills the service when the test ends, passed or not.
struct Service(Child);

impl Drop for Service {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn scratch(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR"))
        .join("mudcrack-reproduction")
        .join(name);
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn spawn_service(data: &Path) -> (Service, String) {
    let mut cmd = common::mudcrack_command();
    cmd.args(["serve", "--bind", "127.0.0.1:0", "--workers", "2"])
        .arg("--data")
        .arg(data)
        .env("RUST_LOG", "warn")
        .stderr(Stdio::null());
    let (child, app) = common::start_binary(cmd);
    (Service(child), app.url())
}

/// The image links of a Markdown document, resolved against its directory.
fn image_links(md: &str, dir: &Path) -> Vec<PathBuf> {
    md.match_indices("](")
        .filter(|(i, _)| {
            md[..*i]
                .rfind("![")
                .is_some_and(|j| !md[j..*i].contains('\n'))
        })
        .map(|(i, _)| {
            let rest = &md[i + 2..];
            let end = rest.find(')').unwrap();
            let p = Path::new(&rest[..end]);
            if p.is_absolute() {
                p.to_path_buf()
            } else {
                dir.join(p)
            }
        })
        .collect()
}

#[test]
fn small_studies_run_through_the_service_script_and_report() {
    let root = scratch("chain");
    let (service, url) = spawn_service(&root.join("data"));
    let out = root.join("collected");
    let repo = Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap();

    // Smaller than the script's own small mode, so the whole chain (about 140 cases) stays
    // within a minute or two of CPU: a 6 x 3 mm bar still forms main cracks often enough to
    // exercise the crack tables, and a 5 x 3 mm tensile specimen still peaks and fails.
    let small_base = r#""sample.length_mm": 6, "sample.height_mm": 3, "numerics.drying_speedup": 20, "tensile.length_mm": 5, "tensile.width_mm": 3, "tensile.grip_mm": 1"#;
    let script = Command::new("bash")
        .arg(repo.join("examples/reproduce.sh"))
        .arg("--small")
        .arg("--out")
        .arg(&out)
        .arg(&url)
        .env("MUDCRACK_SMALL_BASE", small_base)
        .env("MUDCRACK_SMALL_REPLICATES", "2")
        .env("MUDCRACK_TIMEOUT_SECS", "900")
        // Its progress lines are shown only if it fails: cargo test's output is the tests'.
        .output()
        .expect("bash runs");
    assert!(
        script.status.success(),
        "reproduce.sh failed: {:?}\n{}{}",
        script.status,
        String::from_utf8_lossy(&script.stdout),
        String::from_utf8_lossy(&script.stderr)
    );
    drop(service);

    // What the script collected.
    for def in STUDIES {
        let d = out.join(def.key);
        for f in [
            "study.json",
            "sweep.json",
            "cases.json",
            "results.parquet",
            "sweep_id",
        ] {
            assert!(d.join(f).is_file(), "{}: no {f}", d.display());
        }
        let study = std::fs::read_to_string(d.join("study.json")).unwrap();
        assert!(study.contains("\"replicates\": 2"), "{study}");
        assert!(study.contains("\"sample.length_mm\": 6"), "{study}");
        let cases: Vec<PathBuf> = std::fs::read_dir(d.join("cases"))
            .unwrap()
            .map(|e| e.unwrap().path())
            .collect();
        assert!(!cases.is_empty());
        for c in &cases {
            assert!(c.join("case.json").is_file());
            if def.key != "calibration" {
                assert!(c.join("cracks.json").is_file(), "{}", c.display());
                assert!(c.join("final_cracks.png").is_file(), "{}", c.display());
            }
        }
    }
    // The sequence pictures of the baseline's first seed.
    let seq = std::fs::read_dir(out.join("baseline/cases"))
        .unwrap()
        .flat_map(|e| std::fs::read_dir(e.unwrap().path()).unwrap())
        .filter(|e| {
            let n = e.as_ref().unwrap().file_name();
            n.to_string_lossy().starts_with("forces_w")
        })
        .count();
    assert!(seq >= 2, "{seq} force pictures");

    // The report.
    let docs = root.join("docs");
    let md_path = docs.join("REPRODUCTION.md");
    let run = common::mudcrack_command()
        .arg("report")
        .arg("--input")
        .arg(&out)
        .arg("--out")
        .arg(&md_path)
        .env("SOURCE_DATE_EPOCH", "1767225600")
        .output()
        .unwrap();
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let md = std::fs::read_to_string(&md_path).unwrap();
    assert!(
        md.contains("**Small scenes.**"),
        "small runs must be flagged"
    );
    assert!(md.contains("report date: 2026-01-01 00:00 UTC"), "{md}");
    assert!(md.contains("mode: small"));
    assert!(md.contains("### The verdict rule"));
    // The cost table: a row per study, and an "all" row whose sums are the rows' and whose
    // wall seconds are the provenance's total.
    let cost = md
        .split("### What the cases cost")
        .nth(1)
        .expect("no cost table");
    let rows: Vec<Vec<&str>> = cost
        .lines()
        .skip_while(|l| !l.starts_with("| # "))
        .take_while(|l| l.starts_with('|'))
        .skip(2)
        .map(|l| l.split('|').map(str::trim).collect())
        .collect();
    let (all, studies) = rows.split_last().expect("cost rows");
    assert_eq!(all[2], "all", "{cost}");
    assert_eq!(studies.len(), STUDIES.len(), "{cost}");
    let col = |r: &Vec<&str>, k: usize| r[k].parse::<f64>().unwrap();
    let computed: f64 = studies.iter().map(|r| col(r, 3)).sum();
    assert!(computed > 0.0 && computed == col(all, 3), "{cost}");
    let wall: f64 = studies.iter().map(|r| col(r, 5)).sum();
    assert!(col(all, 5) > 0.0, "{cost}");
    assert!((wall - col(all, 5)).abs() <= studies.len() as f64, "{cost}");
    assert!(
        md.contains(&format!("{} s of case wall time in all", all[5])),
        "{md}"
    );
    // Every study: its section, a numbers table with numbers, and a verdict with reasons.
    let starts: Vec<usize> = STUDIES
        .iter()
        .enumerate()
        .map(|(k, def)| {
            let h = format!("## {}. {}", k + 1, def.prose().unwrap().title);
            md.find(&h).unwrap_or_else(|| panic!("no section {h}"))
        })
        .collect();
    for (k, def) in STUDIES.iter().enumerate() {
        let end = starts.get(k + 1).copied().unwrap_or(md.len());
        let sec = &md[starts[k]..end];
        let verdict = sec
            .lines()
            .find(|l| l.starts_with("**Verdict: "))
            .unwrap_or_else(|| panic!("{}: no verdict", def.key));
        assert!(
            ["reproduced", "partly reproduced", "not reproduced"]
                .iter()
                .any(|v| verdict.starts_with(&format!("**Verdict: {v}."))),
            "{}: {verdict}",
            def.key
        );
        // One reason line per claim, each with its level.
        let reasons = sec
            .lines()
            .filter(|l| {
                [
                    "- holds: ",
                    "- in the means only: ",
                    "- fails: ",
                    "- no data: ",
                ]
                .iter()
                .any(|p| l.starts_with(p))
            })
            .count();
        assert_eq!(reasons, def.claims.len(), "{}", def.key);
        // A study's reading of its disagreements follows its verdict.
        assert_eq!(
            sec.contains("**Reading.** "),
            !def.prose().unwrap().reading.is_empty(),
            "{}",
            def.key
        );
        // Every desiccation study shows the radial signature of each of its points.
        if def.key != "calibration" {
            assert!(
                sec.contains("The radial signature, angles along the principal axis"),
                "{}: no radial signature",
                def.key
            );
        }
        // The table: a row per point whose cells carry numbers (mean +- sd with 2 seeds).
        let rows: Vec<&str> = sec
            .lines()
            .filter(|l| l.starts_with("| ") && l.contains("2/2"))
            .collect();
        assert!(!rows.is_empty(), "{}: no numbers table\n{sec}", def.key);
        assert!(
            rows.iter().any(|r| r.contains(" +- ")),
            "{}: no spread in {rows:?}",
            def.key
        );
        assert!(sec.contains("**The paper.**"), "{}", def.key);
    }
    assert!(md.contains("Table 2 beside"));
    // The radial ablation's signature of every variant, under both readings of the angle.
    for reading in ["principal axis", "line joining the ends"] {
        let head = format!("The radial signature, angles along the {reading}");
        assert!(md.contains(&head), "no table: {head}");
    }
    assert!(
        md.contains("layout = settled_layer"),
        "the variants are named by their parameters"
    );
    for name in ["Particle density", "Bond strength (N)", "Effective modulus"] {
        assert!(md.contains(name), "Table 2 lacks {name}");
    }
    // Every picture the report links exists and decodes; the ones the brief asks for are
    // among them.
    let links = image_links(&md, &docs);
    assert!(links.len() >= 10, "{links:?}");
    for p in &links {
        let pm = tiny_skia::Pixmap::load_png(p)
            .unwrap_or_else(|e| panic!("{} does not decode: {e}", p.display()));
        assert!(pm.width() >= 100 && pm.height() >= 50, "{}", p.display());
    }
    let names: Vec<String> = links
        .iter()
        .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
        .collect();
    for want in [
        "calibration_sigma_t.png",
        "calibration_e.png",
        "baseline.png",
        "baseline_sequence.png",
        "side-walls_sequence.png",
        "basal-radius.png",
        "shrinkage-alpha_trend.png",
    ] {
        assert!(names.iter().any(|n| n == want), "no {want} in {names:?}");
    }

    // The same input gives the same document and pictures.
    let again = docs.join("again.md");
    let run2 = common::mudcrack_command()
        .arg("report")
        .arg("--input")
        .arg(&out)
        .arg("--out")
        .arg(&again)
        .arg("--images")
        .arg(docs.join("reproduction"))
        .env("SOURCE_DATE_EPOCH", "1767225600")
        .output()
        .unwrap();
    assert!(run2.status.success());
    let md2 = std::fs::read_to_string(&again).unwrap();
    // Only the recorded command line differs (the output file's name).
    let strip = |s: &str| {
        s.lines()
            .filter(|l| !l.starts_with("- report: "))
            .collect::<Vec<_>>()
            .join("\n")
    };
    assert_eq!(strip(&md), strip(&md2));
}

#[test]
fn reproduce_sh_stops_with_a_message_when_no_service_answers() {
    let root = scratch("noservice");
    let repo = Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap();
    // Port 9 (discard) on loopback: nothing listens there in a test environment.
    let out = Command::new("bash")
        .arg(repo.join("examples/reproduce.sh"))
        .arg("--small")
        .arg("--out")
        .arg(root.join("o"))
        .arg("http://127.0.0.1:9")
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("no mudcrack service at http://127.0.0.1:9"),
        "{err}"
    );
}

#[test]
fn every_study_names_points_its_sweep_file_has() {
    // A claim about a point label that the sweep never produces would always be "no
    // data": check the labels against the study files.
    for def in STUDIES {
        let path = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../examples/studies")
            .join(format!("{}.json", def.key));
        let spec = SweepSpec::parse(&std::fs::read(&path).unwrap()).unwrap();
        let cases = spec.expand(usize::MAX).unwrap();
        let labels: Vec<String> = cases
            .iter()
            .map(|c| {
                c.params
                    .values()
                    .map(value_label)
                    .collect::<Vec<_>>()
                    .join(", ")
            })
            .collect();
        assert!(spec.replicates >= 5, "{}: fewer than 5 seeds", def.key);
        if let Some(p) = def.param {
            assert_eq!(spec.vary.keys().collect::<Vec<_>>(), [p], "{}", def.key);
        }
        for claim in def.claims {
            let ats: Vec<At> = match *claim {
                Claim::Less { lo, hi, .. } => vec![lo, hi],
                Claim::Zero { at, .. } | Claim::Positive { at, .. } | Claim::Near { at, .. } => {
                    vec![at]
                }
                _ => vec![],
            };
            for at in ats {
                if let At::Label(l) = at {
                    assert!(
                        labels.iter().any(|x| x == l),
                        "{}: no point {l} in {labels:?}",
                        def.key
                    );
                }
            }
        }
    }
}

/// `examples/crack_origins.py` on a finished sweep counts the main cracks its cases have, and
/// as many of them from the base band as the cases flag.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "needs a Python (MUDCRACK_PYTHON, else python3); then cargo test -- --include-ignored"]
async fn crack_origins_counts_the_main_cracks_of_a_sweep() {
    let dir = common::scratch("crack-origins");
    let app = common::spawn_app(common::config(&dir, 2)).await;
    // A 20 x 6 mm bar dried 10 times faster: a second or two a case, and a main crack in
    // about half of the seeds (the 6 x 3 mm bars of the chain above form none).
    let spec = serde_json::json!({
        "name": "crack origins",
        "base": {
            "kind": "desiccation",
            "sample.length_mm": 20,
            "sample.height_mm": 6,
            "numerics.drying_speedup": 10
        },
        "vary": {"base.bond_factor": [1, 10]},
        "replicates": 3
    });
    let id = app.submit(spec).await;
    let status = app
        .wait_finished(id, std::time::Duration::from_secs(600))
        .await;
    assert_eq!(status["counts"]["done"], serde_json::json!(6), "{status}");
    let (mut cracks, mut from_band) = (0, 0);
    let (_, cases) = app.get_json(&format!("/api/sweeps/{id}/cases")).await;
    for case in cases.as_array().expect("a list of cases") {
        let (_, list) = app
            .get_json(&format!("/api/cases/{}/cracks", case["id"]))
            .await;
        let list = list
            .as_array()
            .unwrap_or_else(|| panic!("case {}: {list}", case["id"]));
        cracks += list.len();
        from_band += list
            .iter()
            .filter(|c| c["bottom_initiated"] == serde_json::Value::Bool(true))
            .count();
    }
    assert!(
        cracks > 0,
        "no main crack in the sweep: nothing would be checked"
    );

    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples/crack_origins.py");
    let url = app.url();
    let out = tokio::task::spawn_blocking(move || {
        Command::new(std::env::var("MUDCRACK_PYTHON").unwrap_or_else(|_| "python3".into()))
            .arg(script)
            .arg(url)
            .arg(id.to_string())
            .output()
            .expect("python3 runs")
    })
    .await
    .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{text}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // "<variant>: N cases, M main cracks" and "  first micro-crack in the band (<= 2 D): K (..)".
    let printed: usize = text
        .lines()
        .filter_map(|l| l.strip_suffix(" main cracks"))
        .map(|l| l.rsplit(' ').next().unwrap().parse::<usize>().unwrap())
        .sum();
    let printed_band: usize = text
        .lines()
        .filter_map(|l| l.split_once("in the band (<= 2 D): "))
        .map(|(_, rest)| rest.split(' ').next().unwrap().parse::<usize>().unwrap())
        .sum();
    assert_eq!(
        text.lines().filter(|l| l.ends_with(" main cracks")).count(),
        2,
        "one line per variant\n{text}"
    );
    assert_eq!((printed, printed_band), (cracks, from_band), "{text}");
    app.stop().await.unwrap();
}
