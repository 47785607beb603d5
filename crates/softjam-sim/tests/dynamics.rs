//! The integrator checked as physics.

use softjam_core::{box_length, species_radii, Frame, PeriodicBox};
use softjam_sim::config::{Cap, CapWord};
use softjam_sim::init::{configuration, initial_system};
use softjam_sim::{
    run, Diagnostics, InitKind, Observer, ObserverError, RunConfig, Schedule, StopReason, System,
};
use std::sync::atomic::AtomicBool;

#[derive(Default)]
struct Keep {
    diags: Vec<Diagnostics>,
    frames: Vec<Frame<2>>,
    tracers: Vec<softjam_core::TracerSample<2>>,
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
    fn tracers(&mut self, s: &softjam_core::TracerSample<2>) -> Result<(), ObserverError> {
        self.tracers.push(s.clone());
        Ok(())
    }
}

fn run_config(c: RunConfig, frames: &Schedule) -> (Keep, softjam_sim::RunSummary) {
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
        Default::default(),
    )
    .expect("run");
    (keep, s)
}

/// `f` on a pool of that many threads.
fn with_threads<T: Send>(threads: usize, f: impl FnOnce() -> T + Send) -> T {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .expect("pool")
        .install(f)
}

fn two_particles(r0: f64) -> (System<2>, f64) {
    let bx = PeriodicBox::<2>::new(20.0);
    let sys =
        System::new(bx, &[[5.0, 5.0], [5.0 + r0, 5.0]], &[1.0, 1.4], 0.3).expect("box is wide");
    (sys, 2.4)
}

/// s = 1 − r/D obeys s_{n+1} = s_n (1 − 4Δt/D²) under Euler, for each step's own Δt.
#[test]
fn two_particle_relaxation_has_its_closed_form() {
    let (mut sys, d) = two_particles(1.5);
    let mut s = 1.0 - 1.5 / d;
    for k in 0..200 {
        let dt = 0.05 + 0.001 * (k % 7) as f64;
        sys.compute_forces();
        sys.advance(dt, None).expect("advance");
        let f = sys.frame(k, 0.0);
        let r = (f.unwrapped(1)[0] - f.unwrapped(0)[0]).abs();
        s *= 1.0 - 4.0 * dt / (d * d);
        assert!(
            ((1.0 - r / d) - s).abs() < 1e-14,
            "step {k}: {} vs {s}",
            1.0 - r / d
        );
    }
}

