//! Link layers down to the UDP payload (Ethernet with VLAN tags, Linux cooked v1 and v2,
//! raw IPv4/IPv6, BSD loopback), and the classification of a payload as a Velodyne data or
//! position packet by destination port and size.

use super::walk::{be16, Skip};
use super::{
    PcapOptions, DATA_CONNECTION, DATA_PACKET_LEN, POSITION_CONNECTION, POSITION_PACKET_LEN,
};

pub(super) const LINKTYPE_NULL: u32 = 0;
pub(super) const LINKTYPE_ETHERNET: u32 = 1;
pub(super) const LINKTYPE_RAW: u32 = 101;
pub(super) const LINKTYPE_LOOP: u32 = 108;
pub(super) const LINKTYPE_LINUX_SLL: u32 = 113;
pub(super) const LINKTYPE_IPV4: u32 = 228;
pub(super) const LINKTYPE_IPV6: u32 = 229;
pub(super) const LINKTYPE_LINUX_SLL2: u32 = 276;
pub(super) const ETHERTYPE_IPV4: u16 = 0x0800;
pub(super) const ETHERTYPE_ARP: u16 = 0x0806;
pub(super) const ETHERTYPE_IPV6: u16 = 0x86dd;
pub(super) const IPPROTO_UDP: u8 = 17;

/// Peels the link layer and IPv4 off a frame: (UDP destination port, UDP payload).
pub(super) fn decode_link(linktype: u32, f: &[u8]) -> Result<(u16, &[u8]), Skip> {
    match linktype {
        LINKTYPE_ETHERNET => {
            let et = be16(f, 12).ok_or(Skip::ShortFrame)?;
            ethertype(et, f.get(14..).ok_or(Skip::ShortFrame)?)
        }
        LINKTYPE_LINUX_SLL => {
            let et = be16(f, 14).ok_or(Skip::ShortFrame)?;
            ethertype(et, f.get(16..).ok_or(Skip::ShortFrame)?)
        }
        LINKTYPE_LINUX_SLL2 => {
            let et = be16(f, 0).ok_or(Skip::ShortFrame)?;
            ethertype(et, f.get(20..).ok_or(Skip::ShortFrame)?)
        }
        // DLT_RAW is 12 on most systems and 14 on OpenBSD; both leak into files.
        LINKTYPE_RAW | 12 | 14 | LINKTYPE_IPV4 => raw_ip(f),
        LINKTYPE_IPV6 => Err(Skip::Ipv6),
        LINKTYPE_NULL | LINKTYPE_LOOP => {
            let fam: [u8; 4] = f
                .get(..4)
                .and_then(|s| s.try_into().ok())
                .ok_or(Skip::ShortFrame)?;
            // NULL stores the family in the capturing host's byte order, LOOP in network order.
            let fam = if linktype == LINKTYPE_LOOP {
                u32::from_be_bytes(fam)
            } else {
                u32::from_le_bytes(fam).min(u32::from_be_bytes(fam))
            };
            let rest = f.get(4..).ok_or(Skip::ShortFrame)?;
            match fam {
                2 => ipv4(rest),
                // AF_INET6 differs between BSDs: 24 (NetBSD/OpenBSD), 28 (FreeBSD), 30 (macOS).
                24 | 28 | 30 => Err(Skip::Ipv6),
                _ => Err(Skip::NonIp),
            }
        }
        other => Err(Skip::LinkType(other)),
    }
}

pub(super) fn ethertype(mut et: u16, mut rest: &[u8]) -> Result<(u16, &[u8]), Skip> {
    // 802.1Q, 802.1ad and the old QinQ tag: 2 bytes TCI, then the next ethertype.
    while matches!(et, 0x8100 | 0x88a8 | 0x9100) {
        et = be16(rest, 2).ok_or(Skip::ShortFrame)?;
        rest = rest.get(4..).ok_or(Skip::ShortFrame)?;
    }
    match et {
        ETHERTYPE_IPV4 => ipv4(rest),
        ETHERTYPE_IPV6 => Err(Skip::Ipv6),
        ETHERTYPE_ARP => Err(Skip::Arp),
        e if e < 0x0600 => Err(Skip::Llc),
        e => Err(Skip::EtherType(e)),
    }
}

