//! `geometry-node`: the geometry stage of the fracture pipeline (see the library docs).

use anyhow::Context as _;
use clap::Parser;
use geometry_node::animation::AnimationOptions;
use geometry_node::node::{self, NodeOptions};
use geometry_node::output::OutputOptions;
use geometry_node::render::RenderOptions;
use geometry_node::scene::SceneCompression;
use geometry_node::views::View;
use geometry_node::ws::WsAddress;
use std::path::PathBuf;

/// Affectation at 50 Hz: meshes, pictures and a Foxglove-ready MCAP from the physics' evolution
/// functions and the topology's boundary faces.
#[derive(Debug, Parser)]
#[command(version, about)]
struct Args {
    /// `--run-id` and `--summary`.
    #[command(flatten)]
    stage: common::cli::StageArgs,
    /// What to draw.
    #[arg(long, value_enum, default_value_t = View::Geometry)]
    view: View,
    /// Render every K physics steps (live: at most once per K steps of simulated time); default:
    /// the model's frame period. Must be a multiple of it.
    #[arg(long, value_name = "K", value_parser = clap::value_parser!(u64).range(1..))]
    every: Option<u64>,
    /// Check every frame's fragments (geometry view): closed and consistently oriented by
    /// topological vertex, with a positive volume; the first fault is an error.
    #[arg(long)]
    check: bool,
    /// Live mode: polls the latest frame every 20 ms of wall time and renders at most one per K
    /// steps of simulated time (`--every`); never slows the physics.
    #[arg(long)]
    live: bool,
    /// Output folder.
    #[arg(long, value_name = "DIR", default_value = "out")]
    out: PathBuf,
    /// Write frame_NNNNNN.glb (NNNNNN = step).
    #[arg(long)]
    glb: bool,
    /// Write frame_NNNNNN.ply.
    #[arg(long)]
    ply: bool,
    /// Write frame_NNNNNN.obj (+ .mtl).
    #[arg(long)]
    obj: bool,
    /// A PNG every N rendered frames (0: only the last frame's).
    #[arg(long, value_name = "N", default_value_t = 10)]
    png_every: u32,
    /// Record the run's scene to this MCAP file (relative paths are under --out).
    #[arg(long, value_name = "FILE")]
    mcap: Option<PathBuf>,
    /// How the scene MCAP's chunks are compressed: LZ4 at frame cost, or zstd for files about
    /// a third smaller, at about twice the CPU.
    #[arg(long, value_enum, value_name = "CODEC", default_value_t = SceneCompression::Lz4)]
    mcap_compression: SceneCompression,
    /// Write the rendered frames as one animated PNG (APNG) to this file (relative paths are under
    /// --out); the options below set it.
    #[arg(long, value_name = "FILE")]
    animation: Option<PathBuf>,
    /// Playback frame rate of the animation, frames per second.
    #[arg(long, value_name = "FPS", default_value_t = 25, value_parser = clap::value_parser!(u16).range(1..=100))]
    animation_fps: u16,
    /// Picture size of the animation.
    #[arg(long, value_name = "WxH", default_value = "320x240", value_parser = geometry_node::animation::parse_size)]
    animation_size: (u32, u32),
    /// Frames in the animation at most: a longer run keeps every 2nd, 4th, … rendered frame.
    #[arg(long, value_name = "N", default_value_t = 120, value_parser = clap::value_parser!(u32).range(2..=10_000))]
    animation_frames: u32,
    /// Serve the live view to Foxglove (WebSocket) on [ADDR:]PORT; ADDR defaults to 127.0.0.1
    /// (this machine only). Port 0 picks a free port; the URL is logged and in the summary.
    #[arg(long, value_name = "[ADDR:]PORT")]
    ws: Option<WsAddress>,
}

fn main() -> std::process::ExitCode {
    let args = Args::parse();
    if args.check && args.view != View::Geometry {
        // A command line whose flags do not go together: clap's error, exit 2.
        use clap::CommandFactory as _;
        Args::command()
            .error(
                clap::error::ErrorKind::ArgumentConflict,
                format!(
                    "--check with --view {}: the check is of the geometry view's fragment surfaces, expected --view geometry",
                    args.view.name()
                ),
            )
            .exit();
    }
    common::telemetry::exit_code("geometry-node", run(args))
}

fn run(args: Args) -> anyhow::Result<()> {
    common::telemetry::init("geometry-node");
    let stop = common::telemetry::termination_flag();
    let options = NodeOptions {
        run: args.stage.run_or_default(),
        view: args.view,
        every: args.every,
        live: args.live,
        check: args.check,
        outputs: OutputOptions {
            dir: args.out,
            glb: args.glb,
            ply: args.ply,
            obj: args.obj,
            png_every: args.png_every,
            mcap: args.mcap,
            mcap_compression: args.mcap_compression,
            view: args.view,
            render: RenderOptions::default(),
            animation: args.animation.map(|path| AnimationOptions {
                path,
                fps: args.animation_fps,
                width: args.animation_size.0,
                height: args.animation_size.1,
                max_frames: args.animation_frames,
            }),
        },
        summary: args.stage.summary,
        ws: args.ws,
    };
    let generator = concat!("geometry-node ", env!("CARGO_PKG_VERSION"));
    node::run(&options, &stop, generator).context("geometry node")?;
    Ok(())
}
