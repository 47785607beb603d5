//! The run loop: force pass, diagnostics, frames, Δt, Euler update, repeat.

use crate::config::{Plan, TimeStep};
use crate::schedule::Schedule;
use crate::system::System;
use softjam_core::Checkpoint;
pub use softjam_core::{Diagnostics, Observer, ObserverError};
use std::sync::atomic::{AtomicBool, Ordering};

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StopReason {
    ReachedEnd,
    ReachedStepLimit,
    /// v_max = 0: no particle overlaps, nothing can move again.
    AtRest,
    Interrupted,
}

impl std::fmt::Display for StopReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            StopReason::ReachedEnd => "reached t_end",
            StopReason::ReachedStepLimit => "reached the step limit",
            StopReason::AtRest => "v_max = 0: no particle overlaps, so nothing moves again",
            StopReason::Interrupted => "interrupted",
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
}

/// Where a run starts: t = 0, or a checkpoint's (step, t) when resuming.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Start {
    pub step: u64,
    pub t: f64,
    /// (t, V) of the step before, for dV/dt on the first row.
    pub previous: Option<(f64, f64)>,
}

impl Start {
    pub fn from_checkpoint<const D: usize>(c: &Checkpoint<D>) -> Self {
        Self {
            step: c.step,
            t: c.t,
            previous: c.previous,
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
    let c = &plan.config;
    let n = sys.len() as f64;
    let every = c.record.checkpoint_every_steps;
    let diag_every = c.record.diagnostics_every.max(1);
    let tracer_cfg = &c.record.tracers;
    let tracers =
        crate::system::choose_tracers(sys.len(), tracer_cfg.count as usize, tracer_cfg.seed);
    let mut step = start.step;
    let mut t = start.t;
    let mut prev = start.previous;
    loop {
        let interrupted = stop.load(Ordering::Relaxed);
        if interrupted || (every > 0 && step % every == 0 && step != start.step) {
            let cp = sys.checkpoint(step, t, prev);
            for o in observers.iter_mut() {
                o.checkpoint(&cp).map_err(SimError::Observer)?;
            }
        }
        if interrupted {
            let last = Diagnostics {
                step,
                t,
                ..Diagnostics::default()
            };
            return Ok(RunSummary {
                steps: step,
                t,
                reason: StopReason::Interrupted,
                last,
            });
        }
        // Land exactly on the next frame time and on t_end.
        let target = frames.next_after(t).map_or(c.t_end, |f| f.min(c.t_end));
        // A fixed step with nothing to record from this configuration but diagnostics, and no
        // end in sight: forces and the move in one sweep (the same numbers as the two-pass
        // path below, which every other step takes).
        if let TimeStep::Fixed(fixed) = plan.time_step {
            let ends = t >= c.t_end || c.steps.is_some_and(|m| step >= m);
            if !ends && !frames.contains(t) && !tracer_cfg.due(step, t) {
                let lands = t + fixed >= target;
                let dt = if lands { target - t } else { fixed };
                let rebuilds = sys.rebuilds();
                let s = sys.forces_and_advance(dt)?;
                let at_rest = s.force2_max == 0.0;
                let d = diagnostics(
                    step,
                    t,
                    if at_rest { 0.0 } else { dt },
                    &s,
                    n,
                    prev,
                    rebuilds,
                );
                let energy = d.energy;
                if step % diag_every == 0 || at_rest {
                    for o in observers.iter_mut() {
                        o.diagnostics(&d).map_err(SimError::Observer)?;
                    }
                }
                if at_rest {
                    // Nothing moved (every force is zero), so the state is that of this step.
                    return Ok(RunSummary {
                        steps: step,
                        t,
                        reason: StopReason::AtRest,
                        last: d,
                    });
                }
                prev = Some((t, energy));
                t = if lands { target } else { t + dt };
                step += 1;
                continue;
            }
        }
        let s = sys.compute_forces();
        let v_max = s.force2_max.sqrt();
        let energy = s.energy / n;
        let reason = if t >= c.t_end {
            Some(StopReason::ReachedEnd)
        } else if c.steps.is_some_and(|m| step >= m) {
            Some(StopReason::ReachedStepLimit)
        } else if v_max == 0.0 {
            Some(StopReason::AtRest)
        } else {
            None
        };
        let mut dt = match plan.time_step {
            TimeStep::Fixed(dt) => dt,
            TimeStep::Adaptive { a, cap } => {
                let d = a / v_max;
                cap.map_or(d, |m| d.min(m))
            }
        };
        let lands = t + dt >= target;
        if lands {
            dt = target - t;
        }
        let step_dt = if reason.is_some() { 0.0 } else { dt };
        let d = diagnostics(step, t, step_dt, &s, n, prev, sys.rebuilds());
        if step % diag_every == 0 || reason.is_some() {
            for o in observers.iter_mut() {
                o.diagnostics(&d).map_err(SimError::Observer)?;
            }
        }
        if frames.contains(t) {
            let f = std::sync::Arc::new(sys.frame(step, t));
            for o in observers.iter_mut() {
                o.frame(&f).map_err(SimError::Observer)?;
            }
        }
        if tracer_cfg.due(step, t) {
            let sample = sys.tracer_sample(&tracers, tracer_cfg.radius, step, t)?;
            for o in observers.iter_mut() {
                o.tracers(&sample).map_err(SimError::Observer)?;
            }
        }
        if let Some(reason) = reason {
            return Ok(RunSummary {
                steps: step,
                t,
                reason,
                last: d,
            });
        }
        sys.advance(dt, None)?;
        prev = Some((t, energy));
        t = if lands { target } else { t + dt };
        step += 1;
    }
}

/// The diagnostics row of a step from the force sums at its start.
fn diagnostics(
    step: u64,
    t: f64,
    dt: f64,
    s: &softjam_core::fields::ForceSums,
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
    }
}
