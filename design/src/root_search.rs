//! The noisy root search of a `target` sweep: which value of one factor gives a metric its
//! target value, over seed noise.
//!
//! The search sees the points run so far, each with one value per replicate (replicate k of
//! every point on the same seed, so the points are paired as in a sensitivity study), and
//! decides what comes next. It works in the range's unit coordinate u in [0, 1] (linear, or
//! linear in the logarithm for a `log` range), so a log range is searched in log x.
//!
//! 1. **Bracket.** The two ends of the range run first. If the seed means at both ends lie
//!    on the same side of the target, the search stops as `not_bracketed`: it never reports
//!    a root it has not seen the metric cross.
//! 2. **Estimate.** Between the two neighbouring points whose means straddle the target,
//!    the root is read off a line: through the pair's grand mean, with the slope within
//!    seeds fitted on the pair and as many neighbours as it takes to know it to 10 %. Its
//!    95 % interval is the delta method's for the inverse of a calibration line, with
//!    Student's t on replicates - 1 degrees of freedom ([`local_root`] derives it). The
//!    tests check that it covers a known root in about 95 % of noisy draws.
//! 3. **Narrow.** The next point is that root (the secant root of the pair's means while
//!    no slope can be fitted), kept at least a tenth of the bracket from either end so
//!    that an end that never moves cannot stall the search.
//! 4. **Stop** when the interval and the bracket, in the factor's own units, are narrower
//!    than the tolerance and the last point moved the estimate by less than half of it
//!    (`converged`), when the points run reach the budget (`budget_spent`, with the estimate
//!    so far), or when a point lies beyond an end's mean, against the direction of the ends,
//!    by more than their paired 95 % interval (`not_monotone`: the response is not monotone
//!    on the points run, so a single root is not defined).
//!
//! A point where the metric is undefined for some replicate (for example no main crack), or
//! whose case failed, is left out of the means, and the notes say so. If that leaves fewer
//! than two usable points, or an end of the range is unusable, the search runs the middle of
//! the widest gap between the points tried next to the unusable side, looking for a usable
//! point there, until the budget is spent.

use serde::Serialize;
use utoipa::ToSchema;

/// One replicate's outcome at a point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Sample {
    Value(f64),
    /// The case is done but the metric is null (no such crack, ...).
    Undefined,
    /// The case failed for good.
    Failed,
}

/// A point run so far: its position u in the range and one sample per replicate, in
/// replicate order (all its cases finished).
#[derive(Debug, Clone, PartialEq)]
pub struct Observed {
    pub u: f64,
    pub samples: Vec<Sample>,
}

/// What the search asks for, given the points so far. It is part of the service's OpenAPI
/// document (`GET /api/sweeps/{id}/target`), where schema names are global: other answers
/// there have a `TargetPoint` and an `Estimate` of their own, so this one is `TargetState`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, ToSchema)]
#[serde(rename_all = "snake_case")]
#[schema(as = TargetState)]
pub enum State {
    /// More points are to run (or are running).
    Running,
    Converged,
    NotBracketed,
    NotMonotone,
    BudgetSpent,
    /// A case of the sweep was cancelled, so the search adds nothing more. The search never
    /// returns it: the caller, which sees the cases' states, says so.
    Cancelled,
}

impl State {
    pub fn is_final(self) -> bool {
        self != State::Running
    }
}

/// A point's seed mean and its 95 % interval (over the replicates), in the metric's units.
#[derive(Debug, Clone, PartialEq)]
pub struct PointStats {
    pub u: f64,
    /// Null unless every replicate has a value.
    pub mean: Option<f64>,
    pub ci: Option<[f64; 2]>,
    /// Replicates with a value, with an undefined metric, and failed.
    pub defined: usize,
    pub undefined: usize,
    pub failed: usize,
}

/// The search's reading of the points so far.
#[derive(Debug, Clone, PartialEq)]
pub struct Assessment {
    pub state: State,
    /// The root in u and its 95 % interval in u (null until a bracket with a usable
    /// interval exists).
    pub estimate_u: Option<(f64, [f64; 2])>,
    /// When `state` is running: the u of the next point to run.
    pub next_u: Option<f64>,
    /// The u of the two neighbouring points whose means straddle the target.
    pub bracket_u: Option<(f64, f64)>,
    /// The points, in the order given.
    pub points: Vec<PointStats>,
    /// What the search did and why, for a reader.
    pub notes: Vec<String>,
}

