//! libpcap and pcapng captures of Velodyne LiDAR UDP traffic.
//!
//! A capture has no index, so [`PcapFile::open`] walks it once to learn per-topic counts and
//! times (that walk is what [`LogReader::summary`] returns); [`LogReader::read`] walks it again
//! and hands out UDP payloads borrowed from the memory map. The walk is a pure function over
//! `&[u8]` so tests feed it synthetic captures.
//!
//! Connections are fixed: id [`DATA_CONNECTION`] (0) is `/velodyne/data` and id
//! [`POSITION_CONNECTION`] (1) is `/velodyne/position`. Both always exist, even in a capture
//! with no packets of one kind (its count is then 0), so an id means the same thing in every
//! capture.
//!
//! Everything that is not a Velodyne packet is skipped and counted in
//! [`ReadReport::skipped`] under a stable key: `snapped` (captured length < wire length),
//! `arp`, `ipv6`, `llc` (802.3 frame without ethertype), `ethertype-0xNNNN`, `linktype-N`,
//! `non-ip` (raw/loopback frame that is not IP), `short-frame` (ends inside the link header),
//! `malformed-ipv4`, `ipv4-fragment`, `non-udp`, `malformed-udp`, `udp-port-N` (destination
//! port N), `bad-size-data-port`, `bad-size-position-port`, `bad-timestamp`,
//! `pcapng-bad-packet-block`, `pcapng-unknown-interface`, `pcapng-bad-interface`.

use std::borrow::Cow;
use std::collections::BTreeMap;
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};

use crate::error::{Error, Result};
use crate::reader::{first_path, LogReader, Sink};
use crate::types::{
    Connection, Damage, DefinitionFormat, Encoding, Filter, Format, Message, ReadReport, Summary,
    TopicStats,
};
use crate::util::{hex_prefix, map_file, Mapped};

/// Connection id of Velodyne data packets.
pub const DATA_CONNECTION: u32 = 0;
/// Connection id of Velodyne position (GPS/NMEA) packets.
pub const POSITION_CONNECTION: u32 = 1;
/// Topic of data packets.
pub const DATA_TOPIC: &str = "/velodyne/data";
/// Topic of position packets.
pub const POSITION_TOPIC: &str = "/velodyne/position";
/// Message type of data packets.
pub const DATA_TYPE: &str = "velodyne/DataPacket";
/// Message type of position packets.
pub const POSITION_TYPE: &str = "velodyne/PositionPacket";
/// UDP payload size of a Velodyne data packet.
pub const DATA_PACKET_LEN: usize = 1206;
/// UDP payload size of a Velodyne position packet.
pub const POSITION_PACKET_LEN: usize = 512;
/// Factory-default destination port of data packets.
pub const DEFAULT_DATA_PORT: u16 = 2368;
/// Factory-default destination port of position packets.
pub const DEFAULT_POSITION_PORT: u16 = 8308;

/// Which UDP destination ports carry the sensor's packets.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PcapOptions {
    /// Destination port of 1206-byte data packets.
    pub data_port: u16,
    /// Destination port of 512-byte position packets.
    pub position_port: u16,
}

impl Default for PcapOptions {
    fn default() -> Self {
        PcapOptions {
            data_port: DEFAULT_DATA_PORT,
            position_port: DEFAULT_POSITION_PORT,
        }
    }
}

/// A libpcap or pcapng capture of Velodyne UDP traffic, memory-mapped.
pub struct PcapFile {
    paths: Vec<PathBuf>,
    map: Mapped,
    format: Format,
    opts: PcapOptions,
    connections: Vec<Connection>,
    summary: Summary,
    scan: ReadReport,
}

impl PcapFile {
    /// Opens a capture with the default Velodyne ports (2368 data, 8308 position).
    pub fn open(path: &Path) -> Result<PcapFile> {
        Self::open_with(path, PcapOptions::default())
    }

    /// Opens a capture whose sensor sends to the given ports; scans it once for statistics.
    pub fn open_with(path: &Path, opts: PcapOptions) -> Result<PcapFile> {
        Self::from_mapped(map_file(path)?, path, opts)
    }

