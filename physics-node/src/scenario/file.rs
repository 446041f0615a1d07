//! The TOML layout of a scenario file, as serde reads it: one struct per section, with the
//! defaults of the keys that may be left out, and the carved shapes of `[[model.carve]]`.

use crate::params::{
    DEFAULT_STEPS_PER_FRAME, DEFAULT_TIME_STEP, MaterialParameters, ThresholdField, dot, sub,
};
use serde::Deserialize;

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct File {
    pub(super) model: ModelSection,
    #[serde(default)]
    pub(super) material: MaterialSection,
    #[serde(default)]
    pub(super) thresholds: ThresholdSection,
    #[serde(default)]
    pub(super) simulation: SimulationSection,
    pub(super) ground: Option<GroundSection>,
    #[serde(default)]
    pub(super) clamp: Vec<ClampSection>,
    pub(super) initial: Option<InitialSection>,
    #[serde(default)]
    pub(super) impact: Vec<ImpactSection>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct ModelSection {
    pub(super) size: [u32; 3],
    #[serde(default = "default_edge")]
    pub(super) edge_length: f64,
    #[serde(default)]
    pub(super) origin: [f64; 3],
    #[serde(default)]
    pub(super) duplets: DupletsName,
    #[serde(default)]
    pub(super) carve: Vec<CarveSection>,
}

pub(super) fn default_edge() -> f64 {
    0.01
}

#[derive(Debug, Default, Deserialize, Clone, Copy)]
#[serde(rename_all = "kebab-case")]
pub(super) enum DupletsName {
    #[default]
    FaceAdjacent,
    Minimal,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct CarveSection {
    pub(super) min: Option<[f64; 3]>,
    pub(super) max: Option<[f64; 3]>,
    pub(super) centre: Option<[f64; 3]>,
    pub(super) radius: Option<f64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct MaterialSection {
    #[serde(default = "d_mass")]
    pub(super) mass: f64,
    #[serde(default = "d_k")]
    pub(super) edge_stiffness: f64,
    #[serde(default = "d_z")]
    pub(super) edge_damping: f64,
    pub(super) diagonal_stiffness: Option<f64>,
    pub(super) diagonal_damping: Option<f64>,
}

pub(super) fn d_mass() -> f64 {
    MaterialParameters::default().mass
}
pub(super) fn d_k() -> f64 {
    MaterialParameters::default().edge_stiffness
}
pub(super) fn d_z() -> f64 {
    MaterialParameters::default().edge_damping
}

impl Default for MaterialSection {
    fn default() -> Self {
        Self {
            mass: d_mass(),
            edge_stiffness: d_k(),
            edge_damping: d_z(),
            diagonal_stiffness: None,
            diagonal_damping: None,
        }
    }
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct ThresholdSection {
    #[serde(default = "d_strain")]
    pub(super) strain: f64,
    #[serde(default)]
    pub(super) jitter: f64,
    #[serde(default)]
    pub(super) seed: u64,
    #[serde(default)]
    pub(super) weak: Vec<WeakSection>,
}

pub(super) fn d_strain() -> f64 {
    ThresholdField::default().strain
}

impl Default for ThresholdSection {
    fn default() -> Self {
        Self {
            strain: d_strain(),
            jitter: 0.0,
            seed: 0,
            weak: Vec::new(),
        }
    }
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct PlaneSection {
    pub(super) point: [f64; 3],
    pub(super) normal: [f64; 3],
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct LineSection {
    pub(super) point: [f64; 3],
    pub(super) direction: [f64; 3],
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct WeakSection {
    pub(super) plane: Option<PlaneSection>,
    pub(super) line: Option<LineSection>,
    pub(super) width: f64,
    pub(super) factor: f64,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct SimulationSection {
    #[serde(default = "d_dt")]
    pub(super) time_step: f64,
    #[serde(default = "d_spf")]
    pub(super) steps_per_frame: u32,
    #[serde(default = "d_gravity")]
    pub(super) gravity: [f64; 3],
    #[serde(default = "d_duration")]
    pub(super) duration: f64,
}

pub(super) fn d_dt() -> f64 {
    DEFAULT_TIME_STEP
}
pub(super) fn d_spf() -> u32 {
    DEFAULT_STEPS_PER_FRAME
}
pub(super) fn d_gravity() -> [f64; 3] {
    [0.0, 0.0, -9.81]
}
pub(super) fn d_duration() -> f64 {
    1.0
}

impl Default for SimulationSection {
    fn default() -> Self {
        Self {
            time_step: d_dt(),
            steps_per_frame: d_spf(),
            gravity: d_gravity(),
            duration: d_duration(),
        }
    }
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct GroundSection {
    #[serde(default)]
    pub(super) height: f64,
    pub(super) stiffness: f64,
    #[serde(default)]
    pub(super) damping: f64,
    #[serde(default)]
    pub(super) friction: f64,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct ClampSection {
    pub(super) min: [f64; 3],
    pub(super) max: [f64; 3],
    #[serde(default)]
    pub(super) velocity: [f64; 3],
    #[serde(default)]
    pub(super) ramp: f64,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct ImpactSection {
    pub(super) centre: [f64; 3],
    pub(super) radius: Option<f64>,
    #[serde(default)]
    pub(super) velocity: [f64; 3],
    #[serde(default)]
    pub(super) spin: [f64; 3],
    #[serde(default)]
    pub(super) smooth: bool,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct InitialSection {
    #[serde(default)]
    pub(super) velocity: [f64; 3],
    #[serde(default)]
    pub(super) spin: [f64; 3],
    pub(super) centre: Option<[f64; 3]>,
}

pub(super) enum Carve {
    Box([f64; 3], [f64; 3]),
    Sphere([f64; 3], f64),
}

impl Carve {
    pub(super) fn contains(&self, p: [f64; 3]) -> bool {
        match *self {
            Carve::Box(lo, hi) => (0..3).all(|a| p[a] >= lo[a] && p[a] <= hi[a]),
            Carve::Sphere(c, r) => {
                let d = sub(p, c);
                dot(d, d) <= r * r
            }
        }
    }
}
