//! Least-squares fit of a water-content law `offset + scale * exp(-rate * w)` to points, in
//! relative terms: it minimises sum_i (law(w_i) / v_i - 1)^2, so a point at 20 N and one at
//! 5 N count alike (the calibration's tolerance is relative too).
//!
//! Variable projection: for a fixed rate the law is linear in (offset, scale), solved in
//! closed form; the rate is then a one-dimensional search (a grid, refined by golden
//! section). The law stays one a scene accepts and the paper's laws are (Eqs. 13-16): the
//! offset at or above 0 (a negative one makes the law negative at a high enough w), the
//! scale above 0 and the rate at or above 0. Values that rise with w are then met as well as
//! a falling or flat law can (the rate-0 law is a constant).

use crate::scene::ExpLaw;

/// Rates searched, per percent of water content: flat (0) to a law that falls by e every
/// 0.5 % (the paper's rates are 0.124 and 0.270).
const RATE_RANGE: (f64, f64) = (0.0, 2.0);
const RATE_GRID: usize = 400;

/// The law of the form `offset + scale * exp(-rate * w)` closest to `points` (w %, value)
/// in relative least squares, with `offset >= 0`. `None` for fewer than 3 points (the law
/// has three unknowns) or a value that is not positive and finite.
pub fn fit_exp_law(points: &[(f64, f64)]) -> Option<ExpLaw> {
    if points.len() < 3 || points.iter().any(|p| !(p.1 > 0.0 && p.1.is_finite())) {
        return None;
    }
    let cost = |rate: f64| {
        let law = best_linear(points, rate);
        (relative_sse(points, &law), law)
    };
    let step = (RATE_RANGE.1 - RATE_RANGE.0) / RATE_GRID as f64;
    let mut best = (f64::INFINITY, 0.0);
    for k in 0..=RATE_GRID {
        let rate = RATE_RANGE.0 + step * k as f64;
        let (c, _) = cost(rate);
        if c < best.0 {
            best = (c, rate);
        }
    }
    // Golden section inside the grid cells either side of the best grid rate.
    let (mut a, mut b) = (
        (best.1 - step).max(RATE_RANGE.0),
        (best.1 + step).min(RATE_RANGE.1),
    );
    let g = 0.5 * (5f64.sqrt() - 1.0);
    let (mut x1, mut x2) = (b - g * (b - a), a + g * (b - a));
    let (mut f1, mut f2) = (cost(x1).0, cost(x2).0);
    for _ in 0..80 {
        if f1 <= f2 {
            b = x2;
            (x2, f2) = (x1, f1);
            x1 = b - g * (b - a);
            f1 = cost(x1).0;
        } else {
            a = x1;
            (x1, f1) = (x2, f2);
            x2 = a + g * (b - a);
            f2 = cost(x2).0;
        }
    }
    let (c, law) = cost(0.5 * (a + b));
    Some(if c <= best.0 { law } else { cost(best.1).1 })
}

/// Sum of squared relative misfits of `law` at `points`.
pub fn relative_sse(points: &[(f64, f64)], law: &ExpLaw) -> f64 {
    points
        .iter()
        .map(|&(w, v)| (law.eval(w) / v - 1.0).powi(2))
        .sum()
}

/// For a fixed rate: offset >= 0 and scale > 0 minimising sum ((o + s e_i) / v_i - 1)^2,
/// with e_i = exp(-rate w_i). Normal equations of the 2x2 problem in (o, s) with rows
/// (1/v_i, e_i/v_i) and right-hand side 1; if o comes out negative or s not positive, o = 0
/// and s alone (then s > 0, every term being positive).
fn best_linear(points: &[(f64, f64)], rate: f64) -> ExpLaw {
    let (mut saa, mut sab, mut sbb, mut sa, mut sb) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for &(w, v) in points {
        let a = 1.0 / v;
        let b = (-rate * w).exp() / v;
        saa += a * a;
        sab += a * b;
        sbb += b * b;
        sa += a;
        sb += b;
    }
    let det = saa * sbb - sab * sab;
    if det.abs() > 1e-12 * saa * sbb {
        let offset = (sa * sbb - sb * sab) / det;
        let scale = (saa * sb - sab * sa) / det;
        if offset >= 0.0 && scale > 0.0 {
            return ExpLaw {
                offset,
                scale,
                rate,
            };
        }
    }
    ExpLaw {
        offset: 0.0,
        scale: sb / sbb,
        rate,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn points_of(law: &ExpLaw, ws: &[f64]) -> Vec<(f64, f64)> {
        ws.iter().map(|&w| (w, law.eval(w))).collect()
    }

    const WS: [f64; 5] = [16.4, 18.85, 21.3, 23.75, 26.2];

    #[test]
    fn recovers_the_papers_laws_from_their_own_values() {
        // Eq. 16 (Ec, MPa) and Eq. 15 (Tn, N) evaluated at five water contents: the fit
        // must give back the printed parameters.
        for law in [
            ExpLaw {
                offset: 0.5,
                scale: 200.3,
                rate: 0.27,
            },
            ExpLaw {
                offset: 0.0,
                scale: 150.623,
                rate: 0.124,
            },
        ] {
            let fit = fit_exp_law(&points_of(&law, &WS)).unwrap();
            assert!((fit.rate - law.rate).abs() < 1e-6, "{fit:?}");
            assert!((fit.scale / law.scale - 1.0).abs() < 1e-5, "{fit:?}");
            assert!((fit.offset - law.offset).abs() < 1e-6, "{fit:?}");
        }
    }

    #[test]
    fn three_points_are_met_exactly_and_two_are_too_few() {
        let law = ExpLaw {
            offset: 0.736,
            scale: 229.3,
            rate: 0.27,
        };
        let pts = points_of(&law, &[16.4, 21.3, 26.2]);
        let fit = fit_exp_law(&pts).unwrap();
        assert!(relative_sse(&pts, &fit) < 1e-12);
        assert_eq!(fit_exp_law(&pts[..2]), None);
        assert_eq!(fit_exp_law(&[(1.0, 1.0), (2.0, -1.0), (3.0, 1.0)]), None);
    }

    #[test]
    fn values_rising_with_w_give_a_law_a_scene_accepts() {
        // Rising values would want a negative scale (offset 10, scale -5 at rate 0.1): the fit
        // keeps scale > 0 and offset >= 0, and meets them as a flat law can.
        let pts: Vec<(f64, f64)> = [16.0, 20.0, 24.0]
            .iter()
            .map(|&w| (w, 10.0 - 5.0 * (-0.1f64 * w).exp()))
            .collect();
        let fit = fit_exp_law(&pts).unwrap();
        assert!(
            fit.scale > 0.0 && fit.offset >= 0.0 && fit.rate >= 0.0,
            "{fit:?}"
        );
        assert!(fit.eval(20.0) > 0.0);
    }

    #[test]
    fn offset_is_never_negative() {
        // Values falling faster than any non-negative offset allows: 10, 2, 0.4 at w 0, 1, 2
        // is exp(-1.609 w) * 10 exactly, offset 0; take away a little at the end so the
        // unconstrained fit would want a negative offset.
        let pts = [(0.0, 10.0), (1.0, 2.0), (2.0, 0.3)];
        let fit = fit_exp_law(&pts).unwrap();
        assert!(fit.offset >= 0.0, "{fit:?}");
        assert!(fit.eval(2.0) > 0.0);
    }
}
