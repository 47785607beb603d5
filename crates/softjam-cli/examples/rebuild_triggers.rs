//! What sets off each list rebuild of the peer protocol (Δt = 0.05, skin 0.3), from the end of
//! its warm-up: per rebuild, how far the particles had moved since the build before (the two
//! largest displacements, which the criterion adds up, the mean, and how many particles moved
//! more than half the skin or a third of it), and what the two largest would add up to among
//! neighbours only (the largest sum over the particles of a 3^d block of coarse cells, cells at
//! least 2·R_max + 2·max|d| wide, so that any two particles that can have come into contact are
//! in one block); and what a call of `VerletList::covers_contacts` (does any pair outside the
//! list touch?) costs, timed after every step without a rebuild, given the block record the
//! sweep keeps (worked out here outside the timing), with how often the simulator kept its
//! list past the criterion:
//! `cargo run --release --example rebuild_triggers -- N THREADS STEPS [DIM]` (DIM 2: φ = 0.9,
//! DIM 3: φ = 0.7).
mod common;

use common::{arg, peer_state};
use softjam_core::neighbour::block_tops;
use softjam_sim::System;
use std::time::Instant;

fn main() -> Result<(), common::Error> {
    let (n, threads, steps) = (arg(1, 16384)?, arg(2, 1)?, arg(3, 500)?);
    match arg(4, 2)? {
        2 => peer_state::<2, _>(n, threads, 0.9, |sys| triggers(sys, steps)),
        3 => peer_state::<3, _>(n, threads, 0.7, |sys| triggers(sys, steps)),
        d => Err(format!("DIM is 2 or 3, not {d}").into()),
    }
}

/// `x` into the two largest so far, largest first.
fn top2(t: &mut [f64; 2], x: f64) {
    if x > t[0] {
        t[1] = t[0];
        t[0] = x;
    } else if x > t[1] {
        t[1] = x;
    }
}

fn triggers<const D: usize>(mut sys: System<D>, steps: usize) -> Result<(), common::Error> {
    let skin = sys.list().skin();
    let l = sys.box_().side();
    let r_max = sys.radii().iter().cloned().fold(0.0, f64::max);
    let n = sys.len();
    // Positions in identity order (frames are), at the last rebuild seen.
    let mut build: Option<Vec<[f64; D]>> = None;
    let mut ratios = Vec::new();
    let (mut check_us, mut covered) = (Vec::new(), 0);
    println!("step  top-two sum  among neighbours  mean |d|  > skin/2  > skin/3");
    for s in 0..steps {
        let before = sys.rebuilds();
        sys.forces_and_advance(0.05)?;
        if sys.rebuilds() == before {
            let list = sys.list();
            let tops = block_tops(sys.positions(), list.build_positions(), sys.box_());
            let t = Instant::now();
            let c = list.covers_contacts(sys.positions(), sys.radii(), sys.box_(), 0.0, &tops);
            check_us.push(t.elapsed().as_secs_f64() * 1e6);
            covered += usize::from(c);
            continue;
        }
        // A rebuild re-sorts the particles but does not move them: these are the positions
        // that set it off.
        let now = sys.frame(s as u64, 0.0).positions;
        if let Some(b) = &build {
            let d: Vec<f64> = now
                .iter()
                .zip(b)
                .map(|(x, x0)| {
                    let mut r2 = 0.0;
                    for k in 0..D {
                        let mut e = x[k] - x0[k];
                        e -= l * (e / l).round();
                        r2 += e * e;
                    }
                    r2.sqrt()
                })
                .collect();
            let mut all = [0.0; 2];
            d.iter().for_each(|&x| top2(&mut all, x));
            let nc = ((l / (2.0 * r_max + 2.0 * all[0])).floor() as usize).max(3);
            let w = l / nc as f64;
            let cell_of = |x: &[f64; D]| {
                (0..D).rev().fold(0, |c, k| {
                    c * nc + ((x[k].rem_euclid(l) / w) as usize).min(nc - 1)
                })
            };
            let mut cells = vec![[0.0f64; 2]; nc.pow(D as u32)];
            for (x0, &x) in b.iter().zip(&d) {
                top2(&mut cells[cell_of(x0)], x);
            }
            let mut local = 0.0f64;
            for c in 0..cells.len() {
                let mut t = [0.0; 2];
                for o in 0..3usize.pow(D as u32) {
                    let (mut id, mut rest, mut cc, mut stride) = (0, o, c, 1);
                    for _ in 0..D {
                        let k = (cc % nc + nc + rest % 3 - 1) % nc;
                        id += k * stride;
                        (cc, rest, stride) = (cc / nc, rest / 3, stride * nc);
                    }
                    top2(&mut t, cells[id][0]);
                    top2(&mut t, cells[id][1]);
                }
                local = local.max(t[0] + t[1]);
            }
            let beyond = |f: f64| d.iter().filter(|&&x| x > f * skin).count();
            println!(
                "{s:4}  {:11.4}  {local:16.4}  {:8.4}  {:8}  {:8}",
                all[0] + all[1],
                d.iter().sum::<f64>() / n as f64,
                beyond(0.5),
                beyond(1.0 / 3.0)
            );
            ratios.push(local / (all[0] + all[1]));
        }
        build = Some(now);
    }
    check_us.sort_by(f64::total_cmp);
    if let Some(m) = check_us.get(check_us.len() / 2) {
        let p90 = check_us[check_us.len() * 9 / 10];
        let sum: f64 = check_us.iter().sum();
        println!(
            "covers_contacts after {} steps without a rebuild: median {m:.1} us, 90th \
             percentile {p90:.1} us, sum {sum:.0} us, covered {covered}; lists kept past the \
             criterion {}",
            check_us.len(),
            sys.kept_past_skin()
        );
    }
    ratios.sort_by(f64::total_cmp);
    if let (Some(lo), Some(hi)) = (ratios.first(), ratios.last()) {
        println!(
            "rebuilds {}; among neighbours / top-two sum: median {:.3}, {lo:.3} to {hi:.3}",
            ratios.len() + 1,
            ratios[ratios.len() / 2]
        );
    }
    Ok(())
}
