//! libpcap captures: the file header (magic, byte order, timestamp unit, link type) and the
//! record walk, which ends at the first record that does not fit and reports it as damage.

use super::walk::{Ctx, OnPacket, Order};
use crate::error::Result;

/// Byte order and timestamp unit of a libpcap file, from its magic.
#[derive(Debug, Clone, Copy)]
pub(super) struct PcapKind {
    order: Order,
    nanos: bool,
}

impl PcapKind {
    pub(super) fn from_magic(m: &[u8]) -> Option<PcapKind> {
        let (order, nanos) = match m {
            [0xd4, 0xc3, 0xb2, 0xa1] => (Order::Le, false),
            [0xa1, 0xb2, 0xc3, 0xd4] => (Order::Be, false),
            [0x4d, 0x3c, 0xb2, 0xa1] => (Order::Le, true),
            [0xa1, 0xb2, 0x3c, 0x4d] => (Order::Be, true),
            _ => return None,
        };
        Some(PcapKind { order, nanos })
    }
}

pub(super) const PCAP_HEADER_LEN: usize = 24;
pub(super) const PCAP_RECORD_HEADER_LEN: usize = 16;

pub(super) fn parse_pcap<'a>(
    b: &'a [u8],
    ctx: &mut Ctx<'_>,
    on: &mut OnPacket<'a, '_>,
) -> Result<()> {
    let kind = b
        .get(..4)
        .and_then(PcapKind::from_magic)
        .ok_or_else(|| ctx.malformed(0, "bad pcap magic".into()))?;
    let o = kind.order;
    if b.len() < PCAP_HEADER_LEN {
        return Err(ctx.malformed(
            0,
            format!(
                "pcap global header needs {PCAP_HEADER_LEN} bytes but the file has {}",
                b.len()
            ),
        ));
    }
    let (Some(major), Some(minor), Some(link)) = (o.u16(b, 4), o.u16(b, 6), o.u32(b, 20)) else {
        return Err(ctx.malformed(0, "unreadable pcap global header".into()));
    };
    if major != 2 {
        return Err(ctx.malformed(
            4,
            format!("pcap version {major}.{minor}; only version 2.x exists"),
        ));
    }
    // The upper 16 bits carry FCS-length flags; lengths come from the IP/UDP headers, so a
    // trailing FCS never matters.
    let linktype = link & 0xffff;
    let mut off = PCAP_HEADER_LEN;
    while let Some(rest) = b.len().checked_sub(off).filter(|&r| r > 0) {
        if rest < PCAP_RECORD_HEADER_LEN {
            ctx.damaged(
                off,
                format!(
                    "pcap record header needs {PCAP_RECORD_HEADER_LEN} bytes but only {rest} \
                     remain (truncated capture)"
                ),
            );
            break;
        }
        let (Some(sec), Some(frac), Some(incl), Some(orig)) = (
            o.u32(b, off),
            o.u32(b, off + 4),
            o.u32(b, off + 8),
            o.u32(b, off + 12),
        ) else {
            break;
        };
        let avail = rest - PCAP_RECORD_HEADER_LEN;
        let frame = usize::try_from(incl).ok().and_then(|n| {
            let start = off + PCAP_RECORD_HEADER_LEN;
            Some((b.get(start..start.checked_add(n)?)?, start + n))
        });
        let Some((frame, next)) = frame else {
            // More than the snap length cannot have been captured: a garbled header (the
            // first record's, often), not a cut tail; say which.
            let what = match o.u32(b, 16).filter(|&snap| snap > 0 && incl > snap) {
                Some(snap) => format!(
                    "pcap record header declares {incl} captured bytes, expected at most the \
                     capture's snap length {snap} (a damaged record header; {avail} bytes \
                     follow it)"
                ),
                None => format!(
                    "pcap record declares {incl} captured bytes but the file ends {} bytes \
                     early (truncated capture)",
                    u64::from(incl).saturating_sub(avail as u64)
                ),
            };
            ctx.damaged(off, what);
            break;
        };
        let frac_ns = if kind.nanos {
            Some(u64::from(frac))
        } else {
            u64::from(frac).checked_mul(1_000)
        };
        let t = u64::from(sec)
            .checked_mul(1_000_000_000)
            .zip(frac_ns)
            .and_then(|(s, f)| s.checked_add(f));
        if ctx.frame(linktype, frame, orig, t, on).is_break() {
            break;
        }
        off = next;
    }
    Ok(())
}
#[cfg(test)]
mod tests {
    use super::super::test_captures::*;
    use super::super::*;

