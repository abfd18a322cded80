//! The bag-wide connection table: topics declared by every storage file (and by
//! metadata.yaml) merged by (topic, type), with where each declared its serialization
//! format, so empty or conflicting formats can be warned about.

use std::collections::{BTreeMap, HashMap};

use crate::types::{Connection, DefinitionFormat, Encoding};

/// A topic declared by one storage file (or metadata.yaml), before merging.
pub(super) struct FileTopic {
    pub(super) topic: String,
    pub(super) msg_type: String,
    pub(super) encoding: Encoding,
    pub(super) definition: String,
    pub(super) definition_format: DefinitionFormat,
    /// The storage file's own word for the format (a sqlite3 `serialization_format`, or
    /// the name of an MCAP channel's encoding) and where it says so; `None` for topics
    /// from metadata.yaml.
    pub(super) declared: Option<Declared>,
}

/// What a storage file declares a topic's serialization format to be, and where.
#[derive(Clone)]
pub(super) struct Declared {
    pub(super) format: String,
    /// `the topics table of <file>` / `the MCAP channel in <file>`.
    pub(super) place: String,
}

/// Bag-wide connection table keyed by (topic, type), ids dense in first-seen order.
#[derive(Default)]
pub(super) struct Merger {
    pub(super) conns: Vec<Connection>,
    by_key: HashMap<(String, String), u32>,
    /// Per connection id: the first storage declaration of its serialization format.
    pub(super) declared: Vec<Option<Declared>>,
    /// Connection id -> the places where its `serialization_format` is empty.
    pub(super) empty_format: BTreeMap<u32, Vec<String>>,
}

impl Merger {
    pub(super) fn add(&mut self, mut t: FileTopic) -> u32 {
        let declared = t.declared.take();
        let id = self.add_conn(t);
        if let Some(d) = declared {
            if d.format.is_empty() {
                self.empty_format
                    .entry(id)
                    .or_default()
                    .push(d.place.clone());
            }
            let slot = &mut self.declared[id as usize];
            if slot.is_none() {
                *slot = Some(d);
            }
        }
        id
    }

    fn add_conn(&mut self, t: FileTopic) -> u32 {
        let key = (t.topic.clone(), t.msg_type.clone());
        if let Some(&id) = self.by_key.get(&key) {
            let c = &mut self.conns[id as usize];
            if c.definition.is_empty() && !t.definition.is_empty() {
                c.definition = t.definition;
                c.definition_format = t.definition_format;
            }
            return id;
        }
        let id = self.conns.len() as u32;
        let empty = t.definition.is_empty();
        self.conns.push(Connection {
            id,
            topic: t.topic,
            msg_type: t.msg_type,
            encoding: t.encoding,
            definition: t.definition,
            definition_format: if empty {
                DefinitionFormat::None
            } else {
                t.definition_format
            },
            md5sum: None,
        });
        self.declared.push(None);
        self.by_key.insert(key, id);
        id
    }
}

/// The encoding a rosbag2 `serialization_format` names. Empty is CDR: rosbag2 treats an
/// empty format as its default (`rmw_get_serialization_format()`, `cdr`), and real bags
/// carry it (issue #16 reports it in nebula's test bags).
pub(super) fn encoding_of(serialization_format: &str) -> Encoding {
    match serialization_format {
        "cdr" | "" => Encoding::Cdr,
        _ => Encoding::Other,
    }
}

/// A format as rosbag2 means it: empty is `cdr`.
pub(super) fn effective_format(serialization_format: &str) -> &str {
    if serialization_format.is_empty() {
        "cdr"
    } else {
        serialization_format
    }
}

/// The name of an MCAP channel's encoding, to compare with a `serialization_format`.
pub(super) fn encoding_name(e: Encoding) -> &'static str {
    match e {
        Encoding::Cdr => "cdr",
        Encoding::Ros1 => "ros1",
        Encoding::Raw => "raw",
        Encoding::Other => "(not cdr or ros1)",
    }
}

/// `a`, `a and b`, `a, b and c`; more than `MAX` items end in `and N more`.
pub(super) fn join_places(places: &[String]) -> String {
    const MAX: usize = 3;
    let mut shown: Vec<String> = places.iter().take(MAX).cloned().collect();
    if places.len() > MAX {
        shown.push(format!("{} more", places.len() - MAX));
    }
    match shown.len() {
        0 => String::new(),
        1 => shown.remove(0),
        n => format!("{} and {}", shown[..n - 1].join(", "), shown[n - 1]),
    }
}
