//! [`execute`]: one run of a [`Plan`], from the output folder's clean-up to `summary.json`: the
//! stages supervised, the scene joined to the recording, the run's figures, the exit code.

use crate::plan::Plan;
use crate::recording::{self, RecordingError};
use crate::supervise::{self, SuperviseError};
use crate::{outputs, progress, summary};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

/// Why a run could not be carried out (a node that fails is an exit code, not an error).
#[derive(Debug, thiserror::Error)]
pub enum ExecuteError {
    /// The output folder cannot be made.
    #[error("creating the output folder {}", .path.display())]
    OutputFolder {
        /// The folder.
        path: PathBuf,
        /// Why.
        #[source]
        error: std::io::Error,
    },
    /// The stages could not be supervised (their logs cannot be written).
    #[error(transparent)]
    Supervise(#[from] SuperviseError),
    /// The scene cannot be joined to the recording.
    #[error("adding the scene of {} to {}", .scene.display(), .recording.display())]
    Scene {
        /// The geometry's scene MCAP.
        scene: PathBuf,
        /// The recording.
        recording: PathBuf,
        /// Why.
        #[source]
        error: RecordingError,
    },
    /// `summary.json` cannot be written.
    #[error("writing {}", .path.display())]
    Summary {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        error: std::io::Error,
    },
}

/// Runs a plan; returns the process exit code. Writes `out/summary.json` whatever the outcome.
pub fn execute(plan: &Plan, terminate: &Arc<AtomicBool>) -> Result<u8, ExecuteError> {
    std::fs::create_dir_all(&plan.out).map_err(|error| ExecuteError::OutputFolder {
        path: plan.out.clone(),
        error,
    })?;
    // Nothing from an earlier run may pass for this run's results.
    // (Deleted on a thread while the nodes start; `_clearing` waits for it when the run ends.)
    let (removed, _clearing) = outputs::remove_stale_outputs(plan);
    if removed > 0 {
        common::say!(
            "launch: removed {removed} files an earlier run left in {}",
            plan.out.display()
        );
    }
    let scene = plan.record.then(|| plan.scene_file()).flatten();
    common::say!("launch: run {} → {}", plan.run, plan.out.display());
    let stop = Duration::from_secs_f64(plan.file.run.stop_timeout_s.unwrap_or(5.0));
    let ready = Duration::from_secs_f64(plan.file.run.ready_timeout_s.unwrap_or(30.0));
    let terminal = std::io::IsTerminal::is_terminal(&std::io::stderr());
    let mut progress = progress::Progress::new(&plan.run, plan.total(), terminal);
    let outcome = supervise::supervise(
        &plan.run,
        &plan.nodes,
        &plan.out.join("logs"),
        ready,
        stop,
        terminate,
        &mut || progress.tick(),
    );
    progress.finish();
    // Every child is reaped by now: a temporary file left in the output folder belongs to a node
    // that was killed before it could rename it, and what is left of the run in shared memory
    // can go.
    outputs::remove_temporaries(&plan.out);
    common::run::remove_leftovers(&plan.run);
    let outcome = outcome?;
    let ok = outcome.failure.is_none()
        && !outcome.interrupted
        && outcome.nodes.iter().all(|n| n.success());
    let mut merge_seconds = None;
    if ok && let Some(scene) = scene.filter(|p| p.is_file()) {
        // One file for the run and its scene: the geometry's Foxglove channels join the recording.
        // Streamed, a chunk at a time; it takes a while for a long run, so say so first.
        let run_mcap = plan.out.join("run.mcap");
        let mib = |p: &Path| std::fs::metadata(p).map_or(0.0, |m| m.len() as f64 / 1048576.0);
        common::say!(
            "launch: adding the scene ({:.0} MiB) to {} ({:.0} MiB)…",
            mib(&scene),
            run_mcap.display(),
            mib(&run_mcap)
        );
        let t0 = std::time::Instant::now();
        let added =
            recording::add_scene(&run_mcap, &scene).map_err(|error| ExecuteError::Scene {
                scene: scene.clone(),
                recording: run_mcap.clone(),
                error,
            })?;
        let took = t0.elapsed().as_secs_f64();
        merge_seconds = Some(took);
        common::say!(
            "launch: {added} scene messages of {} added to {} in {took:.1} s",
            scene.display(),
            run_mcap.display()
        );
    }
    let mut summary = summary::gather(plan, &outcome);
    // The run's wall time covers the merge too; the supervised part is kept beside it.
    summary["supervised_seconds"] = outcome.wall_seconds.into();
    summary["scene_merge_seconds"] = merge_seconds.into();
    summary["wall_seconds"] = (outcome.wall_seconds + merge_seconds.unwrap_or(0.0)).into();
    let path = plan.out.join("summary.json");
    common::summary::write_json(&path, &summary).map_err(|error| ExecuteError::Summary {
        path: path.clone(),
        error,
    })?;
    summary::print_main_figures(&summary);
    if let Some(f) = &outcome.failure {
        common::say!("launch: {f}; the run was stopped");
        return Ok(1);
    }
    if outcome.interrupted {
        common::say!("launch: interrupted; nodes stopped");
        return Ok(130);
    }
    if let Some(bad) = outcome.nodes.iter().find(|n| !n.success()) {
        common::say!(
            "launch: node `{}` ({}) failed: {}",
            bad.stage,
            bad.bin.display(),
            bad.describe()
        );
        return Ok(1);
    }
    Ok(0)
}
