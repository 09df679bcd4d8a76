//! `GET /api/openapi.json`: the OpenAPI 3.1 document of the API, generated.
//!
//! Every route is registered with utoipa-axum's `routes!`, which takes the path, the method
//! and the operation from the handler's `#[utoipa::path]`: the router and the document are
//! made by the same registration, so neither can have a route the other lacks. The schemas
//! are those of the types the handlers take and answer, derived (`#[derive(ToSchema)]`) or
//! written beside them ([`super::schemas`]).
//!
//! utoipa 5's model has no place for a few parts of an OpenAPI 3.1 document, which
//! [`complete`] adds to the serialised document:
//! - `info.summary`;
//! - `components.parameters`, and an operation's parameter as a `$ref` to one (an operation
//!   holds inline parameters only): the handlers declare their parameters inline, and those
//!   equal to a shared one ([`shared_parameters`]) are replaced by a `$ref` to it;
//! - `components.links`, and links of responses that refer to them ([`LINKS`]);
//! - the number formats utoipa gives every Rust number type (`int64`, `double`, ...), which
//!   are removed: the API promises JSON integers and numbers, and a width it does not check
//!   would narrow what clients (and the fuzzer) send;
//! - descriptions taken from doc comments keep the comments' line breaks, which are joined
//!   into one line, as Markdown renders them.
//!
//! JSON Schema's `const`, `if`/`then`/`else` and an `allOf` beside `properties`, which
//! utoipa's schema objects have no field for either, ride on their extensions map
//! ([`super::schemas::keyword`]).
//!
//! Doc comments on the derived types and their fields are the document's descriptions:
//! where the document says nothing of a type or field, the code's notes on it are plain
//! comments.

use std::sync::OnceLock;

use axum::http::header;
use axum::response::IntoResponse;
use serde_json::{Map, Value, json};
use utoipa::openapi::response::{Response, ResponseBuilder};
use utoipa::openapi::security::{HttpAuthScheme, HttpBuilder, SecurityScheme};
use utoipa::openapi::{ContentBuilder, Ref, RefOr};
use utoipa::{IntoParams, Modify, OpenApi, ToResponse};
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use super::AppState;
use super::params::{CalibrationId, CaseId, SensitivityQuery, SweepId};
use crate::events::{CaseEvent, SweepEvent};

pub fn router() -> OpenApiRouter<AppState> {
    OpenApiRouter::new().routes(routes!(openapi))
}

#[utoipa::path(
    get,
    path = "/api/openapi.json",
    operation_id = "openapi",
    summary = "This document.",
    responses((status = 200, description = "The OpenAPI 3.1 document of the API.", body = Object)),
)]
async fn openapi() -> impl IntoResponse {
    ([(header::CONTENT_TYPE, "application/json")], document())
}

/// The document, as served: built once, from the routers of [`super::router`].
pub fn document() -> &'static str {
    static DOCUMENT: OnceLock<String> = OnceLock::new();
    DOCUMENT.get_or_init(|| {
        let mut doc = serde_json::to_value(super::router().into_openapi())
            .expect("an OpenAPI document serialises");
        complete(&mut doc);
        doc.to_string()
    })
}

/// What the document has beside its operations: the info block, the components that are
/// named by no handler's types (the events' data, the shared error answers) and the bearer
/// scheme.
#[derive(Debug, OpenApi)]
#[openapi(
    info(
        title = "mudcrack",
        description = "Submit a sweep of scene parameters; its cases are queued in SQLite, run \
            by the worker pool and served as JSON and Parquet. Mutating routes (POST) need \
            `Authorization: Bearer $MUDCRACK_TOKEN` when the server is bound to anything but \
            loopback.",
        version = "0.1.0",
        license(name = "MIT OR Apache-2.0", identifier = "MIT OR Apache-2.0"),
    ),
    components(
        schemas(CaseEvent, SweepEvent, super::ErrorBody),
        responses(
            BadRequest,
            Unauthorized,
            NotFound,
            NotSensitivity,
            NotTarget,
            NotDone,
            TooLarge,
            Invalid,
            NotPool
        ),
    ),
    modifiers(&Bearer),
)]
pub struct ApiDoc;

/// The `bearer` scheme the mutating operations list (beside `{}`: the token is needed only
/// off loopback).
struct Bearer;

impl Modify for Bearer {
    fn modify(&self, openapi: &mut utoipa::openapi::OpenApi) {
        let scheme = HttpBuilder::new()
            .scheme(HttpAuthScheme::Bearer)
            .description(Some(
                "MUDCRACK_TOKEN; required on POST routes when the server is not bound to \
                 loopback.",
            ))
            .build();
        openapi
            .components
            .get_or_insert_with(Default::default)
            .add_security_scheme("bearer", SecurityScheme::Http(scheme));
    }
}

