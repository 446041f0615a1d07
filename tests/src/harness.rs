//! The one harness of the workspace's process tests: find and build the stage binaries, start one,
//! wait until it is ready or has exited, kill it if the test fails first, and remove everything a
//! test made (processes, the run's shared memory and iceoryx2 files, its folder), also when the
//! test panics.
//!
//! Paths come from the running test binary (`target/<profile>/deps/<test>`), so every crate's
//! integration tests and benches find the same binaries, of their own profile.

use common::RunId;
use std::io::Read as _;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus};
use std::time::{Duration, Instant};

/// The stage binaries of the workspace that process tests start.
pub const STAGE_BINARIES: [&str; 6] = [
    "physics-node",
    "topology-node",
    "geometry-node",
    "launch",
    "topology-oracle",
    "geometry-csv",
];

/// The repository's root folder.
pub fn repository() -> &'static Path {
    Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/.."))
}

/// The repository's scenarios folder.
pub fn scenarios() -> PathBuf {
    repository().join("scenarios")
}

/// `target/<profile>`: the folder of the running test binary's `deps` folder.
fn profile_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("the test binary's path");
    let deps = exe.parent().expect("the test binary's folder");
    deps.parent().expect("target/<profile>").to_path_buf()
}

/// A binary of the workspace, in the running test's profile; the stage binaries are built first
/// if one is missing (see [`stage_bins`]).
pub fn bin(name: &str) -> PathBuf {
    if STAGE_BINARIES.contains(&name) {
        stage_bins();
    }
    profile_dir().join(name)
}

/// Builds the stage binaries when one is missing, once per test process, in the running test's
/// profile (a no-op after `cargo test --workspace` or `cargo build --workspace`, which build them:
/// a nested cargo would only re-resolve features for a subset of the workspace and may rebuild).
/// After a change to a stage, build it again: a test of another crate does not rebuild it.
pub fn stage_bins() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let dir = profile_dir();
        if STAGE_BINARIES.iter().all(|b| dir.join(b).is_file()) {
            return;
        }
        let mut cmd = Command::new(env!("CARGO"));
        cmd.arg("build").current_dir(repository());
        for package in ["physics-node", "topology-node", "geometry-node", "launch"] {
            cmd.args(["-p", package]);
        }
        if dir.file_name().is_some_and(|p| p == "release") {
            cmd.arg("--release");
        }
        let status = cmd
            .status()
            .expect("running cargo build for the stage binaries");
        assert!(status.success(), "building the stage binaries failed");
    });
}

