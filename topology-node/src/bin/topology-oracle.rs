//! `topology-oracle`: an alternative topology stage that computes the boundary faces and fragments
//! straight from the Mass-union membership, without a G-map ([`topology_node::oracle`]). It speaks
//! the same protocol and command line as `topology-node`, so a launch file swaps it in with one
//! line, and it publishes bit-identical topology frames: the independent oracle for the G-map.

use anyhow::Context;
use clap::Parser;

/// Topology from union membership (no G-map): the oracle for topology-node.
#[derive(Debug, Parser)]
#[command(version)]
struct Args {
    /// `--run-id` and `--summary`.
    #[command(flatten)]
    stage: common::cli::StageArgs,
}

fn main() -> std::process::ExitCode {
    common::telemetry::exit_code("topology-oracle", run(Args::parse()))
}

fn run(args: Args) -> anyhow::Result<()> {
    common::telemetry::init("topology-oracle");
    let stop = common::telemetry::termination_flag();
    let run = args.stage.run_or_default();
    let summary = topology_node::oracle::node::run(&run, &stop).context("topology oracle")?;
    if let Some(path) = &args.stage.summary {
        common::summary::write_json(path, &summary.to_json())
            .with_context(|| format!("writing the summary {}", path.display()))?;
    }
    Ok(())
}
