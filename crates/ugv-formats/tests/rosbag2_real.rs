//! Real rosbag2 bags (sqlite3 and MCAP storage) and truncated real MCAP files.
//!
//! Apache-2.0 bags come from `fixtures/rosbag2/` (see its PROVENANCE.md). GPL-3.0 evo files
//! and the nebula VLP-32 bag are not copied into the repository: those tests read
//! `/work/shared/realdata/ros2-bag/` and skip with a note when it is absent. Expected values
//! were computed independently with Python's sqlite3 and the `mcap` 1.x package.

use std::collections::BTreeMap;
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};

use mcap::records::Record;
use ugv_formats::mcapfile::{read_records, McapFile};
use ugv_formats::rosbag2::Rosbag2;
use ugv_formats::{DefinitionFormat, Encoding, Filter, Format, LogReader, Message, ReadReport};

fn fixtures() -> PathBuf {
    Path::new(&manifest_dir()).join("../../fixtures/rosbag2")
}

/// `/work/shared/realdata/ros2-bag/<rel>`, or `None` (with a note) when absent.
fn shared(rel: &str) -> Option<PathBuf> {
    let p = Path::new(&manifest_dir())
        .join("../../../shared/realdata/ros2-bag")
        .join(rel);
    if p.exists() {
        Some(p)
    } else {
        println!(
            "SKIP: {} not present (GPL-3.0 / shared-only data)",
            p.display()
        );
        None
    }
}

type Msgs = Vec<(String, u64, Vec<u8>)>;

fn collect(r: &mut dyn LogReader) -> (Msgs, ReadReport) {
    let topics: Vec<String> = r.connections().iter().map(|c| c.topic.clone()).collect();
    let mut out = Vec::new();
    let rep = r
        .read(&Filter::default(), &mut |m: Message<'_>| {
            out.push((
                topics[m.connection as usize].clone(),
                m.log_time_ns,
                m.data.to_vec(),
            ));
            ControlFlow::Continue(())
        })
        .unwrap();
    (out, rep)
}

fn counts(msgs: &Msgs) -> BTreeMap<String, u64> {
    let mut m = BTreeMap::new();
    for (t, _, _) in msgs {
        *m.entry(t.clone()).or_insert(0) += 1;
    }
    m
}

/// Summary counts by topic name (zero-count topics included).
fn summary_counts(r: &mut dyn LogReader) -> BTreeMap<String, u64> {
    let s = r.summary().unwrap();
    r.connections()
        .iter()
        .map(|c| (c.topic.clone(), s.topics[&c.id].count))
        .collect()
}

fn map(pairs: &[(&str, u64)]) -> BTreeMap<String, u64> {
    pairs.iter().map(|(k, v)| (k.to_string(), *v)).collect()
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let p = e.unwrap().path();
        let dst = to.join(p.file_name().unwrap());
        if p.is_dir() {
            copy_dir(&p, &dst);
        } else {
            std::fs::copy(&p, &dst).unwrap();
            let mut perm = std::fs::metadata(&dst).unwrap().permissions();
            #[allow(clippy::permissions_set_readonly_false)]
            perm.set_readonly(false);
            std::fs::set_permissions(&dst, perm).unwrap();
        }
    }
}

fn tmpdir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("ugv-rosbag2-real-{}-{tag}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn nebula_vlp16_db3() {
    let dir = fixtures().join("nebula_velodyne/vlp16/1673400471837873222");
    let mut bag = Rosbag2::open(&dir).unwrap();
    assert_eq!(bag.format(), Format::Rosbag2Sqlite3);
    let c = bag.connections().to_vec();
    assert_eq!(c.len(), 1);
    assert_eq!(c[0].topic, "/velodyne_packets");
    assert_eq!(c[0].msg_type, "velodyne_msgs/msg/VelodyneScan");
    assert_eq!(c[0].encoding, Encoding::Cdr);
    assert!(c[0].definition.is_empty());
    assert_eq!(c[0].definition_format, DefinitionFormat::None);
    let md = bag.metadata().unwrap().clone();
    assert_eq!(md.version, 5);
    assert_eq!(bag.ros_distro(), Some("humble"));
    let s = bag.summary().unwrap();
    let st = &s.topics[&0];
    assert_eq!(st.count, 4);
    assert_eq!(st.first_ns, md.starting_time_ns);
    assert_eq!(st.first_ns, 1_673_400_471_837_873_222);
    assert_eq!(st.last_ns, md.starting_time_ns + md.duration_ns);
    assert!(s.from_index);
    let (msgs, rep) = collect(&mut bag);
    assert_eq!(msgs.len(), 4);
    assert!(rep.damage.is_empty());
    assert_eq!(msgs[3].1, 1_673_400_472_138_016_708);
    // A VelodyneScan of ~150 packets of 1206 bytes each.
    assert!(msgs.iter().all(|m| m.2.len() > 150 * 1206));

    // The same bag through metadata.yaml and through the bare .db3.
    let mut b2 = Rosbag2::open(&dir.join("metadata.yaml")).unwrap();
    assert_eq!(collect(&mut b2).0, msgs);
    let mut b3 = Rosbag2::open_db3(&dir.join("1673400471837873222_0.db3")).unwrap();
    assert_eq!(collect(&mut b3).0, msgs);
    assert!(b3.metadata().is_none());
}