    // ---- libpcap ----

    #[test]
    fn pcap_all_magics_and_byte_orders() {
        for o in [Order::Le, Order::Be] {
            for nanos in [false, true] {
                let frac = if nanos { 123_456_789 } else { 123_456 };
                let bytes = pcap(
                    o,
                    nanos,
                    1,
                    &[
                        (T0_S, frac, data_frame(1)),
                        (T0_S + 1, frac, position_frame(2)),
                    ],
                );
                let (got, out) = run(&bytes).unwrap();
                assert_eq!(out.format, Format::Pcap);
                assert!(out.damage.is_empty() && out.skipped.is_empty());
                let base = u64::from(T0_S) * 1_000_000_000;
                let frac_ns = if nanos { 123_456_789 } else { 123_456_000 };
                assert_eq!(got.len(), 2, "{o:?} nanos={nanos}");
                assert_eq!(got[0].0, DATA_CONNECTION);
                assert_eq!(got[0].1, base + frac_ns);
                assert_eq!(got[0].2, velo_payload(DATA_PACKET_LEN, 1));
                assert_eq!(got[1].0, POSITION_CONNECTION);
                assert_eq!(got[1].1, base + 1_000_000_000 + frac_ns);
                assert_eq!(got[1].2, velo_payload(POSITION_PACKET_LEN, 2));
            }
        }
    }

    #[test]
    fn huge_record_length_is_damage_not_allocation() {
        let mut bytes = pcap(Order::Le, false, 1, &[(T0_S, 0, data_frame(0))]);
        let bad_at = bytes.len();
        put32(Order::Le, T0_S, &mut bytes);
        put32(Order::Le, 0, &mut bytes);
        put32(Order::Le, u32::MAX, &mut bytes);
        put32(Order::Le, u32::MAX, &mut bytes);
        bytes.extend([0u8; 40]);
        let (got, out) = run(&bytes).unwrap();
        assert_eq!(got.len(), 1);
        assert_eq!(out.damage.len(), 1);
        assert_eq!(out.damage[0].offset, bad_at as u64);
        assert!(
            out.damage[0].what.contains("4294967295"),
            "{}",
            out.damage[0].what
        );
    }

    /// Offsets where each record of a capture starts, plus the end.
    fn boundaries(first: usize, lens: &[usize]) -> Vec<usize> {
        let mut v = vec![first];
        for l in lens {
            v.push(v.last().unwrap() + l);
        }
        v
    }

    #[test]
    fn pcap_truncated_at_every_offset() {
        let frames = [data_frame(1), arp_frame(), position_frame(2), data_frame(3)];
        let recs: Vec<_> = frames.iter().map(|f| (T0_S, 5, f.clone())).collect();
        let bytes = pcap(Order::Le, false, 1, &recs);
        let lens: Vec<usize> = frames.iter().map(|f| 16 + f.len()).collect();
        let bounds = boundaries(24, &lens);
        let packets_before = |n: usize| (0..n).filter(|&i| i != 1).count();
        for cut in 0..=bytes.len() {
            let res = run(&bytes[..cut]);
            if cut < 24 {
                assert!(matches!(res, Err(Error::Malformed { .. })), "cut {cut}");
                continue;
            }
            let (got, out) = res.unwrap();
            let complete = bounds.iter().skip(1).filter(|&&b| b <= cut).count();
            assert_eq!(got.len(), packets_before(complete), "cut {cut}");
            if bounds.contains(&cut) {
                assert!(out.damage.is_empty(), "cut {cut}");
            } else {
                assert_eq!(out.damage.len(), 1, "cut {cut}");
                assert_eq!(out.damage[0].offset, bounds[complete] as u64, "cut {cut}");
            }
        }
    }
}
