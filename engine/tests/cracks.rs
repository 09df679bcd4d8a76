//! Crack analysis on synthetic inputs whose answers are known by construction.
//!
//! Every test uses particles of radius R = 0.3 mm, so the mean diameter is D = 0.6 mm and the
//! default rules read: link 2 D = 1.2 mm, main crack >= 5 D = 3 mm, base band 2 D = 1.2 mm.

use mudcrack_engine::cracks::{CrackSet, analyse, edge_curling, find_cracks, principal_axis};
use mudcrack_engine::outcome::*;
use mudcrack_engine::scene::{CrackRules, Scene};

const R: f64 = 0.3e-3;
const MM: f64 = 1e-3;

fn packing() -> PackingInfo {
    PackingInfo {
        soil_particles: 0,
        base_particles: 0,
        bonds: 0,
        soil_base_bonds: 0,
        wall_bonds: 0,
        bonds_per_particle: 4.0,
        area_fraction: 0.83,
        length_m: 90.0 * MM,
        height_m: 30.0 * MM,
        mean_radius_m: R,
        settle_steps: 0,
        settle_ratio: 0.0,
    }
}

/// Builds a micro-crack log and a final snapshot holding each broken bond's two particles.
struct Synth {
    log: Vec<MicroCrack>,
    snap: Snapshot,
    next_id: u32,
}

impl Synth {
    fn new() -> Self {
        Synth {
            log: Vec::new(),
            snap: Snapshot {
                w_pct: 16.4,
                time_s: 10.0,
                step: 1,
                particles: Vec::new(),
                links: Vec::new(),
            },
            next_id: 0,
        }
    }

    fn particle(&mut self, x: f64, y: f64, fixed: bool) -> u32 {
        let id = self.next_id;
        self.next_id += 1;
        self.snap.particles.push(ParticleState {
            id,
            x_m: x,
            y_m: y,
            radius_m: R,
            vx_m_s: 0.0,
            vy_m_s: 0.0,
            fixed,
        });
        id
    }

    /// A broken soil-soil bond with its contact point at (x, y) mm, the bond at `bond_deg`
    /// from +x, surface gap `gap_mm` in the snapshot, broken at time `t`.
    fn bond(&mut self, x: f64, y: f64, bond_deg: f64, gap_mm: f64, t: f64, mode: BreakMode) {
        let (s, c) = bond_deg.to_radians().sin_cos();
        let h = R + 0.5 * gap_mm * MM;
        let (px, py) = (x * MM, y * MM);
        let i = self.particle(px - c * h, py - s * h, false);
        let j = self.particle(px + c * h, py + s * h, false);
        self.snap.links.push(LinkSnapshot {
            i,
            j,
            kind: LinkKind::SoilSoil,
            state: LinkState::Broken,
            normal_force_n: 0.0,
            shear_force_n: 0.0,
            gap_m: gap_mm * MM,
        });
        self.log
            .push(micro(px, py, t, mode, LinkKind::SoilSoil, i, j));
    }

    /// `n` broken bonds along a line from (x0, y0) mm at `angle_deg` from vertical (positive
    /// leaning right going up), `step_mm` apart, breaking one after another from the start.
    fn line(&mut self, x0: f64, y0: f64, angle_deg: f64, n: usize, step_mm: f64, t0: f64) {
        let (s, c) = angle_deg.to_radians().sin_cos();
        for k in 0..n {
            let d = k as f64 * step_mm;
            // The bond runs across the crack: perpendicular to its direction (s, c).
            let bond_deg = -angle_deg;
            self.bond(
                x0 + s * d,
                y0 + c * d,
                bond_deg,
                0.05,
                t0 + 0.01 * k as f64,
                BreakMode::Tension,
            );
        }
    }

    fn run(&self) -> CrackSet {
        find_cracks(&self.log, &self.snap, &packing(), &CrackRules::default())
    }
}

fn micro(x: f64, y: f64, t: f64, mode: BreakMode, kind: LinkKind, i: u32, j: u32) -> MicroCrack {
    MicroCrack {
        time_s: t,
        w_pct: 26.2 - 5.0 * t,
        w_bond_pct: 26.2 - 5.0 * t,
        x_m: x,
        y_m: y,
        bond_angle_rad: 0.0,
        mode,
        kind,
        i,
        j,
    }
}

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol
}

