//! The tensile test on a perfect hexagonal lattice of equal disks, against the lattice's
//! strength and modulus derived by hand. It pins down the measurement (grips, stress,
//! modulus fit) independently of any deposited packing: the calibration study finds
//! sigma_t about a fifth of the paper's Eq. 13 (docs/REPRODUCTION.md), and this test
//! says how much a bonded disk packing of this size can carry at best.
//!
//! Derivation (2D, disks of diameter D, thickness t = 1 m, every neighbour pair bonded at
//! zero gap, kn = ks = k; kn_ball_ball = 2 min(R) Ec / (Ri + Rj) = Ec for equal disks).
//! Bonds point at theta = 0, 60, ..., 300 deg. Under a homogeneous strain (eps along the
//! rows, eps_y across, no rotation, which the lattice's symmetry gives) the bond at theta
//! stretches by u_n = D (eps cos^2 + eps_y sin^2) and shears by u_t = D sin cos (eps_y -
//! eps). The stress of one particle's six half-bonds over its area A = sqrt(3)/2 D^2 is
//! sigma = 1/(2A) sum f (x) r; with sum cos^4 = sum sin^4 = 9/4 and sum cos^2 sin^2 = 3/4:
//!   sigma_yy = D^2/(2A) [k (3/4 eps + 9/4 eps_y) + k 3/4 (eps_y - eps)] = 0  =>  eps_y = 0
//!   sigma_xx = D^2/(2A) [k 9/4 eps + k 3/4 eps] = sqrt(3) k eps / t.
//! So E = sqrt(3) Ec (Poisson's ratio 0 when ks = kn), and the free faces need no
//! correction: the traction of the two diagonals of a face particle cancels (normal part
//! -sqrt(3)/4 k D eps, shear part +sqrt(3)/4 k D eps). The bonds along the pull carry the
//! most, F = k D eps (the diagonals k D eps / 4 in tension, sqrt(3)/4 k D eps in shear), so
//! they break first, all at once, at k D eps = Tn:
//!   sigma_t = sqrt(3) Tn / (D t).
//! That is for a uniform strain; the test's rigid grips make it uneven near their edges
//! (see the assertions).

use std::time::Instant;

use glam::DVec2;
use mudcrack_engine::laws::Material;
use mudcrack_engine::sample::{Settled, finish};
use mudcrack_engine::tensile::{pull, tensile_spec};
use mudcrack_engine::world::Particles;
use mudcrack_engine::{Control, Scene};

/// Radius of the lattice's disks, m (the paper's mean soil radius is 0.3 mm).
const R: f64 = 0.3e-3;
/// Rows of the lattice; the specimen's width is the rows' share of height, ROWS sqrt(3) R.
const ROWS: usize = 10;

/// A lattice of `ROWS` rows along x, every other row shifted by R, filling `length`.
fn lattice(length: f64) -> Settled {
    let mut particles = Particles::default();
    let row_height = 3f64.sqrt() * R;
    for row in 0..ROWS {
        let shift = if row % 2 == 1 { R } else { 0.0 };
        let y = R + row as f64 * row_height;
        let mut x = R + shift;
        while x <= length - R + 1e-12 {
            particles.push(DVec2::new(x, y), R, false);
            x += 2.0 * R;
        }
    }
    Settled {
        particles,
        walls: Vec::new(),
        steps: 0,
        ratio: 0.0,
    }
}

