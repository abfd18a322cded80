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
//!
//! One concern per file: `walk.rs` is the walk both containers share (dispatch on the magic,
//! skip reasons, damage, the per-frame decode); `libpcap.rs` and `pcapng.rs` frame the two
//! containers; `link.rs` takes a frame apart down to the UDP payload (Ethernet with VLAN
//! tags, Linux cooked v1/v2, raw IP, loopback) and classifies it by port and size. This
//! file holds [`PcapFile`], its fixed connections and the [`LogReader`] entry points.

mod libpcap;
mod link;
mod pcapng;
#[cfg(test)]
mod test_captures;
mod walk;

use std::borrow::Cow;
use std::collections::BTreeMap;
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};

use crate::error::Result;
use crate::reader::{first_path, LogReader, Sink};
use crate::types::{
    Connection, DefinitionFormat, Encoding, Filter, Format, Message, ReadReport, Summary,
    TopicStats,
};
use crate::util::{map_file, Mapped};

use walk::parse;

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
        let mut released = 0usize;
        let out = parse(&map, path, &opts, &mut |conn, t, data| {
            // This pass touches every page too: without releasing behind it, opening a
            // capture held all of it resident (567 MB of RSS for a 572 MB pcap).
            map.release_behind(data, &mut released, RELEASE_STEP);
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

    fn locator(&self) -> crate::reader::Locator {
        match &self.map {
            Mapped::Map(..) => crate::reader::Locator::of(0, &self.map),
            _ => crate::reader::Locator::default(),
        }
    }

    fn read(&mut self, filter: &Filter, sink: &mut Sink<'_>) -> Result<ReadReport> {
        let want = [
            filter.accepts_topic(DATA_TOPIC),
            filter.accepts_topic(POSITION_TOPIC),
        ];
        let mut messages = 0u64;
        let path = first_path(&self.paths);
        let map = &self.map;
        let mut released = 0usize;
        let out = parse(map, path, &self.opts, &mut |conn, t, data| {
            // Keep RSS flat on long captures: drop pages behind the read position.
            map.release_behind(data, &mut released, RELEASE_STEP);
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

/// Bytes consumed between two releases of mapped pages: what stays resident of a capture at
/// most. 32 MiB made a bag + pcap ingest peak ~47 MiB above the bag's alone; a `madvise`
/// per 4 MiB is ~140 calls for a 10-minute capture.
const RELEASE_STEP: usize = 4 << 20;

#[cfg(test)]
mod tests {
    use super::test_captures::*;
    use super::*;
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
}
