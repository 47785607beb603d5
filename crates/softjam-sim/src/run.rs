//! The run loops: force pass, diagnostics, frames, the step, repeat. Euler here; the
//! stabilized integrator's loop in [`crate::rkc_run`]. Both emit through [`Outputs`].

use crate::config::{Plan, TimeStep};
use crate::schedule::Schedule;
use crate::system::System;
use softjam_core::fields::ForceSums;
use softjam_core::{Checkpoint, StepState};
pub use softjam_core::{Diagnostics, Observer, ObserverError};
use std::sync::atomic::{AtomicBool, Ordering};

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StopReason {
    ReachedEnd,
    ReachedStepLimit,
    /// v_max = 0: no particle overlaps, nothing can move again.
    AtRest,
    Interrupted,
    /// The stabilized integrator could not meet its tolerance with any step that still moves t.
    ToleranceNotMet,
}

impl StopReason {
    /// Whether the run did what was asked (the others leave a recording to look into).
    pub fn is_success(&self) -> bool {
        !matches!(self, StopReason::ToleranceNotMet)
    }
}

impl std::fmt::Display for StopReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            StopReason::ReachedEnd => "reached t_end",
            StopReason::ReachedStepLimit => "reached the step limit",
            StopReason::AtRest => "v_max = 0: no particle overlaps, so nothing moves again",
            StopReason::Interrupted => "interrupted",
            StopReason::ToleranceNotMet => {
                "the RKC step could not meet rkc.tol: rejected attempts shrank it below \
                 1e-12·max(t, 1); the recording ends at the last accepted step (a larger \
                 rkc.tol, or euler, may get past this point)"
            }
        })
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RunSummary {
    pub steps: u64,
    pub t: f64,
    pub reason: StopReason,
    pub last: Diagnostics,
}

#[derive(Debug, thiserror::Error)]
pub enum SimError {
    #[error("an output failed, so the run stopped: {0}")]
    Observer(ObserverError),
    #[error(transparent)]
    Neighbour(#[from] softjam_core::NeighbourError),
    #[error("the DPD drag's solve did not converge at step {step} (t = {t}): relative residual {residual:e} after {iterations} iterations, above dpd.tolerance; raise dpd.max_iterations or dpd.tolerance, or add a background drag dpd.zeta0 > 0")]
    Drag {
        step: u64,
        t: f64,
        iterations: u32,
        residual: f64,
    },
}

/// Where a run starts: t = 0, or a checkpoint's (step, t) when resuming.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Start {
    pub step: u64,
    pub t: f64,
    /// (t, V) of the step before, for dV/dt on the first row.
    pub previous: Option<(f64, f64)>,
    /// The integrator's state at the start.
    pub state: StepState,
}

impl Start {
    pub fn from_checkpoint<const D: usize>(c: &Checkpoint<D>) -> Self {
        Self {
            step: c.step,
            t: c.t,
            previous: c.previous,
            state: c.step_state,
        }
    }
}

/// Runs the plan from `sys` at `start` until t_end, the step limit, rest or `stop`.
/// Checkpoints go to the observers every `record.checkpoint_every_steps` steps (never at the
/// start step itself, which a resumed recording already holds) and when `stop` is seen.
pub fn run<const D: usize>(
    plan: &Plan,
    sys: &mut System<D>,
    frames: &Schedule,
    observers: &mut [&mut dyn Observer<D>],
    stop: &AtomicBool,
    start: Start,
) -> Result<RunSummary, SimError> {
    let out = Outputs::new(plan, sys.len(), observers, start.step);
    if start.step == 0 {
        sys.start_drag(plan.drag)?;
    } else {
        sys.set_drag(plan.drag);
    }
    match plan.rkc {
        Some(k) => crate::rkc_run::run(plan, &k, sys, frames, out, stop, start),
        None => run_euler(plan, sys, frames, out, stop, start),
    }
}

/// The observers and what decides when each kind of message is due.
pub(crate) struct Outputs<'a, 'o, const D: usize> {
    observers: &'a mut [&'o mut dyn Observer<D>],
    checkpoint_every: u64,
    checkpoint_seconds: f64,
    last_checkpoint: std::time::Instant,
    diag_every: u64,
    start_step: u64,
    tracer_cfg: crate::config::TracerConfig,
    tracers: Vec<u32>,
}

