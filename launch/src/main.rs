//! `launch`: run the trio from one launch file, record a run, replay a recording, inspect one.

use anyhow::Result;
use clap::{Parser, Subcommand};
use std::path::PathBuf;

#[derive(Parser)]
#[command(version, about = "Runs, records and replays fracture-pipeline runs")]
struct Cli {
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Start physics, topology and geometry from a launch file and supervise them.
    Run {
        /// The launch file (TOML).
        file: PathBuf,
        /// Output folder (overrides the launch file's).
        #[arg(long)]
        out: Option<PathBuf>,
    },
}

fn main() {
    common::telemetry::init("launch");
    let terminate = common::telemetry::termination_flag();
    let code = match run(Cli::parse(), &terminate) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("launch: error: {e:#}");
            1
        }
    };
    std::process::exit(code);
}

fn run(cli: Cli, terminate: &std::sync::Arc<std::sync::atomic::AtomicBool>) -> Result<i32> {
    match cli.command {
        Cmd::Run { file, out } => {
            let file = launch::file::LaunchFile::load(&file)?;
            let plan = launch::Plan::new(file, out, None)?;
            launch::execute(&plan, terminate)
        }
    }
}
