//! [`RecordSummary`]: what the recorder did, as its `--summary` JSON.

use crate::recording::{KINDS, Kind};
use std::path::PathBuf;

/// What the recorder did (its `--summary` JSON).
#[derive(Debug, Clone, PartialEq)]
pub struct RecordSummary {
    /// The recording.
    pub path: PathBuf,
    /// Its size, bytes.
    pub file_bytes: u64,
    /// Messages per channel ([`Kind::ALL`] order).
    pub messages: [u64; KINDS],
    /// Uncompressed message bytes per channel.
    pub message_bytes: [u64; KINDS],
    /// Evolution samples stored in per-union form (the others per mass, as sent).
    pub evolution_per_union: u64,
    /// Frame steps recorded.
    pub frames: u64,
    /// Frame steps not seen.
    pub frames_missed: u64,
    /// Split events recorded.
    pub split_events: u64,
    /// The producer's end of run was recorded.
    pub complete: bool,
    /// Stopped by SIGINT/SIGTERM.
    pub interrupted: bool,
    /// Step the recording starts at (0, or later for a resumed recording: the recorder joined late).
    pub first_step: u64,
    /// Wall time, seconds.
    pub wall_seconds: f64,
}

impl RecordSummary {
    /// The summary as JSON.
    pub fn to_json(&self) -> serde_json::Value {
        let per = |v: [u64; KINDS]| {
            let mut m = serde_json::Map::new();
            for k in Kind::ALL {
                m.insert(k.topic().to_owned(), v[k as usize].into());
            }
            serde_json::Value::Object(m)
        };
        serde_json::json!({
            "node": "recorder",
            "cpu_seconds": common::summary::cpu_seconds(),
            "path": self.path.display().to_string(),
            "file_bytes": self.file_bytes,
            "messages": per(self.messages),
            "message_bytes": per(self.message_bytes),
            "evolution_per_union": self.evolution_per_union,
            "frames": self.frames,
            "frames_missed": self.frames_missed,
            "split_events": self.split_events,
            "complete": self.complete,
            "interrupted": self.interrupted,
            "first_step": self.first_step,
            "wall_seconds": self.wall_seconds,
        })
    }
}
