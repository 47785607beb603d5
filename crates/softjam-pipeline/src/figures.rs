//! The figure kinds of a pipeline, each drawn from the tables of its analyses in the style of
//! the letter. One function per kind; `draw` dispatches.

use crate::figure::chart::{lines, Axes};
use crate::figure::contour::segments;
use crate::figure::maps::{arrows, discs, Window};
use crate::figure::{
    columns, fit_exponent, plot_err, read, read_some, save, thin, Area, FigureError, Series2,
};
use crate::plan::FigureItem;
use plotters::prelude::*;
use softjam_analysis::colour::{by_flag, by_log_speed, sequential};
use std::path::{Path, PathBuf};

const WIDE: (u32, u32) = (1080, 420);
const ONE: (u32, u32) = (720, 540);
const PAIR: (u32, u32) = (1200, 500);

/// Draws `f` into `<stem>.svg` and `<stem>.png`; `table(key)` is an analysis's folder.
pub fn draw(
    f: &FigureItem,
    table: impl Fn(&str) -> PathBuf,
    stem: &Path,
) -> Result<(), FigureError> {
    let (label, key) = f
        .inputs
        .first()
        .cloned()
        .ok_or_else(|| FigureError::Plot(format!("figure {} has no input", f.spec.name)))?;
    let t = |name: &str| table(&key).join(format!("{name}.parquet"));
    match f.spec.kind.as_str() {
        "decay" => {
            let runs: Vec<(String, PathBuf)> = f
                .inputs
                .iter()
                .map(|(l, k)| (l.clone(), table(k)))
                .collect();
            decay(stem, &runs)
        }
        "ensemble_decay" | "ensemble_l_star" => {
            let runs: Vec<(String, PathBuf)> = f
                .inputs
                .iter()
                .map(|(l, k)| (l.clone(), table(k)))
                .collect();
            if f.spec.kind == "ensemble_decay" {
                crate::ensemble_figures::decay(stem, &runs)
            } else {
                crate::ensemble_figures::l_star(stem, &runs)
            }
        }
        "l_star" => {
            let mut s = Vec::new();
            for (l, k) in &f.inputs {
                let q = format!("l_star_{}", f.spec.quantity.as_deref().unwrap_or("chi_v"));
                for (_, v) in columns(&table(k).join("l_star.parquet"), "t", &q, None)? {
                    s.push((l.clone(), v));
                }
            }
            save(stem, ONE, |a| {
                lines(
                    a,
                    &Axes {
                        title: "growing length l*(t)",
                        x: "t",
                        y: "l*",
                        log_x: true,
                        log_y: true,
                    },
                    &s,
                    true,
                )
            })
        }
        "speeds" => {
            let s = by_time(columns(
                &t("speeds"),
                "log10_v_minus_mode",
                "pdf",
                Some("t"),
            )?);
            save(stem, ONE, |a| {
                lines(
                    a,
                    &Axes {
                        title: &format!("log-speed distributions shifted to the mode ({label})"),
                        x: "log10 |v| − mode",
                        y: "pdf",
                        log_x: false,
                        log_y: true,
                    },
                    &s,
                    false,
                )
            })
        }
        "maps" => maps(stem, &t("fields"), &label, f.spec.t, f.spec.window),
        "arrows" => displacement(stem, &t("displacements"), &label, f.spec.window),
        "correlation" => correlation(
            stem,
            &t("correlation"),
            &t("l_star"),
            &label,
            f.spec.quantity.as_deref().unwrap_or("chi_D2"),
        ),
        "msd" => msd(stem, &t("msd"), &t("msd_nu"), &label),
        "intermittency" => intermittency(stem, &t("tracer_signals"), &t("joint_histogram"), &label),
        k => Err(FigureError::Plot(format!("unknown figure kind {k}"))),
    }
}

fn by_time(s: Vec<Series2>) -> Vec<Series2> {
    s.into_iter()
        .map(|(g, v)| (format!("t = {g}"), v))
        .collect()
}

fn split2<'a>(a: &Area<'a>) -> (Area<'a>, Area<'a>) {
    let (w, _) = a.dim_in_pixel();
    a.split_horizontally(w / 2)
}

/// v_rms and −dV/dt against t, one curve per run, with the fitted exponents in the legend.
fn decay(stem: &Path, runs: &[(String, PathBuf)]) -> Result<(), FigureError> {
    let mut v = Vec::new();
    let mut e = Vec::new();
    for (label, dir) in runs {
        let name = |quantity: &str| {
            match fit_exponent(&dir.join("decay_fits.parquet"), "alpha", quantity) {
                Some(a) => format!("{label} (α = {a:.3})"),
                None => label.clone(),
            }
        };
        for (_, s) in columns(&dir.join("decay.parquet"), "t", "v_rms", None)? {
            v.push((name("v_rms"), thin(&s, 40.0)));
        }
        for (_, s) in columns(&dir.join("decay.parquet"), "t", "minus_dV_dt", None)? {
            e.push((name("minus_dV_dt"), thin(&s, 40.0)));
        }
    }
    save(stem, PAIR, |a| {
        let (l, r) = split2(a);
        lines(
            &l,
            &Axes {
                title: "v_rms(t)",
                x: "t",
                y: "v_rms",
                log_x: true,
                log_y: true,
            },
            &v,
            false,
        )?;
        lines(
            &r,
            &Axes {
                title: "−dV/dt",
                x: "t",
                y: "−dV/dt",
                log_x: true,
                log_y: true,
            },
            &e,
            false,
        )
    })
}

