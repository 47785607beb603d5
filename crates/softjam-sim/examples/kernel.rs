//! Times the parts of an Euler step (force pass, advance, one list rebuild) on the peer
//! protocol's state: `cargo run --release -p softjam-sim --example kernel -- [d] [n] [threads]`.
//! With FUSED_ONLY=1 it only runs 300 fused fixed steps, with BUILD_ONLY=1 300 list builds:
//! the loops to profile (perf, `valgrind --tool=callgrind`).
use softjam_core::{box_length, species_radii};
use softjam_sim::init::uniform_positions;
use softjam_sim::System;
use std::time::Instant;

fn main() {
    let args: Vec<usize> = std::env::args()
        .skip(1)
        .map(|a| a.parse().expect("integer"))
        .collect();
    let d = args.first().copied().unwrap_or(2);
    let n = args.get(1).copied().unwrap_or(1 << 14);
    let threads = args.get(2).copied().unwrap_or(1);
    // Inside the pool, as `softjam-sim run` and `bench` do: loops started from outside it
    // wait on a condition variable, which costs more than a small force pass.
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .expect("pool");
    pool.install(|| match d {
        2 => go::<2>(n, 0.9),
        _ => go::<3>(n, 0.7),
    });
}

fn go<const D: usize>(n: usize, phi: f64) {
    let radii = species_radii(n);
    let l = box_length(D, &radii, phi);
    let bx = softjam_core::PeriodicBox::<D>::new(l);
    let pos = uniform_positions::<D>(n, l, 0);
    let mut s = System::<D>::new(bx, &pos, &radii, 0.3).expect("system");
    if std::env::var("FUSED_ONLY").is_ok() {
        for _ in 0..300 {
            s.forces_and_advance(0.05).expect("step");
        }
        return;
    }
    if std::env::var("BUILD_ONLY").is_ok() {
        let mut vl = softjam_core::VerletList::<D>::new(0.3);
        for _ in 0..300 {
            vl.build(s.positions(), s.radii(), s.box_()).expect("build");
        }
        return;
    }
    for _ in 0..100 {
        s.compute_forces();
        s.advance(0.05, None).expect("advance");
    }
    let (mut tf, mut ta) = (0.0, 0.0);
    let b0 = s.rebuilds();
    let steps = 500;
    for _ in 0..steps {
        let t0 = Instant::now();
        s.compute_forces();
        let t1 = Instant::now();
        s.advance(0.05, None).expect("advance");
        let t2 = Instant::now();
        tf += (t1 - t0).as_secs_f64();
        ta += (t2 - t1).as_secs_f64();
    }
    let t0 = Instant::now();
    for _ in 0..20 {
        s.rebuild().expect("rebuild");
    }
    let tr = t0.elapsed().as_secs_f64() / 20.0;
    let cutoff = softjam_core::VerletList::<D>::contact_cutoff(s.radii(), 0.3);
    let t0 = Instant::now();
    for _ in 0..20 {
        std::hint::black_box(softjam_core::neighbour::cell_order(
            s.positions(),
            s.box_(),
            cutoff,
        ));
    }
    let tc = t0.elapsed().as_secs_f64() / 20.0;
    let mut vl = softjam_core::VerletList::<D>::new(0.3);
    let t0 = Instant::now();
    for _ in 0..20 {
        vl.build(s.positions(), s.radii(), s.box_()).expect("build");
    }
    let tb = t0.elapsed().as_secs_f64() / 20.0;
    println!(
        "cell_order {:.1} ns/particle, list build {:.1} ns/particle",
        tc / n as f64 * 1e9,
        tb / n as f64 * 1e9
    );
    println!(
        "one rebuild {:.1} ns/particle; contacts per particle {:.2}",
        tr / n as f64 * 1e9,
        s.sums().contacts as f64 / n as f64
    );
    let b1 = s.rebuilds();
    let t0 = Instant::now();
    for _ in 0..200 {
        s.advance(1e-12, None).expect("advance");
    }
    println!(
        "advance alone {:.1} ns/particle (rebuilds {})",
        t0.elapsed().as_secs_f64() / 200.0 / n as f64 * 1e9,
        s.rebuilds() - b1
    );
    let (st, nb) = full_list(&s);
    let mut f = vec![[0.0; D]; n];
    let t0 = Instant::now();
    let mut sums = (0.0, 0.0, 0.0, 0);
    for _ in 0..200 {
        sums = fused(s.positions(), s.radii(), &st, &nb, s.box_(), &mut f);
    }
    let tfu = t0.elapsed().as_secs_f64() / 200.0;
    let t0 = Instant::now();
    for _ in 0..200 {
        s.compute_forces();
    }
    let tcur = t0.elapsed().as_secs_f64() / 200.0;
    println!(
        "full list, each pair twice, scalar {:.1} ns/particle; softjam's force pass {:.1} ns/particle; E {:.15e} vs {:.15e}",
        tfu / n as f64 * 1e9,
        tcur / n as f64 * 1e9,
        sums.0 / n as f64,
        s.sums().energy / n as f64
    );
    let per = |x: f64| x / (steps as f64 * n as f64) * 1e9;
    println!(
        "d={D} n={n} pairs/particle(half)={:.2} force {:.1} ns/particle advance(+rebuild) {:.1} ns/particle rebuilds {} total {:.3e} particle-steps/s E/N {:.15e}",
        s.list().half_pairs() as f64 / n as f64,
        per(tf),
        per(ta),
        s.rebuilds() - b0,
        (steps * n) as f64 / (tf + ta),
        s.sums().energy / n as f64
    );
}