#[test]
fn nebula_vlp32_db3() {
    let Some(dir) = shared("nebula_velodyne/vlp32/1713492677464078412") else {
        return;
    };
    let mut bag = Rosbag2::open(&dir).unwrap();
    assert_eq!(
        bag.connections()[0].topic,
        "/sensing/lidar/front/velodyne_packets"
    );
    let s = bag.summary().unwrap();
    assert_eq!(s.topics[&0].count, 5);
    assert_eq!(s.topics[&0].first_ns, 1_713_492_677_464_078_412);
    assert_eq!(
        s.topics[&0].last_ns,
        1_713_492_677_464_078_412 + 376_987_098
    );
    assert_eq!(collect(&mut bag).0.len(), 5);
}

fn talker_expected() -> BTreeMap<String, u64> {
    map(&[("/topic", 10), ("/rosout", 10), ("/parameter_events", 0)])
}

#[test]
fn talker_sqlite3_wal_mode_leaves_no_side_files() {
    let src = fixtures().join("rosbag2/sqlite3/talker");
    let dir = tmpdir("talker");
    copy_dir(&src, &dir);
    let db = dir.join("talker.db3");
    let head = std::fs::read(&db).unwrap();
    assert_eq!(
        (head[18], head[19]),
        (2, 2),
        "talker.db3 is expected in WAL mode"
    );
    let listing = |d: &Path| {
        let mut v: Vec<String> = std::fs::read_dir(d)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        v.sort();
        v
    };
    let before = listing(&dir);
    {
        let mut bag = Rosbag2::open(&dir).unwrap();
        assert_eq!(bag.format(), Format::Rosbag2Sqlite3);
        assert_eq!(bag.metadata().unwrap().version, 4);
        assert_eq!(summary_counts(&mut bag), talker_expected());
        let (msgs, rep) = collect(&mut bag);
        assert!(rep.damage.is_empty(), "{:?}", rep.damage);
        let mut c = counts(&msgs);
        c.insert("/parameter_events".into(), 0);
        assert_eq!(c, talker_expected());
        // While the connection is open, too.
        assert!(!dir.join("talker.db3-wal").exists());
        assert!(!dir.join("talker.db3-shm").exists());
        // rosbag2's own test file carries placeholder definitions; they are passed on.
        let topic = bag
            .connections()
            .iter()
            .find(|c| c.topic == "/topic")
            .unwrap();
        assert_eq!(topic.definition, "string data");
        assert_eq!(topic.definition_format, DefinitionFormat::Ros2Msg);
    }
    assert!(!dir.join("talker.db3-wal").exists());
    assert!(!dir.join("talker.db3-shm").exists());
    assert_eq!(listing(&dir), before);
    let _ = std::fs::remove_dir_all(&dir);
}

fn sorted(mut m: Msgs) -> Msgs {
    m.sort();
    m
}

#[test]
fn talker_mcap_matches_sqlite3() {
    let mut sq = Rosbag2::open(&fixtures().join("rosbag2/sqlite3/talker")).unwrap();
    let mut mc = Rosbag2::open(&fixtures().join("rosbag2/mcap/talker")).unwrap();
    assert_eq!(mc.format(), Format::Rosbag2Mcap);
    assert_eq!(summary_counts(&mut mc), talker_expected());
    let (a, _) = collect(&mut sq);
    let (b, rep) = collect(&mut mc);
    assert!(rep.damage.is_empty());
    assert_eq!(a.len(), 20);
    assert_eq!(sorted(a), sorted(b));
}

