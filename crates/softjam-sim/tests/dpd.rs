//! The DPD drag checked as physics: the motion of a pair, Galilean invariance, momentum, the
//! energy balance, and the solver against a dense direct solve.

use softjam_core::{Frame, PeriodicBox, Vector};
use softjam_sim::dpd::{Params, Solver, Weight};
use softjam_sim::init::{configuration, initial_system};
use softjam_sim::{
    run, Diagnostics, DragKind, Observer, ObserverError, RunConfig, Schedule, System,
};
use std::sync::atomic::AtomicBool;

fn params(zeta0: f64) -> Params {
    Params {
        zeta: 1.0,
        zeta0,
        weight: Weight::Contact,
        range: 0.0,
        tolerance: 1e-12,
        max_iterations: 10_000,
    }
}

fn packing(n: u64, phi: f64, seed: u64) -> System<2> {
    let c = RunConfig {
        n,
        phi,
        seed,
        ..RunConfig::default()
    };
    let plan = c.validate().expect("valid config");
    let conf = configuration::<2>(&plan).expect("configuration");
    initial_system(&plan, &conf).expect("system")
}

/// The velocities of the system's current forces under the drag `p`.
fn solve(sys: &System<2>, p: &Params) -> (Vec<Vector<2>>, Solver<2>) {
    let mut solver = Solver::default();
    let f = sys.true_forces().to_vec();
    let mut v = vec![[0.0; 2]; sys.len()];
    let s = solver.solve(
        p,
        sys.positions(),
        sys.radii(),
        sys.list(),
        sys.box_(),
        &f,
        &mut v,
    );
    assert!(s.converged, "{s:?}");
    (v, solver)
}

fn norm(x: &[Vector<2>]) -> f64 {
    x.iter()
        .map(|v| v[0] * v[0] + v[1] * v[1])
        .sum::<f64>()
        .sqrt()
}

fn sub(a: &[Vector<2>], b: &[Vector<2>]) -> Vec<Vector<2>> {
    a.iter()
        .zip(b)
        .map(|(x, y)| [x[0] - y[0], x[1] - y[1]])
        .collect()
}

/// Two disks in contact along x: by symmetry v_1 = −v_2, so the drag equations give
/// dr/dt = 2F/(2ζw + ζ₀) with F = (2/D)(1 − r/D), i.e. s = 1 − r/D decays as
/// exp(−4t / ((2ζ + ζ₀) D²)) for w = 1; the centre of mass stays where it is.
#[test]
fn a_pair_in_contact_relaxes_as_the_closed_form_and_its_centre_stays() {
    for zeta0 in [0.0, 0.5] {
        let bx = PeriodicBox::<2>::new(20.0);
        let (r1, r2) = (1.0, 1.4);
        let d = r1 + r2;
        let s0 = 0.2;
        let x = [[8.0, 10.0], [8.0 + d * (1.0 - s0), 10.0]];
        let mut sys = System::new(bx, &x, &[r1, r2], 0.3).expect("system");
        sys.set_drag(Some(params(zeta0)));
        let centre = |s: &System<2>| {
            let p = s.positions();
            [(p[0][0] + p[1][0]) / 2.0, (p[0][1] + p[1][1]) / 2.0]
        };
        let c0 = centre(&sys);
        let (dt, t_end) = (1e-3, 2.0);
        let steps = (t_end / dt) as usize;
        for _ in 0..steps {
            sys.compute_forces();
            sys.advance(dt, None).expect("advance");
        }
        let p = sys.positions();
        let r = (p[0][0] - p[1][0]).abs();
        let s = 1.0 - r / d;
        let want = s0 * (-4.0 * t_end / ((2.0 + zeta0) * d * d)).exp();
        // Euler's global error is O(Δt): a relative 1e-3 at this Δt.
        assert!(
            ((s - want) / want).abs() < 2e-3,
            "zeta0 = {zeta0}: s = {s}, closed form {want}"
        );
        // Against the solvent drag's exp(−4t/D²) the rate differs by 2 + ζ₀: a test that
        // could not tell the two drags apart would pass either way.
        let solvent = s0 * (-4.0 * t_end / (d * d)).exp();
        assert!(((s - solvent) / solvent).abs() > 0.1);
        let c = centre(&sys);
        for a in 0..2 {
            assert!(
                (c[a] - c0[a]).abs() < 1e-12,
                "centre moved: {c:?} from {c0:?}"
            );
        }
    }
}

