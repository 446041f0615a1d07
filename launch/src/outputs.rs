//! What a run writes into its output folder, and the clean-up before and after a run: files an
//! earlier run left ([`remove_stale_outputs`]) and the temporary siblings of a killed writer
//! ([`remove_temporaries`]).

use crate::plan::Plan;
use crate::summary;
use std::path::Path;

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

/// The prefix of the hidden folder a run moves an earlier run's files into ([`remove_stale_outputs`]).
const STALE_PREFIX: &str = ".stale-";

/// The deletion of an earlier run's files, moved aside by [`remove_stale_outputs`], on a thread of
/// its own: dropping it waits for the thread.
pub(crate) struct Clearing(Option<std::thread::JoinHandle<()>>);

impl Drop for Clearing {
    fn drop(&mut self) {
        if let Some(t) = self.0.take() {
            let _ = t.join();
        }
    }
}

/// Takes out of the output folder what an earlier run left: every [`is_pipeline_output`] file,
/// the scene and animation files the earlier run's `summary.json` names and this run's geometry
/// will write (`--mcap`, `--animation`), and the logs. Other files stay. Returns how many went.
///
/// They are renamed into a hidden folder at once (so nothing of theirs can pass for this run's),
/// and deleted there on a thread while the nodes start: unlinking an earlier crack-a run's 545 MB
/// took about 0.1 s before the physics could start. A `.stale-PID` folder that a killed launcher
/// left behind goes too. A file that cannot be renamed is removed in place.
pub(crate) fn remove_stale_outputs(plan: &Plan) -> (usize, Clearing) {
    let mut removed = 0;
    let trash = plan
        .out
        .join(format!("{STALE_PREFIX}{}", std::process::id()));
    let mut remove = |p: &Path| {
        let Some(name) = p.file_name() else {
            return;
        };
        let aside = trash.join(format!("{removed}-{}", name.to_string_lossy()));
        let moved = (trash.is_dir() || std::fs::create_dir(&trash).is_ok())
            && std::fs::rename(p, &aside).is_ok();
        if moved || std::fs::remove_file(p).is_ok() {
            removed += 1;
        }
    };
    let earlier = summary::read_summary(&plan.out.join("summary.json"));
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
    let mut folders: Vec<_> = std::fs::read_dir(&plan.out)
        .into_iter()
        .flatten()
        .flatten()
        .filter(|e| {
            // `.stale-PID` only: a folder of the user's named otherwise stays.
            let pid = e.file_name().to_str().and_then(|n| {
                n.strip_prefix(STALE_PREFIX)
                    .map(|d| !d.is_empty() && d.bytes().all(|b| b.is_ascii_digit()))
            });
            pid == Some(true) && e.file_type().is_ok_and(|t| t.is_dir())
        })
        .map(|e| e.path())
        .collect();
    if folders.is_empty() {
        return (removed, Clearing(None));
    }
    folders.sort();
    let clear = move || {
        for f in &folders {
            let _ = std::fs::remove_dir_all(f);
        }
    };
    let thread = std::thread::Builder::new()
        .name("launch-clear".into())
        .spawn(clear.clone());
    match thread {
        Ok(t) => (removed, Clearing(Some(t))),
        Err(_) => {
            clear();
            (removed, Clearing(None))
        }
    }
}

/// Whether `name` is a writer's temporary sibling, renamed into place when done: `.NAME.PID.tmp`
/// (the geometry's files), `.NAME.PID.partial` (the recording) or `.NAME.PID.splice.partial` (the
/// recording joined to its scene).
fn is_temporary(name: &str) -> bool {
    name.starts_with('.') && (name.ends_with(".tmp") || name.ends_with(".partial"))
}

/// Removes the temporary siblings writers leave when killed mid-write ([`is_temporary`]), e.g. a
/// recorder killed and restarted.
pub(crate) fn remove_temporaries(dir: &Path) {
    if let Ok(entries) = std::fs::read_dir(dir) {
        for e in entries.flatten() {
            let name = e.file_name();
            if name.to_str().is_some_and(is_temporary) {
                let _ = std::fs::remove_file(e.path());
            }
        }
    }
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
