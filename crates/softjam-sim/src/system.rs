//! The particle state in internal (cell-sorted) order and the two passes of an Euler step.

use rayon::prelude::*;
use softjam_core::fields::{
    euler_move, fast_blocks, force_pass, force_pass_and_move, moved_and_fast, ForceSums, Move,
    Moved, PairScratch, CHUNK, FAST_BLOCK,
};
use softjam_core::neighbour::cell_sort;
use softjam_core::neighbour::RadiusQuery;
use softjam_core::rng::{normal_pair, Purpose};
use softjam_core::{
    Checkpoint, Frame, Harmonic, NeighbourError, PeriodicBox, StepState, TracerSample, Vector,
    VerletList,
};

/// Particles, their forces and the neighbour list. Arrays are kept in cell order (re-sorted
/// at every list rebuild) for locality; `ids` maps back to the stable particle identity.
#[derive(Clone, Debug)]
pub struct System<const D: usize> {
    pub(crate) bx: PeriodicBox<D>,
    pub(crate) pos: Vec<Vector<D>>,
    pub(crate) img: Vec<[i32; D]>,
    pub(crate) radii: Vec<f64>,
    pub(crate) ids: Vec<u32>,
    pub(crate) forces: Vec<Vector<D>>,
    pub(crate) list: VerletList<D>,
    pub(crate) sums: ForceSums,
    /// Scratch for the per-pair terms of the force pass, kept to avoid allocating per step.
    pub(crate) scratch: PairScratch<D>,
    /// The multi-stage integrator's per-particle arrays (empty for Euler), permuted with the
    /// particles at every rebuild, since a list may be rebuilt between stages.
    pub(crate) stages: crate::rkc::StageArrays<D>,
    /// Force evaluations so far (in this process).
    pub(crate) evaluations: u64,
    /// The DPD drag, when the run uses it ([`Self::set_drag`]); `forces` then holds the
    /// velocities it gives, which is what the integrators move the particles by.
    pub(crate) dpd: Option<Box<Drag<D>>>,
    /// Per block of particles the largest squared displacement since the list's build, as the
    /// last sweep left it ([`softjam_core::fields::moved_and_fast`]): where
    /// [`Self::rebuild_if`] finds the fast particles.
    pub(crate) tops: Vec<f64>,
    /// Decisions past the displacement criterion that kept the list (in this process).
    pub(crate) kept: u64,
}

impl<const D: usize> Drag<D> {
    pub(crate) fn zeta(&self) -> f64 {
        self.params.zeta
    }
}

impl<const D: usize> System<D> {
    /// The next DPD solve starts from v = 0 (no effect with solvent drag).
    pub(crate) fn solve_cold_next(&mut self) {
        if let Some(d) = self.dpd.as_mut() {
            d.cold = true;
        }
    }
}

/// The DPD drag's parameters, solver and what its last solve gave.
#[derive(Clone, Debug)]
pub(crate) struct Drag<const D: usize> {
    params: crate::dpd::Params,
    solver: crate::dpd::Solver<D>,
    /// The solution during a solve, the forces F after it.
    other: Vec<Vector<D>>,
    /// The velocities before this evaluation: the solver's start and Euler's error estimate.
    prev: Vec<Vector<D>>,
    last: crate::dpd::Solve,
    /// The solves since [`System::drag_tally_reset`]: iterations added, the largest final
    /// residual, and whether all converged (a stabilized step solves once per stage).
    tally: crate::dpd::Solve,
    /// Σ_i F_i·v_i of the last evaluation.
    power: f64,
    /// Start the next solve from v = 0 instead of the last velocities (then its result depends
    /// on the configuration alone, as a resumed run's first evaluation needs).
    pub(crate) cold: bool,
}

