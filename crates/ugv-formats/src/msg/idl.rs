//! ROS2 IDL (`ros2idl`) definitions: the subset rosidl generates — modules, structs,
//! typedefs, enums, sequences (bounded or not), arrays, bounded strings and annotations.
//! Constants are skipped; unions, `wchar`, `long double` and nested sequences are rejected.
//!
//! MCAP `ros2idl` schemas concatenate one IDL file per type after `IDL: pkg/msg/Type` lines;
//! since each file names its own modules and structs, the sections are simply parsed as one.

use std::collections::{BTreeMap, HashMap, HashSet};

use super::definition::{
    definition_error, normalize_type_name, ArrayKind, Field, FieldType, Primitive, Schema,
};
use crate::error::Result;

#[derive(Debug, Clone, PartialEq)]
enum Tok {
    Ident(String),
    /// Numbers and other literal text.
    Lit(String),
    Str,
    Punct(char),
    /// `::`
    Scope,
}

/// A base type before names are resolved.
#[derive(Debug, Clone)]
enum Base {
    Prim(Primitive, Option<usize>),
    /// A scoped name as written, and the module scope it was written in.
    Named(Vec<String>, Vec<String>),
}

#[derive(Debug, Clone)]
struct RawType {
    base: Base,
    array: ArrayKind,
}

struct RawStruct {
    members: Vec<(String, RawType)>,
}

struct Parser<'t> {
    toks: Vec<Tok>,
    pos: usize,
    main: &'t str,
    structs: Vec<(Vec<String>, RawStruct)>,
    typedefs: HashMap<String, RawType>,
}

/// Parses concatenated IDL text into schemas keyed by normalised `pkg/Type` names.
pub(crate) fn parse_idl(main: &str, text: &str) -> Result<BTreeMap<String, Schema>> {
    let toks = tokenize(main, text)?;
    let mut p = Parser {
        toks,
        pos: 0,
        main,
        structs: Vec::new(),
        typedefs: HashMap::new(),
    };
    p.definitions(&mut Vec::new(), false)?;
    let known: HashSet<String> = p.structs.iter().map(|(path, _)| path.join("/")).collect();
    let mut out = BTreeMap::new();
    for (path, s) in &p.structs {
        let name = normalize_type_name(&path.join("/"));
        let mut schema = Schema {
            name: name.clone(),
            ..Schema::default()
        };
        for (field, ty) in &s.members {
            schema.fields.push(p.resolve(field, ty, &known, 0)?);
        }
        out.entry(name).or_insert(schema);
    }
    Ok(out)
}

fn tokenize(main: &str, text: &str) -> Result<Vec<Tok>> {
    let mut toks = Vec::new();
    for line in text.lines() {
        let t = line.trim();
        // Section separators, `IDL:` headers and preprocessor lines carry no declarations.
        if (t.len() >= 3 && t.bytes().all(|b| b == b'='))
            || t.starts_with("IDL:")
            || t.starts_with('#')
        {
            continue;
        }
        let b = line.as_bytes();
        let mut i = 0;
        while i < b.len() {
            let c = b[i];
            match c {
                _ if c.is_ascii_whitespace() => i += 1,
                b'/' if b.get(i + 1) == Some(&b'/') => break,
                b'"' => {
                    i += 1;
                    while i < b.len() && b[i] != b'"' {
                        i += if b[i] == b'\\' { 2 } else { 1 };
                    }
                    i += 1;
                    toks.push(Tok::Str);
                }
                b':' if b.get(i + 1) == Some(&b':') => {
                    toks.push(Tok::Scope);
                    i += 2;
                }
                _ if c.is_ascii_alphabetic() || c == b'_' => {
                    let start = i;
                    while i < b.len() && (b[i].is_ascii_alphanumeric() || b[i] == b'_') {
                        i += 1;
                    }
                    toks.push(Tok::Ident(line[start..i].to_string()));
                }
                _ if c.is_ascii_digit() || c == b'-' || c == b'+' || c == b'.' => {
                    let start = i;
                    i += 1;
                    while i < b.len()
                        && (b[i].is_ascii_alphanumeric() || b[i] == b'.' || b[i] == b'_')
                    {
                        i += 1;
                    }
                    toks.push(Tok::Lit(line[start..i].to_string()));
                }
                _ if c.is_ascii() => {
                    toks.push(Tok::Punct(c as char));
                    i += 1;
                }
                _ => i += 1,
            }
        }
    }
    strip_block_comments(main, toks)
}

