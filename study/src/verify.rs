//! Two codes' runs of the same cases, seed by seed, compared by the same crack analysis
//! (docs/VERIFICATION.md, parts c and d): for every figure, each code's mean over the seeds
//! and the paired difference of means with its 95 % interval (a percentile bootstrap over
//! seeds: a seed's two runs start from one packing, so they are resampled together).
//!
//! The figures are those of a case's metrics (first micro-crack, debonding, main cracks,
//! angles, widths, strains), the bonds broken by a given water content, and the radial
//! signature of [`crate::radial`].

use mudcrack_engine::cracks::CaseMetrics;
use mudcrack_engine::outcome::{BreakMode, LinkKind, MicroCrack};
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
    /// The mean water content at which the run stopped short of its schedule's end, %
    /// (`None`: it dried to the end).
    pub stopped_at_pct: Option<f64>,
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

/// Where a seed's two runs are cut: when either stopped early (a peer run given a wall-time
/// limit), both are read only down to the higher of the water contents they reached, and
/// the figures of the end state are undefined for that seed.
fn cut(pair: &(Run, Run)) -> Option<f64> {
    match (pair.0.stopped_at_pct, pair.1.stopped_at_pct) {
        (Some(a), Some(b)) => Some(a.max(b)),
        (a, b) => a.or(b),
    }
}

/// How a per-seed figure is read from a run, cut where its pair is (NaN: undefined).
type Reader = Box<dyn Fn(&Run, Option<f64>) -> f64>;

/// A per-seed scalar figure: its name and its reader.
type PerSeed = (String, Reader);

/// An end-state figure: undefined on a cut pair.
fn at_end(f: impl Fn(&Run) -> f64 + 'static) -> Reader {
    Box::new(move |r, cut| if cut.is_some() { f64::NAN } else { f(r) })
}

