//! The geometry stage of the fracture pipeline: *affectation* (the paper's §2.4.4) turns
//! every α3-free face of the topology into geometry, each corner taking the position of the
//! evolution function (mass) associated with it; then exporters write the frame as meshes, pictures
//! and a Foxglove-ready MCAP recording.
//!
//! Principal types:
//!
//! - [`affectation::Affectation`]: boundary faces + positions → a [`mesh::Mesh`] welded by topological
//!   vertex, triangulated consistently, outward-facing, grouped per fragment, each triangle
//!   knowing its [`mesh::FaceClass`] (exterior or crack). Buffers are reused: after warm-up a frame
//!   build allocates nothing.
//! - [`views::FrameBuilder`]: the three views of the paper's Fig. 7 ([`views::View`]: masses,
//!   topology, geometry), from the model's [`views::EntityTable`].
//! - [`export`]: `.glb`, `.ply`, `.obj`; [`render::Renderer`]: headless PNG pictures;
//!   [`scene::SceneRecorder`]: the scene MCAP (`foxglove.SceneUpdate`, made by
//!   [`scene::SceneEncoder`]); [`ws::LiveView`]: the same messages to Foxglove, live;
//!   [`animation::Animation`]: an animated PNG of the run.
//! - [`node`]: the process's run loop over the iceoryx2 streams (offline, frame-acknowledged; or
//!   live at 50 Hz of wall time); [`check`]: closedness and volume of fragment surfaces.
//!
//! Its tests and benches take their box models and the topology frames of a box from the
//! workspace's fixtures, `testkit::fixtures::BoxModel` (the `tests` crate).
//!
//! ```
//! use geometry_node::{affectation::Affectation, check};
//! use testkit::fixtures::BoxModel;
//! let block = BoxModel::new(4, 3, 2, 0.01);
//! let faces = block.split_plane_faces(2); // two fragments, crack faces on x = 2 cm
//! let positions = block.rest_positions();
//! let mut affectation = Affectation::new();
//! let mesh = affectation.build(&faces, &positions)?;
//! assert_eq!(mesh.fragments.len(), 2);
//! for f in &mesh.fragments {
//!     assert!(check::open_edge(mesh, f).is_none());
//!     assert!(check::volume(mesh, f) > 0.0);
//! }
//! # Ok::<(), geometry_node::affectation::AffectationError>(())
//! ```
//!
//! # The binary
//!
//! `geometry-node [--run-id ID] [--view geometry|topology|masses] [--every K] [--live] [--out DIR]
//! [--glb] [--ply] [--obj] [--png-every N] [--mcap FILE] [--mcap-compression lz4|zstd]
//! [--animation FILE] [--ws [ADDR:]PORT] [--summary FILE]` plays the geometry stage of a run
//! ([`node`]). In `--out` it writes `frame_<step:06>.glb/.ply/.obj` per rendered frame when asked,
//! a PNG every N rendered frames and always the last frame's, the scene MCAP ([`scene`]; LZ4
//! chunks unless zstd is asked) and the run as one animated PNG ([`animation`]); `--ws` serves the
//! live Foxglove view ([`ws`]) with the MCAP's channels; `--summary` gets `frames`,
//! `boundary_faces_last`, `fragments_last`, `frame_build_ms_mean`, `frame_build_ms_max`,
//! `mesh_digest_last` ([`mesh::Mesh::digest`]), `mcap_bytes` and `ws_address`, among others.
//!
//! # Conventions
//!
//! SI units (metres, seconds), right-handed axes, +z up. Faces arrive with their corners
//! counter-clockwise seen from outside ([`common::lattice::FACE_CORNERS`]); triangles keep that
//! winding, so `(b − a) × (c − a)` is the outward normal. Positions are f32 as published by the
//! physics; volumes are accumulated in f64. A frame is "positions of step s + the topology after
//! the split events dated ≤ s"; its time is the simulated time `s · Δt` (Δt = 1/1050 s by default),
//! written into every output (MCAP log time in nanoseconds).

pub mod affectation;
pub mod animation;
pub mod check;
pub mod export;
pub mod mesh;
pub mod node;
pub mod output;
pub mod render;
pub mod scene;
pub mod views;
pub mod ws;

pub use affectation::Affectation;
pub use mesh::{FaceClass, FragmentRange, Mesh};
pub use views::{EntityTable, FrameBuilder, View};
