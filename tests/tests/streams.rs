//! Cross-process tests of the stream contract: real separate processes (`stream-probe`) exchange every
//! stream through `common`'s helpers; the reader checks every byte.

use common::RunId;
use std::process::{Child, Command, Output, Stdio};
use std::time::Duration;
use testkit::harness::Cleanup;

const PROBE: &str = env!("CARGO_BIN_EXE_stream-probe");

/// A run of one test: its own id, and its shared memory checked and removed at the end (by the
/// harness's clean-up also when the test fails).
struct TestRun {
    run: RunId,
    _cleanup: Cleanup,
}

impl TestRun {
    fn new(tag: &str) -> Self {
        let run = RunId::unique(tag);
        Self {
            run: run.clone(),
            _cleanup: Cleanup::of_run(run),
        }
    }

    fn probe(&self, args: &[&str]) -> Child {
        Command::new(PROBE)
            .args(args)
            .args(["--run", self.run.as_str()])
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("spawn stream-probe")
    }

    /// Waits until `n` readers are attached to the run's split stream.
    fn wait_for_split_readers(&self, n: usize) {
        use common::stream::{SplitStream, Stream};
        let node = self.run.node("test-watch").expect("test node");
        let splits = Stream::<SplitStream>::open(&node, &self.run).expect("split stream");
        let deadline = std::time::Instant::now() + Duration::from_secs(20);
        while splits.reader_count() < n {
            assert!(
                std::time::Instant::now() < deadline,
                "no split reader attached"
            );
            std::thread::sleep(Duration::from_millis(2));
        }
    }

    /// After every process of the run has exited cleanly, iceoryx2 must have removed every service:
    /// what may remain is the domain's 16-byte `global_mgmt` file, which we remove.
    fn finish(self) {
        let left = common::run::leftovers(&self.run);
        let unexpected: Vec<_> = left
            .iter()
            .filter(|p| !p.to_string_lossy().ends_with("global_mgmt"))
            .collect();
        common::run::remove_leftovers(&self.run);
        assert!(
            unexpected.is_empty(),
            "left in shared memory: {unexpected:?}"
        );
        assert!(common::run::leftovers(&self.run).is_empty());
    }
}

fn done(child: Child) -> (Output, serde_json::Value) {
    let out = child.wait_with_output().expect("wait for stream-probe");
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(
        out.status.success(),
        "stream-probe failed ({:?}): {stderr}",
        out.status
    );
    let json = serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|e| panic!("stream-probe printed no JSON ({e}): {stderr}"));
    (out, json)
}

fn args<'a>(verb: &'a str, stream: &'a str, len: &'a str, count: &'a str) -> Vec<&'a str> {
    vec![verb, "--stream", stream, "--len", len, "--count", count]
}

#[test]
fn evolution_frames_cross_processes_intact() {
    let run = TestRun::new("evo");
    let reader = run.probe(&args("read", "evolution", "20000", "60"));
    let mut w = args("write", "evolution", "20000", "60");
    w.extend([
        "--wait-readers",
        "1",
        "--interval-us",
        "2000",
        "--linger-ms",
        "300",
    ]);
    let writer = run.probe(&w);
    let (_, wj) = done(writer);
    let (_, rj) = done(reader);
    assert_eq!(wj["sent"], 60);
    // Latest-value: the reader may skip frames, but it must get the last and every byte it got is right.
    assert_eq!(rj["last"], 59);
    assert!(rj["received"].as_u64().unwrap() >= 1);
    assert_eq!(rj["bytes_checked"].as_u64().unwrap() % (20_000 * 12), 0);
    run.finish();
}

/// `batches` split batches of `len` events from a writer to a reader started with `reader_opts`:
/// the reader first, and the writer only once the reader is attached (a reader that attaches to
/// an existing writer connects at once). Both must succeed; returns their JSON lines.
fn split_exchange(
    run: &TestRun,
    len: &str,
    batches: &str,
    reader_opts: &[&str],
) -> (serde_json::Value, serde_json::Value) {
    let mut r = args("read", "splits", len, batches);
    r.extend(reader_opts);
    let reader = run.probe(&r);
    run.wait_for_split_readers(1);
    let mut w = args("write", "splits", len, batches);
    w.extend(["--wait-readers", "1", "--linger-ms", "100"]);
    let (_, wj) = done(run.probe(&w));
    let (_, rj) = done(reader);
    (wj, rj)
}