/// The alternative the force pass was measured against: a full list, each pair computed from
/// both sides, no pair buffer (slower here: the square roots and divisions double).
pub fn full_list<const D: usize>(s: &System<D>) -> (Vec<u32>, Vec<u32>) {
    let n = s.len();
    let mut start = vec![0u32; n + 1];
    let mut nb = Vec::new();
    for i in 0..n {
        let mut row: Vec<u32> = s.list().neighbours(i).collect();
        row.sort_unstable();
        nb.extend(row);
        start[i + 1] = nb.len() as u32;
    }
    (start, nb)
}

pub fn fused<const D: usize>(
    pos: &[[f64; D]],
    radii: &[f64],
    start: &[u32],
    nb: &[u32],
    bx: &softjam_core::PeriodicBox<D>,
    forces: &mut [[f64; D]],
) -> (f64, f64, f64, u64) {
    use rayon::prelude::*;
    const CH: usize = 1024;
    let parts: Vec<(f64, f64, f64, u64)> = forces
        .par_chunks_mut(CH)
        .enumerate()
        .map(|(c, out)| {
            let (mut e, mut f2s, mut f2m, mut z) = (0.0, 0.0, 0.0f64, 0u64);
            for (k, fo) in out.iter_mut().enumerate() {
                let i = c * CH + k;
                let xi = pos[i];
                let ri = radii[i];
                let mut fi = [0.0; D];
                let mut ei = 0.0;
                for &j in &nb[start[i] as usize..start[i + 1] as usize] {
                    let j = j as usize;
                    let d = bx.delta(&xi, &pos[j]);
                    let r2 = softjam_core::dot(&d, &d);
                    let dd = ri + radii[j];
                    let r = r2.sqrt().max(1e-300);
                    let inv = 1.0 / (dd * r);
                    let sv = (1.0 - r2 * inv).max(0.0);
                    let f = 2.0 * sv * inv;
                    ei += sv * sv;
                    z += u64::from(sv > 0.0);
                    for a in 0..D {
                        fi[a] += f * d[a];
                    }
                }
                *fo = fi;
                e += ei;
                let f2 = softjam_core::dot(&fi, &fi);
                f2s += f2;
                f2m = f2m.max(f2);
            }
            (0.5 * e, f2s, f2m, z)
        })
        .collect();
    parts.iter().fold((0.0, 0.0, 0.0, 0), |a, p| {
        (a.0 + p.0, a.1 + p.1, a.2.max(p.2), a.3 + p.3)
    })
}
