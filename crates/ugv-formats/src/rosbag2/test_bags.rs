//! Test fixtures shared by the rosbag2 modules' tests: scratch directories and small
//! rosbag2-style sqlite3 files.

use std::path::{Path, PathBuf};

use super::Rosbag2;
use crate::types::ReadReport;

pub(super) fn tmpdir(tag: &str) -> PathBuf {
    use std::sync::atomic::{AtomicU64, Ordering};
    static N: AtomicU64 = AtomicU64::new(0);
    let d = std::env::temp_dir().join(format!(
        "ugv-rosbag2-test-{}-{tag}-{}",
        std::process::id(),
        N.fetch_add(1, Ordering::Relaxed)
    ));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Writes a small rosbag2-style db3 with `n` messages of `size` bytes on two topics.
pub(super) fn make_db3(path: &Path, n: i64, size: usize, wal: bool) {
    let db = rusqlite::Connection::open(path).unwrap();
    if wal {
        db.query_row("PRAGMA journal_mode=WAL", [], |_| Ok(()))
            .unwrap();
    }
    db.execute_batch(
        "CREATE TABLE schema(schema_version INTEGER PRIMARY KEY, ros_distro TEXT NOT NULL);
             INSERT INTO schema VALUES (3, 'humble');
             CREATE TABLE topics(id INTEGER PRIMARY KEY, name TEXT NOT NULL, type TEXT NOT NULL,
               serialization_format TEXT NOT NULL, offered_qos_profiles TEXT NOT NULL);
             INSERT INTO topics VALUES (1, '/a', 'std_msgs/msg/String', 'cdr', '');
             INSERT INTO topics VALUES (2, '/b', 'std_msgs/msg/Int32', 'cdr', '');
             CREATE TABLE messages(id INTEGER PRIMARY KEY, topic_id INTEGER NOT NULL,
               timestamp INTEGER NOT NULL, data BLOB NOT NULL);
             CREATE INDEX timestamp_idx ON messages (timestamp ASC);",
    )
    .unwrap();
    // One transaction: per-row commits would fsync hundreds of times.
    db.execute_batch("BEGIN").unwrap();
    for i in 1..=n {
        let data: Vec<u8> = (0..size).map(|k| (k as i64 * 31 + i) as u8).collect();
        db.execute(
            "INSERT INTO messages VALUES (?1, ?2, ?3, ?4)",
            rusqlite::params![i, 1 + (i % 2), 1000 + i * 10, data],
        )
        .unwrap();
    }
    db.execute_batch("COMMIT").unwrap();
}

pub(super) fn read_all(bag: &mut Rosbag2) -> (Vec<(u32, u64, Vec<u8>)>, ReadReport) {
    crate::reader::read_all(bag).unwrap()
}
