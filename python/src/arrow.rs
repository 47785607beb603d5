//! Tables to Python polars through the Arrow C stream interface (the PyCapsule protocol,
//! `__arrow_c_stream__`): the columns' buffers are handed over as they are, not copied through
//! Python objects. `pl.DataFrame(stream)` takes them.

use polars::prelude::{CompatLevel, DataFrame};
use polars_arrow::array::{Array, StructArray};
use polars_arrow::datatypes::{ArrowDataType, Field as ArrowField};
use polars_arrow::ffi::{export_iterator, ArrowArrayStream};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyCapsule;
use std::sync::Mutex;

/// One table on its way to Python: exported once, on the first `__arrow_c_stream__`.
#[pyclass(frozen, name = "ArrowStream", module = "softjam._softjam")]
pub struct ArrowStream {
    df: Mutex<Option<DataFrame>>,
}

impl ArrowStream {
    pub fn new(df: DataFrame) -> Self {
        Self {
            df: Mutex::new(Some(df)),
        }
    }
}

#[pymethods]
impl ArrowStream {
    /// The Arrow C stream of the table's record batches (each a struct array of its columns).
    #[pyo3(signature = (requested_schema = None))]
    fn __arrow_c_stream__<'py>(
        &self,
        py: Python<'py>,
        requested_schema: Option<Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyCapsule>> {
        // The schema is the table's own: a request for another is not honoured (the protocol
        // allows a producer to ignore it).
        let _ = requested_schema;
        let df = self
            .df
            .lock()
            .map_err(|_| PyValueError::new_err("the table's lock was poisoned"))?
            .take()
            .ok_or_else(|| PyValueError::new_err("this table was handed over already"))?;
        let stream = export(df).map_err(|e| PyValueError::new_err(e.to_string()))?;
        // The consumer moves the stream out of the capsule (leaving `release` empty); the
        // capsule's destructor drops what is left, which releases an unconsumed stream.
        PyCapsule::new_with_value(py, stream, c"arrow_array_stream")
    }
}

fn export(mut df: DataFrame) -> polars::prelude::PolarsResult<ArrowArrayStream> {
    df.align_chunks_par();
    let compat = CompatLevel::newest();
    let fields: Vec<ArrowField> = df
        .columns()
        .iter()
        .map(|c| c.field().to_arrow(compat))
        .collect();
    let dtype = ArrowDataType::Struct(fields);
    let batches: Vec<_> = if df.width() == 0 {
        Vec::new()
    } else {
        df.iter_chunks(compat, false)
            .map(|rb| {
                let h = rb.height();
                StructArray::try_new(dtype.clone(), h, rb.into_arrays(), None)
                    .map(|a| a.boxed() as Box<dyn Array>)
            })
            .collect()
    };
    Ok(export_iterator(
        Box::new(batches.into_iter()),
        ArrowField::new("".into(), dtype, false),
    ))
}
