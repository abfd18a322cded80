//! ROS1 md5sums of message definitions, computed the way genmsg does, so a connection
//! without an md5sum (ROS1 in MCAP) can still be matched against known types.
//!
//! MD5 itself is implemented here (RFC 1321) to avoid a dependency for a few hashes per log.

use std::collections::HashMap;
use std::fmt::Write as _;

use super::definition::{definition_error, ArrayKind, FieldType, Registry};
use crate::error::Result;

/// The ROS1 md5sum of `msg_type` (default: the registry's main type) as genmsg computes it:
/// constants, then fields, with nested message types replaced by their own md5sums.
pub fn ros1_md5sum(registry: &Registry, msg_type: Option<&str>) -> Result<String> {
    let name = msg_type.unwrap_or(registry.main_type()).to_string();
    let mut memo = HashMap::new();
    md5_of(registry, &name, &mut memo, 0)
}

fn md5_of(
    registry: &Registry,
    name: &str,
    memo: &mut HashMap<String, String>,
    depth: usize,
) -> Result<String> {
    if let Some(m) = memo.get(name) {
        return Ok(m.clone());
    }
    if depth > super::definition::MAX_NESTING {
        return Err(definition_error(name, "types nest too deeply to hash"));
    }
    let schema = registry
        .get(name)
        .ok_or_else(|| definition_error(name, "type missing from the registry"))?;
    let mut text = String::new();
    for c in &schema.constants {
        let _ = writeln!(text, "{} {}={}", c.type_name, c.name, c.value);
    }
    for f in &schema.fields {
        match &f.ty {
            FieldType::Message(t) => {
                let sub = md5_of(registry, t, memo, depth + 1)?;
                let _ = writeln!(text, "{sub} {}", f.name);
            }
            FieldType::Primitive(_) => {
                let suffix = match f.array {
                    ArrayKind::Scalar => String::new(),
                    ArrayKind::Fixed(n) => format!("[{n}]"),
                    ArrayKind::Dynamic => "[]".to_string(),
                    ArrayKind::Bounded(n) => format!("[<={n}]"),
                };
                let _ = writeln!(text, "{}{suffix} {}", f.spelled, f.name);
            }
        }
    }
    let digest = hex(&md5(text.trim_end_matches('\n').as_bytes()));
    memo.insert(name.to_string(), digest.clone());
    Ok(digest)
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().fold(String::with_capacity(32), |mut s, b| {
        let _ = write!(s, "{b:02x}");
        s
    })
}

/// MD5 digest of `data` (RFC 1321).
pub(crate) fn md5(data: &[u8]) -> [u8; 16] {
    const S: [u32; 64] = [
        7, 12, 17, 22, 7, 12, 17, 22, 7, 12, 17, 22, 7, 12, 17, 22, 5, 9, 14, 20, 5, 9, 14, 20, 5,
        9, 14, 20, 5, 9, 14, 20, 4, 11, 16, 23, 4, 11, 16, 23, 4, 11, 16, 23, 4, 11, 16, 23, 6, 10,
        15, 21, 6, 10, 15, 21, 6, 10, 15, 21, 6, 10, 15, 21,
    ];
    let k: [u32; 64] =
        std::array::from_fn(|i| ((i as f64 + 1.0).sin().abs() * 4294967296.0) as u32);
    let mut state: [u32; 4] = [0x67452301, 0xefcdab89, 0x98badcfe, 0x10325476];
    let mut msg = data.to_vec();
    let bit_len = (data.len() as u64).wrapping_mul(8);
    msg.push(0x80);
    while msg.len() % 64 != 56 {
        msg.push(0);
    }
    msg.extend_from_slice(&bit_len.to_le_bytes());
    for chunk in msg.chunks_exact(64) {
        let m: [u32; 16] = std::array::from_fn(|i| {
            u32::from_le_bytes([
                chunk[4 * i],
                chunk[4 * i + 1],
                chunk[4 * i + 2],
                chunk[4 * i + 3],
            ])
        });
        let [mut a, mut b, mut c, mut d] = state;
        for i in 0..64 {
            let (f, g) = match i / 16 {
                0 => ((b & c) | (!b & d), i),
                1 => ((d & b) | (!d & c), (5 * i + 1) % 16),
                2 => (b ^ c ^ d, (3 * i + 5) % 16),
                _ => (c ^ (b | !d), (7 * i) % 16),
            };
            let rotated = a
                .wrapping_add(f)
                .wrapping_add(k[i])
                .wrapping_add(m[g])
                .rotate_left(S[i]);
            a = d;
            d = c;
            c = b;
            b = b.wrapping_add(rotated);
        }
        state = [
            state[0].wrapping_add(a),
            state[1].wrapping_add(b),
            state[2].wrapping_add(c),
            state[3].wrapping_add(d),
        ];
    }
    let mut out = [0u8; 16];
    for (i, w) in state.iter().enumerate() {
        out[4 * i..4 * i + 4].copy_from_slice(&w.to_le_bytes());
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::types::DefinitionFormat;

    #[test]
    fn md5_vectors() {
        assert_eq!(hex(&md5(b"")), "d41d8cd98f00b204e9800998ecf8427e");
        assert_eq!(hex(&md5(b"abc")), "900150983cd24fb0d6963f7d28e17f72");
        let long =
            b"12345678901234567890123456789012345678901234567890123456789012345678901234567890";
        assert_eq!(hex(&md5(long)), "57edf4a22be3c955ac49da2e2107b67a");
    }

    #[test]
    fn velodyne_scan_md5_matches_ros1() {
        let text = "# Velodyne LIDAR scan packets.\n\nHeader           header         # standard ROS message header\n\
                    VelodynePacket[] packets        # vector of raw packets\n\
                    ================================================================================\n\
                    MSG: std_msgs/Header\nuint32 seq\ntime stamp\nstring frame_id\n\
                    ================================================================================\n\
                    MSG: velodyne_msgs/VelodynePacket\n# Raw Velodyne LIDAR packet.\n\n\
                    time stamp              # packet timestamp\nuint8[1206] data        # packet contents\n";
        let r = Registry::parse(
            "velodyne_msgs/VelodyneScan",
            text,
            DefinitionFormat::Ros1Msg,
        )
        .unwrap();
        assert_eq!(
            ros1_md5sum(&r, None).unwrap(),
            "50804fc9533a0e579e6322c04ae70566"
        );
        assert_eq!(
            ros1_md5sum(&r, Some("std_msgs/Header")).unwrap(),
            "2176decaecbce78abc3b96ef049fabed"
        );
    }

    #[test]
    fn constants_enter_the_md5() {
        // sensor_msgs/NavSatStatus from ROS1 noetic.
        let text = "int8 STATUS_NO_FIX =  -1        # unable to fix position\nint8 STATUS_FIX =      0\n\
                    int8 STATUS_SBAS_FIX = 1\nint8 STATUS_GBAS_FIX = 2\nint8 status\n\
                    uint16 SERVICE_GPS =     1\nuint16 SERVICE_GLONASS = 2\nuint16 SERVICE_COMPASS = 4\n\
                    uint16 SERVICE_GALILEO = 8\nuint16 service\n";
        let r =
            Registry::parse("sensor_msgs/NavSatStatus", text, DefinitionFormat::Ros1Msg).unwrap();
        assert_eq!(
            ros1_md5sum(&r, None).unwrap(),
            "331cdbddfa4bc96ffc3b9ad98900a54c"
        );
    }
}
