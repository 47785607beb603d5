//! The stabilized integrator: second-order Runge–Kutta–Chebyshev (RKC2; Sommeijer, Shampine &
//! Verwer, J. Comput. Appl. Math. 88 (1997) 315) with its embedded error estimate and the
//! authors' step-size controller.
//!
//! The flow dr/dt = F(r) = −∇V has the Jacobian −H, whose spectrum is real. An s-stage RKC2
//! step is stable for h·ρ(H) ≤ β(s) ≈ 0.65 s², so s force evaluations buy a step about s²/3
//! times Euler's stability limit, and the step is chosen for accuracy, not stability.
//!
//! Stages are kept as displacements from the step's start, d_j = Y_j − y_n, so that wrapping
//! into the periodic box never enters the linear combinations; the particles sit at
//! wrap(y_n + d_j) for each force evaluation, and the neighbour list is checked (and rebuilt
//! when needed) at every stage, since stages can overshoot the step's end.

use crate::config::{ErrorNorm, Rkc};
use crate::system::{permute, System};
use rayon::prelude::*;
use softjam_core::fields::{
    euler_move, finish_sums, moved_and_fast, pair_terms, pair_terms_with_stiffness, take_chunk,
    take_each, take_probe, take_stiffness, ForceSums, Moved, PairTotals, ParticleSums, CHUNK,
    FAST_BLOCK,
};
use softjam_core::{Harmonic, NeighbourError, Vector};

mod stages;

/// Damping of the Chebyshev polynomials (the authors' ε = 2/13).
const EPS: f64 = 2.0 / 13.0;

/// The stage count is chosen so that β(s) ≥ STAGE_MARGIN · h·ρ: the bound on ρ is for the
/// configuration at the step's start, and contacts made during the step can raise it a little.
pub const STAGE_MARGIN: f64 = 1.05;

/// The power-iteration estimate of ρ is used, times PROBE_SAFETY, once it has had
/// PROBE_WARMUP iterations (one per step) from its start; before that the Gershgorin bound
/// is (and is only formed then: the estimate is below ρ(K), itself below the bound, so the
/// bound could cap it by at most the last 20 %). The Rayleigh-type estimate |K·w|/|w|
/// approaches ρ(K) from below; on aging packings in d = 2 it reaches 0.95 ρ(K) within 20 iterations from the fixed
/// start, and ρ(K) is about 0.43 of the Gershgorin bound there (2.58 against 6.0). The
/// factor 1.2 is the RKC authors' margin on their own power-iteration estimate.
pub const PROBE_SAFETY: f64 = 1.2;
pub const PROBE_WARMUP: u32 = 20;

/// The coefficients of the s-stage method: Y_1 = y + μ̃_1 h F(y), and for j ≥ 2
/// Y_j = (1 − μ_j − ν_j) y + μ_j Y_{j−1} + ν_j Y_{j−2} + μ̃_j h F(Y_{j−1}) + γ̃_j h F(y).
#[derive(Clone, Debug, PartialEq)]
pub struct Coefficients {
    pub s: u32,
    pub mu1: f64,
    /// (μ_j, ν_j, μ̃_j, γ̃_j) for j = 2..=s.
    pub stages: Vec<(f64, f64, f64, f64)>,
    /// The real stability interval [−β, 0]: stable for h·ρ ≤ β.
    pub beta: f64,
}

impl Coefficients {
    pub fn new(s: u32) -> Self {
        assert!(s >= 2, "RKC2 needs at least 2 stages");
        let n = s as usize;
        let w0 = 1.0 + EPS / (s as f64 * s as f64);
        // Chebyshev T_j(w0) and its first two derivatives, by the three-term recurrence.
        let (mut t, mut dt, mut ddt) = (vec![0.0; n + 1], vec![0.0; n + 1], vec![0.0; n + 1]);
        t[0] = 1.0;
        t[1] = w0;
        dt[1] = 1.0;
        for j in 2..=n {
            t[j] = 2.0 * w0 * t[j - 1] - t[j - 2];
            dt[j] = 2.0 * t[j - 1] + 2.0 * w0 * dt[j - 1] - dt[j - 2];
            ddt[j] = 4.0 * dt[j - 1] + 2.0 * w0 * ddt[j - 1] - ddt[j - 2];
        }
        let w1 = dt[n] / ddt[n];
        let mut b = vec![0.0; n + 1];
        for j in 2..=n {
            b[j] = ddt[j] / (dt[j] * dt[j]);
        }
        b[0] = b[2];
        b[1] = b[2];
        let stages = (2..=n)
            .map(|j| {
                let mu = 2.0 * b[j] * w0 / b[j - 1];
                let nu = -b[j] / b[j - 2];
                let mut_ = 2.0 * b[j] * w1 / b[j - 1];
                let gam = -(1.0 - b[j - 1] * t[j - 1]) * mut_;
                (mu, nu, mut_, gam)
            })
            .collect();
        Self {
            s,
            mu1: b[1] * w1,
            stages,
            beta: (w0 + 1.0) * ddt[n] / dt[n],
        }
    }
}

