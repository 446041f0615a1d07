//! A tiny persistent worker pool for the step's parallel phases.
//!
//! [`Pool::run`] calls `job(part)` for every `part in 0..parts`, on the calling thread and the
//! pool's threads, and returns when all are done. Parts are handed out one at a time, to whichever
//! thread is free first, and the caller waits for the parts, not for the threads: with more parts
//! than threads, a thread that loses its core to another process (the pipeline's other nodes share
//! the cores) holds up only the part it is in, and the others take the rest. Workers spin briefly
//! between jobs (the phases of one step follow each other closely) and then park, so an idle pool
//! costs no CPU. The caller, waiting for a part that another thread holds, spins as briefly and
//! then parks until that part is done: a part held up because its thread lost its core leaves the
//! caller's core to the process that took it (yielding in a loop instead kept the core busy: in the
//! crack-a trio, about 7 % of the physics' CPU went to `sched_yield` and the clock). Nothing is
//! allocated per job.
//!
//! Determinism does not depend on the pool: callers split work into fixed parts whose results do
//! not depend on which thread computes them.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::thread::{JoinHandle, Thread};
use std::time::{Duration, Instant};

type Job = dyn Fn(usize) + Sync + 'static;

/// A raw pointer to the current job and its part count. Only dereferenced by a thread counted in
/// [`Shared::active`] that read it from [`Shared::job`], while [`Pool::run`] keeps the job alive
/// (it clears the slot and waits for `active` to be zero before it returns).
#[derive(Clone, Copy)]
struct JobPtr(*const Job, usize);
// SAFETY: the pointee is `Sync` and outlives every use (see `Pool::run`).
unsafe impl Send for JobPtr {}
// SAFETY: as above.
unsafe impl Sync for JobPtr {}

struct Shared {
    /// A part panicked (the caller re-raises it).
    panicked: AtomicBool,
    /// Bumped for every job: wakes the workers.
    epoch: AtomicU64,
    /// The next part to hand out.
    next: AtomicUsize,
    /// Parts finished (a panicked one included).
    done: AtomicUsize,
    /// Workers that may hold the job pointer.
    active: AtomicUsize,
    quit: AtomicBool,
    job: std::sync::Mutex<Option<JobPtr>>,
    /// The caller of the running job is parked (or about to park) in [`wait_until`].
    waiting: AtomicBool,
    /// The thread of the running job's caller, woken by whoever makes its wait end.
    caller: std::sync::Mutex<Option<Thread>>,
}

/// The pool: `threads() − 1` worker threads plus the caller.
pub(crate) struct Pool {
    shared: Arc<Shared>,
    threads: Vec<(JoinHandle<()>, Thread)>,
}

impl std::fmt::Debug for Pool {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Pool")
            .field("threads", &self.threads())
            .finish()
    }
}

/// How long a thread spins (for the next job, or for the last parts) before it parks.
const SPIN: Duration = Duration::from_micros(100);

impl Pool {
    /// A pool running jobs on `threads` threads, the caller's included (≥ 1; 1 means no threads
    /// at all).
    pub(crate) fn new(threads: usize) -> Self {
        let shared = Arc::new(Shared {
            panicked: AtomicBool::new(false),
            epoch: AtomicU64::new(0),
            next: AtomicUsize::new(0),
            done: AtomicUsize::new(0),
            active: AtomicUsize::new(0),
            quit: AtomicBool::new(false),
            job: std::sync::Mutex::new(None),
            waiting: AtomicBool::new(false),
            caller: std::sync::Mutex::new(None),
        });
        let mut spawned_threads = Vec::new();
        for thread in 1..threads.max(1) {
            let sh = Arc::clone(&shared);
            let spawned = std::thread::Builder::new()
                .name(format!("physics-{thread}"))
                .spawn(move || worker(&sh));
            match spawned {
                Ok(h) => {
                    let t = h.thread().clone();
                    spawned_threads.push((h, t));
                }
                // Fewer threads only means less parallelism; parts stay the same.
                Err(e) => tracing::warn!(error = %e, "cannot spawn a physics worker thread"),
            }
        }
        Self {
            shared,
            threads: spawned_threads,
        }
    }

    /// Threads a job runs on, the caller's included.
    pub(crate) fn threads(&self) -> usize {
        self.threads.len() + 1
    }