#[test]
fn cdr_test_both_storages() {
    let expected = map(&[("/test_topic", 3), ("/array_topic", 4)]);
    let mut sq = Rosbag2::open(&fixtures().join("rosbag2/sqlite3/cdr_test")).unwrap();
    let mut mc = Rosbag2::open(&fixtures().join("rosbag2/mcap/cdr_test")).unwrap();
    for bag in [&mut sq, &mut mc] {
        assert_eq!(summary_counts(bag), expected);
        let t = bag
            .connections()
            .iter()
            .find(|c| c.topic == "/test_topic")
            .unwrap();
        assert_eq!(t.msg_type, "test_msgs/msg/BasicTypes");
        assert_eq!(t.definition_format, DefinitionFormat::Ros2Msg);
        assert!(t.definition.contains("float64 float64_value"));
        let a = bag
            .connections()
            .iter()
            .find(|c| c.topic == "/array_topic")
            .unwrap();
        assert_eq!(a.msg_type, "test_msgs/msg/Arrays");
    }
    assert_eq!(sq.metadata().unwrap().version, 7);
    let (a, _) = collect(&mut sq);
    let (b, _) = collect(&mut mc);
    assert_eq!(counts(&a), expected);
    assert_eq!(sorted(a), sorted(b));
    // Summary times agree across storages.
    let (sa, sb) = (sq.summary().unwrap(), mc.summary().unwrap());
    let by_topic = |bag: &Rosbag2, s: &ugv_formats::Summary| -> BTreeMap<String, (u64, u64)> {
        bag.connections()
            .iter()
            .map(|c| {
                (
                    c.topic.clone(),
                    (s.topics[&c.id].first_ns, s.topics[&c.id].last_ns),
                )
            })
            .collect()
    };
    assert_eq!(by_topic(&sq, &sa), by_topic(&mc, &sb));
}

#[test]
fn evo_tf_example_v8_with_definitions() {
    let Some(dir) = shared("evo/tf_example") else {
        return;
    };
    let mut bag = Rosbag2::open(&dir).unwrap();
    assert_eq!(bag.metadata().unwrap().version, 8);
    assert_eq!(
        summary_counts(&mut bag),
        map(&[("/tf", 517), ("/tf_static", 1)])
    );
    for c in bag.connections() {
        assert_eq!(c.msg_type, "tf2_msgs/msg/TFMessage");
        assert!(!c.definition.is_empty());
        assert_eq!(c.definition_format, DefinitionFormat::Ros2Msg);
    }
    let (msgs, rep) = collect(&mut bag);
    assert!(rep.damage.is_empty());
    assert_eq!(counts(&msgs), map(&[("/tf", 517), ("/tf_static", 1)]));
}

#[test]
fn evo_nav2_turtlebot_bare_mcap() {
    let Some(p) = shared("evo/nav2_turtlebot.mcap") else {
        return;
    };
    let expected = map(&[
        ("/odom", 2639),
        ("/tf", 5422),
        ("/tf_static", 1),
        ("/amcl_pose", 135),
    ]);
    let mut f = McapFile::open(&p).unwrap();
    assert_eq!(f.format(), Format::Mcap);
    assert_eq!(f.profile(), "ros2");
    assert!(f.is_indexed());
    let s = f.summary().unwrap();
    assert!(s.from_index);
    assert_eq!(s.compression.get("zstd"), Some(&1));
    assert_eq!(summary_counts(&mut f), expected);
    let odom = f.connections().iter().find(|c| c.topic == "/odom").unwrap();
    assert_eq!(odom.msg_type, "nav_msgs/msg/Odometry");
    assert_eq!(odom.encoding, Encoding::Cdr);
    assert_eq!(odom.definition_format, DefinitionFormat::Ros2Msg);
    let (msgs, rep) = collect(&mut f);
    assert!(rep.damage.is_empty());
    assert!(!rep.scanned);
    assert_eq!(counts(&msgs), expected);
    // Summary times from the message indexes equal the times of the messages read.
    let s = f.summary().unwrap();
    for c in f.connections() {
        let t: Vec<u64> = msgs
            .iter()
            .filter(|m| m.0 == c.topic)
            .map(|m| m.1)
            .collect();
        let st = &s.topics[&c.id];
        assert_eq!(st.first_ns, *t.iter().min().unwrap());
        assert_eq!(st.last_ns, *t.iter().max().unwrap());
    }
    // A topic + time filter through the indexed path.
    let start = s.topics.values().map(|t| t.first_ns).min().unwrap() + 10_000_000_000;
    let filter = Filter {
        topics: Some(vec!["/amcl_pose".into()]),
        start_ns: Some(start),
        end_ns: Some(start + 20_000_000_000),
    };
    let mut n = 0;
    f.read(&filter, &mut |_m: Message<'_>| {
        n += 1;
        ControlFlow::Continue(())
    })
    .unwrap();
    let want = msgs
        .iter()
        .filter(|m| m.0 == "/amcl_pose" && m.1 >= start && m.1 < start + 20_000_000_000)
        .count();
    assert_eq!(n, want);
    assert!(n > 0);
}