impl<'a, 'o, const D: usize> Outputs<'a, 'o, D> {
    pub(crate) fn new(
        plan: &Plan,
        n: usize,
        observers: &'a mut [&'o mut dyn Observer<D>],
        start_step: u64,
    ) -> Self {
        let r = &plan.config.record;
        Self {
            observers,
            checkpoint_every: r.checkpoint_every_steps,
            checkpoint_seconds: r.checkpoint_every_seconds,
            last_checkpoint: std::time::Instant::now(),
            diag_every: r.diagnostics_every.max(1),
            start_step,
            tracers: crate::system::choose_tracers(n, r.tracers.count as usize, r.tracers.seed),
            tracer_cfg: r.tracers.clone(),
        }
    }

    /// A checkpoint at the top of `step` when one is scheduled (every so many steps, or so
    /// many seconds of wall time since the last) or the run was interrupted.
    pub(crate) fn checkpoint_if(
        &mut self,
        interrupted: bool,
        step: u64,
        make: impl FnOnce() -> Checkpoint<D>,
    ) -> Result<(), SimError> {
        let every = self.checkpoint_every;
        let by_steps = every > 0 && step % every == 0;
        let by_time = self.checkpoint_seconds > 0.0
            && self.last_checkpoint.elapsed().as_secs_f64() >= self.checkpoint_seconds;
        if interrupted || ((by_steps || by_time) && step != self.start_step) {
            self.last_checkpoint = std::time::Instant::now();
            let cp = make();
            for o in self.observers.iter_mut() {
                o.checkpoint(&cp).map_err(SimError::Observer)?;
            }
        }
        Ok(())
    }

    pub(crate) fn tracers_due(&self, step: u64, t: f64) -> bool {
        self.tracer_cfg.due(step, t)
    }

    /// The frame (when `frame`) and the tracer sample (when due) of the current configuration.
    pub(crate) fn configuration(
        &mut self,
        sys: &System<D>,
        step: u64,
        t: f64,
        frame: bool,
    ) -> Result<(), SimError> {
        if frame {
            let f = std::sync::Arc::new(sys.frame(step, t));
            for o in self.observers.iter_mut() {
                o.frame(&f).map_err(SimError::Observer)?;
            }
        }
        if self.tracer_cfg.due(step, t) {
            let sample = sys.tracer_sample(&self.tracers, self.tracer_cfg.radius, step, t)?;
            for o in self.observers.iter_mut() {
                o.tracers(&sample).map_err(SimError::Observer)?;
            }
        }
        Ok(())
    }

    /// Emits the row when it is due (every `diagnostics_every` steps, and the last one);
    /// returns whether it was emitted.
    pub(crate) fn diagnostics(&mut self, d: &Diagnostics, last: bool) -> Result<bool, SimError> {
        if d.step % self.diag_every == 0 || last {
            for o in self.observers.iter_mut() {
                o.diagnostics(d).map_err(SimError::Observer)?;
            }
            return Ok(true);
        }
        Ok(false)
    }
}

/// Explicit Euler: Δt = min(a / v_max, cap), shortened to land on frame times and t_end; or a
/// fixed Δt, never shortened, with each frame taken at the first step at or after its time.
fn run_euler<const D: usize>(
    plan: &Plan,
    sys: &mut System<D>,
    frames: &Schedule,
    mut out: Outputs<'_, '_, D>,
    stop: &AtomicBool,
    start: Start,
) -> Result<RunSummary, SimError> {
    let c = &plan.config;
    let n = sys.len() as f64;
    let mut step = start.step;
    let mut t = start.t;
    let mut prev = start.previous;
    // Of the step that arrived here: its Δt (h_prev) and whether there was one (stages).
    let mut arrived = start.state;
    let fixed = match plan.time_step {
        TimeStep::Fixed(dt) => Some(dt),
        TimeStep::Adaptive { .. } => None,
    };
    // Fixed steps: t_k = k·Δt, and a time counts as reached within a billionth of a step.
    let slack = fixed.map_or(0.0, |dt| 1e-9 * dt);
    loop {
        let interrupted = stop.load(Ordering::Relaxed);
        out.checkpoint_if(interrupted, step, || sys.checkpoint(step, t, prev, arrived))?;
        if interrupted {
            return Ok(interrupted_summary(step, t));
        }
        let frame_due = match fixed {
            Some(dt) => frames.any_in(t - dt + slack, t + slack),
            None => frames.contains(t),
        };
        let ends = t >= c.t_end - slack || c.steps.is_some_and(|m| step >= m);
        // A fixed step with nothing to record from this configuration but diagnostics, and no
        // end in sight: forces and the move in one sweep (the same numbers as the two-pass
        // path below, which every other step takes).
        let noise = (c.temperature > 0.0).then_some(crate::system::Noise {
            seed: c.seed,
            step,
            temperature: c.temperature,
            purpose: softjam_core::rng::Purpose::RunNoise,
        });
        if let Some(dt) = fixed {
            // The fused sweep has no noise; a run at T > 0 takes the two-pass path.
            if !ends && !frame_due && !out.tracers_due(step, t) && noise.is_none() {
                let rebuilds = sys.rebuilds();
                let s = sys.forces_and_advance(dt)?;
                let at_rest = s.force2_max == 0.0;
                let mut d = diagnostics(
                    step,
                    t,
                    if at_rest { 0.0 } else { dt },
                    &s,
                    n,
                    prev,
                    rebuilds,
                );
                euler_arrival(&mut d, &arrived, &s);
                drag_columns(&mut d, sys, n)?;
                out.diagnostics(&d, at_rest)?;
                if at_rest {
                    // Nothing moved (every force is zero), so the state is that of this step.
                    return Ok(RunSummary {
                        steps: step,
                        t,
                        reason: StopReason::AtRest,
                        last: d,
                    });
                }
                prev = Some((t, d.energy));
                arrived = euler_step_state(dt);
                step += 1;
                t = step as f64 * dt;
                continue;
            }
        }
        let s = sys.compute_forces();
        let v_max = s.force2_max.sqrt();
        let reason = if ends {
            Some(if t >= c.t_end - slack {
                StopReason::ReachedEnd
            } else {
                StopReason::ReachedStepLimit
            })
        } else if v_max == 0.0 && noise.is_none() {
            Some(StopReason::AtRest)
        } else {
            None
        };
        // Adaptive steps land exactly on the next frame time and on t_end.
        let (dt, landing) = match plan.time_step {
            TimeStep::Fixed(dt) => (dt, None),
            TimeStep::Adaptive { a, cap } => {
                let target = frames.next_after(t).map_or(c.t_end, |f| f.min(c.t_end));
                let d = a / v_max;
                let dt = cap.map_or(d, |m| d.min(m));
                if t + dt >= target {
                    (target - t, Some(target))
                } else {
                    (dt, None)
                }
            }
        };
        let step_dt = if reason.is_some() { 0.0 } else { dt };
        let mut d = diagnostics(step, t, step_dt, &s, n, prev, sys.rebuilds());
        euler_arrival(&mut d, &arrived, &s);
        drag_columns(&mut d, sys, n)?;
        out.diagnostics(&d, reason.is_some())?;
        out.configuration(sys, step, t, frame_due)?;
        if let Some(reason) = reason {
            return Ok(RunSummary {
                steps: step,
                t,
                reason,
                last: d,
            });
        }
        sys.advance(dt, noise)?;
        prev = Some((t, d.energy));
        arrived = euler_step_state(dt);
        step += 1;
        t = match (fixed, landing) {
            (Some(dt), _) => step as f64 * dt,
            (None, Some(target)) => target,
            (None, None) => t + dt,
        };
    }
}

