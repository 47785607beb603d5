//! `softjam.open(path)`: a recording's header, frame times, diagnostics, frames and tracer
//! samples. Arrays leave as bytes that the Python side views with `numpy.frombuffer` (one copy
//! out of the decoded frame, no per-particle Python objects).

use crate::arrow::ArrowStream;
use crate::error;
use crate::view::View;
use polars::prelude::{Column, DataFrame};
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict, PyList};
use softjam_analysis::analyze::Recording as Rec;
use softjam_core::Frame;
use softjam_record::{RawMessage, ReplayError};
use softjam_schema::fast_frame::{frame_from_bytes, images_into, packed_frame, PackedVelocities};
use std::any::Any;
use std::path::PathBuf;
use std::sync::Arc;

#[pyclass(frozen, name = "Recording", module = "softjam._softjam")]
pub struct Recording {
    pub inner: Arc<Rec>,
}

fn flat<T: Copy + Send + Sync + 'static, const D: usize>(
    rows: &[[T; D]],
    typestr: &'static str,
) -> View {
    View::owned(rows.iter().flatten().copied().collect::<Vec<T>>(), typestr)
}

/// A frame as (step, t, box_side, positions, images, velocities); the Python side shapes it.
fn frame_tuple<'py, const D: usize>(py: Python<'py>, f: &Frame<D>) -> PyResult<Bound<'py, PyAny>> {
    (
        f.step,
        f.t,
        f.box_side,
        flat(&f.positions, "<f8"),
        flat(&f.images, "<i4"),
        flat(&f.velocities, "<f8"),
    )
        .into_pyobject(py)
        .map(|t| t.into_any())
}

/// A frame message as that tuple, its arrays as [`View`]s: positions and f64 velocities are
/// views of the decompressed chunk (no copy), images are varints decoded into a new array;
/// an encoding softjam does not write goes through the full decoder.
fn message_tuple<'py, const D: usize>(
    py: Python<'py>,
    m: &RawMessage<'_>,
    rec: &Arc<Rec>,
) -> PyResult<Bound<'py, PyAny>> {
    let radii = &rec.replay().header().radii;
    let n = radii.len();
    let p = match packed_frame::<D>(m, n) {
        Some(Ok(p)) => p,
        Some(Err(e)) => return Err(error(e)),
        None => {
            let f = frame_from_bytes::<D>(m, radii).map_err(error)?;
            return frame_tuple(py, &f);
        }
    };
    let owner = || -> Box<dyn Any + Send + Sync> {
        match m.chunk() {
            Some(c) => Box::new(c),
            None => Box::new(rec.clone()),
        }
    };
    let positions = View::borrowed(owner(), p.positions, "<f8");
    let mut images = vec![0i32; n * D];
    if !images_into(p.images, &mut images) {
        return Err(error(format!(
            "frame at t = {}: its image counts are not {} packed varints (a corrupt message)",
            p.t,
            n * D
        )));
    }
    let images = View::owned(images, "<i4");
    let velocities = match p.velocities {
        PackedVelocities::F64(v) => View::borrowed(owner(), v, "<f8"),
        PackedVelocities::F32(v) => View::owned(
            v.chunks_exact(4)
                .map(|c| f64::from(f32::from_le_bytes([c[0], c[1], c[2], c[3]])))
                .collect::<Vec<f64>>(),
            "<f8",
        ),
    };
    (p.step, p.t, p.box_side, positions, images, velocities)
        .into_pyobject(py)
        .map(|t| t.into_any())
}

fn toml_to_py<'py>(py: Python<'py>, v: &toml::Value) -> PyResult<Bound<'py, PyAny>> {
    Ok(match v {
        toml::Value::String(s) => s.into_pyobject(py)?.into_any(),
        toml::Value::Integer(i) => i.into_pyobject(py)?.into_any(),
        toml::Value::Float(x) => x.into_pyobject(py)?.into_any(),
        toml::Value::Boolean(b) => b.into_pyobject(py)?.to_owned().into_any(),
        toml::Value::Datetime(d) => d.to_string().into_pyobject(py)?.into_any(),
        toml::Value::Array(a) => {
            let l = PyList::empty(py);
            for x in a {
                l.append(toml_to_py(py, x)?)?;
            }
            l.into_any()
        }
        toml::Value::Table(t) => {
            let d = PyDict::new(py);
            for (k, x) in t {
                d.set_item(k, toml_to_py(py, x)?)?;
            }
            d.into_any()
        }
    })
}

