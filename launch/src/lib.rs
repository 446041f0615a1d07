//! The launcher of the fracture pipeline: runs the three stages from one launch file, supervises them,
//! and (with the `record`/`replay` modules) records runs to MCAP and replays them through the
//! downstream nodes.
//!
//! Principal types: [`file::LaunchFile`] (the TOML launch file), [`Plan`] (what one invocation
//! starts), [`supervise::supervise`] (start in order, wait until ready, watch, stop, reap),
//! [`progress::Progress`] (the run's progress from its streams' headers, as a bar or plain lines).
//!
//! ```no_run
//! let file = launch::file::LaunchFile::load("launch/quickstart.toml".as_ref())?;
//! let plan = launch::Plan::new(file, None, None)?;
//! let code = launch::execute(&plan, &common::telemetry::termination_flag())?;
//! std::process::exit(code);
//! # Ok::<(), anyhow::Error>(())
//! ```
//!
//! # Conventions
//!
//! Stages are started in the order physics (or replay), recorder, topology, geometry. Every stage
//! binary gets standard arguments first (`--run-id`, `--summary`, and per stage `--scenario`,
//! `--sync-frames`, `--out`), then the launch file's `args`. A stage is ready when its iceoryx2 node,
//! named after the stage, is alive in the run's domain. Exit codes: 0 success, 1 a node failed or the
//! input was bad, 130 interrupted.

pub mod file;
pub mod info;
pub mod oracle;
pub mod progress;
pub mod recorder;
pub mod recording;
pub mod replay;
pub mod supervise;

use anyhow::{Context, Result};
use common::RunId;
use file::{LaunchFile, Mode};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Duration;
use supervise::{NodeSpec, RunOutcome};

/// Replay instead of physics.
#[derive(Debug, Clone)]
pub struct ReplayPlan {
    /// The recording.
    pub recording: PathBuf,
    /// Arguments for the replay node after the standard ones (`--rate X`, `--max-speed`, `--loop`).
    pub args: Vec<String>,
    /// Simulated seconds it replays (`None`: forever, `--loop`).
    pub seconds: Option<f64>,
}

/// What one `launch run|record|replay` starts.
#[derive(Debug, Clone)]
pub struct Plan {
    /// The launch file.
    pub file: LaunchFile,
    /// Output folder.
    pub out: PathBuf,
    /// The run.
    pub run: RunId,
    /// Record to `out/run.mcap`.
    pub record: bool,
    /// Replay a recording in place of the physics.
    pub replay: Option<ReplayPlan>,
    /// The processes, in start order.
    pub nodes: Vec<NodeSpec>,
}

fn arg(s: impl AsRef<std::ffi::OsStr>) -> String {
    s.as_ref().to_string_lossy().into_owned()
}

impl Plan {
    /// Resolves binaries and arguments. `out` overrides the launch file's output folder.
    pub fn new(file: LaunchFile, out: Option<PathBuf>, replay: Option<ReplayPlan>) -> Result<Self> {
        Self::with_record(file, out, replay, None)
    }

