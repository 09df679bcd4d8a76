//! The schemas that are not derived from a Rust type's fields: files, the request specs, whose
//! rules live in their `parse` and `resolve` (cross-field rules, ranges, unique items), the
//! engine's types (the engine crate knows nothing of OpenAPI), and the answers assembled from
//! stored JSON (a calibration's result, a sensitivity's indices). Each is written with
//! utoipa's builders as `PartialSchema`/`ToSchema` of the type it describes, so a handler
//! names that type and the document refers to it.
//!
//! The builders they use are `crate::schema_kit`'s.

use serde_json::{Value, json};
use utoipa::openapi::RefOr;
use utoipa::openapi::schema::{
    AdditionalProperties, ArrayBuilder, KnownFormat, ObjectBuilder, OneOfBuilder, Schema,
    SchemaFormat, SchemaType, Type,
};
use utoipa::{PartialSchema, ToSchema};

use crate::calibration::CalibrationSpec;
use crate::sweep::sensitivity::Sensitivity;
use crate::sweep::{SweepSpec, Values};

pub use crate::schema_kit::{
    any, array, constant, count, keyword, of, or_null, refer, water_content,
};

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
        {"if": when(json!({"const": "target"})),
         "then": {"required": ["target", "tolerance", "vary", "replicates"],
                  "properties": {"target": {"type": "object"}, "tolerance": {"type": "number"},
                                 "replicates": {"minimum": 2},
                                 "vary": {"minProperties": 1, "maxProperties": 1,
                                          "additionalProperties": {"type": "object"}}}},
         "else": {"properties": {"target": {"type": "null"}, "budget": {"type": "null"},
                                 "tolerance": {"type": "null"}}}},
    ])
}

/// A sweep request in the document: [`SweepSpec`]'s fields as its derive describes them,
/// with the rules between them that `SweepSpec::from_value` checks (`mode_rules`).
#[derive(Debug)]
pub struct SweepBody;

impl PartialSchema for SweepBody {
    fn schema() -> RefOr<Schema> {
        let RefOr::T(Schema::Object(fields)) = <SweepSpec as PartialSchema>::schema() else {
            unreachable!("a struct's derived schema is an object")
        };
        keyword(fields, "allOf", mode_rules()).into()
    }
}

impl ToSchema for SweepBody {
    fn name() -> std::borrow::Cow<'static, str> {
        "SweepSpec".into()
    }

    fn schemas(schemas: &mut Vec<(String, RefOr<Schema>)>) {
        schemas.push(("Values".to_string(), Values::schema()));
        schemas.push((
            "Goal".to_string(),
            <crate::sweep::target::Goal as PartialSchema>::schema(),
        ));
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

/// A calibration request in the document: the derived [`CalibrationSpec`], with the
/// components its targets refer to.
#[derive(Debug)]
pub struct CalibrationBody;

impl PartialSchema for CalibrationBody {
    fn schema() -> RefOr<Schema> {
        <CalibrationSpec as PartialSchema>::schema()
    }
}

impl ToSchema for CalibrationBody {
    fn name() -> std::borrow::Cow<'static, str> {
        "CalibrationSpec".into()
    }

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
        schemas.push(("CalibrationSpec".to_string(), CalibrationBody::schema()));
        <CalibrationBody as ToSchema>::schemas(schemas);
    }
}

/// A sensitivity index with its interval (`mudcrack_design::indices::Estimate`, a type of
/// another crate, so its schema is written here on a marker type).
#[derive(Debug)]
pub struct EstimateDoc;

impl PartialSchema for EstimateDoc {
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

impl PartialSchema for Sensitivity {
    fn schema() -> RefOr<Schema> {
        // A factor's indices: Morris's (mu, mu_star, sigma, effects) or Sobol's (s1, st, rows).
        let factor = of(Type::Object)
            .required("factor")
            .property(
                "factor",
                of(Type::String).description(Some("The factor, by its dotted name.")),
            )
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
        schemas.push(("Estimate".to_string(), EstimateDoc::schema()));
    }
}
