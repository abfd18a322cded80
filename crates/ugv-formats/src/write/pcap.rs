//! Classic pcap writer (Ethernet link type, µs timestamps) for UDP datagrams, as tcpdump or
//! Wireshark capture a Velodyne's broadcast.

use std::io::{self, Write};

/// An IPv4/UDP endpoint.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Endpoint {
    /// IPv4 address.
    pub ip: [u8; 4],
    /// UDP port.
    pub port: u16,
}

/// Streams UDP datagrams into a pcap file.
pub struct PcapWriter<W: Write> {
    out: W,
    ip_id: u16,
}

fn ipv4_checksum(h: &[u8]) -> u16 {
    let mut sum = 0u32;
    for c in h.chunks(2) {
        sum += u32::from(u16::from_be_bytes([c[0], c[1]]));
    }
    while sum > 0xFFFF {
        sum = (sum & 0xFFFF) + (sum >> 16);
    }
    !(sum as u16)
}

impl<W: Write> PcapWriter<W> {
    /// Writes the global header (magic a1b2c3d4, v2.4, snaplen 65535, Ethernet).
    pub fn new(mut out: W) -> io::Result<Self> {
        let mut h = Vec::with_capacity(24);
        h.extend_from_slice(&0xa1b2_c3d4u32.to_le_bytes());
        h.extend_from_slice(&2u16.to_le_bytes());
        h.extend_from_slice(&4u16.to_le_bytes());
        h.extend_from_slice(&0i32.to_le_bytes());
        h.extend_from_slice(&0u32.to_le_bytes());
        h.extend_from_slice(&65535u32.to_le_bytes());
        h.extend_from_slice(&1u32.to_le_bytes());
        out.write_all(&h)?;
        Ok(PcapWriter { out, ip_id: 0 })
    }

    /// Appends one Ethernet/IPv4/UDP frame captured at `time_ns` (rounded down to µs).
    pub fn write_udp(
        &mut self,
        time_ns: i64,
        src: Endpoint,
        dst: Endpoint,
        payload: &[u8],
    ) -> io::Result<()> {
        let udp_len = 8 + payload.len();
        let ip_len = 20 + udp_len;
        let frame_len = 14 + ip_len;
        let mut f = Vec::with_capacity(16 + frame_len);
        let us = time_ns.max(0) / 1000;
        f.extend_from_slice(&((us / 1_000_000) as u32).to_le_bytes());
        f.extend_from_slice(&((us % 1_000_000) as u32).to_le_bytes());
        f.extend_from_slice(&(frame_len as u32).to_le_bytes());
        f.extend_from_slice(&(frame_len as u32).to_le_bytes());
        // Ethernet: broadcast destination, the Velodyne's vendor-prefixed source MAC.
        f.extend_from_slice(&[0xff; 6]);
        f.extend_from_slice(&[0x60, 0x76, 0x88, 0x00, 0x00, src.ip[3]]);
        f.extend_from_slice(&0x0800u16.to_be_bytes());
        let ip_start = f.len();
        f.extend_from_slice(&[0x45, 0x00]);
        f.extend_from_slice(&(ip_len as u16).to_be_bytes());
        f.extend_from_slice(&self.ip_id.to_be_bytes());
        self.ip_id = self.ip_id.wrapping_add(1);
        f.extend_from_slice(&[0x40, 0x00, 64, 17, 0, 0]);
        f.extend_from_slice(&src.ip);
        f.extend_from_slice(&dst.ip);
        let ck = ipv4_checksum(&f[ip_start..ip_start + 20]);
        f[ip_start + 10..ip_start + 12].copy_from_slice(&ck.to_be_bytes());
        f.extend_from_slice(&src.port.to_be_bytes());
        f.extend_from_slice(&dst.port.to_be_bytes());
        f.extend_from_slice(&(udp_len as u16).to_be_bytes());
        // UDP checksum 0 = not computed, as the Velodyne itself sends.
        f.extend_from_slice(&[0, 0]);
        f.extend_from_slice(payload);
        self.out.write_all(&f)
    }

    /// Flushes and returns the underlying writer.
    pub fn finish(mut self) -> io::Result<W> {
        self.out.flush()?;
        Ok(self.out)
    }
}
