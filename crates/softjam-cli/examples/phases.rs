//! Times the phases of a step (force pass, update, rebuild) on the peer protocol, one thread.
use softjam_core::{box_length, species_radii, PeriodicBox};
use softjam_sim::init::uniform_positions;
use softjam_sim::System;
use std::time::Instant;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let n: usize = std::env::args().nth(1).map_or(Ok(65536), |s| s.parse())?;
    let radii = species_radii(n);
    let l = box_length(2, &radii, 0.9);
    let pos = uniform_positions::<2>(n, l, 0);
    let mut sys = System::new(PeriodicBox::<2>::new(l), &pos, &radii, 0.3)?;
    for _ in 0..100 {
        sys.compute_forces();
        sys.advance(0.05, None)?;
    }
    let (mut tf, mut ta) = (0.0, 0.0);
    for _ in 0..500 {
        let t = Instant::now();
        sys.compute_forces();
        tf += t.elapsed().as_secs_f64();
        let t = Instant::now();
        sys.advance(0.05, None)?;
        ta += t.elapsed().as_secs_f64();
    }
    let t = Instant::now();
    for _ in 0..20 {
        sys.rebuild()?;
    }
    let tr = t.elapsed().as_secs_f64() / 20.0;
    let l = sys.list();
    let mut tot = 0f64;
    for i in 0..l.len() {
        for j in l.neighbours(i) {
            tot += (i as f64 - j as f64).abs();
        }
    }
    let radii_i: Vec<f64> = {
        let f = sys.frame(0, 0.0);
        let _ = f;
        vec![1.2; sys.len()]
    };
    let posi = sys.positions().to_vec();
    let bx = PeriodicBox::<2>::new(l_side(&sys));
    let t = Instant::now();
    for _ in 0..20 {
        let _ = softjam_core::neighbour::cell_order(&posi, &bx, 3.1);
    }
    println!(
        "cell_order {:.3} ms",
        t.elapsed().as_secs_f64() * 1e3 / 20.0
    );
    let mut vl = softjam_core::VerletList::<2>::new(0.3);
    let t = Instant::now();
    let reps = if std::env::var("BUILD_ONLY").is_ok() {
        300
    } else {
        20
    };
    for _ in 0..reps {
        vl.build_with(&posi, &bx, 3.1, |i, j| {
            (radii_i[i] + radii_i[j] + 0.3).powi(2)
        })?;
    }
    println!(
        "build {:.3} ms",
        t.elapsed().as_secs_f64() * 1e3 / reps as f64
    );
    println!("mean |i-j| {:.1}", tot / l.pairs() as f64);
    println!("force {:.3} ms/step, advance(+rebuilds) {:.3} ms/step, one rebuild {:.3} ms, pairs/particle {:.2}",
        tf * 2.0, ta * 2.0, tr * 1e3, sys_pairs(&sys));
    Ok(())
}

fn sys_pairs(s: &System<2>) -> f64 {
    s.pairs() as f64 / s.len() as f64
}

fn l_side(s: &System<2>) -> f64 {
    s.box_().side()
}
