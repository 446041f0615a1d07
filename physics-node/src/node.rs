//! The physics node's run loop: a [`World`] published through the `common` streams, following the run
//! protocol of ARCHITECTURE.md.
//!
//! Per step `s` (step 0 is the initial state): the split events dated `s` in batches of at most
//! [`SPLIT_BATCH_CAPACITY`](common::stream::SPLIT_BATCH_CAPACITY) (then one notification), then
//! the positions of step `s` with `split_events` = events sent so far. A frame step
//! (`s % steps_per_frame == 0`, or the last step) carries [`FLAG_FRAME`] on its positions and on
//! its last split batch (an empty one if the step had no events), notifies `evolution`,
//! refreshes the model's connections (late joiners get it from history) and is followed by a
//! `unions` snapshot; with `sync_frames = N` it then waits until N distinct frame consumers
//! acknowledged a step ≥ `s`. The last step carries [`FLAG_END_OF_RUN`], followed by an empty
//! split batch with [`FLAG_END_OF_RUN`].
//!
//! A split batch that no reader took ([`StreamError::Undelivered`] after the stream's bounded
//! back-pressure, or `Ok(0)`: nobody connected, after [`Stream::send_lossless`]'s bounded
//! retries) is counted in [`RunSummary::split_events_undelivered`] and warned about once; the run
//! goes on, because a late or restarted topology node resynchronises from the `unions` snapshot.
//! So the physics never blocks for longer than [`common::stream::SPLIT_SEND_TIMEOUT`] per batch,
//! and never loses an event silently.

use crate::world::World;
use common::payload::{
    CONTRACT_VERSION, EvolutionHeader, FLAG_END_OF_RUN, FLAG_FRAME, Position, SplitEvent,
    UnionsHeader,
};
use common::protocol::{FrameSync, FrameWaitError, SplitSender};
use common::run::RunId;
use common::stream::{
    EvolutionStream, FrameAckStream, ModelStream, Stream, StreamError, UnionsStream,
};
use std::mem::MaybeUninit;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// Options of a run.
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// Physics steps after the initial state (steps 0..=steps are published).
    pub steps: u64,
    /// Pace steps in wall time at this many simulated seconds per wall second (1 = real time,
    /// below 1 slow motion); `None`: as fast as possible.
    pub pace: Option<f64>,
    /// Frame consumers to wait for on each frame step (0: never wait).
    pub sync_frames: usize,
    /// How long to wait for them on one frame step.
    pub frame_timeout: Duration,
    /// BLAKE3 digest of the scenario file, for the model header.
    pub scenario_digest: [u8; 32],
}