/// With ζ₀ = 0, adding one velocity u to every particle leaves the residual F − A v unchanged
/// to round-off; with the solvent drag (ζ v = F) and with ζ₀ > 0 it changes by ζ₀ u per particle.
#[test]
fn the_drag_without_background_is_galilean_invariant() {
    let sys = packing(512, 0.9, 3);
    let u = [0.37, -0.21];
    let f = sys.true_forces().to_vec();
    for zeta0 in [0.0, 0.1] {
        let p = params(zeta0);
        let (v, mut solver) = solve(&sys, &p);
        let shifted: Vec<Vector<2>> = v.iter().map(|x| [x[0] + u[0], x[1] + u[1]]).collect();
        let r0 = sub(&f, &solver.multiply(zeta0, &v));
        let r1 = sub(&f, &solver.multiply(zeta0, &shifted));
        let change = norm(&sub(&r1, &r0));
        let u_norm = (u[0] * u[0] + u[1] * u[1]).sqrt() * (sys.len() as f64).sqrt();
        if zeta0 == 0.0 {
            assert!(change < 1e-12 * norm(&f), "residual changed by {change}");
        } else {
            assert!(((change - zeta0 * u_norm) / (zeta0 * u_norm)).abs() < 1e-9);
        }
    }
    // The solvent drag's residual F − v changes by u itself.
    let v: Vec<Vector<2>> = f.clone();
    let shifted: Vec<Vector<2>> = v.iter().map(|x| [x[0] + u[0], x[1] + u[1]]).collect();
    let change = norm(&sub(&sub(&f, &shifted), &sub(&f, &v)));
    assert!(change > 0.1);
}

/// The drag forces −A v are pair forces along r̂_ij, equal and opposite: with ζ₀ = 0 they sum
/// to zero for any v, and the solution has no mean velocity.
#[test]
fn the_drag_conserves_momentum_and_leaves_no_mean_velocity() {
    let sys = packing(512, 0.9, 5);
    let (v, mut solver) = solve(&sys, &params(0.0));
    let x: Vec<Vector<2>> = (0..sys.len())
        .map(|i| [(i as f64 * 0.37).sin(), (i as f64 * 0.11).cos()])
        .collect();
    let ax = solver.multiply(0.0, &x);
    let scale = norm(&ax);
    for a in 0..2 {
        let total: f64 = ax.iter().map(|y| y[a]).sum();
        assert!(total.abs() < 1e-12 * scale, "Σ (A x)_{a} = {total}");
        let mean: f64 = v.iter().map(|y| y[a]).sum::<f64>() / v.len() as f64;
        assert!(mean.abs() < 1e-14, "mean velocity {mean}");
    }
}

/// CG against Gaussian elimination on the dense 2N × 2N matrix, assembled here from every
/// pair of particles (not from the neighbour list the solver uses), for the drag between
/// contacts and for one reaching 0.2 beyond them (which pairs out of contact must join).
#[test]
fn conjugate_gradients_agree_with_a_dense_solve() {
    for range in [0.0, 0.2] {
        dense_check(range);
    }
}

