//! The simulation state and the step: forces, union integration, sensors, splits.

use crate::kernel::{self, DUP_SLOTS, EMPTY, Ground, Layout, Material, Pass, Scratch, Shared};
use crate::model::{FACE_PLUS, NONE, Structure, node_components};
use crate::params::{PhysicsParameters, dot, sub};
use crate::pool::Pool;
use common::ids::{EntityId, MassId, UnionId};
use common::lattice::{CORNER_OFFSETS, CORNERS};
use common::payload::{CONTRACT_VERSION, ModelHeader, ModelMass, Position, SplitEvent};
use std::mem::MaybeUninit;
use std::ops::Range;
use std::sync::Mutex;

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

/// Squared interaction lengths are clamped to at least this (m²) before [`inv_sqrt`]: a
/// zero-length interaction has no axis, and its force comes out as 0.
pub const MIN_SQUARED_LENGTH: f64 = 1e-30;

/// `f64(1 / √f32(q))`: an estimate to about 1e-7, in f32 arithmetic (IEEE, correctly rounded, so
/// the same everywhere).
#[inline(always)]
pub fn rsqrt_seed(q: f64) -> f64 {
    f64::from(1.0f32 / (q as f32).sqrt())
}

/// `1/√q` for `q` ≥ [`MIN_SQUARED_LENGTH`], as the interaction kernel computes it: [`rsqrt_seed`]
/// refined by two Newton steps in f64, `y ← y·(1.5 − (h·y)·y)` with `h = 0.5·q` and the bracket
/// one fused multiply-add. Relative error a few f64 ulps; only correctly rounded IEEE operations
/// (no square root or division in f64), so every build and SIMD level gives the same bits.
#[inline(always)]
pub fn inv_sqrt(q: f64) -> f64 {
    let h = 0.5 * q;
    let y0 = rsqrt_seed(q);
    let y1 = y0 * (-(h * y0)).mul_add(y0, 1.5);
    y1 * (-(h * y1)).mul_add(y1, 1.5)
}

/// The spring-damper force on mass `a` of an interaction between `a` and `b` (the force on `b` is its
/// opposite), directed along the axis.
///
/// `d = x_a − x_b`, `dd = (x_a − x_a[n−1]) − (x_b − x_b[n−1])` (the relative displacement over the last
/// step, i.e. relative velocity · Δt), `k` stiffness N/m, `z_dt = z/Δt` with `z` in N·s/m, `l0` rest
/// length. `F_a = −(k(|d| − l0) + z·(v_rel·u))·u`, `u = d/|d|`, computed as `F_a = m·d` with
/// `m = (k(l0 − |d|) − z_dt·(dd·d)/|d|)/|d|`, `1/|d|` from [`inv_sqrt`], and the dot products and
/// the bracket as fused multiply-adds: the kernel's exact operations.
#[inline(always)]
pub fn interaction_force(d: [f64; 3], dd: [f64; 3], k: f64, z_dt: f64, l0: f64) -> [f64; 3] {
    let l2 = d[2].mul_add(d[2], d[1].mul_add(d[1], d[0] * d[0]));
    let q = if l2 > MIN_SQUARED_LENGTH {
        l2
    } else {
        MIN_SQUARED_LENGTH
    };
    let inv = inv_sqrt(q);
    let l = q * inv;
    // (k(l0 − l) − z·(v_rel·d)/|d|) / |d|, the force per unit of d.
    let dot = dd[2].mul_add(d[2], dd[1].mul_add(d[1], dd[0] * d[0]));
    let m = k.mul_add(l0 - l, -(z_dt * inv * dot)) * inv;
    [d[0] * m, d[1] * m, d[2] * m]
}

/// One central-difference step: `x[n+1] = 2·x[n] − x[n−1] + a·Δt²` (the last product and sum
/// one fused multiply-add, as the kernel does it).
#[inline(always)]
pub fn verlet(x: [f64; 3], xp: [f64; 3], a: [f64; 3], dt2: f64) -> [f64; 3] {
    [0, 1, 2].map(|i| a[i].mul_add(dt2, 2.0 * x[i] - xp[i]))
}

