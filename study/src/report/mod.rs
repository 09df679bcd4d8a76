//! `mudcrack report`: turns the studies collected by `examples/reproduce.sh` into
//! `docs/REPRODUCTION.md` and its pictures.
//!
//! For each of the paper's eight studies the report states the paper's finding (written from
//! the paper in `examples/studies/<study>.md`, beside the study's sweep; see [`Prose`]), what
//! the report tests ([`STUDIES`]), mudcrack's numbers per point (mean, standard deviation
//! and range over the seeds), the crack patterns of every seed side by side, and a verdict
//! computed from the numbers by the rule of [`verdict`] (documented in the report itself).
//! The calibration study gets sigma_t and E against w beside the paper's Eqs. 13-14, the
//! baseline Table 2 beside mudcrack's values, and every desiccation study the radial
//! signature of each point ([`crate::radial`]).
//!
//! It reads only the collected directory (`<study>/results.parquet`, `cases/<id>/case.json`,
//! `cracks.json`, the PNGs) and never the service. The output depends only on that input,
//! the machine's name and the date (`SOURCE_DATE_EPOCH` fixes the date, for reproducible
//! builds of the document).

mod claims;
mod defs;
mod images;
mod load;
mod markdown;

pub use claims::*;
pub use defs::*;
pub use images::*;
pub use load::*;
use markdown::*;

use std::collections::{BTreeMap, BTreeSet};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use mudcrack_engine::Scene;
use mudcrack_engine::cracks::Crack;
use mudcrack_engine::laws::{self, paper_e_mpa, paper_sigma_t_kpa};
use mudcrack_engine::render::draw_text;
use serde_json::Value;
use tiny_skia::{Color, Pixmap};

use mudcrack_charts::{Chart, LegendAt, Marker, Series, Style};

use crate::radial::{self, Figure, Reading};

/// Arguments of `mudcrack report`.
#[derive(Debug, Clone, clap::Args)]
pub struct ReportArgs {
    /// The directory `examples/reproduce.sh` collected into.
    #[arg(long, value_name = "DIR", default_value = "out/reproduction")]
    pub input: PathBuf,
    /// The Markdown file to write.
    #[arg(long, value_name = "FILE", default_value = "docs/REPRODUCTION.md")]
    pub out: PathBuf,
    /// Directory of the report's PNGs; default `reproduction/` beside the Markdown file.
    #[arg(long, value_name = "DIR")]
    pub images: Option<PathBuf>,
}

/// What `run` wrote.
#[derive(Debug, Clone)]
pub struct ReportOutcome {
    pub markdown: PathBuf,
    pub images: Vec<PathBuf>,
    pub verdicts: Vec<(&'static str, Verdict)>,
}

/// The study key's position among the sections, 1-based.
pub(crate) fn section(k: usize) -> usize {
    k + 1
}

/// What one study's cases cost to compute, from their stored `cost` (a case whose result
/// was reused from an identical case cost nothing and is counted apart).
#[derive(Debug, Default)]
struct StudyCost {
    section: usize,
    title: String,
    computed: usize,
    reused: usize,
    wall_seconds: f64,
    /// Wall seconds times the case's engine threads: what the case took of the cores.
    core_seconds: f64,
    particle_steps: f64,
}

impl StudyCost {
    fn new(section: usize, title: &str) -> StudyCost {
        StudyCost {
            section,
            title: title.to_string(),
            ..StudyCost::default()
        }
    }

    /// The sums over `costs` (no section or title).
    fn total(costs: &[StudyCost]) -> StudyCost {
        costs.iter().fold(StudyCost::default(), |mut t, c| {
            t.computed += c.computed;
            t.reused += c.reused;
            t.wall_seconds += c.wall_seconds;
            t.core_seconds += c.core_seconds;
            t.particle_steps += c.particle_steps;
            t
        })
    }