#[test]
fn reindex_multiple_files_without_metadata() {
    let dir = fixtures().join("rosbag2/mcap/reindex_test_bags/multiple_files");
    let mut bag = Rosbag2::open(&dir).unwrap();
    assert_eq!(bag.format(), Format::Rosbag2Mcap);
    assert!(bag.metadata().is_none());
    let names: Vec<String> = bag
        .paths()
        .iter()
        .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
        .collect();
    assert_eq!(
        names,
        [
            "multiple_files_0.mcap",
            "multiple_files_1.mcap",
            "multiple_files_2.mcap"
        ]
    );
    assert_eq!(
        bag.connections().len(),
        1,
        "one /chatter connection across the files"
    );
    // 1324 + 1324 + 529, counted independently with the Python mcap reader.
    assert_eq!(summary_counts(&mut bag), map(&[("/chatter", 3177)]));
    let (msgs, rep) = collect(&mut bag);
    assert!(rep.damage.is_empty());
    assert_eq!(msgs.len(), 3177);
    // Files are read in order and each is time-ordered, so the whole is.
    assert!(msgs.windows(2).all(|w| w[0].1 <= w[1].1));
    let s = bag.summary().unwrap();
    assert_eq!(s.topics[&0].first_ns, 1_616_653_333_034_080_451);
    assert_eq!(s.topics[&0].last_ns, 1_616_653_339_386_193_357);
}

#[test]
fn only_topics_mcap() {
    let p = fixtures().join("rosbag2/mcap/only_topics.mcap");
    let mut f = McapFile::open(&p).unwrap();
    assert_eq!(f.metadata_count(), Some(2));
    assert_eq!(summary_counts(&mut f).get("/parameter_events"), Some(&7));
    let (msgs, _) = collect(&mut f);
    assert_eq!(counts(&msgs), map(&[("/parameter_events", 7)]));
    let mut bag = Rosbag2::open(&p).unwrap();
    assert_eq!(bag.format(), Format::Rosbag2Mcap);
    assert_eq!(collect(&mut bag).0, msgs);
}

#[test]
fn not_a_bag_is_an_error() {
    let d = tmpdir("junk");
    std::fs::write(d.join("x.db3"), b"this is not sqlite at all, just text").unwrap();
    assert!(Rosbag2::open(&d.join("x.db3")).is_err());
    assert!(Rosbag2::open(&d).is_err());
    std::fs::write(d.join("metadata.yaml"), "not: [a, bag").unwrap();
    assert!(Rosbag2::open(&d).is_err());
    let _ = std::fs::remove_dir_all(&d);
}

// ---------------------------------------------------------------------------------------
// Truncation: cut real MCAP files at many offsets.

/// Cuts `bytes` at ~30 offsets and checks each cut: opens, reads without error, reports
/// damage, delivers only original messages and every message whose record (or, for
/// compressed chunks, chunk) lies wholly before the cut. Returns (cuts, messages recovered
/// beyond the guaranteed minimum) for the log.
fn truncation_check(name: &str, bytes: &[u8]) -> (usize, u64) {
    let dir = tmpdir(&format!("trunc-{name}"));
    let full = dir.join("full.mcap");
    std::fs::write(&full, bytes).unwrap();
    let dump = read_records(&full).unwrap();
    assert!(dump.damage.is_empty());
    let mut topics = BTreeMap::new();
    let mut orig: Vec<(u64, String, u64, Vec<u8>)> = Vec::new();
    for r in &dump.records {
        match &r.record {
            Record::Channel(c) => {
                topics.insert(c.id, c.topic.clone());
            }
            Record::Message { header, data } => orig.push((
                r.end,
                topics[&header.channel_id].clone(),
                header.log_time,
                data.to_vec(),
            )),
            _ => {}
        }
    }
    assert!(!orig.is_empty());
    let mut all: BTreeMap<(String, u64, Vec<u8>), u64> = BTreeMap::new();
    for (_, t, lt, d) in &orig {
        *all.entry((t.clone(), *lt, d.clone())).or_insert(0) += 1;
    }
    let n = bytes.len();
    let mut cuts: Vec<usize> = vec![8, 9, 17, 30, n - 1, n - 8, n - 9, n - 30];
    cuts.extend((1..25).map(|i| i * n / 25));
    cuts.sort();
    cuts.dedup();
    let mut extra = 0;
    for &cut in &cuts {
        let p = dir.join(format!("cut_{cut}.mcap"));
        std::fs::write(&p, &bytes[..cut]).unwrap();
        let mut f = McapFile::open(&p).unwrap_or_else(|e| panic!("{name} cut {cut}: open: {e}"));
        let topics_of: Vec<String> = f.connections().iter().map(|c| c.topic.clone()).collect();
        let mut got: BTreeMap<(String, u64, Vec<u8>), u64> = BTreeMap::new();
        let rep = f
            .read(&Filter::default(), &mut |m: Message<'_>| {
                *got.entry((
                    topics_of[m.connection as usize].clone(),
                    m.log_time_ns,
                    m.data.to_vec(),
                ))
                .or_insert(0) += 1;
                ControlFlow::Continue(())
            })
            .unwrap_or_else(|e| panic!("{name} cut {cut}: read: {e}"));
        assert!(
            !rep.damage.is_empty(),
            "{name} cut {cut}: no damage reported"
        );
        assert!(rep.scanned);
        for (k, v) in &got {
            assert!(
                all.get(k).is_some_and(|a| a >= v),
                "{name} cut {cut}: foreign message"
            );
        }
        let mut need: BTreeMap<(String, u64, Vec<u8>), u64> = BTreeMap::new();
        for (end, t, lt, d) in &orig {
            if *end <= cut as u64 {
                *need.entry((t.clone(), *lt, d.clone())).or_insert(0) += 1;
            }
        }
        for (k, v) in &need {
            assert!(
                got.get(k).is_some_and(|g| g >= v),
                "{name} cut {cut}: message at {} on {} lost",
                k.1,
                k.0
            );
        }
        let (g, nd): (u64, u64) = (got.values().sum(), need.values().sum());
        extra += g - nd;
        // The summary of a damaged file is a scan and must not fail either.
        let s = f.summary().unwrap();
        assert!(!s.from_index);
    }
    for cut in 0..8 {
        let p = dir.join(format!("short_{cut}.mcap"));
        std::fs::write(&p, &bytes[..cut]).unwrap();
        assert!(McapFile::open(&p).is_err());
    }
    let _ = std::fs::remove_dir_all(&dir);
    (cuts.len(), extra)
}

