//! Per-step wall times of the peer protocol's fused step, split into steps with and without a
//! list rebuild: `cargo run --release --example step_times -- N THREADS STEPS`.
mod common;

use common::{after_warm_up, arg};
use std::time::Instant;

fn main() -> Result<(), common::Error> {
    let (n, threads, steps) = (arg(1, 16384)?, arg(2, 2)?, arg(3, 500)?);
    after_warm_up(n, threads, |mut sys| {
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
            "n {n} T {threads}: {:.1} us/step; plain {} steps median {:.1} us (sum {:.0}%), rebuild {} steps median {:.1} us (sum {:.0}%)",
            total / steps as f64, plain.len(), med(&mut plain), 100.0 * sp / total, with.len(), med(&mut with), 100.0 * sw / total
        );
        Ok(())
    })
}
