//! The schemas that are not derived from a Rust type's fields: files, the request specs, whose
//! rules live in their `parse` and `resolve` (cross-field rules, ranges, unique items), the
//! engine's types (the engine crate knows nothing of OpenAPI), and the answers assembled from
//! stored JSON (a calibration's result, a sensitivity's indices). Each is written with
//! utoipa's builders as `PartialSchema`/`ToSchema` of the type it describes, so a handler
//! names that type and the document refers to it.
//!
//! utoipa 5's `Object` has no field for JSON Schema's `const`, `if`/`then`/`else`, nor an
//! `allOf` beside `properties`: [`keyword`] puts them into the object's extensions map, which
//! utoipa writes flat into the object.

use serde_json::{Value, json};
use utoipa::openapi::extensions::Extensions;
use utoipa::openapi::schema::{
    AdditionalProperties, ArrayBuilder, KnownFormat, Object, ObjectBuilder, OneOfBuilder, Schema,
    SchemaFormat, SchemaType, Type,
};
use utoipa::openapi::{Ref, RefOr};
use utoipa::{PartialSchema, ToSchema};

use crate::calibration::CalibrationSpec;
use crate::sensitivity::indices::Estimate;
use crate::sensitivity::study::Sensitivity;
use crate::sweep::{SweepSpec, Values};

/// A schema of JSON type `t`.
pub fn of(t: Type) -> ObjectBuilder {
    ObjectBuilder::new().schema_type(t)
}

/// A schema of JSON type `t` or null.
pub fn or_null(t: Type) -> ObjectBuilder {
    ObjectBuilder::new().schema_type(SchemaType::from_iter([t, Type::Null]))
}

/// A schema without a type (any value, or one narrowed by `enum`, `const`, `oneOf`).
pub fn any() -> ObjectBuilder {
    ObjectBuilder::new().schema_type(SchemaType::AnyValue)
}

/// A `$ref` to the component schema `name`.
pub fn refer(name: &str) -> RefOr<Schema> {
    Ref::from_schema_name(name).into()
}

/// `object` plus a JSON Schema keyword utoipa's `Object` has no field for.
pub fn keyword(object: impl Into<Object>, key: &str, value: Value) -> Object {
    let mut object = object.into();
    object
        .extensions
        .get_or_insert_with(Extensions::default)
        .insert(key.to_string(), value);
    object
}

/// `{"const": value}`.
pub fn constant(value: Value) -> Object {
    keyword(any(), "const", value)
}

/// An array of `items`.
fn array(items: impl Into<RefOr<Schema>>) -> ArrayBuilder {
    let items: RefOr<Schema> = items.into();
    ArrayBuilder::new().items(items)
}

/// A percent water content: above 0, below 100.
fn water_content() -> ObjectBuilder {
    of(Type::Number)
        .exclusive_minimum(Some(0))
        .exclusive_maximum(Some(100))
}

/// A `u32` field of a spec.
fn count(minimum: u32) -> ObjectBuilder {
    or_null(Type::Integer)
        .minimum(Some(minimum))
        .maximum(Some(u32::MAX))
}

/// A `u64` seed.
fn seed() -> ObjectBuilder {
    of(Type::Integer)
        .minimum(Some(0))
        .maximum(Some(u64::MAX as usize))
}

/// A spec's `name`.
fn name(description: &str) -> ObjectBuilder {
    of(Type::String)
        .min_length(Some(1))
        .max_length(Some(200))
        .pattern(Some("\\S"))
        .description(Some(description))
}

/// Scene overrides by dotted name.
fn overrides(description: &str) -> ObjectBuilder {
    of(Type::Object)
        .description(Some(description))
        .additional_properties(Some(AdditionalProperties::FreeForm(true)))
}

/// A Parquet file's bytes, in the document.
#[derive(Debug)]
pub struct ParquetFile;

impl PartialSchema for ParquetFile {
    fn schema() -> RefOr<Schema> {
        of(Type::String)
            .content_media_type("application/vnd.apache.parquet")
            .into()
    }
}

impl ToSchema for ParquetFile {}

/// A PNG picture's bytes, in the document.
#[derive(Debug)]
pub struct Png;

