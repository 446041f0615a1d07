//! Scenario files (TOML): the data that stages an experiment.
//!
//! Unknown keys are refused. Every error names the file, the line and column, and what was
//! expected. A scenario describes a [`PhysicsParameters`] plus a default run length:
//!
//! ```toml
//! [model]
//! size = [20, 20, 2]          # entities along x, y, z
//! edge_length = 0.01          # metres (default 0.01)
//! origin = [0.0, 0.0, 0.0]    # rest position of lattice node (0, 0, 0) (default 0)
//! duplets = "face-adjacent"   # or "minimal" (default face-adjacent)
//! [[model.carve]]             # remove the cells whose centre lies in a box ...
//! min = [0.0, 0.0, 0.0]
//! max = [0.05, 0.05, 1.0]
//! [[model.carve]]             # ... or in a sphere
//! centre = [0.1, 0.1, 0.0]
//! radius = 0.03
//!
//! [material]                  # per mass and per interaction (see MaterialParameters)
//! mass = 2.5e-4
//! edge_stiffness = 100.0
//! edge_damping = 0.01
//! diagonal_stiffness = 100.0  # default: edge_stiffness
//! diagonal_damping = 0.01     # default: edge_damping
//!
//! [thresholds]                # see ThresholdField
//! strain = 0.05
//! jitter = 0.3
//! seed = 7
//! [[thresholds.weak]]         # a weaker line (or `plane = { point, normal }`)
//! line = { point = [0.1, 0.0, 0.0], direction = [0.0, 0.0, 1.0] }
//! width = 0.02
//! factor = 0.3
//!
//! [simulation]
//! time_step = 0.000952380952380952  # seconds (default 1/1050)
//! steps_per_frame = 21
//! gravity = [0.0, 0.0, -9.81]
//! duration = 1.0                    # default run length, seconds
//!
//! [ground]                    # optional unilateral plane
//! height = 0.0
//! stiffness = 50.0
//! damping = 0.005
//! friction = 0.005
//!
//! [[clamp]]                   # masses at rest in [min, max] move at `velocity` (default 0: fixed)
//! min = [-1.0, -1.0, -1.0]
//! max = [0.001, 1.0, 1.0]
//! velocity = [-0.05, 0.0, 0.0]
//! ramp = 0.2                  # seconds to reach `velocity` (default 0)
//!
//! [initial]                   # the initial state: every mass starts at velocity + spin × (p − centre)
//! velocity = [0.0, 0.0, -0.1] # m/s (default 0)
//! spin = [0.5, 0.0, 0.0]      # rad/s, a turn about `centre` (default 0)
//! centre = [0.1, 0.1, 0.01]   # default: the centre of the model's bounding box
//!
//! [[impact]]                  # then, within `radius` of `centre`, the masses start instead at
//! centre = [0.1, 0.1, 0.02]   # velocity + spin × (p − centre) (a later impact wins)
//! radius = 0.03
//! velocity = [0.0, 0.0, -3.0]
//! spin = [0.0, 0.0, 0.0]      # default 0
//! smooth = false              # true: the speed falls off as ½(1 + cos(π r / radius))
//! ```
//!
//! `[initial]` and `[[impact]]` are the *initial state* of the model: the paper's two crack
//! animations (Fig. 6, `scenarios/crack-a.toml` and `crack-b.toml`) share every other section.

mod error;
mod file;
mod location;
mod memory;

use crate::model::{DupletSet, VoxelMask};
use crate::params::*;
use crate::world::{BuildError, World};
pub use error::ScenarioError;
use file::*;
pub use location::line_column;
use location::locate;
pub use memory::{BYTES_PER_CELL, memory_estimate};
use std::path::{Path, PathBuf};

/// A loaded scenario: the parameters, its default run length and the digest of its bytes.
#[derive(Debug, Clone)]
pub struct Scenario {
    /// Where it was read from (or a label for in-memory text).
    pub file: PathBuf,
    /// The physical parameters.
    pub parameters: PhysicsParameters,
    /// Default run length, seconds.
    pub duration: f64,
    /// BLAKE3 digest of the file's bytes.
    pub digest: [u8; 32],
    text: String,
    /// Whether the file has an `[initial]` section (the first initial velocity field).
    has_initial: bool,
}

impl Scenario {
    /// Reads and validates a scenario file.
    pub fn load(path: &Path) -> Result<Self, ScenarioError> {
        let text = std::fs::read_to_string(path).map_err(|source| ScenarioError::Io {
            file: path.to_owned(),
            source,
        })?;
        Self::parse(path, &text)
    }

