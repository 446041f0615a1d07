//! The run protocol over real iceoryx2 streams (in-process: the physics loop on its own thread).

#![allow(clippy::unwrap_used, clippy::needless_range_loop)] // tests: panics are failures; index loops mirror the maths

use common::payload::{FLAG_END_OF_RUN, FLAG_FRAME};
use common::run::RunId;
use common::stream::{EvolutionStream, SplitStream, Stream, UnionsStream};
use physics_node::node::{PhysicsError, RunOptions, run};
use physics_node::scenario::Scenario;
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};
use testkit::harness::Cleanup;

fn small() -> Scenario {
    Scenario::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/small.toml")).unwrap()
}

fn options(steps: u64) -> RunOptions {
    RunOptions {
        steps,
        pace: None,
        sync_frames: 0,
        frame_timeout: Duration::from_secs(5),
        scenario_digest: [0; 32],
    }
}

#[test]
fn split_events_arrive_in_order_without_gaps_and_end_with_a_marker() {
    let run_id = RunId::unique("pn-splits");
    let _cleanup = Cleanup::of_run(run_id.clone());
    let node = run_id.node("topology").unwrap();
    let splits = Stream::<SplitStream>::open(&node, &run_id)
        .unwrap()
        .reader()
        .unwrap();
    let unions_stream = Stream::<UnionsStream>::open(&node, &run_id).unwrap();
    let unions = unions_stream.reader().unwrap();
    let evolution = Stream::<EvolutionStream>::open(&node, &run_id)
        .unwrap()
        .reader()
        .unwrap();
    let scenario = small();
    let world = scenario.build().unwrap();
    let masses = world.mass_count();
    let id = run_id.clone();
    let physics = std::thread::spawn(move || {
        run(world, &id, &options(120), Arc::new(AtomicBool::new(false)))
    });
    let mut next = 0u64;
    let mut last_step = 0u64;
    let mut ended = false;
    let mut snapshots = 0;
    let mut last_evolution = None;
    let deadline = Instant::now() + Duration::from_secs(60);
    while !ended && Instant::now() < deadline {
        // The positions first, then the events: every event the positions count was sent before
        // them, so it has arrived by the time the batches are drained.
        let seen = evolution.latest().unwrap().map(|e| {
            assert_eq!(e.payload().len(), masses);
            *e.user_header()
        });
        let snapshot = unions.latest().unwrap().map(|u| {
            assert_eq!(u.payload().len(), masses);
            *u.user_header()
        });
        while let Some(batch) = splits.receive().unwrap() {
            let h = *batch.user_header();
            assert_eq!(h.first_sequence, next, "no gap");
            assert!(h.step >= last_step, "dated in order");
            last_step = h.step;
            assert_eq!(h.event_count as usize, batch.payload().len());
            for (i, e) in batch.payload().iter().enumerate() {
                assert_eq!(e.sequence, next + i as u64);
                assert_eq!(e.step, h.step);
            }
            next += u64::from(h.event_count);
            if h.flags & FLAG_END_OF_RUN != 0 {
                ended = true;
            }
        }
        if let Some(u) = snapshot {
            assert!(u.split_events <= next);
            snapshots += 1;
        }
        if let Some(h) = seen {
            assert!(
                h.split_events <= next,
                "positions never run ahead of the events"
            );
            last_evolution = Some(h);
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    let summary = physics.join().unwrap().unwrap();
    assert!(ended, "the split stream was closed");
    assert_eq!(next, summary.split_events);
    assert!(summary.split_events > 0);
    assert_eq!(summary.split_events_undelivered, 0);
    assert_eq!(summary.steps, 120);
    assert!(snapshots > 0);
    let h = evolution
        .latest()
        .unwrap()
        .map(|s| *s.user_header())
        .or(last_evolution)
        .unwrap();
    if h.step == 120 {
        assert_eq!(h.flags, FLAG_FRAME | FLAG_END_OF_RUN);
        assert_eq!(h.split_events, summary.split_events);
    }
    drop((splits, unions, evolution, unions_stream, node));
}

#[test]
fn without_readers_split_events_are_counted_as_undelivered_and_the_run_goes_on() {
    let run_id = RunId::unique("pn-nobody");
    let _cleanup = Cleanup::of_run(run_id.clone());
    let world = small().build().unwrap();
    let summary = run(
        world,
        &run_id,
        &options(60),
        Arc::new(AtomicBool::new(false)),
    )
    .unwrap();
    assert!(summary.split_events > 0);
    assert_eq!(summary.split_events_undelivered, summary.split_events);
}

#[test]
fn sync_frames_times_out_naming_the_step() {
    let run_id = RunId::unique("pn-sync");
    let _cleanup = Cleanup::of_run(run_id.clone());
    let world = small().build().unwrap();
    let mut opts = options(60);
    opts.sync_frames = 1;
    opts.frame_timeout = Duration::from_millis(200);
    let e = run(world, &run_id, &opts, Arc::new(AtomicBool::new(false))).unwrap_err();
    assert!(
        matches!(
            e,
            PhysicsError::FrameWait(common::protocol::FrameWaitError::Timeout { step: 0, .. })
        ),
        "{e}"
    );
    assert!(e.to_string().contains("frame step 0"), "{e}");
}

#[test]
fn a_stop_request_ends_the_run_at_a_step_boundary() {
    let run_id = RunId::unique("pn-stop");
    let _cleanup = Cleanup::of_run(run_id.clone());
    let world = small().build().unwrap();
    let stop = Arc::new(AtomicBool::new(true));
    let summary = run(world, &run_id, &options(1000), stop).unwrap();
    assert_eq!(summary.steps, 0);
    assert!(summary.interrupted);
}

/// A frame consumer like the geometry node's offline mode: acknowledges every frame step it sees,
/// until the end of the run or `leave_after` (then it sends an end-of-run acknowledgement).
fn frame_consumer(
    run_id: RunId,
    leave_after: Option<u64>,
    ready: std::sync::mpsc::Sender<()>,
) -> Vec<u64> {
    use common::payload::{CONTRACT_VERSION, FrameAck};
    use common::stream::FrameAckStream;
    let node = run_id.node("geometry").unwrap();
    let evolution = Stream::<EvolutionStream>::open(&node, &run_id)
        .unwrap()
        .reader()
        .unwrap();
    let acks = Stream::<FrameAckStream>::open(&node, &run_id)
        .unwrap()
        .writer(1)
        .unwrap();
    ready.send(()).unwrap();
    let mut frames = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(60);
    while Instant::now() < deadline {
        let Some(sample) = evolution.latest().unwrap() else {
            std::thread::sleep(Duration::from_micros(200));
            continue;
        };
        let h = *sample.user_header();
        if h.flags & FLAG_FRAME == 0 || frames.last() == Some(&h.step) {
            continue;
        }
        frames.push(h.step);
        let leaving = leave_after.is_some_and(|s| h.step >= s);
        let end = h.flags & FLAG_END_OF_RUN != 0;
        let ack = FrameAck {
            contract_version: CONTRACT_VERSION,
            flags: if leaving { FLAG_END_OF_RUN } else { 0 },
            step: h.step,
        };
        acks.send_slice(ack, &[]).unwrap();
        acks.notify().unwrap();
        if leaving || end {
            break;
        }
    }
    frames
}

#[test]
fn sync_frames_waits_for_every_frame_and_stops_waiting_for_a_consumer_that_left() {
    for leave_after in [None, Some(42)] {
        let run_id = RunId::unique("pn-acks");
        let _cleanup = Cleanup::of_run(run_id.clone());
        let (tx, rx) = std::sync::mpsc::channel();
        let id = run_id.clone();
        let consumer = std::thread::spawn(move || frame_consumer(id, leave_after, tx));
        rx.recv().unwrap();
        let world = small().build().unwrap();
        let mut opts = options(100);
        opts.sync_frames = 1;
        let summary = run(world, &run_id, &opts, Arc::new(AtomicBool::new(false))).unwrap();
        assert_eq!(summary.steps, 100);
        let frames = consumer.join().unwrap();
        match leave_after {
            None => assert_eq!(
                frames,
                vec![0, 21, 42, 63, 84, 100],
                "every frame step, in order"
            ),
            Some(_) => assert_eq!(frames, vec![0, 21, 42]),
        }
    }
}