/// The search's settings, as the sweep gives them.
#[derive(Clone, Copy)]
pub struct Settings<'a> {
    pub target: f64,
    /// Points at most, the two ends included.
    pub budget: usize,
    /// The widest 95 % interval that counts as converged, in the factor's units.
    pub tolerance: f64,
    /// The factor's value at u.
    pub x_of_u: &'a dyn Fn(f64) -> f64,
}

impl std::fmt::Debug for Settings<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Settings")
            .field("target", &self.target)
            .field("budget", &self.budget)
            .field("tolerance", &self.tolerance)
            .finish_non_exhaustive()
    }
}

/// Decides what comes next from the finished points. `points` must hold every point run,
/// in the order they were added, each with all of its replicates finished.
pub fn assess(points: &[Observed], s: &Settings) -> Assessment {
    let mut a = search(points, s);
    if a.state != State::Running || a.next_u.is_none() {
        return a;
    }
    // Converged: the interval and the bracket are narrower than the tolerance, and the
    // estimate moved less than half the tolerance with the last point. The interval
    // measures the noise only; the other two bound the error of reading a curved response
    // as a line between points far apart (the ends alone would otherwise "converge" on a
    // smooth response; with the bracket up to 10 tolerances wide, a decaying exponential's
    // interval covered its root in 86 % of draws instead of 95 %).
    let x = s.x_of_u;
    let narrow = a
        .estimate_u
        .is_some_and(|(_, [l, h])| (x(h) - x(l)).abs() < s.tolerance)
        && a.bracket_u
            .is_some_and(|(l, h)| (x(h) - x(l)).abs() < s.tolerance);
    let settled = || {
        let before = search(&points[..points.len() - 1], s).estimate_u;
        match (before, a.estimate_u) {
            (Some((r0, _)), Some((r1, _))) => (x(r1) - x(r0)).abs() < 0.5 * s.tolerance,
            _ => false,
        }
    };
    if narrow && !points.is_empty() && settled() {
        a.state = State::Converged;
        a.next_u = None;
    } else if points.len() >= s.budget {
        a.state = State::BudgetSpent;
        a.next_u = None;
    }
    a
}