#[test]
fn vertical_line_is_one_crack_at_zero_degrees() {
    // 20 bonds 0.5 mm apart from y = 0.3 mm: extent 19 * 0.5 = 9.5 mm >= 3 mm, spacing
    // 0.5 mm < 1.2 mm, so one main crack, vertical, starting within the base band.
    let mut s = Synth::new();
    s.line(45.0, 0.3, 0.0, 20, 0.5, 0.0);
    let set = s.run();
    assert_eq!(set.cracks.len(), 1, "{set:?}");
    let c = &set.cracks[0];
    assert_eq!(c.id, 1);
    assert!(close(c.angle_deg, 0.0, 1e-9), "{}", c.angle_deg);
    assert!(close(c.length_mm, 9.5, 1e-9), "{}", c.length_mm);
    assert!(c.bottom_initiated);
    assert!(close(c.initiation_y_m, 0.3 * MM, 1e-15));
    assert!(close(c.initiation_w_pct, 26.2, 1e-12));
    // Highest point 0.3 + 9.5 = 9.8 mm of a 30 mm thick sample (radii unchanged: no shrink).
    assert!(
        close(c.height_fraction, 9.8 / 30.0, 1e-9),
        "{}",
        c.height_fraction
    );
    assert_eq!(
        (c.microcracks, c.tension_breaks, c.shear_breaks),
        (20, 20, 0)
    );
    assert!(close(c.bottom_y_m, 0.3 * MM, 1e-12) && close(c.top_y_m, 9.8 * MM, 1e-12));
    assert!(set.crack_of.iter().all(|&k| k == Some(1)));
    assert_eq!((set.minor_clusters, set.tension, set.shear), (0, 20, 0));
    assert_eq!(set.first_crack, Some(0));
}

#[test]
fn inclined_lines_have_signed_angles() {
    // +60: going up the line moves right (top end right of the bottom end), as the paper's
    // right edge crack (57.5); -60 leans left like its left edge crack (-61). The lines
    // start above the basal band (the next test has one starting in it).
    for angle in [60.0, -60.0, 30.0, -15.0] {
        let mut s = Synth::new();
        s.line(45.0, 1.5, angle, 20, 0.5, 0.0);
        let set = s.run();
        assert_eq!(set.cracks.len(), 1, "{angle}");
        let c = &set.cracks[0];
        assert!(close(c.angle_deg, angle, 1e-6), "{angle}: {}", c.angle_deg);
        // On a straight line the ends read the same angle as the axis.
        assert!(
            close(c.ends_angle_deg, angle, 1e-6),
            "{angle}: {}",
            c.ends_angle_deg
        );
        assert_eq!(c.top_x_m > c.bottom_x_m, angle > 0.0);
        assert!(close(c.length_mm, 9.5, 1e-9));
    }
}

#[test]
fn an_inclined_crack_keeps_the_band_breaks_it_reaches_directly() {
    // A line at 60 deg from y = 0.3 mm, 0.5 mm apart, climbs 0.25 mm a break: its breaks at
    // 0.3, 0.55, 0.8 and 1.05 mm lie in the 1.2 mm band. The last two are within the link
    // (1.2 mm) of its break at 1.3 mm and join it; the first two reach it only through band
    // breaks (2.0 and 1.5 mm from the nearest break above the band) and stay basal damage.
    let mut s = Synth::new();
    s.line(45.0, 0.3, 60.0, 20, 0.5, 0.0);
    let set = s.run();
    assert_eq!((set.cracks.len(), set.minor_clusters), (1, 1));
    let c = &set.cracks[0];
    assert_eq!(c.microcracks, 18);
    assert!(close(c.length_mm, 8.5, 1e-9), "{}", c.length_mm);
    assert!(close(c.angle_deg, 60.0, 1e-6), "{}", c.angle_deg);
    // Still bottom-initiated, from its lowest break that joined: 0.8 mm.
    assert!(c.bottom_initiated);
    assert!(close(c.initiation_y_m, 0.8 * MM, 1e-12));
    assert_eq!(&set.crack_of[..3], &[None, None, Some(1)]);
}