#[test]
fn truncated_fixture_mcaps_recover() {
    // cdr_test: one uncompressed chunk; talker and multiple_files_0: one zstd chunk each.
    for rel in [
        "rosbag2/mcap/cdr_test/cdr_test_0.mcap",
        "rosbag2/mcap/talker/talker.mcap",
        "rosbag2/mcap/reindex_test_bags/multiple_files/multiple_files_0.mcap",
    ] {
        let bytes = std::fs::read(fixtures().join(rel)).unwrap();
        let (cuts, extra) = truncation_check(rel.rsplit('/').next().unwrap(), &bytes);
        println!("{rel}: {cuts} cuts ok, {extra} messages recovered from partial chunks");
    }
}

#[test]
fn truncated_nav2_turtlebot_recovers() {
    let Some(p) = shared("evo/nav2_turtlebot.mcap") else {
        return;
    };
    let bytes = std::fs::read(p).unwrap();
    let (cuts, extra) = truncation_check("nav2", &bytes);
    println!("nav2_turtlebot.mcap: {cuts} cuts ok, {extra} messages recovered from the partial zstd chunk");
    assert!(
        extra > 0,
        "streaming zstd recovery should salvage messages of the cut chunk"
    );
}

// ---------------------------------------------------------------------------------------
// Issue #16: serialization formats and Foxy's per-message compression.

/// A copy of the nebula VLP-16 bag with its serialization_format set to `in_metadata` in
/// metadata.yaml and to `in_db3` in the db3's topics table.
fn nebula_with_formats(tag: &str, in_metadata: &str, in_db3: &str) -> PathBuf {
    let dir = tmpdir(tag);
    copy_dir(
        &fixtures().join("nebula_velodyne/vlp16/1673400471837873222"),
        &dir,
    );
    let meta = dir.join("metadata.yaml");
    let text = std::fs::read_to_string(&meta).unwrap();
    assert_eq!(text.matches("serialization_format: cdr").count(), 1);
    let text = text.replace(
        "serialization_format: cdr",
        &format!("serialization_format: \"{in_metadata}\""),
    );
    std::fs::write(&meta, text).unwrap();
    let db = rusqlite::Connection::open(dir.join("1673400471837873222_0.db3")).unwrap();
    let n = db
        .execute("UPDATE topics SET serialization_format = ?1", [in_db3])
        .unwrap();
    assert_eq!(n, 1);
    drop(db);
    dir
}

fn nebula_original() -> Msgs {
    let dir = fixtures().join("nebula_velodyne/vlp16/1673400471837873222");
    let mut bag = Rosbag2::open(&dir).unwrap();
    assert!(bag.warnings().is_empty(), "{:?}", bag.warnings());
    collect(&mut bag).0
}

