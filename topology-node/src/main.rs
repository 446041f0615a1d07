//! `topology-node`: the topology stage of the fracture pipeline (see the library docs and
//! ARCHITECTURE.md's run protocol).

use anyhow::Context as _;
use clap::Parser;
use std::path::PathBuf;

mod node;

/// Builds the 3-G-map of the model's hexahedra, unsews it as the physics' Mass-unions split, and
/// publishes the boundary faces (topology frames) for the geometry stage.
#[derive(Debug, Parser)]
#[command(version, about)]
struct Args {
    /// Run id (the iceoryx2 prefix shared by the run's nodes).
    #[arg(long, default_value = "default")]
    run_id: String,
    /// Write the run's figures as JSON to this file.
    #[arg(long, value_name = "FILE")]
    summary: Option<PathBuf>,
}

fn main() -> std::process::ExitCode {
    common::telemetry::exit_code("topology-node", run(Args::parse()))
}

fn run(args: Args) -> anyhow::Result<()> {
    common::telemetry::init("topology-node");
    let stop = common::telemetry::termination_flag();
    let run = common::RunId::new(&args.run_id).context("--run-id")?;
    let options = node::Options {
        run,
        summary: args.summary,
    };
    let result = node::run(&options, &stop).context("topology node");
    // Our ports are gone: if no other process of the run is left (a node started by hand), remove
    // the run's last iceoryx2 files too; under a launcher, the launcher does it at the end.
    if options
        .run
        .alive_nodes()
        .map(|n| n.is_empty())
        .unwrap_or(false)
    {
        common::run::remove_leftovers(&options.run);
    }
    result.map(|_| ())
}
