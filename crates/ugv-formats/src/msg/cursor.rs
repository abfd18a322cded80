//! A bounds-checked reader over one serialized message, shared by the typed and dynamic
//! decoders: one code path for ROS1 and CDR, the flavor deciding endianness and alignment.

use crate::error::Error;
use crate::types::Encoding;

/// The wire flavor of a message.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Flavor {
    /// ROS1: little endian, packed, time = u32 sec.
    Ros1,
    /// ROS2 CDR (XCDR1): primitives aligned to their size, time = i32 sec.
    Cdr {
        /// True for the CDR_BE encapsulation.
        big_endian: bool,
    },
}

impl Flavor {
    /// The flavor of a message of `encoding` (for CDR, read from its encapsulation header).
    pub fn detect(encoding: Encoding, data: &[u8]) -> crate::error::Result<Flavor> {
        Cursor::new(encoding, data)
            .map(|c| c.flavor())
            .map_err(|f| f.into_error(encoding_name(encoding)))
    }
}

/// Where a failure happened inside the message: field names and array indices, innermost last
/// once reversed.
#[derive(Debug)]
enum Seg {
    Field(Box<str>),
    Index(usize),
}

/// A decode failure before it is given the message type. Boxed so that the `Result`s of
/// the hot path stay two words wide.
#[derive(Debug)]
pub(crate) struct Fail(Box<FailInner>);

#[derive(Debug)]
struct FailInner {
    offset: usize,
    detail: String,
    path: Vec<Seg>,
}

/// Result of one read.
pub(crate) type R<T> = Result<T, Fail>;

impl Fail {
    /// A failure at byte `offset` of the message.
    pub(crate) fn new(offset: usize, detail: String) -> Fail {
        Fail(Box::new(FailInner {
            offset,
            detail,
            path: Vec::new(),
        }))
    }

    /// Records that the failure happened inside field `name` (called while unwinding).
    #[cold]
    pub(crate) fn in_field(mut self, name: &str) -> Fail {
        self.0.path.push(Seg::Field(name.into()));
        self
    }

    /// Records that the failure happened inside array element `i` (called while unwinding).
    #[cold]
    pub(crate) fn at_index(mut self, i: usize) -> Fail {
        self.0.path.push(Seg::Index(i));
        self
    }

    /// The crate error, naming the message type, the byte offset and the field path.
    pub(crate) fn into_error(self, msg_type: &str) -> Error {
        let inner = *self.0;
        let mut path = String::new();
        for seg in inner.path.iter().rev() {
            match seg {
                Seg::Field(n) => {
                    if !path.is_empty() {
                        path.push('.');
                    }
                    path.push_str(n);
                }
                Seg::Index(i) => path.push_str(&format!("[{i}]")),
            }
        }
        let detail = if path.is_empty() {
            inner.detail
        } else {
            format!("field `{path}`: {}", inner.detail)
        };
        Error::Decode {
            msg_type: msg_type.to_string(),
            offset: inner.offset,
            detail,
        }
    }
}

/// Most elements of zero wire size (empty messages) one array may hold.
pub(crate) const MAX_EMPTY_ELEMENTS: usize = 4096;

/// Reads primitives from a message, checking every length against what remains.
#[derive(Debug, Clone)]
pub(crate) struct Cursor<'a> {
    data: &'a [u8],
    pos: usize,
    /// Alignment is relative to here: just after the CDR encapsulation header.
    origin: usize,
    cdr: bool,
    big: bool,
}

macro_rules! read_num {
    ($($name:ident: $t:ty),* $(,)?) => {$(
        /// Reads one value, aligned in CDR.
        #[inline]
        pub(crate) fn $name(&mut self) -> R<$t> {
            const N: usize = std::mem::size_of::<$t>();
            self.align(N)?;
            let b = self.array::<N>(stringify!($t))?;
            Ok(if self.big { <$t>::from_be_bytes(b) } else { <$t>::from_le_bytes(b) })
        }
    )*};
}

