//! A Foxglove WebSocket viewer for the live-view tests and bench: launch files with the view on,
//! a launcher whose live view URL is read from its lines, and a client on loopback.

use crate::harness::{Cleanup, scenarios};
use crate::script::spawn_run;
use std::collections::BTreeMap;
use std::net::TcpStream;
use std::path::{Path, PathBuf};
use std::process::Child;
use std::time::{Duration, Instant};
use tungstenite::Message;
use tungstenite::client::IntoClientRequest as _;

/// A launch file for `steps` steps of the small scenario with the live view on port 0.
pub fn launch_file(dir: &Path, steps: u64, mode: &str) -> (PathBuf, PathBuf) {
    scenario_launch_file(dir, "small.toml", steps, mode)
}

pub fn scenario_launch_file(
    dir: &Path,
    scenario: &str,
    steps: u64,
    mode: &str,
) -> (PathBuf, PathBuf) {
    let (file, out) = (dir.join("view.toml"), dir.join("out"));
    std::fs::write(
        &file,
        format!(
            "[run]\nscenario = {:?}\nsteps = {steps}\nmode = \"{mode}\"\nout = {:?}\nready_timeout_s = 60.0\n\n[physics]\nbin = \"physics-node\"\n\n[topology]\nbin = \"topology-node\"\n\n[geometry]\nbin = \"geometry-node\"\nargs = [\"--png-every\", \"0\", \"--mcap\", \"scene.mcap\"]\n\n[view]\nws = \"127.0.0.1:0\"\n",
            scenarios().join(scenario).canonicalize().unwrap(),
            out,
        ),
    )
    .unwrap();
    (file, out)
}

/// A launcher started on `file`, its run id and live view URL read from its first lines; the rest
/// of what it says is collected on a thread.
#[derive(Debug)]
pub struct Launched {
    /// The launcher.
    pub child: Child,
    /// The live view's port.
    pub port: u16,
    lines: Option<std::thread::JoinHandle<Vec<String>>>,
}

pub fn launch(file: &Path, cleanup: &mut Cleanup) -> Launched {
    let (child, mut lines, run) = spawn_run(file);
    cleanup.run = Some(run);
    cleanup.pids.push(child.id());
    let mut seen = Vec::new();
    let port = loop {
        let line = lines
            .next()
            .unwrap_or_else(|| panic!("no live view line in {seen:#?}"))
            .unwrap();
        if let Some(i) = line.find("live view on ws://127.0.0.1:") {
            let rest = &line[i + "live view on ws://127.0.0.1:".len()..];
            let digits: String = rest.chars().take_while(char::is_ascii_digit).collect();
            break digits.parse::<u16>().unwrap();
        }
        seen.push(line);
    };
    let lines = std::thread::spawn(move || lines.map_while(Result::ok).collect());
    Launched {
        child,
        port,
        lines: Some(lines),
    }
}

impl Launched {
    /// Waits for the launcher; its exit code and what it said.
    pub fn wait(&mut self) -> (Option<i32>, Vec<String>) {
        let status = self.child.wait().unwrap();
        let lines = self.lines.take().unwrap().join().unwrap();
        (status.code(), lines)
    }
}

pub type Client = tungstenite::WebSocket<tungstenite::stream::MaybeTlsStream<TcpStream>>;

pub type Channels = BTreeMap<String, (u64, String, String)>;

/// Connects offering the SDK's subprotocol; returns the socket and the advertised channels by
/// topic (id, encoding, schema name).
pub fn connect(port: u16) -> (Client, Channels) {
    connect_with(port, None)
}

/// As [`connect`]; `receive_buffer` shrinks the socket's kernel receive buffer first.
pub fn connect_with(port: u16, receive_buffer: Option<usize>) -> (Client, Channels) {
    let mut request = format!("ws://127.0.0.1:{port}")
        .into_client_request()
        .unwrap();
    request
        .headers_mut()
        .insert("Sec-WebSocket-Protocol", "foxglove.sdk.v1".parse().unwrap());
    let stream = TcpStream::connect(("127.0.0.1", port)).unwrap();
    if let Some(bytes) = receive_buffer {
        nix::sys::socket::setsockopt(&stream, nix::sys::socket::sockopt::RcvBuf, &bytes).unwrap();
    }
    let (mut ws, response) =
        tungstenite::client(request, tungstenite::stream::MaybeTlsStream::Plain(stream)).unwrap();
    assert_eq!(
        response.headers()["Sec-WebSocket-Protocol"],
        "foxglove.sdk.v1"
    );
    let mut channels = BTreeMap::new();
    let deadline = Instant::now() + Duration::from_secs(10);
    while channels.len() < 2 {
        assert!(Instant::now() < deadline, "no advertisement: {channels:?}");
        let Message::Text(text) = ws.read().unwrap() else {
            continue;
        };
        let msg: serde_json::Value = serde_json::from_str(&text).unwrap();
        if msg["op"] == "advertise" {
            for c in msg["channels"].as_array().unwrap() {
                channels.insert(
                    c["topic"].as_str().unwrap().to_owned(),
                    (
                        c["id"].as_u64().unwrap(),
                        c["encoding"].as_str().unwrap().to_owned(),
                        c["schemaName"].as_str().unwrap().to_owned(),
                    ),
                );
            }
        }
    }
    (ws, channels)
}

pub fn subscribe(ws: &mut Client, channels: &Channels) {
    let subscriptions: Vec<_> = ["/fracture/scene", "/fracture/frame"]
        .iter()
        .enumerate()
        .map(|(i, t)| serde_json::json!({"id": i + 1, "channelId": channels[*t].0}))
        .collect();
    let text = serde_json::json!({"op": "subscribe", "subscriptions": subscriptions}).to_string();
    ws.send(Message::Text(text.into())).unwrap();
}