/// One reading of the points: a final state where the points decide it (not bracketed, not
/// monotone, nothing usable left to try), else running with the next point, which
/// [`assess`] turns into converged or budget spent.
fn search(points: &[Observed], s: &Settings) -> Assessment {
    let x = s.x_of_u;
    let stats: Vec<PointStats> = points.iter().map(point_stats).collect();
    let mut a = Assessment {
        state: State::Running,
        estimate_u: None,
        next_u: None,
        bracket_u: None,
        points: stats.clone(),
        notes: Vec::new(),
    };
    for (p, st) in points.iter().zip(&stats) {
        if st.mean.is_none() {
            a.notes.push(format!(
                "point at {}: {} of {} replicates undefined, {} failed; left out of the means",
                show(x(p.u)),
                st.undefined,
                p.samples.len(),
                st.failed
            ));
        }
    }
    // Both ends first.
    for end in [0.0, 1.0] {
        if !points.iter().any(|p| p.u == end) {
            a.next_u = Some(end);
            return a;
        }
    }
    let mut tried: Vec<f64> = points.iter().map(|p| p.u).collect();
    tried.sort_by(f64::total_cmp);
    let mut usable: Vec<usize> = (0..points.len())
        .filter(|&i| stats[i].mean.is_some())
        .collect();
    usable.sort_by(|&i, &j| points[i].u.total_cmp(&points[j].u));
    if usable.len() < 2 {
        a.notes
            .push("fewer than two usable points: the next halves the widest gap".into());
        a.next_u = widest_gap(&tried, 0.0, 1.0);
        return a;
    }
    let mean = |i: usize| stats[i].mean.expect("usable");
    let above = |i: usize| mean(i) > s.target;
    let (lo, hi) = (usable[0], usable[usable.len() - 1]);
    let direction = (mean(hi) - mean(lo)).signum();

    // Monotone on the points run: no point beyond an end's mean, against the ends'
    // direction, by more than their paired 95 % interval. Testing each point against the
    // ends, not against its neighbours, keeps the points the search packs close around the
    // root (whose true differences are near zero) from raising false alarms by the dozen.
    for &k in &usable[1..usable.len() - 1] {
        for (from, to) in [(lo, k), (k, hi)] {
            let d = paired_diff(&points[from], &points[to]);
            if let Some((m, half)) = mean_interval(&d)
                && m * direction < 0.0
                && m.abs() > half
            {
                a.notes.push(format!(
                    "the mean goes from {} at {} to {} at {}, against the ends' direction, by \
                     more than its 95 % interval",
                    show(mean(from)),
                    show(x(points[from].u)),
                    show(mean(to)),
                    show(x(points[to].u)),
                ));
                a.state = State::NotMonotone;
                return a;
            }
        }
    }

    let crossings: Vec<(usize, usize)> = usable
        .windows(2)
        .filter(|w| above(w[0]) != above(w[1]))
        .map(|w| (w[0], w[1]))
        .collect();
    let Some(&(i, j)) = crossings.first() else {
        // No crossing among the usable points: the target lies beyond them. If the range's
        // end on that side is unusable, look between it and the last usable point; else
        // the ends do not bracket the target.
        let beyond_hi = above(hi) != (direction > 0.0);
        let (from, to) = if beyond_hi {
            (points[hi].u, 1.0)
        } else {
            (0.0, points[lo].u)
        };
        // The range's end on that side is unusable when the last usable point is not it.
        if to > from {
            a.notes.push(format!(
                "the target lies beyond the last usable point, {}: the next halves the gap \
                 toward the unusable end",
                show(x(if beyond_hi { from } else { to }))
            ));
            a.next_u = widest_gap(&tried, from, to);
            if a.next_u.is_none() {
                a.state = State::BudgetSpent;
            }
        } else {
            a.notes.push(format!(
                "the target {} lies outside the means at the ends, {} and {}",
                show(s.target),
                show(mean(lo)),
                show(mean(hi))
            ));
            a.state = State::NotBracketed;
        }
        return a;
    };
    if crossings.len() > 1 {
        a.notes.push(format!(
            "the means cross the target {} times; the first crossing is used",
            crossings.len()
        ));
    }
    let (ui, uj) = (points[i].u, points[j].u);
    let at = usable.iter().position(|&k| k == i).expect("i is usable");
    let sorted: Vec<&Observed> = usable.iter().map(|&k| &points[k]).collect();
    let fit = local_root(&sorted, at, s.target);
    a.bracket_u = Some((ui, uj));
    a.estimate_u = fit;
    // The next point: the fitted root, else the secant root of the pair's means, kept a
    // tenth of the bracket from its ends.
    let (di, dj) = (mean(i) - s.target, mean(j) - s.target);
    let secant = ui + (uj - ui) * (-di) / (dj - di);
    let root = fit.map_or(secant, |(r, _)| r);
    let margin = 0.1 * (uj - ui);
    a.next_u = Some(root.clamp(ui + margin, uj - margin));
    a
}

/// The middle of the widest gap between neighbouring tried points within [from, to].
fn widest_gap(tried: &[f64], from: f64, to: f64) -> Option<f64> {
    tried
        .windows(2)
        .filter(|w| w[0] >= from && w[1] <= to && w[1] > w[0])
        .max_by(|p, q| (p[1] - p[0]).total_cmp(&(q[1] - q[0])))
        .map(|w| 0.5 * (w[0] + w[1]))
}

fn point_stats(p: &Observed) -> PointStats {
    let values: Vec<f64> = p
        .samples
        .iter()
        .filter_map(|s| match s {
            Sample::Value(v) => Some(*v),
            _ => None,
        })
        .collect();
    let count = |k: Sample| p.samples.iter().filter(|s| **s == k).count();
    let complete = values.len() == p.samples.len() && !values.is_empty();
    let interval = complete.then(|| mean_interval(&values)).flatten();
    PointStats {
        u: p.u,
        mean: complete.then(|| values.iter().sum::<f64>() / values.len() as f64),
        ci: interval.map(|(m, h)| [m - h, m + h]),
        defined: values.len(),
        undefined: count(Sample::Undefined),
        failed: count(Sample::Failed),
    }
}

fn value(s: Sample) -> f64 {
    match s {
        Sample::Value(v) => v,
        _ => f64::NAN,
    }
}

/// Seed by seed, b minus a.
fn paired_diff(a: &Observed, b: &Observed) -> Vec<f64> {
    a.samples
        .iter()
        .zip(&b.samples)
        .map(|(x, y)| value(*y) - value(*x))
        .collect()
}

