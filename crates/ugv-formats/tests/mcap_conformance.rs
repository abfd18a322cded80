//! The official MCAP conformance files (foxglove/mcap, MIT; see fixtures/mcap/PROVENANCE.md):
//! every record each `.json` lists must be exactly what `read_records` yields, in order, and
//! the `LogReader` view (connections, messages, summary) must agree with it.

use std::collections::BTreeMap;
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};

use mcap::records::Record;
use serde_json::{json, Value};
use ugv_formats::mcapfile::{read_records, McapFile};
use ugv_formats::{Filter, LogReader, Message};

fn conformance_dir() -> PathBuf {
    Path::new(&manifest_dir()).join("../../fixtures/mcap/conformance")
}

fn mcap_files() -> Vec<PathBuf> {
    let mut out = Vec::new();
    for fam in std::fs::read_dir(conformance_dir()).expect("fixtures/mcap/conformance") {
        let fam = fam.unwrap().path();
        for f in std::fs::read_dir(&fam).unwrap() {
            let f = f.unwrap().path();
            if f.extension().is_some_and(|e| e == "mcap") {
                out.push(f);
            }
        }
    }
    out.sort();
    out
}

fn s(v: impl ToString) -> Value {
    Value::String(v.to_string())
}

fn bytes(b: &[u8]) -> Value {
    Value::Array(b.iter().map(s).collect())
}

fn map<K: std::fmt::Display, V: std::fmt::Display>(m: &BTreeMap<K, V>) -> Value {
    Value::Object(
        m.iter()
            .map(|(k, v)| (k.to_string(), s(v.to_string())))
            .collect(),
    )
}

/// A record in the conformance JSON shape: `{"type", "fields": [[name, value], ...]}` with
/// fields sorted by name, integers as decimal strings, bytes as arrays of decimal strings.
/// `None` for records the conformance stream omits (message indexes, chunks).
fn to_json(r: &Record<'_>) -> Option<Value> {
    let (ty, mut fields): (&str, Vec<(&str, Value)>) = match r {
        Record::Header(h) => (
            "Header",
            vec![("library", s(&h.library)), ("profile", s(&h.profile))],
        ),
        Record::Footer(f) => (
            "Footer",
            vec![
                ("summary_crc", s(f.summary_crc)),
                ("summary_offset_start", s(f.summary_offset_start)),
                ("summary_start", s(f.summary_start)),
            ],
        ),
        Record::Schema { header, data } => (
            "Schema",
            vec![
                ("data", bytes(data)),
                ("encoding", s(&header.encoding)),
                ("id", s(header.id)),
                ("name", s(&header.name)),
            ],
        ),
        Record::Channel(c) => (
            "Channel",
            vec![
                ("id", s(c.id)),
                ("message_encoding", s(&c.message_encoding)),
                ("metadata", map(&c.metadata)),
                ("schema_id", s(c.schema_id)),
                ("topic", s(&c.topic)),
            ],
        ),
        Record::Message { header, data } => (
            "Message",
            vec![
                ("channel_id", s(header.channel_id)),
                ("data", bytes(data)),
                ("log_time", s(header.log_time)),
                ("publish_time", s(header.publish_time)),
                ("sequence", s(header.sequence)),
            ],
        ),
        Record::ChunkIndex(c) => (
            "ChunkIndex",
            vec![
                ("chunk_length", s(c.chunk_length)),
                ("chunk_start_offset", s(c.chunk_start_offset)),
                ("compressed_size", s(c.compressed_size)),
                ("compression", s(&c.compression)),
                ("message_end_time", s(c.message_end_time)),
                ("message_index_length", s(c.message_index_length)),
                ("message_index_offsets", map(&c.message_index_offsets)),
                ("message_start_time", s(c.message_start_time)),
                ("uncompressed_size", s(c.uncompressed_size)),
            ],
        ),
        Record::Attachment { header, data, .. } => (
            "Attachment",
            vec![
                ("create_time", s(header.create_time)),
                ("data", bytes(data)),
                ("log_time", s(header.log_time)),
                ("media_type", s(&header.media_type)),
                ("name", s(&header.name)),
            ],
        ),
        Record::AttachmentIndex(a) => (
            "AttachmentIndex",
            vec![
                ("create_time", s(a.create_time)),
                ("data_size", s(a.data_size)),
                ("length", s(a.length)),
                ("log_time", s(a.log_time)),
                ("media_type", s(&a.media_type)),
                ("name", s(&a.name)),
                ("offset", s(a.offset)),
            ],
        ),
        Record::Statistics(st) => (
            "Statistics",
            vec![
                ("attachment_count", s(st.attachment_count)),
                ("channel_count", s(st.channel_count)),
                ("channel_message_counts", map(&st.channel_message_counts)),
                ("chunk_count", s(st.chunk_count)),
                ("message_count", s(st.message_count)),
                ("message_end_time", s(st.message_end_time)),
                ("message_start_time", s(st.message_start_time)),
                ("metadata_count", s(st.metadata_count)),
                ("schema_count", s(st.schema_count)),
            ],
        ),
        Record::Metadata(m) => (
            "Metadata",
            vec![("metadata", map(&m.metadata)), ("name", s(&m.name))],
        ),
        Record::MetadataIndex(m) => (
            "MetadataIndex",
            vec![
                ("length", s(m.length)),
                ("name", s(&m.name)),
                ("offset", s(m.offset)),
            ],
        ),
        Record::SummaryOffset(o) => (
            "SummaryOffset",
            vec![
                ("group_length", s(o.group_length)),
                ("group_opcode", s(o.group_opcode)),
                ("group_start", s(o.group_start)),
            ],
        ),
        Record::DataEnd(d) => ("DataEnd", vec![("data_section_crc", s(d.data_section_crc))]),
        Record::MessageIndex(_) | Record::Chunk { .. } => return None,
        Record::Unknown { opcode, .. } => panic!("unexpected unknown record {opcode:#x}"),
    };
    fields.sort_by_key(|(k, _)| *k);
    let fields: Vec<Value> = fields.into_iter().map(|(k, v)| json!([k, v])).collect();
    Some(json!({ "type": ty, "fields": fields }))
}

