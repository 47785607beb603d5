//! Wall time and minor page faults of a list rebuild and of the force pass after it, against
//! a plain force pass, on the peer protocol's state after 100 steps:
//! `cargo run --release --example rebuild_parts -- N THREADS ROUNDS [DIM]` (DIM 2: φ = 0.9,
//! DIM 3: φ = 0.7, the protocol's two cases).
mod common;

use common::{arg, minflt, peer_state};
use rayon::prelude::*;
use softjam_core::neighbour::cell_sort;
use softjam_core::VerletList;
use softjam_sim::System;
use std::time::Instant;

/// As the simulator permutes its arrays: a new one gathered, the old one dropped.
fn permute<T: Copy + Send + Sync>(v: &mut Vec<T>, order: &[u32]) {
    let out: Vec<T> = order.par_iter().map(|&o| v[o as usize]).collect();
    *v = out;
}

fn main() -> Result<(), common::Error> {
    let (n, threads, rounds) = (arg(1, 16384)?, arg(2, 2)?, arg(3, 200)?);
    match arg(4, 2)? {
        2 => peer_state::<2, _>(n, threads, 0.9, |sys| parts(sys, n, threads, rounds)),
        3 => peer_state::<3, _>(n, threads, 0.7, |sys| parts(sys, n, threads, rounds)),
        d => Err(format!("DIM is 2 or 3, not {d}").into()),
    }
}

fn parts<const D: usize>(
    mut sys: System<D>,
    n: usize,
    threads: usize,
    rounds: usize,
) -> Result<(), common::Error> {
    let mut t = [Vec::new(), Vec::new(), Vec::new()];
    let mut faults = [0u64; 3];
    for _ in 0..rounds {
        for (k, tk) in t.iter_mut().enumerate() {
            let f0 = minflt();
            let s = Instant::now();
            if k == 0 {
                sys.rebuild()?;
            } else {
                sys.compute_forces();
            }
            tk.push(s.elapsed().as_secs_f64() * 1e6);
            faults[k] += minflt() - f0;
        }
    }
    let med = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    println!("rebuilds in all: {}", sys.rebuilds());
    // The rebuild's pieces, on copies of the state (already in cell order, which changes
    // none of the work).
    let (pos, radii, bx) = (sys.positions().to_vec(), sys.radii().to_vec(), *sys.box_());
    let cutoff = VerletList::<D>::contact_cutoff(&radii, 0.3);
    let mut list = VerletList::<D>::new(0.3);
    let mut p = [Vec::new(), Vec::new(), Vec::new()];
    let (mut a, mut b, mut c, mut d) = (pos.clone(), pos.clone(), radii.clone(), radii.clone());
    let mut e: Vec<u32> = (0..n as u32).collect();
    for _ in 0..rounds {
        let s = Instant::now();
        let sort = cell_sort(&pos, &bx, cutoff);
        p[0].push(s.elapsed().as_secs_f64() * 1e6);
        let s = Instant::now();
        permute(&mut a, &sort.order);
        permute(&mut b, &sort.order);
        permute(&mut c, &sort.order);
        permute(&mut d, &sort.order);
        permute(&mut e, &sort.order);
        p[1].push(s.elapsed().as_secs_f64() * 1e6);
        let s = Instant::now();
        list.build_sorted(&pos, &radii, &bx, &sort)?;
        p[2].push(s.elapsed().as_secs_f64() * 1e6);
    }
    println!(
        "half pairs per particle: {:.2}",
        list.half_pairs() as f64 / n as f64
    );
    for (name, v) in ["cell sort", "five gathers", "list build"]
        .iter()
        .zip(p.iter_mut())
    {
        v.sort_by(f64::total_cmp);
        println!(
            "n {n} T {threads}: {name:<20} median {:8.1} us",
            v[v.len() / 2]
        );
    }
    let names = ["rebuild", "force pass after it", "plain force pass"];
    for (k, name) in names.iter().enumerate() {
        println!(
            "n {n} T {threads}: {name:<20} median {:8.1} us, {:6.1} minor faults each",
            med(&mut t[k]),
            faults[k] as f64 / rounds as f64
        );
    }
    Ok(())
}
