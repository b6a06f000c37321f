//! Keeping the other rayon workers awake between parallel passes: concurrent control's periods,
//! and the parallel evaluations of many robots' laws.
//!
//! Concurrent control hands the next period's laws to another worker with `rayon::join` while
//! Rapier steps. An idle rayon worker falls asleep within microseconds, and waking it can cost
//! more than the work handed over (README, "Benchmarks", has the measurements). Between two
//! periods the worker is idle for only a few tens of microseconds, so [`KeepWarm`] gives it a task that polls the pool for work ([`rayon::yield_now`]: it runs
//! the laws the moment `join` offers them) until no period has started for [`SPIN`]. A busy
//! worker needs no waking, and the caller's `join` starts its own half at once.
//!
//! The task never runs on the stepping thread: if that thread picks it up while it waits inside
//! `join`, the task returns at once. Another thread may pick it up while it waits inside a `join`
//! of its own (several runs sharing one pool): that thread then polls, running whatever work the
//! pool offers, and returns to its own `join` only when the task ends. So a task ends after
//! [`LIFETIME`] at the latest and the next period starts a new one: steady stepping allocates one
//! small task per [`LIFETIME`], not per step.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::time::{Duration, Instant};

/// How long the kept-warm worker keeps polling after the last period started.
pub const SPIN: Duration = Duration::from_millis(2);

/// The longest one polling task runs (see the module doc).
pub const LIFETIME: Duration = Duration::from_millis(20);

struct Shared {
    /// How long the task polls after the last period started.
    spin_ns: u64,
    /// How long one task polls at most.
    lifetime_ns: u64,
    origin: Instant,
    /// Nanoseconds after `origin` at which the last period started.
    last_period_ns: AtomicU64,
    /// Whether a polling task is alive.
    running: AtomicBool,
    /// Cleared when the owner is dropped: the task stops at once.
    alive: AtomicBool,
    /// Rayon index of the thread that steps the plant.
    owner: AtomicUsize,
    /// Polling tasks spawned so far.
    spawned: AtomicUsize,
}

/// One plant's polling task (see the module doc).
pub struct KeepWarm {
    shared: Arc<Shared>,
}

impl Default for KeepWarm {
    fn default() -> Self {
        Self::with_times(SPIN, LIFETIME)
    }
}

impl KeepWarm {
    fn with_times(spin: Duration, lifetime: Duration) -> Self {
        Self {
            shared: Arc::new(Shared {
                spin_ns: spin.as_nanos() as u64,
                lifetime_ns: lifetime.as_nanos() as u64,
                origin: Instant::now(),
                last_period_ns: AtomicU64::new(0),
                running: AtomicBool::new(false),
                alive: AtomicBool::new(true),
                owner: AtomicUsize::new(usize::MAX),
                spawned: AtomicUsize::new(0),
            }),
        }
    }

    /// Call at the start of every period that will `join`: makes sure a worker other than the
    /// calling one is polling the pool. Does nothing outside a rayon pool or in a pool of one
    /// thread.
    pub fn period_starts(&self) {
        let Some(me) = rayon::current_thread_index() else {
            return;
        };
        if rayon::current_num_threads() < 2 {
            return;
        }
        let s = &self.shared;
        s.owner.store(me, Ordering::Relaxed);
        s.last_period_ns
            .store(s.origin.elapsed().as_nanos() as u64, Ordering::Relaxed);
        if !s.running.swap(true, Ordering::AcqRel) {
            s.spawned.fetch_add(1, Ordering::Relaxed);
            let s = Arc::clone(s);
            rayon::spawn(move || poll(&s));
        }
    }

    /// Whether a polling task is alive now.
    #[cfg(test)]
    fn is_polling(&self) -> bool {
        self.shared.running.load(Ordering::Acquire)
    }
}

impl Drop for KeepWarm {
    fn drop(&mut self) {
        self.shared.alive.store(false, Ordering::Release);
    }
}