impl<const D: usize> System<D> {
    /// Positions (any real values; wrapped here) and radii in identity order.
    pub fn new(
        bx: PeriodicBox<D>,
        positions: &[Vector<D>],
        radii: &[f64],
        skin: f64,
    ) -> Result<Self, NeighbourError> {
        let (pos, img): (Vec<_>, Vec<_>) = positions.iter().map(|x| bx.wrap(x)).unzip();
        VerletList::<D>::check_box(&bx, VerletList::<D>::contact_cutoff(radii, skin))?;
        let n = positions.len();
        let mut s = Self {
            bx,
            pos,
            img,
            radii: radii.to_vec(),
            ids: (0..n as u32).collect(),
            forces: vec![[0.0; D]; n],
            list: VerletList::new(skin),
            sums: ForceSums::default(),
            scratch: PairScratch::default(),
            stages: Default::default(),
            evaluations: 0,
            dpd: None,
            tops: vec![0.0; fast_blocks(n)],
            kept: 0,
        };
        s.rebuild()?;
        s.compute_forces();
        Ok(s)
    }

    pub fn len(&self) -> usize {
        self.pos.len()
    }

    pub fn is_empty(&self) -> bool {
        self.pos.is_empty()
    }

    pub fn box_(&self) -> &PeriodicBox<D> {
        &self.bx
    }

    pub fn sums(&self) -> &ForceSums {
        &self.sums
    }

    /// The neighbour list, in internal order.
    pub fn list(&self) -> &VerletList<D> {
        &self.list
    }

    /// Positions in internal order.
    pub fn positions(&self) -> &[Vector<D>] {
        &self.pos
    }

    /// Radii in internal order.
    pub fn radii(&self) -> &[f64] {
        &self.radii
    }

    /// Ordered pairs in the Verlet list.
    pub fn pairs(&self) -> usize {
        self.list.pairs()
    }

    pub fn rebuilds(&self) -> u64 {
        self.list.builds()
    }

    /// Heap bytes held by the state and its neighbour list.
    pub fn bytes(&self) -> usize {
        let per = |cap: usize, sz: usize| cap * sz;
        per(self.pos.capacity(), 8 * D)
            + per(self.img.capacity(), 4 * D)
            + per(self.radii.capacity(), 8)
            + per(self.ids.capacity(), 4)
            + per(self.forces.capacity(), 8 * D)
            + self.scratch.bytes()
            + self.list.bytes()
            + self.stages.bytes()
            + self.dpd.as_ref().map_or(0, |d| {
                d.solver.bytes() + 8 * D * (d.other.capacity() + d.prev.capacity())
            })
    }

    /// Switches the velocities to the DPD drag with these parameters (None: solvent drag).
    /// The next force evaluation solves for them, starting from what `forces` holds now (a
    /// checkpoint's velocities on resume, so a resumed run repeats the uninterrupted one).
    /// With `range` > 0 (which must be below the skin) the list holds every pair within
    /// D + range from its next build on; [`Self::start_drag`] rebuilds it at once.
    pub fn set_drag(&mut self, params: Option<crate::dpd::Params>) {
        self.dpd = params.map(|params| {
            Box::new(Drag {
                params,
                solver: Default::default(),
                other: Vec::new(),
                prev: Vec::new(),
                last: Default::default(),
                tally: crate::dpd::Solve::none(),
                power: 0.0,
                cold: false,
            })
        });
    }

    /// [`Self::set_drag`] for a run that starts here rather than resumes: with `range` > 0 the
    /// list is rebuilt, since the moves before (an equilibration) were held to the skin only,
    /// not to skin − range ([`Self::rebuild_if`]). A resumed run calls `set_drag` and keeps
    /// its checkpoint's list, as the uninterrupted run had it.
    pub fn start_drag(&mut self, params: Option<crate::dpd::Params>) -> Result<(), NeighbourError> {
        self.set_drag(params);
        if params.is_some_and(|p| p.range > 0.0) {
            self.rebuild()?;
        }
        Ok(())
    }

