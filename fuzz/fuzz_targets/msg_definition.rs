//! Message definition parsers on arbitrary UTF-8: the first line is the main type name, the
//! rest the definition text, tried as ROS1 `.msg`, ROS2 `.msg` and ROS2 IDL. Whatever parses
//! is then hashed, compiled into codecs for both encodings, run once, and checked for a fast
//! path, since those walk the parsed schemas in ways the parser alone does not.
#![no_main]

use std::hint::black_box;

use libfuzzer_sys::fuzz_target;
use ugv_formats::msg::{ros1_md5sum, MessageCodec, Registry, TypedKind};
use ugv_formats::{Connection, DefinitionFormat, Encoding};

const FORMATS: [DefinitionFormat; 3] = [
    DefinitionFormat::Ros1Msg,
    DefinitionFormat::Ros2Msg,
    DefinitionFormat::Ros2Idl,
];

fuzz_target!(|data: &[u8]| {
    let Ok(input) = std::str::from_utf8(data) else {
        return;
    };
    let (msg_type, text) = input.split_once('\n').unwrap_or((input, ""));
    for format in FORMATS {
        let Ok(registry) = Registry::parse(msg_type, text, format) else {
            continue;
        };
        assert!(
            registry.get(registry.main_type()).is_some(),
            "a parsed registry must hold its main type"
        );
        for schema in registry.schemas() {
            black_box((schema.fields.len(), schema.constants.len()));
        }
        let _ = black_box(ros1_md5sum(&registry, None));
        for encoding in [Encoding::Ros1, Encoding::Cdr] {
            if let Ok(codec) = MessageCodec::from_definition(msg_type, encoding, text, format) {
                // The input itself is as good a payload as any: mostly a decode error.
                let _ = black_box(codec.decode(data));
            }
            let conn = Connection {
                id: 0,
                topic: "/fuzz".into(),
                msg_type: msg_type.into(),
                encoding,
                definition: text.into(),
                definition_format: format,
                md5sum: None,
            };
            black_box(TypedKind::of(&conn));
        }
    }
});