pub(super) fn raw_ip(p: &[u8]) -> Result<(u16, &[u8]), Skip> {
    match p.first().map(|v| v >> 4) {
        Some(4) => ipv4(p),
        Some(6) => Err(Skip::Ipv6),
        Some(_) => Err(Skip::NonIp),
        None => Err(Skip::ShortFrame),
    }
}

pub(super) fn ipv4(p: &[u8]) -> Result<(u16, &[u8]), Skip> {
    let vihl = *p.first().ok_or(Skip::MalformedIpv4)?;
    match vihl >> 4 {
        4 => {}
        6 => return Err(Skip::Ipv6),
        _ => return Err(Skip::MalformedIpv4),
    }
    let hl = usize::from(vihl & 0x0f) * 4;
    let total = usize::from(be16(p, 2).ok_or(Skip::MalformedIpv4)?);
    // The frame is known complete (snapped frames are skipped before), so a total length
    // beyond it is a lie, not lost data: early VLP-16 and HDL-32E firmware stamps the data
    // packets' 1234 into position packets. A host capturing its own TSO/GSO output writes 0.
    // In both cases the frame bounds the datagram and the UDP length bounds the payload.
    let total = if total == 0 {
        p.len()
    } else {
        total.min(p.len())
    };
    if hl < 20 || total < hl {
        return Err(Skip::MalformedIpv4);
    }
    let frag = be16(p, 6).ok_or(Skip::MalformedIpv4)?;
    // More-fragments flag or a non-zero offset: only part of a datagram.
    if frag & 0x3fff != 0 {
        return Err(Skip::Fragment);
    }
    if p.get(9) != Some(&IPPROTO_UDP) {
        return Err(Skip::NonUdp);
    }
    // `total` bounds the datagram: Ethernet padding and FCS are not payload.
    udp(p.get(hl..total).ok_or(Skip::MalformedIpv4)?)
}

pub(super) fn udp(u: &[u8]) -> Result<(u16, &[u8]), Skip> {
    let dst = be16(u, 2).ok_or(Skip::MalformedUdp)?;
    let len = usize::from(be16(u, 4).ok_or(Skip::MalformedUdp)?);
    if len < 8 {
        return Err(Skip::MalformedUdp);
    }
    Ok((dst, u.get(8..len).ok_or(Skip::MalformedUdp)?))
}

/// Picks the connection of a UDP payload by destination port and size.
pub(super) fn classify(o: &PcapOptions, port: u16, len: usize) -> Result<u32, Skip> {
    if port == o.data_port && len == DATA_PACKET_LEN {
        Ok(DATA_CONNECTION)
    } else if port == o.position_port && len == POSITION_PACKET_LEN {
        Ok(POSITION_CONNECTION)
    } else if port == o.data_port {
        Err(Skip::BadSizeData)
    } else if port == o.position_port {
        Err(Skip::BadSizePosition)
    } else {
        Err(Skip::UdpPort(port))
    }
}
#[cfg(test)]
mod tests {
    use super::super::test_captures::*;
    use super::super::*;
    use super::*;

    #[test]
    fn pcap_skip_reasons() {
        let data = velo_payload(DATA_PACKET_LEN, 0);
        let frames = vec![
            data_frame(1),
            arp_frame(),
            eth(ETHERTYPE_IPV6, &[0x60; 48]),
            eth(0x88cc, &[0; 40]),
            eth(0x0026, &[0; 40]),
            eth(ETHERTYPE_IPV4, &ipv4_pkt(6, &[0; 20], 0, 0)),
            eth(ETHERTYPE_IPV4, &ipv4_udp(5353, &[0; 40])),
            eth(ETHERTYPE_IPV4, &ipv4_udp(DEFAULT_DATA_PORT, &[0; 100])),
            eth(ETHERTYPE_IPV4, &ipv4_udp(DEFAULT_POSITION_PORT, &data)),
            eth(
                ETHERTYPE_IPV4,
                &ipv4_pkt(IPPROTO_UDP, &udp_dgram(DEFAULT_DATA_PORT, &data), 0, 0x2000),
            ),
            eth(ETHERTYPE_IPV4, &ipv4_pkt(IPPROTO_UDP, &[0; 100], 0, 0x0010)),
            eth(ETHERTYPE_IPV4, &[0x45, 0, 0xff, 0xff]),
            eth(
                ETHERTYPE_IPV4,
                &ipv4_pkt(IPPROTO_UDP, &[0, 1, 0, 2, 0, 3], 0, 0),
            ),
            vec![0xff; 10],
        ];
        let recs: Vec<_> = frames
            .into_iter()
            .enumerate()
            .map(|(i, f)| (T0_S, i as u32, f))
            .collect();
        let mut bytes = pcap(Order::Le, false, 1, &recs);
        // A snapped data packet: only 100 of its bytes were captured.
        let full = data_frame(9);
        pcap_record(
            Order::Le,
            T0_S,
            99,
            &full[..100],
            full.len() as u32,
            &mut bytes,
        );
        let (got, out) = run(&bytes).unwrap();
        assert_eq!(got.len(), 1);
        assert!(out.damage.is_empty());
        assert_eq!(
            skipped(&out),
            vec![
                ("arp", 1),
                ("bad-size-data-port", 1),
                ("bad-size-position-port", 1),
                ("ethertype-0x88cc", 1),
                ("ipv4-fragment", 2),
                ("ipv6", 1),
                ("llc", 1),
                ("malformed-ipv4", 1),
                ("malformed-udp", 1),
                ("non-udp", 1),
                ("short-frame", 1),
                ("snapped", 1),
                ("udp-port-5353", 1),
            ]
        );
    }