    /// The last drag solve and Σ_i F_i·v_i, when the run uses the DPD drag.
    pub fn drag_solve(&self) -> Option<(crate::dpd::Solve, f64)> {
        self.dpd.as_ref().map(|d| (d.last, d.power))
    }

    /// Starts a new tally of the DPD solves (see [`Self::drag_tally`]).
    pub fn drag_tally_reset(&mut self) {
        if let Some(d) = self.dpd.as_mut() {
            d.tally = crate::dpd::Solve::none();
        }
    }

    /// With DPD drag, the solves since the last [`Self::drag_tally_reset`] as one: their
    /// iterations added, the largest final residual, and whether every one converged.
    pub fn drag_tally(&self) -> Option<crate::dpd::Solve> {
        self.dpd.as_ref().map(|d| d.tally)
    }

    /// The forces of the last evaluation: `forces` itself for solvent drag, kept aside for DPD.
    pub fn true_forces(&self) -> &[Vector<D>] {
        match &self.dpd {
            Some(d) if d.other.len() == self.forces.len() => &d.other,
            _ => &self.forces,
        }
    }

    /// Velocities of the current configuration (the solvent drag's are the forces).
    pub fn velocities(&self) -> &[Vector<D>] {
        &self.forces
    }

    /// With DPD drag: solves for the velocities of the forces now in `forces`, puts them there
    /// (the forces go aside), and makes the sums those of the velocities: v_rms, v_max and
    /// the change since the last evaluation, as the integrators expect.
    fn solve_drag(&mut self) {
        let Some(d) = self.dpd.as_mut() else {
            return;
        };
        if std::mem::take(&mut d.cold) {
            d.other.clear();
            d.other.resize(d.prev.len(), [0.0; D]);
        } else {
            d.other.clone_from(&d.prev);
        }
        d.last = d.solver.solve(
            &d.params,
            &self.pos,
            &self.radii,
            &self.list,
            &self.bx,
            &self.forces,
            &mut d.other,
        );
        d.tally = d.tally.and(d.last);
        std::mem::swap(&mut self.forces, &mut d.other);
        let parts: Vec<[f64; 4]> = self
            .forces
            .par_chunks(CHUNK)
            .zip(d.other.par_chunks(CHUNK))
            .zip(d.prev.par_chunks(CHUNK))
            .map(|((vs, fs), ps)| {
                let mut s = [0.0f64; 4];
                for ((v, f), p) in vs.iter().zip(fs).zip(ps) {
                    let (mut v2, mut c2) = (0.0, 0.0);
                    for a in 0..D {
                        v2 += v[a] * v[a];
                        c2 += (v[a] - p[a]) * (v[a] - p[a]);
                        s[3] += f[a] * v[a];
                    }
                    s[0] += v2;
                    s[1] = if v2 > s[1] || v2.is_nan() { v2 } else { s[1] };
                    s[2] = if c2 > s[2] || c2.is_nan() { c2 } else { s[2] };
                }
                s
            })
            .collect();
        let mut t = [0.0f64; 4];
        for p in &parts {
            t[0] += p[0];
            t[1] = if p[1] > t[1] || p[1].is_nan() {
                p[1]
            } else {
                t[1]
            };
            t[2] = if p[2] > t[2] || p[2].is_nan() {
                p[2]
            } else {
                t[2]
            };
            t[3] += p[3];
        }
        self.sums.force2 = t[0];
        self.sums.force2_max = t[1];
        self.sums.change2_max = t[2];
        d.power = t[3];
    }

