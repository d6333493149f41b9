//! The recording's form of the wire types, as Foxglove reads JSON: its JSON-schema parser
//! turns a schema into message definitions and accepts only objects with `properties`,
//! each property of one `type` (`boolean`, `string`, `number`, `integer`, `object`, or an
//! `array` of one of the others: no arrays of arrays), and `oneOf` only of numeric `const`s.
//! A field that may be absent is not `required`, and absent rather than null.
//!
//! [`schema`] rewrites a generated schema to those rules and [`message`] the messages to
//! match: nulls dropped, and a list of points (`[[x, y], ...]`, `[[x, y, z], ...]`) written
//! as objects (`[{"x", "y"}, ...]`). [`wire`] undoes the points for the dashboard when a
//! recording is replayed.

pub mod frames;
pub mod msgs;
pub mod scene;
pub mod sensing;

use memchr::memmem::Finder;
use serde_json::{json, Map, Value};
use std::borrow::Cow;
use std::sync::LazyLock;

/// The axes a point of 2 or 3 numbers is written with.
const AXES: [&str; 3] = ["x", "y", "z"];

/// `s` rewritten to Foxglove's rules (see the module).
pub fn schema(s: &Value) -> Value {
    let out = node(s).0;
    match out.as_object() {
        // The root is a message: an object.
        Some(o) if out.get("type") != Some(&json!("object")) => object_of(Map::new(), o),
        _ => out,
    }
}

/// A schema node rewritten, and whether it allowed null (then the field is optional).
fn node(s: &Value) -> (Value, bool) {
    let Some(o) = s.as_object() else {
        // `true`: anything (null too).
        return (object_of(Map::new(), &Map::new()), true);
    };
    let mut nullable = false;
    for key in ["anyOf", "oneOf"] {
        if let Some(Value::Array(alts)) = o.get(key) {
            let mut kept = Vec::new();
            for a in alts {
                if a.get("type") == Some(&json!("null")) {
                    nullable = true;
                    continue;
                }
                let (a, n) = node(a);
                nullable |= n;
                kept.push(a);
            }
            let mut merged = alternatives(kept);
            if let (Some(m), Some(d)) = (merged.as_object_mut(), o.get("description")) {
                m.insert("description".into(), d.clone());
            }
            if let (Some(m), Some(t)) = (merged.as_object_mut(), o.get("title")) {
                m.insert("title".into(), t.clone());
            }
            return (merged, nullable);
        }
    }
    let mut o = o.clone();
    match o.get("type").cloned() {
        Some(Value::Array(types)) => {
            let rest: Vec<Value> = types.into_iter().filter(|t| t != &json!("null")).collect();
            nullable = true;
            o.insert(
                "type".into(),
                rest.into_iter().next().unwrap_or(json!("object")),
            );
        }
        None => {
            let kind = match o.get("const").or(o.get("enum").and_then(|e| e.get(0))) {
                Some(Value::String(_)) => "string",
                Some(Value::Bool(_)) => "boolean",
                Some(Value::Number(n)) if n.is_f64() => "number",
                Some(Value::Number(_)) => "integer",
                // Anything, null too: the robot's own `imu` and `battery` (objects).
                _ => return (object_of(Map::new(), &o), true),
            };
            o.insert("type".into(), kind.into());
        }
        Some(_) => {}
    }
    match o.get("type").and_then(Value::as_str) {
        Some("object") => {
            let props = o
                .get("properties")
                .and_then(Value::as_object)
                .cloned()
                .unwrap_or_default();
            return (object_of(props, &o), nullable);
        }
        Some("array") => {
            let items = o.get("items").cloned().unwrap_or(Value::Bool(true));
            let items = match point_axes(&items) {
                Some(n) => point(n),
                None => node(&items).0,
            };
            o.insert("items".into(), items);
        }
        _ => {}
    }
    (Value::Object(o), nullable)
}

/// An object schema with `props` rewritten, and the rest of `base` (its description); a
/// property that may be null is not required.
fn object_of(props: Map<String, Value>, base: &Map<String, Value>) -> Value {
    let required: Vec<Value> = base
        .get("required")
        .and_then(Value::as_array)
        .cloned()
        .unwrap_or_default();
    let mut optional = Vec::new();
    let mut properties = Map::new();
    for (k, p) in &props {
        let (p, nullable) = node(p);
        if nullable {
            optional.push(Value::String(k.clone()));
        }
        properties.insert(k.clone(), p);
    }
    let mut out = base.clone();
    out.remove("anyOf");
    out.remove("oneOf");
    out.insert("type".into(), "object".into());
    out.insert("properties".into(), Value::Object(properties));
    out.insert(
        "required".into(),
        Value::Array(
            required
                .into_iter()
                .filter(|r| !optional.contains(r) && props.contains_key(r.as_str().unwrap_or("")))
                .collect(),
        ),
    );
    Value::Object(out)
}

