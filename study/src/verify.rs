//! Two codes' runs of the same cases, seed by seed, compared by the same crack analysis
//! (docs/VERIFICATION.md, parts c and d): for every figure, each code's mean over the seeds
//! and the paired difference of means with its 95 % interval (a percentile bootstrap over
//! seeds: a seed's two runs start from one packing, so they are resampled together).
//!
//! The figures are those of a case's metrics (first micro-crack, debonding, main cracks,
//! angles, widths, strains), the bonds broken by a given water content, and the radial
//! signature of [`crate::radial`].

use mudcrack_engine::cracks::CaseMetrics;
use mudcrack_engine::outcome::{LinkKind, MicroCrack};
use mudcrack_engine::rng::Rng;

use crate::radial::{Figure, Reading, Seed, signature};

const RESAMPLES: usize = 2000;
const BOOTSTRAP_SEED: u64 = 20_261_221;

/// The water contents at which the broken bonds are counted, %.
pub const BROKEN_BY_W: [f64; 6] = [25.0, 24.0, 22.0, 20.0, 18.0, 16.4];

/// One code's run of one seed: what the comparison reads of it.
#[derive(Debug, Clone)]
pub struct Run {
    pub length_mm: f64,
    pub metrics: CaseMetrics,
    pub microcracks: Vec<MicroCrack>,
}

/// One figure of the comparison.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Row {
    pub figure: String,
    /// Seeds where both codes define the figure (all, for the pooled radial figures).
    pub seeds: usize,
    pub ours: f64,
    pub peer: f64,
    /// peer - ours, and its 95 % interval (`None` when too few resamples define it).
    pub difference: f64,
    pub interval: Option<(f64, f64)>,
}

impl Row {
    /// The interval contains no difference (0): the codes agree within the seed noise.
    pub fn consistent(&self) -> Option<bool> {
        self.interval.map(|(lo, hi)| lo <= 0.0 && 0.0 <= hi)
    }
}

/// A per-seed scalar figure: its name and how to read it from a run (NaN: undefined).
type PerSeed = (String, Box<dyn Fn(&Run) -> f64>);

fn per_seed_figures() -> Vec<PerSeed> {
    let opt = |v: Option<f64>| v.unwrap_or(f64::NAN);
    let mut figs: Vec<PerSeed> = vec![
        (
            "first soil-soil micro-crack, w %".into(),
            Box::new(move |r: &Run| opt(r.metrics.first_microcrack_w_pct)),
        ),
        (
            "first debonding, w %".into(),
            Box::new(move |r: &Run| opt(r.metrics.first_debonding_w_pct)),
        ),
    ];
    for w in BROKEN_BY_W {
        figs.push((
            format!("soil-soil bonds broken by w = {w} %"),
            Box::new(move |r: &Run| {
                r.microcracks
                    .iter()
                    .filter(|m| m.kind == LinkKind::SoilSoil && m.w_pct >= w)
                    .count() as f64
            }),
        ));
    }
    figs.extend::<Vec<PerSeed>>(vec![
        (
            "soil-base bonds broken (debonding)".into(),
            Box::new(|r: &Run| {
                r.microcracks
                    .iter()
                    .filter(|m| m.kind == LinkKind::SoilBase)
                    .count() as f64
            }),
        ),
        (
            "shear breaks, share of soil-soil".into(),
            Box::new(|r: &Run| {
                let m = &r.metrics;
                if m.microcracks_soil_soil == 0 {
                    f64::NAN
                } else {
                    m.microcracks_soil_soil_shear as f64 / m.microcracks_soil_soil as f64
                }
            }),
        ),
        (
            "main cracks".into(),
            Box::new(|r: &Run| r.metrics.main_cracks as f64),
        ),
        (
            "bottom-initiated main cracks".into(),
            Box::new(|r: &Run| r.metrics.bottom_initiated_cracks as f64),
        ),
        (
            "mean absolute angle of main cracks, deg".into(),
            Box::new(|r: &Run| {
                let a: Vec<f64> = r.metrics.cracks.iter().map(|c| c.angle_deg.abs()).collect();
                mean(&a)
            }),
        ),
        (
            "mean width of main cracks, mm".into(),
            Box::new(move |r: &Run| opt(r.metrics.mean_width_mm)),
        ),
        (
            "bottom strain at the end".into(),
            Box::new(move |r: &Run| opt(r.metrics.bottom_strain)),
        ),
        (
            "top strain at the end".into(),
            Box::new(move |r: &Run| opt(r.metrics.top_strain)),
        ),
        (
            "edge curling, mm".into(),
            Box::new(move |r: &Run| opt(r.metrics.edge_curling_mm)),
        ),
    ]);
    figs
}

fn mean(v: &[f64]) -> f64 {
    if v.is_empty() {
        f64::NAN
    } else {
        v.iter().sum::<f64>() / v.len() as f64
    }
}