    fn add(&mut self, c: &CaseData) {
        if !c.done() {
            return;
        }
        if matches!(c.row.get("reused_from"), Some(Cell::Num(_))) {
            self.reused += 1;
            return;
        }
        let wall = c.num("cost.wall_seconds").unwrap_or(0.0);
        self.computed += 1;
        self.wall_seconds += wall;
        self.core_seconds += wall * c.num("cost.threads").unwrap_or(1.0).max(1.0);
        self.particle_steps +=
            c.num("cost.particles").unwrap_or(0.0) * c.num("cost.steps").unwrap_or(0.0);
    }
}

/// The cost of each study, so that a regenerated report says what its run took and an
/// engine's speed-up reads off as case-seconds by study.
fn cost_table(md: &mut String, costs: &[StudyCost]) {
    let all = StudyCost::total(costs);
    let _ = writeln!(
        md,
        "\n### What the cases cost\n\nEach computed case's wall seconds (generation included), \
         core-seconds (wall seconds times the engine threads it was given, an upper bound on \
         the cores it kept busy) and particle-steps (all its particles, base included, times \
         the steps of its drying or loading), from its stored cost; a case reused from an \
         identical one cost nothing here, and a study not run has a row of zeros.\n"
    );
    let _ = writeln!(
        md,
        "| # | study | cases computed | reused | case wall s | core-s | share of core-s | \
         mean wall s a case | particle-steps |\n|---|---|---|---|---|---|---|---|---|"
    );
    for c in costs {
        let share = if all.core_seconds > 0.0 {
            format!("{:.1} %", 100.0 * c.core_seconds / all.core_seconds)
        } else {
            "-".into()
        };
        let mean = if c.computed > 0 {
            format!("{:.1}", c.wall_seconds / c.computed as f64)
        } else {
            "-".into()
        };
        let _ = writeln!(
            md,
            "| {} | {} | {} | {} | {:.0} | {:.0} | {share} | {mean} | {:.3e} |",
            c.section,
            c.title,
            c.computed,
            c.reused,
            c.wall_seconds,
            c.core_seconds,
            c.particle_steps
        );
    }
    let _ = writeln!(
        md,
        "| | all | {} | {} | {:.0} | {:.0} | | | {:.3e} |",
        all.computed, all.reused, all.wall_seconds, all.core_seconds, all.particle_steps
    );
}

/// Writes the report.
pub fn run(args: &ReportArgs) -> anyhow::Result<ReportOutcome> {
    let input = &args.input;
    anyhow::ensure!(
        input.is_dir(),
        "{}: no collected studies here (run examples/reproduce.sh first)",
        input.display()
    );
    let md_dir = args
        .out
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .map_or_else(|| PathBuf::from("."), Path::to_path_buf);
    let images = args
        .images
        .clone()
        .unwrap_or_else(|| md_dir.join("reproduction"));
    std::fs::create_dir_all(&images)
        .with_context(|| format!("cannot create {}", images.display()))?;
    std::fs::create_dir_all(&md_dir)
        .with_context(|| format!("cannot create {}", md_dir.display()))?;
    let link = |file: &Path| relative_link(&md_dir, file);

    let run_txt = std::fs::read_to_string(input.join("run.txt")).unwrap_or_default();
    let small = std::fs::read_to_string(input.join("mode")).is_ok_and(|m| m.trim() == "small");

    let mut md = String::new();
    let mut written = Vec::new();
    let mut verdicts = Vec::new();
    let mut summary_rows = Vec::new();
    let mut body = String::new();
    let mut engine_versions = std::collections::BTreeSet::new();
    let mut cases_total = 0usize;
    let mut costs = Vec::new();
    let mut not_paper_size = false;

    for (k, def) in STUDIES.iter().enumerate() {
        let dir = input.join(def.key);
        let prose = def.prose()?;
        let _ = writeln!(body, "## {}. {}\n", section(k), prose.title);
        let _ = writeln!(body, "**The paper.** {}\n", prose.finding);
        let _ = writeln!(
            body,
            "**Setup.** `examples/studies/{}.json`. {}\n",
            def.key, prose.setup
        );
        let study = if dir.join("results.parquet").is_file() {
            Some(
                load_study(&dir)
                    .with_context(|| format!("cannot read the study in {}", dir.display()))?,
            )
        } else {
            None
        };
        if let Some(study) = &study {
            check_metrics(def, study)?;
        }
        let Some(study) = study else {
            let _ = writeln!(
                body,
                "**Verdict: not run.** No results in `{}`.\n",
                dir.display()
            );
            verdicts.push((def.key, Verdict::NotRun));
            costs.push(StudyCost::new(section(k), &prose.title));
            summary_rows.push(format!("| {} | {} | not run | |", section(k), prose.title));
            continue;
        };
        let mut cost = StudyCost::new(section(k), &prose.title);
        for c in study.cases() {
            if let Some(Cell::Str(v)) = c.row.get("engine_version") {
                engine_versions.insert(v.clone());
            }
            cases_total += 1;
            cost.add(c);
            if let Some(s) = &c.scene {
                let paper_size = match s.kind {
                    mudcrack_engine::scene::Kind::Desiccation => {
                        s.sample.length_mm == 90.0 && s.sample.height_mm == 30.0
                    }
                    mudcrack_engine::scene::Kind::TensileTest => {
                        s.tensile.length_mm == 100.0 && s.tensile.width_mm == 50.0
                    }
                };
                not_paper_size |= !paper_size || s.numerics.drying_speedup != 1.0;
            }
        }
        costs.push(cost);
        let seeds: Vec<u64> = study
            .points
            .first()
            .map(|p| p.cases.iter().map(|c| c.seed).collect())
            .unwrap_or_default();
        let total: usize = study.points.iter().map(|p| p.cases.len()).sum();
        let done: usize = study.points.iter().map(|p| p.done()).sum();
        let _ = writeln!(
            body,
            "Sweep \"{}\": {} points x {} seeds ({}), {done} of {total} cases done.\n",
            study.name,
            study.points.len(),
            seeds.len(),
            seeds
                .iter()
                .map(|s| s.to_string())
                .collect::<Vec<_>>()
                .join(", ")
        );
        numbers_table(&mut body, def, &study);

        match def.key {
            "calibration" => {
                for (metric, eq, file, title, ylabel) in [
                    (
                        Metric::Column("metrics.sigma_t_kpa"),
                        PaperEq::Eq13,
                        "calibration_sigma_t.png",
                        "Tensile strength against water content (Fig. 7a)",
                        "sigma_t (kPa)",
                    ),
                    (
                        Metric::Column("metrics.e_mpa"),
                        PaperEq::Eq14,
                        "calibration_e.png",
                        "Elastic modulus against water content (Fig. 7b)",
                        "E (MPa)",
                    ),
                ] {
                    let path = images.join(file);
                    calibration_chart(&study, metric, eq, title, ylabel)?
                        .to_png()
                        .map_err(anyhow::Error::from)
                        .and_then(|b| std::fs::write(&path, b).map_err(anyhow::Error::from))
                        .with_context(|| format!("cannot write {}", path.display()))?;
                    let _ = writeln!(body, "![{title}]({})\n", link(&path));
                    written.push(path);
                }
            }
            _ => {
                if def.key == "baseline" {
                    table2(&mut body, &study);
                    baseline_cracks(&mut body, &study);
                }
                // The radial signature (a)-(c) of every desiccation study, not only the
                // ablation's: the target is judged at the default, but a reader of a
                // study wants to see how its parameter moves the pattern.
                radial_tables(&mut body, &study);
                let path = images.join(format!("{}.png", def.key));
                let rows: Vec<Row> = study
                    .points
                    .iter()
                    .enumerate()
                    .map(|(i, p)| {
                        let title = if def.param.is_some() {
                            format!("({}) {} = {}", letter(i), def.param_label, p.label)
                        } else {
                            format!("({}) {}", letter(i), p.label)
                        };
                        let cells = p
                            .cases
                            .iter()
                            .map(|c| {
                                let pic = c.dir.join("final_cracks.png");
                                let n = c.metric(MAIN).map_or("-".into(), num);
                                (
                                    format!("seed {}: {n} main", c.seed),
                                    pic.is_file().then_some(pic),
                                )
                            })
                            .collect();
                        (title, cells)
                    })
                    .collect();
                let cols = rows
                    .iter()
                    .map(|r| r.1.len())
                    .max()
                    .unwrap_or(1)
                    .clamp(1, 8) as u32;
                composite(&rows, (1800 / cols).min(900), &path)?;
                let _ = writeln!(
                    body,
                    "Final crack patterns, one row per point, one picture per seed (broken bonds \
                     green, main cracks outlined with their angle):\n\n![{} crack patterns]({})\n",
                    prose.title,
                    link(&path)
                );
                written.push(path);
                if let Some(chart) = trend_chart(def, &study) {
                    let path = images.join(format!("{}_trend.png", def.key));
                    std::fs::write(&path, chart.to_png()?)
                        .with_context(|| format!("cannot write {}", path.display()))?;
                    let _ = writeln!(body, "![{} trend]({})\n", prose.title, link(&path));
                    written.push(path);
                }
                // The crack sequence of the first seed (Figs. 8 and 10).
                let seq_point = match def.key {
                    "baseline" => study.points.first(),
                    "side-walls" => study.at(At::Label("bonded")),
                    _ => None,
                };
                if let Some(p) = seq_point
                    && let Some(c) = p.cases.iter().find(|c| c.done())
                    && let Some(path) = sequence(&images, def.key, c)?
                {
                    let _ = writeln!(
                        body,
                        "The sequence of seed {} ({}): crack pattern and force chains (tension \
                         red, compression black) at each snapshot, as in Fig. {}:\n\n![{} sequence]({})\n",
                        c.seed,
                        p.label,
                        if def.key == "baseline" { "8" } else { "10" },
                        prose.title,
                        link(&path)
                    );
                    written.push(path);
                }
            }
        }

        let results: Vec<ClaimResult> = def
            .claims
            .iter()
            .map(|c| {
                evaluate(
                    c,
                    &study,
                    if def.param_label.is_empty() {
                        "point"
                    } else {
                        def.param_label
                    },
                )
            })
            .collect();
        let v = verdict(&results.iter().map(|r| r.level).collect::<Vec<_>>());
        let _ = writeln!(body, "**Verdict: {}.** The claims tested:\n", v.text());
        for r in &results {
            let _ = writeln!(body, "- {}: {}", r.level.text(), r.text);
        }
        let _ = writeln!(body);
        if !prose.reading.is_empty() {
            let _ = writeln!(body, "**Reading.** {}\n", prose.reading);
        }
        let holds = results.iter().filter(|r| r.level == Level::Holds).count();
        let means = results.iter().filter(|r| r.level == Level::Means).count();
        let fails = results.iter().filter(|r| r.level == Level::Fails).count();
        summary_rows.push(format!(
            "| {} | {} | {} | {holds} hold, {means} in the means only, {fails} fail |",
            section(k),
            prose.title,
            v.text()
        ));
        verdicts.push((def.key, v));
    }

    // Header, provenance, summary, then the studies.
    let _ = writeln!(md, "# Reproducing the paper\n");
    let _ = writeln!(
        md,
        "mudcrack against *DEM modeling of soil bottom-initiated radial desiccation cracking \
         phenomenon*: calibration, the baseline and the influencing-factor studies. \
         Made by `mudcrack report` from the results that `examples/reproduce.sh` collected; \
         regenerate it the same way (README, \"Reproducing the paper\").\n"
    );
    if small || not_paper_size {
        let _ = writeln!(
            md,
            "> **Small scenes.** These results come from shrunken scenes (`--small`, or scenes \
             that are not the paper's 90 mm x 30 mm bar and 100 mm x 50 mm specimen, or a \
             faster drying schedule). They test the tooling; their numbers and verdicts say \
             nothing about the paper.\n"
        );
    }
    let _ = writeln!(md, "## Provenance\n");
    let _ = writeln!(md, "- report: `{}`", command_line());
    let _ = writeln!(md, "- report made on: {} ({})", host_name(), machine());
    let _ = writeln!(md, "- report date: {}", date_utc());
    let _ = writeln!(md, "- input: `{}`", input.display());
    for line in run_txt.lines().filter(|l| !l.starts_with("health:")) {
        let _ = writeln!(md, "- cases: {}", line);
    }
    let all = StudyCost::total(&costs);
    let _ = writeln!(
        md,
        "- engine: {}; {cases_total} cases ({} computed), {:.0} s of case wall time \
         in all (of the computed cases; a reused result is not counted)",
        if engine_versions.is_empty() {
            "unknown".to_string()
        } else {
            engine_versions.into_iter().collect::<Vec<_>>().join(", ")
        },
        all.computed,
        all.wall_seconds
    );
    let _ = writeln!(md);
    let _ = writeln!(md, "## Summary\n");
    let _ = writeln!(md, "| # | study | verdict | claims |\n|---|---|---|---|");
    for r in &summary_rows {
        let _ = writeln!(md, "{r}");
    }
    cost_table(&mut md, &costs);
    let _ = writeln!(md, "\n### The verdict rule\n\n{VERDICT_RULE}\n");
    let _ = writeln!(
        md,
        "Numbers are mean +- sample standard deviation over seeds, with the range in \
         brackets; `-` where a metric is undefined (no main crack: no width).\n"
    );
    md.push_str(&body);

    std::fs::write(&args.out, &md)
        .with_context(|| format!("cannot write {}", args.out.display()))?;
    Ok(ReportOutcome {
        markdown: args.out.clone(),
        images: written,
        verdicts,
    })
}

pub(crate) fn command_line() -> String {
    let mut args: Vec<String> = std::env::args().collect();
    if let Some(first) = args.first_mut() {
        // The binary by its name, not the path it happened to be run from.
        if let Some(name) = Path::new(first.as_str()).file_name() {
            *first = name.to_string_lossy().into_owned();
        }
    }
    args.join(" ")
}

pub(crate) fn host_name() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .or_else(|_| std::fs::read_to_string("/etc/hostname"))
        .map(|s| s.trim().to_string())
        .ok()
        .filter(|s| !s.is_empty())
        .or_else(|| std::env::var("HOSTNAME").ok())
        .unwrap_or_else(|| "unknown host".into())
}

