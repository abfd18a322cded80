//! pcapng captures: sections in either byte order, interfaces with their timestamp
//! resolution and offset, enhanced and simple packet blocks; other blocks are skipped.

use std::ops::ControlFlow;

use super::walk::{Ctx, OnPacket, Order, Skip};
use crate::error::Result;
use crate::util::hex_prefix;

pub(super) const SHB_MAGIC: [u8; 4] = [0x0a, 0x0d, 0x0d, 0x0a];
pub(super) const BLOCK_SHB: u32 = 0x0a0d_0d0a;
pub(super) const BLOCK_IDB: u32 = 1;
pub(super) const BLOCK_OPB: u32 = 2;
pub(super) const BLOCK_SPB: u32 = 3;
pub(super) const BLOCK_EPB: u32 = 6;
pub(super) const OPT_END: u16 = 0;
pub(super) const OPT_IF_TSRESOL: u16 = 9;
pub(super) const OPT_IF_TSOFFSET: u16 = 14;

/// Units of a pcapng interface's timestamps: 10^-n or 2^-n seconds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum TsResol {
    Pow10(u8),
    Pow2(u8),
}

impl TsResol {
    pub(super) fn from_option(v: u8) -> TsResol {
        if v & 0x80 == 0 {
            TsResol::Pow10(v)
        } else {
            TsResol::Pow2(v & 0x7f)
        }
    }
}

/// What a pcapng Interface Description Block says about its packets.
#[derive(Debug, Clone, Copy)]
pub(super) struct Iface {
    linktype: u32,
    snaplen: u32,
    resol: TsResol,
    offset_s: i64,
}

/// Converts a pcapng timestamp to ns since epoch; `None` when it does not fit a u64.
pub(super) fn ts_to_ns(ts: u64, resol: TsResol, offset_s: i64) -> Option<u64> {
    let ts = u128::from(ts);
    // u64 × 10^9 < 2^94, so none of these products overflow a u128.
    let ns = match resol {
        TsResol::Pow10(e) if e <= 9 => ts * 10u128.pow(u32::from(9 - e)),
        TsResol::Pow10(e) => 10u128.checked_pow(u32::from(e - 9)).map_or(0, |d| ts / d),
        TsResol::Pow2(e) => (ts * 1_000_000_000).checked_shr(u32::from(e)).unwrap_or(0),
    };
    let ns = i128::try_from(ns)
        .ok()?
        .checked_add(i128::from(offset_s) * 1_000_000_000)?;
    u64::try_from(ns).ok()
}

pub(super) fn parse_idb(body: &[u8], o: Order) -> Option<Iface> {
    let mut iface = Iface {
        linktype: u32::from(o.u16(body, 0)?),
        snaplen: o.u32(body, 4)?,
        resol: TsResol::Pow10(6),
        offset_s: 0,
    };
    let mut pos = 8usize;
    // Options are best effort: a malformed one ends the list, the interface stays usable.
    while let (Some(code), Some(len)) = (o.u16(body, pos), o.u16(body, pos.checked_add(2)?)) {
        if code == OPT_END {
            break;
        }
        let start = pos.checked_add(4)?;
        let len = usize::from(len);
        let Some(value) = body.get(start..start.checked_add(len)?) else {
            break;
        };
        match (code, value) {
            (OPT_IF_TSRESOL, [v, ..]) => iface.resol = TsResol::from_option(*v),
            (OPT_IF_TSOFFSET, v) if v.len() == 8 => iface.offset_s = o.i64(v, 0)?,
            _ => {}
        }
        pos = start.checked_add(len.checked_next_multiple_of(4)?)?;
    }
    Some(iface)
}

