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

use std::collections::{BTreeMap, BTreeSet};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use arrow_array::{Array, BooleanArray, Float64Array, Int64Array, StringArray, UInt64Array};
use mudcrack_engine::Scene;
use mudcrack_engine::cracks::Crack;
use mudcrack_engine::laws::{self, paper_e_mpa, paper_sigma_t_kpa};
use mudcrack_engine::render::draw_text;
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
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

/// A point of a study, named by the label of its varied value (`"0.1"`, `"bonded"`), or the
/// first or last point in the sweep's order.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum At {
    Label(&'static str),
    First,
    Last,
}

/// A per-case quantity.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Metric {
    /// A numeric column of the cases table (`metrics.main_cracks`).
    Column(&'static str),
    /// The highest initiation water content of the case's main cracks (the first one).
    FirstMainCrackW,
    /// Shrinkage of the bottom / top layer at the end, % (minus the layer's strain).
    BottomShrinkagePct,
    TopShrinkagePct,
    /// Mean over the case's main cracks of |angle from vertical|, degrees.
    MeanAbsAngle,
    /// Mean over the case's main cracks of the height reached / thickness.
    MeanHeight,
}

impl Metric {
    /// The column of the cases table the metric is read from; `None` for the metrics of
    /// the case's main cracks (`cracks.json`).
    pub fn column(&self) -> Option<&'static str> {
        match self {
            Metric::Column(c) => Some(c),
            Metric::BottomShrinkagePct => Some("metrics.bottom_strain"),
            Metric::TopShrinkagePct => Some("metrics.top_strain"),
            Metric::FirstMainCrackW | Metric::MeanAbsAngle | Metric::MeanHeight => None,
        }
    }

    fn name(&self) -> &'static str {
        match self {
            Metric::Column(c) => match *c {
                "metrics.main_cracks" => "main cracks",
                "metrics.bottom_initiated_cracks" => "bottom-initiated cracks",
                "metrics.mean_width_mm" => "mean crack width (mm)",
                "metrics.max_width_mm" => "max crack width (mm)",
                "metrics.first_microcrack_w_pct" => "w at first soil-soil break (%)",
                "metrics.first_debonding_w_pct" => "w at first soil-base break (%)",
                "metrics.microcracks" => "soil-soil bonds broken",
                "metrics.debonding" => "soil-base/wall bonds broken",
                "metrics.wall_debonding" => "soil-wall bonds broken",
                "metrics.edge_curling_mm" => "edge curling (mm)",
                "metrics.sigma_t_kpa" => "sigma_t (kPa)",
                "metrics.e_mpa" => "E (MPa)",
                other => other,
            },
            Metric::FirstMainCrackW => "w at first main crack (%)",
            Metric::BottomShrinkagePct => "bottom shrinkage (%)",
            Metric::TopShrinkagePct => "top shrinkage (%)",
            Metric::MeanAbsAngle => "mean abs(angle) (deg)",
            Metric::MeanHeight => "crack height / thickness",
        }
    }
}

/// One statement of the paper that the data can test.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Claim {
    /// The metric is smaller at `lo` than at `hi`.
    Less { metric: Metric, lo: At, hi: At },
    /// The metric is zero at a point (no cracks).
    Zero { metric: Metric, at: At },
    /// The metric is above zero at a point.
    Positive { metric: Metric, at: At },
    /// The metric does not depend on the varied parameter.
    Same { metric: Metric },
    /// The metric's mean at a point is `target` within `tol`.
    Near {
        metric: Metric,
        at: At,
        target: f64,
        tol: f64,
    },
    /// Pooled over every seed's main cracks at the first point: the share that starts at
    /// the base.
    BottomInitiatedShare { strong: f64, weak: f64 },
    /// ... the share of edge cracks (lower end in the outer thirds) that lean outward
    /// (left ones to the left, right ones to the right) by at least 10 degrees.
    EdgeCracksLeanOutward { strong: f64, weak: f64 },
    /// ... middle-third cracks are closer to vertical than edge cracks (mean |angle|).
    MiddleSteeperThanEdge,
    /// A figure of the radial signature at the first point (`radial`, angles read along the
    /// principal axis) is at least `target`, with its 95 % seed-bootstrap interval.
    Radial { figure: Figure, target: f64 },
    /// The mean of the metric at every point is within `strong` (holds) or `weak` (means)
    /// relative error of the paper's equation (`Eq13`: sigma_t, `Eq14`: E).
    MatchesEquation {
        metric: Metric,
        eq: PaperEq,
        strong: f64,
        weak: f64,
    },
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PaperEq {
    Eq13,
    Eq14,
}

impl std::fmt::Display for PaperEq {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            PaperEq::Eq13 => "Eq. 13",
            PaperEq::Eq14 => "Eq. 14",
        })
    }
}

impl PaperEq {
    fn eval(&self, w: f64) -> f64 {
        match self {
            PaperEq::Eq13 => paper_sigma_t_kpa(w),
            PaperEq::Eq14 => paper_e_mpa(w),
        }
    }
}

/// What the paper says about one study, and what the report tests.
#[derive(Debug, Clone)]
pub struct StudyDef {
    /// The study's file name in `examples/studies/` and directory in the collected output.
    pub key: &'static str,
    /// The study's prose, `examples/studies/<key>.md` (see [`Prose`]).
    pub prose: &'static str,
    /// The varied parameter, by dotted name, and how to show its value.
    pub param: Option<&'static str>,
    pub param_label: &'static str,
    pub claims: &'static [Claim],
    /// Columns of the numbers table.
    pub columns: &'static [Metric],
}

/// The prose of a study, from `examples/studies/<key>.md`: the title as the level-1 heading,
/// then the sections `## The paper` (the paper's finding, in the report's words), `## Setup`
/// (what mudcrack holds fixed or chose where the paper is silent) and, where there is
/// something to add to the claims, `## Reading` (what the results say where they disagree
/// with the paper, and the likely cause; written after reading them, and so that it quotes
/// no numbers that a re-run would change). A paragraph's lines are joined by spaces.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Prose {
    pub title: String,
    pub finding: String,
    pub setup: String,
    pub reading: String,
}

impl Prose {
    pub fn parse(md: &str) -> Result<Prose, String> {
        let mut prose = Prose::default();
        let mut section: Option<&mut String> = None;
        let mut blank = true;
        for line in md.lines().map(str::trim_end) {
            if let Some(title) = line.strip_prefix("# ") {
                if !prose.title.is_empty() {
                    return Err("a second title".into());
                }
                prose.title = title.trim().to_string();
                continue;
            }
            if let Some(head) = line.strip_prefix("## ") {
                section = Some(match head.trim() {
                    "The paper" => &mut prose.finding,
                    "Setup" => &mut prose.setup,
                    "Reading" => &mut prose.reading,
                    other => return Err(format!("an unknown section \"{other}\"")),
                });
                blank = true;
                continue;
            }
            if line.is_empty() {
                blank = true;
                continue;
            }
            let Some(text) = section.as_deref_mut() else {
                return Err(format!("text outside a section: \"{line}\""));
            };
            if !text.is_empty() {
                text.push_str(if blank { "\n\n" } else { " " });
            }
            text.push_str(line.trim_start());
            blank = false;
        }
        for (name, text) in [
            ("the title", &prose.title),
            ("## The paper", &prose.finding),
            ("## Setup", &prose.setup),
        ] {
            if text.is_empty() {
                return Err(format!("no {name}"));
            }
        }
        Ok(prose)
    }
}

impl StudyDef {
    /// The study's prose (a study's Markdown that does not parse fails the report).
    pub fn prose(&self) -> anyhow::Result<Prose> {
        Prose::parse(self.prose)
            .map_err(|e| anyhow::anyhow!("examples/studies/{}.md: {e}", self.key))
    }
}

/// The prose of a study, compiled in so that `mudcrack report` runs from any directory.
macro_rules! prose {
    ($key:literal) => {
        include_str!(concat!("../../examples/studies/", $key, ".md"))
    };
}

const CRACK_COLUMNS: &[Metric] = &[
    Metric::Column("metrics.main_cracks"),
    Metric::Column("metrics.bottom_initiated_cracks"),
    Metric::Column("metrics.first_microcrack_w_pct"),
    Metric::FirstMainCrackW,
    Metric::MeanAbsAngle,
    Metric::Column("metrics.mean_width_mm"),
    Metric::Column("metrics.microcracks"),
    Metric::Column("metrics.debonding"),
];

const MAIN: Metric = Metric::Column("metrics.main_cracks");

/// The baseline's three main cracks (Fig. 11), the first at w = 24.5 % (Fig. 8).
const PAPER_MAIN_CRACKS: Claim = Claim::Near {
    metric: MAIN,
    at: At::First,
    target: 3.0,
    tol: 1.0,
};
const PAPER_FIRST_MAIN_CRACK_W: Claim = Claim::Near {
    metric: Metric::FirstMainCrackW,
    at: At::First,
    target: 24.5,
    tol: 0.5,
};

