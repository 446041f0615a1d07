//! Starting, watching and stopping the processes of a run.
//!
//! Stages start in order and each must become *ready* (its iceoryx2 node, named after the stage,
//! appears in the run's domain) before the next starts. Every child's stdout and stderr go line by line
//! to `DIR/logs/<stage>.log` and, prefixed with `[stage]`, to our stderr. When a child exits non-zero
//! the run stops: the others get SIGTERM, then SIGKILL after the stop deadline, every child is reaped,
//! and the run's shared memory is removed.
//!
//! Unless its [`Restart`] policy says otherwise: a stage with `on-failure` that exits non-zero or is
//! killed is started again, with the same arguments and `FRACTURE_RESTART=<n>` in its environment,
//! at most `max` times in the run; the rest of the run goes on meanwhile. Its log gets a line
//! marking each restart, and [`NodeOutcome::restarts`] says what each attempt ended with.

use common::RunId;
use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;
use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// One process to start.
#[derive(Debug, Clone)]
pub struct NodeSpec {
    /// Stage name: the log prefix, and the iceoryx2 node name the launcher waits for.
    pub stage: String,
    /// The iceoryx2 node name that marks the process ready (usually the stage).
    pub ready_node: String,
    /// Resolved binary.
    pub bin: PathBuf,
    /// Arguments.
    pub args: Vec<String>,
    /// What happens when it fails.
    pub restart: Restart,
    /// Its `nice` increment over the launcher's priority (0: the same).
    pub nice: i32,
}

/// What the launcher does when a stage fails (exits non-zero or is killed by a signal).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Restart {
    /// The run stops (the default).
    #[default]
    Never,
    /// The stage is started again, at most `max` times in the run; after that the run stops.
    OnFailure {
        /// Restarts allowed in one run.
        max: u32,
    },
}

pub use common::run::RESTART_ENV;

/// One restart of a stage.
#[derive(Debug, Clone)]
pub struct Restarted {
    /// How the attempt before it ended ("killed by signal 9").
    pub after: String,
    /// When it was started again, wall seconds since the run started.
    pub at_seconds: f64,
}

/// How a process of the run ended.
#[derive(Debug, Clone)]
pub struct NodeOutcome {
    /// Stage name.
    pub stage: String,
    /// Binary.
    pub bin: PathBuf,
    /// Exit code, if it exited.
    pub code: Option<i32>,
    /// Signal, if it was killed by one.
    pub signal: Option<i32>,
    /// Whether the launcher had to kill it after the stop deadline.
    pub killed: bool,
    /// The restarts before the attempt that ended so, in order.
    pub restarts: Vec<Restarted>,
}

impl NodeOutcome {
    fn from_status(stage: &str, bin: &Path, status: ExitStatus, killed: bool) -> Self {
        use std::os::unix::process::ExitStatusExt;
        Self {
            stage: stage.to_owned(),
            bin: bin.to_path_buf(),
            code: status.code(),
            signal: status.signal(),
            killed,
            restarts: Vec::new(),
        }
    }

    /// Whether the process exited with status 0.
    pub fn success(&self) -> bool {
        self.code == Some(0)
    }

    /// "exit status 3" or "killed by signal 9".
    pub fn describe(&self) -> String {
        match (self.code, self.signal) {
            (Some(c), _) => format!("exit status {c}"),
            (None, Some(s)) => format!("killed by signal {s}"),
            _ => "unknown status".to_owned(),
        }
    }
}

/// How the whole run ended.
#[derive(Debug)]
pub struct RunOutcome {
    /// Every process, in start order.
    pub nodes: Vec<NodeOutcome>,
    /// The first failure, as one line.
    pub failure: Option<String>,
    /// Stopped by SIGINT/SIGTERM.
    pub interrupted: bool,
    /// Wall time, seconds.
    pub wall_seconds: f64,
}

/// Why a stage's binary is not found ([`resolve_bin`]).
#[derive(Debug, thiserror::Error)]
pub enum ResolveBinError {
    /// A path that names no file.
    #[error("no such binary {bin:?} (resolved to {})", .resolved.display())]
    NoFile {
        /// The binary as given.
        bin: String,
        /// The path it resolves to.
        resolved: PathBuf,
    },
    /// A name found neither next to the launcher nor on PATH.
    #[error("no such binary {bin:?} (looked in {looked})")]
    NotFound {
        /// The name.
        bin: String,
        /// Where it was looked for.
        looked: String,
    },
}

