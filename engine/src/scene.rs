//! `Scene`: the complete, serde-described input of one case.
//!
//! Every field has a public dotted name (`base.bond_factor`, `drying.alpha`, ...) used by
//! sweeps, `--set` on the command line and the Parquet columns. Units are in the names
//! (`_mm`, `_pct`, `_per_s`); the engine converts to SI internally. `Scene::default()` is
//! the paper's baseline (Table 2). This module never does I/O.

use serde::{Deserialize, Serialize};
use serde_json::Value;
use sha2::{Digest, Sha256};

/// Version of the scene JSON schema. Bump when a field changes meaning.
pub const SCHEMA_VERSION: u32 = 1;

/// One case: geometry, material laws, drying, boundaries and numerics.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Scene {
    /// Schema version of this document; must equal [`SCHEMA_VERSION`].
    pub schema_version: u32,
    /// What to simulate. Default `desiccation`.
    pub kind: Kind,
    /// Seed of the only random number generator (radii, grid jitter). Default 1.
    pub seed: u64,
    pub sample: Sample,
    pub soil: Soil,
    pub base: Base,
    pub drying: Drying,
    pub laws: Laws,
    pub walls: Walls,
    pub tensile: Tensile,
    pub cracks: CrackRules,
    pub numerics: Numerics,
}

/// What a case simulates.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Kind {
    /// The paper's drying of a bottom-constrained soil bar (Figs. 8-19).
    Desiccation,
    /// The direct tensile test of Fig. 5 at constant water content `drying.w_initial_pct`.
    TensileTest,
}

/// The sample after it has detached from the container's side walls.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Sample {
    /// Length along x, mm. Default 90.
    pub length_mm: f64,
    /// Thickness (height) along y above the base, mm. Default 30.
    pub height_mm: f64,
    /// Smallest initial particle radius, mm (uniform distribution). Default 0.27.
    pub radius_min_mm: f64,
    /// Largest initial particle radius, mm. Default 0.33.
    pub radius_max_mm: f64,
    /// Pairs whose surface gap after deposition is at most this fraction of the smaller
    /// radius are bonded. Default 0.02 (DESIGN.md: a settled packing bonded this way gives
    /// about 4 bonds per particle and the paper's cracking).
    pub bond_gap_ratio: f64,
    /// Friction coefficient of the contacts during gravity deposition. Default 0: a
    /// frictionless deposition settles to an area fraction of about 0.85, which is what
    /// the paper's 8,246 particles in 90 x 30 mm imply (8,096 soil disks of mean area
    /// 0.2837 mm^2); a frictional one stays near 0.80 with fewer bonds per particle.
    pub deposition_friction: f64,
    /// How the packing settles under gravity (`sample::deposition`). Default `staged`.
    pub deposition: Deposition,
}

/// The deposition protocol: two ways to the same kind of packing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Deposition {
    /// Compaction under 32 g, gravity halved stage by stage, the last stage at the scene's
    /// gravity with friction that stops the creep: about a twelfth of the steps.
    #[default]
    Staged,
    /// Frictionless settling at the scene's gravity alone, to `numerics.settle_ratio`: the
    /// protocol of engine 0.2.0 and earlier, kept to compare against.
    AtGravity,
}

/// Soil-soil contact properties that are not water-content laws.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Soil {
    /// Coulomb friction coefficient of soil-soil contacts after a bond breaks. Default 0.25.
    pub friction: f64,
}

/// The rough, fixed base (the sandpaper of the laboratory test).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Base {
    /// Radius of the fixed base particles, mm; 0 = a flat bonded base wall. Default 0.3.
    pub particle_radius_mm: f64,
    /// Interface bond factor d of Eq. 17: Tn(soil-base) = d * Tn(soil-soil). Default 1.0.
    pub bond_factor: f64,
    /// Interfacial Coulomb friction coefficient. Default 0.25.
    pub friction: f64,
    /// How the base is laid out. Default `row`.
    pub layout: BaseLayout,
    /// For a `row`: the surface gap between neighbouring base particles, in base radii.
    /// Default 0 (touching).
    pub gap_ratio: f64,
}

