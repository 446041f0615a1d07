//! The simulation state and the step: forces, union integration, sensors, splits.

use crate::kernel::node_forces;
use crate::kernel::pass::{self, Part, Pass};
use crate::kernel::{DUP_SLOTS, EMPTY, GUARD, Grid, Ground, Material, PLANES, Shared, one_plane};
use crate::lanes::LANES;
use crate::model::{FACE_PLUS, NONE, Structure, node_components};
use crate::params::{PhysicsParameters, dot};
use crate::pool::Pool;
use common::ids::{EntityId, MassId, UnionId};
use common::lattice::{CORNER_OFFSETS, CORNERS};
use common::payload::{CONTRACT_VERSION, ModelHeader, ModelMass, Position, SplitEvent};
use std::mem::MaybeUninit;
use std::sync::Mutex;

/// Parts of the step per thread when it runs on several (see [`World::set_threads`]). Each part
/// computes the entity slab before its first node slab again, so more parts cost a little more
/// work (the 70 × 70 × 10 block: 3 slabs of 70 with 4 parts) and balance better when a core is taken.
pub const PARTS_PER_THREAD: usize = 2;

/// Why a [`World`] cannot be built from some parameters.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BuildError {
    /// A parameter is out of its domain. `what` is the scenario key path (e.g. `material.mass`).
    #[error("{what}: expected {expected}, found {found}")]
    Invalid {
        /// Key path of the parameter.
        what: String,
        /// What was expected.
        expected: String,
        /// The value found.
        found: String,
    },
    /// The mask holds no entity.
    #[error("model: the voxel mask holds no entity")]
    Empty,
    /// The model is larger than the id space or the contract allows.
    #[error("model: {entities} entities is too many (at most {max})")]
    TooLarge {
        /// Entities requested.
        entities: usize,
        /// Limit.
        max: usize,
    },
    /// The per-mass stability bound of the central-difference scheme is violated.
    #[error(
        "unstable parameters: the stability bound k·Δt² + 2·z·Δt < 4·m (summed over the {interactions} interactions on mass {mass}) is violated: k·Δt² + 2·z·Δt = {lhs:.6e} kg, 4·m = {rhs:.6e} kg, over by {excess:.6e} kg ({percent:.1} %); lower stiffness or damping, raise the mass, or shorten time_step"
    )]
    Unstable {
        /// The first mass with the worst ratio.
        mass: u32,
        /// Interactions acting on it (edges, diagonals, ground contact).
        interactions: u32,
        /// `Σk·Δt² + 2·Σz·Δt`, kg.
        lhs: f64,
        /// `4·m`, kg.
        rhs: f64,
        /// `lhs − rhs`, kg.
        excess: f64,
        /// `100·(lhs − rhs)/rhs`.
        percent: f64,
    },
}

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

/// The stability margin of the parameters: the worst mass's `Σk·Δt² + 2·Σz·Δt` against `4·m`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StabilityReport {
    /// `Σk·Δt² + 2·Σz·Δt` of the worst mass, kg.
    pub lhs: f64,
    /// `4·m` of that mass, kg.
    pub rhs: f64,
    /// The same sum with the interactions between masses counted twice (the ground contact, an
    /// anchor, once), kg: see [`StabilityReport::coupled_ratio`].
    pub coupled_lhs: f64,
}

impl StabilityReport {
    /// `lhs / rhs`: the per-mass bound (a mass against fixed anchors), which the parameters must
    /// meet (below 1).
    pub fn ratio(&self) -> f64 {
        self.lhs / self.rhs
    }

    /// `coupled_lhs / rhs`: below 1 guarantees a stable network of coupled masses (Gershgorin: no
    /// mode of the assembled network is stiffer than twice the springs between its stiffest mass
    /// and the others, plus its anchors). Between this and the per-mass bound a run may or may
    /// not diverge (measured: the quick-start slab stays stable at 0.95 of the per-mass bound,
    /// the one-entity-thick tear sheet diverges above 0.7 of it); the node warns at start and
    /// stops with an error if it does.
    pub fn coupled_ratio(&self) -> f64 {
        self.coupled_lhs / self.rhs
    }
}