/// What the baseline (Figs. 8-11) is tested for: the paper's radial pattern from the base,
/// about three main cracks, the first at w = 24.5 %, both ends curling up.
const BASELINE_CLAIMS: &[Claim] = &[
    Claim::BottomInitiatedShare {
        strong: 0.9,
        weak: 0.5,
    },
    Claim::EdgeCracksLeanOutward {
        strong: 0.75,
        weak: 0.5,
    },
    Claim::MiddleSteeperThanEdge,
    PAPER_MAIN_CRACKS,
    PAPER_FIRST_MAIN_CRACK_W,
    Claim::Positive {
        metric: Metric::Column("metrics.edge_curling_mm"),
        at: At::First,
    },
];

const BASELINE_COLUMNS: &[Metric] = &[
    Metric::Column("metrics.main_cracks"),
    Metric::Column("metrics.bottom_initiated_cracks"),
    Metric::Column("metrics.first_microcrack_w_pct"),
    Metric::FirstMainCrackW,
    Metric::MeanAbsAngle,
    Metric::MeanHeight,
    Metric::Column("metrics.mean_width_mm"),
    Metric::Column("metrics.microcracks"),
    Metric::Column("metrics.debonding"),
    Metric::Column("metrics.edge_curling_mm"),
];

/// The paper's eight studies, in the report's order; one that shows both sides of a choice
/// the paper leaves open; the baseline again on bond laws calibrated to Eqs. 13-14; and the
/// ablation over the base that asks what the radial pattern of Fig. 11 needs.
pub const STUDIES: &[StudyDef] = &[
    StudyDef {
        key: "calibration",
        prose: prose!("calibration"),
        param: Some("drying.w_initial_pct"),
        param_label: "w (%)",
        claims: &[
            Claim::MatchesEquation {
                metric: Metric::Column("metrics.sigma_t_kpa"),
                eq: PaperEq::Eq13,
                strong: 0.10,
                weak: 0.25,
            },
            Claim::MatchesEquation {
                metric: Metric::Column("metrics.e_mpa"),
                eq: PaperEq::Eq14,
                strong: 0.10,
                weak: 0.25,
            },
            Claim::Less {
                metric: Metric::Column("metrics.sigma_t_kpa"),
                lo: At::Last,
                hi: At::First,
            },
            Claim::Less {
                metric: Metric::Column("metrics.e_mpa"),
                lo: At::Last,
                hi: At::First,
            },
        ],
        columns: &[
            Metric::Column("metrics.sigma_t_kpa"),
            Metric::Column("metrics.e_mpa"),
        ],
    },
    StudyDef {
        key: "baseline",
        prose: prose!("baseline"),
        param: None,
        param_label: "",
        claims: BASELINE_CLAIMS,
        columns: BASELINE_COLUMNS,
    },
    StudyDef {
        key: "basal-radius",
        prose: prose!("basal-radius"),
        param: Some("base.particle_radius_mm"),
        param_label: "rb (mm)",
        claims: &[
            Claim::Zero {
                metric: MAIN,
                at: At::Label("0"),
            },
            Claim::Less {
                metric: MAIN,
                lo: At::Label("0"),
                hi: At::Label("0.1"),
            },
            Claim::Less {
                metric: MAIN,
                lo: At::Label("0.1"),
                hi: At::Label("0.3"),
            },
            Claim::Less {
                metric: MAIN,
                lo: At::Label("0.5"),
                hi: At::Label("0.3"),
            },
        ],
        columns: CRACK_COLUMNS,
    },
    StudyDef {
        key: "interfacial-friction",
        prose: prose!("interfacial-friction"),
        param: Some("base.friction"),
        param_label: "base friction",
        claims: &[Claim::Same { metric: MAIN }],
        columns: CRACK_COLUMNS,
    },
    StudyDef {
        key: "bond-factor",
        prose: prose!("bond-factor"),
        param: Some("base.bond_factor"),
        param_label: "d",
        claims: &[
            Claim::Zero {
                metric: MAIN,
                at: At::Label("0.1"),
            },
            Claim::Less {
                metric: MAIN,
                lo: At::Label("0.1"),
                hi: At::Label("1"),
            },
            Claim::Less {
                metric: MAIN,
                lo: At::Label("0.1"),
                hi: At::Label("10"),
            },
            Claim::Less {
                metric: Metric::Column("metrics.debonding"),
                lo: At::Label("10"),
                hi: At::Label("0.1"),
            },
            Claim::Less {
                metric: Metric::Column("metrics.first_debonding_w_pct"),
                lo: At::Label("10"),
                hi: At::Label("0.1"),
            },
        ],
        columns: &[
            Metric::Column("metrics.main_cracks"),
            Metric::Column("metrics.bottom_initiated_cracks"),
            Metric::Column("metrics.first_microcrack_w_pct"),
            Metric::Column("metrics.first_debonding_w_pct"),
            Metric::Column("metrics.mean_width_mm"),
            Metric::Column("metrics.microcracks"),
            Metric::Column("metrics.debonding"),
        ],
    },
    StudyDef {
        key: "side-walls",
        prose: prose!("side-walls"),
        param: Some("walls.side"),
        param_label: "side walls",
        claims: &[
            Claim::Positive {
                metric: Metric::Column("metrics.wall_debonding"),
                at: At::Label("bonded"),
            },
            Claim::Positive {
                metric: Metric::Column("metrics.bottom_initiated_cracks"),
                at: At::Label("bonded"),
            },
        ],
        columns: &[
            Metric::Column("metrics.main_cracks"),
            Metric::Column("metrics.bottom_initiated_cracks"),
            Metric::Column("metrics.first_microcrack_w_pct"),
            Metric::FirstMainCrackW,
            Metric::MeanAbsAngle,
            Metric::Column("metrics.microcracks"),
            Metric::Column("metrics.wall_debonding"),
            Metric::Column("metrics.debonding"),
        ],
    },
    StudyDef {
        key: "evaporation-gradient",
        prose: prose!("evaporation-gradient"),
        param: Some("drying.evaporation_gradient"),
        param_label: "gradient g",
        claims: &[
            Claim::Less {
                metric: MAIN,
                lo: At::Label("0.15"),
                hi: At::Label("0"),
            },
            Claim::Less {
                metric: MAIN,
                lo: At::Label("0.3"),
                hi: At::Label("0.15"),
            },
            Claim::Less {
                metric: Metric::BottomShrinkagePct,
                lo: At::Label("0.15"),
                hi: At::Label("0"),
            },
            Claim::Less {
                metric: Metric::BottomShrinkagePct,
                lo: At::Label("0.3"),
                hi: At::Label("0"),
            },
        ],
        columns: &[
            Metric::Column("metrics.main_cracks"),
            Metric::Column("metrics.bottom_initiated_cracks"),
            Metric::BottomShrinkagePct,
            Metric::TopShrinkagePct,
            Metric::MeanHeight,
            Metric::Column("metrics.mean_width_mm"),
            Metric::Column("metrics.microcracks"),
            Metric::Column("metrics.debonding"),
        ],
    },
    StudyDef {
        key: "shrinkage-alpha",
        prose: prose!("shrinkage-alpha"),
        param: Some("drying.alpha"),
        param_label: "alpha",
        claims: &[
            Claim::Less {
                metric: MAIN,
                lo: At::Label("0.065"),
                hi: At::Label("0.085"),
            },
            Claim::Less {
                metric: MAIN,
                lo: At::Label("0.085"),
                hi: At::Label("0.105"),
            },
            Claim::Less {
                metric: Metric::Column("metrics.mean_width_mm"),
                lo: At::Label("0.065"),
                hi: At::Label("0.085"),
            },
            Claim::Less {
                metric: Metric::Column("metrics.mean_width_mm"),
                lo: At::Label("0.085"),
                hi: At::Label("0.105"),
            },
            Claim::Less {
                metric: Metric::MeanHeight,
                lo: At::Label("0.065"),
                hi: At::Label("0.105"),
            },
        ],
        columns: &[
            Metric::Column("metrics.main_cracks"),
            Metric::Column("metrics.bottom_initiated_cracks"),
            Metric::Column("metrics.first_microcrack_w_pct"),
            Metric::FirstMainCrackW,
            Metric::MeanAbsAngle,
            Metric::Column("metrics.mean_width_mm"),
            Metric::MeanHeight,
            Metric::Column("metrics.microcracks"),
            Metric::Column("metrics.debonding"),
        ],
    },
    StudyDef {
        key: "flat-base",
        prose: prose!("flat-base"),
        param: Some("base.bond_factor"),
        param_label: "d at rb = 0",
        claims: &[
            Claim::Zero {
                metric: MAIN,
                at: At::Label("1"),
            },
            Claim::Zero {
                metric: MAIN,
                at: At::Label("0"),
            },
        ],
        columns: &[
            Metric::Column("metrics.main_cracks"),
            Metric::Column("metrics.bottom_initiated_cracks"),
            Metric::Column("metrics.first_microcrack_w_pct"),
            Metric::Column("metrics.mean_width_mm"),
            Metric::Column("metrics.microcracks"),
            Metric::Column("metrics.debonding"),
        ],
    },
    StudyDef {
        key: "baseline-calibrated",
        prose: prose!("baseline-calibrated"),
        param: None,
        param_label: "",
        claims: BASELINE_CLAIMS,
        columns: BASELINE_COLUMNS,
    },
    StudyDef {
        key: "radial-ablation",
        prose: prose!("radial-ablation"),
        param: None,
        param_label: "",
        claims: RADIAL_CLAIMS,
        columns: BASELINE_COLUMNS,
    },
];

