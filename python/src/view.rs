//! Read-only arrays that numpy views without a copy: a frame's positions and velocities stay
//! where the decompressed chunk holds them. Handed to numpy through `__array_interface__`
//! (the buffer protocol is not in the limited API of the Python versions the wheel covers);
//! the array's base is the `View`, which keeps its bytes alive.

use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::any::Any;

#[pyclass(frozen, name = "View", module = "softjam._softjam")]
pub struct View {
    _owner: Box<dyn Any + Send + Sync>,
    ptr: usize,
    len: usize,
    typestr: &'static str,
}

impl View {
    /// `len` elements of `typestr` at `bytes`, which `owner` keeps alive and unchanged.
    pub fn borrowed(
        owner: Box<dyn Any + Send + Sync>,
        bytes: &[u8],
        typestr: &'static str,
    ) -> Self {
        let width = typestr[2..].parse::<usize>().expect("typestr like <f8");
        debug_assert_eq!(bytes.len() % width, 0);
        Self {
            ptr: bytes.as_ptr() as usize,
            len: bytes.len() / width,
            typestr,
            _owner: owner,
        }
    }

    pub fn owned<T: Send + Sync + 'static>(v: Vec<T>, typestr: &'static str) -> Self {
        let (ptr, len) = (v.as_ptr() as usize, v.len());
        Self {
            _owner: Box::new(v),
            ptr,
            len,
            typestr,
        }
    }
}

#[pymethods]
impl View {
    #[getter]
    fn __array_interface__<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        d.set_item("shape", (self.len,))?;
        d.set_item("typestr", self.typestr)?;
        d.set_item("data", (self.ptr, true))?;
        d.set_item("version", 3)?;
        Ok(d)
    }

    fn __len__(&self) -> usize {
        self.len
    }
}