pub(crate) fn machine() -> String {
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|t| {
            t.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split_once(':'))
                .map(|(_, v)| v.trim().to_string())
        })
        .unwrap_or_else(|| std::env::consts::ARCH.to_string());
    let cores = std::thread::available_parallelism().map_or(0, |n| n.get());
    format!("{cpu}, {cores} cores, {}", std::env::consts::OS)
}

/// Today in UTC as YYYY-MM-DD HH:MM, or `SOURCE_DATE_EPOCH`'s time when it is set.
pub(crate) fn date_utc() -> String {
    let secs = std::env::var("SOURCE_DATE_EPOCH")
        .ok()
        .and_then(|s| s.trim().parse::<i64>().ok())
        .unwrap_or_else(|| {
            std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0, |d| d.as_secs() as i64)
        });
    let (days, rem) = (secs.div_euclid(86_400), secs.rem_euclid(86_400));
    let (y, m, d) = civil_from_days(days);
    format!(
        "{y:04}-{m:02}-{d:02} {:02}:{:02} UTC",
        rem / 3600,
        rem % 3600 / 60
    )
}

/// Days since 1970-01-01 to (year, month, day), proleptic Gregorian (H. Hinnant's algorithm).
pub(crate) fn civil_from_days(z: i64) -> (i64, u32, u32) {
    let z = z + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let y = yoe + era * 400;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = (doy - (153 * mp + 2) / 5 + 1) as u32;
    let m = if mp < 10 { mp + 3 } else { mp - 9 } as u32;
    (if m <= 2 { y + 1 } else { y }, m, d)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn st(v: &[f64]) -> Option<Stats> {
        Stats::of(v)
    }

    #[test]
    fn stats_are_mean_sample_sd_and_range() {
        let s = Stats::of(&[1.0, 2.0, 3.0, f64::NAN]).unwrap();
        assert_eq!((s.n, s.mean, s.sd, s.min, s.max), (3, 2.0, 1.0, 1.0, 3.0));
        assert!((s.se() - 1.0 / 3f64.sqrt()).abs() < 1e-12);
        assert!(Stats::of(&[4.0]).unwrap().sd.is_nan());
        assert!(Stats::of(&[]).is_none());
    }

    #[test]
    fn a_trend_holds_only_beyond_twice_the_standard_error() {
        // 2, 3, 4 vs 5, 6, 7: difference 3, se of each 1/sqrt 3, of the difference
        // sqrt(2/3) = 0.816; 3 > 1.63: holds.
        assert_eq!(
            less(st(&[2.0, 3.0, 4.0]), st(&[5.0, 6.0, 7.0])),
            Level::Holds
        );
        // 2, 3, 4 vs 3, 4, 5: difference 1 < 1.63: the means only.
        assert_eq!(
            less(st(&[2.0, 3.0, 4.0]), st(&[3.0, 4.0, 5.0])),
            Level::Means
        );
        // Wrong order or equal means fail.
        assert_eq!(
            less(st(&[3.0, 4.0, 5.0]), st(&[2.0, 3.0, 4.0])),
            Level::Fails
        );
        assert_eq!(less(st(&[1.0, 1.0]), st(&[1.0, 1.0])), Level::Fails);
        // No spread at all and a difference: holds (0 cracks in every seed vs 2 in every one).
        assert_eq!(
            less(st(&[0.0, 0.0, 0.0]), st(&[2.0, 2.0, 2.0])),
            Level::Holds
        );
        // One seed cannot show a spread: at best the means.
        assert_eq!(less(st(&[0.0]), st(&[5.0])), Level::Means);
        assert_eq!(less(None, st(&[5.0])), Level::NoData);
    }

    #[test]
    fn zero_positive_same_near_share_and_equation_levels() {
        assert_eq!(zero(&[0.0, 0.0]), Level::Holds);
        assert_eq!(zero(&[0.0, 1.0]), Level::Means);
        assert_eq!(zero(&[0.0, 1.0, 2.0]), Level::Fails);
        assert_eq!(zero(&[]), Level::NoData);
        assert_eq!(positive(&[1.0, 2.0]), Level::Holds);
        assert_eq!(positive(&[0.0, 2.0]), Level::Means);
        assert_eq!(positive(&[0.0, 0.0]), Level::Fails);
        let a = Stats::of(&[2.0, 3.0, 4.0]).unwrap();
        let b = Stats::of(&[3.0, 4.0, 5.0]).unwrap();
        let c = Stats::of(&[7.0, 8.0, 9.0]).unwrap();
        assert_eq!(same(&[a, b]), Level::Holds);
        assert_eq!(same(&[a, b, c]), Level::Fails);
        assert_eq!(same(&[a]), Level::NoData);
        assert_eq!(near(Some(a), 3.5, 1.0), Level::Holds);
        // 4 is outside 3 +- 0.5 but within the seeds' range 2..4.
        assert_eq!(near(Some(a), 4.0, 0.5), Level::Means);
        assert_eq!(near(Some(a), 6.0, 1.0), Level::Fails);
        assert_eq!(share(Some(0.9), 0.9, 0.5), Level::Holds);
        assert_eq!(share(Some(0.6), 0.9, 0.5), Level::Means);
        assert_eq!(share(Some(0.1), 0.9, 0.5), Level::Fails);
        assert_eq!(share(None, 0.9, 0.5), Level::NoData);
        assert_eq!(equation_level(Some(0.05), 0.1, 0.25), Level::Holds);
        assert_eq!(equation_level(Some(0.2), 0.1, 0.25), Level::Means);
        assert_eq!(equation_level(Some(0.3), 0.1, 0.25), Level::Fails);
    }

    #[test]
    fn the_verdict_needs_every_claim_to_hold_and_ignores_claims_without_data() {
        use Level::*;
        assert_eq!(verdict(&[Holds, Holds, NoData]), Verdict::Reproduced);
        assert_eq!(verdict(&[Holds, Means]), Verdict::Partly);
        assert_eq!(verdict(&[Holds, Fails]), Verdict::Partly);
        assert_eq!(verdict(&[Means, Means]), Verdict::Partly);
        assert_eq!(verdict(&[Fails, Fails, NoData]), Verdict::NotReproduced);
        assert_eq!(verdict(&[NoData]), Verdict::NotRun);
        assert_eq!(verdict(&[]), Verdict::NotRun);
    }

    fn crack(x_mm: f64, angle_deg: f64, bottom: bool) -> Crack {
        Crack {
            id: 1,
            initiation_time_s: 0.1,
            initiation_w_pct: 24.5,
            initiation_x_m: x_mm * 1e-3,
            initiation_y_m: 0.0,
            bottom_initiated: bottom,
            angle_deg,
            ends_angle_deg: angle_deg,
            height_fraction: 0.5,
            length_mm: 10.0,
            mean_width_mm: Some(0.05),
            max_width_mm: Some(0.1),
            microcracks: 10,
            tension_breaks: 8,
            shear_breaks: 2,
            bottom_x_m: x_mm * 1e-3,
            bottom_y_m: 0.0,
            top_x_m: x_mm * 1e-3,
            top_y_m: 0.01,
        }
    }

    fn one_point(cracks_by_seed: Vec<Vec<Crack>>) -> StudyData {
        let cases = cracks_by_seed
            .into_iter()
            .enumerate()
            .map(|(k, cracks)| {
                let mut row = BTreeMap::new();
                row.insert("metrics.main_cracks".into(), Cell::Num(cracks.len() as f64));
                CaseData {
                    id: k as i64 + 1,
                    point: 0,
                    replicate: k as i64,
                    seed: k as u64 + 1,
                    status: "done".into(),
                    label: "baseline".into(),
                    scene: Some(Scene::default()),
                    row,
                    cracks,
                    dir: PathBuf::new(),
                }
            })
            .collect();
        StudyData {
            name: "t".into(),
            varied: Vec::new(),
            columns: ["metrics.main_cracks".to_string()].into(),
            points: vec![PointData {
                point: 0,
                label: "baseline".into(),
                cases,
            }],
        }
    }

    /// The paper's pattern on the 90 mm bar: a vertical middle crack, a left crack leaning
    /// left (negative), a right crack leaning right, all from the base.
    fn radial() -> Vec<Crack> {
        vec![
            crack(45.0, 2.0, true),
            crack(10.0, -61.0, true),
            crack(80.0, 57.5, true),
        ]
    }

    /// Its mirror: edge cracks leaning inward, a steep middle one, none from the base.
    fn inward() -> Vec<Crack> {
        vec![
            crack(45.0, 40.0, false),
            crack(10.0, 5.0, false),
            crack(80.0, -5.0, false),
        ]
    }

    #[test]
    fn radial_claims_read_the_side_and_the_lean_of_each_crack() {
        // The paper's pattern on the 90 mm bar: a vertical middle crack, a left crack
        // leaning left (negative), a right crack leaning right, in three seeds.
        let s = one_point(vec![radial(), radial(), radial()]);
        let lean = Claim::EdgeCracksLeanOutward {
            strong: 0.75,
            weak: 0.5,
        };
        assert_eq!(evaluate(&lean, &s, "p").level, Level::Holds);
        assert_eq!(
            evaluate(&Claim::MiddleSteeperThanEdge, &s, "p").level,
            Level::Holds
        );
        let base = Claim::BottomInitiatedShare {
            strong: 0.9,
            weak: 0.5,
        };
        assert_eq!(evaluate(&base, &s, "p").level, Level::Holds);
        let three = Claim::Near {
            metric: MAIN,
            at: At::First,
            target: 3.0,
            tol: 1.0,
        };
        assert_eq!(evaluate(&three, &s, "p").level, Level::Holds);
        // Mirrored (edge cracks leaning inward), steep edges and top-initiated: all fail.
        let s = one_point(vec![inward(), inward()]);
        assert_eq!(evaluate(&lean, &s, "p").level, Level::Fails);
        assert_eq!(
            evaluate(&Claim::MiddleSteeperThanEdge, &s, "p").level,
            Level::Fails
        );
        assert_eq!(evaluate(&base, &s, "p").level, Level::Fails);
        // No cracks at all: nothing to test.
        let s = one_point(vec![vec![], vec![]]);
        assert_eq!(evaluate(&lean, &s, "p").level, Level::NoData);
        assert_eq!(evaluate(&three, &s, "p").level, Level::Fails);
    }

    #[test]
    fn the_radial_targets_hold_on_the_papers_pattern_and_fail_on_its_mirror() {
        let figures = [
            Figure::FromBase,
            Figure::Correlation,
            Figure::OuterOutward,
            Figure::MiddleVertical,
        ];
        let s = one_point(vec![radial(), radial(), radial()]);
        for claim in RADIAL_CLAIMS {
            if let Claim::Radial { figure, .. } = claim {
                assert_eq!(evaluate(claim, &s, "p").level, Level::Holds, "{figure:?}");
            }
        }
        let s = one_point(vec![inward(), inward()]);
        for figure in figures {
            let claim = Claim::Radial {
                figure,
                target: 0.6,
            };
            assert_eq!(evaluate(&claim, &s, "p").level, Level::Fails, "{figure:?}");
        }
        // Half the seeds radial, half mirrored: every share is 50 %, below a 75 % target
        // but with the target inside its interval over seeds.
        let s = one_point(
            (0..10)
                .map(|k| if k % 2 == 0 { radial() } else { inward() })
                .collect(),
        );
        let outer = Claim::Radial {
            figure: Figure::OuterOutward,
            target: 0.75,
        };
        let r = evaluate(&outer, &s, "p");
        assert_eq!(r.level, Level::Means, "{}", r.text);
        // Without cracks there is nothing to test.
        let s = one_point(vec![vec![], vec![]]);
        assert_eq!(evaluate(&outer, &s, "p").level, Level::NoData);
    }

    #[test]
    fn the_radial_tables_name_each_variant_by_its_varied_parameters() {
        let mut s = one_point(vec![vec![crack(45.0, 2.0, true)]; 3]);
        s.varied = vec!["base.layout".into(), "base.gap_ratio".into()];
        for c in &mut s.points[0].cases {
            c.row.insert("base.layout".into(), Cell::Str("row".into()));
            c.row.insert("base.gap_ratio".into(), Cell::Num(0.5));
        }
        let mut out = String::new();
        radial_tables(&mut out, &s);
        assert_eq!(
            out.matches("| layout = row, gap_ratio = 0.5 | 3 | 3 |")
                .count(),
            2
        );
        assert!(out.contains("principal axis") && out.contains("line joining the ends"));
    }

    /// The calibration study with two done cases at one water content: sigma_t and E in
    /// `columns`, with `value` in every row.
    fn calibration_data(columns: &[&str], value: Cell) -> StudyData {
        let cases = (0..2)
            .map(|k| {
                let mut row = BTreeMap::new();
                row.insert("drying.w_initial_pct".into(), Cell::Num(20.0));
                for c in columns {
                    row.insert(c.to_string(), value.clone());
                }
                CaseData {
                    id: k + 1,
                    point: 0,
                    replicate: k,
                    seed: k as u64 + 1,
                    status: "done".into(),
                    label: "20".into(),
                    scene: None,
                    row,
                    cracks: Vec::new(),
                    dir: PathBuf::new(),
                }
            })
            .collect();
        StudyData {
            name: "calibration".into(),
            varied: Vec::new(),
            columns: columns
                .iter()
                .map(|c| c.to_string())
                .chain(["drying.w_initial_pct".to_string()])
                .collect(),
            points: vec![PointData {
                point: 0,
                label: "20".into(),
                cases,
            }],
        }
    }

    #[test]
    fn a_metric_the_cases_table_lacks_fails_the_report_naming_it_and_the_study() {
        let def = STUDIES.iter().find(|d| d.key == "calibration").unwrap();
        // E renamed away in the table: the study's claims on E must not turn "no data".
        let study = calibration_data(&["metrics.sigma_t_kpa"], Cell::Num(50.0));
        let e = check_metrics(def, &study).unwrap_err().to_string();
        assert!(
            e.contains("calibration") && e.contains("`metrics.e_mpa`"),
            "{e}"
        );
        // Both present: no error.
        let both = ["metrics.sigma_t_kpa", "metrics.e_mpa"];
        check_metrics(def, &calibration_data(&both, Cell::Num(50.0))).unwrap();
    }

    #[test]
    fn a_known_metric_without_values_is_no_data() {
        let def = STUDIES.iter().find(|d| d.key == "calibration").unwrap();
        // The columns exist, every value is null (undefined): no data, not an error.
        let study = calibration_data(&["metrics.sigma_t_kpa", "metrics.e_mpa"], Cell::Null);
        check_metrics(def, &study).unwrap();
        let levels: Vec<Level> = def
            .claims
            .iter()
            .map(|c| evaluate(c, &study, "w (%)").level)
            .collect();
        assert!(levels.iter().all(|l| *l == Level::NoData), "{levels:?}");
        assert_eq!(verdict(&levels), Verdict::NotRun);
        // No case done yet: the table has no metric columns at all, which is no error.
        let mut queued = calibration_data(&[], Cell::Null);
        for c in &mut queued.points[0].cases {
            c.status = "queued".into();
        }
        check_metrics(def, &queued).unwrap();
    }

    #[test]
    fn every_study_has_its_prose_and_bad_prose_is_refused() {
        for def in STUDIES {
            let p = def.prose().unwrap();
            assert!(!p.title.is_empty(), "{}", def.key);
            // Paragraph lines are joined with single spaces, as the report prints them.
            for text in [&p.title, &p.finding, &p.setup, &p.reading] {
                assert!(!text.contains('\n') && !text.contains("  "), "{}", def.key);
            }
        }
        let p = Prose::parse("# T\n\n## The paper\n\na\nb\n\nc\n\n## Setup\n\nd\n").unwrap();
        assert_eq!((p.title.as_str(), p.finding.as_str()), ("T", "a b\n\nc"));
        assert_eq!((p.setup.as_str(), p.reading.as_str()), ("d", ""));
        assert!(
            Prose::parse("# T\n## The paper\na\n")
                .unwrap_err()
                .contains("Setup")
        );
        assert!(
            Prose::parse("# T\n## Findings\na\n")
                .unwrap_err()
                .contains("Findings")
        );
        assert!(Prose::parse("a\n# T\n").unwrap_err().contains("outside"));
    }

    #[test]
    fn labels_of_varied_values() {
        assert_eq!(value_label(&serde_json::json!(0.30)), "0.3");
        assert_eq!(value_label(&serde_json::json!(10.0)), "10");
        assert_eq!(value_label(&serde_json::json!(0)), "0");
        assert_eq!(value_label(&serde_json::json!("none")), "none");
        assert_eq!(
            value_label(&serde_json::json!({"bonded": {"bond_factor": 1}})),
            "bonded"
        );
    }

    #[test]
    fn dates_are_civil_utc() {
        assert_eq!(civil_from_days(0), (1970, 1, 1));
        // 2000-03-01 is day 11017; 2024-02-29 is day 19782.
        assert_eq!(civil_from_days(11_017), (2000, 3, 1));
        assert_eq!(civil_from_days(19_782), (2024, 2, 29));
    }

    #[test]
    fn downscaling_averages_the_footprint() {
        let mut src = Pixmap::new(4, 2).unwrap();
        src.fill(Color::WHITE);
        // The left half black: at width 2 the left pixel is black, the right white.
        for y in 0..2 {
            for x in 0..2 {
                let i = 4 * (y * 4 + x);
                src.data_mut()[i..i + 3].copy_from_slice(&[0, 0, 0]);
            }
        }
        let d = downscale(&src, 2);
        assert_eq!((d.width(), d.height()), (2, 1));
        assert_eq!(d.pixel(0, 0).unwrap().red(), 0);
        assert_eq!(d.pixel(1, 0).unwrap().red(), 255);
        // At width 1 the one pixel is mid-grey.
        assert_eq!(downscale(&src, 1).pixel(0, 0).unwrap().red(), 128);
    }
}