/// The radial-cracks target, tested at the ablation's first point (today's default scene):
/// (a) 90 % of the main cracks from the base; (b) a correlation of angle with position of at
/// least 0.6 (its interval above 0), 75 % of the outer quarters' cracks leaning outward by
/// 20 deg, 75 % of the middle half's within 15 deg of vertical; (c) 3 +- 1 main cracks a
/// seed, the first at w = 24.5 +- 0.5 % (the paper's Fig. 11 and Table 2).
const RADIAL_CLAIMS: &[Claim] = &[
    Claim::Radial {
        figure: Figure::FromBase,
        target: 0.9,
    },
    Claim::Radial {
        figure: Figure::Correlation,
        target: 0.6,
    },
    Claim::Radial {
        figure: Figure::OuterOutward,
        target: 0.75,
    },
    Claim::Radial {
        figure: Figure::MiddleVertical,
        target: 0.75,
    },
    PAPER_MAIN_CRACKS,
    PAPER_FIRST_MAIN_CRACK_W,
];

// ---------------------------------------------------------------------------------------
// Statistics and the verdict rule.

/// Mean, sample standard deviation and range of one quantity over seeds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stats {
    pub n: usize,
    pub mean: f64,
    /// Sample standard deviation (n - 1); NaN for a single value.
    pub sd: f64,
    pub min: f64,
    pub max: f64,
}

impl Stats {
    /// Statistics of the finite values; `None` when there are none.
    pub fn of(values: &[f64]) -> Option<Stats> {
        let v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
        if v.is_empty() {
            return None;
        }
        let n = v.len();
        let mean = v.iter().sum::<f64>() / n as f64;
        let sd = if n > 1 {
            (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64).sqrt()
        } else {
            f64::NAN
        };
        let min = v.iter().copied().fold(f64::INFINITY, f64::min);
        let max = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        Some(Stats {
            n,
            mean,
            sd,
            min,
            max,
        })
    }

    /// Standard error of the mean (NaN for a single value).
    pub fn se(&self) -> f64 {
        self.sd / (self.n as f64).sqrt()
    }
}

/// How far the data support one claim.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Level {
    /// Beyond the seed noise (the rule of each claim kind in [`verdict`]).
    Holds,
    /// In the means (or the majority of seeds) only.
    Means,
    Fails,
    /// Too few finished cases to tell.
    NoData,
}

impl Level {
    fn text(&self) -> &'static str {
        match self {
            Level::Holds => "holds",
            Level::Means => "in the means only",
            Level::Fails => "fails",
            Level::NoData => "no data",
        }
    }
}

/// A study's verdict.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    Reproduced,
    Partly,
    NotReproduced,
    NotRun,
}

impl Verdict {
    pub fn text(&self) -> &'static str {
        match self {
            Verdict::Reproduced => "reproduced",
            Verdict::Partly => "partly reproduced",
            Verdict::NotReproduced => "not reproduced",
            Verdict::NotRun => "not run",
        }
    }
}

/// The rule, as printed in the report.
pub const VERDICT_RULE: &str = "Each study's verdict is computed from the claims listed \
under it, each tested on the seeds' values:\n\
\n\
- *a < b* (a trend): **holds** when the difference of the means exceeds twice its standard \
error, 2 sqrt(se_a^2 + se_b^2) with se = sd / sqrt(n) over seeds (both points need at least \
two seeds; equal constant values count as no difference); **in the means only** when the \
means are in the stated order but closer than that; else **fails**.\n\
- *zero at a point* (no crack): **holds** when every seed gives 0, **in the means only** when \
at least half do, else **fails**. *Above zero* is the mirror image (every seed above 0; the \
mean above 0).\n\
- *no effect*: **holds** when no two points differ by more than twice the standard error of \
their difference, else **fails** (an effect smaller than that goes unseen with this many \
seeds: the table gives the spread).\n\
- *near a paper value*: **holds** when the mean is within the stated tolerance, **in the \
means only** when the paper's value lies within the seeds' range, else **fails**.\n\
- *a share of cracks* (pooled over seeds): **holds** at or above the first threshold, \
**in the means only** at or above the second, else **fails**.\n\
- *a figure of the radial signature* (the radial ablation's first point: cracks pooled over \
seeds, a 95 % percentile bootstrap over seeds): **holds** when the figure reaches its target \
(the correlation also with its interval above 0), **in the means only** when the interval \
reaches the target, else **fails**; **no data** when fewer than half the resamples define the \
figure (no crack where it counts).\n\
- *matches an equation* (calibration): **holds** when the mean at every water content is \
within 10 % of the paper's Eq. 13 or 14, **in the means only** within 25 %, else **fails**.\n\
\n\
A study is **reproduced** when every testable claim holds, **not reproduced** when every \
one fails, and **partly reproduced** otherwise; claims without data are left out (all \
without data: not run).";

/// `a < b` between two points' statistics.
pub fn less(a: Option<Stats>, b: Option<Stats>) -> Level {
    let (Some(a), Some(b)) = (a, b) else {
        return Level::NoData;
    };
    let diff = b.mean - a.mean;
    if diff <= 0.0 {
        return Level::Fails;
    }
    if a.n < 2 || b.n < 2 {
        return Level::Means;
    }
    let s = (a.se().powi(2) + b.se().powi(2)).sqrt();
    if diff > 2.0 * s {
        Level::Holds
    } else {
        Level::Means
    }
}

/// The values at a point are all zero.
pub fn zero(values: &[f64]) -> Level {
    if values.is_empty() {
        return Level::NoData;
    }
    let zeros = values.iter().filter(|v| **v == 0.0).count();
    if zeros == values.len() {
        Level::Holds
    } else if 2 * zeros >= values.len() {
        Level::Means
    } else {
        Level::Fails
    }
}

/// The values at a point are all above zero.
pub fn positive(values: &[f64]) -> Level {
    if values.is_empty() {
        return Level::NoData;
    }
    if values.iter().all(|v| *v > 0.0) {
        Level::Holds
    } else if values.iter().sum::<f64>() / values.len() as f64 > 0.0 {
        Level::Means
    } else {
        Level::Fails
    }
}

/// No two points differ beyond twice the standard error of their difference.
pub fn same(points: &[Stats]) -> Level {
    if points.len() < 2 || points.iter().any(|p| p.n < 2) {
        return Level::NoData;
    }
    for (i, a) in points.iter().enumerate() {
        for b in &points[i + 1..] {
            let s = (a.se().powi(2) + b.se().powi(2)).sqrt();
            if (b.mean - a.mean).abs() > 2.0 * s {
                return Level::Fails;
            }
        }
    }
    Level::Holds
}

/// The mean is within `tol` of `target`; else the target within the seeds' range.
pub fn near(s: Option<Stats>, target: f64, tol: f64) -> Level {
    let Some(s) = s else { return Level::NoData };
    if (s.mean - target).abs() <= tol {
        Level::Holds
    } else if s.min <= target && target <= s.max {
        Level::Means
    } else {
        Level::Fails
    }
}

/// A share against two thresholds; `None` (nothing to share) is no data.
pub fn share(f: Option<f64>, strong: f64, weak: f64) -> Level {
    match f {
        None => Level::NoData,
        Some(f) if f >= strong => Level::Holds,
        Some(f) if f >= weak => Level::Means,
        Some(_) => Level::Fails,
    }
}

/// The largest relative error of the means against the paper's values.
pub fn equation_level(max_rel_err: Option<f64>, strong: f64, weak: f64) -> Level {
    match max_rel_err {
        None => Level::NoData,
        Some(e) if e <= strong => Level::Holds,
        Some(e) if e <= weak => Level::Means,
        Some(_) => Level::Fails,
    }
}

