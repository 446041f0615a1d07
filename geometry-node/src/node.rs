//! The geometry node's run loop over the streams (ARCHITECTURE.md, "the run protocol").
//!
//! Offline (the default), for every evolution sample flagged [`FLAG_FRAME`] the node holds it,
//! waits for the topology frame tagged with the same `split_events` (holding the newest topology
//! sample meanwhile), acknowledges the step on `frame-acks` (every frame step, rendered or not), and
//! then renders the frame if `step % every == 0` or it is the last one. The physics therefore never
//! runs ahead of a frame, and offline output is deterministic whatever the machine load.
//!
//! Live (`live = true`), every 20 ms of wall time the node takes the latest evolution sample and
//! the latest topology frame, and renders them if the step is in a period of `every` steps
//! (default: the frame period) of simulated time later than the last rendered one's
//! ([`LiveSampler`]): at most one frame per period and at most 50 per second, so a physics slower
//! than the clock gets fewer frames, never more. It
//! never acknowledges, so it never slows the physics.

use crate::output::{OutputError, OutputFigures, OutputOptions, OutputThread, Outputs};
use crate::scene::FrameInfo;
use crate::views::{EntityTable, EntityTableError, FrameBuilder, FrameError, View};
use crate::ws::{LiveView, LiveViewError, LiveViewFigures, WsAddress};
use common::payload::{EvolutionHeader, FLAG_END_OF_RUN, FLAG_FRAME, ModelHeader};
use common::protocol::{LIVE_PERIOD, LiveSampler, PaceMeter, send_frame_ack};
use common::run::{RunError, RunId};
use common::stream::{
    EvolutionStream, FrameAckStream, ModelStream, Reader, Received, Stream, StreamError,
    StreamSpec, TopologyStream, UPSTREAM_GRACE, Writer, WriterWatch,
};
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};
use tracing::{debug, info, warn};

const POLL: Duration = Duration::from_millis(50);
/// How long the acknowledgement port stays open after the goodbye (an ack flagged
/// [`FLAG_END_OF_RUN`]): samples of a publisher that is gone cannot be read, and the producer
/// polls its acks every 20 ms.
pub const GOODBYE_LINGER: Duration = Duration::from_millis(200);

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

