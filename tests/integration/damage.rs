//! Issue #16, "Data safety on real logs nobody here wrote": fixtures copied into a temporary
//! directory and damaged by hand, run through the real binary.

use std::path::{Path, PathBuf};

use crate::util::*;

/// Copies `src` into `dir` as `name` with `patch` applied to its bytes.
fn damaged_copy(src: &Path, dir: &Path, name: &str, patch: impl FnOnce(&mut Vec<u8>)) -> PathBuf {
    let mut b = std::fs::read(src).unwrap();
    patch(&mut b);
    let p = dir.join(name);
    std::fs::write(&p, b).unwrap();
    p
}

fn le32(b: &[u8], p: usize) -> usize {
    u32::from_le_bytes(b[p..p + 4].try_into().unwrap()) as usize
}

/// A ROS1 bag's first chunk record: (offset, header length, messages the index data records
/// after it count).
fn first_chunk(b: &[u8]) -> (usize, usize, u64) {
    let op_and_count = |pos: usize| {
        let hl = le32(b, pos);
        let h = &b[pos + 4..pos + 4 + hl];
        let (mut p, mut op, mut count) = (0, 0u8, 0u64);
        while p < h.len() {
            let n = le32(h, p);
            let f = &h[p + 4..p + 4 + n];
            if f.starts_with(b"op=") {
                op = f[3];
            } else if f.starts_with(b"count=") {
                count = le32(f, 6) as u64;
            }
            p += 4 + n;
        }
        (op, count, pos + 8 + hl + le32(b, pos + 4 + hl))
    };
    let mut pos = 13;
    loop {
        let (op, _, next) = op_and_count(pos);
        if op == 0x05 {
            let mut n = 0;
            let mut p = next;
            loop {
                let (op, count, after) = op_and_count(p);
                if op != 0x04 {
                    return (pos, le32(b, pos), n);
                }
                n += count;
                p = after;
            }
        }
        pos = next;
    }
}

/// Item 5: u32 0x7FFFFFFF over the first chunk record's header length, or its data length,
/// made `info` (index only) print 0 of that chunk's messages as if there were none,
/// "problems: none found" and exit 0. It must report the damage (file, offset, what was
/// expected) and exit 3, as `--scan` and `ingest` do.
#[test]
fn regression_info_trusts_index_over_damaged_chunk_header() {
    let d = Dir::new();
    let src = fixtures().join("peer-written/ros1.bag");
    let clean = std::fs::read(&src).unwrap();
    let v = ugv!["info", src, "--json"].ok().json();
    let total = v["messages"].as_u64().unwrap();
    assert_eq!(total, 224);
    let (pos, hlen, in_chunk) = first_chunk(&clean);
    assert!(in_chunk > 0);
    for (tag, at) in [("hlen", pos), ("dlen", pos + 4 + hlen)] {
        let bag = damaged_copy(&src, d.path(), &format!("{tag}.bag"), |b| {
            b[at..at + 4].copy_from_slice(&0x7FFF_FFFFu32.to_le_bytes())
        });
        let path = bag.display().to_string();
        let out = ugv!["info", path].code(3).stdout;
        assert!(!out.contains("none found"), "{tag}: {out}");
        // Regression: the bag has an index (contradicted by the chunk), so "no index" was wrong.
        assert!(
            out.contains("(scanned, not read from an index)"),
            "{tag}: {out}"
        );
        assert!(!out.contains("no index"), "{tag}: {out}");
        assert!(
            out.contains(&format!("messages:    {}\n", total - in_chunk)),
            "{tag}: {out}"
        );
        assert!(
            out.contains(&format!(
                "  - {path}: at byte {pos}: expected the chunk record (op 0x05) the index lists \
                 here, found a record whose record {} declares 2147483647 bytes",
                if tag == "hlen" { "header" } else { "data" }
            )),
            "{tag}: {out}"
        );
        assert!(
            out.contains(&format!(
                "the {in_chunk} messages the index lists in this chunk were not read"
            )),
            "{tag}: {out}"
        );
        assert!(
            out.contains(&format!(
                "  - {total} messages listed by the file's index, {} read: {in_chunk} lost\n",
                total - in_chunk
            )),
            "{tag}: {out}"
        );
        let v = ugv!["info", path, "--json"].code(3).json();
        assert_eq!(v["lossy"], true);
        assert_eq!(v["messages"].as_u64(), Some(total - in_chunk));
        let v = ugv!["info", path, "--json", "--scan"].code(3).json();
        assert_eq!(v["messages"].as_u64(), Some(total - in_chunk));
    }
}