/// A study's verdict from its claims' levels.
pub fn verdict(levels: &[Level]) -> Verdict {
    let tested: Vec<Level> = levels
        .iter()
        .copied()
        .filter(|l| *l != Level::NoData)
        .collect();
    if tested.is_empty() {
        Verdict::NotRun
    } else if tested.iter().all(|l| *l == Level::Holds) {
        Verdict::Reproduced
    } else if tested.iter().all(|l| *l == Level::Fails) {
        Verdict::NotReproduced
    } else {
        Verdict::Partly
    }
}

// ---------------------------------------------------------------------------------------
// The collected data.

/// One cell of the cases table.
#[derive(Debug, Clone, PartialEq)]
pub enum Cell {
    Null,
    Num(f64),
    Bool(bool),
    Str(String),
}

/// One case: its row of the cases table, its scene, its main cracks and its directory.
#[derive(Debug, Clone)]
pub struct CaseData {
    pub id: i64,
    pub point: i64,
    pub replicate: i64,
    pub seed: u64,
    pub status: String,
    pub label: String,
    pub scene: Option<Scene>,
    pub row: BTreeMap<String, Cell>,
    pub cracks: Vec<Crack>,
    pub dir: PathBuf,
}

impl CaseData {
    fn done(&self) -> bool {
        self.status == "done"
    }

    fn num(&self, col: &str) -> Option<f64> {
        match self.row.get(col) {
            Some(Cell::Num(v)) if v.is_finite() => Some(*v),
            _ => None,
        }
    }

    /// The value of a metric for this case (`None` when undefined or the case not done).
    pub fn metric(&self, m: Metric) -> Option<f64> {
        if !self.done() {
            return None;
        }
        let mean = |f: &dyn Fn(&Crack) -> f64| {
            (!self.cracks.is_empty())
                .then(|| self.cracks.iter().map(f).sum::<f64>() / self.cracks.len() as f64)
        };
        match m {
            Metric::Column(c) => self.num(c),
            Metric::FirstMainCrackW => self
                .cracks
                .iter()
                .map(|c| c.initiation_w_pct)
                .reduce(f64::max),
            Metric::BottomShrinkagePct | Metric::TopShrinkagePct => {
                m.column().and_then(|c| self.num(c)).map(|s| -100.0 * s)
            }
            Metric::MeanAbsAngle => mean(&|c| c.angle_deg.abs()),
            Metric::MeanHeight => mean(&|c| c.height_fraction),
        }
    }
}

/// The cases of one point of a study, by replicate.
#[derive(Debug, Clone)]
pub struct PointData {
    pub point: i64,
    pub label: String,
    pub cases: Vec<CaseData>,
}

impl PointData {
    pub fn values(&self, m: Metric) -> Vec<f64> {
        self.cases.iter().filter_map(|c| c.metric(m)).collect()
    }

    pub fn stats(&self, m: Metric) -> Option<Stats> {
        Stats::of(&self.values(m))
    }

    fn done(&self) -> usize {
        self.cases.iter().filter(|c| c.done()).count()
    }
}

/// A collected study.
#[derive(Debug, Clone)]
pub struct StudyData {
    pub name: String,
    /// The parameters the sweep varies, by dotted name (`sweep.json`'s `varied`).
    pub varied: Vec<String>,
    /// The columns of the cases table.
    pub columns: BTreeSet<String>,
    pub points: Vec<PointData>,
}

impl StudyData {
    fn at(&self, at: At) -> Option<&PointData> {
        match at {
            At::First => self.points.first(),
            At::Last => self.points.last(),
            At::Label(l) => self.points.iter().find(|p| p.label == l),
        }
    }

    fn cases(&self) -> impl Iterator<Item = &CaseData> {
        self.points.iter().flat_map(|p| p.cases.iter())
    }
}

/// The label of a varied value: numbers as Rust prints them (0.1, 10), strings as they are,
/// an enum object by its variant (`{"bonded": {...}}` -> `bonded`).
pub fn value_label(v: &Value) -> String {
    match v {
        // Rounded to 12 significant digits, so a computed 18.849999999999998 reads 18.85.
        Value::Number(n) => n.as_f64().map_or_else(
            || n.to_string(),
            |f| format!("{}", format!("{f:.11e}").parse::<f64>().unwrap_or(f)),
        ),
        Value::String(s) => s.clone(),
        Value::Object(o) if o.len() == 1 => o.keys().next().cloned().unwrap_or_default(),
        Value::Null => "default".into(),
        other => other.to_string(),
    }
}

fn read_json(path: &Path) -> anyhow::Result<Value> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    serde_json::from_str(&text).with_context(|| format!("{} is not JSON", path.display()))
}

/// A cases table (any Parquet file of flat columns): its columns, and its rows by column
/// name.
#[derive(Debug, Clone, Default)]
pub struct Table {
    pub columns: BTreeSet<String>,
    pub rows: Vec<BTreeMap<String, Cell>>,
}

/// Reads a cases table.
pub fn read_parquet(path: &Path) -> anyhow::Result<Table> {
    let file =
        std::fs::File::open(path).with_context(|| format!("cannot open {}", path.display()))?;
    let builder = ParquetRecordBatchReaderBuilder::try_new(file)
        .with_context(|| format!("{} is not a Parquet file", path.display()))?;
    // From the schema, so that a table without rows has its columns too.
    let columns = builder
        .schema()
        .fields()
        .iter()
        .map(|f| f.name().clone())
        .collect();
    let reader = builder
        .build()
        .with_context(|| format!("{} is not a Parquet file", path.display()))?;
    let mut rows = Vec::new();
    for batch in reader {
        let b = batch.with_context(|| format!("cannot read {}", path.display()))?;
        let schema = b.schema();
        let mut out = vec![BTreeMap::new(); b.num_rows()];
        for (i, field) in schema.fields().iter().enumerate() {
            let col = b.column(i);
            for (r, row) in out.iter_mut().enumerate() {
                row.insert(field.name().clone(), cell(col.as_ref(), r));
            }
        }
        rows.extend(out);
    }
    Ok(Table { columns, rows })
}

fn cell(a: &dyn Array, r: usize) -> Cell {
    if a.is_null(r) {
        return Cell::Null;
    }
    let any = a.as_any();
    if let Some(x) = any.downcast_ref::<Float64Array>() {
        Cell::Num(x.value(r))
    } else if let Some(x) = any.downcast_ref::<Int64Array>() {
        Cell::Num(x.value(r) as f64)
    } else if let Some(x) = any.downcast_ref::<UInt64Array>() {
        Cell::Num(x.value(r) as f64)
    } else if let Some(x) = any.downcast_ref::<BooleanArray>() {
        Cell::Bool(x.value(r))
    } else if let Some(x) = any.downcast_ref::<StringArray>() {
        Cell::Str(x.value(r).to_string())
    } else {
        Cell::Null
    }
}

/// Reads one collected study directory.
pub fn load_study(dir: &Path) -> anyhow::Result<StudyData> {
    let sweep = read_json(&dir.join("sweep.json")).unwrap_or(Value::Null);
    let table = read_parquet(&dir.join("results.parquet"))?;
    let mut by_point: BTreeMap<i64, PointData> = BTreeMap::new();
    for row in table.rows {
        let id = match row.get("case_id") {
            Some(Cell::Num(v)) => *v as i64,
            _ => bail!("{}: a row without case_id", dir.display()),
        };
        let case_dir = dir.join("cases").join(id.to_string());
        let case = read_json(&case_dir.join("case.json")).unwrap_or(Value::Null);
        let label = match &case["params"] {
            Value::Object(o) if !o.is_empty() => {
                o.values().map(value_label).collect::<Vec<_>>().join(", ")
            }
            _ => "baseline".to_string(),
        };
        let scene = Scene::from_value(case["scene"].clone()).ok();
        let cracks: Vec<Crack> = std::fs::read_to_string(case_dir.join("cracks.json"))
            .ok()
            .and_then(|t| serde_json::from_str(&t).ok())
            .unwrap_or_default();
        let int = |k: &str| match row.get(k) {
            Some(Cell::Num(v)) => *v as i64,
            _ => 0,
        };
        let status = match row.get("status") {
            Some(Cell::Str(s)) => s.clone(),
            _ => "unknown".into(),
        };
        let c = CaseData {
            id,
            point: int("point"),
            replicate: int("replicate"),
            seed: int("seed") as u64,
            status,
            label: label.clone(),
            scene,
            row,
            cracks,
            dir: case_dir,
        };
        by_point
            .entry(c.point)
            .or_insert_with(|| PointData {
                point: c.point,
                label,
                cases: Vec::new(),
            })
            .cases
            .push(c);
    }
    let mut points: Vec<PointData> = by_point.into_values().collect();
    for p in &mut points {
        p.cases.sort_by_key(|c| (c.replicate, c.id));
    }
    Ok(StudyData {
        name: sweep["name"].as_str().unwrap_or_default().to_string(),
        varied: sweep["varied"]
            .as_array()
            .map(|v| {
                v.iter()
                    .filter_map(|k| k.as_str().map(String::from))
                    .collect()
            })
            .unwrap_or_default(),
        columns: table.columns,
        points,
    })
}

