//! `launch`: run the trio from one launch file, record a run, replay a recording, inspect one.

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand};
use common::cli::StageArgs;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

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
        /// Serve the live Foxglove view on [ADDR:]PORT (overrides the launch file's `[view] ws`;
        /// ADDR defaults to 127.0.0.1; port 0 picks a free one).
        #[arg(long, value_name = "[ADDR:]PORT")]
        ws: Option<common::address::WsAddress>,
    },
    /// As `run`, and record the run to DIR/run.mcap (model, every split event, evolution
    /// functions at frame steps, manifest).
    Record {
        /// The launch file (TOML).
        file: PathBuf,
        /// Output folder (overrides the launch file's).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Serve the live Foxglove view on [ADDR:]PORT (overrides the launch file's `[view] ws`;
        /// ADDR defaults to 127.0.0.1; port 0 picks a free one).
        #[arg(long, value_name = "[ADDR:]PORT")]
        ws: Option<common::address::WsAddress>,
    },
    /// Replay a recording in place of the physics; topology and geometry run unchanged.
    Replay {
        /// The recording (made by `launch record`).
        recording: PathBuf,
        /// Simulated seconds per wall second, 1e-6 to 1e6 (default 1: real time).
        #[arg(long, conflicts_with = "max_speed", value_parser = rate)]
        rate: Option<f64>,
        /// As fast as the downstream nodes allow.
        #[arg(long)]
        max_speed: bool,
        /// Replay forever (Ctrl-C stops): later passes replay the positions on the final topology.
        #[arg(long = "loop")]
        looped: bool,
        /// Launch file for the downstream nodes (default: the one stored in the recording).
        #[arg(long = "with", value_name = "LAUNCH_FILE")]
        with: Option<PathBuf>,
        /// Output folder (default: `replay` next to the recording).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Serve the live Foxglove view on [ADDR:]PORT (overrides the launch file's `[view] ws`;
        /// ADDR defaults to 127.0.0.1; port 0 picks a free one).
        #[arg(long, value_name = "[ADDR:]PORT")]
        ws: Option<common::address::WsAddress>,
    },
    /// Show what a recording holds: channels, message counts, duration, scenario, versions.
    Info {
        /// The recording.
        recording: PathBuf,
    },
    /// The recorder stage (started by `launch record`).
    #[command(hide = true)]
    RecordNode {
        /// The run to record (`--run-id`) and where the recorder's figures go (`--summary`).
        #[command(flatten)]
        stage: StageArgs,
        /// The recording to write.
        #[arg(long)]
        out: PathBuf,
        /// The run's launch file (stored in the manifest).
        #[arg(long)]
        launch_file: Option<PathBuf>,
        /// The run's scenario file (stored in the manifest).
        #[arg(long)]
        scenario: Option<PathBuf>,
        /// Record the evolution functions at every step seen, not only at frame steps.
        #[arg(long)]
        every_step: bool,
    },
    /// The replay stage (started by `launch replay`).
    #[command(hide = true)]
    ReplayNode {
        /// The run to replay into (`--run-id`) and where the replay's figures go (`--summary`).
        #[command(flatten)]
        stage: StageArgs,
        /// The recording.
        #[arg(long)]
        recording: PathBuf,
        /// On each frame step wait until this many frame consumers acknowledged it.
        #[arg(long, default_value_t = 0)]
        sync_frames: usize,
        /// How long to wait for them on one frame step, seconds (> 0).
        #[arg(long, default_value_t = 30.0, value_parser = common::cli::positive_seconds)]
        frame_timeout: f64,
        /// Simulated seconds per wall second, 1e-6 to 1e6 (default 1).
        #[arg(long, conflicts_with = "max_speed", value_parser = rate)]
        rate: Option<f64>,
        /// As fast as possible.
        #[arg(long)]
        max_speed: bool,
        /// Replay forever.
        #[arg(long = "loop")]
        looped: bool,
    },
}

fn main() -> ExitCode {
    common::telemetry::init_with_writer("launch", launch::progress::line_writer);
    // A second Ctrl-C kills the nodes at once (they would get SIGTERM from their parent-death
    // signal anyway), and the run still ends with its summary, `interrupted`.
    let terminate = common::telemetry::supervisor_termination_flag();
    // The run's own exit code (0, 1 for a node that failed, 130 after an interrupt), or, on an
    // error, `launch: error: <chain>` and 1 as every binary of the workspace does.
    match run(Cli::parse(), &terminate) {
        Ok(code) => ExitCode::from(code),
        Err(e) => common::telemetry::exit_code("launch", Err(e)),
    }
}

/// Parses `--rate` (clap value parser): simulated seconds per wall second, 1e-6 to 1e6.
fn rate(value: &str) -> Result<f64, String> {
    let rate: f64 = value.parse().map_err(|e| format!("{e}"))?;
    if !(1e-6..=1e6).contains(&rate) {
        return Err(
            "expected simulated seconds per wall second between 1e-6 and 1e6 (or --max-speed)"
                .to_owned(),
        );
    }
    Ok(rate)
}