    /// As [`Plan::new`], forcing recording on or off (`None`: as the launch file says).
    pub fn with_record(
        file: LaunchFile,
        out: Option<PathBuf>,
        replay: Option<ReplayPlan>,
        record: Option<bool>,
    ) -> Result<Self> {
        let out = out
            .or_else(|| file.run.out.clone())
            .unwrap_or_else(|| PathBuf::from("out"));
        let run = RunId::unique("run");
        let record = record.unwrap_or(file.run.record);
        let offline = file.run.mode == Mode::Offline;
        let sync = if offline { 1 + usize::from(record) } else { 0 };
        let summary = |stage: &str| arg(out.join(format!("{stage}.summary.json")));
        let launch_exe = std::env::current_exe().context("locating the launch binary")?;
        let bin = |section: &str, b: &str| {
            supervise::resolve_bin(b, file.dir())
                .with_context(|| format!("{}: [{section}] bin = {b:?}", file.path.display()))
        };
        let mut nodes = Vec::new();
        if let Some(r) = &replay {
            let mut args = vec![
                "replay-node".to_owned(),
                "--run-id".into(),
                run.to_string(),
                "--recording".into(),
                arg(&r.recording),
                "--summary".into(),
                summary("replay"),
                "--sync-frames".into(),
                sync.to_string(),
            ];
            args.extend(r.args.iter().cloned());
            nodes.push(NodeSpec {
                stage: "replay".into(),
                ready_node: "replay".into(),
                bin: launch_exe.clone(),
                args,
                restart: supervise::Restart::Never,
            });
        } else {
            let mut args = vec![
                "--scenario".to_owned(),
                arg(&file.run.scenario),
                "--run-id".into(),
                run.to_string(),
                "--summary".into(),
                summary("physics"),
                "--sync-frames".into(),
                sync.to_string(),
            ];
            if let Some(steps) = file.run.steps {
                args.extend(["--steps".into(), steps.to_string()]);
            }
            if let Some(seconds) = file.run.seconds {
                args.extend(["--seconds".into(), seconds.to_string()]);
            }
            if !offline {
                args.push("--realtime".into());
            }
            args.extend(file.physics.args.iter().cloned());
            nodes.push(NodeSpec {
                stage: "physics".into(),
                ready_node: "physics".into(),
                bin: bin("physics", &file.physics.bin)?,
                args,
                restart: supervise::Restart::Never,
            });
        }
        if record {
            let mut args = vec![
                "record-node".to_owned(),
                "--run-id".into(),
                run.to_string(),
                "--out".into(),
                arg(out.join("run.mcap")),
                "--launch-file".into(),
                arg(&file.path),
                "--scenario".into(),
                arg(&file.run.scenario),
                "--summary".into(),
                summary("recorder"),
            ];
            if file.run.record_every_step {
                args.push("--every-step".into());
            }
            nodes.push(NodeSpec {
                stage: "recorder".into(),
                ready_node: "recorder".into(),
                bin: launch_exe,
                args,
                restart: file.recorder.restart(),
            });
        }
        let mut args = vec![
            "--run-id".to_owned(),
            run.to_string(),
            "--summary".into(),
            summary("topology"),
        ];
        args.extend(file.topology.args.iter().cloned());
        nodes.push(NodeSpec {
            stage: "topology".into(),
            ready_node: "topology".into(),
            bin: bin("topology", &file.topology.bin)?,
            args,
            restart: file.topology.restart(),
        });
        let mut args = vec![
            "--run-id".to_owned(),
            run.to_string(),
            "--out".into(),
            arg(&out),
            "--summary".into(),
            summary("geometry"),
        ];
        if !offline {
            args.push("--live".into());
        }
        if let Some(ws) = &file.view.ws {
            args.extend(["--ws".into(), ws.to_string()]);
        }
        args.extend(file.geometry.args.iter().cloned());
        nodes.push(NodeSpec {
            stage: "geometry".into(),
            ready_node: "geometry".into(),
            bin: bin("geometry", &file.geometry.bin)?,
            args,
            restart: file.geometry.restart(),
        });
        Ok(Self {
            file,
            out,
            run,
            record,
            replay,
            nodes,
        })
    }
}

impl Plan {
    /// How long the run is: the launch file's steps or seconds, the replayed recording's length,
    /// or the scenario's `[simulation] duration`.
    pub fn total(&self) -> progress::Total {
        use progress::Total;
        if let Some(r) = &self.replay {
            return r.seconds.map_or(Total::Unknown, Total::Seconds);
        }
        if let Some(steps) = self.file.run.steps {
            return Total::Steps(steps);
        }
        if let Some(seconds) = self.file.run.seconds {
            return Total::Seconds(seconds);
        }
        std::fs::read_to_string(&self.file.run.scenario)
            .ok()
            .and_then(|t| t.parse::<toml::Table>().ok())
            .and_then(|t| t.get("simulation")?.get("duration")?.as_float())
            .map_or(Total::Unknown, Total::Seconds)
    }

    /// The geometry stage's `--mcap FILE` (relative to the output folder), if it writes one.
    pub fn scene_file(&self) -> Option<PathBuf> {
        self.geometry_file("--mcap")
    }

    /// The file the geometry stage's `flag FILE` names (relative to the output folder).
    fn geometry_file(&self, flag: &str) -> Option<PathBuf> {
        let geometry = self.nodes.iter().find(|n| n.stage == "geometry")?;
        let i = geometry.args.iter().position(|a| a == flag)?;
        geometry.args.get(i + 1).map(|f| self.out.join(f))
    }
}

