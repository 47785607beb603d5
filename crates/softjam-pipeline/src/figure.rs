//! Figures in the letter's style as SVG (plotters): log-log curves, one per run or per time.

use plotters::prelude::*;
use polars::prelude::*;
use std::path::Path;

#[derive(Debug, thiserror::Error)]
pub enum FigureError {
    #[error("table {path}: {reason}")]
    Table { path: String, reason: String },
    #[error("figure {path}: {reason}")]
    Draw { path: String, reason: String },
}

pub type Series2 = (String, Vec<(f64, f64)>);

/// Two columns of a Parquet table, rows where both are finite (and positive on log axes).
pub fn columns(
    path: &Path,
    x: &str,
    y: &str,
    group: Option<&str>,
) -> Result<Vec<Series2>, FigureError> {
    let fail = |reason: String| FigureError::Table {
        path: path.display().to_string(),
        reason,
    };
    let f = std::fs::File::open(path).map_err(|e| fail(e.to_string()))?;
    let df = ParquetReader::new(f)
        .finish()
        .map_err(|e| fail(e.to_string()))?;
    let get = |name: &str| -> Result<Vec<f64>, FigureError> {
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
    let (xs, ys) = (get(x)?, get(y)?);
    let gs = match group {
        Some(g) => get(g)?,
        None => vec![0.0; xs.len()],
    };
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
    Ok(out.into_iter().map(|(g, v)| (format!("{g}"), v)).collect())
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

/// A chart of several curves; log axes drop non-positive points.
pub fn lines(
    path: &Path,
    title: &str,
    xl: &str,
    yl: &str,
    series: &[Series2],
    log_x: bool,
    log_y: bool,
) -> Result<(), FigureError> {
    let fail = |reason: String| FigureError::Draw {
        path: path.display().to_string(),
        reason,
    };
    let pts: Vec<Series2> = series
        .iter()
        .map(|(n, v)| {
            (
                n.clone(),
                v.iter()
                    .copied()
                    .filter(|(x, y)| (!log_x || *x > 0.0) && (!log_y || *y > 0.0))
                    .collect(),
            )
        })
        .collect();
    let all: Vec<(f64, f64)> = pts.iter().flat_map(|(_, v)| v.iter().copied()).collect();
    if all.is_empty() {
        return Err(fail("no finite points to plot".into()));
    }
    let (mut x0, mut x1, mut y0, mut y1) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for (x, y) in &all {
        x0 = x0.min(*x);
        x1 = x1.max(*x);
        y0 = y0.min(*y);
        y1 = y1.max(*y);
    }
    let pad = |a: f64, b: f64, log: bool| {
        if log {
            (a / 1.2, b * 1.2)
        } else {
            let d = (b - a).max(1e-12) * 0.05;
            (a - d, b + d)
        }
    };
    let (x0, x1) = pad(x0, x1, log_x);
    let (y0, y1) = pad(y0, y1, log_y);
    let root = SVGBackend::new(path, (720, 540)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| fail(e.to_string()))?;
    let mut b = ChartBuilder::on(&root);
    b.caption(title, ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60);
    macro_rules! draw {
        ($chart:expr) => {{
            let mut chart = $chart.map_err(|e| fail(e.to_string()))?;
            chart
                .configure_mesh()
                .x_desc(xl)
                .y_desc(yl)
                .draw()
                .map_err(|e| fail(e.to_string()))?;
            for (k, (name, v)) in pts.iter().enumerate() {
                let color = Palette99::pick(k).to_rgba();
                chart
                    .draw_series(LineSeries::new(v.iter().copied(), color.stroke_width(2)))
                    .map_err(|e| fail(e.to_string()))?
                    .label(name.clone())
                    .legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
                    });
            }
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .draw()
                .map_err(|e| fail(e.to_string()))?;
        }};
    }
    match (log_x, log_y) {
        (true, true) => draw!(b.build_cartesian_2d((x0..x1).log_scale(), (y0..y1).log_scale())),
        (false, true) => draw!(b.build_cartesian_2d(x0..x1, (y0..y1).log_scale())),
        (true, false) => draw!(b.build_cartesian_2d((x0..x1).log_scale(), y0..y1)),
        (false, false) => draw!(b.build_cartesian_2d(x0..x1, y0..y1)),
    }
    root.present().map_err(|e| fail(e.to_string()))?;
    Ok(())
}
