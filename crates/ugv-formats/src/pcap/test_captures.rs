//! Test fixtures shared by the pcap modules' tests: a walk that collects what it delivers,
//! and builders of frames (Ethernet, Linux cooked, IPv4/UDP, Velodyne payloads) and of
//! libpcap and pcapng containers.

use std::ops::ControlFlow;
use std::path::Path;

// Every module's items, so a test module needs only this glob and its own.
pub(super) use super::link::*;
pub(super) use super::pcapng::*;
pub(super) use super::walk::*;
pub(super) use super::*;
pub(super) use crate::error::{Error, Result};

pub(super) type Got = (u32, u64, Vec<u8>);

pub(super) fn run_with(bytes: &[u8], opts: PcapOptions) -> Result<(Vec<Got>, Outcome)> {
    let mut got = Vec::new();
    let out = parse(bytes, Path::new("test.pcap"), &opts, &mut |c, t, d| {
        got.push((c, t, d.to_vec()));
        ControlFlow::Continue(())
    })?;
    Ok((got, out))
}

pub(super) fn run(bytes: &[u8]) -> Result<(Vec<Got>, Outcome)> {
    run_with(bytes, PcapOptions::default())
}

pub(super) fn skipped(out: &Outcome) -> Vec<(&str, u64)> {
    out.skipped.iter().map(|(k, v)| (k.as_str(), *v)).collect()
}

// ---- packet builders (network order) ----

pub(super) fn velo_payload(len: usize, tag: u8) -> Vec<u8> {
    let mut p = vec![tag; len];
    if len >= 2 {
        p[0] = 0xff;
        p[1] = 0xee;
    }
    p
}

pub(super) fn udp_dgram(dst: u16, payload: &[u8]) -> Vec<u8> {
    let len = (8 + payload.len()) as u16;
    let mut v = Vec::new();
    v.extend(dst.to_be_bytes()); // source port = destination, as Velodyne does
    v.extend(dst.to_be_bytes());
    v.extend(len.to_be_bytes());
    v.extend([0, 0]);
    v.extend(payload);
    v
}

pub(super) fn ipv4_pkt(proto: u8, body: &[u8], option_words: usize, frag: u16) -> Vec<u8> {
    let hl = 20 + 4 * option_words;
    let total = (hl + body.len()) as u16;
    let mut v = vec![0x40 | (hl / 4) as u8, 0];
    v.extend(total.to_be_bytes());
    v.extend([0, 0]);
    v.extend(frag.to_be_bytes());
    v.extend([64, proto, 0, 0, 192, 168, 1, 201, 255, 255, 255, 255]);
    v.extend(std::iter::repeat_n(1u8, 4 * option_words)); // NOP options
    v.extend(body);
    v
}

pub(super) fn ipv4_udp(dst: u16, payload: &[u8]) -> Vec<u8> {
    ipv4_pkt(IPPROTO_UDP, &udp_dgram(dst, payload), 0, 0)
}

pub(super) fn eth_tagged(tags: &[u16], et: u16, body: &[u8]) -> Vec<u8> {
    let mut v = vec![0xff; 6];
    v.extend([0x60, 0x76, 0x88, 0x00, 0x00, 0x01]);
    for &tpid in tags {
        v.extend(tpid.to_be_bytes());
        v.extend([0x00, 0x05]); // TCI: VLAN 5
    }
    v.extend(et.to_be_bytes());
    v.extend(body);
    v
}

pub(super) fn eth(et: u16, body: &[u8]) -> Vec<u8> {
    eth_tagged(&[], et, body)
}

pub(super) fn sll(et: u16, body: &[u8]) -> Vec<u8> {
    let mut v = vec![0, 0, 0, 1, 0, 6, 1, 2, 3, 4, 5, 6, 0, 0];
    v.extend(et.to_be_bytes());
    v.extend(body);
    v
}

pub(super) fn sll2(et: u16, body: &[u8]) -> Vec<u8> {
    let mut v = et.to_be_bytes().to_vec();
    v.extend([0, 0, 0, 0, 0, 2, 0, 1, 0, 6, 1, 2, 3, 4, 5, 6, 0, 0]);
    v.extend(body);
    v
}

pub(super) fn data_frame(tag: u8) -> Vec<u8> {
    eth(
        ETHERTYPE_IPV4,
        &ipv4_udp(DEFAULT_DATA_PORT, &velo_payload(DATA_PACKET_LEN, tag)),
    )
}

pub(super) fn position_frame(tag: u8) -> Vec<u8> {
    eth(
        ETHERTYPE_IPV4,
        &ipv4_udp(
            DEFAULT_POSITION_PORT,
            &velo_payload(POSITION_PACKET_LEN, tag),
        ),
    )
}

pub(super) fn arp_frame() -> Vec<u8> {
    eth(ETHERTYPE_ARP, &[0u8; 28])
}

// ---- container builders ----

pub(super) fn put16(o: Order, v: u16, out: &mut Vec<u8>) {
    out.extend(match o {
        Order::Le => v.to_le_bytes(),
        Order::Be => v.to_be_bytes(),
    })
}

pub(super) fn put32(o: Order, v: u32, out: &mut Vec<u8>) {
    out.extend(match o {
        Order::Le => v.to_le_bytes(),
        Order::Be => v.to_be_bytes(),
    })
}

