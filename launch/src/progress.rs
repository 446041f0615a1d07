//! Progress of a run while it goes: simulated time of the total, the physics' steps/s and
//! real-time factor, fragments, and the time left.
//!
//! The launcher reads the headers of the run's own streams, as any reader of the contract may: the
//! evolution functions' step and simulated time, and the topology frames' fragment count. Both are
//! latest-value streams, so reading them never slows a node. On a terminal the figures show as a
//! progress bar (`indicatif`), and the nodes' lines scroll above it ([`say`]); otherwise a plain
//! line every [`PLAIN_PERIOD`].

use common::RunId;
use common::protocol::PaceMeter;
use common::stream::{EvolutionStream, Reader, Stream, TopologyStream};
use indicatif::{ProgressBar, ProgressStyle};
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// How often a plain progress line is printed when stderr is not a terminal.
pub const PLAIN_PERIOD: Duration = Duration::from_secs(3);
/// How often the figures are read and the bar redrawn.
const TICK: Duration = Duration::from_millis(100);

/// The bar on the terminal while a run goes, so that lines printed meanwhile go above it.
static BAR: Mutex<Option<ProgressBar>> = Mutex::new(None);

/// Prints one line on stderr: above the progress bar while one shows.
pub fn say(line: &str) {
    let bar = BAR.lock().ok().and_then(|b| b.clone());
    match bar {
        Some(bar) => bar.println(line),
        None => common::say!("{line}"),
    }
}

/// A `tracing` writer that prints each event with [`say`] (one event, one line).
#[derive(Debug, Default)]
pub struct LineWriter(Vec<u8>);

impl std::io::Write for LineWriter {
    fn write(&mut self, bytes: &[u8]) -> std::io::Result<usize> {
        self.0.extend_from_slice(bytes);
        Ok(bytes.len())
    }

    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

impl Drop for LineWriter {
    fn drop(&mut self) {
        if !self.0.is_empty() {
            say(String::from_utf8_lossy(&self.0).trim_end_matches('\n'));
        }
    }
}

/// Makes a [`LineWriter`] per event (for [`common::telemetry::init_with_writer`]).
pub fn line_writer() -> LineWriter {
    LineWriter::default()
}

/// How long the run is, in simulated seconds, when it is known.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Total {
    /// This many steps (the step length comes from the stream).
    Steps(u64),
    /// This many simulated seconds.
    Seconds(f64),
    /// Not known (a replay that loops).
    Unknown,
}

struct Watch {
    _node: iceoryx2::node::Node<iceoryx2::prelude::ipc::Service>,
    _evolution: Stream<EvolutionStream>,
    _topology: Stream<TopologyStream>,
    evolution: Reader<EvolutionStream>,
    topology: Reader<TopologyStream>,
}

/// What was seen last.
#[derive(Debug, Clone, Copy, Default)]
struct Seen {
    step: u64,
    sim_time: f64,
    fragments: Option<u32>,
}

/// The progress display of one run.
pub struct Progress {
    run: RunId,
    total: Total,
    watch: Option<Watch>,
    bar: Option<ProgressBar>,
    meter: PaceMeter,
    seen: Option<Seen>,
    next_tick: Instant,
    next_plain: Instant,
}

impl std::fmt::Debug for Progress {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Progress")
            .field("run", &self.run)
            .field("total", &self.total)
            .finish_non_exhaustive()
    }
}

impl Progress {
    /// The progress of `run`, drawn as a bar when `terminal`, else as plain lines.
    pub fn new(run: &RunId, total: Total, terminal: bool) -> Self {
        let bar = terminal.then(|| {
            let bar = ProgressBar::new(1000);
            let style = ProgressStyle::with_template("{bar:30.cyan/blue} {msg}")
                .unwrap_or_else(|_| ProgressStyle::default_bar());
            bar.set_style(style);
            bar.set_message("starting the nodes");
            if let Ok(mut b) = BAR.lock() {
                *b = Some(bar.clone());
            }
            bar
        });
        let now = Instant::now();
        Self {
            run: run.clone(),
            total,
            watch: None,
            bar,
            meter: PaceMeter::default(),
            seen: None,
            next_tick: now,
            next_plain: now + PLAIN_PERIOD,
        }
    }

