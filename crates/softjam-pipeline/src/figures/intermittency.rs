//! The intermittency figure (the letter's Fig. 5): tracer signals and the joint histogram of
//! log|dV_i/dt| against log D², with its contours.

use super::*;

/// A few tracers' D² and |dV_i/dt| over time, and the joint histogram of log|dV/dt| against
/// log D² as contours.
pub(super) fn intermittency(
    stem: &Path,
    sig: &Path,
    hist: &Path,
    label: &str,
) -> Result<(), FigureError> {
    let c = read(sig, &["t", "id", "D2", "dV_i_dt"])?;
    let mut ids: Vec<f64> = c[1].clone();
    ids.sort_by(f64::total_cmp);
    ids.dedup();
    // Four particles, as in the letter's Fig. 5a,b.
    let shown: Vec<f64> = ids.into_iter().take(4).collect();
    let mut d2 = Vec::new();
    let mut rate = Vec::new();
    for id in &shown {
        let rows: Vec<usize> = (0..c[0].len()).filter(|&i| c[1][i] == *id).collect();
        d2.push((
            format!("tracer {id}: D²"),
            rows.iter().map(|&i| (c[0][i], c[2][i])).collect(),
        ));
        rate.push((
            format!("tracer {id}: |dV_i/dt|"),
            rows.iter().map(|&i| (c[0][i], c[3][i].abs())).collect(),
        ));
    }
    let h = read(hist, &["log10_D2", "log10_abs_dV_dt", "count"])?;
    save(stem, (1200, 900), |a| {
        let (top, bottom) = a.split_vertically(450);
        let (l, r) = split2(&top);
        lines(
            &l,
            &Axes {
                title: &format!("tracer D² ({label})"),
                x: "t",
                y: "D²",
                log_x: false,
                log_y: true,
            },
            &d2,
            false,
        )?;
        lines(
            &r,
            &Axes {
                title: "tracer |dV_i/dt|",
                x: "t",
                y: "|dV_i/dt|",
                log_x: false,
                log_y: true,
            },
            &rate,
            false,
        )?;
        contours(&bottom.margin(0, 0, 200, 200), &h)
    })
}

/// The first and last index of `m` (counts per bin) between which all but 0.05 % of the total
/// lies on either side; at least two bins.
pub(super) fn bulk(m: &[f64]) -> (usize, usize) {
    let total: f64 = m.iter().sum();
    let cut = 5e-4 * total;
    let mut lo = 0;
    let mut acc = 0.0;
    while lo + 1 < m.len() && acc + m[lo] <= cut {
        acc += m[lo];
        lo += 1;
    }
    let mut hi = m.len() - 1;
    acc = 0.0;
    while hi > lo + 1 && acc + m[hi] <= cut {
        acc += m[hi];
        hi -= 1;
    }
    // Two bins at least: the contours need a grid.
    if hi <= lo {
        if lo + 1 < m.len() {
            hi = lo + 1;
        } else {
            lo = lo.saturating_sub(1);
        }
    }
    (lo, hi)
}

pub(super) fn contours(area: &Area, h: &[Vec<f64>]) -> Result<(), FigureError> {
    let (xs, ys, n) = (&h[0], &h[1], &h[2]);
    let grid = |v: &[f64]| {
        let mut g = v.to_vec();
        g.sort_by(f64::total_cmp);
        g.dedup();
        g
    };
    let (gx, gy) = (grid(xs), grid(ys));
    if gx.len() < 2 || gy.len() < 2 {
        return Err(FigureError::Plot(
            "the joint histogram has fewer than 2 bins a side".into(),
        ));
    }
    // The bins are regular: fill the gaps between recorded bins with zero counts.
    let w = gx
        .windows(2)
        .map(|p| p[1] - p[0])
        .fold(f64::INFINITY, f64::min);
    let wy = gy
        .windows(2)
        .map(|p| p[1] - p[0])
        .fold(f64::INFINITY, f64::min);
    let nx = ((gx[gx.len() - 1] - gx[0]) / w).round() as usize + 1;
    let ny = ((gy[gy.len() - 1] - gy[0]) / wy).round() as usize + 1;
    let x: Vec<f64> = (0..nx).map(|i| gx[0] + i as f64 * w).collect();
    let y: Vec<f64> = (0..ny).map(|j| gy[0] + j as f64 * wy).collect();
    let mut f = vec![vec![0.0; nx]; ny];
    for k in 0..n.len() {
        let i = ((xs[k] - gx[0]) / w).round() as usize;
        let j = ((ys[k] - gy[0]) / wy).round() as usize;
        f[j][i] += n[k];
    }
    // The axes span the bins that hold all but 0.05 % of the particles on either side of each
    // axis: a few far outliers (D² of a particle that just lost its contacts) would otherwise
    // leave most of the panel empty.
    let (i0, i1) = bulk(
        &(0..nx)
            .map(|i| f.iter().map(|r| r[i]).sum())
            .collect::<Vec<f64>>(),
    );
    let (j0, j1) = bulk(&f.iter().map(|r| r.iter().sum()).collect::<Vec<f64>>());
    let (x, y): (Vec<f64>, Vec<f64>) = (x[i0..=i1].to_vec(), y[j0..=j1].to_vec());
    let f: Vec<Vec<f64>> = f[j0..=j1].iter().map(|r| r[i0..=i1].to_vec()).collect();
    let (nx, ny) = (x.len(), y.len());
    let top = f.iter().flatten().copied().fold(0.0, f64::max);
    let lf: Vec<Vec<f64>> = f
        .iter()
        .map(|r| {
            r.iter()
                .map(|&c| if c > 0.0 { c.log10() } else { -1.0 })
                .collect()
        })
        .collect();
    let mut chart = ChartBuilder::on(area)
        .caption(
            "joint histogram of log10 |dV/dt| against log10 D² (contours of log10 count)",
            ("sans-serif", 16),
        )
        .margin(10)
        .x_label_area_size(36)
        .y_label_area_size(56)
        .build_cartesian_2d(x[0] - w..x[nx - 1] + w, y[0] - wy..y[ny - 1] + wy)
        .map_err(plot_err)?;
    chart
        .configure_mesh()
        .disable_mesh()
        .x_desc("log10 D²")
        .y_desc("log10 |dV_i/dt|")
        .draw()
        .map_err(plot_err)?;
    let levels = 6;
    for k in 0..levels {
        let level = top.log10() * (k as f64 + 0.5) / levels as f64;
        let [r, g, b, _] = sequential(0.85 * k as f64 / (levels - 1) as f64);
        let c = RGBColor(r, g, b);
        chart
            .draw_series(
                segments(&x, &y, &lf, level)
                    .into_iter()
                    .map(|(p, q)| PathElement::new(vec![p, q], c.stroke_width(2))),
            )
            .map_err(plot_err)?
            .label(format!("10^{level:.2}"))
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2)));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
        .map_err(plot_err)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_histogram_window_drops_far_outliers_only() {
        // 10 000 particles in bins 10..20 and one far outlier on each side.
        let mut m = vec![0.0; 100];
        m[0] = 1.0;
        m[99] = 1.0;
        for c in &mut m[10..20] {
            *c = 1000.0;
        }
        assert_eq!(super::bulk(&m), (10, 19));
        assert_eq!(super::bulk(&[1.0; 10]), (0, 9));
        assert_eq!(super::bulk(&[0.0, 5.0]), (0, 1));
    }
}
