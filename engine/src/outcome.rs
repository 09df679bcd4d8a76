//! What one case returns: the micro-crack log, the time series, particle snapshots, the
//! packing's description and the run's cost. Plain data, serialisable; no I/O here.

use serde::{Deserialize, Serialize};

/// Identifier of a particle: soil particles are `0..soil_particles`, fixed base particles
/// follow them. For links to a flat wall, the other end is a [`WallId`] stored in `j`.
pub type ParticleId = u32;

/// The flat walls a particle can touch. Stored in `j` of a link whose kind is `SoilWall`
/// or `SoilBase` with a flat base (`base.particle_radius_mm = 0`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[repr(u32)]
pub enum WallId {
    Base = 0,
    Left = 1,
    Right = 2,
}

/// Which two bodies a bond or contact joins.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LinkKind {
    /// Two soil particles.
    SoilSoil,
    /// A soil particle and the base (a base particle, or the flat base wall).
    SoilBase,
    /// A soil particle and a side wall (Fig. 10) or a container wall.
    SoilWall,
}

impl LinkKind {
    pub fn as_str(self) -> &'static str {
        match self {
            LinkKind::SoilSoil => "soil_soil",
            LinkKind::SoilBase => "soil_base",
            LinkKind::SoilWall => "soil_wall",
        }
    }
}

/// How a bond broke.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BreakMode {
    /// Normal tension exceeded Tn.
    Tension,
    /// Shear force exceeded Ts (= Tn).
    Shear,
}

impl BreakMode {
    pub fn as_str(self) -> &'static str {
        match self {
            BreakMode::Tension => "tension",
            BreakMode::Shear => "shear",
        }
    }
}

/// One broken bond.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MicroCrack {
    /// Simulated time of the break, s.
    pub time_s: f64,
    /// Mean water content of the sample at the break, %.
    pub w_pct: f64,
    /// Mean water content of the bond's two particles at the break, % (equal to `w_pct`
    /// without an evaporation gradient).
    pub w_bond_pct: f64,
    /// Contact point, m (x along the sample from its left end, y up from the base top).
    pub x_m: f64,
    pub y_m: f64,
    /// Direction of the bond (from i to j) in radians from +x.
    pub bond_angle_rad: f64,
    pub mode: BreakMode,
    pub kind: LinkKind,
    pub i: ParticleId,
    /// The other particle, or a [`WallId`] for a wall bond.
    pub j: ParticleId,
}

/// One row of the time series, sampled every `numerics.series_interval_pct` of mean w.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SeriesRow {
    pub w_pct: f64,
    pub time_s: f64,
    pub step: u64,
    /// Bonds broken so far (all kinds).
    pub bonds_broken: u64,
    /// Soil-base bonds broken so far (debonding).
    pub base_bonds_broken: u64,
    /// Kinetic energy of the soil particles, J per metre of thickness.
    pub kinetic_energy_j: f64,
    /// Largest tensile force carried by an intact bond, N.
    pub max_bond_tension_n: f64,
    /// Mean soil particle radius, m.
    pub mean_radius_m: f64,
    /// Horizontal strain of the bottom and top layers (span / initial span - 1).
    pub bottom_strain: f64,
    pub top_strain: f64,
    /// Time step in use, s.
    pub dt_s: f64,
}

/// A particle in a snapshot.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ParticleState {
    pub id: ParticleId,
    pub x_m: f64,
    pub y_m: f64,
    pub radius_m: f64,
    pub vx_m_s: f64,
    pub vy_m_s: f64,
    /// True for the fixed base particles.
    pub fixed: bool,
}

/// State of a link in a snapshot.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LinkState {
    /// An intact bond.
    Bonded,
    /// A broken bond (the pair may or may not touch now).
    Broken,
    /// A frictional contact of a pair that was never bonded.
    Contact,
}

impl LinkState {
    pub fn as_str(self) -> &'static str {
        match self {
            LinkState::Bonded => "bonded",
            LinkState::Broken => "broken",
            LinkState::Contact => "contact",
        }
    }
}

