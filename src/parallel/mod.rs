//! How a run's work is spread over the rayon pool, kept apart from what is computed.
//!
//! Two kinds of parallel work exist, and neither changes a bit of any result:
//!
//! * **many robots' laws in one evaluation** ([`for_each_robot`], from
//!   [`PARALLEL_MIN_ROBOTS`] robots up): each robot's arithmetic is the same sequence of
//!   operations whichever thread runs it, and nothing is reduced across robots;
//! * **concurrent control** on the physics plant ([`side_by_side`], from
//!   [`CONCURRENT_MIN_ROBOTS`] robots up): the next period's laws on a second worker while
//!   Rapier steps. What is computed (commands one period late) is the plant's model of
//!   concurrent control; this module only decides whether the two halves run at the same time.
//!
//! Whether a pass may split its work is an explicit [`Execution`] argument: the side half of a
//! [`side_by_side`] gets [`Execution::Serial`], so it neither splits work that the busy stepping
//! thread cannot take nor starts a [`KeepWarm`] task that the stepping thread could pick up
//! while it waits for that half. Between passes a [`KeepWarm`] task keeps the other worker
//! polling, since waking a sleeping one costs more than a pass (README, "Benchmarks", has the
//! measured costs and gains).

pub mod warm;

pub use warm::KeepWarm;

/// From this many robots up the per-robot laws are evaluated in parallel (when the pool has
/// more than one thread). Below it they run on the calling thread.
pub const PARALLEL_MIN_ROBOTS: usize = 1000;

/// Robots per parallel task (fewer tasks, less scheduling; enough of them to balance two cores).
pub const PARALLEL_CHUNK: usize = 64;

/// From this many robots up concurrent control computes the next commands on another worker;
/// below it, after the steps on the same thread (the same numbers; handing a few robots' laws
/// over costs more than it saves, README "Benchmarks").
pub const CONCURRENT_MIN_ROBOTS: usize = 16;

/// Whether a pass may split its work over the pool.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Execution {
    /// On the calling thread only: the side half of `side_by_side`.
    Serial,
    /// Over the pool when it has more than one thread and the pass is large enough.
    Pool,
}

impl Execution {
    /// Whether a pass over `n` items, parallel from `min` up, runs in parallel here.
    pub fn splits(self, n: usize, min: usize) -> bool {
        self == Self::Pool && n >= min && rayon::current_num_threads() > 1
    }
}

/// Runs `main` and `side` (the latter told [`Execution::Serial`]): at the same time with
/// `rayon::join` when `concurrently` and the pool has two threads or more (`warm` keeping the
/// other worker polling between calls), else one after the other. The results are the same.
pub fn side_by_side<A, B>(concurrently: bool, warm: &KeepWarm, main: A, side: B)
where
    A: FnOnce() + Send,
    B: FnOnce(Execution) + Send,
{
    if concurrently && rayon::current_num_threads() > 1 {
        warm.period_starts();
        rayon::join(main, || side(Execution::Serial));
    } else {
        main();
        side(Execution::Serial);
    }
}

/// Calls `work(i, output, rate)` for every item `i` in `items`, splitting the range in halves
/// (each half with its own part of `outs` and `rates`) and running the halves with
/// `rayon::join` down to `chunk` items; serial when `chunk` covers the whole range. Nothing is
/// allocated.
pub fn for_each_robot<O: Send, R: Send, F>(
    items: std::ops::Range<usize>,
    outs: &mut [O],
    rates: &mut [R],
    chunk: usize,
    work: &F,
) where
    F: Fn(usize, &mut O, &mut R) + Sync,
{
    let (lo, hi) = (items.start, items.end);
    if hi - lo <= chunk {
        for (k, (out, rate)) in outs.iter_mut().zip(rates.iter_mut()).enumerate() {
            work(lo + k, out, rate);
        }
        return;
    }
    let mid = lo + (hi - lo) / 2;
    let (cl, cr) = outs.split_at_mut(mid - lo);
    let (rl, rr) = rates.split_at_mut(mid - lo);
    rayon::join(
        || for_each_robot(lo..mid, cl, rl, chunk, work),
        || for_each_robot(mid..hi, cr, rr, chunk, work),
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_item_is_visited_once_with_its_own_slots() {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(2)
            .build()
            .expect("pool");
        pool.install(|| {
            for (n, chunk) in [(0, 1), (1, 1), (7, 2), (1000, 64), (1000, 1000)] {
                let mut outs = vec![usize::MAX; n];
                let mut rates = vec![0u32; n];
                for_each_robot(0..n, &mut outs, &mut rates, chunk, &|i, o, r| {
                    *o = i;
                    *r += 1;
                });
                assert!(outs.iter().enumerate().all(|(i, &o)| o == i), "n {n}");
                assert!(rates.iter().all(|&r| r == 1), "n {n}");
            }
        });
    }

    #[test]
    fn the_side_half_is_serial_and_both_halves_run() {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(2)
            .build()
            .expect("pool");
        let warm = KeepWarm::default();
        pool.install(|| {
            for concurrently in [false, true] {
                let (mut a, mut b) = (false, None);
                side_by_side(concurrently, &warm, || a = true, |e| b = Some(e));
                assert!(a);
                assert_eq!(b, Some(Execution::Serial));
            }
            assert!(Execution::Pool.splits(10, 10));
            assert!(!Execution::Pool.splits(9, 10));
            assert!(!Execution::Serial.splits(10, 10));
        });
    }
}
