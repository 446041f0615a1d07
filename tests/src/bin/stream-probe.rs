//! `stream-probe`: a fixture node for the cross-process tests and the IPC benchmark.
//!
//! `write` publishes `--count` samples of verifiable content on one stream of a run; `read` receives
//! them in another process and checks every byte, the order and, on the lossless split stream,
//! completeness. Each prints one JSON line of figures on stdout; any mismatch is an error (exit 1).
//! `bench-read` is the subscriber side of the `evolution_ipc` benchmark.

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand, ValueEnum};
use common::RunId;
use common::payload::FrameAck;
use common::stream::*;
use std::time::{Duration, Instant};
use testkit::Probe;

#[derive(Parser)]
#[command(about = "Writes or reads a stream of the contract with verifiable content")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Clone, Copy, ValueEnum)]
enum Which {
    Model,
    Evolution,
    Splits,
    Unions,
    Topology,
    FrameAcks,
}

#[derive(clap::Args)]
struct Common {
    /// Run id (the iceoryx2 domain and service names derive from it).
    #[arg(long)]
    run: String,
    /// Which stream.
    #[arg(long, value_enum)]
    stream: Which,
    /// Elements per sample.
    #[arg(long)]
    len: usize,
    /// Samples in the run.
    #[arg(long)]
    count: u64,
}

#[derive(Subcommand)]
enum Command {
    /// Publish `count` samples, then linger.
    Write {
        #[command(flatten)]
        common: Common,
        /// Wait until this many readers are attached before the first sample.
        #[arg(long, default_value_t = 0)]
        wait_readers: usize,
        /// Pause between samples, microseconds.
        #[arg(long, default_value_t = 0)]
        interval_us: u64,
        /// Keep the service alive this long after the last sample, calling `update_connections`.
        #[arg(long, default_value_t = 0)]
        linger_ms: u64,
        /// Claim this contract version instead of ours (tests of the version check).
        #[arg(long)]
        version: Option<u32>,
    },
    /// Receive samples until the end-of-run sample, checking every byte.
    Read {
        #[command(flatten)]
        common: Common,
        /// Sleep this long after each sample (a slow reader).
        #[arg(long, default_value_t = 0)]
        slow_ms: u64,
        /// Sleep this long once the writer is there, before the first receive: a reader attached
        /// but not yet connected (it connects at its first receive).
        #[arg(long, default_value_t = 0)]
        connect_delay_ms: u64,
        /// Give up after this long without the end-of-run sample.
        #[arg(long, default_value_t = 20_000)]
        timeout_ms: u64,
        /// Expect to receive nothing before the timeout (isolation tests).
        #[arg(long)]
        expect_none: bool,
    },
    /// Benchmark subscriber: time receive and a full read of each evolution frame, then acknowledge it.
    BenchRead {
        /// Run id.
        #[arg(long)]
        run: String,
        /// Frames to take.
        #[arg(long)]
        count: u64,
    },
}

fn main() {
    common::telemetry::init("stream-probe");
    if let Err(e) = run(Cli::parse()) {
        eprintln!("stream-probe: error: {e:#}");
        std::process::exit(1);
    }
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Write {
            common,
            wait_readers,
            interval_us,
            linger_ms,
            version,
        } => {
            let opts = WriteOpts {
                wait_readers,
                interval_us,
                linger_ms,
                version,
            };
            match common.stream {
                Which::Model => write::<ModelStream>(&common, &opts),
                Which::Evolution => write::<EvolutionStream>(&common, &opts),
                Which::Splits => write::<SplitStream>(&common, &opts),
                Which::Unions => write::<UnionsStream>(&common, &opts),
                Which::Topology => write::<TopologyStream>(&common, &opts),
                Which::FrameAcks => write::<FrameAckStream>(&common, &opts),
            }
        }
        Command::Read {
            common,
            slow_ms,
            connect_delay_ms,
            timeout_ms,
            expect_none,
        } => {
            let opts = ReadOpts {
                slow_ms,
                connect_delay_ms,
                timeout_ms,
                expect_none,
            };
            match common.stream {
                Which::Model => read::<ModelStream>(&common, &opts),
                Which::Evolution => read::<EvolutionStream>(&common, &opts),
                Which::Splits => read::<SplitStream>(&common, &opts),
                Which::Unions => read::<UnionsStream>(&common, &opts),
                Which::Topology => read::<TopologyStream>(&common, &opts),
                Which::FrameAcks => read::<FrameAckStream>(&common, &opts),
            }
        }
        Command::BenchRead { run, count } => bench_read(&run, count),
    }
}