// ---------------------------------------------------------------------------------------
// Claims against data.

impl Claim {
    /// The per-case metric the claim tests; `None` for the claims on pooled cracks.
    pub fn metric(&self) -> Option<Metric> {
        match *self {
            Claim::Less { metric, .. }
            | Claim::Zero { metric, .. }
            | Claim::Positive { metric, .. }
            | Claim::Same { metric }
            | Claim::Near { metric, .. }
            | Claim::MatchesEquation { metric, .. } => Some(metric),
            Claim::BottomInitiatedShare { .. }
            | Claim::EdgeCracksLeanOutward { .. }
            | Claim::MiddleSteeperThanEdge
            | Claim::Radial { .. } => None,
        }
    }
}

/// Fails when a metric that a study's claims or numbers table name is not a column of its
/// cases table. Metrics are named by string; a name the table lacks (a metric renamed in the
/// engine, a typo) would read as "no data" in every case, and the verdict leaves claims
/// without data out: a study could turn "reproduced" by losing its failing claim. Before
/// any case is done the table has no metric columns at all, and there the claims are "no
/// data" as they should be.
pub fn check_metrics(def: &StudyDef, study: &StudyData) -> anyhow::Result<()> {
    if !study.cases().any(CaseData::done) {
        return Ok(());
    }
    let named = def
        .claims
        .iter()
        .filter_map(Claim::metric)
        .chain(def.columns.iter().copied());
    for column in named.filter_map(|m| m.column()) {
        if !study.columns.contains(column) {
            bail!(
                "study {}: its cases table (results.parquet) has no metric `{column}`; \
                 a renamed metric must be renamed in the study's claims and columns too",
                def.key
            );
        }
    }
    Ok(())
}

/// A claim's outcome with the numbers behind it.
#[derive(Debug, Clone, PartialEq)]
pub struct ClaimResult {
    pub level: Level,
    pub text: String,
}

fn fmt_stats(s: Option<Stats>) -> String {
    match s {
        None => "no value".into(),
        Some(s) if s.n < 2 => format!("{} (1 seed)", num(s.mean)),
        Some(s) => format!("{} +- {} (n = {})", num(s.mean), num(s.sd), s.n),
    }
}

/// A number with three significant digits, trailing zeros dropped (0.25, 16.5, 2195).
fn num(v: f64) -> String {
    if !v.is_finite() {
        return "-".into();
    }
    // Rounding noise of a spread that is really zero (1e-16) prints as 0.
    if v.abs() < 1e-9 {
        return "0".into();
    }
    let a = v.abs();
    if !(1e-3..1e6).contains(&a) {
        return format!("{v:.2e}");
    }
    let decimals = (2 - a.log10().floor() as i32).max(0) as usize;
    let s = format!("{v:.decimals$}");
    if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        s
    }
}

/// A point's label; for a point with no data, the label the claim asked for.
fn at_text(at: At, study: &StudyData) -> String {
    study.at(at).map_or_else(
        || match at {
            At::Label(l) => l.to_string(),
            At::First => "the first point".to_string(),
            At::Last => "the last point".to_string(),
        },
        |p| p.label.clone(),
    )
}

/// The main cracks of every done case of the study's first point, with the bar's length.
fn pooled_cracks(study: &StudyData) -> Vec<(f64, &Crack)> {
    let Some(p) = study.points.first() else {
        return Vec::new();
    };
    p.cases
        .iter()
        .filter(|c| c.done())
        .flat_map(|c| {
            let l = c.scene.as_ref().map_or(90.0, |s| s.sample.length_mm);
            c.cracks.iter().map(move |k| (l, k))
        })
        .collect()
}

/// Position of a crack's lower end along the bar, -1 (left end) .. 1 (right end).
fn rel_x(length_mm: f64, c: &Crack) -> f64 {
    (c.bottom_x_m * 1e3 - length_mm / 2.0) / (length_mm / 2.0)
}

pub fn evaluate(claim: &Claim, study: &StudyData, p_label: &str) -> ClaimResult {
    let pl = |at: At| format!("{p_label} = {}", at_text(at, study));
    match *claim {
        Claim::Less { metric, lo, hi } => {
            let a = study.at(lo).and_then(|p| p.stats(metric));
            let b = study.at(hi).and_then(|p| p.stats(metric));
            // "w at the first break" is undefined where nothing broke: every seed of `lo`
            // done without a break while `hi`'s broke is the claim at its strongest (the
            // break came later than at `hi`: never).
            let never = |at: At| {
                study
                    .at(at)
                    .is_some_and(|p| p.done() > 0 && p.values(metric).is_empty())
            };
            let first_w = matches!(metric, Metric::Column(c) if c.starts_with("metrics.first_"));
            if first_w && never(lo) && b.is_some() {
                return ClaimResult {
                    level: Level::Holds,
                    text: format!(
                        "{} smaller at {} than at {}: never (no such break in any seed) vs {}",
                        metric.name(),
                        pl(lo),
                        pl(hi),
                        fmt_stats(b)
                    ),
                };
            }
            ClaimResult {
                level: less(a, b),
                text: format!(
                    "{} smaller at {} than at {}: {} vs {}",
                    metric.name(),
                    pl(lo),
                    pl(hi),
                    fmt_stats(a),
                    fmt_stats(b)
                ),
            }
        }
        Claim::Zero { metric, at } => {
            let v = study.at(at).map(|p| p.values(metric)).unwrap_or_default();
            ClaimResult {
                level: zero(&v),
                text: format!(
                    "no {} at {}: {} of {} seeds give 0",
                    metric.name(),
                    pl(at),
                    v.iter().filter(|x| **x == 0.0).count(),
                    v.len()
                ),
            }
        }
        Claim::Positive { metric, at } => {
            let v = study.at(at).map(|p| p.values(metric)).unwrap_or_default();
            ClaimResult {
                level: positive(&v),
                text: format!(
                    "{} above 0 at {}: {} of {} seeds ({})",
                    metric.name(),
                    pl(at),
                    v.iter().filter(|x| **x > 0.0).count(),
                    v.len(),
                    fmt_stats(Stats::of(&v))
                ),
            }
        }
        Claim::Same { metric } => {
            let stats: Vec<Stats> = study
                .points
                .iter()
                .filter_map(|p| p.stats(metric))
                .collect();
            let list: Vec<String> = study
                .points
                .iter()
                .map(|p| format!("{}: {}", p.label, fmt_stats(p.stats(metric))))
                .collect();
            ClaimResult {
                level: if stats.len() == study.points.len() {
                    same(&stats)
                } else {
                    Level::NoData
                },
                text: format!(
                    "{} the same at every {p_label}: {}",
                    metric.name(),
                    list.join("; ")
                ),
            }
        }
        Claim::Near {
            metric,
            at,
            target,
            tol,
        } => {
            let s = study.at(at).and_then(|p| p.stats(metric));
            let range = s.map_or_else(String::new, |s| {
                format!(", range {} .. {}", num(s.min), num(s.max))
            });
            ClaimResult {
                level: near(s, target, tol),
                text: format!(
                    "{} = {} +- {} (paper): mudcrack {}{range}",
                    metric.name(),
                    num(target),
                    num(tol),
                    fmt_stats(s)
                ),
            }
        }
        Claim::BottomInitiatedShare { strong, weak } => {
            let cracks = pooled_cracks(study);
            let n = cracks.len();
            let k = cracks.iter().filter(|(_, c)| c.bottom_initiated).count();
            let f = (n > 0).then(|| k as f64 / n as f64);
            ClaimResult {
                level: share(f, strong, weak),
                text: format!(
                    "main cracks start at the base: {k} of {n} over all seeds (holds at >= {:.0} %, \
                     in the means only at >= {:.0} %)",
                    100.0 * strong,
                    100.0 * weak
                ),
            }
        }
        Claim::EdgeCracksLeanOutward { strong, weak } => {
            let cracks = pooled_cracks(study);
            let edge: Vec<_> = cracks
                .iter()
                .filter(|(l, c)| rel_x(*l, c).abs() > 1.0 / 3.0)
                .collect();
            let out = edge
                .iter()
                .filter(|(l, c)| {
                    c.angle_deg.abs() >= 10.0 && c.angle_deg.signum() == rel_x(*l, c).signum()
                })
                .count();
            let f = (!edge.is_empty()).then(|| out as f64 / edge.len() as f64);
            ClaimResult {
                level: share(f, strong, weak),
                text: format!(
                    "edge cracks (lower end in the outer thirds) lean outward by >= 10 deg: \
                     {out} of {} (holds at >= {:.0} %, in the means only at >= {:.0} %)",
                    edge.len(),
                    100.0 * strong,
                    100.0 * weak
                ),
            }
        }
        Claim::MiddleSteeperThanEdge => {
            let cracks = pooled_cracks(study);
            let (mid, edge): (Vec<_>, Vec<_>) = cracks
                .iter()
                .partition(|(l, c)| rel_x(*l, c).abs() <= 1.0 / 3.0);
            let a = Stats::of(
                &mid.iter()
                    .map(|(_, c)| c.angle_deg.abs())
                    .collect::<Vec<_>>(),
            );
            let b = Stats::of(
                &edge
                    .iter()
                    .map(|(_, c)| c.angle_deg.abs())
                    .collect::<Vec<_>>(),
            );
            ClaimResult {
                level: less(a, b),
                text: format!(
                    "middle-third cracks closer to vertical than edge cracks, abs(angle) (deg, \
                     cracks pooled over seeds): {} vs {} (paper: 0 vs 61 and 57.5)",
                    fmt_stats(a),
                    fmt_stats(b)
                ),
            }
        }
        Claim::Radial { figure, target } => {
            let seeds = radial_seeds(study.points.first());
            let e = radial::estimates(&seeds, Reading::Axis)[figure_index(figure)];
            ClaimResult {
                level: radial_level(figure, e, target),
                text: format!(
                    "{} at least {} (over {} seeds): {}",
                    figure_name(figure),
                    figure_text(figure, target),
                    seeds.len(),
                    estimate_text(figure, e)
                ),
            }
        }
        Claim::MatchesEquation {
            metric,
            eq,
            strong,
            weak,
        } => {
            let mut worst: Option<f64> = None;
            let mut parts = Vec::new();
            for p in &study.points {
                let w = p.cases.iter().find_map(|c| c.num("drying.w_initial_pct"));
                if let (Some(s), Some(w)) = (p.stats(metric), w) {
                    let paper = eq.eval(w);
                    let e = (s.mean - paper).abs() / paper;
                    worst = Some(worst.map_or(e, |x: f64| x.max(e)));
                    parts.push(format!(
                        "{}: {:+.0} %",
                        num(w),
                        100.0 * (s.mean - paper) / paper
                    ));
                }
            }
            let worst = if parts.len() == study.points.len() {
                worst
            } else {
                None
            };
            ClaimResult {
                level: equation_level(worst, strong, weak),
                text: format!(
                    "{} matches {eq} (error of the mean at each w: {})",
                    metric.name(),
                    if parts.is_empty() {
                        "none".into()
                    } else {
                        parts.join(", ")
                    }
                ),
            }
        }
    }
}

