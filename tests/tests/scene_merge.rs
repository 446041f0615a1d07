//! The scene joins the recording: `add_scene` copies the geometry's scene MCAP into run.mcap
//! record by record when the two files' ids are apart (as the geometry node writes them), and
//! message by message when they are not. Either way the joined file holds the recording's messages
//! unchanged and then the scene's, and the `mcap` crate's linear and indexed readers (an
//! implementation independent of the splice) read every message where the indexes say it is.

#![allow(clippy::unwrap_used)] // a test: panics are failures

use launch::recording::{Recording, add_scene};
use std::collections::BTreeMap;
use std::path::Path;

/// Every message of an MCAP file in file order: topic, sequence, log time, data (the linear
/// reader, chunk CRCs checked).
fn messages(path: &Path) -> Vec<(String, u32, u64, Vec<u8>)> {
    let bytes = std::fs::read(path).unwrap();
    mcap::MessageStream::new(&bytes)
        .unwrap()
        .map(|m| {
            let m = m.unwrap();
            (
                m.channel.topic.clone(),
                m.sequence,
                m.log_time,
                m.data.into_owned(),
            )
        })
        .collect()
}

/// Reads every message through the summary's chunk indexes and message indexes, and checks the
/// statistics and metadata indexes against it. Returns the messages per topic.
fn read_indexed(path: &Path) -> BTreeMap<String, u64> {
    let bytes = std::fs::read(path).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    let stats = summary.stats.clone().unwrap();
    let mut per_topic = BTreeMap::new();
    let mut per_channel = BTreeMap::new();
    let mut total = 0u64;
    for index in &summary.chunk_indexes {
        let streamed: Vec<_> = summary
            .stream_chunk(&bytes, index)
            .unwrap()
            .map(|m| m.unwrap())
            .collect();
        let indexes = summary.read_message_indexes(&bytes, index).unwrap();
        let indexed: usize = indexes.values().map(Vec::len).sum();
        assert_eq!(
            indexed,
            streamed.len(),
            "chunk at {}",
            index.chunk_start_offset
        );
        for (channel, entries) in &indexes {
            for e in entries {
                let m = summary.seek_message(&bytes, index, e).unwrap();
                assert_eq!(m.channel.topic, channel.topic);
                assert_eq!(m.log_time, e.log_time);
                assert!((index.message_start_time..=index.message_end_time).contains(&m.log_time));
            }
        }
        for m in &streamed {
            *per_topic.entry(m.channel.topic.clone()).or_insert(0u64) += 1;
            *per_channel.entry(m.channel.id).or_insert(0u64) += 1;
        }
        total += streamed.len() as u64;
    }
    assert_eq!(stats.message_count, total);
    assert_eq!(stats.chunk_count as usize, summary.chunk_indexes.len());
    assert_eq!(stats.channel_message_counts, per_channel);
    assert_eq!(stats.channel_count as usize, summary.channels.len());
    assert_eq!(stats.schema_count as usize, summary.schemas.len());
    assert_eq!(
        stats.metadata_count as usize,
        summary.metadata_indexes.len()
    );
    for index in &summary.metadata_indexes {
        let m = mcap::read::metadata(&bytes, index).unwrap();
        assert_eq!(m.name, index.name);
    }
    per_topic
}

/// Temporary files (`.NAME.PID.*`) left in `dir`.
fn temporaries(dir: &Path) -> Vec<String> {
    std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with('.'))
        .collect()
}

