//! Small whole cases: free shrinkage against Eq. 9, determinism across thread counts,
//! bonds starting at the base, the tensile test.

use mudcrack_engine::outcome::{LinkKind, LinkState, Snapshot};
use mudcrack_engine::{Control, Outcome, Scene, run};

fn small(extra: &[&str]) -> Scene {
    let mut sets = vec![
        "sample.length_mm=12",
        "sample.height_mm=4",
        "drying.w_final_pct=16.4",
        "numerics.snapshot_w_pct=[26.2]",
    ];
    sets.extend_from_slice(extra);
    Scene::default().with_assignments(sets).unwrap()
}

fn run_with_threads(scene: &Scene, threads: usize) -> Outcome {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap()
        .install(|| run(scene, &Control::default()))
        .unwrap()
}

/// Least-squares slope of current against initial coordinate over the soil particles.
fn stretch(
    first: &Snapshot,
    last: &Snapshot,
    axis: fn(&mudcrack_engine::outcome::ParticleState) -> f64,
) -> f64 {
    let pairs: Vec<(f64, f64)> = first
        .particles
        .iter()
        .zip(&last.particles)
        .filter(|(a, _)| !a.fixed)
        .map(|(a, b)| (axis(a), axis(b)))
        .collect();
    let n = pairs.len() as f64;
    let m0 = pairs.iter().map(|p| p.0).sum::<f64>() / n;
    let m1 = pairs.iter().map(|p| p.1).sum::<f64>() / n;
    let sxy: f64 = pairs.iter().map(|p| (p.0 - m0) * (p.1 - m1)).sum();
    let sxx: f64 = pairs.iter().map(|p| (p.0 - m0) * (p.0 - m0)).sum();
    sxy / sxx
}

#[test]
fn unbonded_sample_shrinks_as_eq_9_with_almost_no_breaks() {
    // No soil-base bonds (d = 0) and a frictionless base: nothing restrains the shrinkage,
    // so the bonded packing should shrink like its particles. Eq. 9 at w_f:
    // eps_v = 1 - exp(-2 alpha) = 1 - exp(-0.16958) = 0.1560; each length scales by
    // exp(-alpha) = 0.9187.
    let scene = small(&["base.bond_factor=0", "base.friction=0"]);
    let out = run_with_threads(&scene, 2);
    let (first, last) = (&out.snapshots[0], out.snapshots.last().unwrap());
    let sx = stretch(first, last, |p| p.x_m);
    let sy = stretch(first, last, |p| p.y_m);
    let eps_v = 1.0 - sx * sy;
    let expected = 1.0 - (-2.0 * scene.alpha()).exp();
    assert!(
        ((eps_v - expected) / expected).abs() < 0.02,
        "bulk volumetric strain {eps_v}, Eq. 9 gives {expected} (sx {sx}, sy {sy})"
    );
    let broken = out.microcracks.len() as f64;
    assert!(
        broken < 0.01 * out.packing.bonds as f64,
        "{broken} of {} bonds broke",
        out.packing.bonds
    );
}

#[test]
fn same_seed_same_bits_with_one_and_two_threads() {
    let scene = small(&["drying.w_final_pct=23.0", "sample.length_mm=16"]);
    let a = run_with_threads(&scene, 1);
    let b = run_with_threads(&scene, 2);
    assert_eq!(a.microcracks, b.microcracks);
    assert_eq!(a.series, b.series);
    assert_eq!(a.snapshots, b.snapshots);
    assert_eq!(a.packing, b.packing);
    assert!(
        !a.microcracks.is_empty(),
        "the comparison should include bond breaks"
    );
    // A different seed gives a different packing.
    let c = run_with_threads(&scene.with("seed", 2.into()).unwrap(), 2);
    assert_ne!(a.snapshots[0], c.snapshots[0]);
}

#[test]
fn bonded_base_breaks_bonds_starting_at_the_base() {
    // The paper's mechanism: the base restrains the bottom, tension concentrates there and
    // the first bonds to break are within a few particle diameters of the base.
    let scene = small(&["drying.w_final_pct=23.0", "sample.length_mm=16"]);
    let out = run_with_threads(&scene, 2);
    let first = out.microcracks.first().expect("bonds break");
    assert!(
        first.y_m < 4.0 * 0.6e-3,
        "first break at y = {} m",
        first.y_m
    );
    assert!(first.w_pct < 26.2 && first.w_pct > 23.0);
    // The packing is settled and disordered: area fraction and bonds per particle as
    // DESIGN.md describes for a gravity-settled packing (not a hexagonal lattice's 0.9/6).
    let p = out.packing;
    assert!((0.75..0.88).contains(&p.area_fraction), "{p:?}");
    assert!((3.0..5.0).contains(&p.bonds_per_particle), "{p:?}");
    assert!(p.soil_base_bonds > 0);
    // Snapshots list intact soil-base bonds at the start.
    let s0 = &out.snapshots[0];
    assert!(
        s0.links
            .iter()
            .any(|l| l.kind == LinkKind::SoilBase && l.state == LinkState::Bonded)
    );
}

