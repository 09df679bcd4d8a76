//! Another code's run of a start state, read back into an [`Outcome`]: its broken bonds
//! become the micro-crack log and its final state the last snapshot, so that the crack
//! analysis ([`crate::cracks::analyse`]) measures it exactly as it measures mudcrack's own
//! runs. The other code's forces are not read: the snapshots carry the geometry (which the
//! analysis uses) and zero forces.

use std::collections::HashMap;

use glam::DVec2;
use serde::{Deserialize, Serialize};

use super::{ExchangeError, Role, StartState};
use crate::outcome::{BreakMode, Cost, MicroCrack, Outcome};
use crate::scene::Kind;
use crate::world::BROKEN;

/// One broken bond of the other code's run.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PeerBreak {
    /// Simulated time of the break, s.
    pub time_s: f64,
    /// Mean water content at the break, %.
    pub w_pct: f64,
    /// Contact point, m.
    pub x_m: f64,
    pub y_m: f64,
    /// The bond's particles, i < j, as the start state numbers them.
    pub i: u32,
    pub j: u32,
    pub mode: BreakMode,
}

/// A particle of the other code's final state.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PeerParticle {
    pub id: u32,
    pub x: f64,
    pub y: f64,
    pub radius: f64,
    pub vx: f64,
    pub vy: f64,
}

/// What the other code reports of its run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PeerRun {
    /// The code and its version, e.g. "YADE 2023.02a".
    pub code: String,
    pub breaks: Vec<PeerBreak>,
    /// Every soil particle at the end (base particles may be left out: they do not move).
    pub end: Vec<PeerParticle>,
    /// Mean water content and simulated time at the end.
    pub w_end_pct: f64,
    pub time_s: f64,
    pub steps: u64,
    pub dt_min_s: f64,
    pub dt_max_s: f64,
    pub wall_seconds: f64,
}

/// The outcome of `run`, another code's drying of `start`. Checks that every break names
/// a bond of the start state once, and that the final state lists every soil particle.
pub fn outcome(start: &StartState, run: &PeerRun) -> Result<Outcome, ExchangeError> {
    if start.scene.kind != Kind::Desiccation {
        return Err(ExchangeError::new(
            "scene.kind",
            "only a desiccation case's run can be imported",
        ));
    }
    let begin = start.world()?;
    let bond_index: HashMap<(u32, u32), usize> = begin
        .contacts
        .iter()
        .enumerate()
        .filter(|(_, c)| c.base_state() == crate::world::BONDED)
        .map(|(k, c)| ((c.i, c.j), k))
        .collect();
    let mut end = begin.clone();
    let mut breaks = run.breaks.clone();
    // A stable sort: breaks of one time keep the order the other code wrote them in.
    breaks.sort_by(|a, b| a.time_s.total_cmp(&b.time_s));
    let (w_lo, w_hi) = (start.model.w_final_pct, start.model.w_initial_pct);
    let mut log = Vec::with_capacity(breaks.len());
    for (row, b) in run.breaks.iter().enumerate() {
        let field = |name: &str| format!("breaks[{row}].{name}");
        for (name, v) in [("time_s", b.time_s), ("x_m", b.x_m), ("y_m", b.y_m)] {
            if !v.is_finite() {
                return Err(ExchangeError::new(field(name), "must be finite"));
            }
        }
        if !(b.w_pct.is_finite() && b.w_pct >= w_lo - 1e-6 && b.w_pct <= w_hi + 1e-6) {
            return Err(ExchangeError::new(
                field("w_pct"),
                format!("must lie between w_final ({w_lo}) and w_initial ({w_hi})"),
            ));
        }
        let Some(&k) = bond_index.get(&(b.i, b.j)) else {
            return Err(ExchangeError::new(
                field("i"),
                format!("particles {}-{} were not bonded at the start", b.i, b.j),
            ));
        };
        if end.contacts[k].state == BROKEN {
            return Err(ExchangeError::new(
                field("i"),
                format!("the bond {}-{} breaks a second time", b.i, b.j),
            ));
        }
        end.contacts[k].state = BROKEN;
    }
    let p = &mut end.particles;
    let mut seen = vec![false; p.len()];
    for (row, q) in run.end.iter().enumerate() {
        let field = |name: &str| format!("end[{row}].{name}");
        let k = q.id as usize;
        if k >= p.len() {
            return Err(ExchangeError::new(
                field("id"),
                format!("no particle {} in the start state", q.id),
            ));
        }
        if seen[k] {
            return Err(ExchangeError::new(
                field("id"),
                format!("particle {} is listed twice", q.id),
            ));
        }
        seen[k] = true;
        for (name, v) in [("x", q.x), ("y", q.y), ("vx", q.vx), ("vy", q.vy)] {
            if !v.is_finite() {
                return Err(ExchangeError::new(field(name), "must be finite"));
            }
        }
        if !(q.radius.is_finite() && q.radius > 0.0) {
            return Err(ExchangeError::new(field("radius"), "must be positive"));
        }
        p.pos[k] = DVec2::new(q.x, q.y);
        p.radius[k] = q.radius;
        p.vel[k] = DVec2::new(q.vx, q.vy);
    }
    if let Some(k) = (0..p.n_free).find(|&k| !seen[k]) {
        return Err(ExchangeError::new(
            "end",
            format!("soil particle {k} is missing from the final state"),
        ));
    }
    for c in &mut end.contacts {
        c.fnorm = 0.0;
        c.fs = 0.0;
    }
    end.time = run.time_s;
    end.step = run.steps;
    for b in &breaks {
        let (i, j) = (b.i as usize, b.j as usize);
        let d = end.particles.pos[j] - end.particles.pos[i];
        log.push(MicroCrack {
            time_s: b.time_s,
            w_pct: b.w_pct,
            w_bond_pct: b.w_pct,
            x_m: b.x_m,
            y_m: b.y_m,
            bond_angle_rad: d.y.atan2(d.x),
            mode: b.mode,
            kind: start.link_kind(b.i, b.j),
            i: b.i,
            j: b.j,
        });
    }
    let (series, snapshots) = crate::drying::peer_records(
        &begin,
        &end,
        start.packing.mean_radius_m,
        (w_hi, run.w_end_pct),
        &log,
    );
    let n_free = start
        .particles
        .iter()
        .filter(|p| p.role == Role::Soil)
        .count();
    Ok(Outcome {
        packing: start.packing,
        microcracks: log,
        series,
        snapshots,
        cost: Cost {
            particles: start.particles.len() as u32,
            bonds: start.packing.bonds,
            steps: run.steps,
            dt_min_s: run.dt_min_s,
            dt_max_s: run.dt_max_s,
            wall_seconds: run.wall_seconds,
            stage_seconds: run.wall_seconds,
            particle_steps_per_s: n_free as f64 * run.steps as f64 / run.wall_seconds.max(1e-9),
            neighbour_rebuilds: 0,
            threads: 1,
            rebuild_seconds: 0.0,
            contact_seconds: 0.0,
            wall_force_seconds: 0.0,
            integrate_seconds: 0.0,
            block_seconds: 0.0,
            packing_reused: false,
            // The peer code tracks every particle's contacts to the end.
            particles_left: 0,
        },
        w_final_pct: run.w_end_pct,
        tensile: None,
    })
}