/// One schema for alternatives that are each already rewritten: strings become one string
/// enum; objects (a tagged enum's variants) one object with every variant's properties,
/// required where every variant requires them.
fn alternatives(alts: Vec<Value>) -> Value {
    if alts.len() == 1 {
        return alts.into_iter().next().unwrap_or(Value::Null);
    }
    let kind = |a: &Value| a.get("type").and_then(Value::as_str).map(str::to_owned);
    let first = alts.first().and_then(kind);
    if alts.iter().all(|a| a.get("type") == Some(&json!("string"))) {
        let mut values = Vec::new();
        for a in &alts {
            for v in a.get("const").into_iter().chain(
                a.get("enum")
                    .and_then(Value::as_array)
                    .into_iter()
                    .flatten(),
            ) {
                if !values.contains(v) {
                    values.push(v.clone());
                }
            }
        }
        return json!({"type": "string", "enum": values});
    }
    if first.as_deref() == Some("object") && alts.iter().all(|a| kind(a) == first) {
        let mut props = Map::new();
        let mut required: Option<Vec<Value>> = None;
        for a in &alts {
            for (k, p) in a["properties"].as_object().into_iter().flatten() {
                match props.get_mut(k) {
                    // The tag: a constant in each variant, one of them in all.
                    Some(Value::Object(have)) if p.get("const").is_some() => {
                        let mut values: Vec<Value> = have
                            .remove("const")
                            .into_iter()
                            .chain(
                                have.remove("enum")
                                    .and_then(|e| e.as_array().cloned())
                                    .into_iter()
                                    .flatten(),
                            )
                            .collect();
                        if let Some(c) = p.get("const") {
                            if !values.contains(c) {
                                values.push(c.clone());
                            }
                        }
                        have.insert("enum".into(), Value::Array(values));
                    }
                    Some(_) => {}
                    None => {
                        props.insert(k.clone(), p.clone());
                    }
                }
            }
            let req = a["required"].as_array().cloned().unwrap_or_default();
            required = Some(match required {
                None => req,
                Some(have) => have.into_iter().filter(|r| req.contains(r)).collect(),
            });
        }
        return json!({"type": "object", "properties": props, "required": required.unwrap_or_default()});
    }
    alts.into_iter().next().unwrap_or(Value::Null)
}

/// How many numbers an array-of-numbers schema of fixed length 2 or 3 holds (a point).
fn point_axes(items: &Value) -> Option<usize> {
    let n = items.get("minItems")?.as_u64()?;
    let numeric = matches!(
        items
            .get("items")
            .and_then(|i| i.get("type"))
            .and_then(Value::as_str),
        Some("number" | "integer")
    );
    (items.get("type")? == "array"
        && items.get("maxItems")?.as_u64()? == n
        && numeric
        && (2..=3).contains(&n))
    .then_some(n as usize)
}

/// The schema of a point written as an object.
fn point(n: usize) -> Value {
    let props: Map<String, Value> = AXES[..n]
        .iter()
        .map(|a| (a.to_string(), json!({"type": "number"})))
        .collect();
    json!({"type": "object", "properties": props, "required": AXES[..n]})
}

/// A message in its recorded form: nulls dropped, lists of points written as objects.
pub fn message(v: Value) -> Value {
    match v {
        Value::Object(o) => Value::Object(
            o.into_iter()
                .filter(|(_, x)| !x.is_null())
                .map(|(k, x)| (k, message(x)))
                .collect(),
        ),
        Value::Array(a) if !a.is_empty() && a.iter().all(is_point) => Value::Array(
            a.into_iter()
                .map(|p| {
                    let p = p.as_array().cloned().unwrap_or_default();
                    Value::Object(AXES.iter().map(|k| k.to_string()).zip(p).collect())
                })
                .collect(),
        ),
        Value::Array(a) => Value::Array(a.into_iter().map(message).collect()),
        x => x,
    }
}

/// [`message`] of serde_json's compact text, as bytes: the nulls are cut out of the text
/// between its strings, without building the value (the recorder does this for every
/// message); only a message with a list of points (`[[`) is rewritten as a value. Text
/// that is not compact JSON comes back as it was.
pub fn message_text(json: &[u8]) -> Cow<'_, [u8]> {
    static POINTS: LazyLock<Finder<'static>> = LazyLock::new(|| Finder::new(b"[["));
    if POINTS.find(json).is_some() {
        return serde_json::from_slice(json)
            .map(message)
            .and_then(|v| serde_json::to_vec(&v))
            .map_or(Cow::Borrowed(json), Cow::Owned);
    }
    if NULL.find(json).is_none() {
        return Cow::Borrowed(json);
    }
    strip_nulls(json).map_or(Cow::Borrowed(json), Cow::Owned)
}

