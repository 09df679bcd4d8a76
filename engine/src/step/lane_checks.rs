//! The vector lane types against the one-lane code, bit for bit, for every lane width the
//! engine has (`avx2`'s four, `avx512`'s eight), on contacts and particles drawn to visit
//! every branch: bonds intact and breaking in tension and in shear, touching and separated
//! unbonded contacts, soil-base contacts, deep overlaps, zero and non-zero velocities and
//! spins, speeds beyond the bound, and lengths that are not a multiple of the lanes.
//!
//! Each width's module runs these checks on its `Width` (`entry_points::Vector`) from its own
//! tests, which show as ignored, with the reason, on a CPU that cannot run them.

use glam::DVec2;

use super::entry_points::Vector;
use super::{Interface, Kinematics, LinkLoad, MotionContext, kernels};
use crate::rng::Rng;
use crate::step::{Gradient, GradientLaws, GradientStep, MassScale};
use crate::world::{BONDED, BROKEN, Contact, NEVER, Particles};

/// Says so and returns true where this CPU cannot run the width; panics instead where
/// `MUDCRACK_REQUIRE_LANES` names it (the emulator's run, `engine/tests/avx512-emulated.sh`,
/// which must not pass by comparing nothing).
fn unavailable<V: Vector>() -> bool {
    if V::available() {
        return false;
    }
    let required = std::env::var("MUDCRACK_REQUIRE_LANES")
        .is_ok_and(|v| v.split(',').any(|n| n == V::LANES.to_string()));
    assert!(!required, "{} required but not on this CPU", V::NAME);
    // Built where the CPU had the width but run without it, or run with --include-ignored.
    eprintln!("no {} on this CPU: nothing to compare", V::NAME);
    true
}

/// `n` particles 1 mm apart in a row of rows, jittered so that neighbours overlap,
/// touch or stand apart; a third of the velocities and spins are exactly zero.
fn particles(rng: &mut Rng, n: usize) -> Particles {
    let mut p = Particles::default();
    for k in 0..n {
        let x = (k % 16) as f64 * 1.0e-3 + (rng.uniform() - 0.5) * 0.3e-3;
        let y = (k / 16) as f64 * 1.0e-3 + (rng.uniform() - 0.5) * 0.3e-3;
        p.push(
            DVec2::new(x, y),
            0.4e-3 + 0.2e-3 * rng.uniform(),
            k % 7 == 0,
        );
    }
    for k in 0..n {
        let moving = rng.uniform() > 0.33;
        let v = |rng: &mut Rng| {
            if moving {
                (rng.uniform() - 0.5) * 1e-3
            } else {
                0.0
            }
        };
        p.vel[k] = DVec2::new(v(rng), v(rng));
        p.omega[k] = v(rng) * 10.0;
    }
    p.set_masses(&|_| 2000.0, 1.0, 9.81);
    p
}

/// Contacts between nearby pairs, in (i, j) order, with random states and histories.
fn contacts(rng: &mut Rng, parts: &Particles) -> Vec<Contact> {
    let n = parts.len();
    let mut out = Vec::new();
    for i in 0..n {
        for j in i + 1..n {
            if (parts.pos[j] - parts.pos[i]).length() > 1.6e-3 {
                continue;
            }
            let mut c = Contact::new(i as u32, j as u32, parts.is_base[i] || parts.is_base[j]);
            c.state = match rng.next_u64() % 4 {
                0 => NEVER,
                1 => BROKEN,
                _ => BONDED,
            };
            // Shear histories from 1 mN to 1 kN, so that both Coulomb limits and
            // both shear-break directions are met.
            c.fs = (rng.uniform() - 0.5) * 10f64.powf(6.0 * rng.uniform() - 3.0);
            c.gap_ref = (rng.uniform() - 0.5) * 0.4e-3;
            out.push(c);
        }
    }
    out
}

fn same_bits(a: f64, b: f64) -> bool {
    a.to_bits() == b.to_bits()
}

