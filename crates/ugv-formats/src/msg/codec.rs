//! [`MessageCodec`]: everything needed to decode one connection's messages, built once.

use super::builtin::{builtin_definition, ROS1_HEADER};
use super::decode::Plan;
use super::definition::{definition_error, normalize_type_name, parse_msg_body, Registry};
use super::value::Value;
use crate::error::Result;
use crate::types::{Connection, DefinitionFormat, Encoding};

/// A compiled decoder for one message type and encoding.
#[derive(Debug, Clone)]
pub struct MessageCodec {
    msg_type: String,
    encoding: Encoding,
    registry: Registry,
    plan: Plan,
    builtin: bool,
}

impl MessageCodec {
    /// The codec for a connection: its own definition when it carries one, else the
    /// built-in definition of its type.
    pub fn new(conn: &Connection) -> Result<MessageCodec> {
        let carries =
            conn.definition_format != DefinitionFormat::None && !conn.definition.trim().is_empty();
        if carries {
            return Self::from_definition(
                &conn.msg_type,
                conn.encoding,
                &conn.definition,
                conn.definition_format,
            );
        }
        match Self::builtin(&conn.msg_type, conn.encoding) {
            // An empty ROS1/ROS2 text is a valid definition of a message without fields
            // (std_msgs/Empty), for types not built in.
            Err(_) if conn.definition_format != DefinitionFormat::None => {
                Self::from_definition(&conn.msg_type, conn.encoding, "", conn.definition_format)
            }
            other => other,
        }
    }

    /// The codec for `msg_type` from definition text in `format`.
    pub fn from_definition(
        msg_type: &str,
        encoding: Encoding,
        definition: &str,
        format: DefinitionFormat,
    ) -> Result<MessageCodec> {
        let registry = Registry::parse(msg_type, definition, format)?;
        Self::from_registry(registry, encoding, false)
    }

    /// The codec for `msg_type` from the built-in definitions; for ROS1 serialization the
    /// ROS1 `std_msgs/Header` (with `seq`) replaces the ROS2 one.
    pub fn builtin(msg_type: &str, encoding: Encoding) -> Result<MessageCodec> {
        let name = normalize_type_name(msg_type);
        let text = builtin_definition(&name).ok_or_else(|| {
            definition_error(
                &name,
                "the log carries no definition and there is no built-in one for this type",
            )
        })?;
        let mut registry = Registry::parse(&name, &text, DefinitionFormat::Ros2Msg)?;
        if encoding == Encoding::Ros1 && registry.get("std_msgs/Header").is_some() {
            registry.replace(parse_msg_body("std_msgs/Header", ROS1_HEADER)?);
        }
        Self::from_registry(registry, encoding, true)
    }

    fn from_registry(
        registry: Registry,
        encoding: Encoding,
        builtin: bool,
    ) -> Result<MessageCodec> {
        let msg_type = registry.main_type().to_string();
        let plan = Plan::compile(&registry, &msg_type, encoding)?;
        Ok(MessageCodec {
            msg_type,
            encoding,
            registry,
            plan,
            builtin,
        })
    }

    /// Decodes one message into a value tree. Trailing bytes after the last field are
    /// ignored (CDR writers may pad to 4 or 8).
    pub fn decode(&self, data: &[u8]) -> Result<Value> {
        self.plan
            .decode(data)
            .map_err(|f| f.into_error(&self.msg_type))
    }

    /// Normalised `pkg/Type` name of the main type.
    pub fn msg_type(&self) -> &str {
        &self.msg_type
    }

    /// The payload encoding this codec reads.
    pub fn encoding(&self) -> Encoding {
        self.encoding
    }

    /// The parsed definitions.
    pub fn registry(&self) -> &Registry {
        &self.registry
    }

    /// True when the definition came from the built-in table rather than the log.
    pub fn uses_builtin(&self) -> bool {
        self.builtin
    }
}
