//! The [`World`]'s data: the model, the kernel's arrays, the per-duplet and per-union
//! bookkeeping and the counters; built in `build`, advanced in `step`, split in `split`, read in
//! `read`.

use crate::kernel::pass::Part;
use crate::kernel::{Grid, Ground, Material};
use crate::model::Structure;
use crate::pool::Pool;
use common::ids::UnionId;
use common::lattice::CORNERS;
use common::payload::SplitEvent;
use std::sync::Mutex;

/// Parts of the step per thread when it runs on several (see [`World::set_threads`]). Each part
/// computes the entity slab before its first node slab again, so more parts cost a little more
/// work (the 70 × 70 × 10 block: 3 slabs of 70 with 4 parts) and balance better when a core is taken.
pub const PARTS_PER_THREAD: usize = 2;

/// Cheap counters of a run, kept up to date by [`World::step`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct PhysicsCounters {
    /// Steps done (the current state is step `step`).
    pub step: u64,
    /// Split events emitted so far (the next event's sequence number).
    pub split_events: u64,
    /// Duplets still active.
    pub active_duplets: u64,
    /// Duplets inactivated so far.
    pub inactive_duplets: u64,
    /// Mass-unions now.
    pub unions: u64,
}

/// The slot (0..8) of mass `m` at its node: the entity touches the node with corner `7 − slot`.
#[inline(always)]
pub(super) fn slot_of(m: u32) -> usize {
    7 - (m as usize % CORNERS)
}