#[test]
fn regression_empty_serialization_format_is_cdr() {
    let orig = nebula_original();
    assert_eq!(orig.len(), 4);
    let dir = nebula_with_formats("emptyfmt", "", "");
    let mut bag = Rosbag2::open(&dir).unwrap();
    let c = bag.connections().to_vec();
    assert_eq!(c.len(), 1);
    assert_eq!(c[0].topic, "/velodyne_packets");
    // Read as CDR, so ingest decodes it as a VelodyneScan instead of storing it raw.
    assert_eq!(c[0].encoding, Encoding::Cdr);
    assert_eq!(
        bag.warnings(),
        [format!(
            "topic `/velodyne_packets` (velodyne_msgs/msg/VelodyneScan): serialization_format \
             is empty in {} and the topics table of {}; read as CDR, as rosbag2 does (empty \
             means its default, `cdr`)",
            dir.join("metadata.yaml").display(),
            dir.join("1673400471837873222_0.db3").display()
        )]
    );
    let (msgs, rep) = collect(&mut bag);
    assert!(rep.damage.is_empty(), "{:?}", rep.damage);
    assert_eq!(rep.messages, 4);
    assert_eq!(msgs, orig);
    // The same through ugv_formats::open (what ingest and lidar use).
    let mut r = ugv_formats::open(&dir).unwrap();
    assert_eq!(r.connections()[0].encoding, Encoding::Cdr);
    assert_eq!(r.warnings().len(), 1);
    assert_eq!(collect(r.as_mut()).0, orig);
    // Empty only in the db3 (and the bare db3, which has no metadata.yaml).
    let mut b3 = Rosbag2::open_db3(&dir.join("1673400471837873222_0.db3")).unwrap();
    assert_eq!(b3.connections()[0].encoding, Encoding::Cdr);
    assert_eq!(b3.warnings().len(), 1);
    assert!(
        b3.warnings()[0].contains("serialization_format is empty in the topics table of "),
        "{:?}",
        b3.warnings()
    );
    assert_eq!(collect(&mut b3).0, orig);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn regression_metadata_disagreeing_with_db3_is_a_warning() {
    let orig = nebula_original();
    let dir = nebula_with_formats("wrongfmt", "wrong_format", "cdr");
    let mut bag = Rosbag2::open(&dir).unwrap();
    let c = bag.connections().to_vec();
    assert_eq!(c.len(), 1, "one topic, not a second one from metadata.yaml");
    assert_eq!(c[0].encoding, Encoding::Cdr, "the db3's `cdr` is used");
    assert_eq!(
        bag.warnings(),
        [format!(
            "topic `/velodyne_packets` (velodyne_msgs/msg/VelodyneScan): {} says \
             serialization_format `wrong_format` but the topics table of {} says `cdr`; used \
             `cdr` from the storage file (it was written with the messages)",
            dir.join("metadata.yaml").display(),
            dir.join("1673400471837873222_0.db3").display()
        )]
    );
    let (msgs, rep) = collect(&mut bag);
    assert!(rep.damage.is_empty());
    assert_eq!(msgs, orig);
    assert_eq!(summary_counts(&mut bag), map(&[("/velodyne_packets", 4)]));
    let _ = std::fs::remove_dir_all(&dir);

    // The other way round: the db3 names a format we do not decode; it is still the one
    // used (stored raw downstream), and the warning says so.
    let dir = nebula_with_formats("wrongfmt2", "cdr", "wrong_format");
    let bag = Rosbag2::open(&dir).unwrap();
    assert_eq!(bag.connections()[0].encoding, Encoding::Other);
    assert_eq!(bag.warnings().len(), 1);
    assert!(
        bag.warnings()[0].contains(
            "says serialization_format `cdr` but the topics table of \
             "
        ) && bag.warnings()[0].ends_with("says `wrong_format`; used `wrong_format` from the storage file (it was written with the messages)"),
        "{:?}",
        bag.warnings()
    );
    let _ = std::fs::remove_dir_all(&dir);
}

const FOXY_T0: u64 = 1_600_000_000_000_000_000;

/// The messages `fixtures/rosbag2/make_foxy_message_zstd.py` writes, built here on their
/// own: std_msgs/msg/String "Hello World: N" and geometry_msgs/msg/Twist as CDR.
fn foxy_expected() -> Msgs {
    let mut v: Msgs = Vec::new();
    for i in 0..7u64 {
        let s = format!("Hello World: {}\0", i + 1);
        let mut b = vec![0, 1, 0, 0];
        b.extend((s.len() as u32).to_le_bytes());
        b.extend(s.as_bytes());
        v.push(("/chatter".into(), FOXY_T0 + i * 100_000_000, b));
    }
    for i in 0..5u64 {
        let k = (i + 1) as f64;
        let mut b = vec![0, 1, 0, 0];
        for x in [0.1 * k, 0.0, 0.0, 0.0, 0.0, -0.25 * k] {
            b.extend(f64::to_le_bytes(x));
        }
        v.push(("/cmd_vel".into(), FOXY_T0 + 50_000_000 + i * 130_000_000, b));
    }
    v.sort_by_key(|m| m.1);
    v
}

fn foxy_bag() -> PathBuf {
    fixtures().join("foxy_message_zstd")
}

#[test]
fn regression_foxy_message_compression_is_read() {
    let dir = foxy_bag();
    let mut bag = Rosbag2::open(&dir).unwrap();
    assert_eq!(bag.format(), Format::Rosbag2Sqlite3);
    let md = bag.metadata().unwrap().clone();
    assert_eq!(md.version, 4);
    assert_eq!(
        (md.compression_format.as_str(), md.compression_mode.as_str()),
        ("zstd", "MESSAGE")
    );
    assert_eq!(bag.paths().len(), 2);
    assert!(bag.warnings().is_empty(), "{:?}", bag.warnings());
    let mut conns: Vec<(String, String, Encoding)> = bag
        .connections()
        .iter()
        .map(|c| (c.topic.clone(), c.msg_type.clone(), c.encoding))
        .collect();
    conns.sort_by(|a, b| a.0.cmp(&b.0));
    assert_eq!(
        conns,
        [
            (
                "/chatter".into(),
                "std_msgs/msg/String".into(),
                Encoding::Cdr
            ),
            (
                "/cmd_vel".into(),
                "geometry_msgs/msg/Twist".into(),
                Encoding::Cdr
            )
        ]
    );
    let want = foxy_expected();
    assert_eq!(want.len(), 12);
    let s = bag.summary().unwrap();
    assert_eq!(
        s.compression.get("zstd"),
        Some(&12),
        "one zstd frame per message"
    );
    assert_eq!(
        summary_counts(&mut bag),
        map(&[("/chatter", 7), ("/cmd_vel", 5)])
    );
    let (msgs, rep) = collect(&mut bag);
    assert!(rep.damage.is_empty(), "{:?}", rep.damage);
    assert_eq!(rep.messages, 12);
    assert_eq!(
        msgs, want,
        "payloads are the decompressed CDR bytes, in file order"
    );
    // A topic filter across both files (whose topics tables number the topics differently).
    let mut got = Vec::new();
    bag.read(
        &Filter {
            topics: Some(vec!["/cmd_vel".into()]),
            ..Filter::default()
        },
        &mut |m: Message<'_>| {
            got.push((m.log_time_ns, m.data.to_vec()));
            ControlFlow::Continue(())
        },
    )
    .unwrap();
    let want_vel: Vec<(u64, Vec<u8>)> = want
        .iter()
        .filter(|m| m.0 == "/cmd_vel")
        .map(|m| (m.1, m.2.clone()))
        .collect();
    assert_eq!(got, want_vel);
}