/// β(s), the stability bound of s stages.
pub fn beta(s: u32) -> f64 {
    Coefficients::new(s).beta
}

/// The fewest stages (at least 2) with β(s) ≥ STAGE_MARGIN · h·ρ, or None when that is more
/// than `max`.
pub fn stages_for(h_rho: f64, max: u32) -> Option<u32> {
    let need = STAGE_MARGIN * h_rho;
    if !need.is_finite() {
        return None;
    }
    // β(s) ≈ 0.65 s²; start just below the estimate and walk up.
    let mut s = ((need / 0.66).sqrt().floor() as u32).clamp(2, max.max(2));
    while s > 2 && beta(s - 1) >= need {
        s -= 1;
    }
    while beta(s) < need {
        if s >= max {
            return None;
        }
        s += 1;
    }
    Some(s)
}

/// Per-particle arrays of a step, in the system's internal order: the start y_n (wrapped, with
/// its images), F(y_n), and the last two stages as displacements from y_n.
#[derive(Clone, Debug, Default)]
pub struct StageArrays<const D: usize> {
    x0: Vec<Vector<D>>,
    img0: Vec<[i32; D]>,
    f0: Vec<Vector<D>>,
    d1: Vec<Vector<D>>,
    d2: Vec<Vector<D>>,
    sums0: ForceSums,
    /// The power-iteration vector w for ρ(K) (empty until the first stiffness pass, and after a
    /// pass that found no contacts or lost the vector to a blown-up attempt), with its last
    /// estimate |K·w|/|w| and the iterations since it was started.
    pub(crate) probe: Vec<Vector<D>>,
    pub(crate) probe_rho: f64,
    pub(crate) probe_iterations: u32,
}

impl<const D: usize> StageArrays<D> {
    pub fn bytes(&self) -> usize {
        (self.x0.capacity()
            + self.f0.capacity()
            + self.d1.capacity()
            + self.d2.capacity()
            + self.probe.capacity())
            * 8
            * D
            + self.img0.capacity() * 4 * D
    }

    /// Follows a re-sort of the particles (a list rebuild between stages).
    pub fn permute(&mut self, order: &[u32]) {
        if !self.probe.is_empty() {
            permute(&mut self.probe, order);
        }
        if self.x0.is_empty() {
            return;
        }
        permute(&mut self.x0, order);
        permute(&mut self.img0, order);
        permute(&mut self.f0, order);
        permute(&mut self.d1, order);
        permute(&mut self.d2, order);
    }

    /// A fixed, thread-independent start for the power iteration when there is none: a
    /// low-discrepancy pattern over the internal slots, which has a component along every mode
    /// that matters in practice.
    fn ensure_probe(&mut self, n: usize) {
        if self.probe.len() == n {
            return;
        }
        const PHI: f64 = 0.618_033_988_749_894_8;
        self.probe = (0..n)
            .map(|i| std::array::from_fn(|a| ((i * D + a) as f64 * PHI).fract() - 0.5))
            .collect();
        self.probe_rho = 0.0;
        self.probe_iterations = 0;
    }

    fn warm(&self) -> bool {
        self.probe_iterations >= PROBE_WARMUP && self.probe_rho > 0.0
    }

    fn rho_for_stages(&self, bound: f64) -> f64 {
        if self.warm() {
            PROBE_SAFETY * self.probe_rho
        } else {
            bound
        }
    }

