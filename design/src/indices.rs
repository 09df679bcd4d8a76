//! Sensitivity indices from a design and its outputs: Morris's mu, mu* and sigma, and
//! Sobol's first-order, total and second-order indices, each with a bootstrap interval, and
//! the noise floor that seed noise alone would give.
//!
//! The outputs are per design point and per replicate (`outputs[point][replicate]`, `None`
//! where a case is not done or its metric is undefined). Replicate k of every point runs
//! the same seed, so a difference between two points is the mean of the replicate-wise
//! differences over the seeds both have: the seed noise they share cancels, as it does in
//! the noise floor measured from the same differences, also where a seed is missing at one
//! of them (a width is undefined for a seed without a crack). A point's own output (Sobol's
//! yA, yB and the variance V) is the mean of the replicates it has.
//! Nothing here knows of the service; of the engine it uses only the seeded generator.

use mudcrack_engine::rng::Rng;

use crate::sampling::{MorrisDesign, Role, SaltelliDesign};

/// Resamples of every bootstrap interval.
const BOOTSTRAP_RESAMPLES: usize = 1000;
/// Seed of the bootstrap's draws, so an answer reads the same every time.
const BOOTSTRAP_SEED: u64 = 0x5eed_5eed;

/// An estimate with its 95 % percentile bootstrap interval (`None` where fewer than two
/// units could be resampled).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Estimate {
    pub value: f64,
    pub ci: Option<[f64; 2]>,
}

/// Morris's measures of one factor, in the metric's units per whole range of the factor
/// (an elementary effect on the unit cube).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct MorrisIndex {
    /// The factor, by its dotted name.
    pub factor: String,
    pub mu: Estimate,
    pub mu_star: Estimate,
    pub sigma: Estimate,
    /// Elementary effects it is computed from (one per trajectory with both points).
    pub effects: usize,
    /// False where mu*'s interval reaches down to the noise floor; `None` without a floor.
    pub above_noise: Option<bool>,
}

#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct MorrisResult {
    pub factors: Vec<MorrisIndex>,
    /// The mu* a factor with no effect would get from seed noise: sqrt(2/pi) sigma_EE,
    /// the mean of |N(0, sigma_EE^2)|, where sigma_EE^2 is the variance of a point-mean
    /// elementary effect measured from the replicates. `None` with one replicate.
    pub noise_floor: Option<f64>,
}

/// Morris's elementary effects EE = (y(x + step e_i) - y(x)) / step; mu is their mean, mu*
/// the mean of |EE| (Campolongo et al. 2007), sigma their standard deviation (n - 1).
/// The bootstrap resamples each factor's effects, one per trajectory. `names` are the
/// factors' names in the design's order.
pub fn morris(
    design: &MorrisDesign,
    outputs: &[Vec<Option<f64>>],
    names: &[String],
) -> MorrisResult {
    let d = design.factors;
    let stride = d + 1;
    // effects[i]: (trajectory, EE) of factor i.
    let mut effects: Vec<Vec<(usize, f64)>> = vec![Vec::new(); d];
    // Variances of point-mean elementary effects, from replicate-wise effects.
    let mut noise = Vec::new();
    for (t, traj) in design.trajectories.iter().enumerate() {
        for (j, &(i, step)) in traj.steps.iter().enumerate() {
            let (p, q) = (t * stride + j, t * stride + j + 1);
            let paired: Vec<f64> = paired_differences(&outputs[p], &outputs[q])
                .map(|dy| dy / step)
                .collect();
            if !paired.is_empty() {
                effects[i].push((t, mean_of(&paired)));
            }
            if let Some(v) = variance_of_mean(&paired) {
                noise.push(v);
            }
        }
    }
    let noise_floor =
        (!noise.is_empty()).then(|| (2.0 / std::f64::consts::PI).sqrt() * mean_of(&noise).sqrt());
    let mut rng = Rng::new(BOOTSTRAP_SEED);
    let factors = effects
        .iter()
        .zip(names)
        .map(|(ee, name)| {
            let values: Vec<f64> = ee.iter().map(|e| e.1).collect();
            let measures = |v: &[f64]| {
                let abs: Vec<f64> = v.iter().map(|x| x.abs()).collect();
                [mean_of(v), mean_of(&abs), std_dev(v)]
            };
            let point = measures(&values);
            let boots = bootstrap(values.len(), &mut rng, |pick| {
                let v: Vec<f64> = pick.iter().map(|&k| values[k]).collect();
                measures(&v).to_vec()
            });
            let est = |m: usize| Estimate {
                value: point[m],
                ci: boots.as_ref().map(|b| percentile_interval(b, m)),
            };
            let mu_star = est(1);
            MorrisIndex {
                factor: name.clone(),
                mu: est(0),
                above_noise: noise_floor.and_then(|f| mu_star.ci.map(|ci| ci[0] > f)),
                mu_star,
                sigma: est(2),
                effects: values.len(),
            }
        })
        .collect();
    MorrisResult {
        factors,
        noise_floor,
    }
}