/// Block comments span lines, so they are removed after tokenizing as `/` `*` ... `*` `/`.
fn strip_block_comments(main: &str, toks: Vec<Tok>) -> Result<Vec<Tok>> {
    let mut out = Vec::with_capacity(toks.len());
    let mut i = 0;
    while i < toks.len() {
        if toks[i] == Tok::Punct('/') && toks.get(i + 1) == Some(&Tok::Punct('*')) {
            i += 2;
            loop {
                if i + 1 >= toks.len() {
                    return Err(definition_error(main, "IDL: unterminated /* comment"));
                }
                if toks[i] == Tok::Punct('*') && toks[i + 1] == Tok::Punct('/') {
                    i += 2;
                    break;
                }
                i += 1;
            }
        } else {
            out.push(toks[i].clone());
            i += 1;
        }
    }
    Ok(out)
}

impl Parser<'_> {
    fn err(&self, what: &str) -> crate::error::Error {
        let near: Vec<String> = self.toks[self.pos.min(self.toks.len())..]
            .iter()
            .take(6)
            .map(|t| match t {
                Tok::Ident(s) | Tok::Lit(s) => s.clone(),
                Tok::Str => "\"…\"".into(),
                Tok::Punct(c) => c.to_string(),
                Tok::Scope => "::".into(),
            })
            .collect();
        definition_error(self.main, &format!("IDL: {what} near `{}`", near.join(" ")))
    }

    fn peek(&self) -> Option<&Tok> {
        self.toks.get(self.pos)
    }

    fn next(&mut self) -> Option<Tok> {
        let t = self.toks.get(self.pos).cloned();
        self.pos += 1;
        t
    }

    fn eat(&mut self, p: char) -> bool {
        if self.peek() == Some(&Tok::Punct(p)) {
            self.pos += 1;
            true
        } else {
            false
        }
    }

    fn expect(&mut self, p: char) -> Result<()> {
        if self.eat(p) {
            Ok(())
        } else {
            Err(self.err(&format!("expected `{p}`")))
        }
    }

    fn ident(&mut self) -> Result<String> {
        match self.next() {
            Some(Tok::Ident(s)) => Ok(s),
            _ => {
                self.pos -= 1;
                Err(self.err("expected a name"))
            }
        }
    }

    fn is_ident(&self, word: &str) -> bool {
        matches!(self.peek(), Some(Tok::Ident(s)) if s == word)
    }

    fn size(&mut self) -> Result<usize> {
        match self.next() {
            Some(Tok::Lit(s)) => s.parse().map_err(|_| self.err("expected a size")),
            _ => Err(self.err("expected a literal size")),
        }
    }

    /// Skips `@name` and `@name(...)` annotations.
    fn annotations(&mut self) -> Result<()> {
        while self.eat('@') {
            self.ident()?;
            while self.peek() == Some(&Tok::Scope) {
                self.pos += 1;
                self.ident()?;
            }
            if self.eat('(') {
                let mut depth = 1;
                while depth > 0 {
                    match self.next() {
                        Some(Tok::Punct('(')) => depth += 1,
                        Some(Tok::Punct(')')) => depth -= 1,
                        Some(_) => {}
                        None => return Err(self.err("unclosed annotation")),
                    }
                }
            }
        }
        Ok(())
    }

    /// Skips tokens up to and including the next `;` at this nesting level.
    fn skip_statement(&mut self) -> Result<()> {
        let mut depth = 0i32;
        loop {
            match self.next() {
                Some(Tok::Punct('{')) => depth += 1,
                Some(Tok::Punct('}')) => depth -= 1,
                Some(Tok::Punct(';')) if depth <= 0 => return Ok(()),
                Some(_) => {}
                None => return Err(self.err("unexpected end of IDL")),
            }
        }
    }

    fn definitions(&mut self, scope: &mut Vec<String>, nested: bool) -> Result<()> {
        loop {
            self.annotations()?;
            match self.peek() {
                None if !nested => return Ok(()),
                None => return Err(self.err("unexpected end of IDL, missing `}`")),
                Some(Tok::Punct('}')) if nested => return Ok(()),
                Some(Tok::Punct(';')) => self.pos += 1,
                Some(Tok::Ident(kw)) => match kw.as_str() {
                    "module" => {
                        self.pos += 1;
                        let name = self.ident()?;
                        self.expect('{')?;
                        scope.push(name);
                        self.definitions(scope, true)?;
                        scope.pop();
                        self.expect('}')?;
                        self.eat(';');
                    }
                    "struct" => self.structure(scope)?,
                    "typedef" => {
                        self.pos += 1;
                        let ty = self.type_spec(scope)?;
                        let name = self.ident()?;
                        let ty = self.dims(ty)?;
                        self.expect(';')?;
                        let mut path = scope.clone();
                        path.push(name);
                        self.typedefs.insert(path.join("/"), ty);
                    }
                    "enum" => {
                        // CDR writes enums as 32-bit values.
                        self.pos += 1;
                        let name = self.ident()?;
                        self.skip_statement()?;
                        let mut path = scope.clone();
                        path.push(name);
                        let ty = RawType {
                            base: Base::Prim(Primitive::UInt32, None),
                            array: ArrayKind::Scalar,
                        };
                        self.typedefs.insert(path.join("/"), ty);
                    }
                    "const" => self.skip_statement()?,
                    "union" => return Err(self.err("IDL unions are not supported")),
                    _ => return Err(self.err("expected module, struct, typedef, enum or const")),
                },
                Some(_) => return Err(self.err("unexpected token")),
            }
        }
    }

    fn structure(&mut self, scope: &[String]) -> Result<()> {
        self.pos += 1;
        let name = self.ident()?;
        if self.eat(';') {
            return Ok(()); // forward declaration
        }
        if self.peek() == Some(&Tok::Punct(':')) {
            return Err(self.err("struct inheritance is not supported"));
        }
        self.expect('{')?;
        let mut members = Vec::new();
        loop {
            self.annotations()?;
            if self.eat('}') {
                break;
            }
            let ty = self.type_spec(scope)?;
            loop {
                let field = self.ident()?;
                let t = self.dims(ty.clone())?;
                members.push((field, t));
                if !self.eat(',') {
                    break;
                }
            }
            self.expect(';')?;
        }
        self.eat(';');
        let mut path = scope.to_vec();
        path.push(name);
        self.structs.push((path, RawStruct { members }));
        Ok(())
    }

    /// `[N][M]` after a declarator: a fixed array of N*M (CDR writes them flat).
    fn dims(&mut self, mut ty: RawType) -> Result<RawType> {
        let mut total: Option<usize> = None;
        while self.eat('[') {
            let n = self.size()?;
            self.expect(']')?;
            total = Some(total.unwrap_or(1).saturating_mul(n));
        }
        if let Some(n) = total {
            if ty.array != ArrayKind::Scalar {
                return Err(self.err("arrays of sequences are not supported"));
            }
            ty.array = ArrayKind::Fixed(n);
        }
        Ok(ty)
    }

    fn type_spec(&mut self, scope: &[String]) -> Result<RawType> {
        let scalar = |base| RawType {
            base,
            array: ArrayKind::Scalar,
        };
        if self.is_ident("sequence") {
            self.pos += 1;
            self.expect('<')?;
            let inner = self.type_spec(scope)?;
            if inner.array != ArrayKind::Scalar {
                return Err(self.err("nested sequences are not supported"));
            }
            let array = if self.eat(',') {
                ArrayKind::Bounded(self.size()?)
            } else {
                ArrayKind::Dynamic
            };
            self.expect('>')?;
            return Ok(RawType {
                base: inner.base,
                array,
            });
        }
        let mut words = Vec::new();
        let absolute = self.peek() == Some(&Tok::Scope);
        if absolute {
            self.pos += 1;
        }
        words.push(self.ident()?);
        while self.peek() == Some(&Tok::Scope) {
            self.pos += 1;
            words.push(self.ident()?);
        }
        if words.len() == 1 && !absolute {
            let prim = match words[0].as_str() {
                "string" | "wstring" => {
                    let bound = if self.eat('<') {
                        let n = self.size()?;
                        self.expect('>')?;
                        Some(n)
                    } else {
                        None
                    };
                    let p = if words[0] == "string" {
                        Primitive::String
                    } else {
                        Primitive::WString
                    };
                    return Ok(scalar(Base::Prim(p, bound)));
                }
                "unsigned" => match self.ident()?.as_str() {
                    "short" => Some(Primitive::UInt16),
                    "long" if self.is_ident("long") => {
                        self.pos += 1;
                        Some(Primitive::UInt64)
                    }
                    "long" => Some(Primitive::UInt32),
                    _ => return Err(self.err("expected short or long after unsigned")),
                },
                "long" if self.is_ident("long") => {
                    self.pos += 1;
                    Some(Primitive::Int64)
                }
                "long" if self.is_ident("double") => {
                    return Err(self.err("long double is not supported"))
                }
                "long" => Some(Primitive::Int32),
                "short" => Some(Primitive::Int16),
                "float" => Some(Primitive::Float32),
                "double" => Some(Primitive::Float64),
                "boolean" => Some(Primitive::Bool),
                "octet" => Some(Primitive::Byte),
                "char" => Some(Primitive::Char),
                "wchar" => return Err(self.err("wchar is not supported")),
                other => Primitive::from_name(other)
                    .filter(|p| !matches!(p, Primitive::Time | Primitive::Duration)),
            };
            if let Some(p) = prim {
                return Ok(scalar(Base::Prim(p, None)));
            }
        }
        let scope = if absolute { Vec::new() } else { scope.to_vec() };
        Ok(scalar(Base::Named(words, scope)))
    }

    /// Resolves a member type: typedefs are expanded, names looked up from the innermost
    /// enclosing module outwards, unknown names kept absolute for the registry to find.
    fn resolve(
        &self,
        field: &str,
        ty: &RawType,
        known: &HashSet<String>,
        depth: usize,
    ) -> Result<Field> {
        let (base, string_bound) = match &ty.base {
            Base::Prim(p, bound) => {
                return Ok(Field {
                    name: field.to_string(),
                    ty: FieldType::Primitive(*p),
                    array: ty.array,
                    string_bound: *bound,
                    spelled: p.name().to_string(),
                })
            }
            Base::Named(words, scope) => {
                let mut found = None;
                for i in (0..=scope.len()).rev() {
                    let candidate = [&scope[..i], &words[..]].concat().join("/");
                    if self.typedefs.contains_key(&candidate) || known.contains(&candidate) {
                        found = Some(candidate);
                        break;
                    }
                }
                (found.unwrap_or_else(|| words.join("/")), None::<usize>)
            }
        };
        if let Some(alias) = self.typedefs.get(&base) {
            if depth > 16 {
                return Err(definition_error(
                    self.main,
                    &format!("IDL: typedef `{base}` refers to itself"),
                ));
            }
            let mut inner = self.resolve(field, alias, known, depth + 1)?;
            match (inner.array, ty.array) {
                (a, ArrayKind::Scalar) => inner.array = a,
                (ArrayKind::Scalar, a) => inner.array = a,
                _ => {
                    return Err(definition_error(
                        self.main,
                        &format!("IDL: field `{field}` nests arrays through typedef `{base}`"),
                    ))
                }
            }
            return Ok(inner);
        }
        let name = normalize_type_name(&base);
        let ty_resolved = match Primitive::from_name(&name) {
            Some(p) => FieldType::Primitive(p),
            None => FieldType::Message(name.clone()),
        };
        Ok(Field {
            name: field.to_string(),
            ty: ty_resolved,
            array: ty.array,
            string_bound,
            spelled: name,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::msg::definition::Registry;
    use crate::types::DefinitionFormat;

    const HEADER_IDL: &str = r#"
// generated from rosidl_adapter/resource/msg.idl.em
#include "builtin_interfaces/msg/Time.idl"

module std_msgs {
  module msg {
    @verbatim (language="comment", text=
      "Standard metadata (with a ; and } inside)." "\n"
      "second line")
    struct Header {
      @verbatim (language="comment", text=
        "Two-integer timestamp")
      builtin_interfaces::msg::Time stamp;

      string frame_id;
    };
  };
};
"#;

    #[test]
    fn rosidl_style_concatenation() {
        let text = format!(
            "{}\n================================================================================\nIDL: std_msgs/msg/Header\n{HEADER_IDL}",
            r#"
#include "std_msgs/msg/Header.idl"
module my_pkg {
  module msg {
    module Thing_Constants {
      const uint8 MAX = 5;
      const string NAME = "a;b";
    };
    typedef double double__9[9];
    typedef my_pkg::msg::Inner Pair[2];
    enum Mode { A, B };
    /* a block
       comment */
    struct Thing {
      std_msgs::msg::Header header;
      @default (value=1.5)
      double x, y;
      double__9 cov;
      sequence<double> d;
      sequence<int32, 5> bounded;
      string<10> name;
      sequence<string<4>, 3> names;
      uint8 grid[2][3];
      unsigned long long big;
      long small;
      octet raw[4];
      boolean flag;
      Inner inner;
      sequence<Inner> inners;
      Pair pair;
      Mode mode;
    };
    struct Inner {
      float v;
    };
  };
};
"#
        );
        let r = Registry::parse("my_pkg/msg/Thing", &text, DefinitionFormat::Ros2Idl).unwrap();
        let f = &r.main().fields;
        let names: Vec<_> = f.iter().map(|f| f.name.as_str()).collect();
        assert_eq!(
            names,
            [
                "header", "x", "y", "cov", "d", "bounded", "name", "names", "grid", "big", "small",
                "raw", "flag", "inner", "inners", "pair", "mode"
            ]
        );
        assert_eq!(f[0].ty, FieldType::Message("std_msgs/Header".into()));
        assert_eq!(
            (f[3].ty.clone(), f[3].array),
            (
                FieldType::Primitive(Primitive::Float64),
                ArrayKind::Fixed(9)
            )
        );
        assert_eq!(f[4].array, ArrayKind::Dynamic);
        assert_eq!(f[5].array, ArrayKind::Bounded(5));
        assert_eq!(f[6].string_bound, Some(10));
        assert_eq!(
            (f[7].string_bound, f[7].array),
            (Some(4), ArrayKind::Bounded(3))
        );
        assert_eq!(f[8].array, ArrayKind::Fixed(6));
        assert_eq!(f[9].ty, FieldType::Primitive(Primitive::UInt64));
        assert_eq!(f[10].ty, FieldType::Primitive(Primitive::Int32));
        assert_eq!(f[13].ty, FieldType::Message("my_pkg/Inner".into()));
        assert_eq!(f[14].array, ArrayKind::Dynamic);
        assert_eq!(
            (f[15].ty.clone(), f[15].array),
            (
                FieldType::Message("my_pkg/Inner".into()),
                ArrayKind::Fixed(2)
            )
        );
        assert_eq!(f[16].ty, FieldType::Primitive(Primitive::UInt32));
        let h = r.get("std_msgs/Header").unwrap();
        assert_eq!(h.fields[0].ty, FieldType::Primitive(Primitive::Time));
    }

    #[test]
    fn decodes_like_the_msg_equivalent() {
        use crate::msg::MessageCodec;
        use crate::types::Encoding;
        let text = format!(
            "module geometry_msgs {{ module msg {{ struct PoseStamped {{ std_msgs::msg::Header header; Pose pose; }}; }}; }};\n\
             ================================================================================\nIDL: std_msgs/msg/Header\n{HEADER_IDL}\
             ================================================================================\nIDL: geometry_msgs/msg/Pose\n\
             module geometry_msgs {{ module msg {{ struct Pose {{ Point position; Quaternion orientation; }}; }}; }};\n\
             module geometry_msgs {{ module msg {{ struct Point {{ double x; double y; double z; }}; }}; }};\n\
             module geometry_msgs {{ module msg {{ struct Quaternion {{ @default(value=0.0) double x; double y; double z; double w; }}; }}; }};\n"
        );
        let idl = MessageCodec::from_definition(
            "geometry_msgs/msg/PoseStamped",
            Encoding::Cdr,
            &text,
            DefinitionFormat::Ros2Idl,
        )
        .unwrap();
        let msg = MessageCodec::builtin("geometry_msgs/PoseStamped", Encoding::Cdr).unwrap();
        let mut w = crate::msg::testutil::Writer::cdr(false);
        let data = w
            .header(0, -1, 2, "map")
            .f64s(&[1.0, 2.0, 3.0, 0.0, 0.0, 0.0, 1.0])
            .done();
        assert_eq!(idl.decode(&data).unwrap(), msg.decode(&data).unwrap());
        assert_eq!(
            super::super::kind::layout(idl.registry(), "geometry_msgs/PoseStamped"),
            super::super::kind::layout(msg.registry(), "geometry_msgs/PoseStamped")
        );
    }

    #[test]
    fn unsupported_constructs_are_clear_errors() {
        for (text, what) in [
            (
                "module a { union U switch (long) { case 1: long x; }; };",
                "union",
            ),
            ("module a { struct S { wchar c; }; };", "wchar"),
            (
                "module a { struct S { sequence<sequence<long>> x; }; };",
                "nested sequences",
            ),
            ("module a { struct S { long double x; }; };", "long double"),
            ("module a { struct S { long x; };", "missing"),
            ("module a { struct S : B { long x; }; };", "inheritance"),
            ("/* open", "unterminated"),
        ] {
            let e = Registry::parse("a/S", text, DefinitionFormat::Ros2Idl)
                .unwrap_err()
                .to_string();
            assert!(e.contains(what), "{text}: {e}");
        }
    }
}
