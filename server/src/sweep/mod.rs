//! Sweep specs: the JSON a user posts, parsed at the boundary into a [`SweepSpec`] and
//! expanded into concrete, validated case scenes.
//!
//! Nothing here touches the database or the engine's run: a spec that parses and expands
//! is safe to store.
//!
//! ```json
//! {
//!   "name": "basal radius",
//!   "base": {"sample.length_mm": 6, "sample.height_mm": 3},
//!   "vary": {"base.particle_radius_mm": [0.1, 0.3, 0.5],
//!            "base.bond_factor": {"from": 0.5, "to": 2.0, "steps": 4}},
//!   "mode": "grid",
//!   "replicates": 1,
//!   "priority": 0
//! }
//! ```
//!
//! `mode`: `grid` (cartesian product), `zip` (the i-th value of every parameter together;
//! all lists the same length), `lhs` (a Latin hypercube of `n` points over the ranges,
//! drawn with `lhs_seed`, so the same spec gives the same points). Two modes are
//! sensitivity studies over ranges `{"from", "to"}` (with `"log": true` for a log scale),
//! read by `GET /api/sweeps/{id}/sensitivity` ([`crate::sweep::sensitivity`]): `morris`,
//! `trajectories` r of Morris's elementary effects on a grid of `levels` p (even; default
//! 4), r(D+1) points; `sobol`, Saltelli's scheme with a base sample of `n` N points (a
//! power of two), N(D+2) points, N(2D+2) with `second_order`. Both are drawn with
//! `design_seed`. Their points may repeat (a Morris grid is coarse): a repeated scene is
//! computed once (`reused_from`) and counts for both points. `replicates` k runs
//! every point with seeds `seed + 0 .. seed + k-1`, where `seed` is the point's own: the
//! varied `seed` when `vary` has one, else the base scene's. So `"vary": {"seed": [11, 12]}`
//! runs seeds 11 and 12, and with `"replicates": 2` seeds 11, 12, 12, 13: two cases of one
//! scene. A spec whose cases are not all different scenes (equal content hashes) cannot mean
//! what it says and is refused, naming the varied field that collides; the same scene in two
//! sweeps is fine and computed once (`reused_from`).

pub mod sensitivity;
pub mod target;

use std::collections::{BTreeMap, HashMap};

use mudcrack_engine::Scene;
use mudcrack_engine::rng::Rng;
use serde::{Deserialize, Serialize};

use mudcrack_design::sampling::{MorrisDesign, SOBOL_MAX_FACTORS, SaltelliDesign};
use serde_json::Value;

/// The default largest number of cases of one sweep.
pub const DEFAULT_MAX_CASES: usize = 10_000;

/// Input that cannot be accepted, naming the field (dotted, from the top of the request).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{field}: {reason}")]
pub struct FieldError {
    pub field: String,
    pub reason: String,
    /// True when the input is well formed but asks for more cases than allowed (HTTP 413).
    pub too_large: bool,
}

impl FieldError {
    pub fn new(field: impl Into<String>, reason: impl Into<String>) -> Self {
        FieldError {
            field: field.into(),
            reason: reason.into(),
            too_large: false,
        }
    }
}

/// grid: cartesian product; zip: pairwise; lhs: Latin hypercube of `n` points over the
/// ranges; morris: `trajectories` r of elementary effects, r(D+1) points; sobol: Saltelli's
/// scheme with base sample `n`, N(D+2) points (N(2D+2) with `second_order`). The last two
/// are read at `/api/sweeps/{id}/sensitivity`; their factors are numeric scene parameters
/// other than `seed`. target: the value of one factor at which a metric reaches
/// `target.value`, by a noisy search that adds points as the earlier ones finish (read at
/// `/api/sweeps/{id}/target`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "lowercase")]
#[schema(default = "grid")]
pub enum Mode {
    #[default]
    Grid,
    Zip,
    Lhs,
    Morris,
    Sobol,
    Target,
}

impl Mode {
    /// A sensitivity study, whose points come from `mudcrack_design::sampling`.
    pub fn is_sensitivity(self) -> bool {
        matches!(self, Mode::Morris | Mode::Sobol)
    }
}

/// The values of one varied parameter.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Values {
    List(Vec<Value>),
    Range(Range),
}

/// `steps` evenly spaced values from `from` to `to`, both included (`steps` = 1: `from`).
/// In `lhs`, `morris` and `sobol` modes a range is sampled continuously and `steps` is not
/// used. With `log`, values are evenly spaced in their logarithm (from and to above 0).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Range {
    pub from: f64,
    pub to: f64,
    #[serde(default)]
    pub steps: Option<u32>,
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub log: bool,
}

impl Range {
    /// The value at `u` in [0, 1] of the range: linear, or linear in the logarithm.
    pub fn at(&self, u: f64) -> f64 {
        if self.log {
            (self.from.ln() + (self.to.ln() - self.from.ln()) * u).exp()
        } else {
            self.from + (self.to - self.from) * u
        }
    }
}

