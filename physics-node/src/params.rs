//! Parameters of a physical model: what a scenario file describes, in SI units.

use crate::model::{DupletSet, VoxelMask};

/// Default physics step: 1/1050 s.
pub const DEFAULT_TIME_STEP: f64 = 1.0 / 1050.0;
/// Default frame period in steps (1050 Hz / 50 Hz).
pub const DEFAULT_STEPS_PER_FRAME: u32 = 21;

/// Everything needed to build a [`crate::World`].
#[derive(Debug, Clone)]
pub struct PhysicsParameters {
    /// Which cells hold an entity.
    pub mask: VoxelMask,
    /// Edge length of an entity at rest, metres.
    pub edge_length: f64,
    /// Rest position of lattice node (0, 0, 0), metres.
    pub origin: [f64; 3],
    /// Duplet graph at each node (default: face-adjacent pairs).
    pub duplets: DupletSet,
    /// Material of every entity.
    pub material: MaterialParameters,
    /// Sensor thresholds.
    pub thresholds: ThresholdField,
    /// Gravity, m/s² (default `[0, 0, -9.81]`).
    pub gravity: [f64; 3],
    /// Optional ground plane.
    pub ground: Option<GroundParameters>,
    /// Fixed or driven masses.
    pub clamps: Vec<Clamp>,
    /// Initial velocity fields, applied in order (a later one overrides an earlier one).
    pub initial_velocities: Vec<InitialVelocity>,
    /// Physics step, seconds (default 1/1050).
    pub time_step: f64,
    /// Frame period, steps (default 21).
    pub steps_per_frame: u32,
}

impl PhysicsParameters {
    /// A box of `size` entities with default everything else (edge 1 cm, no ground, no clamps).
    pub fn boxed(size: [u32; 3]) -> Self {
        Self {
            mask: VoxelMask::full(size),
            edge_length: 0.01,
            origin: [0.0; 3],
            duplets: DupletSet::FaceAdjacent,
            material: MaterialParameters::default(),
            thresholds: ThresholdField::default(),
            gravity: [0.0, 0.0, -9.81],
            ground: None,
            clamps: Vec::new(),
            initial_velocities: Vec::new(),
            time_step: DEFAULT_TIME_STEP,
            steps_per_frame: DEFAULT_STEPS_PER_FRAME,
        }
    }
}

impl PhysicsParameters {
    /// The same experiment on a grid of `size` entities (for quick tests of a big scenario): the mask
    /// is resampled (nearest cell), and every spatial parameter (clamp boxes, impact centres and
    /// radii, weak regions) is mapped by the per-axis factor `size / old size` about the origin.
    /// Edge length, material, thresholds and velocities are kept.
    pub fn scaled_to(&self, size: [u32; 3]) -> Self {
        let old = self.mask.size();
        let f: [f64; 3] = [0, 1, 2].map(|a| f64::from(size[a].max(1)) / f64::from(old[a].max(1)));
        let fmin = f.iter().copied().fold(f64::INFINITY, f64::min);
        let o = self.origin;
        let map = |p: [f64; 3]| [0, 1, 2].map(|a| o[a] + (p[a] - o[a]) * f[a]);
        let mut out = self.clone();
        out.mask = VoxelMask::from_fn(size, |i, j, k| {
            let src = [i, j, k].map(f64::from);
            let c = [0, 1, 2].map(|a| ((src[a] + 0.5) / f[a]).floor() as i64);
            self.mask.get(c[0], c[1], c[2])
        });
        for c in &mut out.clamps {
            c.region.min = map(c.region.min);
            c.region.max = map(c.region.max);
        }
        for v in &mut out.initial_velocities {
            v.centre = map(v.centre);
            v.radius *= fmin;
        }
        for w in &mut out.thresholds.weak {
            w.width *= fmin;
            match &mut w.shape {
                WeakShape::Plane { point, .. } | WeakShape::Line { point, .. } => {
                    *point = map(*point)
                }
            }
        }
        out
    }
}

/// Visco-elastic material of an entity (CORDIS-ANIMA parameters, per mass and per interaction).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MaterialParameters {
    /// Inertia of each of an entity's 8 masses, kg (default 2.5e-4: 2 g per 1 cm entity).
    pub mass: f64,
    /// Stiffness of the 12 edge interactions, N/m (default 100).
    pub edge_stiffness: f64,
    /// Damping of the edge interactions on the relative velocity, N·s/m (default 0.01).
    pub edge_damping: f64,
    /// Stiffness of the 4 body-diagonal interactions, N/m (default 100).
    pub diagonal_stiffness: f64,
    /// Damping of the body diagonals, N·s/m (default 0.01).
    pub diagonal_damping: f64,
}

impl Default for MaterialParameters {
    fn default() -> Self {
        Self {
            mass: 2.5e-4,
            edge_stiffness: 100.0,
            edge_damping: 0.01,
            diagonal_stiffness: 100.0,
            diagonal_damping: 0.01,
        }
    }
}

/// The threshold of every duplet's distance sensor.
///
/// A sensor measures the distance between its two masses, which are `2 · edge_length` apart at rest;
/// it trips when that distance exceeds `2 · edge_length · (1 + ε)`, with the elongation
/// `ε = strain · (1 + jitter · u) · Π modulation(node)`, `u` uniform in [−1, 1] drawn from `seed` and
/// the duplet's index, and each weak region's modulation evaluated at the duplet's node at rest.
#[derive(Debug, Clone, PartialEq)]
pub struct ThresholdField {
    /// Base elongation at which a sensor trips, dimensionless (default 0.05).
    pub strain: f64,
    /// Relative random spread, in [0, 1) (default 0).
    pub jitter: f64,
    /// Seed of the jitter (default 0).
    pub seed: u64,
    /// Spatial modulations (weaker planes or lines).
    pub weak: Vec<WeakRegion>,
}

