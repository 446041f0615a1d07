//! `physics-node`: runs a scenario and publishes the model, the evolution functions and the split
//! events of the run (see the library's `node` module for the protocol).
//!
//! Exit codes follow `common::cli`: 0 done (or stopped by a signal), 1 failed (a bad scenario file,
//! a diverging run, a stream error: one line `physics-node: error: …`), 2 a bad command line.

use anyhow::Context;
use clap::Parser;
use physics_node::node::{RunOptions, run as run_world};
use physics_node::scenario::Scenario;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

/// Splitting-MAT physics: publishes a scenario's evolution functions and split events.
#[derive(Debug, Parser)]
#[command(version, about)]
struct Args {
    /// Scenario file (TOML).
    #[arg(long)]
    scenario: PathBuf,
    /// `--run-id` (default here: a fresh unique id, printed at start) and `--summary`.
    #[command(flatten)]
    stage: common::cli::StageArgs,
    /// Physics steps to run after the initial state (default: the scenario's duration).
    #[arg(long, conflicts_with = "seconds")]
    steps: Option<u64>,
    /// Simulated seconds to run, a finite number ≥ 0 (default: the scenario's duration).
    #[arg(long, value_parser = seconds, allow_negative_numbers = true)]
    seconds: Option<f64>,
    /// Pace the steps at the simulation rate in wall time (default: as fast as possible).
    #[arg(long)]
    realtime: bool,
    /// Pace the steps at this many simulated seconds per wall second, a finite number > 0
    /// (implies --realtime; 1 is real time, 0.25 slow motion).
    #[arg(long, value_name = "X", value_parser = rate, allow_negative_numbers = true)]
    rate: Option<f64>,
    /// Offline: on each frame step wait until this many frame consumers acknowledged it.
    #[arg(long, default_value_t = 0)]
    sync_frames: usize,
    /// Offline: how long to wait for the frame consumers on one frame step, seconds (> 0).
    #[arg(
        long,
        default_value_t = 30.0,
        value_parser = common::cli::positive_seconds,
        allow_negative_numbers = true
    )]
    frame_timeout: f64,
    /// Threads the physics step runs on, 1 to 1024 (results are bit-identical for any count;
    /// default: the available cores).
    #[arg(long, value_parser = clap::value_parser!(u16).range(1..=1024))]
    threads: Option<u16>,
}

/// `--seconds` (clap value parser): a finite number ≥ 0.
fn seconds(value: &str) -> Result<f64, String> {
    match value.trim().parse::<f64>() {
        Ok(s) if s.is_finite() && s >= 0.0 => Ok(s),
        _ => Err(format!("expected a finite number ≥ 0, found {value}")),
    }
}

/// `--rate` (clap value parser): a finite number > 0.
fn rate(value: &str) -> Result<f64, String> {
    match value.trim().parse::<f64>() {
        Ok(r) if r.is_finite() && r > 0.0 => Ok(r),
        _ => Err(format!(
            "expected simulated seconds per wall second, a finite number > 0, found {value}"
        )),
    }
}

fn main() -> ExitCode {
    let args = Args::parse();
    common::telemetry::init("physics-node");
    common::telemetry::exit_code("physics-node", run(args))
}

fn run(args: Args) -> anyhow::Result<()> {
    let stop = common::telemetry::termination_flag();
    // A bad scenario: its own message names the file, line and column (one line, no chain).
    let scenario = Scenario::load(&args.scenario).map_err(|e| anyhow::anyhow!("{e}"))?;
    let mut world = scenario.build().map_err(|e| anyhow::anyhow!("{e}"))?;
    let report = physics_node::stability(&scenario.parameters);
    if report.coupled_ratio() >= 1.0 {
        tracing::warn!(
            file = %args.scenario.display(),
            per_mass_ratio = report.ratio(),
            coupled_ratio = report.coupled_ratio(),
            "the parameters pass the per-mass stability bound but not the coupled one (the \
             interactions' k·Δt² + 2·z·Δt counted twice): the run may diverge, and stops with an \
             error if it does"
        );
    }
    let steps = match (args.steps, args.seconds) {
        (Some(n), _) => n,
        (None, Some(s)) => (s / world.time_step()).round() as u64,
        (None, None) => scenario.default_steps(),
    };
    let run_id = match args.stage.run_id.clone() {
        Some(id) => id,
        None => {
            let id = common::RunId::unique("physics");
            common::say_out!("run-id {id}");
            id
        }
    };
    // Default: every core (the step is bit-identical whatever the count).
    let cores = std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1);
    let threads = args.threads.map_or(cores, usize::from);
    if threads > cores {
        // Allowed (the world caps it at its slabs), but the parts then wait on each other.
        tracing::warn!(
            threads,
            cores,
            "more threads than cores: the step's parts take turns on the cores, which is slower than one thread per core"
        );
    }
    world.set_threads(threads);
    let opts = RunOptions {
        steps,
        pace: args.rate.or(args.realtime.then_some(1.0)),
        sync_frames: args.sync_frames,
        frame_timeout: Duration::from_secs_f64(args.frame_timeout),
        scenario_digest: scenario.digest,
    };
    let result = go(world, &run_id, &opts, stop, args.stage.summary.as_deref());
    // Our ports are gone: if no other process of the run is left (a standalone run), remove the
    // run's last iceoryx2 files too; under a launcher, the launcher does it at the end.
    if run_id.alive_nodes().map(|n| n.is_empty()).unwrap_or(false) {
        common::run::remove_leftovers(&run_id);
    }
    result
}

fn go(
    world: physics_node::World,
    run_id: &common::RunId,
    opts: &RunOptions,
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
    summary: Option<&std::path::Path>,
) -> anyhow::Result<()> {
    let result = run_world(world, run_id, opts, stop).with_context(|| format!("run {run_id}"))?;
    if let Some(path) = summary {
        common::summary::write_json(path, &result.to_json())
            .with_context(|| format!("writing the summary {}", path.display()))?;
    }
    Ok(())
}