/// The base's layout (the paper: "a group of particles of radius 0.3 mm were fixed at the
/// bottom of the sample to mimic the fixed boundary condition").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BaseLayout {
    /// A straight row of base particles of radius `particle_radius_mm`, their tops at y = 0,
    /// `gap_ratio` radii apart (or the flat wall where the radius is 0).
    #[default]
    Row,
    /// The bottom layer of the settled packing itself, fixed in place: the soil settles on a
    /// flat floor, and the particles whose lowest point lies within half a smallest radius of
    /// it become the base. An irregular layer of soil-sized particles, which interlocks with
    /// the soil above it. `particle_radius_mm` and `gap_ratio` do not apply.
    SettledLayer,
}

/// The drying schedule and the shrinkage law.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Drying {
    /// Water content at the start (the sample has just detached), %. Default 26.2.
    pub w_initial_pct: f64,
    /// Water content at the end (air-entry value), %. Default 16.4.
    pub w_final_pct: f64,
    /// Rate of loss of the mean water content, % per second of simulated time.
    /// Default 5.0 (the paper: 0.05 % per 0.01 s).
    pub rate_pct_per_s: f64,
    /// Shrinkage parameter alpha of Eq. 8; `null` = from Eqs. 10 and 12 (0.085 at baseline).
    pub alpha: Option<f64>,
    /// Evaporation gradient g: the top layer loses water (1+g) times as fast as the bottom
    /// layer, linear in height, the mean following the schedule. Default 0.
    pub evaporation_gradient: f64,
    /// Specific gravity Gs of the solids (Eq. 11). Default 2.73.
    pub specific_gravity: f64,
}

/// `value(w) = offset + scale * exp(-rate * w)`, w in percent.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExpLaw {
    pub offset: f64,
    pub scale: f64,
    pub rate: f64,
}

impl ExpLaw {
    pub fn eval(&self, w_pct: f64) -> f64 {
        self.offset + self.scale * (-self.rate * w_pct).exp()
    }
}

/// Water-content laws of the bond (Eqs. 15, 16), so a user can recalibrate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Laws {
    /// Tensile bond strength Tn(w) in N (Eq. 15: 150.623 exp(-0.124 w)). Ts = Tn.
    pub tn: ExpLaw,
    /// Effective modulus Ec(w) in MPa (Eq. 16: 0.5 + 200.3 exp(-0.270 w)).
    pub ec: ExpLaw,
}

/// Side walls during drying (Fig. 10).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Walls {
    /// `"none"` (default: the sample has detached) or bonded walls.
    pub side: SideWalls,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum SideWalls {
    None,
    /// Flat walls at x = 0 and x = length, bonded to the particles touching them.
    Bonded {
        /// Tn(soil-wall) = bond_factor * Tn(soil-soil).
        bond_factor: f64,
        /// Coulomb friction coefficient at the wall after debonding.
        friction: f64,
    },
}

/// The direct tensile test (Fig. 5). Used when `kind = "tensile_test"`; water content is
/// `drying.w_initial_pct`, held constant.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Tensile {
    /// Specimen length along the pull, mm. Default 100 (Fig. 5).
    pub length_mm: f64,
    /// Specimen width, mm. Default 50 (Fig. 5).
    pub width_mm: f64,
    /// Length of each loading area (grip) at the ends, mm. Default 5.
    pub grip_mm: f64,
    /// Nominal strain rate of the pull, 1/s. Default 0.1. The paper's 0.5 mm/min is
    /// quasi-static; 0.1/s is still about 100 elastic wave transits over the loading.
    pub strain_rate_per_s: f64,
    /// Stop when the stress has fallen below this fraction of the peak. Default 0.5.
    pub stop_fraction_of_peak: f64,
    /// Stop in any case at this nominal strain. Default 0.2.
    pub max_strain: f64,
}