#[test]
fn the_scene_joins_the_recording_with_every_message_where_the_indexes_say() {
    let dir = testkit::harness::temp_dir("scene-merge");
    let _cleanup = testkit::harness::Cleanup::folder(dir.clone());
    const FRAMES: u64 = 40;
    let (spliced, reencoded, again) = (
        dir.join("spliced.mcap"),
        dir.join("reencoded.mcap"),
        dir.join("again.mcap"),
    );
    for rec in [&spliced, &reencoded, &again] {
        testkit::synthetic::write(rec, (6, 6, 2), (FRAMES - 1) * 21);
    }
    let (scene, numbered) = (dir.join("scene.mcap"), dir.join("numbered.mcap"));
    testkit::scene::write(&scene, FRAMES, Some(common::SCENE_MCAP_ID_BASE), 20_000);
    testkit::scene::write(&numbered, FRAMES, None, 20_000);
    let recorded = messages(&spliced);
    let scene_messages = messages(&scene);
    assert_eq!(scene_messages, messages(&numbered));
    let before = std::fs::read(&spliced).unwrap();
    // What a replay reads: the recording's own samples, from memory or from the file again.
    let replayed = |path: &std::path::Path, budget| -> Vec<String> {
        Recording::open_with_budget(path, budget)
            .unwrap()
            .samples()
            .map(|s| format!("{:?}", s.unwrap()))
            .collect()
    };
    let samples = replayed(&spliced, u64::MAX);
    // Every frame's positions, and the split batches.
    assert!(samples.len() as u64 > FRAMES, "{}", samples.len());

    assert_eq!(add_scene(&spliced, &scene).unwrap(), 2 * FRAMES);
    assert_eq!(add_scene(&reencoded, &numbered).unwrap(), 2 * FRAMES);
    assert_eq!(add_scene(&again, &scene).unwrap(), 2 * FRAMES);
    assert!(temporaries(&dir).is_empty(), "{:?}", temporaries(&dir));

    // Spliced: the recording's bytes come first, unchanged; and the same inputs, the same bytes.
    let joined = std::fs::read(&spliced).unwrap();
    let summary_start = before.len() - (8 + 29 + 8);
    let data_end = u64::from_le_bytes(before[summary_start + 9..][..8].try_into().unwrap());
    assert_eq!(
        joined[..data_end as usize - 13],
        before[..data_end as usize - 13]
    );
    assert_eq!(joined, std::fs::read(&again).unwrap());

    // Both ways: the recording's messages, then the scene's, each unchanged.
    let expected: Vec<_> = recorded.iter().chain(&scene_messages).cloned().collect();
    assert_eq!(messages(&spliced), expected);
    assert_eq!(messages(&reencoded), expected);
    for path in [&spliced, &reencoded] {
        let per_topic = read_indexed(path);
        assert_eq!(per_topic["/fracture/scene"], FRAMES);
        assert_eq!(per_topic["/fracture/frame"], FRAMES);
        // The full verification of a recording (data and summary CRCs, every message) passes,
        // and lists the scene's channels beside the recording's.
        let r = Recording::open(path).unwrap();
        let scene_channel = r
            .channels
            .iter()
            .find(|c| c.topic == "/fracture/scene")
            .unwrap();
        assert_eq!(scene_channel.messages, FRAMES);
        assert_eq!(scene_channel.schema, "foxglove.SceneUpdate");
        // A replay stops before the scene's chunks (it never decompresses them) and reads the
        // same samples as before the merge.
        assert_eq!(replayed(path, u64::MAX), samples);
        assert_eq!(replayed(path, 0), samples);
    }
}

#[test]
fn a_damaged_scene_is_refused_and_the_recording_kept() {
    let dir = testkit::harness::temp_dir("scene-merge-damaged");
    let _cleanup = testkit::harness::Cleanup::folder(dir.clone());
    let rec = dir.join("run.mcap");
    testkit::synthetic::write(&rec, (4, 4, 2), 10 * 21);
    let before = std::fs::read(&rec).unwrap();
    let scene = dir.join("scene.mcap");
    testkit::scene::write(&scene, 10, Some(common::SCENE_MCAP_ID_BASE), 20_000);
    let mut bytes = std::fs::read(&scene).unwrap();
    let middle = bytes.len() / 3;
    bytes[middle] ^= 0x10;
    std::fs::write(&scene, &bytes).unwrap();

    let e = add_scene(&rec, &scene).unwrap_err().to_string();
    assert!(
        e.contains("scene.mcap") && e.contains("data section CRC"),
        "{e}"
    );
    assert_eq!(
        std::fs::read(&rec).unwrap(),
        before,
        "the recording changed"
    );
    assert!(temporaries(&dir).is_empty(), "{:?}", temporaries(&dir));

    // A scene that would shadow the recording's own channels is refused too.
    let shadow = dir.join("shadow.mcap");
    testkit::synthetic::write(&shadow, (4, 4, 2), 21);
    let e = add_scene(&rec, &shadow).unwrap_err().to_string();
    assert!(e.contains("shadow") && e.contains("/fracture/"), "{e}");
    assert_eq!(
        std::fs::read(&rec).unwrap(),
        before,
        "the recording changed"
    );
}

#[test]
fn a_scene_with_messages_outside_chunks_is_joined_into_chunks() {
    // Copied as they are, such messages would be invisible to an indexed reader of the joined
    // file (it finds messages through the chunk indexes): they are re-encoded instead.
    let dir = testkit::harness::temp_dir("scene-merge-unchunked");
    let _cleanup = testkit::harness::Cleanup::folder(dir.clone());
    let rec = dir.join("run.mcap");
    testkit::synthetic::write(&rec, (4, 4, 2), 4 * 21);
    let scene = dir.join("scene.mcap");
    let file = std::io::BufWriter::new(std::fs::File::create(&scene).unwrap());
    let mut w = mcap::WriteOptions::new()
        .use_chunks(false)
        .create(file)
        .unwrap();
    let id = common::SCENE_MCAP_ID_BASE;
    let schema = w
        .add_schema_with_id(id, "foxglove.SceneUpdate", "protobuf", b"synthetic")
        .unwrap();
    let channel = w
        .add_channel_with_id(id, schema, "/fracture/scene", "protobuf", &BTreeMap::new())
        .unwrap();
    for f in 0..3u64 {
        let header = mcap::records::MessageHeader {
            channel_id: channel,
            sequence: f as u32,
            log_time: f * 20_000_000,
            publish_time: f * 20_000_000,
        };
        w.write_to_known_channel(&header, &[f as u8; 100]).unwrap();
    }
    w.finish().unwrap();
    drop(w);
    assert_eq!(add_scene(&rec, &scene).unwrap(), 3);
    assert_eq!(read_indexed(&rec)["/fracture/scene"], 3);
    Recording::open(&rec).unwrap();
}
