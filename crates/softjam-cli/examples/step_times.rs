//! Per-step wall times of the peer protocol's fused step, split into steps with and without a
//! list rebuild: `cargo run --release --example step_times -- N THREADS STEPS [DIM]` (DIM 2:
//! φ = 0.9, DIM 3: φ = 0.7, the protocol's two cases).
mod common;

use common::{arg, peer_state};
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
    let (mut plain, mut with) = (Vec::new(), Vec::new());
    let t_all = Instant::now();
    for _ in 0..steps {
        let b = sys.rebuilds();
        let t = Instant::now();
        sys.forces_and_advance(0.05)?;
        let dt = t.elapsed().as_secs_f64() * 1e6;
        if sys.rebuilds() > b {
            with.push(dt)
        } else {
            plain.push(dt)
        }
    }
    let total = t_all.elapsed().as_secs_f64() * 1e6;
    let med = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        if v.is_empty() {
            0.0
        } else {
            v[v.len() / 2]
        }
    };
    let (sp, sw): (f64, f64) = (plain.iter().sum(), with.iter().sum());
    println!(
        "d {D} n {n} T {threads}: {:.1} us/step; plain {} steps median {:.1} us (sum {:.0}%), rebuild {} steps median {:.1} us (sum {:.0}%)",
        total / steps as f64, plain.len(), med(&mut plain), 100.0 * sp / total, with.len(), med(&mut with), 100.0 * sw / total
    );
    Ok(())
}
