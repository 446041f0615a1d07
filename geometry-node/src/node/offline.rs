//! The offline loop: every frame step held until its topology frame arrives, acknowledged, and
//! rendered when due, so the physics never runs ahead of a frame.

use super::error::NodeError;
use super::frame::FrameSink;
use super::streams::{POLL, Streams, check_evolution};
use super::summary::Ending;
use common::payload::{FLAG_END_OF_RUN, FLAG_FRAME};
use common::protocol::send_frame_ack;
use common::stream::{Received, TopologyStream};
use common::stream::{UPSTREAM_GRACE, WriterWatch};
use std::sync::atomic::{AtomicBool, Ordering};
use tracing::warn;

/// What waiting for a frame step's topology gave.
enum TopologyWait {
    Matched,
    Ahead(u64),
    Stopped,
}

/// Runs offline until the end of the run or `stop`; returns how it ended and the frame steps
/// acknowledged.
pub(super) fn offline(
    streams: &Streams,
    sink: &mut FrameSink<'_>,
    stop: &AtomicBool,
    every: u64,
) -> Result<(Ending, u64), NodeError> {
    let masses = sink.entities.len() * common::lattice::CORNERS;
    let mut topology: Option<Received<TopologyStream>> = None;
    let mut acked = 0u64;
    let mut evolution_writer = WriterWatch::new(UPSTREAM_GRACE);
    loop {
        if stop.load(Ordering::Relaxed) {
            return Ok((Ending::Stopped, acked));
        }
        if !streams.evolution_reader.has_samples() {
            streams.evolution_reader.wait(POLL)?;
            if !streams.evolution_reader.has_samples() {
                evolution_writer.check(&streams.evolution, || "a frame step".to_owned())?;
                continue;
            }
        }
        let Some(evolution) = streams.evolution_reader.latest()? else {
            continue;
        };
        let h = *evolution.user_header();
        let end = h.flags & FLAG_END_OF_RUN != 0;
        if h.flags & FLAG_FRAME == 0 && !end {
            continue;
        }
        check_evolution(&h, evolution.payload().len(), masses)?;
        let mut topology_writer = WriterWatch::new(UPSTREAM_GRACE);
        let wait = loop {
            if streams.topology_reader.has_samples() {
                // A reader may borrow one sample at a time: release the held one first.
                drop(topology.take());
                topology = streams.topology_reader.latest()?;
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
            streams.topology_reader.wait(POLL)?;
            topology_writer.check(&streams.topology, || {
                format!(
                    "the topology after {} split events (step {})",
                    h.split_events, h.step
                )
            })?;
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
                send_frame_ack(&streams.acks, h.step, 0)?;
                acked += 1;
                if h.step.is_multiple_of(every) || end {
                    sink.stats.skipped += 1;
                }
            }
            TopologyWait::Matched => {
                send_frame_ack(&streams.acks, h.step, 0)?;
                acked += 1;
                if let Some(t) = &topology
                    && (h.step.is_multiple_of(every) || end)
                {
                    sink.frame(&evolution, t)?;
                }
            }
        }
        if end {
            return Ok((Ending::EndOfRun, acked));
        }
    }
}