/// Why a physics run stopped before its last step (wraps the run set-up's own [`common::run::RunError`]).
#[derive(Debug, thiserror::Error)]
pub enum PhysicsError {
    /// Setting up the run's iceoryx2 node failed.
    #[error(transparent)]
    Run(#[from] common::run::RunError),
    /// A stream failed.
    #[error(transparent)]
    Stream(#[from] StreamError),
    /// Frame consumers did not acknowledge a frame step in time.
    #[error(transparent)]
    FrameWait(#[from] FrameWaitError),
    /// The simulation blew up: a position became non-finite or absurdly far (unstable parameters).
    #[error(
        "the simulation diverged at step {step}: mass {mass} reached ({:e}, {:e}, {:e}) m; the \
         parameters are unstable for this model (lower the stiffness or damping, raise the mass, \
         or shorten the time step, to meet the coupled stability bound)",
        position[0], position[1], position[2]
    )]
    Diverged {
        /// The step whose positions diverged.
        step: u64,
        /// The first mass found beyond [`DIVERGED_COORDINATE`].
        mass: u64,
        /// Its position (as published, f32).
        position: [f32; 3],
    },
}

/// With `--realtime`, how far behind the wall clock the simulation may fall before the node warns
/// (once), seconds.
const BEHIND_CLOCK: f64 = 0.1;

/// A published coordinate beyond this many metres (or not finite) means the run has diverged:
/// checked on every frame step's sample (a read of the sample the consumers read anyway).
pub const DIVERGED_COORDINATE: f32 = 1.0e6;

/// The first mass of `positions` with a coordinate beyond [`DIVERGED_COORDINATE`] or not finite.
pub fn first_diverged(positions: &[Position]) -> Option<(usize, [f32; 3])> {
    // A branch-free scan (vectorised by the compiler) first: the usual answer is "none".
    let beyond = |p: &Position| {
        let c = [p.x, p.y, p.z];
        c.iter()
            .any(|v| !v.is_finite() || v.abs() > DIVERGED_COORDINATE)
    };
    let any = positions
        .chunks(64)
        .any(|c| c.iter().fold(false, |acc, p| acc | beyond(p)));
    if !any {
        return None;
    }
    positions
        .iter()
        .position(beyond)
        .map(|m| (m, [positions[m].x, positions[m].y, positions[m].z]))
}

/// What a run did (the `--summary` JSON).
#[derive(Debug, Clone, PartialEq)]
pub struct RunSummary {
    /// Physics steps done.
    pub steps: u64,
    /// Wall time of the stepping loop, seconds.
    pub wall_seconds: f64,
    /// Split events emitted.
    pub split_events: u64,
    /// Split events sent in batches that no reader took.
    pub split_events_undelivered: u64,
    /// Unions at the end.
    pub unions_final: u64,
    /// Active duplets at the end.
    pub active_duplets_final: u64,
    /// Kinetic energy at the end (of the state the last step integrated to), joules.
    pub kinetic_energy_final: f64,
    /// BLAKE3 (hex) of the last published positions (f32 x, y, z per mass, little-endian).
    pub positions_digest: String,
    /// BLAKE3 (hex) of every split event in order (see [`SplitsDigest`]).
    pub splits_digest: String,
    /// Whether the run stopped early on a termination signal.
    pub interrupted: bool,
    /// Simulated seconds per wall second, from state 0 to the last state (1 keeps the clock;
    /// below 1 the run is slower than real time, whether or not it ran with `--realtime`). With a
    /// pace, a state that was ready before its time counts from its time: a run that was never
    /// late gives exactly its rate (1 with `--realtime`).
    pub realtime_factor: f64,
    /// Wall seconds from state 0 to the last state, as [`RunSummary::realtime_factor`] counts
    /// them (with a pace, from state 0 to the last state's time, or to when it was ready if late).
    pub clock_seconds: f64,
    /// With `--realtime`: the most a state was late, ready after the wall clock's time for it,
    /// seconds (0 when it kept up, or without `--realtime`).
    pub max_lag_seconds: f64,
    /// CPU time of the stepping loop (every thread, user + system), seconds; 0 where unknown.
    pub cpu_seconds: f64,
    /// Wall seconds spent waiting for the frame consumers' acknowledgements (`sync_frames`;
    /// 0 without): the part of the run that the stages after the physics set.
    pub frame_wait_seconds: f64,
}

impl RunSummary {
    /// The summary as the JSON object written by `--summary`.
    pub fn to_json(&self) -> serde_json::Value {
        let sps = if self.wall_seconds > 0.0 {
            self.steps as f64 / self.wall_seconds
        } else {
            0.0
        };
        serde_json::json!({
            "steps": self.steps,
            "wall_seconds": self.wall_seconds,
            "steps_per_second": sps,
            "split_events": self.split_events,
            "split_events_undelivered": self.split_events_undelivered,
            "unions_final": self.unions_final,
            "active_duplets_final": self.active_duplets_final,
            "kinetic_energy_final": self.kinetic_energy_final,
            "positions_digest": self.positions_digest,
            "splits_digest": self.splits_digest,
            "interrupted": self.interrupted,
            "realtime_factor": self.realtime_factor,
            "clock_seconds": self.clock_seconds,
            "max_lag_seconds": self.max_lag_seconds,
            "cpu_seconds": self.cpu_seconds,
            "frame_wait_seconds": self.frame_wait_seconds,
            "cpu_ms_per_step": if self.steps > 0 { self.cpu_seconds * 1e3 / self.steps as f64 } else { 0.0 },
        })
    }
}

/// Running BLAKE3 over split events: each event's 64 bytes as laid out in memory (`#[repr(C)]`,
/// little-endian: sequence, step, union, mass_count, masses, parts).
#[derive(Debug, Default)]
pub struct SplitsDigest(blake3::Hasher);

impl SplitsDigest {
    /// Adds events in order.
    pub fn update(&mut self, events: &[SplitEvent]) {
        for e in events {
            let mut b = [0u8; 64];
            b[0..8].copy_from_slice(&e.sequence.to_le_bytes());
            b[8..16].copy_from_slice(&e.step.to_le_bytes());
            b[16..20].copy_from_slice(&e.union.0.to_le_bytes());
            b[20..24].copy_from_slice(&e.mass_count.to_le_bytes());
            for (i, m) in e.masses.iter().enumerate() {
                b[24 + 4 * i..28 + 4 * i].copy_from_slice(&m.0.to_le_bytes());
            }
            b[56..64].copy_from_slice(&e.parts);
            self.0.update(&b);
        }
    }