#[test]
fn the_ends_angle_joins_the_lowest_and_highest_breaks_alone() {
    // A vertical line of 10 breaks 0.5 mm apart from (45, 1.5) to (45, 6) mm, and one more
    // break at (46, 6.5): 1.12 mm from the line's top, within the 1.2 mm link. The axis
    // barely turns (one point of 11 off the line); the ends join (45, 1.5) and (46, 6.5):
    // atan(1 / 5) = 11.31 deg.
    let mut s = Synth::new();
    s.line(45.0, 1.5, 0.0, 10, 0.5, 0.0);
    s.line(46.0, 6.5, 0.0, 1, 0.5, 1.0);
    let set = s.run();
    assert_eq!(set.cracks.len(), 1);
    let c = &set.cracks[0];
    assert!(
        close(c.ends_angle_deg, 11.309932474020215, 1e-9),
        "{}",
        c.ends_angle_deg
    );
    assert!(c.angle_deg > 0.0 && c.angle_deg < 6.0, "{}", c.angle_deg);
}

#[test]
fn horizontal_band_is_not_a_main_crack_but_reads_ninety() {
    // 20 breaks 0.5 mm apart along y = 0.3 mm: 9.5 mm long (a main crack's length) but it
    // rises 0, below the 3 D rise rule: basal damage, a minor cluster.
    let mut s = Synth::new();
    s.line(10.0, 0.3, 90.0, 20, 0.5, 0.0);
    let set = s.run();
    assert!(set.cracks.is_empty(), "{:?}", set.cracks);
    assert_eq!(set.minor_clusters, 1);
    // And the axis helper directly: a line along -x still reads +90, in (-90, 90].
    let a = principal_axis(&[[1.0, 0.0], [0.0, 0.0], [-1.0, 0.0]]);
    assert!(close(a.angle_deg, 90.0, 1e-9) && close(a.length, 2.0, 1e-12));
}

/// Rules with `base_band_diameters` changed.
fn band(diameters: f64) -> CrackRules {
    CrackRules {
        base_band_diameters: diameters,
        ..CrackRules::default()
    }
}

#[test]
fn a_band_row_does_not_join_two_vertical_cracks() {
    // Two vertical lines from y = 0.3 mm at x = 30 and 50 mm (their breaks at 0.3 and 0.8 mm
    // lie in the 1.2 mm band), and the bottom layer broken between them along y = 0.3 mm,
    // 0.5 mm apart, after the lines: the row connects both lines.
    let mut s = Synth::new();
    s.line(30.0, 0.3, 0.0, 20, 0.5, 0.0);
    s.line(50.0, 0.3, 0.0, 20, 0.5, 0.5);
    let row_start = s.log.len();
    for k in 0..39 {
        let x = 30.5 + 0.5 * k as f64;
        s.bond(x, 0.3, 90.0, 0.05, 1.0 + 0.01 * k as f64, BreakMode::Shear);
    }
    // Without a band (everything above it) the row chains the lines into one flat cluster.
    let merged = find_cracks(&s.log, &s.snap, &packing(), &band(0.0));
    assert_eq!(merged.cracks.len(), 1, "{:?}", merged.cracks);
    assert!(merged.cracks[0].angle_deg.abs() > 80.0);

    let set = s.run();
    assert_eq!(set.cracks.len(), 2, "{:?}", set.cracks);
    for (c, x) in set.cracks.iter().zip([30.0, 50.0]) {
        // Each line keeps its own two band breaks and the row's break next to its foot
        // (30.5 or 49.5 mm: 1.12 mm from the line's break at 1.3 mm), which tilts it a little.
        assert_eq!(c.microcracks, 21, "{c:?}");
        assert!(c.angle_deg.abs() < 5.0, "{}", c.angle_deg);
        assert!(c.bottom_initiated);
        assert!(close(c.initiation_x_m, x * MM, 1e-12));
        assert!(close(c.initiation_y_m, 0.3 * MM, 1e-12));
    }
    // The rest of the row is basal damage: one minor cluster, in no crack.
    assert_eq!(set.minor_clusters, 1);
    let row = &set.crack_of[row_start..];
    assert_eq!(row.iter().filter(|c| c.is_none()).count(), 37);
    assert_eq!((row[0], row[38]), (Some(1), Some(2)));
}