/// The Splitting-MAT simulation: masses, interactions, Mass-unions, duplets and their sensors.
///
/// A step's cost is bounded whatever has split (see the crate docs and `kernel`): a split only
/// changes the union codes of one node; inactive duplets keep being read, with an infinite
/// threshold; node groups that are intact, shattered or crossed by a crack sum their unions'
/// forces the short way, the others the general way, which bounds the cost. All memory is
/// allocated by [`World::new`] (and [`World::set_threads`]); [`World::step`] allocates nothing.
#[derive(Debug)]
pub struct World {
    s: Structure,
    lay: Layout,
    dt: f64,
    dt2: f64,
    gravity: [f64; 3],
    steps_per_frame: u32,
    edge_length: f64,
    origin: [f64; 3],
    seed: u64,
    material: Material,
    ground: Option<Ground>,
    masses: usize,
    /// Positions at step n (node-pencil layout, see `kernel`).
    x: Vec<f64>,
    /// Positions at step n−1; overwritten with n+1 by the pass, then swapped with `x`.
    xp: Vec<f64>,
    /// Per dense node and duplet slot: squared trip distance of the duplet's sensor, rounded up
    /// to f32 (half the memory traffic; a sensor trips when the f64 squared distance exceeds it);
    /// +∞ once inactive, or when there is no duplet.
    thr: Vec<f32>,
    /// Per dense node and corner slot: the union code (`kernel::code`).
    codes: Vec<u8>,
    /// Per dense node: clamp index, or NONE.
    dense_clamp: Vec<u32>,
    /// Per pencil: some node of it is clamped.
    pencil_clamped: Vec<bool>,
    /// Per dense cell: `8·entity`, or NONE for a ghost cell.
    cell_mass: Vec<u32>,
    /// Per dense node: its structure node, or NONE.
    dense_struct: Vec<u32>,
    /// Per structure node: its dense node.
    struct_dense: Vec<u32>,
    /// Per dense node and duplet slot: the duplet, or NONE.
    dense_dup: Vec<u32>,
    /// Per duplet: index of its threshold in `thr`.
    dup_thr: Vec<u32>,
    /// Per mass: index of its x coordinate in `x` (y, z at `+stride`, `+2·stride`).
    mass_index: Vec<u32>,
    /// Per duplet: still active.
    dup_active: Vec<bool>,
    /// `1 / (m + … + m)` per union size.
    inv_count: [f64; 16],
    /// Whether the union sums take their shortcuts (see [`World::set_union_shortcuts`]).
    shortcuts: bool,
    pool: Pool,
    /// Per part: its node slow rows.
    part_rows: Vec<Range<usize>>,
    scratch: Vec<Mutex<Scratch>>,
    /// This step's tripped nodes of every part: (structure node, dense node, duplet slots).
    trips: Vec<(u32, u32, u16)>,
    rest: Vec<[f64; 3]>,
    mass: Vec<f64>,
    /// Per node slot: the union label within the node.
    slot_label: Vec<u8>,
    clamps: Vec<crate::params::Clamp>,
    /// Per clamp: displacement at the step being computed (refreshed each step, no allocation).
    clamp_disp: Vec<[f64; 3]>,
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