    /// Reads a capture held in memory like [`PcapFile::open_with`]; `name` labels errors and damage.
    pub fn from_bytes(bytes: Vec<u8>, name: &Path, opts: PcapOptions) -> Result<PcapFile> {
        Self::from_mapped(Mapped::Owned(bytes), name, opts)
    }

    fn from_mapped(map: Mapped, path: &Path, opts: PcapOptions) -> Result<PcapFile> {
        map.advise_sequential();
        let mut stats = [TopicStats::default(), TopicStats::default()];
        let mut messages = 0u64;
        let out = parse(&map, path, &opts, &mut |conn, t, _| {
            if let Some(s) = usize::try_from(conn).ok().and_then(|i| stats.get_mut(i)) {
                // Captures from several interfaces need not be in time order: min/max, not
                // first/last in file order.
                if s.count == 0 {
                    s.first_ns = t;
                    s.last_ns = t;
                } else {
                    s.first_ns = s.first_ns.min(t);
                    s.last_ns = s.last_ns.max(t);
                }
                s.count += 1;
            }
            messages += 1;
            ControlFlow::Continue(())
        })?;
        map.release(0, map.len());
        let [data, position] = stats;
        let summary = Summary {
            topics: BTreeMap::from([(DATA_CONNECTION, data), (POSITION_CONNECTION, position)]),
            compression: BTreeMap::new(),
            from_index: false,
        };
        let scan = ReadReport {
            messages,
            scanned: true,
            damage: out.damage,
            skipped: out.skipped,
            repaired: Vec::new(),
        };
        Ok(PcapFile {
            paths: vec![path.to_path_buf()],
            map,
            format: out.format,
            opts,
            connections: connections(),
            summary,
            scan,
        })
    }

    /// The ports this capture was opened with.
    pub fn options(&self) -> PcapOptions {
        self.opts
    }

    /// What the scan at open found (all packets, skips, damage), without reading again.
    pub fn scan_report(&self) -> &ReadReport {
        &self.scan
    }
}

fn connections() -> Vec<Connection> {
    let conn = |id, topic: &str, msg_type: &str| Connection {
        id,
        topic: topic.into(),
        msg_type: msg_type.into(),
        encoding: Encoding::Raw,
        definition: String::new(),
        definition_format: DefinitionFormat::None,
        md5sum: None,
    };
    vec![
        conn(DATA_CONNECTION, DATA_TOPIC, DATA_TYPE),
        conn(POSITION_CONNECTION, POSITION_TOPIC, POSITION_TYPE),
    ]
}

impl LogReader for PcapFile {
    fn format(&self) -> Format {
        self.format
    }

    fn paths(&self) -> &[PathBuf] {
        &self.paths
    }

    fn connections(&self) -> &[Connection] {
        &self.connections
    }

    fn summary(&mut self) -> Result<Summary> {
        Ok(self.summary.clone())
    }

    fn read(&mut self, filter: &Filter, sink: &mut Sink<'_>) -> Result<ReadReport> {
        let want = [
            filter.accepts_topic(DATA_TOPIC),
            filter.accepts_topic(POSITION_TOPIC),
        ];
        let mut messages = 0u64;
        let path = first_path(&self.paths);
        let map = &self.map;
        let base = map.as_ptr() as usize;
        let mut released = 0usize;
        let out = parse(map, path, &self.opts, &mut |conn, t, data| {
            // Keep RSS flat on long captures: drop pages behind the read position.
            let at = data.as_ptr() as usize - base;
            if at > released + RELEASE_STEP {
                map.release(released, at);
                released = at;
            }
            let wanted = usize::try_from(conn)
                .ok()
                .and_then(|i| want.get(i).copied())
                .unwrap_or(false);
            if !wanted || !filter.accepts_time(t) {
                return ControlFlow::Continue(());
            }
            messages += 1;
            sink(Message {
                connection: conn,
                log_time_ns: t,
                data: Cow::Borrowed(data),
            })
        })?;
        Ok(ReadReport {
            messages,
            scanned: true,
            damage: out.damage,
            skipped: out.skipped,
            repaired: Vec::new(),
        })
    }
}

