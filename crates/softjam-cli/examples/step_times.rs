//! Per-step wall times of the peer protocol's fused step, split into steps with and without a
//! list rebuild: `cargo run --release --example step_times -- N THREADS STEPS`.
use softjam_core::{box_length, species_radii, PeriodicBox};
use softjam_sim::init::uniform_positions;
use softjam_sim::System;
use std::time::Instant;

fn main() -> Result<(), Box<dyn std::error::Error + Send + Sync>> {
    let arg = |k: usize, d: usize| std::env::args().nth(k).map_or(Ok(d), |s| s.parse());
    let (n, threads, steps) = (arg(1, 16384)?, arg(2, 2)?, arg(3, 500)?);
    let radii = species_radii(n);
    let l = box_length(2, &radii, 0.9);
    let pos = uniform_positions::<2>(n, l, 0);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()?;
    pool.install(|| -> Result<(), Box<dyn std::error::Error + Send + Sync>> {
        let mut sys = System::new(PeriodicBox::<2>::new(l), &pos, &radii, 0.3)?;
        for _ in 0..100 {
            sys.forces_and_advance(0.05)?;
        }
        let (mut plain, mut with) = (Vec::new(), Vec::new());
        let t_all = Instant::now();
        for _ in 0..steps {
            let b = sys.rebuilds();
            let t = Instant::now();
            sys.forces_and_advance(0.05)?;
            let dt = t.elapsed().as_secs_f64() * 1e6;
            if sys.rebuilds() > b { with.push(dt) } else { plain.push(dt) }
        }
        let total = t_all.elapsed().as_secs_f64() * 1e6;
        let med = |v: &mut Vec<f64>| { v.sort_by(f64::total_cmp); if v.is_empty() { 0.0 } else { v[v.len() / 2] } };
        let (sp, sw): (f64, f64) = (plain.iter().sum(), with.iter().sum());
        println!(
            "n {n} T {threads}: {:.1} us/step; plain {} steps median {:.1} us (sum {:.0}%), rebuild {} steps median {:.1} us (sum {:.0}%)",
            total / steps as f64, plain.len(), med(&mut plain), 100.0 * sp / total, with.len(), med(&mut with), 100.0 * sw / total
        );
        Ok(())
    })
}
