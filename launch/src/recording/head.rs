//! What a recording's bytes say without decoding a chunk ([`Head`]), and [`Checked`], the check
//! `launch replay` makes before it starts the nodes.

use super::error::RecordingError;
use super::manifest::{MANIFEST, Manifest};
use super::sections::{Sections, read_metadata, read_summary};
use common::payload::CONTRACT_VERSION;
use std::path::{Path, PathBuf};

/// What a recording's bytes say without decoding a chunk: the file, its length, the summary
/// section and the manifest, with the magic, footer, data-end record, both CRCs (every byte of the
/// file) and the contract version checked.
pub(super) struct Head {
    /// The file, open.
    pub(super) file: std::fs::File,
    /// Its length, bytes.
    pub(super) len: u64,
    /// Its summary section.
    pub(super) summary: mcap::Summary,
    /// Its manifest, parsed.
    pub(super) manifest: Manifest,
}

impl Head {
    pub(super) fn read(path: &Path) -> Result<Self, RecordingError> {
        let bad = |what: String| RecordingError::new(path, what);
        let (mut file, len, sections) = Sections::open(path)?;
        sections.check_data_crc(&mut file, path)?;
        let summary = read_summary(&mut file, len)
            .map_err(|e| bad(format!("corrupt summary section: {e}")))?
            .ok_or_else(|| bad("no summary section: expected a finished recording".to_owned()))?;
        let manifest = summary
            .metadata_indexes
            .iter()
            .find(|m| m.name == MANIFEST)
            .ok_or_else(|| {
                bad(format!(
                    "no `{MANIFEST}` metadata: not a recording made by `launch record`"
                ))
            })
            .and_then(|index| {
                read_metadata(&mut file, len, index)
                    .map_err(|e| bad(format!("corrupt manifest: {e}")))
            })?;
        let manifest = Manifest::from_map(&manifest.metadata).map_err(bad)?;
        if manifest.contract_version != CONTRACT_VERSION {
            return Err(bad(format!(
                "recorded with stream contract version {}, this build speaks {CONTRACT_VERSION}",
                manifest.contract_version
            )));
        }
        Ok(Self {
            file,
            len,
            summary,
            manifest,
        })
    }
}

/// A recording checked byte for byte but not decoded ([`Checked::open`]): what `launch replay`
/// needs before it starts the nodes. The replay node then verifies it in full as it loads it, so
/// the chunks are decompressed once.
#[derive(Debug, Clone)]
pub struct Checked {
    /// The file.
    pub path: PathBuf,
    /// The manifest.
    pub manifest: Manifest,
    /// Log time of the first and last message, ns (from the summary's statistics).
    pub time_range: (u64, u64),
}

impl Checked {
    /// Checks the magic, footer and summary, the data and summary CRCs over every byte, and the
    /// manifest and contract version, as [`Recording::open`] does, without decompressing a chunk
    /// (a CRC pass over the file). What only decoding shows (a file whose bytes are intact but
    /// whose messages break the format) the full verification reports.
    pub fn open(path: &Path) -> Result<Self, RecordingError> {
        let head = Head::read(path)?;
        let time_range = head
            .summary
            .stats
            .as_ref()
            .filter(|s| s.message_count > 0)
            .map_or((0, 0), |s| (s.message_start_time, s.message_end_time));
        Ok(Self {
            path: path.to_path_buf(),
            manifest: head.manifest,
            time_range,
        })
    }

    /// Simulated seconds from the first message to the last.
    pub fn duration_seconds(&self) -> f64 {
        (self.time_range.1 - self.time_range.0) as f64 * 1e-9
    }
}