/// Sobol's indices of one factor.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct SobolIndex {
    /// The factor, by its dotted name.
    pub factor: String,
    pub s1: Estimate,
    pub st: Estimate,
    /// Sample rows it is computed from (rows with A, B and AB_i).
    pub rows: usize,
    /// False where ST's interval reaches down to the noise floor; `None` without a floor.
    pub above_noise: Option<bool>,
}

#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct SobolResult {
    pub factors: Vec<SobolIndex>,
    /// S2 of each pair (i, j), i < j, in order, when the design has BA matrices.
    pub second_order: Vec<(usize, usize, Estimate)>,
    /// Output variance (of the point means of A and B) the indices are shares of.
    pub variance: f64,
    /// The ST a factor with no effect would get from seed noise: sigma_d^2 / (2 V), where
    /// sigma_d^2 is the variance of a point-mean difference y(A) - y(AB_i) measured from
    /// the replicates (Jansen's estimator of such a factor: half the mean squared noise).
    /// An S1 of no effect is 0 within its interval. `None` with one replicate.
    pub noise_floor: Option<f64>,
}

/// Saltelli et al. (2010): S1_i = mean(yB (yAB_i - yA)) / V, ST_i (Jansen) =
/// mean((yA - yAB_i)^2) / 2V, and (Saltelli 2002) S2_ij = mean(yBA_i yAB_j - yA yB) / V
/// minus S1_i and S1_j, with V the variance of yA and yB together. Outputs are centred on
/// the mean of yA and yB first, which leaves the indices' expectations as they are and
/// lowers their variance. yAB_i - yA is paired by seed (module doc); S2's products of
/// points cannot be, and use each point's mean. The bootstrap resamples sample rows.
pub fn sobol(
    design: &SaltelliDesign,
    outputs: &[Vec<Option<f64>>],
    names: &[String],
) -> SobolResult {
    let d = design.factors;
    let stride = design.stride();
    let mean = point_means(outputs);
    let at = |j: usize, role: Role| {
        let k = (0..stride)
            .find(|&k| design.role(k) == role)
            .expect("a role of the design");
        j * stride + k
    };
    let ab: Vec<f64> = (0..design.n)
        .flat_map(|j| [mean[at(j, Role::A)], mean[at(j, Role::B)]])
        .flatten()
        .collect();
    let centre = mean_of(&ab);
    let variance = population_variance(&ab);
    let y = |p: usize| mean[p].map(|v| v - centre);
    // Rows with A and B, and per factor those with AB_i too.
    let rows: Vec<usize> = (0..design.n)
        .filter(|&j| y(at(j, Role::A)).is_some() && y(at(j, Role::B)).is_some())
        .collect();
    // yAB_i - yA per factor and row, over the seeds both have (`None`: no such seed).
    let mut shift = vec![vec![None; design.n]; d];
    let mut noise = Vec::new();
    for (i, column) in shift.iter_mut().enumerate() {
        for (j, cell) in column.iter_mut().enumerate() {
            let diffs: Vec<f64> =
                paired_differences(&outputs[at(j, Role::A)], &outputs[at(j, Role::AB(i))])
                    .collect();
            if !diffs.is_empty() {
                *cell = Some(mean_of(&diffs));
            }
            if let Some(v) = variance_of_mean(&diffs) {
                noise.push(v);
            }
        }
    }
    let noise_floor =
        (!noise.is_empty() && variance > 0.0).then(|| mean_of(&noise) / (2.0 * variance));
    let mut rng = Rng::new(BOOTSTRAP_SEED);
    let mut factors = Vec::with_capacity(d);
    for (column, name) in shift.iter().zip(names) {
        // (yA, yB, yAB_i) per usable row, yAB_i as yA plus the paired difference.
        let triples: Vec<[f64; 3]> = rows
            .iter()
            .filter_map(|&j| {
                let ya = y(at(j, Role::A))?;
                Some([ya, y(at(j, Role::B))?, ya + column[j]?])
            })
            .collect();
        let indices = |t: &[[f64; 3]]| {
            let v = population_variance(&t.iter().flat_map(|r| [r[0], r[1]]).collect::<Vec<_>>());
            let s1 = mean_of(&t.iter().map(|r| r[1] * (r[2] - r[0])).collect::<Vec<_>>()) / v;
            let st =
                mean_of(&t.iter().map(|r| (r[0] - r[2]).powi(2)).collect::<Vec<_>>()) / (2.0 * v);
            vec![s1, st]
        };
        let point = indices(&triples);
        let boots = bootstrap(triples.len(), &mut rng, |pick| {
            let t: Vec<[f64; 3]> = pick.iter().map(|&k| triples[k]).collect();
            indices(&t)
        });
        let est = |m: usize| Estimate {
            value: point[m],
            ci: boots.as_ref().map(|b| percentile_interval(b, m)),
        };
        let st = est(1);
        factors.push(SobolIndex {
            factor: name.clone(),
            s1: est(0),
            above_noise: noise_floor.and_then(|f| st.ci.map(|ci| ci[0] > f)),
            st,
            rows: triples.len(),
        });
    }
    let mut second_order = Vec::new();
    if design.second_order {
        for i in 0..d {
            for k in i + 1..d {
                // (yA, yB, yAB_i, yAB_k, yBA_i) per usable row.
                let rows5: Vec<[f64; 5]> = rows
                    .iter()
                    .filter_map(|&j| {
                        Some([
                            y(at(j, Role::A))?,
                            y(at(j, Role::B))?,
                            y(at(j, Role::AB(i)))?,
                            y(at(j, Role::AB(k)))?,
                            y(at(j, Role::BA(i)))?,
                        ])
                    })
                    .collect();
                let s2 = |t: &[[f64; 5]]| {
                    let v = population_variance(
                        &t.iter().flat_map(|r| [r[0], r[1]]).collect::<Vec<_>>(),
                    );
                    let m = |f: &dyn Fn(&[f64; 5]) -> f64| {
                        mean_of(&t.iter().map(f).collect::<Vec<_>>())
                    };
                    let vik = m(&|r| r[4] * r[3] - r[0] * r[1]) / v;
                    let si = m(&|r| r[1] * (r[2] - r[0])) / v;
                    let sk = m(&|r| r[1] * (r[3] - r[0])) / v;
                    vec![vik - si - sk]
                };
                let value = s2(&rows5)[0];
                let boots = bootstrap(rows5.len(), &mut rng, |pick| {
                    let t: Vec<[f64; 5]> = pick.iter().map(|&q| rows5[q]).collect();
                    s2(&t)
                });
                second_order.push((
                    i,
                    k,
                    Estimate {
                        value,
                        ci: boots.as_ref().map(|b| percentile_interval(b, 0)),
                    },
                ));
            }
        }
    }
    SobolResult {
        factors,
        second_order,
        variance,
        noise_floor,
    }
}