#[test]
fn a_band_micro_crack_joins_the_nearest_cluster() {
    // Two vertical lines from y = 1.5 mm (above the band), 1.5 mm apart (> 1.2 mm: two
    // cracks), and one break in the band at (40.5, 0.9) mm: 0.78 mm from the left line's
    // lowest break and 1.17 mm from the right one's, within the link of both.
    let mut s = Synth::new();
    s.line(40.0, 1.5, 0.0, 12, 0.5, 0.0);
    s.line(41.5, 1.5, 0.0, 12, 0.5, 0.5);
    s.bond(40.5, 0.9, 0.0, 0.05, 2.0, BreakMode::Tension);
    let set = s.run();
    assert_eq!(set.cracks.len(), 2);
    assert_eq!(set.crack_of[24], Some(1));
    assert_eq!(
        (set.cracks[0].microcracks, set.cracks[1].microcracks),
        (13, 12)
    );
}

#[test]
fn a_lone_band_row_stays_a_minor_cluster() {
    // 20 breaks 0.5 mm apart zigzagging between y = 0.3 and 1.1 mm: 9.5 mm long, rising
    // 0.8 mm, all in the 1.2 mm band. Minor under the default rules (rise < 3 D), and still
    // minor when the rise rule would pass it (1 D = 0.6 mm): it never leaves the band.
    let zigzag = |y0: f64| {
        let mut s = Synth::new();
        for k in 0..20 {
            let y = y0 + if k % 2 == 0 { 0.0 } else { 0.8 };
            s.bond(
                10.0 + 0.5 * k as f64,
                y,
                90.0,
                0.05,
                0.01 * k as f64,
                BreakMode::Shear,
            );
        }
        s
    };
    let low_rise = CrackRules {
        main_min_rise_diameters: 1.0,
        ..CrackRules::default()
    };
    let s = zigzag(0.3);
    for rules in [CrackRules::default(), low_rise.clone()] {
        let set = find_cracks(&s.log, &s.snap, &packing(), &rules);
        assert!(set.cracks.is_empty(), "{:?}", set.cracks);
        assert_eq!(set.minor_clusters, 1);
    }
    // The same zigzag above the band is a main crack under that rise rule.
    let s = zigzag(2.3);
    let set = find_cracks(&s.log, &s.snap, &packing(), &low_rise);
    assert_eq!((set.cracks.len(), set.minor_clusters), (1, 0));
}

#[test]
fn two_separated_lines_are_two_cracks_ordered_by_initiation() {
    // 40 mm apart; the right one (x = 60 mm) breaks first, so it is crack 1.
    let mut s = Synth::new();
    s.line(20.0, 0.3, 0.0, 12, 0.5, 1.0);
    s.line(60.0, 0.3, 0.0, 12, 0.5, 0.5);
    let set = s.run();
    assert_eq!(set.cracks.len(), 2);
    assert!(close(set.cracks[0].initiation_x_m, 60.0 * MM, 1e-12));
    assert!(close(set.cracks[1].initiation_x_m, 20.0 * MM, 1e-12));
    assert_eq!(set.crack_of[0], Some(2));
    assert_eq!(set.crack_of[12], Some(1));
    assert_eq!(set.first_crack, Some(12));
}

#[test]
fn lines_closer_than_the_link_distance_merge() {
    // Two parallel vertical lines 1.0 mm apart (< 1.2 mm) are one cluster; 1.5 mm apart
    // (> 1.2 mm) they are two.
    for (gap, expect) in [(1.0, 1), (1.5, 2)] {
        let mut s = Synth::new();
        s.line(40.0, 0.3, 0.0, 12, 0.5, 0.0);
        s.line(40.0 + gap, 0.3, 0.0, 12, 0.5, 0.0);
        assert_eq!(s.run().cracks.len(), expect, "{gap}");
    }
}

#[test]
fn scattered_isolated_breaks_make_no_main_crack() {
    // A 10 x 5 grid 2 mm apart: no two within 1.2 mm, so 50 single-break clusters of
    // extent 0.
    let mut s = Synth::new();
    for a in 0..10 {
        for b in 0..5 {
            let t = (a * 5 + b) as f64 * 0.01;
            s.bond(
                10.0 + 2.0 * a as f64,
                2.0 + 2.0 * b as f64,
                0.0,
                0.1,
                t,
                BreakMode::Shear,
            );
        }
    }
    let set = s.run();
    assert!(set.cracks.is_empty());
    assert_eq!((set.minor_clusters, set.shear, set.tension), (50, 50, 0));
    assert!(set.crack_of.iter().all(Option::is_none));
}