    /// Reads the figures and redraws, at most every 100 ms; call it often.
    pub fn tick(&mut self) {
        let now = Instant::now();
        if now < self.next_tick {
            return;
        }
        self.next_tick = now + TICK;
        self.read(now);
        if let Some(line) = self.line() {
            if let Some(bar) = &self.bar {
                if let Some(fraction) = self.fraction() {
                    bar.set_position((fraction * 1000.0) as u64);
                }
                bar.set_message(line);
            } else if now >= self.next_plain {
                self.next_plain = now + PLAIN_PERIOD;
                common::say!("launch: {line}");
            }
        }
    }

    /// Removes the bar and lets go of the run's streams (before its shared memory is removed).
    pub fn finish(&mut self) {
        if let Some(bar) = self.bar.take() {
            bar.finish_and_clear();
        }
        if let Ok(mut b) = BAR.lock() {
            *b = None;
        }
        self.watch = None;
    }

    fn read(&mut self, now: Instant) {
        if self.watch.is_none() {
            self.watch = open(&self.run);
        }
        let Some(w) = &self.watch else {
            return;
        };
        if let Ok(Some(e)) = w.evolution.latest() {
            let h = *e.user_header();
            let seen = self.seen.get_or_insert_with(Seen::default);
            seen.step = h.step;
            seen.sim_time = h.sim_time;
            self.meter.sample(h.step, h.sim_time, now);
        }
        if let Ok(Some(t)) = w.topology.latest() {
            let fragments = t.user_header().fragment_count;
            self.seen.get_or_insert_with(Seen::default).fragments = Some(fragments);
        }
    }

    /// Simulated seconds of the whole run, when known.
    fn total_seconds(&self) -> Option<f64> {
        match self.total {
            Total::Seconds(s) => Some(s),
            Total::Steps(n) => {
                let seen = self.seen?;
                (seen.step > 0).then(|| n as f64 * seen.sim_time / seen.step as f64)
            }
            Total::Unknown => None,
        }
    }

    fn fraction(&self) -> Option<f64> {
        let total = self.total_seconds()?;
        let seen = self.seen?;
        (total > 0.0).then(|| (seen.sim_time / total).clamp(0.0, 1.0))
    }

    /// The figures as one line, once the physics has published.
    fn line(&self) -> Option<String> {
        let seen = self.seen?;
        let mut parts = vec![match self.total_seconds() {
            Some(total) => format!(
                "t = {:.2} s of {total:.2} ({:.0} %)",
                seen.sim_time,
                100.0 * seen.sim_time / total.max(f64::MIN_POSITIVE)
            ),
            None => format!("t = {:.2} s", seen.sim_time),
        }];
        let pace = self.meter.pace();
        if let Some(p) = pace {
            parts.push(format!(
                "{:.0} steps/s, real-time factor {:.2}",
                p.steps_per_s, p.realtime_factor
            ));
        }
        if let Some(f) = seen.fragments {
            parts.push(format!("{f} fragment{}", if f == 1 { "" } else { "s" }));
        }
        if let (Some(total), Some(p)) = (self.total_seconds(), pace)
            && p.realtime_factor > 0.0
        {
            let left = ((total - seen.sim_time).max(0.0) / p.realtime_factor).round();
            parts.push(format!("ETA {left:.0} s"));
        }
        Some(parts.join(", "))
    }
}

impl Drop for Progress {
    fn drop(&mut self) {
        self.finish();
    }
}

/// The run's evolution and topology streams, once the physics (or replay) has made them.
fn open(run: &RunId) -> Option<Watch> {
    let names = run.alive_nodes().ok()?;
    if !names.iter().any(|n| n == "physics" || n == "replay") {
        return None;
    }
    let node = run.node("progress").ok()?;
    let evolution_stream = Stream::<EvolutionStream>::open(&node, run).ok()?;
    let topology_stream = Stream::<TopologyStream>::open(&node, run).ok()?;
    let evolution = evolution_stream.reader().ok()?;
    let topology = topology_stream.reader().ok()?;
    Some(Watch {
        _node: node,
        _evolution: evolution_stream,
        _topology: topology_stream,
        evolution,
        topology,
    })
}
