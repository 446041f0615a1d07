//! Launch files: which binary plays each stage, with which arguments, on which scenario, writing where.
//!
//! ```toml
//! [run]
//! scenario = "../scenarios/small.toml" # relative to the launch file
//! out = "../out"                       # relative to the launch file; `--out` overrides
//! steps = 1050                         # or `seconds = 1.0`; default: the scenario's duration
//! mode = "offline"                     # "offline" (deterministic) or "live"
//! record = false                       # also record DIR/run.mcap
//!
//! [physics]
//! bin = "physics-node"                 # a name (next to `launch`, then PATH) or a path
//! args = []                            # appended after the standard arguments
//!
//! [topology]
//! bin = "topology-node"
//! restart = "on-failure"               # or "never" (the default): start it again if it fails
//! max_restarts = 3                     # restarts allowed in one run (default 3)
//!
//! [geometry]
//! bin = "geometry-node"
//! args = ["--glb", "--png-every", "10"]
//! nice = 10                            # priority below the launcher's, 0-19 (any stage); default
//!                                      # for topology, geometry and the recorder 19 in offline
//!                                      # runs, 10 in live ones, 0 in replays; 0 for the physics
//!
//! [recorder]                           # optional, with record = true
//! restart = "on-failure"               # a restarted recorder writes a resumed recording
//! nice = 19                            # as a stage's
//!
//! [view]                               # optional
//! ws = "127.0.0.1:8765"                # live Foxglove view: [ADDR:]PORT (ADDR: loopback), 0 = any port
//! ```

use common::address::WsAddress;
use serde::Deserialize;
use std::path::{Path, PathBuf};

/// A parsed launch file, paths resolved against its folder.
#[derive(Debug, Clone)]
pub struct LaunchFile {
    /// The file itself.
    pub path: PathBuf,
    /// Its text (for the recording's manifest).
    pub text: String,
    /// `[run]`.
    pub run: RunSection,
    /// `[physics]`.
    pub physics: Stage,
    /// `[topology]`.
    pub topology: Stage,
    /// `[geometry]`.
    pub geometry: Stage,
    /// `[view]`.
    pub view: ViewSection,
    /// `[recorder]`.
    pub recorder: RecorderSection,
}

/// `[recorder]` of a launch file (optional): the recorder of `record = true` and `launch record`.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RecorderSection {
    /// What the launcher does when the recorder fails. A restarted recorder writes a *resumed*
    /// recording: from the frame step it joined at, with the physics' unions snapshot of that step.
    #[serde(default)]
    pub restart: RestartPolicy,
    /// Restarts allowed in one run, with `restart = "on-failure"` (default [`DEFAULT_MAX_RESTARTS`]).
    #[serde(default)]
    pub max_restarts: Option<u32>,
    /// The recorder's `nice` increment, as a stage's; default [`downstream_nice`].
    #[serde(default)]
    pub nice: Option<i32>,
}

impl RecorderSection {
    /// The supervisor's policy for the recorder.
    pub fn restart(&self) -> crate::supervise::Restart {
        restart_of(self.restart, self.max_restarts)
    }
}

/// `[view]` of a launch file: how a person watches the run.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ViewSection {
    /// Serve the live Foxglove view (`geometry-node --ws`) on this address.
    #[serde(default, deserialize_with = "ws_address")]
    pub ws: Option<WsAddress>,
}

fn ws_address<'de, D: serde::Deserializer<'de>>(d: D) -> Result<Option<WsAddress>, D::Error> {
    let text = String::deserialize(d)?;
    text.parse().map(Some).map_err(serde::de::Error::custom)
}

/// Offline runs are deterministic (the producer waits for frame consumers on frame steps); live runs
/// never wait and the geometry takes the latest frame at 50 Hz of wall time.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    /// Deterministic.
    #[default]
    Offline,
    /// Real time, nobody waits.
    Live,
}

