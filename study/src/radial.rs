//! The radial signature of a set of seeds, the figures the radial-cracks target is stated in:
//!
//! - (a) the share of main cracks that start at the base (`Crack::bottom_initiated`);
//! - (b) the correlation of a crack's angle with the position of its lower end along the bar
//!   (-1 left end .. +1 right end; angles are positive leaning right going up, so cracks
//!   that lean outward correlate positively); the share of the cracks in the outer quarters
//!   (|position| > 0.5) that lean outward by at least 20 deg; the share of those in the
//!   middle half within 15 deg of vertical;
//! - (c) the main cracks per seed, and the water content of each seed's first main crack
//!   (the highest initiation w among its main cracks), averaged over seeds.
//!
//! A crack's angle is read two ways ([`Reading`]): the principal axis of its micro-cracks,
//! or the line joining its lowest and highest micro-cracks, as the paper reads Fig. 11 ("the
//! top and bottom particles of each crack").
//!
//! The cracks of one seed are not independent, so each figure's 95 % interval is a
//! percentile bootstrap over seeds: resample the seeds with replacement, pool their cracks,
//! compute the figure. `examples/radial_signature.py` computes the same figures from a live
//! service, by the same quantile rule (with Python's generator, so its intervals differ in
//! the last digits).

use mudcrack_engine::cracks::Crack;
use mudcrack_engine::rng::Rng;

/// Resamples of a bootstrap, and the seed of its generator (fixed: a report repeats).
const RESAMPLES: usize = 2000;
const BOOTSTRAP_SEED: u64 = 20_261_216;

/// A crack in the outer quarters has its lower end beyond this relative position.
pub const OUTER: f64 = 0.5;
/// Outward by at least this, in the outer quarters; within this of vertical, in the middle.
pub const OUTWARD_DEG: f64 = 20.0;
pub const VERTICAL_DEG: f64 = 15.0;

/// How a crack's angle is read.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Reading {
    /// The principal axis of its micro-cracks (`Crack::angle_deg`).
    Axis,
    /// The line joining its lowest and highest micro-cracks (`Crack::ends_angle_deg`).
    Ends,
}

impl Reading {
    pub fn angle(self, c: &Crack) -> f64 {
        match self {
            Reading::Axis => c.angle_deg,
            Reading::Ends => c.ends_angle_deg,
        }
    }

    pub fn text(self) -> &'static str {
        match self {
            Reading::Axis => "principal axis",
            Reading::Ends => "line joining the ends",
        }
    }
}

/// One seed's main cracks, with its bar's length.
#[derive(Debug, Clone, Copy)]
pub struct Seed<'a> {
    pub length_mm: f64,
    pub cracks: &'a [Crack],
}

/// The figures of one set of seeds; NaN where a figure has nothing to count (no crack in
/// the outer quarters, fewer than three cracks for a correlation).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Signature {
    pub from_base: f64,
    pub r: f64,
    pub outer_outward: f64,
    pub middle_vertical: f64,
    pub per_seed: f64,
    pub first_w: f64,
}

/// Which figure of a [`Signature`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Figure {
    FromBase,
    Correlation,
    OuterOutward,
    MiddleVertical,
    PerSeed,
    FirstW,
}

impl Figure {
    pub const ALL: [Figure; 6] = [
        Figure::FromBase,
        Figure::Correlation,
        Figure::OuterOutward,
        Figure::MiddleVertical,
        Figure::PerSeed,
        Figure::FirstW,
    ];

    /// The figure's name in the report's tables.
    pub fn label(self) -> &'static str {
        match self {
            Figure::FromBase => "(a) share of main cracks from the base",
            Figure::Correlation => "(b) correlation of angle with the lower end's position",
            Figure::OuterOutward => "(b) share of outer-quarter cracks leaning outward >= 20 deg",
            Figure::MiddleVertical => "(b) share of middle-half cracks within 15 deg of vertical",
            Figure::PerSeed => "(c) main cracks per seed",
            Figure::FirstW => "(c) w at the first main crack (%)",
        }
    }

    pub fn of(self, s: &Signature) -> f64 {
        match self {
            Figure::FromBase => s.from_base,
            Figure::Correlation => s.r,
            Figure::OuterOutward => s.outer_outward,
            Figure::MiddleVertical => s.middle_vertical,
            Figure::PerSeed => s.per_seed,
            Figure::FirstW => s.first_w,
        }
    }

    /// Whether the figure is a share (printed in percent).
    pub fn is_share(self) -> bool {
        matches!(
            self,
            Figure::FromBase | Figure::OuterOutward | Figure::MiddleVertical
        )
    }
}

/// Position of a crack's lower end along the bar, -1 (left end) .. 1 (right end).
pub fn position(length_mm: f64, c: &Crack) -> f64 {
    let half = length_mm / 2.0;
    (c.bottom_x_m * 1e3 - half) / half
}

