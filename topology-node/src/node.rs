//! The topology node's run loop over the streams (ARCHITECTURE.md, "the run protocol").
//!
//! The `splits` (and `unions`) readers are created before the model is read, so no event sent after
//! the model can be missed silently. The node builds the G-map, publishes the initial frame (tagged
//! 0), then repeatedly drains the split batches into a bounded queue and applies them in sequence
//! order. A gap (the next queued event is beyond the next expected sequence: a late start, a restart,
//! or an overflow) is repaired from the newest `unions` snapshot that reflects at least the gap
//! point, waiting for one if needed; events the snapshot already reflects are skipped. Once every
//! event up to a batch flagged [`FLAG_FRAME`] (the last batch of a frame step) is applied, and the
//! topology changed since its last frame, the node publishes one topology frame: at most one per
//! frame step, however the events were batched. The batch flagged [`FLAG_END_OF_RUN`] ends the run
//! with a final frame carrying that flag.

use crate::cracks::{CrackMap, Timeline};
use crate::topology::{ApplyError, ModelBuildError, ResyncError, Topology};
use common::payload::{
    CONTRACT_VERSION, FLAG_END_OF_RUN, FLAG_FRAME, SplitEvent, TopologyHeader, VersionMismatch,
    check_version,
};
use common::run::{RunError, RunId};
use common::stream::{
    ModelStream, Reader, SPLIT_BATCH_CAPACITY, SplitStream, Stream, StreamError, TopologyStream,
    UPSTREAM_GRACE, UnionsStream, UpstreamGone, Writer, WriterWatch,
};
use std::collections::VecDeque;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};
use tracing::{debug, info, warn};

/// How long the node waits for the model before it says what it waits for.
const WAITING_SAID_AFTER: Duration = Duration::from_secs(2);
/// How long a wait blocks before the loop checks the termination flag again.
const POLL: Duration = Duration::from_millis(50);
/// Events held while waiting for a resynchronisation snapshot (the stream's whole buffer, 64
/// batches). Older ones are dropped beyond it; the snapshot then has to reflect more.
const PENDING_CAPACITY: usize = 64 * SPLIT_BATCH_CAPACITY;