/// Why the stages could not be supervised.
#[derive(Debug, thiserror::Error)]
pub enum SuperviseError {
    /// The log folder or a stage's log cannot be created.
    #[error("creating {}", .path.display())]
    Log {
        /// The folder or file.
        path: PathBuf,
        /// Why.
        #[source]
        error: std::io::Error,
    },
}

/// Finds a stage's binary: a path (relative to `base`), or a name next to our own executable, then on
/// PATH.
pub fn resolve_bin(bin: &str, base: &Path) -> Result<PathBuf, ResolveBinError> {
    if bin.contains('/') {
        let p = base.join(bin);
        if p.is_file() {
            return Ok(p);
        }
        return Err(ResolveBinError::NoFile {
            bin: bin.to_owned(),
            resolved: p,
        });
    }
    let mut looked = Vec::new();
    if let Some(dir) = std::env::current_exe()
        .ok()
        .and_then(|e| e.parent().map(Path::to_path_buf))
    {
        let p = dir.join(bin);
        if p.is_file() {
            return Ok(p);
        }
        looked.push(dir.display().to_string());
    }
    if let Some(path) = std::env::var_os("PATH") {
        for dir in std::env::split_paths(&path) {
            let p = dir.join(bin);
            if p.is_file() {
                return Ok(p);
            }
        }
        looked.push("PATH".to_owned());
    }
    Err(ResolveBinError::NotFound {
        bin: bin.to_owned(),
        looked: looked.join(" and "),
    })
}

struct Running {
    spec: NodeSpec,
    child: Child,
    log: Arc<std::sync::Mutex<std::fs::File>>,
    pumps: Vec<JoinHandle<()>>,
    outcome: Option<NodeOutcome>,
    restarts: Vec<Restarted>,
    /// The launcher is stopping it: no restart.
    stopping: bool,
}

impl Running {
    /// Starts `spec` (`attempt` 0, then 1, 2, … for restarts), its output pumped into `log`.
    fn start(
        spec: &NodeSpec,
        log: Arc<std::sync::Mutex<std::fs::File>>,
        attempt: usize,
    ) -> Result<(Child, Vec<JoinHandle<()>>), String> {
        let mut command = Command::new(&spec.bin);
        command
            .args(&spec.args)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped());
        if attempt > 0 {
            command.env(RESTART_ENV, attempt.to_string());
        }
        // Own process group: a Ctrl-C at the terminal reaches the launcher only, which stops the
        // nodes in order instead of all at once.
        std::os::unix::process::CommandExt::process_group(&mut command, 0);
        orphan_guard(&mut command);
        lower_priority(&mut command, spec.nice);
        tracing::debug!(stage = spec.stage, bin = %spec.bin.display(), args = ?spec.args, attempt, "starting");
        let mut child = command.spawn().map_err(|e| {
            format!(
                "node `{}` ({}) could not start: {e}",
                spec.stage,
                spec.bin.display()
            )
        })?;
        let mut pumps = Vec::new();
        if let Some(out) = child.stdout.take() {
            pumps.push(pump(spec.stage.clone(), out, Arc::clone(&log)));
        }
        if let Some(err) = child.stderr.take() {
            pumps.push(pump(spec.stage.clone(), err, log));
        }
        Ok((child, pumps))
    }

    /// Starts it again after it ended with `outcome`, if its policy allows and the run goes on;
    /// returns whether it did.
    fn restart(&mut self, outcome: &NodeOutcome, since: Instant) -> Result<bool, String> {
        let Restart::OnFailure { max } = self.spec.restart else {
            return Ok(false);
        };
        if self.stopping
            || self.restarts.len() >= max as usize
            || common::telemetry::signals_received() > 0
        {
            return Ok(false);
        }
        let attempt = self.restarts.len() + 1;
        let after = outcome.describe();
        tracing::warn!(
            stage = self.spec.stage,
            "failed ({after}): restarting it ({attempt} of at most {max})"
        );
        if let Ok(mut f) = self.log.lock() {
            let _ = writeln!(
                f,
                "--- launch: restart {attempt} of {max}, after {after} ---"
            );
        }
        let (child, pumps) = Self::start(&self.spec, Arc::clone(&self.log), attempt)?;
        self.child = child;
        self.pumps.extend(pumps);
        self.restarts.push(Restarted {
            after,
            at_seconds: since.elapsed().as_secs_f64(),
        });
        Ok(true)
    }
}

