//! Calibrations of the bond laws to a soil's laboratory laws, as `mudcrack calibrate` and the
//! service's calibration jobs run them: the request ([`CalibrationSpec`]), a CSV table of
//! targets, the files of a finished calibration and its Fig. 7-style plot ([`plot`]). The
//! search itself is the engine's ([`mudcrack_engine::calibrate`]).
//!
//! ```json
//! {"name": "Eqs. 13-14",
//!  "base": {"tensile.length_mm": 20, "tensile.width_mm": 10, "tensile.grip_mm": 2},
//!  "targets": {"sigma_t_kpa": {"offset": 0, "scale": 680.143, "rate": 0.124},
//!              "e_mpa": {"offset": 0.736, "scale": 229.3, "rate": 0.27},
//!              "w_pct": [16.4, 21.3, 26.2]},
//!  "seeds": [1, 2, 3], "tolerance": 0.03, "max_iterations": 8}
//! ```
//! Every field is optional: the default is the paper's Eqs. 13-14 on the baseline scene.
//! `targets` may instead be `{"points": [{"w_pct", "sigma_t_kpa", "e_mpa"}, ...]}`.

pub mod job;
pub mod plot;

use std::collections::BTreeMap;
use std::path::Path;

use mudcrack_engine::Scene;
use mudcrack_engine::calibrate::{Calibration, CalibrationError, Options, TargetPoint, Targets};
use serde::{Deserialize, Serialize};
use utoipa::openapi::RefOr;
use utoipa::openapi::schema::{AdditionalProperties, OneOfBuilder, Schema, Type};

use crate::schema_kit::{array, of, refer, seed, water_content};
use serde_json::Value;

use crate::sweep::{FieldError, serde_field_error};

/// A calibration of the bond laws (laws.tn, laws.ec) to a soil's laboratory laws: every
/// field is optional; the default is the paper's Eqs. 13-14 at five water contents of the
/// drying range, on the baseline scene's tensile specimen.
// The fields' doc comments and `schema` attributes are the API's description of them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct CalibrationSpec {
    /// Not blank; at most 200 characters. Default `calibration`.
    #[serde(default = "default_name")]
    #[schema(min_length = 1, max_length = 200, pattern = r"\S")]
    pub name: String,
    /// Scene overrides by dotted name, as a sweep's `base`: the tensile specimen
    /// (`tensile.*`), the packing recipe (`sample.*`), the numerics and the start laws
    /// (`laws.tn.*`, `laws.ec.*`).
    #[serde(default)]
    #[schema(value_type = Object)]
    pub base: BTreeMap<String, Value>,
    // Default: the paper's Eqs. 13-14 at five water contents of the drying range. Read by
    // its shape (`parse_targets`; `Self::parse` reads it apart, so that an error names the
    // field inside it); its schema is `targets_schema`.
    #[serde(default = "Targets::paper", deserialize_with = "targets_of")]
    #[schema(schema_with = targets_schema)]
    pub targets: Targets,
    /// Seeds (packings) of the tensile tests at each water content. Default [1, 2, 3].
    #[serde(default = "default_seeds")]
    // utoipa has no `unique_items` for a field: `seeds_schema` says it.
    #[schema(schema_with = seeds_schema)]
    pub seeds: Vec<u64>,
    /// Largest accepted |mean / target - 1| of either quantity at any water content.
    /// Default 0.03.
    #[serde(default = "default_tolerance")]
    #[schema(exclusive_minimum = 0, exclusive_maximum = 1)]
    pub tolerance: f64,
    /// Rounds of tensile tests before giving up; the first measures the start laws. Default
    /// 8.
    #[serde(default = "default_max_iterations")]
    #[schema(minimum = 1, maximum = 50)]
    pub max_iterations: usize,
}

/// The `targets` of a calibration: `CalibrationSpec::parse` tells the two shapes apart by
/// `points`.
pub fn targets_schema() -> RefOr<Schema> {
    let laws = of(Type::Object)
        .additional_properties(Some(AdditionalProperties::FreeForm(false)))
        .required("sigma_t_kpa")
        .required("e_mpa")
        .property("sigma_t_kpa", refer("ExpLaw"))
        .property("e_mpa", refer("ExpLaw"))
        .property(
            "w_pct",
            array(water_content())
                .min_items(Some(3))
                .max_items(Some(100))
                .unique_items(true),
        );
    let points = of(Type::Object)
        .additional_properties(Some(AdditionalProperties::FreeForm(false)))
        .required("points")
        .property(
            "points",
            array(refer("TargetPoint"))
                .min_items(Some(3))
                .max_items(Some(100)),
        );
    OneOfBuilder::new()
        .description(Some(
            "The laboratory's laws in the bond laws' own form (kPa and MPa, evaluated at \
             `w_pct`), or a table of points. Each law has three unknowns, so at least 3 \
             distinct water contents; every target must be positive over them.",
        ))
        .item(laws)
        .item(points)
        .into()
}