#[test]
fn short_cluster_is_minor() {
    // 6 bonds 0.5 mm apart span 2.5 mm < 3 mm; 8 span 3.5 mm and count.
    for (n, mains) in [(6, 0), (8, 1)] {
        let mut s = Synth::new();
        s.line(45.0, 0.3, 0.0, n, 0.5, 0.0);
        let set = s.run();
        assert_eq!(set.cracks.len(), mains, "{n}");
        assert_eq!(set.minor_clusters as usize, 1 - mains);
    }
}

#[test]
fn crack_starting_mid_height_is_not_bottom_initiated() {
    // Starts at y = 15 mm and grows both ways; its first break is at 15 mm > 1.2 mm.
    let mut s = Synth::new();
    for k in 0..10 {
        let t = k as f64 * 0.01;
        s.bond(
            45.0,
            15.0 + 0.5 * k as f64,
            0.0,
            0.05,
            t,
            BreakMode::Tension,
        );
        s.bond(
            45.0,
            14.75 - 0.5 * k as f64,
            0.0,
            0.05,
            t + 0.001,
            BreakMode::Tension,
        );
    }
    let c = &s.run().cracks[0];
    assert!(!c.bottom_initiated);
    assert!(close(c.initiation_y_m, 15.0 * MM, 1e-12));
    // A crack from 1.0 mm is (within the 1.2 mm band), one from 1.5 mm is not.
    for (y0, bottom) in [(1.0, true), (1.5, false)] {
        let mut s = Synth::new();
        s.line(45.0, y0, 0.0, 10, 0.5, 0.0);
        assert_eq!(s.run().cracks[0].bottom_initiated, bottom, "{y0}");
    }
}

#[test]
fn widths_come_from_the_final_gaps() {
    // Gaps 0.05 k mm for k = 0..8, the first -0.01 (closed): clipped to 0, so the mean is
    // 0.05 * (0 + 1 + ... + 7) / 8 = 0.05 * 28 / 8 = 0.175 mm and the max 0.35 mm.
    let mut s = Synth::new();
    for k in 0..8 {
        let gap = if k == 0 { -0.01 } else { 0.05 * k as f64 };
        s.bond(
            45.0,
            0.3 + 0.5 * k as f64,
            0.0,
            gap,
            0.01 * k as f64,
            BreakMode::Tension,
        );
    }
    let c = &s.run().cracks[0];
    assert!(
        close(c.mean_width_mm.unwrap(), 0.175, 1e-12),
        "{:?}",
        c.mean_width_mm
    );
    assert!(close(c.max_width_mm.unwrap(), 0.35, 1e-12));
    // Opening a bond moves its particles apart, not its point: still vertical.
    assert!(close(c.angle_deg, 0.0, 1e-9));
}

#[test]
fn a_particle_that_left_the_sample_is_neither_a_point_nor_a_width() {
    // The crack of the test above, with the upper particle of its first bond (at x = 45 mm,
    // y = 0.3 mm) fallen far below the base, as a corner particle thrown off the base's end
    // falls: its point would be 0.5 m away and its gap half a metre wide. Left out, the
    // first bond keeps its logged point and no width: the other seven give the mean
    // 0.05 * (1 + ... + 7) / 7 = 0.2 mm, the max 0.35 mm, and the crack stays vertical.
    let mut s = Synth::new();
    for k in 0..8 {
        s.bond(
            45.0,
            0.3 + 0.5 * k as f64,
            0.0,
            0.05 * k as f64,
            0.01 * k as f64,
            BreakMode::Tension,
        );
    }
    let near = s.run().cracks[0].clone();
    let j = s.log[0].j as usize;
    s.snap.particles[j].x_m = -200.0 * MM;
    s.snap.particles[j].y_m = -1000.0 * MM;
    s.snap.links[0].gap_m = 1.0;
    let set = s.run();
    assert_eq!(set.cracks.len(), 1);
    let c = &set.cracks[0];
    assert!(close(c.mean_width_mm.unwrap(), 0.2, 1e-12), "{c:?}");
    assert!(close(c.max_width_mm.unwrap(), 0.35, 1e-12), "{c:?}");
    assert!(close(c.angle_deg, 0.0, 1e-9), "{c:?}");
    assert!(close(c.length_mm, near.length_mm, 1e-9), "{c:?} {near:?}");
}