/// The mean and the half-width of its 95 % Student interval; None below two values.
fn mean_interval(values: &[f64]) -> Option<(f64, f64)> {
    let n = values.len();
    if n < 2 {
        return None;
    }
    let m = values.iter().sum::<f64>() / n as f64;
    let var = values.iter().map(|v| (v - m).powi(2)).sum::<f64>() / (n - 1) as f64;
    Some((m, t975(n - 1) * (var / n as f64).sqrt()))
}

/// The relative standard error a slope must reach before the search stops widening the
/// points it is fitted on.
const SLOPE_REL_ERROR: f64 = 0.1;

/// The root in u of a line through the bracketing pair `sorted[at]`, `sorted[at + 1]` (the
/// usable points in order of u, every replicate with a value), and its 95 % interval.
///
/// With seed k's values y_pk at the points u_p (n seeds), the slope b is the one within
/// seeds: each seed's values about its own mean, so the packing's shift of a seed, common
/// to its points, drops out of it. It is fitted on the pair and as many neighbours on each
/// side as it takes to know it to 10 % (its standard error over it; all the points if
/// never): the points the search packs around the root are too close together to tell a
/// slope from the noise (a slope from them alone made the interval too narrow: it covered
/// a known root in 60 % of draws), while a slope from the whole range is wrong where the
/// response curves (86 % on a decaying exponential). The level is the pair's, whose means
/// straddle the target: the root is r = ubar + (T - ybar) / b with ubar, ybar the pair's
/// mean u and grand mean. The delta method gives
/// Var(r) = [Var(ybar) + (r - ubar)^2 Var(b)] / b^2 (the inverse prediction of a
/// calibration line), with Var(ybar) from the spread of the pair's n seed means (the seed
/// noise, paired across the two points) and Var(b) = s^2 / (n Sum (u_p - ubar_fit)^2) from
/// the residuals s^2 within seeds; the interval is r +- t(n - 1) sqrt(Var(r)).
fn local_root(sorted: &[&Observed], at: usize, target: f64) -> Option<(f64, [f64; 2])> {
    let n = sorted.iter().map(|p| p.samples.len()).min()?;
    if n < 2 || at + 1 >= sorted.len() {
        return None;
    }
    let (mut lo, mut hi) = (at, at + 1);
    let (b, var_b) = loop {
        let fit = within_seed_slope(&sorted[lo..=hi], n);
        let good = fit.is_some_and(|(b, v)| v.sqrt() < SLOPE_REL_ERROR * b.abs());
        if good || (lo == 0 && hi + 1 == sorted.len()) {
            break fit?;
        }
        lo = lo.saturating_sub(1);
        hi = (hi + 1).min(sorted.len() - 1);
    };
    let pair = &sorted[at..=at + 1];
    let y = |p: usize, k: usize| value(pair[p].samples[k]);
    let ubar = 0.5 * (pair[0].u + pair[1].u);
    let seed_mean: Vec<f64> = (0..n).map(|k| 0.5 * (y(0, k) + y(1, k))).collect();
    let ybar = seed_mean.iter().sum::<f64>() / n as f64;
    let root = ubar + (target - ybar) / b;
    let var_ybar = seed_mean.iter().map(|m| (m - ybar).powi(2)).sum::<f64>() / ((n - 1) * n) as f64;
    let var_r = (var_ybar + (root - ubar).powi(2) * var_b) / (b * b);
    let half = t975(n - 1) * var_r.sqrt();
    (root.is_finite() && half.is_finite()).then_some((root, [root - half, root + half]))
}

/// The slope within seeds of `points` (n replicates each) and its variance.
fn within_seed_slope(points: &[&Observed], n: usize) -> Option<(f64, f64)> {
    let np = points.len();
    let y = |p: usize, k: usize| value(points[p].samples[k]);
    let ubar = points.iter().map(|p| p.u).sum::<f64>() / np as f64;
    let seed_mean: Vec<f64> = (0..n)
        .map(|k| (0..np).map(|p| y(p, k)).sum::<f64>() / np as f64)
        .collect();
    let suu: f64 = points.iter().map(|p| (p.u - ubar).powi(2)).sum();
    let suy: f64 = (0..np)
        .flat_map(|p| (0..n).map(move |k| (p, k)))
        .map(|(p, k)| (points[p].u - ubar) * (y(p, k) - seed_mean[k]))
        .sum();
    let b = suy / (n as f64 * suu);
    if !(b.is_finite() && b != 0.0) {
        return None;
    }
    let dof = n * (np - 1) - 1;
    let resid: f64 = (0..np)
        .flat_map(|p| (0..n).map(move |k| (p, k)))
        .map(|(p, k)| (y(p, k) - seed_mean[k] - b * (points[p].u - ubar)).powi(2))
        .sum();
    let var_b = if dof > 0 {
        resid / dof as f64 / (n as f64 * suu)
    } else {
        0.0
    };
    Some((b, var_b))
}