/// The mean of each point's replicates that it has.
fn point_means(outputs: &[Vec<Option<f64>>]) -> Vec<Option<f64>> {
    outputs
        .iter()
        .map(|reps| {
            let have: Vec<f64> = reps.iter().flatten().copied().collect();
            (!have.is_empty()).then(|| mean_of(&have))
        })
        .collect()
}

/// y_k(q) - y_k(p) for the replicates k both points have.
fn paired_differences<'a>(
    p: &'a [Option<f64>],
    q: &'a [Option<f64>],
) -> impl Iterator<Item = f64> + 'a {
    p.iter().zip(q).filter_map(|(a, b)| Some((*b)? - (*a)?))
}

/// The variance of the mean of `x`: s^2 / n with s^2 the sample variance (n - 1);
/// `None` for fewer than two values.
fn variance_of_mean(x: &[f64]) -> Option<f64> {
    (x.len() >= 2).then(|| std_dev(x).powi(2) / x.len() as f64)
}

fn mean_of(x: &[f64]) -> f64 {
    if x.is_empty() {
        return f64::NAN;
    }
    x.iter().sum::<f64>() / x.len() as f64
}

/// Sample standard deviation (n - 1); NaN for fewer than two values.
fn std_dev(x: &[f64]) -> f64 {
    if x.len() < 2 {
        return f64::NAN;
    }
    let m = mean_of(x);
    (x.iter().map(|v| (v - m).powi(2)).sum::<f64>() / (x.len() - 1) as f64).sqrt()
}

fn population_variance(x: &[f64]) -> f64 {
    let m = mean_of(x);
    mean_of(&x.iter().map(|v| (v - m).powi(2)).collect::<Vec<_>>())
}

