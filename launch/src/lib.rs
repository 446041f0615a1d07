//! The launcher of the fracture pipeline: runs the three stages from one launch file, supervises them,
//! and (with the `recorder`/`replay` modules) records runs to MCAP and replays them through the
//! downstream nodes.
//!
//! Principal types: [`file::LaunchFile`] (the TOML launch file), [`Plan`] (what one invocation
//! starts), [`supervise::supervise`] (start in order, wait until ready, watch, stop, reap),
//! [`progress::Progress`] (the run's progress from its streams' headers, as a bar or plain lines).
//!
//! ```no_run
//! let file = launch::file::LaunchFile::load("launch/quickstart.toml".as_ref())?;
//! let plan = launch::Plan::new(file, None, None)?;
//! let code = launch::execute(&plan, &common::telemetry::termination_flag())?;
//! std::process::exit(code.into());
//! # Ok::<(), anyhow::Error>(())
//! ```
//!
//! # Conventions
//!
//! Stages are started in the order physics (or replay), recorder, topology, geometry. Every stage
//! binary gets standard arguments first (`--run-id`, `--summary`, and per stage `--scenario`,
//! `--sync-frames`, `--out`), then the launch file's `args`. A stage is ready when its iceoryx2 node,
//! named after the stage, is alive in the run's domain. Exit codes: 0 success, 1 a node failed or the
//! input was bad, 130 interrupted.
//!
//! # Modules
//!
//! - [`file`]: the launch file; [`plan`]: what an invocation starts; [`mod@execute`]: one run of a
//!   plan; [`supervise`]: the processes; [`progress`]: the progress display; `outputs`: the
//!   output folder's clean-up; [`summary`]: `summary.json` and the closing lines;
//! - [`recording`]: the recording format (MCAP), its writer and its verifying reader;
//!   [`recorder`]: the recorder node; [`replay`]: the replay node; [`info`]: `launch info`.
//!
//! The alternative stages live beside the stages they replace (`topology-oracle` in topology-node,
//! `geometry-csv` in geometry-node), and the launcher's process tests in the `tests` crate.

pub mod execute;
pub mod file;
pub mod info;
mod outputs;
pub mod plan;
pub mod progress;
pub mod recorder;
pub mod recording;
pub mod replay;
pub mod summary;
pub mod supervise;

pub use execute::{ExecuteError, execute};
pub use plan::{Plan, PlanError, ReplayPlan};
pub use summary::gather;
