//! `softjam-analyze bench`: the kernels on N = 10⁵ particles (d = 2, φ = 0.9 density, uniform
//! positions, random velocities): neighbours + D², the χ correlation to r_max = 50, and
//! replay reading speed on a recording written for the purpose.

use anyhow::Result;
use softjam_analysis::correlate::{correlations, Method, CELL, SPLIT};
use softjam_analysis::nonaffine::{d2, neighbours_within};
use softjam_analysis::threshold::threshold;
use softjam_core::rng::{normal_pair, uniform, Purpose};
use softjam_core::{box_length, species_radii, PeriodicBox};
use std::time::Instant;

#[derive(clap::Args, Debug, Clone)]
pub struct Args {
    #[arg(long, default_value_t = 100_000)]
    pub n: usize,
    #[arg(long, default_value_t = 50.0)]
    pub r_max: f64,
    #[arg(long, default_value_t = 3)]
    pub reps: usize,
    /// Also time exact pair counting of the correlation (slow for N = 10⁶ at large r_max).
    #[arg(long)]
    pub exact: bool,
    /// Grid cell of the hybrid method's FFT part.
    #[arg(long, default_value_t = CELL)]
    pub cell: f64,
    /// Only time reading every frame of this recording (best of `--reps`), the Rust side of
    /// bench/python_read.py.
    #[arg(long)]
    pub replay: Option<std::path::PathBuf>,
}

/// Every frame of `path` decoded, best of `reps` opens.
fn replay_file(path: &std::path::Path, reps: usize) -> Result<()> {
    let (t, got) = best(reps, || -> Result<(usize, usize)> {
        let r = softjam_record::Replay::open(path)?;
        let (mut frames, mut particles) = (0, 0);
        match r.dim() {
            2 => {
                for f in r.frames::<2>()? {
                    particles += f?.len();
                    frames += 1;
                }
            }
            _ => {
                for f in r.frames::<3>()? {
                    particles += f?.len();
                    frames += 1;
                }
            }
        }
        Ok((frames, particles))
    });
    let (frames, particles) = got?;
    anyhow::ensure!(frames > 0, "{} holds no frames", path.display());
    println!(
        "replay of {}: {frames} frames, {particles} particle rows, {t:.4} s, {:.2} ms per frame",
        path.display(),
        1e3 * t / frames as f64
    );
    Ok(())
}

fn best<T>(reps: usize, mut f: impl FnMut() -> T) -> (f64, T) {
    let mut t = f64::INFINITY;
    let mut out = None;
    for _ in 0..reps.max(1) {
        let s = Instant::now();
        let r = f();
        t = t.min(s.elapsed().as_secs_f64());
        out = Some(r);
    }
    (t, out.expect("ran at least once"))
}

