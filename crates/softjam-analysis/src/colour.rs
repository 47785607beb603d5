//! Colour maps for the viewer and the figures: pure functions of the per-particle fields, so
//! they are tested without a viewer.

use crate::threshold::threshold;

pub type Rgba = [u8; 4];

/// Grey for values that have no place on the scale (zero speed, no contacts).
pub const NONE: Rgba = [150, 150, 150, 255];
const HOT: Rgba = [20, 20, 20, 255];
const COLD: Rgba = [215, 215, 215, 255];

/// Decades either side of the mode that span the full diverging scale.
pub const SPEED_DECADES: f64 = 1.0;

fn lerp(stops: &[[f64; 3]], u: f64) -> Rgba {
    let u = u.clamp(0.0, 1.0) * (stops.len() - 1) as f64;
    let k = (u.floor() as usize).min(stops.len() - 2);
    let w = u - k as f64;
    let c = |j: usize| (stops[k][j] * (1.0 - w) + stops[k + 1][j] * w).round() as u8;
    [c(0), c(1), c(2), 255]
}

/// Blue (u = 0) – near white (0.5) – red (1).
pub fn diverging(u: f64) -> Rgba {
    lerp(
        &[
            [33.0, 102.0, 172.0],
            [146.0, 197.0, 222.0],
            [247.0, 247.0, 247.0],
            [244.0, 165.0, 130.0],
            [178.0, 24.0, 43.0],
        ],
        u,
    )
}

/// A viridis-like sequential map, dark purple (0) to yellow (1).
pub fn sequential(u: f64) -> Rgba {
    lerp(
        &[
            [68.0, 1.0, 84.0],
            [59.0, 82.0, 139.0],
            [33.0, 145.0, 140.0],
            [94.0, 201.0, 98.0],
            [253.0, 231.0, 37.0],
        ],
        u,
    )
}

/// Speeds on a log scale centred on `mode` (log10 of the most likely speed).
pub fn by_log_speed(speeds: &[f64], mode: f64) -> Vec<Rgba> {
    speeds
        .iter()
        .map(|&s| {
            if s > 0.0 && s.is_finite() && mode.is_finite() {
                diverging(0.5 + (s.log10() - mode) / (2.0 * SPEED_DECADES))
            } else {
                NONE
            }
        })
        .collect()
}

/// Positive values on a log scale between their 1st and 99th percentiles.
pub fn by_log_value(q: &[f64]) -> Vec<Rgba> {
    let mut logs: Vec<f64> = q
        .iter()
        .filter(|&&x| x > 0.0 && x.is_finite())
        .map(|x| x.log10())
        .collect();
    if logs.is_empty() {
        return vec![NONE; q.len()];
    }
    logs.sort_by(f64::total_cmp);
    let at = |p: f64| logs[((logs.len() - 1) as f64 * p).round() as usize];
    let (lo, hi) = (at(0.01), at(0.99));
    let span = (hi - lo).max(1e-12);
    q.iter()
        .map(|&x| {
            if x > 0.0 && x.is_finite() {
                sequential((x.log10() - lo) / span)
            } else {
                NONE
            }
        })
        .collect()
}

/// The top `fraction` of q dark, the rest light (the letter's χ maps).
pub fn by_top_fraction(q: &[f64], fraction: f64) -> Vec<Rgba> {
    by_flag(&threshold(q, fraction))
}

/// Flagged (1) dark, the rest light.
pub fn by_flag(flags: &[u8]) -> Vec<Rgba> {
    flags
        .iter()
        .map(|&h| if h == 1 { HOT } else { COLD })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_mode_is_the_middle_of_the_speed_scale_and_decades_move_away_from_it() {
        let d = 10f64.powf(SPEED_DECADES);
        let c = by_log_speed(&[1e-3, 1e-3 / d, 1e-3 * d, 1e-9, 0.0], -3.0);
        assert_eq!(c[0], diverging(0.5));
        assert_eq!(c[1], diverging(0.0), "SPEED_DECADES slower is the cold end");
        assert_eq!(c[2], diverging(1.0), "SPEED_DECADES faster is the hot end");
        assert_eq!(c[3], diverging(0.0), "beyond the scale clamps");
        assert_eq!(c[4], NONE);
        assert!(c[1][2] > c[1][0], "slow is blue");
        assert!(c[2][0] > c[2][2], "fast is red");
    }

    #[test]
    fn top_fraction_darkens_exactly_the_hot_count() {
        let q: Vec<f64> = (0..95).map(|i| f64::from(i % 7)).collect();
        let c = by_top_fraction(&q, 0.1);
        let hot = c.iter().filter(|&&x| x == HOT).count();
        assert_eq!(hot, crate::threshold::hot_count(95, 0.1));
    }

    #[test]
    fn log_values_span_the_sequential_map_and_zeros_are_grey() {
        let q: Vec<f64> = (0..1000)
            .map(|i| 10f64.powf(f64::from(i) / 100.0))
            .collect();
        let mut q2 = q.clone();
        q2.push(0.0);
        let c = by_log_value(&q2);
        assert_eq!(c[0], sequential(0.0));
        assert_eq!(c[999], sequential(1.0));
        assert_eq!(c[1000], NONE);
    }
}
