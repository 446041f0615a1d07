//! The step's data layout and its vectorised pass.
//!
//! # State: one per Mass-union, in planes
//!
//! A Mass-union moves as one mass, so the state is stored once per union, not once per mass. Every
//! lattice node of the model's bounding box has 8 *planes*; a union lives in one plane of its node:
//! plane 0 for the union that holds the node's smallest corner slot, and for every other union the
//! plane numbered by its smallest slot (slot `s = dx + 2dy + 4dz` is the entity at cell
//! `node − 1 + (dx, dy, dz)`, which touches the node with its corner `7 − s`). Unions only ever
//! split, so a new union's plane is always free, and an intact model uses plane 0 alone: its step
//! reads and writes one state per node, a fully split one eight.
//!
//! A union's state is its displacement from the node's rest position `u = x − rest` and its last
//! step's displacement `v = x[n] − x[n−1]` (velocity · Δt), both f32; see [`crate::world`] for what
//! that costs in accuracy. Per plane, pencil (a line of nodes along x at one (slow, mid)
//! coordinate; slow and mid are y and z, the longer one slow) and coordinate, a row over x:
//! [`Grid::state`]. Per node and slot, the plane of the slot's union is a byte ([`Grid::slot_row`]),
//! so that the planes of a block's 8 lanes' corner `c` are 8 contiguous bytes; and per such row of
//! 8 slots that the pass reads (from a node group's first node, shifted by −1, 0 or +1), one byte
//! says the plane they all use, or that they use several ([`Grid::row_plane`], refreshed where a
//! node's unions split). Where the lanes agree (almost everywhere, since cracks are thin) the block
//! loads each coordinate as one vector; elsewhere each lane from its own plane, by one masked
//! gather per row ([`isa::Isa::gather8`]: measured in one process against one vector per plane the
//! lanes use, blended, 0.94–0.99 of the time where a crack runs, and a two-plane blend before the
//! gather slower still).
//!
//! # The step
//!
//! One pass ([`pass::run`]), parallel over *slabs* (all pencils of one slow coordinate): each
//! part owns a range of node slabs and walks the slabs in order. For entity slab `j`: per block
//! of 8 entities along x, the 16 interactions and ground contacts, added into the force rows of
//! the corners' unions in a small per-part ring (entity slab `j` adds into the `lo` rows of node
//! slab `j` and the `hi` rows of node slab `j + 1`, so a union's force `lo + hi` is summed in one
//! order whatever the thread count; corners `c` and `c + 1`, which add into the same rows one node
//! apart, are added in one pass where they share a plane, the last lane carried to the next
//! block, in the same order), and the positions of step `n` written on the way into the
//! published sample (three 8 × 8 transposes per block; streamed past the caches where the sample
//! is 32-byte aligned, as a loaned one is, since other processes read it later: 4–6 % of the
//! step; their lines are not fetched first, which cost another 2–4 %). Then the sensors of node
//! slab `j + 1`, read
//! from the step `n` state, and the integration of node slab `j`, `a = F/M + g`, `v += a·Δt²`,
//! `u += v`, **in place**: entity slab `j` and those sensors were the last to read node slab `j` at
//! step `n`, so one copy of the state suffices, and a step reads and writes it once (a second,
//! double-buffered copy cost a fifth of the fully split step: measured, see README). Clamped nodes
//! go to the clamp's position. A part computes the entity slab before its first node slab too (it
//! needs its `hi` rows; the part before computes and publishes it), so no part waits for another,
//! and the force rows never leave the cache. A part's *edge* slabs, its first and last where another
//! part is beside it, are read by that part too, at any time during the pass: they are integrated
//! into the part's edge buffers, and copied into the state after the pass. Where a sensor trips,
//! the part copies the step-`n` state of the node and the 26 around it (the planes in use) aside,
//! for the splits; the step does the same for nodes in edge slabs, before their copy.
//!
//! Then, serially in node order, the tripped duplets are inactivated and their unions split: every
//! new part takes the union's step-`n` `u` and `v` (exact continuity), and the node's unions are
//! moved again from step `n`, each with its own masses' forces (computed from the copies for the
//! node's 8 entities as the 8 lanes of one block, with the pass's arithmetic).
//!
//! Cells of the bounding box without an entity are *ghosts*: their slots are empty, their lanes
//! are read from their neighbours' plane and their forces dropped. The cost of a step follows the
//! state: node groups (8 nodes along x) record the planes in use, so one plane is read, written
//! and integrated where the model is intact, up to eight where it has shattered (the paper's
//! "fully stable" bound); a plane that only some groups of a pencil use has its force rows zeroed
//! and its state rows fetched ahead at those groups only (and the sensors fetch a split pencil's
//! plane bytes and row summaries ahead with its state: without them, the realistic step took 1.06
//! of the time); where a crack runs through a block, its
//! corners read one vector per plane their lanes use (which lanes, by a compare of the 8 plane
//! bytes as one word); the sensors of a node group whose neighbours are intact compute one distance
//! per axis for its four duplets, compared once with the lowest of their four filters (below) before
//! each, and groups of inactive duplets (threshold +∞) are skipped. A
//! sensor compares its distance first with its trip level rounded down to bf16 (8 bits of
//! mantissa: at most 0.4 % below), stored by node group so that a group's 4 slots along one axis
//! are one 64-byte run read in order; only a lane past that reads its exact f32 level, about 3
//! lanes a step in the realistic state instead of 12,000 rows of 8 read at random when a group's
//! smallest level was the filter (with ±50 % jitter, half the base level). The trips are the same
//! bits.

mod block;
mod grid;
pub(crate) mod isa;
pub(crate) mod node_forces;
pub(crate) mod pass;
mod shared;

pub(crate) use grid::{DUP_SLOTS, EMPTY, GUARD, Grid, Ground, Material, PLANES, one_plane};
pub(crate) use shared::Shared;
