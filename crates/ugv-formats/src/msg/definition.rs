//! Message definitions (ROS1 and ROS2 `.msg` text, ROS2 IDL) parsed into a registry of
//! schemas keyed by normalised `pkg/Type` names.

use std::collections::{BTreeMap, HashMap};

use crate::error::{Error, Result};
use crate::types::DefinitionFormat;

/// Deepest nesting of message types accepted; real messages stay far below, and the limit
/// keeps recursive decoding of hostile definitions off the end of the stack.
pub const MAX_NESTING: usize = 64;

/// A built-in field type: what the wire format knows without a sub-definition.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Primitive {
    /// `bool`, one byte.
    Bool,
    /// `byte`: int8 in ROS1, an unsigned octet in ROS2.
    Byte,
    /// `char`: uint8.
    Char,
    /// `int8`.
    Int8,
    /// `uint8`.
    UInt8,
    /// `int16`.
    Int16,
    /// `uint16`.
    UInt16,
    /// `int32`.
    Int32,
    /// `uint32`.
    UInt32,
    /// `int64`.
    Int64,
    /// `uint64`.
    UInt64,
    /// `float32`.
    Float32,
    /// `float64`.
    Float64,
    /// `string` (UTF-8).
    String,
    /// `wstring` (ROS2 only).
    WString,
    /// ROS1 `time` or ROS2 `builtin_interfaces/Time`.
    Time,
    /// ROS1 `duration` or ROS2 `builtin_interfaces/Duration`.
    Duration,
}

impl Primitive {
    /// The primitive a type name denotes (`float64`, `time`, `builtin_interfaces/msg/Time`, ...).
    pub fn from_name(name: &str) -> Option<Primitive> {
        Some(match name {
            "bool" => Primitive::Bool,
            "byte" => Primitive::Byte,
            "char" => Primitive::Char,
            "int8" => Primitive::Int8,
            "uint8" => Primitive::UInt8,
            "int16" => Primitive::Int16,
            "uint16" => Primitive::UInt16,
            "int32" => Primitive::Int32,
            "uint32" => Primitive::UInt32,
            "int64" => Primitive::Int64,
            "uint64" => Primitive::UInt64,
            "float32" => Primitive::Float32,
            "float64" => Primitive::Float64,
            "string" => Primitive::String,
            "wstring" => Primitive::WString,
            "time" | "builtin_interfaces/Time" | "builtin_interfaces/msg/Time" => Primitive::Time,
            "duration" | "builtin_interfaces/Duration" | "builtin_interfaces/msg/Duration" => {
                Primitive::Duration
            }
            _ => return None,
        })
    }

    /// Canonical spelling, as a ROS2 `.msg` file would write it.
    pub fn name(self) -> &'static str {
        match self {
            Primitive::Bool => "bool",
            Primitive::Byte => "byte",
            Primitive::Char => "char",
            Primitive::Int8 => "int8",
            Primitive::UInt8 => "uint8",
            Primitive::Int16 => "int16",
            Primitive::UInt16 => "uint16",
            Primitive::Int32 => "int32",
            Primitive::UInt32 => "uint32",
            Primitive::Int64 => "int64",
            Primitive::UInt64 => "uint64",
            Primitive::Float32 => "float32",
            Primitive::Float64 => "float64",
            Primitive::String => "string",
            Primitive::WString => "wstring",
            Primitive::Time => "builtin_interfaces/Time",
            Primitive::Duration => "builtin_interfaces/Duration",
        }
    }
}

/// What a field holds: a primitive or another message.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub enum FieldType {
    /// A built-in type.
    Primitive(Primitive),
    /// A nested message, by normalised `pkg/Type` name.
    Message(String),
}

/// Whether a field is a scalar or an array, and of which kind.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ArrayKind {
    /// One value.
    Scalar,
    /// `T[N]`: exactly N values, no count on the wire.
    Fixed(usize),
    /// `T[]`: a count, then the values.
    Dynamic,
    /// `T[<=N]`: serialized like `T[]`; the bound is informative.
    Bounded(usize),
}

/// One serialized field of a message.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Field {
    /// Field name.
    pub name: String,
    /// Resolved element type.
    pub ty: FieldType,
    /// Scalar or array shape.
    pub array: ArrayKind,
    /// `string<=N` bound, informative only.
    pub string_bound: Option<usize>,
    /// Base type exactly as written (`Header`, `byte`, `time`), kept for ROS1 md5 sums.
    pub spelled: String,
}

/// A constant declared by a message; constants are not serialized.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Constant {
    /// Constant name.
    pub name: String,
    /// Type as written (`int32`, `string`).
    pub type_name: String,
    /// Value text as written, trimmed.
    pub value: String,
}