pub fn main(a: &Args) -> Result<()> {
    if let Some(p) = &a.replay {
        return replay_file(p, a.reps);
    }
    let radii = species_radii(a.n);
    let l = box_length(2, &radii, 0.9);
    let bx = PeriodicBox::<2>::new(l);
    let pos: Vec<[f64; 2]> = (0..a.n)
        .map(|i| {
            [
                uniform(1, Purpose::InitialPosition, 0, 2 * i as u64) * l,
                uniform(1, Purpose::InitialPosition, 0, 2 * i as u64 + 1) * l,
            ]
        })
        .collect();
    let vel: Vec<[f64; 2]> = (0..a.n)
        .map(|i| {
            let (x, y) = normal_pair(2, Purpose::ThermalNoise, 0, i as u64);
            [x, y]
        })
        .collect();
    let (t_d2, d) = best(a.reps, || -> Result<Vec<f64>> {
        let list = neighbours_within(&pos, &bx, softjam_analysis::analyze::D2_RADIUS)?;
        Ok(d2(&pos, &vel, &bx, &list))
    });
    let d = d?;
    // A χ with structure, as in an aged run: the top 10 % of a smooth random field of
    // wavelengths L/50 .. L/10 (D² of random velocities would give C ≈ 0 at every r).
    let field = softjam_analysis::synthetic::smooth_field(&pos, l, 4, 16, 10.0, 40.0);
    let chis = vec![threshold(&field, 0.1), threshold(&d, 0.1)];
    let hybrid = Method::Hybrid {
        split: SPLIT,
        cell: a.cell,
    };
    let (t_h, ch) = best(a.reps, || {
        correlations(&pos, &bx, a.r_max, 1.0, &chis, &field, hybrid)
    });
    let auto = Method::auto(2, a.n, l * l, a.r_max);
    let (t_auto, _) = best(a.reps, || {
        correlations(&pos, &bx, a.r_max, 1.0, &chis, &field, auto)
    });
    let exact = if a.exact {
        let (t, ce) = best(1, || {
            correlations(&pos, &bx, a.r_max, 1.0, &chis, &field, Method::Exact)
        });
        let worst = |x: &[Vec<f64>], y: &[Vec<f64>]| {
            x.iter()
                .flatten()
                .zip(y.iter().flatten())
                .map(|(p, q)| (p - q).abs())
                .fold(0.0, f64::max)
        };
        Some((t, worst(&ce.chi, &ch.chi), worst(&[ce.value], &[ch.value])))
    } else {
        None
    };
    // Replay: frames of the same configuration written uncompressed, then read back whole.
    let dir = std::env::temp_dir().join(format!("softjam-abench-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let path = dir.join("frames.mcap");
    let header = softjam_core::RunHeader {
        dim: 2,
        n: a.n as u64,
        box_side: l,
        radii: radii.clone(),
        ..Default::default()
    };
    let opts = softjam_record::RecordOptions {
        compression: softjam_record::Compression::None,
        ..Default::default()
    };
    let rec = softjam_record::Recorder::<2>::create(&path, &header, &opts)?;
    let frames = 20;
    for k in 0..frames {
        let (p, images): (Vec<_>, Vec<_>) = pos.iter().map(|x| bx.wrap(x)).unzip();
        rec.frame(softjam_core::Frame {
            step: k,
            t: k as f64,
            box_side: l,
            radii: radii.clone(),
            positions: p,
            images,
            velocities: vel.clone(),
        })?;
    }
    rec.finish()?;
    let bytes = softjam_record::Replay::open(&path)?
        .stats()?
        .topics
        .get("/frames")
        .map_or(0, |t| t.bytes);
    let (t_read, got) = best(a.reps, || -> Result<usize> {
        let r = softjam_record::Replay::open(&path)?;
        let mut k = 0;
        for f in r.frames::<2>()? {
            k += f?.len();
        }
        Ok(k)
    });
    anyhow::ensure!(got? == a.n * frames as usize, "replay lost frames");
    std::fs::remove_dir_all(&dir).ok();
    println!(
        "{:<46} {:>10}",
        "kernel (N = {n}, d = 2, 2 threads)".replace("{n}", &a.n.to_string()),
        "seconds"
    );
    println!("{:<46} {:>10.4}", "neighbours within 3 + D²", t_d2);
    println!(
        "{:<46} {:>10.4}   (two χ fields and the value correlation; exact below r = {SPLIT}, FFT cells ≤ {} beyond)",
        format!("correlations to r_max = {} (hybrid)", a.r_max),
        t_h,
        a.cell
    );
    println!(
        "{:<46} {:>10.4}   ({})",
        format!("correlations to r_max = {} (auto)", a.r_max),
        t_auto,
        format!("auto = {auto}")
    );
    if let Some((t, dchi, dval)) = exact {
        println!(
            "{:<46} {:>10.4}   (max |ΔC| hybrid − exact: χ {dchi:.1e}, value {dval:.1e})",
            format!("correlations to r_max = {} (exact)", a.r_max),
            t
        );
    }
    println!(
        "{:<46} {:>10.4}   ({:.2} GB/s of uncompressed frame data)",
        format!("replay of {frames} frames ({bytes} bytes)"),
        t_read,
        bytes as f64 / t_read / 1e9
    );
    Ok(())
}