// Its fields' doc comments and `schema` attributes are the API's description of them;
// `api::schemas::SweepBody` adds the rules between fields.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct SweepSpec {
    /// Not blank; at most 200 characters.
    #[schema(min_length = 1, max_length = 200, pattern = r"\S")]
    pub name: String,
    /// Scene overrides by dotted name (e.g. `sample.length_mm`), applied to the default scene
    /// (`mudcrack scene`).
    #[serde(default)]
    #[schema(value_type = Object)]
    pub base: BTreeMap<String, Value>,
    /// Varied parameters by dotted name.
    #[serde(default)]
    pub vary: BTreeMap<String, Values>,
    #[serde(default)]
    #[schema(inline)]
    pub mode: Mode,
    /// Points of the Latin hypercube (`lhs`), or Saltelli's base sample N, a power of two
    /// (`sobol`); null is the same as absent.
    #[serde(default)]
    #[schema(minimum = 1, maximum = 4294967295_u32)]
    pub n: Option<u32>,
    /// Seed of the Latin hypercube's draws (`lhs` only).
    #[serde(default)]
    #[schema(maximum = 18446744073709551615_u64, default = 0)]
    pub lhs_seed: u64,
    /// Morris trajectories r (`morris` only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(minimum = 1, maximum = 4294967295_u32)]
    pub trajectories: Option<u32>,
    /// Levels p of Morris's grid, even (`morris` only; default 4).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(minimum = 2, maximum = 4294967294_u32, multiple_of = 2)]
    pub levels: Option<u32>,
    /// Second-order Sobol indices too (`sobol` only).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    #[schema(default = false)]
    pub second_order: bool,
    /// Seed of a `morris` or `sobol` design.
    #[serde(default)]
    #[schema(maximum = 18446744073709551615_u64, default = 0)]
    pub design_seed: u64,
    /// Seeds per point: the point's seed (a varied `seed`, else the base scene's) + 0 ..
    /// replicates-1.
    #[serde(default = "one")]
    #[schema(minimum = 1, maximum = 4294967295_u32, default = 1)]
    pub replicates: u32,
    /// Higher runs first.
    #[serde(default)]
    #[schema(minimum = -9223372036854775808_i64, maximum = 9223372036854775807_i64, default = 0)]
    pub priority: i64,
    /// Attempts of a failing case before it is marked failed.
    #[serde(default = "three")]
    #[schema(minimum = 1, maximum = 100, default = 3)]
    pub max_attempts: u32,
    /// The metric and the value it should reach (`target` only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub target: Option<target::Goal>,
    /// Points the search may run, the range's two ends included (`target` only; at least
    /// 3; default 8).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(minimum = 3, maximum = 1000)]
    pub budget: Option<u32>,
    /// The widest 95 % interval of the root that counts as converged, in the factor's own
    /// units (`target` only; above 0).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(exclusive_minimum = 0)]
    pub tolerance: Option<f64>,
}

fn one() -> u32 {
    1
}

fn three() -> u32 {
    3
}

/// One concrete case of a sweep.
#[derive(Debug, Clone, PartialEq)]
pub struct Case {
    /// Position in the expansion (0-based).
    pub index: usize,
    pub point: usize,
    pub replicate: u32,
    /// The varied parameters' values.
    pub params: BTreeMap<String, Value>,
    pub scene: Scene,
    pub hash: String,
}

/// Stores `spec` and its expanded `cases` (already validated) in one transaction; the
/// sweep's id.
pub async fn create(
    db: &crate::queue::Db,
    spec: &SweepSpec,
    cases: &[Case],
    now: f64,
) -> Result<i64, sqlx::Error> {
    let rows: Vec<_> = cases.iter().map(Case::stored).collect();
    crate::queue::create_sweep(db, &spec.stored(), &rows, now).await
}

impl Case {
    /// The case as the queue stores it.
    pub fn stored(&self) -> crate::queue::NewCase {
        crate::queue::NewCase {
            index: self.index as i64,
            point: self.point as i64,
            replicate: self.replicate as i64,
            scene_json: self.scene.canonical_json(),
            params_json: serde_json::to_string(&self.params).expect("values serialise"),
            scene_hash: self.hash.clone(),
            seed: self.scene.seed,
        }
    }
}

impl SweepSpec {
    /// The sweep as the queue stores it.
    pub fn stored(&self) -> crate::queue::NewSweep {
        crate::queue::NewSweep {
            name: self.name.clone(),
            spec_json: serde_json::to_string(self).expect("a SweepSpec serialises"),
            varied_json: serde_json::to_string(&self.varied()).expect("names serialise"),
            priority: self.priority,
            max_attempts: self.max_attempts as i64,
        }
    }

    /// Parses a request body.
    pub fn parse(json: &[u8]) -> Result<SweepSpec, FieldError> {
        let value: Value = serde_json::from_slice(json)
            .map_err(|e| FieldError::new("body", format!("malformed JSON: {e}")))?;
        Self::from_value(value)
    }

    pub fn from_value(value: Value) -> Result<SweepSpec, FieldError> {
        let mut value = value;
        let Some(top) = value.as_object_mut() else {
            return Err(FieldError::new("body", "expected a JSON object"));
        };
        // JSON has one number type: `2.0` is the integer 2 to JSON Schema (and so to the API
        // document), but not to serde's integer fields. The scene's own fields are checked by
        // the engine, which reads numbers as it documents them.
        // Every integer field of the struct, as its derived schema lists them.
        static INTEGERS: std::sync::OnceLock<Vec<String>> = std::sync::OnceLock::new();
        let integers = INTEGERS.get_or_init(|| crate::schema_kit::integer_fields::<SweepSpec>().0);
        for key in integers {
            if let Some(v) = top.get_mut(key) {
                integral_to_integer(v);
            }
        }
        if let Some(Value::Object(vary)) = top.get_mut("vary") {
            for range in vary.values_mut().filter_map(Value::as_object_mut) {
                if let Some(v) = range.get_mut("steps") {
                    integral_to_integer(v);
                }
            }
        }
        let spec: SweepSpec =
            serde_path_to_error::deserialize(value).map_err(|e| serde_field_error("", e))?;
        spec.check()?;
        Ok(spec)
    }

    fn check(&self) -> Result<(), FieldError> {
        self.check_target()?;
        if self.name.trim().is_empty() {
            return Err(FieldError::new("name", "must not be empty"));
        }
        if self.name.chars().count() > 200 {
            return Err(FieldError::new("name", "at most 200 characters"));
        }
        if self.replicates == 0 {
            return Err(FieldError::new("replicates", "must be at least 1"));
        }
        if self.max_attempts == 0 || self.max_attempts > 100 {
            return Err(FieldError::new("max_attempts", "must be 1 to 100"));
        }
        self.check_vary()?;
        self.check_mode_fields()
    }