#[test]
fn hexagonal_lattice_gives_the_hand_derived_strength_and_modulus() {
    let width_mm = ROWS as f64 * 3f64.sqrt() * R * 1e3;
    let width = format!("tensile.width_mm={width_mm}");
    let scene = Scene::default()
        .with_assignments([
            "kind=tensile_test",
            "tensile.length_mm=12",
            width.as_str(),
            "tensile.grip_mm=1.5",
            "drying.w_initial_pct=20",
            "sample.radius_min_mm=0.3",
            "sample.radius_max_mm=0.3",
        ])
        .unwrap();
    scene.validate().unwrap();
    let settled = lattice(scene.tensile.length_mm * 1e-3);
    let prepared = finish(&scene, tensile_spec(&scene), settled);
    // Every touching pair with a free particle in it is bonded (pairs of two grip particles
    // are never listed: nothing moves them relative to each other).
    let parts = &prepared.world.particles;
    let touching = (0..parts.n_free)
        .flat_map(|i| (i + 1..parts.len()).map(move |j| (i, j)))
        .filter(|&(i, j)| ((parts.pos[j] - parts.pos[i]).length() - 2.0 * R).abs() < 1e-9)
        .count();
    assert!(touching > 400, "{touching} touching pairs");
    assert_eq!(prepared.info.bonds as usize, touching);

    // The grips are rigid, and in a staggered lattice their inner edges differ from row to
    // row, so the strained length of a row is the span between its innermost grip particles,
    // not the nominal gauge (length - 2 grip) that the modulus fit divides by. Rows act in
    // parallel, so the modulus read lies between gauge/longest span and gauge/shortest span
    // times sqrt(3) Ec.
    let (n_free, right) = (parts.n_free, prepared.right_grip_start);
    let row_of = |k: usize| ((parts.pos[k].y - R) / (3f64.sqrt() * R)).round() as usize;
    let mut spans = [(f64::NEG_INFINITY, f64::INFINITY); ROWS];
    for k in n_free..parts.len() {
        let span = &mut spans[row_of(k)];
        if k < right {
            span.0 = span.0.max(parts.pos[k].x);
        } else {
            span.1 = span.1.min(parts.pos[k].x);
        }
    }
    let spans: Vec<f64> = spans.iter().map(|(l, r)| r - l).collect();
    let (shortest, longest) = spans
        .iter()
        .fold((f64::INFINITY, 0.0f64), |(a, b), &s| (a.min(s), b.max(s)));
    let t = &scene.tensile;
    let gauge = (t.length_mm - 2.0 * t.grip_mm) * 1e-3;
    let grip_edges = [t.grip_mm * 1e-3, (t.length_mm - t.grip_mm) * 1e-3];

    let out = pull(&scene, prepared, &Control::default(), Instant::now()).unwrap();
    let first = out.microcracks.first().expect("bonds break").x_m;
    let result = out.tensile.expect("a tensile result");
    let mat = Material::new(&scene);
    let w = scene.drying.w_initial_pct;
    let sigma_hand_kpa = 3f64.sqrt() * mat.tn(w) / (2.0 * R) / 1e3;
    let e_hand_mpa = 3f64.sqrt() * mat.ec(w) / 1e6;
    let e_range = (e_hand_mpa * gauge / longest, e_hand_mpa * gauge / shortest);
    eprintln!(
        "sigma_t {:.3} kPa (uniform lattice {sigma_hand_kpa:.3}); E {:.4} MPa (sqrt(3) Ec \
         {e_hand_mpa:.4}, with the grips' row spans {:.4}-{:.4}); first break at x = {:.2} mm",
        result.sigma_t_kpa,
        result.e_mpa,
        e_range.0,
        e_range.1,
        first * 1e3
    );
    assert!(
        result.e_mpa > e_range.0 && result.e_mpa < e_range.1,
        "E {} outside {e_range:?}",
        result.e_mpa
    );
    // The uniform lattice's strength is an upper bound; the rigid grips concentrate the
    // strain at their staggered edges, so the first bonds break there, and the peak is
    // lower. Half the bound is far above the fifth of Eq. 13 that the calibration study
    // reads: if the protocol lost that much, this would catch it.
    assert!(
        grip_edges.iter().any(|e| (first - e).abs() < 2.0 * R),
        "first break at {first}, not at a grip edge {grip_edges:?}"
    );
    assert!(
        result.sigma_t_kpa < sigma_hand_kpa && result.sigma_t_kpa > 0.5 * sigma_hand_kpa,
        "sigma_t {} against the uniform lattice's {sigma_hand_kpa}",
        result.sigma_t_kpa
    );
}