#[test]
fn modes_are_counted_per_crack() {
    let mut s = Synth::new();
    for k in 0..10 {
        let mode = if k % 3 == 0 {
            BreakMode::Shear
        } else {
            BreakMode::Tension
        };
        s.bond(45.0, 0.3 + 0.5 * k as f64, 0.0, 0.05, 0.01 * k as f64, mode);
    }
    // k = 0, 3, 6, 9 shear.
    let c = &s.run().cracks[0];
    assert_eq!((c.tension_breaks, c.shear_breaks), (6, 4));
}

#[test]
fn soil_base_and_wall_breaks_are_debonding_not_cracks() {
    // 60 soil-base breaks along the interface (30 mm long, 0.5 mm apart) and 10 soil-wall
    // breaks up the left wall: a long line each, but no crack.
    let mut s = Synth::new();
    for k in 0..60 {
        let x = (0.3 + 0.5 * k as f64) * MM;
        let soil = s.particle(x, R, false);
        let base = s.particle(x, -R, true);
        s.log.push(micro(
            x,
            0.0,
            0.1 + 0.01 * k as f64,
            BreakMode::Shear,
            LinkKind::SoilBase,
            soil,
            base,
        ));
    }
    for k in 0..10 {
        let y = (0.3 + 0.5 * k as f64) * MM;
        let soil = s.particle(R, y, false);
        s.log.push(micro(
            0.0,
            y,
            0.05,
            BreakMode::Tension,
            LinkKind::SoilWall,
            soil,
            WallId::Left as u32,
        ));
    }
    let set = s.run();
    assert!(set.cracks.is_empty() && set.minor_clusters == 0);
    assert_eq!((set.base_debonding, set.wall_debonding), (60, 10));
    assert_eq!((set.tension, set.shear), (0, 0));
    assert_eq!(set.first_crack, None);
    assert_eq!(set.first_debonding, Some(0));
}

#[test]
fn shared_particles_connect_breaks_beyond_the_link_distance() {
    // Logged points 1.5 mm apart (> 1.2 mm), particles absent from the snapshot (so the
    // logged points are used): a chain sharing particles is one crack of extent
    // 9 * 1.5 = 13.5 mm; the same points with distinct particles are 10 minor clusters.
    for shared in [true, false] {
        let mut s = Synth::new();
        for k in 0..10u32 {
            let (i, j) = if shared {
                (k, k + 1)
            } else {
                (2 * k, 2 * k + 1)
            };
            let y = (0.3 + 1.5 * k as f64) * MM;
            s.log.push(micro(
                45.0 * MM,
                y,
                0.01 * k as f64,
                BreakMode::Tension,
                LinkKind::SoilSoil,
                i,
                j,
            ));
        }
        let set = s.run();
        if shared {
            assert_eq!(set.cracks.len(), 1);
            let c = &set.cracks[0];
            assert!(close(c.length_mm, 13.5, 1e-9) && close(c.angle_deg, 0.0, 1e-9));
            // No link of the crack is in the snapshot: no width.
            assert_eq!(c.mean_width_mm, None);
        } else {
            assert_eq!((set.cracks.len(), set.minor_clusters), (0, 10));
        }
    }
}

#[test]
fn breaks_after_the_snapshot_are_ignored() {
    // 20 bonds at t = 0, 0.01, ..., 0.19; a snapshot at t = 0.045 sees the first 5
    // (extent 2 mm: minor), one at 0.075 the first 8 (3.5 mm: main).
    let mut s = Synth::new();
    s.line(45.0, 0.3, 0.0, 20, 0.5, 0.0);
    for (t, mains, seen) in [(0.045, 0, 5), (0.075, 1, 8)] {
        s.snap.time_s = t;
        let set = s.run();
        assert_eq!(set.cracks.len(), mains, "{t}");
        assert_eq!(set.tension, seen);
    }
}

#[test]
fn ten_thousand_breaks_cluster() {
    // 100 vertical lines of 100 bonds, 0.5 mm apart, lines 2 mm apart: 100 cracks, each
    // 49.5 mm long. (Exercises the grid; quadratic clustering would do 5e7 distance tests.)
    let mut s = Synth::new();
    for l in 0..100 {
        s.line(2.0 * l as f64, 0.3, 0.0, 100, 0.5, 0.001 * l as f64);
    }
    let set = s.run();
    assert_eq!(set.cracks.len(), 100);
    assert!(
        set.cracks
            .iter()
            .all(|c| c.microcracks == 100 && close(c.length_mm, 49.5, 1e-9))
    );
    // Ordered by initiation: line l starts at 0.001 l, so crack l + 1 is at x = 2 l mm.
    assert!(close(set.cracks[7].initiation_x_m, 14.0 * MM, 1e-12));
}

