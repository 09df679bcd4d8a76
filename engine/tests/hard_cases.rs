//! Numerical stability on hard scenes (at reduced size and short drying):
//! each case either stays bounded or stops with `EngineError::Unstable` naming the cause; none
//! returns non-finite results.
//!
//! "Bounded" is the engine's own run-time check: every soil particle slower than
//! `drying::speed_bound` (100 times the larger of the free-fall speed over the sample and the
//! release speed Tn / sqrt(kn m) of the strongest bond; about 250 m/s at the baseline) and no
//! overlap beyond half a radius. Here we check, in addition, that the results are finite and
//! that the largest recorded kinetic energy stays below what that speed bound allows.

use mudcrack_engine::drying::speed_bound;
use mudcrack_engine::{Control, EngineError, Outcome, Scene, run};

fn hard(extra: &[&str]) -> (Scene, Result<Outcome, EngineError>) {
    let mut sets = vec![
        "sample.length_mm=8",
        "sample.height_mm=3",
        "drying.w_final_pct=24.0",
        "numerics.snapshot_w_pct=[26.2]",
    ];
    sets.extend_from_slice(extra);
    let scene = Scene::default().with_assignments(sets).unwrap();
    let out = run(&scene, &Control::default());
    (scene, out)
}

/// Bounded and finite, or a clear instability error.
fn bounded_or_clear(extra: &[&str]) -> Option<Outcome> {
    let (scene, result) = hard(extra);
    match result {
        Ok(out) => {
            for s in &out.snapshots {
                for p in &s.particles {
                    assert!(
                        p.x_m.is_finite() && p.y_m.is_finite() && p.radius_m > 0.0,
                        "{extra:?}"
                    );
                    assert!(p.vx_m_s.is_finite() && p.vy_m_s.is_finite(), "{extra:?}");
                }
                for l in &s.links {
                    assert!(l.normal_force_n.is_finite() && l.shear_force_n.is_finite());
                }
            }
            // Kinetic energy below what n particles at the speed bound would carry, with the
            // heaviest particle's mass (density at w0 < 2,300 kg/m^3, radius <= r_max).
            let r = scene.sample.radius_max_mm * 1e-3;
            let m = 2300.0 * std::f64::consts::PI * r * r;
            let v = speed_bound(&scene, 0.01);
            let limit = 0.5 * m * v * v * out.packing.soil_particles as f64;
            for row in &out.series {
                assert!(row.kinetic_energy_j.is_finite(), "{extra:?}");
                assert!(
                    row.kinetic_energy_j < limit,
                    "{extra:?}: {}",
                    row.kinetic_energy_j
                );
                assert!(row.dt_s.is_finite() && row.dt_s >= 0.0);
            }
            Some(out)
        }
        Err(EngineError::Unstable { cause, step, .. }) => {
            assert!(!cause.is_empty() && step > 0, "{extra:?}");
            None
        }
        Err(e) => panic!("{extra:?}: unexpected error {e}"),
    }
}

#[test]
fn strong_interface_d_10() {
    let out = bounded_or_clear(&["base.bond_factor=10"]).expect("d = 10 is stable");
    assert!(out.packing.soil_base_bonds > 0);
}

#[test]
fn large_shrinkage_alpha_0_105() {
    bounded_or_clear(&["drying.alpha=0.105"]).expect("alpha = 0.105 is stable");
}

#[test]
fn small_and_large_base_particles() {
    bounded_or_clear(&["base.particle_radius_mm=0.1"]).expect("rb = 0.1 is stable");
    bounded_or_clear(&["base.particle_radius_mm=0.5"]).expect("rb = 0.5 is stable");
}

#[test]
fn stiffest_soil_at_w_5_percent() {
    // Ec(5 %) = 0.5 + 200.3 exp(-1.35) = 52.4 MPa, 78 times the baseline's start: the time
    // step must follow the stiffness.
    let out = bounded_or_clear(&["drying.w_initial_pct=6", "drying.w_final_pct=5"])
        .expect("the stiff soil is stable with the estimated step");
    assert!(out.cost.dt_min_s < 2e-6, "{}", out.cost.dt_min_s);
}