/// Thresholds of the crack analysis, in mean particle diameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CrackRules {
    /// Two micro-cracks belong to one crack when they share a particle or their contact
    /// points lie within this many mean diameters. Default 2.0.
    pub link_diameters: f64,
    /// A cluster is a main crack when its extent is at least this many diameters. Default 5.0.
    pub main_min_length_diameters: f64,
    /// ... and when it rises at least this many diameters (highest minus lowest point), so
    /// that a horizontal band of basal damage is not a crack. Default 3.0.
    pub main_min_rise_diameters: f64,
    /// A crack is bottom-initiated when its first micro-crack lies within this many
    /// diameters of the base. The same basal band is where clusters are cut, so that breaks
    /// along the bottom soil layer do not join neighbouring cracks (`cracks.rs`). Default 2.0.
    pub base_band_diameters: f64,
}

/// Numerical settings; they trade speed against error.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Numerics {
    /// Local non-viscous damping coefficient (PFC default). Default 0.7.
    pub damping: f64,
    /// Time step = dt_safety * critical step estimated from current stiffness and mass,
    /// in (0, 1]. Default 0.6: over ten seeds its differences of means from 0.4 are within
    /// the fidelity tolerances, and no faster setting both holds and saves a tenth of the time
    /// on the mean of four timings (docs/PERFORMANCE.md, speed against error).
    pub dt_safety: f64,
    /// Inertial masses are multiplied by this (gravity uses the real mass). Default 1.
    pub mass_scaling: f64,
    /// The drying schedule runs this many times faster. Default 1.
    pub drying_speedup: f64,
    /// Verlet skin of the neighbour lists as a fraction of radius_min. Default 0.1.
    pub skin_ratio: f64,
    /// Gravitational acceleration, m/s^2. Default 9.81.
    pub gravity: f64,
    /// Deposition ends when mean unbalanced force / mean contact force falls below this.
    /// Default 1e-3.
    pub settle_ratio: f64,
    /// Mean water contents (%) at which particle snapshots are taken.
    /// Default [26.2, 24.5, 24.1, 22.0, 20.0, 18.0, 16.4].
    pub snapshot_w_pct: Vec<f64>,
    /// Time-series sampling interval in water content, %. Default 0.1.
    pub series_interval_pct: f64,
    /// Safety cap on the number of steps of one case. Default 50,000,000.
    pub max_steps: u64,
}

impl Default for Scene {
    fn default() -> Self {
        Scene {
            schema_version: SCHEMA_VERSION,
            kind: Kind::Desiccation,
            seed: 1,
            sample: Sample::default(),
            soil: Soil::default(),
            base: Base::default(),
            drying: Drying::default(),
            laws: Laws::default(),
            walls: Walls::default(),
            tensile: Tensile::default(),
            cracks: CrackRules::default(),
            numerics: Numerics::default(),
        }
    }
}

impl Default for Sample {
    fn default() -> Self {
        Sample {
            length_mm: 90.0,
            height_mm: 30.0,
            radius_min_mm: 0.27,
            radius_max_mm: 0.33,
            bond_gap_ratio: 0.02,
            deposition_friction: 0.0,
            deposition: Deposition::Staged,
        }
    }
}

impl Default for Soil {
    fn default() -> Self {
        Soil { friction: 0.25 }
    }
}

impl Default for Base {
    fn default() -> Self {
        Base {
            particle_radius_mm: 0.3,
            bond_factor: 1.0,
            friction: 0.25,
            layout: BaseLayout::Row,
            gap_ratio: 0.0,
        }
    }
}

impl Default for Drying {
    fn default() -> Self {
        Drying {
            w_initial_pct: 26.2,
            w_final_pct: 16.4,
            rate_pct_per_s: 5.0,
            alpha: None,
            evaporation_gradient: 0.0,
            specific_gravity: 2.73,
        }
    }
}

impl Default for Laws {
    fn default() -> Self {
        Laws {
            tn: ExpLaw {
                offset: 0.0,
                scale: 150.623,
                rate: 0.124,
            },
            ec: ExpLaw {
                offset: 0.5,
                scale: 200.3,
                rate: 0.270,
            },
        }
    }
}

impl Default for Walls {
    fn default() -> Self {
        Walls {
            side: SideWalls::None,
        }
    }
}

