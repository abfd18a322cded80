//! sqlite3 storage files: opened read-only and immutable through a URI, truncation and a
//! left-over `-wal` reported, topics and definitions registered, messages streamed in row-id
//! order with a read that resumes past corrupt pages.

use std::borrow::Cow;
use std::collections::HashMap;
use std::io::Read;
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};

use rusqlite::OpenFlags;

use super::compression::{BadFrames, MessageZstd};
use super::connections::{encoding_of, Declared, FileTopic, Merger};
use super::storage::{read_head, read_up_to, temp_path, TempFile, SQLITE_MAGIC};
use crate::error::{Error, Result};
use crate::reader::Sink;
use crate::types::{Connection, Damage, DefinitionFormat, Filter, Message, ReadReport};

pub(super) struct SqlitePart {
    /// Path shown in damage reports (the file as listed, possibly compressed).
    shown: PathBuf,
    pub(super) db: rusqlite::Connection,
    /// topics.id -> bag connection id.
    pub(super) topics: HashMap<i64, u32>,
    /// A non-empty `-wal` next to the file: its frames are not read (see module docs).
    wal_ignored: bool,
    /// Set when the file is shorter than its header says (a truncated copy or recording).
    truncated: Option<String>,
    /// Temporary copies SQLite reads instead of the input (decompressed, or cut to whole
    /// pages), deleted with the part.
    pub(super) _temp: Vec<TempFile>,
}

/// `file:` URI for SQLite with every byte outside the unreserved set percent-encoded, so
/// `?`, `#`, `%` and spaces in a path cannot be read as URI syntax.
fn sqlite_uri(path: &Path) -> String {
    let abs = if path.is_absolute() {
        path.to_path_buf()
    } else {
        std::env::current_dir()
            .map(|d| d.join(path))
            .unwrap_or_else(|_| path.to_path_buf())
    };
    #[cfg(unix)]
    let bytes: Vec<u8> = {
        use std::os::unix::ffi::OsStrExt;
        abs.as_os_str().as_bytes().to_vec()
    };
    #[cfg(not(unix))]
    let bytes: Vec<u8> = {
        let s = abs.to_string_lossy().replace('\\', "/");
        // `C:/x` must become `/C:/x` in a file: URI.
        if s.starts_with('/') {
            s.into_bytes()
        } else {
            format!("/{s}").into_bytes()
        }
    };
    let mut uri = String::from("file:");
    for &b in &bytes {
        if b.is_ascii_alphanumeric() || b"-._~/".contains(&b) || (cfg!(not(unix)) && b == b':') {
            uri.push(b as char);
        } else {
            uri.push_str(&format!("%{b:02X}"));
        }
    }
    uri.push_str("?mode=ro&immutable=1");
    uri
}

fn sql_err(path: &Path, e: rusqlite::Error) -> Error {
    Error::Sqlite {
        path: path.to_path_buf(),
        detail: e.to_string(),
    }
}