#[test]
fn time_step_at_the_estimate_is_clean_and_beyond_it_is_refused() {
    // At dt_safety = 1 (the estimated critical step itself) the bar must still break next to
    // nothing, like the default `numerics.dt_safety` (0 to 1 breaks here). Past the estimate the rotation goes
    // unstable while speeds stay bounded: at 1.4 this bar broke 43 bonds in shear, at 2.0
    // 113. The run-time checks cannot see that, so the scene refuses dt_safety > 1.
    let out = bounded_or_clear(&["numerics.dt_safety=1.0"]).expect("dt_safety = 1 is stable");
    assert!(
        out.microcracks.len() <= 2,
        "{} breaks",
        out.microcracks.len()
    );
    let e = Scene::default()
        .with_assignments(["numerics.dt_safety=1.4"])
        .unwrap_err();
    assert_eq!(e.field, "numerics.dt_safety");
}

#[test]
fn evaporation_gradient_0_3_and_zero_damping() {
    bounded_or_clear(&["drying.evaporation_gradient=0.3"]).expect("g = 0.3 is stable");
    // Without damping the drying stage rings; it must stay bounded or say why not.
    bounded_or_clear(&["numerics.damping=0"]);
}

#[test]
fn tiny_sample_and_wide_radius_spread() {
    bounded_or_clear(&["sample.length_mm=1.4", "sample.height_mm=1.4"]);
    bounded_or_clear(&["sample.radius_min_mm=0.1", "sample.radius_max_mm=0.5"])
        .expect("a 0.1-0.5 mm spread is stable");
}

/// The critical time step the engine predicts against the one where runs go wrong: the bar
/// dries with the step at `factor` times the estimate (past the scene's accepted range, so
/// the drying is driven directly), with PFC damping and without. Printed as a table
/// (`cargo test -p mudcrack-engine --test hard_cases critical -- --nocapture`); the numbers
/// are in docs/PERFORMANCE.md.
#[test]
fn critical_step_predicted_against_observed() {
    use mudcrack_engine::drying::Desiccation;
    let base = Scene::default()
        .with_assignments([
            "sample.length_mm=8",
            "sample.height_mm=3",
            "drying.w_final_pct=25.0",
            "numerics.snapshot_w_pct=[26.2]",
        ])
        .unwrap();
    println!("| damping | dt / estimate | first dt s | breaks | max speed m/s | outcome |");
    println!("|---|---|---|---|---|---|");
    let mut clean_at_one = true;
    let mut fails_somewhere_undamped = false;
    for damping in [0.7, 0.0] {
        for factor in [0.5, 1.0, 1.2, 1.4, 1.6, 2.0, 2.5, 3.0] {
            let mut scene = base.clone();
            scene.numerics.damping = damping;
            scene.numerics.dt_safety = factor;
            let mut d = Desiccation::new(&scene, &Control::default()).unwrap();
            let mut max_speed = 0.0f64;
            let result = loop {
                match d.advance() {
                    Ok(true) => {
                        let v = d.world.particles.vel[..d.world.particles.n_free]
                            .iter()
                            .map(|v| v.length())
                            .fold(0.0, f64::max);
                        max_speed = max_speed.max(v);
                    }
                    Ok(false) => break Ok(d.finish()),
                    Err(e) => break Err(e),
                }
            };
            let (dt, breaks, outcome) = match &result {
                Ok(out) => (
                    out.cost.dt_max_s,
                    out.microcracks.len(),
                    "bounded".to_string(),
                ),
                Err(e) => (f64::NAN, 0, format!("error: {e}")),
            };
            println!(
                "| {damping} | {factor} | {dt:.3e} | {breaks} | {max_speed:.3e} | {outcome} |"
            );
            if damping > 0.0 && factor <= 1.0 {
                clean_at_one &= result.as_ref().is_ok_and(|o| o.microcracks.len() <= 2);
            }
            if damping == 0.0 && (result.is_err() || breaks > 20) {
                fails_somewhere_undamped = true;
            }
        }
    }
    assert!(clean_at_one, "the estimated step must be safe with damping");
    assert!(
        fails_somewhere_undamped,
        "undamped, some step up to 3x the estimate should go wrong"
    );
}

