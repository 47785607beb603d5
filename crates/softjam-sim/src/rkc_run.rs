//! The run loop of the stabilized integrator: every step lands exactly on the frame times and
//! t_end, the stage count follows the stiffness of the step's start (rkc::PROBE_SAFETY), and rejected
//! attempts are retried with a shorter step.

use crate::config::{Plan, Rkc};
use crate::rkc::{take_step, Controller, Failure};
use crate::run::{
    diagnostics, interrupted_summary, put_drag, Outputs, RunSummary, SimError, Start, StopReason,
};
use crate::schedule::Schedule;
use crate::system::System;
use softjam_core::fields::ForceSums;
use softjam_core::StepState;
use std::sync::atomic::{AtomicBool, Ordering};

pub(crate) fn run<const D: usize>(
    plan: &Plan,
    k: &Rkc,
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
    // Of the step that arrived here, and the rejections since the last row.
    let mut arrived = start.state;
    let mut ctl = Controller {
        h: if arrived.h > 0.0 { arrived.h } else { k.h0 },
        h_prev: arrived.h_prev,
        err_prev: arrived.err_prev,
    };
    // The forces of this configuration (a checkpoint's are the same numbers: forces depend on
    // the positions and the list alone).
    let (mut sums, bound) = sys.compute_forces_and_stiffness();
    let mut rho = sys.rho_for_stages(bound);
    loop {
        let interrupted = stop.load(Ordering::Relaxed);
        let state = StepState {
            h: ctl.h,
            h_prev: ctl.h_prev,
            err_prev: ctl.err_prev,
            ..arrived
        };
        out.checkpoint_if(interrupted, step, || sys.checkpoint(step, t, prev, state))?;
        if interrupted {
            return Ok(interrupted_summary(step, t));
        }
        let reason = if t >= c.t_end {
            Some(StopReason::ReachedEnd)
        } else if c.steps.is_some_and(|m| step >= m) {
            Some(StopReason::ReachedStepLimit)
        } else if sums.force2_max == 0.0 {
            Some(StopReason::AtRest)
        } else {
            None
        };
        let row = |dt: f64, sums: ForceSums, rebuilds: u64| {
            let mut d = diagnostics(step, t, dt, &sums, n, prev, rebuilds);
            d.stages = arrived.stages;
            d.rejected = arrived.rejected;
            d.error = arrived.error;
            d.rho = rho;
            d
        };
        out.configuration(sys, step, t, frames.contains(t))?;
        if let Some(reason) = reason {
            let d = row(0.0, sums, sys.rebuilds());
            out.diagnostics(&d, true)?;
            return Ok(RunSummary {
                steps: step,
                t,
                reason,
                last: d,
            });
        }
        let target = frames.next_after(t).map_or(c.t_end, |f| f.min(c.t_end));
        let rebuilds = sys.rebuilds();
        // The power of this configuration, before the stages' solves replace it.
        let power = sys.drag_solve().map(|(_, p)| p / n);
        sys.drag_tally_reset();
        let taken = take_step(sys, k, &mut ctl, rho, t, target)?;
        // As in an Euler row, the CG columns are of the step that leaves this row (here every
        // solve of its attempts), and a solve that missed its tolerance stops the run.
        let solves = sys.drag_tally();
        if let Some(s) = solves.filter(|s| !s.converged) {
            return Err(SimError::unconverged(step, t, s));
        }
        let s = match taken {
            Ok(s) => s,
            Err(Failure::StepTooSmall { rejected, .. }) => {
                // Back at the start of the step; the last row says how many attempts failed.
                sys.rkc_restore();
                let mut d = row(0.0, sums, rebuilds);
                d.rejected += rejected;
                out.diagnostics(&d, true)?;
                return Ok(RunSummary {
                    steps: step,
                    t,
                    reason: StopReason::ToleranceNotMet,
                    last: d,
                });
            }
        };
        let mut d = row(s.h, sums, rebuilds);
        if let (Some(solves), Some(power)) = (solves, power) {
            put_drag(&mut d, solves, power);
        }
        let emitted = out.diagnostics(&d, false)?;
        let pending = if emitted { 0 } else { arrived.rejected };
        arrived = StepState {
            stages: s.stages,
            rejected: pending + s.rejected,
            error: s.error,
            ..StepState::default()
        };
        prev = Some((t, d.energy));
        sums = *sys.sums();
        rho = s.rho;
        t = if s.landed { target } else { t + s.h };
        step += 1;
    }
}