    /// After a pass that overwrote the probe with `scale`·K·w: the new estimate from
    /// Σ|w|² and Σ|K·w|², or a fresh start when the vector is gone.
    fn probe_done(&mut self, old2: f64, new2: f64) {
        if old2 > 0.0 && new2 > 0.0 && new2.is_finite() {
            self.probe_rho = (new2 / old2).sqrt();
            self.probe_iterations = self.probe_iterations.saturating_add(1);
        } else {
            self.probe.clear();
            self.probe_rho = 0.0;
            self.probe_iterations = 0;
        }
    }
}

/// The step-size controller of the RKC authors: after an accepted step
/// h_new = h · min(10, max(0.1, 0.8 (h/h_prev) err_prev^{1/3} / err^{2/3})) (0.8 err^{−1/3} on
/// the first step), no growth right after a rejection; after a rejection h_new = h · max(0.1,
/// 0.8 err^{−1/3}). `err` is in units of the tolerance (accepted when ≤ 1).
pub fn next_step(h: f64, err: f64, h_prev: f64, err_prev: f64, rejected_before: bool) -> f64 {
    let accepted = err <= 1.0;
    let fac = if !err.is_finite() {
        0.1
    } else if err == 0.0 {
        10.0
    } else if !accepted || h_prev == 0.0 || err_prev == 0.0 {
        0.8 / err.cbrt()
    } else {
        0.8 * (h / h_prev) * err_prev.cbrt() / (err.cbrt() * err.cbrt())
    };
    let fac = fac.clamp(0.1, 10.0);
    if accepted && rejected_before {
        h * fac.min(1.0)
    } else {
        h * fac
    }
}

/// What one accepted step took.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Taken {
    pub h: f64,
    pub stages: u32,
    pub rejected: u64,
    /// The accepted error estimate (units of R_s).
    pub error: f64,
    /// Whether the step was cut to land on `target`.
    pub landed: bool,
    /// The ρ for the stage count at the new configuration.
    pub rho: f64,
}

/// Why no step could be taken.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Failure {
    /// The step fell below the smallest one that still moves t.
    StepTooSmall { h: f64, rejected: u64 },
}

/// The controller's memory across steps.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Controller {
    pub h: f64,
    pub h_prev: f64,
    pub err_prev: f64,
}

