//! A snapshot as a VTK legacy-ASCII dataset (`.vtk`), for ParaView, VisIt or meshio.
//!
//! The dataset is an `UNSTRUCTURED_GRID` of points and line cells (VTK cell type 3), the
//! same content a PolyData of points and lines would hold: meshio, the Python reader CI checks
//! the files with, reads legacy unstructured grids but not legacy `POLYDATA`, while ParaView
//! and VisIt read both.
//!
//! - Points: the snapshot's particles in order (z = 0), then one anchor point per wall link
//!   (the foot of the particle on the wall: (0, y) left, (length, y) right, (x, 0) on a flat
//!   base). Point data: `radius` (m), `id` (particle id; -1 for an anchor), `fixed` (1 for base
//!   particles and anchors), `velocity` (m/s).
//! - Lines: one per link of the snapshot (intact bond, broken bond, touching contact) whose
//!   particles are in it. Cell data: `normal_force` (N, positive = tension), `shear_force`
//!   (N), `gap` (m, negative = overlap), `state` (0 bonded, 1 broken, 2 contact), `kind`
//!   (0 soil-soil, 1 soil-base, 2 soil-wall).
//!
//! There are no vertex cells, so the cell data describe the links alone; show the particles
//! with ParaView's "Point Gaussian" representation scaled by `radius`. Numbers are written in
//! Rust's shortest round-trip form (`1.5e-4`), so values read back exactly.

use std::fmt::Write;

use crate::outcome::{LinkKind, LinkSnapshot, LinkState, PackingInfo, Snapshot, WallId};

/// The wall a link ends on, if it is a wall link: every soil-wall link, and a soil-base link
/// when the base is a flat wall (no base particles: `j` then holds [`WallId::Base`]).
pub fn link_wall(l: &LinkSnapshot, packing: &PackingInfo) -> Option<WallId> {
    match l.kind {
        LinkKind::SoilSoil => None,
        LinkKind::SoilBase if packing.base_particles > 0 => None,
        LinkKind::SoilBase => Some(WallId::Base),
        LinkKind::SoilWall if l.j == WallId::Left as u32 => Some(WallId::Left),
        LinkKind::SoilWall if l.j == WallId::Right as u32 => Some(WallId::Right),
        LinkKind::SoilWall => None,
    }
}

/// Where a particle at (x, y) touches a wall.
pub fn wall_foot(wall: WallId, x: f64, y: f64, packing: &PackingInfo) -> [f64; 2] {
    match wall {
        WallId::Base => [x, 0.0],
        WallId::Left => [0.0, y],
        WallId::Right => [packing.length_m, y],
    }
}