    #[test]
    fn ethernet_vlan_tags_padding_and_ip_options() {
        let payload = velo_payload(DATA_PACKET_LEN, 3);
        let ip = ipv4_udp(DEFAULT_DATA_PORT, &payload);
        let mut padded = eth(ETHERTYPE_IPV4, &ip);
        padded.extend([0xde, 0xad, 0xbe, 0xef]); // FCS: outside the IP total length
        let frames = vec![
            eth_tagged(&[0x8100], ETHERTYPE_IPV4, &ip),
            eth_tagged(&[0x88a8, 0x8100], ETHERTYPE_IPV4, &ip),
            padded,
            eth(
                ETHERTYPE_IPV4,
                &ipv4_pkt(
                    IPPROTO_UDP,
                    &udp_dgram(DEFAULT_DATA_PORT, &payload),
                    3,
                    0x4000,
                ),
            ),
        ];
        let recs: Vec<_> = frames.into_iter().map(|f| (T0_S, 0, f)).collect();
        let (got, out) = run(&pcap(Order::Be, false, 1, &recs)).unwrap();
        assert!(out.skipped.is_empty(), "{:?}", out.skipped);
        assert_eq!(got.len(), 4);
        assert!(got.iter().all(|g| g.2 == payload));
    }

    #[test]
    fn linux_cooked_raw_and_loopback_linktypes() {
        let payload = velo_payload(POSITION_PACKET_LEN, 4);
        let ip = ipv4_udp(DEFAULT_POSITION_PORT, &payload);
        let mut null_le = 2u32.to_le_bytes().to_vec();
        null_le.extend(&ip);
        let mut null_be = 2u32.to_be_bytes().to_vec();
        null_be.extend(&ip);
        let cases: Vec<(u32, Vec<u8>)> = vec![
            (113, sll(ETHERTYPE_IPV4, &ip)),
            (
                113,
                sll(
                    0x8100,
                    &[&[0u8, 5][..], &ETHERTYPE_IPV4.to_be_bytes()[..], &ip[..]].concat(),
                ),
            ),
            (276, sll2(ETHERTYPE_IPV4, &ip)),
            (101, ip.clone()),
            (12, ip.clone()),
            (228, ip.clone()),
            (0, null_le),
            (0, null_be.clone()),
            (108, null_be),
        ];
        for (lt, frame) in cases {
            let (got, out) = run(&pcap(Order::Le, false, lt, &[(T0_S, 0, frame)])).unwrap();
            assert!(out.skipped.is_empty(), "linktype {lt}: {:?}", out.skipped);
            assert_eq!(got.len(), 1, "linktype {lt}");
            assert_eq!(got[0].0, POSITION_CONNECTION);
            assert_eq!(got[0].2, payload);
        }
        let not_ip: Vec<(u32, Vec<u8>, &str)> = vec![
            (113, sll(ETHERTYPE_ARP, &[0; 28]), "arp"),
            (276, sll2(ETHERTYPE_IPV6, &[0x60; 40]), "ipv6"),
            (101, vec![0x60; 40], "ipv6"),
            (101, vec![0x20; 40], "non-ip"),
            (
                0,
                [&30u32.to_le_bytes()[..], &[0x60u8; 40][..]].concat(),
                "ipv6",
            ),
            (
                0,
                [&7u32.to_le_bytes()[..], &[0x45u8; 40][..]].concat(),
                "non-ip",
            ),
            (229, vec![0x60; 40], "ipv6"),
            (105, vec![0; 40], "linktype-105"),
            (276, vec![0; 10], "short-frame"),
        ];
        for (lt, frame, key) in not_ip {
            let (got, out) = run(&pcap(Order::Le, false, lt, &[(T0_S, 0, frame)])).unwrap();
            assert!(got.is_empty());
            assert_eq!(skipped(&out), vec![(key, 1)], "linktype {lt}");
        }
    }