    /// Each varied parameter's values: a list that is not empty, a range with finite ends
    /// (above 0 for a log range), and what the mode needs of it.
    fn check_vary(&self) -> Result<(), FieldError> {
        for (name, values) in &self.vary {
            let field = format!("vary.{name}");
            match values {
                Values::List(v) if v.is_empty() => {
                    return Err(FieldError::new(field, "an empty list of values"));
                }
                Values::List(_) if self.mode.is_sensitivity() => {
                    return Err(FieldError::new(
                        field,
                        "a sensitivity study varies ranges {\"from\", \"to\"}, not lists",
                    ));
                }
                Values::List(_) => {}
                Values::Range(r) => {
                    if !r.from.is_finite() || !r.to.is_finite() || !(r.to - r.from).is_finite() {
                        return Err(FieldError::new(
                            field,
                            "from, to and their difference must be finite",
                        ));
                    }
                    if r.log && (r.from <= 0.0 || r.to <= 0.0) {
                        let end = if r.from <= 0.0 { "from" } else { "to" };
                        return Err(FieldError::new(
                            format!("{field}.{end}"),
                            "a log range must stay above 0",
                        ));
                    }
                    if self.mode.is_sensitivity() {
                        if r.from >= r.to {
                            return Err(FieldError::new(
                                format!("{field}.to"),
                                "a sensitivity range needs from < to",
                            ));
                        }
                        if r.steps.is_some() {
                            return Err(FieldError::new(
                                format!("{field}.steps"),
                                "is not used by a sensitivity study",
                            ));
                        }
                        if !numeric_parameter(name) {
                            return Err(FieldError::new(
                                field,
                                "is not a numeric parameter of the scene",
                            ));
                        }
                    }
                    if self.mode != Mode::Lhs
                        && self.mode != Mode::Target
                        && !self.mode.is_sensitivity()
                        && r.steps.unwrap_or(0) == 0
                    {
                        return Err(FieldError::new(
                            format!("{field}.steps"),
                            "a range needs steps >= 1 (except in lhs mode)",
                        ));
                    }
                }
            }
            if self.base.contains_key(name) {
                return Err(FieldError::new(field, "is also set in base"));
            }
        }
        Ok(())
    }

    /// The fields each mode needs, and those it does not use.
    fn check_mode_fields(&self) -> Result<(), FieldError> {
        match self.mode {
            Mode::Lhs => match self.n {
                None | Some(0) => {
                    return Err(FieldError::new("n", "lhs needs n >= 1 points"));
                }
                Some(_) if self.vary.is_empty() => {
                    return Err(FieldError::new("vary", "lhs needs parameters to vary"));
                }
                _ => {}
            },
            Mode::Sobol => match self.n {
                None | Some(0) => {
                    return Err(FieldError::new(
                        "n",
                        "sobol needs a base sample of n points",
                    ));
                }
                Some(n) if !n.is_power_of_two() => {
                    return Err(FieldError::new(
                        "n",
                        match n.checked_next_power_of_two() {
                            Some(p) => format!(
                                "{n} is not a power of two; a Sobol sequence is balanced only \
                                 at powers of two (say {p})"
                            ),
                            None => format!("{n} is not a power of two (at most 2^31)"),
                        },
                    ));
                }
                _ => {}
            },
            _ => {
                if self.n.is_some() {
                    return Err(FieldError::new("n", "is only used in lhs and sobol modes"));
                }
            }
        }
        if self.mode.is_sensitivity() {
            if self.vary.is_empty() {
                return Err(FieldError::new("vary", "a sensitivity study needs factors"));
            }
            if self.vary.contains_key("seed") {
                return Err(FieldError::new(
                    "vary.seed",
                    "the seed is not a factor; its noise is measured with replicates",
                ));
            }
        }
        if self.mode == Mode::Sobol && self.vary.len() > SOBOL_MAX_FACTORS {
            return Err(FieldError::new(
                "vary",
                format!("sobol takes at most {SOBOL_MAX_FACTORS} factors"),
            ));
        }
        match (self.mode, self.trajectories) {
            (Mode::Morris, None | Some(0)) => {
                return Err(FieldError::new(
                    "trajectories",
                    "morris needs r >= 1 trajectories",
                ));
            }
            (Mode::Morris, _) => {}
            (_, Some(_)) => {
                return Err(FieldError::new(
                    "trajectories",
                    "is only used in morris mode",
                ));
            }
            _ => {}
        }
        match (self.mode, self.levels) {
            (Mode::Morris, Some(p)) if p < 2 || p % 2 == 1 => {
                return Err(FieldError::new(
                    "levels",
                    "Morris's levels must be even and at least 2, so that every step of \
                     delta = p / (2 (p - 1)) stays on the grid",
                ));
            }
            (Mode::Morris, _) | (_, None) => {}
            (_, Some(_)) => {
                return Err(FieldError::new("levels", "is only used in morris mode"));
            }
        }
        if self.second_order && self.mode != Mode::Sobol {
            return Err(FieldError::new(
                "second_order",
                "is only used in sobol mode",
            ));
        }
        if self.second_order && self.vary.len() < 2 {
            return Err(FieldError::new(
                "second_order",
                "second-order indices need at least two factors",
            ));
        }
        self.check_zip_lengths()
    }

    /// A zip's lists have one length.
    fn check_zip_lengths(&self) -> Result<(), FieldError> {
        if self.mode == Mode::Zip {
            let mut len = None;
            for (name, values) in &self.vary {
                let l = self.values_of(values).len();
                match len {
                    None => len = Some(l),
                    Some(k) if k != l => {
                        return Err(FieldError::new(
                            format!("vary.{name}"),
                            format!("zip needs lists of one length: {l} values, others {k}"),
                        ));
                    }
                    _ => {}
                }
            }
        }
        Ok(())
    }

    /// The concrete values of a list or stepped range (not used for lhs ranges).
    fn values_of(&self, values: &Values) -> Vec<Value> {
        match values {
            Values::List(v) => v.clone(),
            Values::Range(r) => {
                let steps = r.steps.unwrap_or(1).max(1);
                (0..steps)
                    .map(|i| {
                        let x = if steps == 1 {
                            r.from
                        } else {
                            r.at(i as f64 / (steps - 1) as f64)
                        };
                        Value::from(x)
                    })
                    .collect()
            }
        }
    }

    /// Number of points (before replicates), saturating on overflow.
    pub fn point_count(&self) -> u128 {
        let d = self.vary.len() as u128;
        match self.mode {
            Mode::Lhs => self.n.unwrap_or(0) as u128,
            Mode::Morris => (self.trajectories.unwrap_or(0) as u128).saturating_mul(d + 1),
            Mode::Sobol => {
                let per_row = if self.second_order { 2 * d + 2 } else { d + 2 };
                (self.n.unwrap_or(0) as u128).saturating_mul(per_row)
            }
            // The two ends first; the search adds the rest.
            Mode::Target => 2,
            Mode::Zip => self
                .vary
                .values()
                .map(|v| self.len_of(v))
                .next()
                .unwrap_or(1),
            Mode::Grid => self
                .vary
                .values()
                .fold(1u128, |acc, v| acc.saturating_mul(self.len_of(v))),
        }
    }

