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
        let name =
            |quantity: &str| match fit_exponent(&dir.join("decay_fits.parquet"), "alpha", quantity)
            {
                Some(a) => format!("{label} (α = {a:.3})"),
                None => label.clone(),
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

mod intermittency;
use intermittency::intermittency;