/// Why the node stopped with an error. Messages say what was expected.
#[derive(Debug, thiserror::Error)]
pub enum NodeError {
    /// The run's iceoryx2 node could not be created.
    #[error(transparent)]
    Run(#[from] RunError),
    /// A stream failed.
    #[error(transparent)]
    Stream(#[from] StreamError),
    /// The model message is not usable.
    #[error(transparent)]
    Model(#[from] EntityTableError),
    /// A frame could not be built.
    #[error("step {step}: {source}")]
    Frame {
        /// The step.
        step: u64,
        /// The cause.
        #[source]
        source: FrameError,
    },
    /// A fragment's surface broke what the geometry view promises (`--check`).
    #[error("step {step}: fragment {fragment}: {fault}")]
    Surface {
        /// The step.
        step: u64,
        /// The fragment.
        fragment: common::ids::FragmentId,
        /// What is wrong.
        fault: crate::check::SurfaceFault,
    },
    /// An output could not be written.
    #[error(transparent)]
    Output(#[from] OutputError),
    /// `--every` is not a multiple of the model's frame period.
    #[error(
        "--every {every}: expected a positive multiple of the model's frame period ({steps_per_frame} steps)"
    )]
    Every {
        /// The value given.
        every: u64,
        /// The model's frame period.
        steps_per_frame: u32,
    },
    /// A sample's header disagrees with its payload or with the model.
    #[error("{stream} sample of step {step}: {what}")]
    BadSample {
        /// The stream.
        stream: &'static str,
        /// The step (or split count for topology).
        step: u64,
        /// What is wrong.
        what: String,
    },
    /// An upstream stream lost its writer while the node waited on it.
    #[error(
        "stream {stream}: no writer for {grace:?} while waiting for {waiting_for}; did the upstream node exit?"
    )]
    UpstreamGone {
        /// The stream.
        stream: String,
        /// What the node waited for.
        waiting_for: String,
        /// The grace period.
        grace: Duration,
    },
    /// The live view could not start.
    #[error(transparent)]
    LiveView(#[from] LiveViewError),
    /// The summary file could not be written.
    #[error("cannot write summary {path}: {source}")]
    Summary {
        /// The file.
        path: PathBuf,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
}

/// How the run ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Ending {
    /// The producer flagged the end of the run.
    EndOfRun,
    /// SIGINT/SIGTERM.
    Stopped,
}

/// The figures of a run (the `--summary` JSON).
#[derive(Debug, Clone, PartialEq)]
pub struct NodeSummary {
    /// How the run ended.
    pub ending: Ending,
    /// The view.
    pub view: View,
    /// Frame steps acknowledged (offline).
    pub frames_acked: u64,
    /// Frames built (each rendered to the outputs asked for).
    pub frames_built: u64,
    /// Frames whose every fragment passed [`crate::check::surface_fault`] (`--check`).
    pub frames_checked: u64,
    /// Frame steps that got no frame although one was due (every `every` steps): live, those the
    /// sampling passed over (the physics went on past them between two polls); offline, those
    /// whose topology was already ahead.
    pub frame_steps_skipped: u64,
    /// Output figures (frames rendered, pictures, MCAP size).
    pub outputs: OutputFigures,
    /// Boundary faces of the last rendered frame.
    pub boundary_faces_last: u64,
    /// Fragments of the last rendered frame.
    pub fragments_last: u64,
    /// Mean frame build time (the view's mesh), milliseconds.
    pub frame_build_ms_mean: f64,
    /// Largest frame build time, milliseconds.
    pub frame_build_ms_max: f64,
    /// [`crate::mesh::Mesh::digest`] of the last rendered frame.
    pub mesh_digest_last: Option<String>,
    /// Step of the first rendered frame (later than 0 offline when the node joined the run late,
    /// as a restarted one does: its scene then lacks the frames before it).
    pub step_first: Option<u64>,
    /// Step of the last rendered frame.
    pub step_last: Option<u64>,
    /// `FRACTURE_RESTART` of the launcher: which restart of the stage this process is (0: the
    /// first start).
    pub restart: u32,
    /// The live view's figures, when it ran.
    pub live_view: Option<LiveViewFigures>,
}

impl NodeSummary {
    /// The summary as JSON.
    pub fn to_json(&self, run: &RunId) -> serde_json::Value {
        // The process so far (outputs included), when the summary is written at exit.
        let cpu = common::summary::cpu_seconds();
        serde_json::json!({
            "node": "geometry",
            "run_id": run.as_str(),
            "ending": match self.ending { Ending::EndOfRun => "end_of_run", Ending::Stopped => "stopped" },
            "view": self.view.name(),
            "frames": self.outputs.frames,
            "frames_acked": self.frames_acked,
            "frames_built": self.frames_built,
            "frames_checked": self.frames_checked,
            "frame_steps_skipped": self.frame_steps_skipped,
            "pictures": self.outputs.pictures,
            "boundary_faces_last": self.boundary_faces_last,
            "fragments_last": self.fragments_last,
            "frame_build_ms_mean": self.frame_build_ms_mean,
            "frame_build_ms_max": self.frame_build_ms_max,
            "mesh_digest_last": self.mesh_digest_last,
            "step_first": self.step_first,
            "step_last": self.step_last,
            "restart": self.restart,
            "mcap_bytes": self.outputs.mcap_bytes,
            "mcap": self.outputs.mcap_path.as_ref().map(|p| p.display().to_string()),
            "last_picture": self.outputs.last_picture.as_ref().map(|p| p.display().to_string()),
            "animation": self.outputs.animation.as_ref().map(|a| a.path.display().to_string()),
            "animation_frames": self.outputs.animation.as_ref().map(|a| a.frames),
            "animation_bytes": self.outputs.animation.as_ref().map(|a| a.bytes),
            "cpu_seconds": cpu,
            "cpu_ms_per_frame": cpu.map(|c| c * 1e3 / self.frames_built.max(1) as f64),
            "ws_address": self.live_view.as_ref().map(|v| v.address.clone()),
            "ws_frames_sent": self.live_view.as_ref().map(|v| v.frames_sent),
            "ws_clients_max": self.live_view.as_ref().map(|v| v.clients_max),
        })
    }
}

struct Streams {
    /// Kept so the model service outlives its reader.
    _model: Stream<ModelStream>,
    evolution: Stream<EvolutionStream>,
    topology: Stream<TopologyStream>,
    model_reader: Reader<ModelStream>,
    evolution_reader: Reader<EvolutionStream>,
    topology_reader: Reader<TopologyStream>,
    acks: Writer<FrameAckStream>,
}

/// A stream's writer watch that fails the wait it guards once the writer is gone.
struct Upstream(WriterWatch);

impl Upstream {
    fn new() -> Self {
        Self(WriterWatch::new(UPSTREAM_GRACE))
    }

