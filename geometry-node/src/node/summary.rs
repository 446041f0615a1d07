//! How a run ended and its figures: [`Ending`], [`NodeSummary`] (the `--summary` JSON).

use super::frame::Stats;
use crate::output::OutputFigures;
use crate::views::View;
use crate::ws::LiveViewFigures;
use common::run::RunId;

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

    /// The summary of a run from its pieces (the live view's figures are added by the caller).
    pub(super) fn new(
        ending: Ending,
        view: View,
        acked: u64,
        outputs: OutputFigures,
        stats: Stats,
    ) -> Self {
        Self {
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
}
