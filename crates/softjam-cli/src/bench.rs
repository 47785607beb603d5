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
    /// Protocols to run: `peer`, `late`, `record` (recording overhead at N = 2^18, d = 2),
    /// `aging` (Euler against RKC from a uniform start to `--t-end`; not in the default set,
    /// it takes about 20 minutes), `drag` (the DPD drag against the solvent drag from the
    /// `late` start, d = 2, N = 2^16 and 2^18: `--steps` capped at 20; not in the default set).
    #[arg(long, value_delimiter = ',', default_value = "peer,late,record")]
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
    /// `aging`: the end time (default 10^4).
    #[arg(long)]
    pub t_end: Option<f64>,
    /// `drag`: the background drags ζ₀ of the DPD rows (ζ₀ = 0, the hardest, takes hours
    /// at N = 2^18).
    #[arg(long, value_delimiter = ',', default_value = "0.1,0.01,0")]
    pub zeta0: Vec<f64>,
    /// `drag`: the CG tolerances of the DPD rows (default: the run file's, `dpd.tolerance`).
    #[arg(long, value_delimiter = ',')]
    pub tolerance: Vec<f64>,
    /// `drag`: the drag's reaches beyond contact of the DPD rows (`dpd.range`, default the
    /// run file's, 0); each must be below the skin, 0.3.
    #[arg(long, value_delimiter = ',')]
    pub range: Vec<f64>,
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
        // A fixed step with no frame due: the run loop's fused force + move (`run`).
        for _ in 0..warm {
            sys.forces_and_advance(DT)?;
        }
        let b0 = sys.rebuilds();
        let t0 = Instant::now();
        for _ in 0..args.steps {
            sys.forces_and_advance(DT)?;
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

#[derive(Serialize, Debug, Clone)]
pub struct RecordRow {
    pub protocol: String,
    pub n: usize,
    pub threads: usize,
    pub steps: u64,
    pub frames: u64,
    pub wall_s_without: f64,
    pub wall_s_with: f64,
    /// wall_with / wall_without − 1.
    pub overhead: f64,
    pub file_bytes: u64,
    pub frame_bytes_per_particle_on_disk: f64,
    pub write_mb_per_s: f64,
}

/// The same run (fixed Δt = 0.05 to t = 30, the default frame schedule, diagnostics every
/// step) with and without the recorder; medians of alternating repeats.
fn record_overhead(n: usize, threads: usize, reps: usize) -> Result<RecordRow> {
    use softjam_sim::init::{configuration, initial_system};
    let cfg = softjam_sim::RunConfig {
        n: n as u64,
        dt: Some(DT),
        t_end: 30.0,
        skin: SKIN,
        ..Default::default()
    };
    let plan = cfg.validate()?;
    let schedule = crate::simulate::frame_schedule(&plan);
    let dir = std::env::temp_dir().join(format!("softjam-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let path = dir.join("bench.mcap");
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()?;
    let (mut without, mut with) = (Vec::new(), Vec::new());
    let mut last = None;
    for _ in 0..reps {
        for recorded in [false, true] {
            let conf = configuration::<2>(&plan)?;
            let mut sys = initial_system(&plan, &conf)?;
            let stop = std::sync::atomic::AtomicBool::new(false);
            let t0 = Instant::now();
            let out = pool.install(|| -> Result<_> {
                if recorded {
                    let header =
                        crate::recording::run_header(&plan, conf.box_side, &conf.radii, &schedule);
                    let mut rec = softjam_record::Recorder::<2>::create(
                        &path,
                        &header,
                        &crate::recording::record_options(&plan.config)?,
                    )?;
                    let s = softjam_sim::run(
                        &plan,
                        &mut sys,
                        &schedule,
                        &mut [&mut rec],
                        &stop,
                        Default::default(),
                    )?;
                    Ok((s, Some(rec.finish()?)))
                } else {
                    Ok((
                        softjam_sim::run(
                            &plan,
                            &mut sys,
                            &schedule,
                            &mut [],
                            &stop,
                            Default::default(),
                        )?,
                        None,
                    ))
                }
            })?;
            let dt = t0.elapsed().as_secs_f64();
            if recorded {
                with.push(dt);
                last = Some(out);
            } else {
                without.push(dt);
            }
        }
    }
    let med = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let (a, b) = (med(&mut without), med(&mut with));
    let (summary, rec) = last.ok_or_else(|| anyhow::anyhow!("no repeat ran"))?;
    let rec = rec.ok_or_else(|| anyhow::anyhow!("no recording summary"))?;
    let st = softjam_record::Replay::open(&path)?.stats()?;
    let non_frame: u64 = st
        .topics
        .iter()
        .filter(|(t, _)| t.as_str() != "/frames")
        .map(|(_, s)| s.bytes)
        .sum();
    let frames = st.topics.get("/frames").map_or(0, |s| s.messages);
    let on_disk_frames = rec.bytes_on_disk.saturating_sub(non_frame) as f64;
    std::fs::remove_dir_all(&dir).ok();
    Ok(RecordRow {
        protocol: "record".into(),
        n,
        threads,
        steps: summary.steps,
        frames,
        wall_s_without: a,
        wall_s_with: b,
        overhead: b / a - 1.0,
        file_bytes: rec.bytes_on_disk,
        frame_bytes_per_particle_on_disk: on_disk_frames / (frames.max(1) as f64 * n as f64),
        write_mb_per_s: rec.message_bytes as f64 / rec.busy_s.max(1e-9) / 1e6,
    })
}

/// A `drag` row: the solvent or DPD (with this ζ₀) step at fixed Δt from the relaxed start.
#[derive(Serialize, Debug, Clone)]
pub struct DragRow {
    pub protocol: String,
    pub n: usize,
    pub threads: usize,
    pub drag: String,
    /// The CG tolerance of a DPD row (None for the solvent drag).
    pub tolerance: Option<f64>,
    pub steps: usize,
    pub particle_steps_per_s: f64,
    /// Seconds per step over the solvent drag's at the same N and threads.
    pub cost_vs_solvent: f64,
    pub cg_iterations_per_step: f64,
    /// The mean over the timed steps of |F − A v₀| / |F| at the solve's start from the last
    /// step's velocities: what is left for CG to do.
    pub cg_start_residual: f64,
    /// Timed steps whose solve met the tolerance within `max_iterations` (the others stop
    /// there, and the step goes on with that iterate).
    pub converged_steps: usize,
    pub state_bytes_per_particle: f64,
}

fn drag_row(
    n: usize,
    threads: usize,
    dpd: Option<(f64, f64, f64)>,
    steps: usize,
    solvent_s: Option<f64>,
) -> Result<DragRow> {
    let phi = 0.9;
    let radii = species_radii(n);
    let l = box_length(2, &radii, phi);
    let pos = uniform_positions::<2>(n, l, 0);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()?;
    pool.install(|| {
        let mut sys = System::new(PeriodicBox::<2>::new(l), &pos, &radii, SKIN)?;
        for _ in 0..(10.0 / DT) as usize {
            sys.forces_and_advance(DT)?;
        }
        sys.start_drag(
            dpd.map(|(zeta0, tolerance, range)| softjam_sim::dpd::Params {
                zeta0,
                tolerance,
                range,
                ..default_dpd()
            }),
        )?;
        // One step first, so that the timed ones start warm (the solver's rows are built).
        sys.forces_and_advance(DT)?;
        let (mut iterations, mut converged, mut start) = (0u64, 0usize, 0.0);
        let t0 = Instant::now();
        for _ in 0..steps {
            sys.forces_and_advance(DT)?;
            match sys.drag_solve() {
                Some((s, _)) => {
                    iterations += u64::from(s.iterations);
                    converged += usize::from(s.converged);
                    start += s.start_residual;
                }
                None => converged += 1,
            }
        }
        let s_per_step = t0.elapsed().as_secs_f64() / steps as f64;
        Ok(DragRow {
            protocol: "drag".into(),
            n,
            threads,
            drag: dpd.map_or("solvent".into(), |(z, _, range)| {
                if range > 0.0 {
                    format!("dpd zeta0={z} range={range}")
                } else {
                    format!("dpd zeta0={z}")
                }
            }),
            tolerance: dpd.map(|(_, t, _)| t),
            steps,
            particle_steps_per_s: n as f64 / s_per_step,
            cost_vs_solvent: solvent_s.map_or(1.0, |s| s_per_step / s),
            cg_iterations_per_step: iterations as f64 / steps as f64,
            cg_start_residual: start / steps as f64,
            converged_steps: converged,
            state_bytes_per_particle: sys.bytes() as f64 / n as f64,
        })
    })
}

/// The `[dpd]` defaults of a run file, as solver parameters.
fn default_dpd() -> softjam_sim::dpd::Params {
    softjam_sim::config::DpdConfig::default().params()
}

fn drag_table(args: &BenchArgs) -> Result<()> {
    if let Some(z) = args.zeta0.iter().find(|z| !(z.is_finite() && **z >= 0.0)) {
        anyhow::bail!("invalid `--zeta0` = {z}: every background drag must be finite and ≥ 0");
    }
    if let Some(t) = args.tolerance.iter().find(|t| !(**t > 0.0 && **t < 1.0)) {
        anyhow::bail!("invalid `--tolerance` = {t}: every CG tolerance must be in (0, 1)");
    }
    if let Some(r) = args.range.iter().find(|r| !(**r >= 0.0 && **r < SKIN)) {
        anyhow::bail!("invalid `--range` = {r}: every drag reach must be in [0, skin = {SKIN})");
    }
    let ranges = if args.range.is_empty() {
        vec![default_dpd().range]
    } else {
        args.range.clone()
    };
    let tolerances = if args.tolerance.is_empty() {
        vec![default_dpd().tolerance]
    } else {
        args.tolerance.clone()
    };
    let sizes: Vec<usize> = if args.quick {
        vec![1 << 12]
    } else {
        vec![1 << 16, 1 << 18]
    };
    let steps = args.steps.min(20);
    if !args.json {
        println!(
            "{:<6} {:>8} {:>7} {:<26} {:>9} {:>14} {:>10} {:>12} {:>10} {:>10} {:>10}",
            "drag",
            "N",
            "threads",
            "kind",
            "tolerance",
            "part-steps/s",
            "cost",
            "CG it/step",
            "CG start",
            "converged",
            "state B/N"
        );
    }
    for n in sizes.into_iter().filter(|&n| args.n.is_none_or(|m| m == n)) {
        for &th in &args.threads {
            let solvent = drag_row(n, th, None, args.steps, None)?;
            let base = n as f64 / solvent.particle_steps_per_s;
            let mut rows = vec![solvent];
            for &zeta0 in &args.zeta0 {
                for &tol in &tolerances {
                    for &range in &ranges {
                        let dpd = Some((zeta0, tol, range));
                        rows.push(drag_row(n, th, dpd, steps, Some(base))?);
                    }
                }
            }
            for r in rows {
                if args.json {
                    println!("{}", serde_json::to_string(&r)?);
                } else {
                    println!(
                        "{:<6} {:>8} {:>7} {:<26} {:>9} {:>14.3e} {:>9.1}x {:>12.1} {:>10} {:>10} {:>10.1}",
                        r.protocol,
                        r.n,
                        r.threads,
                        r.drag,
                        r.tolerance.map_or("–".into(), |t| format!("{t:e}")),
                        r.particle_steps_per_s,
                        r.cost_vs_solvent,
                        r.cg_iterations_per_step,
                        r.tolerance
                            .map_or("–".into(), |_| format!("{:.2e}", r.cg_start_residual)),
                        format!("{}/{}", r.converged_steps, r.steps),
                        r.state_bytes_per_particle
                    );
                }
            }
        }
    }
    Ok(())
}

pub fn main(args: &BenchArgs) -> Result<()> {
    let mut rows = Vec::new();
    let per_step = args.protocol.iter().any(|p| p == "peer" || p == "late");
    if !args.json && per_step {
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
            matches!(
                protocol.as_str(),
                "peer" | "late" | "record" | "aging" | "drag"
            ),
            "unknown protocol `{protocol}`: allowed are `peer`, `late`, `record`, `aging`, `drag`"
        );
        if protocol == "aging" {
            crate::bench_aging::main(args)?;
            continue;
        }
        if protocol == "drag" {
            drag_table(args)?;
            continue;
        }
        if protocol == "record" {
            let n = if args.quick {
                1 << 12
            } else {
                args.n.unwrap_or(1 << 18)
            };
            for &th in &args.threads {
                let r = record_overhead(n, th, if args.quick { 1 } else { 3 })?;
                if args.json {
                    println!("{}", serde_json::to_string(&r)?);
                } else {
                    println!(
                        "record   N = {} threads {}: {} steps, {} frames; {:.3} s without, {:.3} s with recording: \
                         overhead {:+.1} %; {:.1} bytes/particle/frame on disk; {} bytes; writer {:.0} MB/s of messages while busy",
                        r.n, r.threads, r.steps, r.frames, r.wall_s_without, r.wall_s_with, 100.0 * r.overhead,
                        r.frame_bytes_per_particle_on_disk, r.file_bytes, r.write_mb_per_s
                    );
                }
            }
            continue;
        }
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