    #[test]
    fn ip_total_length_beyond_frame_is_tolerated() {
        let payload = velo_payload(POSITION_PACKET_LEN, 5);
        let mut ip = ipv4_udp(DEFAULT_POSITION_PORT, &payload);
        ip[2..4].copy_from_slice(&1234u16.to_be_bytes()); // as early Velodyne firmware does
        let mut tso = ipv4_udp(DEFAULT_POSITION_PORT, &payload);
        tso[2..4].copy_from_slice(&0u16.to_be_bytes());
        let recs = vec![
            (T0_S, 0, eth(ETHERTYPE_IPV4, &ip)),
            (T0_S, 1, eth(ETHERTYPE_IPV4, &tso)),
        ];
        let (got, out) = run(&pcap(Order::Le, false, 1, &recs)).unwrap();
        assert!(out.skipped.is_empty(), "{:?}", out.skipped);
        assert_eq!(got.len(), 2);
        assert!(got.iter().all(|g| g.2 == payload));
        // The UDP length still has to fit.
        let mut short = ipv4_udp(DEFAULT_POSITION_PORT, &payload);
        short.truncate(short.len() - 1);
        let (got, out) = run(&pcap(
            Order::Le,
            false,
            1,
            &[(T0_S, 0, eth(ETHERTYPE_IPV4, &short))],
        ))
        .unwrap();
        assert!(got.is_empty());
        assert_eq!(skipped(&out), vec![("malformed-udp", 1)]);
    }

    #[test]
    fn linktype_upper_bits_are_fcs_flags() {
        let bytes = pcap(Order::Le, false, 0x1000_0001, &[(T0_S, 0, data_frame(0))]);
        assert_eq!(run(&bytes).unwrap().0.len(), 1);
    }

    #[test]
    fn configurable_ports() {
        let opts = PcapOptions {
            data_port: 2370,
            position_port: 8310,
        };
        let bytes = pcap(
            Order::Le,
            false,
            1,
            &[
                (T0_S, 0, data_frame(0)),
                (
                    T0_S,
                    1,
                    eth(
                        ETHERTYPE_IPV4,
                        &ipv4_udp(2370, &velo_payload(DATA_PACKET_LEN, 1)),
                    ),
                ),
                (
                    T0_S,
                    2,
                    eth(
                        ETHERTYPE_IPV4,
                        &ipv4_udp(8310, &velo_payload(POSITION_PACKET_LEN, 2)),
                    ),
                ),
            ],
        );
        let (got, out) = run_with(&bytes, opts).unwrap();
        assert_eq!(
            got.iter().map(|g| g.0).collect::<Vec<_>>(),
            vec![DATA_CONNECTION, POSITION_CONNECTION]
        );
        assert_eq!(skipped(&out), vec![("udp-port-2368", 1)]);
        // One port for both kinds: the size decides.
        let same = PcapOptions {
            data_port: 2368,
            position_port: 2368,
        };
        let pos = eth(
            ETHERTYPE_IPV4,
            &ipv4_udp(2368, &velo_payload(POSITION_PACKET_LEN, 2)),
        );
        let bytes = pcap(
            Order::Le,
            false,
            1,
            &[(T0_S, 0, data_frame(0)), (T0_S, 1, pos)],
        );
        let (got, _) = run_with(&bytes, same).unwrap();
        assert_eq!(
            got.iter().map(|g| g.0).collect::<Vec<_>>(),
            vec![DATA_CONNECTION, POSITION_CONNECTION]
        );
    }
}