/// Runs a plan; returns the process exit code. Writes `out/summary.json` whatever the outcome.
pub fn execute(plan: &Plan, terminate: &Arc<AtomicBool>) -> Result<i32> {
    std::fs::create_dir_all(&plan.out)
        .with_context(|| format!("creating the output folder {}", plan.out.display()))?;
    // Nothing from an earlier run may pass for this run's results.
    let removed = remove_stale_outputs(plan);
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
    remove_temporaries(&plan.out);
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
        let added = recording::add_scene(&run_mcap, &scene).with_context(|| {
            format!(
                "adding the scene of {} to {}",
                scene.display(),
                run_mcap.display()
            )
        })?;
        let took = t0.elapsed().as_secs_f64();
        merge_seconds = Some(took);
        common::say!(
            "launch: {added} scene messages of {} added to {} in {took:.1} s",
            scene.display(),
            run_mcap.display()
        );
    }
    let mut summary = gather(plan, &outcome);
    // The run's wall time covers the merge too; the supervised part is kept beside it.
    summary["supervised_seconds"] = outcome.wall_seconds.into();
    summary["scene_merge_seconds"] = merge_seconds.into();
    summary["wall_seconds"] = (outcome.wall_seconds + merge_seconds.unwrap_or(0.0)).into();
    let path = plan.out.join("summary.json");
    common::summary::write_json(&path, &summary)
        .with_context(|| format!("writing {}", path.display()))?;
    print_main_figures(&summary);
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

/// Whether `name` is a file the pipeline writes into an output folder: the summaries, the
/// recording, frame files, `fragments.csv`, and the temporary siblings every writer renames into
/// place (`.NAME.PID.tmp`, `NAME.partial`), which a killed node leaves behind.
fn is_pipeline_output(name: &str) -> bool {
    let frame = name.strip_prefix("frame_").and_then(|r| r.split_once('.'));
    let frame = frame.is_some_and(|(digits, ext)| {
        digits.len() == 6
            && digits.bytes().all(|b| b.is_ascii_digit())
            && ["glb", "ply", "obj", "mtl", "png"].contains(&ext)
    });
    frame
        || name == "summary.json"
        || name.ends_with(".summary.json")
        || name == "run.mcap"
        || name == "fragments.csv"
        || name.ends_with(".partial")
        || is_temporary(name)
}

/// Removes from the output folder what an earlier run left: every [`is_pipeline_output`] file,
/// the scene and animation files the earlier run's `summary.json` names and this run's geometry
/// will write (`--mcap`, `--animation`), and the logs. Other files stay. Returns how many went.
fn remove_stale_outputs(plan: &Plan) -> usize {
    let mut removed = 0;
    let mut remove = |p: &Path| {
        if std::fs::remove_file(p).is_ok() {
            removed += 1;
        }
    };
    let earlier = read_summary(&plan.out.join("summary.json"));
    for key in ["mcap", "animation"] {
        let named = earlier["nodes"]["geometry"]["summary"][key].as_str();
        if let Some(name) = named.and_then(|p| Path::new(p).file_name()) {
            remove(&plan.out.join(name));
        }
    }
    if let Ok(entries) = std::fs::read_dir(&plan.out) {
        for e in entries.flatten() {
            let name = e.file_name();
            if e.file_type().is_ok_and(|t| t.is_file())
                && name.to_str().is_some_and(is_pipeline_output)
            {
                remove(&e.path());
            }
        }
    }
    for flag in ["--mcap", "--animation"] {
        if let Some(f) = plan.geometry_file(flag) {
            remove(&f);
        }
    }
    if let Ok(entries) = std::fs::read_dir(plan.out.join("logs")) {
        for e in entries.flatten() {
            if e.path().extension().is_some_and(|x| x == "log") {
                remove(&e.path());
            }
        }
    }
    removed
}

/// Whether `name` is a writer's temporary sibling, renamed into place when done: `.NAME.PID.tmp`
/// (the geometry's files), `.NAME.PID.partial` (the recording) or `.NAME.PID.splice.partial` (the
/// recording joined to its scene).
fn is_temporary(name: &str) -> bool {
    name.starts_with('.') && (name.ends_with(".tmp") || name.ends_with(".partial"))
}

/// Removes the temporary siblings writers leave when killed mid-write ([`is_temporary`]), e.g. a
/// recorder killed and restarted.
fn remove_temporaries(dir: &Path) {
    if let Ok(entries) = std::fs::read_dir(dir) {
        for e in entries.flatten() {
            let name = e.file_name();
            if name.to_str().is_some_and(is_temporary) {
                let _ = std::fs::remove_file(e.path());
            }
        }
    }
}

fn read_summary(path: &Path) -> serde_json::Value {
    std::fs::read_to_string(path)
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok())
        .unwrap_or(serde_json::Value::Null)
}