/// A null member's value, as serde_json writes it.
static NULL: LazyLock<Finder<'static>> = LazyLock::new(|| Finder::new(b":null"));

/// Compact JSON without its null object members: outside strings, `"key":null` is a
/// member (with its comma before it, or after it when it is an object's first).
fn strip_nulls(s: &[u8]) -> Option<Vec<u8>> {
    let mut out = Vec::with_capacity(s.len());
    // `s[..copied]` is dealt with; the latest string (the key before a `:`) began at `key`.
    let (mut copied, mut at, mut key) = (0, 0, None);
    loop {
        let quote = memchr::memchr(b'"', &s[at..]).map(|k| at + k);
        let outside = &s[at..quote.unwrap_or(s.len())];
        for k in NULL.find_iter(outside) {
            let end = at + k + 5;
            if !matches!(s.get(end), Some(b',' | b'}')) {
                continue;
            }
            let key: usize = key?;
            let before = key.checked_sub(1)?;
            if s[before] == b',' && copied <= before {
                out.extend_from_slice(&s[copied..before]);
                copied = end;
            } else if matches!(s[before], b'{' | b',') {
                // An object's first member (or the first since a cut that took its comma).
                out.extend_from_slice(s.get(copied..key)?);
                copied = if s[end] == b',' { end + 1 } else { end };
            } else {
                return None;
            }
        }
        let Some(q) = quote else { break };
        key = Some(q);
        at = q + 1;
        loop {
            at += memchr::memchr2(b'"', b'\\', s.get(at..)?)?;
            if s[at] == b'"' {
                at += 1;
                break;
            }
            at += 2;
        }
    }
    out.extend_from_slice(s.get(copied..)?);
    Some(out)
}

fn is_point(p: &Value) -> bool {
    p.as_array()
        .is_some_and(|p| (2..=3).contains(&p.len()) && p.iter().all(Value::is_number))
}

/// A recorded message back in the dashboard's form: lists of points as arrays again
/// (absent fields stay absent: the dashboard reads them as null).
pub fn wire(v: Value) -> Value {
    let as_point = |p: &Value| -> Option<Value> {
        let o = p.as_object()?;
        let n = o.len();
        ((2..=3).contains(&n)
            && AXES[..n]
                .iter()
                .all(|a| o.get(*a).is_some_and(Value::is_number)))
        .then(|| Value::Array(AXES[..n].iter().map(|a| o[*a].clone()).collect()))
    };
    match v {
        Value::Object(o) => Value::Object(o.into_iter().map(|(k, x)| (k, wire(x))).collect()),
        Value::Array(a) if !a.is_empty() && a.iter().all(|p| as_point(p).is_some()) => {
            Value::Array(a.iter().filter_map(as_point).collect())
        }
        Value::Array(a) => Value::Array(a.into_iter().map(wire).collect()),
        x => x,
    }
}

/// Whether Foxglove's JSON-schema parser accepts `s` as a message's schema, by its rules
/// (see the module): `Err` names the first field it would refuse and why.
pub fn check(s: &Value) -> Result<(), String> {
    check_object(s, "")
}

fn check_object(s: &Value, path: &str) -> Result<(), String> {
    if s.get("type") != Some(&json!("object")) {
        return Err(format!(
            "{path}: \"type\" is {}, not \"object\"",
            s.get("type").unwrap_or(&Value::Null)
        ));
    }
    let Some(props) = s.get("properties").and_then(Value::as_object) else {
        return Err(format!("{path}: an object without \"properties\""));
    };
    for (name, f) in props {
        let at = format!("{path}.{name}");
        if let Some(alts) = f.get("oneOf") {
            let numeric = alts.as_array().is_some_and(|a| {
                a.iter()
                    .all(|a| a.get("const").is_some_and(Value::is_number))
            });
            if !numeric {
                return Err(format!("{at}: oneOf alternatives must be numeric consts"));
            }
            continue;
        }
        match f.get("type").and_then(Value::as_str) {
            Some("boolean" | "number" | "integer") => {}
            Some("string") => match f.get("contentEncoding") {
                None => {}
                Some(e) if e == "base64" => {}
                Some(e) => return Err(format!("{at}: contentEncoding {e}")),
            },
            Some("object") => check_object(f, &at)?,
            Some("array") => {
                let items = f.get("items").unwrap_or(&Value::Null);
                match items.get("type").and_then(Value::as_str) {
                    Some("boolean" | "number" | "integer") => {}
                    Some("string") if items.get("contentEncoding").is_none() => {}
                    Some("object") => check_object(items, &format!("{at}[]"))?,
                    _ => {
                        return Err(format!(
                            "{at}: array items of type {}",
                            items.get("type").unwrap_or(&Value::Null)
                        ))
                    }
                }
            }
            _ => {
                return Err(format!(
                    "{at}: type {}",
                    f.get("type").unwrap_or(&Value::Null)
                ))
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests;