/// `BOOTSTRAP_RESAMPLES` resamples of `units` units drawn with replacement, each giving
/// `stat`'s values; `None` for fewer than two units. A running study resamples the units
/// it has.
fn bootstrap(
    units: usize,
    rng: &mut Rng,
    stat: impl Fn(&[usize]) -> Vec<f64>,
) -> Option<Vec<Vec<f64>>> {
    if units < 2 {
        return None;
    }
    let mut pick = vec![0usize; units];
    Some(
        (0..BOOTSTRAP_RESAMPLES)
            .map(|_| {
                for p in pick.iter_mut() {
                    *p = (rng.next_u64() % units as u64) as usize;
                }
                stat(&pick)
            })
            .collect(),
    )
}

/// The 2.5th and 97.5th percentiles of measure `m` over the resamples (NaNs left out).
fn percentile_interval(boots: &[Vec<f64>], m: usize) -> [f64; 2] {
    let mut v: Vec<f64> = boots
        .iter()
        .map(|b| b[m])
        .filter(|x| x.is_finite())
        .collect();
    if v.is_empty() {
        return [f64::NAN, f64::NAN];
    }
    v.sort_by(f64::total_cmp);
    let at = |q: f64| v[((q * (v.len() - 1) as f64).round() as usize).min(v.len() - 1)];
    [at(0.025), at(0.975)]
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Factor names `f0`, `f1`, ... for designs of `d` factors.
    fn names(d: usize) -> Vec<String> {
        (0..d).map(|i| format!("f{i}")).collect()
    }
    use std::f64::consts::PI;

    /// Outputs of a deterministic function: one replicate per point.
    fn outputs_of(points: &[Vec<f64>], f: impl Fn(&[f64]) -> f64) -> Vec<Vec<Option<f64>>> {
        points.iter().map(|x| vec![Some(f(x))]).collect()
    }

    fn inside(e: &Estimate, truth: f64) -> bool {
        let ci = e.ci.expect("an interval");
        ci[0] <= truth && truth <= ci[1]
    }

    #[test]
    fn ishigami_indices_lie_within_their_intervals_at_n_4096() {
        // Ishigami and Homma (1990), a = 7, b = 0.1, x in [-pi, pi]^3. Analytically
        // (Sobol' and Levitan 1999): V = a^2/8 + b pi^4/5 + b^2 pi^8/18 + 1/2 = 13.845;
        // V1 = (1 + b pi^4/5)^2 / 2 = 4.346, V2 = a^2/8 = 6.125, V3 = 0,
        // V13 = b^2 pi^8 (1/18 - 1/50) = 3.374; so S1 = 0.314, 0.442, 0 and
        // ST = (V1 + V13)/V = 0.558, 0.442, V13/V = 0.244.
        let (a, b) = (7.0, 0.1);
        let v = a * a / 8.0 + b * PI.powi(4) / 5.0 + b * b * PI.powi(8) / 18.0 + 0.5;
        let v1 = (1.0 + b * PI.powi(4) / 5.0).powi(2) / 2.0;
        let v2 = a * a / 8.0;
        let v13 = b * b * PI.powi(8) * (1.0 / 18.0 - 1.0 / 50.0);
        let s1 = [v1 / v, v2 / v, 0.0];
        let st = [(v1 + v13) / v, v2 / v, v13 / v];
        assert!((s1[0] - 0.314).abs() < 5e-4 && (st[2] - 0.244).abs() < 5e-4);

        let design = SaltelliDesign::new(3, 4096, true, 1);
        let f = |u: &[f64]| {
            let x: Vec<f64> = u.iter().map(|u| -PI + 2.0 * PI * u).collect();
            x[0].sin() + a * x[1].sin().powi(2) + b * x[2].powi(4) * x[0].sin()
        };
        let r = sobol(
            &design,
            &outputs_of(&design.points(), f),
            &names(design.factors),
        );
        for i in 0..3 {
            let got = &r.factors[i];
            assert!(
                inside(&got.s1, s1[i]),
                "S1_{}: {:?} vs {}",
                i + 1,
                got.s1,
                s1[i]
            );
            assert!(
                inside(&got.st, st[i]),
                "ST_{}: {:?} vs {}",
                i + 1,
                got.st,
                st[i]
            );
            assert!((got.s1.value - s1[i]).abs() < 0.03 && (got.st.value - st[i]).abs() < 0.03);
            assert_eq!(got.rows, 4096);
        }
        // The only interaction is x1-x3: S2_13 = V13 / V = 0.244, S2_12 = S2_23 = 0.
        for (i, k, e) in &r.second_order {
            let truth = if (*i, *k) == (0, 2) { v13 / v } else { 0.0 };
            assert!(inside(e, truth), "S2_{}{}: {e:?} vs {truth}", i + 1, k + 1);
        }
        assert_eq!(r.noise_floor, None, "one replicate: no noise to measure");
    }

    #[test]
    fn morris_mu_star_of_a_linear_function_is_its_slope_times_its_range() {
        // y = 3 x1 - 2 x2 + 0 x3 on ranges of widths 0.4, 10 and 1 (unit cube scaled):
        // every elementary effect of factor i is slope_i * width_i, so mu = that,
        // mu* = |that|, sigma = 0.
        let slopes = [3.0, -2.0, 0.0];
        let widths = [0.4, 10.0, 1.0];
        let design = MorrisDesign::new(3, 10, 4, 2);
        let f = |u: &[f64]| (0..3).map(|i| slopes[i] * widths[i] * u[i]).sum::<f64>();
        let r = morris(
            &design,
            &outputs_of(&design.points(), f),
            &names(design.factors),
        );
        for i in 0..3 {
            let m = &r.factors[i];
            let truth = slopes[i] * widths[i];
            assert!((m.mu.value - truth).abs() < 1e-9, "mu_{i}");
            assert!((m.mu_star.value - truth.abs()).abs() < 1e-9, "mu*_{i}");
            assert!(m.sigma.value.abs() < 1e-9, "sigma_{i}");
            assert_eq!(m.effects, 10);
        }
    }

    #[test]
    fn seed_noise_sets_the_floor_and_flags_a_factor_without_effect() {
        // y = 2 x1 + noise with sd 0.3, 4 replicates, x2 has no effect. A point-mean
        // elementary effect's noise has variance 2 * 0.3^2 / (4 delta^2), delta = 2/3:
        // sigma_EE = 0.318, so the floor is sqrt(2/pi) * 0.318 = 0.254.
        let design = MorrisDesign::new(2, 200, 4, 9);
        let mut rng = Rng::new(4);
        let mut gauss = move || {
            // Box-Muller.
            let (u1, u2) = (rng.uniform().max(1e-300), rng.uniform());
            (-2.0 * u1.ln()).sqrt() * (2.0 * PI * u2).cos()
        };
        let outputs: Vec<Vec<Option<f64>>> = design
            .points()
            .iter()
            .map(|x| (0..4).map(|_| Some(2.0 * x[0] + 0.3 * gauss())).collect())
            .collect();
        let r = morris(&design, &outputs, &names(design.factors));
        let expect = (2.0 / PI).sqrt() * (2.0_f64 * 0.09 / 4.0).sqrt() / (2.0 / 3.0);
        let floor = r.noise_floor.unwrap();
        assert!(
            (floor / expect - 1.0).abs() < 0.1,
            "floor {floor} vs {expect}"
        );
        assert_eq!(r.factors[0].above_noise, Some(true));
        assert_eq!(r.factors[1].above_noise, Some(false));
        assert!(
            inside(&r.factors[1].mu_star, expect),
            "{:?}",
            r.factors[1].mu_star
        );
    }

    #[test]
    fn a_seed_missing_at_one_point_does_not_bias_the_effects() {
        // y = x1 + 10 * replicate: seed 1 adds 10 everywhere. Where the second point of a
        // step lacks seed 1, the means would differ by 5 for no reason; the paired
        // difference over seed 0 is the slope exactly.
        let design = MorrisDesign::new(2, 6, 4, 3);
        let mut outputs: Vec<Vec<Option<f64>>> = design
            .points()
            .iter()
            .map(|x| (0..2).map(|r| Some(x[0] + 10.0 * r as f64)).collect())
            .collect();
        for o in outputs.iter_mut().skip(1).step_by(3) {
            o[1] = None;
        }
        let r = morris(&design, &outputs, &names(design.factors));
        assert!(
            (r.factors[0].mu.value - 1.0).abs() < 1e-12,
            "{:?}",
            r.factors[0]
        );
        assert!(
            r.factors[1].mu_star.value.abs() < 1e-12,
            "{:?}",
            r.factors[1]
        );
        // The middle point of every trajectory lacks seed 1, so no step has two seeds at
        // both ends: nothing measures the noise.
        assert_eq!(r.noise_floor, None);
    }

    #[test]
    fn a_running_study_is_read_from_the_points_it_has() {
        let design = MorrisDesign::new(2, 4, 4, 1);
        let mut outputs = outputs_of(&design.points(), |u| u[0]);
        // The last trajectory is not done.
        for o in outputs.iter_mut().skip(9) {
            o[0] = None;
        }
        let r = morris(&design, &outputs, &names(design.factors));
        assert_eq!(r.factors[0].effects + r.factors[1].effects, 6);
        assert!((r.factors[0].mu.value - 1.0).abs() < 1e-12);
    }
}
