//! The dynamic decoder: a schema compiled once into a flat decode plan, then run over each
//! message to build a [`Value`] tree.

use std::collections::HashMap;
use std::sync::Arc;

use super::cursor::{encoding_name, Cursor, R};
use super::definition::{
    definition_error, normalize_type_name, ArrayKind, FieldType, Primitive, Registry,
};
use super::value::{Struct, Value};
use crate::error::{Error, Result};
use crate::types::Encoding;

/// Wire element kinds after aliases are resolved for one encoding.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Prim {
    Bool,
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    I64,
    U64,
    F32,
    F64,
    Str,
    WStr,
    Time,
    Duration,
}

impl Prim {
    fn of(p: Primitive, encoding: Encoding) -> Prim {
        match p {
            Primitive::Bool => Prim::Bool,
            // ROS1 defines byte as signed; ROS2 maps it to an unsigned octet.
            Primitive::Byte if encoding == Encoding::Ros1 => Prim::I8,
            Primitive::Byte | Primitive::Char | Primitive::UInt8 => Prim::U8,
            Primitive::Int8 => Prim::I8,
            Primitive::Int16 => Prim::I16,
            Primitive::UInt16 => Prim::U16,
            Primitive::Int32 => Prim::I32,
            Primitive::UInt32 => Prim::U32,
            Primitive::Int64 => Prim::I64,
            Primitive::UInt64 => Prim::U64,
            Primitive::Float32 => Prim::F32,
            Primitive::Float64 => Prim::F64,
            Primitive::String => Prim::Str,
            Primitive::WString => Prim::WStr,
            Primitive::Time => Prim::Time,
            Primitive::Duration => Prim::Duration,
        }
    }

    /// Fewest bytes one element can occupy (alignment padding excluded).
    fn min_size(self) -> usize {
        match self {
            Prim::Bool | Prim::I8 | Prim::U8 => 1,
            Prim::I16 | Prim::U16 => 2,
            Prim::I32 | Prim::U32 | Prim::F32 | Prim::Str | Prim::WStr => 4,
            Prim::I64 | Prim::U64 | Prim::F64 | Prim::Time | Prim::Duration => 8,
        }
    }

