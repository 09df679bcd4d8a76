//! The calibration of the bond laws recovers known laws: targets made by tensile tests with
//! known `laws` are calibrated from the paper's laws (Eqs. 15-16), and the known parameters
//! come back. A small specimen (20 x 10 mm, 580 particles) keeps it to seconds.
//!
//! The targets are measured on the packings the calibration holds fixed (those deposited
//! with the start laws), so that an exact inversion returns exactly the known laws: the test
//! is of the inversion. A case with the known laws would deposit another packing, another
//! draw of the seed noise; the calibration's `check` reports that, and so does this test.

use mudcrack_engine::Scene;
use mudcrack_engine::calibrate::{
    CalibrationError, Options, Packing, TargetPoint, Targets, calibrate, tensile, tensile_scene,
};
use mudcrack_engine::control::Control;
use mudcrack_engine::scene::{ExpLaw, Laws};

fn small_specimen() -> Scene {
    Scene::default()
        .with_assignments([
            "tensile.length_mm=20",
            "tensile.width_mm=10",
            "tensile.grip_mm=2",
        ])
        .unwrap()
}

/// Laws unlike the paper's: bonds 3 times stronger, a modulus 1.5 times higher with its own
/// offset. Strength and modulus then move away from the start by factors the first ratio
/// step does not hit exactly (sigma_t also moves a little with Ec).
fn known_laws() -> Laws {
    Laws {
        tn: ExpLaw {
            offset: 0.0,
            scale: 3.0 * 150.623,
            rate: 0.124,
        },
        ec: ExpLaw {
            offset: 1.0,
            scale: 1.5 * 200.3,
            rate: 0.27,
        },
    }
}

const WS: [f64; 3] = [16.4, 21.3, 26.2];
const SEEDS: [u64; 2] = [1, 2];

/// The mean over SEEDS of the tensile test with `laws` at each of WS, on the packings that
/// `base.laws` deposit: the targets a laboratory with exactly these bond laws would have
/// measured on them.
fn targets_of(base: &Scene, laws: &Laws) -> Vec<TargetPoint> {
    WS.iter()
        .map(|&w| {
            let (mut s, mut e) = (0.0, 0.0);
            for &seed in &SEEDS {
                let scene = tensile_scene(base, laws, w, seed);
                let on = Packing::DepositedWith(&base.laws);
                let (sigma, modulus) = tensile(&scene, on, &Control::default()).unwrap();
                s += sigma / SEEDS.len() as f64;
                e += modulus / SEEDS.len() as f64;
            }
            TargetPoint {
                w_pct: w,
                sigma_t_kpa: s,
                e_mpa: e,
            }
        })
        .collect()
}

#[test]
fn known_laws_come_back_within_two_percent() {
    let base = small_specimen();
    let known = known_laws();
    let targets = targets_of(&base, &known);
    let options = Options {
        seeds: SEEDS.to_vec(),
        tolerance: 0.002,
        max_iterations: 12,
    };
    let mut seen = Vec::new();
    let cal = calibrate(&base, &targets, &options, &Control::default(), &mut |it| {
        seen.push(it.worst_residual)
    })
    .unwrap();
    eprintln!("worst residual per iteration: {seen:?}");
    eprintln!("laws: {:?}", cal.laws);
    eprintln!(
        "check on the cases' own packings: {}",
        cal.check.worst_residual
    );
    assert!(cal.converged, "{seen:?}");
    // The start (the paper's laws) is far off: Tn a third of the known one.
    assert!(seen[0] > 0.3, "{seen:?}");
    // Few tests: the proportional step lands close at once.
    assert!(cal.iterations.len() <= 6, "{seen:?}");
    let close = |got: f64, want: f64, what: &str| {
        assert!(
            (got / want - 1.0).abs() < 0.02,
            "{what}: {got} against the known {want} ({:?})",
            cal.laws
        );
    };
    close(cal.laws.tn.scale, known.tn.scale, "tn.scale");
    close(cal.laws.tn.rate, known.tn.rate, "tn.rate");
    close(cal.laws.ec.scale, known.ec.scale, "ec.scale");
    close(cal.laws.ec.rate, known.ec.rate, "ec.rate");
    close(cal.laws.ec.offset, known.ec.offset, "ec.offset");
    // The known Tn has no offset; the fit's may be a trace of noise only: under 2 % of the
    // law's value at the wettest point.
    assert!(
        cal.laws.tn.offset < 0.02 * known.tn.eval(26.2),
        "{:?}",
        cal.laws
    );
}

