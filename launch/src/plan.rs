//! [`Plan`]: what one `launch run|record|replay` starts, resolved from the launch file: every
//! stage's binary and arguments, in start order.

use crate::file::{LaunchFile, Mode};
use crate::progress;
use crate::supervise::{self, NodeSpec, ResolveBinError};
use common::RunId;
use std::path::PathBuf;

/// Why a plan cannot be made.
#[derive(Debug, thiserror::Error)]
pub enum PlanError {
    /// The launcher's own binary (the recorder and replay stages) cannot be found.
    #[error("locating the launch binary")]
    LaunchBinary(#[source] std::io::Error),
    /// A stage's binary cannot be found.
    #[error("{}: [{section}] bin = {bin:?}", .file.display())]
    Bin {
        /// The launch file.
        file: PathBuf,
        /// Its section (`physics`, `topology`, `geometry`).
        section: &'static str,
        /// The binary it names.
        bin: String,
        /// Why it is not found.
        #[source]
        error: ResolveBinError,
    },
}

/// Replay instead of physics.
#[derive(Debug, Clone)]
pub struct ReplayPlan {
    /// The recording.
    pub recording: PathBuf,
    /// Arguments for the replay node after the standard ones (`--rate X`, `--max-speed`, `--loop`).
    pub args: Vec<String>,
    /// Simulated seconds it replays (`None`: forever, `--loop`).
    pub seconds: Option<f64>,
}

/// What one `launch run|record|replay` starts.
#[derive(Debug, Clone)]
pub struct Plan {
    /// The launch file.
    pub file: LaunchFile,
    /// Output folder.
    pub out: PathBuf,
    /// The run.
    pub run: RunId,
    /// Record to `out/run.mcap`.
    pub record: bool,
    /// Replay a recording in place of the physics.
    pub replay: Option<ReplayPlan>,
    /// The processes, in start order.
    pub nodes: Vec<NodeSpec>,
}

/// A path or other OS string as a command-line argument.
fn arg(value: impl AsRef<std::ffi::OsStr>) -> String {
    value.as_ref().to_string_lossy().into_owned()
}

impl Plan {
    /// Resolves binaries and arguments. `out` overrides the launch file's output folder.
    pub fn new(
        file: LaunchFile,
        out: Option<PathBuf>,
        replay: Option<ReplayPlan>,
    ) -> Result<Self, PlanError> {
        Self::with_record(file, out, replay, None)
    }