/// The fields of one message type, in wire order.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Schema {
    /// Normalised `pkg/Type` name.
    pub name: String,
    /// Serialized fields in order.
    pub fields: Vec<Field>,
    /// Declared constants, in order.
    pub constants: Vec<Constant>,
}

/// A main message type and every type it depends on.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Registry {
    main: String,
    schemas: BTreeMap<String, Schema>,
}

/// Turns `pkg/msg/Type` into `pkg/Type`; other names are returned trimmed.
pub fn normalize_type_name(name: &str) -> String {
    let name = name.trim();
    let mut parts = name.split('/');
    match (parts.next(), parts.next(), parts.next(), parts.next()) {
        (Some(pkg), Some("msg"), Some(ty), None) => format!("{pkg}/{ty}"),
        _ => name.to_string(),
    }
}

/// Parses a definition of `msg_type` in `format` into a registry (shorthand for
/// [`Registry::parse`]).
pub fn parse_definition(msg_type: &str, text: &str, format: DefinitionFormat) -> Result<Registry> {
    Registry::parse(msg_type, text, format)
}

impl Registry {
    /// Parses a concatenated definition: the main type's text first, then each dependency
    /// after a line of `=` and `MSG: pkg/Type` (or, for IDL, `IDL: pkg/msg/Type`).
    /// Dependencies missing from the text are taken from the built-in definitions when
    /// known; every type reachable from the main one must resolve, without cycles.
    pub fn parse(msg_type: &str, text: &str, format: DefinitionFormat) -> Result<Registry> {
        let main = normalize_type_name(msg_type);
        let schemas =
            match format {
                DefinitionFormat::Ros1Msg | DefinitionFormat::Ros2Msg => {
                    parse_msg_sections(&main, text)?
                }
                DefinitionFormat::Ros2Idl => super::idl::parse_idl(&main, text)?,
                DefinitionFormat::None => return Err(definition_error(
                    &main,
                    "the log carries no definition (format `none`); use the built-in definitions",
                )),
            };
        let mut registry = Registry { main, schemas };
        registry.resolve()?;
        Ok(registry)
    }

    /// Builds a registry from already parsed schemas, checking every reference.
    pub fn from_schemas(main: &str, schemas: impl IntoIterator<Item = Schema>) -> Result<Registry> {
        let mut map = BTreeMap::new();
        for s in schemas {
            map.entry(s.name.clone()).or_insert(s);
        }
        let mut registry = Registry {
            main: normalize_type_name(main),
            schemas: map,
        };
        registry.resolve()?;
        Ok(registry)
    }

    /// Normalised name of the main type.
    pub fn main_type(&self) -> &str {
        &self.main
    }

    /// The main type's schema.
    pub fn main(&self) -> &Schema {
        // resolve() guarantees the main schema exists; an empty one keeps this total.
        static EMPTY: Schema = Schema {
            name: String::new(),
            fields: Vec::new(),
            constants: Vec::new(),
        };
        self.schemas.get(&self.main).unwrap_or(&EMPTY)
    }

    /// A schema by name in either spelling (`pkg/Type`, `pkg/msg/Type`).
    pub fn get(&self, name: &str) -> Option<&Schema> {
        self.schemas
            .get(name)
            .or_else(|| self.schemas.get(&normalize_type_name(name)))
    }

    /// Every schema, sorted by name.
    pub fn schemas(&self) -> impl Iterator<Item = &Schema> {
        self.schemas.values()
    }

    /// Replaces (or adds) one schema; used to swap in the ROS1 `std_msgs/Header`.
    pub(crate) fn replace(&mut self, schema: Schema) {
        self.schemas.insert(schema.name.clone(), schema);
    }

    /// Resolves references reachable from the main type: relative names that missed their
    /// package fall back to a unique schema of that short name, then to a built-in
    /// definition; anything else, or a cycle, is an error.
    fn resolve(&mut self) -> Result<()> {
        let mut state: HashMap<String, u8> = HashMap::new();
        let main = self.main.clone();
        if !self.schemas.contains_key(&main) {
            return Err(definition_error(
                &main,
                "the definition text has no section for the main type",
            ));
        }
        self.visit(&main, &main, &mut state, 0)
    }

