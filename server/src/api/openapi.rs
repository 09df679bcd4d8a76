//! `GET /api/openapi.json`: the OpenAPI 3.1 document of the API.
//!
//! The document is maintained by hand in `openapi.json` next to this file and embedded at
//! build time. It cannot drift from the router unnoticed: a unit test here reads the
//! `.route(...)` and `.nest(...)` calls of every file of `src/api/` and checks that the
//! routes and methods registered are exactly the document's, and the end-to-end tests call
//! every documented operation on a running server. A new route needs its entry in the
//! document.

use axum::Router;
use axum::http::header;
use axum::response::IntoResponse;
use axum::routing::get;

use super::AppState;

/// The document, as served.
pub const DOCUMENT: &str = include_str!("openapi.json");

pub fn router() -> Router<AppState> {
    Router::new().route("/", get(document))
}

async fn document() -> impl IntoResponse {
    ([(header::CONTENT_TYPE, "application/json")], DOCUMENT)
}

#[cfg(test)]
mod tests {
    use std::collections::{BTreeMap, BTreeSet};
    use std::path::Path;

    use serde_json::Value;

    use super::DOCUMENT;

    const METHODS: [&str; 7] = ["get", "post", "put", "delete", "patch", "head", "options"];

    /// The text inside the parentheses opening at `open` (balanced; string literals of the
    /// router code hold no parentheses).
    fn inside(s: &str, open: usize) -> &str {
        let mut depth = 0;
        for (i, c) in s[open..].char_indices() {
            match c {
                '(' => depth += 1,
                ')' => {
                    depth -= 1;
                    if depth == 0 {
                        return &s[open + 1..open + i];
                    }
                }
                _ => {}
            }
        }
        panic!("unbalanced parentheses")
    }

    /// `(first string literal, the rest)` of each `.call(...)` in `src`.
    fn calls<'a>(src: &'a str, call: &str) -> Vec<(String, &'a str)> {
        let pat = format!(".{call}(");
        src.match_indices(&pat)
            .map(|(at, _)| {
                let args = inside(src, at + pat.len() - 1);
                let q1 = args.find('"').expect("a path literal");
                let q2 = q1 + 1 + args[q1 + 1..].find('"').expect("a closed literal");
                (args[q1 + 1..q2].to_string(), &args[q2 + 1..])
            })
            .collect()
    }

    /// Method names called in a method router expression: `post(create).get(list)`.
    fn methods(expr: &str) -> Vec<String> {
        let mut out = Vec::new();
        let mut depth = 0;
        let b = expr.as_bytes();
        for (i, &c) in b.iter().enumerate() {
            match c {
                b'(' => {
                    if depth == 0 {
                        let start = expr[..i]
                            .rfind(|ch: char| !(ch.is_ascii_alphanumeric() || ch == '_'))
                            .map_or(0, |p| p + 1);
                        out.push(expr[start..i].to_string());
                    }
                    depth += 1;
                }
                b')' => depth -= 1,
                _ => {}
            }
        }
        out
    }

    /// Every (path, method) the router source registers; catch-all `any(...)` routes skipped.
    fn registered() -> BTreeSet<(String, String)> {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("src/api");
        // The code without comment lines, and without its tests.
        let read = |name: &str| {
            let src = std::fs::read_to_string(dir.join(name)).unwrap();
            let src = src.split("#[cfg(test)]").next().unwrap().to_string();
            src.lines()
                .filter(|l| !l.trim_start().starts_with("//"))
                .collect::<Vec<_>>()
                .join("\n")
        };
        let root = read("mod.rs");
        let prefixes: BTreeMap<String, String> = calls(&root, "nest")
            .into_iter()
            .map(|(prefix, rest)| {
                let module = rest.trim_start_matches(',').trim();
                let module = module.split("::").next().unwrap().trim().to_string();
                (format!("{module}.rs"), prefix)
            })
            .collect();
        let mut out = BTreeSet::new();
        let mut files: Vec<String> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().to_string())
            .filter(|n| n.ends_with(".rs"))
            .collect();
        files.sort();
        for file in files {
            let src = read(&file);
            let src = src.as_str();
            let prefix = if file == "mod.rs" {
                String::new()
            } else {
                let routes = calls(src, "route");
                if routes.is_empty() {
                    continue;
                }
                prefixes
                    .get(&file)
                    .unwrap_or_else(|| panic!("{file} has routes but is not nested in mod.rs"))
                    .clone()
            };
            for (path, expr) in calls(src, "route") {
                let full = match path.as_str() {
                    "/" if !prefix.is_empty() => prefix.clone(),
                    _ => format!("{prefix}{path}"),
                };
                for m in methods(expr) {
                    if m == "any" {
                        continue;
                    }
                    assert!(METHODS.contains(&m.as_str()), "{file}: {full}: `{m}`?");
                    out.insert((full.clone(), m));
                }
            }
        }
        out
    }

    fn documented() -> BTreeSet<(String, String)> {
        let doc: Value = serde_json::from_str(DOCUMENT).expect("openapi.json is JSON");
        let mut out = BTreeSet::new();
        for (path, item) in doc["paths"].as_object().unwrap() {
            for m in item.as_object().unwrap().keys() {
                if METHODS.contains(&m.as_str()) {
                    out.insert((path.clone(), m.clone()));
                }
            }
        }
        out
    }

    #[test]
    fn the_document_is_openapi_3_1_and_its_refs_resolve() {
        let doc: Value = serde_json::from_str(DOCUMENT).unwrap();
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
        // Every path parameter is declared.
        for (path, item) in doc["paths"].as_object().unwrap() {
            for (m, op) in item.as_object().unwrap() {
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
    }

    #[test]
    fn every_registered_route_is_documented_and_vice_versa() {
        let (reg, doc) = (registered(), documented());
        assert!(
            reg.contains(&("/api/sweeps".into(), "post".into())),
            "{reg:?}"
        );
        let undocumented: Vec<_> = reg.difference(&doc).collect();
        let unrouted: Vec<_> = doc.difference(&reg).collect();
        assert!(
            undocumented.is_empty() && unrouted.is_empty(),
            "routes missing from src/api/openapi.json: {undocumented:?}; \
             documented but not routed: {unrouted:?}"
        );
    }
}