#[test]
fn split_events_arrive_complete_and_in_order_with_a_slow_reader() {
    let run = TestRun::new("splits");
    // 200 batches against a 64-sample queue and a reader that sleeps 3 ms per batch: the writer must be
    // held back (bounded back-pressure), never lose or reorder an event.
    let (wj, rj) = split_exchange(&run, "100", "200", &["--slow-ms", "3"]);
    assert_eq!(wj["undelivered"], 0);
    assert_eq!(wj["delivered"], 200);
    assert_eq!(rj["received"], 200);
    assert_eq!(rj["events"], 200 * 100);
    // The writer was slowed by the reader: 200 × 3 ms minus the queue it could fill ahead.
    assert!(wj["wall_seconds"].as_f64().unwrap() > 0.3, "{wj}");
    run.finish();
}

#[test]
fn split_events_wait_for_a_reader_that_attached_but_has_not_connected_yet() {
    let run = TestRun::new("connect");
    // The reader attaches, then does not receive for 300 ms after the writer appeared: iceoryx2
    // fills its queue (64) and would drop the rest without back-pressure (`Ok(0)`); the writer must
    // wait for it to connect instead.
    let (wj, rj) = split_exchange(&run, "10", "150", &["--connect-delay-ms", "300"]);
    assert_eq!(wj["undelivered"], 0, "{wj}");
    assert_eq!(wj["delivered"], 150);
    assert_eq!(rj["received"], 150);
    assert_eq!(rj["events"], 150 * 10);
    assert!(wj["wall_seconds"].as_f64().unwrap() > 0.2, "{wj}");
    run.finish();
}

#[test]
fn split_events_without_a_reader_are_counted_not_silently_lost() {
    let run = TestRun::new("nosub");
    let (_, wj) = done(run.probe(&args("write", "splits", "10", "5")));
    assert_eq!(wj["delivered"], 0);
    assert_eq!(wj["undelivered"], 5);
    run.finish();
}

#[test]
fn a_late_reader_gets_the_model_from_history() {
    let run = TestRun::new("model");
    let mut w = args("write", "model", "5000", "1");
    w.extend(["--linger-ms", "3000"]);
    let writer = run.probe(&w);
    // The reader starts well after the model was published.
    std::thread::sleep(Duration::from_millis(500));
    let (_, rj) = done(run.probe(&args("read", "model", "5000", "1")));
    assert_eq!(rj["received"], 1);
    assert_eq!(rj["bytes_checked"], 5000 * 24);
    done(writer);
    run.finish();
}

#[test]
fn topology_unions_and_acks_cross_processes() {
    let run = TestRun::new("topo");
    for (stream, len) in [
        ("topology", "3000"),
        ("unions", "4000"),
        ("frame-acks", "0"),
    ] {
        let reader = run.probe(&args("read", stream, len, "20"));
        let mut w = args("write", stream, len, "20");
        w.extend([
            "--wait-readers",
            "1",
            "--interval-us",
            "3000",
            "--linger-ms",
            "300",
        ]);
        done(run.probe(&w));
        let (_, rj) = done(reader);
        assert_eq!(rj["last"], 19, "{stream}");
    }
    run.finish();
}

#[test]
fn parallel_runs_do_not_see_each_other() {
    let a = TestRun::new("iso-a");
    let b = TestRun::new("iso-b");
    // A reader on run b must see nothing while run a publishes the same stream.
    let mut r = args("read", "evolution", "100", "10");
    r.extend(["--expect-none", "--timeout-ms", "1500"]);
    let silent = b.probe(&r);
    let reader_a = a.probe(&args("read", "evolution", "100", "10"));
    let mut w = args("write", "evolution", "100", "10");
    w.extend([
        "--wait-readers",
        "1",
        "--interval-us",
        "5000",
        "--linger-ms",
        "200",
    ]);
    done(a.probe(&w));
    let (_, ra) = done(reader_a);
    let (_, rb) = done(silent);
    assert_eq!(ra["last"], 9);
    assert_eq!(rb["received"], 0);
    a.finish();
    b.finish();
}

#[test]
fn opening_a_stream_of_another_contract_version_names_both_versions() {
    let run = TestRun::new("version");
    let mut w = args("write", "evolution", "10", "1");
    w.extend(["--version", "99", "--linger-ms", "2500"]);
    let writer = run.probe(&w);
    std::thread::sleep(Duration::from_millis(500));
    let mut r = args("read", "evolution", "10", "1");
    r.extend(["--timeout-ms", "1000"]);
    let out = run.probe(&r).wait_with_output().expect("reader");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        stderr.contains("speaks version 99")
            && stderr.contains(&format!("this build speaks {}", common::CONTRACT_VERSION)),
        "{stderr}"
    );
    done(writer);
    run.finish();
}