fn field<'a>(rec: &'a Value, name: &str) -> &'a Value {
    rec["fields"]
        .as_array()
        .unwrap()
        .iter()
        .find(|f| f[0] == name)
        .map(|f| &f[1])
        .unwrap_or_else(|| panic!("no field {name} in {rec}"))
}

fn num(v: &Value) -> u64 {
    v.as_str().unwrap().parse().unwrap()
}

fn data(v: &Value) -> Vec<u8> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|b| b.as_str().unwrap().parse().unwrap())
        .collect()
}

/// Checks one file; returns a description of the first mismatch.
fn check(path: &Path) -> Result<(), String> {
    let expected: Value = serde_json::from_str(
        &std::fs::read_to_string(path.with_extension("json")).map_err(|e| e.to_string())?,
    )
    .map_err(|e| e.to_string())?;
    let expected = expected["records"].as_array().unwrap();

    // 1. The record stream.
    let dump = read_records(path).map_err(|e| e.to_string())?;
    if !dump.damage.is_empty() {
        return Err(format!("damage reported: {:?}", dump.damage));
    }
    let got: Vec<Value> = dump
        .records
        .iter()
        .filter_map(|r| to_json(&r.record))
        .collect();
    if got.len() != expected.len() {
        return Err(format!(
            "{} records, expected {}:\n got {:?}\n exp {:?}",
            got.len(),
            expected.len(),
            got.iter().map(|r| r["type"].clone()).collect::<Vec<_>>(),
            expected
                .iter()
                .map(|r| r["type"].clone())
                .collect::<Vec<_>>()
        ));
    }
    for (i, (g, e)) in got.iter().zip(expected).enumerate() {
        if g != e {
            return Err(format!("record {i}: got {g}, expected {e}"));
        }
    }

    // 2. The LogReader view.
    let mut topics = BTreeMap::new(); // channel id -> (topic, schema id)
    let mut schema_names = BTreeMap::new();
    let mut msgs = Vec::new(); // (topic, log_time, data) in file order
    for r in expected {
        match r["type"].as_str().unwrap() {
            "Schema" => {
                schema_names.insert(num(field(r, "id")), field(r, "name").as_str().unwrap());
            }
            "Channel" => {
                topics.insert(
                    num(field(r, "id")),
                    (
                        field(r, "topic").as_str().unwrap().to_string(),
                        num(field(r, "schema_id")),
                    ),
                );
            }
            _ => {}
        }
    }
    for r in expected.iter().filter(|r| r["type"] == "Message") {
        let (topic, _) = &topics[&num(field(r, "channel_id"))];
        msgs.push((
            topic.clone(),
            num(field(r, "log_time")),
            data(field(r, "data")),
        ));
    }
    let mut f = McapFile::open(path).map_err(|e| e.to_string())?;
    let conns = f.connections().to_vec();
    let want_conns: Vec<(String, String)> = topics
        .values()
        .map(|(t, sid)| {
            let ty = schema_names.get(sid).copied().unwrap_or("").to_string();
            (t.clone(), ty)
        })
        .collect();
    let got_conns: Vec<(String, String)> = conns
        .iter()
        .map(|c| (c.topic.clone(), c.msg_type.clone()))
        .collect();
    if got_conns != want_conns {
        return Err(format!(
            "connections {got_conns:?}, expected {want_conns:?}"
        ));
    }
    let mut read = Vec::new();
    let rep = f
        .read(&Filter::default(), &mut |m: Message<'_>| {
            read.push((
                conns[m.connection as usize].topic.clone(),
                m.log_time_ns,
                m.data.to_vec(),
            ));
            ControlFlow::Continue(())
        })
        .map_err(|e| e.to_string())?;
    if !rep.damage.is_empty() || rep.messages != msgs.len() as u64 {
        return Err(format!("read report {rep:?}"));
    }
    if read != msgs {
        return Err(format!("messages {read:?}, expected {msgs:?}"));
    }
    // A time window keeps exactly the messages inside it, still in file order.
    let filter = Filter {
        topics: None,
        start_ns: Some(2),
        end_ns: Some(5),
    };
    let mut windowed = Vec::new();
    f.read(&filter, &mut |m: Message<'_>| {
        windowed.push((m.log_time_ns, m.data.to_vec()));
        ControlFlow::Continue(())
    })
    .map_err(|e| e.to_string())?;
    let want_windowed: Vec<(u64, Vec<u8>)> = msgs
        .iter()
        .filter(|m| (2..5).contains(&m.1))
        .map(|m| (m.1, m.2.clone()))
        .collect();
    if windowed != want_windowed {
        return Err(format!("windowed {windowed:?}, expected {want_windowed:?}"));
    }
    let summary = f.summary().map_err(|e| e.to_string())?;
    for c in &conns {
        let times: Vec<u64> = msgs
            .iter()
            .filter(|m| m.0 == c.topic)
            .map(|m| m.1)
            .collect();
        let st = &summary.topics[&c.id];
        let want = (
            times.len() as u64,
            times.iter().copied().min().unwrap_or(0),
            times.iter().copied().max().unwrap_or(0),
        );
        if (st.count, st.first_ns, st.last_ns) != want {
            return Err(format!("summary {st:?} for {}, expected {want:?}", c.topic));
        }
    }
    let attachments = expected
        .iter()
        .filter(|r| r["type"] == "Attachment")
        .count() as u64;
    let metadata = expected.iter().filter(|r| r["type"] == "Metadata").count() as u64;
    if f.attachment_count().is_some_and(|n| n != attachments)
        || f.metadata_count().is_some_and(|n| n != metadata)
    {
        return Err(format!(
            "attachment/metadata counts {:?}/{:?}, expected {attachments}/{metadata}",
            f.attachment_count(),
            f.metadata_count()
        ));
    }
    Ok(())
}