impl<'a> Cursor<'a> {
    /// A cursor over `data` for `encoding`; for CDR, checks and skips the encapsulation header.
    pub(crate) fn new(encoding: Encoding, data: &'a [u8]) -> R<Cursor<'a>> {
        match encoding {
            Encoding::Ros1 => Ok(Cursor {
                data,
                pos: 0,
                origin: 0,
                cdr: false,
                big: false,
            }),
            Encoding::Cdr => {
                let Some(header) = data.first_chunk::<4>() else {
                    return Err(Fail::new(
                        0,
                        format!("CDR message of {} bytes is shorter than its 4-byte encapsulation header", data.len()),
                    ));
                };
                let big = match (header[0], header[1]) {
                    (0, 0) => true,
                    (0, 1) => false,
                    (a, b) => {
                        return Err(Fail::new(
                            0,
                            format!(
                                "unsupported CDR encapsulation 0x{a:02x}{b:02x} (supported: 0x0000 CDR_BE, 0x0001 CDR_LE)"
                            ),
                        ))
                    }
                };
                Ok(Cursor {
                    data,
                    pos: 4,
                    origin: 4,
                    cdr: true,
                    big,
                })
            }
            other => Err(Fail::new(
                0,
                format!(
                    "payload encoding `{}` is neither ROS1 nor CDR, so it cannot be decoded as a message",
                    encoding_name(other)
                ),
            )),
        }
    }

    /// The flavor being read.
    pub(crate) fn flavor(&self) -> Flavor {
        if self.cdr {
            Flavor::Cdr {
                big_endian: self.big,
            }
        } else {
            Flavor::Ros1
        }
    }

    /// True for ROS1 serialization.
    #[inline]
    pub(crate) fn is_ros1(&self) -> bool {
        !self.cdr
    }

    /// Bytes left.
    #[inline]
    pub(crate) fn remaining(&self) -> usize {
        self.data.len() - self.pos
    }

    /// A failure at the current offset.
    #[cold]
    /// Length of the whole message.
    pub(crate) fn len(&self) -> usize {
        self.data.len()
    }

    pub(crate) fn fail(&self, detail: String) -> Fail {
        Fail::new(self.pos, detail)
    }

    /// Skips CDR padding so the next read of `n` bytes is aligned; nothing in ROS1.
    #[inline]
    pub(crate) fn align(&mut self, n: usize) -> R<()> {
        if self.cdr && n > 1 {
            let rel = self.pos - self.origin;
            let pad = (n - rel % n) % n;
            if pad > self.remaining() {
                return Err(self.fail(format!(
                    "alignment padding of {pad} bytes runs past the end"
                )));
            }
            self.pos += pad;
        }
        Ok(())
    }

    /// The next `n` bytes.
    #[inline]
    pub(crate) fn take(&mut self, n: usize, what: &str) -> R<&'a [u8]> {
        if n > self.remaining() {
            return Err(self.short(what, n));
        }
        let s = &self.data[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }

    #[inline]
    fn array<const N: usize>(&mut self, what: &str) -> R<[u8; N]> {
        match self.data[self.pos..].first_chunk::<N>() {
            Some(b) => {
                self.pos += N;
                Ok(*b)
            }
            None => Err(self.short(what, N)),
        }
    }

    #[cold]
    fn short(&self, what: &str, n: usize) -> Fail {
        self.fail(format!(
            "{what} needs {n} bytes but only {} remain",
            self.remaining()
        ))
    }

    read_num!(u16: u16, i16: i16, u32: u32, i32: i32, u64: u64, i64: i64, f32: f32, f64: f64);

    /// One byte.
    #[inline]
    pub(crate) fn u8(&mut self) -> R<u8> {
        Ok(self.array::<1>("uint8")?[0])
    }

    /// One signed byte.
    #[inline]
    pub(crate) fn i8(&mut self) -> R<i8> {
        Ok(self.array::<1>("int8")?[0] as i8)
    }

    /// A bool: any non-zero byte is true.
    #[inline]
    pub(crate) fn bool(&mut self) -> R<bool> {
        Ok(self.array::<1>("bool")?[0] != 0)
    }

    /// An array or sequence count, checked against the bytes left assuming each element needs
    /// at least `min_elem` bytes. Elements of no bytes (empty messages) are capped at
    /// [`MAX_EMPTY_ELEMENTS`] so a corrupted count cannot allocate or spin for billions.
    #[inline]
    pub(crate) fn seq_len(&mut self, min_elem: usize, what: &str) -> R<usize> {
        let at = {
            self.align(4)?;
            self.pos
        };
        let n = self.u32()? as usize;
        self.check_count(n, min_elem, what).map_err(|e| {
            let mut e = e;
            e.0.offset = at;
            e
        })?;
        Ok(n)
    }

    /// Fails when `n` elements of at least `min_elem` bytes cannot fit in what remains.
    #[inline]
    pub(crate) fn check_count(&self, n: usize, min_elem: usize, what: &str) -> R<()> {
        let fits = if min_elem == 0 {
            n <= MAX_EMPTY_ELEMENTS.max(self.remaining())
        } else {
            (n as u64).saturating_mul(min_elem as u64) <= self.remaining() as u64
        };
        if !fits {
            return Err(self.fail(format!(
                "{what} count {n} needs at least {} bytes but only {} remain",
                (n as u64).saturating_mul(min_elem.max(1) as u64),
                self.remaining()
            )));
        }
        Ok(())
    }

    /// A string's bytes without the CDR NUL terminator. CDR lengths count the terminator;
    /// a zero length (written by some non-ROS serializers) is read as empty.
    #[inline]
    pub(crate) fn string(&mut self) -> R<&'a [u8]> {
        self.align(4)?;
        let at = self.pos;
        let n = self.u32()? as usize;
        let bytes = self.take(n, "string").map_err(|mut e| {
            e.0.offset = at;
            e.0.detail = format!(
                "string length {n} exceeds the {} bytes remaining",
                self.remaining()
            );
            e
        })?;
        Ok(if self.cdr {
            match bytes.split_last() {
                Some((0, rest)) => rest,
                _ => bytes,
            }
        } else {
            bytes
        })
    }

