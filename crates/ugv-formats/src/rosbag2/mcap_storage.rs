//! MCAP storage files: read with [`McapFile`], their channels registered in the bag's
//! connection table, their messages delivered under the bag's connection ids.

use std::borrow::Cow;
use std::ops::ControlFlow;

use super::compression::{BadFrames, MessageZstd};
use super::connections::{encoding_name, Declared, FileTopic, Merger};
use super::Part;
use crate::error::Result;
use crate::mcapfile::McapFile;
use crate::reader::{LogReader, Sink};
use crate::types::{Connection, Filter, Message, ReadReport};

pub(super) fn mcap_part(file: McapFile, merger: &mut Merger) -> Part {
    let map = file
        .connections()
        .iter()
        .map(|c| {
            merger.add(FileTopic {
                topic: c.topic.clone(),
                msg_type: c.msg_type.clone(),
                encoding: c.encoding,
                definition: c.definition.clone(),
                definition_format: c.definition_format,
                declared: Some(Declared {
                    format: encoding_name(c.encoding).to_string(),
                    place: format!(
                        "the MCAP channel in {}",
                        crate::reader::first_path(file.paths()).display()
                    ),
                }),
            })
        })
        .collect();
    Part::Mcap {
        file: Box::new(file),
        map,
    }
}

/// Reads one MCAP storage file: messages go to `sink` under the bag's connection ids
/// (`map`), each payload decompressed first under `compression_mode: MESSAGE`. `Break` when
/// the sink stopped the read.
pub(super) fn read_mcap_part(
    file: &mut McapFile,
    map: &[u32],
    conns: &[Connection],
    filter: &Filter,
    sink: &mut Sink<'_>,
    report: &mut ReadReport,
    unzstd: &mut Option<MessageZstd>,
) -> Result<ControlFlow<()>> {
    let mut broke = false;
    let mut bad = BadFrames::default();
    let z = unzstd;
    let r = file.read(filter, &mut |m: Message<'_>| {
        let connection = map[m.connection as usize];
        let flow = match z.as_mut() {
            None => sink(Message { connection, ..m }),
            Some(z) => match z.decompress(&m.data) {
                Ok(d) => sink(Message {
                    connection,
                    log_time_ns: m.log_time_ns,
                    data: Cow::Borrowed(d),
                }),
                Err(e) => {
                    bad.note(
                        || {
                            format!(
                                "message at log time {} ns (topic `{}`)",
                                m.log_time_ns, conns[connection as usize].topic
                            )
                        },
                        e,
                    );
                    return ControlFlow::Continue(());
                }
            },
        };
        broke |= flow.is_break();
        flow
    })?;
    bad.report(crate::reader::first_path(file.paths()), report);
    // Skipped frames were counted by the MCAP reader as delivered.
    report.messages += r.messages.saturating_sub(bad.count);
    report.scanned |= r.scanned;
    report.damage.extend(r.damage);
    report.repaired.extend(r.repaired);
    for (k, v) in r.skipped {
        *report.skipped.entry(k).or_insert(0) += v;
    }
    Ok(if broke {
        ControlFlow::Break(())
    } else {
        ControlFlow::Continue(())
    })
}
