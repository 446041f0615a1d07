//! The live Foxglove view through real runs: a WebSocket client on loopback sees the advertised
//! channels, gets frames whose bytes are the scene MCAP's, never holds the run up when it does not
//! read, and finds the port free when the run ends, also after Ctrl-C.

#![allow(clippy::unwrap_used)] // tests: panics are failures
#![cfg(target_os = "linux")]

use std::collections::BTreeMap;
use std::path::Path;
use testkit::harness::*;
use testkit::viewer::*;
use tungstenite::Message;

/// The MCAP's messages of `topic`, by log time.
fn mcap_messages(path: &Path, topic: &str) -> BTreeMap<u64, Vec<u8>> {
    let bytes = std::fs::read(path).unwrap();
    mcap::MessageStream::new(&bytes)
        .unwrap()
        .map(Result::unwrap)
        .filter(|m| m.channel.topic == topic)
        .map(|m| (m.log_time, m.data.into_owned()))
        .collect()
}

fn port_is_free(port: u16) -> bool {
    std::net::TcpListener::bind(("127.0.0.1", port)).is_ok()
}

#[test]
fn a_viewer_gets_the_scene_mcap_bytes_of_every_frame_it_sees() {
    stage_bins();
    let dir = temp_dir("ws-view");
    let mut cleanup = Cleanup::folder(dir.clone());
    // Live, 2 s at the paced rate: time to connect and watch.
    let (file, out) = launch_file(&dir, 2100, "live");
    let mut run = launch(&file, &mut cleanup);
    let (mut ws, channels) = connect(run.port);
    assert_eq!(channels["/fracture/scene"].1, "protobuf");
    assert_eq!(channels["/fracture/scene"].2, "foxglove.SceneUpdate");
    assert_eq!(channels["/fracture/frame"].1, "json");
    assert_eq!(channels["/fracture/frame"].2, "fracture.Frame");
    subscribe(&mut ws, &channels);
    let mut scenes = BTreeMap::new();
    let mut frames = BTreeMap::new();
    // Until the server closes the connection at the end of the run.
    while let Ok(msg) = ws.read() {
        let Message::Binary(data) = msg else {
            continue;
        };
        assert_eq!(data[0], 1, "message data opcode");
        let sub = u32::from_le_bytes(data[1..5].try_into().unwrap());
        let time = u64::from_le_bytes(data[5..13].try_into().unwrap());
        let body = data[13..].to_vec();
        match sub {
            1 => scenes.insert(time, body),
            2 => frames.insert(time, body),
            other => panic!("subscription {other}"),
        };
    }
    let (code, lines) = run.wait();
    assert_eq!(code, Some(0), "{}", lines.join("\n"));
    assert!(port_is_free(run.port), "port {} still taken", run.port);
    assert!(scenes.len() >= 5, "{} scene messages", scenes.len());
    let mcap_scenes = mcap_messages(&out.join("scene.mcap"), "/fracture/scene");
    let mcap_frames = mcap_messages(&out.join("scene.mcap"), "/fracture/frame");
    for (time, bytes) in &scenes {
        assert_eq!(Some(bytes), mcap_scenes.get(time), "scene at {time} ns");
        let update =
            <foxglove::messages::SceneUpdate as prost::Message>::decode(&bytes[..]).unwrap();
        assert!(!update.entities.is_empty());
        assert_eq!(update.entities[0].frame_id, "world");
    }
    for (time, bytes) in &frames {
        let mut live: serde_json::Value = serde_json::from_slice(bytes).unwrap();
        let recorded: serde_json::Value = serde_json::from_slice(&mcap_frames[time]).unwrap();
        assert!(live["split_events"].is_u64(), "{live}");
        // The live copy adds the physics' pace; the rest is the recorded message.
        let map = live.as_object_mut().unwrap();
        if map.contains_key("steps_per_s") {
            assert!(map["steps_per_s"].as_f64().unwrap() > 0.0, "{live}");
            assert!(map["realtime_factor"].as_f64().unwrap() > 0.0, "{live}");
        }
        let map = live.as_object_mut().unwrap();
        map.remove("steps_per_s");
        map.remove("realtime_factor");
        assert_eq!(live, recorded);
    }
    let s = json(&out.join("summary.json"));
    assert_eq!(s["ws"], format!("127.0.0.1:{}", run.port), "{s:#}");
    let g = &s["nodes"]["geometry"]["summary"];
    assert_eq!(g["ws_clients_max"], 1, "{g:#}");
    assert_eq!(g["ws_frames_sent"], g["frames_built"], "{g:#}");
    drop(cleanup);
}

#[test]
fn a_viewer_that_never_reads_does_not_hold_the_run_up() {
    stage_bins();
    let dir = temp_dir("ws-stalled");
    let mut cleanup = Cleanup::folder(dir.clone());
    // Offline, so every frame step's frame is built and sent whatever the viewer does: the tear's
    // 151 frames are about 45 MB of scene, far more than the sockets' buffers hold (the viewer's
    // is 4 KiB), so the server's writes stall from the first frames on and it has to drop.
    let (file, out) = scenario_launch_file(&dir, "tear.toml", 3150, "offline");
    let mut run = launch(&file, &mut cleanup);
    let (mut ws, channels) = connect_with(run.port, Some(4096));
    subscribe(&mut ws, &channels);
    // Never read while the run goes on.
    let (code, lines) = run.wait();
    assert_eq!(code, Some(0), "{}", lines.join("\n"));
    let g = &json(&out.join("summary.json"))["nodes"]["geometry"]["summary"];
    assert_eq!(g["frames_built"], 151, "{g:#}");
    assert_eq!(g["ws_frames_sent"], 151, "{g:#}");
    assert_eq!(g["ws_clients_max"], 1, "{g:#}");
    assert!(port_is_free(run.port));
    drop(cleanup);
}

#[test]
fn two_runs_get_two_ports_and_ctrl_c_frees_the_port() {
    stage_bins();
    let dir = temp_dir("ws-two");
    let (mut c1, mut c2) = (
        Cleanup::folder(dir.join("a")),
        Cleanup::folder(dir.join("b")),
    );
    std::fs::create_dir_all(dir.join("a")).unwrap();
    std::fs::create_dir_all(dir.join("b")).unwrap();
    // Long live runs, stopped by SIGINT once both serve.
    let (f1, out1) = launch_file(&dir.join("a"), 1_000_000, "live");
    let (f2, _) = launch_file(&dir.join("b"), 1_000_000, "live");
    let mut a = launch(&f1, &mut c1);
    let mut b = launch(&f2, &mut c2);
    assert_ne!(a.port, b.port);
    for r in [&a, &b] {
        assert!(!port_is_free(r.port), "port {} not served", r.port);
        nix::sys::signal::kill(
            nix::unistd::Pid::from_raw(r.child.id() as i32),
            nix::sys::signal::Signal::SIGINT,
        )
        .unwrap();
    }
    for r in [&mut a, &mut b] {
        let (code, lines) = r.wait();
        assert_eq!(code, Some(130), "{}", lines.join("\n"));
        assert!(port_is_free(r.port), "port {} still taken", r.port);
    }
    let s = json(&out1.join("summary.json"));
    assert_eq!(s["status"], "interrupted");
    assert_eq!(s["ws"], format!("127.0.0.1:{}", a.port), "{s:#}");
    drop((c1, c2));
    let _ = std::fs::remove_dir_all(&dir);
}