/// A two-row block of soil particles: 10 in the bottom row at y = 0.3 mm, 10 above at 1.0 mm.
fn block(lift_left_mm: f64, lift_right_mm: f64, radius: f64) -> Snapshot {
    let mut particles = Vec::new();
    for row in 0..2 {
        for k in 0..10 {
            let id = row * 10 + k;
            let mut y = if row == 0 { 0.3 } else { 1.0 } * MM;
            if row == 0 && k < 3 {
                y += lift_left_mm * MM;
            }
            if row == 0 && k >= 7 {
                y += lift_right_mm * MM;
            }
            particles.push(ParticleState {
                id,
                x_m: (0.3 + 0.6 * k as f64) * MM,
                y_m: y,
                radius_m: radius,
                vx_m_s: 0.0,
                vy_m_s: 0.0,
                fixed: false,
            });
        }
    }
    Snapshot {
        w_pct: 26.2,
        time_s: 0.0,
        step: 0,
        particles,
        links: Vec::new(),
    }
}

#[test]
fn edge_curling_follows_the_corner_particles() {
    // The 3 leftmost bottom particles rise 0.5 mm, the 3 rightmost 0.3 mm.
    let (l, r) = edge_curling(&block(0.0, 0.0, R), &block(0.5, 0.3, R)).unwrap();
    assert!(close(l, 0.5, 1e-9) && close(r, 0.3, 1e-9), "{l} {r}");
}

#[test]
fn analyse_sums_up_a_case() {
    let first = block(0.0, 0.0, R);
    let mut last = block(0.4, 0.2, 0.27e-3);
    last.w_pct = 16.4;
    last.time_s = 2.0;
    // One vertical crack of 8 bonds, gap 0.1 mm each, in the final snapshot (ids from 100).
    let mut s = Synth::new();
    s.next_id = 100;
    s.line(3.0, 0.3, 0.0, 8, 0.5, 0.5);
    for l in &mut s.snap.links {
        l.gap_m = 0.1 * MM;
    }
    last.particles.extend(s.snap.particles.iter().copied());
    last.links = s.snap.links.clone();
    let mut log = s.log.clone();
    log.insert(
        0,
        micro(
            1.0 * MM,
            0.0,
            0.2,
            BreakMode::Tension,
            LinkKind::SoilBase,
            0,
            200,
        ),
    );

    let mut p = packing();
    // The initial soil area is that of the 20 block particles plus the crack's 16, all of
    // radius R: area_fraction * L * H = 36 pi R^2.
    p.area_fraction = 36.0 * std::f64::consts::PI * R * R / (p.length_m * p.height_m);
    let row = SeriesRow {
        w_pct: 16.4,
        time_s: 2.0,
        step: 1000,
        bonds_broken: 9,
        base_bonds_broken: 1,
        kinetic_energy_j: 0.0,
        max_bond_tension_n: 0.0,
        mean_radius_m: 0.27e-3,
        bottom_strain: -0.01,
        top_strain: -0.05,
        dt_s: 1e-6,
    };
    let outcome = Outcome {
        packing: p,
        microcracks: log,
        series: vec![row],
        snapshots: vec![first, last],
        cost: Cost {
            rebuild_seconds: 0.0,
            contact_seconds: 0.0,
            wall_force_seconds: 0.0,
            integrate_seconds: 0.0,
            block_seconds: 0.0,
            particles: 36,
            bonds: 50,
            steps: 1000,
            dt_min_s: 1e-6,
            dt_max_s: 2e-6,
            wall_seconds: 3.5,
            stage_seconds: 3.0,
            particle_steps_per_s: 1.0,
            neighbour_rebuilds: 1,
            threads: 1,
            packing_reused: false,
            particles_left: 0,
        },
        w_final_pct: 16.4,
        tensile: None,
    };
    let m = analyse(&Scene::default(), &outcome);
    assert_eq!(
        (m.main_cracks, m.bottom_initiated_cracks, m.minor_clusters),
        (1, 1, 0)
    );
    assert_eq!(
        (
            m.microcracks_soil_soil,
            m.microcracks_soil_soil_tension,
            m.debonding
        ),
        (8, 8, 1)
    );
    assert!(close(m.mean_width_mm.unwrap(), 0.1, 1e-12));
    assert!(close(m.max_width_mm.unwrap(), 0.1, 1e-12));
    // The first soil-soil break (t = 0.5, w = 26.2 - 2.5), not the earlier debonding.
    assert!(close(m.first_microcrack_time_s.unwrap(), 0.5, 1e-12));
    assert!(close(m.first_microcrack_w_pct.unwrap(), 23.7, 1e-12));
    assert!(close(m.first_debonding_w_pct.unwrap(), 25.2, 1e-12));
    // The one main crack starts with that break; there is no second.
    assert!(close(m.first_main_crack_w_pct.unwrap(), 23.7, 1e-12));
    assert_eq!(m.second_main_crack_w_pct, None);
    assert_eq!((m.bottom_strain, m.top_strain), (Some(-0.01), Some(-0.05)));
    assert!(
        close(m.edge_curling_mm.unwrap(), 0.3, 1e-9),
        "{:?}",
        m.edge_curling_mm
    );
    // The crack's 16 particles keep R, the 20 block ones shrink to 0.27 mm:
    // mean (16 * 0.3 + 20 * 0.27) / 36 = 10.2 / 36 mm; area 1 - (16 + 20 * 0.81) / 36.
    assert!(close(m.final_mean_radius_mm.unwrap(), 10.2 / 36.0, 1e-12));
    assert!(close(
        m.volumetric_strain.unwrap(),
        1.0 - 32.2 / 36.0,
        1e-12
    ));
    // Eq. 11 at 16.4 %: 2195 kg/m^3 (Table 2).
    assert!(close(m.final_density_kg_m3, 2195.0, 1.0));
    assert_eq!((m.particles, m.steps, m.wall_seconds), (36, 1000, 3.5));
    assert_eq!(m.cracks.len(), 1);
    // Flat enough to serialise.
    let json = serde_json::to_value(&m).unwrap();
    assert_eq!(json["main_cracks"], 1);
    assert!(json["cracks"][0]["angle_deg"].is_number());
}