    /// The hex digest so far.
    pub fn hex(&self) -> String {
        self.0.finalize().to_hex().to_string()
    }
}

/// BLAKE3 (hex) of `world`'s current positions as they would be published: f32 x, y, z per mass,
/// little-endian.
pub fn positions_digest(world: &World) -> String {
    let positions: Vec<Position> = (0..world.mass_count())
        .map(|m| world.position_f32(m))
        .collect();
    digest_of_positions(&positions)
}

/// BLAKE3 (hex) of published positions: f32 x, y, z per mass, little-endian.
pub fn digest_of_positions(positions: &[Position]) -> String {
    let mut h = blake3::Hasher::new();
    let mut buf = Vec::with_capacity(positions.len() * 12);
    for p in positions {
        for c in p.to_array() {
            buf.extend_from_slice(&c.to_le_bytes());
        }
    }
    h.update(&buf);
    h.finalize().to_hex().to_string()
}

/// The written elements of a loaned sample.
///
/// # Safety
/// Every element of `s` is initialised.
unsafe fn assume_written(s: &mut [MaybeUninit<Position>]) -> &[Position] {
    // SAFETY: `MaybeUninit<T>` has `T`'s layout, and every element is initialised (the caller's
    // contract).
    unsafe { std::slice::from_raw_parts(s.as_ptr().cast::<Position>(), s.len()) }
}

/// Runs `world` for `opts.steps` steps on `run`'s streams. Stops early, at a step boundary, when
/// `stop` is set (still sending the end-of-run markers).
pub fn run(
    mut world: World,
    run: &RunId,
    opts: &RunOptions,
    stop: Arc<AtomicBool>,
) -> Result<RunSummary, PhysicsError> {
    let node = run.node("physics")?;
    let n = world.mass_count();
    let model = Stream::<ModelStream>::open(&node, run)?;
    let evolution = Stream::<EvolutionStream>::open(&node, run)?;
    let unions = Stream::<UnionsStream>::open(&node, run)?;
    let model_writer = model.writer(n)?;
    let evolution_writer = evolution.writer(n)?;
    let unions_writer = unions.writer(n)?;
    let mut split_sender = SplitSender::open(&node, run)?;
    let mut sync = if opts.sync_frames > 0 {
        let acks = Stream::<FrameAckStream>::open(&node, run)?;
        Some(FrameSync::new(&acks, opts.sync_frames)?)
    } else {
        None
    };
    model_writer.send_slice(
        world.model_header(opts.scenario_digest),
        &world.model_masses(),
    )?;
    model_writer.update_connections()?;
    tracing::info!(
        run = %run,
        masses = n,
        entities = world.entity_count(),
        duplets = world.duplet_count(),
        steps = opts.steps,
        "physics ready"
    );

    let spf = u64::from(world.steps_per_frame());
    let dt = world.time_step();
    let mut digest = SplitsDigest::default();
    let started = Instant::now();
    let cpu_started = common::summary::cpu_seconds();
    let mut s = 0u64;
    let mut interrupted = false;
    let mut final_positions = String::new();
    let (mut max_lag, mut warned_behind) = (0.0f64, false);
    let mut frame_wait = 0.0f64;
    // The run's clock starts when state 0 is ready. With a pace, state `s` goes out at the clock's
    // s·Δt / rate and never before: the step computes it ahead, then waits, so a live consumer
    // sees at wall time t the state of simulated time t · rate (sent as soon as it is ready when
    // it is late). `span`: from the clock's start to the last state's going out (when it was
    // ready, or when it was due if it was ready earlier).
    let mut origin: Option<Instant> = None;
    let mut span: f64;
    loop {
        let stopping = stop.load(Ordering::Relaxed);
        interrupted |= stopping && s < opts.steps;
        let last = s >= opts.steps || stopping;
        let frame = s.is_multiple_of(spf) || last;
        let mut flags = 0;
        if frame {
            flags |= FLAG_FRAME;
        }
        if last {
            flags |= FLAG_END_OF_RUN;
        }
        // The step writes the positions of step `s` straight into the sample (no copy), reads the
        // sensors there and integrates to s + 1; the events it returns are dated `s`.
        let mut sample = evolution_writer.loan(n)?;
        let events = world.step_publishing(sample.payload_mut());
        if frame {
            // SAFETY: `step_publishing` wrote every element.
            let written = unsafe { assume_written(sample.payload_mut()) };
            if let Some((mass, position)) = first_diverged(written) {
                // Neither this step's events nor its positions are sent: consumers keep the last
                // sound frame, and the run fails.
                tracing::error!(step = s, mass, "the simulation diverged");
                return Err(PhysicsError::Diverged {
                    step: s,
                    mass: mass as u64,
                    position,
                });
            }
            if last {
                final_positions = digest_of_positions(written);
            }
        }
        let ready = Instant::now();
        let at = (ready - *origin.get_or_insert(ready)).as_secs_f64();
        span = at;
        if let Some(rate) = opts.pace {
            let due = s as f64 * dt / rate;
            if due > at {
                std::thread::sleep(Duration::from_secs_f64(due - at));
                span = due;
            } else {
                let lag = at - due;
                max_lag = max_lag.max(lag);
                // Behind by more than a tenth of a second (five frames: more than start-up and
                // scheduling jitter): say so once, with the rate it keeps.
                if !warned_behind && lag > BEHIND_CLOCK {
                    warned_behind = true;
                    let factor = s as f64 * dt / at;
                    tracing::warn!(
                        step = s,
                        lag_seconds = lag,
                        realtime_factor = factor,
                        "the physics falls behind the wall clock: it simulates {factor:.2} s per second; the summary gives the run's real-time factor"
                    );
                }
            }
        }
        digest.update(events);
        split_sender.send(s, events, if frame { FLAG_FRAME } else { 0 })?;
        let c = world.counters();
        let header = EvolutionHeader {
            contract_version: CONTRACT_VERSION,
            mass_count: n as u32,
            step: s,
            sim_time: s as f64 * dt,
            split_events: c.split_events,
            flags,
            reserved: 0,
        };
        // SAFETY: `step_publishing` wrote every element.
        unsafe { sample.send(header) }?;
        if frame {
            evolution_writer.notify()?;
            model_writer.update_connections()?;
            let h = UnionsHeader {
                contract_version: CONTRACT_VERSION,
                mass_count: n as u32,
                step: s,
                split_events: c.split_events,
                flags: 0,
                reserved: 0,
            };
            unions_writer.send_slice(h, world.union_ids())?;
            unions_writer.notify()?;
            if let Some(sync) = sync.as_mut() {
                let mut keep_alive = || -> Result<(), StreamError> {
                    model_writer.update_connections()?;
                    evolution_writer.update_connections()?;
                    unions_writer.update_connections()?;
                    split_sender.writer().update_connections()
                };
                let waited = Instant::now();
                sync.wait(s, opts.frame_timeout, &stop, &mut keep_alive)?;
                frame_wait += waited.elapsed().as_secs_f64();
            }
        }
        if last {
            split_sender.send(s, &[], FLAG_END_OF_RUN)?;
            break;
        }
        s += 1;
    }
    let wall_seconds = started.elapsed().as_secs_f64();
    let c = world.counters();
    let summary = RunSummary {
        steps: s,
        wall_seconds,
        split_events: c.split_events,
        split_events_undelivered: split_sender.undelivered(),
        unions_final: c.unions,
        active_duplets_final: c.active_duplets,
        kinetic_energy_final: world.kinetic_energy(),
        positions_digest: final_positions,
        splits_digest: digest.hex(),
        interrupted,
        realtime_factor: if span > 0.0 {
            s as f64 * dt / span
        } else {
            0.0
        },
        clock_seconds: span,
        max_lag_seconds: max_lag,
        cpu_seconds: cpu_started
            .zip(common::summary::cpu_seconds())
            .map_or(0.0, |(a, b)| b - a),
        frame_wait_seconds: frame_wait,
    };
    tracing::info!(
        steps = summary.steps,
        split_events = summary.split_events,
        undelivered = summary.split_events_undelivered,
        wall_seconds,
        "physics done"
    );
    Ok(summary)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn first_diverged_finds_the_first_bad_coordinate() {
        let mut p = vec![Position::new(0.5, -0.25, 1.0); 300];
        assert_eq!(first_diverged(&p), None);
        p[299].y = -DIVERGED_COORDINATE;
        assert_eq!(first_diverged(&p), None, "the limit itself is still sound");
        p[200].z = f32::INFINITY;
        p[150].x = 2.0 * DIVERGED_COORDINATE;
        p[170].y = f32::NAN;
        assert_eq!(first_diverged(&p).map(|d| d.0), Some(150));
        p[150].x = 0.0;
        assert_eq!(first_diverged(&p).map(|d| d.0), Some(170));
        p[170].y = 0.0;
        assert_eq!(first_diverged(&p), Some((200, [0.5, -0.25, f32::INFINITY])));
    }
}
