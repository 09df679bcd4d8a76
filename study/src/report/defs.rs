//! The studies of the report: each one's collection, its prose, the claims of the paper it
//! is held against and the columns it shows (`STUDIES`).

use super::*;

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

    pub(crate) fn name(&self) -> &'static str {
        match self {
            Metric::Column(c) => match *c {
                "metrics.main_cracks" => "main cracks",
                "metrics.bottom_initiated_cracks" => "bottom-initiated cracks",
                "metrics.mean_width_mm" => "mean crack width (mm)",
                "metrics.max_width_mm" => "max crack width (mm)",
                "metrics.first_microcrack_w_pct" => "w at first soil-soil break (%)",
                "metrics.first_debonding_w_pct" => "w at first soil-base break (%)",
                "metrics.second_main_crack_w_pct" => "w at second main crack (%)",
                "metrics.microcracks_soil_soil" => "soil-soil bonds broken",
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
    pub(crate) fn eval(&self, w: f64) -> f64 {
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
        include_str!(concat!("../../../examples/studies/", $key, ".md"))
    };
}

pub(crate) const CRACK_COLUMNS: &[Metric] = &[
    Metric::Column("metrics.main_cracks"),
    Metric::Column("metrics.bottom_initiated_cracks"),
    Metric::Column("metrics.first_microcrack_w_pct"),
    Metric::FirstMainCrackW,
    Metric::MeanAbsAngle,
    Metric::Column("metrics.mean_width_mm"),
    Metric::Column("metrics.microcracks_soil_soil"),
    Metric::Column("metrics.debonding"),
];

pub(crate) const MAIN: Metric = Metric::Column("metrics.main_cracks");

/// The baseline's three main cracks (Fig. 11), the first at w = 24.5 % (Fig. 8).
pub(crate) const PAPER_MAIN_CRACKS: Claim = Claim::Near {
    metric: MAIN,
    at: At::First,
    target: 3.0,
    tol: 1.0,
};
pub(crate) const PAPER_FIRST_MAIN_CRACK_W: Claim = Claim::Near {
    metric: Metric::FirstMainCrackW,
    at: At::First,
    target: 24.5,
    tol: 0.5,
};
/// Crack 2 of Fig. 8, at the left edge.
pub(crate) const PAPER_SECOND_MAIN_CRACK_W: Claim = Claim::Near {
    metric: Metric::Column("metrics.second_main_crack_w_pct"),
    at: At::First,
    target: 24.1,
    tol: 0.5,
};

/// What the baseline (Figs. 8-11) is tested for: the paper's radial pattern from the base,
/// about three main cracks, the first at w = 24.5 %, both ends curling up.
pub(crate) const BASELINE_CLAIMS: &[Claim] = &[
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

pub(crate) const BASELINE_COLUMNS: &[Metric] = &BASELINE_TABLE;
const BASELINE_TABLE: [Metric; 10] = [
    Metric::Column("metrics.main_cracks"),
    Metric::Column("metrics.bottom_initiated_cracks"),
    Metric::Column("metrics.first_microcrack_w_pct"),
    Metric::FirstMainCrackW,
    Metric::MeanAbsAngle,
    Metric::MeanHeight,
    Metric::Column("metrics.mean_width_mm"),
    Metric::Column("metrics.microcracks_soil_soil"),
    Metric::Column("metrics.debonding"),
    Metric::Column("metrics.edge_curling_mm"),
];

/// The paper's eight studies, in the report's order; one that shows both sides of a choice
/// the paper leaves open; the baseline again on bond laws calibrated to Eqs. 13-14, and at
/// the strength scale k* that puts its first main crack where Fig. 8 does, with five of the
/// paper's studies again at k*, held to the same claims as on the printed laws; and the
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
    BASAL_RADIUS,
    INTERFACIAL_FRICTION,
    BOND_FACTOR,
    SIDE_WALLS,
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
            Metric::Column("metrics.microcracks_soil_soil"),
            Metric::Column("metrics.debonding"),
        ],
    },
    SHRINKAGE_ALPHA,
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
            Metric::Column("metrics.microcracks_soil_soil"),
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
        key: "baseline-pattern",
        prose: prose!("baseline-pattern"),
        param: None,
        param_label: "",
        claims: PATTERN_CLAIMS,
        columns: PATTERN_COLUMNS,
    },
    at_k_star(
        BASAL_RADIUS,
        "basal-radius-pattern",
        prose!("basal-radius-pattern"),
    ),
    at_k_star(
        INTERFACIAL_FRICTION,
        "interfacial-friction-pattern",
        prose!("interfacial-friction-pattern"),
    ),
    at_k_star(
        BOND_FACTOR,
        "bond-factor-pattern",
        prose!("bond-factor-pattern"),
    ),
    at_k_star(
        SIDE_WALLS,
        "side-walls-pattern",
        prose!("side-walls-pattern"),
    ),
    at_k_star(
        SHRINKAGE_ALPHA,
        "shrinkage-alpha-pattern",
        prose!("shrinkage-alpha-pattern"),
    ),
    StudyDef {
        key: "radial-ablation",
        prose: prose!("radial-ablation"),
        param: None,
        param_label: "",
        claims: RADIAL_CLAIMS,
        columns: BASELINE_COLUMNS,
    },
];