/// Student's t, two-sided 95 % (the 0.975 quantile), for `df` degrees of freedom.
fn t975(df: usize) -> f64 {
    const T: [f64; 30] = [
        12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179, 2.160,
        2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064, 2.060, 2.056,
        2.052, 2.048, 2.045, 2.042,
    ];
    match df {
        0 => f64::INFINITY,
        1..=30 => T[df - 1],
        // Beyond 30 the quantile is within 2 % of its limit; 2.0 keeps it on the safe side
        // up to df = 60, and 1.96 is the normal limit.
        31..=60 => 2.0,
        _ => 1.96,
    }
}

fn show(v: f64) -> String {
    format!("{}", (v * 1e4).round() / 1e4)
}

#[cfg(test)]
mod tests {
    use super::*;
    use mudcrack_engine::rng::Rng;

    fn normal(rng: &mut Rng) -> f64 {
        // Box-Muller.
        let u1 = rng.uniform().max(1e-300);
        let u2 = rng.uniform();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }

    /// Runs the search to its end on y_k(x) = f(x) + s_k + e: a seed effect s_k shared by
    /// every point (the pairing) and an independent error e.
    fn run(
        f: &dyn Fn(f64) -> f64,
        seed_sd: f64,
        noise_sd: f64,
        replicates: usize,
        settings: &Settings,
        rng: &mut Rng,
    ) -> Assessment {
        let shift: Vec<f64> = (0..replicates).map(|_| seed_sd * normal(rng)).collect();
        let mut points = Vec::new();
        loop {
            let a = assess(&points, settings);
            let Some(u) = a.next_u else { return a };
            assert_eq!(a.state, State::Running);
            let x = (settings.x_of_u)(u);
            let samples = shift
                .iter()
                .map(|s| Sample::Value(f(x) + s + noise_sd * normal(rng)))
                .collect();
            points.push(Observed { u, samples });
            assert!(
                points.len() <= settings.budget,
                "the budget bounds the points"
            );
        }
    }

    #[test]
    fn the_interval_covers_a_known_root_in_about_95_percent_of_draws() {
        // x in [0, 10], root 3.7 of a falling line with seed noise larger than the error:
        // the paired design's case. Tolerance 0 so every draw ends with its budget.
        let x_of_u = |u: f64| 10.0 * u;
        let s = Settings {
            target: 24.5,
            budget: 8,
            tolerance: 0.0,
            x_of_u: &x_of_u,
        };
        let f = |x: f64| 24.5 - 0.4 * (x - 3.7);
        let mut rng = Rng::new(11);
        let draws = 1000;
        let mut covered = 0;
        for _ in 0..draws {
            let a = run(&f, 0.3, 0.1, 5, &s, &mut rng);
            assert_eq!(a.state, State::BudgetSpent);
            let (_, [l, h]) = a.estimate_u.expect("bracketed: an estimate");
            if x_of_u(l) <= 3.7 && 3.7 <= x_of_u(h) {
                covered += 1;
            }
        }
        let rate = covered as f64 / draws as f64;
        println!("coverage {rate} over {draws} draws");
        // 1000 draws: the binomial standard error at 0.95 is 0.007.
        assert!((0.925..=0.975).contains(&rate), "coverage {rate}");
    }