fn pump(
    stage: String,
    stream: impl std::io::Read + Send + 'static,
    log: Arc<std::sync::Mutex<std::fs::File>>,
) -> JoinHandle<()> {
    std::thread::spawn(move || {
        for line in BufReader::new(stream).lines().map_while(Result::ok) {
            crate::progress::say(&format!("[{stage}] {line}"));
            if let Ok(mut f) = log.lock() {
                let _ = writeln!(f, "{line}");
            }
        }
    })
}

/// Runs `nodes` to completion under supervision; `tick` is called every 10–20 ms meanwhile (the
/// progress display).
pub fn supervise(
    run: &RunId,
    nodes: &[NodeSpec],
    log_dir: &Path,
    ready_timeout: Duration,
    stop_timeout: Duration,
    terminate: &Arc<AtomicBool>,
    tick: &mut dyn FnMut(),
) -> Result<RunOutcome, SuperviseError> {
    std::fs::create_dir_all(log_dir).map_err(|error| SuperviseError::Log {
        path: log_dir.to_path_buf(),
        error,
    })?;
    let started = Instant::now();
    let mut running: Vec<Running> = Vec::new();
    let mut failure = None;
    for spec in nodes {
        if terminate.load(Ordering::Relaxed) || failure.is_some() {
            break;
        }
        let log_path = log_dir.join(format!("{}.log", spec.stage));
        let log = std::fs::File::create(&log_path).map_err(|error| SuperviseError::Log {
            path: log_path.clone(),
            error,
        })?;
        let log = Arc::new(std::sync::Mutex::new(log));
        let (child, pumps) = match Running::start(spec, Arc::clone(&log), 0) {
            Ok(started) => started,
            Err(e) => {
                failure = Some(e);
                break;
            }
        };
        running.push(Running {
            spec: spec.clone(),
            child,
            log,
            pumps,
            outcome: None,
            restarts: Vec::new(),
            stopping: false,
        });
        // Wait until ready, or until it (or an earlier node) dies.
        let deadline = Instant::now() + ready_timeout;
        loop {
            if let Some(f) = poll_exits(&mut running, started) {
                failure = Some(f);
                break;
            }
            let last = running.last().map(|r| r.outcome.is_some()).unwrap_or(false);
            if last
                || run
                    .alive_nodes()
                    .map(|n| n.contains(&spec.ready_node))
                    .unwrap_or(false)
            {
                break;
            }
            if terminate.load(Ordering::Relaxed) {
                break;
            }
            if Instant::now() > deadline {
                failure = Some(format!(
                    "node `{}` ({}) did not become ready within {:?} (no iceoryx2 node named {:?} in run {run})",
                    spec.stage,
                    spec.bin.display(),
                    ready_timeout,
                    spec.ready_node
                ));
                break;
            }
            tick();
            std::thread::sleep(Duration::from_millis(10));
        }
        if failure.is_none() {
            tracing::info!(stage = spec.stage, "ready");
        }
    }
    // Watch until everything has exited, a node fails, or we are told to stop.
    while failure.is_none() && !terminate.load(Ordering::Relaxed) {
        if let Some(f) = poll_exits(&mut running, started) {
            failure = Some(f);
            break;
        }
        if running.iter().all(|r| r.outcome.is_some()) {
            break;
        }
        tick();
        std::thread::sleep(Duration::from_millis(20));
    }
    let interrupted = terminate.load(Ordering::Relaxed);
    stop_all(&mut running, stop_timeout, started);
    for r in &mut running {
        for p in r.pumps.drain(..) {
            let _ = p.join();
        }
    }
    Ok(RunOutcome {
        nodes: running.into_iter().filter_map(|r| r.outcome).collect(),
        failure,
        interrupted,
        wall_seconds: started.elapsed().as_secs_f64(),
    })
}

