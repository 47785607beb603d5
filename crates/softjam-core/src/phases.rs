//! One parallel region for work in phases: the phases of a step (the tile phases of the pair
//! pass, then the sweep over the particles) run on the threads of the pool without going back
//! to rayon between them. An item of phase p starts only once every item of phase p − 1 is
//! done, and a thread waiting for that spins (then yields), rather than sleeping: at N = 2^14 a
//! step is ~150 µs on two threads, and every parallel loop of its own paid a wake-up of the
//! other thread.
//!
//! Each thread has a share of every phase, the same contiguous stretch of items in each (the
//! items are in cell order, so a stretch is a slab of the box): it works through its own share
//! first and then takes what is left of the others', so a thread meets the same particles in
//! every phase and every step, in its own cache. Items are claimed from counters, so nothing
//! waits for a thread to join: a thread only ever waits for items already claimed, which the
//! threads that claimed them are working on. The caller alone finishes the work when the other
//! threads of the pool are busy elsewhere (a pipeline stepping two runs at once, say) and cannot
//! deadlock with them. Which thread works on which item does not change the results: each item
//! writes its own output (by index), and the callers add the outputs in index order.

use std::sync::atomic::{AtomicUsize, Ordering};

/// Runs `work(p, k)` for every item k < `items[p]` of every phase p, phase after phase, on the
/// threads of the current rayon pool; returns when all are done.
pub fn run_phases(items: &[usize], work: impl Fn(usize, usize) + Sync) {
    let total: usize = items.iter().sum();
    let helpers = rayon::current_num_threads()
        .saturating_sub(1)
        .min(total.saturating_sub(1));
    if helpers == 0 {
        for (p, &n) in items.iter().enumerate() {
            for k in 0..n {
                work(p, k);
            }
        }
        return;
    }
    let shares = helpers + 1;
    let team = Team {
        items,
        shares,
        next: (0..items.len() * shares)
            .map(|i| AtomicUsize::new(share_start(items[i / shares], i % shares, shares)))
            .collect(),
        done: items.iter().map(|_| AtomicUsize::new(0)).collect(),
        joined: AtomicUsize::new(1),
    };
    let (team, work) = (&team, &work);
    rayon::in_place_scope(|s| {
        for _ in 0..helpers {
            s.spawn(move |_| {
                let rank = team.joined.fetch_add(1, Ordering::Relaxed) % shares;
                team.work(rank, work);
            });
        }
        team.work(0, work);
    });
}

/// The first item of share r of n items cut into `shares`.
fn share_start(n: usize, r: usize, shares: usize) -> usize {
    n * r / shares
}

struct Team<'a> {
    items: &'a [usize],
    shares: usize,
    /// Per phase and share, the next item to claim in it.
    next: Vec<AtomicUsize>,
    /// Items finished, per phase.
    done: Vec<AtomicUsize>,
    /// Threads that have joined (the caller first).
    joined: AtomicUsize,
}

impl Team<'_> {
    fn work(&self, rank: usize, work: &(impl Fn(usize, usize) + Sync)) {
        for (p, &n) in self.items.iter().enumerate() {
            if p > 0 {
                self.wait_for(p - 1);
            }
            for k in 0..self.shares {
                let r = (rank + k) % self.shares;
                let end = share_start(n, r + 1, self.shares);
                let next = &self.next[p * self.shares + r];
                loop {
                    // Cheap test first: a late thread passes finished shares without writing.
                    if next.load(Ordering::Relaxed) >= end {
                        break;
                    }
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    if i >= end {
                        break;
                    }
                    work(p, i);
                    // Release: the item's writes (relaxed atomics among them) are seen by
                    // whoever sees the count.
                    self.done[p].fetch_add(1, Ordering::Release);
                }
            }
        }
    }

    /// Until every item of phase p is done (each phase waited for the one before it).
    fn wait_for(&self, p: usize) {
        let mut spins = 0u32;
        while self.done[p].load(Ordering::Acquire) < self.items[p] {
            if spins < 1 << 12 {
                std::hint::spin_loop();
                spins += 1;
            } else {
                // The item may be held by a thread that lost its core (to the recorder, or
                // another process): give the core up instead of burning it.
                std::thread::yield_now();
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::AtomicU64;

    /// Every item runs once, and no item of a phase starts before the phase before it is done,
    /// for one thread and several, and with the other threads of the pool busy elsewhere.
    #[test]
    fn phases_run_in_order_and_every_item_once() {
        let items = [3usize, 0, 7, 1, 12];
        for threads in [1, 2, 4] {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .expect("pool");
            pool.install(|| {
                let runs: Vec<Vec<AtomicU64>> = items
                    .iter()
                    .map(|&n| (0..n).map(|_| AtomicU64::new(0)).collect())
                    .collect();
                run_phases(&items, |p, k| {
                    for q in 0..p {
                        for r in &runs[q] {
                            assert_eq!(r.load(Ordering::Acquire), 1, "phase {q} unfinished");
                        }
                    }
                    std::thread::sleep(std::time::Duration::from_micros(50));
                    runs[p][k].fetch_add(1, Ordering::Release);
                });
                for r in runs.iter().flatten() {
                    assert_eq!(r.load(Ordering::Relaxed), 1);
                }
            });
        }
    }

    /// Two callers at once in a two-thread pool: each finishes on its own thread.
    #[test]
    fn two_callers_in_one_pool_both_finish() {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(2)
            .build()
            .expect("pool");
        let count = AtomicU64::new(0);
        pool.install(|| {
            rayon::join(
                || {
                    run_phases(&[50, 50], |_, _| {
                        count.fetch_add(1, Ordering::Relaxed);
                    })
                },
                || {
                    run_phases(&[50, 50], |_, _| {
                        count.fetch_add(1, Ordering::Relaxed);
                    })
                },
            )
        });
        assert_eq!(count.load(Ordering::Relaxed), 200);
    }
}
