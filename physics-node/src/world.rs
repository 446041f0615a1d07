//! The simulation state and the step: forces, union integration, sensors, splits.

use crate::model::{FACE_PLUS, NONE, Structure, node_components};
use crate::params::{PhysicsParameters, dot, sub};
use crate::pool::{Pool, SyncPtr, balanced_ranges};
use common::ids::{EntityId, MassId, UnionId};
use common::lattice::{BODY_DIAGONALS, CORNER_OFFSETS, CORNERS, EDGES, MAX_UNION_MASSES};
use common::payload::{CONTRACT_VERSION, ModelHeader, ModelMass, Position, SplitEvent};
use std::ops::Range;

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
}

impl StabilityReport {
    /// `lhs / rhs`: below 1 is stable.
    pub fn ratio(&self) -> f64 {
        self.lhs / self.rhs
    }
}

/// The spring-damper force on mass `a` of an interaction between `a` and `b` (the force on `b` is its
/// opposite), directed along the axis.
///
/// `d = x_a − x_b`, `dd = (x_a − x_a[n−1]) − (x_b − x_b[n−1])` (the relative displacement over the last
/// step, i.e. relative velocity · Δt), `k` stiffness N/m, `z_dt = z/Δt` with `z` in N·s/m, `l0` rest
/// length. `F_a = −(k(|d| − l0) + z·(v_rel·u))·u`, `u = d/|d|`.
#[inline(always)]
pub fn interaction_force(d: [f64; 3], dd: [f64; 3], k: f64, z_dt: f64, l0: f64) -> [f64; 3] {
    let l2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
    // A zero-length interaction has no axis; `max` keeps it finite (force 0 · garbage = 0).
    let l = l2.sqrt().max(1e-300);
    let inv = 1.0 / l;
    let u = [d[0] * inv, d[1] * inv, d[2] * inv];
    let m = -(k * (l - l0) + z_dt * (dd[0] * u[0] + dd[1] * u[1] + dd[2] * u[2]));
    [u[0] * m, u[1] * m, u[2] * m]
}

/// One central-difference step: `x[n+1] = 2·x[n] − x[n−1] + a·Δt²`.
#[inline(always)]
pub fn verlet(x: [f64; 3], xp: [f64; 3], a: [f64; 3], dt2: f64) -> [f64; 3] {
    [
        2.0 * x[0] - xp[0] + a[0] * dt2,
        2.0 * x[1] - xp[1] + a[1] * dt2,
        2.0 * x[2] - xp[2] + a[2] * dt2,
    ]
}

#[derive(Debug, Clone, Copy)]
struct Material {
    k_e: f64,
    zdt_e: f64,
    l0_e: f64,
    k_d: f64,
    zdt_d: f64,
    l0_d: f64,
}

#[derive(Debug, Clone, Copy)]
struct Ground {
    height: f64,
    k: f64,
    zdt: f64,
    fdt: f64,
}

