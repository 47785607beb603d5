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