// ---------------------------------------------------------------------------------------
// Pictures.

/// Shrinks a picture to `width` pixels wide by averaging each output pixel's footprint (a
/// box filter: thin crack lines fade instead of vanishing, as with point sampling).
pub fn downscale(src: &Pixmap, width: u32) -> Pixmap {
    if width >= src.width() {
        return src.clone();
    }
    let (sw, sh) = (src.width() as usize, src.height() as usize);
    let width = width.max(1) as usize;
    let height = ((sh * width + sw / 2) / sw).max(1);
    let mut out = Pixmap::new(width as u32, height as u32).expect("a positive size");
    let data = src.data();
    let dst = out.data_mut();
    for y in 0..height {
        let (y0, y1) = (
            y * sh / height,
            ((y + 1) * sh / height).max(y * sh / height + 1),
        );
        for x in 0..width {
            let (x0, x1) = (
                x * sw / width,
                ((x + 1) * sw / width).max(x * sw / width + 1),
            );
            let mut acc = [0u64; 4];
            for sy in y0..y1.min(sh) {
                for sx in x0..x1.min(sw) {
                    let i = 4 * (sy * sw + sx);
                    for (a, d) in acc.iter_mut().zip(&data[i..i + 4]) {
                        *a += *d as u64;
                    }
                }
            }
            let n = ((y1.min(sh) - y0) * (x1.min(sw) - x0)) as u64;
            let o = 4 * (y * width + x);
            for (d, a) in dst[o..o + 4].iter_mut().zip(acc) {
                // Premultiplied channels average to a valid premultiplied pixel.
                *d = ((a + n / 2) / n) as u8;
            }
        }
    }
    out
}

/// One row of a composite: its title and its cells (caption, picture file).
pub type Row = (String, Vec<(String, Option<PathBuf>)>);

/// A grid of pictures: one row per (title, cells), each cell (caption, picture file).
/// Missing pictures are grey boxes. Written as PNG to `out`.
pub fn composite(rows: &[Row], cell_w: u32, out: &Path) -> anyhow::Result<()> {
    let g = 2.0f32;
    let line = (8.0 * g) as u32;
    let gap = 8u32;
    let cols = rows.iter().map(|r| r.1.len()).max().unwrap_or(1).max(1) as u32;
    let mut loaded: Vec<Vec<Option<Pixmap>>> = Vec::new();
    let mut heights = Vec::new();
    for (_, cells) in rows {
        let pics: Vec<Option<Pixmap>> = cells
            .iter()
            .map(|(_, p)| {
                p.as_ref()
                    .and_then(|p| Pixmap::load_png(p).ok())
                    .map(|pm| downscale(&pm, cell_w))
            })
            .collect();
        let h = pics
            .iter()
            .flatten()
            .map(|p| p.height())
            .max()
            .unwrap_or(cell_w / 3);
        heights.push(h);
        loaded.push(pics);
    }
    let width = gap + cols * (cell_w + gap);
    let height: u32 = gap + heights.iter().map(|h| 2 * line + 8 + h + gap).sum::<u32>();
    let mut pm = Pixmap::new(width, height.max(1)).context("picture too large")?;
    pm.fill(Color::WHITE);
    let mut y = gap;
    for ((title, cells), (pics, h)) in rows.iter().zip(loaded.iter().zip(&heights)) {
        draw_text(&mut pm, title, gap as f32, y as f32, g, [0, 0, 0]);
        y += line + 4;
        for (k, ((caption, _), pic)) in cells.iter().zip(pics).enumerate() {
            let x = gap + k as u32 * (cell_w + gap);
            draw_text(&mut pm, caption, x as f32, y as f32, g * 0.75, [60, 60, 60]);
            let top = y + line;
            match pic {
                Some(p) => pm.draw_pixmap(
                    x as i32,
                    top as i32,
                    p.as_ref(),
                    &tiny_skia::PixmapPaint::default(),
                    tiny_skia::Transform::identity(),
                    None,
                ),
                None => {
                    if let Some(r) =
                        tiny_skia::Rect::from_xywh(x as f32, top as f32, cell_w as f32, *h as f32)
                    {
                        let mut paint = tiny_skia::Paint::default();
                        paint.set_color_rgba8(230, 230, 230, 255);
                        pm.fill_rect(r, &paint, tiny_skia::Transform::identity(), None);
                        draw_text(
                            &mut pm,
                            "no picture",
                            x as f32 + 8.0,
                            top as f32 + 8.0,
                            g,
                            [90, 90, 90],
                        );
                    }
                }
            }
        }
        y += line + 4 + h + gap;
    }
    let bytes = pm.encode_png().context("cannot encode a PNG")?;
    std::fs::write(out, bytes).with_context(|| format!("cannot write {}", out.display()))
}

// ---------------------------------------------------------------------------------------
// The document.

/// What `run` wrote.
#[derive(Debug, Clone)]
pub struct ReportOutcome {
    pub markdown: PathBuf,
    pub images: Vec<PathBuf>,
    pub verdicts: Vec<(&'static str, Verdict)>,
}

/// The study key's position among the sections, 1-based.
fn section(k: usize) -> usize {
    k + 1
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
    let mut wall_total = 0.0;
    let mut cases_total = 0usize;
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
            summary_rows.push(format!("| {} | {} | not run | |", section(k), prose.title));
            continue;
        };
        for c in study.cases() {
            if let Some(Cell::Str(v)) = c.row.get("engine_version") {
                engine_versions.insert(v.clone());
            }
            wall_total += c.num("cost.wall_seconds").unwrap_or(0.0);
            cases_total += 1;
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
                // ablation's: the issue's target is judged at the default, but a reader of a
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
         phenomenon*: calibration, the baseline and the influencing-factor studies (issue 7). \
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
    let _ = writeln!(
        md,
        "- engine: {}; {cases_total} cases, {:.0} s of case wall time in all",
        if engine_versions.is_empty() {
            "unknown".to_string()
        } else {
            engine_versions.into_iter().collect::<Vec<_>>().join(", ")
        },
        wall_total
    );
    let _ = writeln!(md);
    let _ = writeln!(md, "## Summary\n");
    let _ = writeln!(md, "| # | study | verdict | claims |\n|---|---|---|---|");
    for r in &summary_rows {
        let _ = writeln!(md, "{r}");
    }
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

fn letter(i: usize) -> char {
    (b'a' + (i % 26) as u8) as char
}

fn cell_text(s: Option<Stats>) -> String {
    match s {
        None => "-".into(),
        Some(s) if s.n < 2 => num(s.mean),
        Some(s) => format!(
            "{} +- {} [{}, {}]",
            num(s.mean),
            num(s.sd),
            num(s.min),
            num(s.max)
        ),
    }
}

/// The main cracks of the done cases of a point, one [`radial::Seed`] per case.
fn radial_seeds(point: Option<&PointData>) -> Vec<radial::Seed<'_>> {
    point.map_or_else(Vec::new, |p| {
        p.cases
            .iter()
            .filter(|c| c.done())
            .map(|c| radial::Seed {
                length_mm: c.scene.as_ref().map_or(90.0, |s| s.sample.length_mm),
                cracks: &c.cracks,
            })
            .collect()
    })
}

fn figure_index(f: Figure) -> usize {
    Figure::ALL.iter().position(|g| *g == f).expect("a figure")
}

fn figure_name(f: Figure) -> &'static str {
    match f {
        Figure::FromBase => "(a) share of main cracks from the base",
        Figure::Correlation => "(b) correlation of angle with the lower end's position",
        Figure::OuterOutward => "(b) share of outer-quarter cracks leaning outward >= 20 deg",
        Figure::MiddleVertical => "(b) share of middle-half cracks within 15 deg of vertical",
        Figure::PerSeed => "(c) main cracks per seed",
        Figure::FirstW => "(c) w at the first main crack (%)",
    }
}

