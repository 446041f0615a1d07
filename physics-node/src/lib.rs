//! The Splitting-MAT physics engine of the fracture pipeline (the paper's §2), and the node that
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
//! [`node::run`] is the stream loop of the `physics-node` binary; [`yardstick::PlainLoop`] is a plain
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
//! Störmer–Verlet central difference, `x[n+1] = 2x[n] − x[n−1] + F·Δt²/M`, Δt = 1/1050 s by
//! default, in velocity form: each union holds `u = x − rest` (its displacement from its node's
//! rest position) and `v = x[n] − x[n−1]`, and a step is `v += (F/M + g)·Δt²`, `u += v`, all in
//! f32. Velocity in the damping terms is `v/Δt`. Parameters are refused unless
//! `Σk·Δt² + 2·Σz·Δt < 4m` for every mass (over its 3 edges, 1 diagonal and the ground contact);
//! unions add up M, K and Z alike, so they keep the margin. That bound is the one of a mass against a
//! fixed anchor; a network of coupled masses is only guaranteed stable with the interactions counted
//! twice ([`StabilityReport::coupled_ratio`], Gershgorin), and between the two bounds it depends on
//! the model (measured: the quick-start slab is stable at 0.95 of the per-mass bound, the tear sheet
//! at 0.98 and diverging at 0.99). The shipped scenarios meet the coupled bound; the node warns at
//! start when a scenario does not, and stops with an error naming the step and mass if a run
//! diverges.
//!
//! **What f32 costs.** Storing the displacement rather than the coordinate keeps the resolution
//! of a position at that of its displacement (7.5 nm at 0.1 m, a millionth of a 1 cm edge), and an
//! interaction's vector is formed as the difference of two displacements plus the exact rest
//! vector, so strain is resolved to about 1e-6 against sensor thresholds of 1e-2; a sensor compares
//! `|d|² − (2e)²` computed without cancellation. The analytic tests pin it: a two-mass spring and a
//! mass on an entity's edge oscillate at their analytic periods to 0.1 % and 1 %; an intact union
//! of 8 moves as one mass of the summed inertia to 2e-8 m per step of an f64 replay; momentum is
//! bit-identical across a split and drifts by under 1e-6 of itself in the 100 steps after; the
//! plain f64 loop ([`yardstick::PlainLoop`]) and the engine stay within 1e-6 m over 150 steps of a
//! struck block, with the same unions. Positions are published as f32 anyway.
//!
//! A step from state `s` to `s + 1` is one pass over the model by slabs (details in the `kernel`
//! module): per block of 8 entities (SIMD lanes) the 16 × 8 interactions and ground contacts at
//! `s` give the forces on their masses, added into their unions' force rows, and `x[s]` is written
//! as f32 into the published sample; per group of 8 lattice nodes every sensor is read at `s`
//! (inactive duplets carry an infinite threshold, and groups of them are skipped), and every union
//! moves with its summed force to `s + 1` (clamped nodes go to the clamp's position). Then the
//! unions whose duplets tripped split, in node order (one [`common::payload::SplitEvent`] per union
//! that split, dated `s`): every part keeps the union's `u` and `v` and moves again with its own
//! masses' force. A step allocates nothing.
//!
//! State is one displacement pair per Mass-union, in one of 8 *planes* of its node, so an intact
//! model reads and writes one state per node and a fully split one eight: the cost follows the
//! state, and its worst case is the fully split model (the paper's "fully stable" bound). The pass
//! is written once over an `[f32; 8]` type with element-wise IEEE operations and compiled three
//! times, portable, AVX2 + FMA and AVX-512F/VL (chosen at run time); all do the same correctly
//! rounded operations in the same order, fused multiply-adds included (the portable build uses
//! `f32::mul_add`: the FMA instruction where the target has one, else the C library's `fmaf`,
//! which must then be correctly rounded, as glibc's and musl's are), so all give the same bits.
//! [`interaction_force`] and [`verlet`] are the scalar reference of the kernel's arithmetic.
//!
//! # Conventions
//!
//! SI units (metres, seconds, kilograms, N/m, N·s/m), right-handed axes, +z up. Mass ids are
//! `8·entity + corner` (corner order of [`common::lattice`]), entities in x-fastest order of the voxel
//! grid, empty voxels skipped. A union's id is its smallest mass id. Determinism: fixed iteration
//! orders and the same IEEE operations on every SIMD level, so the same scenario gives bit-identical
//! positions and split events whatever the machine load, the CPU's SIMD width and the thread count
//! ([`World::set_threads`]: the pass is split into fixed parts of slabs whose results do not depend
//! on the thread that computes them; tripped sensors are merged in node order).

// Index loops over fixed-size corner/axis arrays mirror the maths better than iterator chains.
#![allow(clippy::needless_range_loop)]

mod kernel;
mod lanes;
pub mod model;
pub mod node;
pub mod params;
mod pool;
pub mod scenario;
pub mod world;
pub mod yardstick;

pub use lanes::{MIN_SQUARED_LENGTH, interaction_force, verlet};
pub use model::{DupletSet, VoxelMask, node_components};
pub use params::*;
pub use world::{BuildError, PhysicsCounters, StabilityReport, World, stability};
