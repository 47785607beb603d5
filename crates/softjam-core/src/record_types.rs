//! Application types that leave the simulator: per-step diagnostics and checkpoints.

use crate::Vector;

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
    /// The step that arrived at this row: its force evaluations (1 for Euler, s for an s-stage
    /// RKC step; 0 on a run's first row), the attempts rejected since the previous row, and its
    /// local error estimate (max over particles of the displacement error, in units of R_s;
    /// NaN where unknown).
    pub stages: u32,
    pub rejected: u64,
    pub error: f64,
    /// The bound on ρ(H) the stabilized integrator used from this row (NaN for Euler).
    pub rho: f64,
    /// With DPD drag: (1/N) Σ_i F_i·v_i, the rate at which the drag dissipates energy, so that
    /// dV/dt = −power (it is v_rms² for solvent drag, where it is left NaN), and the
    /// conjugate-gradient iterations and final relative residual of this row's solve.
    pub power: f64,
    pub cg_iterations: u32,
    pub cg_residual: f64,
}

/// What an integrator carries from one step to the next beyond the particles: the proposed
/// step and the controller's memory, and what the next diagnostics row reports of the step
/// that arrived. Checkpointed, so a resumed run continues bit for bit.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepState {
    /// The step the controller proposes next (0 before the first step, and for Euler).
    pub h: f64,
    /// The last accepted step and its error in units of the tolerance (0 when none yet).
    pub h_prev: f64,
    pub err_prev: f64,
    /// Of the step that arrived: force evaluations, rejected attempts, error estimate.
    pub stages: u32,
    pub rejected: u64,
    pub error: f64,
    /// The stabilized integrator's power iteration on the contact stiffness: its last estimate
    /// of ρ and the iterations since its start (the vector is [`Checkpoint::probe`]).
    pub probe_rho: f64,
    pub probe_iterations: u32,
}

impl Default for StepState {
    fn default() -> Self {
        Self {
            h: 0.0,
            h_prev: 0.0,
            err_prev: 0.0,
            stages: 0,
            rejected: 0,
            error: f64::NAN,
            probe_rho: 0.0,
            probe_iterations: 0,
        }
    }
}

/// The complete state needed to resume a run bit for bit. Arrays are in the simulator's
/// internal (cell-sorted) order, on which the neighbour list and the summation order depend.
#[derive(Clone, Debug, PartialEq)]
pub struct Checkpoint<const D: usize> {
    pub step: u64,
    pub t: f64,
    pub box_side: f64,
    pub skin: f64,
    pub ids: Vec<u32>,
    pub radii: Vec<f64>,
    pub positions: Vec<Vector<D>>,
    pub images: Vec<[i32; D]>,
    /// Positions at the last neighbour-list build; the list is rebuilt from them on resume.
    pub build_positions: Vec<Vector<D>>,
    pub builds: u64,
    /// The previous diagnostics row's (t, V), for dV/dt on the first resumed row.
    pub previous: Option<(f64, f64)>,
    /// The forces held at the top of the step (Euler: the previous step's, whose change gives
    /// the error estimate; RKC: those of this configuration). Empty in older recordings.
    pub forces: Vec<Vector<D>>,
    pub step_state: StepState,
    /// The stabilized integrator's power-iteration vector, internal order (empty for Euler and
    /// in older recordings).
    pub probe: Vec<Vector<D>>,
}

/// The tracer particles and every particle within `radius` of one of them at one step, in
/// identity order: enough to compute the tracers' D² and dV_i/dt offline.
#[derive(Clone, Debug, PartialEq)]
pub struct TracerSample<const D: usize> {
    pub step: u64,
    pub t: f64,
    pub box_side: f64,
    pub radius: f64,
    /// Sorted particle ids (tracers and their neighbours).
    pub ids: Vec<u32>,
    pub positions: Vec<Vector<D>>,
    pub images: Vec<[i32; D]>,
    pub velocities: Vec<Vector<D>>,
}

pub type ObserverError = Box<dyn std::error::Error + Send + Sync>;

/// Where diagnostics and frames go (a recorder, a live viewer, a progress bar).
pub trait Observer<const D: usize> {
    fn diagnostics(&mut self, d: &Diagnostics) -> Result<(), ObserverError>;
    /// Frames are shared (`Arc`) so that an output can keep one without copying it.
    fn frame(&mut self, _f: &std::sync::Arc<crate::Frame<D>>) -> Result<(), ObserverError> {
        Ok(())
    }
    /// Tracer particles with their neighbourhoods, at the steps the schedule asks for.
    fn tracers(&mut self, _s: &TracerSample<D>) -> Result<(), ObserverError> {
        Ok(())
    }
    /// The state at the top of a step, before anything of that step was emitted.
    fn checkpoint(&mut self, _c: &Checkpoint<D>) -> Result<(), ObserverError> {
        Ok(())
    }
}
