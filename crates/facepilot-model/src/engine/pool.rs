//! A tiny pool of spinning helper threads for splitting one frame's layers.
//!
//! A frame is ~80 layers of 10–200 µs each. Handing half a layer to a rayon worker that has
//! gone to sleep costs a futex wake of tens of µs on a 2-core VM (measured: two threads were
//! slower than one). These helpers spin between layers instead, and park only after a few
//! milliseconds without work (between frames), so a hand-off costs a cache line.
//!
//! Soundness: one job at a time (a lock, so clones of an engine sharing the pool take turns),
//! and [`SpinPool::run`] never returns, nor unwinds, before every helper is done with the
//! borrowed closure.

use std::cell::UnsafeCell;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// How long an idle helper spins before it parks.
const SPIN_FOR: Duration = Duration::from_millis(3);

type Job = *const (dyn Fn(usize) + Sync);

struct Shared {
    /// Bumped by the caller once per job.
    epoch: AtomicUsize,
    /// Helpers still running the current job.
    pending: AtomicUsize,
    /// The current job; written only while no helper can be reading it (see `run`).
    job: UnsafeCell<Option<Job>>,
    /// Helpers parked (or about to park).
    parked: AtomicUsize,
    stop: AtomicBool,
    panicked: AtomicBool,
}

// SAFETY: `job` is written by the caller only before publishing an epoch and after every
// helper has finished the previous one (`pending == 0`); helpers read it only in between.
unsafe impl Sync for Shared {}
// SAFETY: as above; the raw job pointer is only dereferenced under that protocol.
unsafe impl Send for Shared {}

/// `workers` spinning helpers; [`SpinPool::run`] runs a job on them and on the caller.
pub struct SpinPool {
    shared: Arc<Shared>,
    threads: Vec<JoinHandle<()>>,
    /// Held for the length of a job: the job slot is one.
    one_job: Mutex<()>,
}

impl std::fmt::Debug for SpinPool {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "SpinPool({} helpers)", self.threads.len())
    }
}

impl SpinPool {
    /// Starts `workers` helper threads (so `workers + 1` threads share each job).
    pub fn new(workers: usize) -> Self {
        let shared = Arc::new(Shared {
            epoch: AtomicUsize::new(0),
            pending: AtomicUsize::new(0),
            job: UnsafeCell::new(None),
            parked: AtomicUsize::new(0),
            stop: AtomicBool::new(false),
            panicked: AtomicBool::new(false),
        });
        let threads = (1..=workers)
            .map(|index| {
                let s = Arc::clone(&shared);
                std::thread::Builder::new()
                    .name(format!("facepilot-engine-{index}"))
                    .spawn(move || helper(&s, index))
                    .expect("spawning an engine helper thread")
            })
            .collect();
        Self { shared, threads, one_job: Mutex::new(()) }
    }

    /// Threads that share a job (helpers + the caller).
    pub fn width(&self) -> usize {
        self.threads.len() + 1
    }

    /// Runs `f(0)` here and `f(1..width)` on the helpers; returns when all are done. A panic
    /// in any share is raised here, once every share has finished.
    pub fn run<F: Fn(usize) + Sync>(&self, f: &F) {
        // A panic of an earlier job left the lock poisoned, not the pool: go on.
        let _turn = self.one_job.lock().unwrap_or_else(|e| e.into_inner());
        let s = &*self.shared;
        let job: &(dyn Fn(usize) + Sync) = f;
        // SAFETY: the pointer outlives every use: this function does not return before
        // `pending` is back to 0, i.e. before every helper has finished calling it.
        let job: Job = unsafe { std::mem::transmute::<&(dyn Fn(usize) + Sync), Job>(job) };
        // SAFETY: no helper reads `job` now: the previous job is finished (pending == 0).
        unsafe { *s.job.get() = Some(job) };
        s.pending.store(self.threads.len(), Ordering::SeqCst);
        s.epoch.fetch_add(1, Ordering::SeqCst);
        if s.parked.load(Ordering::SeqCst) > 0 {
            for t in &self.threads {
                t.thread().unpark();
            }
        }
        // The helpers borrow `f` until `pending` is 0: wait for them even if our share panics.
        let mine = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| f(0)));
        while s.pending.load(Ordering::Acquire) > 0 {
            std::hint::spin_loop();
        }
        if let Err(panic) = mine {
            s.panicked.store(false, Ordering::Relaxed);
            std::panic::resume_unwind(panic);
        }
        assert!(!s.panicked.swap(false, Ordering::Relaxed), "an engine helper thread panicked");
    }
}