/// The `seeds` of a calibration: distinct `u64` seeds, 1 to 64 of them.
pub fn seeds_schema() -> RefOr<Schema> {
    array(seed())
        .min_items(Some(1))
        .max_items(Some(64))
        .unique_items(true)
        .description(Some(
            "Seeds (packings) of the tensile tests at each water content. Default [1, 2, 3].",
        ))
        .into()
}

/// `targets` read by [`parse_targets`].
fn targets_of<'de, D: serde::Deserializer<'de>>(d: D) -> Result<Targets, D::Error> {
    let v = Value::deserialize(d)?;
    parse_targets(v).map_err(|e| serde::de::Error::custom(format!("{}: {}", e.field, e.reason)))
}

fn default_name() -> String {
    "calibration".into()
}
fn default_seeds() -> Vec<u64> {
    Options::default().seeds
}
fn default_tolerance() -> f64 {
    Options::default().tolerance
}
fn default_max_iterations() -> usize {
    Options::default().max_iterations
}

impl Default for CalibrationSpec {
    fn default() -> Self {
        CalibrationSpec {
            name: default_name(),
            base: BTreeMap::new(),
            targets: Targets::paper(),
            seeds: default_seeds(),
            tolerance: default_tolerance(),
            max_iterations: default_max_iterations(),
        }
    }
}

/// A spec checked and resolved: what the engine's calibration takes.
#[derive(Debug, Clone)]
pub struct Resolved {
    pub scene: Scene,
    pub targets: Vec<TargetPoint>,
    pub options: Options,
}

impl CalibrationSpec {
    /// Parses a request body; errors name the field.
    pub fn parse(json: &[u8]) -> Result<CalibrationSpec, FieldError> {
        let mut value: Value = serde_json::from_slice(json)
            .map_err(|e| FieldError::new("body", format!("malformed JSON: {e}")))?;
        let Some(top) = value.as_object_mut() else {
            return Err(FieldError::new("body", "expected a JSON object"));
        };
        // JSON Schema's integers include `2.0`; serde's do not (as for a sweep).
        // Every integer field, and every array of integers, as the derived schema lists them.
        static INTEGERS: std::sync::OnceLock<(Vec<String>, Vec<String>)> =
            std::sync::OnceLock::new();
        let (scalars, arrays) =
            INTEGERS.get_or_init(crate::schema_kit::integer_fields::<CalibrationSpec>);
        for key in scalars {
            if let Some(v) = top.get_mut(key) {
                crate::sweep::integral_to_integer(v);
            }
        }
        for key in arrays {
            if let Some(Value::Array(items)) = top.get_mut(key) {
                items.iter_mut().for_each(crate::sweep::integral_to_integer);
            }
        }
        // `targets` is one of two shapes: tell them apart by `points`, so that an error
        // names the field inside it (serde's untagged enums only say "no variant matched").
        let targets = top.remove("targets");
        let mut spec: CalibrationSpec =
            serde_path_to_error::deserialize(value).map_err(|e| serde_field_error("", e))?;
        if let Some(t) = targets {
            spec.targets = parse_targets(t)?;
        }
        Ok(spec)
    }

    /// Checks everything and builds the base scene (the defaults with `base` applied) and
    /// the target points.
    pub fn resolve(&self) -> Result<Resolved, FieldError> {
        self.resolve_on(Scene::default())
    }

    /// As [`Self::resolve`], with `base` applied to `scene` instead of the defaults.
    pub fn resolve_on(&self, scene: Scene) -> Result<Resolved, FieldError> {
        if self.name.trim().is_empty() || self.name.chars().count() > 200 {
            return Err(FieldError::new("name", "1 to 200 characters"));
        }
        let (_, scene) = crate::sweep::base_scene(&scene, &self.base)?;
        let targets = self.targets.points(&scene).map_err(input_error)?;
        let options = Options {
            seeds: self.seeds.clone(),
            tolerance: self.tolerance,
            max_iterations: self.max_iterations,
        };
        options.validate().map_err(input_error)?;
        // The tensile test of every target must itself be a valid scene.
        for t in &targets {
            let probe = mudcrack_engine::calibrate::tensile_scene(
                &scene,
                &scene.laws,
                t.w_pct,
                options.seeds[0],
            );
            probe.validate().map_err(|e| {
                FieldError::new(
                    format!("base.{}", e.field),
                    format!("the tensile test at w = {} %: {}", t.w_pct, e.reason),
                )
            })?;
        }
        Ok(Resolved {
            scene,
            targets,
            options,
        })
    }
}

