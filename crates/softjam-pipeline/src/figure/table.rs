//! Reading the analyses' Parquet tables for plotting.

use super::FigureError;
use polars::prelude::*;
use std::path::Path;

pub type Series2 = (String, Vec<(f64, f64)>);

/// Two columns of a Parquet table, rows where both are finite (and positive on log axes).
pub fn columns(
    path: &Path,
    x: &str,
    y: &str,
    group: Option<&str>,
) -> Result<Vec<Series2>, FigureError> {
    let mut names = vec![x, y];
    names.extend(group);
    let mut c = read(path, &names)?.into_iter();
    let (xs, ys) = (c.next().unwrap_or_default(), c.next().unwrap_or_default());
    let gs = c.next().unwrap_or_else(|| vec![0.0; xs.len()]);
    let mut out: Vec<(f64, Vec<(f64, f64)>)> = Vec::new();
    for ((&a, &b), &g) in xs.iter().zip(&ys).zip(&gs) {
        if !(a.is_finite() && b.is_finite()) {
            continue;
        }
        match out.iter_mut().find(|(k, _)| *k == g) {
            Some((_, v)) => v.push((a, b)),
            None => out.push((g, vec![(a, b)])),
        }
    }
    Ok(out
        .into_iter()
        .map(|(g, v)| (super::chart::tick(&g), v))
        .collect())
}

/// Keeps at most about `per_decade` points per decade of x (the first of each bin), so long
/// diagnostics make small files.
pub fn thin(v: &[(f64, f64)], per_decade: f64) -> Vec<(f64, f64)> {
    let mut last = i64::MIN;
    v.iter()
        .filter(|(x, _)| {
            let b = if *x > 0.0 {
                (x.log10() * per_decade).floor() as i64
            } else {
                i64::MIN + 1
            };
            let keep = b != last;
            last = b;
            keep
        })
        .copied()
        .collect()
}

/// Columns of a Parquet table as f64 (nulls as NaN), in the order asked.
pub fn read(path: &Path, names: &[&str]) -> Result<Vec<Vec<f64>>, FigureError> {
    read_some(path, names, &[])
}

/// The exponent a fits table (`decay_fits`, `l_star_fit`) gives for `quantity`, looked up by
/// name (a fit that was skipped has no row, so row positions cannot be trusted); None when
/// the table, the row or a finite value is missing.
pub fn fit_exponent(path: &Path, column: &str, quantity: &str) -> Option<f64> {
    let f = std::fs::File::open(path).ok()?;
    let df = ParquetReader::new(f).finish().ok()?;
    let names = df.column("quantity").ok()?.str().ok()?;
    let values = df.column(column).ok()?.f64().ok()?;
    // A binding of its own: the iterators borrow `df`, which must outlive them.
    let found = names
        .iter()
        .zip(values.iter())
        .find(|(n, _)| *n == Some(quantity))
        .and_then(|(_, v)| v)
        .filter(|x| x.is_finite());
    found
}

/// The box side L a table's metadata records (`box_side`, written by `softjam-analyze`), if it
/// has one.
pub fn box_side(path: &Path) -> Result<Option<f64>, FigureError> {
    let fail = |reason: String| FigureError::Table {
        path: path.display().to_string(),
        reason,
    };
    let f = std::fs::File::open(path).map_err(|e| fail(e.to_string()))?;
    let mut r = ParquetReader::new(f);
    let md = r.get_metadata().map_err(|e| fail(e.to_string()))?;
    Ok(md
        .key_value_metadata()
        .iter()
        .flatten()
        .find(|kv| kv.key == "box_side")
        .and_then(|kv| kv.value.as_deref())
        .and_then(|v| v.parse().ok()))
}

/// As [`read`], plus the `optional` columns after them, empty where the table has none (`z` in
/// d = 2); the file is read once.
pub fn read_some(
    path: &Path,
    names: &[&str],
    optional: &[&str],
) -> Result<Vec<Vec<f64>>, FigureError> {
    let fail = |reason: String| FigureError::Table {
        path: path.display().to_string(),
        reason,
    };
    let f = std::fs::File::open(path).map_err(|e| fail(e.to_string()))?;
    let df = ParquetReader::new(f)
        .finish()
        .map_err(|e| fail(e.to_string()))?;
    let column = |name: &str| -> Result<Vec<f64>, FigureError> {
        let c = df
            .column(name)
            .map_err(|e| fail(e.to_string()))?
            .cast(&DataType::Float64)
            .map_err(|e| fail(e.to_string()))?;
        let ca = c.f64().map_err(|e| fail(e.to_string()))?.clone();
        Ok((0..ca.len())
            .map(|k| ca.get(k).unwrap_or(f64::NAN))
            .collect())
    };
    let mut out = names
        .iter()
        .map(|n| column(n))
        .collect::<Result<Vec<_>, _>>()?;
    for n in optional {
        let present = df.get_column_names().iter().any(|c| c.as_str() == *n);
        out.push(if present { column(n)? } else { Vec::new() });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fit_exponents_are_found_by_quantity_not_by_row() {
        let dir = std::env::temp_dir().join(format!("softjam-fits-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("dir");
        let p = dir.join("decay_fits.parquet");
        // The v_rms fit was skipped: its row is missing, so −dV/dt's is the first row.
        let mut df = DataFrame::new_infer_height(vec![
            Column::new("quantity".into(), vec!["minus_dV_dt".to_string()]),
            Column::new("alpha".into(), vec![1.85]),
        ])
        .expect("frame");
        ParquetWriter::new(std::fs::File::create(&p).expect("create"))
            .finish(&mut df)
            .expect("write");
        assert_eq!(fit_exponent(&p, "alpha", "v_rms"), None);
        assert_eq!(fit_exponent(&p, "alpha", "minus_dV_dt"), Some(1.85));
        assert_eq!(
            fit_exponent(&dir.join("absent.parquet"), "alpha", "v_rms"),
            None
        );
        std::fs::remove_dir_all(&dir).ok();
    }
}
