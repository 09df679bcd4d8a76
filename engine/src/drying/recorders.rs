//! The recorders of a drying, which observe its steps: the time series, the snapshots and
//! the micro-crack log. The block planner asks them where a block must end
//! ([`Recorders::due`]), so a new record is added here and the planner does not change.
//! The tensile test keeps its micro-cracks and final snapshot with the same recorders.

use std::time::Instant;

use glam::DVec2;

use crate::outcome::*;
use crate::scene::Scene;
use crate::step::{Gradient, MassScale, Stepper};
use crate::world::{
    BONDED, BROKEN, Contact, JUST_BROKE_SHEAR, JUST_BROKE_TENSION, NEVER, Particles, STATE_MASK,
    World,
};

/// What a drying records, each record due at a mean water content.
#[derive(Debug, Clone)]
pub(super) struct Recorders {
    series: Vec<SeriesRow>,
    /// A row is taken at the first step at or below this water content, then every
    /// `series_interval` below it.
    next_series: f64,
    series_interval: f64,
    layers: Layers,
    snapshots: Vec<Snapshot>,
    /// The water contents to take snapshots at, falling, and the next one's index.
    snapshot_targets: Vec<f64>,
    next_snapshot: usize,
    pub cracks: CrackLog,
}

impl Recorders {
    /// The recorders of `scene`'s drying of `world`, whose packing's mean radius is
    /// `mean_radius` (m), starting at the initial water content.
    pub fn new(scene: &Scene, world: &World, mean_radius: f64) -> Self {
        let mut snapshot_targets: Vec<f64> = scene.numerics.snapshot_w_pct.clone();
        snapshot_targets.sort_by(|a, b| b.total_cmp(a));
        snapshot_targets.dedup();
        Recorders {
            series: Vec::new(),
            next_series: scene.drying.w_initial_pct,
            series_interval: scene.numerics.series_interval_pct,
            layers: Layers::new(world, mean_radius),
            snapshots: Vec::new(),
            snapshot_targets,
            next_snapshot: 0,
            cracks: CrackLog::default(),
        }
    }

    /// Whether a record is due before a step at mean water content `w`: a block of steps
    /// ends before such a step.
    pub fn due(&self, w: f64) -> bool {
        self.series_due(w) || self.snapshot_due(w)
    }

    fn series_due(&self, w: f64) -> bool {
        w <= self.next_series + 1e-12
    }

    fn snapshot_due(&self, w: f64) -> bool {
        let target = self.snapshot_targets.get(self.next_snapshot);
        target.is_some_and(|&t| w <= t + 1e-12)
    }

    /// Takes the records due before a step at `w`, of the world as that step starts (`dt`
    /// and `scale`: the time step and mass factors in force), and at the end of drying
    /// (`end`) the series' last row.
    /// `masses`: the free particles' inertial masses now (`Masses`).
    pub fn record(&mut self, world: &World, w: f64, dt: f64, masses: Masses, end: bool) {
        let row = |r: &Self| series_row(world, &r.layers, w, dt, &r.cracks.broken, masses);
        if self.series_due(w) {
            self.series.push(row(self));
            // Step from the target, not from the sampled w (always a little below it), so
            // the sampling does not drift.
            while self.next_series >= w - 1e-12 {
                self.next_series -= self.series_interval;
            }
        }
        while self.snapshot_due(w) {
            self.snapshots.push(snapshot(world, w));
            self.next_snapshot += 1;
        }
        if end && self.series.last().is_none_or(|r| r.step != world.step) {
            self.series.push(row(self));
        }
    }

    /// The micro-crack log, the series and the snapshots, with a final snapshot of `world`
    /// (at water content `w`) unless one was taken at its step.
    pub fn finish(
        mut self,
        world: &World,
        w: f64,
    ) -> (Vec<MicroCrack>, Vec<SeriesRow>, Vec<Snapshot>) {
        if self.snapshots.last().is_none_or(|s| s.step != world.step) {
            self.snapshots.push(snapshot(world, w));
        }
        (self.cracks.log, self.series, self.snapshots)
    }
}

/// The micro-crack log: every bond that broke, and their counts.
#[derive(Debug, Clone, Default)]
pub(crate) struct CrackLog {
    pub log: Vec<MicroCrack>,
    pub broken: Broken,
}