/// An error answer: the [`super::ApiError`] body, with what it means for this status.
fn error_response(description: &str) -> RefOr<Response> {
    let content = ContentBuilder::new()
        .schema(Some(Ref::from_schema_name("Error")))
        .build();
    ResponseBuilder::new()
        .description(description)
        .content("application/json", content)
        .build()
        .into()
}

/// The shared error answers, each a `components.responses` entry the handlers refer to by
/// type (`(status = 404, response = NotFound)`).
macro_rules! error_responses {
    ($($name:ident: $description:literal,)*) => {$(
        #[derive(Debug)]
        pub struct $name;

        impl<'r> ToResponse<'r> for $name {
            fn response() -> (&'r str, RefOr<Response>) {
                (stringify!($name), error_response($description))
            }
        }
    )*};
}

error_responses! {
    BadRequest: "Malformed body or query.",
    Unauthorized: "A bearer token is required (server bound off loopback).",
    NotFound: "No such resource or route; `field` names the part of the request at fault.",
    NotSensitivity: "The sweep is not a morris or sobol study (`field`: mode), or its cases ran \
        another design than its spec now gives (`field`: design_seed).",
    NotTarget: "The sweep is not a target sweep (`field`: mode).",
    NotDone: "The case is not in a state allowing this (no results yet, or already finished).",
    TooLarge: "The body exceeds the size limit (1 MiB), or the sweep has more cases than the \
        limit (default 10,000).",
    Invalid: "Well-formed but invalid: unknown field, wrong type, value out of range, two cases \
        of one sweep that are the same scene (e.g. seeds that replicates make collide); nothing \
        is stored.",
    NotPool: "Calibrations run on the in-process worker pool; this service runs its cases on \
        Slurm (`field`: executor).",
}

/// The parameters several operations share, by their `components.parameters` name.
fn shared_parameters() -> Vec<(&'static str, utoipa::openapi::path::Parameter)> {
    let one = |mut ps: Vec<utoipa::openapi::path::Parameter>| ps.remove(0);
    vec![
        ("SweepId", one(SweepId::into_params(|| None))),
        (
            "SensitivityMetric",
            one(SensitivityQuery::into_params(|| None)),
        ),
        ("CaseId", one(CaseId::into_params(|| None))),
        ("CalibrationId", one(CalibrationId::into_params(|| None))),
    ]
}

/// `components.links`: (name, the operation linked to, its `id` from the response, why).
/// A link's name in a response is the operation it links to.
const LINKS: &[(&str, &str, &str, &str)] = &[
    (
        "SweepGet",
        "getSweep",
        "$response.body#/id",
        "The sweep answered.",
    ),
    (
        "SweepCases",
        "listSweepCases",
        "$response.body#/id",
        "Its cases.",
    ),
    (
        "SweepParquet",
        "getSweepParquet",
        "$response.body#/id",
        "Its cases table as Parquet.",
    ),
    (
        "SweepSensitivity",
        "getSweepSensitivity",
        "$response.body#/id",
        "Its sensitivity indices (a morris or sobol sweep; else 409).",
    ),
    (
        "FirstSweepSensitivity",
        "getSweepSensitivity",
        "$response.body#/0/id",
        "The oldest sweep's sensitivity (a morris or sobol sweep; else 409).",
    ),
    (
        "FirstSweepSensitivityParquet",
        "getSweepSensitivityParquet",
        "$response.body#/0/id",
        "The oldest sweep's sensitivity as Parquet.",
    ),
    (
        "SweepTarget",
        "getSweepTarget",
        "$response.body#/id",
        "Its target search (a target sweep; else 409).",
    ),
    (
        "SweepCancel",
        "cancelSweep",
        "$response.body#/id",
        "Cancel it.",
    ),
    (
        "SweepRetry",
        "retryFailed",
        "$response.body#/id",
        "Re-queue its failed cases.",
    ),
    (
        "FirstSweepGet",
        "getSweep",
        "$response.body#/0/id",
        "The oldest sweep.",
    ),
    (
        "FirstSweepCases",
        "listSweepCases",
        "$response.body#/0/id",
        "The oldest sweep's cases.",
    ),
    (
        "FirstSweepParquet",
        "getSweepParquet",
        "$response.body#/0/id",
        "The oldest sweep's cases table.",
    ),
    (
        "FirstCaseGet",
        "getCase",
        "$response.body#/0/id",
        "The first case of the list.",
    ),
    (
        "CaseCracks",
        "getCaseCracks",
        "$response.body#/id",
        "Its main cracks.",
    ),
    (
        "CaseSnapshot",
        "getCaseSnapshot",
        "$response.body#/id",
        "Its final snapshot.",
    ),
    (
        "CaseImage",
        "getCaseImage",
        "$response.body#/id",
        "Its final picture.",
    ),
    (
        "CaseMicrocracks",
        "getCaseMicrocracks",
        "$response.body#/id",
        "Its broken bonds.",
    ),
    (
        "CaseTimeseries",
        "getCaseTimeseries",
        "$response.body#/id",
        "Its time series.",
    ),
    (
        "CaseCancel",
        "cancelCase",
        "$response.body#/id",
        "Cancel it.",
    ),
    (
        "CalibrationGet",
        "getCalibration",
        "$response.body#/id",
        "The calibration answered.",
    ),
    (
        "CalibrationCancel",
        "cancelCalibration",
        "$response.body#/id",
        "Cancel it.",
    ),
    (
        "FirstCalibrationGet",
        "getCalibration",
        "$response.body#/0/id",
        "The newest calibration.",
    ),
];