/// The snapshot as a legacy-ASCII VTK unstructured grid of points and lines (see the module documentation).
pub fn snapshot_vtk(snapshot: &Snapshot, packing: &PackingInfo) -> String {
    let parts = &snapshot.particles;
    let index = snapshot.index_by_id();
    let point_of = |id: u32| {
        index
            .get(id as usize)
            .copied()
            .flatten()
            .map(|k| k as usize)
    };

    // Lines as (a, b, link), with anchors appended after the particles.
    let mut anchors: Vec<[f64; 2]> = Vec::new();
    let mut lines: Vec<(usize, usize, &LinkSnapshot)> = Vec::new();
    for l in &snapshot.links {
        let Some(a) = point_of(l.i) else { continue };
        let b = match link_wall(l, packing) {
            Some(wall) => {
                anchors.push(wall_foot(wall, parts[a].x_m, parts[a].y_m, packing));
                parts.len() + anchors.len() - 1
            }
            None if l.kind == LinkKind::SoilWall => continue,
            None => match point_of(l.j) {
                Some(b) => b,
                None => continue,
            },
        };
        lines.push((a, b, l));
    }

    let n_points = parts.len() + anchors.len();
    let mut s = String::with_capacity(64 * n_points + 96 * lines.len() + 256);
    // Writing to a String cannot fail.
    let _ = writeln!(s, "# vtk DataFile Version 3.0");
    let _ = writeln!(
        s,
        "mudcrack snapshot w={:.4}% t={:e}s step={}",
        snapshot.w_pct, snapshot.time_s, snapshot.step
    );
    let _ = writeln!(s, "ASCII");
    let _ = writeln!(s, "DATASET UNSTRUCTURED_GRID");
    let _ = writeln!(s, "POINTS {n_points} double");
    for p in parts {
        let _ = writeln!(s, "{:e} {:e} 0", p.x_m, p.y_m);
    }
    for a in &anchors {
        let _ = writeln!(s, "{:e} {:e} 0", a[0], a[1]);
    }
    if !lines.is_empty() {
        let _ = writeln!(s, "CELLS {} {}", lines.len(), 3 * lines.len());
        for (a, b, _) in &lines {
            let _ = writeln!(s, "2 {a} {b}");
        }
        let _ = writeln!(s, "CELL_TYPES {}", lines.len());
        for _ in &lines {
            let _ = writeln!(s, "3");
        }
    }

    let _ = writeln!(s, "POINT_DATA {n_points}");
    let anchor_rows = || std::iter::repeat_n((), anchors.len());
    scalars(&mut s, "radius", "double", |s| {
        parts
            .iter()
            .for_each(|p| push(s, format_args!("{:e}", p.radius_m)));
        anchor_rows().for_each(|_| push(s, format_args!("0")));
    });
    scalars(&mut s, "id", "int", |s| {
        parts.iter().for_each(|p| push(s, format_args!("{}", p.id)));
        anchor_rows().for_each(|_| push(s, format_args!("-1")));
    });
    scalars(&mut s, "fixed", "int", |s| {
        parts
            .iter()
            .for_each(|p| push(s, format_args!("{}", p.fixed as u8)));
        anchor_rows().for_each(|_| push(s, format_args!("1")));
    });
    let _ = writeln!(s, "VECTORS velocity double");
    for p in parts {
        let _ = writeln!(s, "{:e} {:e} 0", p.vx_m_s, p.vy_m_s);
    }
    anchor_rows().for_each(|_| push(&mut s, format_args!("0 0 0")));

    if !lines.is_empty() {
        let _ = writeln!(s, "CELL_DATA {}", lines.len());
        scalars(&mut s, "normal_force", "double", |s| {
            lines
                .iter()
                .for_each(|l| push(s, format_args!("{:e}", l.2.normal_force_n)));
        });
        scalars(&mut s, "shear_force", "double", |s| {
            lines
                .iter()
                .for_each(|l| push(s, format_args!("{:e}", l.2.shear_force_n)));
        });
        scalars(&mut s, "gap", "double", |s| {
            lines
                .iter()
                .for_each(|l| push(s, format_args!("{:e}", l.2.gap_m)));
        });
        scalars(&mut s, "state", "int", |s| {
            lines.iter().for_each(|l| {
                let v = match l.2.state {
                    LinkState::Bonded => 0,
                    LinkState::Broken => 1,
                    LinkState::Contact => 2,
                };
                push(s, format_args!("{v}"));
            });
        });
        scalars(&mut s, "kind", "int", |s| {
            lines.iter().for_each(|l| {
                let v = match l.2.kind {
                    LinkKind::SoilSoil => 0,
                    LinkKind::SoilBase => 1,
                    LinkKind::SoilWall => 2,
                };
                push(s, format_args!("{v}"));
            });
        });
    }
    s
}

/// One `SCALARS` block: header, then the rows `body` pushes.
fn scalars(s: &mut String, name: &str, ty: &str, body: impl FnOnce(&mut String)) {
    let _ = writeln!(s, "SCALARS {name} {ty} 1");
    let _ = writeln!(s, "LOOKUP_TABLE default");
    body(s);
}