    fn len_of(&self, values: &Values) -> u128 {
        match values {
            Values::List(v) => v.len() as u128,
            Values::Range(r) => r.steps.unwrap_or(1).max(1) as u128,
        }
    }

    /// Number of cases: points times replicates.
    pub fn case_count(&self) -> u128 {
        self.point_count()
            .saturating_mul(self.replicates.max(1) as u128)
    }

    /// The varied parameters' names, sorted.
    pub fn varied(&self) -> Vec<String> {
        self.vary.keys().cloned().collect()
    }

    /// Expands into validated cases; refuses more than `max_cases` before building any.
    pub fn expand(&self, max_cases: usize) -> Result<Vec<Case>, FieldError> {
        // A target sweep may grow to its budget.
        let count = match self.mode {
            Mode::Target => (self.budget() as u128).saturating_mul(self.replicates as u128),
            _ => self.case_count(),
        };
        if count > max_cases as u128 {
            return Err(FieldError {
                field: "vary".into(),
                reason: format!("{count} cases; the limit is {max_cases}"),
                too_large: true,
            });
        }
        let (doc, _) = base_scene(&Scene::default(), &self.base)?;
        let points = self.points();
        let mut cases: Vec<Case> = Vec::with_capacity(count as usize);
        // Content hash -> index of the first case with it, to refuse twins.
        let mut seen: HashMap<String, usize> = HashMap::with_capacity(count as usize);
        for (p, params) in points.into_iter().enumerate() {
            for case in self.point_cases(&doc, p, &params, cases.len())? {
                let hash = case.hash.clone();
                // A design's repeated point is one scene run once; elsewhere twins mean
                // the spec does not say what it means.
                if let Some(&first) = seen.get(&hash).filter(|_| !self.mode.is_sensitivity()) {
                    return Err(twin_error(
                        self,
                        &cases[first],
                        cases.len(),
                        p,
                        case.replicate,
                        &params,
                        &case.scene,
                    ));
                }
                seen.insert(hash, cases.len());
                cases.push(case);
            }
        }
        Ok(cases)
    }

    /// The replicates of one point, validated, numbered from `first_index`: replicate r
    /// runs on the point's seed + r. `doc` is the base scene as JSON.
    pub(crate) fn point_cases(
        &self,
        doc: &Value,
        p: usize,
        params: &BTreeMap<String, Value>,
        first_index: usize,
    ) -> Result<Vec<Case>, FieldError> {
        let mut point_doc = doc.clone();
        for (name, value) in params {
            mudcrack_engine::scene::set_dotted(&mut point_doc, name, value.clone())
                .map_err(|e| FieldError::new(format!("vary.{name}"), e.reason))?;
        }
        // The point's seed: a varied `seed` is set above, else the base scene's. A value
        // that is not a u64 is left as it is, for the scene's validation to name.
        let point_seed = point_doc.get("seed").and_then(Value::as_u64);
        (0..self.replicates)
            .map(|r| {
                let mut d = point_doc.clone();
                if let (Some(seed), Some(s0)) = (d.get_mut("seed"), point_seed) {
                    *seed = Value::from(s0.wrapping_add(r as u64));
                }
                let scene = Scene::from_value(d).map_err(|e| {
                    let prefix = if self.vary.contains_key(&e.field) {
                        "vary"
                    } else {
                        "base"
                    };
                    let mut fe = prefixed(prefix, e);
                    fe.reason = format!("{} (case {}: {})", fe.reason, p, show(params));
                    fe
                })?;
                let hash = scene.content_hash();
                Ok(Case {
                    index: first_index + r as usize,
                    point: p,
                    replicate: r,
                    params: params.clone(),
                    scene,
                    hash,
                })
            })
            .collect()
    }

    /// The base scene of the spec as JSON (the default scene with `base` applied).
    pub(crate) fn base_doc(&self) -> Result<Value, FieldError> {
        Ok(base_scene(&Scene::default(), &self.base)?.0)
    }

    /// The parameter values of every point, in order.
    pub(crate) fn points(&self) -> Vec<BTreeMap<String, Value>> {
        let names: Vec<&String> = self.vary.keys().collect();
        match self.mode {
            Mode::Grid => {
                let lists: Vec<Vec<Value>> =
                    self.vary.values().map(|v| self.values_of(v)).collect();
                let mut out = vec![BTreeMap::new()];
                // The first parameter (by name) varies slowest.
                for (name, list) in names.iter().zip(&lists) {
                    let mut next = Vec::with_capacity(out.len() * list.len());
                    for prefix in &out {
                        for v in list {
                            let mut m = prefix.clone();
                            m.insert((*name).clone(), v.clone());
                            next.push(m);
                        }
                    }
                    out = next;
                }
                out
            }
            Mode::Zip => {
                let lists: Vec<Vec<Value>> =
                    self.vary.values().map(|v| self.values_of(v)).collect();
                let len = lists.first().map_or(1, Vec::len);
                (0..len)
                    .map(|i| {
                        names
                            .iter()
                            .zip(&lists)
                            .map(|(n, l)| ((*n).clone(), l[i].clone()))
                            .collect()
                    })
                    .collect()
            }
            Mode::Morris | Mode::Sobol => {
                let ranges: Vec<Range> = self
                    .vary
                    .values()
                    .map(|v| match v {
                        Values::Range(r) => *r,
                        Values::List(_) => unreachable!("checked: sensitivity factors are ranges"),
                    })
                    .collect();
                self.unit_points()
                    .into_iter()
                    .map(|u| {
                        names
                            .iter()
                            .zip(&ranges)
                            .zip(u)
                            .map(|((n, r), u)| ((*n).clone(), Value::from(r.at(u))))
                            .collect()
                    })
                    .collect()
            }
            Mode::Target => [0.0, 1.0]
                .into_iter()
                .map(|u| self.target_point(u))
                .collect(),
            Mode::Lhs => {
                let n = self.n.unwrap_or(0) as usize;
                let mut rng = Rng::new(self.lhs_seed);
                let mut out = vec![BTreeMap::new(); n];
                for (name, values) in &self.vary {
                    // One point in each of n strata, in a shuffled order (Fisher-Yates).
                    let mut strata: Vec<usize> = (0..n).collect();
                    for i in (1..n).rev() {
                        let j = (rng.next_u64() % (i as u64 + 1)) as usize;
                        strata.swap(i, j);
                    }
                    for (point, &s) in out.iter_mut().zip(&strata) {
                        let u = (s as f64 + rng.uniform()) / n as f64;
                        let v = match values {
                            Values::Range(r) => Value::from(r.at(u)),
                            Values::List(list) => {
                                list[((u * list.len() as f64) as usize).min(list.len() - 1)].clone()
                            }
                        };
                        point.insert(name.clone(), v);
                    }
                }
                out
            }
        }
    }
}