impl Default for Tensile {
    fn default() -> Self {
        Tensile {
            length_mm: 100.0,
            width_mm: 50.0,
            grip_mm: 5.0,
            strain_rate_per_s: 0.1,
            stop_fraction_of_peak: 0.5,
            max_strain: 0.2,
        }
    }
}

impl Default for CrackRules {
    fn default() -> Self {
        CrackRules {
            link_diameters: 2.0,
            main_min_length_diameters: 5.0,
            main_min_rise_diameters: 3.0,
            base_band_diameters: 2.0,
        }
    }
}

impl Default for Numerics {
    fn default() -> Self {
        Numerics {
            damping: 0.7,
            dt_safety: 0.6,
            mass_scaling: 1.0,
            drying_speedup: 1.0,
            skin_ratio: 0.1,
            gravity: 9.81,
            settle_ratio: 1e-3,
            snapshot_w_pct: vec![26.2, 24.5, 24.1, 22.0, 20.0, 18.0, 16.4],
            series_interval_pct: 0.1,
            max_steps: 50_000_000,
        }
    }
}

/// A scene that cannot be run, with the dotted name of the offending field.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{field}: {reason}")]
pub struct SceneError {
    pub field: String,
    pub reason: String,
}

impl SceneError {
    pub fn new(field: impl Into<String>, reason: impl Into<String>) -> Self {
        SceneError {
            field: field.into(),
            reason: reason.into(),
        }
    }
}

impl Scene {
    /// Parses scene JSON (missing fields take their defaults) and validates it.
    pub fn from_json(text: &str) -> Result<Scene, SceneError> {
        let value: Value = serde_json::from_str(text)
            .map_err(|e| SceneError::new("", format!("malformed JSON: {e}")))?;
        Scene::from_value(value)
    }

    /// Deserialises and validates a JSON value.
    pub fn from_value(value: Value) -> Result<Scene, SceneError> {
        let scene: Scene = serde_path_to_error::deserialize(value).map_err(serde_error)?;
        scene.validate()?;
        Ok(scene)
    }

    /// The scene as a JSON value (every field present, `null` for unset options).
    pub fn to_value(&self) -> Value {
        serde_json::to_value(self).expect("a Scene always serialises")
    }

    /// Returns a copy with one field set by its dotted name, validated.
    pub fn with(&self, name: &str, value: Value) -> Result<Scene, SceneError> {
        let mut doc = self.to_value();
        set_dotted(&mut doc, name, value)?;
        Scene::from_value(doc)
    }

