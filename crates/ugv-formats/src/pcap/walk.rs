//! The walk both containers share: the dispatch on the file's magic, the byte order of
//! container headers, the skip reasons counted in `ReadReport::skipped`, and the per-frame
//! decode that hands Velodyne payloads on.

use std::borrow::Cow;
use std::collections::BTreeMap;
use std::ops::ControlFlow;
use std::path::Path;

use super::libpcap::{parse_pcap, PcapKind};
use super::link::{classify, decode_link};
use super::pcapng::parse_pcapng;
use super::PcapOptions;
use crate::error::{Error, Result};
use crate::types::{Damage, Format};
use crate::util::hex_prefix;

/// Receives (connection id, capture time in ns, UDP payload) for each Velodyne packet.
pub(super) type OnPacket<'a, 's> = dyn FnMut(u32, u64, &'a [u8]) -> ControlFlow<()> + 's;

/// What a walk found besides the packets it delivered.
#[derive(Debug)]
pub(super) struct Outcome {
    pub(super) format: Format,
    pub(super) skipped: BTreeMap<String, u64>,
    pub(super) damage: Vec<Damage>,
}

/// Walks a capture held in memory, handing each Velodyne payload to `on_packet` in file
/// order. Damage after the file header ends the walk and is reported, not returned as error.
pub(super) fn parse<'a>(
    bytes: &'a [u8],
    path: &Path,
    opts: &PcapOptions,
    on_packet: &mut OnPacket<'a, '_>,
) -> Result<Outcome> {
    let mut ctx = Ctx {
        path,
        opts: *opts,
        skipped: BTreeMap::new(),
        damage: Vec::new(),
    };
    let format = match bytes.get(..4) {
        Some([0x0a, 0x0d, 0x0d, 0x0a]) => {
            parse_pcapng(bytes, &mut ctx, on_packet)?;
            Format::Pcapng
        }
        Some(m) if PcapKind::from_magic(m).is_some() => {
            parse_pcap(bytes, &mut ctx, on_packet)?;
            Format::Pcap
        }
        _ => {
            return Err(ctx.malformed(
                0,
                format!(
                    "not a pcap or pcapng capture (first bytes {}; expected magic a1b2c3d4, \
                     a1b23c4d or a pcapng section header 0a0d0d0a, in either byte order)",
                    if bytes.is_empty() {
                        "none: empty file".to_string()
                    } else {
                        hex_prefix(bytes, 8)
                    }
                ),
            ))
        }
    };
    Ok(Outcome {
        format,
        skipped: ctx.skipped,
        damage: ctx.damage,
    })
}

/// Byte order of a capture's headers (packet contents are always network order).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Order {
    Le,
    Be,
}

impl Order {
    pub(super) fn u16(self, b: &[u8], pos: usize) -> Option<u16> {
        let s: [u8; 2] = b.get(pos..pos.checked_add(2)?)?.try_into().ok()?;
        Some(match self {
            Order::Le => u16::from_le_bytes(s),
            Order::Be => u16::from_be_bytes(s),
        })
    }

    pub(super) fn u32(self, b: &[u8], pos: usize) -> Option<u32> {
        let s: [u8; 4] = b.get(pos..pos.checked_add(4)?)?.try_into().ok()?;
        Some(match self {
            Order::Le => u32::from_le_bytes(s),
            Order::Be => u32::from_be_bytes(s),
        })
    }

    pub(super) fn i64(self, b: &[u8], pos: usize) -> Option<i64> {
        let s: [u8; 8] = b.get(pos..pos.checked_add(8)?)?.try_into().ok()?;
        Some(match self {
            Order::Le => i64::from_le_bytes(s),
            Order::Be => i64::from_be_bytes(s),
        })
    }
}

/// Network-order u16, as in Ethernet/IP/UDP headers.
pub(super) fn be16(b: &[u8], pos: usize) -> Option<u16> {
    Order::Be.u16(b, pos)
}

