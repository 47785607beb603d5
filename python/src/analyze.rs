//! `softjam.analyze.*`: the library's analyses, same options and defaults as
//! `softjam-analyze`, tables returned in memory. The GIL is released while they run.

use crate::arrow::ArrowStream;
use crate::error;
use crate::recording::Recording;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use softjam_analysis::analyze::{
    self as lib, CorrelateOptions, DecayOptions, DisplacementOptions, FieldsOptions,
    IntermittencyOptions, MsdOptions, PairCounting, Recording as Rec, Sink, SpeedsOptions, Tables,
};
use softjam_analysis::AnalysisError;

/// (tables as [(name, stream, meta)], notes) for the Python side.
type Out = (
    Vec<(String, ArrowStream, Vec<(String, String)>)>,
    Vec<String>,
);

fn run(
    py: Python<'_>,
    rec: &Recording,
    f: impl FnOnce(&Rec, &mut dyn Sink) -> Result<(), AnalysisError> + Send,
) -> PyResult<Out> {
    let r = rec.inner.clone();
    let t = py.detach(move || Tables::of(|s| f(&r, s))).map_err(error)?;
    Ok((
        t.tables
            .into_iter()
            .map(|t| (t.name, ArrowStream::new(t.frame), t.meta))
            .collect(),
        t.notes,
    ))
}

#[pyfunction]
#[pyo3(signature = (rec, *, fit_min = None, fit_max = None))]
pub fn decay(
    py: Python<'_>,
    rec: &Recording,
    fit_min: Option<f64>,
    fit_max: Option<f64>,
) -> PyResult<Out> {
    let d = DecayOptions::default();
    let o = DecayOptions {
        fit_min: fit_min.unwrap_or(d.fit_min),
        fit_max: fit_max.or(d.fit_max),
    };
    run(py, rec, move |r, s| lib::decay(r, &o, s))
}

#[pyfunction]
#[pyo3(signature = (rec, *, times = None, width = None))]
pub fn speeds(
    py: Python<'_>,
    rec: &Recording,
    times: Option<Vec<f64>>,
    width: Option<f64>,
) -> PyResult<Out> {
    let d = SpeedsOptions::default();
    let o = SpeedsOptions {
        times: times.unwrap_or(d.times),
        width: width.unwrap_or(d.width),
    };
    run(py, rec, move |r, s| lib::speeds(r, &o, s))
}

#[pyfunction]
#[pyo3(signature = (rec, *, times = None, fraction = None, radius = None))]
pub fn fields(
    py: Python<'_>,
    rec: &Recording,
    times: Option<Vec<f64>>,
    fraction: Option<f64>,
    radius: Option<f64>,
) -> PyResult<Out> {
    let d = FieldsOptions::default();
    let o = FieldsOptions {
        times: times.unwrap_or(d.times),
        fraction: fraction.unwrap_or(d.fraction),
        radius: radius.unwrap_or(d.radius),
    };
    run(py, rec, move |r, s| lib::fields(r, &o, s))
}

#[pyfunction]
#[pyo3(signature = (rec, *, times = None, r_max = None, dr = None, fraction = None,
    threshold = None, radius = None, fit_min = None, fit_max = None, method = None))]
#[allow(clippy::too_many_arguments)]
pub fn correlate(
    py: Python<'_>,
    rec: &Recording,
    times: Option<Vec<f64>>,
    r_max: Option<f64>,
    dr: Option<f64>,
    fraction: Option<f64>,
    threshold: Option<f64>,
    radius: Option<f64>,
    fit_min: Option<f64>,
    fit_max: Option<f64>,
    method: Option<String>,
) -> PyResult<Out> {
    let d = CorrelateOptions::default();
    let o = CorrelateOptions {
        times: times.unwrap_or(d.times),
        r_max: r_max.unwrap_or(d.r_max),
        dr: dr.unwrap_or(d.dr),
        fraction: fraction.unwrap_or(d.fraction),
        threshold: threshold.unwrap_or(d.threshold),
        radius: radius.unwrap_or(d.radius),
        fit_min: fit_min.or(d.fit_min),
        fit_max: fit_max.or(d.fit_max),
        method: match method {
            Some(m) => PairCounting::parse(&m).map_err(error)?,
            None => d.method,
        },
    };
    run(py, rec, move |r, s| lib::correlate(r, &o, s))
}