/// The Splitting-MAT simulation: masses, interactions, Mass-unions, duplets and their sensors.
///
/// Every step costs the same whatever has split (see the crate docs for the phases): a split only
/// relabels the masses of one node; inactive duplets keep being read, with an infinite threshold.
/// All memory is allocated by [`World::new`]; [`World::step`] allocates nothing.
#[derive(Debug)]
pub struct World {
    s: Structure,
    dt: f64,
    dt2: f64,
    gravity: [f64; 3],
    steps_per_frame: u32,
    edge_length: f64,
    seed: u64,
    material: Material,
    ground: Option<Ground>,
    masses: usize,
    /// Positions at step n, blocked structure-of-arrays (see [`storage`]).
    x: Vec<f64>,
    /// Positions at step n−1; overwritten with n+1, then swapped with `x`.
    xp: Vec<f64>,
    /// Force on each mass from its entity's interactions and the ground (storage layout).
    f: Vec<f64>,
    /// Per mass (storage layout): its union's acceleration for the next step, or, for a clamped
    /// mass, its next position.
    acc: Vec<f64>,
    /// Per node slot: storage index of the slot's mass.
    slot_idx: Vec<u32>,
    /// Per mass, lane layout (`storage / 3`): clamped (the next position is `acc`).
    pinned: Vec<bool>,
    /// Per face slot (see `Structure::face_dup`): squared trip distance of its duplet's sensor;
    /// +∞ once inactive, or when there is no duplet.
    face_thr: Vec<f64>,
    /// Per duplet: its face slot.
    dup_face: Vec<u32>,
    /// Per duplet: still active.
    dup_active: Vec<bool>,
    /// Whether the force kernel may use AVX2 (detected once; results are bit-identical either way).
    avx2: bool,
    pool: Pool,
    /// Per part of a job: the entity blocks it computes forces for.
    block_parts: Vec<Range<usize>>,
    /// Per part: the nodes it integrates and whose sensors it reads.
    node_parts: Vec<Range<usize>>,
    /// Per part: face slots whose sensor tripped this step, stored from the part's first face slot.
    tripped: Vec<u32>,
    /// Per part: how many face slots tripped this step.
    tripped_count: Vec<usize>,
    rest: Vec<[f64; 3]>,
    mass: Vec<f64>,
    /// Per node slot: the union label within the node.
    slot_label: Vec<u8>,
    /// Per node slot index `start + l`: 1 / summed mass of the node's union `l`.
    part_inv_mass: Vec<f64>,
    /// Per node: clamp index, or NONE.
    node_clamp: Vec<u32>,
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
    let k = 3.0 * m.edge_stiffness + m.diagonal_stiffness + kg;
    let z = 3.0 * m.edge_damping + m.diagonal_damping + zg;
    StabilityReport {
        lhs: k * dt * dt + 2.0 * z * dt,
        rhs: 4.0 * m.mass,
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
        let blocks = entities.div_ceil(LANES);
        let mut x = vec![0.0; blocks * BLOCK];
        // Padding lanes hold a cube at rest: zero force, never integrated.
        for ghost in entities..blocks * LANES {
            for (c, off) in CORNER_OFFSETS.iter().enumerate() {
                let i = storage(ghost * CORNERS + c);
                for a in 0..3 {
                    x[i + LANES * a] = f64::from(off[a]) * e;
                }
            }
        }
        for (m, r) in rest.iter().enumerate() {
            set3(&mut x, storage(m), *r);
        }
        let mut xp = x.clone();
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
                let i = storage(s.slot_mass[si] as usize);
                let xm = get3(&x, i);
                set3(&mut xp, i, [0, 1, 2].map(|a| xm[a] - v[a] * p.time_step));
            }
        }

        // Duplet thresholds.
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

        let mut w = Self {
            dt: p.time_step,
            dt2: p.time_step * p.time_step,
            gravity: p.gravity,
            steps_per_frame: p.steps_per_frame,
            edge_length: e,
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
            f: vec![0.0; blocks * BLOCK],
            acc: vec![0.0; blocks * BLOCK],
            slot_idx: s
                .slot_mass
                .iter()
                .map(|&m| storage(m as usize) as u32)
                .collect(),
            pinned: {
                let mut pinned = vec![false; blocks * BLOCK / 3];
                for (n, &c) in node_clamp.iter().enumerate() {
                    if c != NONE {
                        for si in s.node_start[n] as usize..s.node_start[n + 1] as usize {
                            pinned[lane_index(s.slot_mass[si] as usize)] = true;
                        }
                    }
                }
                pinned
            },
            masses,
            face_thr: s
                .face_dup
                .iter()
                .map(|&d| {
                    if d == NONE {
                        f64::INFINITY
                    } else {
                        dup_threshold2[d as usize]
                    }
                })
                .collect(),
            dup_face: {
                let mut df = vec![0u32; dups];
                for (fi, &d) in s.face_dup.iter().enumerate() {
                    if d != NONE {
                        df[d as usize] = fi as u32;
                    }
                }
                df
            },
            dup_active: vec![true; dups],
            avx2: avx2_available(),
            pool: Pool::new(1),
            block_parts: Vec::new(),
            node_parts: Vec::new(),
            tripped: vec![0; entities * 12],
            tripped_count: Vec::new(),
            mass: vec![p.material.mass; masses],
            slot_label: vec![0; masses],
            part_inv_mass: vec![0.0; masses],
            node_clamp,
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
            x,
            xp,
            rest,
            s,
        };
        let mut unions = 0u64;
        for n in 0..nodes {
            unions += w.relabel(n) as u64;
        }
        w.set_threads(1);
        // The first step integrates with the accelerations of the initial state.
        forces_portable(&mut w.f, &w.x, &w.xp, &w.material, w.ground.as_ref());
        w.accelerations();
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

    /// Runs the step's phases on `threads` threads (≥ 1; default 1). Results are bit-identical
    /// whatever the count: every phase is split into parts whose results do not depend on which
    /// thread computes them (forces per entity, integration per node, sensors per duplet; tripped
    /// sensors are merged in node order).
    pub fn set_threads(&mut self, threads: usize) {
        let parts = threads.max(1);
        self.pool = Pool::new(parts);
        let parts = self.pool.parts();
        let blocks = self.x.len() / BLOCK;
        self.block_parts = balanced_ranges(blocks, parts, |_| 1);
        let s = &self.s;
        self.node_parts = balanced_ranges(s.node_count(), parts, |n| {
            (s.node_start[n + 1] - s.node_start[n] + s.node_dup_start[n + 1] - s.node_dup_start[n])
                as usize
                + 2
        });
        self.tripped_count = vec![0; parts];
    }

    /// Threads the step runs on.
    pub fn threads(&self) -> usize {
        self.pool.parts()
    }

    /// Recomputes node `n`'s union labels from its active duplets, its union masses and the union id
    /// of its masses. Returns the number of unions at the node.
    fn relabel(&mut self, n: usize) -> usize {
        let s0 = self.s.node_start[n] as usize;
        let s1 = self.s.node_start[n + 1] as usize;
        let d0 = self.s.node_dup_start[n] as usize;
        let d1 = self.s.node_dup_start[n + 1] as usize;
        let active = &self.dup_active[d0..d1];
        let (labels, count) = node_components(s1 - s0, &self.s.dup_slots[d0..d1], |d| active[d]);
        let mut sum = [0.0f64; 8];
        let mut first = [NONE; 8];
        for (i, si) in (s0..s1).enumerate() {
            let l = labels[i] as usize;
            self.slot_label[si] = labels[i];
            let m = self.s.slot_mass[si];
            sum[l] += self.mass[m as usize];
            if first[l] == NONE {
                first[l] = m;
            }
        }
        for (i, si) in (s0..s1).enumerate() {
            let m = self.s.slot_mass[si] as usize;
            self.union_of[m] = UnionId(first[labels[i] as usize]);
            self.part_inv_mass[si] = if i < count { 1.0 / sum[i] } else { 0.0 };
        }
        count
    }

    /// Advances one step (`x[n] → x[n+1]`), reads every sensor and splits the unions whose duplets
    /// tripped. Returns the split events dated with the new step (sequence numbers assigned).
    pub fn step(&mut self) -> &[SplitEvent] {
        self.events.clear();
        // x[n+1] from the accelerations of step n, and at once the forces of step n+1.
        self.advance();
        self.counters.step += 1;
        self.sensors();
        self.split_dirty();
        // The unions' accelerations of step n+1 (after the splits): the next step integrates them.
        self.accelerations();
        &self.events
    }

    /// Entity blocks: `x[n+1] = 2x[n] − x[n−1] + a·Δt²` (or the clamp's position), then the forces of
    /// the new positions. Contiguous, SIMD across the 4 entities of a block.
    #[inline(never)]
    fn advance(&mut self) {
        let m = self.material;
        let g = self.ground;
        let avx2 = self.avx2;
        let dt2 = self.dt2;
        let f = SyncPtr(self.f.as_mut_ptr());
        let xp = SyncPtr(self.xp.as_mut_ptr());
        let (x, acc, pinned, parts) = (&self.x, &self.acc, &self.pinned, &self.block_parts);
        self.pool.run(&|part| {
            let r = parts[part].clone();
            let (lo, hi) = (r.start * BLOCK, r.end * BLOCK);
            // SAFETY: the parts' block ranges are disjoint and within `f` and `xp` (both as long
            // as `x`), and nothing else touches them during the job.
            let (fs, xps) = unsafe {
                (
                    std::slice::from_raw_parts_mut(f.ptr().add(lo), hi - lo),
                    std::slice::from_raw_parts_mut(xp.ptr().add(lo), hi - lo),
                )
            };
            let (xs, accs, pins) = (&x[lo..hi], &acc[lo..hi], &pinned[lo / 3..hi / 3]);
            #[cfg(target_arch = "x86_64")]
            if avx2 {
                // SAFETY: AVX2 was detected at run time (`avx2_available`).
                unsafe { advance_avx2(fs, xs, xps, accs, pins, dt2, &m, g.as_ref()) };
                return;
            }
            let _ = avx2;
            advance_portable(fs, xs, xps, accs, pins, dt2, &m, g.as_ref());
        });
        std::mem::swap(&mut self.x, &mut self.xp);
    }

    /// Per lattice node: the forces of its masses summed per union, times the union's inverse mass,
    /// plus gravity, written to every mass of the union (or the clamp's next position).
    #[inline(never)]
    fn accelerations(&mut self) {
        let g = self.gravity;
        let t_next = (self.counters.step + 1) as f64 * self.dt;
        for (d, c) in self.clamp_disp.iter_mut().zip(&self.clamps) {
            *d = c.displacement(t_next);
        }
        let acc_len = self.acc.len();
        let acc = SyncPtr(self.acc.as_mut_ptr());
        let f = &self.f;
        let (s, slot_idx, slot_label) = (&self.s, &self.slot_idx, &self.slot_label);
        let (inv_mass, node_clamp, clamp_disp) =
            (&self.part_inv_mass, &self.node_clamp, &self.clamp_disp);
        let (node_rest, parts) = (&self.node_rest, &self.node_parts);
        self.pool.run(&|part| {
            // Writes go only to the masses of this part's nodes: every mass belongs to exactly
            // one node and the parts' node ranges are disjoint.
            let put = |i: usize, p: [f64; 3]| {
                assert!(i + 2 * LANES < acc_len);
                // SAFETY: in bounds (checked) and owned by this part (above).
                unsafe {
                    *acc.ptr().add(i) = p[0];
                    *acc.ptr().add(i + LANES) = p[1];
                    *acc.ptr().add(i + 2 * LANES) = p[2];
                }
            };
            for n in parts[part].clone() {
                let s0 = s.node_start[n] as usize;
                let s1 = s.node_start[n + 1] as usize;
                let idx = &slot_idx[s0..s1];
                let labels = &slot_label[s0..s1];
                let clamp = node_clamp[n];
                if clamp != NONE {
                    let d = clamp_disp[clamp as usize];
                    let r = node_rest[n];
                    for &i in idx {
                        put(i as usize, [r[0] + d[0], r[1] + d[1], r[2] + d[2]]);
                    }
                    continue;
                }
                let mut sum = [[0.0f64; 3]; MAX_UNION_MASSES];
                for (&i, &l) in idx.iter().zip(labels) {
                    let l = l as usize & (MAX_UNION_MASSES - 1);
                    let fm = get3(f, i as usize);
                    sum[l][0] += fm[0];
                    sum[l][1] += fm[1];
                    sum[l][2] += fm[2];
                }
                for (&i, &l) in idx.iter().zip(labels) {
                    let l = l as usize & (MAX_UNION_MASSES - 1);
                    let inv = inv_mass[s0 + l];
                    put(
                        i as usize,
                        [
                            sum[l][0] * inv + g[0],
                            sum[l][1] * inv + g[1],
                            sum[l][2] * inv + g[2],
                        ],
                    );
                }
            }
        });
    }

    /// Reads every sensor, entity by entity: for each of its +x, +y, +z faces with a neighbour, the
    /// 4 duplets at the face's nodes (inactive ones carry an infinite threshold).
    #[inline(never)]
    fn sensors(&mut self) {
        let x = &self.x;
        let (next, parts) = (&self.s.entity_next, &self.block_parts);
        let entities = self.s.entity_cells.len();
        let thr_len = self.face_thr.len();
        let thr = SyncPtr(self.face_thr.as_mut_ptr());
        let trip_len = self.tripped.len();
        let tripped = SyncPtr(self.tripped.as_mut_ptr());
        let counts = SyncPtr(self.tripped_count.as_mut_ptr());
        let count_len = self.tripped_count.len();
        self.pool.run(&|part| {
            let r = parts[part].clone();
            let (e0, e1) = (
                (r.start * LANES).min(entities),
                (r.end * LANES).min(entities),
            );
            let mut count = 0usize;
            for e in e0..e1 {
                // The entity's corner rows (lane `e % 4` of its block) and its 12 face slots, as
                // fixed-size arrays: constant indices below, no bounds checks in the loop.
                let Some(xa) = block_of(x, e) else { continue };
                let la = e % LANES;
                let fi0 = e * 12;
                assert!(fi0 + 12 <= thr_len);
                // SAFETY: in bounds (checked); the face slots of entity `e` belong to this part
                // only (the parts' entity ranges are disjoint).
                let t = unsafe { &mut *(thr.ptr().add(fi0) as *mut [f64; 12]) };
                for axis in 0..3 {
                    let b = next[e][axis];
                    if b == NONE {
                        continue;
                    }
                    let Some(xb) = block_of(x, b as usize) else {
                        continue;
                    };
                    let lb = b as usize % LANES;
                    let bit = 1usize << axis;
                    for (k, &c) in FACE_PLUS[axis].iter().enumerate() {
                        let (ra, rb) = ((c ^ bit) * 3 * LANES + la, c * 3 * LANES + lb);
                        let d = [
                            xa[ra] - xb[rb],
                            xa[ra + LANES] - xb[rb + LANES],
                            xa[ra + 2 * LANES] - xb[rb + 2 * LANES],
                        ];
                        let l2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
                        let slot = axis * 4 + k;
                        if l2 > t[slot] {
                            t[slot] = f64::INFINITY;
                            let i = e0 * 12 + count;
                            assert!(i < trip_len);
                            // SAFETY: in bounds (checked); this part's region starts at its
                            // first face slot and holds at most its 12 slots per entity.
                            unsafe { *tripped.ptr().add(i) = (fi0 + slot) as u32 };
                            count += 1;
                        }
                    }
                }
            }
            assert!(part < count_len);
            // SAFETY: in bounds (checked); each part writes only its own count.
            unsafe { *counts.ptr().add(part) = count };
        });
        // Merge in part order; then the nodes in ascending order, whatever the thread count.
        for p in 0..self.tripped_count.len() {
            let start = (self.block_parts[p].start * LANES).min(entities) * 12;
            for i in start..start + self.tripped_count[p] {
                let d = self.s.face_dup[self.tripped[i] as usize] as usize;
                self.dup_active[d] = false;
                self.counters.active_duplets -= 1;
                self.counters.inactive_duplets += 1;
                let n = self.s.dup_node[d] as usize;
                if !self.node_dirty[n] {
                    self.node_dirty[n] = true;
                    self.dirty.push(n as u32);
                }
            }
        }
        // In place, no allocation: node order makes the events' order independent of the sensor
        // loop's order.
        self.dirty.sort_unstable();
    }

    /// Splits the unions of the dirty nodes, in node order, emitting one event per union that split.
    fn split_dirty(&mut self) {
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

    /// Inactivates every duplet for which `cut(duplet_index)` holds (as if its sensor tripped now)
    /// and splits the unions. Returns the events, dated with the current step.
    pub fn inactivate_duplets(&mut self, mut cut: impl FnMut(usize) -> bool) -> &[SplitEvent] {
        self.events.clear();
        for n in 0..self.s.node_count() {
            let mut tripped = false;
            for d in self.s.node_dup_start[n] as usize..self.s.node_dup_start[n + 1] as usize {
                if self.dup_active[d] && cut(d) {
                    self.dup_active[d] = false;
                    self.face_thr[self.dup_face[d] as usize] = f64::INFINITY;
                    self.counters.active_duplets -= 1;
                    self.counters.inactive_duplets += 1;
                    tripped = true;
                }
            }
            if tripped {
                self.dirty.push(n as u32);
                self.node_dirty[n] = true;
            }
        }
        self.split_dirty();
        // The next step integrates the new unions.
        self.accelerations();
        &self.events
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
        get3(&self.x, storage(m))
    }

    /// Position of mass `m` at the previous step (the integrator's `x[n−1]`), metres.
    pub fn previous_position(&self, m: usize) -> [f64; 3] {
        get3(&self.xp, storage(m))
    }

    /// Position of mass `m` at the current step as published (f32).
    #[inline]
    pub fn position_f32(&self, m: usize) -> Position {
        let i = storage(m);
        Position::new(
            self.x[i] as f32,
            self.x[i + LANES] as f32,
            self.x[i + 2 * LANES] as f32,
        )
    }

    /// Writes every mass's position (f32) into `out` (`out.len()` must be the mass count).
    pub fn write_positions(&self, out: &mut [Position]) {
        // Storage order: per block of 4 entities, per corner, x/y/z rows of 4 lanes.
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

/// Entities per block of the storage layout (one SIMD lane each).
const LANES: usize = 4;
/// f64s per block: 8 corners × 3 coordinates × 4 lanes.
const BLOCK: usize = CORNERS * 3 * LANES;

/// Storage index of mass `m`'s x coordinate (y and z follow at `+LANES`, `+2·LANES`).
///
/// Layout: blocks of 4 entities; in a block, corner-major, then coordinate, then the 4 entities
/// (lanes). The force kernel then reads each corner coordinate of 4 entities as one vector.
#[inline(always)]
fn storage(m: usize) -> usize {
    let e = m / CORNERS;
    let c = m % CORNERS;
    ((e / LANES) * CORNERS + c) * 3 * LANES + e % LANES
}

/// The storage block (4 entities) holding entity `e`, as a fixed-size array.
#[inline(always)]
fn block_of(x: &[f64], e: usize) -> Option<&[f64; BLOCK]> {
    let start = (e / LANES) * BLOCK;
    x.get(start..start + BLOCK).and_then(|b| b.try_into().ok())
}

#[inline(always)]
fn get3(v: &[f64], i: usize) -> [f64; 3] {
    // One bounds check for the three coordinates.
    let s = &v[i..i + 2 * LANES + 1];
    [s[0], s[LANES], s[2 * LANES]]
}

#[inline(always)]
fn set3(v: &mut [f64], i: usize, p: [f64; 3]) {
    v[i] = p[0];
    v[i + LANES] = p[1];
    v[i + 2 * LANES] = p[2];
}

fn avx2_available() -> bool {
    // `PHYSICS_NODE_PORTABLE=1` forces the portable kernel (to compare; results are identical).
    if std::env::var_os("PHYSICS_NODE_PORTABLE").is_some() {
        return false;
    }
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx2")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

fn forces_portable(f: &mut [f64], x: &[f64], xp: &[f64], m: &Material, g: Option<&Ground>) {
    forces_body(f, x, xp, m, g);
}

/// Lane-layout index of mass `m` (one entry per mass, in storage order).
#[inline(always)]
fn lane_index(m: usize) -> usize {
    let e = m / CORNERS;
    let c = m % CORNERS;
    ((e / LANES) * CORNERS + c) * LANES + e % LANES
}

/// Forces only (no integration), storage layout: for the initial state.
fn forces_body(f: &mut [f64], x: &[f64], xp: &[f64], m: &Material, g: Option<&Ground>) {
    for ((fb, xb), xpb) in f
        .chunks_exact_mut(BLOCK)
        .zip(x.chunks_exact(BLOCK))
        .zip(xp.chunks_exact(BLOCK))
    {
        block_forces(fb, xb, xpb, m, g);
    }
}

#[allow(clippy::too_many_arguments)]
fn advance_portable(
    f: &mut [f64],
    x: &[f64],
    xp: &mut [f64],
    acc: &[f64],
    pinned: &[bool],
    dt2: f64,
    m: &Material,
    g: Option<&Ground>,
) {
    advance_body(f, x, xp, acc, pinned, dt2, m, g);
}

/// The same code compiled with AVX2 enabled (4 entities per vector instead of 2). No FMA: every
/// operation rounds as in the portable build, so results are bit-identical.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[allow(clippy::too_many_arguments)]
unsafe fn advance_avx2(
    f: &mut [f64],
    x: &[f64],
    xp: &mut [f64],
    acc: &[f64],
    pinned: &[bool],
    dt2: f64,
    m: &Material,
    g: Option<&Ground>,
) {
    advance_body(f, x, xp, acc, pinned, dt2, m, g);
}

#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn advance_body(
    f: &mut [f64],
    x: &[f64],
    xp: &mut [f64],
    acc: &[f64],
    pinned: &[bool],
    dt2: f64,
    m: &Material,
    g: Option<&Ground>,
) {
    const ROWS: usize = CORNERS * 3;
    for ((((fb, xb), xpb), ab), pb) in f
        .chunks_exact_mut(BLOCK)
        .zip(x.chunks_exact(BLOCK))
        .zip(xp.chunks_exact_mut(BLOCK))
        .zip(acc.chunks_exact(BLOCK))
        .zip(pinned.chunks_exact(BLOCK / 3))
    {
        let mut p = [[0.0f64; LANES]; ROWS];
        let mut dv = [[0.0f64; LANES]; ROWS];
        for r in 0..ROWS {
            let c = r / 3;
            for l in 0..LANES {
                let i = r * LANES + l;
                let x0 = xb[i];
                let free = 2.0 * x0 - xpb[i] + ab[i] * dt2;
                let x1 = if pb[c * LANES + l] { ab[i] } else { free };
                xpb[i] = x1;
                p[r][l] = x1;
                dv[r][l] = x1 - x0;
            }
        }
        block_forces_of(fb, &p, &dv, m, g);
    }
}

/// The forces of 4 entities' 16 interactions (and the ground) on their 8 masses each.
#[inline(always)]
fn block_forces(fb: &mut [f64], xb: &[f64], xpb: &[f64], m: &Material, ground: Option<&Ground>) {
    const ROWS: usize = CORNERS * 3;
    let mut p = [[0.0f64; LANES]; ROWS];
    let mut dv = [[0.0f64; LANES]; ROWS];
    for r in 0..ROWS {
        for l in 0..LANES {
            p[r][l] = xb[r * LANES + l];
            dv[r][l] = xb[r * LANES + l] - xpb[r * LANES + l];
        }
    }
    block_forces_of(fb, &p, &dv, m, ground);
}

/// One interaction between corners `a` and `b` of the 4 entities of a block (one per lane).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn block_pair(
    acc: &mut [[f64; LANES]; CORNERS * 3],
    p: &[[f64; LANES]; CORNERS * 3],
    dv: &[[f64; LANES]; CORNERS * 3],
    a: usize,
    b: usize,
    k: f64,
    z_dt: f64,
    l0: f64,
) {
    let (a, b) = (a * 3, b * 3);
    for l in 0..LANES {
        let d = [
            p[a][l] - p[b][l],
            p[a + 1][l] - p[b + 1][l],
            p[a + 2][l] - p[b + 2][l],
        ];
        let dd = [
            dv[a][l] - dv[b][l],
            dv[a + 1][l] - dv[b + 1][l],
            dv[a + 2][l] - dv[b + 2][l],
        ];
        let f = interaction_force(d, dd, k, z_dt, l0);
        for i in 0..3 {
            acc[a + i][l] += f[i];
            acc[b + i][l] -= f[i];
        }
    }
}

/// The forces from positions `p` and last-step displacements `dv` (rows: corner × coordinate).
#[inline(always)]
fn block_forces_of(
    fb: &mut [f64],
    p: &[[f64; LANES]; CORNERS * 3],
    dv: &[[f64; LANES]; CORNERS * 3],
    m: &Material,
    ground: Option<&Ground>,
) {
    let acc = block_forces_rows(p, dv, m, ground);
    for r in 0..CORNERS * 3 {
        for l in 0..LANES {
            fb[r * LANES + l] = acc[r][l];
        }
    }
}

/// The forces from positions `p` and last-step displacements `dv`, as rows.
#[inline(always)]
fn block_forces_rows(
    p: &[[f64; LANES]; CORNERS * 3],
    dv: &[[f64; LANES]; CORNERS * 3],
    m: &Material,
    ground: Option<&Ground>,
) -> [[f64; LANES]; CORNERS * 3] {
    let mut acc = [[0.0f64; LANES]; CORNERS * 3];
    for [a, b] in EDGES {
        block_pair(
            &mut acc, p, dv, a as usize, b as usize, m.k_e, m.zdt_e, m.l0_e,
        );
    }
    for [a, b] in BODY_DIAGONALS {
        block_pair(
            &mut acc, p, dv, a as usize, b as usize, m.k_d, m.zdt_d, m.l0_d,
        );
    }
    if let Some(g) = ground {
        for c in 0..CORNERS {
            let r = c * 3;
            for l in 0..LANES {
                let pen = g.height - p[r + 2][l];
                let contact = pen > 0.0;
                let fz = acc[r + 2][l] + (g.k * pen - g.zdt * dv[r + 2][l]);
                let fx = acc[r][l] - g.fdt * dv[r][l];
                let fy = acc[r + 1][l] - g.fdt * dv[r + 1][l];
                acc[r + 2][l] = if contact { fz } else { acc[r + 2][l] };
                acc[r][l] = if contact { fx } else { acc[r][l] };
                acc[r + 1][l] = if contact { fy } else { acc[r + 1][l] };
            }
        }
    }
    acc
}
