//! Tables as Polars frames, written as Parquet (or CSV) with their provenance in the file's
//! key-value metadata.

use crate::AnalysisError;
use polars::prelude::*;
use std::path::Path;

/// A column from a Vec.
pub fn col<T, V>(name: &str, v: V) -> Column
where
    Series: NamedFrom<V, [T]>,
{
    Column::new(name.into(), v)
}

pub fn frame(columns: Vec<Column>) -> Result<DataFrame, AnalysisError> {
    Ok(DataFrame::new_infer_height(columns)?)
}

/// Writes `df` as Parquet (`format = "parquet"`) or CSV, with `meta` as key-value metadata
/// (Parquet) or as a sidecar `.meta.txt` (CSV, which has no metadata).
pub fn write(
    df: &mut DataFrame,
    path: &Path,
    format: &str,
    meta: &[(String, String)],
) -> Result<(), AnalysisError> {
    let io = |source| AnalysisError::Io {
        path: path.display().to_string(),
        source,
    };
    let file = std::fs::File::create(path).map_err(io)?;
    match format {
        "parquet" => {
            ParquetWriter::new(file)
                .with_key_value_metadata(Some(KeyValueMetadata::from_static(meta.to_vec())))
                .finish(df)?;
        }
        "csv" => {
            CsvWriter::new(file).finish(df)?;
            let text: String = meta.iter().map(|(k, v)| format!("{k} = {v}\n")).collect();
            std::fs::write(path.with_extension("meta.txt"), text).map_err(io)?;
        }
        f => return Err(crate::invalid("format", f, "`parquet` or `csv`")),
    }
    Ok(())
}
