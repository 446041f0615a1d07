//! `physics-node`: runs a scenario and publishes the model, the evolution functions and the split
//! events of the run (see the library's `node` module for the protocol).

use anyhow::Context;
use clap::Parser;
use physics_node::node::{RunOptions, run};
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
    /// Run id (default: a fresh unique id, printed at start).
    #[arg(long)]
    run_id: Option<String>,
    /// Physics steps to run after the initial state (default: the scenario's duration).
    #[arg(long, conflicts_with = "seconds")]
    steps: Option<u64>,
    /// Simulated seconds to run (default: the scenario's duration).
    #[arg(long)]
    seconds: Option<f64>,
    /// Pace the steps at the simulation rate in wall time (default: as fast as possible).
    #[arg(long)]
    realtime: bool,
    /// Pace the steps at this many simulated seconds per wall second (implies --realtime; 1 is
    /// real time, 0.25 slow motion).
    #[arg(long, value_name = "X")]
    rate: Option<f64>,
    /// Write a JSON summary to this file at exit.
    #[arg(long)]
    summary: Option<PathBuf>,
    /// Offline: on each frame step wait until this many frame consumers acknowledged it.
    #[arg(long, default_value_t = 0)]
    sync_frames: usize,
    /// Offline: how long to wait for the frame consumers on one frame step, seconds.
    #[arg(long, default_value_t = 30.0)]
    frame_timeout: f64,
    /// Threads the physics step runs on, 1 to 1024 (results are bit-identical for any count;
    /// default: the available cores).
    #[arg(long, value_parser = clap::value_parser!(u16).range(1..=1024))]
    threads: Option<u16>,
}

fn main() -> ExitCode {
    let args = Args::parse();
    common::telemetry::init("physics-node");
    let stop = common::telemetry::termination_flag();
    // Bad input: one clear message, exit 2.
    let scenario = match Scenario::load(&args.scenario) {
        Ok(s) => s,
        Err(e) => {
            common::say!("error: {e}");
            return ExitCode::from(2);
        }
    };
    let mut world = match scenario.build() {
        Ok(w) => w,
        Err(e) => {
            common::say!("error: {e}");
            return ExitCode::from(2);
        }
    };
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
        (None, Some(s)) if s.is_finite() && s >= 0.0 => (s / world.time_step()).round() as u64,
        (None, Some(s)) => {
            common::say!("error: --seconds: expected a finite number ≥ 0, found {s}");
            return ExitCode::from(2);
        }
        (None, None) => scenario.default_steps(),
    };
    if !(args.frame_timeout.is_finite() && args.frame_timeout > 0.0) {
        common::say!(
            "error: --frame-timeout: expected a number of seconds > 0, found {}",
            args.frame_timeout
        );
        return ExitCode::from(2);
    }
    let run_id = match args.run_id.as_deref() {
        Some(id) => match common::RunId::new(id) {
            Ok(r) => r,
            Err(e) => {
                common::say!("error: --run-id: {e}");
                return ExitCode::from(2);
            }
        },
        None => {
            let r = common::RunId::unique("physics");
            common::say_out!("run-id {r}");
            r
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
    let pace = match args.rate {
        Some(r) if r.is_finite() && r > 0.0 => Some(r),
        Some(r) => {
            common::say!(
                "error: --rate: expected simulated seconds per wall second, a finite number > 0, found {r}"
            );
            return ExitCode::from(2);
        }
        None => args.realtime.then_some(1.0),
    };
    let opts = RunOptions {
        steps,
        pace,
        sync_frames: args.sync_frames,
        frame_timeout: Duration::from_secs_f64(args.frame_timeout),
        scenario_digest: scenario.digest,
    };
    let result = go(world, &run_id, &opts, stop, args.summary.as_deref());
    // Our ports are gone: if no other process of the run is left (a standalone run), remove the
    // run's last iceoryx2 files too; under a launcher, the launcher does it at the end.
    if run_id.alive_nodes().map(|n| n.is_empty()).unwrap_or(false) {
        common::run::remove_leftovers(&run_id);
    }
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            common::say!("error: {e:#}");
            ExitCode::from(1)
        }
    }
}

fn go(
    world: physics_node::World,
    run_id: &common::RunId,
    opts: &RunOptions,
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
    summary: Option<&std::path::Path>,
) -> anyhow::Result<()> {
    let result = run(world, run_id, opts, stop).with_context(|| format!("run {run_id}"))?;
    if let Some(path) = summary {
        common::summary::write_json(path, &result.to_json())
            .with_context(|| format!("writing the summary {}", path.display()))?;
    }
    Ok(())
}
