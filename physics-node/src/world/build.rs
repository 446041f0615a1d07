//! Building a [`World`] from parameters: their domains and stability checked ([`BuildError`]),
//! the model laid out for the kernel, the duplets' thresholds drawn, and the initial state set.

use super::stability::stability;
use super::state::{PhysicsCounters, World, huge_vec};
use crate::kernel::{DUP_SLOTS, EMPTY, GUARD, Grid, Ground, Material, PLANES};
use crate::lanes::LANES;
use crate::model::{FACE_PLUS, NONE, Structure};
use crate::params::{PhysicsParameters, dot};
use crate::pool::Pool;
use common::ids::UnionId;
use common::lattice::{CORNER_OFFSETS, CORNERS};
use common::random::splitmix64;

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

/// Uniform in [−1, 1] from a seed and an index.
fn jitter_unit(seed: u64, index: u64) -> f64 {
    // splitmix64: a tiny, well-mixed, portable hash.
    let h = splitmix64(seed ^ splitmix64(index));
    // 53 random bits → [0, 1), then → [−1, 1).
    ((h >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
}

/// Checks the parameters' domains and the per-mass stability bound.
fn check_parameters(p: &PhysicsParameters) -> Result<(), BuildError> {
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
            crate::params::WeakShape::Line { point, direction } => (point, direction, "direction"),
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
    Ok(())
}

impl World {
    /// Builds the model, checks the parameters (domains and the stability bound) and sets the initial
    /// state (step 0).
    pub fn new(p: &PhysicsParameters) -> Result<Self, BuildError> {
        check_parameters(p)?;
        let entities = p.mask.count();
        if entities == 0 {
            return Err(BuildError::Empty);
        }
        // Mass ids are u32 and 8 per entity.
        let max = (u32::MAX / 8) as usize - 1;
        if entities > max {
            return Err(BuildError::TooLarge { entities, max });
        }

        // The grid spans the bounding box; its size must fit the u32 indices, and a state array
        // must fit the i32 element offsets of the kernel's gathers (up to 7 planes' length past
        // a row's start).
        let g = Grid::new(p.mask.size());
        if g.state_len() > i32::MAX as usize || g.node_len() * DUP_SLOTS >= u32::MAX as usize {
            return Err(BuildError::TooLarge {
                entities,
                max: entities * (i32::MAX as usize) / g.state_len().max(1),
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
        let mut rest_x = vec![0.0f32; g.row_len];
        for (j, r) in rest_x.iter_mut().enumerate() {
            *r = (p.origin[0] + (j as f64 - GUARD as f64) * e) as f32;
        }
        let mut rest_pencil = vec![[0.0f32; 3]; g.pencils()];
        let mut ground_gap = vec![0.0f32; g.pencils()];
        for pencil in 0..g.pencils() {
            let (js, km) = (pencil / g.mid_nodes, pencil % g.mid_nodes);
            let mut r = [0.0f64; 3];
            r[g.slow_axis] = p.origin[g.slow_axis] + js as f64 * e;
            r[g.mid_axis] = p.origin[g.mid_axis] + km as f64 * e;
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
            cell_mass[g.cell_row(cell[g.slow_axis], cell[g.mid_axis]) + cell[0]] =
                (ent * CORNERS) as u32;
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
        let mut trip_level = huge_vec(g.trip_len(), f32::INFINITY);
        let mut key_dup = vec![NONE; g.node_len() * DUP_SLOTS];
        let mut dup_trip_at = vec![0u32; dups];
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
                    let ti = g.trip_row(g.pencil_of(node), ds) + node[0];
                    key_dup[key * DUP_SLOTS + ds] = d;
                    dup_trip_at[d as usize] = ti as u32;
                    trip_level[ti] = f32_at_least(dup_trip2[d as usize] - 4.0 * e * e);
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
            time_step: p.time_step,
            time_step_squared: (p.time_step * p.time_step) as f32,
            gravity: p.gravity,
            steps_per_frame: p.steps_per_frame,
            edge_length: e,
            seed: th.seed,
            material: Material {
                edge_stiffness: m.edge_stiffness as f32,
                edge_damping_dt: (m.edge_damping / p.time_step) as f32,
                edge_rest: e as f32,
                diagonal_stiffness: m.diagonal_stiffness as f32,
                diagonal_damping_dt: (m.diagonal_damping / p.time_step) as f32,
                diagonal_rest: (e * 3f64.sqrt()) as f32,
                edge_length: e as f32,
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
                stiffness: g.stiffness as f32,
                damping_dt: (g.damping / p.time_step) as f32,
                friction_dt: (g.friction / p.time_step) as f32,
            }),
            masses,
            u: huge_vec(len, 0.0),
            v: huge_vec(len, 0.0),
            u_prev: huge_vec(len, 0.0),
            v_prev: huge_vec(len, 0.0),
            edge_slab: vec![false; g.slow_nodes],
            inv_mass: huge_vec(g.inv_len(), 0.0),
            planes: vec![EMPTY; g.slot_len()],
            row_planes: vec![0; g.row_plane_len()],
            pencil_planes: vec![0; g.pencils()],
            node_planes: vec![0; g.node_len()],
            group_planes: vec![0; g.pencils() * g.groups],
            trip_filter: huge_vec(g.filter_len(), crate::lanes::bf16_at_most(f32::INFINITY)),
            group_live: vec![0; g.pencils() * g.groups],
            trip_level,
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
            dup_trip_at,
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
            structure: s,
            grid: g,
        };
        let mut unions = 0u64;
        for n in 0..nodes {
            unions += w.relabel(n) as u64;
        }
        for d in 0..dups {
            w.refresh_filter(w.dup_trip_at[d] as usize);
        }
        w.set_initial_velocities(p);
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

    /// Sets the initial velocities (`v = velocity · Δt`), node by node, for every union of the node.
    fn set_initial_velocities(&mut self, p: &PhysicsParameters) {
        for n in 0..self.structure.node_count() {
            let r = self.node_rest[n];
            let mut vel = [0.0; 3];
            for iv in &p.initial_velocities {
                if let Some(v) = iv.at(r) {
                    vel = v;
                }
            }
            let key = self.node_key[n] as usize;
            let mut step = vel.map(|c| (c * p.time_step) as f32);
            if self.node_clamp[key] != NONE {
                // So that x[0] − x[−1] is the clamp's own displacement over its first step.
                let c = &p.clamps[self.node_clamp[key] as usize];
                step = c.displacement(p.time_step).map(|c| c as f32);
            }
            let (pencil, i) = self.grid.key_node(key);
            for pl in 0..PLANES {
                if self.inv_mass[self.grid.inv_at(pl, pencil, i)] > 0.0 {
                    for a in 0..3 {
                        self.v[self.grid.state(pl, pencil, a) + i] = step[a];
                    }
                }
            }
        }
    }
}

/// The smallest f32 not below `v`.
fn f32_at_least(v: f64) -> f32 {
    let t = v as f32;
    if f64::from(t) < v { t.next_up() } else { t }
}