#[pymethods]
impl Recording {
    /// The run header: versions, seed, dim, n, box_side, phi, schedule, conventions, tracer ids
    /// and `config` (the resolved run configuration, every key, as a dict; `config_toml` as
    /// written). Radii come separately, as `radii` bytes.
    fn _header<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let h = self.inner.replay().header();
        let d = PyDict::new(py);
        d.set_item("format_version", h.format_version)?;
        d.set_item("softjam_version", &h.softjam_version)?;
        d.set_item("git_commit", &h.git_commit)?;
        d.set_item("config_toml", &h.config_toml)?;
        let config: toml::Value = toml::from_str(&h.config_toml)
            .map_err(|e| error(format!("the header's config_toml does not parse: {e}")))?;
        d.set_item("config", toml_to_py(py, &config)?)?;
        d.set_item("seed", h.seed)?;
        d.set_item("dim", h.dim)?;
        d.set_item("n", h.n)?;
        d.set_item("box_side", h.box_side)?;
        d.set_item("phi", h.phi)?;
        if let Some(s) = &h.schedule {
            d.set_item("scheduled_frame_times", s.frame_times.clone())?;
            d.set_item("diagnostics_every", s.diagnostics_every)?;
            d.set_item("tracers_every", s.tracers_every)?;
        }
        d.set_item("position_convention", &h.position_convention)?;
        d.set_item("velocity_precision", &h.velocity_precision)?;
        d.set_item("log_time_convention", &h.log_time_convention)?;
        d.set_item("tracer_ids", h.tracer_ids.clone())?;
        d.set_item("t_start", h.t_start)?;
        d.set_item("step_start", h.step_start)?;
        d.set_item("finished", self.inner.replay().is_finished())?;
        d.set_item("path", self.inner.replay().path())?;
        let radii: Vec<u8> = h.radii.iter().flat_map(|r| r.to_le_bytes()).collect();
        d.set_item("radii", PyBytes::new(py, &radii))?;
        Ok(d)
    }

    /// Times of the readable frames, in file order (the first call reads the file through).
    #[getter]
    fn times(&self, py: Python<'_>) -> PyResult<Vec<f64>> {
        let rec = self.inner.clone();
        py.detach(move || rec.frame_times().map(<[f64]>::to_vec))
            .map_err(error)
    }

    /// True when the file was not finished or is cut short.
    #[getter]
    fn truncated(&self, py: Python<'_>) -> PyResult<bool> {
        let rec = self.inner.clone();
        py.detach(move || rec.truncated()).map_err(error)
    }

    /// Per-step diagnostics as an Arrow stream (`t`, `step`, `V`, `v_rms`, …).
    fn _diagnostics(&self, py: Python<'_>) -> PyResult<ArrowStream> {
        let rec = self.inner.clone();
        let allow = rec.allow_truncated();
        let (df, _) = py
            .detach(move || rec.replay().diagnostics_frame(allow))
            .map_err(error)?;
        Ok(ArrowStream::new(df))
    }

    /// The frame nearest `t`, as a tuple for the Python side.
    fn _frame<'py>(&self, py: Python<'py>, t: f64) -> PyResult<Bound<'py, PyAny>> {
        let r = self.inner.replay();
        let m = r.frame_message_nearest(t).map_err(error)?;
        match r.dim() {
            2 => message_tuple::<2>(py, &m, &self.inner),
            _ => message_tuple::<3>(py, &m, &self.inner),
        }
    }

    /// Every readable frame in file order, decoded one at a time.
    fn _frames(&self) -> Frames {
        Frames::new(self.inner.clone())
    }

    /// Tracer samples as one long table: t, step, id, x, y[, z], vx, vy[, vz].
    fn _tracers(&self, py: Python<'_>) -> PyResult<ArrowStream> {
        let rec = self.inner.clone();
        let df = py
            .detach(move || match rec.dim() {
                2 => tracers::<2>(&rec),
                _ => tracers::<3>(&rec),
            })
            .map_err(error)?;
        Ok(ArrowStream::new(df))
    }
}