    #[test]
    fn a_curved_response_on_a_log_range_converges_inside_the_tolerance() {
        // A decreasing exponential in x over a log range [75, 750]; the root is where
        // 30 exp(-x / 400) = 20: x = 400 ln 1.5 = 162.19.
        let x_of_u = |u: f64| (75f64.ln() + (750f64.ln() - 75f64.ln()) * u).exp();
        let s = Settings {
            target: 20.0,
            budget: 12,
            tolerance: 10.0,
            x_of_u: &x_of_u,
        };
        let f = |x: f64| 30.0 * (-x / 400.0).exp();
        let mut rng = Rng::new(5);
        let mut covered = 0;
        for _ in 0..200 {
            let a = run(&f, 0.05, 0.02, 5, &s, &mut rng);
            assert_eq!(a.state, State::Converged, "{:?}", a.notes);
            let (r, [l, h]) = a.estimate_u.unwrap();
            assert!(x_of_u(h) - x_of_u(l) < 10.0);
            assert!((x_of_u(r) - 162.19).abs() < 10.0, "root {}", x_of_u(r));
            let c = x_of_u(l) <= 162.19 && 162.19 <= x_of_u(h);
            covered += usize::from(c);
        }
        println!("covered {covered} of 200");
        assert!(covered >= 180, "covered {covered} of 200");
    }

    #[test]
    fn a_target_beyond_both_ends_is_not_bracketed_and_names_the_end_values() {
        let x_of_u = |u: f64| u;
        let s = Settings {
            target: 5.0,
            budget: 8,
            tolerance: 0.01,
            x_of_u: &x_of_u,
        };
        let a = run(&|x| x, 0.0, 0.01, 3, &s, &mut Rng::new(1));
        assert_eq!(a.state, State::NotBracketed);
        assert!(a.estimate_u.is_none());
        assert_eq!(a.points.len(), 2);
        assert!(
            a.notes[0].contains("outside the means at the ends"),
            "{:?}",
            a.notes
        );
    }

    #[test]
    fn a_response_that_turns_back_is_not_monotone() {
        // Rises steeply to the middle, then falls to 1 at the end: the ends bracket 0.5, and
        // the secant point (u = 0.5, value 1.5) lies above the end's 1.0 by far more than
        // the noise.
        let x_of_u = |u: f64| u;
        let s = Settings {
            target: 0.5,
            budget: 8,
            tolerance: 0.001,
            x_of_u: &x_of_u,
        };
        let f = |x: f64| if x <= 0.5 { 3.0 * x } else { 1.5 - (x - 0.5) };
        let a = run(&f, 0.0, 0.01, 4, &s, &mut Rng::new(2));
        assert_eq!(a.state, State::NotMonotone, "{:?}", a.notes);
        assert_eq!(a.points.len(), 3);
    }

    #[test]
    fn a_tolerance_below_the_noise_spends_the_budget_with_an_estimate() {
        let x_of_u = |u: f64| u;
        let s = Settings {
            target: 0.3,
            budget: 5,
            tolerance: 1e-6,
            x_of_u: &x_of_u,
        };
        let a = run(&|x| x, 0.05, 0.05, 3, &s, &mut Rng::new(3));
        assert_eq!(a.state, State::BudgetSpent);
        assert_eq!(a.points.len(), 5);
        assert!(a.estimate_u.is_some());
    }

    #[test]
    fn an_undefined_end_is_searched_inward_and_said() {
        // Above x = 0.8 the metric is undefined (say, no main crack): the search looks
        // between the usable end and the undefined one, then brackets the root at 0.7.
        let x_of_u = |u: f64| u;
        let s = Settings {
            target: 0.7,
            budget: 10,
            tolerance: 0.02,
            x_of_u: &x_of_u,
        };
        let mut points: Vec<Observed> = Vec::new();
        let a = loop {
            let a = assess(&points, &s);
            let Some(u) = a.next_u else { break a };
            let sample = |k: usize| {
                if u > 0.8 {
                    Sample::Undefined
                } else {
                    Sample::Value(u + 0.001 * k as f64)
                }
            };
            points.push(Observed {
                u,
                samples: (0..3).map(sample).collect(),
            });
        };
        assert_eq!(a.state, State::Converged, "{:?}", a.notes);
        let (r, _) = a.estimate_u.unwrap();
        assert!((r - 0.699).abs() < 0.01, "root {r}");
        assert!(
            a.notes.iter().any(|n| n.contains("undefined")),
            "{:?}",
            a.notes
        );
        assert_eq!(a.points[1].undefined, 3);
    }

    #[test]
    fn t_quantiles_match_the_table_values() {
        // Student's t at 0.975: 12.706 (1 df), 2.776 (4), 2.042 (30); the normal 1.960.
        assert_eq!(t975(1), 12.706);
        assert_eq!(t975(4), 2.776);
        assert_eq!(t975(30), 2.042);
        assert_eq!(t975(1000), 1.96);
    }
}
