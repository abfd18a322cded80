//! The pcap reader against real Velodyne captures.
//!
//! Tests named `fixture_*` use the small permissively licensed copies in `fixtures/pcap/` and
//! always run; tests named `shared_*` use `../shared/realdata/velodyne-pcap/` and are skipped
//! (with a message) when that collection is absent. Expected figures come from
//! `../shared/realdata/PROVENANCE.md` section 1 and from the independent Python walk quoted
//! next to the time constants below.

use std::collections::BTreeMap;
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};

use ugv_formats::pcap::{
    PcapFile, DATA_CONNECTION, DATA_PACKET_LEN, DATA_TOPIC, POSITION_CONNECTION,
    POSITION_PACKET_LEN, POSITION_TOPIC,
};
use ugv_formats::{Error, Filter, Format, LogReader, ReadReport};

fn fixture(name: &str) -> PathBuf {
    Path::new(&manifest_dir())
        .join("../../fixtures/pcap")
        .join(name)
}

/// `../shared/realdata/velodyne-pcap/<rel>`, or `None` (after saying so) when absent.
fn shared(rel: &str) -> Option<PathBuf> {
    let root = Path::new(&manifest_dir()).join("../../../shared/realdata");
    if !root.is_dir() {
        println!(
            "skipping check of {rel}: ../shared is absent ({} not found)",
            root.display()
        );
        return None;
    }
    Some(root.join("velodyne-pcap").join(rel))
}

/// What a full read of a capture delivered.
#[derive(Debug, Default)]
struct Tally {
    data: u64,
    position: u64,
    data_first_ns: Option<u64>,
    data_last_ns: Option<u64>,
    position_first_ns: Option<u64>,
    position_last_ns: Option<u64>,
    first_data: Option<Vec<u8>>,
    first_position: Option<Vec<u8>>,
}

fn read_all(path: &Path) -> (PcapFile, Tally, ReadReport) {
    let mut r = PcapFile::open(path).unwrap_or_else(|e| panic!("{e}"));
    let mut t = Tally::default();
    let report = r
        .read(&Filter::default(), &mut |m| {
            let (n, first, last, payload, len) = match m.connection {
                DATA_CONNECTION => (
                    &mut t.data,
                    &mut t.data_first_ns,
                    &mut t.data_last_ns,
                    &mut t.first_data,
                    DATA_PACKET_LEN,
                ),
                POSITION_CONNECTION => (
                    &mut t.position,
                    &mut t.position_first_ns,
                    &mut t.position_last_ns,
                    &mut t.first_position,
                    POSITION_PACKET_LEN,
                ),
                other => panic!("unexpected connection {other}"),
            };
            assert_eq!(m.data.len(), len);
            *n += 1;
            first.get_or_insert(m.log_time_ns);
            *last = Some(m.log_time_ns);
            payload.get_or_insert_with(|| m.data.to_vec());
            ControlFlow::Continue(())
        })
        .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(report.messages, t.data + t.position);
    (r, t, report)
}

/// Counts, skips and the summary/read agreement every capture must show.
fn check_counts(path: &Path, data: u64, position: u64, product: u8) -> (Tally, ReadReport) {
    let (mut r, t, report) = read_all(path);
    assert_eq!(r.format(), Format::Pcap);
    assert_eq!((t.data, t.position), (data, position), "{}", path.display());
    let s = r.summary().unwrap();
    assert!(!s.from_index);
    assert_eq!(s.topics[&DATA_CONNECTION].count, data);
    assert_eq!(s.topics[&POSITION_CONNECTION].count, position);
    assert_eq!(Some(s.topics[&DATA_CONNECTION].first_ns), t.data_first_ns);
    assert_eq!(Some(s.topics[&DATA_CONNECTION].last_ns), t.data_last_ns);
    assert_eq!(r.scan_report().skipped, report.skipped);
    assert_eq!(r.scan_report().damage, report.damage);
    let first = t.first_data.as_deref().expect("a data packet");
    // Block flag 0xFFEE, and byte 1205 is the product id.
    assert_eq!(&first[..2], &[0xff, 0xee]);
    assert_eq!(first[1205], product, "product byte of {}", path.display());
    (t, report)
}

// Capture times below were computed independently with Python's struct module, walking the
// libpcap records (24-byte global header, then 16-byte headers `<IIII` = sec, usec, incl, orig),
// taking Ethernet/IPv4/UDP frames with destination port 2368 and UDP length 1214 (data) or port
// 8308 and length 520 (position), and printing sec * 10**9 + usec * 1000 of the first and last:
//
//   b = open(f, 'rb').read(); off = 24
//   while off + 16 <= len(b):
//       s, us, incl, orig = struct.unpack('<IIII', b[off:off+16])
//       if off + 16 + incl > len(b): break
//       pkt = b[off+16:off+16+incl]
//       if pkt[12:14] == b'\x08\x00' and pkt[23] == 17:
//           u = pkt[14 + (pkt[14] & 15) * 4:]
//           key = struct.unpack('>HH', u[2:6])   # (dst port, udp length)
//           ...record s * 10**9 + us * 1000 under key
//       off += 16 + incl

