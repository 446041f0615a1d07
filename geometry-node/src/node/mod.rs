//! The geometry node's run loop over the streams (ARCHITECTURE.md, "the run protocol").
//!
//! Offline (the default), for every evolution sample flagged [`common::payload::FLAG_FRAME`] the node holds it,
//! waits for the topology frame tagged with the same `split_events` (holding the newest topology
//! sample meanwhile), acknowledges the step on `frame-acks` (every frame step, rendered or not), and
//! then renders the frame if `step % every == 0` or it is the last one. The physics therefore never
//! runs ahead of a frame, and offline output is deterministic whatever the machine load.
//!
//! Live (`live = true`), every 20 ms of wall time the node takes the latest evolution sample and
//! the latest topology frame, and renders them if the step is in a period of `every` steps
//! (default: the frame period) of simulated time later than the last rendered one's
//! ([`common::protocol::LiveSampler`]): at most one frame per period and at most 50 per second, so a physics slower
//! than the clock gets fewer frames, never more. It
//! never acknowledges, so it never slows the physics.
//!
//! Modules: `streams` (opening, the model, the goodbye), `frame` (one frame built and output),
//! `offline` and `live` (the two loops), `summary` ([`NodeSummary`]), `error` ([`NodeError`]);
//! this module holds the options and the run's order of steps.

mod error;
mod frame;
mod live;
mod offline;
mod streams;
mod summary;

pub use error::NodeError;
pub use streams::GOODBYE_LINGER;
pub use summary::{Ending, NodeSummary};

use crate::output::{OutputOptions, OutputThread, Outputs};
use crate::views::{FrameBuilder, View};
use crate::ws::{LiveView, WsAddress};
use common::protocol::PaceMeter;
use common::run::RunId;
use frame::{FrameSink, Stats};
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use streams::{Streams, goodbye, open_streams, wait_model};
use tracing::{info, warn};

/// The node's settings (the command line).
#[derive(Debug, Clone)]
pub struct NodeOptions {
    /// The run.
    pub run: RunId,
    /// The view rendered.
    pub view: View,
    /// Render every this many steps (live: at most once per this many steps); `None` = the
    /// model's frame period. Must be a multiple of the frame period.
    pub every: Option<u64>,
    /// Live mode.
    pub live: bool,
    /// The outputs.
    pub outputs: OutputOptions,
    /// Where to write the summary JSON.
    pub summary: Option<PathBuf>,
    /// Serve the live view (Foxglove WebSocket) on this address.
    pub ws: Option<WsAddress>,
    /// Check every frame's fragments against what the geometry view promises
    /// ([`crate::check::surface_fault`]); the first fault stops the node with an error.
    pub check: bool,
}

/// Runs the node until the end of the run or `stop`. Writes the summary if asked.
pub fn run(
    options: &NodeOptions,
    stop: &AtomicBool,
    generator: &str,
) -> Result<NodeSummary, NodeError> {
    // Before the node exists (the launcher's sign of readiness): a taken port fails the start.
    let live_view = match &options.ws {
        None => None,
        Some(address) => {
            let view = LiveView::start(address, "fracture pipeline: geometry-node")?;
            if !address.is_loopback() {
                warn!(
                    address = %view.address(),
                    "the live view listens beyond this machine: anyone who can reach it sees the run"
                );
            }
            info!(
                "live view on {}: in Foxglove, Open connection → Foxglove WebSocket → this URL",
                view.url()
            );
            Some(Arc::new(view))
        }
    };
    let node = options.run.node("geometry")?;
    let streams = open_streams(&node, &options.run)?;
    info!(
        run = options.run.as_str(),
        view = options.view.name(),
        live = options.live,
        "geometry node ready"
    );
    let result = run_with(options, &streams, stop, generator, live_view.clone());
    // Every connection closed and the port free before the summary says the run is over.
    let live_figures = live_view.map(|v| {
        v.stop();
        v.figures()
    });
    let result = result.map(|mut summary| {
        summary.live_view = live_figures;
        summary
    });
    if result.is_err() && !options.live {
        // Do not leave the physics waiting for a consumer that has gone.
        let _ = goodbye(&streams.acks, &streams.evolution, u64::MAX);
    }
    let summary = result?;
    if let Some(path) = &options.summary {
        common::summary::write_json(path, &summary.to_json(&options.run)).map_err(|source| {
            NodeError::Summary {
                path: path.clone(),
                source,
            }
        })?;
    }
    Ok(summary)
}

/// The run once the streams are open: the model, the loop, the outputs finished, the goodbye.
fn run_with(
    options: &NodeOptions,
    streams: &Streams,
    stop: &AtomicBool,
    generator: &str,
    live_view: Option<Arc<LiveView>>,
) -> Result<NodeSummary, NodeError> {
    let Some((model, entities)) = wait_model(streams, stop)? else {
        let outputs = Outputs::open(options.outputs.clone(), generator, live_view)?;
        let figures = outputs.finish(None, false)?;
        return Ok(NodeSummary::new(
            Ending::Stopped,
            options.view,
            0,
            figures,
            Stats::default(),
        ));
    };
    let steps_per_frame = u64::from(model.steps_per_frame.max(1));
    let every = options.every.unwrap_or(steps_per_frame);
    if every == 0 || !every.is_multiple_of(steps_per_frame) {
        return Err(NodeError::Every {
            every,
            steps_per_frame: model.steps_per_frame,
        });
    }
    info!(
        masses = model.mass_count,
        entities = model.entity_count,
        steps_per_frame = model.steps_per_frame,
        every,
        "model received"
    );
    let mut sink = FrameSink {
        builder: FrameBuilder::new(options.view, model.edge_length),
        check: options.check,
        outputs: OutputThread::open(options.outputs.clone(), generator, live_view)?,
        entities: &entities,
        stats: Stats::default(),
        pace: PaceMeter::default(),
    };
    let (ending, acked) = if options.live {
        (live::live(streams, &mut sink, stop, every)?, 0)
    } else {
        offline::offline(streams, &mut sink, stop, every)?
    };
    // Offline, every frame step from 0 on is the node's to draw: a scene that starts later (the
    // node was restarted, or started by hand mid-run) lacks the frames before and is not complete.
    // Live frames are samples, so only a restart says that some are missing.
    let whole = if options.live {
        common::run::restart_attempt() == 0
    } else {
        sink.stats.step_first.is_none_or(|s| s == 0)
    };
    let figures = sink.outputs.finish(ending == Ending::EndOfRun && whole)?;
    if !whole {
        warn!(
            first_step = sink.stats.step_first,
            "this node joined the run late: its outputs lack the frames before its first, and its scene is marked incomplete"
        );
    }
    if !options.live {
        let step = sink.stats.step_last.unwrap_or(0);
        goodbye(&streams.acks, &streams.evolution, step)?;
    }
    info!(
        frames = figures.frames,
        pictures = figures.pictures,
        mcap_bytes = figures.mcap_bytes,
        ?ending,
        "geometry node done"
    );
    Ok(NodeSummary::new(
        ending,
        options.view,
        acked,
        figures,
        sink.stats,
    ))
}
