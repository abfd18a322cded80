//! Plain-text trajectory files: TUM (`timestamp tx ty tz qx qy qz qw`) and KITTI (twelve
//! numbers per line, the row-major 3×4 `[R|t]`). Lines starting with `#` and blank lines are
//! skipped; fields may be separated by spaces, tabs or commas. Every bad line is named.

use std::fmt::Write as _;

use thiserror::Error;

/// One TUM line.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TumRow {
    /// Seconds.
    pub t: f64,
    /// Position.
    pub xyz: [f64; 3],
    /// Orientation `[x, y, z, w]` as written.
    pub q_xyzw: [f64; 4],
}

/// A trajectory file that cannot be read.
#[derive(Debug, Error, PartialEq)]
pub enum TrajFileError {
    /// Wrong number of fields.
    #[error("line {line}: expected {expected} numbers ({layout}), found {found}")]
    FieldCount {
        /// 1-based line number.
        line: usize,
        /// Fields wanted.
        expected: usize,
        /// Fields present.
        found: usize,
        /// What the fields are.
        layout: &'static str,
    },
    /// A field is not a number, or not finite.
    #[error("line {line}, field {field}: `{text}` is not a finite number")]
    NotANumber {
        /// 1-based line number.
        line: usize,
        /// 1-based field number.
        field: usize,
        /// The field's text (truncated).
        text: String,
    },
    /// Nothing but comments.
    #[error("no poses: the file has no data lines")]
    Empty,
    /// Not UTF-8 text.
    #[error("byte {offset}: not UTF-8 text (a trajectory file is plain text)")]
    NotText {
        /// Offset of the first bad byte.
        offset: usize,
    },
}

const TUM_LAYOUT: &str = "timestamp tx ty tz qx qy qz qw";
const KITTI_LAYOUT: &str = "r11 r12 r13 tx r21 r22 r23 ty r31 r32 r33 tz";

/// Calls `f` with (1-based line number, trimmed text) of every data line.
fn for_each_line(
    bytes: &[u8],
    first_line: usize,
    mut f: impl FnMut(usize, &str) -> Result<(), TrajFileError>,
) -> Result<(), TrajFileError> {
    let text = std::str::from_utf8(bytes).map_err(|e| TrajFileError::NotText {
        offset: e.valid_up_to(),
    })?;
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    for (i, l) in text.split('\n').enumerate() {
        let l = l.trim();
        if !l.is_empty() && !l.starts_with('#') {
            f(first_line + i, l)?;
        }
    }
    Ok(())
}

fn is_sep(b: u8) -> bool {
    matches!(b, b' ' | b'\t' | b',' | b'\r')
}

fn fields<const N: usize>(
    line: usize,
    l: &str,
    layout: &'static str,
) -> Result<[f64; N], TrajFileError> {
    let mut out = [0.0; N];
    let mut k = 0;
    let b = l.as_bytes();
    let mut i = 0;
    while i < b.len() {
        while i < b.len() && is_sep(b[i]) {
            i += 1;
        }
        if i == b.len() {
            break;
        }
        let start = i;
        let (end, fast) = field_at(b, start);
        i = end;
        // Separators are ASCII, so the slice boundaries are character boundaries.
        let f = &l[start..i];
        if k < N {
            out[k] = match fast.map_or_else(|| f.parse::<f64>(), Ok) {
                Ok(v) if v.is_finite() => v,
                _ => {
                    return Err(TrajFileError::NotANumber {
                        line,
                        field: k + 1,
                        text: f.chars().take(40).collect(),
                    })
                }
            };
        }
        k += 1;
    }
    if k != N {
        return Err(TrajFileError::FieldCount {
            line,
            expected: N,
            found: k,
            layout,
        });
    }
    Ok(out)
}

