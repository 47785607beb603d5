//! Figures of ensembles: per group of runs that differ only in their seed, the mean curve over
//! seeds on a common logarithmic time grid (each run interpolated linearly in log–log), so
//! that integrators or parameters can be compared by eye beyond one trajectory's noise.

use crate::figure::chart::{lines, Axes};
use crate::figure::{columns, save, FigureError, Series2};
use crate::plan::group_of;
use std::path::{Path, PathBuf};

const ONE: (u32, u32) = (720, 540);

/// y at x by linear interpolation of ln y on ln x; None outside the curve.
fn at(curve: &[(f64, f64)], x: f64) -> Option<f64> {
    let i = curve.partition_point(|p| p.0 < x);
    if i == 0 {
        return (curve.first()?.0 == x).then(|| curve[0].1);
    }
    let (a, b) = (curve[i - 1], *curve.get(i)?);
    let w = (x / a.0).ln() / (b.0 / a.0).ln();
    Some((a.1.ln() * (1.0 - w) + b.1.ln() * w).exp())
}

/// Mean over the curves of each group, at `points` log-spaced x common to all of them.
pub fn group_means(curves: &[(String, Vec<(f64, f64)>)], points: usize) -> Vec<Series2> {
    let mut groups: Vec<(String, Vec<&Vec<(f64, f64)>>)> = Vec::new();
    for (label, c) in curves {
        let g = group_of(label);
        match groups.iter_mut().find(|e| e.0 == g) {
            Some(e) => e.1.push(c),
            None => groups.push((g, vec![c])),
        }
    }
    groups
        .into_iter()
        .map(|(g, cs)| {
            let lo = cs
                .iter()
                .filter_map(|c| c.first())
                .map(|p| p.0)
                .fold(0.0, f64::max);
            let hi = cs
                .iter()
                .filter_map(|c| c.last())
                .map(|p| p.0)
                .fold(f64::INFINITY, f64::min);
            let mut pts = Vec::new();
            if lo > 0.0 && hi > lo {
                for k in 0..points {
                    let x = lo * (hi / lo).powf(k as f64 / (points - 1) as f64);
                    let ys: Vec<f64> = cs.iter().filter_map(|c| at(c, x)).collect();
                    if ys.len() == cs.len() {
                        pts.push((x, ys.iter().sum::<f64>() / ys.len() as f64));
                    }
                }
            }
            (format!("{g} ({} seeds)", cs.len()), pts)
        })
        .collect()
}

/// One run's curve, positive points only (log axes), sorted by x.
fn curve(path: &Path, x: &str, y: &str) -> Result<Vec<(f64, f64)>, FigureError> {
    let mut v: Vec<(f64, f64)> = columns(path, x, y, None)?
        .into_iter()
        .flat_map(|s| s.1)
        .filter(|p| p.0 > 0.0 && p.1 > 0.0)
        .collect();
    v.sort_by(|a, b| a.0.total_cmp(&b.0));
    Ok(v)
}

/// What one ensemble figure plots: `column` against t of each run's `table`, averaged over the
/// seeds of each group at `points` times.
struct Mean<'a> {
    table: &'a str,
    column: &'a str,
    title: &'a str,
    y: &'a str,
    points: usize,
    marks: bool,
}

fn ensemble(stem: &Path, runs: &[(String, PathBuf)], m: Mean<'_>) -> Result<(), FigureError> {
    let mut cs = Vec::new();
    for (label, dir) in runs {
        cs.push((label.clone(), curve(&dir.join(m.table), "t", m.column)?));
    }
    let s = group_means(&cs, m.points);
    save(stem, ONE, |a| {
        lines(
            a,
            &Axes {
                title: m.title,
                x: "t",
                y: m.y,
                log_x: true,
                log_y: true,
            },
            &s,
            m.marks,
        )
    })
}

/// Ensemble-mean v_rms(t) per group (`ensemble_decay`).
pub fn decay(stem: &Path, runs: &[(String, PathBuf)]) -> Result<(), FigureError> {
    let m = Mean {
        table: "decay.parquet",
        column: "v_rms",
        title: "ensemble-mean v_rms(t)",
        y: "v_rms",
        points: 80,
        marks: false,
    };
    ensemble(stem, runs, m)
}

/// Ensemble-mean l*(t) of χ_v per group (`ensemble_l_star`).
pub fn l_star(stem: &Path, runs: &[(String, PathBuf)]) -> Result<(), FigureError> {
    let m = Mean {
        table: "l_star.parquet",
        column: "l_star_chi_v",
        title: "ensemble-mean l*(t) of χ_v",
        y: "l*",
        points: 30,
        marks: true,
    };
    ensemble(stem, runs, m)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two seeds of t^−1 and 3 t^−1: the mean is 2 t^−1 on the common range.
    #[test]
    fn means_over_seeds_on_the_common_range() {
        let c = |k: f64, lo: f64, hi: f64| -> Vec<(f64, f64)> {
            (0..50)
                .map(|i| lo * (hi / lo).powf(i as f64 / 49.0))
                .map(|t| (t, k / t))
                .collect()
        };
        let s = group_means(
            &[
                ("x=1,seed=1".into(), c(1.0, 1.0, 100.0)),
                ("x=1,seed=2".into(), c(3.0, 2.0, 50.0)),
            ],
            10,
        );
        assert_eq!(s.len(), 1);
        assert_eq!(s[0].0, "x=1 (2 seeds)");
        let (first, last) = (s[0].1[0], s[0].1[9]);
        assert!((first.0 - 2.0).abs() < 1e-12 && (last.0 - 50.0).abs() < 1e-9);
        for (t, y) in &s[0].1 {
            assert!((y * t - 2.0).abs() < 1e-9, "{t}: {y}");
        }
    }
}