impl CrackLog {
    /// Moves the bonds that broke in the last step into the micro-crack log, at the geometry
    /// of its end: the positions it reached and the radii it used (`radii`: the step has
    /// already set the free particles' radii for the next one).
    pub fn log_step(&mut self, world: &mut World, w: f64, radii: StepRadii) {
        let parts = &world.particles;
        let just = JUST_BROKE_TENSION | JUST_BROKE_SHEAR;
        for c in world.contacts.iter_mut().filter(|c| c.state & just != 0) {
            let pos = (parts.pos[c.i as usize], parts.pos[c.j as usize]);
            self.bond_broke(parts, c, pos, radii, w, world.time);
            c.state &= STATE_MASK;
        }
        let radius = |k: usize| radii.radius(parts, k);
        let w_of = |k: usize| radii.water(parts, k, w);
        for wc in world
            .wall_contacts
            .iter_mut()
            .filter(|c| c.state & just != 0)
        {
            let wall = &world.walls[wc.wall as usize];
            let k = wc.p as usize;
            let point = parts.pos[k] - wall.normal * radius(k);
            let kind = wall.kind();
            self.log.push(MicroCrack {
                time_s: world.time,
                w_pct: w,
                w_bond_pct: w_of(k),
                x_m: point.x,
                y_m: point.y,
                bond_angle_rad: wall.normal.y.atan2(wall.normal.x),
                mode: break_mode(wc.state),
                kind,
                i: wc.p,
                j: wall.id as u32,
            });
            self.broken.all += 1;
            self.broken.base += (kind == LinkKind::SoilBase) as u64;
            wc.state &= STATE_MASK;
        }
    }

    /// Logs ball-ball bond `c` that broke in a step ending at `time`, mean water content
    /// `w` (see `micro_crack`).
    pub fn bond_broke(
        &mut self,
        parts: &Particles,
        c: &Contact,
        pos: (DVec2, DVec2),
        radii: StepRadii,
        w: f64,
        time: f64,
    ) {
        self.log.push(micro_crack(parts, c, pos, radii, w, time));
        self.broken.count(c);
    }
}

/// Counts of broken bonds so far.
#[derive(Debug, Clone, Default)]
pub(crate) struct Broken {
    pub all: u64,
    base: u64,
}

impl Broken {
    fn count(&mut self, c: &Contact) {
        self.all += 1;
        self.base += c.soil_base as u64;
    }
}

/// The mode of a bond that just broke, from its JUST_BROKE bits.
fn break_mode(state: u8) -> BreakMode {
    if state & JUST_BROKE_TENSION != 0 {
        BreakMode::Tension
    } else {
        BreakMode::Shear
    }
}

/// The radii and water contents of a logged step's particles. A drying step has set the
/// free particles' radii for the next step already, so its own are computed again, by the
/// operations the step used.
#[derive(Debug, Clone, Copy)]
pub(crate) enum StepRadii<'a> {
    /// The particles' radii are the step's, and every particle has the mean w (a tensile
    /// test: no drying).
    Stored,
    /// Uniform drying with radius factor s: r = r0 s, every particle at the mean w.
    Uniform(f64),
    /// Evaporation gradient: each free particle's own at the step's time.
    Gradient(Gradient<'a>),
}

impl StepRadii<'_> {
    /// The radius particle `k` had in the step.
    fn radius(&self, parts: &Particles, k: usize) -> f64 {
        match self {
            StepRadii::Uniform(s) if k < parts.n_free => parts.r0[k] * s,
            StepRadii::Gradient(g) if k < parts.n_free => g.radius(parts.r0[k], k),
            _ => parts.radius[k],
        }
    }

    /// Particle `k`'s water content: its own under a gradient, else the mean `w`.
    fn water(&self, parts: &Particles, k: usize, w: f64) -> f64 {
        match self {
            StepRadii::Gradient(g) if k < parts.n_free => g.w(k),
            _ => w,
        }
    }
}

/// The micro-crack of ball-ball bond `c` that just broke, at the end of its step (time
/// `time`, mean water content `w`): its particles at `pos` (i's, j's), with the radii
/// that step used (`radii`).
fn micro_crack(
    parts: &Particles,
    c: &Contact,
    (pos_i, pos_j): (DVec2, DVec2),
    radii: StepRadii,
    w: f64,
    time: f64,
) -> MicroCrack {
    let radius = |k: usize| radii.radius(parts, k);
    let w_of = |k: usize| radii.water(parts, k, w);
    let (i, j) = (c.i as usize, c.j as usize);
    let d = pos_j - pos_i;
    let dist = d.length();
    let n = d / dist;
    let (ri, rj) = (radius(i), radius(j));
    let gap = dist - ri - rj;
    let point = pos_i + n * (ri + 0.5 * gap);
    let w_bond = if c.soil_base {
        if parts.is_base[i] { w_of(j) } else { w_of(i) }
    } else {
        0.5 * (w_of(i) + w_of(j))
    };
    MicroCrack {
        time_s: time,
        w_pct: w,
        w_bond_pct: w_bond,
        x_m: point.x,
        y_m: point.y,
        bond_angle_rad: n.y.atan2(n.x),
        mode: break_mode(c.state),
        kind: c.kind(),
        i: c.i,
        j: c.j,
    }
}