fn poll(s: &Shared) {
    let started = s.origin.elapsed().as_nanos() as u64;
    let mut k = 0u32;
    while s.alive.load(Ordering::Acquire)
        && rayon::current_thread_index() != Some(s.owner.load(Ordering::Relaxed))
    {
        k = k.wrapping_add(1);
        // the clock every 64 rounds only
        if k.is_multiple_of(64) {
            let now = s.origin.elapsed().as_nanos() as u64;
            if now.saturating_sub(s.last_period_ns.load(Ordering::Relaxed)) > s.spin_ns
                || now.saturating_sub(started) > s.lifetime_ns
            {
                break;
            }
        }
        if rayon::yield_now() != Some(rayon::Yield::Executed) {
            std::hint::spin_loop();
        }
    }
    s.running.store(false, Ordering::Release);
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pool(threads: usize) -> rayon::ThreadPool {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
    }

    #[test]
    fn one_task_polls_while_periods_start_and_stops_after_the_spin() {
        pool(2).install(|| {
            let spin = Duration::from_millis(300);
            let w = KeepWarm::with_times(spin, Duration::from_secs(60));
            for _ in 0..20 {
                w.period_starts();
                std::thread::sleep(spin / 30);
            }
            assert!(w.is_polling());
            let spawned = w.shared.spawned.load(Ordering::Relaxed);
            assert_eq!(
                spawned, 1,
                "the task stopped between periods and was spawned again"
            );
            let t = Instant::now();
            while w.is_polling() {
                assert!(
                    t.elapsed() < spin * 10,
                    "still polling {:?} after the last period",
                    t.elapsed()
                );
                std::thread::sleep(Duration::from_millis(1));
            }
            assert!(
                t.elapsed() + spin / 30 >= spin / 2,
                "stopped after {:?} only",
                t.elapsed()
            );
        });
    }

    #[test]
    fn a_task_ends_after_its_lifetime_and_the_next_period_starts_another() {
        pool(2).install(|| {
            let lifetime = Duration::from_millis(20);
            let w = KeepWarm::with_times(Duration::from_secs(60), lifetime);
            let t = Instant::now();
            while t.elapsed() < lifetime * 10 {
                w.period_starts();
                std::thread::sleep(Duration::from_millis(1));
            }
            let spawned = w.shared.spawned.load(Ordering::Relaxed);
            // ten lifetimes: about ten tasks (fewer if the machine stalled a task's start)
            assert!(
                (3..=30).contains(&spawned),
                "{spawned} tasks in ten lifetimes"
            );
        });
    }

    #[test]
    fn dropping_the_owner_stops_the_task() {
        pool(2).install(|| {
            // it would poll for a minute after this period; dropping its owner stops it now
            let w = KeepWarm::with_times(Duration::from_secs(60), Duration::from_secs(60));
            w.period_starts();
            let shared = Arc::clone(&w.shared);
            drop(w);
            let t = Instant::now();
            while shared.running.load(Ordering::Acquire) {
                assert!(
                    t.elapsed() < Duration::from_secs(5),
                    "still polling 5 s after its owner was dropped"
                );
                std::thread::sleep(Duration::from_millis(1));
            }
        });
    }

    #[test]
    fn no_task_in_a_pool_of_one_or_outside_any_pool() {
        let w = KeepWarm::default();
        w.period_starts();
        assert!(!w.is_polling());
        pool(1).install(|| {
            w.period_starts();
            assert!(!w.is_polling());
        });
    }

    #[test]
    fn the_polling_worker_still_takes_the_joined_half() {
        pool(2).install(|| {
            // a task that only spun would hold the other worker for a minute
            let w = KeepWarm::with_times(Duration::from_secs(60), Duration::from_secs(60));
            let me = rayon::current_thread_index();
            for round in 0..50 {
                w.period_starts();
                // this half waits (up to a generous 2 s) for the other half to start elsewhere:
                // a polling task that took no work would leave it to this thread, after
                let started = AtomicBool::new(false);
                let (_, other) = rayon::join(
                    || {
                        let t = Instant::now();
                        while !started.load(Ordering::Acquire) && t.elapsed().as_secs() < 2 {
                            std::hint::spin_loop();
                        }
                    },
                    || {
                        started.store(true, Ordering::Release);
                        rayon::current_thread_index()
                    },
                );
                assert_ne!(other, me, "round {round}: the other half ran on the caller");
            }
        });
    }
}