#[test]
fn all_conformance_files_match_their_json() {
    let files = mcap_files();
    assert_eq!(files.len(), 171, "expected the 171 conformance files");
    let mut failures = Vec::new();
    for f in &files {
        if let Err(e) = check(f) {
            failures.push(format!("{}: {e}", f.display()));
        }
    }
    println!(
        "MCAP conformance: {} of {} files pass",
        files.len() - failures.len(),
        files.len()
    );
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

#[test]
fn indexed_and_summary_paths_are_used_where_the_file_allows() {
    let dir = conformance_dir();
    let f =
        McapFile::open(&dir.join("TenMessages/TenMessages-ch-chx-mx-rch-rsh-st-sum.mcap")).unwrap();
    assert!(f.is_indexed());
    let mut f = McapFile::open(&dir.join("TenMessages/TenMessages-ch-chx-mx-st-sum.mcap")).unwrap();
    assert!(f.summary().unwrap().from_index);
    let mut f = McapFile::open(&dir.join("TenMessages/TenMessages.mcap")).unwrap();
    assert!(!f.is_indexed());
    assert!(!f.summary().unwrap().from_index);
    let rep = f
        .read(&Filter::default(), &mut |_m: Message<'_>| {
            ControlFlow::Continue(())
        })
        .unwrap();
    assert!(rep.scanned);
}