impl SweepSpec {
    /// The points of a `morris` design (`Some(MorrisDesign)`) on the unit cube, factors in
    /// the order of `vary`'s names.
    pub fn morris_design(&self) -> Option<MorrisDesign> {
        (self.mode == Mode::Morris).then(|| {
            MorrisDesign::new(
                self.vary.len(),
                self.trajectories.unwrap_or(0) as usize,
                self.levels.unwrap_or(DEFAULT_MORRIS_LEVELS),
                self.design_seed,
            )
        })
    }

    /// The Saltelli design of a `sobol` sweep.
    pub fn sobol_design(&self) -> Option<SaltelliDesign> {
        (self.mode == Mode::Sobol).then(|| {
            SaltelliDesign::new(
                self.vary.len(),
                self.n.unwrap_or(0) as usize,
                self.second_order,
                self.design_seed,
            )
        })
    }

    fn unit_points(&self) -> Vec<Vec<f64>> {
        match (self.morris_design(), self.sobol_design()) {
            (Some(m), _) => m.points(),
            (_, Some(s)) => s.points(),
            _ => Vec::new(),
        }
    }
}

/// Levels of a Morris grid unless the spec says.
pub const DEFAULT_MORRIS_LEVELS: u32 = 4;

/// Whether the default scene holds a real number at `name` (a dotted path), or an optional
/// parameter left unset (null), which the scene's own check then types. Integer fields
/// (`numerics.max_steps`) are not factors: a design's values are not integers.
fn numeric_parameter(name: &str) -> bool {
    let doc = Scene::default().to_value();
    let mut at = &doc;
    for part in name.split('.') {
        match at.get(part) {
            Some(v) => at = v,
            None => return true, // unknown names are the scene's to refuse, by name
        }
    }
    at.is_f64() || at.is_null()
}

/// A float with no fraction, within the 64-bit integers, becomes that integer; anything else
/// stays as it is (and serde names it if it is the wrong type).
pub(crate) fn integral_to_integer(v: &mut Value) {
    const TWO_63: f64 = 9_223_372_036_854_775_808.0;
    let Some(f) = v.as_f64().filter(|f| v.is_f64() && f.fract() == 0.0) else {
        return;
    };
    // The bounds are powers of two, exact in f64, so the casts below are exact. An integer
    // literal past the 64-bit ones also arrives as a float (serde_json rounds it), at or past
    // these bounds: -2^63 itself is left alone, since i64::MIN - 1 rounds to it.
    if (0.0..2.0 * TWO_63).contains(&f) {
        *v = Value::from(f as u64);
    } else if f > -TWO_63 && f < 0.0 {
        *v = Value::from(f as i64);
    }
}

/// Two cases of one sweep with the same scene: names the varied field where the two points
/// differ (or, for points equal in every value, the first varied field), and both cases.
fn twin_error(
    spec: &SweepSpec,
    first: &Case,
    index: usize,
    point: usize,
    replicate: u32,
    params: &BTreeMap<String, Value>,
    scene: &Scene,
) -> FieldError {
    let differing = params
        .iter()
        .find(|(name, v)| first.params.get(*name) != Some(*v))
        .map(|(name, _)| name.clone());
    let name = differing.or_else(|| spec.vary.keys().next().cloned());
    let field = name.map_or_else(|| "replicates".to_string(), |n| format!("vary.{n}"));
    let describe = |p: usize, r: u32, params: &BTreeMap<String, Value>| {
        if params.is_empty() {
            format!("replicate {r}")
        } else {
            format!("point {p} ({}) replicate {r}", show(params))
        }
    };
    let mut reason = format!(
        "cases {} and {} are the same scene (seed {}): {} and {}",
        first.index,
        index,
        scene.seed,
        describe(first.point, first.replicate, &first.params),
        describe(point, replicate, params),
    );
    if spec.replicates > 1 && spec.vary.contains_key("seed") {
        reason.push_str(&format!(
            "; replicates add 0..{} to each point's seed, so varied seeds must be at least \
             {} apart",
            spec.replicates - 1,
            spec.replicates
        ));
    }
    FieldError::new(field, reason)
}

fn show(params: &BTreeMap<String, Value>) -> String {
    params
        .iter()
        .map(|(k, v)| format!("{k}={v}"))
        .collect::<Vec<_>>()
        .join(", ")
}

fn prefixed(prefix: &str, e: mudcrack_engine::SceneError) -> FieldError {
    if e.field.is_empty() {
        FieldError::new(prefix, e.reason)
    } else {
        FieldError::new(format!("{prefix}.{}", e.field), e.reason)
    }
}

/// A serde error as a field error under `prefix` (empty: the top of the body). Serde reports
/// an unknown or missing field at its parent's path: the offending name is appended. With
/// no path at all the field is `prefix`, or `body`.
pub(crate) fn serde_field_error(
    prefix: &str,
    e: serde_path_to_error::Error<serde_json::Error>,
) -> FieldError {
    let mut path = e.path().to_string();
    let msg = e.inner().to_string();
    if path == "." {
        path.clear();
    }
    let named = msg
        .strip_prefix("unknown field `")
        .or_else(|| msg.strip_prefix("missing field `"))
        .and_then(|s| s.split('`').next());
    if let Some(name) = named
        && path != name
        && !path.ends_with(&format!(".{name}"))
    {
        path = if path.is_empty() {
            name.to_string()
        } else {
            format!("{path}.{name}")
        };
    }
    let field = match (prefix.is_empty(), path.is_empty()) {
        (true, true) => "body".to_string(),
        (true, false) => path,
        (false, true) => prefix.to_string(),
        (false, false) => format!("{prefix}.{path}"),
    };
    FieldError::new(field, msg)
}

