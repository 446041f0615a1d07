//! The run prefix: every iceoryx2 resource of a run derives from one [`RunId`].
//!
//! A run gets its own iceoryx2 domain (`Config::global.prefix = "frac_<id>_"`) *and* its service names
//! start with `fracture/<id>/`, so two runs, or two tests, on one machine never see each other. When a
//! run is over, [`remove_leftovers`] deletes the few files iceoryx2 keeps per domain (one 16-byte
//! `global_mgmt` file, and anything a killed process left behind).

use iceoryx2::config::Config;
use iceoryx2::node::NodeView;
use iceoryx2::prelude::*;
use std::path::{Path as StdPath, PathBuf};

/// Longest accepted run id.
pub const MAX_RUN_ID_LEN: usize = 48;

/// Where iceoryx2 keeps shared memory on Linux.
pub const SHM_DIR: &str = "/dev/shm";

/// The environment variable in which the launcher tells a stage it restarted which restart it is
/// (1, 2, …); absent on a first start.
pub const RESTART_ENV: &str = "FRACTURE_RESTART";

/// Which restart of its stage this process is, from [`RESTART_ENV`]: 0 on a first start (or when
/// the variable is not a number).
pub fn restart_attempt() -> u32 {
    std::env::var(RESTART_ENV)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(0)
}

/// Errors of run set-up.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The run id is empty, too long, or uses characters outside `[A-Za-z0-9_-]`.
    #[error("invalid run id {0:?}: expected 1 to {MAX_RUN_ID_LEN} characters from [A-Za-z0-9_-]")]
    InvalidRunId(String),
    /// iceoryx2 refused a name derived from the run id.
    #[error("iceoryx2 refused the name {name:?}: {reason}")]
    Name {
        /// The name.
        name: String,
        /// iceoryx2's reason.
        reason: String,
    },
    /// Creating the iceoryx2 node failed.
    #[error("cannot create iceoryx2 node {name:?} for run {run}: {reason}")]
    Node {
        /// The node name.
        name: String,
        /// The run id.
        run: String,
        /// iceoryx2's reason.
        reason: String,
    },
}

/// A validated run id.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct RunId(String);

impl RunId {
    /// Validates a run id.
    pub fn new(id: &str) -> Result<Self, RunError> {
        let ok = !id.is_empty()
            && id.len() <= MAX_RUN_ID_LEN
            && id
                .bytes()
                .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-');
        if ok {
            Ok(Self(id.to_owned()))
        } else {
            Err(RunError::InvalidRunId(id.to_owned()))
        }
    }

    /// A fresh id for a new run or test: `<tag>-<pid>-<nanos>-<counter>`, unique on this machine.
    pub fn unique(tag: &str) -> Self {
        use std::sync::atomic::{AtomicU32, Ordering};
        static COUNTER: AtomicU32 = AtomicU32::new(0);
        let nanos = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.subsec_nanos())
            .unwrap_or(0);
        let n = COUNTER.fetch_add(1, Ordering::Relaxed);
        let tag: String = tag
            .chars()
            .filter(|c| c.is_ascii_alphanumeric() || *c == '_' || *c == '-')
            .take(16)
            .collect();
        Self(format!("{tag}-{}-{nanos:x}-{n}", std::process::id()))
    }

    /// The id as text.
    pub fn as_str(&self) -> &str {
        &self.0
    }

    /// The iceoryx2 domain prefix of the run.
    pub fn prefix(&self) -> String {
        format!("frac_{}_", self.0)
    }

    /// The full service name of a stream of this run.
    pub fn service_name(&self, stream: &str) -> String {
        format!("fracture/{}/{stream}", self.0)
    }

    /// The iceoryx2 configuration of the run: default settings with the run's prefix.
    pub fn config(&self) -> Result<Config, RunError> {
        let mut config = Config::default();
        let prefix = self.prefix();
        config.global.prefix = FileName::new(prefix.as_bytes()).map_err(|e| RunError::Name {
            name: prefix.clone(),
            reason: format!("{e:?}"),
        })?;
        Ok(config)
    }

    /// Creates the iceoryx2 node of a process of this run. `name` should be the stage
    /// (`physics`, `topology`, `geometry`, `replay`, …): the launcher waits for it to appear.
    ///
    /// Signal handling is left to the caller ([`crate::telemetry::termination_flag`]): iceoryx2's
    /// own handler would swallow Ctrl-C in processes that never call `Node::wait`.
    pub fn node(&self, name: &str) -> Result<Node<ipc::Service>, RunError> {
        let config = self.config()?;
        let node_name = NodeName::new(name).map_err(|e| RunError::Name {
            name: name.to_owned(),
            reason: format!("{e:?}"),
        })?;
        let err = |reason: String| RunError::Node {
            name: name.to_owned(),
            run: self.0.clone(),
            reason,
        };
        let node = NodeBuilder::new()
            .name(&node_name)
            .config(&config)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .map_err(|e| err(format!("{e:?}")))?;
        // A process of an earlier attempt of this run may have been killed: reclaim its ports now
        // rather than on the first blocked send.
        let _ = node.try_cleanup_dead_nodes();
        Ok(node)
    }

    /// Names of the alive iceoryx2 nodes of this run (for readiness checks).
    pub fn alive_nodes(&self) -> Result<Vec<String>, RunError> {
        let config = self.config()?;
        let mut names = Vec::new();
        let _ = Node::<ipc::Service>::list(&config, |state| {
            if let NodeState::Alive(view) = state
                && let Some(details) = view.details()
            {
                names.push(details.name().to_string());
            }
            CallbackProgression::Continue
        });
        names.sort();
        Ok(names)
    }
}