fn parse_targets(value: Value) -> Result<Targets, FieldError> {
    let is_table = value.get("points").is_some();
    let parsed = if is_table {
        #[derive(Deserialize)]
        #[serde(deny_unknown_fields)]
        struct Table {
            points: Vec<TargetPoint>,
        }
        serde_path_to_error::deserialize::<_, Table>(value)
            .map(|t| Targets::Table { points: t.points })
    } else {
        #[derive(Deserialize)]
        #[serde(deny_unknown_fields)]
        struct Laws {
            sigma_t_kpa: mudcrack_engine::scene::ExpLaw,
            e_mpa: mudcrack_engine::scene::ExpLaw,
            #[serde(default)]
            w_pct: Option<Vec<f64>>,
        }
        serde_path_to_error::deserialize::<_, Laws>(value).map(|l| Targets::Laws {
            sigma_t_kpa: l.sigma_t_kpa,
            e_mpa: l.e_mpa,
            w_pct: l.w_pct,
        })
    };
    parsed.map_err(|e| serde_field_error("targets", e))
}

fn input_error(e: CalibrationError) -> FieldError {
    match e {
        CalibrationError::Input { field, reason } => FieldError::new(field, reason),
        other => FieldError::new("body", other.to_string()),
    }
}

/// Targets from a CSV table with a header naming `w_pct`, `sigma_t_kpa` and `e_mpa` (in any
/// order; other columns are ignored). Blank lines and lines starting with `#` are skipped.
pub fn targets_from_csv(text: &str) -> Result<Targets, FieldError> {
    // A spreadsheet's export may open with a byte-order mark.
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let mut lines = text
        .lines()
        .enumerate()
        .map(|(k, l)| (k + 1, l.trim()))
        .filter(|(_, l)| !l.is_empty() && !l.starts_with('#'));
    let Some((_, header)) = lines.next() else {
        return Err(FieldError::new("targets", "the CSV file is empty"));
    };
    let names: Vec<&str> = header.split(',').map(str::trim).collect();
    let column = |want: &str| {
        names.iter().position(|n| *n == want).ok_or_else(|| {
            FieldError::new(
                "targets",
                format!(
                    "the CSV header has no `{want}` column (it needs w_pct, sigma_t_kpa, e_mpa)"
                ),
            )
        })
    };
    let (cw, cs, ce) = (column("w_pct")?, column("sigma_t_kpa")?, column("e_mpa")?);
    let mut points = Vec::new();
    for (line, row) in lines {
        let cells: Vec<&str> = row.split(',').map(str::trim).collect();
        let k = points.len();
        let cell = |c: usize, name: &str| {
            cells
                .get(c)
                .and_then(|v| v.parse::<f64>().ok())
                .ok_or_else(|| {
                    FieldError::new(
                        format!("targets.points[{k}].{name}"),
                        format!("line {line}: expected a number in column `{name}`"),
                    )
                })
        };
        points.push(TargetPoint {
            w_pct: cell(cw, "w_pct")?,
            sigma_t_kpa: cell(cs, "sigma_t_kpa")?,
            e_mpa: cell(ce, "e_mpa")?,
        });
    }
    // How many rows a calibration needs is `Targets::points`' to say, as for JSON.
    Ok(Targets::Table { points })
}

/// The laws block of a calibration as JSON for `--scene` or a sweep's `base`:
/// `{"laws": {"tn": {...}, "ec": {...}}}`.
pub fn laws_json(cal: &Calibration) -> Value {
    serde_json::json!({ "laws": cal.laws })
}

/// Writes a calibration's files into `dir`: `calibration.json` (everything), `laws.json`
/// (the laws block) and `fig7.png` (the plot).
pub fn write_dir(dir: &Path, cal: &Calibration) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir)?;
    std::fs::write(
        dir.join("calibration.json"),
        serde_json::to_vec_pretty(cal)?,
    )?;
    std::fs::write(
        dir.join("laws.json"),
        serde_json::to_vec_pretty(&laws_json(cal))?,
    )?;
    std::fs::write(dir.join("fig7.png"), plot::fig7_png(cal)?)?;
    Ok(())
}