    /// Re-sorts the particles in cell order and rebuilds the Verlet list.
    pub fn rebuild(&mut self) -> Result<(), NeighbourError> {
        // What the force pass derived from the old list goes first, so the sort's and the
        // build's transient buffers take its place instead of adding to the peak.
        self.scratch.invalidate();
        let cutoff = VerletList::<D>::contact_cutoff(&self.radii, self.list.skin());
        let sort = cell_sort(&self.pos, &self.bx, cutoff);
        let order = &sort.order;
        permute(&mut self.pos, order);
        permute(&mut self.img, order);
        permute(&mut self.radii, order);
        permute(&mut self.ids, order);
        permute(&mut self.forces, order);
        self.stages.permute(order);
        if let Some(d) = self.dpd.as_mut() {
            if d.other.len() == order.len() {
                permute(&mut d.other, order);
            }
        }
        self.list
            .build_sorted(&self.pos, &self.radii, &self.bx, &sort)?;
        Ok(())
    }

    /// Force evaluations so far.
    pub fn evaluations(&self) -> u64 {
        self.evaluations
    }

    /// Forces on the current configuration; the system sums are kept.
    pub fn compute_forces(&mut self) -> ForceSums {
        self.evaluations += 1;
        if let Some(d) = self.dpd.as_mut() {
            d.prev.clone_from(&self.forces);
        }
        self.sums = force_pass(
            &Harmonic,
            &self.pos,
            &self.radii,
            &self.list,
            &self.bx,
            &mut self.forces,
            &mut self.scratch,
        );
        self.solve_drag();
        self.sums
    }

    /// The forces at the current configuration (kept, with the system sums, which are
    /// returned), then x ← x + Δt·F in the same sweep: what `compute_forces` and then
    /// `advance(dt, None)` do, bit for bit, with one pass over the particles less. For a Δt
    /// that does not depend on these forces (a fixed step).
    pub fn forces_and_advance(&mut self, dt: f64) -> Result<ForceSums, NeighbourError> {
        if self.dpd.is_some() {
            // The velocities need the solve between the force pass and the move.
            let sums = self.compute_forces();
            self.advance(dt, None)?;
            return Ok(sums);
        }
        self.evaluations += 1;
        let (sums, moved) = force_pass_and_move(
            &Harmonic,
            &mut self.pos,
            Move {
                dt,
                images: &mut self.img,
                build_positions: self.list.build_positions(),
                tops: &mut self.tops,
            },
            &self.radii,
            &self.list,
            &self.bx,
            &mut self.forces,
            &mut self.scratch,
        );
        self.sums = sums;
        self.rebuild_if(moved)?;
        Ok(sums)
    }

    /// x ← x + Δt·F (+ √(2TΔt)·ξ when `noise` is given), wrapped; rebuilds the list when the
    /// two largest displacements since the last build add up to more than the skin ([`Moved`]).
    pub fn advance(&mut self, dt: f64, noise: Option<Noise>) -> Result<(), NeighbourError> {
        let bx = self.bx;
        let x_build = self.list.build_positions();
        let ids = &self.ids;
        let amp = noise.map_or(0.0, |n| (2.0 * n.temperature * dt).sqrt());
        let moved = self
            .pos
            .par_chunks_mut(CHUNK)
            .zip(self.img.par_chunks_mut(CHUNK))
            .zip(self.forces.par_chunks(CHUNK))
            .zip(self.tops.par_chunks_mut(CHUNK / FAST_BLOCK))
            .enumerate()
            .map(|(c, (((xs, ims), fs), tops))| {
                moved_and_fast(tops, xs.len(), |k| {
                    let i = c * CHUNK + k;
                    let mut step = [0.0; D];
                    for a in 0..D {
                        step[a] = dt * fs[k][a];
                    }
                    if let Some(n) = noise {
                        add_noise::<D>(&mut step, amp, n, ids[i]);
                    }
                    euler_move(&bx, &mut xs[k], &mut ims[k], &step, &x_build[i])
                })
            })
            .reduce(Moved::default, Moved::merge);
        self.rebuild_if(moved)
    }

