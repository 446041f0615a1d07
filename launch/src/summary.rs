//! The run's `summary.json` ([`gather`]: the run, its status, every node's own figures) and the
//! closing lines the launcher prints from it.

use crate::plan::Plan;
use crate::supervise::RunOutcome;
use std::path::Path;

/// A node's or an earlier run's summary JSON; `null` when it is missing or unreadable.
pub(crate) fn read_summary(path: &Path) -> serde_json::Value {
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
                "nice": spec.nice,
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

/// The run's main figures, restarts, CPU time and where the summary is, as the launcher's
/// closing lines.
pub(crate) fn print_main_figures(summary: &serde_json::Value) {
    let per_node = &summary["nodes"];
    let producer = if per_node["physics"].is_object() {
        &per_node["physics"]["summary"]
    } else {
        &per_node["replay"]["summary"]
    };
    let topo = &per_node["topology"]["summary"];
    let geo = &per_node["geometry"]["summary"];
    let realtime = producer["realtime_factor"]
        .as_f64()
        .map_or("?".into(), |v| format!("{v:.2}"));
    if producer.is_object() {
        common::say!(
            "launch: {} in {:.1} s — steps {} ({} steps/s, real-time factor {}), split events {}; boundary faces {}, fragments {}; frames {}, mesh digest {}",
            summary["status"].as_str().unwrap_or("?"),
            summary["wall_seconds"].as_f64().unwrap_or(0.0),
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
            summary["status"].as_str().unwrap_or("?"),
            summary["wall_seconds"].as_f64().unwrap_or(0.0)
        );
    }
    if let Some(profiles) = crack_profiles(&topo["cracks"]) {
        common::say!("launch: {profiles}");
    }
    if let Some(first) = per_node["replay"]["summary"]["recording_first_step"]
        .as_u64()
        .filter(|&f| f > 0)
    {
        common::say!(
            "launch: the replayed recording is resumed (its recorder joined the run late): it starts at step {first}, so the replay does too"
        );
    }
    if summary["replayed_incomplete"] == true {
        common::say!(
            "launch: the replayed recording is incomplete (its run ended without an end of run): this replay ends at its last step {}",
            producer["steps"]
        );
    }
    if let Some(nodes) = per_node.as_object() {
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
    if summary["mode"] == "live" {
        // Live frames follow the simulated clock: fewer of them when the physics is behind it.
        common::say!(
            "launch: live — {realtime} simulated seconds per wall second; geometry frames built {}, frame steps skipped {}",
            geo["frames_built"],
            geo["frame_steps_skipped"],
        );
    }
    // Where the time went: every stage's CPU (its summary's `cpu_seconds`), against the wall.
    let mut cpu = Vec::new();
    if let Some(nodes) = per_node.as_object() {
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
        // Offline, the physics waits for its frame consumers at every frame step: that wait is
        // the part of the wall time the stages after it set.
        let waited = per_node["physics"]["summary"]["frame_wait_seconds"]
            .as_f64()
            .filter(|&w| w > 0.0)
            .map_or(String::new(), |w| {
                format!(", of which the physics waited {w:.1} s for its frame consumers")
            });
        common::say!(
            "launch: CPU — {}; wall {:.1} s{waited}",
            cpu.join(", "),
            summary["wall_seconds"].as_f64().unwrap_or(0.0)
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
        summary["out"].as_str().unwrap_or(".")
    );
}