fn dense_check(range: f64) {
    let sys = packing(48, 0.9, 7);
    let zeta0 = 0.1;
    let (v, _) = solve(
        &sys,
        &Params {
            range,
            ..params(zeta0)
        },
    );
    let mut beyond = 0;
    let (x, radii, bx) = (sys.positions(), sys.radii(), sys.box_());
    let n = sys.len();
    let m = 2 * n;
    let mut a = vec![vec![0.0; m]; m];
    for i in 0..n {
        a[2 * i][2 * i] += zeta0;
        a[2 * i + 1][2 * i + 1] += zeta0;
        for j in 0..n {
            if i == j {
                continue;
            }
            let d = bx.delta(&x[i], &x[j]);
            let r2 = d[0] * d[0] + d[1] * d[1];
            let contact = radii[i] + radii[j];
            if r2 >= (contact + range) * (contact + range) {
                continue;
            }
            beyond += usize::from(r2 >= contact * contact);
            for p in 0..2 {
                for q in 0..2 {
                    let b = d[p] * d[q] / r2;
                    a[2 * i + p][2 * i + q] += b;
                    a[2 * i + p][2 * j + q] -= b;
                }
            }
        }
    }
    assert_eq!(
        beyond > 0,
        range > 0.0,
        "{beyond} pairs out of contact in reach"
    );
    let f = sys.true_forces();
    let mut rhs: Vec<f64> = f.iter().flat_map(|y| [y[0], y[1]]).collect();
    // Gaussian elimination with partial pivoting.
    for col in 0..m {
        let piv = (col..m)
            .max_by(|&p, &q| a[p][col].abs().total_cmp(&a[q][col].abs()))
            .expect("rows");
        a.swap(col, piv);
        rhs.swap(col, piv);
        for row in col + 1..m {
            let k = a[row][col] / a[col][col];
            for c in col..m {
                a[row][c] -= k * a[col][c];
            }
            rhs[row] -= k * rhs[col];
        }
    }
    let mut sol = vec![0.0; m];
    for row in (0..m).rev() {
        let s: f64 = (row + 1..m).map(|c| a[row][c] * sol[c]).sum();
        sol[row] = (rhs[row] - s) / a[row][row];
    }
    let scale = sol.iter().fold(0.0f64, |s, x| s.max(x.abs()));
    for i in 0..n {
        for p in 0..2 {
            let diff = (v[i][p] - sol[2 * i + p]).abs();
            assert!(
                diff < 1e-9 * scale,
                "v[{i}][{p}] = {} vs {}",
                v[i][p],
                sol[2 * i + p]
            );
        }
    }
}

#[derive(Default)]
struct Keep {
    diags: Vec<Diagnostics>,
    frames: Vec<Frame<2>>,
}

impl Observer<2> for Keep {
    fn diagnostics(&mut self, d: &Diagnostics) -> Result<(), ObserverError> {
        self.diags.push(*d);
        Ok(())
    }
    fn frame(&mut self, f: &std::sync::Arc<Frame<2>>) -> Result<(), ObserverError> {
        self.frames.push((**f).clone());
        Ok(())
    }
}

fn dpd_run(zeta0: f64, threads: usize, n: u64, t_end: f64) -> Keep {
    dpd_run_with(zeta0, threads, n, t_end, softjam_sim::IntegratorKind::Euler)
}

/// A DPD run of N packed at φ = 0.9 (seed 2) to `t_end`.
fn dpd_config(
    zeta0: f64,
    n: u64,
    t_end: f64,
    integrator: softjam_sim::IntegratorKind,
) -> RunConfig {
    let mut c = RunConfig {
        integrator,
        n,
        phi: 0.9,
        seed: 2,
        t_end,
        drag: DragKind::Dpd,
        ..RunConfig::default()
    };
    c.dpd.zeta0 = zeta0;
    c
}

fn dpd_run_with(
    zeta0: f64,
    threads: usize,
    n: u64,
    t_end: f64,
    integrator: softjam_sim::IntegratorKind,
) -> Keep {
    let frames = Schedule::new(vec![t_end / 10.0, t_end / 2.0, t_end]);
    let (r, keep) = run_on(threads, dpd_config(zeta0, n, t_end, integrator), &frames);
    r.expect("run");
    keep
}

/// The run of `c` from its initial configuration on `threads` threads, and what it recorded.
fn run_on(
    threads: usize,
    c: RunConfig,
    frames: &Schedule,
) -> (Result<softjam_sim::RunSummary, softjam_sim::SimError>, Keep) {
    let plan = c.validate().expect("valid config");
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .expect("pool")
        .install(|| {
            let conf = configuration::<2>(&plan).expect("configuration");
            let mut sys = initial_system(&plan, &conf).expect("system");
            let mut keep = Keep::default();
            let r = run(
                &plan,
                &mut sys,
                frames,
                &mut [&mut keep],
                &AtomicBool::new(false),
                Default::default(),
            );
            (r, keep)
        })
}

