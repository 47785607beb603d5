//! `decay` (the diagnostics' v_rms, V, −dV/dt and their power laws) and `speeds` (log-speed
//! pdfs per frame).

use super::{Recording, Sink};
use crate::fit::power_law;
use crate::speeds::{log_speed_pdf, LogSpeedPdf};
use crate::table::{col, frame};
use crate::{invalid, AnalysisError};

#[derive(Debug, Clone)]
pub struct DecayOptions {
    /// Fit window start.
    pub fit_min: f64,
    /// Fit window end (None: the last recorded time).
    pub fit_max: Option<f64>,
}

impl Default for DecayOptions {
    fn default() -> Self {
        Self {
            fit_min: 10.0,
            fit_max: None,
        }
    }
}

/// Tables `decay` (a row per diagnostics row) and `decay_fits` (v_rms ~ t^−α and
/// −dV/dt ~ t^−α, by name in the `quantity` column).
pub fn decay(rec: &Recording, o: &DecayOptions, sink: &mut dyn Sink) -> Result<(), AnalysisError> {
    let job = rec.job(
        "decay",
        rec.frame_times()?.to_vec(),
        &[
            ("fit_min", o.fit_min.to_string()),
            ("fit_max", format!("{:?}", o.fit_max)),
        ],
    )?;
    let (rows, why) = rec.replay.diagnostics(rec.allow_truncated)?;
    if rows.len() < 3 {
        return Err(AnalysisError::Other(format!(
            "too few diagnostics rows ({}) for a decay",
            rows.len()
        )));
    }
    let t: Vec<f64> = rows.iter().map(|d| d.t).collect();
    let minus: Vec<f64> = rows.iter().map(|d| -d.dv_dt).collect();
    // dV/dt of a row is the difference quotient over the step that arrived at it, so it
    // belongs to that step's midpoint: with the stabilized integrator's long steps, placing it
    // at the row's t would bias the fit. Rows that do not follow their step's start (a
    // diagnostics_every > 1) keep their own t.
    let t_mid: Vec<f64> = rows
        .iter()
        .enumerate()
        .map(|(k, d)| match k.checked_sub(1).map(|j| &rows[j]) {
            Some(p) if p.step + 1 == d.step => 0.5 * (p.t + d.t),
            _ => d.t,
        })
        .collect();
    let v_rms: Vec<f64> = rows.iter().map(|d| d.v_rms).collect();
    let mut columns = vec![
        col("step", rows.iter().map(|d| d.step).collect::<Vec<u64>>()),
        col("t", t.clone()),
        col("V", rows.iter().map(|d| d.energy).collect::<Vec<f64>>()),
        col("v_rms", v_rms.clone()),
        col("v_max", rows.iter().map(|d| d.v_max).collect::<Vec<f64>>()),
        col("minus_dV_dt", minus.clone()),
        col("t_mid", t_mid.clone()),
        col("dt", rows.iter().map(|d| d.dt).collect::<Vec<f64>>()),
        col(
            "stages",
            rows.iter().map(|d| d.stages).collect::<Vec<u32>>(),
        ),
        col(
            "rejected",
            rows.iter().map(|d| d.rejected).collect::<Vec<u64>>(),
        ),
        col("error", rows.iter().map(|d| d.error).collect::<Vec<f64>>()),
        col("rho", rows.iter().map(|d| d.rho).collect::<Vec<f64>>()),
    ];
    // A DPD-drag run's dissipation and solver columns; solvent-drag tables are unchanged.
    if rows.iter().any(|d| !d.cg_residual.is_nan()) {
        columns.extend([
            col("power", rows.iter().map(|d| d.power).collect::<Vec<f64>>()),
            col(
                "cg_iterations",
                rows.iter().map(|d| d.cg_iterations).collect::<Vec<u32>>(),
            ),
            col(
                "cg_residual",
                rows.iter().map(|d| d.cg_residual).collect::<Vec<f64>>(),
            ),
        ]);
    }
    job.save(sink, "decay", frame(columns)?)?;
    let t_max = o.fit_max.unwrap_or(t[t.len() - 1]);
    if !(o.fit_min > 0.0 && t_max > o.fit_min) {
        return Err(AnalysisError::Other(format!(
            "invalid fit window [{}, {t_max}]: need 0 < fit_min < fit_max",
            o.fit_min
        )));
    }
    let mut names = Vec::new();
    let mut cols: [Vec<f64>; 6] = Default::default();
    for (name, x, y) in [("v_rms", &t, &v_rms), ("minus_dV_dt", &t_mid, &minus)] {
        if let Some(f) = power_law(x, y, o.fit_min, t_max, 20) {
            names.push(name.to_string());
            for (c, v) in cols.iter_mut().zip([
                f.alpha,
                f.stderr,
                f.spread,
                f.t_min,
                f.t_max,
                f.points as f64,
            ]) {
                c.push(v);
            }
            sink.note(&format!(
                "{name} ~ t^-{:.4} over [{}, {}] (stderr {:.4}, half-window spread {:.4})",
                f.alpha, f.t_min, f.t_max, f.stderr, f.spread
            ));
        }
    }
    let [alpha, se, spread, lo, hi, pts] = cols;
    job.save(
        sink,
        "decay_fits",
        frame(vec![
            col("quantity", names),
            col("alpha", alpha),
            col("stderr", se),
            col("spread", spread),
            col("t_min", lo),
            col("t_max", hi),
            col("points", pts),
        ])?,
    )?;
    if let Some(w) = why {
        sink.warning(&format!("note: {w}"));
    }
    Ok(())
}

#[derive(Debug, Clone)]
pub struct SpeedsOptions {
    /// Frames by time (nearest recorded); empty: every frame.
    pub times: Vec<f64>,
    /// Bin width in log10 |v|.
    pub width: f64,
}

impl Default for SpeedsOptions {
    fn default() -> Self {
        Self {
            times: Vec::new(),
            width: 0.1,
        }
    }
}

/// Table `speeds`: the pdf of log10 |v| per frame, also against its mode.
pub fn speeds(
    rec: &Recording,
    o: &SpeedsOptions,
    sink: &mut dyn Sink,
) -> Result<(), AnalysisError> {
    if !(o.width > 0.0) {
        return Err(invalid("width", o.width, "must be positive"));
    }
    let job = rec.job(
        "speeds",
        rec.select(&o.times, "times")?,
        &[("width", o.width.to_string())],
    )?;
    let mut c: (Vec<f64>, Vec<f64>, Vec<f64>, Vec<f64>, Vec<u64>, Vec<u64>) = Default::default();
    let mut each = |p: LogSpeedPdf, t: f64| {
        for k in 0..p.bins.len() {
            let x = (p.bins[k] as f64 + 0.5) * p.width;
            c.0.push(t);
            c.1.push(x);
            c.2.push(x - p.mode);
            c.3.push(p.pdf[k]);
            c.4.push(p.counts[k]);
            c.5.push(p.zero);
        }
    };
    match rec.dim() {
        2 => job.for_frames::<2>(|f| {
            each(log_speed_pdf(&f.velocities, o.width), f.t);
            Ok(())
        })?,
        _ => job.for_frames::<3>(|f| {
            each(log_speed_pdf(&f.velocities, o.width), f.t);
            Ok(())
        })?,
    }
    job.save(
        sink,
        "speeds",
        frame(vec![
            col("t", c.0),
            col("log10_v", c.1),
            col("log10_v_minus_mode", c.2),
            col("pdf", c.3),
            col("count", c.4),
            col("zero_speeds", c.5),
        ])?,
    )
}