impl PartialSchema for Png {
    fn schema() -> RefOr<Schema> {
        of(Type::String)
            .format(Some(SchemaFormat::KnownFormat(KnownFormat::Binary)))
            .into()
    }
}

impl ToSchema for Png {}

impl PartialSchema for Values {
    fn schema() -> RefOr<Schema> {
        let range = of(Type::Object)
            .required("from")
            .required("to")
            .additional_properties(Some(AdditionalProperties::FreeForm(false)))
            .property("from", of(Type::Number))
            .property("to", of(Type::Number))
            .property(
                "steps",
                count(1).description(Some(
                    "Required in `grid` and `zip` modes, not used in `lhs`, refused in `morris` \
                     and `sobol` (null is the same as absent).",
                )),
            )
            .property("log", of(Type::Boolean).default(Some(json!(false))));
        OneOfBuilder::new()
            .description(Some(
                "The values of one varied parameter: a list, or a range (`steps` evenly spaced \
                 values, both ends included; sampled continuously in `lhs`, `morris` and \
                 `sobol` modes, which take ranges only, with from < to). With `log`, values are \
                 even in their logarithm (from and to above 0).",
            ))
            .item(array(any()).min_items(Some(1)))
            .item(range)
            .into()
    }
}

impl ToSchema for Values {}

/// Saltelli's base sample sizes a `sobol` sweep accepts: the powers of two of `u32`.
fn powers_of_two() -> Vec<u64> {
    (0..32).map(|k| 1u64 << k).collect()
}

/// The rules between a sweep's fields that `SweepSpec::from_value` checks: which fields each
/// mode needs, allows and refuses.
fn mode_rules() -> Value {
    let when = |mode: Value| json!({"properties": {"mode": mode}, "required": ["mode"]});
    json!([
        {"if": when(json!({"const": "lhs"})),
         "then": {"required": ["n", "vary"],
                  "properties": {"n": {"type": "integer"}, "vary": {"minProperties": 1}}}},
        {"if": when(json!({"const": "sobol"})),
         "then": {"required": ["n", "vary"],
                  "properties": {"n": {"enum": powers_of_two()},
                                 "vary": {"minProperties": 1, "maxProperties": 12,
                                          "additionalProperties": {"type": "object"}}}},
         "else": {"properties": {"second_order": {"const": false}}}},
        {"if": {"properties": {"second_order": {"const": true}}, "required": ["second_order"]},
         "then": {"properties": {"vary": {"minProperties": 2}}}},
        {"if": when(json!({"enum": ["lhs", "sobol"]})),
         "else": {"properties": {"n": {"type": "null"}}}},
        {"if": when(json!({"const": "morris"})),
         "then": {"required": ["trajectories", "vary"],
                  "properties": {"trajectories": {"type": "integer"},
                                 "vary": {"minProperties": 1,
                                          "additionalProperties": {"type": "object"}}}},
         "else": {"properties": {"trajectories": {"type": "null"}, "levels": {"type": "null"}}}},
    ])
}