    /// Applies `name=value` overrides (value parsed as JSON, else taken as a string).
    pub fn with_assignments<'a>(
        &self,
        assignments: impl IntoIterator<Item = &'a str>,
    ) -> Result<Scene, SceneError> {
        let mut doc = self.to_value();
        for a in assignments {
            let (name, raw) = a
                .split_once('=')
                .ok_or_else(|| SceneError::new(a, "expected name=value"))?;
            let value = serde_json::from_str(raw).unwrap_or_else(|_| Value::String(raw.into()));
            set_dotted(&mut doc, name.trim(), value)?;
        }
        Scene::from_value(doc)
    }

    /// Canonical JSON: every field, keys in a fixed order (serde_json sorts map keys and
    /// struct fields serialise in declaration order), so equal scenes give equal bytes.
    pub fn canonical_json(&self) -> String {
        serde_json::to_string(&self.to_value()).expect("a Scene always serialises")
    }

    /// Content hash of the canonical scene and the engine version (hex SHA-256): identical
    /// cases of any sweep share it and are computed once.
    pub fn content_hash(&self) -> String {
        let mut h = Sha256::new();
        h.update(crate::ENGINE_VERSION.as_bytes());
        h.update([0u8]);
        h.update(self.canonical_json().as_bytes());
        h.finalize().iter().map(|b| format!("{b:02x}")).collect()
    }

    /// Flattens the scene into `(dotted name, value)` leaves, sorted by name.
    pub fn flatten(&self) -> Vec<(String, Value)> {
        flatten_json(&self.to_value())
    }

    /// Checks that the scene makes physical and numerical sense; the first rule broken is
    /// the error, in the order below (numbers finite first: the other rules assume it).
    pub fn validate(&self) -> Result<(), SceneError> {
        if self.schema_version != SCHEMA_VERSION {
            return Err(SceneError::new(
                "schema_version",
                format!("this engine reads schema version {SCHEMA_VERSION}"),
            ));
        }
        self.check_finite()?;
        self.check_signs()?;
        self.check_ranges()?;
        self.check_size()
    }

    /// Every number is finite.
    fn check_finite(&self) -> Result<(), SceneError> {
        for (name, v) in self.flatten() {
            if let Value::Number(n) = &v
                && !n.as_f64().is_some_and(f64::is_finite)
            {
                return Err(SceneError::new(name, "must be a finite number"));
            }
        }
        Ok(())
    }

    /// Lengths, rates and strengths are positive; friction, offsets and factors not negative.
    fn check_signs(&self) -> Result<(), SceneError> {
        let positive = [
            ("sample.length_mm", self.sample.length_mm),
            ("sample.height_mm", self.sample.height_mm),
            ("sample.radius_min_mm", self.sample.radius_min_mm),
            ("sample.radius_max_mm", self.sample.radius_max_mm),
            ("drying.rate_pct_per_s", self.drying.rate_pct_per_s),
            ("drying.specific_gravity", self.drying.specific_gravity),
            ("numerics.dt_safety", self.numerics.dt_safety),
            ("numerics.mass_scaling", self.numerics.mass_scaling),
            ("numerics.drying_speedup", self.numerics.drying_speedup),
            ("numerics.skin_ratio", self.numerics.skin_ratio),
            ("numerics.settle_ratio", self.numerics.settle_ratio),
            (
                "numerics.series_interval_pct",
                self.numerics.series_interval_pct,
            ),
            ("tensile.length_mm", self.tensile.length_mm),
            ("tensile.width_mm", self.tensile.width_mm),
            ("tensile.grip_mm", self.tensile.grip_mm),
            ("tensile.strain_rate_per_s", self.tensile.strain_rate_per_s),
            ("tensile.max_strain", self.tensile.max_strain),
            ("cracks.link_diameters", self.cracks.link_diameters),
            (
                "cracks.main_min_length_diameters",
                self.cracks.main_min_length_diameters,
            ),
            (
                "cracks.base_band_diameters",
                self.cracks.base_band_diameters,
            ),
            ("laws.tn.scale", self.laws.tn.scale),
        ];
        for (name, v) in positive {
            if v <= 0.0 {
                return Err(SceneError::new(name, "must be greater than 0"));
            }
        }
        let non_negative = [
            ("soil.friction", self.soil.friction),
            ("base.particle_radius_mm", self.base.particle_radius_mm),
            ("base.bond_factor", self.base.bond_factor),
            ("base.friction", self.base.friction),
            ("base.gap_ratio", self.base.gap_ratio),
            (
                "drying.evaporation_gradient",
                self.drying.evaporation_gradient,
            ),
            ("drying.w_final_pct", self.drying.w_final_pct),
            ("sample.bond_gap_ratio", self.sample.bond_gap_ratio),
            (
                "sample.deposition_friction",
                self.sample.deposition_friction,
            ),
            ("numerics.gravity", self.numerics.gravity),
            ("laws.tn.offset", self.laws.tn.offset),
            ("laws.ec.offset", self.laws.ec.offset),
            ("laws.ec.scale", self.laws.ec.scale),
        ];
        for (name, v) in non_negative {
            if v < 0.0 {
                return Err(SceneError::new(name, "must not be negative"));
            }
        }
        Ok(())
    }

    /// Fields with a range of their own, and the pairs of fields that must agree.
    fn check_ranges(&self) -> Result<(), SceneError> {
        let err = |f: &str, r: &str| Err(SceneError::new(f, r));
        if self.laws.ec.offset + self.laws.ec.scale <= 0.0 {
            return err("laws.ec.scale", "Ec(w) must be positive");
        }
        if self.sample.radius_min_mm > self.sample.radius_max_mm {
            return err(
                "sample.radius_min_mm",
                "must not exceed sample.radius_max_mm",
            );
        }
        // The tensile test holds w at w_initial_pct; w_final_pct matters only for drying.
        if self.kind == Kind::Desiccation && self.drying.w_final_pct >= self.drying.w_initial_pct {
            return err("drying.w_final_pct", "must be below drying.w_initial_pct");
        }
        if self.drying.w_initial_pct > 1000.0 {
            return err("drying.w_initial_pct", "must be at most 1000 %");
        }
        if let Some(a) = self.drying.alpha
            && !(a > 0.0 && a < 5.0)
        {
            return err("drying.alpha", "must be in (0, 5)");
        }
        if !(0.0..1.0).contains(&self.numerics.damping) {
            return err("numerics.damping", "must be in [0, 1)");
        }
        // Measured on an 8 x 3 mm baseline bar: 1.0 runs clean, 1.4 already breaks dozens of
        // bonds in shear through an unstable rotation while speeds stay bounded, which the
        // run-time checks cannot tell from physics. So the step may not exceed the estimate.
        if self.numerics.dt_safety > 1.0 {
            return err(
                "numerics.dt_safety",
                "must be at most 1 (beyond the estimated critical step the rotation goes unstable)",
            );
        }
        if !(0.0..1.0).contains(&self.tensile.stop_fraction_of_peak) {
            return err("tensile.stop_fraction_of_peak", "must be in [0, 1)");
        }
        if self.numerics.max_steps == 0 {
            return err("numerics.max_steps", "must be greater than 0");
        }
        if let SideWalls::Bonded {
            bond_factor,
            friction,
        } = self.walls.side
        {
            if bond_factor < 0.0 {
                return err("walls.side.bonded.bond_factor", "must not be negative");
            }
            if friction < 0.0 {
                return err("walls.side.bonded.friction", "must not be negative");
            }
        }
        for (k, w) in self.numerics.snapshot_w_pct.iter().enumerate() {
            if !w.is_finite() {
                return err(
                    &format!("numerics.snapshot_w_pct[{k}]"),
                    "must be a finite number",
                );
            }
        }
        Ok(())
    }

    /// The sample is at least two particles across and at most about 5 million particles (a
    /// typo must not ask for billions), its base particles not vanishingly small, and a
    /// tensile specimen's grips leave a gauge length.
    fn check_size(&self) -> Result<(), SceneError> {
        let err = |f: &str, r: &str| Err(SceneError::new(f, r));
        let r = self.sample.radius_min_mm;
        let (l, h) = match self.kind {
            Kind::Desiccation => (self.sample.length_mm, self.sample.height_mm),
            Kind::TensileTest => (self.tensile.length_mm, self.tensile.width_mm),
        };
        if l < 4.0 * self.sample.radius_max_mm || h < 4.0 * self.sample.radius_max_mm {
            return err(
                "sample.length_mm",
                "the sample must be at least two particles across",
            );
        }
        let approx_particles = l * h / (std::f64::consts::PI * r * r);
        if approx_particles > 5.0e6 {
            return err("sample.radius_min_mm", "more than 5 million particles");
        }
        if self.base.particle_radius_mm > 0.0 && self.base.particle_radius_mm < 0.01 * r {
            return err(
                "base.particle_radius_mm",
                "must be 0 or at least 1 % of radius_min_mm",
            );
        }
        if self.kind == Kind::TensileTest && 2.0 * self.tensile.grip_mm >= self.tensile.length_mm {
            return err("tensile.grip_mm", "the two grips must leave a gauge length");
        }
        Ok(())
    }
}

