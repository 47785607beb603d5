//! Log-speed distributions: the pdf of log10 |v| with bins aligned to multiples of the width;
//! zero speeds are counted and reported, not dropped.

#[derive(Clone, Debug, PartialEq)]
pub struct LogSpeedPdf {
    /// Bin k covers [k·width, (k+1)·width) in log10 |v|.
    pub bins: Vec<i64>,
    pub width: f64,
    pub pdf: Vec<f64>,
    pub counts: Vec<u64>,
    pub zero: u64,
    /// log10 |v| at the centre of the most populated bin (the first one on a tie).
    pub mode: f64,
}

/// |v_i| of every particle.
pub fn magnitudes<const D: usize>(vel: &[[f64; D]]) -> Vec<f64> {
    vel.iter().map(|v| softjam_core::dot(v, v).sqrt()).collect()
}

pub fn log_speed_pdf<const D: usize>(vel: &[[f64; D]], width: f64) -> LogSpeedPdf {
    log_pdf(vel.iter().map(|v| softjam_core::dot(v, v).sqrt()), width)
}

/// The same from speeds already computed.
pub fn log_pdf(speeds: impl IntoIterator<Item = f64>, width: f64) -> LogSpeedPdf {
    let mut h: std::collections::BTreeMap<i64, u64> = Default::default();
    let mut zero = 0;
    for s in speeds {
        if s > 0.0 && s.is_finite() {
            *h.entry((s.log10() / width).floor() as i64).or_default() += 1;
        } else {
            zero += 1;
        }
    }
    let total: u64 = h.values().sum();
    let (bins, counts): (Vec<i64>, Vec<u64>) = h.into_iter().unzip();
    let pdf = counts
        .iter()
        .map(|&c| c as f64 / (total.max(1) as f64 * width))
        .collect();
    let best = counts
        .iter()
        .enumerate()
        .max_by(|a, b| a.1.cmp(b.1).then(b.0.cmp(&a.0)))
        .map_or(0, |(k, _)| k);
    let mode = bins
        .get(best)
        .map_or(f64::NAN, |&k| (k as f64 + 0.5) * width);
    LogSpeedPdf {
        bins,
        width,
        pdf,
        counts,
        zero,
        mode,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bins_are_aligned_and_zeros_counted() {
        let v = [
            [0.0, 0.0],
            [1.0, 0.0],
            [0.0, 1.05],
            [10.0, 0.0],
            [0.001, 0.0],
        ];
        let p = log_speed_pdf(&v, 0.5);
        assert_eq!(p.zero, 1);
        assert_eq!(p.bins, vec![-6, 0, 2]);
        assert_eq!(p.counts, vec![1, 2, 1]);
        assert!((p.pdf.iter().sum::<f64>() * 0.5 - 1.0).abs() < 1e-12);
        assert_eq!(p.mode, 0.25);
    }
}
