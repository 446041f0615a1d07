//! The one harness of the workspace's cross-process tests, and the fixture nodes they run.
//!
//! - [`harness`]: find and build the stage binaries, start one, wait until it is ready or has
//!   exited, kill it when a test fails, and remove what a test made ([`harness::Cleanup`]).
//! - [`fixtures`]: models exactly as the physics publishes them (boxes, voxel shapes), a reference
//!   union tracker that makes valid split events, and [`fixtures::BoxModel`], a box with the
//!   topology frames the topology node produces for it (for the geometry's tests and benchmarks).
//! - [`probe`]: deterministic, verifiable content for every stream of the contract (the
//!   `stream-probe` fixture node writes and checks it byte for byte in another process).
//! - [`script`]: a scripted physics (a box model, random splits, wobbling positions) that plays the
//!   producer's side of the run protocol in process, a frame consumer that plays the geometry's,
//!   and recordings written from a script.
//! - [`synthetic`], [`scene`]: large synthetic recordings and scene MCAP files, for the
//!   launcher's memory and merge tests and the replay benchmark.
//! - [`viewer`]: a live run and a Foxglove WebSocket client of its live view.
//!
//! The tests themselves are in `tests/tests/` (one file per capability), the process benchmarks in
//! `tests/benches/`.

#![allow(clippy::unwrap_used)] // a test harness: a panic is the test's failure, with its message

pub mod fixtures;
pub mod harness;
pub mod probe;
pub mod scene;
pub mod script;
pub mod synthetic;
pub mod viewer;

pub use probe::*;
