//! `geometry-csv`: an example alternative geometry stage in a page of code. For every frame step
//! it takes the positions' header, waits for the topology frame tagged with the same split count,
//! acknowledges the step (so offline runs stay in sync, as with `geometry-node`), and appends one
//! line to `DIR/fragments.csv`: step, simulated time, fragments, boundary faces, crack faces, and
//! the largest fragment's face count (written as `fragments.csv.partial`, renamed when the run
//! is over or stopped — the summary's `ending` says which; a run that fails, a producer gone before
//! the end of the run say, leaves none). With `--live` (what the launcher passes for `mode =
//! "live"`) it polls the latest positions and topology every 20 ms, writes a line at most once per
//! frame period of simulated time ([`LiveSampler`]) and acknowledges nothing.

use anyhow::{Context, Result, bail};
use clap::Parser;
use common::payload::{FLAG_END_OF_RUN, FLAG_FRAME, face_kind};
use common::protocol::{LIVE_PERIOD, LiveSampler};
use common::stream::{
    EvolutionStream, FrameAckStream, ModelStream, Stream, StreamError, TopologyStream,
};
use common::stream::{UPSTREAM_GRACE, WriterWatch};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

/// Per-frame fragment statistics as CSV (an example geometry stage).
#[derive(Debug, Parser)]
#[command(version, about)]
struct Args {
    /// `--run-id` and `--summary`.
    #[command(flatten)]
    stage: common::cli::StageArgs,
    /// Output folder (fragments.csv is written there).
    #[arg(long, value_name = "DIR", default_value = "out")]
    out: PathBuf,
    /// Live mode: sample the latest frame, at most once per frame period, never acknowledge.
    #[arg(long)]
    live: bool,
}

fn main() -> std::process::ExitCode {
    common::telemetry::exit_code("geometry-csv", run(Args::parse()))
}

fn run(args: Args) -> Result<()> {
    common::telemetry::init("geometry-csv");
    let stop = common::telemetry::termination_flag();
    let run = args.stage.run_or_default();
    let node = run.node("geometry")?;
    let streams = Streams {
        model: Stream::open(&node, &run)?,
        evolution: Stream::open(&node, &run)?,
        topology: Stream::open(&node, &run)?,
    };
    let model = streams.model.reader()?;
    let acks = Stream::<FrameAckStream>::open(&node, &run)?.writer(1)?;
    let (entities, steps_per_frame) = loop {
        if let Some(m) = model.receive()? {
            let h = m.user_header();
            break (h.entity_count as usize, h.steps_per_frame);
        }
        if stop.load(Ordering::Relaxed) {
            return Ok(());
        }
        model.wait(POLL)?;
    };
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    // Written as fragments.csv.partial and renamed once the run is over (or stopped): a run that
    // fails leaves no fragments.csv that looks complete, not even an earlier run's.
    let path = args.out.join("fragments.csv");
    let partial = args.out.join("fragments.csv.partial");
    match std::fs::remove_file(&path) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
            return Err(e).with_context(|| format!("removing the earlier {}", path.display()));
        }
        _ => {}
    }
    let sampler = args
        .live
        .then(|| LiveSampler::new(u64::from(steps_per_frame)));
    let result = frames(
        &streams,
        &stop,
        entities,
        &partial,
        sampler,
        |step, flags| common::protocol::send_frame_ack(&acks, step, flags),
    );
    let (frames, skipped, last, complete) = match result {
        Ok(r) => r,
        Err(e) => {
            let _ = std::fs::remove_file(&partial);
            return Err(e);
        }
    };
    std::fs::rename(&partial, &path)
        .with_context(|| format!("renaming {} to {}", partial.display(), path.display()))?;
    if !args.live {
        common::protocol::send_frame_ack(&acks, u64::MAX, FLAG_END_OF_RUN)?;
    }
    if let Some(p) = &args.stage.summary {
        let ending = if complete { "end_of_run" } else { "stopped" };
        let summary = serde_json::json!({"node": "geometry-csv", "ending": ending, "live": args.live, "frames": frames, "frames_built": frames, "frame_steps_skipped": skipped, "fragments_last": last.0, "boundary_faces_last": last.1, "csv": path.display().to_string(), "cpu_seconds": common::summary::cpu_seconds()});
        common::summary::write_json(p, &summary)
            .with_context(|| format!("writing {}", p.display()))?;
    }
    Ok(())
}

const POLL: Duration = Duration::from_millis(20);

/// The streams read.
struct Streams {
    model: Stream<ModelStream>,
    evolution: Stream<EvolutionStream>,
    topology: Stream<TopologyStream>,
}