    /// Parses and validates scenario `text`; `file` names it in errors.
    pub fn parse(file: &Path, text: &str) -> Result<Self, ScenarioError> {
        Self::parse_with_memory(file, text, None)
    }

    /// As [`Scenario::parse`], refusing a model whose [`memory_estimate`] exceeds `available`
    /// bytes (default: what the machine has available now).
    pub fn parse_with_memory(
        file: &Path,
        text: &str,
        available: Option<u64>,
    ) -> Result<Self, ScenarioError> {
        let parsed: File = toml::from_str(text).map_err(|e| {
            let (line, column) = e.span().map_or((1, 1), |s| line_column(text, s.start));
            ScenarioError::Parse {
                file: file.to_owned(),
                line,
                column,
                message: e.message().trim().to_owned(),
            }
        })?;
        let invalid = |path: &str, message: String| {
            let (line, column) = locate(text, path).map_or((1, 1), |s| line_column(text, s.start));
            ScenarioError::Invalid {
                file: file.to_owned(),
                line,
                column,
                message,
            }
        };
        let m = &parsed.model;
        if m.size.contains(&0) {
            return Err(invalid(
                "model.size",
                format!(
                    "model.size: expected three integers ≥ 1, found {:?}",
                    m.size
                ),
            ));
        }
        let cells: u64 = m.size.iter().map(|&s| u64::from(s)).product();
        if cells > 50_000_000 {
            return Err(invalid(
                "model.size",
                format!("model.size: expected at most 50,000,000 cells, found {cells}"),
            ));
        }
        // Before anything the size of the model is allocated: a model the machine cannot hold is
        // one clear error, not an aborted allocation.
        let needed = memory_estimate(m.size);
        if let Some(available) = available.or_else(common::memory::available_bytes)
            && needed > available
        {
            return Err(invalid(
                "model.size",
                format!(
                    "model.size {:?} needs about {:.1} GB of memory ({cells} cells at about {} bytes each), and this machine has {:.1} GB available: expected a smaller model",
                    m.size,
                    needed as f64 / 1e9,
                    BYTES_PER_CELL,
                    available as f64 / 1e9
                ),
            ));
        }
        let e = m.edge_length;
        let mut mask = VoxelMask::full(m.size);
        for (ci, c) in m.carve.iter().enumerate() {
            let shape = match (c.min, c.max, c.centre, c.radius) {
                (Some(lo), Some(hi), None, None) => Carve::Box(lo, hi),
                (None, None, Some(centre), Some(r)) => Carve::Sphere(centre, r),
                _ => {
                    return Err(invalid(
                        &format!("model.carve[{ci}]"),
                        format!(
                            "model.carve[{ci}]: expected either `min` and `max` (a box) or `centre` and `radius` (a sphere)"
                        ),
                    ));
                }
            };
            for k in 0..m.size[2] {
                for j in 0..m.size[1] {
                    for i in 0..m.size[0] {
                        let p = [i, j, k].map(|v| f64::from(v) + 0.5);
                        let p = [0, 1, 2].map(|a| m.origin[a] + p[a] * e);
                        if shape.contains(p) {
                            mask.clear(i, j, k);
                        }
                    }
                }
            }
        }
        let mut weak = Vec::new();
        for (wi, w) in parsed.thresholds.weak.iter().enumerate() {
            let shape = match (&w.plane, &w.line) {
                (Some(p), None) => WeakShape::Plane {
                    point: p.point,
                    normal: p.normal,
                },
                (None, Some(l)) => WeakShape::Line {
                    point: l.point,
                    direction: l.direction,
                },
                _ => {
                    return Err(invalid(
                        &format!("thresholds.weak[{wi}]"),
                        format!(
                            "thresholds.weak[{wi}]: expected exactly one of `plane = {{ point, normal }}` or `line = {{ point, direction }}`"
                        ),
                    ));
                }
            };
            weak.push(WeakRegion {
                shape,
                width: w.width,
                factor: w.factor,
            });
        }
        let mat = &parsed.material;
        let sim = &parsed.simulation;
        let parameters = PhysicsParameters {
            mask,
            edge_length: e,
            origin: m.origin,
            duplets: match m.duplets {
                DupletsName::FaceAdjacent => DupletSet::FaceAdjacent,
                DupletsName::Minimal => DupletSet::Minimal,
            },
            material: MaterialParameters {
                mass: mat.mass,
                edge_stiffness: mat.edge_stiffness,
                edge_damping: mat.edge_damping,
                diagonal_stiffness: mat.diagonal_stiffness.unwrap_or(mat.edge_stiffness),
                diagonal_damping: mat.diagonal_damping.unwrap_or(mat.edge_damping),
            },
            thresholds: ThresholdField {
                strain: parsed.thresholds.strain,
                jitter: parsed.thresholds.jitter,
                seed: parsed.thresholds.seed,
                weak,
            },
            gravity: sim.gravity,
            ground: parsed.ground.as_ref().map(|g| GroundParameters {
                height: g.height,
                stiffness: g.stiffness,
                damping: g.damping,
                friction: g.friction,
            }),
            clamps: parsed
                .clamp
                .iter()
                .map(|c| Clamp {
                    region: Region {
                        min: c.min,
                        max: c.max,
                    },
                    velocity: c.velocity,
                    ramp: c.ramp,
                })
                .collect(),
            initial_velocities: parsed
                .initial
                .iter()
                .map(|i| InitialVelocity {
                    // Default: the turn is about the centre of the model's bounding box.
                    centre: i.centre.unwrap_or_else(|| {
                        [0, 1, 2].map(|a| m.origin[a] + 0.5 * e * f64::from(m.size[a]))
                    }),
                    spin: i.spin,
                    ..InitialVelocity::uniform(i.velocity)
                })
                .chain(parsed.impact.iter().map(|i| InitialVelocity {
                    centre: i.centre,
                    radius: i.radius.unwrap_or(f64::INFINITY),
                    velocity: i.velocity,
                    spin: i.spin,
                    smooth: i.smooth,
                }))
                .collect(),
            time_step: sim.time_step,
            steps_per_frame: sim.steps_per_frame,
        };
        if !(sim.duration.is_finite() && sim.duration >= 0.0) {
            return Err(invalid(
                "simulation.duration",
                format!(
                    "simulation.duration: expected a finite number ≥ 0, found {}",
                    sim.duration
                ),
            ));
        }
        let scenario = Self {
            file: file.to_owned(),
            parameters,
            duration: sim.duration,
            digest: *blake3::hash(text.as_bytes()).as_bytes(),
            text: text.to_owned(),
            has_initial: parsed.initial.is_some(),
        };
        // Validate the parameters once here, so errors carry a line (the world is rebuilt by `build`).
        scenario.validate()?;
        Ok(scenario)
    }

