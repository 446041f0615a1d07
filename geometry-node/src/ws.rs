//! The live view: a Foxglove WebSocket server with the scene MCAP's two channels.
//!
//! `geometry-node --ws [ADDR:]PORT` starts the `foxglove` crate's server (subprotocol
//! `foxglove.sdk.v1`) on its own private [`Context`], so nothing else the process logs reaches it. It
//! advertises `/fracture/scene` (`foxglove.SceneUpdate`, protobuf) and `/fracture/frame`
//! (`fracture.Frame`, JSON) and sends every frame the node builds: the scene bytes are the very bytes
//! of the scene MCAP's message, with the same log time (the simulated time); the frame message
//! adds the physics' pace ([`crate::scene::Pace`]).
//!
//! Each client has a queue of [`WS_BACKLOG`] messages. When a client falls behind, the server drops
//! its oldest messages: a slow or vanished viewer never slows the node. [`LiveView::stop`] closes
//! every connection and frees the port.

use crate::scene::{FRAME_SCHEMA, FRAME_SCHEMA_NAME, FRAME_TOPIC, SCENE_TOPIC, scene_schema};
pub use common::address::WsAddress;
use foxglove::{
    Context, PartialMetadata, RawChannel, Schema, WebSocketServer, WebSocketServerHandle,
};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

/// Messages queued per client before the oldest are dropped (a frame is two messages).
pub const WS_BACKLOG: usize = 16;

/// How long [`LiveView::stop`] waits for the clients' close, then for the listening socket.
pub const STOP_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(2);

/// The server could not start.
#[derive(Debug, thiserror::Error)]
pub enum LiveViewError {
    /// Binding or starting failed (for example the port is taken).
    #[error("cannot serve the live view on {address}: {reason}")]
    Start {
        /// The address asked for.
        address: String,
        /// The server's reason.
        reason: String,
    },
}

/// A running live view.
pub struct LiveView {
    /// Held for the server's lifetime: its clients and channels keep only weak references.
    _context: Arc<Context>,
    scene: Arc<RawChannel>,
    frame: Arc<RawChannel>,
    handle: std::sync::Mutex<Option<WebSocketServerHandle>>,
    address: WsAddress,
    frames_sent: AtomicU64,
    clients_max: AtomicU64,
}

impl std::fmt::Debug for LiveView {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LiveView")
            .field("address", &self.address)
            .finish_non_exhaustive()
    }
}

/// What the live view did, for the summary.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct LiveViewFigures {
    /// The address it listened on, with the port it got.
    pub address: String,
    /// Frames sent (to however many clients were subscribed).
    pub frames_sent: u64,
    /// The most clients connected at one frame.
    pub clients_max: u64,
}

impl LiveView {
    /// Binds `address` and starts serving; `name` is the server name viewers show.
    pub fn start(address: &WsAddress, name: &str) -> Result<Self, LiveViewError> {
        let failed = |reason: String| LiveViewError::Start {
            address: address.to_string(),
            reason,
        };
        let context = Context::new();
        let scene_schema = scene_schema().map_err(|e| failed(e.to_string()))?;
        let scene = context
            .channel_builder(SCENE_TOPIC)
            .message_encoding("protobuf")
            .schema(scene_schema)
            .build_raw()
            .map_err(|e| failed(e.to_string()))?;
        let frame = context
            .channel_builder(FRAME_TOPIC)
            .message_encoding("json")
            .schema(Schema::new(
                FRAME_SCHEMA_NAME,
                "jsonschema",
                FRAME_SCHEMA.as_bytes(),
            ))
            .build_raw()
            .map_err(|e| failed(e.to_string()))?;
        let handle = WebSocketServer::new()
            .context(&context)
            .name(name)
            .bind(address.ip.to_string(), address.port)
            .message_backlog_size(WS_BACKLOG)
            .start_blocking()
            .map_err(|e| failed(e.to_string()))?;
        let bound = WsAddress {
            ip: address.ip,
            port: handle.port(),
        };
        Ok(Self {
            _context: context,
            scene,
            frame,
            handle: std::sync::Mutex::new(Some(handle)),
            address: bound,
            frames_sent: AtomicU64::new(0),
            clients_max: AtomicU64::new(0),
        })
    }

    /// The address it listens on, with the port it got.
    pub fn address(&self) -> &WsAddress {
        &self.address
    }

    /// The URL a viewer opens.
    pub fn url(&self) -> String {
        format!("ws://{}", self.address)
    }