/// `summary.json`: the run, its status, and every node's own `--summary` figures.
pub fn gather(plan: &Plan, outcome: &RunOutcome) -> serde_json::Value {
    let mut nodes = serde_json::Map::new();
    for spec in &plan.nodes {
        let o = outcome.nodes.iter().find(|o| o.stage == spec.stage);
        nodes.insert(
            spec.stage.clone(),
            serde_json::json!({
                "bin": spec.bin.display().to_string(),
                "exit": o.map(|o| o.describe()).unwrap_or_else(|| "not started".into()),
                "killed": o.map(|o| o.killed).unwrap_or(false),
                "restarts": o.map(|o| o.restarts.iter().map(|r| serde_json::json!({
                    "after": r.after,
                    "at_seconds": r.at_seconds,
                })).collect::<Vec<_>>()).unwrap_or_default(),
                "summary": read_summary(&plan.out.join(format!("{}.summary.json", spec.stage))),
            }),
        );
    }
    let status = if outcome.failure.is_some() {
        "failed"
    } else if outcome.interrupted {
        "interrupted"
    } else if outcome.nodes.iter().all(|n| n.success()) && outcome.nodes.len() == plan.nodes.len() {
        "ok"
    } else {
        "failed"
    };
    serde_json::json!({
        "run_id": plan.run.to_string(),
        "status": status,
        "failure": outcome.failure,
        "launch_file": plan.file.path.display().to_string(),
        "scenario": plan.file.run.scenario.display().to_string(),
        "mode": format!("{:?}", plan.file.run.mode).to_lowercase(),
        "recorded": plan.record,
        "replayed": plan.replay.as_ref().map(|r| r.recording.display().to_string()),
        // A replay of a recording whose run never reached its end is that much of a run.
        "replayed_incomplete": nodes.get("replay").map(|r| r["summary"]["recording_complete"] == false),
        "out": plan.out.display().to_string(),
        "wall_seconds": outcome.wall_seconds,
        "ws": nodes.get("geometry").map(|g| g["summary"]["ws_address"].clone()),
        "nodes": nodes,
    })
}

/// Where the cracks are, from the topology's crack map: the crack faces, and how many lie in each
/// band of tiles along x and along y (`None` when the topology gave no map).
fn crack_profiles(cracks: &serde_json::Value) -> Option<String> {
    let rows: Vec<Vec<u64>> = cracks["map"]["rows"]
        .as_array()?
        .iter()
        .map(|r| {
            r.as_array()
                .map(|r| r.iter().filter_map(|v| v.as_u64()).collect())
        })
        .collect::<Option<_>>()?;
    let columns = rows.first()?.len();
    let along_x: Vec<String> = (0..columns)
        .map(|i| {
            rows.iter()
                .map(|r| r.get(i).copied().unwrap_or(0))
                .sum::<u64>()
                .to_string()
        })
        .collect();
    let along_y: Vec<String> = rows
        .iter()
        .map(|r| r.iter().sum::<u64>().to_string())
        .collect();
    let tile_cm = cracks["map"]["tile_m"].as_f64()? * 100.0;
    Some(format!(
        "crack faces {}; per {tile_cm:.0} cm band along x: {}; along y: {}",
        cracks["faces"],
        along_x.join(" "),
        along_y.join(" ")
    ))
}