    /// Rebuilds when the displacements since the last build may have let a contact escape the
    /// list ([`Moved::exceeds`]), or with a DPD drag that reaches `range` beyond contact, a pair
    /// within that reach: a pair out of the list was at least D + skin apart at the build, so
    /// it stays beyond D + range while the two largest displacements add up to skin − range.
    /// Past that bound the list is kept while no pair outside it is actually that close
    /// ([`VerletList::covers_contacts`], from the sweep's record of each block's largest
    /// displacement): about half the rebuilds of the peer protocol's window were set off by a
    /// few fast particles far from any contact.
    pub(crate) fn rebuild_if(&mut self, moved: Moved) -> Result<(), NeighbourError> {
        let reach = self.reach();
        if moved.exceeds(self.list.skin() - reach) {
            let (p, r, b) = (&self.pos, &self.radii, &self.bx);
            if self.list.covers_contacts(p, r, b, reach, &self.tops) {
                self.kept += 1;
            } else {
                self.rebuild()?;
            }
        }
        Ok(())
    }

    /// How far beyond contact the drag reaches (0 for the solvent drag): the list must hold
    /// every pair that close.
    pub(crate) fn reach(&self) -> f64 {
        self.dpd.as_ref().map_or(0.0, |d| d.params.range)
    }

    /// How many times a list was kept past the displacement criterion because no pair outside
    /// it was in contact ([`Self::rebuild_if`]), in this process.
    pub fn kept_past_skin(&self) -> u64 {
        self.kept
    }

    /// The configuration in identity order, with the velocities (v_i = F_i for solvent drag).
    pub fn frame(&self, step: u64, t: f64) -> Frame<D> {
        let n = self.len();
        let mut f = Frame {
            step,
            t,
            box_side: self.bx.side(),
            radii: vec![0.0; n],
            positions: vec![[0.0; D]; n],
            images: vec![[0; D]; n],
            velocities: vec![[0.0; D]; n],
        };
        for (i, &id) in self.ids.iter().enumerate() {
            let id = id as usize;
            f.radii[id] = self.radii[i];
            f.positions[id] = self.pos[i];
            f.images[id] = self.img[i];
            f.velocities[id] = self.forces[i];
        }
        f
    }

    /// The tracers (by identity) and every particle within `radius` of one, in identity order.
    pub fn tracer_sample(
        &self,
        tracers: &[u32],
        radius: f64,
        step: u64,
        t: f64,
    ) -> Result<TracerSample<D>, NeighbourError> {
        let q = RadiusQuery::new(&self.pos, &self.bx, radius)?;
        let mut slot = vec![0u32; self.len()];
        for (i, &id) in self.ids.iter().enumerate() {
            slot[id as usize] = i as u32;
        }
        let mut near = Vec::new();
        let mut members: Vec<u32> = Vec::with_capacity(tracers.len() * 16);
        for &id in tracers {
            let i = slot[id as usize] as usize;
            near.clear();
            q.around(i, &mut near);
            members.push(id);
            members.extend(near.iter().map(|&j| self.ids[j as usize]));
        }
        members.sort_unstable();
        members.dedup();
        let at = |id: &u32| slot[*id as usize] as usize;
        Ok(TracerSample {
            step,
            t,
            box_side: self.bx.side(),
            radius,
            positions: members.iter().map(|id| self.pos[at(id)]).collect(),
            images: members.iter().map(|id| self.img[at(id)]).collect(),
            velocities: members.iter().map(|id| self.forces[at(id)]).collect(),
            ids: members,
        })
    }

    /// The state at the top of a step, enough to resume bit for bit.
    pub fn checkpoint(
        &self,
        step: u64,
        t: f64,
        previous: Option<(f64, f64)>,
        step_state: StepState,
    ) -> Checkpoint<D> {
        Checkpoint {
            step,
            t,
            box_side: self.bx.side(),
            skin: self.list.skin(),
            ids: self.ids.clone(),
            radii: self.radii.clone(),
            positions: self.pos.clone(),
            images: self.img.clone(),
            build_positions: self.list.build_positions().to_vec(),
            builds: self.list.builds(),
            previous,
            forces: self.forces.clone(),
            step_state: StepState {
                probe_rho: self.stages.probe_rho,
                probe_iterations: self.stages.probe_iterations,
                ..step_state
            },
            probe: self.stages.probe.clone(),
        }
    }