        // The dense layout spans the bounding box; its size must fit the u32 indices.
        let lay = Layout::new(p.mask.size());
        if lay.len() >= u32::MAX as usize || lay.dense_nodes() * DUP_SLOTS >= u32::MAX as usize {
            return Err(BuildError::TooLarge {
                entities,
                max: entities * (u32::MAX as usize) / lay.len().max(1),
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
        let mut node_clamp = vec![NONE; nodes];
        for (n, r) in node_rest.iter().enumerate() {
            if let Some(i) = p.clamps.iter().position(|c| c.region.contains(*r)) {
                node_clamp[n] = i as u32;
            }
        }

        // Every slot of the box, ghosts and guards included, starts at its node's lattice position:
        // ghost cells are cubes at rest (zero force), never integrated.
        let mut x = huge_vec(lay.len(), 0.0);
        for pencil in 0..lay.pencils() {
            let (js, km) = (pencil / lay.nmid, pencil % lay.nmid);
            for q in 0..CORNERS {
                for a in 0..3 {
                    let row = lay.row(pencil, q, a);
                    for g in 0..lay.stride {
                        let i = g as f64 - kernel::ORIGIN as f64;
                        let c = match a {
                            0 => i,
                            _ if a == lay.slow => js as f64,
                            _ => km as f64,
                        };
                        x[row - kernel::ORIGIN + g] = p.origin[a] + c * e;
                    }
                }
            }
        }
        let mut mass_index = vec![0u32; masses];
        let mut cell_mass = vec![NONE; lay.dense_cells()];
        for (ent, cell) in s.entity_cells.iter().enumerate() {
            let cell = cell.map(|c| c as usize);
            cell_mass[lay.dense_cell(cell)] = (ent * CORNERS) as u32;
            for (q, off) in CORNER_OFFSETS.iter().enumerate() {
                let node = [0, 1, 2].map(|a| cell[a] + usize::from(off[a]));
                let i = lay.slot(node, q);
                mass_index[ent * CORNERS + q] = i as u32;
                debug_assert_eq!(get3(&x, i, lay.stride), rest[ent * CORNERS + q]);
            }
        }
        let mut xp = common::memory::huge_page_vec(x.len());
        xp.extend_from_slice(&x);
        for n in 0..nodes {
            let r = node_rest[n];
            let mut v = [0.0; 3];
            for iv in &p.initial_velocities {
                let d = sub(r, iv.centre);
                let dist = dot(d, d).sqrt();
                if dist <= iv.radius {
                    let scale = if iv.smooth && iv.radius.is_finite() {
                        0.5 * (1.0 + (std::f64::consts::PI * dist / iv.radius).cos())
                    } else {
                        1.0
                    };
                    v = iv.velocity.map(|c| c * scale);
                }
            }
            if node_clamp[n] != NONE {
                let c = &p.clamps[node_clamp[n] as usize];
                // So that x[0] − x[−1] is the clamp's own displacement over its first step.
                let d = c.displacement(p.time_step);
                v = d.map(|c| c / p.time_step);
            }
            for si in s.node_start[n] as usize..s.node_start[n + 1] as usize {
                let i = mass_index[s.slot_mass[si] as usize] as usize;
                let xm = get3(&x, i, lay.stride);
                set3(
                    &mut xp,
                    i,
                    lay.stride,
                    [0, 1, 2].map(|a| xm[a] - v[a] * p.time_step),
                );
            }
        }

        let dense_nodes = lay.dense_nodes();
        let mut dense_struct = vec![NONE; dense_nodes];
        let mut struct_dense = vec![0u32; nodes];
        let mut dense_clamp = vec![NONE; dense_nodes];
        let mut pencil_clamped = vec![false; lay.pencils()];
        for (n, c) in s.node_coords.iter().enumerate() {
            let node = c.map(|v| v as usize);
            let dn = lay.dense_node(node);
            dense_struct[dn] = n as u32;
            struct_dense[n] = dn as u32;
            if node_clamp[n] != NONE {
                dense_clamp[dn] = node_clamp[n];
                pencil_clamped[lay.pencil_of(node)] = true;
            }
        }

        // Duplet thresholds, at the duplet slot of their node: (axis, k) with A's corner
        // `FACE_PLUS[axis][k]` at the node.
        let dups = s.dup_slots.len();
        let mut dup_threshold2 = Vec::with_capacity(dups);
        let mut dup_strain = Vec::with_capacity(dups);
        let th = &p.thresholds;
        for n in 0..nodes {
            for d in s.node_dup_start[n] as usize..s.node_dup_start[n + 1] as usize {
                let mut eps = th.strain * (1.0 + th.jitter * jitter_unit(th.seed, d as u64));
                for w in &th.weak {
                    eps *= w.modulation(node_rest[n]);
                }
                let trip = 2.0 * e * (1.0 + eps);
                dup_threshold2.push(trip * trip);
                dup_strain.push(eps as f32);
            }
        }
        let mut thr = huge_vec(lay.thr_len(), f32::INFINITY);
        let mut dense_dup = vec![NONE; dense_nodes * DUP_SLOTS];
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
                    let dn = lay.dense_node(node);
                    let ti = lay.thr_row(lay.pencil_of(node), ds) + node[0];
                    dense_dup[dn * DUP_SLOTS + ds] = d;
                    dup_thr[d as usize] = ti as u32;
                    thr[ti] = f32_at_least(dup_threshold2[d as usize]);
                }
            }
        }
        let mut inv_count = [0.0f64; 16];
        let mut total = 0.0f64;
        for c in 1..=CORNERS {
            total += p.material.mass;
            inv_count[c] = 1.0 / total;
        }

