//! The stream contract of the fracture pipeline: the only place where types that cross a process
//! boundary live.
//!
//! Three (or more) processes exchange five streams over iceoryx2 shared memory (ARCHITECTURE.md, "Streams"):
//!
//! - [`stream::ModelStream`]: the model, once, kept in history for late joiners;
//! - [`stream::EvolutionStream`]: the position of every mass every physics step, latest-value;
//! - [`stream::SplitStream`]: Mass-union split events, lossless and ordered, with sequence numbers;
//! - [`stream::UnionsStream`]: union-membership snapshots, from which a late reader resynchronises;
//! - [`stream::TopologyStream`]: the α3-free faces of the G-map;
//!
//! plus [`stream::FrameAckStream`], by which an offline frame consumer holds the producer on frame
//! steps so offline runs are deterministic.
//!
//! Every resource derives from a [`run::RunId`], so runs and tests never collide.
//!
//! Besides the streams: [`protocol`] (split batching, frame acknowledgements, live sampling: the
//! parts of the run protocol every stage needs alike), [`run`] (the run prefix, its nodes and its
//! clean-up), [`summary`] and [`telemetry`] (summaries, logging, signals, the one error line of a
//! binary), [`cli`] (the flags every stage shares, and the exit-code policy), [`payload`], [`ids`],
//! [`lattice`], [`address`], [`memory`] and [`random`] (splitmix64).
//!
//! ```no_run
//! use common::{run::RunId, stream::{EvolutionStream, Stream}, payload::*};
//! let run = RunId::new("demo")?;
//! let node = run.node("physics")?;
//! let evolution = Stream::<EvolutionStream>::open(&node, &run)?;
//! let writer = evolution.writer(8)?;
//! let header = EvolutionHeader { contract_version: CONTRACT_VERSION, mass_count: 8, ..Default::default() };
//! writer.send_with(header, 8, |i| Position::new(i as f32, 0.0, 0.0))?;
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! # Conventions
//!
//! SI units (metres, seconds, kilograms), right-handed axes, +z up. Positions cross processes as
//! `f32`. The physics step is Δt = 1/1050 s by default and a frame is every 21st step (50 Hz) in
//! simulated time. Corner and face numbering of an entity: [`lattice`]. Ids: [`ids`].

pub mod address;
pub mod cli;
pub mod ids;
pub mod lattice;
pub mod memory;
pub mod payload;
pub mod protocol;
pub mod random;
pub mod run;
pub mod stream;
pub mod summary;
pub mod telemetry;

pub use ids::{EntityId, FragmentId, MassId, UnionId, VertexId};
pub use payload::CONTRACT_VERSION;
pub use run::RunId;

/// The first schema and channel id of a frame consumer's MCAP file (the geometry node's scene).
/// A recording numbers its own from 0 and 1, so the launcher can join the two files record by
/// record, without decoding a message (`launch::recording::splice`). A file numbered otherwise is still
/// joined, by re-encoding its messages.
pub const SCENE_MCAP_ID_BASE: u16 = 256;
