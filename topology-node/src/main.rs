//! `topology-node`: the topology stage of the fracture pipeline (see the library docs and
//! ARCHITECTURE.md's run protocol).

use anyhow::Context as _;
use clap::Parser;
use topology_node::node;

/// Builds the 3-G-map of the model's hexahedra, unsews it as the physics' Mass-unions split, and
/// publishes the boundary faces (topology frames) for the geometry stage.
#[derive(Debug, Parser)]
#[command(version, about)]
struct Args {
    /// `--run-id` and `--summary`.
    #[command(flatten)]
    stage: common::cli::StageArgs,
}

fn main() -> std::process::ExitCode {
    common::telemetry::exit_code("topology-node", run(Args::parse()))
}

fn run(args: Args) -> anyhow::Result<()> {
    common::telemetry::init("topology-node");
    let stop = common::telemetry::termination_flag();
    let options = node::Options {
        run_id: args.stage.run_or_default(),
        summary: args.stage.summary,
    };
    let result = node::run(&options, &stop).context("topology node");
    // Our ports are gone: if no other process of the run is left (a node started by hand), remove
    // the run's last iceoryx2 files too; under a launcher, the launcher does it at the end.
    if options
        .run_id
        .alive_nodes()
        .map(|nodes| nodes.is_empty())
        .unwrap_or(false)
    {
        common::run::remove_leftovers(&options.run_id);
    }
    result.map(|_| ())
}