/// The residual table of the calibrated laws: per water content, the targets, the fit's
/// means (on the fixed packings) with their spread over the seeds, and the check's.
pub fn residual_table(cal: &Calibration) -> String {
    let mut out = String::from(
        "| w (%) | sigma_t target (kPa) | fit | check | E target (MPa) | fit | check |\n\
         |---|---|---|---|---|---|---|\n",
    );
    let pct = |r: f64| format!("{:+.1} %", 100.0 * r);
    for (f, c) in cal.fitted().points.iter().zip(&cal.check.points) {
        out.push_str(&format!(
            "| {} | {:.3} | {:.3} +- {:.2} ({}) | {:.3} +- {:.2} ({}) | {:.4} | {:.4} +- {:.3} ({}) | {:.4} +- {:.3} ({}) |\n",
            f.target.w_pct,
            f.target.sigma_t_kpa,
            f.sigma_t_kpa.mean,
            f.sigma_t_kpa.sd,
            pct(f.residual_sigma_t),
            c.sigma_t_kpa.mean,
            c.sigma_t_kpa.sd,
            pct(c.residual_sigma_t),
            f.target.e_mpa,
            f.e_mpa.mean,
            f.e_mpa.sd,
            pct(f.residual_e),
            c.e_mpa.mean,
            c.e_mpa.sd,
            pct(c.residual_e),
        ));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn csv_targets_read_any_column_order_and_name_bad_cells() {
        let t = targets_from_csv(
            "# lab tests\ne_mpa, w_pct, sigma_t_kpa, note\n3.5, 16.4, 89, a\n\n1.5,21.3,48.5,b\n0.93,26.2,26.4,c\n",
        )
        .unwrap();
        let Targets::Table { points } = t else {
            panic!("a table")
        };
        assert_eq!(points.len(), 3);
        assert_eq!(
            points[1],
            TargetPoint {
                w_pct: 21.3,
                sigma_t_kpa: 48.5,
                e_mpa: 1.5
            }
        );
        let e = targets_from_csv("w_pct,sigma_t_kpa,e_mpa\n16.4,89,3.5\n21.3,x,1.5\n").unwrap_err();
        assert_eq!(e.field, "targets.points[1].sigma_t_kpa");
        assert!(e.reason.contains("line 3"), "{}", e.reason);
        let e = targets_from_csv("w_pct,sigma_t_kpa\n16.4,89\n").unwrap_err();
        assert!(e.reason.contains("e_mpa"), "{}", e.reason);
        // Two rows (after a byte-order mark): read, then refused as too few for three
        // unknowns per law, naming the table.
        let two = targets_from_csv("\u{feff}w_pct,sigma_t_kpa,e_mpa\n16.4,89,3.5\n21.3,48,1.5\n");
        let e = two.unwrap().points(&Scene::default()).unwrap_err();
        assert!(matches!(e, CalibrationError::Input { field, .. } if field == "targets.points"));
    }

    #[test]
    fn specs_parse_with_defaults_and_name_bad_fields() {
        let spec = CalibrationSpec::parse(b"{}").unwrap();
        assert_eq!(spec, CalibrationSpec::default());
        let r = spec.resolve().unwrap();
        assert_eq!(r.targets.len(), 5);
        assert_eq!(r.options, Options::default());
        let field = |body: &str| {
            CalibrationSpec::parse(body.as_bytes())
                .and_then(|s| s.resolve().map(|_| s))
                .unwrap_err()
                .field
        };
        assert_eq!(field("[]"), "body");
        assert_eq!(field(r#"{"colour": 1}"#), "colour");
        assert_eq!(field(r#"{"seeds": []}"#), "seeds");
        assert_eq!(field(r#"{"tolerance": 0}"#), "tolerance");
        assert_eq!(
            field(r#"{"base": {"tensile.grip_mm": 60}}"#),
            "base.tensile.grip_mm"
        );
        assert_eq!(
            field(
                r#"{"targets": {"points": [{"w_pct": 16, "sigma_t_kpa": -1, "e_mpa": 3}, {"w_pct": 20, "sigma_t_kpa": 50, "e_mpa": 2}, {"w_pct": 25, "sigma_t_kpa": 30, "e_mpa": 1}]}}"#
            ),
            "targets.points[0].sigma_t_kpa"
        );
        assert_eq!(
            field(r#"{"targets": {"points": [{"w_pct": 16, "sigma_t_kpa": 1, "e_mpa": 3}]}}"#),
            "targets.points"
        );
        assert_eq!(
            field(r#"{"targets": {"points": [{"w_pct": 16, "sigma": 1, "e_mpa": 3}]}}"#),
            "targets.points[0].sigma"
        );
        assert_eq!(
            field(r#"{"targets": {"sigma_t_kpa": {"offset": 0, "scale": 680, "rate": 0.124}}}"#),
            "targets.e_mpa"
        );
    }
}
