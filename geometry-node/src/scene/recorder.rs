//! [`SceneRecorder`]: the scene MCAP file of a run, its two channels and its closing metadata.

use super::channels::{
    CHUNK_SIZE, FRAME_SCHEMA, FRAME_SCHEMA_NAME, FRAME_TOPIC, FrameInfo, SCENE_METADATA,
    SCENE_TOPIC, SceneCompression, SceneError, frame_message, scene_schema, sim_time_ns,
};
use super::encoder::SceneEncoder;
use crate::mesh::Mesh;
use common::SCENE_MCAP_ID_BASE;
use std::collections::BTreeMap;
use std::io::{Seek, Write};

/// The MCAP recording of a run.
pub struct SceneRecorder<W: Write + Seek> {
    writer: mcap::Writer<W>,
    scene: u16,
    frame: u16,
    sequence: u32,
    first_ns: Option<u64>,
    last_ns: Option<u64>,
    encoder: SceneEncoder,
}

impl<W: Write + Seek> std::fmt::Debug for SceneRecorder<W> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SceneRecorder")
            .field("sequence", &self.sequence)
            .finish_non_exhaustive()
    }
}

impl<W: Write + Seek> SceneRecorder<W> {
    /// Starts a recording on `w`, its chunks compressed with `compression`. `library` is written
    /// into the header (pin it for identical bytes).
    pub fn new(w: W, library: &str, compression: SceneCompression) -> Result<Self, SceneError> {
        let (codec, level) = compression.codec();
        let mut writer = mcap::WriteOptions::new()
            .compression(Some(codec))
            .compression_level(level)
            .compression_threads(0)
            .chunk_size(Some(CHUNK_SIZE))
            .profile("")
            .library(library)
            .create(w)?;
        let schema = scene_schema()?;
        // Ids apart from a recording's, so `launch` joins this file to run.mcap as it is.
        let (first, second) = (SCENE_MCAP_ID_BASE, SCENE_MCAP_ID_BASE + 1);
        let scene_schema =
            writer.add_schema_with_id(first, &schema.name, &schema.encoding, &schema.data)?;
        let scene = writer.add_channel_with_id(
            first,
            scene_schema,
            SCENE_TOPIC,
            "protobuf",
            &BTreeMap::new(),
        )?;
        let frame_schema = writer.add_schema_with_id(
            second,
            FRAME_SCHEMA_NAME,
            "jsonschema",
            FRAME_SCHEMA.as_bytes(),
        )?;
        let frame = writer.add_channel_with_id(
            second,
            frame_schema,
            FRAME_TOPIC,
            "json",
            &BTreeMap::new(),
        )?;
        Ok(Self {
            writer,
            scene,
            frame,
            sequence: 0,
            first_ns: None,
            last_ns: None,
            encoder: SceneEncoder::default(),
        })
    }

    /// Number of frames recorded.
    pub fn frames(&self) -> u32 {
        self.sequence
    }

    /// Encodes and records one frame: its scene update and its statistics.
    pub fn record(
        &mut self,
        mesh: &Mesh,
        info: &FrameInfo,
        view: &str,
        digest: &str,
    ) -> Result<(), SceneError> {
        let time_ns = sim_time_ns(info.sim_time);
        let frame = frame_message(mesh, info, view, digest, None)?;
        let mut encoder = core::mem::take(&mut self.encoder);
        let written = encoder
            .encode(mesh, time_ns)
            .and_then(|scene| self.write(time_ns, scene, &frame));
        self.encoder = encoder;
        written
    }

    /// Records one frame's messages, made by a [`SceneEncoder`] and [`frame_message`] (without
    /// pace); log time `time_ns`.
    pub fn write(&mut self, time_ns: u64, scene: &[u8], frame: &[u8]) -> Result<(), SceneError> {
        if let Some(previous_ns) = self.last_ns
            && time_ns < previous_ns
        {
            return Err(SceneError::TimeWentBack {
                time_ns,
                previous_ns,
            });
        }
        let header = mcap::records::MessageHeader {
            channel_id: self.scene,
            sequence: self.sequence,
            log_time: time_ns,
            publish_time: time_ns,
        };
        self.writer.write_to_known_channel(&header, scene)?;
        let header = mcap::records::MessageHeader {
            channel_id: self.frame,
            ..header
        };
        self.writer.write_to_known_channel(&header, frame)?;
        self.sequence += 1;
        self.first_ns.get_or_insert(time_ns);
        self.last_ns = Some(time_ns);
        Ok(())
    }

    /// Writes the [`SCENE_METADATA`] record (`complete`: the run reached its end of run, so the
    /// scene holds every frame it was to have; `frames`; `first_time_ns` and `last_time_ns`), the summary and indexes,
    /// and returns the underlying writer.
    pub fn finish(mut self, complete: bool) -> Result<W, SceneError> {
        let metadata = BTreeMap::from([
            ("complete".to_owned(), complete.to_string()),
            ("frames".to_owned(), self.sequence.to_string()),
            (
                "first_time_ns".to_owned(),
                self.first_ns
                    .map_or_else(|| "none".to_owned(), |t| t.to_string()),
            ),
            (
                "last_time_ns".to_owned(),
                self.last_ns
                    .map_or_else(|| "none".to_owned(), |t| t.to_string()),
            ),
        ]);
        self.writer.write_metadata(&mcap::records::Metadata {
            name: SCENE_METADATA.to_owned(),
            metadata,
        })?;
        self.writer.finish()?;
        Ok(self.writer.into_inner())
    }
}