    /// A string as owned text; invalid UTF-8 is replaced rather than failing the message.
    #[inline]
    pub(crate) fn string_owned(&mut self) -> R<String> {
        let b = self.string()?;
        Ok(match std::str::from_utf8(b) {
            Ok(s) => s.to_owned(),
            Err(_) => String::from_utf8_lossy(b).into_owned(),
        })
    }

    /// A CDR `wstring`: a count of characters, each a 4-byte code unit (Fast-CDR `wchar_t`).
    /// ROS1 has no wstring; it is read there like a string.
    pub(crate) fn wstring_owned(&mut self) -> R<String> {
        if !self.cdr {
            return self.string_owned();
        }
        let n = self.seq_len(4, "wstring")?;
        let mut s = String::with_capacity(n);
        for _ in 0..n {
            let c = self.u32()?;
            if c != 0 {
                s.push(char::from_u32(c).unwrap_or(char::REPLACEMENT_CHARACTER));
            }
        }
        Ok(s)
    }

    /// ROS1 `time` (u32, u32) or ROS2 `builtin_interfaces/Time` (i32, u32): (sec, nsec).
    #[inline]
    pub(crate) fn time(&mut self) -> R<(i64, u32)> {
        let sec = if self.cdr {
            self.i32()? as i64
        } else {
            self.u32()? as i64
        };
        Ok((sec, self.u32()?))
    }

    /// ROS1 `duration` (i32, i32) or ROS2 `builtin_interfaces/Duration` (i32, u32).
    #[inline]
    pub(crate) fn duration(&mut self) -> R<(i64, i64)> {
        let sec = self.i32()? as i64;
        let nsec = if self.cdr {
            self.u32()? as i64
        } else {
            self.i32()? as i64
        };
        Ok((sec, nsec))
    }

    /// A time as signed nanoseconds; both wire forms fit i64 without overflow.
    #[inline]
    pub(crate) fn stamp_ns(&mut self) -> R<i64> {
        let (sec, nsec) = self.time()?;
        Ok(sec * 1_000_000_000 + nsec as i64)
    }

    /// `N` consecutive f64 (one alignment, then packed).
    #[inline]
    pub(crate) fn f64_array<const N: usize>(&mut self) -> R<[f64; N]> {
        self.align(8)?;
        let bytes = self.take(N * 8, "float64 array")?;
        let mut out = [0f64; N];
        for (o, b) in out.iter_mut().zip(bytes.chunks_exact(8)) {
            let mut a = [0u8; 8];
            a.copy_from_slice(b);
            *o = if self.big {
                f64::from_be_bytes(a)
            } else {
                f64::from_le_bytes(a)
            };
        }
        Ok(out)
    }