    fn name(self) -> &'static str {
        match self {
            Prim::Bool => "bool",
            Prim::I8 => "int8",
            Prim::U8 => "uint8",
            Prim::I16 => "int16",
            Prim::U16 => "uint16",
            Prim::I32 => "int32",
            Prim::U32 => "uint32",
            Prim::I64 => "int64",
            Prim::U64 => "uint64",
            Prim::F32 => "float32",
            Prim::F64 => "float64",
            Prim::Str => "string",
            Prim::WStr => "wstring",
            Prim::Time => "time",
            Prim::Duration => "duration",
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Elem {
    Prim(Prim),
    /// Index into [`Plan::structs`].
    Struct(usize),
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Shape {
    Scalar,
    Fixed(usize),
    /// Dynamic and bounded arrays alike: a count, then the elements.
    Counted,
}

/// Values any message may decode to, whatever its size.
const VALUE_BUDGET_BASE: u64 = 1 << 16;
/// Further values per payload byte (real messages need well under one).
const VALUE_BUDGET_PER_BYTE: u64 = 16;

#[derive(Debug, Clone)]
struct FieldPlan {
    elem: Elem,
    shape: Shape,
    /// Arrays of single bytes become one [`Value::Bytes`].
    bytes: bool,
    /// Fewest bytes one element occupies, for checking counts before allocating.
    elem_min: usize,
}

#[derive(Debug, Clone)]
struct StructPlan {
    names: Arc<[Box<str>]>,
    fields: Vec<FieldPlan>,
}

/// A schema compiled for one encoding: structs in a flat table, referring to each other by
/// index, so decoding does no lookups.
#[derive(Debug, Clone)]
pub(crate) struct Plan {
    structs: Vec<StructPlan>,
    root: usize,
    encoding: Encoding,
}

impl Plan {
    /// Compiles `msg_type` of `registry` for `encoding` (ROS1 or CDR).
    pub(crate) fn compile(registry: &Registry, msg_type: &str, encoding: Encoding) -> Result<Plan> {
        let name = normalize_type_name(msg_type);
        if !matches!(encoding, Encoding::Ros1 | Encoding::Cdr) {
            return Err(Error::Decode {
                msg_type: name,
                offset: 0,
                detail: format!(
                    "payload encoding `{}` is neither ROS1 nor CDR, so it cannot be decoded as a message",
                    encoding_name(encoding)
                ),
            });
        }
        let mut plan = Plan {
            structs: Vec::new(),
            root: 0,
            encoding,
        };
        let mut index = HashMap::new();
        let mut min_sizes = Vec::new();
        plan.root = plan.add(registry, &name, &mut index, &mut min_sizes, 0)?;
        Ok(plan)
    }

    fn add(
        &mut self,
        registry: &Registry,
        name: &str,
        index: &mut HashMap<String, usize>,
        min_sizes: &mut Vec<usize>,
        depth: usize,
    ) -> Result<usize> {
        if let Some(&i) = index.get(name) {
            return Ok(i);
        }
        if depth > super::definition::MAX_NESTING {
            return Err(definition_error(
                name,
                "types nest too deeply (or recursively) to decode",
            ));
        }
        let schema = registry
            .get(name)
            .ok_or_else(|| definition_error(name, "type missing from the definition"))?;
        let mut fields = Vec::with_capacity(schema.fields.len());
        let mut struct_min = 0usize;
        for f in &schema.fields {
            let (elem, elem_min) = match &f.ty {
                FieldType::Primitive(p) => {
                    let p = Prim::of(*p, self.encoding);
                    (Elem::Prim(p), p.min_size())
                }
                FieldType::Message(t) => {
                    let i = self.add(registry, t, index, min_sizes, depth + 1)?;
                    (Elem::Struct(i), min_sizes.get(i).copied().unwrap_or(0))
                }
            };
            let shape = match f.array {
                ArrayKind::Scalar => Shape::Scalar,
                ArrayKind::Fixed(n) => Shape::Fixed(n),
                ArrayKind::Dynamic | ArrayKind::Bounded(_) => Shape::Counted,
            };
            struct_min = struct_min.saturating_add(match shape {
                Shape::Scalar => elem_min,
                Shape::Fixed(n) => elem_min.saturating_mul(n),
                Shape::Counted => 4,
            });
            let bytes = shape != Shape::Scalar
                && matches!(
                    f.ty,
                    FieldType::Primitive(Primitive::UInt8 | Primitive::Byte | Primitive::Char)
                );
            fields.push(FieldPlan {
                elem,
                shape,
                bytes,
                elem_min,
            });
        }
        let names: Arc<[Box<str>]> = schema
            .fields
            .iter()
            .map(|f| f.name.as_str().into())
            .collect();
        let i = self.structs.len();
        self.structs.push(StructPlan { names, fields });
        min_sizes.push(struct_min);
        index.insert(name.to_string(), i);
        Ok(i)
    }

    /// Decodes one message; trailing bytes (CDR padding) are ignored.
    pub(crate) fn decode(&self, data: &[u8]) -> R<Value> {
        let mut c = Cursor::new(self.encoding, data)?;
        // Values that occupy no bytes (empty structs) let a definition whose types each hold
        // two of the next expand to 2^depth values for a few bytes of payload; a budget
        // linear in the payload keeps decoding time and memory bounded by the input.
        let mut budget = VALUE_BUDGET_BASE + VALUE_BUDGET_PER_BYTE * data.len() as u64;
        self.decode_struct(self.root, &mut c, &mut budget)
            .map(Value::Struct)
    }

    fn decode_struct(&self, idx: usize, c: &mut Cursor<'_>, budget: &mut u64) -> R<Struct> {
        let Some(sp) = self.structs.get(idx) else {
            return Err(c.fail("decode plan refers to a missing struct".into()));
        };
        let mut values = Vec::with_capacity(sp.fields.len());
        for (f, name) in sp.fields.iter().zip(sp.names.iter()) {
            let v = self
                .decode_field(f, c, budget)
                .map_err(|e| e.in_field(name))?;
            values.push(v);
        }
        Ok(Struct::new(sp.names.clone(), values))
    }

    fn decode_field(&self, f: &FieldPlan, c: &mut Cursor<'_>, budget: &mut u64) -> R<Value> {
        let n = match f.shape {
            Shape::Scalar => return self.decode_elem(f.elem, c, budget),
            Shape::Fixed(n) => n,
            Shape::Counted => c.seq_len(f.elem_min, elem_name(f.elem))?,
        };
        if f.bytes {
            return Ok(Value::Bytes(c.take(n, "byte array")?.to_vec()));
        }
        c.check_count(n, f.elem_min, elem_name(f.elem))?;
        let mut out = Vec::with_capacity(n);
        for i in 0..n {
            out.push(
                self.decode_elem(f.elem, c, budget)
                    .map_err(|e| e.at_index(i))?,
            );
        }
        Ok(Value::Array(out))
    }

    #[inline]
    fn decode_elem(&self, e: Elem, c: &mut Cursor<'_>, budget: &mut u64) -> R<Value> {
        if *budget == 0 {
            return Err(c.fail(format!(
                "the definition expands to more values than a {}-byte message can hold \
                 (limit {VALUE_BUDGET_BASE} + {VALUE_BUDGET_PER_BYTE} per byte): \
                 nested types without data",
                c.len()
            )));
        }
        *budget -= 1;
        Ok(match e {
            Elem::Struct(i) => Value::Struct(self.decode_struct(i, c, budget)?),
            Elem::Prim(p) => match p {
                Prim::Bool => Value::Bool(c.bool()?),
                Prim::I8 => Value::I8(c.i8()?),
                Prim::U8 => Value::U8(c.u8()?),
                Prim::I16 => Value::I16(c.i16()?),
                Prim::U16 => Value::U16(c.u16()?),
                Prim::I32 => Value::I32(c.i32()?),
                Prim::U32 => Value::U32(c.u32()?),
                Prim::I64 => Value::I64(c.i64()?),
                Prim::U64 => Value::U64(c.u64()?),
                Prim::F32 => Value::F32(c.f32()?),
                Prim::F64 => Value::F64(c.f64()?),
                Prim::Str => Value::String(c.string_owned()?),
                Prim::WStr => Value::String(c.wstring_owned()?),
                Prim::Time => {
                    let (sec, nsec) = c.time()?;
                    Value::Time { sec, nsec }
                }
                Prim::Duration => {
                    let (sec, nsec) = c.duration()?;
                    Value::Duration { sec, nsec }
                }
            },
        })
    }
}

/// Element name for messages.
fn elem_name(e: Elem) -> &'static str {
    match e {
        Elem::Prim(p) => p.name(),
        Elem::Struct(_) => "message",
    }
}

/// Decodes one message of `msg_type` from `registry` (compiling a plan each call; build a
/// [`super::MessageCodec`] to decode many messages of one connection).
pub fn decode_dynamic(
    registry: &Registry,
    msg_type: &str,
    encoding: Encoding,
    data: &[u8],
) -> Result<Value> {
    let plan = Plan::compile(registry, msg_type, encoding)?;
    plan.decode(data)
        .map_err(|f| f.into_error(&normalize_type_name(msg_type)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::msg::testutil::{flavors, Writer};
    use crate::msg::MessageCodec;
    use crate::types::DefinitionFormat;

    const KITCHEN_SINK: &str = "bool b\nint8 i8\nuint8 u8\nint16 i16\nuint16 u16\nint32 i32\nuint32 u32\n\
        int64 i64\nuint64 u64\nfloat32 f32\nfloat64 f64\nstring s\ntime t\nduration d\n\
        uint8[] bytes\nuint8[3] fixed_bytes\nint16[2] shorts\nstring[] names\nInner[] inners\nInner one\n\
        byte by\nchar ch\nint8[] signed\n\
        ================================================================================\n\
        MSG: p/Inner\nuint8 tag\nfloat64 v\n";

    fn codec(encoding: Encoding) -> MessageCodec {
        MessageCodec::from_definition("p/Sink", encoding, KITCHEN_SINK, DefinitionFormat::Ros1Msg)
            .unwrap()
    }

    fn sink(w: &mut Writer, cdr: bool) -> Vec<u8> {
        w.u8(1)
            .u8(0xfe)
            .u8(200)
            .i16(-300)
            .u16(60000)
            .i32(-70000)
            .u32(4_000_000_000);
        w.i64(-5_000_000_000)
            .raw_u64(u64::MAX)
            .f32(1.5)
            .f64(-2.25)
            .string("héllo");
        w.time(1_700_000_000, 42);
        if cdr {
            w.i32(-3).u32(7);
        } else {
            w.i32(-3).i32(-7);
        }
        w.bytes(&[9, 8, 7]).u8(1).u8(2).u8(3).i16(-1).i16(2);
        w.u32(2).string("").string("b");
        w.u32(2).u8(5).f64(0.5).u8(6).f64(0.25);
        w.u8(7).f64(8.0).u8(0xff).u8(b'x').u32(2).u8(0x80).u8(1);
        w.done()
    }

    #[test]
    fn every_primitive_in_every_flavor() {
        for (enc, new) in flavors() {
            let mut w = new();
            let cdr = enc == Encoding::Cdr;
            let data = sink(&mut w, cdr);
            let v = codec(enc).decode(&data).unwrap();
            let g = |p: &str| v.path(p).unwrap_or_else(|| panic!("{p}")).clone();
            assert_eq!(g("b"), Value::Bool(true));
            assert_eq!(g("i8"), Value::I8(-2));
            assert_eq!(g("u8"), Value::U8(200));
            assert_eq!(g("i16"), Value::I16(-300));
            assert_eq!(g("u16"), Value::U16(60000));
            assert_eq!(g("i32"), Value::I32(-70000));
            assert_eq!(g("u32"), Value::U32(4_000_000_000));
            assert_eq!(g("i64"), Value::I64(-5_000_000_000));
            assert_eq!(g("u64"), Value::U64(u64::MAX));
            assert_eq!(g("f32"), Value::F32(1.5));
            assert_eq!(g("f64"), Value::F64(-2.25));
            assert_eq!(g("s"), Value::String("héllo".into()));
            assert_eq!(
                g("t"),
                Value::Time {
                    sec: 1_700_000_000,
                    nsec: 42
                }
            );
            let nsec = if cdr { 7 } else { -7 };
            assert_eq!(g("d"), Value::Duration { sec: -3, nsec });
            assert_eq!(g("bytes"), Value::Bytes(vec![9, 8, 7]));
            assert_eq!(g("fixed_bytes"), Value::Bytes(vec![1, 2, 3]));
            assert_eq!(
                g("shorts"),
                Value::Array(vec![Value::I16(-1), Value::I16(2)])
            );
            assert_eq!(g("names.1"), Value::String("b".into()));
            assert_eq!(g("names.0"), Value::String("".into()));
            assert_eq!(g("inners.1.tag"), Value::U8(6));
            assert_eq!(g("inners.1.v"), Value::F64(0.25));
            assert_eq!(g("one.v"), Value::F64(8.0));
            // byte is int8 in ROS1 and an octet in ROS2.
            assert_eq!(g("by"), if cdr { Value::U8(0xff) } else { Value::I8(-1) });
            assert_eq!(g("ch"), Value::U8(b'x'));
            assert_eq!(
                g("signed"),
                Value::Array(vec![Value::I8(-128), Value::I8(1)])
            );
        }
    }

    #[test]
    fn cdr_alignment_cases() {
        let def = "uint8 a\nfloat64 b\nuint8 c\nuint16[3] d\nstring s\nint64 e\nPt[] pts\nuint8 f\nint32 g\n\
                   ===\nMSG: p/Pt\nuint8 k\nfloat32 x\n";
        let c = MessageCodec::from_definition("p/A", Encoding::Cdr, def, DefinitionFormat::Ros2Msg)
            .unwrap();
        let mut d = vec![0, 1, 0, 0];
        d.push(1); // a at 0
        d.extend([0; 7]);
        d.extend(2.0f64.to_le_bytes()); // b at 8
        d.push(3); // c at 16
        d.push(0);
        d.extend([1, 0, 2, 0, 3, 0]); // d at 18..24
        d.extend(3u32.to_le_bytes()); // s at 24
        d.extend(b"ab\0");
        d.push(0); // e at 32
        d.extend((-4i64).to_le_bytes());
        d.extend(1u32.to_le_bytes()); // count at 40
        d.push(9); // k at 44
        d.extend([0; 3]);
        d.extend(0.5f32.to_le_bytes()); // x at 48
        d.push(5); // f at 52
        d.extend([0; 3]);
        d.extend(6i32.to_le_bytes()); // g at 56
        let v = c.decode(&d).unwrap();
        assert_eq!(v.path("b"), Some(&Value::F64(2.0)));
        assert_eq!(v.path("d.2"), Some(&Value::U16(3)));
        assert_eq!(v.path("s"), Some(&Value::String("ab".into())));
        assert_eq!(v.path("e"), Some(&Value::I64(-4)));
        assert_eq!(v.path("pts.0.x"), Some(&Value::F32(0.5)));
        assert_eq!(v.path("g"), Some(&Value::I32(6)));
        // The same bytes with one byte less of padding misalign everything after it.
        let mut short = d.clone();
        short.remove(20 + 4);
        assert_ne!(c.decode(&short).ok(), Some(v));
    }

    #[test]
    fn builtin_codec_uses_ros1_header_for_ros1() {
        let mut w = Writer::ros1();
        let data = w.header(77, 5, 6, "map").f64(1.0).done();
        let c = MessageCodec::builtin("std_msgs/msg/Float64", Encoding::Ros1).unwrap();
        assert!(c.uses_builtin());
        assert!(c.decode(&data).is_ok());
        let c = MessageCodec::builtin("geometry_msgs/PoseStamped", Encoding::Ros1).unwrap();
        let mut w = Writer::ros1();
        let data = w
            .header(77, 5, 6, "map")
            .f64s(&[1.0, 2.0, 3.0, 0.0, 0.0, 0.0, 1.0])
            .done();
        let v = c.decode(&data).unwrap();
        assert_eq!(v.path("header.seq"), Some(&Value::U32(77)));
        assert_eq!(
            v.path("header.stamp").and_then(Value::as_nanos),
            Some(5_000_000_006)
        );
        assert_eq!(v.path("pose.orientation.w"), Some(&Value::F64(1.0)));
        let c = MessageCodec::builtin("geometry_msgs/PoseStamped", Encoding::Cdr).unwrap();
        let mut w = Writer::cdr(false);
        let data = w
            .header(0, -5, 6, "map")
            .f64s(&[1.0, 2.0, 3.0, 0.0, 0.0, 0.0, 1.0])
            .done();
        let v = c.decode(&data).unwrap();
        assert!(v.path("header.seq").is_none());
        assert_eq!(
            v.path("header.stamp").and_then(Value::as_nanos),
            Some(-4_999_999_994)
        );
        assert!(MessageCodec::builtin("nope/Nope", Encoding::Cdr).is_err());
        assert!(MessageCodec::builtin("std_msgs/Float64", Encoding::Raw).is_err());
    }

    #[test]
    fn corrupted_lengths_fail_fast_with_type_and_offset() {
        for (enc, new) in flavors() {
            let data = sink(&mut new(), enc == Encoding::Cdr);
            let c = codec(enc);
            // Find every u32 that is a length field by trying each 4-aligned position whose
            // value is small: overwrite it with a huge count and expect a clean error.
            let mut failures = 0;
            for at in 0..data.len().saturating_sub(3) {
                let mut bad = data.clone();
                let huge = if enc == Encoding::Cdr && bad[1] == 0 {
                    [0xff, 0xff, 0xff, 0xf0]
                } else {
                    [0xf0, 0xff, 0xff, 0xff]
                };
                bad[at..at + 4].copy_from_slice(&huge);
                if let Err(e) = c.decode(&bad) {
                    let msg = e.to_string();
                    assert!(msg.contains("p/Sink") && msg.contains("at byte"), "{msg}");
                    failures += 1;
                }
            }
            assert!(
                failures > 5,
                "{enc:?}: only {failures} corruptions detected"
            );
            for len in 0..data.len() {
                let e = c.decode(&data[..len]);
                assert!(
                    matches!(e, Err(Error::Decode { .. })),
                    "{enc:?} prefix {len} decoded"
                );
            }
        }
    }

    #[test]
    fn huge_count_names_field_and_offset() {
        let c = MessageCodec::builtin("velodyne_msgs/VelodyneScan", Encoding::Cdr).unwrap();
        let mut w = Writer::cdr(false);
        let data = w.header(0, 1, 2, "velodyne").u32(u32::MAX).done();
        let e = c.decode(&data).unwrap_err();
        match &e {
            Error::Decode {
                msg_type,
                offset,
                detail,
            } => {
                assert_eq!(msg_type, "velodyne_msgs/VelodyneScan");
                assert_eq!(*offset, 28);
                assert!(
                    detail.contains("packets") && detail.contains("4294967295"),
                    "{detail}"
                );
            }
            other => panic!("{other}"),
        }
    }

    #[test]
    fn error_names_the_field_path() {
        let def = "Item[] items\n===\nMSG: p/Item\nstring label\n";
        let c =
            MessageCodec::from_definition("p/List", Encoding::Ros1, def, DefinitionFormat::Ros1Msg)
                .unwrap();
        let data = Writer::ros1().u32(2).string("a").u32(0xffff).done();
        let e = c.decode(&data).unwrap_err().to_string();
        assert!(e.contains("field `items[1].label`"), "{e}");
        assert!(e.contains("p/List") && e.contains("at byte 9"), "{e}");
    }

    #[test]
    fn serializes_with_serde() {
        let c = codec(Encoding::Ros1);
        let v = c.decode(&sink(&mut Writer::ros1(), false)).unwrap();
        let j = serde_json::to_value(&v).unwrap();
        assert_eq!(j["i16"], -300);
        assert_eq!(j["s"], "héllo");
        assert_eq!(j["t"]["sec"], 1_700_000_000);
        assert_eq!(j["bytes"], serde_json::json!([9, 8, 7]));
        assert_eq!(j["inners"][1]["v"], 0.25);
        let keys: Vec<_> = j.as_object().unwrap().keys().take(3).cloned().collect();
        assert_eq!(keys.len(), 3);
    }

    #[test]
    fn decode_dynamic_compiles_on_the_fly() {
        let r = Registry::parse(
            "std_msgs/Float32",
            "float32 data\n",
            DefinitionFormat::Ros1Msg,
        )
        .unwrap();
        let v = decode_dynamic(
            &r,
            "std_msgs/Float32",
            Encoding::Ros1,
            &1.25f32.to_le_bytes(),
        )
        .unwrap();
        assert_eq!(v.get("data"), Some(&Value::F32(1.25)));
        assert!(decode_dynamic(&r, "std_msgs/Float32", Encoding::Other, &[]).is_err());
        assert!(decode_dynamic(&r, "std_msgs/Missing", Encoding::Ros1, &[]).is_err());
    }

    #[test]
    fn exponentially_nested_empty_types_fail_fast() {
        // T0 holds two T1, each two T2, ... T40 is empty: 2^40 values from no bytes.
        let mut def = String::from("p/T1 a\np/T1 b\n");
        for i in 1..40 {
            def += &format!("===\nMSG: p/T{i}\np/T{} a\np/T{} b\n", i + 1, i + 1);
        }
        def += "===\nMSG: p/T40\n";
        let c =
            MessageCodec::from_definition("p/T0", Encoding::Ros1, &def, DefinitionFormat::Ros1Msg)
                .unwrap();
        let t = std::time::Instant::now();
        let e = c.decode(&[]).unwrap_err().to_string();
        assert!(e.contains("expands to more values"), "{e}");
        assert!(t.elapsed().as_secs() < 5, "took {:?}", t.elapsed());
    }

    #[test]
    fn empty_structs_in_huge_arrays_are_rejected() {
        let def = "E[] es\n===\nMSG: p/E\n";
        let c =
            MessageCodec::from_definition("p/A", Encoding::Ros1, def, DefinitionFormat::Ros1Msg)
                .unwrap();
        assert!(c.decode(&u32::MAX.to_le_bytes()).is_err());
        let v = c.decode(&2u32.to_le_bytes()).unwrap();
        assert_eq!(
            v.get("es").and_then(Value::as_array).map(<[Value]>::len),
            Some(2)
        );
        assert!(c.decode(&100_000u32.to_le_bytes()).is_err());
    }
}
