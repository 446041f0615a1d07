//! The node's streams: opening them, waiting for the model, checking an evolution sample against
//! it, and the goodbye on the acknowledgements.

use super::error::NodeError;
use crate::views::EntityTable;
use common::payload::{EvolutionHeader, FLAG_END_OF_RUN, ModelHeader};
use common::protocol::send_frame_ack;
use common::run::RunId;
use common::stream::{
    EvolutionStream, FrameAckStream, ModelStream, Reader, Stream, TopologyStream, Writer,
};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

/// How long a reader waits for a sample before the loop looks again (stop flag, writers).
pub(super) const POLL: Duration = Duration::from_millis(50);
/// How long the acknowledgement port stays open after the goodbye (an ack flagged
/// [`FLAG_END_OF_RUN`]) at most: samples of a publisher that is gone cannot be read, and the
/// producer polls its acks every 20 ms. The node leaves sooner once the producer has left the
/// evolution stream (it has read the goodbye and finished).
pub const GOODBYE_LINGER: Duration = Duration::from_millis(200);
/// How often the lingering node looks whether the producer has left.
const GOODBYE_POLL: Duration = Duration::from_millis(2);

/// The streams the node reads, and its acknowledgements.
pub(super) struct Streams {
    /// Kept so the model service outlives its reader.
    _model: Stream<ModelStream>,
    pub(super) evolution: Stream<EvolutionStream>,
    pub(super) topology: Stream<TopologyStream>,
    pub(super) model_reader: Reader<ModelStream>,
    pub(super) evolution_reader: Reader<EvolutionStream>,
    pub(super) topology_reader: Reader<TopologyStream>,
    pub(super) acks: Writer<FrameAckStream>,
}

/// Checks an evolution sample's header against its payload (`len` positions) and the model.
pub(super) fn check_evolution(
    h: &EvolutionHeader,
    len: usize,
    masses: usize,
) -> Result<(), NodeError> {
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

/// Tells the producer this consumer leaves, and gives it time to read that: until the producer
/// has left `evolution` (it read the goodbye and finished), at most [`GOODBYE_LINGER`].
pub(super) fn goodbye(
    acks: &Writer<FrameAckStream>,
    evolution: &Stream<EvolutionStream>,
    step: u64,
) -> Result<(), NodeError> {
    send_frame_ack(acks, step, FLAG_END_OF_RUN)?;
    let started = std::time::Instant::now();
    while started.elapsed() < GOODBYE_LINGER && evolution.writer_count() > 0 {
        std::thread::sleep(GOODBYE_POLL);
    }
    Ok(())
}

/// Opens the run's streams: readers of the model, evolution and topology, the ack writer.
pub(super) fn open_streams(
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

/// Waits for the model message (`None` on `stop`) and builds its entity table.
pub(super) fn wait_model(
    streams: &Streams,
    stop: &AtomicBool,
) -> Result<Option<(ModelHeader, EntityTable)>, NodeError> {
    loop {
        if let Some(sample) = streams.model_reader.receive()? {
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
        streams.model_reader.wait(POLL)?;
    }
}
