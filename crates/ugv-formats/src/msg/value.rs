//! The dynamic value tree produced by decoding a message against its definition.

use std::sync::Arc;

use serde::ser::{SerializeMap, SerializeSeq, SerializeStruct};

/// A decoded field value. Byte arrays (`uint8[]`, `byte[]`, `char[]`) are one [`Value::Bytes`]
/// rather than one value per byte.
#[derive(Debug, Clone, PartialEq)]
pub enum Value {
    /// `bool`.
    Bool(bool),
    /// `int8` (and ROS1 `byte`).
    I8(i8),
    /// `uint8`, `char` (and ROS2 `byte`).
    U8(u8),
    /// `int16`.
    I16(i16),
    /// `uint16`.
    U16(u16),
    /// `int32`.
    I32(i32),
    /// `uint32`.
    U32(u32),
    /// `int64`.
    I64(i64),
    /// `uint64`.
    U64(u64),
    /// `float32`.
    F32(f32),
    /// `float64`.
    F64(f64),
    /// `string` or `wstring`; invalid UTF-8 is replaced, not rejected.
    String(String),
    /// ROS1 `time` (u32 sec) or ROS2 `builtin_interfaces/Time` (i32 sec).
    Time {
        /// Seconds.
        sec: i64,
        /// Nanoseconds within the second.
        nsec: u32,
    },
    /// ROS1 `duration` (i32, i32) or ROS2 `builtin_interfaces/Duration` (i32, u32).
    Duration {
        /// Seconds.
        sec: i64,
        /// Nanoseconds.
        nsec: i64,
    },
    /// An array of bytes.
    Bytes(Vec<u8>),
    /// Any other array, fixed or dynamic.
    Array(Vec<Value>),
    /// A nested message.
    Struct(Struct),
}

/// A message value: field names shared with the schema's decode plan, values in order.
#[derive(Debug, Clone, PartialEq)]
pub struct Struct {
    names: Arc<[Box<str>]>,
    values: Vec<Value>,
}

impl Struct {
    /// Builds a struct; missing names or values are dropped so both stay the same length.
    pub fn new(names: Arc<[Box<str>]>, mut values: Vec<Value>) -> Struct {
        values.truncate(names.len());
        Struct { names, values }
    }

    /// The value of field `name`.
    pub fn get(&self, name: &str) -> Option<&Value> {
        self.names
            .iter()
            .position(|n| &**n == name)
            .and_then(|i| self.values.get(i))
    }

    /// Field names and values in wire order.
    pub fn iter(&self) -> impl Iterator<Item = (&str, &Value)> {
        self.names.iter().map(|n| &**n).zip(self.values.iter())
    }

    /// Field values in wire order.
    pub fn values(&self) -> &[Value] {
        &self.values
    }

    /// Field names in wire order.
    pub fn names(&self) -> impl Iterator<Item = &str> {
        self.names.iter().map(|n| &**n).take(self.values.len())
    }

    /// Number of fields.
    pub fn len(&self) -> usize {
        self.values.len()
    }

    /// True for a message without fields.
    pub fn is_empty(&self) -> bool {
        self.values.is_empty()
    }
}

impl Value {
    /// Field `name` of a struct value.
    pub fn get(&self, name: &str) -> Option<&Value> {
        self.as_struct()?.get(name)
    }

    /// A nested field by dotted path, e.g. `header.stamp` or `transforms.0.child_frame_id`.
    pub fn path(&self, path: &str) -> Option<&Value> {
        path.split('.')
            .filter(|p| !p.is_empty())
            .try_fold(self, |v, part| match v {
                Value::Struct(s) => s.get(part),
                Value::Array(a) => a.get(part.parse::<usize>().ok()?),
                _ => None,
            })
    }

    /// The struct, when this is one.
    pub fn as_struct(&self) -> Option<&Struct> {
        match self {
            Value::Struct(s) => Some(s),
            _ => None,
        }
    }

    /// The elements, when this is a non-byte array.
    pub fn as_array(&self) -> Option<&[Value]> {
        match self {
            Value::Array(a) => Some(a),
            _ => None,
        }
    }

    /// The bytes, when this is a byte array.
    pub fn as_bytes(&self) -> Option<&[u8]> {
        match self {
            Value::Bytes(b) => Some(b),
            _ => None,
        }
    }

    /// The text, when this is a string.
    pub fn as_str(&self) -> Option<&str> {
        match self {
            Value::String(s) => Some(s),
            _ => None,
        }
    }