    /// As [`Plan::new`], forcing recording on or off (`None`: as the launch file says).
    pub fn with_record(
        file: LaunchFile,
        out: Option<PathBuf>,
        replay: Option<ReplayPlan>,
        record: Option<bool>,
    ) -> Result<Self, PlanError> {
        let out = out
            .or_else(|| file.run.out.clone())
            .unwrap_or_else(|| PathBuf::from("out"));
        let run = RunId::unique("run");
        let record = record.unwrap_or(file.run.record);
        let offline = file.run.mode == Mode::Offline;
        let sync = if offline { 1 + usize::from(record) } else { 0 };
        let downstream = crate::file::downstream_nice(file.run.mode, replay.is_some());
        let summary = |stage: &str| arg(out.join(format!("{stage}.summary.json")));
        let launch_exe = std::env::current_exe().map_err(PlanError::LaunchBinary)?;
        let bin = |section: &'static str, name: &str| {
            supervise::resolve_bin(name, file.dir()).map_err(|error| PlanError::Bin {
                file: file.path.clone(),
                section,
                bin: name.to_owned(),
                error,
            })
        };
        let mut nodes = Vec::new();
        if let Some(r) = &replay {
            let mut args = vec![
                "replay-node".to_owned(),
                "--run-id".into(),
                run.to_string(),
                "--recording".into(),
                arg(&r.recording),
                "--summary".into(),
                summary("replay"),
                "--sync-frames".into(),
                sync.to_string(),
            ];
            args.extend(r.args.iter().cloned());
            nodes.push(NodeSpec {
                stage: "replay".into(),
                ready_node: "replay".into(),
                bin: launch_exe.clone(),
                args,
                restart: supervise::Restart::Never,
                nice: 0,
            });
        } else {
            let mut args = vec![
                "--scenario".to_owned(),
                arg(&file.run.scenario),
                "--run-id".into(),
                run.to_string(),
                "--summary".into(),
                summary("physics"),
                "--sync-frames".into(),
                sync.to_string(),
            ];
            if let Some(steps) = file.run.steps {
                args.extend(["--steps".into(), steps.to_string()]);
            }
            if let Some(seconds) = file.run.seconds {
                args.extend(["--seconds".into(), seconds.to_string()]);
            }
            if !offline {
                args.push("--realtime".into());
            }
            args.extend(file.physics.args.iter().cloned());
            nodes.push(NodeSpec {
                stage: "physics".into(),
                ready_node: "physics".into(),
                bin: bin("physics", &file.physics.bin)?,
                args,
                restart: supervise::Restart::Never,
                nice: file.physics.nice.unwrap_or(0),
            });
        }
        if record {
            let mut args = vec![
                "record-node".to_owned(),
                "--run-id".into(),
                run.to_string(),
                "--out".into(),
                arg(out.join("run.mcap")),
                "--launch-file".into(),
                arg(&file.path),
                "--scenario".into(),
                arg(&file.run.scenario),
                "--summary".into(),
                summary("recorder"),
            ];
            if file.run.record_every_step {
                args.push("--every-step".into());
            }
            nodes.push(NodeSpec {
                stage: "recorder".into(),
                ready_node: "recorder".into(),
                bin: launch_exe,
                args,
                restart: file.recorder.restart(),
                nice: file.recorder.nice.unwrap_or(downstream),
            });
        }
        let mut args = vec![
            "--run-id".to_owned(),
            run.to_string(),
            "--summary".into(),
            summary("topology"),
        ];
        args.extend(file.topology.args.iter().cloned());
        nodes.push(NodeSpec {
            stage: "topology".into(),
            ready_node: "topology".into(),
            bin: bin("topology", &file.topology.bin)?,
            args,
            restart: file.topology.restart(),
            nice: file.topology.nice.unwrap_or(downstream),
        });
        let mut args = vec![
            "--run-id".to_owned(),
            run.to_string(),
            "--out".into(),
            arg(&out),
            "--summary".into(),
            summary("geometry"),
        ];
        if !offline {
            args.push("--live".into());
        }
        if let Some(ws) = &file.view.ws {
            args.extend(["--ws".into(), ws.to_string()]);
        }
        args.extend(file.geometry.args.iter().cloned());
        nodes.push(NodeSpec {
            stage: "geometry".into(),
            ready_node: "geometry".into(),
            bin: bin("geometry", &file.geometry.bin)?,
            args,
            restart: file.geometry.restart(),
            nice: file.geometry.nice.unwrap_or(downstream),
        });
        Ok(Self {
            file,
            out,
            run,
            record,
            replay,
            nodes,
        })
    }
}

impl Plan {
    /// How long the run is: the launch file's steps or seconds, the replayed recording's length,
    /// or the scenario's `[simulation] duration`.
    pub fn total(&self) -> progress::Total {
        use progress::Total;
        if let Some(r) = &self.replay {
            return r.seconds.map_or(Total::Unknown, Total::Seconds);
        }
        if let Some(steps) = self.file.run.steps {
            return Total::Steps(steps);
        }
        if let Some(seconds) = self.file.run.seconds {
            return Total::Seconds(seconds);
        }
        std::fs::read_to_string(&self.file.run.scenario)
            .ok()
            .and_then(|t| t.parse::<toml::Table>().ok())
            .and_then(|t| t.get("simulation")?.get("duration")?.as_float())
            .map_or(Total::Unknown, Total::Seconds)
    }

    /// The geometry stage's `--mcap FILE` (relative to the output folder), if it writes one.
    pub fn scene_file(&self) -> Option<PathBuf> {
        self.geometry_file("--mcap")
    }

    /// The file the geometry stage's `flag FILE` names (relative to the output folder).
    pub(crate) fn geometry_file(&self, flag: &str) -> Option<PathBuf> {
        let geometry = self.nodes.iter().find(|n| n.stage == "geometry")?;
        let i = geometry.args.iter().position(|a| a == flag)?;
        geometry.args.get(i + 1).map(|f| self.out.join(f))
    }
}