/// The DPD solve's columns of a row (left NaN for solvent drag), and its failure as an error.
fn drag_columns<const D: usize>(
    d: &mut Diagnostics,
    sys: &System<D>,
    n: f64,
) -> Result<(), SimError> {
    if let Some((solve, power)) = sys.drag_solve() {
        if !solve.converged {
            return Err(SimError::unconverged(d.step, d.t, solve));
        }
        put_drag(d, solve, power / n);
    }
    Ok(())
}

/// A row's DPD columns: the power (1/N) Σ F·v and what the solves took.
pub(crate) fn put_drag(d: &mut Diagnostics, solve: crate::dpd::Solve, power: f64) {
    d.power = power;
    d.cg_iterations = solve.iterations;
    d.cg_residual = solve.residual;
}

impl SimError {
    /// A DPD solve that missed its tolerance at (step, t).
    pub(crate) fn unconverged(step: u64, t: f64, solve: crate::dpd::Solve) -> SimError {
        SimError::Drag {
            step,
            t,
            iterations: solve.iterations,
            residual: solve.residual,
        }
    }
}

/// What an Euler step of Δt leaves for the next row.
fn euler_step_state(dt: f64) -> StepState {
    StepState {
        h_prev: dt,
        stages: 1,
        ..StepState::default()
    }
}

/// Euler's columns of the step that arrived: one evaluation, no rejections, and the local
/// error estimate (Δt/2)·max_i |F_i(x_{n+1}) − F_i(x_n)| (the force pass that just ran gives
/// the change for nothing; it is Δt²/2·|dF/dt|, the leading term of Euler's local error).
fn euler_arrival(d: &mut Diagnostics, arrived: &StepState, s: &ForceSums) {
    d.stages = arrived.stages;
    d.rejected = 0;
    d.error = if arrived.stages == 0 {
        f64::NAN
    } else {
        0.5 * arrived.h_prev * s.change2_max.sqrt()
    };
    d.rho = f64::NAN;
}

pub(crate) fn interrupted_summary(step: u64, t: f64) -> RunSummary {
    RunSummary {
        steps: step,
        t,
        reason: StopReason::Interrupted,
        last: Diagnostics {
            step,
            t,
            ..Diagnostics::default()
        },
    }
}

/// The diagnostics row of a step from the force sums at its start (the columns of the step
/// that arrived are the integrator's to fill).
pub(crate) fn diagnostics(
    step: u64,
    t: f64,
    dt: f64,
    s: &ForceSums,
    n: f64,
    prev: Option<(f64, f64)>,
    rebuilds: u64,
) -> Diagnostics {
    let energy = s.energy / n;
    Diagnostics {
        step,
        t,
        dt,
        energy,
        v_rms: (s.force2 / n).sqrt(),
        v_max: s.force2_max.sqrt(),
        dv_dt: prev.map_or(f64::NAN, |(t0, e0)| (energy - e0) / (t - t0)),
        z: s.contacts as f64 / n, // `contacts` counts each contact twice
        rebuilds,
        stages: 0,
        rejected: 0,
        error: f64::NAN,
        rho: f64::NAN,
        power: f64::NAN,
        cg_iterations: 0,
        cg_residual: f64::NAN,
    }
}