pub(super) fn put64(o: Order, v: u64, out: &mut Vec<u8>) {
    out.extend(match o {
        Order::Le => v.to_le_bytes(),
        Order::Be => v.to_be_bytes(),
    })
}

pub(super) fn pcap_header(o: Order, nanos: bool, linktype: u32) -> Vec<u8> {
    let mut v = Vec::new();
    put32(o, if nanos { 0xa1b2_3c4d } else { 0xa1b2_c3d4 }, &mut v);
    put16(o, 2, &mut v);
    put16(o, 4, &mut v);
    put32(o, 0, &mut v);
    put32(o, 0, &mut v);
    put32(o, 65535, &mut v);
    put32(o, linktype, &mut v);
    v
}

pub(super) fn pcap_record(
    o: Order,
    sec: u32,
    frac: u32,
    frame: &[u8],
    orig: u32,
    out: &mut Vec<u8>,
) {
    put32(o, sec, out);
    put32(o, frac, out);
    put32(o, frame.len() as u32, out);
    put32(o, orig, out);
    out.extend(frame);
}

pub(super) fn pcap(o: Order, nanos: bool, linktype: u32, recs: &[(u32, u32, Vec<u8>)]) -> Vec<u8> {
    let mut v = pcap_header(o, nanos, linktype);
    for (s, f, frame) in recs {
        pcap_record(o, *s, *f, frame, frame.len() as u32, &mut v);
    }
    v
}

/// pcapng writer: each block is appended in the current section's byte order.
pub(super) struct Ng {
    pub(super) o: Order,
    pub(super) buf: Vec<u8>,
}

impl Ng {
    pub(super) fn new(o: Order) -> Ng {
        let mut ng = Ng { o, buf: Vec::new() };
        ng.shb(o);
        ng
    }

    pub(super) fn block(&mut self, btype: u32, body: &[u8]) -> &mut Self {
        let padded = body.len().next_multiple_of(4);
        let total = (12 + padded) as u32;
        put32(self.o, btype, &mut self.buf);
        put32(self.o, total, &mut self.buf);
        self.buf.extend(body);
        self.buf.resize(self.buf.len() + padded - body.len(), 0);
        put32(self.o, total, &mut self.buf);
        self
    }

    pub(super) fn shb(&mut self, o: Order) -> &mut Self {
        self.o = o;
        let mut b = Vec::new();
        put32(o, 0x1a2b_3c4d, &mut b);
        put16(o, 1, &mut b);
        put16(o, 0, &mut b);
        put64(o, u64::MAX, &mut b);
        self.block(BLOCK_SHB, &b)
    }

    pub(super) fn idb(
        &mut self,
        linktype: u16,
        tsresol: Option<u8>,
        tsoffset: Option<i64>,
    ) -> &mut Self {
        let o = self.o;
        let mut b = Vec::new();
        put16(o, linktype, &mut b);
        put16(o, 0, &mut b);
        put32(o, 0, &mut b);
        // An unrelated option first, to exercise the option walk and its padding.
        put16(o, 2, &mut b); // if_name
        put16(o, 3, &mut b);
        b.extend(b"et0\0");
        if let Some(r) = tsresol {
            put16(o, OPT_IF_TSRESOL, &mut b);
            put16(o, 1, &mut b);
            b.extend([r, 0, 0, 0]);
        }
        if let Some(s) = tsoffset {
            put16(o, OPT_IF_TSOFFSET, &mut b);
            put16(o, 8, &mut b);
            put64(o, s as u64, &mut b);
        }
        put16(o, OPT_END, &mut b);
        put16(o, 0, &mut b);
        self.block(BLOCK_IDB, &b)
    }

    pub(super) fn epb(&mut self, iface: u32, ts: u64, frame: &[u8]) -> &mut Self {
        self.epb_orig(iface, ts, frame, frame.len() as u32)
    }

    pub(super) fn epb_orig(&mut self, iface: u32, ts: u64, frame: &[u8], orig: u32) -> &mut Self {
        let o = self.o;
        let mut b = Vec::new();
        put32(o, iface, &mut b);
        put32(o, (ts >> 32) as u32, &mut b);
        put32(o, ts as u32, &mut b);
        put32(o, frame.len() as u32, &mut b);
        put32(o, orig, &mut b);
        b.extend(frame);
        self.block(BLOCK_EPB, &b)
    }

    pub(super) fn opb(&mut self, iface: u16, ts: u64, frame: &[u8]) -> &mut Self {
        let o = self.o;
        let mut b = Vec::new();
        put16(o, iface, &mut b);
        put16(o, 0, &mut b);
        put32(o, (ts >> 32) as u32, &mut b);
        put32(o, ts as u32, &mut b);
        put32(o, frame.len() as u32, &mut b);
        put32(o, frame.len() as u32, &mut b);
        b.extend(frame);
        self.block(BLOCK_OPB, &b)
    }

    pub(super) fn spb(&mut self, frame: &[u8]) -> &mut Self {
        let mut b = Vec::new();
        put32(self.o, frame.len() as u32, &mut b);
        b.extend(frame);
        self.block(BLOCK_SPB, &b)
    }
}

pub(super) const T0_S: u32 = 1_599_213_599;