pub(super) fn kernel_gives_the_scalar_bits<V: Vector>() {
    if unavailable::<V>() {
        return;
    }
    let mut rng = Rng::new(7);
    let mut seen = (0u32, 0usize);
    for round in 0..20 {
        let parts = particles(&mut rng, 61 + round);
        let kin = Kinematics {
            pos: &parts.pos,
            vel: &parts.vel,
            omega: &parts.omega,
            radius: &parts.radius,
        };
        let cs = contacts(&mut rng, &parts);
        let mats = Interface {
            mu_soil: 0.25,
            mu_base: 0.45,
            d: 0.5 + rng.uniform(),
        };
        // Stiff enough that some bonds break, weak enough that some hold.
        let ec = 2.0e6 + 4.0e6 * rng.uniform();
        let tn = 0.5 + rng.uniform();
        let ra = if round % 2 == 0 {
            let strength = |c: &Contact| (ec * (1.0 + 1e-3 * c.i as f64), tn);
            compare_kernels::<V, _>(&kin, &cs, mats, &strength, round)
        } else {
            // The gradient's bond laws (Ec 0.5 + 200.3 h_i h_j MPa: 2-6 MPa for these
            // factors; Tn 150.6 g_i g_j N), from drawn law factors.
            let laws = GradientLaws::new(&crate::scene::Scene::default());
            let factor: Vec<DVec2> = (0..parts.len())
                .map(|_| DVec2::new(0.1 + 0.07 * rng.uniform(), 0.07 + 0.03 * rng.uniform()))
                .collect();
            let bonds = laws.bonds(&factor, &parts.is_base);
            compare_kernels::<V, _>(&kin, &cs, mats, &bonds, round)
        };
        seen.0 += ra.0;
        seen.1 += usize::from(ra.1.is_some());
    }
    // The draw must have visited the rare branches, or the comparison proves little.
    assert!(
        seen.0 > 20 && seen.1 > 3,
        "breaks and overlaps seen: {seen:?}"
    );
}

/// Runs the contact kernel on one lane and on the width's, and asserts the same bits.
fn compare_kernels<V: Vector, S: kernels::BondLaws>(
    kin: &Kinematics,
    cs: &[Contact],
    mats: Interface,
    strength: &S,
    round: usize,
) -> (u32, Option<usize>) {
    let (mut a, mut b) = (cs.to_vec(), cs.to_vec());
    let (mut fa, mut fb) = (
        vec![LinkLoad::default(); a.len()],
        vec![LinkLoad::default(); b.len()],
    );
    let ra = kernels::contact_kernel::<f64, _>(kin, &mut a, &mut fa, 1e-5, mats, strength);
    let rb = V::contact_kernel(kin, &mut b, &mut fb, 1e-5, mats, strength);
    assert_eq!(ra, rb, "breaks and first overlap, round {round}");
    for (k, ((ca, cb), (la, lb))) in a.iter().zip(&b).zip(fa.iter().zip(&fb)).enumerate() {
        assert_eq!(ca.state, cb.state, "state of contact {k}, round {round}");
        for (x, y) in [
            (ca.fnorm, cb.fnorm),
            (ca.fs, cb.fs),
            (la.f.x, lb.f.x),
            (la.f.y, lb.f.y),
            (la.fs, lb.fs),
        ] {
            assert!(
                same_bits(x, y),
                "contact {k}, round {round}: {x:e} against {y:e}"
            );
        }
    }
    ra
}

pub(super) fn exp_gives_the_scalar_bits<V: Vector>() {
    if unavailable::<V>() {
        return;
    }
    let mut rng = Rng::new(5);
    for k in 0..50_000 {
        // Mostly the drying's arguments; every fifth group has a lane outside the range.
        let n = V::LANES;
        let mut x: Vec<f64> = (0..n).map(|_| -12.0 + 14.0 * rng.uniform()).collect();
        if k % 5 == 0 {
            x[k % n] = [-745.0, 705.0, f64::NAN, -1e4][k % 4];
        }
        let y = V::exp(&x);
        for l in 0..n {
            let one = crate::lanes::exp::<f64>(x[l]);
            assert!(
                same_bits(y[l], one) || (one.is_nan() && y[l].is_nan()),
                "exp({:e}): {:e} against {:e}",
                x[l],
                y[l],
                one
            );
        }
    }
}