/// The Splitting-MAT simulation: masses, interactions, Mass-unions, duplets and their sensors.
///
/// State is one displacement from rest `u` and one last-step displacement `v` per Mass-union, f32
/// (see `kernel`). What f32 costs: a position is its node's rest position plus `u`, so its
/// resolution is that of the displacement (7.5 nm at 0.1 m, about 1e-6 of a 1 cm edge), not of
/// the coordinate; interaction lengths are formed from displacement differences plus the exact
/// rest vector, so strain is resolved to about 1e-6 too, against sensor thresholds of 1e-2. A
/// step's relative rounding is about 6e-8; the analytic tests (oscillation periods, momentum) pin
/// the effect. Positions are published as f32 anyway.
///
/// A step's cost is bounded whatever has split (see the crate docs and `kernel`): a split only
/// moves one node's unions into free planes; inactive duplets keep their slot, with an infinite
/// threshold. All memory is allocated by [`World::new`] (and [`World::set_threads`]);
/// [`World::step`] allocates nothing.
#[derive(Debug)]
pub struct World {
    /// The model: entities, nodes, their slots and duplets.
    pub(super) structure: Structure,
    /// The bounding box as the kernel lays it out.
    pub(super) grid: Grid,
    /// Δt, seconds.
    pub(super) time_step: f64,
    /// Δt², s² (f32, as the kernel multiplies with it).
    pub(super) time_step_squared: f32,
    /// Gravity, m/s².
    pub(super) gravity: [f64; 3],
    /// Physics steps per published frame.
    pub(super) steps_per_frame: u32,
    /// Lattice edge length, metres.
    pub(super) edge_length: f64,
    /// The thresholds' jitter seed.
    pub(super) seed: u64,
    /// The interactions' constants as the kernel uses them (f32).
    pub(super) material: Material,
    /// Per interaction kind (edge, body diagonal): stiffness, damping / Δt, rest length (f64, for
    /// the plain loop).
    pub(super) springs: [[f64; 3]; 2],
    /// The ground contact's constants, if there is a ground plane.
    pub(super) ground: Option<Ground>,
    /// Masses (8 per entity).
    pub(super) masses: usize,
    /// Per union: displacement from its node's rest position (`Grid::state`), metres. The pass
    /// moves it to the next step in place.
    pub(super) u: Vec<f32>,
    /// Per union: displacement over the last step, `x[n] − x[n−1]`, metres.
    pub(super) v: Vec<f32>,
    /// `u` of the step before, around the nodes whose sensors tripped in it only (copied by the
    /// pass, and by the step for the parts' edge slabs): what their splits move the unions from.
    pub(super) u_prev: Vec<f32>,
    /// `v` likewise.
    pub(super) v_prev: Vec<f32>,
    /// Per node slab: an edge slab of a part (see `kernel::pass::Part`).
    pub(super) edge_slab: Vec<bool>,
    /// Per node and plane: `1/M` of the union there, 0 if none.
    pub(super) inv_mass: Vec<f32>,
    /// Per node and slot: the plane of the slot's union, or EMPTY.
    pub(super) planes: Vec<u8>,
    /// Per row of 8 slots the pass reads, the one plane of its unions, or MIXED
    /// (`Grid::row_plane`); rows of empty slots alone say plane 0.
    pub(super) row_planes: Vec<u8>,
    /// Per pencil: planes in use at some node of it.
    pub(super) pencil_planes: Vec<u8>,
    /// Per node key: planes in use there.
    pub(super) node_planes: Vec<u8>,
    /// Per node group (8 nodes along x, `pencil · groups + group`): planes in use there.
    pub(super) group_planes: Vec<u8>,
    /// Per node and duplet slot: `trip² − (2·edge)²` rounded up to f32; +∞ once inactive, or when
    /// there is no duplet.
    pub(super) trip_level: Vec<f32>,
    /// Per node group, duplet slot and lane (`Grid::filter_at`): the trip level rounded down to
    /// bf16 (+∞ where it is). A sensor reads its exact level only where its distance passes this.
    pub(super) trip_filter: Vec<u16>,
    /// Per node group (`pencil · groups + group`): bit `ds` set where duplet slot `ds` has an
    /// active duplet in some lane.
    pub(super) group_live: Vec<u16>,
    /// Per cell: `8·entity`, or NONE for a ghost cell.
    pub(super) cell_mass: Vec<u32>,
    /// Per block of 8 cells: bit `l` set where cell `l` is an entity.
    pub(super) block_real: Vec<u8>,
    /// Rest x of node `i` at `GUARD + i` (f32, as the kernel adds it).
    pub(super) rest_x: Vec<f32>,
    /// Per pencil: rest coordinates (its y and z; x unused).
    pub(super) rest_pencil: Vec<[f32; 3]>,
    /// Per pencil: ground height minus the rest z.
    pub(super) ground_gap: Vec<f32>,
    /// Per node key: clamp index, or NONE.
    pub(super) node_clamp: Vec<u32>,
    /// Per pencil: some node of it is clamped.
    pub(super) pencil_clamped: Vec<bool>,
    /// The clamps of the parameters.
    pub(super) clamps: Vec<crate::params::Clamp>,
    /// Per clamp: displacement at the step being computed (refreshed each step, no allocation).
    pub(super) clamp_disp: Vec<[f32; 3]>,
    /// Per structure node: its node key (`Grid::node_row`).
    pub(super) node_key: Vec<u32>,
    /// Per node key: its structure node, or NONE.
    pub(super) key_struct: Vec<u32>,
    /// Per node key and duplet slot: the duplet, or NONE.
    pub(super) key_dup: Vec<u32>,
    /// Per duplet: index of its threshold in `trip_level`.
    pub(super) dup_trip_at: Vec<u32>,
    /// Per duplet: the squared distance past which its sensor trips, m².
    pub(super) dup_trip2: Vec<f64>,
    /// Per duplet: still active.
    pub(super) dup_active: Vec<bool>,
    /// `1 / (m + … + m)` per union size.
    pub(super) inv_count: [f32; CORNERS + 1],
    /// Every lane read alone (see [`World::set_union_shortcuts`]).
    pub(super) lane_by_lane: bool,
    /// The threads the pass runs on.
    pub(super) pool: Pool,
    /// Per part: its slabs, force rings, and what its pass found.
    pub(super) parts: Vec<Mutex<Part>>,
    /// This step's tripped nodes of every part: (structure node, node key, duplet slots).
    pub(super) trips: Vec<(u32, u32, u16)>,
    /// Per mass: rest position, metres.
    pub(super) rest: Vec<[f64; 3]>,
    /// Per mass: its mass, kg.
    pub(super) mass: Vec<f64>,
    /// Per node slot: the union label within the node.
    pub(super) slot_label: Vec<u8>,
    /// Per structure node: rest position, metres.
    pub(super) node_rest: Vec<[f64; 3]>,
    /// The elongation ε each duplet was built with (for inspection and tests).
    pub(super) dup_strain: Vec<f32>,
    /// Per mass: its union (the smallest mass id in it).
    pub(super) union_of: Vec<UnionId>,
    /// Per structure node: in `dirty`.
    pub(super) node_dirty: Vec<bool>,
    /// Structure nodes whose duplets were cut outside a step, to split.
    pub(super) dirty: Vec<u32>,
    /// The split events of the last step (or cut), reserved for the worst case.
    pub(super) events: Vec<SplitEvent>,
    /// The run's counters.
    pub(super) counters: PhysicsCounters,
}

/// See [`World::plain_parts`].
pub(crate) struct PlainParts<'a> {
    pub structure: &'a Structure,
    /// Per interaction kind (edge, body diagonal): stiffness, damping / Δt, rest length.
    pub springs: [[f64; 3]; 2],
    pub gravity: [f64; 3],
    /// Per duplet: the squared distance past which its sensor trips (+∞ when inactive).
    pub trip2: Vec<f64>,
}

/// A vector of `len` copies of `value` on huge pages where the kernel allows
/// ([`common::memory::huge_page_vec`]): the step streams tens of megabytes of these.
pub(super) fn huge_vec<T: Clone>(len: usize, value: T) -> Vec<T> {
    let mut v = common::memory::huge_page_vec(len);
    v.resize(len, value);
    v
}
