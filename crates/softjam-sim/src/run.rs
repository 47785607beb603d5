//! The run loop: force pass, diagnostics, frames, Δt, Euler update, repeat.

use crate::config::{Plan, TimeStep};
use crate::schedule::Schedule;
use crate::system::System;
use softjam_core::Frame;
use std::sync::atomic::{AtomicBool, Ordering};

/// Per-step diagnostics of the configuration at time t.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Diagnostics {
    pub step: u64,
    pub t: f64,
    /// The step taken from t to the next row (0 on the last row).
    pub dt: f64,
    /// Energy per particle V = (1/N) Σ_i V_i.
    pub energy: f64,
    pub v_rms: f64,
    pub v_max: f64,
    /// (V(t) − V(t_prev)) / (t − t_prev): the measured rate, to be compared with −v_rms²
    /// (NaN on the first row).
    pub dv_dt: f64,
    /// Mean contact number z = 2 · (contacts) / N.
    pub z: f64,
    /// Neighbour-list builds so far.
    pub rebuilds: u64,
}

pub type ObserverError = Box<dyn std::error::Error + Send + Sync>;

/// Where diagnostics and frames go (a recorder, a live viewer, a progress bar).
pub trait Observer<const D: usize> {
    fn diagnostics(&mut self, d: &Diagnostics) -> Result<(), ObserverError>;
    fn frame(&mut self, _f: &Frame<D>) -> Result<(), ObserverError> {
        Ok(())
    }
}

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

/// Runs the plan from `sys` at (step, t) until t_end, the step limit, rest or `stop`.
pub fn run<const D: usize>(
    plan: &Plan,
    sys: &mut System<D>,
    frames: &Schedule,
    observers: &mut [&mut dyn Observer<D>],
    stop: &AtomicBool,
) -> Result<RunSummary, SimError> {
    let c = &plan.config;
    let n = sys.len() as f64;
    let mut step = 0u64;
    let mut t = 0.0f64;
    let mut prev: Option<(f64, f64)> = None;
    loop {
        let s = sys.compute_forces();
        let v_max = s.force2_max.sqrt();
        let energy = s.energy / n;
        let reason = if t >= c.t_end {
            Some(StopReason::ReachedEnd)
        } else if c.steps.is_some_and(|m| step >= m) {
            Some(StopReason::ReachedStepLimit)
        } else if v_max == 0.0 {
            Some(StopReason::AtRest)
        } else if stop.load(Ordering::Relaxed) {
            Some(StopReason::Interrupted)
        } else {
            None
        };
        // Land exactly on the next frame time and on t_end.
        let target = frames.next_after(t).map_or(c.t_end, |f| f.min(c.t_end));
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
        let d = Diagnostics {
            step,
            t,
            dt: if reason.is_some() { 0.0 } else { dt },
            energy,
            v_rms: (s.force2 / n).sqrt(),
            v_max,
            dv_dt: prev.map_or(f64::NAN, |(t0, e0)| (energy - e0) / (t - t0)),
            z: s.contacts as f64 / n, // `contacts` counts each contact twice
            rebuilds: sys.rebuilds(),
        };
        for o in observers.iter_mut() {
            o.diagnostics(&d).map_err(SimError::Observer)?;
        }
        if frames.contains(t) {
            let f = sys.frame(step, t);
            for o in observers.iter_mut() {
                o.frame(&f).map_err(SimError::Observer)?;
            }
        }
        if let Some(reason) = reason {
            return Ok(RunSummary { steps: step, t, reason, last: d });
        }
        sys.advance(dt, None)?;
        prev = Some((t, energy));
        t = if lands { target } else { t + dt };
        step += 1;
    }
}