/// Opens `real` (the file SQLite reads; `shown` is the name in messages) read-only and
/// immutable, and registers its topics.
pub(super) fn open_sqlite_part(
    shown: &Path,
    real: &Path,
    merger: &mut Merger,
) -> Result<SqlitePart> {
    let head = read_head(real)?;
    if !head.starts_with(SQLITE_MAGIC) {
        return Err(Error::Malformed {
            path: shown.to_path_buf(),
            offset: 0,
            what: format!(
                "not an SQLite 3 database (expected header `SQLite format 3`, found {})",
                crate::util::hex_prefix(&head, 16)
            ),
        });
    }
    let truncated = truncation(real)?;
    let mut temps = Vec::new();
    let mut real = real.to_path_buf();
    if let Some((_, page_size)) = &truncated {
        let len = std::fs::metadata(&real)
            .map_err(|e| Error::io(&real, e))?
            .len();
        if len % page_size != 0 {
            // SQLite rounds a partial last page up and zero-fills it, which would hand out
            // rows whose bytes are partly zeros. Read a copy cut to whole pages instead.
            let name = real.file_name().map(|n| n.to_string_lossy().into_owned());
            let tmp = temp_path(&name.unwrap_or_default());
            let guard = TempFile(tmp.clone());
            let mut src = std::fs::File::open(&real).map_err(|e| Error::io(&real, e))?;
            let mut dst = std::fs::File::create(&tmp).map_err(|e| Error::io(&tmp, e))?;
            std::io::copy(&mut (&mut src).take(len - len % page_size), &mut dst)
                .map_err(|e| Error::io(&tmp, e))?;
            temps.push(guard);
            real = tmp;
        }
    }
    let db = rusqlite::Connection::open_with_flags(
        sqlite_uri(&real),
        OpenFlags::SQLITE_OPEN_READ_ONLY
            | OpenFlags::SQLITE_OPEN_URI
            | OpenFlags::SQLITE_OPEN_NO_MUTEX,
    )
    .map_err(|e| sql_err(shown, e))?;
    if truncated.is_some() {
        // SQLite refuses a file shorter than its header's page count as corrupt unless
        // writable_schema is on; then it uses the pages present. The connection stays
        // read-only/immutable, so nothing can be written.
        db.execute_batch("PRAGMA writable_schema = ON")
            .map_err(|e| sql_err(shown, e))?;
    }
    let has_table = |name: &str| -> bool {
        db.query_row(
            "SELECT 1 FROM sqlite_master WHERE type = 'table' AND name = ?1",
            [name],
            |_| Ok(()),
        )
        .is_ok()
    };
    let mut defs: HashMap<String, (String, DefinitionFormat)> = HashMap::new();
    if has_table("message_definitions") {
        let mut st = db
            .prepare(
                "SELECT topic_type, encoding, encoded_message_definition \
                 FROM message_definitions ORDER BY id",
            )
            .map_err(|e| sql_err(shown, e))?;
        let rows = st
            .query_map([], |r| {
                Ok((
                    r.get::<_, String>(0)?,
                    r.get::<_, String>(1)?,
                    r.get::<_, String>(2)?,
                ))
            })
            .map_err(|e| sql_err(shown, e))?;
        for row in rows {
            let (ty, enc, def) = row.map_err(|e| sql_err(shown, e))?;
            let fmt = match enc.as_str() {
                _ if def.is_empty() => DefinitionFormat::None,
                "ros2msg" => DefinitionFormat::Ros2Msg,
                "ros2idl" => DefinitionFormat::Ros2Idl,
                _ => DefinitionFormat::None,
            };
            let def = if fmt == DefinitionFormat::None {
                String::new()
            } else {
                def
            };
            defs.entry(ty).or_insert((def, fmt));
        }
    }
    let mut topics = HashMap::new();
    {
        let mut st = db
            .prepare("SELECT id, name, type, serialization_format FROM topics ORDER BY id")
            .map_err(|e| sql_err(shown, e))?;
        let rows = st
            .query_map([], |r| {
                Ok((
                    r.get::<_, i64>(0)?,
                    r.get::<_, String>(1)?,
                    r.get::<_, String>(2)?,
                    r.get::<_, String>(3)?,
                ))
            })
            .map_err(|e| sql_err(shown, e))?;
        for row in rows {
            let (id, name, ty, ser) = row.map_err(|e| sql_err(shown, e))?;
            let (definition, definition_format) = defs
                .get(&ty)
                .cloned()
                .unwrap_or((String::new(), DefinitionFormat::None));
            let encoding = encoding_of(&ser);
            let cid = merger.add(FileTopic {
                topic: name,
                msg_type: ty,
                encoding,
                definition,
                definition_format,
                declared: Some(Declared {
                    format: ser,
                    place: format!("the topics table of {}", shown.display()),
                }),
            });
            topics.insert(id, cid);
        }
    }
    let mut wal = shown.as_os_str().to_owned();
    wal.push("-wal");
    let wal_ignored = std::fs::metadata(PathBuf::from(wal)).is_ok_and(|m| m.len() > 0);
    Ok(SqlitePart {
        shown: shown.to_path_buf(),
        db,
        topics,
        wal_ignored,
        truncated: truncated.map(|t| t.0),
        _temp: temps,
    })
}