fn serde_error(e: serde_path_to_error::Error<serde_json::Error>) -> SceneError {
    // The path names the field ("base.bond_factor"); for an unknown field serde reports
    // the parent's path, so append the offending name from the message.
    let mut field = e.path().to_string();
    let msg = e.inner().to_string();
    if (msg.starts_with("unknown field") || msg.starts_with("unknown variant"))
        && let Some(name) = msg.split('`').nth(1)
    {
        field = if field == "." || field.is_empty() {
            name.to_string()
        } else {
            format!("{field}.{name}")
        };
    }
    if field == "." {
        field.clear();
    }
    SceneError::new(field, msg)
}

/// Sets `doc[a][b][c] = value` for `name = "a.b.c"`; every segment must already exist, so a
/// misspelt name is an error rather than a silently ignored key.
pub fn set_dotted(doc: &mut Value, name: &str, value: Value) -> Result<(), SceneError> {
    if name.is_empty() {
        return Err(SceneError::new(name, "empty parameter name"));
    }
    let unknown = |doc: &Value| {
        let reason = match closest_name(doc, name) {
            Some(near) => format!("is not a scene parameter (did you mean `{near}`?)"),
            None => "is not a scene parameter".to_string(),
        };
        SceneError::new(name, reason)
    };
    let names = doc.clone();
    let mut cur = doc;
    let parts: Vec<&str> = name.split('.').collect();
    for (k, part) in parts.iter().enumerate() {
        let obj = cur.as_object_mut().ok_or_else(|| unknown(&names))?;
        let last = k + 1 == parts.len();
        // An enum such as `walls.side` is set whole, as JSON:
        // `walls.side={"bonded":{"bond_factor":1,"friction":0.25}}`.
        let slot = obj.get_mut(*part).ok_or_else(|| unknown(&names))?;
        if last {
            *slot = value;
            return Ok(());
        }
        cur = slot;
    }
    unreachable!("the loop returns at the last segment")
}

