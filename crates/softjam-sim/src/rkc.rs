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
    euler_move, finish_sums, pair_terms, pair_terms_with_stiffness, take_chunk, take_each,
    take_probe, take_stiffness, ForceSums, Moved, PairTotals, ParticleSums, CHUNK,
};
use softjam_core::{Harmonic, NeighbourError, Vector};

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

fn copy_into<T: Copy + Send + Sync>(dst: &mut Vec<T>, src: &[T]) {
    dst.clear();
    dst.extend_from_slice(src);
}

impl<const D: usize> System<D> {
    /// ρ(H) ≤ max_i Σ_j 4/D_ij² over the current contacts ([`softjam_core::stiffness`]), by
    /// the reference pass (tests and checks; the run loop gets it from its force passes).
    pub fn stiffness_bound(&self) -> f64 {
        softjam_core::stiffness::stiffness_bound(&self.pos, &self.radii, &self.list, &self.bx)
    }

    /// The pair half of a force pass at the current positions; with `probe`, K·w for the power
    /// iteration too, and with `bound` the Gershgorin sums.
    fn pair_terms(&mut self, probe: bool, bound: bool) -> PairTotals {
        if probe {
            self.stages.ensure_probe(self.pos.len());
        }
        let (p, r, l, b, s) = (
            &self.pos,
            &self.radii,
            &self.list,
            &self.bx,
            &mut self.scratch,
        );
        if probe || bound {
            let w = probe.then_some(self.stages.probe.as_slice());
            pair_terms_with_stiffness(&Harmonic, p, r, l, b, s, w, bound)
        } else {
            pair_terms(&Harmonic, p, r, l, b, s)
        }
    }

    /// The forces of the current configuration with their sums (kept), and the Gershgorin
    /// bound on ρ from the same pass (for the stage count, [`Self::rho_for_stages`]). The power iteration
    /// does not advance here: this pass repeats, at the start of a run or a resumed run, the
    /// last pass of the step before, and a resumed run must continue bit for bit.
    pub fn compute_forces_and_stiffness(&mut self) -> (ForceSums, f64) {
        if let Some(bound) = self.dpd_rho() {
            // Cold, as the last pass of every step is: a resumed run repeats that pass here.
            self.solve_cold_next();
            return (self.compute_forces(), bound);
        }
        self.evaluations += 1;
        let pair = self.pair_terms(false, true);
        let scratch = &self.scratch;
        let parts: Vec<(ParticleSums, f64)> = self
            .forces
            .par_chunks_mut(CHUNK)
            .enumerate()
            .map(|(k, fs)| {
                let sums = take_chunk(scratch, k, fs);
                (sums, take_stiffness(scratch, k, fs.len()))
            })
            .collect();
        let chunks: Vec<ParticleSums> = parts.iter().map(|p| p.0).collect();
        self.sums = finish_sums(&pair, &chunks);
        let bound = parts.iter().fold(0.0f64, |m, p| m.max(p.1));
        (self.sums, bound)
    }

    /// The ρ the stage count uses, given the Gershgorin bound `bound` of this configuration:
    /// PROBE_SAFETY times the power-iteration estimate once that has had PROBE_WARMUP
    /// iterations, the bound before.
    pub fn rho_for_stages(&self, bound: f64) -> f64 {
        self.stages.rho_for_stages(bound)
    }

    /// The power iteration's last estimate |K·w|/|w| of ρ(K) and its iterations so far.
    pub fn stiffness_estimate(&self) -> (f64, u32) {
        (self.stages.probe_rho, self.stages.probe_iterations)
    }

    /// Takes the current configuration, its forces and sums (which must be those of this
    /// configuration) as the start of a step.
    pub fn rkc_begin(&mut self) {
        let n = self.pos.len();
        let st = &mut self.stages;
        // x0 and img0 are filled by the first stage's sweep, which reads the particles anyway.
        st.x0.resize(n, [0.0; D]);
        st.img0.resize(n, [0; D]);
        // F(y_n) moves to f0; the force buffer is overwritten by the first stage's pass.
        st.f0.resize(n, [0.0; D]);
        std::mem::swap(&mut st.f0, &mut self.forces);
        st.sums0 = self.sums;
        st.d1.resize(n, [0.0; D]);
        st.d2.resize(n, [0.0; D]);
    }