pub(super) fn parse_pcapng<'a>(
    b: &'a [u8],
    ctx: &mut Ctx<'_>,
    on: &mut OnPacket<'a, '_>,
) -> Result<()> {
    // Damage in the first section header means there is nothing to deliver: an error.
    // Later, it ends the walk and everything before it stands.
    pub(super) fn stop(ctx: &mut Ctx<'_>, off: usize, what: String) -> Result<()> {
        if off == 0 {
            Err(ctx.malformed(off, what))
        } else {
            ctx.damaged(off, what);
            Ok(())
        }
    }

    let mut off = 0usize;
    let mut o = Order::Le;
    // Interface ids are per section; `None` marks an IDB too short to read.
    let mut ifaces: Vec<Option<Iface>> = Vec::new();
    // Simple Packet Blocks carry no time: they get the last time seen, the best available.
    let mut last_ts = 0u64;
    while let Some(rest) = b.len().checked_sub(off).filter(|&r| r > 0) {
        if rest < 12 {
            return stop(
                ctx,
                off,
                format!(
                    "pcapng block header needs 12 bytes but only {rest} remain (truncated capture)"
                ),
            );
        }
        if b.get(off..off + 4) == Some(&SHB_MAGIC[..]) {
            o = match b.get(off + 8..off + 12) {
                Some([0x4d, 0x3c, 0x2b, 0x1a]) => Order::Le,
                Some([0x1a, 0x2b, 0x3c, 0x4d]) => Order::Be,
                other => {
                    return stop(
                        ctx,
                        off,
                        format!(
                            "pcapng section header has byte-order magic {}; expected 1a2b3c4d",
                            hex_prefix(other.unwrap_or(&[]), 4)
                        ),
                    )
                }
            };
            ifaces.clear();
        } else if off == 0 {
            return Err(ctx.malformed(0, "pcapng file does not start with a section header".into()));
        }
        let (Some(btype), Some(total)) = (o.u32(b, off), o.u32(b, off + 4)) else {
            return stop(ctx, off, "unreadable pcapng block header".into());
        };
        if total < 12 || total % 4 != 0 {
            return stop(
                ctx,
                off,
                format!(
                    "pcapng block length {total} is invalid (must be a multiple of 4, at least 12)"
                ),
            );
        }
        let Some(end) = usize::try_from(total)
            .ok()
            .and_then(|t| off.checked_add(t))
            .filter(|&e| e <= b.len())
        else {
            return stop(
                ctx,
                off,
                format!(
                    "pcapng block declares {total} bytes but the file ends {} bytes early \
                     (truncated capture)",
                    u64::from(total).saturating_sub(rest as u64)
                ),
            );
        };
        let trailer = o.u32(b, end - 4);
        if trailer != Some(total) {
            return stop(
                ctx,
                off,
                format!(
                    "pcapng block length {total} does not match its trailing copy {}",
                    trailer.unwrap_or(0)
                ),
            );
        }
        let body = b.get(off + 8..end - 4).unwrap_or(&[]);
        let flow = match btype {
            BLOCK_SHB => {
                let (Some(major), Some(minor)) = (o.u16(body, 4), o.u16(body, 6)) else {
                    return stop(ctx, off, "pcapng section header is too short".into());
                };
                if major != 1 {
                    return stop(
                        ctx,
                        off,
                        format!("pcapng version {major}.{minor}; only version 1.x is supported"),
                    );
                }
                ControlFlow::Continue(())
            }
            BLOCK_IDB => {
                ifaces.push(parse_idb(body, o));
                ControlFlow::Continue(())
            }
            BLOCK_EPB | BLOCK_OPB => {
                let iface_id = if btype == BLOCK_EPB {
                    o.u32(body, 0)
                } else {
                    o.u16(body, 0).map(u32::from)
                };
                let fields = (
                    iface_id,
                    o.u32(body, 4),
                    o.u32(body, 8),
                    o.u32(body, 12),
                    o.u32(body, 16),
                );
                match fields {
                    (Some(id), Some(hi), Some(lo), Some(cap), Some(orig)) => {
                        match usize::try_from(id).ok().and_then(|i| ifaces.get(i)) {
                            None => {
                                ctx.skip(Skip::UnknownInterface);
                                ControlFlow::Continue(())
                            }
                            Some(None) => {
                                ctx.skip(Skip::BadInterface);
                                ControlFlow::Continue(())
                            }
                            Some(Some(iface)) => {
                                let ts = (u64::from(hi) << 32) | u64::from(lo);
                                let t = ts_to_ns(ts, iface.resol, iface.offset_s);
                                if let Some(t) = t {
                                    last_ts = t;
                                }
                                let data = usize::try_from(cap)
                                    .ok()
                                    .and_then(|n| body.get(20..20usize.checked_add(n)?));
                                match data {
                                    Some(data) => ctx.frame(iface.linktype, data, orig, t, on),
                                    None => {
                                        ctx.skip(Skip::BadPacketBlock);
                                        ControlFlow::Continue(())
                                    }
                                }
                            }
                        }
                    }
                    _ => {
                        ctx.skip(Skip::BadPacketBlock);
                        ControlFlow::Continue(())
                    }
                }
            }
            BLOCK_SPB => match (ifaces.first(), o.u32(body, 0)) {
                (None, _) => {
                    ctx.skip(Skip::UnknownInterface);
                    ControlFlow::Continue(())
                }
                (Some(None), _) => {
                    ctx.skip(Skip::BadInterface);
                    ControlFlow::Continue(())
                }
                (Some(Some(iface)), Some(orig)) => {
                    let room = body.get(4..).unwrap_or(&[]);
                    let mut cap = usize::try_from(orig).unwrap_or(usize::MAX).min(room.len());
                    if iface.snaplen != 0 {
                        cap = cap.min(usize::try_from(iface.snaplen).unwrap_or(usize::MAX));
                    }
                    let data = room.get(..cap).unwrap_or(&[]);
                    ctx.frame(iface.linktype, data, orig, Some(last_ts), on)
                }
                (Some(Some(_)), None) => {
                    ctx.skip(Skip::BadPacketBlock);
                    ControlFlow::Continue(())
                }
            },
            // Name resolution, statistics, custom and unknown blocks carry no packets.
            _ => ControlFlow::Continue(()),
        };
        if flow.is_break() {
            break;
        }
        off = end;
    }
    Ok(())
}
#[cfg(test)]
mod tests {
    use super::super::test_captures::*;
    use super::super::*;
    use super::*;