fn tracers<const D: usize>(rec: &Rec) -> Result<DataFrame, String> {
    let (mut t, mut step, mut id) = (Vec::new(), Vec::new(), Vec::new());
    let mut x: Vec<Vec<f64>> = vec![Vec::new(); D];
    let mut v: Vec<Vec<f64>> = vec![Vec::new(); D];
    for s in rec
        .replay()
        .tracer_samples::<D>()
        .map_err(|e| e.to_string())?
    {
        let s = match s {
            Ok(s) => s,
            Err(ReplayError::Truncated { .. }) if rec.allow_truncated() => break,
            Err(e) => return Err(e.to_string()),
        };
        for (k, &i) in s.ids.iter().enumerate() {
            t.push(s.t);
            step.push(s.step);
            id.push(i);
            for c in 0..D {
                x[c].push(s.positions[k][c]);
                v[c].push(s.velocities[k][c]);
            }
        }
    }
    let mut cols = vec![
        Column::new("t".into(), t),
        Column::new("step".into(), step),
        Column::new("id".into(), id),
    ];
    for (c, name) in ["x", "y", "z"].iter().take(D).enumerate() {
        cols.push(Column::new((*name).into(), std::mem::take(&mut x[c])));
    }
    for (c, name) in ["vx", "vy", "vz"].iter().take(D).enumerate() {
        cols.push(Column::new((*name).into(), std::mem::take(&mut v[c])));
    }
    DataFrame::new_infer_height(cols).map_err(|e| e.to_string())
}

type FrameIter<'a> = Box<dyn Iterator<Item = Result<RawMessage<'a>, ReplayError>> + Send + 'a>;

self_cell::self_cell!(
    struct FramesCell {
        owner: Arc<Rec>,
        #[not_covariant]
        dependent: FrameIter,
    }
);

/// The frames of a recording, one per `next`; owns (a share of) the recording.
#[pyclass(unsendable, name = "Frames", module = "softjam._softjam")]
pub struct Frames {
    cell: FramesCell,
}

impl Frames {
    fn new(rec: Arc<Rec>) -> Self {
        Self {
            cell: FramesCell::new(rec, |r| Box::new(r.replay().frame_messages())),
        }
    }
}

#[pymethods]
impl Frames {
    fn __iter__(slf: PyRef<'_, Self>) -> PyRef<'_, Self> {
        slf
    }

    /// Waits for the next frame's chunk with the GIL released (it is decompressed ahead on
    /// other threads), then shapes the frame.
    fn __next__<'py>(&mut self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyAny>>> {
        self.cell
            .with_dependent_mut(|rec, it| match py.detach(|| it.next()) {
                None => Ok(None),
                Some(Ok(m)) => match rec.dim() {
                    2 => message_tuple::<2>(py, &m, rec).map(Some),
                    _ => message_tuple::<3>(py, &m, rec).map(Some),
                },
                Some(Err(ReplayError::Truncated { .. })) if rec.allow_truncated() => Ok(None),
                Some(Err(e)) => Err(error(e)),
            })
    }
}

/// `softjam.open`: a recording for reading; truncated or unfinished files need
/// `allow_truncated=True` and are then read up to their last complete chunk.
#[pyfunction]
#[pyo3(signature = (path, allow_truncated = false))]
pub fn open(py: Python<'_>, path: PathBuf, allow_truncated: bool) -> PyResult<Recording> {
    let rec = py
        .detach(move || Rec::open(&path, allow_truncated))
        .map_err(error)?;
    Ok(Recording {
        inner: Arc::new(rec),
    })
}