impl PartialSchema for SweepSpec {
    fn schema() -> RefOr<Schema> {
        let spec = of(Type::Object)
            .required("name")
            .additional_properties(Some(AdditionalProperties::FreeForm(false)))
            .property("name", name("Not blank; at most 200 characters."))
            .property(
                "base",
                overrides(
                    "Scene overrides by dotted name (e.g. `sample.length_mm`), applied to the \
                     default scene (`mudcrack scene`).",
                ),
            )
            .property(
                "vary",
                of(Type::Object)
                    .description(Some("Varied parameters by dotted name."))
                    .additional_properties(Some(refer("Values"))),
            )
            .property(
                "mode",
                of(Type::String)
                    .enum_values(Some(["grid", "zip", "lhs", "morris", "sobol"]))
                    .default(Some(json!("grid")))
                    .description(Some(
                        "grid: cartesian product; zip: pairwise; lhs: Latin hypercube of `n` \
                         points over the ranges; morris: `trajectories` r of elementary effects, \
                         r(D+1) points; sobol: Saltelli's scheme with base sample `n`, N(D+2) \
                         points (N(2D+2) with `second_order`). The last two are read at \
                         `/api/sweeps/{id}/sensitivity`; their factors are numeric scene \
                         parameters other than `seed`.",
                    )),
            )
            .property(
                "n",
                count(1).description(Some(
                    "Points of the Latin hypercube (`lhs`), or Saltelli's base sample N, a power \
                     of two (`sobol`); null is the same as absent.",
                )),
            )
            .property("lhs_seed", seed().default(Some(json!(0))))
            .property(
                "trajectories",
                count(1).description(Some("Morris trajectories r (`morris` only).")),
            )
            .property(
                "levels",
                count(2)
                    .maximum(Some(u32::MAX - 1))
                    .multiple_of(Some(2))
                    .description(Some(
                        "Levels p of Morris's grid, even (`morris` only; default 4).",
                    )),
            )
            .property(
                "second_order",
                of(Type::Boolean)
                    .default(Some(json!(false)))
                    .description(Some("Second-order Sobol indices too (`sobol` only).")),
            )
            .property(
                "design_seed",
                seed()
                    .default(Some(json!(0)))
                    .description(Some("Seed of a `morris` or `sobol` design.")),
            )
            .property(
                "replicates",
                of(Type::Integer)
                    .minimum(Some(1))
                    .maximum(Some(u32::MAX))
                    .default(Some(json!(1)))
                    .description(Some(
                        "Seeds per point: the point's seed (a varied `seed`, else the base \
                         scene's) + 0 .. replicates-1.",
                    )),
            )
            .property(
                "priority",
                of(Type::Integer)
                    .minimum(Some(i64::MIN as isize))
                    .maximum(Some(i64::MAX as isize))
                    .default(Some(json!(0)))
                    .description(Some("Higher runs first.")),
            )
            .property(
                "max_attempts",
                of(Type::Integer)
                    .minimum(Some(1))
                    .maximum(Some(100))
                    .default(Some(json!(3))),
            );
        keyword(spec, "allOf", mode_rules()).into()
    }
}

impl ToSchema for SweepSpec {
    fn schemas(schemas: &mut Vec<(String, RefOr<Schema>)>) {
        schemas.push(("Values".to_string(), Values::schema()));
    }
}

/// The engine's `ExpLaw` (`mudcrack_engine::scene::ExpLaw`), described here: the engine does
/// not depend on utoipa.
#[derive(Debug)]
pub struct ExpLaw;

impl PartialSchema for ExpLaw {
    fn schema() -> RefOr<Schema> {
        of(Type::Object)
            .additional_properties(Some(AdditionalProperties::FreeForm(false)))
            .required("offset")
            .required("scale")
            .required("rate")
            .description(Some("offset + scale * exp(-rate * w), w in percent."))
            .property("offset", of(Type::Number))
            .property("scale", of(Type::Number))
            .property("rate", of(Type::Number))
            .into()
    }
}

impl ToSchema for ExpLaw {}

/// The engine's `calibrate::TargetPoint`, described here as [`ExpLaw`] is.
#[derive(Debug)]
pub struct TargetPoint;

impl PartialSchema for TargetPoint {
    fn schema() -> RefOr<Schema> {
        of(Type::Object)
            .additional_properties(Some(AdditionalProperties::FreeForm(false)))
            .required("w_pct")
            .required("sigma_t_kpa")
            .required("e_mpa")
            .property("w_pct", water_content())
            .property(
                "sigma_t_kpa",
                of(Type::Number)
                    .exclusive_minimum(Some(0))
                    .description(Some("Macroscopic tensile strength, kPa.")),
            )
            .property(
                "e_mpa",
                of(Type::Number)
                    .exclusive_minimum(Some(0))
                    .description(Some("Macroscopic modulus, MPa.")),
            )
            .into()
    }
}

impl ToSchema for TargetPoint {}