/// A value of a figure: shares in percent, the rest to two decimals.
fn figure_text(f: Figure, v: f64) -> String {
    if !v.is_finite() {
        "n/a".into()
    } else if f.is_share() {
        format!("{:.0} %", 100.0 * v)
    } else {
        format!("{v:.2}")
    }
}

fn estimate_text(f: Figure, e: radial::Estimate) -> String {
    match e.interval {
        Some((lo, hi)) => format!(
            "{} ({} to {})",
            figure_text(f, e.value),
            figure_text(f, lo),
            figure_text(f, hi)
        ),
        None => figure_text(f, e.value),
    }
}

/// The radial claim's rule: the figure reaches the target (the correlation with its interval
/// above 0); else the interval reaches it; else it fails. No interval is no data.
fn radial_level(f: Figure, e: radial::Estimate, target: f64) -> Level {
    let Some((lo, hi)) = e.interval else {
        return Level::NoData;
    };
    let above_zero = f != Figure::Correlation || lo > 0.0;
    if e.value >= target && above_zero {
        Level::Holds
    } else if hi >= target {
        Level::Means
    } else {
        Level::Fails
    }
}

/// A point's varied parameters as `name = value` (the last part of each dotted name), for
/// sweeps that vary several together.
fn variant_label(study: &StudyData, p: &PointData) -> String {
    let Some(case) = p.cases.first() else {
        return p.label.clone();
    };
    let parts: Vec<String> = study
        .varied
        .iter()
        .filter(|k| k.as_str() != "seed")
        .filter_map(|k| {
            let v = match case.row.get(k.as_str())? {
                Cell::Num(v) => num(*v),
                Cell::Str(s) => s.clone(),
                Cell::Bool(b) => b.to_string(),
                Cell::Null => return None,
            };
            Some(format!("{} = {v}", k.rsplit('.').next().unwrap_or(k)))
        })
        .collect();
    if parts.is_empty() {
        p.label.clone()
    } else {
        parts.join(", ")
    }
}

/// The radial signature of every point, under both readings of a crack's angle.
fn radial_tables(out: &mut String, study: &StudyData) {
    for reading in [Reading::Axis, Reading::Ends] {
        let _ = writeln!(
            out,
            "The radial signature, angles along the {} (cracks pooled over seeds; 95 % \
             percentile bootstrap over seeds):\n",
            reading.text()
        );
        let _ = writeln!(
            out,
            "| variant | seeds | main cracks | {} |",
            Figure::ALL.map(figure_name).join(" | ")
        );
        let _ = writeln!(out, "|---|---|---|{}", "---|".repeat(Figure::ALL.len()));
        for p in &study.points {
            let seeds = radial_seeds(Some(p));
            let cracks: usize = seeds.iter().map(|s| s.cracks.len()).sum();
            let cells: Vec<String> = Figure::ALL
                .iter()
                .zip(radial::estimates(&seeds, reading))
                .map(|(f, e)| estimate_text(*f, e))
                .collect();
            let _ = writeln!(
                out,
                "| {} | {} | {cracks} | {} |",
                variant_label(study, p),
                seeds.len(),
                cells.join(" | ")
            );
        }
        let _ = writeln!(out);
    }
}

fn numbers_table(out: &mut String, def: &StudyDef, study: &StudyData) {
    let mut head = vec![
        if def.param_label.is_empty() {
            "point"
        } else {
            def.param_label
        }
        .to_string(),
        "done".into(),
    ];
    if def.key == "calibration" {
        head.extend([
            "sigma_t (kPa)".into(),
            "Eq. 13 (kPa)".into(),
            "E (MPa)".into(),
            "Eq. 14 (MPa)".into(),
        ]);
    } else {
        head.extend(def.columns.iter().map(|m| m.name().to_string()));
    }
    let _ = writeln!(out, "| {} |", head.join(" | "));
    let _ = writeln!(out, "|{}", "---|".repeat(head.len()));
    for p in &study.points {
        let mut row = vec![p.label.clone(), format!("{}/{}", p.done(), p.cases.len())];
        if def.key == "calibration" {
            let w = p
                .cases
                .iter()
                .find_map(|c| c.num("drying.w_initial_pct"))
                .unwrap_or(f64::NAN);
            row.push(cell_text(p.stats(Metric::Column("metrics.sigma_t_kpa"))));
            row.push(num(paper_sigma_t_kpa(w)));
            row.push(cell_text(p.stats(Metric::Column("metrics.e_mpa"))));
            row.push(num(paper_e_mpa(w)));
        } else {
            row.extend(def.columns.iter().map(|m| cell_text(p.stats(*m))));
        }
        let _ = writeln!(out, "| {} |", row.join(" | "));
    }
    let failed: Vec<String> = study
        .cases()
        .filter(|c| !c.done())
        .map(|c| {
            let err = match c.row.get("last_error") {
                Some(Cell::Str(e)) => format!(": {e}"),
                _ => String::new(),
            };
            format!("case {} (seed {}) is {}{err}", c.id, c.seed, c.status)
        })
        .collect();
    let _ = writeln!(out);
    if !failed.is_empty() {
        let _ = writeln!(
            out,
            "Not done, left out of the numbers: {}.\n",
            failed.join("; ")
        );
    }
}

fn calibration_chart(
    study: &StudyData,
    metric: Metric,
    eq: PaperEq,
    title: &str,
    ylabel: &str,
) -> anyhow::Result<Chart> {
    let mut chart = Chart::new(title, "water content w (%)", ylabel);
    let ws: Vec<f64> = study
        .cases()
        .filter_map(|c| c.num("drying.w_initial_pct"))
        .collect();
    let (lo, hi) = ws
        .iter()
        .fold((16.4f64, 26.2f64), |(a, b), w| (a.min(*w), b.max(*w)));
    let curve = (0..=60).map(|k| {
        let w = lo + (hi - lo) * k as f64 / 60.0;
        (w, eq.eval(w))
    });
    chart.series.push(
        Series::new(format!("paper, {eq} (laboratory)"), Style::Line)
            .color([0, 0, 0])
            .with_points(curve),
    );
    let seeds = study
        .cases()
        .filter_map(|c| Some((c.num("drying.w_initial_pct")?, c.metric(metric)?)));
    chart.series.push(
        Series::new("mudcrack, each seed", Style::Markers)
            .color([240, 150, 140])
            .marker(Marker::Cross)
            .with_points(seeds),
    );
    let means = study.points.iter().filter_map(|p| {
        let w = p.cases.iter().find_map(|c| c.num("drying.w_initial_pct"))?;
        let s = p.stats(metric)?;
        let sd = if s.sd.is_finite() { s.sd } else { 0.0 };
        Some((w, s.mean, s.mean - sd, s.mean + sd))
    });
    chart.series.push(
        Series::new("mudcrack, mean +- sd", Style::LineMarkers)
            .color([200, 0, 0])
            .with_error_points(means),
    );
    chart.legend = LegendAt::TopRight;
    Ok(chart)
}