pub(super) fn integration_gives_the_scalar_bits<V: Vector>() {
    if unavailable::<V>() {
        return;
    }
    let mut rng = Rng::new(11);
    for round in 0..20 {
        let n = 61 + round;
        let parts = particles(&mut rng, n);
        let kin = Kinematics {
            pos: &parts.pos,
            vel: &parts.vel,
            omega: &parts.omega,
            radius: &parts.radius,
        };
        let mut cs = contacts(&mut rng, &parts);
        let mats = Interface {
            mu_soil: 0.25,
            mu_base: 0.45,
            d: 1.0,
        };
        let mut loads = vec![LinkLoad::default(); cs.len()];
        let uniform = kernels::UniformLaws { ec: 4e6, tn: 1.0 };
        kernels::contact_kernel::<f64, _>(&kin, &mut cs, &mut loads, 1e-5, mats, &uniform);
        // The per-particle ranges of the force sums, as `Stepper::rebuild` makes them.
        let (mut i_start, mut j_start) = (vec![0u32; n + 1], vec![0u32; n + 1]);
        for c in &cs {
            i_start[c.i as usize + 1] += 1;
            j_start[c.j as usize + 1] += 1;
        }
        for k in 0..n {
            i_start[k + 1] += i_start[k];
            j_start[k + 1] += j_start[k];
        }
        let mut j_list = vec![0u32; cs.len()];
        let mut fill = j_start.clone();
        for (k, c) in cs.iter().enumerate() {
            j_list[fill[c.j as usize] as usize] = k as u32;
            fill[c.j as usize] += 1;
        }
        let walls = round % 2 == 1;
        let ext_force: Vec<DVec2> = (0..n)
            .map(
                #[inline(always)]
                |_| DVec2::new(rng.uniform() - 0.5, rng.uniform() - 0.5),
            )
            .collect();
        let ext_torque: Vec<f64> = (0..n)
            .map(
                #[inline(always)]
                |_| rng.uniform() - 0.5,
            )
            .collect();
        // In even rounds every fifth particle has left the sample (`Stepper::left_below`):
        // NaN where it was at the rebuild, so its displacement must be passed over.
        let at_build: Vec<DVec2> = parts
            .pos
            .iter()
            .enumerate()
            .map(
                #[inline(always)]
                |(k, p)| {
                    if round % 2 == 0 && k % 5 == 2 {
                        DVec2::NAN
                    } else {
                        *p * 0.999
                    }
                },
            )
            .collect();
        let laws = GradientLaws::new(&crate::scene::Scene::default());
        let rates: Vec<f64> = (0..n).map(|_| 0.4 + 0.2 * rng.uniform()).collect();
        let next = Gradient {
            laws: &laws,
            rates: &rates,
            time: 20.0 + 1e-5,
        };
        let mut anchors = super::gradient::Anchors::default();
        anchors.ensure(&next);
        let ctx = MotionContext {
            dt: 1e-5,
            alpha: 0.7,
            scale: MassScale {
                inv_mass: 0.9,
                inv_inertia: 0.8,
                weight: 1.1,
            },
            // Low enough that some particles are beyond it.
            bound2: 0.02 * 0.02,
            has_walls: walls,
            ext_force: &ext_force,
            ext_torque: &ext_torque,
            pos_at_build: &at_build,
            r0: &parts.r0,
            // Every third round dries under a gradient: masses from each particle's w,
            // and the next step's radii and law factors written after the integration.
            next_radius_factor: (round % 3 == 1).then_some(0.97),
            gradient: (round % 3 == 2).then_some(GradientStep {
                now: Gradient {
                    laws: &laws,
                    rates: &rates,
                    time: 20.0,
                },
                next_time: next.time,
                anchor: anchors.of(&laws, next.time),
            }),
            inv_mass: &parts.inv_mass,
            inv_inertia: &parts.inv_inertia,
            weight: &parts.weight,
            i_start: &i_start,
            j_start: &j_start,
            j_list: &j_list,
        };
        // A chunk that starts past particle 0, as the phases hand them out.
        let base = 3;
        let (mut pa, mut va, mut oa) = (parts.pos.clone(), parts.vel.clone(), parts.omega.clone());
        let (mut pb, mut vb, mut ob) = (pa.clone(), va.clone(), oa.clone());
        let (mut radius_a, mut radius_b) = (parts.radius.clone(), parts.radius.clone());
        let (mut factor_a, mut factor_b) = (vec![DVec2::ONE; n], vec![DVec2::ONE; n]);
        let ra = ctx.integrate_lanes::<f64>(
            base,
            &loads,
            &mut pa[base..],
            &mut va[base..],
            &mut oa[base..],
            &mut radius_a[base..],
            &mut factor_a[base..],
        );
        let rb = V::integrate_chunk(
            &ctx,
            base,
            &loads,
            &mut pb[base..],
            &mut vb[base..],
            &mut ob[base..],
            &mut radius_b[base..],
            &mut factor_b[base..],
        );
        assert!(
            same_bits(ra.0, rb.0) && same_bits(ra.1, rb.1),
            "maxima, round {round}"
        );
        // The largest displacement is that of the particles still in the sample.
        let in_sample = (base..n)
            .filter(|&k| !at_build[k].x.is_nan())
            .map(|k| {
                let d = pa[k] - at_build[k];
                d.x * d.x + d.y * d.y
            })
            .fold(0.0, f64::max);
        assert!(
            same_bits(ra.0, in_sample),
            "round {round}: {:e} against {in_sample:e}",
            ra.0
        );
        assert_eq!(
            ra.2.map(
                #[inline(always)]
                |f| f.0
            ),
            rb.2.map(
                #[inline(always)]
                |f| f.0
            ),
            "first fault, round {round}"
        );
        assert!(
            ra.2.is_some(),
            "round {round} must see a speed beyond the bound"
        );
        for k in 0..n {
            for (x, y) in [
                (pa[k].x, pb[k].x),
                (pa[k].y, pb[k].y),
                (va[k].x, vb[k].x),
                (va[k].y, vb[k].y),
                (oa[k], ob[k]),
                (radius_a[k], radius_b[k]),
                (factor_a[k].x, factor_b[k].x),
                (factor_a[k].y, factor_b[k].y),
            ] {
                assert!(
                    same_bits(x, y),
                    "particle {k}, round {round}: {x:e} against {y:e}"
                );
            }
        }
    }
}