/// Writes the CSV of every frame into `path` (a line per frame, flushed) until the end of the run
/// or a stop, acknowledging each frame step with `ack`; live (with a sampler), a line for the
/// frames it takes, acknowledging nothing. Returns the frames written, the frame steps skipped,
/// the last one's fragments and boundary faces, and whether the run ended (rather than was
/// stopped). Fails when a producer is gone (no writer for [`common::stream::UPSTREAM_GRACE`]:
/// killed, or exited) before the end of the run; the topology only once it has been seen (it may
/// be started after this node).
fn frames(
    streams: &Streams,
    stop: &AtomicBool,
    entities: usize,
    path: &Path,
    mut live: Option<LiveSampler>,
    ack: impl Fn(u64, u32) -> Result<(), StreamError>,
) -> Result<(u64, u64, (u64, u64), bool)> {
    let evolution = streams.evolution.reader()?;
    let topology = streams.topology.reader()?;
    let mut csv = std::io::BufWriter::new(
        std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?,
    );
    writeln!(
        csv,
        "step,sim_time,fragments,boundary_faces,crack_faces,largest_fragment_faces"
    )?;
    let (mut frames, mut last) = (0u64, (0u64, 0u64));
    let mut per_fragment = vec![0u32; entities];
    let mut held = None;
    // The topology fails only once it has been seen: it may be started after this node.
    let (mut evolution_writer, mut topology_writer) = (
        WriterWatch::new(UPSTREAM_GRACE),
        WriterWatch::once_seen(UPSTREAM_GRACE),
    );
    let mut next_poll = std::time::Instant::now();
    'run: while !stop.load(Ordering::Relaxed) {
        if live.is_some() {
            // At most one poll per live period of wall time.
            let now = std::time::Instant::now();
            if next_poll > now {
                std::thread::sleep(next_poll - now);
            }
            next_poll = next_poll.max(now) + LIVE_PERIOD;
        }
        let Some(e) = evolution.latest()? else {
            evolution_writer.check(&streams.evolution, || "a frame step".to_owned())?;
            evolution.wait(POLL)?;
            continue;
        };
        let h = *e.user_header();
        drop(e);
        let end = h.flags & FLAG_END_OF_RUN != 0;
        if let Some(sampler) = live.as_mut() {
            // Live: the latest topology, whatever its tag (the frame is "positions of step s on
            // the newest topology"), and only for a new frame period.
            if topology.has_samples() {
                drop(held.take());
                held = topology.latest()?;
            }
            let Some(t) = &held else { continue };
            if !sampler.take(h.step, end) {
                continue;
            }
            let th = *t.user_header();
            last = line(&mut csv, path, &h, &th, t.payload(), &mut per_fragment)?;
            frames += 1;
            if end {
                return Ok((frames, sampler.skipped(), last, true));
            }
            continue;
        }
        if h.flags & (FLAG_FRAME | FLAG_END_OF_RUN) == 0 {
            continue;
        }
        let t = loop {
            if topology.has_samples() {
                drop(held.take());
                held = topology.latest()?;
            }
            match &held {
                Some(t) if t.user_header().split_events >= h.split_events => break t,
                _ if stop.load(Ordering::Relaxed) => break 'run,
                _ => {
                    topology_writer.check(&streams.topology, || {
                        format!("the topology frame of step {}", h.step)
                    })?;
                    topology.wait(POLL)?
                }
            };
        };
        let (th, faces) = (*t.user_header(), t.payload());
        if th.split_events != h.split_events {
            bail!(
                "step {}: topology is at {} split events, the positions at {} (was the producer run with --sync-frames?)",
                h.step,
                th.split_events,
                h.split_events
            );
        }
        last = line(&mut csv, path, &h, &th, faces, &mut per_fragment)?;
        ack(h.step, 0)?;
        frames += 1;
        if end {
            return Ok((frames, 0, last, true));
        }
    }
    Ok((frames, live.map_or(0, |l| l.skipped()), last, false))
}

/// Writes (and flushes) the CSV line of one frame; returns its fragments and boundary faces.
fn line(
    csv: &mut impl Write,
    path: &Path,
    h: &common::payload::EvolutionHeader,
    th: &common::payload::TopologyHeader,
    faces: &[common::payload::BoundaryFace],
    per_fragment: &mut [u32],
) -> Result<(u64, u64)> {
    per_fragment.iter_mut().for_each(|c| *c = 0);
    let mut cracks = 0;
    for f in faces {
        cracks += u64::from(f.kind == face_kind::CRACK);
        if let Some(c) = per_fragment.get_mut(f.fragment.index()) {
            *c += 1;
        }
    }
    let largest = per_fragment.iter().max().copied().unwrap_or(0);
    writeln!(
        csv,
        "{},{},{},{},{cracks},{largest}",
        h.step,
        h.sim_time,
        th.fragment_count,
        faces.len()
    )
    .and_then(|()| csv.flush())
    .with_context(|| format!("writing {}", path.display()))?;
    Ok((u64::from(th.fragment_count), faces.len() as u64))
}