/// Main cracks (mean +- sd over seeds) against a numeric varied parameter.
fn trend_chart(def: &StudyDef, study: &StudyData) -> Option<Chart> {
    let param = def.param?;
    let pts: Vec<(f64, Stats)> = study
        .points
        .iter()
        .filter_map(|p| Some((p.cases.iter().find_map(|c| c.num(param))?, p.stats(MAIN)?)))
        .collect();
    if pts.len() < 2 {
        return None;
    }
    let mut chart = Chart::new(
        format!("Main cracks against {}", def.param_label),
        def.param_label,
        "main cracks",
    );
    let seeds = study
        .cases()
        .filter_map(|c| Some((c.num(param)?, c.metric(MAIN)?)));
    chart.series.push(
        Series::new("each seed", Style::Markers)
            .color([150, 170, 230])
            .marker(Marker::Cross)
            .with_points(seeds),
    );
    chart.series.push(
        Series::new("mean +- sd", Style::LineMarkers)
            .color([0, 60, 200])
            .with_error_points(pts.iter().map(|(x, s)| {
                let sd = if s.sd.is_finite() { s.sd } else { 0.0 };
                (*x, s.mean, s.mean - sd, s.mean + sd)
            })),
    );
    let ymax = study
        .cases()
        .filter_map(|c| c.metric(MAIN))
        .fold(1.0, f64::max);
    chart.y.range = Some((-0.5, ymax + 1.0));
    chart.width_px = 700;
    chart.height_px = 420;
    Some(chart)
}

/// The snapshots of one case: rows of (crack pattern, force chains) by water content.
fn sequence(images: &Path, key: &str, c: &CaseData) -> anyhow::Result<Option<PathBuf>> {
    let mut ws: Vec<(f64, String)> = std::fs::read_dir(&c.dir)
        .map(|rd| {
            rd.filter_map(|e| {
                let name = e.ok()?.file_name().into_string().ok()?;
                let w = name
                    .strip_prefix("cracks_w")?
                    .strip_suffix(".png")?
                    .to_string();
                Some((w.parse().ok()?, w))
            })
            .collect()
        })
        .unwrap_or_default();
    if ws.is_empty() {
        return Ok(None);
    }
    // Wettest first: the order of drying.
    ws.sort_by(|a, b| b.0.total_cmp(&a.0));
    let rows: Vec<Row> = ws
        .iter()
        .enumerate()
        .map(|(i, (_, w))| {
            let cr = c.dir.join(format!("cracks_w{w}.png"));
            let fo = c.dir.join(format!("forces_w{w}.png"));
            (
                format!("({}) w = {w} %", letter(i)),
                vec![
                    ("crack pattern".to_string(), cr.is_file().then_some(cr)),
                    ("force chains".to_string(), fo.is_file().then_some(fo)),
                ],
            )
        })
        .collect();
    let path = images.join(format!("{key}_sequence.png"));
    // Half-width cells: 7 snapshots x 2 pictures of force chains at full width made a 5 MB PNG.
    composite(&rows, 480, &path)?;
    Ok(Some(path))
}

/// Table 2 of the paper beside the baseline's values.
fn table2(out: &mut String, study: &StudyData) {
    let Some(p) = study.points.first() else {
        return;
    };
    let scene = p
        .cases
        .iter()
        .find_map(|c| c.scene.clone())
        .unwrap_or_default();
    let d = &scene.drying;
    let mat = laws::Material::new(&scene);
    let r0 = (scene.sample.radius_min_mm + scene.sample.radius_max_mm) / 2.0;
    let st = |m: &'static str| cell_text(p.stats(Metric::Column(m)));
    let rows: Vec<[String; 5]> = vec![
        [
            "Particle density (kg/m3)".into(),
            "2008".into(),
            "2195".into(),
            num(mat.density(d.w_initial_pct)),
            format!(
                "{} (Eq. 11 at w {}: {})",
                st("metrics.final_density_kg_m3"),
                num(d.w_final_pct),
                num(mat.density(d.w_final_pct))
            ),
        ],
        [
            "Water content (%)".into(),
            "26.2".into(),
            "16.4".into(),
            num(d.w_initial_pct),
            st("metrics.w_final_pct"),
        ],
        [
            "Average particle radius (mm)".into(),
            "0.300".into(),
            "0.276".into(),
            format!("{r0:.3}"),
            format!(
                "{} (Eq. 8: {:.3})",
                st("metrics.final_mean_radius_mm"),
                r0 * mat.radius_factor(d.w_final_pct)
            ),
        ],
        [
            "Volume strain".into(),
            "0".into(),
            "0.156".into(),
            "0".into(),
            format!(
                "{} (Eq. 12: {:.3})",
                st("metrics.volumetric_strain"),
                laws::final_volumetric_strain(d)
            ),
        ],
        [
            "Shrinkage parameter".into(),
            "0.085".into(),
            "".into(),
            format!("{:.4}", scene.alpha()),
            "".into(),
        ],
        [
            "Effective modulus (MPa)".into(),
            "0.67".into(),
            "2.89".into(),
            format!("{:.2}", mat.ec(d.w_initial_pct) / 1e6),
            format!("{:.2}", mat.ec(d.w_final_pct) / 1e6),
        ],
        [
            "Bond strength (N)".into(),
            "5.84".into(),
            "19.71".into(),
            format!("{:.2}", mat.tn(d.w_initial_pct)),
            format!("{:.2}", mat.tn(d.w_final_pct)),
        ],
        [
            "Interface bond factor".into(),
            "1.0".into(),
            "".into(),
            num(scene.base.bond_factor),
            "".into(),
        ],
        [
            "Friction coefficient".into(),
            "0.25".into(),
            "".into(),
            format!(
                "{} soil, {} base",
                num(scene.soil.friction),
                num(scene.base.friction)
            ),
            "".into(),
        ],
        [
            "Particles".into(),
            "8246".into(),
            "".into(),
            format!("{} soil (+ base row)", st("metrics.soil_particles")),
            "".into(),
        ],
    ];
    let _ = writeln!(
        out,
        "Table 2 beside mudcrack's baseline (inputs from the scene and its laws; final values \
         measured on the finished cases, mean over seeds):\n"
    );
    let _ = writeln!(
        out,
        "| parameter | paper initial | paper final | mudcrack initial | mudcrack final |\n|---|---|---|---|---|"
    );
    for r in rows {
        let _ = writeln!(out, "| {} |", r.join(" | "));
    }
    let _ = writeln!(out);
}

/// The baseline's main cracks, seed by seed, beside Fig. 11's.
fn baseline_cracks(out: &mut String, study: &StudyData) {
    let Some(p) = study.points.first() else {
        return;
    };
    let _ = writeln!(
        out,
        "Main cracks of each seed (position of the lower end along the bar, angle from \
         vertical, initiation w). Paper (Figs. 8, 11): Crack 1 middle 0 deg at w 24.5 %, \
         Crack 2 left -61 deg at 24.1 %, Crack 3 right +57.5 deg.\n"
    );
    let _ = writeln!(
        out,
        "| seed | crack | x (mm) | angle (deg) | initiation w (%) | from base | height / thickness | mean width (mm) |\n|---|---|---|---|---|---|---|---|"
    );
    for c in p.cases.iter().filter(|c| c.done()) {
        if c.cracks.is_empty() {
            let _ = writeln!(out, "| {} | none | | | | | | |", c.seed);
        }
        for k in &c.cracks {
            let _ = writeln!(
                out,
                "| {} | {} | {:.1} | {:+.1} | {:.2} | {} | {:.2} | {} |",
                c.seed,
                k.id,
                k.bottom_x_m * 1e3,
                k.angle_deg,
                k.initiation_w_pct,
                if k.bottom_initiated { "yes" } else { "no" },
                k.height_fraction,
                k.mean_width_mm.map_or("-".into(), |w| format!("{w:.3}"))
            );
        }
    }
    let _ = writeln!(out);
}

/// A link from the Markdown file's directory to `file`: relative when `file` lies below it.
fn relative_link(md_dir: &Path, file: &Path) -> String {
    let abs = |p: &Path| std::fs::canonicalize(p).unwrap_or_else(|_| p.to_path_buf());
    let (d, f) = (abs(md_dir), abs(file));
    match f.strip_prefix(&d) {
        Ok(rel) => rel.display().to_string(),
        Err(_) => f.display().to_string(),
    }
}

fn command_line() -> String {
    let mut args: Vec<String> = std::env::args().collect();
    if let Some(first) = args.first_mut() {
        // The binary by its name, not the path it happened to be run from.
        if let Some(name) = Path::new(first.as_str()).file_name() {
            *first = name.to_string_lossy().into_owned();
        }
    }
    args.join(" ")
}

fn host_name() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .or_else(|_| std::fs::read_to_string("/etc/hostname"))
        .map(|s| s.trim().to_string())
        .ok()
        .filter(|s| !s.is_empty())
        .or_else(|| std::env::var("HOSTNAME").ok())
        .unwrap_or_else(|| "unknown host".into())
}

fn machine() -> String {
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
fn date_utc() -> String {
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
fn civil_from_days(z: i64) -> (i64, u32, u32) {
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
