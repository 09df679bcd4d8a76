//! Two-particle checks of the step pipeline against numbers derived by hand.

use glam::DVec2;
use mudcrack_engine::step::{MassScale, StepParams, Stepper, Strength};
use mudcrack_engine::world::{BONDED, BROKEN, JUST_BROKE_SHEAR, JUST_BROKE_TENSION, World};

const R: f64 = 3.0e-4;
const RHO: f64 = 2000.0;
/// Equal radii: kn = 2 R Ec / (2 R) = Ec (per metre of thickness).
const EC: f64 = 1.0e6;
const TN: f64 = 5.0;

/// Particle 0 free at `x0`, particle 1 fixed at the origin, optionally bonded.
fn pair(x0: DVec2, bonded: bool) -> World {
    let mut w = World {
        friction_soil: 0.25,
        friction_base: 0.25,
        base_bond_factor: 1.0,
        ..Default::default()
    };
    w.particles.push(x0, R, false);
    w.particles.push(DVec2::ZERO, R, false);
    w.particles.n_free = 1;
    w.particles.set_masses(&|_| RHO, 1.0, 0.0);
    let mut stepper = Stepper::new(0.1 * R);
    stepper.ensure_neighbours(&mut w);
    assert_eq!(
        w.contacts.len(),
        1,
        "the pair is within the neighbour cutoff"
    );
    if bonded {
        w.contacts[0].state = BONDED;
    }
    w
}

fn params(dt: f64, damping: f64) -> StepParams<'static> {
    StepParams {
        dt,
        damping,
        strength: Strength::Uniform { ec: EC, tn: TN },
        v_bound: 1e3,
        scale: MassScale::ONE,
        next_radius_factor: None,
    }
}

fn mass() -> f64 {
    RHO * std::f64::consts::PI * R * R
}

#[test]
fn bonded_oscillator_has_the_spring_mass_period() {
    // A free disk bonded to a fixed one, stretched by 1 um along the bond, no damping:
    // x(t) = 1um cos(w t), w = sqrt(kn / m). m = 2000 pi (3e-4)^2 = 5.655e-4 kg, kn = 1e6 N/m
    // -> T = 2 pi sqrt(m / kn) = 1.4942e-4 s.
    let mut w = pair(DVec2::new(2.0 * R + 1e-6, 0.0), true);
    let mut st = Stepper::new(0.1 * R);
    let period = 2.0 * std::f64::consts::PI * (mass() / EC).sqrt();
    let dt = period / 2000.0;
    let p = params(dt, 0.0);
    // Time of upward zero crossings of the stretch, interpolated.
    let mut crossings = Vec::new();
    let mut prev = 1e-6;
    for _ in 0..10_000 {
        st.step(&mut w, &p).unwrap();
        let s = w.particles.pos[0].x - 2.0 * R;
        if prev < 0.0 && s >= 0.0 {
            crossings.push(w.time - dt * s / (s - prev));
        }
        prev = s;
    }
    assert!(crossings.len() >= 3, "{crossings:?}");
    let measured = (crossings[crossings.len() - 1] - crossings[0]) / (crossings.len() - 1) as f64;
    // Leapfrog's period error is O((w dt)^2) = 1e-5 here; allow 1e-3.
    assert!(
        ((measured - period) / period).abs() < 1e-3,
        "measured {measured:e}, expected {period:e}"
    );
}

/// Drives particle 0 at constant velocity (infinite mass) until its bond breaks; returns
/// the bond's normal and shear force one step before, the step count and the state.
fn pull_until_break(x0: DVec2, v: DVec2, dt: f64) -> (f64, f64, u64, u8) {
    let mut w = pair(x0, true);
    w.particles.inv_mass[0] = 0.0;
    w.particles.inv_inertia[0] = 0.0;
    w.particles.vel[0] = v;
    let mut st = Stepper::new(0.1 * R);
    let p = params(dt, 0.0);
    let (mut fnorm, mut fs) = (0.0, 0.0);
    for _ in 0..100_000 {
        let rep = st.step(&mut w, &p).unwrap();
        let c = w.contacts[0];
        if rep.breaks > 0 {
            return (fnorm, fs, w.step, c.state);
        }
        fnorm = c.fnorm;
        fs = c.fs;
    }
    panic!("the bond never broke");
}