/// Bytes consumed between two releases of mapped pages.
const RELEASE_STEP: usize = 32 << 20;

/// Receives (connection id, capture time in ns, UDP payload) for each Velodyne packet.
type OnPacket<'a, 's> = dyn FnMut(u32, u64, &'a [u8]) -> ControlFlow<()> + 's;

/// What a walk found besides the packets it delivered.
#[derive(Debug)]
struct Outcome {
    format: Format,
    skipped: BTreeMap<String, u64>,
    damage: Vec<Damage>,
}

/// Walks a capture held in memory, handing each Velodyne payload to `on_packet` in file
/// order. Damage after the file header ends the walk and is reported, not returned as error.
fn parse<'a>(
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
enum Order {
    Le,
    Be,
}

impl Order {
    fn u16(self, b: &[u8], pos: usize) -> Option<u16> {
        let s: [u8; 2] = b.get(pos..pos.checked_add(2)?)?.try_into().ok()?;
        Some(match self {
            Order::Le => u16::from_le_bytes(s),
            Order::Be => u16::from_be_bytes(s),
        })
    }

    fn u32(self, b: &[u8], pos: usize) -> Option<u32> {
        let s: [u8; 4] = b.get(pos..pos.checked_add(4)?)?.try_into().ok()?;
        Some(match self {
            Order::Le => u32::from_le_bytes(s),
            Order::Be => u32::from_be_bytes(s),
        })
    }

    fn i64(self, b: &[u8], pos: usize) -> Option<i64> {
        let s: [u8; 8] = b.get(pos..pos.checked_add(8)?)?.try_into().ok()?;
        Some(match self {
            Order::Le => i64::from_le_bytes(s),
            Order::Be => i64::from_be_bytes(s),
        })
    }
}

/// Network-order u16, as in Ethernet/IP/UDP headers.
fn be16(b: &[u8], pos: usize) -> Option<u16> {
    Order::Be.u16(b, pos)
}

/// Why a record was not delivered; `key()` is the stable name in `ReadReport::skipped`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Skip {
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
    fn key(self) -> Cow<'static, str> {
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
struct Ctx<'p> {
    path: &'p Path,
    opts: PcapOptions,
    skipped: BTreeMap<String, u64>,
    damage: Vec<Damage>,
}

impl Ctx<'_> {
    fn skip(&mut self, why: Skip) {
        let key = why.key();
        if let Some(n) = self.skipped.get_mut(key.as_ref()) {
            *n = n.saturating_add(1);
        } else {
            self.skipped.insert(key.into_owned(), 1);
        }
    }

    fn malformed(&self, offset: usize, what: String) -> Error {
        Error::Malformed {
            path: self.path.to_path_buf(),
            offset: offset as u64,
            what,
        }
    }

    fn damaged(&mut self, offset: usize, what: String) {
        self.damage.push(Damage {
            path: self.path.to_path_buf(),
            offset: offset as u64,
            what,
        });
    }

    /// Decodes one captured frame and delivers it if it is a Velodyne packet.
    fn frame<'a>(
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

/// Byte order and timestamp unit of a libpcap file, from its magic.
#[derive(Debug, Clone, Copy)]
struct PcapKind {
    order: Order,
    nanos: bool,
}

