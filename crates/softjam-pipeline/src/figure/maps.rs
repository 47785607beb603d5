//! Per-particle maps: discs at their true radii coloured by a field, and displacement arrows,
//! in a square window of the box.

use super::{plot_err, Area, FigureError};
use plotters::prelude::*;
use softjam_analysis::colour::Rgba;

/// Particles inside [0, w)² of a configuration (d = 3: a slab |z − L/2| < 1 seen from above).
#[derive(Clone, Debug, Default)]
pub struct Window {
    pub side: f64,
    pub x: Vec<f64>,
    pub y: Vec<f64>,
    pub radius: Vec<f64>,
    /// Row of each kept particle in the source table.
    pub rows: Vec<usize>,
}

impl Window {
    /// `z` is empty in d = 2; `box_side` is L.
    pub fn new(side: f64, x: &[f64], y: &[f64], z: &[f64], radius: &[f64], box_side: f64) -> Self {
        let mut w = Window {
            side,
            ..Default::default()
        };
        for i in 0..x.len() {
            let in_slab = z.is_empty() || (z[i] - box_side / 2.0).abs() < 1.0;
            if x[i] < side && y[i] < side && in_slab {
                w.x.push(x[i]);
                w.y.push(y[i]);
                w.radius.push(radius[i]);
                w.rows.push(i);
            }
        }
        w
    }
}

fn square<'a, 'b>(
    area: &'a Area<'b>,
    title: &str,
    side: f64,
) -> Result<
    ChartContext<
        'a,
        SVGBackend<'b>,
        Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
    >,
    FigureError,
> {
    let mut c = ChartBuilder::on(area)
        .caption(title, ("sans-serif", 16))
        .margin(8)
        .x_label_area_size(28)
        .y_label_area_size(36)
        .build_cartesian_2d(0.0..side, 0.0..side)
        .map_err(plot_err)?;
    c.configure_mesh()
        .disable_mesh()
        .x_labels(5)
        .y_labels(5)
        .draw()
        .map_err(plot_err)?;
    Ok(c)
}

/// Pixels per unit length in a chart of `side` drawn on `area` (the smaller of the two axes).
fn px_per_unit(area: &Area, side: f64) -> f64 {
    let (w, h) = area.dim_in_pixel();
    f64::from(w.min(h).saturating_sub(70)) / side
}

/// Discs coloured by `colours` (one per particle of the window).
pub fn discs(area: &Area, title: &str, w: &Window, colours: &[Rgba]) -> Result<(), FigureError> {
    let scale = px_per_unit(area, w.side);
    let mut c = square(area, title, w.side)?;
    c.draw_series((0..w.x.len()).map(|k| {
        let [r, g, b, _] = colours[k];
        let px = (w.radius[k] * scale).max(1.0).round() as i32;
        Circle::new((w.x[k], w.y[k]), px, RGBColor(r, g, b).filled())
    }))
    .map_err(plot_err)?;
    Ok(())
}

/// Arrows from each particle along its displacement times `gain`, over faint discs.
pub fn arrows(
    area: &Area,
    title: &str,
    w: &Window,
    d: &[(f64, f64)],
    gain: f64,
) -> Result<(), FigureError> {
    let scale = px_per_unit(area, w.side);
    let mut c = square(area, title, w.side)?;
    let faint = RGBColor(225, 225, 225);
    c.draw_series((0..w.x.len()).map(|k| {
        Circle::new(
            (w.x[k], w.y[k]),
            (w.radius[k] * scale).max(1.0).round() as i32,
            faint.filled(),
        )
    }))
    .map_err(plot_err)?;
    let ink = RGBColor(30, 30, 90);
    for k in 0..w.x.len() {
        let (x, y) = (w.x[k], w.y[k]);
        let (u, v) = (d[k].0 * gain, d[k].1 * gain);
        let len = (u * u + v * v).sqrt();
        if len < 1e-9 {
            continue;
        }
        let tip = (x + u, y + v);
        // Head: two short strokes at ±25° back from the tip, a third of the shaft long.
        let h = len / 3.0;
        let (ux, uy) = (u / len, v / len);
        let (c25, s25) = (0.906, 0.423);
        let wing = |s: f64| {
            (
                tip.0 - h * (ux * c25 - s * uy * s25),
                tip.1 - h * (uy * c25 + s * ux * s25),
            )
        };
        c.draw_series([
            PathElement::new(vec![(x, y), tip], ink.stroke_width(1)),
            PathElement::new(vec![wing(1.0), tip, wing(-1.0)], ink.stroke_width(1)),
        ])
        .map_err(plot_err)?;
    }
    Ok(())
}