/// The soil particles of the bottom and top layers (two mean radii thick) at the start of
/// drying, with their initial x, for the layers' horizontal strains.
#[derive(Debug, Clone)]
struct Layers {
    bottom: Vec<(u32, f64)>,
    top: Vec<(u32, f64)>,
}

impl Layers {
    fn new(world: &World, mean_r: f64) -> Self {
        let parts = &world.particles;
        let soil = || (0..parts.len()).filter(|&k| !parts.is_base[k]);
        let y_top = soil()
            .map(|k| parts.pos[k].y)
            .fold(f64::NEG_INFINITY, f64::max);
        let y_bot = soil().map(|k| parts.pos[k].y).fold(f64::INFINITY, f64::min);
        let pick = |keep: &dyn Fn(f64) -> bool| -> Vec<(u32, f64)> {
            soil()
                .filter(|&k| keep(parts.pos[k].y))
                .map(|k| (k as u32, parts.pos[k].x))
                .collect()
        };
        Layers {
            bottom: pick(&|y| y < y_bot + 2.0 * mean_r),
            top: pick(&|y| y > y_top - 2.0 * mean_r),
        }
    }
}

/// Horizontal strain of a layer: the least-squares slope of current x against initial x,
/// minus one. Unlike the span between the outermost particles it is not thrown by one
/// particle rolling off a corner; a crack's opening counts as the layer's extension.
fn layer_strain(world: &World, layer: &[(u32, f64)]) -> f64 {
    let n = layer.len() as f64;
    if layer.len() < 2 {
        return 0.0;
    }
    let pos = &world.particles.pos;
    let mean0 = layer.iter().map(|e| e.1).sum::<f64>() / n;
    let mean = layer.iter().map(|e| pos[e.0 as usize].x).sum::<f64>() / n;
    let (mut sxy, mut sxx) = (0.0, 0.0);
    for &(k, x0) in layer {
        sxy += (x0 - mean0) * (pos[k as usize].x - mean);
        sxx += (x0 - mean0) * (x0 - mean0);
    }
    sxy / sxx - 1.0
}

/// The inertial masses of the free particles: the stored ones times the uniform drying's
/// factors, or under a gradient each particle's own at the step's time (the stored ones are
/// then those of the start; `step::gradient`).
#[derive(Debug, Clone, Copy)]
pub(crate) enum Masses<'a> {
    Scaled(MassScale),
    Gradient(Gradient<'a>),
}

fn series_row(
    world: &World,
    layers: &Layers,
    w: f64,
    dt: f64,
    broken: &Broken,
    masses: Masses,
) -> SeriesRow {
    let p = &world.particles;
    let mut ke = 0.0;
    let mut rsum = 0.0;
    let mut n_soil = 0usize;
    for k in 0..p.len() {
        if p.is_base[k] {
            continue;
        }
        rsum += p.radius[k];
        n_soil += 1;
        if k < p.n_free {
            // Kinetic energy with the inertial (possibly scaled) mass.
            let (inv_mass, inv_inertia) = match masses {
                Masses::Scaled(s) => (p.inv_mass[k] * s.inv_mass, p.inv_inertia[k] * s.inv_inertia),
                Masses::Gradient(g) => {
                    let (inv_mass, inv_inertia, _) = g.laws.masses::<f64>(g.w(k), p.radius[k]);
                    (inv_mass, inv_inertia)
                }
            };
            let (m, i) = (1.0 / inv_mass, 1.0 / inv_inertia);
            ke += 0.5 * m * p.vel[k].length_squared() + 0.5 * i * p.omega[k] * p.omega[k];
        }
    }
    let max_tension = world
        .contacts
        .iter()
        .filter(|c| c.base_state() == BONDED)
        .map(|c| c.fnorm)
        .fold(0.0, f64::max);
    SeriesRow {
        w_pct: w,
        time_s: world.time,
        step: world.step,
        bonds_broken: broken.all,
        base_bonds_broken: broken.base,
        kinetic_energy_j: ke,
        max_bond_tension_n: max_tension,
        mean_radius_m: rsum / n_soil.max(1) as f64,
        bottom_strain: layer_strain(world, &layers.bottom),
        top_strain: layer_strain(world, &layers.top),
        dt_s: dt,
    }
}

