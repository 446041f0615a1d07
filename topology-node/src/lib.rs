//! The topology stage of the fracture pipeline: a 3-dimensional generalized map (3-G-map) of the
//! model's hexahedra that follows the physics' Mass-union splits (the paper's §2.4).
//!
//! Principal types:
//! - [`gmap::GMap3`]: a 3-G-map with a fixed number of darts, α0..α3 in four flat `u32` arrays,
//!   CGAL's `Generalized_map` vocabulary (`alpha::<I>`, `link_alpha`, `sew::<I>`, `unsew::<I>`,
//!   `is_sewable`, orbits by name, marks, `is_valid`);
//! - [`topology::Topology`]: the map built from the model message (one hexahedron per entity, α3-sewn
//!   where two entities' faces share their 4 corner unions), the mass ↔ volume-corner association,
//!   split-event application, resynchronisation from a union snapshot, boundary faces and fragments
//!   (kept up to date from the faces unsewn since the last frame, [`topology::fragments`]);
//! - [`cracks::CrackMap`]: where the crack faces are (count, extent and a tile map at rest), kept
//!   up to date from the faces unsewn since the last frame;
//! - [`node`]: the stage's run loop over the streams ([`node::run`], typed
//!   [`node::TopologyNodeError`]), which the `topology-node` binary runs;
//! - [`oracle::Oracle`]: the same topology frames computed straight from the union membership,
//!   without a G-map (the independent check of the G-map; [`oracle::node`] is the
//!   `topology-oracle` stage's run loop);
//!
//! The models of its tests and benches (box and voxel models as the physics publishes them, a
//! reference union tracker) are the workspace's fixtures, `testkit::fixtures` (the `tests` crate).
//!
//! ```
//! use testkit::fixtures;
//! use topology_node::topology::Topology;
//! let model = fixtures::box_model(2, 1, 1);
//! let mut topo = Topology::from_model(&model.header, &model.masses)?;
//! assert_eq!(topo.boundary_face_count(), 10);
//! let mut unions = fixtures::UnionTracker::new(&model.masses);
//! for event in unions.split_all(1) {
//!     topo.apply(&event)?;
//! }
//! topo.refresh();
//! assert_eq!((topo.boundary_face_count(), topo.fragment_count()), (12, 2));
//! assert!(topo.is_valid().is_ok());
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! # Conventions
//!
//! Dart `48·e + 8·f + 2·k + end` is the dart of entity `e`, face `f` ([`common::lattice`] order), edge
//! `k` of that face (from its corner `k` to corner `k + 1`, counter-clockwise seen from outside), at
//! the edge's first (`end` 0) or second corner ([`layout`]). A dart is i-free when `αi(d) = d`. Ids
//! follow `common`'s contracts: a union is named by its smallest mass, a fragment by its smallest
//! entity, a topological vertex by the smallest mass of its corners. No geometry is read: the
//! topology comes from the union membership only, so any voxel shape works.

pub mod cracks;
pub mod gmap;
pub mod layout;
pub mod node;
pub mod oracle;
pub mod topology;

pub use gmap::{DartId, GMap3, Orbit};
pub use topology::Topology;