impl core::fmt::Display for RunId {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(&self.0)
    }
}

fn iceoryx2_root() -> PathBuf {
    let config = Config::default();
    PathBuf::from(config.global.root_path().to_string())
}

/// Every file iceoryx2 holds for the run, in shared memory and under its root path.
pub fn leftovers(run: &RunId) -> Vec<PathBuf> {
    let prefix = run.prefix();
    let mut found = Vec::new();
    collect(StdPath::new(SHM_DIR), &prefix, &mut found);
    collect(&iceoryx2_root(), &prefix, &mut found);
    found.sort();
    found
}

fn collect(dir: &StdPath, prefix: &str, found: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for entry in entries.flatten() {
        let path = entry.path();
        let name = entry.file_name();
        if name.to_string_lossy().starts_with(prefix) {
            found.push(path);
        } else if entry.file_type().map(|t| t.is_dir()).unwrap_or(false) {
            collect(&path, prefix, found);
        }
    }
}

/// Removes what iceoryx2 left of a finished run. Call only when no process of the run is alive.
/// Returns the paths removed.
pub fn remove_leftovers(run: &RunId) -> Vec<PathBuf> {
    let found = leftovers(run);
    for path in &found {
        let _ = if path.is_dir() {
            std::fs::remove_dir_all(path)
        } else {
            std::fs::remove_file(path)
        };
    }
    // A node's own folder (`nodes/<node id>/` under the root) held only this run's files, those of
    // a node that was killed: once they are gone, it goes too (`remove_dir` leaves a folder that
    // is not empty). The root's own folders stay.
    let root = iceoryx2_root();
    for path in &found {
        if let Some(folder) = path.parent()
            && folder
                .parent()
                .is_some_and(|p| p != root && p.starts_with(&root))
        {
            let _ = std::fs::remove_dir(folder);
        }
    }
    found
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn run_ids_are_validated() {
        assert!(RunId::new("quick-start_1").is_ok());
        for bad in ["", "a/b", "a b", "é", &"x".repeat(MAX_RUN_ID_LEN + 1)] {
            let e = RunId::new(bad).unwrap_err();
            assert!(e.to_string().contains("expected"), "{e}");
        }
    }

    #[test]
    fn a_killed_nodes_folder_goes_with_its_files() {
        // What a node killed with SIGKILL leaves: its folder under `nodes/`, with the run's files.
        let run = RunId::unique("t-node-folder");
        let nodes = iceoryx2_root().join("nodes");
        let folder = nodes.join(format!("{}-folder", run.as_str()).replace("t-node", "9"));
        std::fs::create_dir_all(&folder).unwrap();
        let file = folder.join(format!("{}x.node_monitor", run.prefix()));
        std::fs::write(&file, b"").unwrap();
        let removed = remove_leftovers(&run);
        assert_eq!(removed, vec![file]);
        assert!(!folder.exists(), "{} is left", folder.display());
        assert!(nodes.is_dir(), "the root's own folder stays");
    }

    #[test]
    fn unique_ids_differ_and_are_valid() {
        let a = RunId::unique("t");
        let b = RunId::unique("t");
        assert_ne!(a, b);
        assert!(RunId::new(a.as_str()).is_ok());
        assert!(a.config().is_ok());
    }
}
