//! Time-skewed blocks of steps (`Stepper::step_block`) give the bits of the same steps taken
//! one at a time, through a whole drying: bonds that break inside a block, blocks undone
//! because a step would have needed a rebuild, and the records (series, snapshots,
//! micro-cracks) that cut blocks short.

use mudcrack_engine::drying::Desiccation;
use mudcrack_engine::step::{BlockShape, BlockStats};
use mudcrack_engine::{Control, Scene};

/// What a whole drying left: everything it recorded and its final state, as JSON (exact
/// for f64: serde_json writes the shortest text that reads back to the same bits, and keeps
/// -0), how its blocks went, its rebuilds and its micro-cracks.
struct Dried {
    records: String,
    world: String,
    stats: BlockStats,
    rebuilds: u64,
    microcracks: usize,
}

/// The whole drying of `scene` on `threads` threads with tiles and steps `block` (steps 0:
/// one step at a time).
fn dry(scene: &Scene, block: BlockShape, threads: usize) -> Dried {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    pool.install(|| {
        let mut d = Desiccation::new(scene, &Control::default()).unwrap();
        d.stepper.block = Some(block);
        while d.advance().expect("a stable drying") {}
        let world = serde_json::to_string(&d.world).unwrap();
        let (stats, rebuilds) = (d.stepper.block_stats, d.stepper.rebuilds);
        let out = d.finish();
        let records = serde_json::to_string(&(
            &out.microcracks,
            &out.series,
            &out.snapshots,
            out.w_final_pct,
        ))
        .unwrap();
        Dried {
            records,
            world,
            stats,
            rebuilds,
            microcracks: out.microcracks.len(),
        }
    })
}

/// Dries `scene` in single steps on one thread and in blocks of `steps` over tiles of
/// `tile` on `threads`, and asserts the same bits, after checking that every path of a
/// block was taken (without which the comparison would mean little).
fn blocks_match_single_steps(scene: &Scene, tile: usize, steps: usize, threads: usize) {
    let plain = dry(scene, BlockShape { tile, steps: 0 }, 1);
    let blocked = dry(scene, BlockShape { tile, steps }, threads);
    assert_eq!(plain.stats, BlockStats::default(), "steps 0 takes no block");
    let stats = blocked.stats;
    println!(
        "{stats:?}; rebuilds {} and {}; micro-cracks {}",
        plain.rebuilds, blocked.rebuilds, plain.microcracks
    );
    assert!(stats.done > 1000, "blocks were taken: {stats:?}");
    assert!(stats.undone > 0, "a block was undone: {stats:?}");
    assert!(
        stats.breaks_handed_over > 0,
        "bonds broke inside blocks: {stats:?}"
    );
    assert!(plain.microcracks > 0, "bonds broke");
    assert_eq!(plain.rebuilds, blocked.rebuilds, "the same rebuilds");
    assert!(plain.records == blocked.records, "the records differ");
    assert!(plain.world == blocked.world, "the final states differ");
}

/// A bar `length_mm` long and 4 mm thick, dried to 16.4 % with snapshots at 26.2 and 20 %,
/// with the settings `extra`.
fn bar(length_mm: f64, extra: &[&str]) -> Scene {
    let length = format!("sample.length_mm={length_mm}");
    let mut sets = vec![
        length.as_str(),
        "sample.height_mm=4",
        "drying.w_final_pct=16.4",
        "numerics.snapshot_w_pct=[26.2, 20]",
    ];
    sets.extend_from_slice(extra);
    Scene::default().with_assignments(sets).unwrap()
}

/// Four times the drying rate, which keeps the longer dryings short.
const FAST: &str = "numerics.drying_speedup=4";
/// A steep evaporation gradient: the top dries twice as fast as the base.
const STEEP_GRADIENT: &str = "drying.evaporation_gradient=1";

#[test]
fn blocks_of_steps_give_the_bits_of_single_steps_through_a_whole_drying() {
    // A bar 4 mm thick: its columns of 0.66 mm cells hold about 10 particles, so contacts
    // are at most about 30 places apart and blocks of 4 steps fit tiles of 128 particles;
    // 48 mm long, it has about 600 free particles, five tiles. Drying to 16.4 % cracks it.
    // On one thread; two threads share the stages in the next test.
    blocks_match_single_steps(&bar(48.0, &[]), 128, 4, 1);
}

#[test]
fn two_threads_sharing_each_stage_of_a_block_give_the_bits_of_single_steps() {
    // A bar four times as long (about 2,400 free particles) in tiles of 512: a stage has
    // about 1,200 contacts and 512 particles, several chunks each, so both threads work on
    // every stage, breaks included. Four times the drying rate keeps it short; both runs
    // dry the same scene.
    blocks_match_single_steps(&bar(192.0, &[FAST]), 512, 4, 2);
}

#[test]
fn blocks_under_an_evaporation_gradient_give_the_bits_of_single_steps() {
    // The first test's bar drying under a steep gradient, four times as fast: each
    // particle's radius, masses and law factors are set inside the blocks' integration for
    // the next step (`step::gradient`), and the micro-crack log computes the radii and water
    // contents of a past step again.
    blocks_match_single_steps(&bar(48.0, &[STEEP_GRADIENT, FAST]), 128, 4, 1);
}

#[test]
fn two_threads_sharing_the_blocks_of_a_gradient_drying_give_the_bits_of_single_steps() {
    // The second test's long bar under the same gradient: both threads write law factors
    // and radii of the next step in every stage.
    blocks_match_single_steps(&bar(192.0, &[STEEP_GRADIENT, FAST]), 512, 4, 2);
}
