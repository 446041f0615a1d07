//! The stability margin of some parameters: the central-difference scheme's bound per mass,
//! and the bound of a network of coupled masses.

use crate::params::PhysicsParameters;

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