fn push(s: &mut String, row: std::fmt::Arguments) {
    let _ = s.write_fmt(row);
    s.push('\n');
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::outcome::ParticleState;

    fn particle(id: u32, x: f64, y: f64, fixed: bool) -> ParticleState {
        ParticleState {
            id,
            x_m: x,
            y_m: y,
            radius_m: 3e-4,
            vx_m_s: 0.5 * id as f64,
            vy_m_s: -1e-3,
            fixed,
        }
    }

    fn link(i: u32, j: u32, kind: LinkKind, state: LinkState) -> LinkSnapshot {
        LinkSnapshot {
            i,
            j,
            kind,
            state,
            normal_force_n: 1.25,
            shear_force_n: -0.5,
            gap_m: 1e-6,
        }
    }

    fn packing(base_particles: u32) -> PackingInfo {
        PackingInfo {
            soil_particles: 3,
            base_particles,
            bonds: 0,
            soil_base_bonds: 0,
            wall_bonds: 0,
            bonds_per_particle: 0.0,
            area_fraction: 0.0,
            length_m: 0.09,
            height_m: 0.03,
            mean_radius_m: 3e-4,
            settle_steps: 0,
            settle_ratio: 0.0,
        }
    }

    /// Sections of a legacy file: (keyword line, the rows up to the next keyword line).
    fn sections(text: &str) -> Vec<(String, Vec<String>)> {
        let keywords = [
            "POINTS",
            "CELLS",
            "CELL_TYPES",
            "POINT_DATA",
            "CELL_DATA",
            "SCALARS",
            "VECTORS",
        ];
        let mut out: Vec<(String, Vec<String>)> = Vec::new();
        for line in text.lines().skip(4) {
            if keywords.iter().any(|k| line.starts_with(k)) {
                out.push((line.to_string(), Vec::new()));
            } else if line != "LOOKUP_TABLE default" {
                out.last_mut()
                    .expect("rows after a keyword")
                    .1
                    .push(line.to_string());
            }
        }
        out
    }

    #[test]
    fn counts_match_and_walls_get_anchor_points() {
        // Three soil particles and one base particle; links: a soil-soil bond, a broken
        // soil-soil bond, a soil-base contact, a left-wall bond (anchor), a link to a
        // missing particle (skipped).
        let snap = Snapshot {
            w_pct: 24.5,
            time_s: 0.34,
            step: 7,
            particles: vec![
                particle(0, 1e-3, 3e-4, false),
                particle(1, 1.6e-3, 3e-4, false),
                particle(2, 1.3e-3, 8e-4, false),
                particle(3, 1e-3, -3e-4, true),
            ],
            links: vec![
                link(0, 1, LinkKind::SoilSoil, LinkState::Bonded),
                link(0, 2, LinkKind::SoilSoil, LinkState::Broken),
                link(0, 3, LinkKind::SoilBase, LinkState::Contact),
                link(
                    0,
                    WallId::Left as u32,
                    LinkKind::SoilWall,
                    LinkState::Bonded,
                ),
                link(1, 9, LinkKind::SoilSoil, LinkState::Bonded),
            ],
        };
        let text = snapshot_vtk(&snap, &packing(1));
        assert!(text.starts_with("# vtk DataFile Version 3.0\n"));
        assert_eq!(text.lines().nth(2), Some("ASCII"));
        assert_eq!(text.lines().nth(3), Some("DATASET UNSTRUCTURED_GRID"));
        let s = sections(&text);
        // 4 particles + 1 anchor; 4 lines (the dangling link dropped).
        let (n, m) = (5, 4);
        let expect = [
            (format!("POINTS {n} double"), n),
            (format!("CELLS {m} {}", 3 * m), m),
            (format!("CELL_TYPES {m}"), m),
            (format!("POINT_DATA {n}"), 0),
            ("SCALARS radius double 1".into(), n),
            ("SCALARS id int 1".into(), n),
            ("SCALARS fixed int 1".into(), n),
            ("VECTORS velocity double".into(), n),
            (format!("CELL_DATA {m}"), 0),
            ("SCALARS normal_force double 1".into(), m),
            ("SCALARS shear_force double 1".into(), m),
            ("SCALARS gap double 1".into(), m),
            ("SCALARS state int 1".into(), m),
            ("SCALARS kind int 1".into(), m),
        ];
        assert_eq!(s.len(), expect.len(), "{text}");
        for ((head, rows), (want, count)) in s.iter().zip(&expect) {
            assert_eq!(head, want);
            assert_eq!(rows.len(), *count, "{head}");
        }
        // Lines: every index is a point; the wall link ends at the anchor, (0, y0).
        let lines = &s[1].1;
        assert_eq!(lines, &["2 0 1", "2 0 2", "2 0 3", "2 0 4"]);
        assert_eq!(s[0].1[4], "0e0 3e-4 0");
        // Every cell is a line (VTK type 3).
        assert!(s[2].1.iter().all(|t| t == "3"));
        // Values read back exactly; the anchor's id is -1.
        let r: f64 = s[4].1[0].parse().unwrap();
        assert_eq!(r, 3e-4);
        assert_eq!(s[5].1, ["0", "1", "2", "3", "-1"]);
        assert_eq!(s[6].1, ["0", "0", "0", "1", "1"]);
        assert_eq!(s[7].1[2], "1e0 -1e-3 0");
        assert_eq!(s[12].1, ["0", "1", "2", "0"]);
        assert_eq!(s[13].1, ["0", "0", "1", "2"]);
        for row in s[9].1.iter().chain(&s[10].1).chain(&s[11].1) {
            row.parse::<f64>().unwrap();
        }
    }

    #[test]
    fn flat_base_links_end_on_the_base() {
        // Without base particles a soil-base link's j is WallId::Base (= 0, also a particle
        // id): it must end at the foot (x, 0), not at particle 0.
        let snap = Snapshot {
            w_pct: 26.2,
            time_s: 0.0,
            step: 0,
            particles: vec![
                particle(0, 1e-3, 3e-4, false),
                particle(1, 2e-3, 3e-4, false),
            ],
            links: vec![link(
                1,
                WallId::Base as u32,
                LinkKind::SoilBase,
                LinkState::Bonded,
            )],
        };
        let text = snapshot_vtk(&snap, &packing(0));
        let s = sections(&text);
        assert_eq!(s[0].0, "POINTS 3 double");
        assert_eq!(s[0].1[2], "2e-3 0e0 0");
        assert_eq!(s[1].1, ["2 1 2"]);
    }

    #[test]
    fn no_links_means_no_cells() {
        let snap = Snapshot {
            w_pct: 26.2,
            time_s: 0.0,
            step: 0,
            particles: vec![particle(0, 1e-3, 3e-4, false)],
            links: Vec::new(),
        };
        let text = snapshot_vtk(&snap, &packing(0));
        assert!(!text.contains("CELLS") && !text.contains("CELL_DATA"));
        assert!(text.contains("POINT_DATA 1\n"));
    }
}
