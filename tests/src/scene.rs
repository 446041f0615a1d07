//! A scene MCAP as a frame consumer writes one, for the tests of joining it to a recording.

use std::collections::BTreeMap;
use std::path::Path;

/// Writes `frames` frames of a scene MCAP: per frame a `/fracture/scene` message of `bytes` bytes
/// and a `/fracture/frame` message of a sixteenth of that, incompressible; then a metadata record.
/// Schema and channel ids from `base` (as the geometry node numbers them,
/// [`common::SCENE_MCAP_ID_BASE`]), or numbered by the `mcap` writer (from 1 and 0, as a
/// recording's are) when `base` is `None`.
pub fn write(path: &Path, frames: u64, base: Option<u16>, bytes: usize) {
    let file = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
    let mut w = mcap::WriteOptions::new()
        .compression(Some(mcap::Compression::Zstd))
        .chunk_size(Some(1 << 20))
        .create(file)
        .unwrap();
    let mut channels = Vec::new();
    for (i, (topic, schema)) in [
        ("/fracture/scene", "foxglove.SceneUpdate"),
        ("/fracture/frame", "fracture.Frame"),
    ]
    .into_iter()
    .enumerate()
    {
        let channel = match base {
            Some(base) => {
                let id = base + i as u16;
                let s = w
                    .add_schema_with_id(id, schema, "protobuf", b"synthetic")
                    .unwrap();
                w.add_channel_with_id(id, s, topic, "protobuf", &BTreeMap::new())
                    .unwrap()
            }
            None => {
                let s = w.add_schema(schema, "protobuf", b"synthetic").unwrap();
                w.add_channel(s, topic, "protobuf", &BTreeMap::new())
                    .unwrap()
            }
        };
        channels.push((channel, if i == 0 { bytes } else { bytes / 16 }));
    }
    let mut rng = common::random::SplitMix64::new(7);
    let mut data = vec![0u8; bytes];
    for f in 0..frames {
        for &(channel, len) in &channels {
            for b in data[..len].chunks_mut(8) {
                b.copy_from_slice(&rng.next().to_le_bytes()[..b.len()]);
            }
            let header = mcap::records::MessageHeader {
                channel_id: channel,
                sequence: f as u32,
                log_time: f * 20_000_000,
                publish_time: f * 20_000_000,
            };
            w.write_to_known_channel(&header, &data[..len]).unwrap();
        }
    }
    w.write_metadata(&mcap::records::Metadata {
        name: "fracture-scene".to_owned(),
        metadata: BTreeMap::from([("complete".to_owned(), "true".to_owned())]),
    })
    .unwrap();
    w.finish().unwrap();
}