#[test]
fn regression_foxy_message_compression_bad_frame_is_damage() {
    let dir = tmpdir("foxybad");
    copy_dir(&foxy_bag(), &dir);
    let db = rusqlite::Connection::open(dir.join("foxy_message_zstd_1.db3")).unwrap();
    // Row 2 of the second file (whose topics table numbers /cmd_vel 1) is the /cmd_vel
    // message at +440 ms. Cut its frame in half.
    let (topic, ts): (String, i64) = db
        .query_row(
            "SELECT topics.name, timestamp FROM messages JOIN topics ON topics.id = topic_id \
             WHERE messages.id = 2",
            [],
            |r| Ok((r.get(0)?, r.get(1)?)),
        )
        .unwrap();
    assert_eq!(
        (topic.as_str(), ts),
        ("/cmd_vel", 1_600_000_000_440_000_000)
    );
    db.execute(
        "UPDATE messages SET data = substr(data, 1, length(data) / 2) WHERE id = 2",
        [],
    )
    .unwrap();
    drop(db);
    let mut bag = Rosbag2::open(&dir).unwrap();
    let (msgs, rep) = collect(&mut bag);
    let want: Msgs = foxy_expected()
        .into_iter()
        .filter(|m| m.1 != 1_600_000_000_440_000_000)
        .collect();
    assert_eq!(msgs, want, "only the broken message is lost");
    assert_eq!(rep.messages, 11);
    assert_eq!(rep.damage.len(), 1, "{:?}", rep.damage);
    assert_eq!(rep.damage[0].path, dir.join("foxy_message_zstd_1.db3"));
    let what = &rep.damage[0].what;
    assert!(
        what.starts_with(
            "message id 2 (topic `/cmd_vel`, log time 1600000000440000000 ns): payload does \
             not decompress (the bag declares compression_mode: MESSAGE, zstd): zstd \
             decompression failed: "
        ) && what.ends_with("; message skipped"),
        "{what}"
    );
    assert!(rep.lossy());
    let _ = std::fs::remove_dir_all(&dir);
}

