//! The path and query parameters that several operations share: the handlers take them,
//! and the OpenAPI document lists them once under `components.parameters`.

use serde::Deserialize;
use utoipa::IntoParams;
use utoipa::openapi::RefOr;
use utoipa::openapi::path::{Parameter, ParameterIn};
use utoipa::openapi::schema::Type;

/// The `{id}` path parameter of a resource (`what`: sweep, case, calibration).
pub fn id_parameter(what: &str) -> utoipa::openapi::path::Parameter {
    use utoipa::openapi::Required;
    use utoipa::openapi::path::{ParameterBuilder, ParameterIn};
    use utoipa::openapi::schema::Type;
    ParameterBuilder::new()
        .name("id")
        .parameter_in(ParameterIn::Path)
        .required(Required::True)
        .description(Some(format!(
            "A {what} id (a positive integer; anything else is a 404)."
        )))
        .schema(Some(super::schemas::of(Type::Integer).minimum(Some(1))))
        .build()
}

/// An optional query parameter.
pub fn query_parameter(
    name: &str,
    description: &str,
    schema: impl Into<RefOr<utoipa::openapi::schema::Schema>>,
) -> utoipa::openapi::path::Parameter {
    use utoipa::openapi::Required;
    use utoipa::openapi::path::{ParameterBuilder, ParameterIn};
    ParameterBuilder::new()
        .name(name)
        .parameter_in(ParameterIn::Query)
        .required(Required::False)
        .description(Some(description))
        .schema(Some(schema))
        .build()
}

/// The `{id}` of the sweep routes (read by [`super::parse_id`]: anything else is a 404).
#[derive(Debug)]
pub struct SweepId;

impl IntoParams for SweepId {
    fn into_params(_: impl Fn() -> Option<ParameterIn>) -> Vec<Parameter> {
        vec![id_parameter("sweep")]
    }
}

/// The `{id}` of the case routes (read by [`super::parse_id`]: anything else is a 404).
#[derive(Debug)]
pub struct CaseId;

impl IntoParams for CaseId {
    fn into_params(_: impl Fn() -> Option<ParameterIn>) -> Vec<Parameter> {
        vec![id_parameter("case")]
    }
}

/// The `{id}` of the calibration routes (read by [`super::parse_id`]: anything else is a
/// 404).
#[derive(Debug)]
pub struct CalibrationId;

impl IntoParams for CalibrationId {
    fn into_params(_: impl Fn() -> Option<ParameterIn>) -> Vec<Parameter> {
        vec![id_parameter("calibration")]
    }
}

/// The query of the sensitivity routes.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensitivityQuery {
    /// One metric (`metrics.main_cracks`); every scalar metric when absent.
    pub metric: Option<String>,
}

impl IntoParams for SensitivityQuery {
    fn into_params(_: impl Fn() -> Option<ParameterIn>) -> Vec<Parameter> {
        vec![query_parameter(
            "metric",
            "One metric by its dotted name (e.g. `metrics.main_cracks`); every scalar metric of \
             the done cases when absent. An unknown one is a 422 once a case is done.",
            super::schemas::of(Type::String),
        )]
    }
}
