//! A drive as the command line names it.

use std::path::PathBuf;

/// A drive on the command line: its store directory and optional route tag (`DIR@ROUTE`).
#[derive(Debug, Clone, PartialEq)]
pub struct DriveSpec {
    /// The drive store.
    pub dir: PathBuf,
    /// Route tag for `splits.by = "route"`.
    pub route: Option<String>,
}

impl DriveSpec {
    /// Parses `DIR` or `DIR@ROUTE`.
    pub fn parse(s: &str) -> Self {
        match s.rsplit_once('@') {
            Some((d, r)) if !r.is_empty() && !r.contains('/') => DriveSpec {
                dir: d.into(),
                route: Some(r.into()),
            },
            _ => DriveSpec {
                dir: s.into(),
                route: None,
            },
        }
    }
}

/// A drive's directory name as sample keys, unit ids and work-unit store names use it: ASCII
/// letters, digits, `_` and `-` kept, anything else `_` (WebDataset splits keys at the first
/// dot).
pub fn key_safe(name: &str) -> String {
    name.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '_' || c == '-' {
                c
            } else {
                '_'
            }
        })
        .collect()
}