/// A study of the paper held to the same claims on the laws at the strength scale k* (section
/// 11, `examples/studies/laws-pattern.json`): its file and prose differ, and the report draws
/// the crack sequence (Figs. 8, 10) only for the printed-law baseline and side walls.
const fn at_k_star(def: StudyDef, key: &'static str, prose: &'static str) -> StudyDef {
    StudyDef { key, prose, ..def }
}

const BASAL_RADIUS: StudyDef = StudyDef {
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
};

const INTERFACIAL_FRICTION: StudyDef = StudyDef {
    key: "interfacial-friction",
    prose: prose!("interfacial-friction"),
    param: Some("base.friction"),
    param_label: "base friction",
    claims: &[Claim::Same { metric: MAIN }],
    columns: CRACK_COLUMNS,
};

const BOND_FACTOR: StudyDef = StudyDef {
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
        Metric::Column("metrics.microcracks_soil_soil"),
        Metric::Column("metrics.debonding"),
    ],
};

const SIDE_WALLS: StudyDef = StudyDef {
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
        Metric::Column("metrics.microcracks_soil_soil"),
        Metric::Column("metrics.wall_debonding"),
        Metric::Column("metrics.debonding"),
    ],
};

const SHRINKAGE_ALPHA: StudyDef = StudyDef {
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
        Metric::Column("metrics.microcracks_soil_soil"),
        Metric::Column("metrics.debonding"),
    ],
};

/// The radial-cracks target, tested at the ablation's first point (today's default scene):
/// (a) 90 % of the main cracks from the base; (b) a correlation of angle with position of at
/// least 0.6 (its interval above 0), 75 % of the outer quarters' cracks leaning outward by
/// 20 deg, 75 % of the middle half's within 15 deg of vertical; (c) 3 +- 1 main cracks a
/// seed, the first at w = 24.5 +- 0.5 % (the paper's Fig. 11 and Table 2).
pub(crate) const RADIAL_CLAIMS: &[Claim] = &RADIAL_TARGET;
const RADIAL_TARGET: [Claim; 6] = [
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

/// The baseline at the strength scale k* that the target study finds (the first main crack
/// at w = 24.5 %, examples/studies/laws-pattern.json): the radial-cracks target, and the
/// paper's second main crack (Crack 2 of Fig. 8 at w = 24.1 %).
pub(crate) const PATTERN_CLAIMS: &[Claim] = &{
    let r = RADIAL_TARGET;
    [
        r[0],
        r[1],
        r[2],
        r[3],
        r[4],
        r[5],
        PAPER_SECOND_MAIN_CRACK_W,
    ]
};

/// The baseline's table with the second main crack's w beside the first's.
pub(crate) const PATTERN_COLUMNS: &[Metric] = &{
    let b = BASELINE_TABLE;
    let second = Metric::Column("metrics.second_main_crack_w_pct");
    [
        b[0], b[1], b[2], b[3], second, b[4], b[5], b[6], b[7], b[8], b[9],
    ]
};

// ---------------------------------------------------------------------------------------
// Statistics and the verdict rule.