fn print_main_figures(s: &serde_json::Value) {
    let n = &s["nodes"];
    let producer = if n["physics"].is_object() {
        &n["physics"]["summary"]
    } else {
        &n["replay"]["summary"]
    };
    let topo = &n["topology"]["summary"];
    let geo = &n["geometry"]["summary"];
    let realtime = producer["realtime_factor"]
        .as_f64()
        .map_or("?".into(), |v| format!("{v:.2}"));
    if producer.is_object() {
        common::say!(
            "launch: {} in {:.1} s — steps {} ({} steps/s, real-time factor {}), split events {}; boundary faces {}, fragments {}; frames {}, mesh digest {}",
            s["status"].as_str().unwrap_or("?"),
            s["wall_seconds"].as_f64().unwrap_or(0.0),
            producer["steps"],
            producer["steps_per_second"]
                .as_f64()
                .map_or("?".into(), |v| format!("{v:.0}")),
            realtime,
            producer["split_events"],
            topo["boundary_faces"],
            topo["fragments"],
            geo["frames"],
            geo["mesh_digest_last"],
        );
    } else {
        // The producer wrote no summary (it failed before it ran): there are no figures to give.
        common::say!(
            "launch: {} in {:.1} s, before the run produced anything",
            s["status"].as_str().unwrap_or("?"),
            s["wall_seconds"].as_f64().unwrap_or(0.0)
        );
    }
    if let Some(profiles) = crack_profiles(&topo["cracks"]) {
        common::say!("launch: {profiles}");
    }
    if let Some(first) = n["replay"]["summary"]["recording_first_step"]
        .as_u64()
        .filter(|&f| f > 0)
    {
        common::say!(
            "launch: the replayed recording is resumed (its recorder joined the run late): it starts at step {first}, so the replay does too"
        );
    }
    if s["replayed_incomplete"] == true {
        common::say!(
            "launch: the replayed recording is incomplete (its run ended without an end of run): this replay ends at its last step {}",
            producer["steps"]
        );
    }
    if let Some(nodes) = n.as_object() {
        for (stage, node) in nodes {
            let Some(restarts) = node["restarts"].as_array().filter(|r| !r.is_empty()) else {
                continue;
            };
            let when: Vec<String> = restarts
                .iter()
                .map(|r| {
                    format!(
                        "after {} at {:.1} s",
                        r["after"].as_str().unwrap_or("?"),
                        r["at_seconds"].as_f64().unwrap_or(0.0)
                    )
                })
                .collect();
            let first = &node["summary"]["step_first"];
            let lacks = if stage == "geometry" && first.as_u64().is_some_and(|s| s > 0) {
                format!(
                    "; the restarted geometry drew from step {first} on: its scene MCAP lacks the frames before and is marked incomplete (frame files written before the restart stay)"
                )
            } else if stage == "recorder" {
                let first = &node["summary"]["first_step"];
                format!(
                    "; the restarted recorder's run.mcap starts at step {first}: the steps before are not in it (`launch info` says so too)"
                )
            } else {
                String::new()
            };
            common::say!(
                "launch: {stage} restarted {} time(s) ({}){lacks}",
                restarts.len(),
                when.join(", ")
            );
        }
    }
    if s["mode"] == "live" {
        // Live frames follow the simulated clock: fewer of them when the physics is behind it.
        common::say!(
            "launch: live — {realtime} simulated seconds per wall second; geometry frames built {}, frame steps skipped {}",
            geo["frames_built"],
            geo["frame_steps_skipped"],
        );
    }
    // Where the time went: every stage's CPU (its summary's `cpu_seconds`), against the wall.
    let mut cpu = Vec::new();
    if let Some(nodes) = n.as_object() {
        for (stage, node) in nodes {
            let sm = &node["summary"];
            let Some(c) = sm["cpu_seconds"].as_f64() else {
                continue;
            };
            let per = if let Some(ms) = sm["cpu_ms_per_step"].as_f64() {
                format!(" ({ms:.2} ms/step)")
            } else if let Some(ms) = sm["cpu_ms_per_frame"].as_f64() {
                format!(" ({ms:.1} ms/frame)")
            } else {
                String::new()
            };
            cpu.push(format!("{stage} {c:.1} s{per}"));
        }
    }
    if !cpu.is_empty() {
        common::say!(
            "launch: CPU — {}; wall {:.1} s",
            cpu.join(", "),
            s["wall_seconds"].as_f64().unwrap_or(0.0)
        );
    }
    if let Some(ws) = geo["ws_address"].as_str() {
        common::say!(
            "launch: live view served on ws://{ws}: {} frames sent, at most {} viewers at once",
            geo["ws_frames_sent"],
            geo["ws_clients_max"]
        );
    }
    common::say!(
        "launch: summary in {}/summary.json",
        s["out"].as_str().unwrap_or(".")
    );
}

#[cfg(test)]
mod tests {
    use super::is_pipeline_output;

    #[test]
    fn only_the_pipelines_own_files_count_as_stale() {
        for ours in [
            "frame_000021.glb",
            "frame_003150.png",
            "frame_000000.mtl",
            "summary.json",
            "geometry.summary.json",
            "run.mcap",
            "fragments.csv",
            "fragments.csv.partial",
            ".scene.mcap.1234.tmp",
        ] {
            assert!(is_pipeline_output(ours), "{ours}");
        }
        for theirs in [
            "notes.txt",
            "frame_21.glb",
            "frame_000021.blend",
            "my.mcap",
            "frame_00002a.png",
            "tmp",
        ] {
            assert!(!is_pipeline_output(theirs), "{theirs}");
        }
    }
}