impl Default for ThresholdField {
    fn default() -> Self {
        Self {
            strain: 0.05,
            jitter: 0.0,
            seed: 0,
            weak: Vec::new(),
        }
    }
}

/// Shape of a weak region.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum WeakShape {
    /// The plane through `point` with unit `normal`.
    Plane {
        /// A point of the plane, metres.
        point: [f64; 3],
        /// Normal (normalised when built).
        normal: [f64; 3],
    },
    /// The line through `point` along `direction`.
    Line {
        /// A point of the line, metres.
        point: [f64; 3],
        /// Direction (normalised when built).
        direction: [f64; 3],
    },
}

/// A region where thresholds are scaled: by `factor` on the shape, blending linearly back to 1 at
/// distance `width` from it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WeakRegion {
    /// Where.
    pub shape: WeakShape,
    /// Distance over which the modulation fades, metres (> 0).
    pub width: f64,
    /// Threshold factor on the shape (> 0; < 1 weakens).
    pub factor: f64,
}

impl WeakRegion {
    /// The distance of `p` to the shape.
    pub fn distance(&self, p: [f64; 3]) -> f64 {
        match self.shape {
            WeakShape::Plane { point, normal } => {
                let n = normalise(normal);
                dot(sub(p, point), n).abs()
            }
            WeakShape::Line { point, direction } => {
                let d = normalise(direction);
                let r = sub(p, point);
                let t = dot(r, d);
                let perp = [r[0] - t * d[0], r[1] - t * d[1], r[2] - t * d[2]];
                dot(perp, perp).sqrt()
            }
        }
    }

    /// The factor at `p`.
    pub fn modulation(&self, p: [f64; 3]) -> f64 {
        let t = (self.distance(p) / self.width).min(1.0);
        self.factor + (1.0 - self.factor) * t
    }
}

/// A ground plane `z = height` with unilateral penalty contact.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GroundParameters {
    /// Height of the plane, metres (default 0).
    pub height: f64,
    /// Contact stiffness per mass, N/m.
    pub stiffness: f64,
    /// Contact damping on the normal velocity per mass, N·s/m.
    pub damping: f64,
    /// Viscous friction on the tangential velocity per mass in contact, N·s/m.
    pub friction: f64,
}

/// An axis-aligned box of rest positions, metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Region {
    /// Lower corner.
    pub min: [f64; 3],
    /// Upper corner.
    pub max: [f64; 3],
}

impl Region {
    /// Whether `p` is inside (bounds included).
    pub fn contains(&self, p: [f64; 3]) -> bool {
        (0..3).all(|a| p[a] >= self.min[a] && p[a] <= self.max[a])
    }
}

/// Masses whose rest position lies in `region` are moved at `velocity` (zero: fixed), ignoring
/// forces. Selection is per lattice node, so a union is never half clamped.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Clamp {
    /// Which rest positions.
    pub region: Region,
    /// Velocity, m/s (default 0).
    pub velocity: [f64; 3],
    /// Time over which the velocity ramps up linearly from 0, seconds (default 0: at once). Avoids
    /// the shock of a sudden pull.
    pub ramp: f64,
}

impl Clamp {
    /// Displacement from rest at time `t`.
    pub fn displacement(&self, t: f64) -> [f64; 3] {
        let d = if self.ramp > 0.0 && t < self.ramp {
            0.5 * t * t / self.ramp
        } else {
            t - 0.5 * self.ramp
        };
        self.velocity.map(|v| v * d)
    }
}

/// An initial velocity field: masses within `radius` of `centre` at rest start at
/// `velocity + spin × (p − centre)` (a rigid motion: a translation and a turn about `centre`),
/// scaled by `½·(1 + cos(π·r/radius))` at distance `r` when `smooth`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InitialVelocity {
    /// Whether the speed falls off smoothly to 0 at `radius` (default false: uniform).
    pub smooth: bool,
    /// Centre, metres.
    pub centre: [f64; 3],
    /// Radius, metres (`f64::INFINITY`: every mass).
    pub radius: f64,
    /// Velocity, m/s.
    pub velocity: [f64; 3],
    /// Angular velocity about `centre`, rad/s (`[0, 0, 0]`: a translation).
    pub spin: [f64; 3],
}

impl InitialVelocity {
    /// A translation of every mass at `velocity`.
    pub fn uniform(velocity: [f64; 3]) -> Self {
        Self {
            smooth: false,
            centre: [0.0; 3],
            radius: f64::INFINITY,
            velocity,
            spin: [0.0; 3],
        }
    }

    /// The field's velocity at rest position `p` (0 outside `radius`), m/s.
    pub fn at(&self, p: [f64; 3]) -> Option<[f64; 3]> {
        let d = sub(p, self.centre);
        let dist = dot(d, d).sqrt();
        if dist > self.radius {
            return None;
        }
        let scale = if self.smooth && self.radius.is_finite() {
            0.5 * (1.0 + (std::f64::consts::PI * dist / self.radius).cos())
        } else {
            1.0
        };
        let w = self.spin;
        let turn = [
            w[1] * d[2] - w[2] * d[1],
            w[2] * d[0] - w[0] * d[2],
            w[0] * d[1] - w[1] * d[0],
        ];
        Some([0, 1, 2].map(|a| (self.velocity[a] + turn[a]) * scale))
    }
}

pub(crate) fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

pub(crate) fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

pub(crate) fn normalise(a: [f64; 3]) -> [f64; 3] {
    let l = dot(a, a).sqrt();
    if l > 0.0 {
        [a[0] / l, a[1] / l, a[2] / l]
    } else {
        a
    }
}
