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

/// A table written one batch at a time (one Parquet row group, or one run of CSV rows, per
/// batch), so a table with a row per (frame, particle) never sits in memory whole. It is
/// written under a temporary name and renamed by [`TableWriter::finish`], so a failed or
/// interrupted analysis leaves no partial table behind. Every batch must have the first one's
/// columns.
pub struct TableWriter {
    path: std::path::PathBuf,
    tmp: std::path::PathBuf,
    format: String,
    meta: Vec<(String, String)>,
    sink: Option<Sink>,
    rows: usize,
}

enum Sink {
    Parquet(polars::io::parquet::write::BatchedWriter<std::fs::File>),
    Csv(polars::io::csv::write::BatchedWriter<std::fs::File>),
}

impl TableWriter {
    pub fn create(
        path: &Path,
        format: &str,
        meta: &[(String, String)],
    ) -> Result<Self, AnalysisError> {
        if !matches!(format, "parquet" | "csv") {
            return Err(crate::invalid("format", format, "`parquet` or `csv`"));
        }
        let mut tmp = path.as_os_str().to_owned();
        tmp.push(".partial");
        Ok(Self {
            path: path.to_path_buf(),
            tmp: tmp.into(),
            format: format.to_string(),
            meta: meta.to_vec(),
            sink: None,
            rows: 0,
        })
    }

    fn io(&self, source: std::io::Error) -> AnalysisError {
        AnalysisError::Io {
            path: self.path.display().to_string(),
            source,
        }
    }

    pub fn write(&mut self, df: &DataFrame) -> Result<(), AnalysisError> {
        if self.sink.is_none() {
            let file = std::fs::File::create(&self.tmp).map_err(|e| self.io(e))?;
            let schema = df.schema();
            self.sink = Some(if self.format == "csv" {
                Sink::Csv(CsvWriter::new(file).batched(schema)?)
            } else {
                Sink::Parquet(
                    ParquetWriter::new(file)
                        .with_key_value_metadata(Some(KeyValueMetadata::from_static(
                            self.meta.clone(),
                        )))
                        .batched(schema)?,
                )
            });
        }
        match self.sink.as_mut() {
            Some(Sink::Parquet(w)) => w.write_batch(df)?,
            Some(Sink::Csv(w)) => w.write_batch(df)?,
            None => unreachable!("created above"),
        }
        self.rows += df.height();
        Ok(())
    }

    /// Closes the table and gives it its name; returns the number of rows.
    pub fn finish(mut self) -> Result<usize, AnalysisError> {
        let closed = match self.sink.as_mut() {
            Some(Sink::Parquet(w)) => w.finish().map(|_| ()),
            Some(Sink::Csv(w)) => w.finish(),
            None => {
                return Err(AnalysisError::Invalid {
                    field: "table",
                    value: self.path.display().to_string(),
                    allowed: "at least one batch of rows".into(),
                })
            }
        };
        closed?;
        std::fs::rename(&self.tmp, &self.path).map_err(|e| self.io(e))?;
        self.sink = None;
        if self.format == "csv" {
            let text: String = self
                .meta
                .iter()
                .map(|(k, v)| format!("{k} = {v}\n"))
                .collect();
            std::fs::write(self.path.with_extension("meta.txt"), text).map_err(|e| self.io(e))?;
        }
        Ok(self.rows)
    }
}

impl Drop for TableWriter {
    fn drop(&mut self) {
        // Unfinished (an error on the way): no partial table stays behind.
        if self.sink.is_some() {
            let _ = std::fs::remove_file(&self.tmp);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn batch(t: f64, n: u32) -> DataFrame {
        frame(vec![
            col("t", vec![t; n as usize]),
            col("id", (0..n).collect::<Vec<_>>()),
        ])
        .expect("frame")
    }

    #[test]
    fn batches_become_row_groups_of_one_table_with_its_metadata() {
        let dir = std::env::temp_dir().join(format!("softjam-table-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("dir");
        let p = dir.join("t.parquet");
        let meta = vec![("analysis".to_string(), "test".to_string())];
        let mut w = TableWriter::create(&p, "parquet", &meta).expect("create");
        w.write(&batch(1.0, 5)).expect("write");
        assert!(!p.exists(), "the table gets its name only when finished");
        w.write(&batch(2.0, 7)).expect("write");
        assert_eq!(w.finish().expect("finish"), 12);
        let mut r = ParquetReader::new(std::fs::File::open(&p).expect("open"));
        let kv = r
            .get_metadata()
            .expect("metadata")
            .key_value_metadata()
            .clone();
        assert!(kv
            .into_iter()
            .flatten()
            .any(|k| k.key == "analysis" && k.value.as_deref() == Some("test")));
        assert_eq!(r.get_metadata().expect("metadata").row_groups.len(), 2);
        let df = r.finish().expect("read");
        assert_eq!(df.height(), 12);
        let t = df.column("t").expect("t").f64().expect("f64").clone();
        assert_eq!(t.get(4), Some(1.0));
        assert_eq!(t.get(5), Some(2.0));
        // An analysis that fails half way leaves no table and no partial file.
        let q = dir.join("u.parquet");
        let mut w = TableWriter::create(&q, "parquet", &meta).expect("create");
        w.write(&batch(1.0, 3)).expect("write");
        drop(w);
        assert!(std::fs::read_dir(&dir).expect("list").all(|e| {
            let name = e.expect("entry").file_name();
            name == "t.parquet"
        }));
        std::fs::remove_dir_all(&dir).ok();
    }
}
