//! The `softjam._softjam` extension module behind the `softjam` Python package: thin bindings
//! over `softjam-analysis` and `softjam-record`; the Python side (python/softjam/) shapes
//! arrays and tables.

mod analyze;
mod arrow;
mod recording;
mod run;
mod view;

use pyo3::create_exception;
use pyo3::exceptions::PyException;
use pyo3::prelude::*;

create_exception!(
    _softjam,
    SoftjamError,
    PyException,
    "An error from softjam: bad input, a missing, truncated or corrupt recording; the message is the command line's."
);

/// The error as Python sees it: the same message the command line prints.
pub(crate) fn error(e: impl std::fmt::Display) -> PyErr {
    SoftjamError::new_err(e.to_string())
}

#[pymodule]
fn _softjam(m: &Bound<'_, PyModule>) -> PyResult<()> {
    // An ImportError that says why rather than SIGILL on a CPU without the build's
    // extensions (the module's own code may use them from here on).
    softjam_core::cpu::check()
        .map_err(|e| pyo3::exceptions::PyImportError::new_err(format!("softjam: {e}")))?;
    m.add("SoftjamError", m.py().get_type::<SoftjamError>())?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add_class::<recording::Recording>()?;
    m.add_class::<recording::Frames>()?;
    m.add_class::<view::View>()?;
    m.add_class::<arrow::ArrowStream>()?;
    m.add_function(wrap_pyfunction!(recording::open, m)?)?;
    m.add_function(wrap_pyfunction!(run::run, m)?)?;
    for f in [
        wrap_pyfunction!(analyze::decay, m)?,
        wrap_pyfunction!(analyze::speeds, m)?,
        wrap_pyfunction!(analyze::fields, m)?,
        wrap_pyfunction!(analyze::correlate, m)?,
        wrap_pyfunction!(analyze::msd, m)?,
        wrap_pyfunction!(analyze::displacements, m)?,
        wrap_pyfunction!(analyze::intermittency, m)?,
        wrap_pyfunction!(analyze::all, m)?,
        wrap_pyfunction!(analyze::defaults, m)?,
    ] {
        m.add_function(f)?;
    }
    Ok(())
}