/// The responses that carry links: (operation, status, the links).
const RESPONSE_LINKS: &[(&str, &str, &[&str])] = &[
    (
        "createSweep",
        "201",
        &[
            "SweepGet",
            "SweepCases",
            "SweepParquet",
            "SweepSensitivity",
            "SweepTarget",
            "SweepCancel",
            "SweepRetry",
        ],
    ),
    (
        "listSweeps",
        "200",
        &[
            "FirstSweepGet",
            "FirstSweepCases",
            "FirstSweepParquet",
            "FirstSweepSensitivity",
            "FirstSweepSensitivityParquet",
        ],
    ),
    ("listSweepCases", "200", &["FirstCaseGet"]),
    (
        "getCase",
        "200",
        &[
            "CaseCracks",
            "CaseSnapshot",
            "CaseImage",
            "CaseMicrocracks",
            "CaseTimeseries",
            "CaseCancel",
        ],
    ),
    (
        "createCalibration",
        "201",
        &["CalibrationGet", "CalibrationCancel"],
    ),
    ("listCalibrations", "200", &["FirstCalibrationGet"]),
];

/// Adds to the serialised document what utoipa 5 cannot hold (see the module's doc).
fn complete(doc: &mut Value) {
    doc["info"]["summary"] = json!("Parameter studies of soil desiccation cracking (2D DEM).");
    drop_number_formats(doc);
    unwrap_descriptions(doc);

    let shared: Vec<(&str, Value)> = shared_parameters()
        .into_iter()
        .map(|(name, p)| (name, to_json(&p)))
        .collect();
    let links: Map<String, Value> = LINKS
        .iter()
        .map(|(name, op, id, why)| {
            let link = json!({"operationId": op, "parameters": {"id": id}, "description": why});
            (name.to_string(), link)
        })
        .collect();
    for item in doc["paths"].as_object_mut().expect("paths").values_mut() {
        for op in item.as_object_mut().expect("a path item").values_mut() {
            if let Some(Value::Array(params)) = op.get_mut("parameters") {
                for p in params.iter_mut() {
                    if let Some((name, _)) = shared.iter().find(|(_, s)| s == p) {
                        *p = json!({"$ref": format!("#/components/parameters/{name}")});
                    }
                }
            }
            let op_id = op["operationId"].as_str().unwrap_or_default().to_string();
            for (_, status, names) in RESPONSE_LINKS.iter().filter(|(o, ..)| *o == op_id) {
                let response = &mut op["responses"][*status];
                for name in *names {
                    let target = &links[*name]["operationId"];
                    response["links"][target.as_str().expect("an operation id")] =
                        json!({"$ref": format!("#/components/links/{name}")});
                }
            }
        }
    }
    let components = &mut doc["components"];
    components["parameters"] = Value::Object(
        shared
            .into_iter()
            .map(|(name, p)| (name.to_string(), p))
            .collect(),
    );
    components["links"] = Value::Object(links);
}

fn to_json(v: &impl serde::Serialize) -> Value {
    serde_json::to_value(v).expect("an OpenAPI object serialises")
}

/// Removes `format` where utoipa derived it from a Rust number type.
fn drop_number_formats(v: &mut Value) {
    const WIDTHS: [&str; 10] = [
        "int8", "int16", "int32", "int64", "uint8", "uint16", "uint32", "uint64", "float", "double",
    ];
    match v {
        Value::Object(m) => {
            if m.get("format")
                .and_then(Value::as_str)
                .is_some_and(|f| WIDTHS.contains(&f))
            {
                m.remove("format");
            }
            m.values_mut().for_each(drop_number_formats);
        }
        Value::Array(a) => a.iter_mut().for_each(drop_number_formats),
        _ => {}
    }
}