/// Why the topology node stopped with an error. The messages chain (`{:#}`) to what the streams,
/// the model or the events said.
#[derive(Debug, thiserror::Error)]
pub enum TopologyNodeError {
    /// The run's iceoryx2 node could not be created.
    #[error("creating the topology node")]
    CreatingNode(#[source] RunError),
    /// A stream failed.
    #[error(transparent)]
    Stream(#[from] StreamError),
    /// A message of another contract version.
    #[error(transparent)]
    Version(#[from] VersionMismatch),
    /// The model cannot be built into a topology.
    #[error("building the topology from the model stream")]
    Build(#[source] ModelBuildError),
    /// A split event cannot be applied (other than a gap or a disagreement, which resynchronise).
    #[error("applying a split event")]
    Apply(#[source] ApplyError),
    /// The unions snapshot cannot be resynchronised from.
    #[error("resynchronising from the unions snapshot")]
    Resync(#[source] ResyncError),
    /// A split batch whose header and payload disagree.
    #[error(
        "split batch at sequence {first_sequence}: header says {header_count} events, the sample holds {sample_count}"
    )]
    BatchLength {
        /// The batch's first sequence.
        first_sequence: u64,
        /// Events the header counts.
        header_count: u32,
        /// Events the sample holds.
        sample_count: usize,
    },
    /// The producer went away without ending the run.
    #[error(transparent)]
    UpstreamGone(#[from] UpstreamGone),
    /// The summary file could not be written.
    #[error("writing the summary {}", path.display())]
    Summary {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
}

/// The node's settings (the command line).
#[derive(Debug, Clone)]
pub struct Options {
    /// The run.
    pub run_id: RunId,
    /// Where to write the summary JSON.
    pub summary: Option<PathBuf>,
}

/// The figures of a run (the `--summary` file).
#[derive(Debug, Clone, Default)]
pub struct Summary {
    /// How the run ended: `end_of_run` or `stopped`.
    pub ending: &'static str,
    /// Split events the topology reflects (applied one by one or through a resync).
    pub split_events_applied: u64,
    /// Events applied one by one.
    pub events_applied_incrementally: u64,
    /// Faces unsewn (each sewn pair once).
    pub faces_unsewn: u64,
    /// α3-free faces at the end.
    pub boundary_faces: usize,
    /// Fragments at the end.
    pub fragments: usize,
    /// Darts of the map.
    pub darts: usize,
    /// Bytes held by the topology, per dart.
    pub bytes_per_dart: f64,
    /// Longest time spent applying the events of one drain, microseconds.
    pub max_apply_micros: u64,
    /// Resynchronisations from a unions snapshot.
    pub resyncs: u64,
    /// Longest resynchronisation, microseconds.
    pub max_resync_micros: u64,
    /// Topology frames published.
    pub frames: u64,
    /// Longest frame build and send, microseconds (wall clock: on a loaded machine it includes
    /// waits for a core).
    pub max_publish_micros: u64,
    /// Longest frame build and send in the node's own CPU time, microseconds.
    pub max_publish_cpu_micros: u64,
    /// Longest update of a frame's derived state (the boundary's vertex ids from the faces unsewn
    /// since the last frame, the fragments, the crack map) in CPU time, microseconds: what a frame
    /// costs beyond writing its faces.
    pub max_refresh_cpu_micros: u64,
    /// Its sum over the frames, CPU seconds (for the mean).
    refresh_cpu_seconds: f64,
    /// Fragment refreshes by the searches from the faces unsewn, and by the union-find over every
    /// entity (construction, resynchronisations, and frames that split off a large part).
    pub fragment_refreshes: [u64; 2],
    /// Events dropped from the pending queue while waiting for a snapshot.
    pub events_dropped: u64,
    /// Where the crack faces are (updated at every frame published).
    pub cracks: CrackMap,
    /// The figures of the frames published, in order (bounded: see [`Timeline`]).
    pub timeline: Timeline,
}

impl Summary {
    /// The summary as JSON.
    pub fn to_json(&self, run: &RunId) -> serde_json::Value {
        // The process so far (construction included), when the summary is written at exit.
        let cpu = common::summary::cpu_seconds();
        serde_json::json!({
            "node": "topology",
            "run_id": run.as_str(),
            "ending": self.ending,
            "split_events_applied": self.split_events_applied,
            "events_applied_incrementally": self.events_applied_incrementally,
            "faces_unsewn": self.faces_unsewn,
            "boundary_faces": self.boundary_faces,
            "fragments": self.fragments,
            "darts": self.darts,
            "bytes_per_dart": self.bytes_per_dart,
            "max_apply_micros": self.max_apply_micros,
            "resyncs": self.resyncs,
            "max_resync_micros": self.max_resync_micros,
            "frames": self.frames,
            "max_publish_micros": self.max_publish_micros,
            "max_publish_cpu_micros": self.max_publish_cpu_micros,
            "max_refresh_cpu_micros": self.max_refresh_cpu_micros,
            "mean_refresh_cpu_micros": self.refresh_cpu_seconds * 1e6 / self.frames.max(1) as f64,
            "fragment_refreshes_searched": self.fragment_refreshes[0],
            "fragment_refreshes_full": self.fragment_refreshes[1],
            "events_dropped": self.events_dropped,
            "cracks": self.cracks.to_json(),
            "timeline": self.timeline.entries().map(|f| self.cracks.figures_json(f)).collect::<Vec<_>>(),
            "cpu_seconds": cpu,
            "cpu_ms_per_frame": cpu.map(|c| c * 1e3 / self.frames.max(1) as f64),
        })
    }

    fn record(&mut self, topo: &Topology) {
        self.split_events_applied = topo.split_events();
        self.faces_unsewn = topo.faces_unsewn();
        self.boundary_faces = topo.boundary_face_count();
        self.fragments = topo.fragment_count();
        self.darts = topo.dart_count();
        self.bytes_per_dart = topo.memory_bytes() as f64 / topo.dart_count().max(1) as f64;
        self.fragment_refreshes = topo.fragment_refreshes();
    }
}

/// Runs the node until the end of the split stream or until `stop` is set, then writes the summary.
pub fn run(options: &Options, stop: &AtomicBool) -> Result<Summary, TopologyNodeError> {
    let summary = run_streams(options, stop)?;
    if let Some(path) = &options.summary {
        common::summary::write_json(path, &summary.to_json(&options.run_id)).map_err(|source| {
            TopologyNodeError::Summary {
                path: path.clone(),
                source,
            }
        })?;
    }
    Ok(summary)
}

fn micros(since: Instant) -> u64 {
    since.elapsed().as_micros().min(u128::from(u64::MAX)) as u64
}

fn run_streams(options: &Options, stop: &AtomicBool) -> Result<Summary, TopologyNodeError> {
    let run = &options.run_id;
    let node = run
        .node("topology")
        .map_err(TopologyNodeError::CreatingNode)?;
    // Readers first: the lossless split stream starts holding events for us now.
    let splits = Stream::<SplitStream>::open(&node, run)?;
    let split_reader = splits.reader()?;
    let unions = Stream::<UnionsStream>::open(&node, run)?;
    let unions_reader = unions.reader()?;
    let model = Stream::<ModelStream>::open(&node, run)?;
    let model_reader = model.reader()?;

    let mut summary = Summary {
        ending: "stopped",
        ..Default::default()
    };
    // Events that arrive while the model is awaited and built are held, not left in the stream's
    // buffer (a reader that does not receive loses samples beyond it).
    let mut inbox = Inbox {
        pending: VecDeque::with_capacity(PENDING_CAPACITY),
        end_total: None,
        frame_mark: None,
    };
    let Some(mut topo) = wait_model(
        run,
        &model_reader,
        stop,
        &mut |summary_ref: &mut Summary| inbox.drain(&split_reader, summary_ref),
        &mut summary,
    )?
    else {
        return Ok(summary);
    };
    drop(model_reader);
    info!(
        entities = topo.entity_count(),
        darts = topo.dart_count(),
        boundary_faces = topo.boundary_face_count(),
        "topology constructed"
    );
    let topology = Stream::<TopologyStream>::open(&node, run)?;
    let writer = topology.writer(6 * topo.entity_count())?;
    publish(&writer, &mut topo, 0, &mut summary)?;

    let mut upstream = WriterWatch::new(UPSTREAM_GRACE);
    let mut published = topo.split_events();
    loop {
        // A geometry node that joins while we idle gets the latest frame from history only when
        // the writer updates its connections.
        writer.update_connections()?;
        if stop.load(Ordering::Relaxed) {
            info!(events = topo.split_events(), "stopping on signal");
            break;
        }
        inbox.drain(&split_reader, &mut summary)?;
        let Inbox {
            pending,
            end_total,
            frame_mark,
        } = &mut inbox;
        // Apply in order; a gap needs a snapshot that reflects at least the gap point.
        let started = Instant::now();
        let mut need: Option<u64> = None;
        let mut resynced = false;
        while need.is_none() {
            let expected = topo.split_events();
            let Some(ev) = pending.front() else {
                // Nothing pending, yet the end of run or a frame step counts more events: they
                // were sent before this node came (a replay of a resumed recording starts so).
                if let Some(total) = end_total
                    .filter(|&t| t > expected)
                    .or_else(|| frame_mark.filter(|&m| m > expected))
                {
                    need = Some(total);
                }
                break;
            };
            if ev.sequence < expected {
                pending.pop_front();
                continue;
            }
            if ev.sequence > expected {
                need = Some(ev.sequence);
                break;
            }
            match topo.apply(ev) {
                Ok(_) => {
                    summary.events_applied_incrementally += 1;
                    pending.pop_front();
                }
                Err(e @ ApplyError::Inconsistent { .. }) => {
                    warn!(error = %e, "split event disagrees with the unions: resynchronising");
                    need = Some(ev.sequence + 1);
                }
                Err(e) => return Err(TopologyNodeError::Apply(e)),
            }
        }
        summary.max_apply_micros = summary.max_apply_micros.max(micros(started));
        if let Some(n) = need {
            resynced = try_resync(&unions_reader, &mut topo, n, &mut summary)?;
            if resynced {
                // Apply what follows the snapshot at once; the frame comes after that.
                continue;
            }
        }
        // A frame step's events are all applied: its frame (unless nothing changed since the
        // last one, which then is the step's frame too).
        if frame_mark.is_some_and(|m| topo.split_events() >= m) {
            *frame_mark = None;
            publish_if_new(&writer, &mut topo, &mut published, &mut summary)?;
        }
        if let Some(total) = *end_total
            && topo.split_events() >= total
            && pending.iter().all(|e| e.sequence < total)
        {
            publish(&writer, &mut topo, FLAG_END_OF_RUN, &mut summary)?;
            summary.ending = "end_of_run";
            info!(
                events = topo.split_events(),
                fragments = topo.fragment_count(),
                boundary_faces = topo.boundary_face_count(),
                "end of the split stream"
            );
            break;
        }
        // Upstream gone for good (exited, or killed)?
        if end_total.is_none() {
            upstream.check(&splits, || "its end of run".to_owned())?;
        }
        if need.is_some() && !resynced {
            unions_reader.wait(POLL)?;
        } else if !split_reader.has_samples() {
            split_reader.wait(POLL)?;
        }
    }
    summary.record(&topo);
    Ok(summary)
}

/// Waits for the model, builds its topology. `None` if stopped first. `idle` runs between waits.
fn wait_model(
    run: &RunId,
    reader: &Reader<ModelStream>,
    stop: &AtomicBool,
    idle: &mut dyn FnMut(&mut Summary) -> Result<(), TopologyNodeError>,
    summary: &mut Summary,
) -> Result<Option<Topology>, TopologyNodeError> {
    let started = Instant::now();
    let mut said = false;
    loop {
        if !said && started.elapsed() > WAITING_SAID_AFTER {
            // A hand-started node with no producer would otherwise wait without a word.
            said = true;
            info!(
                run = run.as_str(),
                "waiting for the model (is a physics or replay node running with this --run-id?)"
            );
        }
        if stop.load(Ordering::Relaxed) {
            return Ok(None);
        }
        if let Some(sample) = reader.latest()? {
            // The writer of the splits exists now: receiving connects to it, so its events beyond
            // the stream's buffer wait for us rather than being dropped while we build.
            idle(summary)?;
            let header = *sample.user_header();
            check_version("model stream", &header)?;
            let topo = Topology::from_model(&header, sample.payload())
                .map_err(TopologyNodeError::Build)?;
            summary.cracks = CrackMap::new(&header, sample.payload());
            idle(summary)?;
            return Ok(Some(topo));
        }
        idle(summary)?;
        reader.wait(POLL)?;
    }
}

/// What the split stream has delivered and the node not yet applied.
struct Inbox {
    /// The events, in order (bounded: see [`PENDING_CAPACITY`]).
    pending: VecDeque<SplitEvent>,
    /// The run's event count, once the batch flagged [`FLAG_END_OF_RUN`] came.
    end_total: Option<u64>,
    /// The newest frame step's event count (its batch flagged [`FLAG_FRAME`]) not yet published.
    frame_mark: Option<u64>,
}

impl Inbox {
    /// Moves every queued split batch into `pending` (bounded: the oldest events go first, and a
    /// resynchronisation then covers them).
    fn drain(
        &mut self,
        reader: &Reader<SplitStream>,
        summary: &mut Summary,
    ) -> Result<(), TopologyNodeError> {
        let Self {
            pending,
            end_total,
            frame_mark,
        } = self;
        while let Some(batch) = reader.receive()? {
            let h = *batch.user_header();
            check_version("split stream", &h)?;
            let events = batch.payload();
            if h.event_count as usize != events.len() {
                return Err(TopologyNodeError::BatchLength {
                    first_sequence: h.first_sequence,
                    header_count: h.event_count,
                    sample_count: events.len(),
                });
            }
            for ev in events {
                if pending.len() == PENDING_CAPACITY {
                    pending.pop_front();
                    summary.events_dropped += 1;
                }
                pending.push_back(*ev);
            }
            let total = h.first_sequence + u64::from(h.event_count);
            if h.flags & FLAG_FRAME != 0 {
                *frame_mark = Some(frame_mark.map_or(total, |m| m.max(total)));
            }
            if h.flags & FLAG_END_OF_RUN != 0 {
                *end_total = Some(total);
            }
        }
        Ok(())
    }
}

/// Resynchronises from the newest snapshot if it reflects at least `need` events.
fn try_resync(
    reader: &Reader<UnionsStream>,
    topo: &mut Topology,
    need: u64,
    summary: &mut Summary,
) -> Result<bool, TopologyNodeError> {
    let Some(sample) = reader.latest()? else {
        debug!(need, "waiting for a unions snapshot");
        return Ok(false);
    };
    let h = *sample.user_header();
    check_version("unions stream", &h)?;
    if h.split_events < need {
        debug!(
            need,
            snapshot = h.split_events,
            "unions snapshot too old, waiting"
        );
        return Ok(false);
    }
    let started = Instant::now();
    let before = topo.split_events();
    let unsewn = topo
        .resync(sample.payload(), h.split_events, h.step)
        .map_err(TopologyNodeError::Resync)?;
    summary.resyncs += 1;
    summary.max_resync_micros = summary.max_resync_micros.max(micros(started));
    info!(
        from = before,
        to = h.split_events,
        faces_unsewn = unsewn,
        "resynchronised from a unions snapshot"
    );
    Ok(true)
}

fn publish_if_new(
    writer: &Writer<TopologyStream>,
    topo: &mut Topology,
    published: &mut u64,
    summary: &mut Summary,
) -> Result<(), TopologyNodeError> {
    if topo.split_events() != *published {
        publish(writer, topo, 0, summary)?;
        *published = topo.split_events();
    }
    Ok(())
}

/// Sends one topology frame: the α3-free faces written in place into shared memory.
fn publish(
    writer: &Writer<TopologyStream>,
    topo: &mut Topology,
    flags: u32,
    summary: &mut Summary,
) -> Result<(), TopologyNodeError> {
    let started = Instant::now();
    let cpu = common::summary::thread_cpu_seconds;
    let cpu_started = cpu();
    topo.refresh();
    summary.cracks.update(topo);
    let cpu_refreshed = cpu();
    summary.timeline.push(summary.cracks.figures(topo));
    let header = TopologyHeader {
        contract_version: CONTRACT_VERSION,
        face_count: topo.boundary_face_count() as u32,
        split_events: topo.split_events(),
        step: topo.last_step(),
        fragment_count: topo.fragment_count() as u32,
        flags,
    };
    let mut faces = topo.boundary_faces();
    // The iterator yields exactly `boundary_face_count` faces (checked by `is_valid` in tests).
    writer.send_with(header, header.face_count as usize, |_| {
        faces.next().unwrap_or_default()
    })?;
    writer.notify()?;
    summary.frames += 1;
    summary.max_publish_micros = summary.max_publish_micros.max(micros(started));
    if let (Some(a), Some(b), Some(c)) = (cpu_started, cpu_refreshed, cpu()) {
        let us = |s: f64| (s * 1e6).round() as u64;
        summary.max_refresh_cpu_micros = summary.max_refresh_cpu_micros.max(us(b - a));
        summary.max_publish_cpu_micros = summary.max_publish_cpu_micros.max(us(c - a));
        summary.refresh_cpu_seconds += b - a;
    }
    summary.record(topo);
    debug!(
        split_events = header.split_events,
        faces = header.face_count,
        fragments = header.fragment_count,
        "topology frame"
    );
    Ok(())
}