fn helper(s: &Shared, index: usize) {
    let mut seen = 0;
    loop {
        let mut idle_since = Instant::now();
        let mut spins = 0u32;
        loop {
            if s.stop.load(Ordering::Acquire) {
                return;
            }
            let e = s.epoch.load(Ordering::SeqCst);
            if e != seen {
                seen = e;
                break;
            }
            spins += 1;
            if spins.is_multiple_of(1024) && idle_since.elapsed() > SPIN_FOR {
                s.parked.fetch_add(1, Ordering::SeqCst);
                if s.epoch.load(Ordering::SeqCst) == seen && !s.stop.load(Ordering::SeqCst) {
                    std::thread::park_timeout(Duration::from_millis(50));
                }
                s.parked.fetch_sub(1, Ordering::SeqCst);
                idle_since = Instant::now();
            } else {
                std::hint::spin_loop();
            }
        }
        // SAFETY: the caller published this job before bumping the epoch and keeps it alive
        // until `pending` reaches 0.
        let job = unsafe { (*s.job.get()).expect("a published job") };
        let ok = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| unsafe { (*job)(index) }));
        if ok.is_err() {
            s.panicked.store(true, Ordering::Relaxed);
        }
        s.pending.fetch_sub(1, Ordering::Release);
    }
}

impl Drop for SpinPool {
    fn drop(&mut self) {
        self.shared.stop.store(true, Ordering::SeqCst);
        for t in self.threads.drain(..) {
            t.thread().unpark();
            let _ = t.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_index_runs_once_per_job() {
        let pool = SpinPool::new(2);
        let hits: Vec<AtomicUsize> = (0..3).map(|_| AtomicUsize::new(0)).collect();
        for _ in 0..1000 {
            pool.run(&|i| {
                hits[i].fetch_add(1, Ordering::Relaxed);
            });
        }
        std::thread::sleep(SPIN_FOR * 2); // let the helpers park, then wake them
        pool.run(&|i| {
            hits[i].fetch_add(1, Ordering::Relaxed);
        });
        assert!(hits.iter().all(|h| h.load(Ordering::Relaxed) == 1001));
    }

    #[test]
    fn a_panicking_share_unwinds_only_once_the_helpers_are_done_with_the_job() {
        let pool = SpinPool::new(2);
        let done = AtomicUsize::new(0);
        let caught = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            pool.run(&|i| {
                if i == 0 {
                    panic!("the caller's share fails");
                }
                std::thread::sleep(Duration::from_millis(30));
                done.fetch_add(1, Ordering::SeqCst);
            })
        }));
        assert!(caught.is_err());
        // Had `run` unwound at once, the helpers would still be in the job (and in `done`).
        assert_eq!(done.load(Ordering::SeqCst), 2);
        // A helper's panic is raised once, and the pool still works after both.
        let helper = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| pool.run(&|i| assert_ne!(i, 1))));
        assert!(helper.is_err());
        let hits = AtomicUsize::new(0);
        pool.run(&|_| {
            hits.fetch_add(1, Ordering::SeqCst);
        });
        assert_eq!(hits.load(Ordering::SeqCst), 3);
    }

    #[test]
    fn two_callers_sharing_a_pool_take_turns() {
        let pool = Arc::new(SpinPool::new(1));
        let callers: Vec<_> = (0..2)
            .map(|_| {
                let pool = Arc::clone(&pool);
                std::thread::spawn(move || {
                    let hits: Vec<AtomicUsize> = (0..2).map(|_| AtomicUsize::new(0)).collect();
                    for _ in 0..2000 {
                        pool.run(&|i| {
                            hits[i].fetch_add(1, Ordering::Relaxed);
                        });
                    }
                    hits.iter().map(|h| h.load(Ordering::Relaxed)).collect::<Vec<_>>()
                })
            })
            .collect();
        for c in callers {
            assert_eq!(c.join().unwrap(), [2000, 2000], "each caller's job ran once per index");
        }
    }
}
