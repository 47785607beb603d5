//! Power-law fits y ~ t^(−α): least squares of ln y on ln t over a stated window, with an
//! uncertainty from the spread of the exponent over the window's halves.

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PowerLaw {
    /// y ~ t^(−alpha).
    pub alpha: f64,
    pub prefactor: f64,
    pub t_min: f64,
    pub t_max: f64,
    /// Standard error of the slope from the residuals.
    pub stderr: f64,
    /// Half the difference between the exponents fitted on the two halves (in ln t).
    pub spread: f64,
    pub points: usize,
}

/// Slope, intercept and slope standard error of y on x.
pub fn least_squares(x: &[f64], y: &[f64]) -> Option<(f64, f64, f64)> {
    let n = x.len();
    if n < 2 || y.len() != n {
        return None;
    }
    let mx = x.iter().sum::<f64>() / n as f64;
    let my = y.iter().sum::<f64>() / n as f64;
    let sxx: f64 = x.iter().map(|a| (a - mx) * (a - mx)).sum();
    if sxx == 0.0 {
        return None;
    }
    let sxy: f64 = x.iter().zip(y).map(|(a, b)| (a - mx) * (b - my)).sum();
    let b = sxy / sxx;
    let a = my - b * mx;
    let se = if n > 2 {
        let rss: f64 = x.iter().zip(y).map(|(p, q)| (q - a - b * p).powi(2)).sum();
        (rss / (n as f64 - 2.0) / sxx).sqrt()
    } else {
        f64::NAN
    };
    Some((b, a, se))
}

/// Fit over t in [t_min, t_max] of the positive finite points. Points are averaged onto a
/// grid of `per_decade` bins in ln t first, so that dense late times do not outweigh early ones.
pub fn power_law(
    t: &[f64],
    y: &[f64],
    t_min: f64,
    t_max: f64,
    per_decade: usize,
) -> Option<PowerLaw> {
    let (lx, ly) = log_binned(t, y, t_min, t_max, per_decade);
    let (b, a, se) = least_squares(&lx, &ly)?;
    let mid = 0.5 * (t_min.ln() + t_max.ln());
    let half = |lo: f64, hi: f64| {
        let (x, y): (Vec<f64>, Vec<f64>) = lx
            .iter()
            .zip(&ly)
            .filter(|(x, _)| **x >= lo && **x <= hi)
            .map(|(x, y)| (*x, *y))
            .unzip();
        least_squares(&x, &y).map(|r| -r.0)
    };
    let spread = match (half(t_min.ln(), mid), half(mid, t_max.ln())) {
        (Some(p), Some(q)) => 0.5 * (p - q).abs(),
        _ => f64::NAN,
    };
    Some(PowerLaw {
        alpha: -b,
        prefactor: a.exp(),
        t_min,
        t_max,
        stderr: se,
        spread,
        points: lx.len(),
    })
}

/// (mean ln t, mean ln y) per log bin of the points with t in [t_min, t_max], y > 0.
pub fn log_binned(
    t: &[f64],
    y: &[f64],
    t_min: f64,
    t_max: f64,
    per_decade: usize,
) -> (Vec<f64>, Vec<f64>) {
    let w = std::f64::consts::LN_10 / per_decade.max(1) as f64;
    let mut bins: std::collections::BTreeMap<i64, (f64, f64, usize)> = Default::default();
    for (&ti, &yi) in t.iter().zip(y) {
        if ti >= t_min && ti <= t_max && ti > 0.0 && yi > 0.0 && yi.is_finite() {
            let e = bins
                .entry((ti.ln() / w).floor() as i64)
                .or_insert((0.0, 0.0, 0));
            e.0 += ti.ln();
            e.1 += yi.ln();
            e.2 += 1;
        }
    }
    bins.values()
        .map(|(a, b, c)| (a / *c as f64, b / *c as f64))
        .unzip()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recovers_an_exact_power_law() {
        let t: Vec<f64> = (1..2000).map(|k| k as f64 * 0.5).collect();
        let y: Vec<f64> = t.iter().map(|t| 3.0 * t.powf(-0.92)).collect();
        let f = power_law(&t, &y, 10.0, 900.0, 10).expect("fit");
        assert!(
            (f.alpha - 0.92).abs() < 1e-12 && (f.prefactor - 3.0).abs() < 1e-9,
            "{f:?}"
        );
        assert!(f.spread < 1e-12);
    }
}