/// Takes one accepted step from t towards `target` (landing on it exactly when the proposed
/// step reaches it), retrying with shorter steps after rejections. `rho` bounds ρ(H) at the
/// start. On return the system is at the new configuration with its forces and sums.
pub fn take_step<const D: usize>(
    sys: &mut System<D>,
    k: &Rkc,
    ctl: &mut Controller,
    rho: f64,
    t: f64,
    target: f64,
) -> Result<Result<Taken, Failure>, NeighbourError> {
    sys.rkc_begin();
    let h_min = 1e-12 * t.abs().max(1.0);
    let mut rejected = 0u64;
    loop {
        let (mut h, mut landed) = if t + ctl.h >= target {
            (target - t, true)
        } else {
            (ctl.h, false)
        };
        let s = match stages_for(h * rho, k.max_stages) {
            Some(s) => s,
            None => {
                // More stages than allowed: the longest step max_stages can take.
                h = beta(k.max_stages) / (STAGE_MARGIN * rho);
                landed = false;
                k.max_stages
            }
        };
        if !(h >= h_min) {
            return Ok(Err(Failure::StepTooSmall { h, rejected }));
        }
        let c = Coefficients::new(s);
        let (e, rho_end) = sys.rkc_attempt(h, &c, k.norm)?;
        let err = e / k.tol;
        let h_next = next_step(h, err, ctl.h_prev, ctl.err_prev, rejected > 0);
        if err <= 1.0 {
            // A step cut short to land keeps the controller's proposal for the next one.
            ctl.h = if landed { h_next.max(ctl.h) } else { h_next };
            ctl.h_prev = h;
            ctl.err_prev = err.max(1e-10);
            return Ok(Ok(Taken {
                h,
                stages: s,
                rejected,
                error: e,
                landed,
                rho: rho_end,
            }));
        }
        sys.rkc_restore();
        rejected += 1;
        ctl.h = h_next;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::system::Noise;
    use softjam_core::neighbour::block_tops;
    use softjam_core::rng::Purpose;
    use softjam_core::{box_length, species_radii, PeriodicBox};

    /// Every sweep leaves the record of each block's largest displacement since the build that
    /// the list's check reads, for the particles where they are: the fused Euler step, the
    /// two-pass step with noise, and the stages of an RKC step (checked after each step that
    /// did not rebuild, across several chunks and a last partial block).
    #[test]
    fn every_sweep_records_the_displacements_the_list_check_reads() {
        let n = 3 * 1024 + 37;
        let radii = species_radii(n);
        let bx = PeriodicBox::<2>::new(box_length(2, &radii, 0.9));
        let pos = crate::init::uniform_positions::<2>(n, bx.side(), 4);
        let mut sys = System::<2>::new(bx, &pos, &radii, 0.3).expect("system");
        let mut checked = 0;
        let mut check = |sys: &System<2>, before: u64| {
            if sys.rebuilds() != before {
                return;
            }
            let want = block_tops(sys.positions(), sys.list().build_positions(), &bx);
            assert_eq!(want.len(), sys.tops.len());
            for (b, (w, got)) in want.iter().zip(&sys.tops).enumerate() {
                assert!((w - got).abs() <= 1e-12 * w, "block {b}: {got} for {w}");
            }
            assert!(want.iter().any(|&w| w > 0.0));
            checked += 1;
        };
        for step in 0..60u64 {
            let before = sys.rebuilds();
            match step % 3 {
                0 => {
                    sys.forces_and_advance(0.02).expect("fused step");
                }
                1 => {
                    sys.compute_forces();
                    let noise = Noise {
                        seed: 3,
                        step,
                        temperature: 1e-4,
                        purpose: Purpose::RunNoise,
                    };
                    sys.advance(0.02, Some(noise)).expect("step with noise");
                }
                _ => {
                    sys.compute_forces_and_stiffness();
                    sys.rkc_begin();
                    let c = Coefficients::new(4);
                    sys.rkc_attempt(0.05, &c, ErrorNorm::Max).expect("RKC step");
                }
            }
            check(&sys, before);
        }
        assert!(checked > 20, "only {checked} steps without a rebuild");
    }

    /// β(s) of the damped method, as tabulated in MODEL.md (β(5) = 15.7, β(10) = 64.7,
    /// β(20) = 260.7), and ≈ 0.653 s² for large s.
    #[test]
    fn stability_bounds_match_the_table() {
        for (s, b) in [(5, 15.7), (10, 64.7), (20, 260.7)] {
            assert!((beta(s) - b).abs() < 0.05, "β({s}) = {}", beta(s));
        }
        let s = 200u32;
        assert!((beta(s) / (s as f64 * s as f64) - 0.653).abs() < 0.01);
    }

    /// The fewest stages: β(s) covers the need and β(s − 1) does not.
    #[test]
    fn stage_count_is_the_smallest_stable_one() {
        for hr in [0.1, 1.0, 7.7, 64.0, 1000.0, 12345.0] {
            let s = stages_for(hr, 100_000).expect("within bounds");
            assert!(beta(s) >= STAGE_MARGIN * hr);
            assert!(s == 2 || beta(s - 1) < STAGE_MARGIN * hr, "{hr}: {s}");
        }
        assert_eq!(stages_for(1e9, 100), None);
        assert_eq!(stages_for(f64::NAN, 100), None);
    }

    /// On y′ = λy the method is exact to second order: one step's amplification factor agrees
    /// with e^{hλ} to O(h³).
    #[test]
    fn scalar_amplification_is_second_order() {
        let c = Coefficients::new(7);
        let amp = |z: f64| {
            let (mut y2, mut y1) = (1.0, 1.0 + c.mu1 * z);
            for &(mu, nu, mut_, gam) in &c.stages {
                let y = (1.0 - mu - nu) + mu * y1 + nu * y2 + mut_ * z * y1 + gam * z;
                y2 = y1;
                y1 = y;
            }
            y1
        };
        let e1 = (amp(-0.1) - (-0.1f64).exp()).abs();
        let e2 = (amp(-0.05) - (-0.05f64).exp()).abs();
        assert!(e1 / e2 > 7.0 && e1 / e2 < 9.0, "ratio {}", e1 / e2);
        // Inside [−β, 0] the amplification is below one in magnitude.
        for k in 1..100 {
            let z = -c.beta * k as f64 / 100.0;
            assert!(amp(z).abs() < 1.0, "|R({z})| = {}", amp(z).abs());
        }
        assert!(amp(-1.1 * c.beta).abs() > 1.0);
    }
}