/// Records exits, restarting the failed nodes whose policy says so; returns a failure line for
/// the first node that failed for good.
fn poll_exits(running: &mut [Running], since: Instant) -> Option<String> {
    let mut failure = None;
    for r in running.iter_mut().filter(|r| r.outcome.is_none()) {
        if let Ok(Some(status)) = r.child.try_wait() {
            let mut o = NodeOutcome::from_status(&r.spec.stage, &r.spec.bin, status, false);
            if !o.success() {
                match r.restart(&o, since) {
                    Ok(true) => continue,
                    Ok(false) => {}
                    Err(e) => {
                        failure.get_or_insert(e);
                    }
                }
            }
            o.restarts.clone_from(&r.restarts);
            if !o.success() && failure.is_none() {
                failure = Some(format!(
                    "node `{}` ({}) failed: {}",
                    r.spec.stage,
                    r.spec.bin.display(),
                    o.describe()
                ));
            }
            r.outcome = Some(o);
        }
    }
    failure
}

/// Has the node get SIGTERM when the launcher dies (killed, say), so no node runs on without it.
/// Linux sends it when the thread that spawned the child ends: the launcher supervises from its
/// main thread, which lives until the run is over.
#[cfg(target_os = "linux")]
fn orphan_guard(command: &mut Command) {
    let launcher = std::process::id();
    // SAFETY: the closure runs between fork and exec and only makes two system calls (prctl and
    // getppid), both async-signal-safe; it allocates nothing.
    unsafe {
        std::os::unix::process::CommandExt::pre_exec(command, move || {
            nix::sys::prctl::set_pdeathsig(nix::sys::signal::Signal::SIGTERM)?;
            // The launcher died before the prctl: nobody would send the signal any more.
            if nix::unistd::getppid().as_raw() as u32 != launcher {
                return Err(std::io::Error::other("the launcher is gone"));
            }
            Ok(())
        });
    }
}

#[cfg(not(target_os = "linux"))]
fn orphan_guard(_command: &mut Command) {}

/// Has the node run `increment` steps of `nice` below the launcher's priority.
fn lower_priority(command: &mut Command, increment: i32) {
    if increment <= 0 {
        return;
    }
    // SAFETY: the closure runs between fork and exec and makes one system call (nice, which is
    // async-signal-safe); it allocates nothing. A positive increment needs no privilege, so it
    // does not fail; if it did, the node would run at the launcher's priority.
    unsafe {
        std::os::unix::process::CommandExt::pre_exec(command, move || {
            libc::nice(increment);
            Ok(())
        });
    }
}

/// SIGTERM to every live child (last started first), then SIGKILL after `timeout`, or at once on
/// a second termination signal to the launcher; reaps them all.
fn stop_all(running: &mut [Running], timeout: Duration, since: Instant) {
    for r in running.iter_mut() {
        r.stopping = true;
    }
    for r in running.iter().rev().filter(|r| r.outcome.is_none()) {
        let _ = kill(Pid::from_raw(r.child.id() as i32), Signal::SIGTERM);
    }
    let deadline = Instant::now() + timeout;
    while running.iter().any(|r| r.outcome.is_none())
        && Instant::now() < deadline
        && common::telemetry::signals_received() < 2
    {
        let _ = poll_exits(running, since);
        std::thread::sleep(Duration::from_millis(10));
    }
    let hurried = common::telemetry::signals_received() >= 2;
    for r in running.iter_mut().filter(|r| r.outcome.is_none()) {
        if hurried {
            tracing::warn!(stage = r.spec.stage, "a second signal: killing");
        } else {
            tracing::warn!(
                stage = r.spec.stage,
                "did not stop within {timeout:?}: killing"
            );
        }
        let _ = r.child.kill();
        if let Ok(status) = r.child.wait() {
            let mut o = NodeOutcome::from_status(&r.spec.stage, &r.spec.bin, status, true);
            o.restarts.clone_from(&r.restarts);
            r.outcome = Some(o);
        }
    }
}