/// `[run]` of a launch file.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunSection {
    /// Scenario file, resolved against the launch file's folder.
    pub scenario: PathBuf,
    /// Output folder, resolved against the launch file's folder (default `out`).
    #[serde(default)]
    pub out: Option<PathBuf>,
    /// Physics steps to run.
    #[serde(default)]
    pub steps: Option<u64>,
    /// Simulated seconds to run (instead of `steps`).
    #[serde(default)]
    pub seconds: Option<f64>,
    /// Offline or live.
    #[serde(default)]
    pub mode: Mode,
    /// Also record the run to `DIR/run.mcap`.
    #[serde(default)]
    pub record: bool,
    /// Record the evolution functions at every step, not only at frame steps.
    #[serde(default)]
    pub record_every_step: bool,
    /// Seconds a node gets to stop after SIGTERM before it is killed (default 5).
    #[serde(default)]
    pub stop_timeout_s: Option<f64>,
    /// Seconds a node gets to become ready (default 30).
    #[serde(default)]
    pub ready_timeout_s: Option<f64>,
}

/// One stage of a launch file.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Stage {
    /// Binary name (looked up next to `launch`, then on PATH) or path (relative to the launch file).
    pub bin: String,
    /// Extra arguments, appended after the standard ones.
    #[serde(default)]
    pub args: Vec<String>,
    /// What the launcher does when the stage fails.
    #[serde(default)]
    pub restart: RestartPolicy,
    /// Restarts allowed in one run, with `restart = "on-failure"` (default [`DEFAULT_MAX_RESTARTS`]).
    #[serde(default)]
    pub max_restarts: Option<u32>,
    /// How much lower than the launcher's the stage's scheduling priority is (a `nice` increment,
    /// 0 to 19); default [`downstream_nice`] for topology and geometry, 0 for the physics.
    #[serde(default)]
    pub nice: Option<i32>,
}

/// The `nice` increment of the topology and geometry stages in a live run unless their section
/// sets one: on a machine whose cores the physics fills, the stages that only draw what it computed
/// give way to it, so a slow frame costs frames, not physics steps (the paper's separation of the
/// two rates). At 10 they still get about a tenth of a contended core.
pub const LIVE_NICE: i32 = 10;

/// The `nice` increment of the topology, geometry and recorder stages in an offline run unless
/// their section sets one: the physics waits for them at every frame step, so they cannot fall
/// behind, and at the lowest priority they take the cores when the physics leaves them (its
/// waits, its serial parts) instead of preempting its threads mid-step. On crack-a as shipped,
/// 2 × 8 rounds alternated with the physics alone on the 2-core machine: the run over the physics
/// alone went from a median of 1.43 (nice 0) and 1.37 (nice 10) to 1.28 and 1.22 (nice 19).
/// The price: on cores that another busy process at the launcher's priority fills, these stages
/// get about 1.5 % of a core, and the run slows with them (`nice = 0` in their sections avoids it).
pub const OFFLINE_NICE: i32 = 19;

/// The default `nice` increment of a downstream stage (topology, geometry, the recorder):
/// [`OFFLINE_NICE`] in an offline run, [`LIVE_NICE`] in a live one, 0 in a replay (whose pace the
/// downstream stages set: the replay node only reads a file).
pub fn downstream_nice(mode: Mode, replay: bool) -> i32 {
    match (replay, mode) {
        (true, _) => 0,
        (false, Mode::Offline) => OFFLINE_NICE,
        (false, Mode::Live) => LIVE_NICE,
    }
}

/// The largest `nice` increment (the lowest priority).
pub const NICE_LIMIT: i32 = 19;

/// `restart` of a stage.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RestartPolicy {
    /// A failure stops the run.
    #[default]
    Never,
    /// A failed stage is started again, up to `max_restarts` times.
    OnFailure,
}

/// Restarts a stage with `restart = "on-failure"` gets in one run, unless `max_restarts` says.
pub const DEFAULT_MAX_RESTARTS: u32 = 3;

/// The most `max_restarts` may be.
pub const MAX_RESTARTS_LIMIT: u32 = 100;

impl Stage {
    /// The supervisor's policy for this stage.
    pub fn restart(&self) -> crate::supervise::Restart {
        restart_of(self.restart, self.max_restarts)
    }
}