struct WriteOpts {
    wait_readers: usize,
    interval_us: u64,
    linger_ms: u64,
    version: Option<u32>,
}

fn write<S: Probe>(c: &Common, o: &WriteOpts) -> Result<()> {
    let run = RunId::new(&c.run)?;
    let node = run.node("probe-writer")?;
    let stream = match o.version {
        Some(v) => Stream::<S>::open_as_version(&node, &run, v)?,
        None => Stream::<S>::open(&node, &run)?,
    };
    let writer = stream.writer(c.len)?;
    let deadline = Instant::now() + Duration::from_secs(20);
    while stream.reader_count() < o.wait_readers {
        if Instant::now() > deadline {
            bail!(
                "timed out waiting for {} reader(s) on {}",
                o.wait_readers,
                stream.service_name()
            );
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    let lossless = !S::QOS.safe_overflow;
    let (mut delivered, mut undelivered) = (0u64, 0u64);
    let started = Instant::now();
    for k in 0..c.count {
        let end = k + 1 == c.count;
        let header = S::header(k, c.len, end);
        let result = if lossless {
            // Stamp sequence numbers and wait for an attached reader to connect, as a producer
            // does (`SplitSender`).
            let first = k * c.len as u64;
            stream.send_lossless(|| {
                writer.send_with(header, c.len, |i| {
                    let mut e = S::element(k, i);
                    stamp_sequence::<S>(&mut e, first + i as u64);
                    e
                })
            })
        } else {
            writer.send_with(header, c.len, |i| S::element(k, i))
        };
        match result {
            Ok(0) => undelivered += 1,
            Ok(_) => delivered += 1,
            Err(StreamError::Undelivered { .. }) => undelivered += 1,
            Err(e) => return Err(e.into()),
        }
        writer.notify()?;
        if o.interval_us > 0 {
            std::thread::sleep(Duration::from_micros(o.interval_us));
        }
    }
    let wall = started.elapsed().as_secs_f64();
    let linger_end = Instant::now() + Duration::from_millis(o.linger_ms);
    while Instant::now() < linger_end {
        writer.update_connections()?;
        std::thread::sleep(Duration::from_millis(5));
    }
    println!(
        "{}",
        serde_json::json!({"sent": c.count, "delivered": delivered, "undelivered": undelivered, "wall_seconds": wall})
    );
    Ok(())
}

/// Writes `seq` into a split event (other streams have no per-element sequence).
fn stamp_sequence<S: Probe>(e: &mut S::Payload, seq: u64) {
    if let Some(ev) = (e as &mut dyn std::any::Any).downcast_mut::<common::payload::SplitEvent>() {
        ev.sequence = seq;
    }
}

fn sequence_of<S: Probe>(e: &S::Payload) -> Option<u64> {
    (e as &dyn std::any::Any)
        .downcast_ref::<common::payload::SplitEvent>()
        .map(|ev| ev.sequence)
}

struct ReadOpts {
    slow_ms: u64,
    connect_delay_ms: u64,
    timeout_ms: u64,
    expect_none: bool,
}

fn read<S: Probe>(c: &Common, o: &ReadOpts) -> Result<()> {
    let run = RunId::new(&c.run)?;
    let node = run.node("probe-reader")?;
    let stream = Stream::<S>::open(&node, &run)?;
    let reader = stream.reader()?;
    let lossless = !S::QOS.safe_overflow;
    let deadline = Instant::now() + Duration::from_millis(o.timeout_ms);
    let (mut received, mut bytes) = (0u64, 0u64);
    let mut last: Option<u64> = None;
    let mut next_sequence = 0u64;
    let mut ended = false;
    if o.connect_delay_ms > 0 {
        while stream.writer_count() == 0 {
            if Instant::now() > deadline {
                bail!("timed out after {} ms waiting for a writer", o.timeout_ms);
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        std::thread::sleep(Duration::from_millis(o.connect_delay_ms));
    }
    while !ended {
        if Instant::now() > deadline {
            if o.expect_none && received == 0 {
                println!("{}", serde_json::json!({"received": 0}));
                return Ok(());
            }
            bail!(
                "timed out after {} ms: {received} sample(s) received, last key {last:?}",
                o.timeout_ms
            );
        }
        let Some(sample) = reader.receive()? else {
            reader.wait(Duration::from_millis(10))?;
            continue;
        };
        let h = *sample.user_header();
        let k = S::key(&h);
        if lossless {
            if k != last.map_or(0, |l| l + 1) {
                bail!("lossless stream: sample {k} arrived after {last:?}");
            }
        } else if last.is_some_and(|l| k <= l) {
            bail!("sample {k} arrived after {last:?}: not increasing");
        }
        let payload = sample.payload();
        if payload.len() != c.len {
            bail!("sample {k}: {} elements, expected {}", payload.len(), c.len);
        }
        for (i, e) in payload.iter().enumerate() {
            if !S::same(e, &S::element(k, i)) {
                bail!("sample {k} element {i}: content differs from what was written");
            }
            if let Some(seq) = sequence_of::<S>(e) {
                if seq != next_sequence {
                    bail!("sample {k} element {i}: sequence {seq}, expected {next_sequence} (gap)");
                }
                next_sequence += 1;
            }
        }
        bytes += std::mem::size_of_val(payload) as u64;
        received += 1;
        last = Some(k);
        ended = S::is_end(&h);
        drop(sample);
        if o.slow_ms > 0 {
            std::thread::sleep(Duration::from_millis(o.slow_ms));
        }
    }
    if o.expect_none {
        bail!("expected no sample, received {received}");
    }
    if lossless && received != c.count {
        bail!("lossless stream: {received} samples, expected {}", c.count);
    }
    println!(
        "{}",
        serde_json::json!({"received": received, "last": last, "bytes_checked": bytes, "events": next_sequence})
    );
    Ok(())
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
}

fn bench_read(run: &str, count: u64) -> Result<()> {
    let run = RunId::new(run)?;
    let node = run.node("bench-reader")?;
    let evolution = Stream::<EvolutionStream>::open(&node, &run)?;
    let reader = evolution.reader()?;
    let acks = Stream::<FrameAckStream>::open(&node, &run)?;
    let ack = acks.writer(0)?;
    let (mut receive_us, mut read_us) = (Vec::new(), Vec::new());
    let mut checksum = 0f64;
    let deadline = Instant::now() + Duration::from_secs(120);
    while (receive_us.len() as u64) < count {
        if Instant::now() > deadline {
            bail!("bench reader timed out after {} frames", receive_us.len());
        }
        let t0 = Instant::now();
        let Some(sample) = reader.receive()? else {
            reader.wait(Duration::from_millis(50))?;
            continue;
        };
        let t1 = Instant::now();
        let mut sum = 0f32;
        for p in sample.payload() {
            sum += p.x + p.y + p.z;
        }
        checksum += f64::from(sum);
        let t2 = Instant::now();
        let step = sample.user_header().step;
        drop(sample);
        receive_us.push((t1 - t0).as_secs_f64() * 1e6);
        read_us.push((t2 - t1).as_secs_f64() * 1e6);
        let h = FrameAck {
            contract_version: common::CONTRACT_VERSION,
            flags: 0,
            step,
        };
        ack.send_slice(h, &[]).context("ack")?;
        ack.notify()?;
    }
    println!(
        "{}",
        serde_json::json!({
            "frames": receive_us.len(),
            "reader_receive_us_median": median(&mut receive_us),
            "reader_full_read_us_median": median(&mut read_us),
            "checksum": checksum,
        })
    );
    Ok(())
}