    fn check<S: StreamSpec>(
        &mut self,
        stream: &Stream<S>,
        waiting_for: &str,
    ) -> Result<(), NodeError> {
        if self.0.gone(stream) {
            return Err(NodeError::UpstreamGone {
                stream: stream.service_name().to_owned(),
                waiting_for: waiting_for.to_owned(),
                grace: UPSTREAM_GRACE,
            });
        }
        Ok(())
    }
}

/// Frame-build statistics and the last frame's figures.
#[derive(Debug, Default)]
struct Stats {
    builds: u64,
    skipped: u64,
    build_ms_sum: f64,
    build_ms_max: f64,
    faces_last: u64,
    fragments_last: u64,
    digest_last: Option<String>,
    step_first: Option<u64>,
    step_last: Option<u64>,
    checked: u64,
}

/// Everything a frame needs after the samples are in hand.
struct FrameSink<'a> {
    builder: FrameBuilder,
    check: bool,
    outputs: OutputThread,
    entities: &'a EntityTable,
    stats: Stats,
    pace: PaceMeter,
}

impl FrameSink<'_> {
    fn frame(
        &mut self,
        evolution: &Received<EvolutionStream>,
        topology: &Received<TopologyStream>,
    ) -> Result<(), NodeError> {
        let h = *evolution.user_header();
        let faces = topology.payload();
        let t0 = Instant::now();
        let mesh = self
            .builder
            .build(faces, evolution.payload(), self.entities)
            .map_err(|source| NodeError::Frame {
                step: h.step,
                source,
            })?;
        let ms = t0.elapsed().as_secs_f64() * 1e3;
        if self.check {
            for f in &mesh.fragments {
                if let Some(fault) = crate::check::surface_fault(mesh, f) {
                    return Err(NodeError::Surface {
                        step: h.step,
                        fragment: f.fragment,
                        fault,
                    });
                }
            }
            self.stats.checked += 1;
        }
        let digest = mesh.digest();
        self.stats.builds += 1;
        self.stats.build_ms_sum += ms;
        self.stats.build_ms_max = self.stats.build_ms_max.max(ms);
        self.stats.faces_last = faces.len() as u64;
        self.stats.fragments_last = u64::from(topology.user_header().fragment_count);
        self.stats.step_first.get_or_insert(h.step);
        self.stats.step_last = Some(h.step);
        debug!(
            step = h.step,
            faces = faces.len(),
            fragments = self.stats.fragments_last,
            ms,
            "frame built"
        );
        let info = FrameInfo {
            step: h.step,
            sim_time: h.sim_time,
            split_events: h.split_events,
        };
        let pace = self.pace.sample(h.step, h.sim_time, Instant::now());
        self.outputs.frame(mesh, &info, pace.as_ref(), &digest)?;
        self.stats.digest_last = Some(digest);
        Ok(())
    }
}

fn check_evolution(h: &EvolutionHeader, len: usize, masses: usize) -> Result<(), NodeError> {
    if h.mass_count as usize != len || len < masses {
        return Err(NodeError::BadSample {
            stream: "evolution",
            step: h.step,
            what: format!(
                "header says {} masses, payload has {len}, the model has {masses}",
                h.mass_count
            ),
        });
    }
    Ok(())
}

/// Tells the producer this consumer leaves, and gives it time to read that.
fn goodbye(acks: &Writer<FrameAckStream>, step: u64) -> Result<(), NodeError> {
    send_frame_ack(acks, step, FLAG_END_OF_RUN)?;
    std::thread::sleep(GOODBYE_LINGER);
    Ok(())
}

fn open_streams(
    node: &iceoryx2::prelude::Node<iceoryx2::prelude::ipc::Service>,
    run: &RunId,
) -> Result<Streams, NodeError> {
    let model = Stream::<ModelStream>::open(node, run)?;
    let evolution = Stream::<EvolutionStream>::open(node, run)?;
    let topology = Stream::<TopologyStream>::open(node, run)?;
    let acks = Stream::<FrameAckStream>::open(node, run)?;
    Ok(Streams {
        model_reader: model.reader()?,
        evolution_reader: evolution.reader()?,
        topology_reader: topology.reader()?,
        acks: acks.writer(1)?,
        _model: model,
        evolution,
        topology,
    })
}

