//! The topology stage's run loop with the oracle (the `topology-oracle` binary): the protocol of
//! ARCHITECTURE.md. The `splits` reader is created before the model is read; one frame tagged 0
//! right after construction; then, once a batch flagged [`FLAG_FRAME`]
//! is applied and something changed since the last frame, one frame tagged with the events applied
//! (at most one per frame step); a gap is repaired from the newest `unions` snapshot
//! (the batches from the gap on wait until a snapshot covers them); the frame after the end-of-run
//! batch carries [`FLAG_END_OF_RUN`] and ends the loop.

use super::error::OracleError;
use super::structure::Oracle;
use common::UnionId;
use common::payload::face_kind;
use common::payload::{FLAG_END_OF_RUN, FLAG_FRAME, SplitBatchHeader, SplitEvent, UnionsHeader};
use common::run::{RunError, RunId};
use common::stream::{
    ModelStream, SplitStream, Stream, StreamError, TopologyStream, UPSTREAM_GRACE, UnionsStream,
    UpstreamGone, WriterWatch,
};
use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

const POLL: Duration = Duration::from_millis(20);

/// Why the node stopped with an error.
#[derive(Debug, thiserror::Error)]
pub enum OracleNodeError {
    /// The run's iceoryx2 node could not be created.
    #[error(transparent)]
    Run(#[from] RunError),
    /// A stream failed.
    #[error(transparent)]
    Stream(#[from] StreamError),
    /// The model or an event is unusable.
    #[error(transparent)]
    Oracle(#[from] OracleError),
    /// The producer went away without ending the run.
    #[error(transparent)]
    UpstreamGone(#[from] UpstreamGone),
}

/// What the node did (its `--summary` JSON).
#[derive(Debug, Clone, PartialEq)]
pub struct OracleSummary {
    /// Events applied.
    pub split_events_applied: u64,
    /// Frames published.
    pub frames: u64,
    /// Resynchronisations from a snapshot.
    pub resyncs: u64,
    /// Boundary faces of the last frame.
    pub boundary_faces: u64,
    /// Fragments of the last frame.
    pub fragments: u64,
    /// Face pairs unsewn (crack faces / 2) in the last frame.
    pub faces_unsewn: u64,
    /// BLAKE3 (hex) of the last frame's faces (the raw 44-byte faces, little-endian).
    pub faces_digest: String,
    /// The end of the run was applied.
    pub end_of_run: bool,
}

impl OracleSummary {
    /// The summary as JSON (field names as the G-map node's where they apply).
    pub fn to_json(&self) -> serde_json::Value {
        serde_json::json!({
            "node": "topology-oracle",
            "split_events_applied": self.split_events_applied,
            "frames": self.frames,
            "resyncs": self.resyncs,
            "boundary_faces": self.boundary_faces,
            "fragments": self.fragments,
            "faces_unsewn": self.faces_unsewn,
            "faces_digest": self.faces_digest,
            "cpu_seconds": common::summary::cpu_seconds(),
            "end_of_run": self.end_of_run,
        })
    }
}

/// BLAKE3 (hex) of faces as laid out in the contract: 4 masses, 4 vertices, entity, fragment
/// (u32 LE each), face, kind, 2 reserved bytes.
pub fn faces_digest(faces: &[common::payload::BoundaryFace]) -> String {
    let mut h = blake3::Hasher::new();
    for f in faces {
        for v in f
            .masses
            .iter()
            .map(|m| m.0)
            .chain(f.vertices.iter().map(|v| v.0))
        {
            h.update(&v.to_le_bytes());
        }
        h.update(&f.entity.0.to_le_bytes());
        h.update(&f.fragment.0.to_le_bytes());
        h.update(&[f.face, f.kind, f.reserved[0], f.reserved[1]]);
    }
    h.finalize().to_hex().to_string()
}

/// Runs the topology stage of `run` until the end of the run or `stop`.
pub fn run(run: &RunId, stop: &AtomicBool) -> Result<OracleSummary, OracleNodeError> {
    let node = run.node("topology")?;
    // The splits reader first: events sent from now on are held for us.
    let splits = Stream::<SplitStream>::open(&node, run)?;
    let split_reader = splits.reader()?;
    let model = Stream::<ModelStream>::open(&node, run)?;
    let model_reader = model.reader()?;
    let unions = Stream::<UnionsStream>::open(&node, run)?;
    let unions_reader = unions.reader()?;
    let topology = Stream::<TopologyStream>::open(&node, run)?;
    tracing::info!(run = %run, "topology oracle ready");
    let mut summary = OracleSummary {
        split_events_applied: 0,
        frames: 0,
        resyncs: 0,
        boundary_faces: 0,
        fragments: 0,
        faces_unsewn: 0,
        faces_digest: String::new(),
        end_of_run: false,
    };
    let mut oracle = loop {
        if let Some(sample) = model_reader.receive()? {
            break Oracle::from_model(sample.payload())?;
        }
        if stop.load(Ordering::Relaxed) {
            return Ok(summary);
        }
        model_reader.wait(POLL)?;
    };
    let writer = topology.writer(oracle.entity_count() * common::lattice::FACES)?;
    let publish =
        |o: &mut Oracle, end: bool, s: &mut OracleSummary| -> Result<(), OracleNodeError> {
            let (h, faces) = o.frame(end);
            writer.send_slice(h, faces)?;
            writer.notify()?;
            s.frames += 1;
            s.boundary_faces = u64::from(h.face_count);
            s.fragments = u64::from(h.fragment_count);
            s.split_events_applied = h.split_events;
            let cracks = faces.iter().filter(|f| f.kind == face_kind::CRACK).count() as u64;
            s.faces_unsewn = cracks / 2;
            if end {
                s.faces_digest = faces_digest(faces);
            }
            Ok(())
        };
    publish(&mut oracle, false, &mut summary)?;
    let mut backlog: VecDeque<(SplitBatchHeader, Vec<SplitEvent>)> = VecDeque::new();
    let mut snapshot: Option<(UnionsHeader, Vec<UnionId>)> = None;
    let mut ended = false;
    let mut upstream = WriterWatch::once_seen(UPSTREAM_GRACE);
    // Changed since the last frame; a frame step's batches are all applied.
    let (mut changed, mut frame_due) = (false, false);
    loop {
        while let Some(sample) = split_reader.receive()? {
            backlog.push_back((*sample.user_header(), sample.payload().to_vec()));
        }
        if let Some(s) = unions_reader.latest()? {
            snapshot = Some((*s.user_header(), s.payload().to_vec()));
        }
        while let Some((h, events)) = backlog.front() {
            let (h, end) = (*h, h.flags & FLAG_END_OF_RUN != 0);
            let first = events.first().map_or(h.first_sequence, |e| e.sequence);
            if first > oracle.split_events() {
                // A gap: resynchronise once a snapshot covers the missing events.
                match &snapshot {
                    Some((sh, u)) if sh.split_events >= first => {
                        if sh.split_events >= oracle.split_events() {
                            oracle.resync(u, sh.split_events, sh.step)?;
                            summary.resyncs += 1;
                            changed = true;
                            tracing::warn!(
                                expected = first,
                                resynced_to = sh.split_events,
                                "split events missed; resynchronised from the unions snapshot"
                            );
                        }
                    }
                    _ => break,
                }
            }
            let before = oracle.split_events();
            oracle.apply(events)?;
            changed |= oracle.split_events() != before;
            frame_due |= h.flags & FLAG_FRAME != 0;
            backlog.pop_front();
            if end {
                ended = true;
                break;
            }
        }
        if ended {
            publish(&mut oracle, true, &mut summary)?;
            summary.end_of_run = true;
            break;
        }
        // One frame per frame step at most, and none when nothing changed.
        if changed && frame_due {
            publish(&mut oracle, false, &mut summary)?;
            (changed, frame_due) = (false, false);
        }
        if stop.load(Ordering::Relaxed) {
            break;
        }
        // A geometry node that joins while we idle (the physics waiting on step 0, say) gets
        // the latest frame from history only when we update our connections.
        writer.update_connections()?;
        // (Only once the physics has been seen: it may start after us.)
        let gone = upstream.check(&splits, || "its end of run".to_owned());
        if !split_reader.has_samples() {
            gone?;
        }
        split_reader.wait(POLL)?;
    }
    Ok(summary)
}
