//! [`add_scene`]: the geometry node's scene joined to a finished recording, so one file holds the
//! run and its scene.

use super::error::RecordingError;
use super::reader::Recording;
use super::splice;
use super::writer::RecordingWriter;
use std::path::Path;

/// Adds every channel of `scene` (the geometry node's Foxglove MCAP) to the finished recording
/// `recording`, so one file holds the run and its scene. The recording's own messages and manifest
/// stay unchanged, and the file is replaced only once the new one is complete. Returns the number
/// of scene messages added.
///
/// When the two files' schema and channel ids are apart (the geometry node's are), their records
/// are joined as they are ([`splice`]: a copy of the bytes, both files' CRCs checked).
/// Otherwise every message is decoded, checked and encoded again.
pub fn add_scene(recording: &Path, scene: &Path) -> Result<u64, RecordingError> {
    if let Some(added) = splice::splice(recording, scene)? {
        return Ok(added);
    }
    let mut writer = RecordingWriter::create(recording)?;
    // Verified in full and copied in the same pass (each chunk decompressed once), streamed, not
    // kept in memory. A check that fails drops the writer, which removes its file.
    let manifest = Recording::verify(recording, 0, &mut |item| {
        writer.raw(item.kind, item.log_time, &item.data)
    })?
    .manifest;
    let added = writer.append_foreign(scene)?;
    writer.finish(&manifest)?;
    Ok(added)
}