/// rosbags (if `UGVDATA_PYTHON` names a Python that has it) reads the same counts and
/// payloads from the Foxy bag as we do.
#[test]
fn foxy_message_compression_matches_rosbags() {
    let Some(py) = std::env::var_os("UGVDATA_PYTHON") else {
        println!("SKIP: UGVDATA_PYTHON is not set; the rosbags cross-check is skipped");
        return;
    };
    let script = r#"
import sys
from pathlib import Path
from rosbags.rosbag2 import Reader
with Reader(Path(sys.argv[1])) as r:
    assert r.compression_mode == 'message', r.compression_mode
    for c in sorted(r.connections, key=lambda c: c.topic):
        print('count', c.topic, c.msgcount)
    for c, t, d in r.messages():
        print('msg', c.topic, t, bytes(d).hex())
"#;
    let out = std::process::Command::new(&py)
        .args(["-c", script])
        .arg(foxy_bag())
        .output()
        .unwrap();
    if !out.status.success() {
        let err = String::from_utf8_lossy(&out.stderr);
        if err.contains("No module named 'rosbags'") && std::env::var_os("CI").is_none() {
            println!("SKIP: UGVDATA_PYTHON={py:?} has no rosbags");
            return;
        }
        panic!("rosbags failed on the Foxy bag: {err}");
    }
    let text = String::from_utf8(out.stdout).unwrap();
    let mut their_counts = BTreeMap::new();
    let mut theirs: Msgs = Vec::new();
    for line in text.lines() {
        let f: Vec<&str> = line.split(' ').collect();
        match f[0] {
            "count" => {
                their_counts.insert(f[1].to_string(), f[2].parse::<u64>().unwrap());
            }
            "msg" => {
                let hex = f[3];
                let bytes = (0..hex.len())
                    .step_by(2)
                    .map(|i| u8::from_str_radix(&hex[i..i + 2], 16).unwrap())
                    .collect();
                theirs.push((f[1].to_string(), f[2].parse().unwrap(), bytes));
            }
            _ => panic!("unexpected line from the rosbags script: {line}"),
        }
    }
    println!("rosbags read {their_counts:?}, {} messages", theirs.len());
    let mut bag = Rosbag2::open(&foxy_bag()).unwrap();
    assert_eq!(their_counts, map(&[("/chatter", 7), ("/cmd_vel", 5)]));
    assert_eq!(summary_counts(&mut bag), their_counts);
    let (ours, _) = collect(&mut bag);
    assert_eq!(theirs.len(), 12);
    // rosbags orders by timestamp within a file, we by row id; the generator inserts in
    // time order, so the orders agree.
    assert_eq!(ours, theirs);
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

/// A per-message-compressed Foxy `.db3` given without its metadata.yaml (one file on its
/// own, or a directory that lost the yaml) was read with its zstd frames taken as CDR, and
/// every message then failed to decode. Nothing in the db3 says it is compressed, but a
/// payload that starts with the zstd magic cannot be CDR: it is read as compression_mode:
/// MESSAGE, with a warning that says so.
#[test]
fn regression_lone_foxy_db3_with_zstd_messages_is_decompressed() {
    let want = foxy_expected();
    // The directory without its metadata.yaml: both files, all twelve messages.
    let dir = tmpdir("foxy-noyaml");
    copy_dir(&foxy_bag(), &dir);
    std::fs::remove_file(dir.join("metadata.yaml")).unwrap();
    let mut bag = Rosbag2::open(&dir).unwrap();
    assert!(
        bag.warnings()
            .iter()
            .any(|w| w.contains("no metadata.yaml") && w.contains("compression_mode: MESSAGE")),
        "{:?}",
        bag.warnings()
    );
    let (msgs, rep) = collect(&mut bag);
    assert!(rep.damage.is_empty(), "{:?}", rep.damage);
    assert_eq!(msgs, want);
    // One file on its own: its messages, decompressed.
    let mut one = Rosbag2::open_db3(&dir.join("foxy_message_zstd_0.db3")).unwrap();
    let (msgs, rep) = collect(&mut one);
    assert!(rep.damage.is_empty(), "{:?}", rep.damage);
    assert!(!msgs.is_empty());
    assert!(msgs.iter().all(|m| want.contains(m)), "{msgs:?}");
    assert!(msgs.iter().all(|m| m.2.starts_with(&[0, 1, 0, 0])));
    std::fs::remove_dir_all(&dir).ok();
}