    /// Back to the start of the step after a rejected attempt.
    pub fn rkc_restore(&mut self) {
        let st = &self.stages;
        copy_into(&mut self.pos, &st.x0);
        copy_into(&mut self.img, &st.img0);
        copy_into(&mut self.forces, &st.f0);
        self.sums = st.sums0;
    }

    /// One attempt at an s-stage step of length h from the start saved by [`Self::rkc_begin`]
    /// (the particles must be at that start). Leaves the particles at y_{n+1} with F(y_{n+1})
    /// and its sums, and returns the error estimate
    /// (1/15)[12(y_n − y_{n+1}) + 6h(F(y_n) + F(y_{n+1}))] reduced over particles by `norm`
    /// (units of R_s), with the ρ for the next stage count at y_{n+1}.
    ///
    /// Each stage's force pass takes its forces out chunk by chunk and, in the same sweep,
    /// forms the next stage and moves the particles there (x += d_j − d_{j−1}), so a stage
    /// costs one pass over the particles, as a fused Euler step does.
    pub fn rkc_attempt(
        &mut self,
        h: f64,
        c: &Coefficients,
        norm: ErrorNorm,
    ) -> Result<(f64, f64), NeighbourError> {
        if let Some(rho) = self.dpd_rho() {
            return self.rkc_attempt_dpd(h, c, norm, rho);
        }
        let moved = self.first_stage(c.mu1 * h);
        self.rebuild_if(moved)?;
        for &(mu, nu, mut_, gam) in &c.stages {
            let moved = self.stage(mu, nu, mut_ * h, gam * h);
            self.rebuild_if(moved)?;
        }
        Ok(self.last_pass(h, norm))
    }

    /// d_1 = μ̃_1 h F(y_n), and d_0 = 0; the start y_n (and its images) saved on the way, for
    /// a rejected attempt to go back to.
    fn first_stage(&mut self, mh: f64) -> Moved {
        let bx = self.bx;
        let xb = self.list.build_positions();
        let st = &mut self.stages;
        let f0 = &st.f0;
        let moved = self
            .pos
            .par_chunks_mut(CHUNK)
            .zip(self.img.par_chunks_mut(CHUNK))
            .zip(st.d1.par_chunks_mut(CHUNK))
            .zip(st.d2.par_chunks_mut(CHUNK))
            .zip(st.x0.par_chunks_mut(CHUNK))
            .zip(st.img0.par_chunks_mut(CHUNK))
            .enumerate()
            .map(|(k, (((((xs, ims), d1), d2), x0), i0))| {
                let mut m = Moved::default();
                let at = k * CHUNK;
                for q in 0..xs.len() {
                    let i = at + q;
                    x0[q] = xs[q];
                    i0[q] = ims[q];
                    for a in 0..D {
                        d1[q][a] = mh * f0[i][a];
                    }
                    d2[q] = [0.0; D];
                    m.push(euler_move(&bx, &mut xs[q], &mut ims[q], &d1[q], &xb[i]));
                }
                m
            })
            .reduce(Moved::default, Moved::merge);
        moved
    }

    /// A stage j ≥ 2: the force pass at Y_{j−1}, and in its sweep
    /// d_j = μ d_{j−1} + ν d_{j−2} + μ̃h F(Y_{j−1}) + γ̃h F(y_n) (into d2, then d1 ↔ d2) and
    /// the move to Y_j. The forces of an intermediate stage are used once, where they are taken
    /// out of the pass's buffer: they are never stored.
    fn stage(&mut self, mu: f64, nu: f64, mh: f64, gh: f64) -> Moved {
        self.evaluations += 1;
        let _ = self.pair_terms(false, false);
        let bx = self.bx;
        let xb = self.list.build_positions();
        let scratch = &self.scratch;
        let st = &mut self.stages;
        let (f0, d1) = (&st.f0, &st.d1);
        let moved = self
            .pos
            .par_chunks_mut(CHUNK)
            .zip(self.img.par_chunks_mut(CHUNK))
            .zip(st.d2.par_chunks_mut(CHUNK))
            .enumerate()
            .map(|(k, ((xs, ims), dn))| {
                let mut m = Moved::default();
                let at = k * CHUNK;
                take_each(scratch, k, xs.len(), |q, f| {
                    let i = at + q;
                    let d = &mut dn[q];
                    let mut delta = [0.0; D];
                    for a in 0..D {
                        let new = mu * d1[i][a] + nu * d[a] + mh * f[a] + gh * f0[i][a];
                        delta[a] = new - d1[i][a];
                        d[a] = new;
                    }
                    m.push(euler_move(&bx, &mut xs[q], &mut ims[q], &delta, &xb[i]));
                });
                m
            })
            .reduce(Moved::default, Moved::merge);
        std::mem::swap(&mut st.d1, &mut st.d2);
        moved
    }