    /// Runs `job(part)` for every `part in 0..parts` and waits for all of them.
    pub(crate) fn run(&self, parts: usize, job: &(dyn Fn(usize) + Sync)) {
        if self.threads.is_empty() || parts <= 1 {
            (0..parts).for_each(job);
            return;
        }
        let sh = &*self.shared;
        // SAFETY (lifetime erasure): a worker calls the job only while counted in `active`, after
        // reading it from `sh.job`; this function clears `sh.job` and waits for `active` to be
        // zero before it returns, also when a part panics, so `job` outlives every call.
        let ptr: *const (dyn Fn(usize) + Sync) = job;
        // SAFETY: see above; only the lifetime of the trait object changes.
        let ptr: *const Job =
            unsafe { std::mem::transmute::<*const (dyn Fn(usize) + Sync), *const Job>(ptr) };
        {
            let mut slot = sh.job.lock().unwrap_or_else(|p| p.into_inner());
            sh.next.store(0, Ordering::Relaxed);
            sh.done.store(0, Ordering::Relaxed);
            *slot = Some(JobPtr(ptr, parts));
            let mut caller = sh.caller.lock().unwrap_or_else(|p| p.into_inner());
            if caller.as_ref().map(Thread::id) != Some(std::thread::current().id()) {
                *caller = Some(std::thread::current());
            }
        }
        sh.epoch.fetch_add(1, Ordering::AcqRel);
        for (_, t) in &self.threads {
            t.unpark();
        }
        claim(sh, job, parts);
        wait_until(sh, || sh.done.load(Ordering::SeqCst) >= parts);
        // Late workers find no job; those that hold it are waited for.
        *sh.job.lock().unwrap_or_else(|p| p.into_inner()) = None;
        wait_until(sh, || sh.active.load(Ordering::SeqCst) == 0);
        assert!(
            !sh.panicked.swap(false, Ordering::AcqRel),
            "a part of the physics step panicked"
        );
    }
}

/// The caller's wait: spins for [`SPIN`], then parks until `ready()`. Whoever makes `ready()`
/// true calls [`wake`] after it: either it sees `waiting` and unparks the caller, or the caller's
/// check after setting `waiting` sees it ready (both sides are `SeqCst`). The timeout only bounds
/// the cost of a wake-up that would be missed by a mistake in that argument.
fn wait_until(sh: &Shared, ready: impl Fn() -> bool) {
    let started = Instant::now();
    while !ready() {
        if started.elapsed() < SPIN {
            std::hint::spin_loop();
            continue;
        }
        sh.waiting.store(true, Ordering::SeqCst);
        if ready() {
            break;
        }
        std::thread::park_timeout(Duration::from_millis(1));
    }
    sh.waiting.store(false, Ordering::SeqCst);
}

/// Unparks the caller if it waits (after a worker finished the last part, or left the job).
fn wake(sh: &Shared) {
    if sh.waiting.load(Ordering::SeqCst)
        && let Some(t) = &*sh.caller.lock().unwrap_or_else(|p| p.into_inner())
    {
        t.unpark();
    }
}

/// Runs parts of the current job until none is left. A panicking part counts as done (and is
/// reported), or the caller would wait forever.
fn claim(sh: &Shared, job: &(dyn Fn(usize) + Sync), parts: usize) {
    loop {
        let part = sh.next.fetch_add(1, Ordering::AcqRel);
        if part >= parts {
            return;
        }
        if std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| job(part))).is_err() {
            sh.panicked.store(true, Ordering::Release);
        }
        if sh.done.fetch_add(1, Ordering::SeqCst) + 1 == parts {
            wake(sh);
        }
    }
}

fn worker(sh: &Shared) {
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
        sh.active.fetch_add(1, Ordering::AcqRel);
        let job = *sh.job.lock().unwrap_or_else(|p| p.into_inner());
        if let Some(JobPtr(ptr, parts)) = job {
            // SAFETY: counted in `active` and read from the slot, so `Pool::run` keeps the job
            // alive until we leave (see there).
            claim(sh, unsafe { &*ptr }, parts);
        }
        if sh.active.fetch_sub(1, Ordering::SeqCst) == 1 {
            wake(sh);
        }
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_part_runs_once_whatever_the_threads() {
        for threads in [1, 2, 3] {
            let pool = Pool::new(threads);
            for parts in [0, 1, 2, 5, 17] {
                for _ in 0..50 {
                    let hits: Vec<AtomicUsize> = (0..parts).map(|_| AtomicUsize::new(0)).collect();
                    pool.run(parts, &|p| {
                        hits[p].fetch_add(1, Ordering::Relaxed);
                    });
                    assert!(
                        hits.iter().all(|h| h.load(Ordering::Relaxed) == 1),
                        "{threads} threads, {parts} parts"
                    );
                }
            }
        }
    }

    #[test]
    fn a_caller_that_parks_for_a_slow_part_is_woken() {
        // Parts far longer than the spin: the caller parks while a worker holds one.
        let pool = Pool::new(2);
        for round in 0..20 {
            let hits: Vec<AtomicUsize> = (0..3).map(|_| AtomicUsize::new(0)).collect();
            pool.run(3, &|p| {
                if p != 0 {
                    std::thread::sleep(Duration::from_millis(2));
                }
                hits[p].fetch_add(1, Ordering::Relaxed);
            });
            assert!(
                hits.iter().all(|h| h.load(Ordering::Relaxed) == 1),
                "round {round}"
            );
        }
    }

    #[test]
    fn a_panicking_part_is_reported_after_every_part_is_done() {
        let pool = Pool::new(2);
        let hits = AtomicUsize::new(0);
        let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            pool.run(6, &|p| {
                hits.fetch_add(1, Ordering::Relaxed);
                assert_ne!(p, 3, "part 3 fails");
            });
        }));
        assert!(r.is_err());
        assert_eq!(hits.load(Ordering::Relaxed), 6);
        // The pool still works.
        let n = AtomicUsize::new(0);
        pool.run(4, &|_| {
            n.fetch_add(1, Ordering::Relaxed);
        });
        assert_eq!(n.load(Ordering::Relaxed), 4);
    }
}