/// The 95 % percentile interval of `draws` (NaN draws left out), as `radial::estimates`
/// takes it; `None` when fewer than half the resamples define it.
fn interval(mut draws: Vec<f64>) -> Option<(f64, f64)> {
    draws.retain(|x| !x.is_nan());
    if draws.len() < RESAMPLES / 2 {
        return None;
    }
    draws.sort_by(f64::total_cmp);
    let n = draws.len();
    let lo = ((0.025 * n as f64) as usize).min(n - 1);
    let hi = ((0.975 * n as f64) as usize).saturating_sub(1).min(n - 1);
    Some((draws[lo], draws[hi]))
}

/// Resamples of seed indices 0..n, with replacement, from a fixed generator.
fn resamples(n: usize) -> Vec<Vec<usize>> {
    let mut rng = Rng::new(BOOTSTRAP_SEED);
    if n == 0 {
        return Vec::new();
    }
    (0..RESAMPLES)
        .map(|_| {
            (0..n)
                .map(|_| ((rng.uniform() * n as f64) as usize).min(n - 1))
                .collect()
        })
        .collect()
}

/// Compares the pairs of runs (mudcrack's, the other code's) seed by seed.
pub fn compare(pairs: &[(Run, Run)]) -> Vec<Row> {
    let draws = resamples(pairs.len());
    let mut rows = Vec::new();
    for (name, f) in per_seed_figures() {
        let both: Vec<(f64, f64)> = pairs
            .iter()
            .map(|(a, b)| (f(a), f(b)))
            .filter(|(a, b)| !a.is_nan() && !b.is_nan())
            .collect();
        let ours = mean(&both.iter().map(|p| p.0).collect::<Vec<_>>());
        let peer = mean(&both.iter().map(|p| p.1).collect::<Vec<_>>());
        let diffs: Vec<f64> = both.iter().map(|p| p.1 - p.0).collect();
        let boot = resamples(diffs.len())
            .iter()
            .map(|s| mean(&s.iter().map(|&k| diffs[k]).collect::<Vec<_>>()))
            .collect();
        rows.push(Row {
            figure: name,
            seeds: both.len(),
            ours,
            peer,
            difference: peer - ours,
            interval: interval(boot),
        });
    }
    for reading in [Reading::Axis, Reading::Ends] {
        let seeds = |pick: &dyn Fn(&(Run, Run)) -> &Run, idx: &[usize]| -> Vec<Seed<'_>> {
            idx.iter()
                .map(|&k| {
                    let r = pick(&pairs[k]);
                    Seed {
                        length_mm: r.length_mm,
                        cracks: &r.metrics.cracks,
                    }
                })
                .collect()
        };
        let all: Vec<usize> = (0..pairs.len()).collect();
        let whole = (
            signature(&seeds(&|p| &p.0, &all), reading),
            signature(&seeds(&|p| &p.1, &all), reading),
        );
        let sigs: Vec<_> = draws
            .iter()
            .map(|idx| {
                (
                    signature(&seeds(&|p| &p.0, idx), reading),
                    signature(&seeds(&|p| &p.1, idx), reading),
                )
            })
            .collect();
        for fig in Figure::ALL {
            // The count and the first crack's w do not depend on the angle's reading.
            if reading == Reading::Ends && matches!(fig, Figure::PerSeed | Figure::FirstW) {
                continue;
            }
            if reading == Reading::Ends && fig == Figure::FromBase {
                continue;
            }
            let (a, b) = (fig.of(&whole.0), fig.of(&whole.1));
            let boot = sigs.iter().map(|(x, y)| fig.of(y) - fig.of(x)).collect();
            rows.push(Row {
                figure: format!("radial: {} ({})", fig.label(), reading.text()),
                seeds: pairs.len(),
                ours: a,
                peer: b,
                difference: b - a,
                interval: interval(boot),
            });
        }
    }
    rows
}

/// The rows as a Markdown table.
pub fn markdown(rows: &[Row], peer_name: &str) -> String {
    let mut out = format!(
        "| figure | seeds | mudcrack | {peer_name} | {peer_name} - mudcrack (95 % interval) | 0 inside |\n|---|---|---|---|---|---|\n"
    );
    let num = |x: f64| {
        if x.is_nan() {
            "-".to_string()
        } else if x.abs() >= 100.0 || x == x.round() && x.abs() >= 10.0 {
            format!("{x:.1}")
        } else {
            format!("{x:.3}")
        }
    };
    for r in rows {
        let iv = r.interval.map_or("-".to_string(), |(lo, hi)| {
            format!("({} to {})", num(lo), num(hi))
        });
        let ok = match r.consistent() {
            Some(true) => "yes",
            Some(false) => "**no**",
            None => "-",
        };
        out.push_str(&format!(
            "| {} | {} | {} | {} | {} {} | {} |\n",
            r.figure,
            r.seeds,
            num(r.ours),
            num(r.peer),
            num(r.difference),
            iv,
            ok
        ));
    }
    out
}