/// The official conformance file with one chunk, ten messages, chunk index and statistics.
fn ten_messages() -> PathBuf {
    fixtures().join("mcap/conformance/TenMessages/TenMessages-ch-chx-mx-rch-rsh-st-sum.mcap")
}

/// Item 6: an MCAP whose chunk record length is garbled but whose summary is intact lost
/// all ten messages of its one chunk (the `mcap` Python reader reads them all, through the
/// chunk index) and exited 3. Now every message is read, the damaged record is named, and
/// the exit code is 0 because nothing was lost; with the chunk header damaged too, the
/// chunk is lost, named, and the exit code is 3.
#[test]
fn regression_mcap_garbled_chunk_length_recovers_through_chunk_index() {
    let d = Dir::new();
    // The chunk record starts right after the magic (8) and the header record (17).
    let at = 25;
    let bad = damaged_copy(&ten_messages(), d.path(), "garbled.mcap", |b| {
        assert_eq!(b[at], 0x06, "a chunk record");
        b[at + 1..at + 9].copy_from_slice(&0x7FFF_FFFFu64.to_le_bytes());
    });
    let path = bad.display().to_string();
    let v = ugv!["info", path, "--json", "--scan"].ok().json();
    assert_eq!(v["lossy"], false);
    assert_eq!(v["messages"], 10);
    // The conformance file's messages are out of time order on purpose: that is listed too.
    let problems: Vec<&str> = v["problems"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(|p| p.as_str())
        .filter(|p| p.contains(" at byte "))
        .collect();
    assert_eq!(problems.len(), 1, "{problems:?}");
    let p = problems[0];
    assert!(
        p.starts_with(&format!(
            "{path}: at byte {at}: expected the chunk record (opcode 0x06) the chunk index \
             lists at byte {at}, declaring 461 bytes, found a record with opcode 0x06 \
             declaring 2147483647 bytes"
        )) && p.ends_with("nothing was lost (recovered)"),
        "{p}"
    );
    // Without --scan the same: the chunk contradicts the index, so info does not answer
    // from the index alone (it printed "none found" and the index's counts before).
    let quick = ugv!["info", &path, "--json"].ok().json();
    assert_eq!(quick["messages"], 10);
    assert_eq!(quick["problems"], v["problems"]);
    let out = d.join("store");
    let o = ugv!["ingest", path, "--out", out].run();
    assert_eq!(o.code, 0, "nothing was lost: {}", o.stderr);

    // The chunk header's compressed size garbled as well: no chunk agrees with the index.
    let lost = damaged_copy(&ten_messages(), d.path(), "lost.mcap", |b| {
        b[at + 1..at + 9].copy_from_slice(&0x7FFF_FFFFu64.to_le_bytes());
        let comp_len = le32(b, at + 37);
        let size_at = at + 41 + comp_len;
        b[size_at..size_at + 8].copy_from_slice(&1u64.to_le_bytes());
    });
    let path = lost.display().to_string();
    let v = ugv!["info", &path, "--json", "--scan"].code(3).json();
    assert_eq!(v["messages"], 0);
    assert_eq!(
        ugv!["info", &path, "--json"].code(3).json()["problems"],
        v["problems"]
    );
    let p = v["problems"][0].as_str().unwrap();
    assert!(
        p.starts_with(&format!("{path}: at byte {at}: expected the chunk record"))
            && p.contains("no chunk header there agrees with the index")
            && p.ends_with("the chunk was not read"),
        "{p}"
    );
}

/// Rewrites every 1206-byte Velodyne data payload of a libpcap capture (Ethernet, IPv4,
/// UDP: payload at frame offset 42) with `patch`.
fn patch_pcap_payloads(b: &mut [u8], patch: impl Fn(&mut [u8])) -> usize {
    let mut off = 24;
    let mut n = 0;
    while off + 16 <= b.len() {
        let incl = le32(b, off + 8);
        if incl == 42 + 1206 {
            patch(&mut b[off + 16 + 42..off + 16 + incl]);
            n += 1;
        }
        off += 16 + incl;
    }
    n
}

/// Item 9: `lidar` on a capture whose first record is damaged said "no Velodyne data
/// packets found" and hid the damage `info` reports; it must name the damage and its offset.
#[test]
fn regression_lidar_first_record_damage_is_named_with_its_offset() {
    let d = Dir::new();
    let src = fixtures().join("pcap/velodyne_vlp16.pcap");
    let total = std::fs::metadata(&src).unwrap().len();
    let bad = damaged_copy(&src, d.path(), "first-bad.pcap", |b| {
        b[24 + 8..24 + 12].copy_from_slice(&0x7FFF_FFFFu32.to_le_bytes())
    });
    let path = bad.display().to_string();
    let damage = format!(
        "{path}: at byte 24: pcap record header declares 2147483647 captured bytes, expected \
         at most the capture's snap length 65535 (a damaged record header; {} bytes follow it)",
        total - 24 - 16
    );
    let v = ugv!["info", path, "--json"].code(3).json();
    assert_eq!(v["problems"][0], damage.as_str());
    let out = d.join("scans");
    let err = ugv!["lidar", path, "--out", out].code(1).stderr;
    assert!(
        err.contains(&format!(
            "{path}: no Velodyne data packets found; the input is damaged: {damage}"
        )),
        "{err}"
    );
    assert!(!out.exists());
}

/// Item 10: packets of a sensor this tool does not decode must be named, not reported as
/// missing: a VLS-128 (product id 0xA1 at packet byte 1205).
#[test]
fn regression_unsupported_sensor_model_is_named() {
    let d = Dir::new();
    let src = fixtures().join("pcap/velodyne_vlp16.pcap");
    let vls = damaged_copy(&src, d.path(), "vls128.pcap", |b| {
        let n = patch_pcap_payloads(b, |p| p[1205] = 0xA1);
        assert_eq!(n, 84);
    });
    let path = vls.display().to_string();
    let out = d.join("scans");
    let err = ugv!["lidar", path, "--out", out].code(1).stderr;
    assert!(
        err.contains(
            "product id 0xA1 at byte 1205 is VLS-128, which is not supported (VLP-16, \
             VLP-32C and HDL-32E are)"
        ),
        "{err}"
    );
    assert!(!err.contains("no Velodyne data packets"), "{err}");
}

/// Item 10 through a VelodyneScan topic (rosbag2 sqlite3, VLP-16 packets re-badged as a
/// VLS-128 where they lie whole in a database page), for `lidar` and, after `ingest`, for
/// `build-dataset`.
#[test]
fn regression_unsupported_sensor_model_is_named_from_velodyne_scans() {
    let d = Dir::new();
    let src = fixtures().join("rosbag2/nebula_velodyne/vlp16/1673400471837873222");
    let bag = d.mkdir("vls128");
    for f in ["metadata.yaml", "1673400471837873222_0.db3"] {
        std::fs::copy(src.join(f), bag.join(f)).unwrap();
    }
    let db = bag.join("1673400471837873222_0.db3");
    let mut b = std::fs::read(&db).unwrap();
    let mut i = 0;
    let mut n = 0;
    while i + 1206 <= b.len() {
        if b[i..i + 2] == [0xFF, 0xEE]
            && b[i + 100..i + 102] == [0xFF, 0xEE]
            && matches!(b[i + 1204], 0x37..=0x39)
            && matches!(b[i + 1205], 0x21 | 0x22)
        {
            b[i + 1205] = 0xA1;
            n += 1;
            i += 1206;
        } else {
            i += 1;
        }
    }
    assert!(n > 300, "{n} packets re-badged");
    std::fs::write(&db, b).unwrap();
    let named = "product id 0xA1 at byte 1205 is VLS-128, which is not supported";
    let err = ugv!["lidar", bag, "--out", d.join("scans")].code(1).stderr;
    assert!(
        err.contains(named) && !err.contains("no Velodyne data packets"),
        "{err}"
    );
    let pipeline = d.write(
        "lidar-only.toml",
        "name = \"lidar-only\"\n\n[ingest.roles]\n\"/velodyne_packets\" = \"lidar\"\n\n\
         [dataset]\ntrigger = \"lidar\"\ninputs = [\"range\"]\nlabels = []\nseed = 0\n\n\
         [dataset.splits]\nby = \"drive\"\ndefault = \"train\"\ntrain = \"train\"\n",
    );
    let store = d.join("store");
    ugv!["ingest", bag, "--pipeline", pipeline, "--out", store].ok();
    let err = ugv![
        "build-dataset",
        "--pipeline",
        pipeline,
        "--drives",
        store,
        "--out",
        d.join("ds")
    ]
    .code(1)
    .stderr;
    assert!(
        err.contains(&format!(
            "LiDAR stream `/velodyne_packets`: packet 0: {named}"
        )) && !err.contains("has no packets"),
        "{err}"
    );
}