/// The pace of a replay (the rate is checked by its value parser).
fn pace(rate: Option<f64>, max_speed: bool) -> launch::replay::Pace {
    if max_speed {
        launch::replay::Pace::MaxSpeed
    } else {
        launch::replay::Pace::Rate(rate.unwrap_or(1.0))
    }
}

/// The launch file with `--ws`, if given, in place of its `[view] ws`.
fn with_ws(
    mut file: launch::file::LaunchFile,
    ws: Option<common::address::WsAddress>,
) -> launch::file::LaunchFile {
    if ws.is_some() {
        file.view.ws = ws;
    }
    file
}

fn absolute(p: &Path) -> Result<PathBuf> {
    std::fs::canonicalize(p).with_context(|| format!("{}: no such file", p.display()))
}

fn run(cli: Cli, terminate: &Arc<AtomicBool>) -> Result<u8> {
    match cli.command {
        Cmd::Run { file, out, ws } => {
            let file = with_ws(launch::file::LaunchFile::load(&file)?, ws);
            let plan = launch::Plan::new(file, out, None)?;
            Ok(launch::execute(&plan, terminate)?)
        }
        Cmd::Record { file, out, ws } => {
            let file = with_ws(launch::file::LaunchFile::load(&file)?, ws);
            let plan = launch::Plan::with_record(file, out, None, Some(true))?;
            Ok(launch::execute(&plan, terminate)?)
        }
        Cmd::Replay {
            recording,
            rate,
            max_speed,
            looped,
            with,
            out,
            ws,
        } => {
            // Refuse a damaged recording before anything starts: every byte's CRC and the
            // manifest, without decoding (the replay node verifies the messages in full as it
            // loads them, before it publishes any, so the chunks are decompressed once).
            let verified = launch::recording::Checked::open(&recording)?;
            let out = match out {
                Some(o) => o,
                None => recording.parent().unwrap_or(Path::new(".")).join("replay"),
            };
            let same = |a: &Path, b: &Path| matches!((std::fs::canonicalize(a), std::fs::canonicalize(b)), (Ok(a), Ok(b)) if a == b);
            let folder = recording
                .parent()
                .filter(|p| !p.as_os_str().is_empty())
                .unwrap_or(Path::new("."));
            if same(&out, folder) {
                bail!(
                    "--out {}: that is the recording's own folder; the replayed run's outputs would overwrite the live run's (and possibly the recording): choose another folder",
                    out.display()
                );
            }
            let file = match with {
                Some(f) => f,
                None => launch::replay::stored_launch_file(&recording, &verified.manifest, &out)?,
            };
            let seconds = verified.duration_seconds();
            drop(verified);
            let file = with_ws(launch::file::LaunchFile::load(&file)?, ws);
            let mut args = Vec::new();
            if max_speed {
                args.push("--max-speed".to_owned());
            } else if let Some(r) = rate {
                args.extend(["--rate".to_owned(), r.to_string()]);
            }
            if looped {
                args.push("--loop".to_owned());
            }
            let replay = launch::ReplayPlan {
                recording: absolute(&recording)?,
                args,
                seconds: (!looped).then_some(seconds),
            };
            let plan = launch::Plan::with_record(file, Some(out), Some(replay), Some(false))?;
            Ok(launch::execute(&plan, terminate)?)
        }
        Cmd::Info { recording } => {
            let r = launch::recording::Recording::open_with_budget(&recording, 0)?;
            {
                use std::io::Write as _;
                // A closed stdout (`launch info … | head`) loses the rest, without a panic.
                let _ = write!(std::io::stdout(), "{}", launch::info::report(&r));
            }
            Ok(0)
        }
        Cmd::RecordNode {
            stage,
            out,
            launch_file,
            scenario,
            every_step,
        } => {
            let opts = launch::recorder::RecordOptions {
                run: stage.run_or_default(),
                out,
                launch_file,
                scenario,
                every_step,
            };
            let result = launch::recorder::run(&opts, terminate).context("recorder")?;
            if let Some(path) = stage.summary {
                common::summary::write_json(&path, &result.to_json())
                    .with_context(|| format!("writing the summary {}", path.display()))?;
            }
            Ok(0)
        }
        Cmd::ReplayNode {
            stage,
            recording,
            sync_frames,
            frame_timeout,
            rate,
            max_speed,
            looped,
        } => {
            let opts = launch::replay::ReplayOptions {
                run: stage.run_or_default(),
                sync_frames,
                frame_timeout: Duration::from_secs_f64(frame_timeout),
                pace: pace(rate, max_speed),
                looped,
            };
            // Verified completely before the node exists: a bad file publishes nothing.
            let r = launch::recording::Recording::open(&recording)?;
            let result = launch::replay::run(&r, &opts, terminate).context("replay")?;
            if let Some(path) = stage.summary {
                common::summary::write_json(&path, &result.to_json(&r))
                    .with_context(|| format!("writing the summary {}", path.display()))?;
            }
            Ok(0)
        }
    }
}
