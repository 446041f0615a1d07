//! A tiny persistent worker pool for the step's parallel phases.
//!
//! [`Pool::run`] calls `job(part)` for every `part in 0..parts()`, part 0 on the calling thread and
//! the others on the pool's threads, and returns when all are done. Workers spin briefly between
//! jobs (the phases of one step follow each other closely) and then park, so an idle pool costs no
//! CPU (other nodes of the pipeline share the cores). Nothing is allocated per job.
//!
//! Determinism does not depend on the pool: callers split work into fixed parts whose results do
//! not depend on which thread computes them.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::thread::{JoinHandle, Thread};
use std::time::{Duration, Instant};

type Job = dyn Fn(usize) + Sync + 'static;

/// A raw pointer to the current job. Only dereferenced between the epoch bump that published it
/// and the `pending` count reaching zero, while [`Pool::run`] keeps the job alive.
#[derive(Clone, Copy)]
struct JobPtr(*const Job);
// SAFETY: the pointee is `Sync` and outlives every use (see `Pool::run`).
unsafe impl Send for JobPtr {}
// SAFETY: as above.
unsafe impl Sync for JobPtr {}

struct Shared {
    /// A worker's part panicked (the caller re-raises it).
    panicked: AtomicBool,
    epoch: AtomicU64,
    pending: AtomicUsize,
    quit: AtomicBool,
    job: std::sync::Mutex<Option<JobPtr>>,
}

/// The pool: `parts() − 1` worker threads plus the caller.
pub(crate) struct Pool {
    shared: Arc<Shared>,
    threads: Vec<(JoinHandle<()>, Thread)>,
}

impl std::fmt::Debug for Pool {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Pool")
            .field("parts", &self.parts())
            .finish()
    }
}

/// How long a worker spins for the next job before parking.
const SPIN: Duration = Duration::from_micros(100);

impl Pool {
    /// A pool running jobs in `parts` parts (≥ 1; 1 means no threads at all).
    pub(crate) fn new(parts: usize) -> Self {
        let shared = Arc::new(Shared {
            panicked: AtomicBool::new(false),
            epoch: AtomicU64::new(0),
            pending: AtomicUsize::new(0),
            quit: AtomicBool::new(false),
            job: std::sync::Mutex::new(None),
        });
        let mut threads = Vec::new();
        for part in 1..parts.max(1) {
            let sh = Arc::clone(&shared);
            let spawned = std::thread::Builder::new()
                .name(format!("physics-{part}"))
                .spawn(move || worker(&sh, part));
            match spawned {
                Ok(h) => {
                    let t = h.thread().clone();
                    threads.push((h, t));
                }
                // Fewer threads only means less parallelism; parts stay the same (see `run`).
                Err(e) => tracing::warn!(error = %e, "cannot spawn a physics worker thread"),
            }
        }
        Self { shared, threads }
    }

    /// Number of parts a job is split into.
    pub(crate) fn parts(&self) -> usize {
        self.threads.len() + 1
    }

    /// Runs `job(part)` for every part and waits for all of them.
    pub(crate) fn run(&self, job: &(dyn Fn(usize) + Sync)) {
        if self.threads.is_empty() {
            job(0);
            return;
        }
        // SAFETY (lifetime erasure): workers only call the job between the epoch bump below and
        // their `pending` decrement, and this function does not return before `pending` is zero,
        // so `job` outlives every call.
        let ptr: *const (dyn Fn(usize) + Sync) = job;
        // SAFETY: see above; only the lifetime of the trait object changes.
        let ptr: *const Job =
            unsafe { std::mem::transmute::<*const (dyn Fn(usize) + Sync), *const Job>(ptr) };
        *self.shared.job.lock().unwrap_or_else(|p| p.into_inner()) = Some(JobPtr(ptr));
        self.shared
            .pending
            .store(self.threads.len(), Ordering::Release);
        self.shared.epoch.fetch_add(1, Ordering::AcqRel);
        for (_, t) in &self.threads {
            t.unpark();
        }
        job(0);
        let started = Instant::now();
        while self.shared.pending.load(Ordering::Acquire) != 0 {
            if started.elapsed() < SPIN {
                std::hint::spin_loop();
            } else {
                std::thread::yield_now();
            }
        }
        assert!(
            !self.shared.panicked.load(Ordering::Acquire),
            "a physics worker thread panicked"
        );
    }
}

fn worker(sh: &Shared, part: usize) {
    let mut seen = 0u64;
    loop {
        let started = Instant::now();
        loop {
            if sh.quit.load(Ordering::Acquire) {
                return;
            }
            if sh.epoch.load(Ordering::Acquire) != seen {
                break;
            }
            if started.elapsed() < SPIN {
                std::hint::spin_loop();
            } else {
                std::thread::park_timeout(Duration::from_millis(50));
            }
        }
        seen = sh.epoch.load(Ordering::Acquire);
        let job = *sh.job.lock().unwrap_or_else(|p| p.into_inner());
        if let Some(JobPtr(ptr)) = job {
            // SAFETY: `Pool::run` keeps the job alive until `pending` reaches zero (below).
            let job = unsafe { &*ptr };
            // A panicking part must still count as done, or the caller would wait forever.
            let run = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| job(part)));
            if run.is_err() {
                sh.panicked.store(true, Ordering::Release);
            }
        }
        sh.pending.fetch_sub(1, Ordering::AcqRel);
    }
}

impl Drop for Pool {
    fn drop(&mut self) {
        self.shared.quit.store(true, Ordering::Release);
        for (h, t) in self.threads.drain(..) {
            t.unpark();
            let _ = h.join();
        }
    }
}