    fn visit(
        &mut self,
        root: &str,
        name: &str,
        state: &mut HashMap<String, u8>,
        depth: usize,
    ) -> Result<()> {
        const VISITING: u8 = 1;
        const DONE: u8 = 2;
        match state.get(name) {
            Some(&DONE) => return Ok(()),
            Some(_) => {
                return Err(definition_error(
                    root,
                    &format!("`{name}` contains itself; recursive messages cannot be serialized"),
                ))
            }
            None => {}
        }
        if depth > MAX_NESTING {
            return Err(definition_error(
                root,
                &format!("types nest deeper than {MAX_NESTING} levels at `{name}`"),
            ));
        }
        state.insert(name.to_string(), VISITING);
        let refs: Vec<(usize, String, String)> = match self.schemas.get(name) {
            Some(s) => s
                .fields
                .iter()
                .enumerate()
                .filter_map(|(i, f)| match &f.ty {
                    FieldType::Message(t) => Some((i, f.name.clone(), t.clone())),
                    FieldType::Primitive(_) => None,
                })
                .collect(),
            None => Vec::new(),
        };
        for (i, field, target) in refs {
            let resolved = self.find_or_load(&target).ok_or_else(|| {
                definition_error(
                    root,
                    &format!("`{name}` field `{field}` refers to `{target}`, which the definition does not include"),
                )
            })?;
            if resolved != target {
                if let Some(f) = self.schemas.get_mut(name).and_then(|s| s.fields.get_mut(i)) {
                    f.ty = FieldType::Message(resolved.clone());
                }
            }
            self.visit(root, &resolved, state, depth + 1)?;
        }
        state.insert(name.to_string(), DONE);
        Ok(())
    }

    fn find_or_load(&mut self, target: &str) -> Option<String> {
        if self.schemas.contains_key(target) {
            return Some(target.to_string());
        }
        let short = target.rsplit('/').next().unwrap_or(target);
        let mut same_short = self
            .schemas
            .keys()
            .filter(|k| k.rsplit('/').next() == Some(short));
        if let (Some(only), None) = (same_short.next(), same_short.next()) {
            return Some(only.clone());
        }
        let text = super::builtin::own_definition(target)?;
        let schema = parse_msg_body(target, text).ok()?;
        self.schemas.insert(target.to_string(), schema);
        Some(target.to_string())
    }
}

/// The error for a definition problem of `msg_type`.
pub(crate) fn definition_error(msg_type: &str, detail: &str) -> Error {
    Error::Definition {
        msg_type: msg_type.to_string(),
        detail: detail.to_string(),
    }
}

/// Splits concatenated `.msg` text into sections and parses each.
fn parse_msg_sections(main: &str, text: &str) -> Result<BTreeMap<String, Schema>> {
    let mut schemas = BTreeMap::new();
    let mut name = main.to_string();
    let mut body_start = 0usize;
    let mut pos = 0usize;
    let flush = |name: &str, body: &str, schemas: &mut BTreeMap<String, Schema>| -> Result<()> {
        if !schemas.contains_key(name) {
            let schema = parse_msg_body(name, body).map_err(|e| match e {
                Error::Definition { detail, .. } => {
                    definition_error(main, &format!("in `{name}`: {detail}"))
                }
                other => other,
            })?;
            schemas.insert(name.to_string(), schema);
        }
        Ok(())
    };
    for line in text.split_inclusive('\n') {
        let trimmed = line.trim();
        let is_separator = trimmed.len() >= 3 && trimmed.bytes().all(|b| b == b'=');
        if is_separator {
            flush(&name, &text[body_start..pos], &mut schemas)?;
            // Until a `MSG:` line names it, what follows a separator belongs to no type.
            name = String::new();
            body_start = pos + line.len();
        } else if let Some(rest) = trimmed.strip_prefix("MSG:") {
            if !name.is_empty() {
                flush(&name, &text[body_start..pos], &mut schemas)?;
            }
            name = normalize_type_name(rest);
            if name.is_empty() {
                return Err(definition_error(main, "a `MSG:` line names no type"));
            }
            body_start = pos + line.len();
        } else if name.is_empty() && !trimmed.is_empty() && !trimmed.starts_with('#') {
            return Err(definition_error(
                main,
                &format!("expected `MSG: pkg/Type` after a separator line, found `{trimmed}`"),
            ));
        }
        pos += line.len();
    }
    if !name.is_empty() {
        flush(&name, &text[body_start..], &mut schemas)?;
    }
    Ok(schemas)
}

