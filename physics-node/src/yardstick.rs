//! A plain single-threaded loop over the engine's work: the benchmark's yardstick.
//!
//! On a shared machine absolute steps/s move with the neighbours' load (±20–40 % here), so the
//! physics' speed bars are set against this loop: the benchmark times it alternating with the
//! engine, so that both see the same load, and reports the engine's speed as a ratio to it
//! (`engine_over_plain`, per state). README says what it reaches on the machine at hand.
//!
//! The loop is what one writes first, with the same model, state and results as the [`World`] it is
//! built from (to the rounding of the engine's f32 state and arithmetic, within 1e-6 m over 150
//! steps of a struck block: it uses f64, the textbook formulas, a square root and a division per
//! interaction, and no fused multiply-adds): positions and previous positions as `[f64; 3]` per
//! mass id; every step (1) every position as f32 into the published sample, (2) every active
//! duplet's sensor, splitting the unions of the nodes that tripped, (3) per entity its 16
//! interactions, summed per corner and added to the corner mass's union, (4) per union one
//! acceleration, and per mass the Störmer–Verlet update with its union's. No SIMD code, no data
//! layout beyond arrays by mass id and union, whatever the compiler vectorises by itself.
//!
//! Models with a ground plane or clamps are not supported (the benchmark's boxes have neither).

use crate::model::{Structure, node_components};
use crate::params::{dot, sub};
use crate::world::World;
use common::lattice::{BODY_DIAGONALS, CORNERS, EDGES};
use common::payload::Position;

/// The plain loop's state; see the module docs.
#[derive(Debug, Clone)]
pub struct PlainLoop {
    structure: Structure,
    /// Per mass: position at the current step and at the one before, metres.
    position: Vec<[f64; 3]>,
    previous: Vec<[f64; 3]>,
    /// Per interaction kind (edge, body diagonal): stiffness, damping / Δt, rest length.
    springs: [[f64; 3]; 2],
    gravity: [f64; 3],
    /// Δt², s².
    time_step_squared: f64,
    mass: Vec<f64>,
    /// Per duplet: active, its two sensor masses, its squared trip distance.
    active: Vec<bool>,
    sensor: Vec<[u32; 2]>,
    trip2: Vec<f64>,
    dup_node: Vec<u32>,
    /// Per mass: its union (the smallest mass id).
    union_of: Vec<u32>,
    /// Per mass: the index of its union, unions numbered by their smallest mass id.
    union_index: Vec<u32>,
    /// Per union: 1 / its mass, and its summed force (then acceleration) this step.
    inv_mass: Vec<f64>,
    union_force: Vec<[f64; 3]>,
    /// Nodes with a tripped sensor this step.
    dirty: Vec<u32>,
    step: u64,
}

impl PlainLoop {
    /// The plain loop at `world`'s current state, or `None` if the world has a ground plane or
    /// clamps.
    pub fn new(world: &World) -> Option<Self> {
        let plain = world.plain_parts()?;
        let masses = world.mass_count();
        let duplets = world.duplet_count();
        let s = plain.structure.clone();
        let mut dup_node = vec![0u32; duplets];
        for n in 0..s.node_count() {
            for d in s.node_dup_start[n]..s.node_dup_start[n + 1] {
                dup_node[d as usize] = n as u32;
            }
        }
        let mut me = Self {
            position: (0..masses).map(|m| world.position(m)).collect(),
            previous: (0..masses).map(|m| world.previous_position(m)).collect(),
            springs: plain.springs,
            gravity: plain.gravity,
            time_step_squared: world.time_step() * world.time_step(),
            mass: (0..masses).map(|m| world.mass(m)).collect(),
            active: (0..duplets).map(|d| world.duplet_active(d)).collect(),
            sensor: s.dup_sensor.clone(),
            trip2: plain.trip2,
            dup_node,
            union_of: world.union_ids().iter().map(|u| u.0).collect(),
            union_index: vec![0; masses],
            inv_mass: Vec::with_capacity(masses),
            union_force: Vec::with_capacity(masses),
            dirty: Vec::with_capacity(s.node_count()),
            step: world.counters().step,
            structure: s,
        };
        me.rebuild_unions();
        Some(me)
    }

    /// The union numbering from `union_of` (no allocation: the vectors have their capacity).
    fn rebuild_unions(&mut self) {
        self.inv_mass.clear();
        for m in 0..self.position.len() {
            let u = self.union_of[m] as usize;
            if u == m {
                self.union_index[m] = self.inv_mass.len() as u32;
                self.inv_mass.push(0.0);
            } else {
                // A union's smallest mass comes first.
                self.union_index[m] = self.union_index[u];
            }
            self.inv_mass[self.union_index[m] as usize] += self.mass[m];
        }
        for v in &mut self.inv_mass {
            *v = 1.0 / *v;
        }
        self.union_force.clear();
        self.union_force.resize(self.inv_mass.len(), [0.0; 3]);
    }