fn wait_model(
    s: &Streams,
    stop: &AtomicBool,
) -> Result<Option<(ModelHeader, EntityTable)>, NodeError> {
    loop {
        if let Some(sample) = s.model_reader.receive()? {
            let h = *sample.user_header();
            let masses = sample.payload();
            if h.mass_count as usize != masses.len()
                || (h.entity_count as usize) * common::lattice::CORNERS != masses.len()
            {
                return Err(NodeError::BadSample {
                    stream: "model",
                    step: 0,
                    what: format!(
                        "header says {} masses and {} entities (8 masses each), payload has {}",
                        h.mass_count,
                        h.entity_count,
                        masses.len()
                    ),
                });
            }
            let table = EntityTable::from_model(masses, h.entity_count as usize)?;
            return Ok(Some((h, table)));
        }
        if stop.load(Ordering::Relaxed) {
            return Ok(None);
        }
        s.model_reader.wait(POLL)?;
    }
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
        let _ = goodbye(&streams.acks, u64::MAX);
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

fn run_with(
    options: &NodeOptions,
    s: &Streams,
    stop: &AtomicBool,
    generator: &str,
    live_view: Option<Arc<LiveView>>,
) -> Result<NodeSummary, NodeError> {
    let Some((model, entities)) = wait_model(s, stop)? else {
        let outputs = Outputs::open(options.outputs.clone(), generator, live_view)?;
        let figures = outputs.finish(None, false)?;
        return Ok(summary(
            Ending::Stopped,
            options.view,
            0,
            figures,
            Stats::default(),
        ));
    };
    let spf = u64::from(model.steps_per_frame.max(1));
    let every = options.every.unwrap_or(spf);
    if every == 0 || !every.is_multiple_of(spf) {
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
    let mut r = FrameSink {
        builder: FrameBuilder::new(options.view, model.edge_length),
        check: options.check,
        outputs: OutputThread::open(options.outputs.clone(), generator, live_view)?,
        entities: &entities,
        stats: Stats::default(),
        pace: PaceMeter::default(),
    };
    let (ending, acked) = if options.live {
        (live(s, &mut r, stop, every)?, 0)
    } else {
        offline(s, &mut r, stop, every)?
    };
    // Offline, every frame step from 0 on is the node's to draw: a scene that starts later (the
    // node was restarted, or started by hand mid-run) lacks the frames before and is not complete.
    // Live frames are samples, so only a restart says that some are missing.
    let whole = if options.live {
        common::run::restart_attempt() == 0
    } else {
        r.stats.step_first.is_none_or(|s| s == 0)
    };
    let figures = r.outputs.finish(ending == Ending::EndOfRun && whole)?;
    if !whole {
        warn!(
            first_step = r.stats.step_first,
            "this node joined the run late: its outputs lack the frames before its first, and its scene is marked incomplete"
        );
    }
    if !options.live {
        let step = r.stats.step_last.unwrap_or(0);
        goodbye(&s.acks, step)?;
    }
    info!(
        frames = figures.frames,
        pictures = figures.pictures,
        mcap_bytes = figures.mcap_bytes,
        ?ending,
        "geometry node done"
    );
    Ok(summary(ending, options.view, acked, figures, r.stats))
}

fn summary(
    ending: Ending,
    view: View,
    acked: u64,
    outputs: OutputFigures,
    stats: Stats,
) -> NodeSummary {
    NodeSummary {
        ending,
        view,
        frames_acked: acked,
        frames_built: stats.builds,
        frames_checked: stats.checked,
        frame_steps_skipped: stats.skipped,
        outputs,
        boundary_faces_last: stats.faces_last,
        fragments_last: stats.fragments_last,
        frame_build_ms_mean: if stats.builds > 0 {
            stats.build_ms_sum / stats.builds as f64
        } else {
            0.0
        },
        frame_build_ms_max: stats.build_ms_max,
        mesh_digest_last: stats.digest_last,
        step_first: stats.step_first,
        step_last: stats.step_last,
        restart: common::run::restart_attempt(),
        live_view: None,
    }
}

enum TopologyWait {
    Matched,
    Ahead(u64),
    Stopped,
}

fn offline(
    s: &Streams,
    r: &mut FrameSink<'_>,
    stop: &AtomicBool,
    every: u64,
) -> Result<(Ending, u64), NodeError> {
    let masses = r.entities.len() * common::lattice::CORNERS;
    let mut topology: Option<Received<TopologyStream>> = None;
    let mut acked = 0u64;
    let mut evolution_up = Upstream::new();
    loop {
        if stop.load(Ordering::Relaxed) {
            return Ok((Ending::Stopped, acked));
        }
        if !s.evolution_reader.has_samples() {
            s.evolution_reader.wait(POLL)?;
            if !s.evolution_reader.has_samples() {
                evolution_up.check(&s.evolution, "a frame step")?;
                continue;
            }
        }
        let Some(evolution) = s.evolution_reader.latest()? else {
            continue;
        };
        let h = *evolution.user_header();
        let end = h.flags & FLAG_END_OF_RUN != 0;
        if h.flags & FLAG_FRAME == 0 && !end {
            continue;
        }
        check_evolution(&h, evolution.payload().len(), masses)?;
        let mut topology_up = Upstream::new();
        let wait = loop {
            if s.topology_reader.has_samples() {
                // A reader may borrow one sample at a time: release the held one first.
                drop(topology.take());
                topology = s.topology_reader.latest()?;
            }
            if let Some(t) = &topology {
                let tagged = t.user_header().split_events;
                if tagged == h.split_events {
                    break TopologyWait::Matched;
                }
                if tagged > h.split_events {
                    break TopologyWait::Ahead(tagged);
                }
            }
            if stop.load(Ordering::Relaxed) {
                break TopologyWait::Stopped;
            }
            s.topology_reader.wait(POLL)?;
            topology_up.check(
                &s.topology,
                &format!(
                    "the topology after {} split events (step {})",
                    h.split_events, h.step
                ),
            )?;
        };
        match wait {
            TopologyWait::Stopped => return Ok((Ending::Stopped, acked)),
            TopologyWait::Ahead(tagged) => {
                // Only possible when the physics does not wait for this node: the frame would
                // mix two moments, so it is acknowledged but not rendered.
                warn!(
                    step = h.step,
                    expected = h.split_events,
                    tagged,
                    "topology is ahead of the positions; frame skipped (is the physics run with --sync-frames?)"
                );
                send_frame_ack(&s.acks, h.step, 0)?;
                acked += 1;
                if h.step.is_multiple_of(every) || end {
                    r.stats.skipped += 1;
                }
            }
            TopologyWait::Matched => {
                send_frame_ack(&s.acks, h.step, 0)?;
                acked += 1;
                if let Some(t) = &topology
                    && (h.step.is_multiple_of(every) || end)
                {
                    r.frame(&evolution, t)?;
                }
            }
        }
        if end {
            return Ok((Ending::EndOfRun, acked));
        }
    }
}

fn live(
    s: &Streams,
    r: &mut FrameSink<'_>,
    stop: &AtomicBool,
    every: u64,
) -> Result<Ending, NodeError> {
    let masses = r.entities.len() * common::lattice::CORNERS;
    let mut evolution: Option<Received<EvolutionStream>> = None;
    let mut topology: Option<Received<TopologyStream>> = None;
    let mut sampler = LiveSampler::new(every);
    let mut upstream = WriterWatch::new(UPSTREAM_GRACE);
    let mut next = Instant::now();
    loop {
        if stop.load(Ordering::Relaxed) {
            return Ok(Ending::Stopped);
        }
        if s.evolution_reader.has_samples() {
            drop(evolution.take());
            evolution = s.evolution_reader.latest()?;
        }
        if s.topology_reader.has_samples() {
            drop(topology.take());
            topology = s.topology_reader.latest()?;
        }
        if let (Some(e), Some(t)) = (&evolution, &topology) {
            let h = *e.user_header();
            let end = h.flags & FLAG_END_OF_RUN != 0;
            if sampler.take(h.step, end) {
                check_evolution(&h, e.payload().len(), masses)?;
                r.frame(e, t)?;
                r.stats.skipped = sampler.skipped();
            }
            if end {
                return Ok(Ending::EndOfRun);
            }
        }
        // Live, a producer that left without an end-of-run sample ends the run, not the node.
        if upstream.gone(&s.evolution) {
            warn!(
                grace = ?UPSTREAM_GRACE,
                "the evolution stream has no writer any more; finishing"
            );
            return Ok(Ending::Stopped);
        }
        next += LIVE_PERIOD;
        let now = Instant::now();
        if next > now {
            std::thread::sleep(next - now);
        } else {
            // Late (a slow frame): do not try to catch up, just keep the period from now.
            next = now;
        }
    }
}