        let mut w = Self {
            lay,
            dt: p.time_step,
            dt2: p.time_step * p.time_step,
            gravity: p.gravity,
            steps_per_frame: p.steps_per_frame,
            edge_length: e,
            origin: p.origin,
            seed: th.seed,
            material: Material {
                k_e: p.material.edge_stiffness,
                zdt_e: p.material.edge_damping / p.time_step,
                l0_e: e,
                k_d: p.material.diagonal_stiffness,
                zdt_d: p.material.diagonal_damping / p.time_step,
                l0_d: e * 3f64.sqrt(),
            },
            ground: p.ground.map(|g| Ground {
                height: g.height,
                k: g.stiffness,
                zdt: g.damping / p.time_step,
                fdt: g.friction / p.time_step,
            }),
            masses,
            x,
            xp,
            thr,
            codes: vec![EMPTY; dense_nodes * CORNERS],
            dense_clamp,
            pencil_clamped,
            cell_mass,
            dense_struct,
            struct_dense,
            dense_dup,
            dup_thr,
            mass_index,
            dup_active: vec![true; dups],
            inv_count,
            shortcuts: true,
            pool: Pool::new(1),
            part_rows: Vec::new(),
            scratch: Vec::new(),
            trips: Vec::with_capacity(nodes),
            mass: vec![p.material.mass; masses],
            slot_label: vec![0; masses],
            clamp_disp: vec![[0.0; 3]; p.clamps.len()],
            clamps: p.clamps.clone(),
            node_rest,
            dup_strain,
            union_of: vec![UnionId(0); masses],
            node_dirty: vec![false; nodes],
            dirty: Vec::with_capacity(nodes),
            // Each event turns one union into ≥ 2, so a run has at most masses − unions events,
            // and a step at most 4 per node (8 masses make at most 4 unions of ≥ 2 masses).
            events: Vec::new(),
            counters: PhysicsCounters::default(),
            rest,
            s,
        };
        let mut unions = 0u64;
        for n in 0..nodes {
            unions += w.relabel(n) as u64;
        }
        w.set_threads(1);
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

    /// Whether node groups whose nodes hold one union each, only single masses, or at most two
    /// unions each, sum their unions' forces the short way (default: yes). Both ways give the same
    /// bits; off, every group pays the general sums, the cost of a step where every group mixes
    /// unions — for tests and for benchmarking that worst case.
    #[doc(hidden)]
    pub fn set_union_shortcuts(&mut self, on: bool) {
        self.shortcuts = on;
    }

    /// Node groups (8 nodes along x) whose union forces were summed, since the last
    /// [`World::set_threads`], by each way: one union per node, single masses, at most two unions
    /// per node, the general sums. For tests and profiling.
    #[doc(hidden)]
    pub fn union_sum_paths(&self) -> [u64; 4] {
        let mut total = [0u64; 4];
        for sc in &self.scratch {
            let sc = sc.lock().unwrap_or_else(|p| p.into_inner());
            for (t, p) in total.iter_mut().zip(sc.paths) {
                *t += p;
            }
        }
        total
    }

    /// Runs the step on `threads` threads (≥ 1; default 1). Results are bit-identical whatever the
    /// count: each part takes a fixed range of node rows and computes exactly what one thread
    /// would for them (the forces of the entity row it shares with the part before are computed by
    /// both, identically); tripped sensors are merged in node order.
    pub fn set_threads(&mut self, threads: usize) {
        let parts = threads.max(1);
        self.pool = Pool::new(parts);
        let parts = self.pool.parts();
        let rows = self.lay.nslow;
        self.part_rows = (0..parts)
            .map(|p| p * rows / parts..(p + 1) * rows / parts)
            .collect();
        self.scratch = self
            .part_rows
            .iter()
            .map(|r| {
                Mutex::new(Scratch::new(
                    &self.lay,
                    r.len() * self.lay.nmid * self.lay.lp,
                ))
            })
            .collect();
    }

    /// Threads the step runs on.
    pub fn threads(&self) -> usize {
        self.pool.parts()
    }