/// Rows of the fields table at the frame time nearest `t` (default the last frame).
fn fields_at(path: &Path, t: Option<f64>) -> Result<(f64, Vec<Vec<f64>>), FigureError> {
    let names = [
        "t",
        "x",
        "y",
        "speed",
        "D2",
        "dV_i_dt",
        "chi_v",
        "chi_D2",
        "chi_abs_dV_dt",
        "radius",
    ];
    let c = read_some(path, &names, &["z"])?;
    let times = &c[0];
    let last = times.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let at = match t {
        Some(want) => times
            .iter()
            .copied()
            .min_by(|a, b| (a - want).abs().total_cmp(&(b - want).abs()))
            .unwrap_or(last),
        None => last,
    };
    let keep: Vec<usize> = (0..times.len()).filter(|&i| times[i] == at).collect();
    let cols = c
        .iter()
        .map(|col| {
            if col.is_empty() {
                Vec::new()
            } else {
                keep.iter().map(|&i| col[i]).collect()
            }
        })
        .collect();
    Ok((at, cols))
}

/// The box side from the table's metadata; tables written before it was recorded give the
/// largest coordinate, rounded up.
fn box_side_of(path: &Path, x: &[f64], y: &[f64]) -> Result<f64, FigureError> {
    Ok(crate::figure::table::box_side(path)?
        .unwrap_or_else(|| x.iter().chain(y).copied().fold(0.0, f64::max).ceil()))
}

/// The letter's per-particle maps at one time: speed on a log scale centred on its mode, and
/// χ_D² and χ_|V̇| with the top 10 % dark.
fn maps(
    stem: &Path,
    path: &Path,
    label: &str,
    t: Option<f64>,
    window: Option<f64>,
) -> Result<(), FigureError> {
    let (at, c) = fields_at(path, t)?;
    let (x, y, r, z) = (&c[1], &c[2], &c[9], &c[10]);
    let l = box_side_of(path, x, y)?;
    let side = window.unwrap_or(120.0).min(l);
    let w = Window::new(side, x, y, z, r, l);
    let pick = |col: &Vec<f64>| w.rows.iter().map(|&i| col[i]).collect::<Vec<f64>>();
    let speeds = pick(&c[3]);
    let mode = softjam_analysis::speeds::log_pdf(c[3].iter().copied(), 0.1).mode;
    let flagged = |col: &Vec<f64>| {
        by_flag(
            &pick(col)
                .into_iter()
                .map(|h| u8::from(h > 0.5))
                .collect::<Vec<u8>>(),
        )
    };
    let panels = [
        (
            format!("|v|, log scale about its mode ({label}, t = {at})"),
            by_log_speed(&speeds, mode),
        ),
        ("χ_D² (hot particles dark)".to_string(), flagged(&c[7])),
        ("χ_|V̇| (hot particles dark)".to_string(), flagged(&c[8])),
    ];
    save(stem, WIDE, |a| {
        for (area, (title, colours)) in a.split_evenly((1, 3)).iter().zip(&panels) {
            discs(area, title, &w, colours)?;
        }
        Ok(())
    })
}

/// The displacement field between two frames as arrows, scaled so the 95th percentile is two
/// length units long.
fn displacement(
    stem: &Path,
    path: &Path,
    label: &str,
    window: Option<f64>,
) -> Result<(), FigureError> {
    let mut c = read_some(
        path,
        &["x", "y", "dx", "dy", "t_from", "t_to", "radius"],
        &["z"],
    )?;
    let z = c.pop().unwrap_or_default();
    let l = box_side_of(path, &c[0], &c[1])?;
    let side = window.unwrap_or(80.0).min(l);
    let w = Window::new(side, &c[0], &c[1], &z, &c[6], l);
    let d: Vec<(f64, f64)> = w.rows.iter().map(|&i| (c[2][i], c[3][i])).collect();
    let mut len: Vec<f64> = d.iter().map(|(u, v)| (u * u + v * v).sqrt()).collect();
    len.sort_by(f64::total_cmp);
    let p95 = len
        .get((len.len() as f64 * 0.95) as usize)
        .copied()
        .unwrap_or(0.0);
    let gain = if p95 > 0.0 { 2.0 / p95 } else { 1.0 };
    let (t0, t1) = (
        c[4].first().copied().unwrap_or(f64::NAN),
        c[5].first().copied().unwrap_or(f64::NAN),
    );
    let title = format!("displacements {t0} → {t1} ({label}), ×{gain:.3}");
    save(stem, (640, 640), |a| arrows(a, &title, &w, &d, gain))
}