/// The parameter of `doc` (every dotted path to a value or an object) nearest to the
/// misspelt `name` by edit distance, if one is near enough to be what was meant: within a
/// third of the name's length (at least 2 edits).
fn closest_name(doc: &Value, name: &str) -> Option<String> {
    let mut paths = Vec::new();
    fn walk(prefix: &str, v: &Value, out: &mut Vec<String>) {
        if let Value::Object(map) = v {
            for (k, child) in map {
                let path = if prefix.is_empty() {
                    k.clone()
                } else {
                    format!("{prefix}.{k}")
                };
                walk(&path, child, out);
                out.push(path);
            }
        }
    }
    walk("", doc, &mut paths);
    let limit = (name.chars().count() / 3).max(2);
    paths
        .into_iter()
        .map(|p| (edit_distance(&p, name), p))
        .filter(|(d, _)| *d <= limit)
        .min()
        .map(|(_, p)| p)
}

/// Edit distance of two strings, by characters: insertions, deletions, substitutions and
/// swaps of two neighbours (a typist's `lenght` is one edit from `length`, not two).
fn edit_distance(a: &str, b: &str) -> usize {
    let (a, b): (Vec<char>, Vec<char>) = (a.chars().collect(), b.chars().collect());
    // d[i][j]: the distance of a[..i] and b[..j].
    let mut d = vec![vec![0usize; b.len() + 1]; a.len() + 1];
    for (i, row) in d.iter_mut().enumerate() {
        row[0] = i;
    }
    for (j, cell) in d[0].iter_mut().enumerate() {
        *cell = j;
    }
    for i in 1..=a.len() {
        for j in 1..=b.len() {
            let cost = usize::from(a[i - 1] != b[j - 1]);
            let mut best = (d[i - 1][j] + 1)
                .min(d[i][j - 1] + 1)
                .min(d[i - 1][j - 1] + cost);
            if i > 1 && j > 1 && a[i - 1] == b[j - 2] && a[i - 2] == b[j - 1] {
                best = best.min(d[i - 2][j - 2] + 1);
            }
            d[i][j] = best;
        }
    }
    d[a.len()][b.len()]
}

/// Flattens a JSON value into `(dotted name, leaf)` pairs, objects by key order; the scene's
/// public parameter names and the service's dotted Parquet columns both come from it.
pub fn flatten_json(v: &Value) -> Vec<(String, Value)> {
    let mut out = Vec::new();
    flatten_into("", v, &mut out);
    out
}