/// A fresh, empty folder for one test, under the target's temporary folder.
pub fn temp_dir(tag: &str) -> PathBuf {
    let dir = profile_dir()
        .parent()
        .expect("target/")
        .join("tmp")
        .join(format!("tests-{tag}-{}", RunId::unique("d").as_str()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir)
        .unwrap_or_else(|e| panic!("cannot create {}: {e}", dir.display()));
    dir
}

/// What a test leaves behind, removed when it is dropped, also when the test panics: the processes
/// in `pids` are killed, the run's shared memory and iceoryx2 files removed, the folder removed.
/// Declare it before the ports and processes it guards, so that it drops after them.
#[derive(Debug)]
pub struct Cleanup {
    /// The run whose leftovers to remove, once known.
    pub run: Option<RunId>,
    /// The test's folder (empty: none).
    pub dir: PathBuf,
    /// Processes to kill if they are still alive.
    pub pids: Vec<u32>,
}

impl Cleanup {
    /// Guards a test's folder.
    pub fn folder(dir: impl Into<PathBuf>) -> Self {
        Self {
            run: None,
            dir: dir.into(),
            pids: Vec::new(),
        }
    }

    /// Guards a run's shared memory.
    pub fn of_run(run: RunId) -> Self {
        Self {
            run: Some(run),
            dir: PathBuf::new(),
            pids: Vec::new(),
        }
    }

    /// Also guards `run`.
    pub fn with_run(mut self, run: RunId) -> Self {
        self.run = Some(run);
        self
    }
}

impl Drop for Cleanup {
    fn drop(&mut self) {
        for &pid in &self.pids {
            if alive(pid) {
                let _ = nix::sys::signal::kill(
                    nix::unistd::Pid::from_raw(pid as i32),
                    nix::sys::signal::Signal::SIGKILL,
                );
            }
        }
        if let Some(run) = &self.run {
            common::run::remove_leftovers(run);
        }
        if !self.dir.as_os_str().is_empty() {
            let _ = std::fs::remove_dir_all(&self.dir);
        }
    }
}

/// A started binary, killed (and reaped) when dropped while it still runs, so a failing test leaves
/// no process behind.
#[derive(Debug)]
pub struct Stage {
    child: Child,
    name: String,
}

impl Stage {
    /// Starts `command`; `name` is how failures call it.
    pub fn spawn(name: &str, mut command: Command) -> Self {
        let child = command
            .spawn()
            .unwrap_or_else(|e| panic!("cannot start {name}: {e}"));
        Self {
            child,
            name: name.to_owned(),
        }
    }

    /// How failures call it.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Its process id.
    pub fn id(&self) -> u32 {
        self.child.id()
    }

    /// Sends it SIGTERM.
    pub fn terminate(&self) {
        signal(self.id(), nix::sys::signal::Signal::SIGTERM);
    }

    /// Waits until it has exited, at most `patience`, and returns its status and what it wrote to
    /// its stderr (if piped). Past `patience` it is killed and the test fails with that stderr.
    pub fn wait_exit(&mut self, patience: Duration) -> (ExitStatus, String) {
        let start = Instant::now();
        loop {
            if let Some(status) = self.child.try_wait().expect("try_wait") {
                return (status, self.stderr());
            }
            if start.elapsed() > patience {
                let _ = self.child.kill();
                let _ = self.child.wait();
                let err = self.stderr();
                panic!(
                    "{} did not exit within {patience:?}; its stderr:\n{err}",
                    self.name
                );
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// The rest of its piped stderr (empty if not piped or already taken).
    fn stderr(&mut self) -> String {
        let mut err = String::new();
        if let Some(mut s) = self.child.stderr.take() {
            let _ = s.read_to_string(&mut err);
        }
        err
    }
}

impl Drop for Stage {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

impl std::ops::Deref for Stage {
    type Target = Child;
    fn deref(&self) -> &Child {
        &self.child
    }
}

impl std::ops::DerefMut for Stage {
    fn deref_mut(&mut self) -> &mut Child {
        &mut self.child
    }
}

/// Sends `signal` to process `pid` (a process that is gone already is not an error).
pub fn signal(pid: u32, signal: nix::sys::signal::Signal) {
    let _ = nix::sys::signal::kill(nix::unistd::Pid::from_raw(pid as i32), signal);
}

/// Waits until the run has an alive iceoryx2 node named `name`, at most 30 s.
pub fn wait_alive(run: &RunId, name: &str) {
    let deadline = Instant::now() + Duration::from_secs(30);
    while !run
        .alive_nodes()
        .expect("the run's nodes")
        .iter()
        .any(|n| n == name)
    {
        assert!(Instant::now() < deadline, "{name} never became ready");
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// Pids of the live (not zombie) processes whose parent is `parent`.
pub fn children_of(parent: u32) -> Vec<u32> {
    let mut out = Vec::new();
    for entry in std::fs::read_dir("/proc").expect("/proc").flatten() {
        let Some(pid) = entry
            .file_name()
            .to_str()
            .and_then(|n| n.parse::<u32>().ok())
        else {
            continue;
        };
        if let Some((state, ppid)) = stat(pid)
            && ppid == parent
            && state != 'Z'
        {
            out.push(pid);
        }
    }
    out
}

/// State and parent pid of `pid`, from /proc/pid/stat (the command may hold spaces: read after
/// its closing parenthesis).
pub fn stat(pid: u32) -> Option<(char, u32)> {
    let text = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    let rest = &text[text.rfind(')')? + 2..];
    let mut fields = rest.split(' ');
    let state = fields.next()?.chars().next()?;
    let ppid = fields.next()?.parse().ok()?;
    Some((state, ppid))
}

/// The `nice` value and command name of process `pid` (`/proc/PID/stat`).
pub fn nice_and_name(pid: u32) -> Option<(i32, String)> {
    let text = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    let name = text[text.find('(')? + 1..text.rfind(')')?].to_owned();
    // Fields from the state on (field 3); nice is field 19.
    let nice = text[text.rfind(')')? + 2..]
        .split(' ')
        .nth(16)?
        .parse()
        .ok()?;
    Some((nice, name))
}

/// Whether `pid` is a live process (not a zombie).
pub fn alive(pid: u32) -> bool {
    stat(pid).is_some_and(|(state, _)| state != 'Z')
}

/// Reads a JSON file.
pub fn json(path: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(path)
        .unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}