/// Exactly `text.parse::<f64>()` for plain decimals (`[+-]digits[.digits]`) whose digits make
/// an integer of at most 2⁵³ with at most 22 after the point, which is what trajectory files
/// hold; `None` for anything else, which the caller hands to the general parser.
///
/// Why it is exact: the digits are an integer `m` and the point a power of ten `10^k`, both
/// exactly representable, and one IEEE division rounds `m / 10^k` correctly, as the standard
/// parser does (Clinger's fast path, without its general-case overhead: float parsing was a
/// third of evaluating 10 M poses).
#[cfg(test)]
fn decimal(text: &[u8]) -> Option<f64> {
    if text.is_empty() {
        return None;
    }
    match field_at(text, 0) {
        (end, v) if end == text.len() => v,
        _ => None,
    }
}

/// The end of the field starting at `start` (the next separator or the end of `b`), and its
/// value when it is a decimal [`decimal`] takes, found in the same pass over its bytes.
fn field_at(b: &[u8], start: usize) -> (usize, Option<f64>) {
    const POW10: [f64; 23] = [
        1e0, 1e1, 1e2, 1e3, 1e4, 1e5, 1e6, 1e7, 1e8, 1e9, 1e10, 1e11, 1e12, 1e13, 1e14, 1e15, 1e16,
        1e17, 1e18, 1e19, 1e20, 1e21, 1e22,
    ];
    let mut i = start;
    let negative = match b.get(i) {
        Some(b'-') => {
            i += 1;
            true
        }
        Some(b'+') => {
            i += 1;
            false
        }
        _ => false,
    };
    let mut m: u64 = 0;
    let (mut count, mut after_point, mut point, mut plain) = (0usize, 0usize, false, true);
    while i < b.len() {
        match b[i] {
            c @ b'0'..=b'9' => {
                count += 1;
                // Wrapping: past 19 digits the value is not used.
                m = m.wrapping_mul(10).wrapping_add(u64::from(c - b'0'));
                after_point += usize::from(point);
            }
            b'.' if !point => point = true,
            c if is_sep(c) => break,
            _ => plain = false,
        }
        i += 1;
    }
    if !plain || count == 0 || count > 19 || after_point >= POW10.len() || m > 1 << 53 {
        return (i, None);
    }
    let v = m as f64 / POW10[after_point];
    (i, Some(if negative { -v } else { v }))
}

/// Parses TUM lines from `bytes`, a piece of a file whose first line is line `first_line`
/// (so a file split at newlines can be parsed in parallel with the right line numbers).
pub fn parse_tum_part(bytes: &[u8], first_line: usize) -> Result<Vec<TumRow>, TrajFileError> {
    let mut out = Vec::with_capacity(bytes.len() / 64);
    for_each_line(bytes, first_line, |line, l| {
        let f: [f64; 8] = fields(line, l, TUM_LAYOUT)?;
        out.push(TumRow {
            t: f[0],
            xyz: [f[1], f[2], f[3]],
            q_xyzw: [f[4], f[5], f[6], f[7]],
        });
        Ok(())
    })?;
    Ok(out)
}

/// Parses KITTI lines from a piece of a file (see [`parse_tum_part`]).
pub fn parse_kitti_part(bytes: &[u8], first_line: usize) -> Result<Vec<[f64; 12]>, TrajFileError> {
    let mut out = Vec::with_capacity(bytes.len() / 120);
    for_each_line(bytes, first_line, |line, l| {
        out.push(fields::<12>(line, l, KITTI_LAYOUT)?);
        Ok(())
    })?;
    Ok(out)
}

/// Parses a TUM trajectory.
pub fn parse_tum(bytes: &[u8]) -> Result<Vec<TumRow>, TrajFileError> {
    let out = parse_tum_part(bytes, 1)?;
    if out.is_empty() {
        return Err(TrajFileError::Empty);
    }
    Ok(out)
}

/// Parses a KITTI pose file into row-major 3×4 matrices.
pub fn parse_kitti(bytes: &[u8]) -> Result<Vec<[f64; 12]>, TrajFileError> {
    let out = parse_kitti_part(bytes, 1)?;
    if out.is_empty() {
        return Err(TrajFileError::Empty);
    }
    Ok(out)
}