    // ---- pcapng ----

    #[test]
    fn pcapng_resolutions_and_offsets() {
        let t_ns: u64 = 1_599_213_599_872_340_123;
        let cases: Vec<(Option<u8>, Option<i64>, u64, u64)> = vec![
            (None, None, t_ns / 1_000, t_ns / 1_000 * 1_000),
            (Some(6), None, t_ns / 1_000, t_ns / 1_000 * 1_000),
            (Some(9), None, t_ns, t_ns),
            (
                Some(3),
                None,
                t_ns / 1_000_000,
                t_ns / 1_000_000 * 1_000_000,
            ),
            // Picoseconds: 1000 s + 123456 ps truncates to 1000 s + 123 ns.
            (Some(12), None, 1_000_000_000_123_456, 1_000_000_000_123),
            // 2^-20 s units: 1 s + 2^19 units = 1.5 s.
            (Some(0x80 | 20), None, (1 << 20) + (1 << 19), 1_500_000_000),
            (Some(0x80), None, 7, 7_000_000_000),
            (Some(9), Some(100), t_ns, t_ns + 100_000_000_000),
            (Some(9), Some(-1), 2_000_000_000, 1_000_000_000),
        ];
        for (resol, offset, ts, want) in cases {
            for o in [Order::Le, Order::Be] {
                let mut ng = Ng::new(o);
                ng.idb(1, resol, offset).epb(0, ts, &data_frame(1));
                let (got, out) = run(&ng.buf).unwrap();
                assert_eq!(out.format, Format::Pcapng);
                assert!(out.damage.is_empty() && out.skipped.is_empty());
                assert_eq!(got.len(), 1);
                assert_eq!(got[0].1, want, "tsresol {resol:?} offset {offset:?} {o:?}");
                assert_eq!(got[0].2, velo_payload(DATA_PACKET_LEN, 1));
            }
        }
    }

    #[test]
    fn pcapng_timestamp_overflow_is_skipped() {
        let mut ng = Ng::new(Order::Le);
        ng.idb(1, Some(9), Some(-10)).epb(0, 5, &data_frame(1));
        ng.idb(1, Some(0), None).epb(1, u64::MAX, &data_frame(1));
        // 10^-100 s units: any 64-bit count rounds to 0 ns.
        ng.idb(1, Some(100), None).epb(2, u64::MAX, &data_frame(1));
        let (got, out) = run(&ng.buf).unwrap();
        assert_eq!(skipped(&out), vec![("bad-timestamp", 2)]);
        assert_eq!(got.len(), 1);
        assert_eq!(got[0].1, 0);
    }

