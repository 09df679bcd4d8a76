//! Small dryings pinned to digests of everything they return, recorded before the drying
//! driver was split into `drying/`: a change meant to move code, not physics, must leave
//! every bit where it was, on one thread or two. A change meant to alter results updates
//! the digests and says why in its commit.

use mudcrack_engine::drying::{Desiccation, desiccation_spec};
use mudcrack_engine::sample::{self, DepositionInputs, Settled};
use mudcrack_engine::step::BlockShape;
use mudcrack_engine::{Control, Scene};
use sha2::{Digest, Sha256};

/// How a test drives the drying.
#[derive(Clone, Copy)]
enum Drive {
    /// `advance` until the end.
    Advance,
    /// `advance_until` a few steps on, which cuts blocks at other places.
    FewStepsAtATime,
}

/// Hex SHA-256 of the whole drying of `scene` from `settled`: the outcome's records, the
/// deterministic part of its cost and the final world, as JSON (serde_json writes the
/// shortest text that reads back to the same f64 bits, and keeps -0).
fn dried(scene: &Scene, settled: &Settled, threads: usize, drive: Drive) -> String {
    let prepared = sample::finish(scene, desiccation_spec(scene), settled.clone());
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    let (world, out) = pool.install(|| {
        let mut d = Desiccation::from_prepared(scene, prepared, std::time::Instant::now());
        // Tiles small enough for this bar's 470 free particles to take blocks of steps.
        d.stepper.block = Some(BlockShape {
            tile: 128,
            steps: 4,
        });
        match drive {
            Drive::Advance => while d.advance().unwrap() {},
            Drive::FewStepsAtATime => while d.advance_until(d.world.step + 7).unwrap() {},
        }
        (serde_json::to_string(&d.world).unwrap(), d.finish())
    });
    assert!(!out.microcracks.is_empty(), "bonds broke");
    let c = &out.cost;
    let json = serde_json::to_vec(&(
        &out.packing,
        &out.microcracks,
        &out.series,
        &out.snapshots,
        out.w_final_pct,
        (c.particles, c.bonds, c.steps, c.dt_min_s, c.dt_max_s),
        c.neighbour_rebuilds,
        world,
    ))
    .unwrap();
    Sha256::digest(json)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

#[test]
fn small_dryings_keep_their_bits() {
    // One deposition (it costs more than the dryings) for a 40 x 4 mm bar, dried fast to
    // 24 %: uniformly in blocks of steps (breaks inside blocks, undone blocks, records
    // cutting them short), and under an evaporation gradient between bonded side walls
    // (per-particle laws and wall bonds in the micro-crack log, single steps only: walls
    // take no blocks).
    // The packing settles by the protocol of engine 0.2.0 (`at_gravity`), so these bits are
    // the ones 0.2.0 gave: the staged protocol that is now the default left both the old
    // protocol and the drying unchanged. Engine 0.4.0 changed the gradient's bits (one
    // exponential per particle and law, `step::gradient`); the uniform drying's digest
    // passed unchanged with that code, and changed only when the world lost its unused
    // per-particle `w` (an empty list in the uniform world's JSON). Engine 0.5.0 changed the
    // gradient's bits again (fused multiply-adds in its exponentials and laws); the uniform
    // digest passed unchanged. Engine 0.6.0 changed them once more (the law factors grown
    // from anchors, and the masses by one division: `step::gradient`); the uniform digest
    // passed unchanged. Engine 0.7.0 (a particle that has left the sample interacts with
    // nothing, docs/MODEL.md) passed both digests unchanged: no particle leaves this bar.
    let uniform = Scene::default()
        .with_assignments([
            r#"sample.deposition="at_gravity""#,
            "sample.length_mm=40",
            "sample.height_mm=4",
            "drying.w_final_pct=24",
            "numerics.drying_speedup=4",
        ])
        .unwrap();
    let walled = uniform
        .with_assignments([
            "drying.evaporation_gradient=1",
            r#"walls.side={"bonded":{"bond_factor":0.5,"friction":0.25}}"#,
        ])
        .unwrap();
    let inputs = DepositionInputs::new(&uniform, &desiccation_spec(&uniform));
    let (settled, _) = sample::deposit(&inputs, &Control::default()).unwrap();
    let uniform_bits = "2c34d063c2d8a1d0288f8d6066f8e3af93335ad8f394c441b2338c50e7861325";
    let walled_bits = "50e7063b8183ca22a50a5aac70872edffcf5e8e61982ddc799f256cf27a2ad9c";
    for threads in [1, 2] {
        let got = dried(&uniform, &settled, threads, Drive::Advance);
        assert_eq!(got, uniform_bits, "uniform, {threads} threads");
        let got = dried(&walled, &settled, threads, Drive::Advance);
        assert_eq!(got, walled_bits, "walls and gradient, {threads} threads");
    }
    let got = dried(&uniform, &settled, 2, Drive::FewStepsAtATime);
    assert_eq!(got, uniform_bits, "a few steps at a time");
    // A gradient without walls takes blocks; cut at other places (and so its law and radius
    // factors filled afresh and their anchors met at other points of a block), it keeps its
    // bits.
    let graded = uniform
        .with_assignments(["drying.evaporation_gradient=1"])
        .unwrap();
    assert_eq!(
        dried(&graded, &settled, 1, Drive::Advance),
        dried(&graded, &settled, 2, Drive::FewStepsAtATime),
        "a gradient, a few steps at a time"
    );
}