#[test]
fn bond_breaks_in_the_step_its_tension_passes_tn() {
    // Pulled apart at 1e-7 m per step along the bond: Fn grows by kn * 1e-7 = 0.1 N a step,
    // so it breaks after about Tn / 0.1 = 50 steps, in the first step where Fn > Tn.
    let dt = 1e-7;
    let (fnorm, _, steps, state) =
        pull_until_break(DVec2::new(2.0 * R, 0.0), DVec2::new(1.0, 0.0), dt);
    assert_eq!(state, BROKEN | JUST_BROKE_TENSION);
    let increment = EC * 1.0 * dt;
    assert!(
        fnorm <= TN && fnorm + increment > TN,
        "last intact force {fnorm}"
    );
    assert!((49..=52).contains(&steps), "broke after {steps} steps");
}

#[test]
fn bond_breaks_in_shear_when_fs_passes_ts() {
    // Slid sideways at 1e-7 m per step: |Fs| grows by ks * 1e-7 = 0.1 N a step and the bond
    // breaks in shear (Ts = Tn = 5 N) after about 50 steps, before the tiny normal stretch
    // (second order in the slide) comes near Tn.
    let dt = 1e-7;
    let (fnorm, fs, steps, state) =
        pull_until_break(DVec2::new(2.0 * R, 0.0), DVec2::new(0.0, 1.0), dt);
    assert_eq!(state, BROKEN | JUST_BROKE_SHEAR);
    assert!(
        fs.abs() <= TN && fs.abs() + EC * dt * 1.0 > TN,
        "last intact shear {fs}"
    );
    assert!(fnorm.abs() < 0.1 * TN);
    assert!((49..=52).contains(&steps), "broke after {steps} steps");
}

#[test]
fn unbonded_contact_slides_at_the_coulomb_limit() {
    // Overlap 2 um held constant, sliding at 1e-7 m per step: Fn = -kn * 2e-6 = -2 N, so
    // shear builds by 0.1 N a step and then stays at mu |Fn| = 0.25 * 2 = 0.5 N.
    let mut w = pair(DVec2::new(2.0 * R - 2e-6, 0.0), false);
    w.particles.inv_mass[0] = 0.0;
    w.particles.inv_inertia[0] = 0.0;
    w.particles.vel[0] = DVec2::new(0.0, 1.0);
    let mut st = Stepper::new(0.1 * R);
    let p = params(1e-7, 0.0);
    for _ in 0..20 {
        st.step(&mut w, &p).unwrap();
    }
    let c = w.contacts[0];
    // The slide of 2e-6 m also opens the overlap by (2e-6)^2 / (2 * 6e-4) = 3.3e-9 m: 0.2 %.
    assert!((c.fnorm + 2.0).abs() < 0.01, "{}", c.fnorm);
    assert!(
        (c.fs.abs() - 0.25 * c.fnorm.abs()).abs() < 1e-12,
        "{}",
        c.fs
    );
}

#[test]
fn undamped_elastic_collision_conserves_energy() {
    // Two free unbonded disks meet head-on at 0.1 m/s each, no damping, no gravity: the
    // linear spring is conservative and leapfrog keeps the energy to O((w dt)^2).
    let mut w = pair(DVec2::new(2.0 * R + 1e-5, 0.0), false);
    w.particles.n_free = 2;
    w.particles.vel[0] = DVec2::new(-0.1, 0.0);
    w.particles.vel[1] = DVec2::new(0.1, 0.0);
    let mut st = Stepper::new(0.1 * R);
    // Contact time is half a period of the reduced mass m/2: pi sqrt(m / (2 kn)).
    let dt = std::f64::consts::PI * (mass() / (2.0 * EC)).sqrt() / 200.0;
    let p = params(dt, 0.0);
    let ke = |w: &World| {
        (0..2)
            .map(|k| 0.5 * mass() * w.particles.vel[k].length_squared())
            .sum::<f64>()
    };
    let before = ke(&w);
    for _ in 0..2000 {
        st.step(&mut w, &p).unwrap();
    }
    assert!(w.particles.vel[0].x > 0.0, "the disks bounced apart");
    assert!(((ke(&w) - before) / before).abs() < 1e-3);
}

#[test]
fn unstable_step_is_reported_not_integrated_silently() {
    // Ten times the critical step of a bonded oscillator grows without bound; the step
    // pipeline must stop with a velocity fault rather than produce NaN.
    let mut w = pair(DVec2::new(2.0 * R + 1e-6, 0.0), true);
    let mut st = Stepper::new(0.1 * R);
    let dt = 10.0 * (mass() / EC).sqrt();
    let mut p = params(dt, 0.0);
    p.v_bound = 10.0;
    let err = (0..10_000).find_map(|_| st.step(&mut w, &p).err());
    assert!(err.is_some(), "no fault after 10,000 unstable steps");
}