impl PcapKind {
    fn from_magic(m: &[u8]) -> Option<PcapKind> {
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

const PCAP_HEADER_LEN: usize = 24;
const PCAP_RECORD_HEADER_LEN: usize = 16;

fn parse_pcap<'a>(b: &'a [u8], ctx: &mut Ctx<'_>, on: &mut OnPacket<'a, '_>) -> Result<()> {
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

const SHB_MAGIC: [u8; 4] = [0x0a, 0x0d, 0x0d, 0x0a];
const BLOCK_SHB: u32 = 0x0a0d_0d0a;
const BLOCK_IDB: u32 = 1;
const BLOCK_OPB: u32 = 2;
const BLOCK_SPB: u32 = 3;
const BLOCK_EPB: u32 = 6;
const OPT_END: u16 = 0;
const OPT_IF_TSRESOL: u16 = 9;
const OPT_IF_TSOFFSET: u16 = 14;

/// Units of a pcapng interface's timestamps: 10^-n or 2^-n seconds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum TsResol {
    Pow10(u8),
    Pow2(u8),
}

impl TsResol {
    fn from_option(v: u8) -> TsResol {
        if v & 0x80 == 0 {
            TsResol::Pow10(v)
        } else {
            TsResol::Pow2(v & 0x7f)
        }
    }
}

/// What a pcapng Interface Description Block says about its packets.
#[derive(Debug, Clone, Copy)]
struct Iface {
    linktype: u32,
    snaplen: u32,
    resol: TsResol,
    offset_s: i64,
}

/// Converts a pcapng timestamp to ns since epoch; `None` when it does not fit a u64.
fn ts_to_ns(ts: u64, resol: TsResol, offset_s: i64) -> Option<u64> {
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

fn parse_idb(body: &[u8], o: Order) -> Option<Iface> {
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

fn parse_pcapng<'a>(b: &'a [u8], ctx: &mut Ctx<'_>, on: &mut OnPacket<'a, '_>) -> Result<()> {
    // Damage in the first section header means there is nothing to deliver: an error.
    // Later, it ends the walk and everything before it stands.
    fn stop(ctx: &mut Ctx<'_>, off: usize, what: String) -> Result<()> {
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

const LINKTYPE_NULL: u32 = 0;
const LINKTYPE_ETHERNET: u32 = 1;
const LINKTYPE_RAW: u32 = 101;
const LINKTYPE_LOOP: u32 = 108;
const LINKTYPE_LINUX_SLL: u32 = 113;
const LINKTYPE_IPV4: u32 = 228;
const LINKTYPE_IPV6: u32 = 229;
const LINKTYPE_LINUX_SLL2: u32 = 276;
const ETHERTYPE_IPV4: u16 = 0x0800;
const ETHERTYPE_ARP: u16 = 0x0806;
const ETHERTYPE_IPV6: u16 = 0x86dd;
const IPPROTO_UDP: u8 = 17;

/// Peels the link layer and IPv4 off a frame: (UDP destination port, UDP payload).
fn decode_link(linktype: u32, f: &[u8]) -> Result<(u16, &[u8]), Skip> {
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

fn ethertype(mut et: u16, mut rest: &[u8]) -> Result<(u16, &[u8]), Skip> {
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

fn raw_ip(p: &[u8]) -> Result<(u16, &[u8]), Skip> {
    match p.first().map(|v| v >> 4) {
        Some(4) => ipv4(p),
        Some(6) => Err(Skip::Ipv6),
        Some(_) => Err(Skip::NonIp),
        None => Err(Skip::ShortFrame),
    }
}

fn ipv4(p: &[u8]) -> Result<(u16, &[u8]), Skip> {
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

fn udp(u: &[u8]) -> Result<(u16, &[u8]), Skip> {
    let dst = be16(u, 2).ok_or(Skip::MalformedUdp)?;
    let len = usize::from(be16(u, 4).ok_or(Skip::MalformedUdp)?);
    if len < 8 {
        return Err(Skip::MalformedUdp);
    }
    Ok((dst, u.get(8..len).ok_or(Skip::MalformedUdp)?))
}

/// Picks the connection of a UDP payload by destination port and size.
fn classify(o: &PcapOptions, port: u16, len: usize) -> Result<u32, Skip> {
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
    use super::*;
    use proptest::prelude::*;

    type Got = (u32, u64, Vec<u8>);

    fn run_with(bytes: &[u8], opts: PcapOptions) -> Result<(Vec<Got>, Outcome)> {
        let mut got = Vec::new();
        let out = parse(bytes, Path::new("test.pcap"), &opts, &mut |c, t, d| {
            got.push((c, t, d.to_vec()));
            ControlFlow::Continue(())
        })?;
        Ok((got, out))
    }

    fn run(bytes: &[u8]) -> Result<(Vec<Got>, Outcome)> {
        run_with(bytes, PcapOptions::default())
    }

    fn skipped(out: &Outcome) -> Vec<(&str, u64)> {
        out.skipped.iter().map(|(k, v)| (k.as_str(), *v)).collect()
    }

    // ---- packet builders (network order) ----

    fn velo_payload(len: usize, tag: u8) -> Vec<u8> {
        let mut p = vec![tag; len];
        if len >= 2 {
            p[0] = 0xff;
            p[1] = 0xee;
        }
        p
    }

    fn udp_dgram(dst: u16, payload: &[u8]) -> Vec<u8> {
        let len = (8 + payload.len()) as u16;
        let mut v = Vec::new();
        v.extend(dst.to_be_bytes()); // source port = destination, as Velodyne does
        v.extend(dst.to_be_bytes());
        v.extend(len.to_be_bytes());
        v.extend([0, 0]);
        v.extend(payload);
        v
    }

    fn ipv4_pkt(proto: u8, body: &[u8], option_words: usize, frag: u16) -> Vec<u8> {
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

    fn ipv4_udp(dst: u16, payload: &[u8]) -> Vec<u8> {
        ipv4_pkt(IPPROTO_UDP, &udp_dgram(dst, payload), 0, 0)
    }

    fn eth_tagged(tags: &[u16], et: u16, body: &[u8]) -> Vec<u8> {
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

    fn eth(et: u16, body: &[u8]) -> Vec<u8> {
        eth_tagged(&[], et, body)
    }

    fn sll(et: u16, body: &[u8]) -> Vec<u8> {
        let mut v = vec![0, 0, 0, 1, 0, 6, 1, 2, 3, 4, 5, 6, 0, 0];
        v.extend(et.to_be_bytes());
        v.extend(body);
        v
    }

    fn sll2(et: u16, body: &[u8]) -> Vec<u8> {
        let mut v = et.to_be_bytes().to_vec();
        v.extend([0, 0, 0, 0, 0, 2, 0, 1, 0, 6, 1, 2, 3, 4, 5, 6, 0, 0]);
        v.extend(body);
        v
    }

    fn data_frame(tag: u8) -> Vec<u8> {
        eth(
            ETHERTYPE_IPV4,
            &ipv4_udp(DEFAULT_DATA_PORT, &velo_payload(DATA_PACKET_LEN, tag)),
        )
    }

    fn position_frame(tag: u8) -> Vec<u8> {
        eth(
            ETHERTYPE_IPV4,
            &ipv4_udp(
                DEFAULT_POSITION_PORT,
                &velo_payload(POSITION_PACKET_LEN, tag),
            ),
        )
    }

    fn arp_frame() -> Vec<u8> {
        eth(ETHERTYPE_ARP, &[0u8; 28])
    }

    // ---- container builders ----

    fn put16(o: Order, v: u16, out: &mut Vec<u8>) {
        out.extend(match o {
            Order::Le => v.to_le_bytes(),
            Order::Be => v.to_be_bytes(),
        })
    }

    fn put32(o: Order, v: u32, out: &mut Vec<u8>) {
        out.extend(match o {
            Order::Le => v.to_le_bytes(),
            Order::Be => v.to_be_bytes(),
        })
    }

    fn put64(o: Order, v: u64, out: &mut Vec<u8>) {
        out.extend(match o {
            Order::Le => v.to_le_bytes(),
            Order::Be => v.to_be_bytes(),
        })
    }

    fn pcap_header(o: Order, nanos: bool, linktype: u32) -> Vec<u8> {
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

    fn pcap_record(o: Order, sec: u32, frac: u32, frame: &[u8], orig: u32, out: &mut Vec<u8>) {
        put32(o, sec, out);
        put32(o, frac, out);
        put32(o, frame.len() as u32, out);
        put32(o, orig, out);
        out.extend(frame);
    }

    fn pcap(o: Order, nanos: bool, linktype: u32, recs: &[(u32, u32, Vec<u8>)]) -> Vec<u8> {
        let mut v = pcap_header(o, nanos, linktype);
        for (s, f, frame) in recs {
            pcap_record(o, *s, *f, frame, frame.len() as u32, &mut v);
        }
        v
    }

    /// pcapng writer: each block is appended in the current section's byte order.
    struct Ng {
        o: Order,
        buf: Vec<u8>,
    }

    impl Ng {
        fn new(o: Order) -> Ng {
            let mut ng = Ng { o, buf: Vec::new() };
            ng.shb(o);
            ng
        }

        fn block(&mut self, btype: u32, body: &[u8]) -> &mut Self {
            let padded = body.len().next_multiple_of(4);
            let total = (12 + padded) as u32;
            put32(self.o, btype, &mut self.buf);
            put32(self.o, total, &mut self.buf);
            self.buf.extend(body);
            self.buf.resize(self.buf.len() + padded - body.len(), 0);
            put32(self.o, total, &mut self.buf);
            self
        }

        fn shb(&mut self, o: Order) -> &mut Self {
            self.o = o;
            let mut b = Vec::new();
            put32(o, 0x1a2b_3c4d, &mut b);
            put16(o, 1, &mut b);
            put16(o, 0, &mut b);
            put64(o, u64::MAX, &mut b);
            self.block(BLOCK_SHB, &b)
        }

        fn idb(&mut self, linktype: u16, tsresol: Option<u8>, tsoffset: Option<i64>) -> &mut Self {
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

        fn epb(&mut self, iface: u32, ts: u64, frame: &[u8]) -> &mut Self {
            self.epb_orig(iface, ts, frame, frame.len() as u32)
        }

        fn epb_orig(&mut self, iface: u32, ts: u64, frame: &[u8], orig: u32) -> &mut Self {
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

        fn opb(&mut self, iface: u16, ts: u64, frame: &[u8]) -> &mut Self {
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

        fn spb(&mut self, frame: &[u8]) -> &mut Self {
            let mut b = Vec::new();
            put32(self.o, frame.len() as u32, &mut b);
            b.extend(frame);
            self.block(BLOCK_SPB, &b)
        }
    }

    const T0_S: u32 = 1_599_213_599;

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

    // ---- the file-backed reader ----

    fn temp_file(name: &str, bytes: &[u8]) -> PathBuf {
        let p = std::env::temp_dir().join(format!("ugv-pcap-{}-{name}", std::process::id()));
        std::fs::write(&p, bytes).unwrap();
        p
    }

    #[test]
    fn reader_summary_matches_read() {
        let recs = vec![
            (T0_S + 2, 0, data_frame(1)),
            (T0_S, 0, position_frame(2)),
            (T0_S + 1, 0, arp_frame()),
            (T0_S + 1, 500, data_frame(3)),
        ];
        let mut bytes = pcap(Order::Le, false, 1, &recs);
        bytes.extend([1, 2, 3]);
        let path = temp_file("summary.pcap", &bytes);
        let mut r = PcapFile::open(&path).unwrap();
        assert_eq!(r.format(), Format::Pcap);
        assert_eq!(r.paths(), std::slice::from_ref(&path));
        assert_eq!(r.options(), PcapOptions::default());
        let conns = r.connections();
        assert_eq!(conns.len(), 2);
        assert_eq!((conns[0].id, conns[0].topic.as_str()), (0, DATA_TOPIC));
        assert_eq!(
            (conns[1].id, conns[1].msg_type.as_str()),
            (1, POSITION_TYPE)
        );
        assert!(conns
            .iter()
            .all(|c| c.encoding == Encoding::Raw && c.definition.is_empty()));
        let s = r.summary().unwrap();
        assert!(!s.from_index);
        let d = &s.topics[&DATA_CONNECTION];
        assert_eq!(
            (d.count, d.first_ns, d.last_ns),
            (
                2,
                (u64::from(T0_S) + 1) * 1_000_000_000 + 500_000,
                (u64::from(T0_S) + 2) * 1_000_000_000
            )
        );
        assert_eq!(s.topics[&POSITION_CONNECTION].count, 1);
        assert_eq!(r.scan_report().messages, 3);
        assert_eq!(r.scan_report().damage.len(), 1);

        let mut seen = Vec::new();
        let report = r
            .read(&Filter::default(), &mut |m: Message<'_>| {
                assert!(matches!(m.data, Cow::Borrowed(_)));
                seen.push((m.connection, m.log_time_ns, m.data.len()));
                ControlFlow::Continue(())
            })
            .unwrap();
        assert_eq!(report.messages, 3);
        assert!(report.scanned && report.lossy());
        assert_eq!(report.damage, r.scan_report().damage);
        assert_eq!(report.skipped, BTreeMap::from([("arp".to_string(), 1)]));
        assert_eq!(seen[1], (1, u64::from(T0_S) * 1_000_000_000, 512));

        let only_pos = Filter {
            topics: Some(vec![POSITION_TOPIC.into()]),
            ..Filter::default()
        };
        let report = r.read(&only_pos, &mut |m| {
            assert_eq!(m.connection, POSITION_CONNECTION);
            ControlFlow::Continue(())
        });
        assert_eq!(report.unwrap().messages, 1);
        let late = Filter {
            start_ns: Some((u64::from(T0_S) + 1) * 1_000_000_000),
            end_ns: Some((u64::from(T0_S) + 2) * 1_000_000_000),
            ..Filter::default()
        };
        assert_eq!(
            r.read(&late, &mut |_| ControlFlow::Continue(()))
                .unwrap()
                .messages,
            1
        );

        let empty = r.summary().unwrap();
        assert_eq!(empty, s, "summary is stable");
        std::fs::remove_file(&path).unwrap();
    }

    #[test]
    fn reader_rejects_non_capture() {
        let path = temp_file("raw.bin", &velo_payload(DATA_PACKET_LEN, 0).repeat(3));
        match PcapFile::open(&path) {
            Err(Error::Malformed {
                path: p,
                offset: 0,
                what,
            }) => {
                assert_eq!(p, path);
                assert!(what.contains("ff ee"), "{what}");
            }
            Err(e) => panic!("wrong error {e}"),
            Ok(_) => panic!("raw payloads opened as a capture"),
        }
        std::fs::remove_file(&path).unwrap();
        let empty = temp_file("empty.pcap", &[]);
        assert!(matches!(
            PcapFile::open(&empty),
            Err(Error::Malformed { .. })
        ));
        std::fs::remove_file(&empty).unwrap();
    }

    #[test]
    fn from_bytes_reads_like_open() {
        let recs = vec![
            (T0_S, 0, data_frame(1)),
            (T0_S, 1, arp_frame()),
            (T0_S + 1, 0, position_frame(2)),
        ];
        let mut bytes = pcap(Order::Be, true, 1, &recs);
        bytes.extend([9; 7]);
        let path = temp_file("from-bytes.pcap", &bytes);
        let mut from_file = PcapFile::open(&path).unwrap();
        let mut in_memory = PcapFile::from_bytes(bytes, &path, PcapOptions::default()).unwrap();
        std::fs::remove_file(&path).unwrap();
        assert_eq!(in_memory.paths(), from_file.paths());
        assert_eq!(in_memory.summary().unwrap(), from_file.summary().unwrap());
        assert_eq!(in_memory.scan_report(), from_file.scan_report());
        let mut got = [Vec::new(), Vec::new()];
        for (r, out) in [&mut from_file, &mut in_memory].into_iter().zip(&mut got) {
            let report = r
                .read(&Filter::default(), &mut |m| {
                    out.push((m.connection, m.log_time_ns, m.data.into_owned()));
                    ControlFlow::Continue(())
                })
                .unwrap();
            assert_eq!(report.messages, 2);
        }
        assert_eq!(got[0], got[1]);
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
