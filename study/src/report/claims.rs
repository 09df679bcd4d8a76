//! Claims against data: statistics over seeds, the levels and the verdict rule, and each
//! claim's evaluation on a study's collected cases.

use super::*;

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
    pub(crate) fn text(&self) -> &'static str {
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

pub(crate) fn fmt_stats(s: Option<Stats>) -> String {
    match s {
        None => "no value".into(),
        Some(s) if s.n < 2 => format!("{} (1 seed)", num(s.mean)),
        Some(s) => format!("{} +- {} (n = {})", num(s.mean), num(s.sd), s.n),
    }
}

/// A number with three significant digits, trailing zeros dropped (0.25, 16.5, 2195).
pub(crate) fn num(v: f64) -> String {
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
pub(crate) fn at_text(at: At, study: &StudyData) -> String {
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
pub(crate) fn pooled_cracks(study: &StudyData) -> Vec<(f64, &Crack)> {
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
pub(crate) fn rel_x(length_mm: f64, c: &Crack) -> f64 {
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
                    figure.label(),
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