    /// The system of a checkpoint: same internal order, and the neighbour list rebuilt from the
    /// positions of its last build, so it is the list the uninterrupted run had. The forces are
    /// the checkpoint's (Euler's error estimate compares against them) where it has them.
    pub fn restore(c: &Checkpoint<D>) -> Result<Self, NeighbourError> {
        let bx = PeriodicBox::<D>::new(c.box_side);
        let n = c.ids.len();
        let mut list = VerletList::new(c.skin);
        list.build(&c.build_positions, &c.radii, &bx)?;
        list.set_builds(c.builds);
        let mut s = Self {
            bx,
            pos: c.positions.clone(),
            img: c.images.clone(),
            radii: c.radii.clone(),
            ids: c.ids.clone(),
            forces: vec![[0.0; D]; n],
            list,
            sums: ForceSums::default(),
            scratch: PairScratch::default(),
            stages: Default::default(),
            evaluations: 0,
            dpd: None,
            tops: vec![0.0; fast_blocks(n)],
            kept: 0,
        };
        if c.probe.len() == n {
            s.stages.probe = c.probe.clone();
            s.stages.probe_rho = c.step_state.probe_rho;
            s.stages.probe_iterations = c.step_state.probe_iterations;
        }
        if c.forces.len() == n {
            s.forces = c.forces.clone();
        } else {
            s.compute_forces();
        }
        Ok(s)
    }

    /// Scales every radius by `factor` (the thermal-swell protocol) and rebuilds.
    pub fn scale_radii(&mut self, factor: f64) -> Result<(), NeighbourError> {
        for r in &mut self.radii {
            *r *= factor;
        }
        VerletList::<D>::check_box(
            &self.bx,
            VerletList::<D>::contact_cutoff(&self.radii, self.list.skin()),
        )?;
        self.rebuild()?;
        self.compute_forces();
        Ok(())
    }
}

/// Thermal noise of an Euler–Maruyama step, keyed by (seed, purpose, step, particle identity).
#[derive(Clone, Copy, Debug)]
pub struct Noise {
    pub seed: u64,
    pub step: u64,
    pub temperature: f64,
    /// `ThermalNoise` for the thermal-swell equilibration, `RunNoise` for a run at T > 0, so
    /// the two never share random numbers.
    pub purpose: Purpose,
}

#[inline]
fn add_noise<const D: usize>(step: &mut [f64; D], amp: f64, n: Noise, id: u32) {
    let pairs = D.div_ceil(2) as u64;
    for p in 0..pairs {
        let (g0, g1) = normal_pair(n.seed, n.purpose, n.step, u64::from(id) * pairs + p);
        let a = 2 * p as usize;
        step[a] += amp * g0;
        if a + 1 < D {
            step[a + 1] += amp * g1;
        }
    }
}

pub(crate) fn permute<T: Copy + Send + Sync>(v: &mut Vec<T>, order: &[u32]) {
    let out: Vec<T> = order.par_iter().map(|&o| v[o as usize]).collect();
    *v = out;
}

/// The tracer particles: the `count` identities with the smallest hash of (seed, id), sorted.
pub fn choose_tracers(n: usize, count: usize, seed: u64) -> Vec<u32> {
    let mut keyed: Vec<(u64, u32)> = (0..n as u32)
        .map(|id| {
            (
                softjam_core::rng::bits(seed, Purpose::TracerChoice, 0, u64::from(id)),
                id,
            )
        })
        .collect();
    keyed.sort_unstable();
    let mut ids: Vec<u32> = keyed
        .into_iter()
        .take(count.min(n))
        .map(|(_, id)| id)
        .collect();
    ids.sort_unstable();
    ids
}
