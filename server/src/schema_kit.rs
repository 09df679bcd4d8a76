//! Small builders of OpenAPI schemas (utoipa's), shared by the API's hand-written schemas
//! and by the types whose derived schemas need a field described by hand.
//!
//! utoipa 5's `Object` has no field for JSON Schema's `const`, `if`/`then`/`else`, nor an
//! `allOf` beside `properties`: [`keyword`] puts them into the object's extensions map, which
//! utoipa writes flat into the object.

use serde_json::Value;
use utoipa::openapi::extensions::Extensions;
use utoipa::openapi::schema::{ArrayBuilder, Object, ObjectBuilder, Schema, SchemaType, Type};
use utoipa::openapi::{Ref, RefOr};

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
pub fn array(items: impl Into<RefOr<Schema>>) -> ArrayBuilder {
    let items: RefOr<Schema> = items.into();
    ArrayBuilder::new().items(items)
}

/// A percent water content: above 0, below 100.
pub fn water_content() -> ObjectBuilder {
    of(Type::Number)
        .exclusive_minimum(Some(0))
        .exclusive_maximum(Some(100))
}

/// A `u32` field of a spec.
pub fn count(minimum: u32) -> ObjectBuilder {
    or_null(Type::Integer)
        .minimum(Some(minimum))
        .maximum(Some(u32::MAX))
}

/// A `u64` seed.
pub fn seed() -> ObjectBuilder {
    of(Type::Integer)
        .minimum(Some(0))
        .maximum(Some(u64::MAX as usize))
}

/// The properties of the object schema `T` that take integers (alone, or null), and those
/// that take arrays of integers: what a request's parser turns from `2.0` into `2`, since
/// JSON Schema's integers include `2.0` and serde's do not.
pub fn integer_fields<T: utoipa::PartialSchema>() -> (Vec<String>, Vec<String>) {
    let schema = serde_json::to_value(T::schema()).expect("a schema serialises");
    let is_integer = |s: &Value| match &s["type"] {
        Value::String(t) => t == "integer",
        Value::Array(ts) => ts.iter().any(|t| t == "integer"),
        _ => false,
    };
    let (mut scalars, mut arrays) = (Vec::new(), Vec::new());
    if let Some(props) = schema["properties"].as_object() {
        for (name, p) in props {
            if is_integer(p) {
                scalars.push(name.clone());
            } else if p["type"] == "array" && is_integer(&p["items"]) {
                arrays.push(name.clone());
            }
        }
    }
    (scalars, arrays)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_integer_fields_are_read_off_the_derived_schemas() {
        let (scalars, arrays) = integer_fields::<crate::sweep::SweepSpec>();
        let want = [
            "budget",
            "design_seed",
            "levels",
            "lhs_seed",
            "max_attempts",
            "n",
            "priority",
            "replicates",
            "trajectories",
        ];
        assert_eq!(scalars, want);
        assert!(arrays.is_empty());
        let (scalars, arrays) = integer_fields::<crate::calibration::CalibrationSpec>();
        assert_eq!(
            (scalars, arrays),
            (
                vec!["max_iterations".to_string()],
                vec!["seeds".to_string()]
            )
        );
    }
}