/// Why a record was not delivered; `key()` is the stable name in `ReadReport::skipped`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Skip {
    Snapped,
    Arp,
    Ipv6,
    Llc,
    EtherType(u16),
    LinkType(u32),
    NonIp,
    ShortFrame,
    MalformedIpv4,
    Fragment,
    NonUdp,
    MalformedUdp,
    UdpPort(u16),
    BadSizeData,
    BadSizePosition,
    BadTimestamp,
    BadPacketBlock,
    UnknownInterface,
    BadInterface,
}

impl Skip {
    pub(super) fn key(self) -> Cow<'static, str> {
        Cow::Borrowed(match self {
            Skip::Snapped => "snapped",
            Skip::Arp => "arp",
            Skip::Ipv6 => "ipv6",
            Skip::Llc => "llc",
            Skip::EtherType(e) => return Cow::Owned(format!("ethertype-0x{e:04x}")),
            Skip::LinkType(l) => return Cow::Owned(format!("linktype-{l}")),
            Skip::NonIp => "non-ip",
            Skip::ShortFrame => "short-frame",
            Skip::MalformedIpv4 => "malformed-ipv4",
            Skip::Fragment => "ipv4-fragment",
            Skip::NonUdp => "non-udp",
            Skip::MalformedUdp => "malformed-udp",
            Skip::UdpPort(p) => return Cow::Owned(format!("udp-port-{p}")),
            Skip::BadSizeData => "bad-size-data-port",
            Skip::BadSizePosition => "bad-size-position-port",
            Skip::BadTimestamp => "bad-timestamp",
            Skip::BadPacketBlock => "pcapng-bad-packet-block",
            Skip::UnknownInterface => "pcapng-unknown-interface",
            Skip::BadInterface => "pcapng-bad-interface",
        })
    }
}

/// State shared by both container walkers.
pub(super) struct Ctx<'p> {
    pub(super) path: &'p Path,
    pub(super) opts: PcapOptions,
    pub(super) skipped: BTreeMap<String, u64>,
    pub(super) damage: Vec<Damage>,
}