    /// The force pass at Y_s = y_{n+1}, its sums, the ρ for the next step's stage count (one
    /// more power iteration, against the Gershgorin bound), and the error estimate in the same
    /// sweep, reduced in chunk order (same bits for any number of threads).
    fn last_pass(&mut self, h: f64, norm: ErrorNorm) -> (f64, f64) {
        self.evaluations += 1;
        let need_bound = !self.stages.warm();
        let pair = self.pair_terms(true, need_bound);
        let scratch = &self.scratch;
        let st = &mut self.stages;
        // Scaled by the last estimate so that |w| stays near its start over any number of steps.
        let scale = if st.probe_rho > 0.0 {
            1.0 / st.probe_rho
        } else {
            1.0
        };
        let parts: Vec<(ParticleSums, f64, f64, f64, (f64, f64))> = self
            .forces
            .par_chunks_mut(CHUNK)
            .zip(st.d1.par_chunks(CHUNK))
            .zip(st.f0.par_chunks(CHUNK))
            .zip(st.probe.par_chunks_mut(CHUNK))
            .enumerate()
            .map(|(k, (((fs, d), f0), w))| {
                let sums = take_chunk(scratch, k, fs);
                let (mut sum, mut max) = (0.0f64, 0.0f64);
                for ((f1, d), f0) in fs.iter().zip(d).zip(f0) {
                    let mut e2 = 0.0;
                    for a in 0..D {
                        let e = (-12.0 * d[a] + 6.0 * h * (f0[a] + f1[a])) / 15.0;
                        e2 += e * e;
                    }
                    sum += e2;
                    // NaN must win, so that a step that blew up is rejected.
                    max = if e2 > max || e2.is_nan() { e2 } else { max };
                }
                let probe = take_probe(scratch, k, w, scale);
                (sums, sum, max, take_stiffness(scratch, k, fs.len()), probe)
            })
            .collect();
        let chunks: Vec<ParticleSums> = parts.iter().map(|p| p.0).collect();
        self.sums = finish_sums(&pair, &chunks);
        let (mut sum, mut max, mut bound) = (0.0f64, 0.0f64, 0.0f64);
        let (mut old2, mut new2) = (0.0f64, 0.0f64);
        for &(_, s, m, k, (o, n)) in &parts {
            sum += s;
            max = if m > max || m.is_nan() { m } else { max };
            bound = bound.max(k);
            old2 += o;
            new2 += n;
        }
        st.probe_done(old2, new2);
        let err = match norm {
            ErrorNorm::Max => max.sqrt(),
            ErrorNorm::Rms => (sum / self.pos.len().max(1) as f64).sqrt(),
        };
        (err, st.rho_for_stages(bound))
    }
}

/// The stabilized integrator with the DPD drag: the flow is dr/dt = v(r) = A(r)⁻¹F(r), and each
/// stage's velocities come from a solve between the force pass and the stage update, so the
/// stages are not fused with the pass as the solvent drag's are.
impl<const D: usize> System<D> {
    /// With the DPD drag (contact weight), the bound ρ(A⁻¹H) ≤ max over contacts of
    /// U''/(ζw) = 2/(ζ D_min²): H = Σ_c [U'' P_c + (U'/r)(1 − P_c)] ⊗ (e_i − e_j)(e_i − e_j)ᵀ over
    /// the contacts, with U' < 0 in contact, so xᵀHx ≤ Σ_c U''|P_c Δx_c|², while
    /// xᵀAx ≥ Σ_c ζ|P_c Δx_c|² (ζ₀ only adds): the generalised eigenvalues of (H, A) are at most
    /// max_c U''/ζ. None for the solvent drag.
    pub(crate) fn dpd_rho(&self) -> Option<f64> {
        let d = self.dpd.as_ref()?;
        let r_min = self.radii.iter().fold(f64::INFINITY, |m, &r| m.min(r));
        Some(2.0 / (d.zeta() * 4.0 * r_min * r_min))
    }