    #[test]
    fn pcapng_interfaces_sections_and_other_blocks() {
        let pos = velo_payload(POSITION_PACKET_LEN, 7);
        let ip_pos = ipv4_udp(DEFAULT_POSITION_PORT, &pos);
        let mut ng = Ng::new(Order::Le);
        ng.idb(1, None, None)
            .idb(113, Some(9), None)
            .block(
                4,
                &[1, 0, 8, 0, 10, 0, 0, 1, b'h', b'o', b's', b't', 0, 0, 0, 0],
            ) // NRB
            .epb(0, 1_000, &data_frame(1)) // Ethernet, µs
            .epb(1, 2_000, &sll(ETHERTYPE_IPV4, &ip_pos)) // SLL, ns
            .block(5, &[0; 12]) // ISB
            .block(0x0000_0bad, &[0x10, 0, 0, 0, 1, 2, 3]) // custom
            .block(0x4000_0bad, &[0x10, 0, 0, 0])
            .epb(2, 3_000, &data_frame(9)) // no interface 2
            .spb(&data_frame(2)) // no time: gets the last one decoded (2 µs above)
            .opb(1, 4_000, &sll(ETHERTYPE_IPV4, &ip_pos));
        // A new section in the other byte order: interface ids start over.
        ng.shb(Order::Be)
            .epb(0, 5_000, &data_frame(3)) // no interface yet in this section
            .idb(276, None, None)
            .epb(0, 6_000, &sll2(ETHERTYPE_IPV4, &ip_pos))
            .epb_orig(0, 7_000, &sll2(ETHERTYPE_IPV4, &ip_pos), 10_000)
            .block(BLOCK_EPB, &[0; 8]); // too short to hold the fields
        let (got, out) = run(&ng.buf).unwrap();
        assert!(out.damage.is_empty(), "{:?}", out.damage);
        let seen: Vec<(u32, u64)> = got.iter().map(|g| (g.0, g.1)).collect();
        assert_eq!(
            seen,
            vec![
                (DATA_CONNECTION, 1_000_000),
                (POSITION_CONNECTION, 2_000),
                (DATA_CONNECTION, 2_000),
                (POSITION_CONNECTION, 4_000),
                (POSITION_CONNECTION, 6_000_000),
            ]
        );
        assert_eq!(got[1].2, pos);
        assert_eq!(
            skipped(&out),
            vec![
                ("pcapng-bad-packet-block", 1),
                ("pcapng-unknown-interface", 2),
                ("snapped", 1),
            ]
        );
    }

    #[test]
    fn pcapng_bad_blocks() {
        let mut base = Ng::new(Order::Le);
        base.idb(1, None, None).epb(0, 1, &data_frame(1));
        let good_len = base.buf.len();
        // Length not a multiple of 4.
        let mut b = base.buf.clone();
        b.extend([6, 0, 0, 0, 13, 0, 0, 0, 0, 0, 0, 0, 0]);
        let (got, out) = run(&b).unwrap();
        assert_eq!((got.len(), out.damage.len()), (1, 1));
        assert_eq!(out.damage[0].offset, good_len as u64);
        // Trailing length disagrees.
        let mut b = base.buf.clone();
        b.extend([6, 0, 0, 0, 12, 0, 0, 0, 16, 0, 0, 0]);
        let (got, out) = run(&b).unwrap();
        assert_eq!((got.len(), out.damage.len()), (1, 1));
        assert!(out.damage[0].what.contains("trailing"));
        // Later section header with a bad byte-order magic.
        let mut b = base.buf.clone();
        b.extend([0x0a, 0x0d, 0x0d, 0x0a, 28, 0, 0, 0, 1, 2, 3, 4]);
        b.extend([0; 16]);
        let (got, out) = run(&b).unwrap();
        assert_eq!((got.len(), out.damage.len()), (1, 1));
        assert!(out.damage[0].what.contains("byte-order"));
        // An IDB too short to read: its packets are counted, the walk goes on.
        let mut ng = Ng::new(Order::Le);
        ng.block(BLOCK_IDB, &[1, 0])
            .idb(1, None, None)
            .epb(0, 1, &data_frame(1))
            .epb(1, 1, &data_frame(1));
        let (got, out) = run(&ng.buf).unwrap();
        assert_eq!(got.len(), 1);
        assert_eq!(skipped(&out), vec![("pcapng-bad-interface", 1)]);
    }

    #[test]
    fn pcapng_truncated_at_every_offset() {
        let mut ng = Ng::new(Order::Be);
        let shb_len = ng.buf.len();
        let mut bounds = vec![shb_len];
        ng.idb(1, Some(9), None);
        bounds.push(ng.buf.len());
        ng.epb(0, 10, &data_frame(1));
        bounds.push(ng.buf.len());
        ng.epb(0, 20, &arp_frame());
        bounds.push(ng.buf.len());
        ng.epb(0, 30, &position_frame(2));
        bounds.push(ng.buf.len());
        let bytes = ng.buf.clone();
        let packets_after = [0usize, 0, 1, 1, 2];
        for cut in 0..=bytes.len() {
            let res = run(&bytes[..cut]);
            if cut < shb_len {
                assert!(matches!(res, Err(Error::Malformed { .. })), "cut {cut}");
                continue;
            }
            let (got, out) = res.unwrap();
            let complete = bounds.iter().filter(|&&b| b <= cut).count() - 1;
            assert_eq!(got.len(), packets_after[complete], "cut {cut}");
            if bounds.contains(&cut) {
                assert!(out.damage.is_empty(), "cut {cut}");
            } else {
                assert_eq!(out.damage.len(), 1, "cut {cut}");
                assert_eq!(out.damage[0].offset, bounds[complete] as u64, "cut {cut}");
            }
        }
    }
}