/// The default scene with `base`'s overrides by dotted name, as a document (for the
/// points to build on) and checked as a scene; errors name `base.<field>`.
pub(crate) fn base_scene(
    start: &Scene,
    base: &BTreeMap<String, Value>,
) -> Result<(Value, Scene), FieldError> {
    let mut doc = start.to_value();
    for (name, value) in base {
        mudcrack_engine::scene::set_dotted(&mut doc, name, value.clone())
            .map_err(|e| FieldError::new(format!("base.{name}"), e.reason))?;
    }
    let scene = Scene::from_value(doc.clone()).map_err(|e| prefixed("base", e))?;
    Ok((doc, scene))
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn tiny(extra: Value) -> Value {
        let mut v = json!({
            "name": "t",
            "base": {"sample.length_mm": 6, "sample.height_mm": 3, "drying.w_final_pct": 25},
        });
        for (k, x) in extra.as_object().unwrap() {
            v[k] = x.clone();
        }
        v
    }

    fn parse(v: Value) -> Result<SweepSpec, FieldError> {
        SweepSpec::from_value(v)
    }

    #[test]
    fn grid_is_the_cartesian_product_times_replicates() {
        let s = parse(tiny(json!({
            "vary": {"base.particle_radius_mm": [0.1, 0.3, 0.5],
                     "base.bond_factor": {"from": 0.5, "to": 2.0, "steps": 4}},
            "replicates": 2
        })))
        .unwrap();
        // 3 radii x 4 factors x 2 seeds = 24.
        let cases = s.expand(DEFAULT_MAX_CASES).unwrap();
        assert_eq!(cases.len(), 24);
        assert_eq!(s.case_count(), 24);
        // The range includes both ends: 0.5, 1.0, 1.5, 2.0.
        assert_eq!(cases[0].params["base.bond_factor"], json!(0.5));
        // The first name (sorted) varies slowest: 3 radii x 2 seeds per factor.
        assert_eq!(cases[6].params["base.bond_factor"], json!(1.0));
        assert_eq!(cases[18].params["base.bond_factor"], json!(2.0));
        // Replicates differ by seed only: seed = base seed (1) + r.
        assert_eq!(cases[0].scene.seed, 1);
        assert_eq!(cases[1].scene.seed, 2);
        assert_ne!(cases[0].hash, cases[1].hash);
        assert_eq!(cases[0].scene.sample.length_mm, 6.0);
    }

    #[test]
    fn zip_pairs_values_and_needs_equal_lengths() {
        let s = parse(tiny(json!({
            "mode": "zip",
            "vary": {"base.particle_radius_mm": [0.1, 0.3, 0.5],
                     "base.bond_factor": [0.5, 1, 2]}
        })))
        .unwrap();
        let cases = s.expand(DEFAULT_MAX_CASES).unwrap();
        assert_eq!(cases.len(), 3);
        assert_eq!(cases[2].params["base.bond_factor"], json!(2));
        assert_eq!(cases[2].params["base.particle_radius_mm"], json!(0.5));
        let e = parse(tiny(json!({
            "mode": "zip",
            "vary": {"base.particle_radius_mm": [0.1, 0.3], "base.bond_factor": [0.5, 1, 2]}
        })))
        .unwrap_err();
        assert_eq!(e.field, "vary.base.particle_radius_mm");
    }

    #[test]
    fn lhs_has_one_point_per_stratum_and_is_deterministic() {
        let spec = tiny(json!({
            "mode": "lhs", "n": 5, "lhs_seed": 7,
            "vary": {"base.bond_factor": {"from": 0.0, "to": 1.0}}
        }));
        let a = parse(spec.clone()).unwrap().expand(100).unwrap();
        let b = parse(spec).unwrap().expand(100).unwrap();
        assert_eq!(a.len(), 5);
        assert_eq!(a, b);
        let mut strata: Vec<usize> = a
            .iter()
            .map(|c| (c.params["base.bond_factor"].as_f64().unwrap() * 5.0) as usize)
            .collect();
        strata.sort();
        assert_eq!(strata, vec![0, 1, 2, 3, 4]);
        assert_eq!(parse(tiny(json!({"mode": "lhs"}))).unwrap_err().field, "n");
    }

    #[test]
    fn errors_name_the_field() {
        let cases = [
            (json!({"name": "x", "colour": 1}), "colour"),
            (json!({"base": {}}), "name"),
            (json!({"name": 5}), "name"),
            (json!({"name": "x", "replicates": -1}), "replicates"),
            (json!({"name": "x", "mode": "spiral"}), "mode"),
            (
                json!({"name": "x", "vary": {"base.bond_factor": {"from": 0, "to": 1, "step": 3}}}),
                "vary.base.bond_factor",
            ),
            (
                json!({"name": "x", "vary": {"base.bond_factor": []}}),
                "vary.base.bond_factor",
            ),
        ];
        for (v, field) in cases {
            let e = parse(v.clone()).unwrap_err();
            assert_eq!(e.field, field, "{v}: {e}");
        }
        assert_eq!(SweepSpec::parse(b"{").unwrap_err().field, "body");
    }

    #[test]
    fn integral_floats_are_integers_as_in_json_schema() {
        let s = parse(json!({"name": "x", "priority": -29010.0, "replicates": 2.0,
            "vary": {"base.bond_factor": {"from": 0, "to": 1, "steps": 3.0}}}))
        .unwrap();
        assert_eq!((s.priority, s.replicates, s.case_count()), (-29010, 2, 6));
        let s = parse(json!({"name": "x", "lhs_seed": 18446744073709549568.0})).unwrap();
        assert_eq!(s.lhs_seed, 18446744073709549568);
        for (v, field) in [
            (json!({"name": "x", "replicates": 2.5}), "replicates"),
            (
                json!({"name": "x", "lhs_seed": 1.8446744073709552e19}),
                "lhs_seed",
            ),
            (json!({"name": "x", "priority": -1e19}), "priority"),
            (
                serde_json::from_str(r#"{"name": "x", "priority": -9223372036854775809}"#).unwrap(),
                "priority",
            ),
            (
                serde_json::from_str(r#"{"name": "x", "lhs_seed": 18446744073709551616}"#).unwrap(),
                "lhs_seed",
            ),
            (
                json!({"name": "x", "vary": {"a": {"from": 0, "to": 1, "steps": 0.5}}}),
                "vary.a",
            ),
        ] {
            let e = parse(v.clone()).unwrap_err();
            assert!(e.field.starts_with(field), "{v}: {e}");
        }
    }

    #[test]
    fn the_name_limit_counts_characters() {
        assert!(parse(json!({"name": "\u{e9}".repeat(200)})).is_ok());
        assert_eq!(
            parse(json!({"name": "e".repeat(201)})).unwrap_err().field,
            "name"
        );
    }

    #[test]
    fn bad_scenes_name_the_field_at_expansion() {
        let e = parse(tiny(json!({"base": {"drying.w_final_pct": 30}})))
            .unwrap()
            .expand(10)
            .unwrap_err();
        assert_eq!(e.field, "base.drying.w_final_pct");
        let e = parse(json!({"name": "x", "base": {"sample.lenght_mm": 3}}))
            .unwrap()
            .expand(10)
            .unwrap_err();
        assert_eq!(e.field, "base.sample.lenght_mm");
        let e = parse(tiny(json!({"vary": {"drying.w_final_pct": [20, 30]}}))).unwrap_err();
        assert_eq!(e.field, "vary.drying.w_final_pct");
        let e = parse(json!({"name": "x", "vary": {"drying.w_final_pct": [20, 30]}}))
            .unwrap()
            .expand(10)
            .unwrap_err();
        assert_eq!(e.field, "vary.drying.w_final_pct");
    }

    #[test]
    fn a_varied_seed_is_the_seed_of_each_case() {
        let s = parse(json!({"name": "seeds", "base": {"kind": "desiccation"},
                             "vary": {"seed": [11, 12, 13, 14, 15]}}))
        .unwrap();
        let cases = s.expand(DEFAULT_MAX_CASES).unwrap();
        let seeds: Vec<u64> = cases.iter().map(|c| c.scene.seed).collect();
        assert_eq!(seeds, [11, 12, 13, 14, 15]);
        for c in &cases {
            assert_eq!(c.params["seed"], json!(c.scene.seed));
        }
        let hashes: std::collections::BTreeSet<&str> =
            cases.iter().map(|c| c.hash.as_str()).collect();
        assert_eq!(hashes.len(), 5);

        // Replicates add to the point's seed, not to the base scene's.
        let s = parse(tiny(json!({"vary": {"seed": [10, 20]}, "replicates": 3}))).unwrap();
        let seeds: Vec<u64> = s
            .expand(DEFAULT_MAX_CASES)
            .unwrap()
            .iter()
            .map(|c| c.scene.seed)
            .collect();
        assert_eq!(seeds, [10, 11, 12, 20, 21, 22]);
        // A seed in base is the start of every point's replicates.
        let mut spec = tiny(json!({"vary": {"base.bond_factor": [1, 2]}, "replicates": 2}));
        spec["base"]["seed"] = json!(7);
        let seeds: Vec<u64> = parse(spec)
            .unwrap()
            .expand(DEFAULT_MAX_CASES)
            .unwrap()
            .iter()
            .map(|c| c.scene.seed)
            .collect();
        assert_eq!(seeds, [7, 8, 7, 8]);
    }

    #[test]
    fn cases_of_one_scene_are_refused_naming_the_field() {
        // Seeds 1 and 2, each with replicates +0 and +1: seed 2 twice.
        let e = parse(tiny(json!({"vary": {"seed": [1, 2]}, "replicates": 2})))
            .unwrap()
            .expand(DEFAULT_MAX_CASES)
            .unwrap_err();
        assert_eq!(e.field, "vary.seed", "{e}");
        assert!(!e.too_large);
        assert!(e.reason.contains("cases 1 and 2"), "{e}");
        assert!(e.reason.contains("at least 2 apart"), "{e}");
        // Seeds far enough apart are fine.
        let ok = parse(tiny(json!({"vary": {"seed": [1, 3]}, "replicates": 2}))).unwrap();
        assert_eq!(ok.expand(DEFAULT_MAX_CASES).unwrap().len(), 4);
        // One value twice (1 and 1.0 are the same bond factor).
        let e = parse(tiny(json!({"vary": {"base.bond_factor": [1, 2, 1.0]}})))
            .unwrap()
            .expand(DEFAULT_MAX_CASES)
            .unwrap_err();
        assert_eq!(e.field, "vary.base.bond_factor", "{e}");
        assert!(e.reason.contains("cases 0 and 2"), "{e}");
    }

    #[test]
    fn a_million_cases_is_too_large_before_anything_is_built() {
        let list: Vec<u32> = (0..1000).collect();
        let s = parse(json!({"name": "big", "vary": {
            "base.bond_factor": list, "base.particle_radius_mm": list}}))
        .unwrap();
        let e = s.expand(DEFAULT_MAX_CASES).unwrap_err();
        assert!(e.too_large);
        assert_eq!(e.field, "vary");
    }

    fn five_factors(mode: &str, extra: Value) -> Value {
        let mut v = tiny(json!({
            "mode": mode,
            "vary": {
                "base.particle_radius_mm": {"from": 0.1, "to": 0.5},
                "base.bond_factor": {"from": 0.1, "to": 10, "log": true},
                "base.friction": {"from": 0.05, "to": 0.45},
                "drying.evaporation_gradient": {"from": 0, "to": 0.3},
                "drying.alpha": {"from": 0.065, "to": 0.105},
            },
        }));
        for (k, x) in extra.as_object().unwrap() {
            v[k] = x.clone();
        }
        v
    }

    #[test]
    fn morris_costs_r_times_d_plus_one_points_on_the_ranges_grid() {
        let s = parse(five_factors(
            "morris",
            json!({"trajectories": 3, "replicates": 2}),
        ))
        .unwrap();
        assert_eq!(s.case_count(), 3 * 6 * 2);
        let cases = s.expand(DEFAULT_MAX_CASES).unwrap();
        assert_eq!(cases.len(), 36);
        // Four levels per range; d's are even in its logarithm: 0.1, 0.464, 2.15, 10.
        let d_levels = [0.1, 10f64.powf(-1.0 / 3.0), 10f64.powf(1.0 / 3.0), 10.0];
        for c in &cases {
            let d = c.params["base.bond_factor"].as_f64().unwrap();
            assert!(
                d_levels.iter().any(|l| (d / l - 1.0).abs() < 1e-12),
                "d = {d}"
            );
            let f = c.params["base.friction"].as_f64().unwrap();
            let level = (f - 0.05) / 0.4 * 3.0;
            assert!((level - level.round()).abs() < 1e-9, "friction {f}");
            assert_eq!(c.scene.seed, 1 + c.replicate as u64);
        }
    }

    #[test]
    fn a_longer_study_begins_with_the_cases_of_a_shorter_one() {
        // So a budget study (r = 4, 2 replicates) is the start of the full one (r = 10,
        // 3 replicates): submitting the full one later reuses every case by its hash.
        let short = parse(five_factors(
            "morris",
            json!({"trajectories": 4, "replicates": 2}),
        ))
        .unwrap()
        .expand(DEFAULT_MAX_CASES)
        .unwrap();
        let long: std::collections::HashSet<String> = parse(five_factors(
            "morris",
            json!({"trajectories": 10, "replicates": 3}),
        ))
        .unwrap()
        .expand(DEFAULT_MAX_CASES)
        .unwrap()
        .into_iter()
        .map(|c| c.hash)
        .collect();
        assert!(short.iter().all(|c| long.contains(&c.hash)));
    }

    #[test]
    fn sobol_costs_n_times_d_plus_two_or_2d_plus_two() {
        let s = parse(five_factors("sobol", json!({"n": 8}))).unwrap();
        assert_eq!(s.case_count(), 8 * 7);
        let s2 = parse(five_factors("sobol", json!({"n": 8, "second_order": true}))).unwrap();
        assert_eq!(s2.case_count(), 8 * 12);
        let cases = s.expand(DEFAULT_MAX_CASES).unwrap();
        for c in &cases {
            let rb = c.params["base.particle_radius_mm"].as_f64().unwrap();
            let d = c.params["base.bond_factor"].as_f64().unwrap();
            assert!((0.1..=0.5).contains(&rb) && (0.1..=10.0).contains(&d));
        }
        // Row 0: A, then AB_1: A with the first factor by name (d) from B.
        let (a, ab1) = (&cases[0].params, &cases[1].params);
        assert_ne!(a["base.bond_factor"], ab1["base.bond_factor"]);
        assert_eq!(a["base.friction"], ab1["base.friction"]);
        assert_eq!(a["drying.alpha"], ab1["drying.alpha"]);
    }

    #[test]
    fn bad_sensitivity_specs_name_the_field() {
        let with = |mode: &str, extra: Value, factor: &str, range: Value| {
            let mut v = five_factors(mode, extra);
            v["vary"][factor] = range;
            v
        };
        let cases = [
            (
                with(
                    "morris",
                    json!({"trajectories": 2}),
                    "base.friction",
                    json!({"from": 0.4, "to": 0.1}),
                ),
                "vary.base.friction.to",
            ),
            (
                with(
                    "morris",
                    json!({"trajectories": 2}),
                    "base.bond_factor",
                    json!({"from": 0, "to": 10, "log": true}),
                ),
                "vary.base.bond_factor.from",
            ),
            (five_factors("sobol", json!({"n": 12})), "n"),
            (five_factors("sobol", json!({})), "n"),
            (five_factors("morris", json!({})), "trajectories"),
            (
                five_factors("morris", json!({"trajectories": 2, "levels": 3})),
                "levels",
            ),
            (
                with(
                    "morris",
                    json!({"trajectories": 2}),
                    "base.layout",
                    json!({"from": 0, "to": 1}),
                ),
                "vary.base.layout",
            ),
            (
                with(
                    "morris",
                    json!({"trajectories": 2}),
                    "base.friction",
                    json!([0.1, 0.2]),
                ),
                "vary.base.friction",
            ),
            (
                with(
                    "morris",
                    json!({"trajectories": 2}),
                    "seed",
                    json!({"from": 1, "to": 9}),
                ),
                "vary.seed",
            ),
            (tiny(json!({"trajectories": 2})), "trajectories"),
            (tiny(json!({"second_order": true})), "second_order"),
            (five_factors("sobol", json!({"n": 2_147_483_649u64})), "n"),
            (
                with(
                    "sobol",
                    json!({"n": 4}),
                    "base.friction",
                    json!({"from": -1.7e308, "to": 1.7e308}),
                ),
                "vary.base.friction",
            ),
            (
                with(
                    "morris",
                    json!({"trajectories": 2}),
                    "base.bond_factor",
                    json!({"from": 1, "to": -1, "log": true}),
                ),
                "vary.base.bond_factor.to",
            ),
            (
                with(
                    "morris",
                    json!({"trajectories": 2}),
                    "numerics.max_steps",
                    json!({"from": 1, "to": 9}),
                ),
                "vary.numerics.max_steps",
            ),
            (
                json!({"name": "x", "mode": "sobol", "n": 4, "second_order": true,
                       "vary": {"base.friction": {"from": 0.1, "to": 0.2}}}),
                "second_order",
            ),
        ];
        for (v, field) in cases {
            let e = parse(v.clone()).unwrap_err();
            assert_eq!(e.field, field, "{v}: {e}");
        }
        // Too many cases: refused before any is built, naming `vary` (HTTP 413).
        let s = parse(five_factors(
            "sobol",
            json!({"n": 1024, "second_order": true}),
        ))
        .unwrap();
        let e = s.expand(1000).unwrap_err();
        assert!(e.too_large && e.field == "vary", "{e}");
    }
}