    fn rkc_attempt_dpd(
        &mut self,
        h: f64,
        c: &Coefficients,
        norm: ErrorNorm,
        rho: f64,
    ) -> Result<(f64, f64), NeighbourError> {
        // The first solve of the step starts from v(y_n): the force buffer holds whatever the
        // step before left in f0, which a resumed run does not have.
        copy_into(&mut self.forces, &self.stages.f0);
        let moved = self.first_stage(c.mu1 * h);
        self.rebuild_if(moved)?;
        for &(mu, nu, mut_, gam) in &c.stages {
            self.compute_forces();
            let moved = self.stage_from_forces(mu, nu, mut_ * h, gam * h);
            self.rebuild_if(moved)?;
        }
        // The velocities at y_{n+1} are those a resumed run starts from, computed again from
        // its checkpoint's positions: a solve from v = 0 gives them the same bits both times
        // (the intermediate stages start from the stage before).
        self.solve_cold_next();
        self.compute_forces();
        Ok((self.error_from_forces(h, norm), rho))
    }

    /// [`Self::stage`] with the stage's velocities already in `forces`.
    fn stage_from_forces(&mut self, mu: f64, nu: f64, mh: f64, gh: f64) -> Moved {
        let bx = self.bx;
        let xb = self.list.build_positions();
        let st = &mut self.stages;
        let (f0, d1, fs) = (&st.f0, &st.d1, &self.forces);
        let moved = self
            .pos
            .par_chunks_mut(CHUNK)
            .zip(self.img.par_chunks_mut(CHUNK))
            .zip(st.d2.par_chunks_mut(CHUNK))
            .enumerate()
            .map(|(k, ((xs, ims), dn))| {
                let mut m = Moved::default();
                let at = k * CHUNK;
                for q in 0..xs.len() {
                    let i = at + q;
                    let (d, f) = (&mut dn[q], &fs[i]);
                    let mut delta = [0.0; D];
                    for a in 0..D {
                        let new = mu * d1[i][a] + nu * d[a] + mh * f[a] + gh * f0[i][a];
                        delta[a] = new - d1[i][a];
                        d[a] = new;
                    }
                    m.push(euler_move(&bx, &mut xs[q], &mut ims[q], &delta, &xb[i]));
                }
                m
            })
            .reduce(Moved::default, Moved::merge);
        std::mem::swap(&mut st.d1, &mut st.d2);
        moved
    }

    /// The error estimate of [`Self::last_pass`] from the velocities in `forces`.
    fn error_from_forces(&self, h: f64, norm: ErrorNorm) -> f64 {
        let st = &self.stages;
        let parts: Vec<(f64, f64)> = self
            .forces
            .par_chunks(CHUNK)
            .zip(st.d1.par_chunks(CHUNK))
            .zip(st.f0.par_chunks(CHUNK))
            .map(|((fs, d), f0)| {
                let (mut sum, mut max) = (0.0f64, 0.0f64);
                for ((f1, d), f0) in fs.iter().zip(d).zip(f0) {
                    let mut e2 = 0.0;
                    for a in 0..D {
                        let e = (-12.0 * d[a] + 6.0 * h * (f0[a] + f1[a])) / 15.0;
                        e2 += e * e;
                    }
                    sum += e2;
                    max = if e2 > max || e2.is_nan() { e2 } else { max };
                }
                (sum, max)
            })
            .collect();
        let (mut sum, mut max) = (0.0f64, 0.0f64);
        for &(s, m) in &parts {
            sum += s;
            max = if m > max || m.is_nan() { m } else { max };
        }
        match norm {
            ErrorNorm::Max => max.sqrt(),
            ErrorNorm::Rms => (sum / self.pos.len().max(1) as f64).sqrt(),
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
