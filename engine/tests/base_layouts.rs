//! The base's layouts: a row of touching particles, a row with gaps, and the settled bottom
//! layer fixed in place.

use mudcrack_engine::drying::desiccation_spec;
use mudcrack_engine::outcome::WallId;
use mudcrack_engine::sample::{self, Prepared};
use mudcrack_engine::{Control, Scene};

fn prepared(extra: &[&str]) -> Prepared {
    let mut sets = vec!["sample.length_mm=12", "sample.height_mm=4"];
    sets.extend_from_slice(extra);
    let scene = Scene::default().with_assignments(sets).unwrap();
    sample::prepare(&scene, desiccation_spec(&scene), &Control::default()).unwrap()
}

fn base(p: &Prepared) -> Vec<usize> {
    let parts = &p.world.particles;
    (0..parts.len()).filter(|&k| parts.is_base[k]).collect()
}

#[test]
fn a_row_with_gaps_spaces_its_particles_by_the_gap() {
    // rb = 0.3 mm over 12 mm: touching, floor(12 / 0.6) = 20 particles; with a gap of one
    // radius, floor(12 / (0.6 + 0.3)) = 13, spread evenly: 12 / 13 = 0.923 mm apart.
    let touching = prepared(&[]);
    assert_eq!(base(&touching).len(), 20);
    let gapped = prepared(&["base.gap_ratio=1"]);
    let b = base(&gapped);
    assert_eq!(b.len(), 13);
    let mut xs: Vec<f64> = b.iter().map(|&k| gapped.world.particles.pos[k].x).collect();
    xs.sort_by(f64::total_cmp);
    for w in xs.windows(2) {
        assert!((w[1] - w[0] - 12e-3 / 13.0).abs() < 1e-12, "{xs:?}");
    }
    assert!(gapped.info.soil_base_bonds > 0, "{:?}", gapped.info);
}

#[test]
fn the_settled_layer_becomes_a_fixed_irregular_base_at_y_0() {
    let p = prepared(&[r#"base.layout="settled_layer""#]);
    let parts = &p.world.particles;
    let b = base(&p);
    // About one soil particle per diameter along the floor: 12 mm / 0.6 mm = 20; the
    // layer is irregular, so somewhat fewer touch the floor.
    assert!((12..=22).contains(&b.len()), "{} base particles", b.len());
    // Soil-sized (radii 0.27-0.33 mm), fixed (after the free particles), tops about y = 0.
    for &k in &b {
        assert!((0.27e-3..=0.33e-3).contains(&parts.radius[k]));
        assert!(k >= parts.n_free);
    }
    let mean_top = b
        .iter()
        .map(|&k| parts.pos[k].y + parts.radius[k])
        .sum::<f64>()
        / b.len() as f64;
    assert!(mean_top.abs() < 1e-12, "mean top {mean_top}");
    // Irregular: the tops are not all level, unlike a row's.
    let spread = b
        .iter()
        .map(|&k| (parts.pos[k].y + parts.radius[k] - mean_top).abs())
        .fold(0.0, f64::max);
    assert!(spread > 1e-6, "tops within {spread} m of their mean");
    // No flat floor stays under it, and the soil is bonded to it with d = 1.
    assert!(p.world.walls.iter().all(|w| w.id != WallId::Base));
    assert!(p.info.soil_base_bonds as usize >= b.len(), "{:?}", p.info);
    assert_eq!(p.info.base_particles as usize, b.len());
}