    /// A dynamic `float64[]`.
    pub(crate) fn f64_vec(&mut self) -> R<Vec<f64>> {
        let n = self.seq_len(8, "float64[]")?;
        // CDR pads before the first element only: an empty sequence has no padding.
        if n > 0 {
            self.align(8)?;
        }
        let bytes = self.take(n * 8, "float64[]")?;
        let big = self.big;
        Ok(bytes
            .chunks_exact(8)
            .map(|b| {
                let mut a = [0u8; 8];
                a.copy_from_slice(b);
                if big {
                    f64::from_be_bytes(a)
                } else {
                    f64::from_le_bytes(a)
                }
            })
            .collect())
    }

    /// A dynamic byte array, borrowed.
    #[inline]
    pub(crate) fn byte_seq(&mut self, what: &str) -> R<&'a [u8]> {
        let n = self.seq_len(1, what)?;
        self.take(n, what)
    }
}

/// Lower-case encoding name for messages.
pub(crate) fn encoding_name(e: Encoding) -> &'static str {
    match e {
        Encoding::Ros1 => "ros1",
        Encoding::Cdr => "cdr",
        Encoding::Raw => "raw",
        Encoding::Other => "other",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cdr_alignment_is_relative_to_the_end_of_the_header() {
        // u8, then u32 at relative offset 4, then f64 at relative 8.
        let mut d = vec![0, 1, 0, 0, 7, 0xee, 0xee, 0xee, 1, 0, 0, 0];
        d.extend_from_slice(&2.5f64.to_le_bytes());
        let mut c = Cursor::new(Encoding::Cdr, &d).unwrap();
        assert_eq!(c.u8().unwrap(), 7);
        assert_eq!(c.u32().unwrap(), 1);
        assert_eq!(c.f64().unwrap(), 2.5);
        assert_eq!(c.remaining(), 0);
        assert_eq!(c.flavor(), Flavor::Cdr { big_endian: false });
        assert_eq!(
            Flavor::detect(Encoding::Cdr, &[0, 0, 0, 0]).unwrap(),
            Flavor::Cdr { big_endian: true }
        );
        assert_eq!(Flavor::detect(Encoding::Ros1, &[]).unwrap(), Flavor::Ros1);
        assert!(Flavor::detect(Encoding::Cdr, &[0]).is_err());
    }

    #[test]
    fn big_endian_and_strings() {
        let d = [0, 0, 0, 0, 0, 0, 0, 3, b'h', b'i', 0, 0, 0x12, 0x34];
        let mut c = Cursor::new(Encoding::Cdr, &d).unwrap();
        assert_eq!(c.string_owned().unwrap(), "hi");
        assert_eq!(c.u16().unwrap(), 0x1234);
        let d = [2, 0, 0, 0, b'h', b'i'];
        let mut c = Cursor::new(Encoding::Ros1, &d).unwrap();
        assert_eq!(c.string_owned().unwrap(), "hi");
    }

    #[test]
    fn bad_headers_and_lengths() {
        assert!(Cursor::new(Encoding::Cdr, &[0, 1]).is_err());
        assert!(Cursor::new(Encoding::Cdr, &[0, 3, 0, 0]).is_err());
        assert!(Cursor::new(Encoding::Raw, &[]).is_err());
        let d = [0xff, 0xff, 0xff, 0xff, 1];
        let e = Cursor::new(Encoding::Ros1, &d)
            .unwrap()
            .string()
            .unwrap_err()
            .into_error("t");
        assert!(e.to_string().contains("at byte 0"), "{e}");
        let e = Cursor::new(Encoding::Ros1, &d)
            .unwrap()
            .seq_len(8, "x")
            .unwrap_err()
            .into_error("t");
        assert!(e.to_string().contains("count 4294967295"), "{e}");
        let mut c = Cursor::new(Encoding::Cdr, &[0, 1, 0, 0, 1]).unwrap();
        c.u8().unwrap();
        assert!(c.u32().is_err());
    }

    #[test]
    fn times() {
        let mut d = vec![0, 1, 0, 0];
        d.extend_from_slice(&(-2i32).to_le_bytes());
        d.extend_from_slice(&5u32.to_le_bytes());
        assert_eq!(
            Cursor::new(Encoding::Cdr, &d).unwrap().stamp_ns().unwrap(),
            -1_999_999_995
        );
        let d: Vec<u8> = [u32::MAX.to_le_bytes(), 999_999_999u32.to_le_bytes()].concat();
        assert_eq!(
            Cursor::new(Encoding::Ros1, &d).unwrap().stamp_ns().unwrap(),
            u32::MAX as i64 * 1_000_000_000 + 999_999_999
        );
    }
}