/// The records of another code's run of `begin` ([`crate::exchange::peer`]): a series row
/// and a snapshot at the start and at the end (`end`, with `log` broken), at the mean water
/// contents `(w_begin, w_end)`. `mean_radius` is the packing's, for the layers' strains.
pub(crate) fn peer_records(
    begin: &World,
    end: &World,
    mean_radius: f64,
    (w_begin, w_end): (f64, f64),
    log: &[MicroCrack],
) -> (Vec<SeriesRow>, Vec<Snapshot>) {
    let layers = Layers::new(begin, mean_radius);
    let mut broken = Broken::default();
    let first = series_row(
        begin,
        &layers,
        w_begin,
        0.0,
        &broken,
        Masses::Scaled(MassScale::ONE),
    );
    for m in log {
        broken.all += 1;
        broken.base += (m.kind == LinkKind::SoilBase) as u64;
    }
    let last = series_row(
        end,
        &layers,
        w_end,
        0.0,
        &broken,
        Masses::Scaled(MassScale::ONE),
    );
    (
        vec![first, last],
        vec![snapshot(begin, w_begin), snapshot(end, w_end)],
    )
}

/// Particles and links (intact and broken bonds, touching contacts) with their forces.
pub(crate) fn snapshot(world: &World, w: f64) -> Snapshot {
    let p = &world.particles;
    let particles = (0..p.len())
        .map(|k| ParticleState {
            id: k as u32,
            x_m: p.pos[k].x,
            y_m: p.pos[k].y,
            radius_m: p.radius[k],
            vx_m_s: p.vel[k].x,
            vy_m_s: p.vel[k].y,
            fixed: k >= p.n_free,
        })
        .collect();
    let mut links = Vec::new();
    for c in &world.contacts {
        let state = match c.base_state() {
            BONDED => LinkState::Bonded,
            BROKEN => LinkState::Broken,
            _ if c.fnorm != 0.0 => LinkState::Contact,
            _ => continue,
        };
        let (i, j) = (c.i as usize, c.j as usize);
        let gap = (p.pos[j] - p.pos[i]).length() - p.radius[i] - p.radius[j];
        links.push(LinkSnapshot {
            i: c.i,
            j: c.j,
            kind: c.kind(),
            state,
            normal_force_n: c.fnorm,
            shear_force_n: c.fs,
            gap_m: gap,
        });
    }
    for wc in &world.wall_contacts {
        let state = match wc.state & STATE_MASK {
            BONDED => LinkState::Bonded,
            BROKEN => LinkState::Broken,
            NEVER if wc.fnorm != 0.0 => LinkState::Contact,
            _ => continue,
        };
        let wall = &world.walls[wc.wall as usize];
        let k = wc.p as usize;
        links.push(LinkSnapshot {
            i: wc.p,
            j: wall.id as u32,
            kind: wall.kind(),
            state,
            normal_force_n: wc.fnorm,
            shear_force_n: wc.fs,
            gap_m: (p.pos[k] - wall.point).dot(wall.normal) - p.radius[k],
        });
    }
    Snapshot {
        w_pct: w,
        time_s: world.time,
        step: world.step,
        particles,
        links,
    }
}

/// The cost of a case on `info`'s packing (stored if `reused`) that began at `started`,
/// whose last stage began at `stage_started` and stepped with `dt` in `(dt_min, dt_max)`.
pub(crate) fn cost(
    world: &World,
    stepper: &Stepper,
    info: &PackingInfo,
    reused: bool,
    (dt_min, dt_max): (f64, f64),
    started: Instant,
    stage_started: Instant,
) -> Cost {
    let stage_seconds = stage_started.elapsed().as_secs_f64();
    Cost {
        particles: world.particles.len() as u32,
        bonds: info.bonds,
        steps: world.step,
        dt_min_s: if dt_min.is_finite() { dt_min } else { 0.0 },
        dt_max_s: dt_max,
        wall_seconds: started.elapsed().as_secs_f64(),
        stage_seconds,
        particle_steps_per_s: world.particles.n_free as f64 * world.step as f64
            / stage_seconds.max(1e-9),
        neighbour_rebuilds: stepper.rebuilds,
        threads: rayon::current_num_threads() as u32,
        rebuild_seconds: stepper.stats.rebuild_s,
        contact_seconds: stepper.stats.contacts_s,
        wall_force_seconds: stepper.stats.walls_s,
        integrate_seconds: stepper.stats.integrate_s,
        block_seconds: stepper.stats.blocks_s,
        packing_reused: reused,
        particles_left: stepper.left_sample() as u32,
    }
}
