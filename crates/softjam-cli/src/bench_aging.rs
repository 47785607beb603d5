//! `softjam-sim bench --protocol aging`: the cost of reaching late times. From the same uniform
//! start to `--t-end` (default 10^4), capped Euler (a = 0.02, Δt ≤ 0.1) and RKC at the default
//! tolerance, one after the other in the same invocation, through the run loop users run (no
//! frames, no outputs).

use crate::bench::BenchArgs;
use anyhow::Result;
use serde::Serialize;
use softjam_sim::init::{configuration, initial_system};
use softjam_sim::{IntegratorKind, RunConfig, Schedule};
use std::time::Instant;

#[derive(Serialize, Debug, Clone)]
pub struct AgingRow {
    pub protocol: String,
    pub integrator: String,
    pub d: usize,
    pub n: usize,
    pub phi: f64,
    pub threads: usize,
    pub t_end: f64,
    pub steps: u64,
    pub evaluations: u64,
    pub wall_s: f64,
    pub energy_end: f64,
    pub v_rms_end: f64,
    pub rebuilds: u64,
}

pub fn cases(args: &BenchArgs) -> Vec<(usize, usize, f64)> {
    let mut c = if args.quick {
        vec![(2, 1 << 12, 0.9), (3, 1 << 12, 0.7)]
    } else {
        vec![(2, 1 << 16, 0.9), (2, 1 << 18, 0.9), (3, 1 << 16, 0.7)]
    };
    c.retain(|&(d, n, _)| args.n.is_none_or(|m| m == n) && args.dim.is_none_or(|m| m == d));
    c
}

/// One integrator from the uniform start (seed 0) to t_end.
pub fn one(
    d: usize,
    n: usize,
    phi: f64,
    threads: usize,
    t_end: f64,
    integrator: IntegratorKind,
) -> Result<AgingRow> {
    let cfg = RunConfig {
        dim: d as u32,
        n: n as u64,
        phi,
        seed: 0,
        t_end,
        integrator,
        threads,
        ..Default::default()
    };
    let plan = cfg.validate()?;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()?;
    pool.install(|| match d {
        2 => go::<2>(&plan, phi, threads),
        _ => go::<3>(&plan, phi, threads),
    })
}

fn go<const D: usize>(plan: &softjam_sim::Plan, phi: f64, threads: usize) -> Result<AgingRow> {
    let conf = configuration::<D>(plan)?;
    let mut sys = initial_system(plan, &conf)?;
    let stop = std::sync::atomic::AtomicBool::new(false);
    let e0 = sys.evaluations();
    let t0 = Instant::now();
    let s = softjam_sim::run(
        plan,
        &mut sys,
        &Schedule::default(),
        &mut [],
        &stop,
        Default::default(),
    )?;
    let wall_s = t0.elapsed().as_secs_f64();
    Ok(AgingRow {
        protocol: "aging".into(),
        integrator: format!("{:?}", plan.config.integrator).to_lowercase(),
        d: D,
        n: plan.n,
        phi,
        threads,
        t_end: plan.config.t_end,
        steps: s.steps,
        evaluations: sys.evaluations() - e0,
        wall_s,
        energy_end: s.last.energy,
        v_rms_end: s.last.v_rms,
        rebuilds: sys.rebuilds(),
    })
}

/// Both integrators per case and thread count, Euler first, with the ratios.
pub fn main(args: &BenchArgs) -> Result<()> {
    let t_end = args.t_end.unwrap_or(1e4);
    if !args.json {
        println!(
            "{:<6} {:>2} {:>8} {:>4} {:>7} {:>8} {:>10} {:>10} {:>10} {:>12} {:>12} {:>8} {:>8}",
            "aging",
            "d",
            "N",
            "phi",
            "threads",
            "t_end",
            "integr.",
            "steps",
            "force evs",
            "wall s",
            "V(t_end)",
            "evs ×",
            "wall ×"
        );
    }
    for (d, n, phi) in cases(args) {
        for &th in &args.threads {
            let e = one(d, n, phi, th, t_end, IntegratorKind::Euler)?;
            let r = one(d, n, phi, th, t_end, IntegratorKind::Rkc)?;
            for row in [&e, &r] {
                if args.json {
                    println!("{}", serde_json::to_string(row)?);
                } else {
                    println!(
                        "{:<6} {:>2} {:>8} {:>4} {:>7} {:>8.0e} {:>10} {:>10} {:>10} {:>12.2} {:>12.6e} {:>8.2} {:>8.2}",
                        "", row.d, row.n, row.phi, row.threads, row.t_end, row.integrator, row.steps,
                        row.evaluations, row.wall_s, row.energy_end,
                        e.evaluations as f64 / row.evaluations as f64, e.wall_s / row.wall_s
                    );
                }
            }
        }
    }
    Ok(())
}
