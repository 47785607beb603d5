//! The stages of one RKC step on a [`System`]: the first stage, the Chebyshev recursion, the
//! last pass with its error estimate, and the same with DPD drag (forces turned into
//! velocities by a solve at every stage).

use super::*;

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
            .zip(self.tops.par_chunks_mut(CHUNK / FAST_BLOCK))
            .enumerate()
            .map(|(k, ((((((xs, ims), d1), d2), x0), i0), tops))| {
                let at = k * CHUNK;
                moved_and_fast(tops, xs.len(), |q| {
                    let i = at + q;
                    x0[q] = xs[q];
                    i0[q] = ims[q];
                    for a in 0..D {
                        d1[q][a] = mh * f0[i][a];
                    }
                    d2[q] = [0.0; D];
                    euler_move(&bx, &mut xs[q], &mut ims[q], &d1[q], &xb[i])
                })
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
            .zip(self.tops.par_chunks_mut(CHUNK / FAST_BLOCK))
            .enumerate()
            .map(|(k, (((xs, ims), dn), tops))| {
                let at = k * CHUNK;
                take_each(scratch, k, xs.len(), tops, |q, f| {
                    let i = at + q;
                    let d = &mut dn[q];
                    let mut delta = [0.0; D];
                    for a in 0..D {
                        let new = mu * d1[i][a] + nu * d[a] + mh * f[a] + gh * f0[i][a];
                        delta[a] = new - d1[i][a];
                        d[a] = new;
                    }
                    euler_move(&bx, &mut xs[q], &mut ims[q], &delta, &xb[i])
                })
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
            .zip(self.tops.par_chunks_mut(CHUNK / FAST_BLOCK))
            .enumerate()
            .map(|(k, (((xs, ims), dn), tops))| {
                let at = k * CHUNK;
                moved_and_fast(tops, xs.len(), |q| {
                    let i = at + q;
                    let (d, f) = (&mut dn[q], &fs[i]);
                    let mut delta = [0.0; D];
                    for a in 0..D {
                        let new = mu * d1[i][a] + nu * d[a] + mh * f[a] + gh * f0[i][a];
                        delta[a] = new - d1[i][a];
                        d[a] = new;
                    }
                    euler_move(&bx, &mut xs[q], &mut ims[q], &delta, &xb[i])
                })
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