/// my.pcap: first and last data packet, first and last position packet (ns since epoch).
const MY_DATA_FIRST_NS: u64 = 1_599_213_599_872_340_000;
const MY_DATA_LAST_NS: u64 = 1_599_213_600_236_023_000;
const MY_POSITION_FIRST_NS: u64 = 1_599_213_599_877_620_000;
const MY_POSITION_LAST_NS: u64 = 1_599_213_600_228_909_000;
/// my.pcap: byte offset of the truncated last record's header (24 + the 78 intact records).
const MY_TRUNCATED_RECORD_OFFSET: u64 = 72_426;

/// velodyne_vlp16.pcap: same figures as for my.pcap.
const VLP16_DATA_FIRST_NS: u64 = 1_415_644_617_383_637_000;
const VLP16_DATA_LAST_NS: u64 = 1_415_644_617_494_049_000;
const VLP16_POSITION_FIRST_NS: u64 = 1_415_644_617_386_728_000;
const VLP16_POSITION_LAST_NS: u64 = 1_415_644_617_492_789_000;

fn check_my_pcap(path: &Path) {
    let (t, report) = check_counts(path, 41, 36, 0x22);
    assert_eq!(
        report.skipped,
        BTreeMap::from([("arp".to_string(), 1)]),
        "the one ARP frame is the only skip"
    );
    assert_eq!(report.damage.len(), 1, "{:?}", report.damage);
    let d = &report.damage[0];
    assert_eq!(d.path, path);
    assert_eq!(d.offset, MY_TRUNCATED_RECORD_OFFSET);
    assert!(
        d.what.contains("554") && d.what.contains("312"),
        "damage should name the declared 554 B and the 312 B shortfall: {}",
        d.what
    );
    assert!(report.lossy());
    assert_eq!(t.data_first_ns, Some(MY_DATA_FIRST_NS));
    assert_eq!(t.data_last_ns, Some(MY_DATA_LAST_NS));
    assert_eq!(t.position_first_ns, Some(MY_POSITION_FIRST_NS));
    assert_eq!(t.position_last_ns, Some(MY_POSITION_LAST_NS));
    let pos = t.first_position.expect("a position packet");
    assert!(contains(&pos, b"$GPRMC,"), "position packets carry NMEA");
}

fn check_vlp16(path: &Path) {
    let (t, report) = check_counts(path, 84, 16, 0x21);
    assert!(report.skipped.is_empty() && report.damage.is_empty());
    assert_eq!(t.data_first_ns, Some(VLP16_DATA_FIRST_NS));
    assert_eq!(t.data_last_ns, Some(VLP16_DATA_LAST_NS));
    assert_eq!(t.position_first_ns, Some(VLP16_POSITION_FIRST_NS));
    assert_eq!(t.position_last_ns, Some(VLP16_POSITION_LAST_NS));
}

fn check_example(path: &Path) {
    let (t, report) = check_counts(path, 84, 0, 0x22);
    assert!(report.skipped.is_empty() && report.damage.is_empty());
    assert!(t.first_position.is_none());
    let mut r = PcapFile::open(path).unwrap();
    let s = r.summary().unwrap();
    assert_eq!(
        r.connections().len(),
        2,
        "both connections exist even when one is empty"
    );
    assert_eq!(s.topics[&POSITION_CONNECTION].count, 0);
}

fn contains(hay: &[u8], needle: &[u8]) -> bool {
    hay.windows(needle.len()).any(|w| w == needle)
}

#[test]
fn fixture_my_pcap_counts_times_and_truncated_tail() {
    check_my_pcap(&fixture("my.pcap"));
}

#[test]
fn fixture_velodyne_vlp16() {
    check_vlp16(&fixture("velodyne_vlp16.pcap"));
}

#[test]
fn fixture_velodyne_example_has_no_position_packets() {
    check_example(&fixture("velodyne_example.pcap"));
}