/// Compares the database size the header declares with the file's, when the header's
/// size field is valid (change counter == version-valid-for, as SQLite requires).
/// Returns the damage text and the page size.
fn truncation(path: &Path) -> Result<Option<(String, u64)>> {
    let mut f = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let mut h = [0u8; 100];
    let n = read_up_to(&mut f, &mut h).map_err(|e| Error::io(path, e))?;
    let len = f.metadata().map_err(|e| Error::io(path, e))?.len();
    if n < 100 {
        return Ok(Some((
            format!("file is {len} bytes, shorter than the 100-byte SQLite header"),
            512,
        )));
    }
    let be32 = |o: usize| u32::from_be_bytes([h[o], h[o + 1], h[o + 2], h[o + 3]]);
    let page_size = match u16::from_be_bytes([h[16], h[17]]) {
        1 => 65536u64,
        p => u64::from(p),
    };
    let pages = u64::from(be32(28));
    if pages == 0 || be32(24) != be32(92) {
        return Ok(None);
    }
    let declared = pages * page_size;
    Ok((declared > len).then(|| {
        (
            format!(
            "database file is {len} bytes but its header declares {pages} pages of {page_size} \
             bytes ({declared} bytes): truncated; rows on missing pages are lost"
            ),
            page_size,
        )
    }))
}

fn sqlite_damage(path: &Path, what: String) -> Damage {
    // SQLite does not say where in the file a page is bad; offset 0 + the row id in `what`.
    Damage {
        path: path.to_path_buf(),
        offset: 0,
        what,
    }
}

impl SqlitePart {
    /// Per topic id: count, min and max timestamp.
    pub(super) fn stats(&self) -> rusqlite::Result<Vec<(i64, u64, i64, i64)>> {
        let mut st = self.db.prepare(
            "SELECT topic_id, COUNT(*), MIN(timestamp), MAX(timestamp) FROM messages \
             GROUP BY topic_id",
        )?;
        let rows = st.query_map([], |r| {
            Ok((
                r.get::<_, i64>(0)?,
                r.get::<_, i64>(1)?.max(0) as u64,
                r.get::<_, i64>(2)?,
                r.get::<_, i64>(3)?,
            ))
        })?;
        rows.collect()
    }

    /// Streams messages in row-id order. On an SQLite error the read resumes past the last
    /// good row, skipping ever larger id ranges until a read succeeds or ids run out: a bad
    /// page loses the rows on it, not the rest of the file. With `unzstd` (compression_mode
    /// MESSAGE) every payload is decompressed; one that does not decompress is skipped and
    /// reported as damage.
    pub(super) fn read(
        &self,
        conns: &[Connection],
        filter: &Filter,
        sink: &mut Sink<'_>,
        report: &mut ReadReport,
        unzstd: Option<&mut MessageZstd>,
    ) -> ControlFlow<()> {
        let mut bad = BadFrames::default();
        let flow = self.read_rows(conns, filter, sink, report, unzstd, &mut bad);
        bad.report(&self.shown, report);
        flow
    }

