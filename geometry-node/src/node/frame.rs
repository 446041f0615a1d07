//! One frame, once its samples are in hand: built, checked (`--check`), counted and handed to
//! the outputs ([`FrameSink`]).

use super::error::NodeError;
use crate::output::OutputThread;
use crate::scene::FrameInfo;
use crate::views::{EntityTable, FrameBuilder};
use common::protocol::PaceMeter;
use common::stream::{EvolutionStream, Received, TopologyStream};
use std::time::Instant;
use tracing::debug;

/// Frame-build statistics and the last frame's figures.
#[derive(Debug, Default)]
pub(super) struct Stats {
    pub(super) builds: u64,
    pub(super) skipped: u64,
    pub(super) build_ms_sum: f64,
    pub(super) build_ms_max: f64,
    pub(super) faces_last: u64,
    pub(super) fragments_last: u64,
    pub(super) digest_last: Option<String>,
    pub(super) step_first: Option<u64>,
    pub(super) step_last: Option<u64>,
    pub(super) checked: u64,
}

/// Everything a frame needs after the samples are in hand.
pub(super) struct FrameSink<'a> {
    pub(super) builder: FrameBuilder,
    pub(super) check: bool,
    pub(super) outputs: OutputThread,
    pub(super) entities: &'a EntityTable,
    pub(super) stats: Stats,
    pub(super) pace: PaceMeter,
}

impl FrameSink<'_> {
    /// Builds, checks and outputs the frame of `evolution` on `topology`.
    pub(super) fn frame(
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
