//! The live loop: every 20 ms of wall time the latest evolution sample and topology frame, drawn
//! at most once per period of simulated time; never acknowledges.

use super::error::NodeError;
use super::frame::FrameSink;
use super::streams::{Streams, check_evolution};
use super::summary::Ending;
use common::payload::FLAG_END_OF_RUN;
use common::protocol::{LIVE_PERIOD, LiveSampler};
use common::stream::WriterWatch;
use common::stream::{EvolutionStream, Received, TopologyStream, UPSTREAM_GRACE};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;
use tracing::warn;

/// Runs live until the end of the run, `stop`, or the evolution writer gone.
pub(super) fn live(
    streams: &Streams,
    sink: &mut FrameSink<'_>,
    stop: &AtomicBool,
    every: u64,
) -> Result<Ending, NodeError> {
    let masses = sink.entities.len() * common::lattice::CORNERS;
    let mut evolution: Option<Received<EvolutionStream>> = None;
    let mut topology: Option<Received<TopologyStream>> = None;
    let mut sampler = LiveSampler::new(every);
    let mut upstream = WriterWatch::new(UPSTREAM_GRACE);
    let mut next = Instant::now();
    loop {
        if stop.load(Ordering::Relaxed) {
            return Ok(Ending::Stopped);
        }
        if streams.evolution_reader.has_samples() {
            drop(evolution.take());
            evolution = streams.evolution_reader.latest()?;
        }
        if streams.topology_reader.has_samples() {
            drop(topology.take());
            topology = streams.topology_reader.latest()?;
        }
        if let (Some(e), Some(t)) = (&evolution, &topology) {
            let h = *e.user_header();
            let end = h.flags & FLAG_END_OF_RUN != 0;
            if sampler.take(h.step, end) {
                check_evolution(&h, e.payload().len(), masses)?;
                sink.frame(e, t)?;
                sink.stats.skipped = sampler.skipped();
            }
            if end {
                return Ok(Ending::EndOfRun);
            }
        }
        // Live, a producer that left without an end-of-run sample ends the run, not the node.
        if upstream.gone(&streams.evolution) {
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