/// Whether a crack in the outer quarters leans outward: its angle has the sign of its
/// position (a right-hand crack leans right going up) and is at least `OUTWARD_DEG`.
fn leans_outward(angle: f64, pos: f64) -> bool {
    angle.abs() >= OUTWARD_DEG && angle.signum() == pos.signum()
}

/// The share of `items` satisfying `hit`; NaN for none.
fn share<T>(items: &[T], hit: impl Fn(&T) -> bool) -> f64 {
    if items.is_empty() {
        return f64::NAN;
    }
    items.iter().filter(|x| hit(x)).count() as f64 / items.len() as f64
}

/// Pearson's correlation; NaN for fewer than three pairs or a constant coordinate.
pub fn pearson(pairs: &[(f64, f64)]) -> f64 {
    if pairs.len() < 3 {
        return f64::NAN;
    }
    let n = pairs.len() as f64;
    let mx = pairs.iter().map(|p| p.0).sum::<f64>() / n;
    let my = pairs.iter().map(|p| p.1).sum::<f64>() / n;
    let (mut sxy, mut sxx, mut syy) = (0.0, 0.0, 0.0);
    for &(x, y) in pairs {
        sxy += (x - mx) * (y - my);
        sxx += (x - mx).powi(2);
        syy += (y - my).powi(2);
    }
    if sxx > 0.0 && syy > 0.0 {
        sxy / (sxx * syy).sqrt()
    } else {
        f64::NAN
    }
}

/// The figures of `seeds`, angles read as `reading`.
pub fn signature(seeds: &[Seed], reading: Reading) -> Signature {
    // (position of the lower end, angle, from the base) of every crack, pooled.
    let cracks: Vec<(f64, f64, bool)> = seeds
        .iter()
        .flat_map(|s| {
            s.cracks.iter().map(|c| {
                (
                    position(s.length_mm, c),
                    reading.angle(c),
                    c.bottom_initiated,
                )
            })
        })
        .collect();
    // The angle figures count only cracks with an angle (a summary from before the ends
    // angle existed has none), so that a missing angle is not read as a miss.
    let angled: Vec<&(f64, f64, bool)> = cracks.iter().filter(|c| c.1.is_finite()).collect();
    let pairs: Vec<(f64, f64)> = angled.iter().map(|c| (c.0, c.1)).collect();
    let (outer, middle): (Vec<&(f64, f64, bool)>, Vec<_>) =
        angled.iter().partition(|c| c.0.abs() > OUTER);
    let firsts: Vec<f64> = seeds
        .iter()
        .filter_map(|s| s.cracks.iter().map(|c| c.initiation_w_pct).reduce(f64::max))
        .collect();
    let mean = |v: &[f64]| {
        if v.is_empty() {
            f64::NAN
        } else {
            v.iter().sum::<f64>() / v.len() as f64
        }
    };
    let counts: Vec<f64> = seeds.iter().map(|s| s.cracks.len() as f64).collect();
    Signature {
        from_base: share(&cracks, |c| c.2),
        r: pearson(&pairs),
        outer_outward: share(&outer, |c| leans_outward(c.1, c.0)),
        middle_vertical: share(&middle, |c| c.1.abs() <= VERTICAL_DEG),
        per_seed: mean(&counts),
        first_w: mean(&firsts),
    }
}

/// A figure with its 95 % percentile interval over seed resamples (`None`: fewer than half
/// the resamples define the figure, or the figure itself is undefined).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimate {
    pub value: f64,
    pub interval: Option<(f64, f64)>,
}