/// The slot (0..8) of mass `m` at its node: the entity touches the node with corner `7 − slot`.
#[inline(always)]
fn slot_of(m: u32) -> usize {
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
    s: Structure,
    g: Grid,
    dt: f64,
    dt2: f32,
    gravity: [f64; 3],
    steps_per_frame: u32,
    edge_length: f64,
    seed: u64,
    material: Material,
    /// Per interaction kind (edge, body diagonal): stiffness, damping / Δt, rest length (f64, for
    /// the plain loop).
    springs: [[f64; 3]; 2],
    ground: Option<Ground>,
    masses: usize,
    /// Per union: displacement from its node's rest position (`Grid::state`), metres.
    u: Vec<f32>,
    /// Per union: displacement over the last step, `x[n] − x[n−1]`, metres.
    v: Vec<f32>,
    /// `u` and `v` of the next step, written by the pass (then swapped with `u`, `v`).
    u_next: Vec<f32>,
    v_next: Vec<f32>,
    /// Per node and plane: `1/M` of the union there, 0 if none.
    inv_mass: Vec<f32>,
    /// Per node and slot: the plane of the slot's union, or EMPTY.
    planes: Vec<u8>,
    /// Per row of 8 slots the pass reads, the one plane of its unions, or MIXED
    /// (`Grid::row_plane`); rows of empty slots alone say plane 0.
    row_planes: Vec<u8>,
    /// Per pencil: planes in use at some node of it.
    pencil_planes: Vec<u8>,
    /// Per node key: planes in use there.
    node_planes: Vec<u8>,
    /// Per node group (8 nodes along x, `pencil · groups + group`): planes in use there.
    group_planes: Vec<u8>,
    /// Per node and duplet slot: `trip² − (2·edge)²` rounded up to f32; +∞ once inactive, or when
    /// there is no duplet.
    thr: Vec<f32>,
    /// Per node group and duplet slot (`(pencil · groups + group) · 12 + slot`): the smallest
    /// threshold of its 8 nodes, +∞ when none is active.
    thr_min: Vec<f32>,
    /// Per cell: `8·entity`, or NONE for a ghost cell.
    cell_mass: Vec<u32>,
    /// Per block of 8 cells: bit `l` set where cell `l` is an entity.
    block_real: Vec<u8>,
    rest_x: Vec<f32>,
    rest_pencil: Vec<[f32; 3]>,
    ground_gap: Vec<f32>,
    /// Per node key: clamp index, or NONE.
    node_clamp: Vec<u32>,
    /// Per pencil: some node of it is clamped.
    pencil_clamped: Vec<bool>,
    clamps: Vec<crate::params::Clamp>,
    /// Per clamp: displacement at the step being computed (refreshed each step, no allocation).
    clamp_disp: Vec<[f32; 3]>,
    /// Per structure node: its node key (`Grid::node_row`).
    node_key: Vec<u32>,
    /// Per node key: its structure node, or NONE.
    key_struct: Vec<u32>,
    /// Per node key and duplet slot: the duplet, or NONE.
    key_dup: Vec<u32>,
    /// Per duplet: index of its threshold in `thr`.
    dup_thr: Vec<u32>,
    /// Per duplet: the squared distance past which its sensor trips, m².
    dup_trip2: Vec<f64>,
    /// Per duplet: still active.
    dup_active: Vec<bool>,
    /// `1 / (m + … + m)` per union size.
    inv_count: [f32; CORNERS + 1],
    /// Every lane read alone (see [`World::set_union_shortcuts`]).
    lane_by_lane: bool,
    pool: Pool,
    /// Per part: its slabs, force rings, and what its pass found.
    parts: Vec<Mutex<Part>>,
    /// This step's tripped nodes of every part: (structure node, node key, duplet slots).
    trips: Vec<(u32, u32, u16)>,
    rest: Vec<[f64; 3]>,
    mass: Vec<f64>,
    /// Per node slot: the union label within the node.
    slot_label: Vec<u8>,
    node_rest: Vec<[f64; 3]>,
    /// The elongation ε each duplet was built with (for inspection and tests).
    dup_strain: Vec<f32>,
    union_of: Vec<UnionId>,
    node_dirty: Vec<bool>,
    dirty: Vec<u32>,
    events: Vec<SplitEvent>,
    counters: PhysicsCounters,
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
fn huge_vec<T: Clone>(len: usize, value: T) -> Vec<T> {
    let mut v = common::memory::huge_page_vec(len);
    v.resize(len, value);
    v
}

fn invalid(what: &str, expected: &str, found: impl std::fmt::Display) -> BuildError {
    BuildError::Invalid {
        what: what.to_owned(),
        expected: expected.to_owned(),
        found: found.to_string(),
    }
}

fn positive(what: &str, v: f64) -> Result<(), BuildError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(invalid(what, "a finite number > 0", v))
    }
}

fn non_negative(what: &str, v: f64) -> Result<(), BuildError> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(invalid(what, "a finite number ≥ 0", v))
    }
}

fn finite3(what: &str, v: [f64; 3]) -> Result<(), BuildError> {
    if v.iter().all(|c| c.is_finite()) {
        Ok(())
    } else {
        Err(invalid(what, "three finite numbers", format!("{v:?}")))
    }
}