fn flatten_into(prefix: &str, v: &Value, out: &mut Vec<(String, Value)>) {
    match v {
        Value::Object(map) => {
            for (k, child) in map {
                let name = if prefix.is_empty() {
                    k.clone()
                } else {
                    format!("{prefix}.{k}")
                };
                flatten_into(&name, child, out);
            }
        }
        _ => out.push((prefix.to_string(), v.clone())),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_is_the_paper_baseline_and_round_trips() {
        let s = Scene::default();
        assert_eq!(s.sample.length_mm, 90.0);
        assert_eq!(s.base.bond_factor, 1.0);
        assert!((s.alpha() - 0.085).abs() < 5e-4);
        let back = Scene::from_json(&s.canonical_json()).unwrap();
        assert_eq!(back, s);
        assert_eq!(back.content_hash(), s.content_hash());
        // Missing fields take defaults: an empty document is the baseline.
        assert_eq!(Scene::from_json("{}").unwrap(), s);
    }

    #[test]
    fn hash_changes_with_any_parameter() {
        let s = Scene::default();
        let t = s.with("base.friction", 0.45.into()).unwrap();
        assert_ne!(s.content_hash(), t.content_hash());
        assert_eq!(t.base.friction, 0.45);
    }

    #[test]
    fn bad_scenes_name_the_field() {
        let cases: &[(&str, &str)] = &[
            (r#"{"sample": {"length_mm": -1}}"#, "sample.length_mm"),
            (r#"{"drying": {"w_final_pct": 30}}"#, "drying.w_final_pct"),
            (
                r#"{"sample": {"radius_min_mm": 0.4, "radius_max_mm": 0.3}}"#,
                "sample.radius_min_mm",
            ),
            (r#"{"base": {"bond_factr": 1}}"#, "bond_factr"),
            (r#"{"numerics": {"damping": 1.5}}"#, "numerics.damping"),
            (r#"{"drying": {"alpha": -0.1}}"#, "drying.alpha"),
            (r#"{"schema_version": 9}"#, "schema_version"),
            (r#"{"kind": "melting"}"#, "melting"),
            (r#"{"seed": "a"}"#, "seed"),
            (r#"{"soil": {"friction": "high"}}"#, "soil.friction"),
        ];
        for (json, field) in cases {
            let e = Scene::from_json(json).unwrap_err();
            assert!(
                e.field.contains(field),
                "{json}: got field {:?} ({})",
                e.field,
                e.reason
            );
        }
        // NaN cannot be written in JSON; through --set it arrives as a string and is
        // rejected by type.
        assert!(
            Scene::default()
                .with_assignments(["soil.friction=NaN"])
                .is_err()
        );
        assert!(Scene::from_json("{not json").is_err());
    }

    #[test]
    fn a_misspelt_name_is_answered_with_the_nearest_parameter() {
        let e = Scene::default()
            .with_assignments(["sample.lenght_mm=20"])
            .unwrap_err();
        assert_eq!(e.field, "sample.lenght_mm");
        assert!(e.reason.contains("did you mean `sample.length_mm`?"), "{e}");
        // A name near nothing gets no guess.
        let e = Scene::default().with_assignments(["colour=3"]).unwrap_err();
        assert_eq!(e.reason, "is not a scene parameter");
        // Objects count too: `walls.side` is set whole.
        let e = Scene::default()
            .with_assignments(["walls.sides=\"none\""])
            .unwrap_err();
        assert!(e.reason.contains("`walls.side`"), "{e}");
        assert_eq!(edit_distance("kitten", "sitting"), 3);
        assert_eq!(edit_distance("lenght", "length"), 1);
    }

    #[test]
    fn assignments_set_dotted_names_and_reject_unknown_ones() {
        let s = Scene::default()
            .with_assignments(["base.particle_radius_mm=0.5", "kind=tensile_test"])
            .unwrap();
        assert_eq!(s.base.particle_radius_mm, 0.5);
        assert_eq!(s.kind, Kind::TensileTest);
        let e = Scene::default()
            .with_assignments(["base.radius=0.5"])
            .unwrap_err();
        assert_eq!(e.field, "base.radius");
        let flat = s.flatten();
        assert!(flat.iter().any(|(k, _)| k == "base.particle_radius_mm"));
        assert!(flat.iter().any(|(k, _)| k == "laws.tn.scale"));
    }
}