/// Parses the body of one `.msg` section of type `name` (normalised).
pub(crate) fn parse_msg_body(name: &str, body: &str) -> Result<Schema> {
    let pkg = name.rsplit_once('/').map(|(p, _)| p).unwrap_or("");
    let mut schema = Schema {
        name: name.to_string(),
        ..Schema::default()
    };
    for (lineno, line) in body.lines().enumerate() {
        let t = line.trim();
        if t.is_empty() || t.starts_with('#') {
            continue;
        }
        let fail =
            |what: &str| definition_error(name, &format!("line {}: {what}: `{t}`", lineno + 1));
        let (type_tok, rest) = t
            .split_once(|c: char| c.is_ascii_whitespace())
            .ok_or_else(|| fail("expected `type name`"))?;
        let rest = rest.trim_start();
        let name_len = rest
            .find(|c: char| !(c.is_ascii_alphanumeric() || c == '_'))
            .unwrap_or(rest.len());
        let field_name = &rest[..name_len];
        if field_name.is_empty() {
            return Err(fail("expected a field name after the type"));
        }
        let after = rest[name_len..].trim_start();
        if let Some(value) = after.strip_prefix('=') {
            // Constants: ROS1 string constants run to the end of the line, `#` included.
            let value = if type_tok == "string" {
                value.trim()
            } else {
                value.split('#').next().unwrap_or("").trim()
            };
            schema.constants.push(Constant {
                name: field_name.to_string(),
                type_name: type_tok.to_string(),
                value: value.to_string(),
            });
            continue;
        }
        // Anything after the name is a ROS2 default value or a comment; neither is serialized.
        let (base, string_bound, array) = split_type(type_tok).map_err(|e| fail(&e))?;
        let ty = resolve_type(base, pkg).ok_or_else(|| fail("invalid type name"))?;
        schema.fields.push(Field {
            name: field_name.to_string(),
            ty,
            array,
            string_bound,
            spelled: base.to_string(),
        });
    }
    Ok(schema)
}

/// Splits `string<=10[<=5]` into base `string`, string bound 10 and array kind.
fn split_type(tok: &str) -> std::result::Result<(&str, Option<usize>, ArrayKind), String> {
    let (base, array) = match tok.find('[') {
        Some(i) => {
            let inner = tok[i + 1..]
                .strip_suffix(']')
                .ok_or_else(|| "unclosed `[` in array type".to_string())?
                .trim();
            let array = if inner.is_empty() {
                ArrayKind::Dynamic
            } else if let Some(n) = inner.strip_prefix("<=") {
                ArrayKind::Bounded(parse_size(n)?)
            } else {
                ArrayKind::Fixed(parse_size(inner)?)
            };
            (&tok[..i], array)
        }
        None => (tok, ArrayKind::Scalar),
    };
    match base.split_once("<=") {
        Some((b, n)) => Ok((b, Some(parse_size(n)?), array)),
        None => Ok((base, None, array)),
    }
}

fn parse_size(s: &str) -> std::result::Result<usize, String> {
    s.trim()
        .parse::<usize>()
        .map_err(|_| format!("`{s}` is not an array or string size"))
}