    /// One step; writes the positions of the current step into `out` (one per mass) on the way.
    /// Returns the number of nodes with a tripped sensor (their unions are re-formed; a split costs
    /// O(masses) here, and no split events are built: the loop is a yardstick for steps without
    /// trips, and a check of the engine's splits).
    pub fn step_publishing(&mut self, out: &mut [Position]) -> usize {
        assert_eq!(out.len(), self.position.len(), "one position per mass");
        for (o, p) in out.iter_mut().zip(&self.position) {
            *o = Position::new(p[0] as f32, p[1] as f32, p[2] as f32);
        }
        self.dirty.clear();
        for d in 0..self.active.len() {
            let [a, b] = self.sensor[d];
            let r = sub(self.position[a as usize], self.position[b as usize]);
            if self.active[d] && dot(r, r) > self.trip2[d] {
                self.active[d] = false;
                self.dirty.push(self.dup_node[d]);
            }
        }
        // Duplets are numbered node by node, so a node's trips are adjacent.
        self.dirty.dedup();
        let reformed = self.dirty.len();
        if reformed > 0 {
            for &n in &self.dirty {
                let n = n as usize;
                let (s0, s1) = (
                    self.structure.node_start[n] as usize,
                    self.structure.node_start[n + 1] as usize,
                );
                let (d0, d1) = (
                    self.structure.node_dup_start[n] as usize,
                    self.structure.node_dup_start[n + 1] as usize,
                );
                let active = &self.active[d0..d1];
                let (labels, _) =
                    node_components(s1 - s0, &self.structure.dup_slots[d0..d1], |i| active[i]);
                let mut first = [u32::MAX; 8];
                for (i, si) in (s0..s1).enumerate() {
                    let m = self.structure.slot_mass[si];
                    let l = usize::from(labels[i]);
                    if first[l] == u32::MAX {
                        first[l] = m;
                    }
                    self.union_of[m as usize] = first[l];
                }
            }
            self.rebuild_unions();
        }
        // Forces of each entity's interactions, summed per corner, then added to its masses'
        // unions.
        self.union_force.fill([0.0; 3]);
        let (union_force, union_index) = (&mut self.union_force, &self.union_index);
        let entities = self
            .position
            .chunks_exact(CORNERS)
            .zip(self.previous.chunks_exact(CORNERS));
        for (e, (xs, xps)) in entities.enumerate() {
            // The corners' positions and displacements over the last step.
            let mut p = [[0.0; 3]; CORNERS];
            let mut v = [[0.0; 3]; CORNERS];
            for c in 0..CORNERS {
                p[c] = xs[c];
                v[c] = sub(xs[c], xps[c]);
            }
            let mut f8 = [[0.0; 3]; CORNERS];
            for (kind, table) in [&EDGES[..], &BODY_DIAGONALS[..]].into_iter().enumerate() {
                let [k, z_dt, l0] = self.springs[kind];
                for &[a, b] in table {
                    let (a, b) = (usize::from(a), usize::from(b));
                    let d = sub(p[a], p[b]);
                    let dv = sub(v[a], v[b]);
                    let l = dot(d, d).max(1e-30).sqrt();
                    let inv = 1.0 / l;
                    // −(k(l − l0) + z·(v_rel·u))·u on a, with u = d / l.
                    let m = -(k * (l - l0) + z_dt * dot(dv, d) * inv) * inv;
                    for i in 0..3 {
                        f8[a][i] += m * d[i];
                        f8[b][i] -= m * d[i];
                    }
                }
            }
            for (c, f) in f8.iter().enumerate() {
                let u = &mut union_force[union_index[e * CORNERS + c] as usize];
                for i in 0..3 {
                    u[i] += f[i];
                }
            }
        }
        for (u, f) in self.union_force.iter_mut().enumerate() {
            for i in 0..3 {
                f[i] = f[i] * self.inv_mass[u] + self.gravity[i];
            }
        }
        for m in 0..self.position.len() {
            let acc = self.union_force[self.union_index[m] as usize];
            for i in 0..3 {
                self.previous[m][i] = 2.0 * self.position[m][i] - self.previous[m][i]
                    + acc[i] * self.time_step_squared;
            }
        }
        std::mem::swap(&mut self.position, &mut self.previous);
        self.step += 1;
        reformed
    }

    /// Position of mass `m` at the current step.
    pub fn position(&self, m: usize) -> [f64; 3] {
        self.position[m]
    }

    /// The union of every mass (its smallest mass id).
    pub fn union_ids(&self) -> &[u32] {
        &self.union_of
    }

    /// Steps taken (counting the world's at construction).
    pub fn steps(&self) -> u64 {
        self.step
    }
}