#[test]
fn next_radius_factor_sets_the_radii_only_after_the_step_used_them() {
    // A bonded row of nine free disks of slightly different radii (two four-lane groups of
    // the vector integration and a scalar tail) beside a fixed one, sliding and spinning, so
    // that every disk feels a shear force and its torque -R fs. The step with
    // `next_radius_factor` must give the bits of a step without it followed by the serial
    // update r = r0 s: a radius set before the torque used it would change the spins.
    const N: usize = 9;
    let build = || {
        let mut w = World {
            friction_soil: 0.25,
            friction_base: 0.25,
            base_bond_factor: 1.0,
            ..Default::default()
        };
        let radius = |k: usize| R * (1.0 + 0.02 * k as f64);
        let mut x = 0.0;
        for k in 0..=N {
            w.particles.push(DVec2::new(x, 0.0), radius(k), false);
            x += radius(k) + radius(k + 1);
        }
        // The last one is kinematic: it keeps its radius whatever the factor.
        w.particles.n_free = N;
        w.particles.set_masses(&|_| RHO, 1.0, 0.0);
        for k in 0..N {
            w.particles.vel[k] = DVec2::new(0.0, 1e-3 * (k as f64 - 4.0));
            w.particles.omega[k] = if k % 2 == 0 { 0.5 } else { -0.3 };
        }
        let mut stepper = Stepper::new(0.1 * R);
        stepper.ensure_neighbours(&mut w);
        assert_eq!(w.contacts.len(), N, "each neighbour pair touches");
        for c in &mut w.contacts {
            c.state = BONDED;
        }
        (w, stepper)
    };
    let ((mut folded, mut sf), (mut serial, mut ss)) = (build(), build());
    let factor = |n: usize| 1.0 - 1e-3 * n as f64;
    for n in 0..4 {
        let mut p = params(1e-6, 0.7);
        p.next_radius_factor = Some(factor(n + 1));
        sf.step(&mut folded, &p).unwrap();
        ss.step(&mut serial, &params(1e-6, 0.7)).unwrap();
        let s = factor(n + 1);
        for k in 0..N {
            serial.particles.radius[k] = serial.particles.r0[k] * s;
        }
        let (a, b) = (&folded.particles, &serial.particles);
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        let xy = |v: &[DVec2]| v.iter().flat_map(|p| [p.x, p.y]).collect::<Vec<_>>();
        assert_eq!(bits(&a.radius), bits(&b.radius), "radii after step {n}");
        assert_eq!(bits(&a.omega), bits(&b.omega), "spins after step {n}");
        assert_eq!(
            bits(&xy(&a.vel)),
            bits(&xy(&b.vel)),
            "velocities after step {n}"
        );
        assert_eq!(
            bits(&xy(&a.pos)),
            bits(&xy(&b.pos)),
            "positions after step {n}"
        );
    }
    let p = &folded.particles;
    assert_eq!(p.radius[N], p.r0[N], "the kinematic disk keeps its radius");
    assert!(p.radius[..N].iter().zip(&p.r0).all(|(r, r0)| r < r0));
    assert!(
        folded.contacts.iter().all(|c| c.fs != 0.0),
        "every bond carries shear, so the torques use the radii"
    );
}

#[test]
fn the_scalar_switch_takes_the_step_off_the_vector_kernels() {
    // `.ci/run` runs the engine's tests a second time with MUDCRACK_SCALAR=1: there every
    // comparison of results above and in the other files must hold on the scalar code.
    // Without it the step takes the widest lanes the CPU has.
    let scalar = std::env::var_os("MUDCRACK_SCALAR").is_some_and(|v| v == "1");
    let lanes = mudcrack_engine::step::kernel_lanes();
    if scalar {
        assert_eq!(lanes, 1);
    } else {
        // Eight lanes with AVX-512 F unless MUDCRACK_AVX512=0, four with AVX2 and FMA.
        #[cfg(target_arch = "x86_64")]
        let (avx2, avx512) = (
            std::arch::is_x86_feature_detected!("avx2")
                && std::arch::is_x86_feature_detected!("fma"),
            std::arch::is_x86_feature_detected!("avx512f"),
        );
        #[cfg(not(target_arch = "x86_64"))]
        let (avx2, avx512) = (false, false);
        let eight = avx2 && avx512 && std::env::var_os("MUDCRACK_AVX512").is_none_or(|v| v != "0");
        assert_eq!(
            lanes,
            if eight {
                8
            } else if avx2 {
                4
            } else {
                1
            }
        );
    }
}