/// C(r) of one χ field, one curve per frame, with l*(t) in a panel beside it.
fn correlation(
    stem: &Path,
    corr: &Path,
    lstar: &Path,
    label: &str,
    q: &str,
) -> Result<(), FigureError> {
    let s = by_time(at_decades(columns(
        corr,
        "r",
        &format!("C_{q}"),
        Some("t"),
    )?));
    // γ from the analysis's own fit, when it made one (it fits χ_v only).
    let fit = lstar.with_file_name("l_star_fit.parquet");
    let gamma = if q == "chi_v" && fit.exists() {
        let c = read(&fit, &["gamma", "stderr"])?;
        let first = |k: usize| c.get(k).and_then(|col| col.first()).copied();
        first(0)
            .zip(first(1))
            .map(|(g, se)| format!(", γ = {g:.3} ± {se:.3}"))
            .unwrap_or_default()
    } else {
        String::new()
    };
    let l: Vec<Series2> = columns(lstar, "t", &format!("l_star_{q}"), None)?
        .into_iter()
        .map(|(_, v)| (format!("l* of {q}{gamma}"), v))
        .collect();
    save(stem, PAIR, |a| {
        let (left, right) = a.split_horizontally(760);
        lines(
            &left,
            &Axes {
                title: &format!("C(r) of {q} ({label})"),
                x: "r",
                y: "C(r)",
                log_x: false,
                log_y: false,
            },
            &s,
            false,
        )?;
        lines(
            &right.margin(60, 60, 10, 10),
            &Axes {
                title: "l*(t)",
                x: "t",
                y: "l*",
                log_x: true,
                log_y: true,
            },
            &l,
            true,
        )
    })
}

/// The curves at t = 10, 100, 1000, … when there are more than five (as the letter shows
/// C(r) at t = 10², 10³, 10⁴); all of them otherwise, or when none sits on a decade.
fn at_decades(s: Vec<Series2>) -> Vec<Series2> {
    if s.len() <= 5 {
        return s;
    }
    let on_decade = |g: &str| {
        g.parse::<f64>()
            .is_ok_and(|t| t >= 10.0 && (t.log10() - t.log10().round()).abs() < 1e-6)
    };
    let kept: Vec<Series2> = s.iter().filter(|(g, _)| on_decade(g)).cloned().collect();
    if kept.is_empty() {
        s
    } else {
        kept
    }
}

/// The aging MSD per waiting time, its local exponent ν(Δt), and ν against Δt·√⟨v²⟩(t_w),
/// which collapses the ballistic parts (the letter's Fig. 4b and its insets).
fn msd(stem: &Path, msd: &Path, nu: &Path, label: &str) -> Result<(), FigureError> {
    let tw = |s: Vec<Series2>| {
        s.into_iter()
            .map(|(g, v)| (format!("t_w = {g}"), v))
            .collect::<Vec<_>>()
    };
    let m = tw(columns(msd, "dt", "msd", Some("t_w"))?);
    let n = tw(columns(nu, "dt", "nu", Some("t_w"))?);
    // √⟨v²⟩(t_w) of each curve, from the MSD table's collapse column.
    let speed: Vec<(String, f64)> = tw(columns(msd, "dt", "dt_sqrt_v2", Some("t_w"))?)
        .into_iter()
        .filter_map(|(g, v)| v.first().map(|&(dt, c)| (g, c / dt)))
        .collect();
    let collapsed: Vec<Series2> = n
        .iter()
        .map(|(g, v)| {
            let k = speed.iter().find(|(h, _)| h == g).map_or(f64::NAN, |x| x.1);
            (g.clone(), v.iter().map(|&(dt, nu)| (dt * k, nu)).collect())
        })
        .collect();
    save(stem, (1500, 500), |a| {
        let (w, _) = a.dim_in_pixel();
        let (l, rest) = a.split_horizontally(w / 3);
        let (mid, r) = rest.split_horizontally(w / 3);
        lines(
            &l,
            &Axes {
                title: &format!("aging MSD ({label})"),
                x: "Δt",
                y: "⟨Δr²⟩",
                log_x: true,
                log_y: true,
            },
            &m,
            false,
        )?;
        lines(
            &mid,
            &Axes {
                title: "local exponent ν(Δt)",
                x: "Δt",
                y: "ν",
                log_x: true,
                log_y: false,
            },
            &n,
            false,
        )?;
        lines(
            &r,
            &Axes {
                title: "ν against Δt √⟨v²⟩",
                x: "Δt √⟨v²⟩(t_w)",
                y: "ν",
                log_x: true,
                log_y: false,
            },
            &collapsed,
            false,
        )
    })
}

/// A few tracers' D² and |dV_i/dt| over time, and the joint histogram of log|dV/dt| against
/// log D² as contours.
fn intermittency(stem: &Path, sig: &Path, hist: &Path, label: &str) -> Result<(), FigureError> {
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
fn bulk(m: &[f64]) -> (usize, usize) {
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

fn contours(area: &Area, h: &[Vec<f64>]) -> Result<(), FigureError> {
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
    let (i0, i1) = bulk(&(0..nx).map(|i| f.iter().map(|r| r[i]).sum()).collect::<Vec<f64>>());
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