/// Energy balance: over a run the energy lost, V(0) − V(t), equals ∫ (1/N) Σ F·v dt (the
/// trapezoid rule over the recorded steps) to the integrator's O(Δt), and step by step the
/// measured dV/dt matches −power; −v_rms², the solvent drag's identity, does not.
#[test]
fn the_energy_falls_at_the_rate_the_drag_dissipates() {
    let keep = dpd_run(0.05, 2, 512, 20.0);
    let d = &keep.diags;
    assert!(d.len() > 50);
    let lost = d[0].energy - d[d.len() - 1].energy;
    let dissipated: f64 = d
        .windows(2)
        .map(|w| (w[1].t - w[0].t) * (w[0].power + w[1].power) / 2.0)
        .sum();
    assert!(
        ((lost - dissipated) / lost).abs() < 0.01,
        "energy lost {lost}, dissipated {dissipated}"
    );
    let mut rel: Vec<f64> = d
        .windows(2)
        .map(|w| {
            let mid = -(w[0].power + w[1].power) / 2.0;
            ((w[1].dv_dt - mid) / mid).abs()
        })
        .collect();
    rel.sort_by(f64::total_cmp);
    let median = rel[rel.len() / 2];
    assert!(median < 0.01, "median relative misfit of dV/dt: {median}");
    let solvent: f64 = d
        .windows(2)
        .map(|w| (w[1].t - w[0].t) * (w[0].v_rms.powi(2) + w[1].v_rms.powi(2)) / 2.0)
        .sum();
    assert!(
        ((lost - solvent) / lost).abs() > 0.2,
        "∫ v_rms² dt = {solvent} would balance too (lost {lost})"
    );
    for w in d.iter().skip(1) {
        assert!(w.cg_residual <= 1e-6 && w.cg_iterations > 0, "{w:?}");
    }
}

#[test]
fn a_dpd_run_is_the_same_bits_for_any_number_of_threads() {
    for zeta0 in [0.0, 0.05] {
        let (a, b) = (dpd_run(zeta0, 1, 3000, 1.0), dpd_run(zeta0, 2, 3000, 1.0));
        assert_eq!(a.frames.len(), 3);
        assert_eq!(a.frames, b.frames);
        let bits = |k: &Keep| -> Vec<(u64, u64, u64)> {
            k.diags
                .iter()
                .map(|d| (d.energy.to_bits(), d.v_max.to_bits(), d.power.to_bits()))
                .collect()
        };
        assert_eq!(bits(&a), bits(&b));
    }
}

#[test]
fn dpd_options_outside_their_range_are_named() {
    let bad = |f: &dyn Fn(&mut RunConfig), field: &str| {
        let mut c = RunConfig {
            drag: DragKind::Dpd,
            ..RunConfig::default()
        };
        f(&mut c);
        let e = c.validate().expect_err("invalid").to_string();
        assert!(e.contains(field), "{e}");
    };
    bad(&|c| c.dpd.zeta = 0.0, "dpd.zeta");
    bad(&|c| c.dpd.zeta0 = -1.0, "dpd.zeta0");
    bad(&|c| c.dpd.tolerance = 0.0, "dpd.tolerance");
    bad(&|c| c.dpd.range = -0.1, "dpd.range");
    // The list keeps the pairs within R_i + R_j + range only for range below the skin.
    bad(&|c| c.dpd.range = c.skin, "dpd.range");
    bad(&|c| c.dpd.weight = Weight::GrootWarren, "dpd.zeta0");
    bad(
        &|c| {
            c.integrator = softjam_sim::IntegratorKind::Rkc;
            c.dpd.weight = Weight::GrootWarren;
            c.dpd.zeta0 = 0.1;
        },
        "dpd.weight",
    );
    bad(
        &|c| {
            c.temperature = 1e-4;
            c.dt = Some(0.01);
        },
        "temperature",
    );
    let mut c = RunConfig::default();
    c.dpd.zeta0 = 0.1;
    let e = c
        .validate()
        .expect_err("dpd table without dpd drag")
        .to_string();
    assert!(e.contains("dpd"), "{e}");
}