    /// Checks the parameters without building the model (domains and the stability bound).
    fn validate(&self) -> Result<(), ScenarioError> {
        let mut probe = self.parameters.clone();
        // The checks that do not need the model run on a 1-entity stand-in (cheap to build).
        probe.mask = VoxelMask::full([1, 1, 1]);
        match World::new(&probe) {
            Ok(_) => Ok(()),
            Err(e) => Err(self.error(e)),
        }
    }

    /// Builds the world (step 0).
    pub fn build(&self) -> Result<World, ScenarioError> {
        World::new(&self.parameters).map_err(|e| self.error(e))
    }

    /// The file's name for the engine's parameter `what`: the engine's initial velocity fields are
    /// the file's `[initial]` (first, when there is one) and then its `[[impact]]`s.
    fn section_of(&self, what: &str) -> String {
        let Some((index, field)) = what
            .strip_prefix("impact[")
            .and_then(|r| r.split_once(']'))
            .and_then(|(i, f)| Some((i.parse::<usize>().ok()?, f)))
        else {
            return what.to_owned();
        };
        match (self.has_initial, index) {
            (true, 0) => format!("initial{field}"),
            (true, i) => format!("impact[{}]{field}", i - 1),
            (false, _) => what.to_owned(),
        }
    }

    /// Maps an engine error to the scenario's file and line.
    pub fn error(&self, e: BuildError) -> ScenarioError {
        let e = match e {
            BuildError::Invalid {
                what,
                expected,
                found,
            } => BuildError::Invalid {
                what: self.section_of(&what),
                expected,
                found,
            },
            other => other,
        };
        let path = match &e {
            BuildError::Invalid { what, .. } => what.clone(),
            BuildError::Empty | BuildError::TooLarge { .. } => "model.size".to_owned(),
            BuildError::Unstable { .. } => "material".to_owned(),
        };
        let (line, column) =
            locate(&self.text, &path).map_or((1, 1), |s| line_column(&self.text, s.start));
        ScenarioError::Invalid {
            file: self.file.clone(),
            line,
            column,
            message: e.to_string(),
        }
    }

    /// The default number of steps: `duration / time_step`, rounded.
    pub fn default_steps(&self) -> u64 {
        (self.duration / self.parameters.time_step).round() as u64
    }
}
