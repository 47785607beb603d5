//! `softjam.run(config, out)`: a simulation recorded to `out`, from a dict of run-file keys or
//! a run file's path. It runs on its own threads without the GIL; the calling thread checks
//! for Ctrl-C (signals reach Python's main thread only) and stops the run cleanly, so the
//! recording is finished and can be resumed, then raises KeyboardInterrupt.

use crate::error;
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyFloat, PyInt, PyList, PyString, PyTuple};
use softjam_sim::run::Start;
use softjam_sim::{Plan, RunConfig};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

/// A Python value as TOML: dicts are tables, lists and tuples arrays.
fn to_toml(v: &Bound<'_, PyAny>, key: &str) -> PyResult<toml::Value> {
    if v.is_instance_of::<PyBool>() {
        Ok(toml::Value::Boolean(v.extract()?))
    } else if v.is_instance_of::<PyInt>() {
        Ok(toml::Value::Integer(v.extract()?))
    } else if v.is_instance_of::<PyFloat>() {
        Ok(toml::Value::Float(v.extract()?))
    } else if v.is_instance_of::<PyString>() {
        Ok(toml::Value::String(v.extract()?))
    } else if let Ok(d) = v.cast::<PyDict>() {
        let mut t = toml::Table::new();
        for (k, x) in d.iter() {
            let k: String = k
                .extract()
                .map_err(|_| error(format!("the keys of `{key}` must be strings")))?;
            let path = if key.is_empty() {
                k.clone()
            } else {
                format!("{key}.{k}")
            };
            t.insert(k, to_toml(&x, &path)?);
        }
        Ok(toml::Value::Table(t))
    } else if v.is_instance_of::<PyList>() || v.is_instance_of::<PyTuple>() {
        let items: Vec<Bound<'_, PyAny>> = v.try_iter()?.collect::<PyResult<_>>()?;
        Ok(toml::Value::Array(
            items
                .iter()
                .map(|x| to_toml(x, key))
                .collect::<PyResult<_>>()?,
        ))
    } else {
        Err(error(format!(
            "invalid `{key}`: a {} cannot be written in a run file (use str, int, float, bool, list or dict)",
            v.get_type().name()?
        )))
    }
}

fn plan_from(config: &Bound<'_, PyAny>) -> PyResult<Plan> {
    let text = if let Ok(d) = config.cast::<PyDict>() {
        toml::to_string(&to_toml(d.as_any(), "")?)
            .map_err(|e| error(format!("the configuration cannot be written as TOML: {e}")))?
    } else {
        let path: PathBuf = config.extract().map_err(|_| {
            error("config must be a dict of run-file keys or the path of a run file")
        })?;
        std::fs::read_to_string(&path)
            .map_err(|e| error(format!("cannot read {}: {e}", path.display())))?
    };
    let c = RunConfig::from_toml(&text).map_err(error)?;
    c.validate().map_err(error)
}

fn run_dim<const D: usize>(
    plan: &Plan,
    out: &std::path::Path,
    stop: &AtomicBool,
) -> Result<softjam_run::Outcome, softjam_run::RunError> {
    let mut p = softjam_run::prepare::<D>(plan, Some(out), "python")?;
    softjam_run::drive(
        plan,
        &mut p.system,
        &p.schedule,
        p.recorder,
        &mut [],
        stop,
        Start::default(),
    )
}

/// Runs the configuration (a dict of run-file keys, or a run file's path) into the
/// recording `out`; returns a summary (steps, t, stop reason, wall time).
#[pyfunction]
#[pyo3(signature = (config, out, *, threads = None))]
pub fn run<'py>(
    py: Python<'py>,
    config: &Bound<'py, PyAny>,
    out: PathBuf,
    threads: Option<usize>,
) -> PyResult<Bound<'py, PyDict>> {
    let plan = plan_from(config)?;
    let threads = threads.unwrap_or(plan.config.threads);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| error(format!("cannot start {threads} threads: {e}")))?;
    let stop = Arc::new(AtomicBool::new(false));
    let (s, target) = (stop.clone(), out.clone());
    let worker = std::thread::spawn(move || {
        pool.install(|| match plan.dim {
            2 => run_dim::<2>(&plan, &target, &s),
            3 => run_dim::<3>(&plan, &target, &s),
            d => Err(softjam_run::RunError::Dimension(d)),
        })
    });
    let mut interrupted = None;
    while !worker.is_finished() {
        py.detach(|| std::thread::sleep(Duration::from_millis(50)));
        if interrupted.is_none() {
            if let Err(e) = py.check_signals() {
                stop.store(true, Ordering::Relaxed);
                interrupted = Some(e);
            }
        }
    }
    let outcome = worker
        .join()
        .map_err(|_| error("the simulation thread panicked"))?
        .map_err(error)?;
    if let Some(e) = interrupted {
        return Err(e);
    }
    let d = PyDict::new(py);
    d.set_item("path", out)?;
    d.set_item("steps", outcome.summary.steps)?;
    d.set_item("t", outcome.summary.t)?;
    d.set_item("reason", format!("{:?}", outcome.summary.reason))?;
    d.set_item("wall_s", outcome.wall_s)?;
    d.set_item("evaluations", outcome.evaluations)?;
    d.set_item("threads", outcome.threads)?;
    d.set_item("particle_steps_per_s", outcome.particle_steps_per_s())?;
    Ok(d)
}