    /// Sends one frame to every subscribed client: `scene` (a `foxglove.SceneUpdate`) and `frame`
    /// (JSON), both at log time `time_ns`. Never blocks on a client.
    pub fn publish(&self, time_ns: u64, scene: &[u8], frame: &[u8]) {
        let meta = PartialMetadata {
            log_time: Some(time_ns),
        };
        self.scene.log_with_meta(scene, meta);
        self.frame.log_with_meta(frame, meta);
        self.frames_sent.fetch_add(1, Ordering::Relaxed);
        let clients = self
            .handle
            .lock()
            .ok()
            .and_then(|h| h.as_ref().map(WebSocketServerHandle::client_count))
            .unwrap_or(0);
        self.clients_max
            .fetch_max(clients as u64, Ordering::Relaxed);
    }

    /// Closes every connection and the listening socket, and waits until they are closed (at most
    /// [`STOP_TIMEOUT`] for each: a client that does not read is cut off).
    pub fn stop(&self) {
        let handle = self.handle.lock().ok().and_then(|mut h| h.take());
        if let Some(h) = handle {
            // Close frames to every client, for at most STOP_TIMEOUT: a client that does not read
            // holds its task in a socket write, so the wait ends there and dropping the shutdown
            // future aborts whatever is left.
            let shutdown = h.stop();
            if let Ok(runtime) = tokio::runtime::Builder::new_current_thread()
                .enable_time()
                .build()
            {
                // The timer must be made inside the runtime.
                let _ = runtime
                    .block_on(async { tokio::time::timeout(STOP_TIMEOUT, shutdown.wait()).await });
            }
            // The server's accept loop ends on its own task, after the connections' tasks: the
            // port is free once it can be bound again.
            let deadline = std::time::Instant::now() + STOP_TIMEOUT;
            let address = std::net::SocketAddr::new(self.address.ip, self.address.port);
            while std::net::TcpListener::bind(address).is_err()
                && std::time::Instant::now() < deadline
            {
                std::thread::sleep(std::time::Duration::from_millis(5));
            }
        }
    }

    /// What it did so far.
    pub fn figures(&self) -> LiveViewFigures {
        LiveViewFigures {
            address: self.address.to_string(),
            frames_sent: self.frames_sent.load(Ordering::Relaxed),
            clients_max: self.clients_max.load(Ordering::Relaxed),
        }
    }
}

impl Drop for LiveView {
    fn drop(&mut self) {
        self.stop();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_taken_port_is_one_clear_error_and_stop_frees_the_port() {
        let view = LiveView::start(&"127.0.0.1:0".parse().unwrap(), "test").unwrap();
        let port = view.address().port;
        assert_ne!(port, 0);
        let again = LiveView::start(&port.to_string().parse().unwrap(), "test");
        let e = again.unwrap_err().to_string();
        assert!(e.contains(&format!("127.0.0.1:{port}")), "{e}");
        view.stop();
        std::net::TcpListener::bind(("127.0.0.1", port)).expect("the port is free after stop");
    }

    /// Offers `subprotocol` to a server; the HTTP status of the answer.
    fn handshake(port: u16, subprotocol: &str) -> u16 {
        use tungstenite::client::IntoClientRequest as _;
        let mut request = format!("ws://127.0.0.1:{port}")
            .into_client_request()
            .unwrap();
        request
            .headers_mut()
            .insert("Sec-WebSocket-Protocol", subprotocol.parse().unwrap());
        match tungstenite::connect(request) {
            Ok((_, response)) => response.status().as_u16(),
            Err(tungstenite::Error::Http(response)) => response.status().as_u16(),
            Err(e) => panic!("{subprotocol}: {e}"),
        }
    }

    #[test]
    fn the_sdk_subprotocol_is_served_and_the_legacy_one_refused() {
        // Which viewers connect (README): those that offer foxglove.sdk.v1 (the Foxglove app 2.x,
        // Lichtblick since December 2025); those that offer only foxglove.websocket.v1 get a 400.
        let view = LiveView::start(&"0".parse().unwrap(), "test").unwrap();
        let port = view.address().port;
        assert_eq!(handshake(port, "foxglove.sdk.v1"), 101);
        assert_eq!(handshake(port, "foxglove.sdk.v1.1"), 101);
        assert_eq!(handshake(port, "foxglove.websocket.v1"), 400);
        view.stop();
    }
}