impl PartialSchema for CalibrationSpec {
    fn schema() -> RefOr<Schema> {
        // `CalibrationSpec::parse` tells the two shapes apart by `points`.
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
        let targets = OneOfBuilder::new()
            .description(Some(
                "The laboratory's laws in the bond laws' own form (kPa and MPa, evaluated at \
                 `w_pct`), or a table of points. Each law has three unknowns, so at least 3 \
                 distinct water contents; every target must be positive over them.",
            ))
            .item(laws)
            .item(points);
        of(Type::Object)
            .additional_properties(Some(AdditionalProperties::FreeForm(false)))
            .description(Some(
                "A calibration of the bond laws (laws.tn, laws.ec) to a soil's laboratory laws: \
                 every field is optional; the default is the paper's Eqs. 13-14 at five water \
                 contents of the drying range, on the baseline scene's tensile specimen.",
            ))
            .property(
                "name",
                name("Not blank; at most 200 characters. Default `calibration`."),
            )
            .property(
                "base",
                overrides(
                    "Scene overrides by dotted name, as a sweep's `base`: the tensile specimen \
                     (`tensile.*`), the packing recipe (`sample.*`), the numerics and the start \
                     laws (`laws.tn.*`, `laws.ec.*`).",
                ),
            )
            .property("targets", targets)
            .property(
                "seeds",
                array(seed())
                    .min_items(Some(1))
                    .max_items(Some(64))
                    .unique_items(true)
                    .description(Some(
                        "Seeds (packings) of the tensile tests at each water content. Default \
                         [1, 2, 3].",
                    )),
            )
            .property(
                "tolerance",
                of(Type::Number)
                    .exclusive_minimum(Some(0))
                    .exclusive_maximum(Some(1))
                    .description(Some(
                        "Largest accepted |mean / target - 1| of either quantity at any water \
                         content. Default 0.03.",
                    )),
            )
            .property(
                "max_iterations",
                of(Type::Integer)
                    .minimum(Some(1))
                    .maximum(Some(50))
                    .description(Some(
                        "Rounds of tensile tests before giving up; the first measures the start \
                         laws. Default 8.",
                    )),
            )
            .into()
    }
}

impl ToSchema for CalibrationSpec {
    fn schemas(schemas: &mut Vec<(String, RefOr<Schema>)>) {
        schemas.push(("ExpLaw".to_string(), ExpLaw::schema()));
        schemas.push(("TargetPoint".to_string(), TargetPoint::schema()));
    }
}

/// What `GET /api/calibrations/{id}` answers: the listed row's fields, and the spec, the laws
/// as a sweep's `base`, links and the engine's result (all stored JSON).
#[derive(Debug)]
pub struct Calibration;

impl PartialSchema for Calibration {
    fn schema() -> RefOr<Schema> {
        let RefOr::T(Schema::Object(row)) = crate::queue::calibrations::CalibrationRow::schema()
        else {
            unreachable!("a derived struct schema is an object")
        };
        let mut view = ObjectBuilder::from(row)
            .required("max_rounds")
            .required("spec")
            .required("base")
            .required("links")
            .required("result")
            .property("max_rounds", of(Type::Integer))
            .property("spec", refer("CalibrationSpec"))
            .property(
                "base",
                or_null(Type::Object)
                    .description(Some(
                        "The calibrated laws as a sweep's `base` entries (`laws.tn.offset`, \
                         ...); null until there is a result.",
                    ))
                    .additional_properties(Some(of(Type::Number))),
            )
            .property(
                "links",
                of(Type::Object)
                    .required("self")
                    .required("plot")
                    .property("self", of(Type::String))
                    .property("plot", of(Type::String)),
            );
        let laws = of(Type::Object)
            .required("tn")
            .required("ec")
            .property("tn", refer("ExpLaw"))
            .property("ec", refer("ExpLaw"));
        let mut result = of(Type::Object);
        for field in [
            "targets",
            "options",
            "best",
            "laws",
            "converged",
            "tests",
            "iterations",
            "check",
        ] {
            result = result.required(field);
        }
        let result = result
            .property("targets", array(refer("TargetPoint")))
            .property("options", of(Type::Object))
            .property("best", of(Type::Integer))
            .property("laws", laws)
            .property("converged", of(Type::Boolean))
            .property("tests", of(Type::Integer))
            .property("iterations", array(of(Type::Object)))
            .property("check", of(Type::Object));
        view = view.property(
            "result",
            OneOfBuilder::new()
                .description(Some(
                    "The engine's calibration: targets, options, every round (laws; per water \
                     content the laws' values, the mean, spread and misfit of sigma_t and E \
                     over the seeds), the best round, the laws, whether they met the \
                     tolerance, the tests run, and the check (the calibrated laws on the \
                     packings the cases deposit). Null until it ends; a failed calibration \
                     that ran keeps its best fit.",
                ))
                .item(of(Type::Null))
                .item(result),
        );
        view.into()
    }
}

