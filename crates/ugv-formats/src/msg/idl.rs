//! ROS2 IDL definitions (placeholder).

use std::collections::BTreeMap;

use super::definition::{definition_error, Schema};
use crate::error::Result;

pub(crate) fn parse_idl(main: &str, _text: &str) -> Result<BTreeMap<String, Schema>> {
    Err(definition_error(
        main,
        "ros2idl definitions are not supported yet",
    ))
}