#[test]
fn tensile_test_reports_a_peak_and_a_modulus() {
    // A small specimen; the values are compared with Eqs. 13-14 in the project's notes,
    // here only their consistency is checked: a positive peak, the modulus of the
    // pre-peak slope, failure by broken bonds.
    let scene = Scene::default()
        .with_assignments([
            "kind=tensile_test",
            "tensile.length_mm=12",
            "tensile.width_mm=6",
            "tensile.grip_mm=1.5",
            "drying.w_initial_pct=20",
        ])
        .unwrap();
    let out = run_with_threads(&scene, 2);
    let t = out.tensile.expect("a tensile result");
    assert!(
        t.sigma_t_kpa > 0.0 && t.e_mpa > 0.0,
        "{} {}",
        t.sigma_t_kpa,
        t.e_mpa
    );
    assert!(!out.microcracks.is_empty());
    // Stress at the peak over the modulus is a strain close to the strain at the peak
    // (linear up to failure, within a factor of two for a brittle bonded packing).
    let elastic_strain = t.sigma_t_kpa / (t.e_mpa * 1e3);
    assert!(
        elastic_strain > 0.5 * t.strain_at_peak && elastic_strain < 2.0 * t.strain_at_peak,
        "{elastic_strain} vs {}",
        t.strain_at_peak
    );
}

#[test]
fn flat_base_wall_and_bonded_side_walls_are_bonded_and_run() {
    // rb = 0: the base is a flat wall bonded to the bottom particles (ball-wall kn = 2 Ec);
    // bonded side walls (Fig. 10) hold the ends. Both kinds of wall bond must exist at the
    // start and the case must dry to its end with finite results.
    let scene = small(&[
        "base.particle_radius_mm=0",
        r#"walls.side={"bonded":{"bond_factor":1.0,"friction":0.25}}"#,
        "drying.w_final_pct=24.0",
    ]);
    let out = run_with_threads(&scene, 2);
    let p = out.packing;
    assert_eq!(p.base_particles, 0);
    assert!(p.soil_base_bonds > 10, "{p:?}");
    assert!(p.wall_bonds > 4, "{p:?}");
    let last = out.snapshots.last().unwrap();
    assert!(
        last.particles
            .iter()
            .all(|q| q.x_m.is_finite() && q.y_m.is_finite())
    );
    assert!((out.w_final_pct - 24.0).abs() < 1e-9);
}

#[test]
fn evaporation_gradient_dries_the_top_faster() {
    // g = 0.3: the top loses water 1.3 times as fast as the bottom. The top layer must then
    // shrink more than the bottom layer, and bonds near the top break at a lower w than the
    // sample mean while bonds near the base break at a higher one.
    let scene = small(&["drying.evaporation_gradient=0.3", "base.bond_factor=0"]);
    let out = run_with_threads(&scene, 2);
    let end = out.series.last().unwrap();
    assert!(
        end.top_strain < end.bottom_strain,
        "top {} bottom {}",
        end.top_strain,
        end.bottom_strain
    );
    // Free shrinkage at the mean w_f is exp(-alpha) - 1 = -8.1 %; the top is drier than
    // the mean there, so it shrinks more than that.
    assert!(end.top_strain < -0.081, "{}", end.top_strain);
}

/// A packing store in memory that keeps what it is given as JSON text, as a file store
/// would, so the round trip through text is part of what is checked.
#[derive(Default)]
struct JsonStore {
    entries: std::sync::Mutex<std::collections::HashMap<String, String>>,
    loads: std::sync::atomic::AtomicUsize,
}

impl mudcrack_engine::control::PackingStore for JsonStore {
    fn load(&self, key: &str) -> Option<mudcrack_engine::sample::Settled> {
        let text = self.entries.lock().unwrap().get(key).cloned()?;
        self.loads.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
        Some(serde_json::from_str(&text).unwrap())
    }
    fn save(&self, key: &str, settled: &mudcrack_engine::sample::Settled) {
        let text = serde_json::to_string(settled).unwrap();
        self.entries.lock().unwrap().insert(key.to_string(), text);
    }
}

#[test]
fn a_stored_packing_gives_the_same_bits_as_a_fresh_deposition() {
    let scene = small(&["drying.w_final_pct=23.0"]);
    let fresh = run_with_threads(&scene, 1);
    let store = JsonStore::default();
    let ctrl = Control {
        packings: Some(&store),
        ..Control::default()
    };
    let first = run(&scene, &ctrl).unwrap();
    assert!(!first.cost.packing_reused);
    assert_eq!(store.entries.lock().unwrap().len(), 1);
    // Another case on the same sample (a different interface strength) reuses it.
    let other = scene.with("base.bond_factor", 2.0.into()).unwrap();
    let reused = run(&other, &ctrl).unwrap();
    assert!(reused.cost.packing_reused);
    let again = run(&scene, &ctrl).unwrap();
    assert!(again.cost.packing_reused);
    assert_eq!(store.loads.load(std::sync::atomic::Ordering::SeqCst), 2);
    for out in [&first, &again] {
        assert_eq!(out.packing, fresh.packing);
        assert_eq!(out.microcracks, fresh.microcracks);
        assert_eq!(out.series, fresh.series);
        assert_eq!(out.snapshots, fresh.snapshots);
    }
    // A different seed or base is a different packing.
    run(&scene.with("seed", 7.into()).unwrap(), &ctrl).unwrap();
    run(
        &scene.with("base.particle_radius_mm", 0.2.into()).unwrap(),
        &ctrl,
    )
    .unwrap();
    assert_eq!(store.entries.lock().unwrap().len(), 3);
}