/// A very large sample (64 copies of a settled 20 x 5 mm bar side by side: about 20,000
/// particles over 1.28 m, many parallel chunks): the first drying steps stay bounded and
/// finite, and give the same bits in time-skewed blocks on one and two threads and in single
/// steps on two (the small cases above fit in one chunk, so only a sample this size exercises
/// the parallel sums across chunks).
#[test]
fn very_large_sample_is_bounded_and_independent_of_the_thread_count() {
    use mudcrack_engine::drying::{Desiccation, desiccation_spec};
    use mudcrack_engine::sample::{self, DepositionInputs};
    use mudcrack_engine::step::BlockShape;
    let bar = Scene::default()
        .with_assignments(["sample.length_mm=20", "sample.height_mm=5"])
        .unwrap();
    let spec = desiccation_spec(&bar);
    let (settled, _) =
        sample::deposit(&DepositionInputs::new(&bar, &spec), &Control::default()).unwrap();
    let copies = 64;
    let long = bar
        .with("sample.length_mm", (20.0 * copies as f64).into())
        .unwrap();
    let prepared = sample::finish(
        &long,
        desiccation_spec(&long),
        settled.tiled(copies, spec.length),
    );
    assert!(prepared.world.particles.n_free > 15_000);
    let dry = |threads: usize, block: Option<BlockShape>| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        let mut d = Desiccation::from_prepared(&long, prepared.clone(), std::time::Instant::now());
        d.stepper.block = block;
        pool.install(|| {
            while d.world.step < 300 {
                assert!(d.advance_until(300).expect("bounded"));
            }
        });
        (d.world, d.stepper.block_stats.steps)
    };
    let no_blocks = Some(BlockShape { tile: 1, steps: 0 });
    // Time-skewed blocks of steps on one and two threads, and single steps on two.
    let ((one, blocked_one), (two, _), (two_blocked, blocked_two)) =
        (dry(1, None), dry(2, no_blocks), dry(2, None));
    assert!(
        blocked_one > 200 && blocked_two > 200,
        "{blocked_one} and {blocked_two} of 300 steps in blocks"
    );
    let n = one.particles.n_free;
    let bound = speed_bound(&long, 0.02);
    // A particle's position, velocity and spin, as bits.
    let bits = |w: &mudcrack_engine::world::World, k: usize| {
        let (p, v) = (w.particles.pos[k], w.particles.vel[k]);
        let omega = w.particles.omega[k];
        [p.x, p.y, v.x, v.y, omega].map(f64::to_bits)
    };
    for k in 0..n {
        let a = one.particles.pos[k];
        assert!(a.is_finite() && one.particles.vel[k].length() < bound);
        assert_eq!(bits(&one, k), bits(&two, k), "particle {k}");
        assert_eq!(
            bits(&one, k),
            bits(&two_blocked, k),
            "particle {k}, blocks on two threads"
        );
    }
}

/// Small base particles under the staged deposition's boosted gravity: at 16 g the soil
/// particles on a row of 0.1 mm base particles overlapped them by more than half a radius in
/// seeds 1 and 3 of 1-5 (full size; a small sample did not show it), and the case failed
/// before it dried. The boost now falls as (rb / r_min)^2 below the soil's smallest radius.
/// Full size, seed 1: about 45 s.
#[test]
fn full_size_deposition_on_a_base_of_0_1_mm_particles() {
    use mudcrack_engine::drying::desiccation_spec;
    use mudcrack_engine::sample::{Bottom, DepositionInputs, compaction_boost, deposit};
    let scene = Scene::default()
        .with_assignments(["base.particle_radius_mm=0.1", "seed=1"])
        .unwrap();
    let spec = desiccation_spec(&scene);
    let inputs = DepositionInputs::new(&scene, &spec);
    // 16 (0.1 / 0.27)^2 = 2.19.
    assert!((inputs.gravity_boost - 16.0 * (0.1f64 / 0.27).powi(2)).abs() < 1e-12);
    let (settled, _) = deposit(&inputs, &Control::default()).expect("deposits");
    assert!(settled.particles.len() > 8_000);
    // The baseline's base (0.3 mm, above the soil's 0.27 mm) keeps the full boost, so its
    // packings keep their bits; a flat wall too; a tiny base goes down to 1 g.
    let row = |r: f64| Bottom::Particles {
        radius: r * 1e-3,
        gap: 0.0,
    };
    assert_eq!(compaction_boost(row(0.3), 0.27e-3), 16.0);
    assert_eq!(compaction_boost(Bottom::Wall, 0.27e-3), 16.0);
    assert_eq!(compaction_boost(row(0.02), 0.27e-3), 1.0);
}
