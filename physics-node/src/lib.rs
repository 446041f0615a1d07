//! The Splitting-MAT physics engine of the fracture pipeline (DESIGN §2), and the node that
//! publishes it through the `common` streams.
//!
//! A model is a set of hexahedral *entities* (8 masses of their own, 16 visco-elastic interactions:
//! 12 edges + 4 body diagonals) built from a voxel mask. At every lattice node the masses of the
//! entities that meet there form a *Mass-union*, tied by *duplets*; a union moves as one mass. Each
//! duplet has a distance *sensor*; past its threshold the duplet is inactivated for good and the
//! union splits into the connected components of its remaining duplets, every part keeping the
//! union's `x[n]` and `x[n−1]` (momentum is conserved exactly).
//!
//! Principal types: [`PhysicsParameters`] (what a scenario describes) → [`World`] (the state and
//! [`World::step`]) with its [`PhysicsCounters`]; [`scenario::Scenario`] reads TOML files;
//! [`node::run`] is the stream loop of the `physics-node` binary; [`plain::PlainLoop`] is a plain
//! single-threaded loop over the same work, the benchmark's yardstick.
//!
//! ```
//! use physics_node::{PhysicsParameters, World};
//! let mut p = PhysicsParameters::boxed([4, 4, 2]);
//! p.thresholds.strain = 0.02;
//! let mut world = World::new(&p)?;
//! for _ in 0..10 {
//!     for event in world.step() {
//!         // A union split: `event.masses()` and their new `event.parts()`.
//!         assert!(event.masses().len() >= 2);
//!     }
//! }
//! assert_eq!(world.counters().step, 10);
//! # Ok::<(), physics_node::BuildError>(())
//! ```
//!
//! # What the sensors measure
//!
//! A duplet ties entities A and B that share a face with normal along axis `a` (A on the negative
//! side) at lattice node N. Its sensor reads the distance between A's mass one lattice step from N
//! along −a (A's corner at N with bit `a` cleared) and B's mass one step along +a (B's corner at N with
//! bit `a` set): `2·edge_length` apart at rest, neither in N's union. It trips when that distance
//! exceeds `2·edge_length·(1 + ε)`, ε from the [`ThresholdField`]. It measures the opening of the
//! shared face (tension along its normal); shear across the face lengthens it only to second order.
//!
//! # Numerics
//!
//! Störmer–Verlet central difference in f64, `x[n+1] = 2x[n] − x[n−1] + F·Δt²/M`, Δt = 1/1050 s by
//! default. Velocity in the damping terms is `(x[n] − x[n−1])/Δt`. Parameters are refused unless
//! `Σk·Δt² + 2·Σz·Δt < 4m` for every mass (over its 3 edges, 1 diagonal and the ground contact);
//! unions add up M, K and Z alike, so they keep the margin. That bound is the one of a mass against a
//! fixed anchor; a network of coupled masses is only guaranteed stable with the interactions counted
//! twice ([`StabilityReport::coupled_ratio`], Gershgorin), and between the two bounds it depends on
//! the model (measured: the quick-start slab is stable at 0.95 of the per-mass bound, the tear sheet
//! diverges above 0.7). The shipped scenarios meet the coupled bound; the node warns at start when
//! a scenario does not, and stops with an error naming the step and mass if a run diverges.
//!
//! A step from state `s` (positions `x[s]`, `x[s−1]`) to `s + 1` is one fused pass over the model
//! (details in the `kernel` module): (1) per block of 8 entities (SIMD lanes), the 16 × 8 interactions
//! and ground contacts at `x[s]` give the forces on their masses, and `x[s]` is written as f32 into the
//! published sample; (2) per group of 8 lattice nodes, every sensor is read at `x[s]` (inactive
//! duplets carry an infinite threshold), the unions whose duplets tripped split (one
//! [`common::payload::SplitEvent`] per union that split, dated `s`, in node order), and the forces are
//! summed per union, turned into the union's acceleration and integrated to `x[s+1]` for each of its
//! masses (so a union moves as one mass and its masses hold bit-identical positions); clamped masses go
//! to the clamp's position. A step allocates nothing, and its cost is bounded whatever has split:
//! the same work, but for the union sums of node groups that are intact, shattered or crossed by a
//! crack (at most two unions per node), which take shortcuts with the same bits (the benchmark's
//! `mixed` state, where few groups can, shows the worst case).
//!
//! State is f64, stored by lattice node and corner slot in rows along x (one row per pencil of
//! nodes, slot and coordinate), so that both halves of the pass read whole vectors; the model's
//! bounding box is stored, empty cells as ghosts. The pass is compiled three times, portable, AVX2
//! (with FMA) and AVX-512F (chosen at run time); all do the same correctly rounded IEEE operations
//! in the same order, fused multiply-adds included (the portable build uses `f64::mul_add`: the
//! FMA instruction where the target has one, else the C library's `fma`, which must then be
//! correctly rounded, as glibc's and musl's are), so all give the same bits for any finite state.
//! [`interaction_force`], [`inv_sqrt`] and [`verlet`] are the scalar reference of the kernel's
//! arithmetic, operation for operation.
//!
//! # Conventions
//!
//! SI units (metres, seconds, kilograms, N/m, N·s/m), right-handed axes, +z up. Mass ids are
//! `8·entity + corner` (corner order of [`common::lattice`]), entities in x-fastest order of the voxel
//! grid, empty voxels skipped. A union's id is its smallest mass id. Determinism: fixed iteration
//! orders and the same IEEE operations on every SIMD level, so the same scenario gives bit-identical
//! positions and split events whatever the machine load, the CPU's SIMD width and the thread count
//! ([`World::set_threads`]: every phase is split into fixed parts whose results do not depend on the
//! thread that computes them; tripped sensors are merged in node order).

// Index loops over fixed-size corner/axis arrays mirror the maths better than iterator chains.
#![allow(clippy::needless_range_loop)]

mod kernel;
mod lanes;
pub mod model;
pub mod node;
pub mod params;
pub mod plain;
mod pool;
pub mod scenario;
pub mod world;

pub use lanes::{MIN_SQUARED_LENGTH, interaction_force, verlet};
pub use model::{DupletSet, VoxelMask, node_components};
pub use params::*;
pub use world::{BuildError, PhysicsCounters, StabilityReport, World, stability};