/// Through the adaptive run loop: V = s²/2 for one pair among N = 2.
#[test]
fn two_particle_relaxation_through_the_adaptive_loop() {
    let dir = std::env::temp_dir().join(format!("softjam-two-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let path = dir.join("two.csv");
    std::fs::write(&path, "x,y,radius\n5,5,1\n6.6,5,1.4\n").expect("write");
    let mut c = RunConfig {
        n: 2,
        a: 0.01,
        t_end: 50.0,
        ..RunConfig::default()
    };
    c.init.kind = InitKind::File;
    c.init.path = Some(path);
    c.init.box_side = Some(20.0);
    let (keep, _) = run_config(c, &Schedule::default());
    let d = 2.4f64;
    for w in keep.diags.windows(2) {
        let (s0, s1) = ((2.0 * w[0].energy).sqrt(), (2.0 * w[1].energy).sqrt());
        let expect = s0 * (1.0 - 4.0 * w[0].dt / (d * d));
        assert!(
            (s1 - expect).abs() < 1e-13,
            "step {}: {s1} vs {expect}",
            w[0].step
        );
    }
    assert!(keep.diags.len() > 50);
}

#[test]
fn energy_never_rises_for_small_a_and_dv_dt_is_minus_v_rms_squared() {
    let c = RunConfig {
        n: 1024,
        a: 0.002,
        t_end: 5.0,
        seed: 3,
        ..RunConfig::default()
    };
    let (keep, s) = run_config(c, &Schedule::default());
    assert_eq!(s.reason, StopReason::ReachedEnd);
    for w in keep.diags.windows(2) {
        assert!(
            w[1].energy <= w[0].energy,
            "V rose at step {}: {} -> {}",
            w[1].step,
            w[0].energy,
            w[1].energy
        );
        // The finite difference over one step against the mean of −v_rms² at its two ends.
        let expect = -0.5 * (w[0].v_rms.powi(2) + w[1].v_rms.powi(2));
        assert!(
            (w[1].dv_dt - expect).abs() < 2e-3 * expect.abs(),
            "step {}: {} vs {expect}",
            w[1].step,
            w[1].dv_dt
        );
    }
    assert!(keep.diags.len() > 100);
}

#[test]
fn one_and_two_threads_are_bit_identical() {
    let go = |threads: usize| {
        let c = RunConfig {
            n: 6000,
            a: 0.05,
            t_end: 3.0,
            seed: 8,
            ..RunConfig::default()
        };
        with_threads(threads, || run_config(c, &Schedule::new(vec![1.0, 3.0])))
    };
    assert_same_run(go(1), go(2));
}

/// Two runs (with 1 and 2 threads) that cross list rebuilds, the same bit for bit: every
/// diagnostics row and every frame.
fn assert_same_run(
    (a, sa): (Keep, softjam_sim::RunSummary),
    (b, _): (Keep, softjam_sim::RunSummary),
) {
    assert!(sa.last.rebuilds > 3, "the test should cross list rebuilds");
    assert_eq!(a.diags.len(), b.diags.len());
    for (x, y) in a.diags.iter().zip(&b.diags) {
        assert_eq!(format!("{x:?}"), format!("{y:?}"));
        assert_eq!(x.energy.to_bits(), y.energy.to_bits());
    }
    assert_eq!(a.frames, b.frames);
}

#[test]
fn frames_land_exactly_on_scheduled_times_and_keep_identities() {
    let c = RunConfig {
        n: 512,
        a: 0.05,
        t_end: 10.0,
        ..RunConfig::default()
    };
    let times = Schedule::log_spaced(0.1, 10.0, 5);
    let (keep, s) = run_config(c, &Schedule::new(times.clone()));
    assert_eq!(s.t, 10.0);
    let got: Vec<f64> = keep.frames.iter().map(|f| f.t).collect();
    assert_eq!(got, times);
    for f in &keep.frames {
        assert_eq!(f.radii, species_radii(512), "identities are stable");
    }
}

#[test]
fn a_run_without_overlaps_ends_at_rest() {
    let dir = std::env::temp_dir().join(format!("softjam-rest-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let path = dir.join("apart.csv");
    std::fs::write(&path, "x,y,radius\n2,2,1\n9,9,1.4\n").expect("write");
    let mut c = RunConfig {
        n: 2,
        ..RunConfig::default()
    };
    c.init.kind = InitKind::File;
    c.init.path = Some(path);
    c.init.box_side = Some(20.0);
    let (keep, s) = run_config(c, &Schedule::default());
    assert_eq!(s.reason, StopReason::AtRest);
    assert_eq!(keep.diags.len(), 1);
    // A dilute uniform quench with the literal a / v_max rule separates every pair in finitely
    // many steps.
    let c = RunConfig {
        n: 64,
        phi: 0.05,
        dt_max: Cap::Word(CapWord::None),
        t_end: 1e6,
        ..RunConfig::default()
    };
    let (_, s) = run_config(c, &Schedule::default());
    assert_eq!(s.reason, StopReason::AtRest);
}

#[test]
fn thermal_swell_ends_at_the_target_packing() {
    let mut c = RunConfig {
        n: 800,
        phi: 0.9,
        t_end: 0.5,
        ..RunConfig::default()
    };
    c.init.kind = InitKind::ThermalSwell;
    c.init.t_equil = 2.0;
    let (keep, _) = run_config(c, &Schedule::new(vec![0.0]));
    let f = &keep.frames[0];
    let radii = species_radii(800);
    for (a, b) in f.radii.iter().zip(&radii) {
        assert!((a - b).abs() < 1e-12);
    }
    assert!((f.box_side - box_length(2, &radii, 0.9)).abs() < 1e-12);
    assert!(
        keep.diags[0].energy > 0.0,
        "swelling to φ = 0.9 makes overlaps"
    );
}

/// Tracer samples hold exactly the tracers and every particle within the radius of one, with
/// the same positions and velocities as a frame taken at the same step.
#[test]
fn tracer_samples_hold_each_tracer_neighbourhood() {
    let mut c = RunConfig {
        n: 3000,
        t_end: 4.0,
        ..RunConfig::default()
    };
    c.record.tracers.count = 7;
    c.record.tracers.every = 1;
    c.record.tracers.windows = vec![[1.0, 3.0]];
    let (keep, _) = run_config(c, &Schedule::new(vec![1.0, 2.0, 3.0]));
    let tracers = softjam_sim::system::choose_tracers(3000, 7, 0);
    assert_eq!(tracers.len(), 7);
    assert!(keep.tracers.iter().all(|s| s.t >= 1.0 && s.t <= 3.0));
    assert_eq!(keep.frames.len(), 3);
    for f in &keep.frames {
        let s = keep
            .tracers
            .iter()
            .find(|s| s.step == f.step)
            .expect("a sample at each frame step");
        let bx = PeriodicBox::<2>::new(f.box_side);
        let mut expect: Vec<u32> = (0..3000u32)
            .filter(|&j| {
                tracers.iter().any(|&i| {
                    let d = bx.delta(&f.positions[i as usize], &f.positions[j as usize]);
                    i == j || d[0] * d[0] + d[1] * d[1] < 9.0
                })
            })
            .collect();
        expect.sort_unstable();
        assert_eq!(s.ids, expect);
        for (k, &id) in s.ids.iter().enumerate() {
            assert_eq!(s.positions[k], f.positions[id as usize]);
            assert_eq!(s.velocities[k], f.velocities[id as usize]);
            assert_eq!(s.images[k], f.images[id as usize]);
        }
    }
}

/// The fused force + move of fixed-step runs is the force pass followed by the Euler step, bit
/// for bit, across list rebuilds, in d = 2 and 3.
fn fused_step_is_the_two_pass_step<const D: usize>(n: usize, phi: f64) {
    let radii = species_radii(n);
    let l = box_length(D, &radii, phi);
    let pos = softjam_sim::init::uniform_positions::<D>(n, l, 4);
    let mut a = System::<D>::new(PeriodicBox::new(l), &pos, &radii, 0.3).expect("system");
    let mut b = a.clone();
    for step in 0..80 {
        let sa = a.compute_forces();
        a.advance(0.05, None).expect("advance");
        let sb = b.forces_and_advance(0.05).expect("fused");
        assert_eq!(format!("{sa:?}"), format!("{sb:?}"), "sums at step {step}");
        assert_eq!(a.rebuilds(), b.rebuilds(), "step {step}");
        assert_eq!(
            a.frame(step, 0.0),
            b.frame(step, 0.0),
            "state after step {step}"
        );
    }
    assert!(a.rebuilds() > 3, "the test should cross list rebuilds");
}

#[test]
fn the_fused_step_is_the_two_pass_step_bit_for_bit() {
    fused_step_is_the_two_pass_step::<2>(3000, 0.9);
    fused_step_is_the_two_pass_step::<3>(3000, 0.7);
}

/// A fixed-step run (which takes the fused path between frames) with 1 and 2 threads.
#[test]
fn fixed_step_runs_are_bit_identical_for_one_and_two_threads() {
    let go = |threads: usize| {
        let c = RunConfig {
            n: 6000,
            dt: Some(0.05),
            t_end: 4.0,
            seed: 9,
            ..RunConfig::default()
        };
        with_threads(threads, || {
            run_config(c, &Schedule::new(vec![1.0, 2.5, 4.0]))
        })
    };
    let one = go(1);
    assert_eq!(one.0.frames.len(), 3);
    assert_same_run(one, go(2));
}

/// The list never misses a contact between rebuilds: along a run from a random start (fast
/// motion, many rebuilds, and lists kept past the displacement criterion while no pair
/// outside them touches), the energy summed over the list is the brute-force energy over all
/// pairs at every step, in d = 2 and 3, on both paths (fused and two-pass).
fn list_keeps_every_contact<const D: usize>(n: usize, phi: f64) {
    let radii = species_radii(n);
    let l = box_length(D, &radii, phi);
    let bx = PeriodicBox::<D>::new(l);
    let pos = softjam_sim::init::uniform_positions::<D>(n, l, 6);
    let mut s = System::<D>::new(bx, &pos, &radii, 0.3).expect("system");
    for step in 0..200 {
        let e = if step % 2 == 0 {
            s.forces_and_advance(0.05).expect("fused").energy
        } else {
            let e = s.compute_forces().energy;
            s.advance(0.05, None).expect("advance");
            e
        };
        // The energy of the positions the forces were taken at: recompute it from the list
        // of the current configuration and by brute force.
        let now = s.compute_forces().energy;
        let all = softjam_core::fields::energy_brute_force(
            &softjam_core::Harmonic,
            s.positions(),
            s.radii(),
            &bx,
        );
        assert!(
            (now - all).abs() <= 1e-12 * all,
            "step {step}: list {now} vs all pairs {all}"
        );
        assert!(e.is_finite());
    }
    assert!(s.rebuilds() > 5, "the test should cross list rebuilds");
    assert!(
        s.kept_past_skin() > 5,
        "the test should keep lists past the displacement criterion ({} times)",
        s.kept_past_skin()
    );
}

#[test]
fn the_list_keeps_every_contact_between_rebuilds() {
    list_keeps_every_contact::<2>(600, 0.9);
    list_keeps_every_contact::<3>(600, 0.7);
}

/// A fixed Δt is never shortened: 600 steps of 0.05 end at t = 30 exactly as a fixed-step
/// code's do, and each frame comes at the first step at or after its scheduled time.
#[test]
fn fixed_steps_keep_their_length_and_frames_come_at_the_first_step_after() {
    let c = RunConfig {
        n: 1024,
        dt: Some(0.05),
        t_end: 30.0,
        ..RunConfig::default()
    };
    let frames = Schedule::new(Schedule::log_spaced(1.0, 30.0, 4));
    let (keep, s) = run_config(c, &frames);
    assert_eq!(s.reason, StopReason::ReachedEnd);
    assert_eq!(s.steps, 600);
    assert_eq!(s.t, 30.0);
    assert!(keep.diags.iter().rev().skip(1).all(|d| d.dt == 0.05));
    assert_eq!(keep.frames.len(), frames.len());
    for (f, want) in keep.frames.iter().zip(frames.times()) {
        assert_eq!(f.t, f.step as f64 * 0.05, "frame times are step times");
        assert!(
            f.t >= want - 1e-9 && f.t < want + 0.05,
            "{want} taken at {}",
            f.t
        );
    }
}

/// Euler's reported error, (Δt/2)·max_i |F_i(x₁) − F_i(x₀)|, against its true local error:
/// Richardson from one step of Δt and two of Δt/2 (x(Δt) − x₁ ≈ 2(x₁' − x₁)). The estimate is
/// the leading term of the true error, so the two agree to within tens of per cent.
#[test]
fn euler_error_estimate_matches_its_local_error() {
    let c = RunConfig {
        n: 2048,
        t_end: 5.0,
        seed: 9,
        ..RunConfig::default()
    };
    let plan = c.validate().expect("valid");
    let conf = configuration::<2>(&plan).expect("configuration");
    let mut sys = initial_system(&plan, &conf).expect("system");
    for _ in 0..50 {
        sys.compute_forces();
        sys.advance(0.02, None).expect("advance");
    }
    let dt = 0.05;
    let mut one = sys.clone();
    one.compute_forces();
    one.advance(dt, None).expect("step");
    let estimate = 0.5 * dt * one.compute_forces().change2_max.sqrt();
    let mut two = sys.clone();
    for _ in 0..2 {
        two.compute_forces();
        two.advance(dt / 2.0, None).expect("half step");
    }
    let (a, b) = (one.frame(0, 0.0), two.frame(0, 0.0));
    let err = (0..a.positions.len())
        .map(|i| {
            let (p, q) = (a.unwrapped(i), b.unwrapped(i));
            2.0 * ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2)).sqrt()
        })
        .fold(0.0f64, f64::max);
    assert!(
        estimate > 0.5 * err && estimate < 2.0 * err,
        "estimate {estimate} against the local error {err}"
    );
}

/// A dilute box (φ = 10⁻³, hardly a contact) at T > 0 diffuses freely: the MSD is 2dTt within
/// its statistical error (relative √(2/(dN)) for N independent walkers), and the same bits come
/// out on 1 and 3 threads.
#[test]
fn a_dilute_box_at_temperature_diffuses_freely() {
    let (temperature, dt, t_end, n) = (0.01, 0.01, 5.0, 4000u64);
    let c = RunConfig {
        n,
        phi: 0.001,
        dt: Some(dt),
        temperature,
        t_end,
        seed: 5,
        ..RunConfig::default()
    };
    let frames = Schedule::new(vec![0.0, t_end]);
    let (keep, s) = with_threads(1, || run_config(c.clone(), &frames));
    assert_eq!(s.reason, StopReason::ReachedEnd);
    let (a, b) = (&keep.frames[0], &keep.frames[1]);
    let msd: f64 = (0..n as usize)
        .map(|i| {
            let (p, q) = (a.unwrapped(i), b.unwrapped(i));
            (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2)
        })
        .sum::<f64>()
        / n as f64;
    let want = 2.0 * 2.0 * temperature * t_end;
    let se = want * (2.0 / (2.0 * n as f64)).sqrt();
    assert!(
        (msd - want).abs() < 4.0 * se,
        "MSD {msd}, 2dTt = {want} ± {se}"
    );
    let (again, _) = with_threads(3, || run_config(c, &frames));
    assert_eq!(again.frames[1].positions, b.positions);
}
