//! Deposits the packing of a scene and prints its statistics and the deposition's wall time:
//! `cargo run --release -p mudcrack-engine --example deposit -- [SEED [PATH=VALUE...]]`
//! (the baseline scene by default; assignments as `mudcrack run --set`).
use mudcrack_engine::Scene;
use mudcrack_engine::control::Control;
use mudcrack_engine::drying::desiccation_spec;
use mudcrack_engine::sample::{self, DepositionInputs};
use mudcrack_engine::world::BONDED;
use std::time::Instant;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let mut args = args.iter().map(String::as_str);
    let seed: u64 = args.next().map_or(1, |s| s.parse().expect("a seed"));
    let mut scene = Scene::default()
        .with_assignments(args)
        .expect("valid assignments");
    scene.seed = seed;
    let spec = desiccation_spec(&scene);
    let inputs = DepositionInputs::new(&scene, &spec);
    let t0 = Instant::now();
    let (settled, stepper) = sample::deposit(&inputs, &Control::default()).expect("deposits");
    eprintln!("rebuilds {}, {:?}", stepper.rebuilds, stepper.stats);
    let secs = t0.elapsed().as_secs_f64();
    let p = sample::finish(&scene, spec, settled);
    // Soil particles bonded to no other soil particle: only the base (or nothing) holds them.
    let parts = &p.world.particles;
    let mut bonds = vec![0u32; parts.len()];
    for c in p
        .world
        .contacts
        .iter()
        .filter(|c| c.state & BONDED != 0 && !c.soil_base)
    {
        bonds[c.i as usize] += 1;
        bonds[c.j as usize] += 1;
    }
    let unbonded = (0..parts.len())
        .filter(|&k| !parts.is_base[k] && bonds[k] == 0)
        .count();
    let i = &p.info;
    println!(
        "seed {seed}: {secs:.2} s, {} steps, {} soil particles, area fraction {:.4}, \
         {:.3} bonds per particle, {} soil-base bonds, {unbonded} without a soil bond",
        i.settle_steps, i.soil_particles, i.area_fraction, i.bonds_per_particle, i.soil_base_bonds
    );
}
