//! Whether this machine's cores are being shared right now: a loop bound by the vector FMA
//! units and a loop bound by one FMA's latency, each on one thread alone and then on two
//! threads at once, in alternation: `cargo run --release --example machine_probe -- [ROUNDS]`.
//!
//! On a virtual machine whose cores' other hardware threads belong to other tenants, the
//! throughput-bound loop slows down whenever they are busy while the latency-bound one does
//! not (it leaves the units idle most cycles). softjam's pair pass and sweep are closer to the
//! first kind than a scalar code is, so a side-by-side timing taken while the first loop is
//! slow understates softjam against such a code.
//!
//! It also hands a cache line back and forth between two threads: on this project's VM the
//! two cores were at times near each other (45-65 ns one way) and at times far apart
//! (210-260 ns), for seconds to minutes at a stretch, and two threads of one process that
//! share data (softjam's step) are slower while they are far apart, where two processes are not.
use std::hint::black_box;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;

/// 32 independent chains: enough for two 4-wide FMA units with a 4-cycle latency.
fn throughput(iters: u64) -> f64 {
    let mut a = [1.0f64; 32];
    for (k, x) in a.iter_mut().enumerate() {
        *x += k as f64 * 1e-9;
    }
    let (m, c) = (black_box(0.999_999_9), black_box(1e-7));
    let t = Instant::now();
    for _ in 0..iters {
        for x in a.iter_mut() {
            *x = x.mul_add(m, c);
        }
        black_box(&mut a);
    }
    black_box(a);
    (32 * iters) as f64 / t.elapsed().as_secs_f64()
}

/// One chain: each FMA waits for the one before.
fn latency(iters: u64) -> f64 {
    let (mut a, m, c) = (black_box(1.0f64), black_box(0.999_999_9), black_box(1e-7));
    let t = Instant::now();
    for _ in 0..iters {
        a = a.mul_add(m, c);
    }
    black_box(a);
    iters as f64 / t.elapsed().as_secs_f64()
}

/// Nanoseconds for one hand-over of a cache line between two threads: each waits for the
/// other's store, then answers (spinning without a pause, which would add its own latency).
fn handoff(rounds: u64) -> f64 {
    let flag = AtomicU64::new(0);
    let elapsed = std::thread::scope(|s| {
        s.spawn(|| {
            for i in 0..rounds {
                while flag.load(Ordering::Acquire) != 2 * i + 1 {}
                flag.store(2 * i + 2, Ordering::Release);
            }
        });
        let t = Instant::now();
        for i in 0..rounds {
            flag.store(2 * i + 1, Ordering::Release);
            while flag.load(Ordering::Acquire) != 2 * i + 2 {}
        }
        t.elapsed()
    });
    elapsed.as_secs_f64() * 1e9 / (2 * rounds) as f64
}

/// (rate alone, rates of two threads at once).
fn alone_and_paired(f: fn(u64) -> f64, iters: u64) -> (f64, [f64; 2]) {
    // Once unmeasured first: the core that has just been idle comes up to speed.
    f(iters / 4);
    let alone = f(iters);
    let paired = std::thread::scope(|s| {
        let other = s.spawn(|| f(iters));
        let mine = f(iters);
        [mine, other.join().expect("probe thread")]
    });
    (alone, paired)
}

fn main() -> Result<(), std::num::ParseIntError> {
    let rounds: usize = std::env::args().nth(1).map_or(Ok(3), |s| s.parse())?;
    println!("FMAs per second (1e9); 'each' is each thread of two running at once");
    for r in 0..rounds {
        let (ta, tp) = alone_and_paired(throughput, 40_000_000);
        let (la, lp) = alone_and_paired(latency, 300_000_000);
        let ns = handoff(200_000);
        println!(
            "round {r}: throughput-bound alone {:.2}, each {:.2} {:.2} ({:.2}x alone together); \
             latency-bound alone {:.3}, each {:.3} {:.3} ({:.2}x); line between the threads {ns:.0} ns",
            ta / 1e9,
            tp[0] / 1e9,
            tp[1] / 1e9,
            (tp[0] + tp[1]) / ta,
            la / 1e9,
            lp[0] / 1e9,
            lp[1] / 1e9,
            (lp[0] + lp[1]) / la,
        );
    }
    Ok(())
}