/// Every figure of `seeds` with its bootstrap interval.
pub fn estimates(seeds: &[Seed], reading: Reading) -> [Estimate; 6] {
    let whole = signature(seeds, reading);
    let mut rng = Rng::new(BOOTSTRAP_SEED);
    let mut draws: Vec<Signature> = Vec::with_capacity(RESAMPLES);
    let mut sample = Vec::with_capacity(seeds.len());
    if !seeds.is_empty() {
        for _ in 0..RESAMPLES {
            sample.clear();
            for _ in 0..seeds.len() {
                let k = ((rng.uniform() * seeds.len() as f64) as usize).min(seeds.len() - 1);
                sample.push(seeds[k]);
            }
            draws.push(signature(&sample, reading));
        }
    }
    Figure::ALL.map(|f| {
        let value = f.of(&whole);
        let mut v: Vec<f64> = draws
            .iter()
            .map(|s| f.of(s))
            .filter(|x| !x.is_nan())
            .collect();
        let interval = (value.is_finite() && v.len() >= RESAMPLES / 2).then(|| {
            v.sort_by(f64::total_cmp);
            // As examples/radial_signature.py: as many draws below the lower end as above
            // the upper one (50 of 2,000 each).
            let n = v.len();
            let lo = ((0.025 * n as f64) as usize).min(n - 1);
            let hi = ((0.975 * n as f64) as usize).saturating_sub(1).min(n - 1);
            (v[lo], v[hi])
        });
        Estimate { value, interval }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A main crack whose lower end is at `x_mm` on a 90 mm bar, at `angle` (both readings),
    /// started at w and at the base or not.
    fn crack(x_mm: f64, angle: f64, w: f64, base: bool) -> Crack {
        Crack {
            id: 1,
            initiation_time_s: 0.0,
            initiation_w_pct: w,
            initiation_x_m: x_mm * 1e-3,
            initiation_y_m: 0.0,
            bottom_initiated: base,
            angle_deg: angle,
            ends_angle_deg: angle + 1.0,
            height_fraction: 0.5,
            length_mm: 10.0,
            mean_width_mm: None,
            max_width_mm: None,
            microcracks: 10,
            tension_breaks: 10,
            shear_breaks: 0,
            bottom_x_m: x_mm * 1e-3,
            bottom_y_m: 0.0,
            top_x_m: x_mm * 1e-3,
            top_y_m: 0.01,
        }
    }

    #[test]
    fn figures_of_a_hand_made_pattern() {
        // Seed 1: edge cracks at 10 and 80 mm (positions -7/9 and +7/9) leaning outward at
        // -50 and +45 deg, a middle crack at 45 mm, vertical; all from the base but the
        // middle one. Seed 2: one middle crack at 40 mm leaning 30 deg (not vertical).
        let s1 = [
            crack(10.0, -50.0, 25.0, true),
            crack(45.0, 2.0, 24.6, false),
            crack(80.0, 45.0, 24.8, true),
        ];
        let s2 = [crack(40.0, 30.0, 24.0, true)];
        let seeds = [
            Seed {
                length_mm: 90.0,
                cracks: &s1,
            },
            Seed {
                length_mm: 90.0,
                cracks: &s2,
            },
        ];
        let s = signature(&seeds, Reading::Axis);
        assert_eq!(s.from_base, 0.75);
        assert_eq!(s.outer_outward, 1.0);
        // Middle half: 2 deg is within 15 of vertical, 30 deg is not.
        assert_eq!(s.middle_vertical, 0.5);
        assert_eq!(s.per_seed, 2.0);
        // First main crack: 25.0 in seed 1, 24.0 in seed 2.
        assert_eq!(s.first_w, 24.5);
        // Pearson by hand: x = (-7/9, 0, 7/9, -1/9), y = (-50, 2, 45, 30); means -1/36 and
        // 6.75; sxy = 71.3056, sxx = 1.21914, syy = 5246.75:
        // r = 71.3056 / sqrt(1.21914 * 5246.75) = 0.8916.
        assert!((s.r - 0.8916).abs() < 1e-4, "{}", s.r);
        // The ends reading adds 1 deg to every angle: the same correlation, and the middle
        // crack at 2 deg (now 3) stays vertical.
        let e = signature(&seeds, Reading::Ends);
        assert!((e.r - s.r).abs() < 1e-12);
        assert_eq!(e.middle_vertical, 0.5);
    }

    #[test]
    fn inward_or_shallow_edge_cracks_do_not_count_as_outward() {
        let cracks = [
            crack(5.0, 30.0, 25.0, true),      // left end leaning right: inward
            crack(85.0, 10.0, 25.0, true),     // right end, outward but under 20 deg
            crack(88.0, 25.0, 25.0, true),     // right end, outward
            crack(2.0, f64::NAN, 25.0, false), // no angle: left out of the angle figures
        ];
        let seeds = [Seed {
            length_mm: 90.0,
            cracks: &cracks,
        }];
        let s = signature(&seeds, Reading::Axis);
        assert!((s.outer_outward - 1.0 / 3.0).abs() < 1e-12);
        assert!(s.r.is_finite(), "the three angled cracks still correlate");
        assert_eq!(
            s.from_base, 0.75,
            "the share from the base counts every crack"
        );
        assert!(s.middle_vertical.is_nan(), "no crack in the middle half");
    }

    #[test]
    fn intervals_cover_the_figure_and_collapse_on_identical_seeds() {
        let a = [
            crack(10.0, -40.0, 25.0, true),
            crack(80.0, 35.0, 24.5, false),
        ];
        let b = [crack(45.0, 5.0, 24.0, true)];
        let seeds: Vec<Seed> = (0..10)
            .map(|k| Seed {
                length_mm: 90.0,
                cracks: if k % 2 == 0 { &a } else { &b },
            })
            .collect();
        for e in estimates(&seeds, Reading::Axis) {
            let (lo, hi) = e.interval.expect("defined");
            assert!(lo <= e.value && e.value <= hi, "{e:?}");
        }
        // Ten copies of one seed: every resample is that seed, the interval is a point.
        let same: Vec<Seed> = (0..10)
            .map(|_| Seed {
                length_mm: 90.0,
                cracks: &a,
            })
            .collect();
        let per_seed = estimates(&same, Reading::Axis)[4];
        assert_eq!(per_seed.interval, Some((2.0, 2.0)));
        // One seed's two cracks are too few for a correlation: no value, no interval.
        let r = estimates(&same[..1], Reading::Axis)[1];
        assert!(r.value.is_nan() && r.interval.is_none());
    }
}
