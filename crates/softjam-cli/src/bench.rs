//! `softjam-sim bench`: the peer protocol of `shared/peers/` (uniform start, warm-up at fixed
//! Δt = 0.05, timed steps, skin 0.3) and late-time runs from a configuration relaxed to t = 10.

use anyhow::{Context, Result};
use clap::Args;
use serde::Serialize;
use softjam_core::{box_length, species_radii, PeriodicBox};
use softjam_sim::init::{read_table, uniform_positions};
use softjam_sim::System;
use std::path::PathBuf;
use std::time::Instant;

#[derive(Args, Debug, Clone)]
pub struct BenchArgs {
    /// Print one JSON object per case instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Small sizes only (a smoke run, not a measurement).
    #[arg(long)]
    pub quick: bool,
    /// Protocols to run: `peer`, `late`.
    #[arg(long, value_delimiter = ',', default_value = "peer,late")]
    pub protocol: Vec<String>,
    /// Thread counts to measure.
    #[arg(long, value_delimiter = ',', default_value = "1,2")]
    pub threads: Vec<usize>,
    /// Read the peers' initial configurations as CSV (init_d{d}_n{n}_phi{phi}_s0.csv) from here,
    /// so energies can be compared with theirs.
    #[arg(long)]
    pub init_dir: Option<PathBuf>,
    /// Only the case with this N (and --dim).
    #[arg(long)]
    pub n: Option<usize>,
    #[arg(long)]
    pub dim: Option<usize>,
    #[arg(long, default_value_t = 100)]
    pub warm: usize,
    #[arg(long, default_value_t = 500)]
    pub steps: usize,
}

#[derive(Serialize, Debug, Clone)]
pub struct BenchRow {
    pub protocol: String,
    pub d: usize,
    pub n: usize,
    pub phi: f64,
    pub threads: usize,
    pub s_per_step: f64,
    pub particle_steps_per_s: f64,
    pub rebuilds_in_window: u64,
    pub e_per_particle_end: f64,
    pub peak_bytes_per_particle: f64,
    /// Heap held by the state between steps (positions, forces, lists, scratch).
    pub state_bytes_per_particle: f64,
}

const DT: f64 = 0.05;
const SKIN: f64 = 0.3;

fn cases(args: &BenchArgs, protocol: &str) -> Vec<(usize, usize, f64)> {
    let mut c = match (protocol, args.quick) {
        ("peer", false) => vec![
            (2, 1 << 14, 0.9),
            (2, 1 << 16, 0.9),
            (2, 1 << 18, 0.9),
            (3, 1 << 16, 0.7),
        ],
        ("late", false) => vec![
            (2, 1 << 16, 0.9),
            (2, 1 << 18, 0.9),
            (2, 1 << 20, 0.9),
            (3, 1 << 16, 0.7),
        ],
        (_, true) => vec![(2, 1 << 12, 0.9), (3, 1 << 12, 0.7)],
        _ => vec![],
    };
    c.retain(|&(d, n, _)| args.n.is_none_or(|m| m == n) && args.dim.is_none_or(|m| m == d));
    c
}

fn one<const D: usize>(
    args: &BenchArgs,
    protocol: &str,
    n: usize,
    phi: f64,
    threads: usize,
) -> Result<BenchRow> {
    let radii = species_radii(n);
    let l = box_length(D, &radii, phi);
    let pos = match &args.init_dir {
        Some(dir) => {
            let p = dir.join(format!("init_d{D}_n{n}_phi{phi}_s0.csv"));
            read_table::<D>(&p)
                .with_context(|| format!("peer configuration {}", p.display()))?
                .0
        }
        None => uniform_positions::<D>(n, l, 0),
    };
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()?;
    pool.install(|| {
        let base = crate::alloc::reset_peak();
        let mut sys = System::new(PeriodicBox::<D>::new(l), &pos, &radii, SKIN)?;
        let warm = if protocol == "late" {
            (10.0 / DT) as usize
        } else {
            args.warm
        };
        for _ in 0..warm {
            sys.compute_forces();
            sys.advance(DT, None)?;
        }
        let b0 = sys.rebuilds();
        let t0 = Instant::now();
        for _ in 0..args.steps {
            sys.compute_forces();
            sys.advance(DT, None)?;
        }
        let s_per_step = t0.elapsed().as_secs_f64() / args.steps as f64;
        let rebuilds = sys.rebuilds() - b0;
        let e = sys.compute_forces().energy / n as f64;
        let peak = crate::alloc::peak().saturating_sub(base);
        Ok(BenchRow {
            protocol: protocol.to_string(),
            d: D,
            n,
            phi,
            threads,
            s_per_step,
            particle_steps_per_s: n as f64 / s_per_step,
            rebuilds_in_window: rebuilds,
            e_per_particle_end: e,
            peak_bytes_per_particle: peak as f64 / n as f64,
            state_bytes_per_particle: sys.bytes() as f64 / n as f64,
        })
    })
}

pub fn main(args: &BenchArgs) -> Result<()> {
    let mut rows = Vec::new();
    if !args.json {
        println!(
            "{:<8} {:>2} {:>8} {:>5} {:>7} {:>14} {:>9} {:>22} {:>11} {:>12}",
            "protocol",
            "d",
            "N",
            "phi",
            "threads",
            "part-steps/s",
            "rebuilds",
            "E/N after warm+steps",
            "peak B/N",
            "state B/N"
        );
    }
    for protocol in &args.protocol {
        anyhow::ensure!(
            protocol == "peer" || protocol == "late",
            "unknown protocol `{protocol}`: allowed are `peer` and `late`"
        );
        for (d, n, phi) in cases(args, protocol) {
            for &th in &args.threads {
                let r = match d {
                    2 => one::<2>(args, protocol, n, phi, th)?,
                    _ => one::<3>(args, protocol, n, phi, th)?,
                };
                if args.json {
                    println!("{}", serde_json::to_string(&r)?);
                } else {
                    println!(
                        "{:<8} {:>2} {:>8} {:>5} {:>7} {:>14.3e} {:>9} {:>22.15e} {:>11.1} {:>12.1}",
                        r.protocol, r.d, r.n, r.phi, r.threads, r.particle_steps_per_s, r.rebuilds_in_window, r.e_per_particle_end, r.peak_bytes_per_particle, r.state_bytes_per_particle
                    );
                }
                rows.push(r);
            }
        }
    }
    Ok(())
}