    fn read_rows(
        &self,
        conns: &[Connection],
        filter: &Filter,
        sink: &mut Sink<'_>,
        report: &mut ReadReport,
        mut unzstd: Option<&mut MessageZstd>,
        bad: &mut BadFrames,
    ) -> ControlFlow<()> {
        if let Some(t) = &self.truncated {
            report.damage.push(sqlite_damage(&self.shown, t.clone()));
        }
        if self.wal_ignored {
            report.damage.push(sqlite_damage(
                &self.shown,
                "a non-empty -wal file lies next to this database (recording not closed \
                 cleanly?); its uncheckpointed messages were not read, since the file is \
                 opened read-only/immutable"
                    .into(),
            ));
        }
        let ids: Vec<(i64, u32)> = self
            .topics
            .iter()
            .filter(|(_, &cid)| filter.accepts_topic(&conns[cid as usize].topic))
            .map(|(&t, &c)| (t, c))
            .collect();
        if ids.is_empty() {
            return ControlFlow::Continue(());
        }
        let topic_of: HashMap<i64, u32> = ids.iter().copied().collect();
        let all_topics = ids.len() == self.topics.len();
        let mut sql =
            String::from("SELECT id, topic_id, timestamp, data FROM messages WHERE id > ?1");
        if !all_topics {
            let list: Vec<String> = ids.iter().map(|(t, _)| t.to_string()).collect();
            sql.push_str(&format!(" AND topic_id IN ({})", list.join(",")));
        }
        let start = filter
            .start_ns
            .map(|s| i64::try_from(s).unwrap_or(i64::MAX));
        let end = filter.end_ns.and_then(|e| i64::try_from(e).ok());
        if let Some(s) = start {
            sql.push_str(&format!(" AND timestamp >= {s}"));
        }
        if let Some(e) = end {
            sql.push_str(&format!(" AND timestamp < {e}"));
        }
        sql.push_str(" ORDER BY id");

        let max_id: Option<i64> = self
            .db
            .query_row("SELECT MAX(id) FROM messages", [], |r| r.get(0))
            .ok()
            .flatten();
        let mut after = i64::MIN;
        let mut last_good: Option<i64> = None;
        let mut skip: i64 = 1;
        let mut failure: Option<(Option<i64>, String)> = None;
        loop {
            let mut progressed = false;
            let res = (|| -> rusqlite::Result<ControlFlow<()>> {
                let mut st = self.db.prepare_cached(&sql)?;
                let mut rows = st.query([after])?;
                while let Some(row) = rows.next()? {
                    let id: i64 = row.get(0)?;
                    let topic: i64 = row.get(1)?;
                    let ts: i64 = row.get(2)?;
                    last_good = Some(id);
                    progressed = true;
                    let Some(&cid) = topic_of.get(&topic) else {
                        continue;
                    };
                    let data = match row.get_ref(3)? {
                        rusqlite::types::ValueRef::Blob(b) => b,
                        rusqlite::types::ValueRef::Text(t) => t,
                        _ => &[],
                    };
                    let data = match unzstd.as_deref_mut() {
                        None => data,
                        Some(z) => match z.decompress(data) {
                            Ok(d) => d,
                            Err(e) => {
                                bad.note(
                                    || {
                                        format!(
                                            "message id {id} (topic `{}`, log time {ts} ns)",
                                            conns[cid as usize].topic
                                        )
                                    },
                                    e,
                                );
                                continue;
                            }
                        },
                    };
                    report.messages += 1;
                    let flow = sink(Message {
                        connection: cid,
                        log_time_ns: ts.max(0) as u64,
                        data: Cow::Borrowed(data),
                    });
                    if flow.is_break() {
                        return Ok(ControlFlow::Break(()));
                    }
                }
                Ok(ControlFlow::Continue(()))
            })();
            match res {
                Ok(flow) => {
                    if let Some((from, e)) = failure.take() {
                        report.damage.push(sqlite_damage(
                            &self.shown,
                            format!(
                                "rows after message id {} unreadable ({e}); reading resumed \
                                 after id {after}",
                                from.map_or("(start)".to_string(), |i| i.to_string())
                            ),
                        ));
                    }
                    return flow;
                }
                Err(e) => {
                    if progressed {
                        skip = 1;
                    }
                    if failure.is_none() {
                        failure = Some((last_good, e.to_string()));
                    }
                    let base = last_good.unwrap_or(0).max(after);
                    after = base.saturating_add(skip);
                    skip = skip.saturating_mul(2);
                    if max_id.is_none_or(|m| after >= m) || skip > (1 << 40) {
                        let (from, e) = failure.take().expect("set above");
                        report.damage.push(sqlite_damage(
                            &self.shown,
                            format!(
                                "rows after message id {} unreadable ({e}); reading stopped",
                                from.map_or("(start)".to_string(), |i| i.to_string())
                            ),
                        ));
                        return ControlFlow::Continue(());
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::test_bags::{make_db3, read_all, tmpdir};
    use super::super::Rosbag2;
    use super::*;
    use crate::reader::LogReader;
    use crate::types::Format;

    #[test]
    fn uri_escapes_special_characters() {
        let u = sqlite_uri(Path::new("/tmp/a b/c?d#e%f.db3"));
        assert_eq!(u, "file:/tmp/a%20b/c%3Fd%23e%25f.db3?mode=ro&immutable=1");
    }

    #[test]
    fn reads_synthetic_db3_and_leaves_no_side_files() {
        let d = tmpdir("wal");
        let p = d.join("bag_0.db3");
        make_db3(&p, 50, 100, true);
        let before: Vec<_> = std::fs::read_dir(&d)
            .unwrap()
            .map(|e| e.unwrap().path())
            .collect();
        assert_eq!(
            before,
            std::slice::from_ref(&p),
            "WAL writer left side files"
        );
        let mut bag = Rosbag2::open(&p).unwrap();
        assert_eq!(bag.format(), Format::Rosbag2Sqlite3);
        assert_eq!(bag.connections().len(), 2);
        assert_eq!(bag.ros_distro(), Some("humble"));
        let (got, rep) = read_all(&mut bag);
        assert_eq!(got.len(), 50);
        assert!(rep.damage.is_empty());
        let s = bag.summary().unwrap();
        assert_eq!(s.topics[&0].count + s.topics[&1].count, 50);
        assert!(s.from_index);
        let mut n = 0;
        bag.read(
            &Filter {
                topics: Some(vec!["/a".into()]),
                start_ns: Some(1100),
                end_ns: Some(1300),
            },
            &mut |m: Message<'_>| {
                // Connection ids follow the topics table: /a (id 1) is 0.
                assert_eq!(m.connection, 0);
                n += 1;
                ControlFlow::Continue(())
            },
        )
        .unwrap();
        assert_eq!(n, 10);
        drop(bag);
        let after: Vec<_> = std::fs::read_dir(&d)
            .unwrap()
            .map(|e| e.unwrap().path())
            .collect();
        assert_eq!(after, [p]);
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn truncated_db3_delivers_what_it_can() {
        let d = tmpdir("trunc");
        let p = d.join("big.db3");
        make_db3(&p, 400, 3000, false);
        let full = std::fs::read(&p).unwrap();
        let mut orig = {
            let mut b = Rosbag2::open_db3(&p).unwrap();
            read_all(&mut b).0
        };
        orig.sort();
        for frac in [0.3, 0.5, 0.7, 0.9, 0.99] {
            let cut = (full.len() as f64 * frac) as usize;
            let q = d.join(format!("cut_{cut}.db3"));
            std::fs::write(&q, &full[..cut]).unwrap();
            match Rosbag2::open_db3(&q) {
                Ok(mut b) => {
                    let (got, rep) = read_all(&mut b);
                    eprintln!(
                        "cut at {frac}: {} of {} messages, damage {:?}",
                        got.len(),
                        orig.len(),
                        rep.damage.iter().map(|d| &d.what).collect::<Vec<_>>()
                    );
                    for m in &got {
                        assert!(
                            orig.binary_search(m).is_ok(),
                            "delivered a message not in the original: {:?} {:?}",
                            (m.0, m.1, m.2.len(), &m.2[..8]),
                            orig.iter().find(|o| o.1 == m.1).map(|o| (
                                o.0,
                                o.1,
                                o.2.len(),
                                o.2[..8].to_vec()
                            ))
                        );
                    }
                    assert!(
                        got.len() < orig.len(),
                        "a cut file cannot hold every message"
                    );
                    if got.len() < orig.len() {
                        assert!(
                            !rep.damage.is_empty(),
                            "lost messages without damage at {frac}"
                        );
                    }
                    let _ = b.summary().unwrap();
                }
                Err(e) => {
                    eprintln!("cut at {frac}: open failed: {e}");
                    assert!(matches!(e, Error::Sqlite { .. }), "{e}")
                }
            }
        }
        // A page of garbage in the middle: rows on it are lost, the rest are read.
        let mut bad = full.clone();
        let page = 4096 * (full.len() / 4096 / 2);
        bad[page..page + 4096].fill(0xA5);
        let q = d.join("garbled.db3");
        std::fs::write(&q, &bad).unwrap();
        let mut b = Rosbag2::open_db3(&q).unwrap();
        let (got, rep) = read_all(&mut b);
        eprintln!(
            "garbled page: {} of {} messages, damage {:?}",
            got.len(),
            orig.len(),
            rep.damage.iter().map(|d| &d.what).collect::<Vec<_>>()
        );
        assert!(got.len() < orig.len() && got.len() > orig.len() / 2 + 10);
        assert!(got.iter().all(|m| orig.binary_search(m).is_ok()));
        assert!(!rep.damage.is_empty());

        std::fs::write(d.join("junk.db3"), b"definitely not sqlite").unwrap();
        assert!(Rosbag2::open_db3(&d.join("junk.db3")).is_err());
        let _ = std::fs::remove_dir_all(&d);
    }
}
