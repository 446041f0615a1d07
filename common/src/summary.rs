//! The `--summary FILE` JSON every node writes at exit, which the launcher gathers into
//! `summary.json`. Part of the contract so a swapped-in node's figures land in the same place.

use std::io::Write;
use std::path::Path;

/// Writes `value` as pretty JSON to `path` atomically: a temporary file in the same folder, then a
/// rename, so a crash never leaves a half-written summary that looks valid.
pub fn write_json(path: &Path, value: &serde_json::Value) -> std::io::Result<()> {
    let mut text = serde_json::to_string_pretty(value).map_err(std::io::Error::other)?;
    text.push('\n');
    write_atomic(path, text.as_bytes())
}

/// Writes `bytes` to `path` through a temporary sibling file and a rename.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir)?;
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = dir.join(format!(".{name}.{}.tmp", std::process::id()));
    let result = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

/// CPU time this process has used so far (user + system, every thread), seconds; `None` where the
/// platform does not say. Every node puts it in its summary, so a run shows where its CPU went.
pub fn cpu_seconds() -> Option<f64> {
    #[cfg(target_os = "linux")]
    {
        use nix::sys::resource::{UsageWho, getrusage};
        use nix::sys::time::TimeValLike as _;
        let u = getrusage(UsageWho::RUSAGE_SELF).ok()?;
        let micros = u.user_time().num_microseconds() + u.system_time().num_microseconds();
        Some(micros as f64 * 1e-6)
    }
    #[cfg(not(target_os = "linux"))]
    {
        None
    }
}

/// CPU time the calling thread has used so far, seconds (`CLOCK_THREAD_CPUTIME_ID`, to the
/// nanosecond); `None` where the platform does not say. Unlike a wall-clock interval it leaves out
/// the time the thread waited for a core, so on a loaded machine it gives what a piece of work
/// costs, not how long it was held up.
pub fn thread_cpu_seconds() -> Option<f64> {
    #[cfg(target_os = "linux")]
    {
        use nix::time::{ClockId, clock_gettime};
        let t = clock_gettime(ClockId::CLOCK_THREAD_CPUTIME_ID).ok()?;
        Some(t.tv_sec() as f64 + t.tv_nsec() as f64 * 1e-9)
    }
    #[cfg(not(target_os = "linux"))]
    {
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cpu_time_grows_with_work() {
        let before = cpu_seconds().unwrap();
        let mut x = 1u64;
        let t = std::time::Instant::now();
        while t.elapsed() < std::time::Duration::from_millis(30) {
            x = std::hint::black_box(x.wrapping_mul(6364136223846793005).wrapping_add(1));
        }
        let after = cpu_seconds().unwrap();
        assert!(after > before, "{before} → {after}");
        assert!(after < 1e6, "{after}");
    }

    #[test]
    fn thread_cpu_time_counts_work_not_sleep() {
        let before = thread_cpu_seconds().unwrap();
        std::thread::sleep(std::time::Duration::from_millis(50));
        let slept = thread_cpu_seconds().unwrap() - before;
        assert!(slept < 0.02, "{slept} s of CPU while asleep");
        // Work until the clock says 10 ms (however loaded the machine: bounded by 10 s of wall).
        let mut x = 1u64;
        let t = std::time::Instant::now();
        let start = thread_cpu_seconds().unwrap();
        while thread_cpu_seconds().unwrap() - start < 0.01 {
            assert!(
                t.elapsed().as_secs() < 10,
                "the thread's CPU clock does not advance"
            );
            x = std::hint::black_box(x.wrapping_mul(6364136223846793005).wrapping_add(1));
        }
        assert!(
            t.elapsed().as_secs_f64() >= 0.0099,
            "10 ms of CPU in {:?}",
            t.elapsed()
        );
    }

    #[test]
    fn writes_atomically_and_reads_back() {
        let dir = std::env::temp_dir().join(format!("common-summary-{}", std::process::id()));
        let path = dir.join("s.json");
        write_json(&path, &serde_json::json!({"steps": 3})).unwrap();
        let back: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
        assert_eq!(back["steps"], 3);
        let leftovers: Vec<_> = std::fs::read_dir(&dir).unwrap().flatten().collect();
        assert_eq!(leftovers.len(), 1);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
