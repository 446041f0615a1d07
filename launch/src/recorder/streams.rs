//! [`Streams`]: what the recorder reads (`splits` first, so no event is missed, then `unions`,
//! `evolution` and `model`) and the `frame-acks` it writes.

use common::run::RunId;
use common::stream::{
    EvolutionStream, FrameAckStream, ModelStream, Reader, SplitStream, Stream, StreamError,
    UnionsStream, Writer,
};
use iceoryx2::prelude::{Node, ipc};

/// The recorder's streams, kept open while it records.
pub(super) struct Streams {
    _model: Stream<ModelStream>,
    _splits: Stream<SplitStream>,
    /// The evolution stream (whether it still has a writer).
    pub(super) evolution: Stream<EvolutionStream>,
    /// Split batches, lossless.
    pub(super) split_reader: Reader<SplitStream>,
    _unions: Stream<UnionsStream>,
    /// The physics' union-membership snapshots (a resumed recording starts from one).
    pub(super) unions_reader: Reader<UnionsStream>,
    /// Evolution samples.
    pub(super) evolution_reader: Reader<EvolutionStream>,
    /// The model, from history.
    pub(super) model_reader: Reader<ModelStream>,
    /// Frame acknowledgements to the physics.
    pub(super) acks: Writer<FrameAckStream>,
}

impl Streams {
    /// Opens them for `run` on `node`: the splits reader first, since a lossless writer holds
    /// events only for connected readers.
    pub(super) fn open(node: &Node<ipc::Service>, run: &RunId) -> Result<Self, StreamError> {
        let splits = Stream::<SplitStream>::open(node, run)?;
        let split_reader = splits.reader()?;
        let unions = Stream::<UnionsStream>::open(node, run)?;
        let unions_reader = unions.reader()?;
        let evolution = Stream::<EvolutionStream>::open(node, run)?;
        let evolution_reader = evolution.reader()?;
        let model = Stream::<ModelStream>::open(node, run)?;
        let model_reader = model.reader()?;
        let acks = Stream::<FrameAckStream>::open(node, run)?.writer(1)?;
        Ok(Self {
            _model: model,
            _splits: splits,
            evolution,
            split_reader,
            _unions: unions,
            unions_reader,
            evolution_reader,
            model_reader,
            acks,
        })
    }
}
