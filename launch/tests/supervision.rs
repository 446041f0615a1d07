//! The launcher's own lifetime: nodes never outlive it (PR_SET_PDEATHSIG), and a closed output
//! pipe ends nothing with a panic.

#![allow(clippy::unwrap_used)] // tests: panics are failures
#![cfg(target_os = "linux")]

mod support;

use common::RunId;
use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};
use support::*;

/// Pids of the live (not zombie) processes whose parent is `parent`.
fn children_of(parent: u32) -> Vec<u32> {
    let mut out = Vec::new();
    for entry in std::fs::read_dir("/proc").unwrap().flatten() {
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
fn stat(pid: u32) -> Option<(char, u32)> {
    let text = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    let rest = &text[text.rfind(')')? + 2..];
    let mut fields = rest.split(' ');
    let state = fields.next()?.chars().next()?;
    let ppid = fields.next()?.parse().ok()?;
    Some((state, ppid))
}

fn alive(pid: u32) -> bool {
    stat(pid).is_some_and(|(state, _)| state != 'Z')
}

/// Kills the nodes left (a failed test), removes the run's shared memory and the test's folder,
/// also when the test fails.
struct Cleanup(Option<RunId>, std::path::PathBuf, Vec<u32>);

impl Drop for Cleanup {
    fn drop(&mut self) {
        for &pid in &self.2 {
            if alive(pid) {
                let _ = nix::sys::signal::kill(
                    nix::unistd::Pid::from_raw(pid as i32),
                    nix::sys::signal::Signal::SIGKILL,
                );
            }
        }
        if let Some(run) = &self.0 {
            common::run::remove_leftovers(run);
        }
        let _ = std::fs::remove_dir_all(&self.1);
    }
}

#[test]
fn nodes_stop_when_the_launcher_is_killed() {
    stage_bins();
    let dir = temp_dir("orphans");
    let mut cleanup = Cleanup(None, dir.clone(), Vec::new());
    // A live run of a minute and more: it is killed long before.
    let file = dir.join("long.toml");
    std::fs::write(
        &file,
        format!(
            "[run]\nscenario = {:?}\nsteps = 100000\nmode = \"live\"\nout = {:?}\n\n[physics]\nbin = \"physics-node\"\n\n[topology]\nbin = \"topology-node\"\n\n[geometry]\nbin = \"geometry-node\"\n",
            scenarios().join("small.toml").canonicalize().unwrap(),
            dir.join("out"),
        ),
    )
    .unwrap();
    let mut launcher = Command::new(launch_bin())
        .arg("run")
        .arg(&file)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Its first line names the run.
    let mut lines = BufReader::new(launcher.stderr.take().unwrap()).lines();
    let first = lines.next().unwrap().unwrap();
    let run = first
        .strip_prefix("launch: run ")
        .and_then(|r| r.split(' ').next())
        .unwrap_or_else(|| panic!("{first}"));
    let run = RunId::new(run).unwrap();
    cleanup.0 = Some(run.clone());
    // Keep reading what it says (its nodes' lines), so no pipe fills up.
    let reader = std::thread::spawn(move || lines.map_while(Result::ok).count());
    for name in ["physics", "topology", "geometry"] {
        wait_alive(&run, name);
    }
    let nodes = children_of(launcher.id());
    cleanup.2.clone_from(&nodes);
    assert_eq!(nodes.len(), 3, "{nodes:?}");
    launcher.kill().unwrap();
    launcher.wait().unwrap();
    let deadline = Instant::now() + Duration::from_secs(30);
    while nodes.iter().any(|&p| alive(p)) {
        assert!(
            Instant::now() < deadline,
            "nodes outlived the launcher: {:?}",
            nodes.iter().filter(|&&p| alive(p)).collect::<Vec<_>>()
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    let _ = reader.join();
    assert!(Path::new(&dir).is_dir());
}