/// A solvent-drag run file written back has no drag keys, so its run key (a hash of that
/// text) is the one it had before the DPD drag existed; a DPD one round-trips.
#[test]
fn the_drag_keys_are_written_only_when_they_are_not_the_default() {
    let text = RunConfig::default().to_toml().expect("toml");
    assert!(!text.contains("drag") && !text.contains("dpd"), "{text}");
    let mut c = RunConfig {
        drag: DragKind::Dpd,
        ..RunConfig::default()
    };
    c.dpd.zeta0 = 0.25;
    let text = c.to_toml().expect("toml");
    // Runs from before `range` existed keep their text, so their keys.
    assert!(!text.contains("range"), "{text}");
    let back = RunConfig::from_toml(&text).expect("parses");
    assert_eq!(back, c);
    c.dpd.range = 0.2;
    let back = RunConfig::from_toml(&c.to_toml().expect("toml")).expect("parses");
    assert_eq!(back, c);
}

/// The stabilized integrator with the DPD drag on the pair of the closed form: two disks at
/// overlap s₀ = 0.2 relax as s₀ exp(−4t/((2ζ + ζ₀)D²)) through the run loop, to t = 20 (where
/// s has fallen by e^−6.9 for ζ₀ = 0), with steps longer than the Euler cap.
#[test]
fn the_stabilized_integrator_relaxes_a_dpd_pair_as_the_closed_form() {
    let dir = std::env::temp_dir().join(format!("softjam-dpd-pair-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let path = dir.join("two.csv");
    let d = 2.4f64;
    let s0 = 0.2;
    std::fs::write(
        &path,
        format!("x,y,radius\n5,5,1\n{},5,1.4\n", 5.0 + d * (1.0 - s0)),
    )
    .expect("write");
    for zeta0 in [0.0, 0.5] {
        let mut c = RunConfig {
            n: 2,
            t_end: 20.0,
            drag: DragKind::Dpd,
            integrator: softjam_sim::IntegratorKind::Rkc,
            ..RunConfig::default()
        };
        c.rkc.tol = Some(1e-7);
        c.dpd.zeta0 = zeta0;
        c.dpd.tolerance = 1e-12;
        c.init.kind = softjam_sim::InitKind::File;
        c.init.path = Some(path.clone());
        c.init.box_side = Some(20.0);
        let plan = c.validate().expect("valid");
        let conf = configuration::<2>(&plan).expect("configuration");
        let mut sys = initial_system(&plan, &conf).expect("system");
        let mut keep = Keep::default();
        run(
            &plan,
            &mut sys,
            &Schedule::new(vec![5.0, 20.0]),
            &mut [&mut keep],
            &AtomicBool::new(false),
            Default::default(),
        )
        .expect("run");
        let rate = 4.0 / ((2.0 + zeta0) * d * d);
        for f in &keep.frames {
            let r = (f.positions[0][0] - f.positions[1][0]).abs();
            let s = 1.0 - r / d;
            let want = s0 * (-rate * f.t).exp();
            // The tolerance bounds each step's displacement error (units of R_s), so the
            // error of s is absolute: a few 1e-7 per unit time.
            assert!(
                (s - want).abs() < 1e-6 + 1e-4 * want,
                "zeta0 = {zeta0}, t = {}: s = {s}, closed form {want}",
                f.t
            );
        }
        let longest = keep.diags.iter().fold(0.0f64, |m, r| m.max(r.dt));
        // Beyond the Euler cap of 0.1, at this tight tolerance.
        assert!(longest > 0.1, "steps up to {longest}");
    }
}

/// The stabilized integrator with the DPD drag: the same bits for any thread count, and the
/// same relaxation as Euler's (energies at t = 20 within 2 %, from one start).
#[test]
fn a_stabilized_dpd_run_is_thread_independent_and_agrees_with_euler() {
    use softjam_sim::IntegratorKind::{Euler, Rkc};
    let (a, b) = (
        dpd_run_with(0.05, 1, 3000, 20.0, Rkc),
        dpd_run_with(0.05, 2, 3000, 20.0, Rkc),
    );
    assert_eq!(a.frames, b.frames);
    let e = dpd_run_with(0.05, 2, 3000, 20.0, Euler);
    let (vr, ve) = (
        a.diags.last().expect("rows").energy,
        e.diags.last().expect("rows").energy,
    );
    assert!(((vr - ve) / ve).abs() < 0.02, "V(20): rkc {vr}, euler {ve}");
}

/// A stabilized DPD step solves once per stage: its row carries those solves' iterations
/// added, the largest final residual (within the tolerance) and the power, as an Euler row
/// carries its one solve; and a solve that misses the tolerance stops the run with the
/// error that names it, instead of going into a stage unconverged.
#[test]
fn a_stabilized_dpd_step_reports_its_solves_and_stops_on_one_that_fails() {
    let go = |max_iterations: u32| {
        let mut c = dpd_config(0.05, 1024, 20.0, softjam_sim::IntegratorKind::Rkc);
        c.dpd.max_iterations = max_iterations;
        run_on(2, c, &Schedule::new(vec![20.0]))
    };
    let (r, keep) = go(10_000);
    r.expect("run");
    let d = &keep.diags;
    let steps = &d[..d.len() - 1];
    assert!(steps.len() > 5);
    for (k, row) in steps.iter().enumerate() {
        // Each step solves at least once per stage; the next row's stages are this step's.
        let stages = d[k + 1].stages;
        assert!(stages >= 1, "row {k}: {stages} stages");
        assert!(
            row.cg_iterations >= stages,
            "row {k}: {} iterations for {stages} stages",
            row.cg_iterations
        );
        assert!(
            row.cg_residual <= 1e-6,
            "row {k}: residual {}",
            row.cg_residual
        );
        assert!(
            row.power.is_finite() && row.power > 0.0,
            "row {k}: power {}",
            row.power
        );
    }
    let (r, _) = go(2);
    let e = r.expect_err("two CG iterations cannot reach 1e-6");
    assert!(e.to_string().contains("did not converge"), "{e}");
}

/// With `range` > 0 the drag reaches pairs out of contact, which the neighbour list holds only
/// because its displacement criterion counts skin − range, and past that it is kept only
/// while no pair outside it is that close: every pair within R_i + R_j + range (found here by
/// brute force) is in the list at every step of a DPD run, lists kept past the criterion
/// included.
#[test]
fn the_list_holds_every_pair_within_the_drags_reach() {
    let range = 0.25;
    let mut sys = packing(256, 0.9, 4);
    sys.start_drag(Some(Params {
        range,
        tolerance: 1e-8,
        ..params(0.1)
    }))
    .expect("rebuild");
    let builds = sys.rebuilds();
    let mut out_of_contact = 0;
    for step in 0..400 {
        sys.forces_and_advance(0.05).expect("step");
        let listed: std::collections::HashSet<(u32, u32)> = sys
            .list()
            .pair_firsts()
            .iter()
            .zip(sys.list().pair_seconds())
            .map(|(&a, &b)| (a.min(b), a.max(b)))
            .collect();
        let (x, radii, bx) = (sys.positions(), sys.radii(), sys.box_());
        for i in 0..x.len() {
            for j in 0..i {
                let d = bx.delta(&x[i], &x[j]);
                let r = (d[0] * d[0] + d[1] * d[1]).sqrt();
                let contact = radii[i] + radii[j];
                if r < contact + range {
                    assert!(
                        listed.contains(&(j as u32, i as u32)),
                        "step {step}: pair ({j}, {i}) at r − D = {} is not in the list",
                        r - contact
                    );
                    out_of_contact += usize::from(r >= contact);
                }
            }
        }
    }
    assert!(out_of_contact > 0, "no pair in reach was out of contact");
    assert!(
        sys.kept_past_skin() > 0,
        "no list was kept past its criterion"
    );
    assert!(
        sys.rebuilds() > builds + 2,
        "the list was rebuilt {} times",
        sys.rebuilds() - builds
    );
}
