//! Throughput of the drying step on the paper's bonded baseline (about 7,800 disks),
//! with one and two threads. Each iteration advances the real drying loop by 100 steps
//! (water content, shrinkage, forces, integration, break logging, neighbour rebuilds).
//! Throughput is reported in particle-steps.
//!
//! `cargo bench -p mudcrack-engine --bench step`

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use mudcrack_engine::run::Desiccation;
use mudcrack_engine::{Control, Scene};

const STEPS: u64 = 100;

fn baseline(c: &mut Criterion) {
    let scene = Scene::default();
    let mut group = c.benchmark_group("drying_step");
    group.sample_size(20);
    // Deposition and bonding happen once, outside the measurement; each thread count starts
    // from a copy of the same prepared case.
    let prepared = Desiccation::new(&scene, &Control::default()).expect("the baseline prepares");
    for threads in [1usize, 2] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .expect("a thread pool");
        let mut case = prepared.clone();
        let particles = case.world.particles.n_free as u64;
        group.throughput(Throughput::Elements(particles * STEPS));
        group.bench_function(
            BenchmarkId::new("baseline_8k", format!("{threads}threads")),
            |b| {
                b.iter(|| {
                    pool.install(|| {
                        for _ in 0..STEPS {
                            case.advance().expect("a stable step");
                        }
                    })
                })
            },
        );
    }
    group.finish();
}

criterion_group!(benches, baseline);
criterion_main!(benches);