/// A section's `nice`, if it has one, is within 0..=[`NICE_LIMIT`].
fn check_nice(name: &str, nice: Option<i32>) -> Result<(), String> {
    match nice {
        Some(n) if !(0..=NICE_LIMIT).contains(&n) => Err(format!(
            "[{name}] nice = {n}: expected 0 (the launcher's priority) to {NICE_LIMIT} (the lowest); a higher priority than the launcher's needs privileges"
        )),
        _ => Ok(()),
    }
}

fn restart_of(policy: RestartPolicy, max: Option<u32>) -> crate::supervise::Restart {
    match policy {
        RestartPolicy::Never => crate::supervise::Restart::Never,
        RestartPolicy::OnFailure => crate::supervise::Restart::OnFailure {
            max: max.unwrap_or(DEFAULT_MAX_RESTARTS),
        },
    }
}

/// Checks the restart keys of section `name`.
fn check_restart(name: &str, policy: RestartPolicy, max: Option<u32>) -> Result<(), String> {
    if name == "physics" && policy != RestartPolicy::Never {
        return Err(
            "[physics] restart = \"on-failure\": the physics cannot be restarted (its state lives only in its process, and a new one would start the simulation over): expected \"never\"".into(),
        );
    }
    match (policy, max) {
        (RestartPolicy::Never, Some(_)) => Err(format!(
            "[{name}] max_restarts is set but restart is \"never\": expected restart = \"on-failure\" with it"
        )),
        (_, Some(n)) if !(1..=MAX_RESTARTS_LIMIT).contains(&n) => Err(format!(
            "[{name}] max_restarts = {n}: expected 1 to {MAX_RESTARTS_LIMIT}"
        )),
        _ => Ok(()),
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Raw {
    run: RunSection,
    physics: Stage,
    topology: Stage,
    geometry: Stage,
    #[serde(default)]
    view: ViewSection,
    #[serde(default)]
    recorder: RecorderSection,
}

/// A launch file that cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum LaunchFileError {
    /// The file cannot be read.
    #[error("{path}: cannot read the launch file: {cause}")]
    Read {
        /// The file.
        path: String,
        /// Why (in the message, not the error chain: printed once).
        cause: std::io::Error,
    },
    /// The TOML is malformed or does not match the schema.
    #[error("{path}:{line}:{column}: {message}")]
    Parse {
        /// The file.
        path: String,
        /// 1-based line.
        line: usize,
        /// 1-based column.
        column: usize,
        /// What was expected.
        message: String,
    },
    /// A value is out of range or inconsistent.
    #[error("{path}: {message}")]
    Invalid {
        /// The file.
        path: String,
        /// What is wrong and what was expected.
        message: String,
    },
}

/// The 1-based line and column of a byte offset.
pub fn line_column(text: &str, offset: usize) -> (usize, usize) {
    let before = &text[..offset.min(text.len())];
    let line = before.matches('\n').count() + 1;
    let column = before
        .rfind('\n')
        .map_or(before.len(), |n| before.len() - n - 1)
        + 1;
    (line, column)
}

impl LaunchFile {
    /// Reads and checks a launch file.
    pub fn load(path: &Path) -> Result<Self, LaunchFileError> {
        let shown = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|cause| LaunchFileError::Read {
            path: shown.clone(),
            cause,
        })?;
        let raw: Raw = toml::from_str(&text).map_err(|e| {
            let (line, column) = e.span().map_or((1, 1), |s| line_column(&text, s.start));
            LaunchFileError::Parse {
                path: shown.clone(),
                line,
                column,
                message: e.message().trim().to_owned(),
            }
        })?;
        let dir = path.parent().unwrap_or(Path::new("."));
        let mut run = raw.run;
        run.scenario = dir.join(&run.scenario);
        run.out = Some(dir.join(run.out.as_deref().unwrap_or(Path::new("out"))));
        let invalid = |message: String| LaunchFileError::Invalid {
            path: shown.clone(),
            message,
        };
        if run.steps.is_some() && run.seconds.is_some() {
            return Err(invalid(
                "[run] sets both `steps` and `seconds`: expected one".into(),
            ));
        }
        if let Some(s) = run.seconds
            && !(s.is_finite() && s > 0.0)
        {
            return Err(invalid(format!(
                "[run] seconds = {s}: expected a positive number"
            )));
        }
        for (name, t) in [
            ("stop_timeout_s", run.stop_timeout_s),
            ("ready_timeout_s", run.ready_timeout_s),
        ] {
            if let Some(t) = t
                && !(t.is_finite() && t > 0.0)
            {
                return Err(invalid(format!(
                    "[run] {name} = {t}: expected a positive number"
                )));
            }
        }
        if !run.scenario.is_file() {
            return Err(invalid(format!(
                "[run] scenario = {:?}: no such file ({})",
                run.scenario.display().to_string(),
                run.scenario.display()
            )));
        }
        for (name, stage) in [
            ("physics", &raw.physics),
            ("topology", &raw.topology),
            ("geometry", &raw.geometry),
        ] {
            if stage.bin.trim().is_empty() {
                return Err(invalid(format!(
                    "[{name}] bin is empty: expected a binary name or path"
                )));
            }
            check_restart(name, stage.restart, stage.max_restarts).map_err(invalid)?;
            check_nice(name, stage.nice).map_err(invalid)?;
        }
        check_restart("recorder", raw.recorder.restart, raw.recorder.max_restarts)
            .map_err(invalid)?;
        check_nice("recorder", raw.recorder.nice).map_err(invalid)?;
        Ok(Self {
            path: path.to_path_buf(),
            text,
            run,
            physics: raw.physics,
            topology: raw.topology,
            geometry: raw.geometry,
            view: raw.view,
            recorder: raw.recorder,
        })
    }

    /// The folder the launch file is in.
    pub fn dir(&self) -> &Path {
        self.path.parent().unwrap_or(Path::new("."))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(name: &str, text: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("launch-file-{}-{name}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("scenario.toml"), "x = 1\n").unwrap();
        let p = dir.join("l.toml");
        std::fs::write(&p, text).unwrap();
        p
    }

    const GOOD: &str = "[run]\nscenario = \"scenario.toml\"\nsteps = 10\n\n[physics]\nbin = \"p\"\n\n[topology]\nbin = \"t\"\n\n[geometry]\nbin = \"g\"\nargs = [\"--glb\"]\n";

    #[test]
    fn a_good_file_loads_with_paths_resolved() {
        let p = write("good", GOOD);
        let f = LaunchFile::load(&p).unwrap();
        assert_eq!(f.run.steps, Some(10));
        assert!(f.run.scenario.is_file());
        assert_eq!(f.run.mode, Mode::Offline);
        assert_eq!(f.geometry.args, vec!["--glb".to_owned()]);
        assert_eq!(
            f.run.out.as_deref(),
            Some(p.parent().unwrap().join("out").as_path())
        );
    }

    #[test]
    fn unknown_keys_are_refused_with_file_line_and_column() {
        let p = write(
            "unknown",
            &GOOD.replace("steps = 10", "steps = 10\nstpes = 3"),
        );
        let e = LaunchFile::load(&p).unwrap_err().to_string();
        assert!(e.contains("l.toml:4:"), "{e}");
        assert!(e.contains("stpes"), "{e}");
    }

    #[test]
    fn wrong_types_and_missing_sections_are_named() {
        let p = write("type", &GOOD.replace("steps = 10", "steps = \"ten\""));
        let e = LaunchFile::load(&p).unwrap_err().to_string();
        assert!(e.contains("l.toml:3:"), "{e}");
        let p = write(
            "missing",
            &GOOD.replace("[geometry]\nbin = \"g\"\nargs = [\"--glb\"]\n", ""),
        );
        let e = LaunchFile::load(&p).unwrap_err().to_string();
        assert!(e.contains("geometry"), "{e}");
    }

    #[test]
    fn a_missing_scenario_is_named() {
        let p = write("noscen", &GOOD.replace("scenario.toml", "nope.toml"));
        let e = LaunchFile::load(&p).unwrap_err().to_string();
        assert!(e.contains("nope.toml") && e.contains("no such file"), "{e}");
    }

    #[test]
    fn the_live_view_address_is_checked_where_it_is_written() {
        let p = write("ws", &format!("{GOOD}\n[view]\nws = \"8765\"\n"));
        let f = LaunchFile::load(&p).unwrap();
        assert_eq!(f.view.ws.unwrap().to_string(), "127.0.0.1:8765");
        assert!(
            LaunchFile::load(&write("nows", GOOD))
                .unwrap()
                .view
                .ws
                .is_none()
        );
        let p = write("badws", &format!("{GOOD}\n[view]\nws = \"localhost\"\n"));
        let e = LaunchFile::load(&p).unwrap_err().to_string();
        assert!(
            e.contains("l.toml:16:") && e.contains("expected PORT"),
            "{e}"
        );
    }

    #[test]
    fn downstream_stages_give_way_to_the_physics_except_in_replays() {
        assert_eq!(downstream_nice(Mode::Offline, false), OFFLINE_NICE);
        assert_eq!(downstream_nice(Mode::Live, false), LIVE_NICE);
        assert_eq!(downstream_nice(Mode::Offline, true), 0);
        assert_eq!(downstream_nice(Mode::Live, true), 0);
        let f = LaunchFile::load(&write("nice-offline", GOOD)).unwrap();
        assert_eq!(f.physics.nice, None);
        assert_eq!(f.topology.nice, None);
        assert_eq!(f.recorder.nice, None);
        // A section's own value wins.
        let own = GOOD.replace("bin = \"g\"", "bin = \"g\"\nnice = 0") + "\n[recorder]\nnice = 3\n";
        let f = LaunchFile::load(&write("nice-own", &own)).unwrap();
        assert_eq!(f.geometry.nice, Some(0));
        assert_eq!(f.topology.nice, None);
        assert_eq!(f.recorder.nice, Some(3));
        for n in [-1, 20] {
            let topology = GOOD.replace("bin = \"t\"", &format!("bin = \"t\"\nnice = {n}"));
            let recorder = format!("{GOOD}\n[recorder]\nnice = {n}\n");
            for (section, bad) in [("topology", topology), ("recorder", recorder)] {
                let e = LaunchFile::load(&write(&format!("nice-{section}{n}"), &bad))
                    .unwrap_err()
                    .to_string();
                assert!(
                    e.contains(&format!("[{section}] nice = {n}: expected 0")),
                    "{e}"
                );
            }
        }
    }

    #[test]
    fn restart_policies_are_read_and_checked() {
        use crate::supervise::Restart;
        let on = GOOD.replace("bin = \"t\"", "bin = \"t\"\nrestart = \"on-failure\"");
        let f = LaunchFile::load(&write("restart", &on)).unwrap();
        assert_eq!(f.topology.restart(), Restart::OnFailure { max: 3 });
        assert_eq!(f.geometry.restart(), Restart::Never);
        let two = on.replace("on-failure\"", "on-failure\"\nmax_restarts = 2");
        let f = LaunchFile::load(&write("restart2", &two)).unwrap();
        assert_eq!(f.topology.restart(), Restart::OnFailure { max: 2 });
        for (tag, text, expected) in [
            (
                "physics",
                GOOD.replace("bin = \"p\"", "bin = \"p\"\nrestart = \"on-failure\""),
                "the physics cannot be restarted",
            ),
            (
                "zero",
                on.replace("on-failure\"", "on-failure\"\nmax_restarts = 0"),
                "max_restarts = 0: expected 1 to 100",
            ),
            (
                "never",
                GOOD.replace("bin = \"g\"", "bin = \"g\"\nmax_restarts = 2"),
                "[geometry] max_restarts is set but restart is \"never\"",
            ),
        ] {
            let e = LaunchFile::load(&write(tag, &text))
                .unwrap_err()
                .to_string();
            assert!(e.contains(expected), "{e}");
        }
        let e = LaunchFile::load(&write(
            "typo",
            &GOOD.replace("bin = \"t\"", "bin = \"t\"\nrestart = \"always\""),
        ))
        .unwrap_err()
        .to_string();
        assert!(e.contains("l.toml:10:") && e.contains("on-failure"), "{e}");
    }

    #[test]
    fn line_columns_are_one_based() {
        assert_eq!(line_column("ab\ncd", 0), (1, 1));
        assert_eq!(line_column("ab\ncd", 4), (2, 2));
    }
}