/// splitmix64: a tiny, well-mixed, portable hash for the threshold jitter.
fn splitmix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Uniform in [−1, 1] from a seed and an index.
fn jitter_unit(seed: u64, index: u64) -> f64 {
    let h = splitmix64(seed ^ splitmix64(index));
    // 53 random bits → [0, 1), then → [−1, 1).
    ((h >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
}

/// Checks the per-mass stability bound of the parameters without building a model.
pub fn stability(p: &PhysicsParameters) -> StabilityReport {
    let m = &p.material;
    let dt = p.time_step;
    // Every mass of an entity carries 3 edges and 1 body diagonal, plus the ground contact if any.
    let (kg, zg) = p
        .ground
        .map(|g| (g.stiffness, g.damping + g.friction))
        .unwrap_or((0.0, 0.0));
    let k = 3.0 * m.edge_stiffness + m.diagonal_stiffness;
    let z = 3.0 * m.edge_damping + m.diagonal_damping;
    let inter = k * dt * dt + 2.0 * z * dt;
    let ground = kg * dt * dt + 2.0 * zg * dt;
    StabilityReport {
        lhs: inter + ground,
        rhs: 4.0 * m.mass,
        coupled_lhs: 2.0 * inter + ground,
    }
}

impl World {
    /// Builds the model, checks the parameters (domains and the stability bound) and sets the initial
    /// state (step 0).
    pub fn new(p: &PhysicsParameters) -> Result<Self, BuildError> {
        positive("model.edge_length", p.edge_length)?;
        finite3("model.origin", p.origin)?;
        positive("material.mass", p.material.mass)?;
        non_negative("material.edge_stiffness", p.material.edge_stiffness)?;
        non_negative("material.edge_damping", p.material.edge_damping)?;
        non_negative("material.diagonal_stiffness", p.material.diagonal_stiffness)?;
        non_negative("material.diagonal_damping", p.material.diagonal_damping)?;
        positive("thresholds.strain", p.thresholds.strain)?;
        if !(p.thresholds.jitter.is_finite() && (0.0..1.0).contains(&p.thresholds.jitter)) {
            return Err(invalid(
                "thresholds.jitter",
                "a number in [0, 1)",
                p.thresholds.jitter,
            ));
        }
        for (i, w) in p.thresholds.weak.iter().enumerate() {
            positive(&format!("thresholds.weak[{i}].width"), w.width)?;
            positive(&format!("thresholds.weak[{i}].factor"), w.factor)?;
            let (a, b, name) = match w.shape {
                crate::params::WeakShape::Plane { point, normal } => (point, normal, "normal"),
                crate::params::WeakShape::Line { point, direction } => {
                    (point, direction, "direction")
                }
            };
            finite3(&format!("thresholds.weak[{i}].point"), a)?;
            if dot(b, b).partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater)
                || !dot(b, b).is_finite()
            {
                return Err(invalid(
                    &format!("thresholds.weak[{i}].{name}"),
                    "a finite non-zero vector",
                    format!("{b:?}"),
                ));
            }
        }
        finite3("simulation.gravity", p.gravity)?;
        positive("simulation.time_step", p.time_step)?;
        if p.steps_per_frame == 0 {
            return Err(invalid("simulation.steps_per_frame", "an integer ≥ 1", 0));
        }
        if let Some(g) = &p.ground {
            if !g.height.is_finite() {
                return Err(invalid("ground.height", "a finite number", g.height));
            }
            non_negative("ground.stiffness", g.stiffness)?;
            non_negative("ground.damping", g.damping)?;
            non_negative("ground.friction", g.friction)?;
        }
        for (i, c) in p.clamps.iter().enumerate() {
            finite3(&format!("clamp[{i}].min"), c.region.min)?;
            finite3(&format!("clamp[{i}].max"), c.region.max)?;
            finite3(&format!("clamp[{i}].velocity"), c.velocity)?;
            non_negative(&format!("clamp[{i}].ramp"), c.ramp)?;
        }
        for (i, v) in p.initial_velocities.iter().enumerate() {
            finite3(&format!("impact[{i}].centre"), v.centre)?;
            finite3(&format!("impact[{i}].velocity"), v.velocity)?;
            finite3(&format!("impact[{i}].spin"), v.spin)?;
            if v.radius.is_nan() || v.radius <= 0.0 {
                return Err(invalid(
                    &format!("impact[{i}].radius"),
                    "a number > 0",
                    v.radius,
                ));
            }
        }
        let report = stability(p);
        if report.lhs.is_nan() || report.lhs >= report.rhs {
            let interactions = 4 + u32::from(p.ground.is_some());
            return Err(BuildError::Unstable {
                mass: 0,
                interactions,
                lhs: report.lhs,
                rhs: report.rhs,
                excess: report.lhs - report.rhs,
                percent: 100.0 * (report.lhs - report.rhs) / report.rhs,
            });
        }
        let entities = p.mask.count();
        if entities == 0 {
            return Err(BuildError::Empty);
        }
        // Mass ids are u32 and 8 per entity.
        let max = (u32::MAX / 8) as usize - 1;
        if entities > max {
            return Err(BuildError::TooLarge { entities, max });
        }

        // The grid spans the bounding box; its size must fit the u32 indices.
        let g = Grid::new(p.mask.size());
        if g.state_len() >= u32::MAX as usize || g.node_len() * DUP_SLOTS >= u32::MAX as usize {
            return Err(BuildError::TooLarge {
                entities,
                max: entities * (u32::MAX as usize) / g.state_len().max(1),
            });
        }

        let s = Structure::build(&p.mask, p.duplets);
        let masses = entities * CORNERS;
        let e = p.edge_length;
        let lattice =
            |c: [u32; 3]| -> [f64; 3] { [0, 1, 2].map(|a| p.origin[a] + f64::from(c[a]) * e) };
        let mut rest = Vec::with_capacity(masses);
        for cell in &s.entity_cells {
            for off in CORNER_OFFSETS {
                rest.push(lattice([0, 1, 2].map(|a| cell[a] + u32::from(off[a]))));
            }
        }
        let node_rest: Vec<[f64; 3]> = s.node_coords.iter().map(|&c| lattice(c)).collect();
        let nodes = s.node_count();

        // Rest coordinates as the kernel adds them to the displacements (f32).
        let mut rest_x = vec![0.0f32; g.row];
        for (j, r) in rest_x.iter_mut().enumerate() {
            *r = (p.origin[0] + (j as f64 - GUARD as f64) * e) as f32;
        }
        let mut rest_pencil = vec![[0.0f32; 3]; g.pencils()];
        let mut ground_gap = vec![0.0f32; g.pencils()];
        for pencil in 0..g.pencils() {
            let (js, km) = (pencil / g.nmid, pencil % g.nmid);
            let mut r = [0.0f64; 3];
            r[g.slow] = p.origin[g.slow] + js as f64 * e;
            r[g.mid] = p.origin[g.mid] + km as f64 * e;
            rest_pencil[pencil] = r.map(|c| c as f32);
            if let Some(gr) = &p.ground {
                ground_gap[pencil] = (gr.height - r[2]) as f32;
            }
        }

        let mut node_key = vec![0u32; nodes];
        let mut key_struct = vec![NONE; g.node_len()];
        let mut node_clamp = vec![NONE; g.node_len()];
        let mut pencil_clamped = vec![false; g.pencils()];
        for (n, c) in s.node_coords.iter().enumerate() {
            let node = c.map(|v| v as usize);
            let key = g.node_key(node);
            node_key[n] = key as u32;
            key_struct[key] = n as u32;
            if let Some(i) = p
                .clamps
                .iter()
                .position(|c| c.region.contains(node_rest[n]))
            {
                node_clamp[key] = i as u32;
                pencil_clamped[g.pencil_of(node)] = true;
            }
        }
        let mut cell_mass = vec![NONE; g.cell_len()];
        for (ent, cell) in s.entity_cells.iter().enumerate() {
            let cell = cell.map(|c| c as usize);
            cell_mass[g.cell_row(cell[g.slow], cell[g.mid]) + cell[0]] = (ent * CORNERS) as u32;
        }
        let block_real = cell_mass
            .chunks(LANES)
            .map(|b| {
                b.iter()
                    .enumerate()
                    .fold(0u8, |m, (l, &c)| m | u8::from(c != NONE) << l)
            })
            .collect();

        // Duplet thresholds, at the duplet slot of their node: (axis, k) with A's corner
        // `FACE_PLUS[axis][k]` at the node. The kernel compares `d² − (2e)²`, without
        // cancellation, against `trip² − (2e)²` rounded up to f32.
        let dups = s.dup_slots.len();
        let mut dup_trip2 = Vec::with_capacity(dups);
        let mut dup_strain = Vec::with_capacity(dups);
        let th = &p.thresholds;
        for n in 0..nodes {
            for d in s.node_dup_start[n] as usize..s.node_dup_start[n + 1] as usize {
                let mut eps = th.strain * (1.0 + th.jitter * jitter_unit(th.seed, d as u64));
                for w in &th.weak {
                    eps *= w.modulation(node_rest[n]);
                }
                let trip = 2.0 * e * (1.0 + eps);
                dup_trip2.push(trip * trip);
                dup_strain.push(eps as f32);
            }
        }
        let mut thr = huge_vec(g.thr_len(), f32::INFINITY);
        let mut key_dup = vec![NONE; g.node_len() * DUP_SLOTS];
        let mut dup_thr = vec![0u32; dups];
        for (ent, cell) in s.entity_cells.iter().enumerate() {
            let cell = cell.map(|c| c as usize);
            for axis in 0..3 {
                for (k, &c) in FACE_PLUS[axis].iter().enumerate() {
                    let d = s.face_dup[(ent * 3 + axis) * 4 + k];
                    if d == NONE {
                        continue;
                    }
                    let off = CORNER_OFFSETS[c];
                    let node = [0, 1, 2].map(|a| cell[a] + usize::from(off[a]));
                    let ds = axis * 4 + k;
                    let key = g.node_key(node);
                    let ti = g.thr_row(g.pencil_of(node), ds) + node[0];
                    key_dup[key * DUP_SLOTS + ds] = d;
                    dup_thr[d as usize] = ti as u32;
                    thr[ti] = f32_at_least(dup_trip2[d as usize] - 4.0 * e * e);
                }
            }
        }
        let mut inv_count = [0.0f32; CORNERS + 1];
        let mut total = 0.0f64;
        for c in 1..=CORNERS {
            total += p.material.mass;
            inv_count[c] = (1.0 / total) as f32;
        }
        let m = &p.material;
        let len = g.state_len();
        let mut w = Self {
            dt: p.time_step,
            dt2: (p.time_step * p.time_step) as f32,
            gravity: p.gravity,
            steps_per_frame: p.steps_per_frame,
            edge_length: e,
            seed: th.seed,
            material: Material {
                k_e: m.edge_stiffness as f32,
                zdt_e: (m.edge_damping / p.time_step) as f32,
                l0_e: e as f32,
                k_d: m.diagonal_stiffness as f32,
                zdt_d: (m.diagonal_damping / p.time_step) as f32,
                l0_d: (e * 3f64.sqrt()) as f32,
                edge: e as f32,
            },
            springs: [
                [m.edge_stiffness, m.edge_damping / p.time_step, e],
                [
                    m.diagonal_stiffness,
                    m.diagonal_damping / p.time_step,
                    e * 3f64.sqrt(),
                ],
            ],
            ground: p.ground.map(|g| Ground {
                k: g.stiffness as f32,
                zdt: (g.damping / p.time_step) as f32,
                fdt: (g.friction / p.time_step) as f32,
            }),
            masses,
            u: huge_vec(len, 0.0),
            v: huge_vec(len, 0.0),
            u_next: huge_vec(len, 0.0),
            v_next: huge_vec(len, 0.0),
            inv_mass: huge_vec(g.inv_len(), 0.0),
            planes: vec![EMPTY; g.slot_len()],
            row_planes: vec![0; g.row_plane_len()],
            pencil_planes: vec![0; g.pencils()],
            node_planes: vec![0; g.node_len()],
            group_planes: vec![0; g.pencils() * g.groups],
            thr_min: vec![f32::INFINITY; g.pencils() * g.groups * DUP_SLOTS],
            thr,
            cell_mass,
            block_real,
            rest_x,
            rest_pencil,
            ground_gap,
            node_clamp,
            pencil_clamped,
            clamp_disp: vec![[0.0; 3]; p.clamps.len()],
            clamps: p.clamps.clone(),
            node_key,
            key_struct,
            key_dup,
            dup_thr,
            dup_trip2,
            dup_active: vec![true; dups],
            inv_count,
            lane_by_lane: false,
            pool: Pool::new(1),
            parts: Vec::new(),
            trips: Vec::with_capacity(nodes),
            mass: vec![p.material.mass; masses],
            slot_label: vec![0; masses],
            node_rest,
            dup_strain,
            union_of: vec![UnionId(0); masses],
            node_dirty: vec![false; nodes],
            dirty: Vec::with_capacity(nodes),
            events: Vec::new(),
            counters: PhysicsCounters::default(),
            rest,
            s,
            g,
        };
        let mut unions = 0u64;
        for n in 0..nodes {
            unions += w.relabel(n) as u64;
        }
        for d in 0..dups {
            w.refresh_thr_min(w.dup_thr[d] as usize);
        }
        // Initial velocities (v = velocity · Δt), node by node, for every union of the node.
        for n in 0..nodes {
            let r = w.node_rest[n];
            let mut vel = [0.0; 3];
            for iv in &p.initial_velocities {
                if let Some(v) = iv.at(r) {
                    vel = v;
                }
            }
            let key = w.node_key[n] as usize;
            let mut step = vel.map(|c| (c * p.time_step) as f32);
            if w.node_clamp[key] != NONE {
                // So that x[0] − x[−1] is the clamp's own displacement over its first step.
                let c = &p.clamps[w.node_clamp[key] as usize];
                step = c.displacement(p.time_step).map(|c| c as f32);
            }
            let (pencil, i) = w.g.key_node(key);
            for pl in 0..PLANES {
                if w.inv_mass[w.g.inv_at(pl, pencil, i)] > 0.0 {
                    for a in 0..3 {
                        w.v[w.g.state(pl, pencil, a) + i] = step[a];
                    }
                }
            }
        }
        w.set_threads(1);
        // Each event turns one union into ≥ 2, so a run has at most masses − unions events,
        // and a step at most 4 per node (8 masses make at most 4 unions of ≥ 2 masses).
        let cap = (masses - unions as usize).min(4 * nodes);
        w.events = Vec::with_capacity(cap);
        w.counters = PhysicsCounters {
            step: 0,
            split_events: 0,
            active_duplets: dups as u64,
            inactive_duplets: 0,
            unions,
        };
        Ok(w)
    }

    /// Whether the kernel reads a block's corner (or a node group's sensor slot) as one vector
    /// where its 8 lanes' unions sit in one plane (default: yes). Off, every row takes the general
    /// path (by its lanes' planes), as where a crack runs through the block: the same bits, for
    /// tests and for benchmarking that worst case.
    #[doc(hidden)]
    pub fn set_union_shortcuts(&mut self, on: bool) {
        self.lane_by_lane = !on;
    }

    /// How split the layout is, for profiling: the fractions of node pencils and of node groups
    /// that use more than plane 0, and the planes in use per node group (1 intact, 8 shattered).
    #[doc(hidden)]
    pub fn layout_spread(&self) -> [f64; 3] {
        let many = |m: &[u8]| m.iter().filter(|&&p| p > 1).count() as f64 / m.len().max(1) as f64;
        let used: u64 = self
            .group_planes
            .iter()
            .map(|p| u64::from(p.count_ones()))
            .sum();
        let groups = self.group_planes.iter().filter(|&&p| p != 0).count().max(1);
        [
            many(&self.pencil_planes),
            many(&self.group_planes),
            used as f64 / groups as f64,
        ]
    }

    /// Rows of 8 lanes read, since the last [`World::set_threads`], as one vector and by the
    /// general path (by their lanes' planes). For tests and profiling.
    #[doc(hidden)]
    pub fn read_paths(&self) -> [u64; 2] {
        let mut total = [0u64; 2];
        for part in &self.parts {
            let part = part.lock().unwrap_or_else(|p| p.into_inner());
            for (t, p) in total.iter_mut().zip(part.paths) {
                *t += p;
            }
        }
        total
    }

    /// Runs the step on `threads` threads (≥ 1; default 1). Results are bit-identical whatever the
    /// count: each part takes a fixed range of slabs and computes exactly what one thread would for
    /// them (every union's force rows are written by one entity slab each, in a fixed order);
    /// tripped sensors are merged in node order. With several threads the step is cut into
    /// [`PARTS_PER_THREAD`] parts per thread, handed to whichever thread is free: a thread that
    /// loses its core to another process then holds up one part, not half the step.
    pub fn set_threads(&mut self, threads: usize) {
        // No more parts than slabs: a part without work is only a thread that waits.
        let threads = threads.max(1).min(self.g.nslow);
        self.pool = Pool::new(threads);
        let parts = if self.pool.threads() > 1 {
            (self.pool.threads() * PARTS_PER_THREAD).min(self.g.nslow)
        } else {
            1
        };
        let split = |n: usize, p: usize| p * n / parts..(p + 1) * n / parts;
        self.parts = (0..parts)
            .map(|p| {
                let node_slabs = split(self.g.nslow, p);
                let nodes = node_slabs.len() * self.g.nmid * self.g.groups * LANES;
                Mutex::new(Part {
                    node_slabs,
                    lo: vec![0.0; self.g.ring_len()],
                    hi: vec![0.0; self.g.ring_len()],
                    trips: Vec::with_capacity(nodes),
                    paths: [0; 2],
                })
            })
            .collect();
    }

    /// The bytes one step reads or writes in the engine's arrays, each counted once (what crosses
    /// the memory bus when nothing stays in cache): per node group and plane in use, `u`, `v` of
    /// step n read, of step n + 1 written, and `1/M` read; per pencil the plane bytes and node
    /// masks; per node group the 12 smallest thresholds; the cells; and the published positions.
    /// (The force rings stay in cache; a threshold row is read only where a distance passes its
    /// group's smallest threshold, or a crack runs by, and is not counted.) For the benchmark's
    /// GB/s.
    #[doc(hidden)]
    pub fn bytes_per_step(&self) -> u64 {
        let g = &self.g;
        let row = g.row as u64;
        let f = std::mem::size_of::<f32>() as u64;
        let planes: u64 = self
            .group_planes
            .iter()
            .map(|p| u64::from(p.count_ones()))
            .sum();
        let per_plane = (2 * 3 + 2 * 3 + 1) * LANES as u64 * f;
        let per_pencil = (PLANES as u64 + 1) * row + (g.groups * DUP_SLOTS) as u64 * f;
        let cells = (g.cell_len() * std::mem::size_of::<u32>()) as u64;
        let published = (self.masses * std::mem::size_of::<Position>()) as u64;
        planes * per_plane + g.pencils() as u64 * per_pencil + cells + published
    }

    /// Threads the step runs on.
    pub fn threads(&self) -> usize {
        self.pool.threads()
    }

    /// Recomputes node `n`'s union labels from its active duplets and the union id of its masses,
    /// and gives each union its plane (see `kernel`), with its `1/M`. Returns the number of unions
    /// at the node. Planes only ever gain unions, so no state is moved here.
    fn relabel(&mut self, n: usize) -> usize {
        let s0 = self.s.node_start[n] as usize;
        let s1 = self.s.node_start[n + 1] as usize;
        let d0 = self.s.node_dup_start[n] as usize;
        let d1 = self.s.node_dup_start[n + 1] as usize;
        let active = &self.dup_active[d0..d1];
        let (labels, count) = node_components(s1 - s0, &self.s.dup_slots[d0..d1], |d| active[d]);
        let mut first = [NONE; 8];
        let mut plane = [0u8; 8];
        let mut size = [0usize; 8];
        for (i, si) in (s0..s1).enumerate() {
            let l = labels[i] as usize;
            self.slot_label[si] = labels[i];
            size[l] += 1;
            if first[l] == NONE {
                let m = self.s.slot_mass[si];
                first[l] = m;
                // Label 0 holds the node's smallest slot: plane 0; any other union the plane of
                // its smallest slot.
                plane[l] = if l == 0 { 0 } else { slot_of(m) as u8 };
            }
        }
        let key = self.node_key[n] as usize;
        let (pencil, x) = self.g.key_node(key);
        for pl in 0..PLANES {
            self.inv_mass[self.g.inv_at(pl, pencil, x)] = 0.0;
        }
        self.node_planes[key] = 0;
        for (i, si) in (s0..s1).enumerate() {
            let m = self.s.slot_mass[si];
            let l = labels[i] as usize;
            self.union_of[m as usize] = UnionId(first[l]);
            self.planes[self.g.slot_row(pencil, slot_of(m)) + x] = plane[l];
            self.inv_mass[self.g.inv_at(usize::from(plane[l]), pencil, x)] =
                self.inv_count[size[l]];
            self.pencil_planes[pencil] |= 1 << plane[l];
            self.node_planes[key] |= 1 << plane[l];
            self.group_planes[pencil * self.g.groups + x / LANES] |= 1 << plane[l];
        }
        // The summaries of the rows through node x: per shift, the row from node
        // `LANES · gr + shift` holds x for one group `gr` at most.
        for shift in -1..=1isize {
            let Some(from) = x.checked_add_signed(-shift) else {
                continue;
            };
            let gr = from / LANES;
            if gr >= self.g.groups {
                continue;
            }
            for slot in 0..PLANES {
                let at = (self.g.slot_row(pencil, slot) + gr * LANES).wrapping_add_signed(shift);
                let mut b = [0u8; LANES];
                b.copy_from_slice(&self.planes[at..at + LANES]);
                self.row_planes[self.g.row_plane(pencil, slot, gr, shift)] = one_plane(b);
            }
        }
        count
    }

    /// Advances one step: reads every sensor at the current state (step `s`) and splits the unions
    /// whose duplets tripped, then moves every union with its summed force to step `s + 1`.
    /// Returns the split events, dated `s` (sequence numbers assigned).
    pub fn step(&mut self) -> &[SplitEvent] {
        self.advance(None)
    }

    /// [`World::step`], writing on the way the positions of step `s` (f32, every mass, by mass id)
    /// into `out`, e.g. a loaned shared-memory sample: the positions that the returned events are
    /// dated with. Every element of `out` is written.
    ///
    /// # Panics
    /// If `out.len()` is not the mass count.
    pub fn step_publishing(&mut self, out: &mut [MaybeUninit<Position>]) -> &[SplitEvent] {
        assert_eq!(out.len(), self.masses, "one position per mass");
        self.advance(Some(Shared::new(out)))
    }

    fn advance(&mut self, out: Option<Shared<MaybeUninit<Position>>>) -> &[SplitEvent] {
        self.events.clear();
        let t_next = (self.counters.step + 1) as f64 * self.dt;
        for (d, c) in self.clamp_disp.iter_mut().zip(&self.clamps) {
            *d = c.displacement(t_next).map(|v| v as f32);
        }
        {
            let pass = Pass {
                g: &self.g,
                u: &self.u,
                v: &self.v,
                u_next: Shared::new(&mut self.u_next),
                v_next: Shared::new(&mut self.v_next),
                inv_mass: &self.inv_mass,
                clamp: &self.node_clamp,
                pencil_clamped: &self.pencil_clamped,
                clamp_disp: &self.clamp_disp,
                gravity: self.gravity.map(|g| g as f32),
                dt2: self.dt2,
                planes: &self.planes,
                row_planes: &self.row_planes,
                pencil_planes: &self.pencil_planes,
                node_planes: &self.node_planes,
                group_planes: &self.group_planes,
                thr: &self.thr,
                thr_min: &self.thr_min,
                cell_mass: &self.cell_mass,
                block_real: &self.block_real,
                rest_x: &self.rest_x,
                rest_pencil: &self.rest_pencil,
                ground_gap: &self.ground_gap,
                material: self.material,
                ground: self.ground,
                out,
                lane_by_lane: self.lane_by_lane,
            };
            let parts = &self.parts;
            self.pool.run(parts.len(), &|part| {
                let mut part = parts[part].lock().unwrap_or_else(|p| p.into_inner());
                pass::run(&pass, &mut part);
            });
        }
        // Splits in node order, whatever the thread count (no allocation: sorts in place). Each
        // split node's unions are moved again, each with its own force.
        self.trips.clear();
        for part in &self.parts {
            let part = part.lock().unwrap_or_else(|p| p.into_inner());
            for &(key, mask) in &part.trips {
                self.trips.push((self.key_struct[key as usize], key, mask));
            }
        }
        self.trips.sort_unstable();
        for i in 0..self.trips.len() {
            let (n, key, mask) = self.trips[i];
            for ds in 0..DUP_SLOTS {
                if mask & (1 << ds) != 0 {
                    self.inactivate(self.key_dup[key as usize * DUP_SLOTS + ds] as usize);
                }
            }
            self.split_node(n as usize, true);
        }
        std::mem::swap(&mut self.u, &mut self.u_next);
        std::mem::swap(&mut self.v, &mut self.v_next);
        self.counters.step += 1;
        &self.events
    }

    /// Inactivates duplet `d` for good.
    fn inactivate(&mut self, d: usize) {
        if self.dup_active[d] {
            self.dup_active[d] = false;
            let ti = self.dup_thr[d] as usize;
            self.thr[ti] = f32::INFINITY;
            self.refresh_thr_min(ti);
            self.counters.active_duplets -= 1;
            self.counters.inactive_duplets += 1;
        }
    }

    /// Recomputes the group minimum of the threshold at index `ti` of `thr`.
    fn refresh_thr_min(&mut self, ti: usize) {
        let g = &self.g;
        let (row, x) = (ti / g.row, ti % g.row - GUARD);
        let (pencil, ds) = (row / DUP_SLOTS, row % DUP_SLOTS);
        let at = g.thr_row(pencil, ds) + x / LANES * LANES;
        let mut m = f32::INFINITY;
        for &t in &self.thr[at..at + LANES] {
            m = m.min(t);
        }
        self.thr_min[(pencil * g.groups + x / LANES) * DUP_SLOTS + ds] = m;
    }

    /// Splits the unions of the dirty nodes, in node order, emitting one event per union that split.
    fn split_dirty(&mut self) {
        self.dirty.sort_unstable();
        for i in 0..self.dirty.len() {
            let n = self.dirty[i] as usize;
            self.node_dirty[n] = false;
            self.split_node(n, false);
        }
        self.dirty.clear();
    }

    /// Re-forms node `n`'s unions from its active duplets: every new part takes the union's `u` and
    /// `v`, and one event per union that split is emitted. With `forces`, inside a step (after its
    /// pass), the node's unions are moved to step n + 1 again, each with its own force.
    fn split_node(&mut self, n: usize, forces: bool) {
        let s0 = self.s.node_start[n] as usize;
        let s1 = self.s.node_start[n + 1] as usize;
        let k = s1 - s0;
        let key = self.node_key[n] as usize;
        let (pencil, x) = self.g.key_node(key);
        let mut old = [0u8; 8];
        let mut old_plane = [0u8; 8];
        old[..k].copy_from_slice(&self.slot_label[s0..s1]);
        for i in 0..k {
            let slot = slot_of(self.s.slot_mass[s0 + i]);
            old_plane[i] = self.planes[self.g.slot_row(pencil, slot) + x];
        }
        let old_count = old[..k].iter().map(|&l| l as usize + 1).max().unwrap_or(0);
        let new_count = self.relabel(n);
        if new_count == old_count {
            return;
        }
        // Every new union takes the state of the union it came from (its plane is free: see
        // `relabel`).
        for i in 0..k {
            let slot = slot_of(self.s.slot_mass[s0 + i]);
            let now = self.planes[self.g.slot_row(pencil, slot) + x];
            if now != old_plane[i] {
                for a in 0..3 {
                    let from = self.g.state(usize::from(old_plane[i]), pencil, a) + x;
                    let to = self.g.state(usize::from(now), pencil, a) + x;
                    self.u[to] = self.u[from];
                    self.v[to] = self.v[from];
                }
            }
        }
        if forces {
            self.reintegrate(n);
        }
        self.counters.unions += (new_count - old_count) as u64;
        // Events are dated with the state the sensors read.
        let step = self.counters.step;
        for ol in 0..old_count as u8 {
            let mut ev = SplitEvent {
                step,
                ..Default::default()
            };
            let mut part_of_new = [u8::MAX; 8];
            let mut parts = 0u8;
            for i in 0..k {
                if old[i] != ol {
                    continue;
                }
                let nl = self.slot_label[s0 + i] as usize;
                if part_of_new[nl] == u8::MAX {
                    part_of_new[nl] = parts;
                    parts += 1;
                }
                let j = ev.mass_count as usize;
                ev.masses[j] = MassId(self.s.slot_mass[s0 + i]);
                ev.parts[j] = part_of_new[nl];
                ev.mass_count += 1;
            }
            if parts > 1 {
                ev.union = UnionId(ev.masses[0].0);
                ev.sequence = self.counters.split_events;
                self.counters.split_events += 1;
                // Capacity is reserved for the worst case; never reallocates.
                self.events.push(ev);
            }
        }
    }

    /// Moves node `n`'s unions from step n (`u`, `v`) to step n + 1 (`u_next`, `v_next`), each with
    /// the force of its own masses at step n (summed in ascending slot order), with the pass's
    /// arithmetic: after a split, the pass moved the unions as they were before it.
    fn reintegrate(&mut self, n: usize) {
        let s0 = self.s.node_start[n] as usize;
        let s1 = self.s.node_start[n + 1] as usize;
        let key = self.node_key[n] as usize;
        let (pencil, x) = self.g.key_node(key);
        let node = self.s.node_coords[n].map(|c| c as usize);
        let mut mass_force = [[0.0f32; 3]; CORNERS];
        node_forces::node_forces(
            &node_forces::State {
                g: &self.g,
                u: &self.u,
                v: &self.v,
                planes: &self.planes,
                ground_gap: &self.ground_gap,
                material: self.material,
                ground: self.ground,
            },
            node,
            &mut mass_force,
        );
        let mut sum = [[0.0f32; 3]; PLANES];
        for si in s0..s1 {
            let slot = slot_of(self.s.slot_mass[si]);
            let pl = usize::from(self.planes[self.g.slot_row(pencil, slot) + x]);
            for a in 0..3 {
                sum[pl][a] += mass_force[slot][a];
            }
        }
        let clamp = self.node_clamp[key];
        for (pl, f) in sum.iter().enumerate() {
            let inv = self.inv_mass[self.g.inv_at(pl, pencil, x)];
            if inv <= 0.0 {
                continue;
            }
            for a in 0..3 {
                let s = self.g.state(pl, pencil, a) + x;
                let (u, v) = (self.u[s], self.v[s]);
                let acc = f[a].mul_add(inv, self.gravity[a] as f32);
                let (mut u1, mut v1) = crate::lanes::verlet(u, v, acc, self.dt2);
                if clamp != NONE {
                    let d = self.clamp_disp[clamp as usize][a];
                    (u1, v1) = (d, d - u);
                }
                self.u_next[s] = u1;
                self.v_next[s] = v1;
            }
        }
    }

    /// Inactivates every duplet for which `cut(duplet_index)` holds (as if its sensor tripped at
    /// the current state) and splits the unions. Returns the events, dated with the current step;
    /// the next [`World::step`] moves the new unions. Positions are untouched.
    pub fn inactivate_duplets(&mut self, mut cut: impl FnMut(usize) -> bool) -> &[SplitEvent] {
        self.events.clear();
        for n in 0..self.s.node_count() {
            let mut tripped = false;
            for d in self.s.node_dup_start[n] as usize..self.s.node_dup_start[n + 1] as usize {
                if self.dup_active[d] && cut(d) {
                    self.inactivate(d);
                    tripped = true;
                }
            }
            if tripped && !self.node_dirty[n] {
                self.dirty.push(n as u32);
                self.node_dirty[n] = true;
            }
        }
        self.split_dirty();
        &self.events
    }

    /// What [`crate::plain::PlainLoop`] copies besides the public state, or `None` with a ground
    /// plane or clamps (which it does not model).
    pub(crate) fn plain_parts(&self) -> Option<PlainParts<'_>> {
        if self.ground.is_some() || !self.clamps.is_empty() {
            return None;
        }
        Some(PlainParts {
            structure: &self.s,
            springs: self.springs,
            gravity: self.gravity,
            trip2: (0..self.dup_trip2.len())
                .map(|d| {
                    if self.dup_active[d] {
                        self.dup_trip2[d]
                    } else {
                        f64::INFINITY
                    }
                })
                .collect(),
        })
    }

    /// Index of mass `m`'s union's x state (y at `+row`, z at `+2·row`), and its node's pencil and
    /// x index.
    #[inline]
    fn state_of(&self, m: usize) -> (usize, usize, usize) {
        let key = self.node_key[self.s.mass_node[m] as usize] as usize;
        let (pencil, x) = self.g.key_node(key);
        let pl = self.planes[self.g.slot_row(pencil, slot_of(m as u32)) + x];
        (self.g.state(usize::from(pl), pencil, 0) + x, pencil, x)
    }

    /// `u` (displacement from rest) and `v` (last step's displacement) of mass `m`'s union.
    fn uv(&self, m: usize) -> ([f32; 3], [f32; 3]) {
        let (s, _, _) = self.state_of(m);
        let r = self.g.row;
        (
            [self.u[s], self.u[s + r], self.u[s + 2 * r]],
            [self.v[s], self.v[s + r], self.v[s + 2 * r]],
        )
    }

    // ---- read access ----

    /// Counters.
    pub fn counters(&self) -> PhysicsCounters {
        self.counters
    }

    /// Number of masses.
    pub fn mass_count(&self) -> usize {
        self.masses
    }

    /// Number of entities.
    pub fn entity_count(&self) -> usize {
        self.s.entity_cells.len()
    }

    /// Number of lattice nodes holding masses.
    pub fn node_count(&self) -> usize {
        self.s.node_count()
    }

    /// Number of duplets.
    pub fn duplet_count(&self) -> usize {
        self.s.dup_slots.len()
    }

    /// Physics step, seconds.
    pub fn time_step(&self) -> f64 {
        self.dt
    }

    /// Frame period, steps.
    pub fn steps_per_frame(&self) -> u32 {
        self.steps_per_frame
    }

    /// Simulated time of the current state, seconds.
    pub fn time(&self) -> f64 {
        self.counters.step as f64 * self.dt
    }

    /// Position of mass `m` at the current step (its rest position plus its union's
    /// displacement), metres.
    pub fn position(&self, m: usize) -> [f64; 3] {
        let (u, _) = self.uv(m);
        let r = self.rest[m];
        [0, 1, 2].map(|a| r[a] + f64::from(u[a]))
    }

    /// Position of mass `m` at the previous step (`x[n] − v`), metres.
    pub fn previous_position(&self, m: usize) -> [f64; 3] {
        let (u, v) = self.uv(m);
        let r = self.rest[m];
        [0, 1, 2].map(|a| r[a] + (f64::from(u[a]) - f64::from(v[a])))
    }

    /// Position of mass `m` at the current step as published (f32: the rest coordinate in f32
    /// plus the displacement, as the kernel writes it).
    #[inline]
    pub fn position_f32(&self, m: usize) -> Position {
        let (s, pencil, x) = self.state_of(m);
        let r = self.g.row;
        let rest = self.rest_pencil[pencil];
        Position::new(
            self.rest_x[GUARD + x] + self.u[s],
            rest[1] + self.u[s + r],
            rest[2] + self.u[s + 2 * r],
        )
    }

    /// The state of mass `m`'s union as the kernel holds it: displacement from rest and
    /// displacement over the last step (f32), metres.
    pub fn displacements(&self, m: usize) -> ([f32; 3], [f32; 3]) {
        self.uv(m)
    }

    /// Writes every mass's position (f32) into `out` (`out.len()` must be the mass count).
    pub fn write_positions(&self, out: &mut [Position]) {
        for (m, o) in out.iter_mut().enumerate().take(self.masses) {
            *o = self.position_f32(m);
        }
    }

    /// Velocity of mass `m` (backward difference over the last step), m/s.
    pub fn velocity(&self, m: usize) -> [f64; 3] {
        let (_, v) = self.uv(m);
        v.map(|c| f64::from(c) / self.dt)
    }

    /// Inertia of mass `m`, kg.
    pub fn mass(&self, m: usize) -> f64 {
        self.mass[m]
    }

    /// Rest position of mass `m`.
    pub fn rest_position(&self, m: usize) -> [f64; 3] {
        self.rest[m]
    }

    /// The lattice node (index into the node table) that mass `m` sits at.
    pub fn node_of(&self, m: usize) -> usize {
        self.s.mass_node[m] as usize
    }

    /// Lattice cell `(i, j, k)` of entity `e`.
    pub fn entity_cell(&self, e: usize) -> [u32; 3] {
        self.s.entity_cells[e]
    }

    /// The union of every mass (its smallest mass id), indexed by mass.
    pub fn union_ids(&self) -> &[UnionId] {
        &self.union_of
    }

    /// Whether the face between entity `e` and its neighbour across `+axis` is still "sewn": at all 4
    /// of its corners the two entities' masses share a union (the topology node's rule). `None` when
    /// there is no neighbour.
    pub fn face_sewn(&self, e: usize, axis: usize) -> Option<bool> {
        let b = self.s.entity_next[e][axis];
        if b == NONE {
            return None;
        }
        let bit = 1usize << axis;
        Some((0..CORNERS).filter(|c| c & bit != 0).all(|c| {
            self.union_of[e * CORNERS + c] == self.union_of[b as usize * CORNERS + (c ^ bit)]
        }))
    }

    /// The fragments: connected components of entities through sewn faces. Returns the fragment
    /// (its smallest entity id) of every entity. O(entities): for statistics, not per step.
    pub fn fragments(&self) -> Vec<u32> {
        let n = self.entity_count();
        let mut parent: Vec<u32> = (0..n as u32).collect();
        fn find(p: &mut [u32], mut a: u32) -> u32 {
            while p[a as usize] != a {
                p[a as usize] = p[p[a as usize] as usize];
                a = p[a as usize];
            }
            a
        }
        for e in 0..n {
            for axis in 0..3 {
                if self.face_sewn(e, axis) == Some(true) {
                    let b = self.s.entity_next[e][axis];
                    let (ra, rb) = (find(&mut parent, e as u32), find(&mut parent, b));
                    if ra != rb {
                        parent[ra.max(rb) as usize] = ra.min(rb);
                    }
                }
            }
        }
        (0..n as u32).map(|e| find(&mut parent, e)).collect()
    }

    /// Total momentum `Σ m·v`, kg·m/s.
    pub fn momentum(&self) -> [f64; 3] {
        let mut p = [0.0; 3];
        for m in 0..self.masses {
            let v = self.velocity(m);
            for a in 0..3 {
                p[a] += self.mass[m] * v[a];
            }
        }
        p
    }

    /// Kinetic energy `Σ ½·m·|v|²` (equal to the unions' energy, since a union's masses share one
    /// velocity), joules. O(masses): call it at a low rate.
    pub fn kinetic_energy(&self) -> f64 {
        let mut e = 0.0;
        for m in 0..self.masses {
            let v = self.velocity(m);
            e += 0.5 * self.mass[m] * dot(v, v);
        }
        e
    }

    /// Whether duplet `d` is still active.
    pub fn duplet_active(&self, d: usize) -> bool {
        self.dup_active[d]
    }

    /// Rest position of the node of duplet `d` (where the duplet ties its union).
    pub fn duplet_position(&self, d: usize) -> [f64; 3] {
        let n = self
            .s
            .node_dup_start
            .partition_point(|&start| start as usize <= d)
            - 1;
        self.node_rest[n]
    }

    /// The elongation threshold ε of duplet `d` (see [`crate::params::ThresholdField`]).
    pub fn duplet_strain(&self, d: usize) -> f64 {
        f64::from(self.dup_strain[d])
    }

    /// The two sensor masses of duplet `d`.
    pub fn duplet_sensor(&self, d: usize) -> [MassId; 2] {
        self.s.dup_sensor[d].map(MassId)
    }

    /// Axis (0 = x, 1 = y, 2 = z) of the shared face normal of duplet `d`.
    pub fn duplet_axis(&self, d: usize) -> usize {
        usize::from(self.s.dup_axis[d])
    }

    /// The model message's payload: every mass's rest position, entity, corner and initial union.
    /// Call before the first step (the initial unions are the current ones).
    pub fn model_masses(&self) -> Vec<ModelMass> {
        (0..self.masses)
            .map(|m| {
                let r = self.rest[m];
                ModelMass {
                    rest: Position::new(r[0] as f32, r[1] as f32, r[2] as f32),
                    entity: EntityId((m / CORNERS) as u32),
                    corner: (m % CORNERS) as u32,
                    initial_union: self.union_of[m],
                }
            })
            .collect()
    }

    /// The model message's header. `scenario_digest` names the scenario file's bytes (BLAKE3).
    pub fn model_header(&self, scenario_digest: [u8; 32]) -> ModelHeader {
        ModelHeader {
            contract_version: CONTRACT_VERSION,
            mass_count: self.masses as u32,
            entity_count: self.entity_count() as u32,
            union_count: self.counters.unions as u32,
            time_step: self.dt,
            steps_per_frame: self.steps_per_frame,
            edge_length: self.edge_length as f32,
            seed: self.seed,
            scenario_digest,
            flags: 0,
            reserved: 0,
        }
    }
}

/// The smallest f32 not below `v`.
fn f32_at_least(v: f64) -> f32 {
    let t = v as f32;
    if f64::from(t) < v { t.next_up() } else { t }
}