/// A particle resting on a fixed base particle, bonded to it (index 0, "in the sample"), and
/// one falling at 1 m/s far below the base (index 1), whose bond to the first is broken; the
/// base particle is fixed and last (index 2). With `bonded_partner`, a third free particle
/// falls beside the second, bonded to it (index 2; the base particle is then index 3).
fn sample_and_a_fallen_particle(bonded_partner: bool) -> World {
    let mut w = World {
        friction_soil: 0.25,
        friction_base: 0.25,
        base_bond_factor: 1.0,
        ..Default::default()
    };
    w.particles.push(DVec2::new(0.0, 2.0 * R), R, false);
    w.particles.push(DVec2::new(10.0 * R, -20.0 * R), R, false);
    if bonded_partner {
        w.particles.push(DVec2::new(12.0 * R, -20.0 * R), R, false);
    }
    w.particles.push(DVec2::ZERO, R, true);
    let n_free = w.particles.len() - 1;
    w.particles.n_free = n_free;
    w.particles.set_masses(&|_| RHO, 1.0, 9.81);
    for k in 1..n_free {
        w.particles.vel[k] = DVec2::new(0.0, -1.0);
    }
    let mut st = Stepper::new(0.1 * R);
    st.ensure_neighbours(&mut w);
    for c in &mut w.contacts {
        c.state = BONDED;
    }
    // The broken bond of the fallen particle to the sample: kept in the list for ever.
    w.contacts.push(mudcrack_engine::world::Contact {
        state: BROKEN,
        ..mudcrack_engine::world::Contact::new(0, 1, false)
    });
    w.contacts.sort_by_key(|c| (c.i, c.j));
    w
}

/// Steps `world` 3,000 times (3 ms) with `left_below`; the stepper after.
fn fall(world: &mut World, left_below: Option<f64>) -> Stepper {
    let mut st = Stepper::new(0.1 * R);
    st.left_below = left_below;
    let p = params(1e-6, 0.7);
    for _ in 0..3000 {
        st.step(world, &p).unwrap();
    }
    st
}

#[test]
fn a_particle_that_left_the_sample_calls_for_no_rebuilds_and_falls_the_same() {
    // Half the skin is 0.05 R = 15 um; at 1 m/s and more the fallen particle moves that far
    // every 15 steps or fewer, so without the floor the 3,000 steps rebuild about 200 times
    // (at least 100 is asked). With it, only the first rebuild: the particle in the sample
    // moves far less (it sags on its bond under its weight, m g / kn = 5.5e-9 m).
    let floor = Some(-10.0 * R);
    let (mut without, mut with) = (
        sample_and_a_fallen_particle(false),
        sample_and_a_fallen_particle(false),
    );
    let (st_without, st_with) = (fall(&mut without, None), fall(&mut with, floor));
    assert!(st_without.rebuilds >= 100, "{}", st_without.rebuilds);
    assert_eq!(st_with.rebuilds, 1);
    assert_eq!((st_without.left_sample(), st_with.left_sample()), (0, 1));
    // The same bits for both particles: the fallen one interacts with nothing either way.
    let bits = |w: &World| -> Vec<u64> {
        (0..2)
            .flat_map(|k| {
                let (x, v) = (w.particles.pos[k], w.particles.vel[k]);
                [x.x, x.y, v.x, v.y, w.particles.omega[k]].map(f64::to_bits)
            })
            .collect()
    };
    assert_eq!(bits(&without), bits(&with));
    assert!(with.particles.pos[1].y < -20.0 * R - 3e-3, "it fell");
    // Its broken bond stays listed; the bond of the other is intact.
    let states: Vec<(u32, u32, u8)> = with.contacts.iter().map(|c| (c.i, c.j, c.state)).collect();
    assert!(states.contains(&(0, 1, BROKEN)), "{states:?}");
    assert!(states.contains(&(0, 2, BONDED)), "{states:?}");
}

#[test]
fn a_falling_particle_with_an_intact_bond_has_not_left_the_sample() {
    // Two particles bonded to each other fall together: a piece of the sample, which keeps
    // its contacts and its rebuilds.
    let mut w = sample_and_a_fallen_particle(true);
    assert!(
        w.contacts
            .iter()
            .any(|c| (c.i, c.j, c.state) == (1, 2, BONDED))
    );
    let st = fall(&mut w, Some(-10.0 * R));
    assert_eq!(st.left_sample(), 0);
    assert!(st.rebuilds >= 100, "{}", st.rebuilds);
}