#[test]
fn a_small_real_run_analyses_renders_and_exports() {
    // A 12 x 6 mm sample (~250 particles) dried 10 times faster than the paper: whatever
    // it cracks into, the pipeline must give finite, consistent numbers on real output.
    let scene = Scene::default()
        .with_assignments([
            "sample.length_mm=12",
            "sample.height_mm=6",
            "numerics.drying_speedup=10",
        ])
        .unwrap();
    let out = mudcrack_engine::run(&scene, &mudcrack_engine::Control::default()).unwrap();
    let m = analyse(&scene, &out);
    let soil = out.packing.soil_particles;
    assert!(soil > 100 && soil < 2000, "{soil}");
    assert_eq!(m.particles, soil + out.packing.base_particles);
    let logged_soil = out
        .microcracks
        .iter()
        .filter(|c| c.kind == LinkKind::SoilSoil)
        .count();
    assert_eq!(m.microcracks_soil_soil as usize, logged_soil);
    assert_eq!(
        (m.microcracks_soil_soil + m.debonding) as usize,
        out.microcracks.len()
    );
    // Uniform drying: the disks' area strain is Eq. 9's 1 - exp(-2 alpha) = 0.156.
    assert!(
        close(m.volumetric_strain.unwrap(), 0.156, 1e-3),
        "{:?}",
        m.volumetric_strain
    );
    assert!(close(m.final_mean_radius_mm.unwrap(), 0.276, 2e-3));
    assert!(m.edge_curling_mm.unwrap().is_finite());
    for c in &m.cracks {
        assert!(c.angle_deg > -90.0 && c.angle_deg <= 90.0);
        assert!((0.0..=1.0).contains(&c.height_fraction));
        assert!(c.length_mm >= 5.0 * 2.0 * out.packing.mean_radius_m * 1e3 - 1e-9);
        assert!(c.mean_width_mm.is_some_and(|w| w >= 0.0));
    }
    let last = out.snapshots.last().unwrap();
    let png = mudcrack_engine::render::render_cracks(
        last,
        &out.packing,
        &m.cracks,
        &mudcrack_engine::render::RenderOptions::default(),
    )
    .unwrap();
    assert_eq!(&png[1..4], b"PNG");
    let vtk = mudcrack_engine::vtk::snapshot_vtk(last, &out.packing);
    assert!(vtk.contains(&format!("POINTS {} double", last.particles.len())));
}