impl Ctx<'_> {
    pub(super) fn skip(&mut self, why: Skip) {
        let key = why.key();
        if let Some(n) = self.skipped.get_mut(key.as_ref()) {
            *n = n.saturating_add(1);
        } else {
            self.skipped.insert(key.into_owned(), 1);
        }
    }

    pub(super) fn malformed(&self, offset: usize, what: String) -> Error {
        Error::Malformed {
            path: self.path.to_path_buf(),
            offset: offset as u64,
            what,
        }
    }

    pub(super) fn damaged(&mut self, offset: usize, what: String) {
        self.damage.push(Damage {
            path: self.path.to_path_buf(),
            offset: offset as u64,
            what,
        });
    }

    /// Decodes one captured frame and delivers it if it is a Velodyne packet.
    pub(super) fn frame<'a>(
        &mut self,
        linktype: u32,
        frame: &'a [u8],
        orig_len: u32,
        time_ns: Option<u64>,
        on_packet: &mut OnPacket<'a, '_>,
    ) -> ControlFlow<()> {
        if (frame.len() as u64) < u64::from(orig_len) {
            self.skip(Skip::Snapped);
            return ControlFlow::Continue(());
        }
        let Some(t) = time_ns else {
            self.skip(Skip::BadTimestamp);
            return ControlFlow::Continue(());
        };
        let opts = self.opts;
        let decoded = decode_link(linktype, frame).and_then(|(port, payload)| {
            classify(&opts, port, payload.len()).map(|conn| (conn, payload))
        });
        match decoded {
            Ok((conn, payload)) => on_packet(conn, t, payload),
            Err(why) => {
                self.skip(why);
                ControlFlow::Continue(())
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::test_captures::*;
    use super::*;
    use proptest::prelude::*;
    #[test]
    fn bad_headers_are_malformed_errors() {
        let cases: Vec<(Vec<u8>, u64)> = vec![
            (Vec::new(), 0),
            (b"\x01\x02\x03".to_vec(), 0),
            (vec![0u8; 1206], 0),
            (pcap_header(Order::Le, false, 1)[..20].to_vec(), 0),
            (
                {
                    let mut h = pcap_header(Order::Le, false, 1);
                    h[4] = 3;
                    h
                },
                4,
            ),
            (
                {
                    let mut ng = Ng::new(Order::Le).buf;
                    ng[8] = 0;
                    ng
                },
                0,
            ),
            (
                {
                    let mut ng = Ng::new(Order::Le).buf;
                    ng[12] = 2; // major version 2
                    ng
                },
                0,
            ),
        ];
        for (bytes, want) in cases {
            match run(&bytes) {
                Err(Error::Malformed { path, offset, .. }) => {
                    assert_eq!(path, Path::new("test.pcap"));
                    assert_eq!(offset, want, "{bytes:02x?}");
                }
                other => panic!("expected Malformed for {bytes:02x?}, got {other:?}"),
            }
        }
    }

    #[test]
    fn empty_capture_is_fine() {
        let (got, out) = run(&pcap_header(Order::Be, true, 1)).unwrap();
        assert!(got.is_empty() && out.damage.is_empty() && out.skipped.is_empty());
        let (got, out) = run(&Ng::new(Order::Be).buf).unwrap();
        assert_eq!(out.format, Format::Pcapng);
        assert!(got.is_empty() && out.damage.is_empty());
    }

    #[test]
    fn sink_break_stops_the_walk() {
        let recs: Vec<_> = (0..5).map(|i| (T0_S, i, data_frame(i as u8))).collect();
        let bytes = pcap(Order::Le, false, 1, &recs);
        let mut n = 0;
        parse(
            &bytes,
            Path::new("x"),
            &PcapOptions::default(),
            &mut |_, _, _| {
                n += 1;
                if n == 2 {
                    ControlFlow::Break(())
                } else {
                    ControlFlow::Continue(())
                }
            },
        )
        .unwrap();
        assert_eq!(n, 2);
    }

    // ---- never panic ----

    fn small_capture() -> Vec<u8> {
        pcap(
            Order::Le,
            false,
            1,
            &[
                (T0_S, 0, data_frame(1)),
                (T0_S, 1, arp_frame()),
                (T0_S, 2, position_frame(2)),
            ],
        )
    }

    fn small_pcapng() -> Vec<u8> {
        let mut ng = Ng::new(Order::Le);
        ng.idb(1, Some(9), None)
            .epb(0, 1, &data_frame(1))
            .spb(&position_frame(2))
            .idb(113, None, None)
            .epb(1, 2, &sll(ETHERTYPE_IPV4, &ipv4_udp(2368, &[0; 12])));
        ng.buf
    }

    proptest! {
        #[test]
        fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..2048)) {
            let _ = run(&bytes);
        }

        #[test]
        fn valid_header_then_garbage_never_panics(
            magic in 0usize..4,
            linktype in prop_oneof![
                Just(0u32), Just(1), Just(12), Just(101), Just(108), Just(113), Just(276), any::<u32>()
            ],
            tail in proptest::collection::vec(any::<u8>(), 0..4096),
        ) {
            let o = if magic % 2 == 0 { Order::Le } else { Order::Be };
            let mut bytes = pcap_header(o, magic >= 2, linktype);
            bytes.extend(tail);
            prop_assert!(run(&bytes).is_ok());
        }

        #[test]
        fn pcapng_section_then_garbage_never_panics(
            be in any::<bool>(),
            tail in proptest::collection::vec(any::<u8>(), 0..4096),
        ) {
            let mut bytes = Ng::new(if be { Order::Be } else { Order::Le }).buf;
            bytes.extend(tail);
            prop_assert!(run(&bytes).is_ok());
        }

        #[test]
        fn mutated_captures_never_panic(
            ng in any::<bool>(),
            edits in proptest::collection::vec((any::<usize>(), any::<u8>()), 1..24),
        ) {
            let mut bytes = if ng { small_pcapng() } else { small_capture() };
            let len = bytes.len();
            for (i, v) in edits {
                bytes[i % len] = v;
            }
            let _ = run(&bytes);
        }
    }
}