#[pyfunction]
#[pyo3(signature = (rec, *, waiting = None))]
pub fn msd(py: Python<'_>, rec: &Recording, waiting: Option<Vec<f64>>) -> PyResult<Out> {
    let o = MsdOptions {
        waiting: waiting.unwrap_or_default(),
    };
    run(py, rec, move |r, s| lib::msd(r, &o, s))
}

#[pyfunction]
#[pyo3(signature = (rec, *, from_, to, sub_box = None))]
pub fn displacements(
    py: Python<'_>,
    rec: &Recording,
    from_: f64,
    to: f64,
    sub_box: Option<Vec<f64>>,
) -> PyResult<Out> {
    let o = DisplacementOptions {
        from: from_,
        to,
        sub_box: sub_box.unwrap_or_default(),
    };
    run(py, rec, move |r, s| lib::displacements(r, &o, s))
}

#[pyfunction]
#[pyo3(signature = (rec, *, at = None, width = None, radius = None))]
pub fn intermittency(
    py: Python<'_>,
    rec: &Recording,
    at: Option<f64>,
    width: Option<f64>,
    radius: Option<f64>,
) -> PyResult<Out> {
    let d = IntermittencyOptions::default();
    let o = IntermittencyOptions {
        at: at.or(d.at),
        width: width.unwrap_or(d.width),
        radius: radius.unwrap_or(d.radius),
    };
    run(py, rec, move |r, s| lib::intermittency(r, &o, s))
}

#[pyfunction]
#[pyo3(signature = (rec, *, times = None))]
pub fn all(py: Python<'_>, rec: &Recording, times: Option<Vec<f64>>) -> PyResult<Out> {
    let times = times.unwrap_or_default();
    run(py, rec, move |r, s| lib::all(r, &times, s))
}

/// The library's defaults, by analysis and option: what the stubs and docstrings promise.
#[pyfunction]
pub fn defaults(py: Python<'_>) -> PyResult<Bound<'_, PyDict>> {
    let d = PyDict::new(py);
    let put = |name: &str, items: Vec<(&str, Py<PyAny>)>| -> PyResult<()> {
        let e = PyDict::new(py);
        for (k, v) in items {
            e.set_item(k, v)?;
        }
        d.set_item(name, e)
    };
    let o = |v: Option<f64>| -> PyResult<Py<PyAny>> { Ok(v.into_pyobject(py)?.unbind()) };
    let f = |v: f64| -> PyResult<Py<PyAny>> { Ok(v.into_pyobject(py)?.into_any().unbind()) };
    let empty = || -> Py<PyAny> { PyList::empty(py).into_any().unbind() };
    let dd = DecayOptions::default();
    put(
        "decay",
        vec![("fit_min", f(dd.fit_min)?), ("fit_max", o(dd.fit_max)?)],
    )?;
    let sp = SpeedsOptions::default();
    put("speeds", vec![("times", empty()), ("width", f(sp.width)?)])?;
    let fi = FieldsOptions::default();
    put(
        "fields",
        vec![
            ("times", empty()),
            ("fraction", f(fi.fraction)?),
            ("radius", f(fi.radius)?),
        ],
    )?;
    let c = CorrelateOptions::default();
    put(
        "correlate",
        vec![
            ("times", empty()),
            ("r_max", f(c.r_max)?),
            ("dr", f(c.dr)?),
            ("fraction", f(c.fraction)?),
            ("threshold", f(c.threshold)?),
            ("radius", f(c.radius)?),
            ("fit_min", o(c.fit_min)?),
            ("fit_max", o(c.fit_max)?),
            (
                "method",
                c.method.name().into_pyobject(py)?.into_any().unbind(),
            ),
        ],
    )?;
    put("msd", vec![("waiting", empty())])?;
    put("displacements", vec![("sub_box", empty())])?;
    let i = IntermittencyOptions::default();
    put(
        "intermittency",
        vec![
            ("at", o(i.at)?),
            ("width", f(i.width)?),
            ("radius", f(i.radius)?),
        ],
    )?;
    put("all", vec![("times", empty())])?;
    Ok(d)
}