/// Joins the lines of every description's paragraphs (doc comments are wrapped at 100
/// columns; a line break inside a Markdown paragraph is a space).
fn unwrap_descriptions(v: &mut Value) {
    match v {
        Value::Object(m) => {
            if let Some(Value::String(d)) = m.get_mut("description") {
                *d = d
                    .split("\n\n")
                    .map(|p| p.replace('\n', " "))
                    .collect::<Vec<_>>()
                    .join("\n\n");
            }
            m.values_mut().for_each(unwrap_descriptions);
        }
        Value::Array(a) => a.iter_mut().for_each(unwrap_descriptions),
        _ => {}
    }
}

#[cfg(test)]
mod tests {
    use std::collections::BTreeSet;

    use serde_json::Value;

    use super::document;

    const METHODS: [&str; 7] = ["get", "post", "put", "delete", "patch", "head", "options"];

    fn doc() -> Value {
        serde_json::from_str(document()).expect("the document is JSON")
    }

    /// The document's operations are the router's: both come from the `routes!` calls, so
    /// this pins the list a change of the API must update on purpose.
    #[test]
    fn the_documented_operations_are_the_api() {
        let doc = doc();
        let mut documented = BTreeSet::new();
        for (path, item) in doc["paths"].as_object().unwrap() {
            for m in item.as_object().unwrap().keys() {
                assert!(METHODS.contains(&m.as_str()), "{path}: {m}");
                documented.insert(format!("{} {path}", m.to_uppercase()));
            }
        }
        let expected: BTreeSet<String> = [
            "POST /api/sweeps",
            "GET /api/sweeps",
            "GET /api/sweeps/{id}",
            "GET /api/sweeps/{id}/cases",
            "GET /api/sweeps/{id}/results.parquet",
            "GET /api/sweeps/{id}/sensitivity",
            "GET /api/sweeps/{id}/sensitivity.parquet",
            "GET /api/sweeps/{id}/target",
            "POST /api/sweeps/{id}/cancel",
            "POST /api/sweeps/{id}/retry-failed",
            "GET /api/cases/{id}",
            "GET /api/cases/{id}/cracks",
            "GET /api/cases/{id}/snapshot",
            "GET /api/cases/{id}/image.png",
            "GET /api/cases/{id}/microcracks",
            "GET /api/cases/{id}/timeseries",
            "GET /api/cases/{id}/start-state",
            "POST /api/cases/{id}/cancel",
            "POST /api/calibrations",
            "GET /api/calibrations",
            "GET /api/calibrations/{id}",
            "GET /api/calibrations/{id}/plot.png",
            "POST /api/calibrations/{id}/cancel",
            "GET /api/health",
            "GET /api/metrics",
            "GET /api/events",
            "GET /api/openapi.json",
        ]
        .into_iter()
        .map(String::from)
        .collect();
        assert_eq!(documented, expected);
    }

    #[test]
    fn the_document_is_openapi_3_1_and_its_refs_resolve() {
        let doc = doc();
        assert!(doc["openapi"].as_str().unwrap().starts_with("3.1"));
        fn refs(v: &Value, out: &mut Vec<String>) {
            match v {
                Value::Object(m) => {
                    if let Some(Value::String(r)) = m.get("$ref") {
                        out.push(r.clone());
                    }
                    m.values().for_each(|x| refs(x, out));
                }
                Value::Array(a) => a.iter().for_each(|x| refs(x, out)),
                _ => {}
            }
        }
        let mut all = Vec::new();
        refs(&doc, &mut all);
        assert!(!all.is_empty());
        for r in all {
            let pointer = r.strip_prefix('#').expect("local refs only");
            assert!(doc.pointer(pointer).is_some(), "dangling $ref {r}");
        }
        // Every path parameter is declared, and every link names an operation.
        let mut operations = BTreeSet::new();
        for (path, item) in doc["paths"].as_object().unwrap() {
            for (m, op) in item.as_object().unwrap() {
                operations.insert(op["operationId"].as_str().unwrap().to_string());
                let declared: Vec<String> = op["parameters"]
                    .as_array()
                    .map(|ps| {
                        ps.iter()
                            .map(|p| match p.get("$ref").and_then(Value::as_str) {
                                Some(r) => doc.pointer(&r[1..]).unwrap().clone(),
                                None => p.clone(),
                            })
                            .filter(|p| p["in"] == "path")
                            .map(|p| p["name"].as_str().unwrap().to_string())
                            .collect()
                    })
                    .unwrap_or_default();
                for seg in path.split('/').filter(|s| s.starts_with('{')) {
                    let name = seg.trim_matches(|c| c == '{' || c == '}');
                    assert!(
                        declared.iter().any(|d| d == name),
                        "{m} {path}: {name} undeclared"
                    );
                }
            }
        }
        for (name, link) in doc["components"]["links"].as_object().unwrap() {
            let op = link["operationId"].as_str().unwrap();
            assert!(operations.contains(op), "link {name}: no operation {op}");
        }
    }
}
