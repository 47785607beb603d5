//! The stabilized integrator checked as physics: its order, its stability bound on a stiff
//! quadratic well, the two-particle closed form, dV/dt = −v_rms², bit-identity across thread
//! counts and across an interruption and resume.

use softjam_core::{Checkpoint, Frame, PeriodicBox};
use softjam_sim::config::{ErrorNorm, IntegratorKind};
use softjam_sim::init::{configuration, initial_system};
use softjam_sim::rkc::{beta, Coefficients};
use softjam_sim::run::Start;
use softjam_sim::{
    run, Diagnostics, Observer, ObserverError, RunConfig, Schedule, StopReason, System,
};
use std::sync::atomic::{AtomicBool, Ordering};

#[derive(Default)]
struct Keep {
    diags: Vec<Diagnostics>,
    frames: Vec<Frame<2>>,
    checkpoints: Vec<Checkpoint<2>>,
    /// Raise the stop flag once this many rows have been seen.
    stop_after: Option<(usize, &'static AtomicBool)>,
}

impl Observer<2> for Keep {
    fn diagnostics(&mut self, d: &Diagnostics) -> Result<(), ObserverError> {
        self.diags.push(*d);
        if let Some((k, flag)) = self.stop_after {
            if self.diags.len() == k {
                flag.store(true, Ordering::Relaxed);
            }
        }
        Ok(())
    }
    fn frame(&mut self, f: &std::sync::Arc<Frame<2>>) -> Result<(), ObserverError> {
        self.frames.push((**f).clone());
        Ok(())
    }
    fn checkpoint(&mut self, c: &Checkpoint<2>) -> Result<(), ObserverError> {
        self.checkpoints.push(c.clone());
        Ok(())
    }
}

fn rkc_config(n: u64, t_end: f64, tol: f64, seed: u64) -> RunConfig {
    let mut c = RunConfig {
        n,
        t_end,
        seed,
        integrator: IntegratorKind::Rkc,
        ..RunConfig::default()
    };
    c.rkc.tol = Some(tol);
    c
}

/// Rows compared bit for bit (NaN included).
fn bits(rows: &[Diagnostics]) -> Vec<String> {
    rows.iter().map(|d| format!("{d:?}")).collect()
}

fn with_threads<T: Send>(threads: usize, f: impl FnOnce() -> T + Send) -> T {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .expect("pool")
        .install(f)
}

/// Runs `c` from its initial state with `frames`; the final system is returned too.
fn go(c: RunConfig, frames: &Schedule) -> (Keep, softjam_sim::RunSummary, System<2>) {
    let plan = c.validate().expect("valid config");
    let conf = configuration::<2>(&plan).expect("configuration");
    let mut sys = initial_system(&plan, &conf).expect("system");
    let mut keep = Keep::default();
    let s = run(
        &plan,
        &mut sys,
        frames,
        &mut [&mut keep],
        &AtomicBool::new(false),
        Start::default(),
    )
    .expect("run");
    (keep, s, sys)
}

/// Unwrapped positions in identity order.
fn unwrapped(sys: &System<2>) -> Vec<[f64; 2]> {
    let f = sys.frame(0, 0.0);
    (0..f.positions.len()).map(|i| f.unwrapped(i)).collect()
}

fn rms_distance(a: &[[f64; 2]], b: &[[f64; 2]]) -> f64 {
    let s: f64 = a
        .iter()
        .zip(b)
        .map(|(x, y)| (x[0] - y[0]).powi(2) + (x[1] - y[1]).powi(2))
        .sum();
    (s / a.len() as f64).sqrt()
}

/// A second-order method under local error control: h ∝ tol^{1/3}, so the global error goes
/// like h² ∝ tol^{2/3}. Measured against a run at a tolerance 10^4 times tighter, over a
/// stretch where the flow is smooth (a small system from a random start, t ≤ 2).
#[test]
fn global_error_shrinks_like_tol_to_the_two_thirds() {
    let t_end = 2.0;
    let reference = unwrapped(&go(rkc_config(64, t_end, 1e-10, 5), &Schedule::default()).2);
    let tols = [1e-4, 2.5e-5, 6.25e-6];
    let errs: Vec<f64> = tols
        .iter()
        .map(|&tol| {
            let (_, s, sys) = go(rkc_config(64, t_end, tol, 5), &Schedule::default());
            assert_eq!(s.reason, StopReason::ReachedEnd);
            rms_distance(&unwrapped(&sys), &reference)
        })
        .collect();
    // Slope of ln err against ln tol, from the ends: 2/3 predicted.
    let slope = (errs[0] / errs[2]).ln() / (tols[0] / tols[2]).ln();
    assert!(
        (0.5..0.85).contains(&slope),
        "errors {errs:?}: slope {slope}, predicted 2/3"
    );
    assert!(errs[2] < errs[1] && errs[1] < errs[0], "{errs:?}");
}

/// Two overlapping particles: the gap s = 1 − r/D obeys ds/dt = −(4/D²) s exactly (a
/// quadratic well with one eigenvalue, 4/D², which the Gershgorin bound gives exactly). An
/// s-stage step with h·ρ just inside β(s) damps it; outside (1.3 β: the damped polynomials dip
/// below 1 just past β for few stages), it grows.
#[test]
fn stable_up_to_the_bound_on_a_stiff_quadratic_well() {
    for stages in [3u32, 10, 40] {
        let c = Coefficients::new(stages);
        for (frac, stable) in [(0.98, true), (1.3, false)] {
            let bx = PeriodicBox::<2>::new(20.0);
            let d = 2.4;
            let mut sys = System::new(bx, &[[5.0, 5.0], [6.6, 5.0]], &[1.0, 1.4], 0.3)
                .expect("two particles");
            let (_, rho) = sys.compute_forces_and_stiffness();
            assert!(
                (rho - sys.stiffness_bound()).abs() < 1e-9,
                "fused and reference bounds"
            );
            assert!((rho - 4.0 / (d * d)).abs() < 1e-9, "ρ bound {rho}");
            let h = frac * beta(stages) / rho;
            let gap = |sys: &System<2>| {
                let f = sys.frame(0, 0.0);
                (1.0 - (f.unwrapped(1)[0] - f.unwrapped(0)[0]).abs() / d).abs()
            };
            let g0 = gap(&sys);
            for _ in 0..20 {
                sys.compute_forces();
                sys.rkc_begin();
                sys.rkc_attempt(h, &c, ErrorNorm::Max).expect("attempt");
            }
            let g = gap(&sys);
            if stable {
                assert!(g < g0, "s = {stages}, hρ = {frac}β: gap {g0} → {g}");
            } else {
                assert!(g > g0, "s = {stages}, hρ = {frac}β: gap {g0} → {g}");
            }
        }
    }
}

/// The bound the force pass forms along the way equals the reference pass's on a dense
/// random configuration (d = 2), for 1 and 3 threads alike.
#[test]
fn fused_stiffness_bound_equals_the_reference() {
    let c = rkc_config(4096, 3.0, 1e-3, 2);
    let (_, _, mut sys) = go(c, &Schedule::default());
    let reference = sys.stiffness_bound();
    let (_, one) = with_threads(1, || sys.compute_forces_and_stiffness());
    let (_, three) = with_threads(3, || sys.compute_forces_and_stiffness());
    assert_eq!(one.to_bits(), three.to_bits());
    assert!(
        reference >= one && reference - one < 1e-6,
        "{reference} vs {one}"
    );
    assert!(
        one > 4.0,
        "a jammed packing has particles with several contacts: {one}"
    );
}

/// The two-particle closed form s(t) = s₀ e^{−4t/D²} through the adaptive RKC loop: every
/// row within a few tolerances of it, and the error estimate of the accepted steps below the
/// tolerance.
#[test]
fn two_particles_follow_the_closed_form() {
    let dir = std::env::temp_dir().join(format!("softjam-rkc-two-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let path = dir.join("two.csv");
    std::fs::write(&path, "x,y,radius\n5,5,1\n6.6,5,1.4\n").expect("write");
    let mut c = rkc_config(2, 20.0, 1e-7, 1);
    c.rkc.norm = ErrorNorm::Max;
    c.init.kind = softjam_sim::InitKind::File;
    c.init.path = Some(path);
    c.init.box_side = Some(20.0);
    let (keep, s, _) = go(c, &Schedule::new(vec![1.0, 5.0, 10.0]));
    assert_eq!(s.reason, StopReason::ReachedEnd);
    let d = 2.4f64;
    let s0 = 1.0 - 1.6 / d;
    // The gap D·s is the difference of two positions, so its local error is at most twice the
    // per-particle estimate, and the flow only damps earlier errors: the deviation stays below
    // the sum of twice the accepted estimates so far (if the estimate undervalued the true
    // error, this would fail).
    let mut budget = 1e-15;
    for row in &keep.diags {
        if row.stages > 0 {
            assert!(row.error <= 1e-7, "error {} over tol", row.error);
            budget += 2.0 * row.error;
        }
        let s = (2.0 * row.energy).sqrt();
        let exact = s0 * (-4.0 * row.t / (d * d)).exp();
        assert!(
            (d * (s - exact)).abs() <= budget,
            "t = {}: {s} vs {exact} (budget {budget})",
            row.t
        );
    }
    // Frames land exactly on their times.
    let times: Vec<f64> = keep.frames.iter().map(|f| f.t).collect();
    assert_eq!(times, vec![1.0, 5.0, 10.0]);
    assert_eq!(keep.diags.last().map(|r| r.t), Some(20.0));
}

/// V(t_b) − V(t_a) = −∫ v_rms² dt on the recorded rows (trapezoid rule), for a dense system
/// from a random start, from t = 1 on.
#[test]
fn energy_falls_at_the_rate_v_rms_squared() {
    let (keep, s, _) = go(rkc_config(1024, 200.0, 1e-4, 3), &Schedule::default());
    assert_eq!(s.reason, StopReason::ReachedEnd);
    let rows: Vec<&Diagnostics> = keep.diags.iter().filter(|d| d.t >= 1.0).collect();
    let integral: f64 = rows
        .windows(2)
        .map(|w| 0.5 * (w[1].t - w[0].t) * (w[0].v_rms.powi(2) + w[1].v_rms.powi(2)))
        .sum();
    let drop = rows[0].energy - rows[rows.len() - 1].energy;
    assert!(
        (drop - integral).abs() < 0.01 * drop,
        "ΔV = {drop}, ∫ v_rms² dt = {integral}"
    );
    for w in rows.windows(2) {
        assert!(w[1].energy <= w[0].energy, "V rose at t = {}", w[1].t);
    }
    // Steps grow: the last ones are far longer than Euler's cap.
    let last_dt = keep.diags[keep.diags.len() - 2].dt;
    assert!(last_dt > 0.3, "last step {last_dt}");
}

/// The same bits on 1 and 3 threads, rebuilds between stages included.
#[test]
fn bit_identical_for_any_thread_count() {
    let c = rkc_config(4096, 30.0, 1e-3, 7);
    let a = with_threads(1, || go(c.clone(), &Schedule::default()));
    let b = with_threads(3, || go(c.clone(), &Schedule::default()));
    assert_eq!(bits(&a.0.diags), bits(&b.0.diags));
    assert_eq!(a.2.positions(), b.2.positions());
    assert!(a.2.rebuilds() > 3);
}

/// Interrupted after some rows and resumed from the checkpoint it wrote: the rows after the
/// checkpoint are those of the uninterrupted run, bit for bit.
#[test]
fn resume_continues_bit_for_bit() {
    static STOP: AtomicBool = AtomicBool::new(false);
    let c = rkc_config(1024, 50.0, 1e-3, 11);
    let frames = Schedule::new(vec![5.0, 20.0]);
    let (whole, _, _) = go(c.clone(), &frames);
    let plan = c.validate().expect("valid");
    let conf = configuration::<2>(&plan).expect("configuration");
    let mut sys = initial_system(&plan, &conf).expect("system");
    let mut first = Keep {
        stop_after: Some((40, &STOP)),
        ..Keep::default()
    };
    let s = run(
        &plan,
        &mut sys,
        &frames,
        &mut [&mut first],
        &STOP,
        Start::default(),
    )
    .expect("run");
    assert_eq!(s.reason, StopReason::Interrupted);
    let cp = first
        .checkpoints
        .last()
        .expect("a checkpoint on interruption")
        .clone();
    let mut sys = System::restore(&cp).expect("restore");
    let mut second = Keep::default();
    let s = run(
        &plan,
        &mut sys,
        &frames,
        &mut [&mut second],
        &AtomicBool::new(false),
        Start::from_checkpoint(&cp),
    )
    .expect("resume");
    assert_eq!(s.reason, StopReason::ReachedEnd);
    let mut joined: Vec<Diagnostics> = first
        .diags
        .iter()
        .filter(|d| d.step < cp.step)
        .copied()
        .collect();
    joined.extend(second.diags.iter().copied());
    assert_eq!(bits(&joined), bits(&whole.diags));
    let t: Vec<f64> = second.frames.iter().map(|f| f.t).collect();
    assert!(t.contains(&20.0));
}

/// A tolerance no step can meet: the run says so and stops, with its last row, instead of
/// looping.
#[test]
fn an_unmeetable_tolerance_stops_the_run_cleanly() {
    let (keep, s, _) = go(rkc_config(256, 10.0, 1e-30, 1), &Schedule::default());
    assert_eq!(s.reason, StopReason::ToleranceNotMet);
    assert!(!s.reason.is_success());
    let last = keep.diags.last().expect("a last row");
    assert!(
        last.rejected >= 5,
        "{} rejections before giving up",
        last.rejected
    );
    assert_eq!(last.t, 0.0);
    assert!(s.reason.to_string().contains("rkc.tol"));
}

/// λ_max of the contact stiffness matrix K (normal parts of the contacts, 2/D² each) by a long
/// power iteration from a fixed start, independent of the integrator's.
fn largest_contact_eigenvalue(sys: &System<2>, iterations: usize) -> f64 {
    let (pos, radii, bx) = (sys.positions(), sys.radii(), sys.box_());
    let mut contacts = Vec::new();
    for i in 0..pos.len() {
        for &j in sys.list().half_neighbours(i) {
            let j = j as usize;
            let d = bx.delta(&pos[i], &pos[j]);
            let r2 = d[0] * d[0] + d[1] * d[1];
            let dij = radii[i] + radii[j];
            if r2 < dij * dij {
                let r = r2.sqrt();
                contacts.push((i, j, [d[0] / r, d[1] / r], 2.0 / (dij * dij)));
            }
        }
    }
    let mut v: Vec<[f64; 2]> = (0..pos.len())
        .map(|i| [((i * 7 % 13) as f64) - 6.0, ((i * 5 % 11) as f64) - 5.0])
        .collect();
    let mut lambda = 0.0;
    for _ in 0..iterations {
        let mut w = vec![[0.0; 2]; v.len()];
        for &(i, j, n, k) in &contacts {
            let p = k * (n[0] * (v[i][0] - v[j][0]) + n[1] * (v[i][1] - v[j][1]));
            for a in 0..2 {
                w[i][a] += p * n[a];
                w[j][a] -= p * n[a];
            }
        }
        let vv: f64 = v.iter().map(|x| x[0] * x[0] + x[1] * x[1]).sum();
        let ww: f64 = w.iter().map(|x| x[0] * x[0] + x[1] * x[1]).sum();
        lambda = (ww / vv).sqrt();
        let norm = ww.sqrt();
        v = w.iter().map(|x| [x[0] / norm, x[1] / norm]).collect();
    }
    lambda
}

/// The stage count's ρ: the power iteration carried from step to step (one iteration in each
/// step's last force pass) tracks the largest eigenvalue of the contact stiffness matrix on an
/// aging packing, so the stages follow ρ itself rather than the Gershgorin bound, which is
/// more than twice as large there; with its safety factor it still covers ρ.
#[test]
fn stage_count_follows_the_largest_stiffness_eigenvalue() {
    let (keep, _, mut sys) = go(rkc_config(4096, 300.0, 1e-3, 3), &Schedule::default());
    let (estimate, iterations) = sys.stiffness_estimate();
    assert!(
        iterations as usize + 1 >= keep.diags.len(),
        "one iteration a step"
    );
    let (_, bound) = sys.compute_forces_and_stiffness();
    let lambda = largest_contact_eigenvalue(&sys, 3000);
    // From below (one iteration a step behind a matrix that changes), and close.
    assert!(
        estimate <= 1.001 * lambda && estimate > 0.85 * lambda,
        "estimate {estimate} against λ_max(K) = {lambda}"
    );
    let rho = sys.rho_for_stages(bound);
    assert!(
        rho >= lambda && rho <= bound,
        "ρ used {rho}, λ_max {lambda}, bound {bound}"
    );
    assert!(
        lambda < 0.6 * bound,
        "λ_max {lambda} against the bound {bound}"
    );
    // The rows report the ρ the next step's stages came from.
    let last = keep.diags.last().expect("rows");
    assert_eq!(last.rho.to_bits(), rho.to_bits());
}