fn per_seed_figures() -> Vec<PerSeed> {
    let opt = |v: Option<f64>| v.unwrap_or(f64::NAN);
    // Micro-cracks by the cut (all of them on a whole pair).
    fn before_cut(r: &Run, cut: Option<f64>) -> impl Iterator<Item = &MicroCrack> {
        let w_cut = cut.unwrap_or(f64::NEG_INFINITY);
        r.microcracks.iter().filter(move |m| m.w_pct >= w_cut)
    }
    let by_cut = move |w: Option<f64>, cut: Option<f64>| {
        opt(w.filter(|&w| w >= cut.unwrap_or(f64::NEG_INFINITY)))
    };
    let mut figs: Vec<PerSeed> = vec![
        (
            "first soil-soil micro-crack, w %".into(),
            Box::new(move |r: &Run, cut| by_cut(r.metrics.first_microcrack_w_pct, cut)),
        ),
        (
            "first debonding, w %".into(),
            Box::new(move |r: &Run, cut| by_cut(r.metrics.first_debonding_w_pct, cut)),
        ),
    ];
    for w in BROKEN_BY_W {
        figs.push((
            format!("soil-soil bonds broken by w = {w} %"),
            Box::new(move |r: &Run, cut| {
                if cut.is_some_and(|c| c > w) {
                    return f64::NAN;
                }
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
            Box::new(|r: &Run, cut| {
                before_cut(r, cut)
                    .filter(|m| m.kind == LinkKind::SoilBase)
                    .count() as f64
            }),
        ),
        (
            "shear breaks, share of soil-soil".into(),
            Box::new(|r: &Run, cut| {
                let soil: Vec<_> = before_cut(r, cut)
                    .filter(|m| m.kind == LinkKind::SoilSoil)
                    .collect();
                let shear = soil.iter().filter(|m| m.mode == BreakMode::Shear).count();
                if soil.is_empty() {
                    f64::NAN
                } else {
                    shear as f64 / soil.len() as f64
                }
            }),
        ),
        (
            "main cracks".into(),
            at_end(|r| r.metrics.main_cracks as f64),
        ),
        (
            "bottom-initiated main cracks".into(),
            at_end(|r| r.metrics.bottom_initiated_cracks as f64),
        ),
        (
            "mean absolute angle of main cracks, deg".into(),
            at_end(|r| {
                let a: Vec<f64> = r.metrics.cracks.iter().map(|c| c.angle_deg.abs()).collect();
                mean(&a)
            }),
        ),
        (
            "mean width of main cracks, mm".into(),
            at_end(move |r| opt(r.metrics.mean_width_mm)),
        ),
        (
            "bottom strain at the end".into(),
            at_end(move |r| opt(r.metrics.bottom_strain)),
        ),
        (
            "top strain at the end".into(),
            at_end(move |r| opt(r.metrics.top_strain)),
        ),
        (
            "edge curling, mm".into(),
            at_end(move |r| opt(r.metrics.edge_curling_mm)),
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

/// The 95 % interval of the mean of seed-by-seed differences (both runs of a seed start
/// from one packing, so a resample draws a seed's pair together): a percentile bootstrap
/// over the seeds.
pub(crate) fn paired_interval(diffs: &[f64]) -> Option<(f64, f64)> {
    let boot = resamples(diffs.len())
        .iter()
        .map(|s| mean(&s.iter().map(|&k| diffs[k]).collect::<Vec<_>>()))
        .collect();
    interval(boot)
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
/// A figure no seed defines (an end-state figure when every pair is cut) is left out; the
/// radial figures, of the end state, pool the pairs that are not cut.
pub fn compare(pairs: &[(Run, Run)]) -> Vec<Row> {
    let mut rows = Vec::new();
    for (name, f) in per_seed_figures() {
        let both: Vec<(f64, f64)> = pairs
            .iter()
            .map(|p| (f(&p.0, cut(p)), f(&p.1, cut(p))))
            .filter(|(a, b)| !a.is_nan() && !b.is_nan())
            .collect();
        if both.is_empty() {
            continue;
        }
        let ours = mean(&both.iter().map(|p| p.0).collect::<Vec<_>>());
        let peer = mean(&both.iter().map(|p| p.1).collect::<Vec<_>>());
        let diffs: Vec<f64> = both.iter().map(|p| p.1 - p.0).collect();
        rows.push(Row {
            figure: name,
            seeds: both.len(),
            ours,
            peer,
            difference: peer - ours,
            interval: paired_interval(&diffs),
        });
    }
    let uncut: Vec<&(Run, Run)> = pairs.iter().filter(|p| cut(p).is_none()).collect();
    if uncut.is_empty() {
        return rows;
    }
    let draws = resamples(uncut.len());
    for reading in [Reading::Axis, Reading::Ends] {
        let seeds = |pick: &dyn Fn(&(Run, Run)) -> &Run, idx: &[usize]| -> Vec<Seed<'_>> {
            idx.iter()
                .map(|&k| {
                    let r = pick(uncut[k]);
                    Seed {
                        length_mm: r.length_mm,
                        cracks: &r.metrics.cracks,
                    }
                })
                .collect()
        };
        let all: Vec<usize> = (0..uncut.len()).collect();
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
                seeds: uncut.len(),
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

#[cfg(test)]
mod tests {
    use super::*;

    fn crack(w_pct: f64, kind: LinkKind, mode: BreakMode) -> MicroCrack {
        MicroCrack {
            time_s: 0.0,
            w_pct,
            w_bond_pct: w_pct,
            x_m: 0.0,
            y_m: 0.0,
            bond_angle_rad: 0.0,
            mode,
            kind,
            i: 0,
            j: 1,
        }
    }

    /// A run with soil-soil breaks at `soil` (% w) and soil-base breaks at `base`, ending
    /// with `main` main cracks.
    fn run(soil: &[f64], base: &[f64], main: u32, stopped_at_pct: Option<f64>) -> Run {
        let mut microcracks: Vec<MicroCrack> = soil
            .iter()
            .map(|&w| crack(w, LinkKind::SoilSoil, BreakMode::Tension))
            .collect();
        microcracks.extend(
            base.iter()
                .map(|&w| crack(w, LinkKind::SoilBase, BreakMode::Shear)),
        );
        Run {
            length_mm: 90.0,
            stopped_at_pct,
            metrics: CaseMetrics {
                main_cracks: main,
                first_microcrack_w_pct: soil.first().copied(),
                first_debonding_w_pct: base.first().copied(),
                ..CaseMetrics::default()
            },
            microcracks,
        }
    }

    fn row<'a>(rows: &'a [Row], figure: &str) -> Option<&'a Row> {
        rows.iter().find(|r| r.figure == figure)
    }

    // A peer run stopped at w = 23.5 % beside a whole run of ours: the breaks are counted
    // down to 23.5 % in both (ours at 22.9 and 21.0 are left out), the counts by 25 and
    // 24 % are kept, those by 22 % and lower and every end-state figure are left out.
    #[test]
    fn a_pair_cut_where_the_peer_stopped_compares_the_breaks_before_the_cut_only() {
        let ours = run(&[25.3, 24.5, 23.6, 22.9, 21.0], &[24.8, 23.0], 3, None);
        let peer = run(&[25.2, 24.6, 23.7], &[24.9], 0, Some(23.5));
        let rows = compare(&[(ours, peer)]);
        let by_24 = row(&rows, "soil-soil bonds broken by w = 24 %").unwrap();
        assert_eq!((by_24.ours, by_24.peer), (2.0, 2.0));
        assert!(row(&rows, "soil-soil bonds broken by w = 22 %").is_none());
        let base = row(&rows, "soil-base bonds broken (debonding)").unwrap();
        assert_eq!((base.ours, base.peer), (1.0, 1.0));
        let first = row(&rows, "first soil-soil micro-crack, w %").unwrap();
        assert_eq!((first.ours, first.peer), (25.3, 25.2));
        assert!(row(&rows, "main cracks").is_none());
        assert!(!rows.iter().any(|r| r.figure.starts_with("radial")));
    }

    // Uncut, the same runs give every figure, the end state's included.
    #[test]
    fn whole_pairs_keep_the_end_state_figures() {
        let ours = run(&[25.3, 21.0], &[24.8], 3, None);
        let peer = run(&[25.2, 20.0], &[24.9], 2, None);
        let rows = compare(&[(ours, peer)]);
        let main = row(&rows, "main cracks").unwrap();
        assert_eq!((main.ours, main.peer), (3.0, 2.0));
        assert_eq!(
            row(&rows, "soil-soil bonds broken by w = 16.4 %")
                .unwrap()
                .peer,
            2.0
        );
        assert!(rows.iter().any(|r| r.figure.starts_with("radial")));
    }
}
