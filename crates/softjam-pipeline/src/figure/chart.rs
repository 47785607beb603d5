//! Curves on linear or logarithmic axes, one colour per series graded along a sequential map
//! (the letter's one-curve-per-φ or per-time look).

use super::{plot_err, Area, FigureError, Series2};
use plotters::prelude::*;
use softjam_analysis::colour::sequential;

/// Titles and scales of one chart.
#[derive(Clone, Copy, Debug)]
pub struct Axes<'a> {
    pub title: &'a str,
    pub x: &'a str,
    pub y: &'a str,
    pub log_x: bool,
    pub log_y: bool,
}

/// Colour k of n, from dark to light but never the palest yellow.
pub fn series_colour(k: usize, n: usize) -> RGBColor {
    let u = if n > 1 {
        0.85 * k as f64 / (n - 1) as f64
    } else {
        0.0
    };
    let [r, g, b, _] = sequential(u);
    RGBColor(r, g, b)
}

/// Tick labels with at most three significant digits (plotters prints log ticks at full
/// precision, e.g. 9.999999999999e-6).
pub fn tick(v: &f64) -> String {
    let a = v.abs();
    if *v == 0.0 {
        "0".into()
    } else if (0.01..1e4).contains(&a) {
        let digits = (2 - a.log10().floor() as i32).max(0) as usize;
        let s = format!("{v:.digits$}");
        if s.contains('.') {
            s.trim_end_matches('0').trim_end_matches('.').to_string()
        } else {
            s
        }
    } else {
        let s = format!("{v:.1e}");
        s.replace(".0e", "e")
    }
}

fn range(v: impl Iterator<Item = f64>, log: bool) -> Option<(f64, f64)> {
    let (mut a, mut b) = (f64::INFINITY, f64::NEG_INFINITY);
    for x in v {
        a = a.min(x);
        b = b.max(x);
    }
    if !(a.is_finite() && b.is_finite()) {
        return None;
    }
    Some(if log {
        (a / 1.2, b * 1.2)
    } else {
        let d = (b - a).max(1e-12) * 0.05;
        (a - d, b + d)
    })
}

/// Several curves (with markers when `marks`) on `area`; log axes drop non-positive points.
pub fn lines(area: &Area, ax: &Axes, series: &[Series2], marks: bool) -> Result<(), FigureError> {
    let pts: Vec<Series2> = series
        .iter()
        .map(|(n, v)| {
            let keep = |&(x, y): &(f64, f64)| (!ax.log_x || x > 0.0) && (!ax.log_y || y > 0.0);
            (n.clone(), v.iter().copied().filter(keep).collect())
        })
        .collect();
    let all = || pts.iter().flat_map(|(_, v)| v.iter().copied());
    let (Some((x0, x1)), Some((y0, y1))) = (
        range(all().map(|p| p.0), ax.log_x),
        range(all().map(|p| p.1), ax.log_y),
    ) else {
        return Err(FigureError::Plot(format!(
            "{}: no finite points to plot",
            ax.title
        )));
    };
    let mut b = ChartBuilder::on(area);
    b.caption(ax.title, ("sans-serif", 18))
        .margin(10)
        .x_label_area_size(36)
        .y_label_area_size(56);
    let n = pts.len();
    macro_rules! draw {
        ($chart:expr) => {{
            let mut chart = $chart.map_err(plot_err)?;
            chart
                .configure_mesh()
                .disable_mesh()
                .x_desc(ax.x)
                .y_desc(ax.y)
                .x_label_formatter(&|v| tick(v))
                .y_label_formatter(&|v| tick(v))
                .draw()
                .map_err(plot_err)?;
            for (k, (name, v)) in pts.iter().enumerate() {
                let c = series_colour(k, n);
                chart
                    .draw_series(LineSeries::new(v.iter().copied(), c.stroke_width(2)))
                    .map_err(plot_err)?
                    .label(name.clone())
                    .legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2))
                    });
                if marks {
                    chart
                        .draw_series(v.iter().map(|&p| Circle::new(p, 3, c.filled())))
                        .map_err(plot_err)?;
                }
            }
            if n > 1 || pts.first().is_some_and(|s| !s.0.is_empty()) {
                // On log-log axes a decay leaves the lower left free, a growth the upper left.
                let falls = pts
                    .iter()
                    .find(|s| s.1.len() > 1)
                    .is_some_and(|s| s.1[0].1 > s.1[s.1.len() - 1].1);
                let at = match (ax.log_x && ax.log_y, falls) {
                    (true, true) => SeriesLabelPosition::LowerLeft,
                    (true, false) => SeriesLabelPosition::UpperLeft,
                    _ => SeriesLabelPosition::UpperRight,
                };
                chart
                    .configure_series_labels()
                    .position(at)
                    .background_style(WHITE.mix(0.8))
                    .border_style(BLACK)
                    .draw()
                    .map_err(plot_err)?;
            }
        }};
    }
    match (ax.log_x, ax.log_y) {
        (true, true) => draw!(b.build_cartesian_2d((x0..x1).log_scale(), (y0..y1).log_scale())),
        (false, true) => draw!(b.build_cartesian_2d(x0..x1, (y0..y1).log_scale())),
        (true, false) => draw!(b.build_cartesian_2d((x0..x1).log_scale(), y0..y1)),
        (false, false) => draw!(b.build_cartesian_2d(x0..x1, y0..y1)),
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::tick;

    #[test]
    fn ticks_are_short() {
        assert_eq!(tick(&9.999999999999e-6), "1e-5");
        assert_eq!(tick(&0.0001), "1e-4");
        assert_eq!(tick(&2.0), "2");
        assert_eq!(tick(&0.25), "0.25");
        assert_eq!(tick(&1.7782794100389228), "1.78");
        assert_eq!(tick(&300.0), "300");
        assert_eq!(tick(&1e5), "1e5");
    }
}