/// A bond or contact in a snapshot, with its forces.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LinkSnapshot {
    pub i: ParticleId,
    pub j: ParticleId,
    pub kind: LinkKind,
    pub state: LinkState,
    /// Normal force, N; positive = tension, negative = compression.
    pub normal_force_n: f64,
    /// Shear force, N.
    pub shear_force_n: f64,
    /// Surface gap, m (negative = overlap).
    pub gap_m: f64,
}

/// The particle state at one water content.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Snapshot {
    pub w_pct: f64,
    pub time_s: f64,
    pub step: u64,
    pub particles: Vec<ParticleState>,
    /// Intact and broken bonds, and touching contacts.
    pub links: Vec<LinkSnapshot>,
}

impl Snapshot {
    /// Index into `particles` by particle id (`None` where an id is absent), for the
    /// analyses that follow links from their particle ids.
    pub fn index_by_id(&self) -> Vec<Option<u32>> {
        let n = self
            .particles
            .iter()
            .map(|p| p.id as usize + 1)
            .max()
            .unwrap_or(0);
        let mut index = vec![None; n];
        for (k, p) in self.particles.iter().enumerate() {
            index[p.id as usize] = Some(k as u32);
        }
        index
    }
}

/// The packing that was generated.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PackingInfo {
    pub soil_particles: u32,
    pub base_particles: u32,
    /// Bonds installed, all kinds.
    pub bonds: u32,
    pub soil_base_bonds: u32,
    pub wall_bonds: u32,
    /// 2 * soil-soil bonds / soil particles.
    pub bonds_per_particle: f64,
    /// Soil particle area / (length * height).
    pub area_fraction: f64,
    pub length_m: f64,
    pub height_m: f64,
    pub mean_radius_m: f64,
    /// Steps of gravity deposition until the settle criterion held.
    pub settle_steps: u64,
    /// The settle criterion's value at the end of deposition.
    pub settle_ratio: f64,
}

/// What the run cost.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Cost {
    /// All particles, base included.
    pub particles: u32,
    pub bonds: u32,
    /// Steps of the drying (or loading) stage.
    pub steps: u64,
    pub dt_min_s: f64,
    pub dt_max_s: f64,
    /// Wall-clock seconds of the whole case (generation included).
    pub wall_seconds: f64,
    /// Wall-clock seconds of the drying (or loading) stage alone.
    pub stage_seconds: f64,
    /// Soil particles * steps / stage_seconds.
    pub particle_steps_per_s: f64,
    pub neighbour_rebuilds: u64,
    pub threads: u32,
    /// Wall seconds per stage of the step pipeline, deposition included: neighbour
    /// rebuilds, contact forces, wall forces, summation and integration, and the
    /// time-skewed blocks of steps (contacts and integration together).
    pub rebuild_seconds: f64,
    pub contact_seconds: f64,
    pub wall_force_seconds: f64,
    pub integrate_seconds: f64,
    #[serde(default)]
    pub block_seconds: f64,
    /// The settled packing was taken from a store, not deposited by this run.
    #[serde(default)]
    pub packing_reused: bool,
    /// Soil particles that had left the sample (fallen off the end of the base; docs/MODEL.md)
    /// at the last neighbour rebuild: the engine no longer looks for their contacts, and the
    /// analysis leaves them out. 0 in cases of engines before 0.7.0, which did not count.
    #[serde(default)]
    pub particles_left: u32,
}

/// The direct tensile test's result (Fig. 5).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TensileResult {
    pub w_pct: f64,
    /// Peak stress, kPa (compare Eq. 13).
    pub sigma_t_kpa: f64,
    /// Modulus, MPa (compare Eq. 14): least-squares slope of the pre-peak curve between
    /// 10 % and 50 % of the peak stress.
    pub e_mpa: f64,
    /// Nominal strain at the peak.
    pub strain_at_peak: f64,
    /// (nominal strain, stress kPa) sampled along the test.
    pub curve: Vec<(f64, f64)>,
}

/// Everything one case produced.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Outcome {
    pub packing: PackingInfo,
    pub microcracks: Vec<MicroCrack>,
    pub series: Vec<SeriesRow>,
    /// At the requested water contents, then always one at the end.
    pub snapshots: Vec<Snapshot>,
    pub cost: Cost,
    /// Mean water content reached, %.
    pub w_final_pct: f64,
    pub tensile: Option<TensileResult>,
}
