//! `topology-oracle`: an alternative topology stage that computes the boundary faces and fragments
//! straight from the Mass-union membership, without a G-map ([`launch::oracle`]). It speaks the same
//! protocol and command line as `topology-node`, so a launch file swaps it in with one line, and it
//! publishes bit-identical topology frames: the independent oracle for the G-map.

use anyhow::Context;
use clap::Parser;
use std::path::PathBuf;

/// Topology from union membership (no G-map): the oracle for topology-node.
#[derive(Debug, Parser)]
#[command(version, about)]
struct Args {
    /// Run id (the iceoryx2 prefix shared by the run's nodes).
    #[arg(long, default_value = "default")]
    run_id: String,
    /// Write the node's figures as JSON to this file at exit.
    #[arg(long)]
    summary: Option<PathBuf>,
}

fn main() -> std::process::ExitCode {
    common::telemetry::exit_code("topology-oracle", run(Args::parse()))
}

fn run(args: Args) -> anyhow::Result<()> {
    common::telemetry::init("topology-oracle");
    let stop = common::telemetry::termination_flag();
    let run = common::RunId::new(&args.run_id).context("--run-id")?;
    let summary = launch::oracle::node::run(&run, &stop).context("topology oracle")?;
    if let Some(path) = &args.summary {
        common::summary::write_json(path, &summary.to_json())
            .with_context(|| format!("writing the summary {}", path.display()))?;
    }
    Ok(())
}