type Got = Vec<(u32, u64, Vec<u8>)>;

fn read_image(name: &str, bytes: Vec<u8>) -> (Got, ugv_formats::ReadReport) {
    let mut f = McapFile::from_bytes(name, bytes).unwrap();
    assert!(f.is_indexed(), "{name}: the summary is intact");
    ugv_formats::reader::read_all(&mut f).unwrap()
}

/// Messages the `mcap` Python reader (indexed, seeking) gets from `bytes`, when
/// `UGVDATA_PYTHON` names a Python with `mcap`.
fn python_mcap_count(bytes: &[u8], tag: &str) -> Option<u64> {
    let py = std::env::var_os("UGVDATA_PYTHON")?;
    let p = std::env::temp_dir().join(format!("ugv-mcap-{tag}-{}.mcap", std::process::id()));
    std::fs::write(&p, bytes).unwrap();
    let out = std::process::Command::new(py)
        .args([
            "-c",
            "import sys\nfrom mcap.reader import make_reader\n\
             r = make_reader(open(sys.argv[1], 'rb'))\n\
             print(sum(1 for _ in r.iter_messages()))",
        ])
        .arg(&p)
        .output()
        .expect("UGVDATA_PYTHON runs");
    std::fs::remove_file(&p).ok();
    assert!(
        out.status.success(),
        "python mcap: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    Some(String::from_utf8_lossy(&out.stdout).trim().parse().unwrap())
}

/// Issue #16 item 6: an MCAP whose chunk record length is garbled but whose summary (chunk
/// indexes) is intact recovered 0 of that chunk's messages (all of them, for a file of one
/// chunk), where the `mcap` Python reader recovers all: it reads each chunk from the chunk
/// index's offset and trusts the chunk header. Now the chunk is read through its index
/// entry, the damaged record is reported as recovered, and the read is not lossy; only a
/// chunk whose header disagrees with the index too is lost, and named.
#[test]
fn regression_mcap_garbled_chunk_length_recovers_through_chunk_index() {
    let cases = [
        (
            conformance_dir().join("TenMessages/TenMessages-ch-chx-mx-rch-rsh-st-sum.mcap"),
            0,
        ),
        // 13 zstd chunks: read-ahead workers locate the chunks.
        (
            Path::new(&manifest_dir()).join("../../fixtures/peer-written/ros2.mcap"),
            3,
        ),
        // 12 lz4 chunks.
        (
            Path::new(&manifest_dir()).join("../../fixtures/peer-written/ros1.mcap"),
            0,
        ),
    ];
    for (src, k) in cases {
        let name = src.file_name().unwrap().to_str().unwrap().to_string();
        let clean = std::fs::read(&src).unwrap();
        let (want, rep) = read_image(&name, clean.clone());
        assert!(rep.damage.is_empty() && rep.repaired.is_empty(), "{name}");
        let summary = mcap::Summary::read(&clean).unwrap().expect("summary");
        let mut chunks = summary.chunk_indexes.clone();
        chunks.sort_by_key(|c| c.chunk_start_offset);
        let ci = &chunks[k];
        let at = ci.chunk_start_offset as usize;
        let body_len = ci.chunk_length - 9;
        for garbled in [0x7FFF_FFFFu64, 3, body_len + 1] {
            let mut bad = clean.clone();
            bad[at + 1..at + 9].copy_from_slice(&garbled.to_le_bytes());
            // The summary does not answer from the index (which the chunk contradicts), so
            // `info` scans and lists the repair; its counts are the clean file's.
            let mut f = McapFile::from_bytes("damaged.mcap", bad.clone()).unwrap();
            let s = f.summary().unwrap();
            assert!(!s.from_index, "{name} length {garbled}");
            let mut clean_f = McapFile::from_bytes("clean.mcap", clean.clone()).unwrap();
            let cs = clean_f.summary().unwrap();
            assert!(cs.from_index || k > 0, "{name}");
            let counts =
                |s: &ugv_formats::Summary| s.topics.values().map(|t| t.count).collect::<Vec<_>>();
            assert_eq!(counts(&s), counts(&cs), "{name} length {garbled}");
            let (got, rep) = read_image("damaged.mcap", bad.clone());
            assert_eq!(got.len(), want.len(), "{name} length {garbled}");
            assert_eq!(got, want, "{name} length {garbled}: every message, intact");
            assert!(
                rep.damage.is_empty(),
                "{name} length {garbled}: nothing was lost: {:?}",
                rep.damage
            );
            assert!(!rep.lossy());
            assert_eq!(rep.repaired.len(), 1, "{name} length {garbled}");
            let d = &rep.repaired[0];
            assert_eq!(d.path, PathBuf::from("damaged.mcap"));
            assert_eq!(d.offset, at as u64);
            assert!(
                d.what.contains(&format!(
                    "expected the chunk record (opcode 0x06) the chunk index lists at byte \
                     {at}, declaring {body_len} bytes, found a record with opcode 0x06 \
                     declaring {garbled} bytes"
                )) && d.what.contains("read the chunk through the chunk index")
                    && d.what.contains("nothing was lost"),
                "{name}: {}",
                d.what
            );
            if let Some(n) = python_mcap_count(&bad, "garbled") {
                assert_eq!(n, want.len() as u64, "{name}: the mcap Python reader");
            }
        }
        // The chunk header garbled too (its compressed size): nothing at the indexed offset
        // agrees with the index, so that chunk is lost and named; the others are kept.
        let mut bad = clean.clone();
        bad[at + 1..at + 9].copy_from_slice(&0x7FFF_FFFFu64.to_le_bytes());
        let comp_len = u32::from_le_bytes(bad[at + 37..at + 41].try_into().unwrap()) as usize;
        let size_at = at + 41 + comp_len;
        bad[size_at..size_at + 8].copy_from_slice(&1u64.to_le_bytes());
        let (got, rep) = read_image("damaged.mcap", bad);
        let lost: usize = summary
            .read_message_indexes(&clean, ci)
            .unwrap()
            .values()
            .map(|v| v.len())
            .sum();
        assert!(lost > 0, "{name}");
        assert_eq!(got.len(), want.len() - lost, "{name}");
        assert!(rep.lossy(), "{name}");
        assert_eq!(rep.damage.len(), 1, "{name}: {:?}", rep.damage);
        assert_eq!(rep.damage[0].offset, at as u64);
        assert!(
            rep.damage[0]
                .what
                .contains("no chunk header there agrees with the index")
                && rep.damage[0].what.contains("the chunk was not read"),
            "{name}: {}",
            rep.damage[0].what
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

/// An MCAP channel with an empty message_encoding (the spec requires one; some writers leave
/// it out) was read as an unknown encoding, so none of its messages decoded. Its schema's
/// encoding now says which: ros2msg / ros2idl → CDR, ros1msg → ROS1. Without a schema it
/// stays unknown.
#[test]
fn regression_mcap_empty_message_encoding_follows_the_schema() {
    let cases = [
        (
            "ros2msg",
            "std_msgs/msg/Float64",
            Some(ugv_formats::Encoding::Cdr),
        ),
        (
            "ros1msg",
            "std_msgs/Float64",
            Some(ugv_formats::Encoding::Ros1),
        ),
        ("jsonschema", "x", Some(ugv_formats::Encoding::Other)),
        ("", "", None),
    ];
    for (schema_encoding, name, want) in cases {
        let mut buf = std::io::Cursor::new(Vec::new());
        {
            let mut w = mcap::Writer::new(&mut buf).unwrap();
            let sid = if want.is_some() {
                w.add_schema(name, schema_encoding, b"float64 data")
                    .unwrap()
            } else {
                0
            };
            let cid = w.add_channel(sid, "/x", "", &BTreeMap::new()).unwrap();
            let header = mcap::records::MessageHeader {
                channel_id: cid,
                sequence: 0,
                log_time: 1,
                publish_time: 1,
            };
            w.write_to_known_channel(&header, &[0, 1, 0, 0, 0, 0, 0, 0, 0, 0, 248, 63])
                .unwrap();
            w.finish().unwrap();
        }
        let f = McapFile::from_bytes("empty-encoding.mcap", buf.into_inner()).unwrap();
        let got = f.connections()[0].encoding;
        assert_eq!(
            got,
            want.unwrap_or(ugv_formats::Encoding::Other),
            "schema encoding {schema_encoding:?}"
        );
    }
}