impl ToSchema for Calibration {
    fn schemas(schemas: &mut Vec<(String, RefOr<Schema>)>) {
        schemas.push(("CalibrationSpec".to_string(), CalibrationSpec::schema()));
        <CalibrationSpec as ToSchema>::schemas(schemas);
    }
}

impl PartialSchema for Estimate {
    fn schema() -> RefOr<Schema> {
        of(Type::Object)
            .required("value")
            .required("ci")
            .property(
                "value",
                or_null(Type::Number)
                    .description(Some("null where undefined (too few effects or rows).")),
            )
            .property(
                "ci",
                ArrayBuilder::new()
                    .schema_type(SchemaType::from_iter([Type::Array, Type::Null]))
                    .items(or_null(Type::Number))
                    .min_items(Some(2))
                    .max_items(Some(2))
                    .description(Some(
                        "95 % percentile bootstrap interval; null with fewer than two units to \
                         resample.",
                    )),
            )
            .into()
    }
}

impl ToSchema for Estimate {}

impl PartialSchema for Sensitivity {
    fn schema() -> RefOr<Schema> {
        // A factor's indices: Morris's (mu, mu_star, sigma, effects) or Sobol's (s1, st, rows).
        let factor = of(Type::Object)
            .property("mu", refer("Estimate"))
            .property("mu_star", refer("Estimate"))
            .property("sigma", refer("Estimate"))
            .property("effects", of(Type::Integer))
            .property("s1", refer("Estimate"))
            .property("st", refer("Estimate"))
            .property("rows", of(Type::Integer))
            .property(
                "above_noise",
                or_null(Type::Boolean).description(Some(
                    "false where the index's interval reaches down to the noise floor (mu* for \
                     Morris, ST for Sobol).",
                )),
            );
        let metric = of(Type::Object)
            .required("metric")
            .required("cases_with_value")
            .required("factors")
            .required("noise_floor")
            .property("metric", of(Type::String))
            .property("cases_with_value", of(Type::Integer))
            .property(
                "noise_floor",
                or_null(Type::Number).description(Some(
                    "Morris: the mu* a factor without effect gets from seed noise; Sobol: the \
                     ST it gets. null with one replicate.",
                )),
            )
            .property(
                "variance",
                or_null(Type::Number).description(Some(
                    "Sobol: the output variance the indices are shares of.",
                )),
            )
            .property(
                "second_order",
                of(Type::Array).description(Some(
                    "Sobol with second_order: [i, j, S2] per pair of factors (indices into \
                     `factors`).",
                )),
            )
            .property("factors", array(factor));
        let mut sensitivity = of(Type::Object);
        for field in [
            "sweep",
            "mode",
            "factors",
            "cases",
            "cases_done",
            "replicates",
            "design",
            "metrics",
        ] {
            sensitivity = sensitivity.required(field);
        }
        sensitivity
            .property("sweep", of(Type::Integer))
            .property(
                "mode",
                of(Type::String).enum_values(Some(["morris", "sobol"])),
            )
            .property(
                "factors",
                array(of(Type::String)).description(Some(
                    "The factors in the design's order (by name); the indices of each metric \
                     are in this order.",
                )),
            )
            .property("cases", of(Type::Integer))
            .property("cases_done", of(Type::Integer))
            .property("replicates", of(Type::Integer))
            .property("design", of(Type::Object))
            .property("metrics", array(metric))
            .into()
    }
}

impl ToSchema for Sensitivity {
    fn schemas(schemas: &mut Vec<(String, RefOr<Schema>)>) {
        schemas.push(("Estimate".to_string(), Estimate::schema()));
    }
}