    /// Recomputes node `n`'s union labels from its active duplets, its slots' codes and the union
    /// id of its masses. Returns the number of unions at the node.
    fn relabel(&mut self, n: usize) -> usize {
        let s0 = self.s.node_start[n] as usize;
        let s1 = self.s.node_start[n + 1] as usize;
        let d0 = self.s.node_dup_start[n] as usize;
        let d1 = self.s.node_dup_start[n + 1] as usize;
        let active = &self.dup_active[d0..d1];
        let (labels, count) = node_components(s1 - s0, &self.s.dup_slots[d0..d1], |d| active[d]);
        let mut first = [NONE; 8];
        for (i, si) in (s0..s1).enumerate() {
            let l = labels[i] as usize;
            self.slot_label[si] = labels[i];
            if first[l] == NONE {
                first[l] = self.s.slot_mass[si];
            }
        }
        for (i, si) in (s0..s1).enumerate() {
            let m = self.s.slot_mass[si] as usize;
            self.union_of[m] = UnionId(first[labels[i] as usize]);
        }
        let dn = self.struct_dense[n] as usize;
        let codes = kernel::node_codes(&self.s, n, &labels, count);
        self.codes[dn * CORNERS..(dn + 1) * CORNERS].copy_from_slice(&codes);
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
            *d = c.displacement(t_next);
        }
        {
            let pass = Pass {
                lay: &self.lay,
                s: &self.s,
                x: &self.x,
                xp: Shared::new(&mut self.xp),
                thr: &self.thr,
                codes: &self.codes,
                clamp: &self.dense_clamp,
                pencil_clamped: &self.pencil_clamped,
                clamp_disp: &self.clamp_disp,
                origin: self.origin,
                edge: self.edge_length,
                cell_mass: &self.cell_mass,
                out,
                material: self.material,
                ground: self.ground,
                gravity: self.gravity,
                dt2: self.dt2,
                inv_count: self.inv_count,
                dup_active: &self.dup_active,
                dense_struct: &self.dense_struct,
                dense_dup: &self.dense_dup,
                shortcuts: self.shortcuts,
            };
            let (rows, scratch) = (&self.part_rows, &self.scratch);
            self.pool.run(&|part| {
                let mut sc = scratch[part].lock().unwrap_or_else(|p| p.into_inner());
                kernel::run(&pass, rows[part].clone(), &mut sc);
            });
        }
        // The rows shared with a neighbouring part get their x[n+1] now that every part is done.
        let blk = kernel::pencil_block(&self.lay);
        self.trips.clear();
        for (part, rows) in self.part_rows.iter().enumerate() {
            let sc = self.scratch[part].lock().unwrap_or_else(|p| p.into_inner());
            for (row, b) in Scratch::deferred(&self.lay, rows).into_iter().flatten() {
                let from = b * self.lay.nmid * blk;
                let to = row * self.lay.nmid * blk;
                let n = self.lay.nmid * blk;
                self.xp[to..to + n].copy_from_slice(&sc.side[from..from + n]);
            }
            for &(dn, mask) in &sc.trips {
                self.trips.push((self.dense_struct[dn as usize], dn, mask));
            }
        }
        std::mem::swap(&mut self.x, &mut self.xp);
        // Splits in node order, whatever the thread count (no allocation: sorts in place).
        self.trips.sort_unstable();
        for i in 0..self.trips.len() {
            let (n, dn, mask) = self.trips[i];
            for ds in 0..DUP_SLOTS {
                if mask & (1 << ds) == 0 {
                    continue;
                }
                let d = self.dense_dup[dn as usize * DUP_SLOTS + ds] as usize;
                self.dup_active[d] = false;
                self.thr[self.dup_thr[d] as usize] = f32::INFINITY;
                self.counters.active_duplets -= 1;
                self.counters.inactive_duplets += 1;
            }
            self.split_node(n as usize);
        }
        self.counters.step += 1;
        &self.events
    }

    /// Splits the unions of the dirty nodes, in node order, emitting one event per union that split.
    fn split_dirty(&mut self) {
        self.dirty.sort_unstable();
        let mut i = 0;
        while i < self.dirty.len() {
            let n = self.dirty[i] as usize;
            self.node_dirty[n] = false;
            self.split_node(n);
            i += 1;
        }
        self.dirty.clear();
    }

    fn split_node(&mut self, n: usize) {
        let s0 = self.s.node_start[n] as usize;
        let s1 = self.s.node_start[n + 1] as usize;
        let k = s1 - s0;
        let mut old = [0u8; 8];
        old[..k].copy_from_slice(&self.slot_label[s0..s1]);
        let old_count = old[..k].iter().map(|&l| l as usize + 1).max().unwrap_or(0);
        let new_count = self.relabel(n);
        if new_count == old_count {
            return;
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

    /// Inactivates every duplet for which `cut(duplet_index)` holds (as if its sensor tripped at
    /// the current state) and splits the unions. Returns the events, dated with the current step;
    /// the next [`World::step`] moves the new unions. Positions are untouched.
    pub fn inactivate_duplets(&mut self, mut cut: impl FnMut(usize) -> bool) -> &[SplitEvent] {
        self.events.clear();
        for n in 0..self.s.node_count() {
            let mut tripped = false;
            for d in self.s.node_dup_start[n] as usize..self.s.node_dup_start[n + 1] as usize {
                if self.dup_active[d] && cut(d) {
                    self.dup_active[d] = false;
                    self.thr[self.dup_thr[d] as usize] = f32::INFINITY;
                    self.counters.active_duplets -= 1;
                    self.counters.inactive_duplets += 1;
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
        let m = &self.material;
        Some(PlainParts {
            structure: &self.s,
            springs: [[m.k_e, m.zdt_e, m.l0_e], [m.k_d, m.zdt_d, m.l0_d]],
            gravity: self.gravity,
            trip2: self
                .dup_thr
                .iter()
                .map(|&i| f64::from(self.thr[i as usize]))
                .collect(),
        })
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

    /// Position of mass `m` at the current step, metres.
    pub fn position(&self, m: usize) -> [f64; 3] {
        get3(&self.x, self.mass_index[m] as usize, self.lay.stride)
    }

    /// Position of mass `m` at the previous step (the integrator's `x[n−1]`), metres.
    pub fn previous_position(&self, m: usize) -> [f64; 3] {
        get3(&self.xp, self.mass_index[m] as usize, self.lay.stride)
    }

    /// Position of mass `m` at the current step as published (f32).
    #[inline]
    pub fn position_f32(&self, m: usize) -> Position {
        let p = self.position(m);
        Position::new(p[0] as f32, p[1] as f32, p[2] as f32)
    }

    /// Writes every mass's position (f32) into `out` (`out.len()` must be the mass count).
    pub fn write_positions(&self, out: &mut [Position]) {
        for (m, o) in out.iter_mut().enumerate().take(self.masses) {
            *o = self.position_f32(m);
        }
    }

    /// Velocity of mass `m` (backward difference over the last step), m/s.
    pub fn velocity(&self, m: usize) -> [f64; 3] {
        let (x, xp) = (self.position(m), self.previous_position(m));
        [0, 1, 2].map(|a| (x[a] - xp[a]) / self.dt)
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

#[inline(always)]
fn get3(v: &[f64], i: usize, stride: usize) -> [f64; 3] {
    [v[i], v[i + stride], v[i + 2 * stride]]
}

#[inline(always)]
fn set3(v: &mut [f64], i: usize, stride: usize, p: [f64; 3]) {
    v[i] = p[0];
    v[i + stride] = p[1];
    v[i + 2 * stride] = p[2];
}

/// The vector instructions the step uses (detected once; results are bit-identical whichever).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Simd {
    /// No vector extension beyond the target's baseline.
    Portable,
    /// x86_64 AVX2 (with FMA).
    Avx2,
    /// x86_64 AVX-512F.
    Avx512,
}

/// The vector instructions of this machine. `PHYSICS_NODE_SIMD=portable|avx2` caps them, to
/// compare (results are identical).
pub(crate) fn simd_level() -> Simd {
    static LEVEL: std::sync::OnceLock<Simd> = std::sync::OnceLock::new();
    *LEVEL.get_or_init(|| {
        let cap = std::env::var("PHYSICS_NODE_SIMD").unwrap_or_default();
        #[cfg(target_arch = "x86_64")]
        {
            if cap != "portable" && cap != "avx2" && std::arch::is_x86_feature_detected!("avx512f")
            {
                return Simd::Avx512;
            }
            if cap != "portable"
                && std::arch::is_x86_feature_detected!("avx2")
                && std::arch::is_x86_feature_detected!("fma")
            {
                return Simd::Avx2;
            }
        }
        let _ = cap;
        Simd::Portable
    })
}
