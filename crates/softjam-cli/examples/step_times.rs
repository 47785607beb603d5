//! Per-step wall times of the peer protocol's fused step, split into steps with and without a
//! list rebuild: `cargo run --release --example step_times -- N THREADS STEPS [DIM]` (DIM 2:
//! φ = 0.9, DIM 3: φ = 0.7, the protocol's two cases).
mod common;

use common::{arg, minflt, peer_state};
use softjam_sim::System;
use std::time::Instant;

fn main() -> Result<(), common::Error> {
    let (n, threads, steps) = (arg(1, 16384)?, arg(2, 2)?, arg(3, 500)?);
    match arg(4, 2)? {
        2 => peer_state::<2, _>(n, threads, 0.9, |sys| timed(sys, n, threads, steps)),
        3 => peer_state::<3, _>(n, threads, 0.7, |sys| timed(sys, n, threads, steps)),
        d => Err(format!("DIM is 2 or 3, not {d}").into()),
    }
}

fn timed<const D: usize>(
    mut sys: System<D>,
    n: usize,
    threads: usize,
    steps: usize,
) -> Result<(), common::Error> {
    // Steps that kept the list as it was, steps whose list passed the displacement criterion
    // and was kept by the contact check, and steps that rebuilt it.
    const KINDS: [&str; 3] = ["plain", "kept", "rebuild"];
    let mut times: [Vec<f64>; 3] = Default::default();
    let mut faults = [0u64; 3];
    let t_all = Instant::now();
    for _ in 0..steps {
        let (b, k) = (sys.rebuilds(), sys.kept_past_skin());
        let f0 = minflt();
        let t = Instant::now();
        sys.forces_and_advance(0.05)?;
        let dt = t.elapsed().as_secs_f64() * 1e6;
        let kind = if sys.rebuilds() > b {
            2
        } else {
            usize::from(sys.kept_past_skin() > k)
        };
        faults[kind] += minflt() - f0;
        times[kind].push(dt);
    }
    let total = t_all.elapsed().as_secs_f64() * 1e6;
    let mut line = format!(
        "d {D} n {n} T {threads}: {:.1} us/step;",
        total / steps as f64
    );
    for (k, v) in times.iter_mut().enumerate() {
        v.sort_by(f64::total_cmp);
        let median = v.get(v.len() / 2).copied().unwrap_or(0.0);
        let sum: f64 = v.iter().sum();
        line += &format!(
            " {} {} steps median {:.1} us ({:.0}%, {:.1} faults each);",
            KINDS[k],
            v.len(),
            median,
            100.0 * sum / total,
            faults[k] as f64 / v.len().max(1) as f64
        );
    }
    println!("{}", line.trim_end_matches(';'));
    Ok(())
}