/// Writes TUM text with round-trip precision (shortest representation that reads back equal).
pub fn write_tum(rows: &[TumRow]) -> String {
    let mut s = String::with_capacity(rows.len() * 96);
    s.push_str("# timestamp tx ty tz qx qy qz qw\n");
    for r in rows {
        let _ = writeln!(
            s,
            "{} {} {} {} {} {} {} {}",
            r.t, r.xyz[0], r.xyz[1], r.xyz[2], r.q_xyzw[0], r.q_xyzw[1], r.q_xyzw[2], r.q_xyzw[3]
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn reads_tum_with_comments_and_separators() {
        let t = b"# header\n1.5 1 2 3 0 0 0 1\n\n2,1,2,3,0,0,0.1,0.99\n";
        let r = parse_tum(t).unwrap();
        assert_eq!(r.len(), 2);
        assert_eq!(r[1].t, 2.0);
        assert_eq!(r[1].q_xyzw[2], 0.1);
    }

    #[test]
    fn names_the_bad_line_and_field() {
        assert_eq!(
            parse_tum(b"1 2 3 4 5 6 7 8\n2 2 3 4 5 6 7\n").unwrap_err(),
            TrajFileError::FieldCount {
                line: 2,
                expected: 8,
                found: 7,
                layout: TUM_LAYOUT
            }
        );
        let e = parse_tum(b"1 2 3 nan 5 6 7 8\n").unwrap_err();
        assert_eq!(
            e.to_string(),
            "line 1, field 4: `nan` is not a finite number"
        );
        assert_eq!(parse_kitti(b"# only\n").unwrap_err(), TrajFileError::Empty);
        assert_eq!(
            parse_kitti(b"1 0 0 0 0 1 0 0 0 0 1 \xff").unwrap_err(),
            TrajFileError::NotText { offset: 22 }
        );
    }

    #[test]
    fn the_decimal_fast_path_takes_what_trajectory_files_hold() {
        for (text, want) in [
            ("1700000000.000000", 1_700_000_000.0f64),
            ("-0.000", -0.0),
            ("0.123456789", 0.123456789),
            ("+2.5", 2.5),
            ("7.", 7.0),
            (".25", 0.25),
        ] {
            let got = decimal(text.as_bytes()).unwrap();
            assert_eq!(got.to_bits(), want.to_bits(), "{text}");
        }
        // Left to the general parser: exponents, words, too many digits, a lone point.
        for text in [
            "1e5",
            "inf",
            "nan",
            "12345678901234567890",
            "9007199254740993",
            ".",
            "-",
            "1.2.3",
        ] {
            assert_eq!(decimal(text.as_bytes()), None, "{text}");
        }
    }

    proptest! {
        #[test]
        fn tum_round_trips(rows in proptest::collection::vec(proptest::array::uniform8(-1e6f64..1e6), 1..20)) {
            let rows: Vec<TumRow> = rows.iter().map(|f| TumRow { t: f[0], xyz: [f[1], f[2], f[3]], q_xyzw: [f[4], f[5], f[6], f[7]] }).collect();
            prop_assert_eq!(parse_tum(write_tum(&rows).as_bytes()).unwrap(), rows);
        }

        /// The fast path is the standard parser, bit for bit, on every decimal it takes.
        #[test]
        fn decimals_parse_exactly_as_the_standard_parser(
            sign in "[+-]?",
            int in "[0-9]{0,12}",
            frac in proptest::option::of("[0-9]{0,12}"),
        ) {
            let text = match &frac {
                Some(f) => format!("{sign}{int}.{f}"),
                None => format!("{sign}{int}"),
            };
            match (decimal(text.as_bytes()), text.parse::<f64>()) {
                (Some(fast), Ok(std)) => prop_assert_eq!(fast.to_bits(), std.to_bits(), "{}", text),
                (Some(fast), Err(_)) => prop_assert!(false, "{text} gave {fast}, the standard parser an error"),
                (None, _) => {}
            }
        }

        #[test]
        fn never_panics(bytes in proptest::collection::vec(any::<u8>(), 0..300)) {
            let _ = parse_tum(&bytes);
            let _ = parse_kitti(&bytes);
        }
    }
}