#[test]
fn the_same_inputs_give_the_same_calibration_on_any_thread_count() {
    let base = small_specimen();
    let targets = Targets::paper().points(&base).unwrap()[..3].to_vec();
    let options = Options {
        seeds: vec![1],
        tolerance: 0.03,
        max_iterations: 2,
    };
    let run = |threads: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| calibrate(&base, &targets, &options, &Control::default(), &mut |_| {}))
            .unwrap()
    };
    assert_eq!(run(1), run(2));
}

#[test]
fn bad_targets_name_their_field() {
    let base = small_specimen();
    let table = |points: Vec<(f64, f64, f64)>| Targets::Table {
        points: points
            .into_iter()
            .map(|(w_pct, sigma_t_kpa, e_mpa)| TargetPoint {
                w_pct,
                sigma_t_kpa,
                e_mpa,
            })
            .collect(),
    };
    let field = |t: Targets| match t.points(&base) {
        Err(CalibrationError::Input { field, .. }) => field,
        other => panic!("expected an input error, got {other:?}"),
    };
    assert_eq!(
        field(table(vec![
            (16.4, 80.0, 3.0),
            (20.0, -1.0, 2.0),
            (25.0, 30.0, 1.0)
        ])),
        "targets.points[1].sigma_t_kpa"
    );
    assert_eq!(
        field(table(vec![
            (16.4, 80.0, 3.0),
            (20.0, 50.0, f64::NAN),
            (25.0, 30.0, 1.0)
        ])),
        "targets.points[1].e_mpa"
    );
    assert_eq!(
        field(table(vec![(16.4, 80.0, 3.0), (25.0, 30.0, 1.0)])),
        "targets.points"
    );
    let Targets::Laws {
        sigma_t_kpa, e_mpa, ..
    } = Targets::paper()
    else {
        unreachable!()
    };
    let laws = |w: Vec<f64>, e_scale: f64| Targets::Laws {
        sigma_t_kpa,
        e_mpa: ExpLaw {
            scale: e_scale,
            ..e_mpa
        },
        w_pct: Some(w),
    };
    assert_eq!(field(laws(vec![16.4, 20.0], 229.3)), "targets.w_pct");
    assert_eq!(
        field(laws(vec![16.4, 20.0, 26.2], f64::INFINITY)),
        "targets.e_mpa.scale"
    );
    // A law negative over the range: E = 0.736 - 229.3 exp(-0.27 w) < 0 below w = 21.7 %.
    assert_eq!(field(laws(vec![16.4, 20.0, 26.2], -229.3)), "targets.e_mpa");
    // The default water contents: five from w_final to w_initial, 16.4 to 26.2 %.
    let ws: Vec<f64> = Targets::paper()
        .points(&base)
        .unwrap()
        .iter()
        .map(|p| p.w_pct)
        .collect();
    assert_eq!(ws, vec![16.4, 18.85, 21.3, 23.75, 26.2]);
}

/// What the calibration relies on: on a fixed packing, sigma_t is proportional to Tn (bonds
/// break when their force reaches it) and E to Ec (the response before the peak is linear
/// in the stiffness), each unmoved by the other. Measured on 20 x 10 mm, w = 21.3 %, seed 1:
/// 2 Tn gives sigma_t x2.001 and E x1.002; 2 Ec gives E x1.998 and sigma_t x0.998.
#[test]
fn strength_scales_with_tn_and_modulus_with_ec_on_a_fixed_packing() {
    let base = small_specimen();
    let paper = base.laws.clone();
    let scaled = |tn: f64, ec: f64| Laws {
        tn: ExpLaw {
            scale: tn * paper.tn.scale,
            ..paper.tn
        },
        ec: ExpLaw {
            offset: ec * paper.ec.offset,
            scale: ec * paper.ec.scale,
            ..paper.ec
        },
    };
    let test = |laws: &Laws| {
        let scene = tensile_scene(&base, laws, 21.3, 1);
        tensile(&scene, Packing::DepositedWith(&paper), &Control::default()).unwrap()
    };
    let (s1, e1) = test(&paper);
    let (s2, e2) = test(&scaled(2.0, 1.0));
    let (s3, e3) = test(&scaled(1.0, 2.0));
    eprintln!(
        "sigma_t x{:.3}, E x{:.3} (2 Tn); sigma_t x{:.3}, E x{:.3} (2 Ec)",
        s2 / s1,
        e2 / e1,
        s3 / s1,
        e3 / e1
    );
    assert!((s2 / s1 - 2.0).abs() < 0.05, "2 Tn: sigma_t x{}", s2 / s1);
    assert!((e2 / e1 - 1.0).abs() < 0.02, "2 Tn: E x{}", e2 / e1);
    assert!((e3 / e1 - 2.0).abs() < 0.05, "2 Ec: E x{}", e3 / e1);
    assert!((s3 / s1 - 1.0).abs() < 0.05, "2 Ec: sigma_t x{}", s3 / s1);
}