    /// Any number (or bool) as f64; 64-bit integers may round.
    pub fn as_f64(&self) -> Option<f64> {
        Some(match *self {
            Value::F64(v) => v,
            Value::F32(v) => v as f64,
            _ => return self.as_i128().map(|v| v as f64),
        })
    }

    /// Any integer (or bool) as i64, when it fits.
    pub fn as_i64(&self) -> Option<i64> {
        self.as_i128().and_then(|v| i64::try_from(v).ok())
    }

    /// Any integer (or bool) as u64, when it fits.
    pub fn as_u64(&self) -> Option<u64> {
        self.as_i128().and_then(|v| u64::try_from(v).ok())
    }

    fn as_i128(&self) -> Option<i128> {
        Some(match *self {
            Value::Bool(v) => v as i128,
            Value::I8(v) => v as i128,
            Value::U8(v) => v as i128,
            Value::I16(v) => v as i128,
            Value::U16(v) => v as i128,
            Value::I32(v) => v as i128,
            Value::U32(v) => v as i128,
            Value::I64(v) => v as i128,
            Value::U64(v) => v as i128,
            _ => return None,
        })
    }

    /// A time or duration as signed nanoseconds (`None` on overflow).
    pub fn as_nanos(&self) -> Option<i64> {
        let (sec, nsec) = match *self {
            Value::Time { sec, nsec } => (sec, nsec as i64),
            Value::Duration { sec, nsec } => (sec, nsec),
            _ => return None,
        };
        sec.checked_mul(1_000_000_000)?.checked_add(nsec)
    }
}

impl serde::Serialize for Value {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            Value::Bool(v) => s.serialize_bool(*v),
            Value::I8(v) => s.serialize_i8(*v),
            Value::U8(v) => s.serialize_u8(*v),
            Value::I16(v) => s.serialize_i16(*v),
            Value::U16(v) => s.serialize_u16(*v),
            Value::I32(v) => s.serialize_i32(*v),
            Value::U32(v) => s.serialize_u32(*v),
            Value::I64(v) => s.serialize_i64(*v),
            Value::U64(v) => s.serialize_u64(*v),
            Value::F32(v) => s.serialize_f32(*v),
            Value::F64(v) => s.serialize_f64(*v),
            Value::String(v) => s.serialize_str(v),
            Value::Time { sec, nsec } => {
                let mut st = s.serialize_struct("Time", 2)?;
                st.serialize_field("sec", sec)?;
                st.serialize_field("nsec", nsec)?;
                st.end()
            }
            Value::Duration { sec, nsec } => {
                let mut st = s.serialize_struct("Duration", 2)?;
                st.serialize_field("sec", sec)?;
                st.serialize_field("nsec", nsec)?;
                st.end()
            }
            Value::Bytes(b) => s.serialize_bytes(b),
            Value::Array(a) => {
                let mut seq = s.serialize_seq(Some(a.len()))?;
                for v in a {
                    seq.serialize_element(v)?;
                }
                seq.end()
            }
            Value::Struct(st) => st.serialize(s),
        }
    }
}

impl serde::Serialize for Struct {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut map = s.serialize_map(Some(self.len()))?;
        for (k, v) in self.iter() {
            map.serialize_entry(k, v)?;
        }
        map.end()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn accessors_and_paths() {
        let names: Arc<[Box<str>]> = vec!["a".into(), "b".into()].into();
        let inner = Value::Struct(Struct::new(
            names.clone(),
            vec![Value::I8(-3), Value::Time { sec: -1, nsec: 5 }],
        ));
        let outer = Value::Struct(Struct::new(
            names,
            vec![Value::Array(vec![inner]), Value::Bytes(vec![1, 2])],
        ));
        assert_eq!(outer.path("a.0.a").and_then(Value::as_i64), Some(-3));
        assert_eq!(
            outer.path("a.0.b").and_then(Value::as_nanos),
            Some(-999_999_995)
        );
        assert_eq!(
            outer.get("b").and_then(Value::as_bytes),
            Some(&[1u8, 2][..])
        );
        assert!(outer.path("a.1").is_none());
        assert_eq!(Value::U64(u64::MAX).as_i64(), None);
        assert_eq!(Value::I8(-1).as_u64(), None);
        assert_eq!(Value::F32(0.5).as_f64(), Some(0.5));
        let s = outer.as_struct().unwrap();
        assert_eq!(s.names().collect::<Vec<_>>(), ["a", "b"]);
        assert_eq!(s.len(), 2);
    }
}
