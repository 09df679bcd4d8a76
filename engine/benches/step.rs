//! Throughput of the drying step on the paper's bonded baseline (about 8,000 disks), with
//! one and two threads: the criterion form of `mudcrack bench`. Each iteration advances the
//! real drying loop by 100 steps (water content, shrinkage, forces, integration, break
//! logging, neighbour rebuilds). Throughput is reported in particle-steps.
//!
//! `cargo bench -p mudcrack-engine --bench step`
//!
//! The settled packing comes from `data/packings/` (the store of the service and of
//! `mudcrack bench`, whose files are `<key>.json`), so only the first run on a machine
//! deposits it (about two minutes).

use std::path::PathBuf;

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use mudcrack_engine::run::{Desiccation, PackingStore, desiccation_spec};
use mudcrack_engine::sample::{self, DepositionInputs, Settled};
use mudcrack_engine::{Control, Scene};

const STEPS: u64 = 100;

/// The service's packing files (`<key>.json`), read as it reads them; written under a
/// temporary name and renamed, so that a service reading the same directory never sees half
/// a file.
struct PackingFiles(PathBuf);

impl PackingStore for PackingFiles {
    fn load(&self, key: &str) -> Option<Settled> {
        let bytes = std::fs::read(self.0.join(format!("{key}.json"))).ok()?;
        serde_json::from_slice(&bytes).ok()
    }

    fn save(&self, key: &str, settled: &Settled) {
        let written = std::fs::create_dir_all(&self.0).and_then(|()| {
            let text = serde_json::to_vec(settled).map_err(std::io::Error::other)?;
            let tmp = self
                .0
                .join(format!("{key}.json.bench-{}", std::process::id()));
            std::fs::write(&tmp, text)?;
            std::fs::rename(&tmp, self.0.join(format!("{key}.json")))
        });
        if let Err(e) = written {
            eprintln!("could not keep the packing in {}: {e}", self.0.display());
        }
    }
}

fn baseline(c: &mut Criterion) {
    let scene = Scene::default();
    let store = PackingFiles(PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../data/packings"));
    let spec = desiccation_spec(&scene);
    let (settled, _) = sample::load_or_deposit(
        &DepositionInputs::new(&scene, &spec),
        Some(&store),
        &Control::default(),
    )
    .expect("the baseline deposits");
    let prepared = sample::finish(&scene, spec, settled);
    let mut group = c.benchmark_group("drying_step");
    group.sample_size(20);
    for threads in [1usize, 2] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .expect("a thread pool");
        // Each thread count starts from a copy of the same prepared case.
        let mut case =
            Desiccation::from_prepared(&scene, prepared.clone(), std::time::Instant::now());
        let particles = case.world.particles.n_free as u64;
        group.throughput(Throughput::Elements(particles * STEPS));
        group.bench_function(
            BenchmarkId::new("baseline_8k", format!("{threads}threads")),
            |b| {
                b.iter(|| {
                    pool.install(|| {
                        let last = case.world.step + STEPS;
                        while case.world.step < last {
                            case.advance_until(last).expect("a stable step");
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
