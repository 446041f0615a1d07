//! The recorder node (`launch record-node`, iceoryx2 node `recorder`): writes a run's streams to one
//! MCAP file ([`crate::recording`]).
//!
//! It subscribes to `splits` (first, so no event is missed), `evolution` and `model`, and is a frame
//! consumer: it acknowledges every [`FLAG_FRAME`] evolution step on `frame-acks` once the sample is
//! copied out of shared memory, so with `--sync-frames 2` the physics waits for it as for the
//! geometry, and no frame is lost, but not for the compression: a writer thread compresses and
//! writes, fed through a queue of at most [`QUEUE_FRAMES`] frames (their buffers are reused), so
//! the recorder holds at most that many frames' positions and the physics waits only when the
//! writer is that far behind. Split batches are kept until the evolution sample of their step arrives and are written
//! before it, so the file is in `(step, splits first)` order whatever the order the two streams were
//! read in. An evolution sample is written only once every split event it counts has been received.
//!
//! With `every_step`, every evolution sample the recorder sees is written; the physics waits only on
//! frame steps, so steps in between that the recorder could not keep up with are missing (the
//! recording stays consistent: each sample still comes with exactly the events dated before it).
//!
//! A recorder that joins a run late (restarted by the launcher after a crash) cannot have the split
//! events sent before it came: it records a *resumed* recording ([`crate::recording`]). At the
//! first frame step it sees, it takes the physics' `unions` snapshot of that step, writes it after
//! the model, and records from there; the manifest's `first_step` says where it starts.
//!
//! The file is finished (manifest, summary, rename into place) on the producer's end of run and on
//! SIGINT/SIGTERM; the manifest's `complete` tells which. On any error the temporary file is
//! removed, so a failed recording never looks valid.
//!
//! # Modules
//!
//! - `streams`: the streams the recorder reads and the acknowledgements it sends, opened in order;
//! - `session`: the recording in progress, which orders split batches and evolution samples into
//!   the file, and the loop that runs it;
//! - `background`: the writer thread that compresses and writes;
//! - `error` and `summary`: [`RecordError`] and [`RecordSummary`].

mod background;
mod error;
mod session;
mod streams;
mod summary;

pub use background::QUEUE_FRAMES;
pub use error::RecordError;
pub use session::SPLIT_WAIT;
pub use summary::RecordSummary;

use crate::recording::Manifest;
use common::payload::{CONTRACT_VERSION, FLAG_END_OF_RUN};
use common::protocol::send_frame_ack;
use common::run::RunId;
use std::path::PathBuf;
use std::sync::atomic::AtomicBool;
use streams::Streams;

/// The recorder's settings (its command line).
#[derive(Debug, Clone)]
pub struct RecordOptions {
    /// The run to record.
    pub run: RunId,
    /// The recording to write.
    pub out: PathBuf,
    /// The launch file of the run (its text goes into the manifest).
    pub launch_file: Option<PathBuf>,
    /// The scenario file of the run (its text goes into the manifest).
    pub scenario: Option<PathBuf>,
    /// Record the evolution functions at every step seen, not only at frame steps.
    pub every_step: bool,
}

fn read_text(path: &Option<PathBuf>) -> Result<(String, String), RecordError> {
    match path {
        None => Ok((String::new(), String::new())),
        Some(p) => {
            let text = std::fs::read_to_string(p).map_err(|source| RecordError::Input {
                path: p.display().to_string(),
                source,
            })?;
            let shown = std::fs::canonicalize(p).unwrap_or_else(|_| p.clone());
            Ok((shown.display().to_string(), text))
        }
    }
}

/// Records `opts.run` until its end of run or `stop`. Returns the summary.
pub fn run(opts: &RecordOptions, stop: &AtomicBool) -> Result<RecordSummary, RecordError> {
    let (scenario_path, scenario_text) = read_text(&opts.scenario)?;
    let (launch_file_path, launch_file_text) = read_text(&opts.launch_file)?;
    let node = opts.run.node("recorder")?;
    let streams = Streams::open(&node, &opts.run)?;
    tracing::info!(run = %opts.run, out = %opts.out.display(), every_step = opts.every_step, "recorder ready");
    let manifest = Manifest {
        run_id: opts.run.to_string(),
        scenario_path,
        scenario_text,
        launch_file_path,
        launch_file_text,
        recorder_version: env!("CARGO_PKG_VERSION").to_owned(),
        contract_version: CONTRACT_VERSION,
        every_step: opts.every_step,
        ..Default::default()
    };
    let result = session::record(&opts.out, opts.every_step, &streams, manifest, stop);
    // Whatever happened, the physics must not wait for us any more.
    let _ = send_frame_ack(&streams.acks, u64::MAX, FLAG_END_OF_RUN);
    result
}