/// Resolves a base type name written inside package `pkg`.
pub(crate) fn resolve_type(base: &str, pkg: &str) -> Option<FieldType> {
    if let Some(p) = Primitive::from_name(base) {
        return Some(FieldType::Primitive(p));
    }
    let valid = !base.is_empty()
        && base
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'/')
        && !base.starts_with('/')
        && !base.ends_with('/');
    if !valid {
        return None;
    }
    let full = if base.contains('/') {
        normalize_type_name(base)
    } else if base == "Header" {
        "std_msgs/Header".to_string()
    } else if pkg.is_empty() {
        base.to_string()
    } else {
        format!("{pkg}/{base}")
    };
    Some(match Primitive::from_name(&full) {
        Some(p) => FieldType::Primitive(p),
        None => FieldType::Message(full),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ros1(t: &str, text: &str) -> Result<Registry> {
        Registry::parse(t, text, DefinitionFormat::Ros1Msg)
    }

    #[test]
    fn normalises_names() {
        assert_eq!(
            normalize_type_name("sensor_msgs/msg/Image"),
            "sensor_msgs/Image"
        );
        assert_eq!(
            normalize_type_name(" sensor_msgs/Image "),
            "sensor_msgs/Image"
        );
        assert_eq!(normalize_type_name("a/srv/B"), "a/srv/B");
    }

    #[test]
    fn ros1_with_dependencies_comments_constants() {
        let text = "# a comment\nHeader header  # trailing\nint32 FOO=1\nstring S=abc # kept\n\
                    uint8 K = 3\nPoint[] pts\nchar c\nbyte b\ntime t\nduration d\nfloat64[9] cov\n\
                    ================================================================================\n\
                    MSG: std_msgs/Header\nuint32 seq\ntime stamp\nstring frame_id\n\
                    ================================================================================\n\
                    MSG: my_pkg/Point\nfloat64 x\n";
        let r = ros1("my_pkg/msg/Thing", text).unwrap();
        assert_eq!(r.main_type(), "my_pkg/Thing");
        let m = r.main();
        let names: Vec<_> = m.fields.iter().map(|f| f.name.as_str()).collect();
        assert_eq!(names, ["header", "pts", "c", "b", "t", "d", "cov"]);
        assert_eq!(m.fields[0].ty, FieldType::Message("std_msgs/Header".into()));
        assert_eq!(m.fields[1].ty, FieldType::Message("my_pkg/Point".into()));
        assert_eq!(m.fields[1].array, ArrayKind::Dynamic);
        assert_eq!(m.fields[2].ty, FieldType::Primitive(Primitive::Char));
        assert_eq!(m.fields[3].ty, FieldType::Primitive(Primitive::Byte));
        assert_eq!(m.fields[4].ty, FieldType::Primitive(Primitive::Time));
        assert_eq!(m.fields[5].ty, FieldType::Primitive(Primitive::Duration));
        assert_eq!(m.fields[6].array, ArrayKind::Fixed(9));
        let consts: Vec<_> = m
            .constants
            .iter()
            .map(|c| (c.name.as_str(), c.value.as_str()))
            .collect();
        assert_eq!(consts, [("FOO", "1"), ("S", "abc # kept"), ("K", "3")]);
        assert_eq!(r.get("std_msgs/msg/Header").unwrap().fields.len(), 3);
    }

    #[test]
    fn ros2_defaults_bounds_and_builtin_time() {
        let text = "int32 x 5\nstring s \"a b\"\nstring<=10 bs\nint32[<=5] bounded\nstring<=3[<=2] bb\n\
                    wstring w\nbuiltin_interfaces/Time stamp\nbuiltin_interfaces/msg/Duration d\n\
                    float64[] arr [1.0, 2.0]\nstd_msgs/msg/Header h\n\
                    ================================================================================\n\
                    MSG: std_msgs/msg/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n";
        let r = Registry::parse("p/msg/T", text, DefinitionFormat::Ros2Msg).unwrap();
        let f = &r.main().fields;
        assert_eq!(f.len(), 10);
        assert_eq!(f[1].ty, FieldType::Primitive(Primitive::String));
        assert_eq!(f[2].string_bound, Some(10));
        assert_eq!(f[3].array, ArrayKind::Bounded(5));
        assert_eq!(
            (f[4].string_bound, f[4].array),
            (Some(3), ArrayKind::Bounded(2))
        );
        assert_eq!(f[5].ty, FieldType::Primitive(Primitive::WString));
        assert_eq!(f[6].ty, FieldType::Primitive(Primitive::Time));
        assert_eq!(f[7].ty, FieldType::Primitive(Primitive::Duration));
        assert_eq!(f[8].array, ArrayKind::Dynamic);
        assert_eq!(f[9].ty, FieldType::Message("std_msgs/Header".into()));
    }

    #[test]
    fn missing_dependency_falls_back_to_builtin_then_errors() {
        let r = Registry::parse("p/T", "Header h\n", DefinitionFormat::Ros2Msg).unwrap();
        assert_eq!(r.get("std_msgs/Header").unwrap().fields.len(), 2);
        let e = ros1("p/T", "Unknown u\n").unwrap_err().to_string();
        assert!(e.contains("p/Unknown"), "{e}");
    }

    #[test]
    fn relative_name_resolves_by_unique_short_name() {
        let text = "Inner i\n====\nMSG: other_pkg/Inner\nint8 a\n";
        let r = ros1("p/T", text).unwrap();
        assert_eq!(
            r.main().fields[0].ty,
            FieldType::Message("other_pkg/Inner".into())
        );
    }

    #[test]
    fn rejects_cycles_and_garbage() {
        let e = ros1("p/A", "B b\n===\nMSG: p/B\nA a\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("contains itself"), "{e}");
        assert!(ros1("p/A", "int32\n").is_err());
        assert!(ros1("p/A", "int32[x] a\n").is_err());
        assert!(ros1("p/A", "int32[3 a\n").is_err());
        assert!(ros1("p/A", "in-t a\n").is_err());
        assert!(ros1("p/A", "int8 a\n====\nint8 b\n").is_err());
        assert!(Registry::parse("p/A", "", DefinitionFormat::None).is_err());
    }

    #[test]
    fn empty_message_and_crlf() {
        let r = ros1("std_msgs/Empty", "").unwrap();
        assert!(r.main().fields.is_empty());
        let r = ros1("p/T", "int8 a\r\nint16 b\r\n").unwrap();
        assert_eq!(r.main().fields.len(), 2);
    }
}