#[test]
fn fixture_filters_and_early_stop() {
    let mut r = PcapFile::open(&fixture("my.pcap")).unwrap();
    let only_position = Filter {
        topics: Some(vec![POSITION_TOPIC.into()]),
        ..Filter::default()
    };
    let report = r
        .read(&only_position, &mut |m| {
            assert_eq!(m.connection, POSITION_CONNECTION);
            ControlFlow::Continue(())
        })
        .unwrap();
    assert_eq!(report.messages, 36);
    // Damage is found whatever the filter keeps.
    assert_eq!(report.damage.len(), 1);

    let window = Filter {
        topics: Some(vec![DATA_TOPIC.into()]),
        start_ns: Some(MY_DATA_FIRST_NS),
        end_ns: Some(MY_DATA_LAST_NS),
    };
    let report = r.read(&window, &mut |_| ControlFlow::Continue(())).unwrap();
    assert_eq!(
        report.messages, 40,
        "end is exclusive: the last data packet is out"
    );

    let mut seen = 0;
    let report = r
        .read(&Filter::default(), &mut |_| {
            seen += 1;
            if seen == 5 {
                ControlFlow::Break(())
            } else {
                ControlFlow::Continue(())
            }
        })
        .unwrap();
    assert_eq!((seen, report.messages), (5, 5));
    assert!(report.damage.is_empty(), "stopped before the damaged tail");
}

#[test]
fn shared_copies_match_fixtures() {
    let Some(my) = shared("btlad-ScanParser/my.pcap") else {
        return;
    };
    check_my_pcap(&my);
    check_vlp16(&shared("rust-lidar-utils/velodyne_vlp16.pcap").unwrap());
    check_example(&shared("rust-lidar-utils/velodyne_example.pcap").unwrap());
}

#[test]
fn shared_veloview_vlp16_50_frames() {
    let Some(p) = shared("veloview/vlp-16-test-90deg-1-50-frames.pcap") else {
        return;
    };
    let (_, report) = check_counts(&p, 1902, 367, 0x21);
    assert!(report.skipped.is_empty() && report.damage.is_empty());
}

#[test]
fn shared_hdl32_named_vlp32() {
    let Some(p) = shared("rust-lidar-utils/velodyne_vlp32.pcap") else {
        return;
    };
    let (t, report) = check_counts(&p, 91, 9, 0x21);
    assert!(report.skipped.is_empty() && report.damage.is_empty());
    let pos = t.first_position.expect("a position packet");
    assert!(contains(&pos, b"$GPRMC,214616,A,3708.3443,N,12139.4299,W"));
}

#[test]
fn shared_raw_payload_dump_is_not_a_capture() {
    let Some(p) = shared("einride-vlp16-go/recording.bin") else {
        return;
    };
    match PcapFile::open(&p) {
        Err(Error::Malformed { path, offset, .. }) => {
            assert_eq!(path, p);
            assert_eq!(offset, 0);
        }
        Err(e) => panic!("expected a Malformed error, got {e}"),
        Ok(_) => panic!("raw payload dump opened as a capture"),
    }
}

/// Issue #16 item 9 (the reader's part): a capture whose first record header is garbled
/// (captured length 0x7FFFFFFF) holds no readable packet; the damage must name the file,
/// the record's offset (24, right after the global header) and what was expected there,
/// and not call a whole capture "truncated".
#[test]
fn regression_lidar_first_record_damage_is_named_with_its_offset() {
    let mut bytes = std::fs::read(fixture("velodyne_vlp16.pcap")).unwrap();
    let total = bytes.len();
    bytes[24 + 8..24 + 12].copy_from_slice(&0x7FFF_FFFFu32.to_le_bytes());
    let mut r =
        PcapFile::from_bytes(bytes, Path::new("first-bad.pcap"), Default::default()).unwrap();
    let s = r.summary().unwrap();
    assert_eq!(s.topics[&DATA_CONNECTION].count, 0);
    let scan = r.scan_report().clone();
    let mut n = 0u64;
    let rep = r
        .read(&Filter::default(), &mut |_| {
            n += 1;
            ControlFlow::Continue(())
        })
        .unwrap();
    assert_eq!(n, 0);
    for rep in [&scan, &rep] {
        assert!(rep.lossy());
        assert_eq!(rep.damage.len(), 1, "{:?}", rep.damage);
        let d = &rep.damage[0];
        assert_eq!(d.path, PathBuf::from("first-bad.pcap"));
        assert_eq!(d.offset, 24);
        assert_eq!(
            d.what,
            format!(
                "pcap record header declares 2147483647 captured bytes, expected at most the \
                 capture's snap length 65535 (a damaged record header; {} bytes follow it)",
                total - 24 - 16
            )
        );
    }
}

/// The package directory: cargo's CARGO_MANIFEST_DIR at run time, so a test binary reused from
/// another checkout of the same sources (cargo's fingerprints ignore the path) reads this
/// checkout's fixtures; the compile-time value when run by hand.
#[allow(dead_code)]
fn manifest_dir() -> PathBuf {
    std::env::var_os("CARGO_MANIFEST_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| env!("CARGO_MANIFEST_DIR").into())
}
