//! `fields` (per-particle speed, D², V_i, dV_i/dt and their χ flags, per frame) and
//! `correlate` (C(r) of the χ fields and of the speed, and l*(t) with its power law).

use super::{check_fraction, frame_fields, Job, Recording, Sink, D2_RADIUS, HOT_FRACTION};
use crate::correlate::{correlation_length, Correlator, Method, CELL, SPLIT};
use crate::fit::power_law;
use crate::table::{col, frame};
use crate::threshold::threshold;
use crate::{invalid, AnalysisError};
use softjam_core::PeriodicBox;

#[derive(Debug, Clone)]
pub struct FieldsOptions {
    /// Frames by time (nearest recorded); empty: every frame.
    pub times: Vec<f64>,
    /// Fraction of particles flagged hot in the χ fields.
    pub fraction: f64,
    /// Neighbour radius of D².
    pub radius: f64,
}

impl Default for FieldsOptions {
    fn default() -> Self {
        Self {
            times: Vec::new(),
            fraction: HOT_FRACTION,
            radius: D2_RADIUS,
        }
    }
}

/// Table `fields`: a row per (frame, particle), handed to the sink one frame at a time.
pub fn fields(
    rec: &Recording,
    o: &FieldsOptions,
    sink: &mut dyn Sink,
) -> Result<(), AnalysisError> {
    check_fraction(o.fraction)?;
    let job = rec.job(
        "fields",
        rec.select(&o.times, "times")?,
        &[
            ("fraction", o.fraction.to_string()),
            ("radius", o.radius.to_string()),
        ],
    )?;
    sink.begin("fields", &job.meta)?;
    match rec.dim() {
        2 => fields_dim::<2>(&job, o, sink)?,
        _ => fields_dim::<3>(&job, o, sink)?,
    }
    sink.end()
}

fn fields_dim<const D: usize>(
    job: &Job<'_>,
    o: &FieldsOptions,
    sink: &mut dyn Sink,
) -> Result<(), AnalysisError> {
    job.for_frames::<D>(|f| {
        let (s, d, v, r) = frame_fields(f, o.radius)?;
        let rabs: Vec<f64> = r.iter().map(|x| x.abs()).collect();
        let as_i32 = |v: Vec<u8>| v.into_iter().map(i32::from).collect::<Vec<i32>>();
        let [cv, cd, cr] = [&s, &d, &rabs].map(|q| as_i32(threshold(q, o.fraction)));
        let n = f.len();
        let mut columns = vec![
            col("t", vec![f.t; n]),
            col("id", (0..n as u32).collect::<Vec<_>>()),
        ];
        for (k, name) in ["x", "y", "z"].iter().take(D).enumerate() {
            columns.push(col(
                name,
                f.positions.iter().map(|p| p[k]).collect::<Vec<f64>>(),
            ));
        }
        columns.extend([
            col("radius", f.radii.clone()),
            col("speed", s),
            col("D2", d),
            col("V_i", v),
            col("dV_i_dt", r),
            col("chi_v", cv),
            col("chi_D2", cd),
            col("chi_abs_dV_dt", cr),
        ]);
        sink.batch(&frame(columns)?)
    })
}

/// How `correlate` counts pairs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum PairCounting {
    /// Exact up to 2×10⁸ pairs within r_max and in d = 3, hybrid beyond.
    #[default]
    Auto,
    /// Every pair to r_max.
    Exact,
    /// d = 2: hot–hot pairs exactly, all pairs exactly below r = 20 and by FFT beyond.
    Hybrid,
}

impl PairCounting {
    pub const NAMES: [&str; 3] = ["auto", "exact", "hybrid"];

    pub fn name(self) -> &'static str {
        match self {
            Self::Auto => "auto",
            Self::Exact => "exact",
            Self::Hybrid => "hybrid",
        }
    }

    pub fn parse(s: &str) -> Result<Self, AnalysisError> {
        match s {
            "auto" => Ok(Self::Auto),
            "exact" => Ok(Self::Exact),
            "hybrid" => Ok(Self::Hybrid),
            _ => Err(invalid("method", s, "`auto`, `exact` or `hybrid`")),
        }
    }

    /// The method for n particles in a box of that volume.
    fn method(self, d: usize, n: usize, volume: f64, r_max: f64) -> Method {
        match self {
            Self::Exact => Method::Exact,
            Self::Hybrid => Method::Hybrid {
                split: SPLIT,
                cell: CELL,
            },
            Self::Auto => Method::auto(d, n, volume, r_max),
        }
    }
}

#[derive(Debug, Clone)]
pub struct CorrelateOptions {
    /// Frames by time (nearest recorded); empty: every frame.
    pub times: Vec<f64>,
    /// Largest distance (must be below L/2).
    pub r_max: f64,
    /// Bin width δr.
    pub dr: f64,
    pub fraction: f64,
    /// l* is where C first drops below this.
    pub threshold: f64,
    pub radius: f64,
    /// Fit window of l* ~ t^γ (None: every frame with a finite l*).
    pub fit_min: Option<f64>,
    pub fit_max: Option<f64>,
    pub method: PairCounting,
}

impl Default for CorrelateOptions {
    fn default() -> Self {
        Self {
            times: Vec::new(),
            r_max: 50.0,
            dr: 1.0,
            fraction: HOT_FRACTION,
            threshold: 0.05,
            radius: D2_RADIUS,
            fit_min: None,
            fit_max: None,
            method: PairCounting::Auto,
        }
    }
}

/// Tables `correlation` (C(r) per frame), `l_star` (l*(t) of each χ field) and, when it can
/// be fitted, `l_star_fit` (l*(χ_v) ~ t^γ).
pub fn correlate(
    rec: &Recording,
    o: &CorrelateOptions,
    sink: &mut dyn Sink,
) -> Result<(), AnalysisError> {
    check_fraction(o.fraction)?;
    if !(o.dr > 0.0 && o.r_max > o.dr) {
        return Err(AnalysisError::Other(format!(
            "invalid `dr` = {}, `r_max` = {}: need 0 < dr < r_max",
            o.dr, o.r_max
        )));
    }
    let mut job = rec.job(
        "correlate",
        rec.select(&o.times, "times")?,
        &[
            ("r_max", o.r_max.to_string()),
            ("dr", o.dr.to_string()),
            ("fraction", o.fraction.to_string()),
            ("threshold", o.threshold.to_string()),
            ("radius", o.radius.to_string()),
            ("method", o.method.name().to_string()),
        ],
    )?;
    let l = rec.box_side();
    if o.r_max >= 0.5 * l {
        return Err(invalid(
            "r_max",
            o.r_max,
            format!("must be below L/2 = {}", 0.5 * l),
        ));
    }
    // What `auto` resolves to goes into every table's metadata.
    let h = rec.replay.header();
    let chosen = o
        .method
        .method(h.dim as usize, h.n as usize, l.powi(h.dim as i32), o.r_max)
        .to_string();
    sink.note(&format!("pair counting: {chosen}"));
    job.meta.push(("method_used".to_string(), chosen));
    match rec.dim() {
        2 => correlate_dim::<2>(&job, o, sink),
        _ => correlate_dim::<3>(&job, o, sink),
    }
}

fn correlate_dim<const D: usize>(
    job: &Job<'_>,
    o: &CorrelateOptions,
    sink: &mut dyn Sink,
) -> Result<(), AnalysisError> {
    let mut rows: [Vec<f64>; 6] = Default::default();
    let mut pairs: Vec<u64> = Vec::new();
    let mut ls: [Vec<f64>; 4] = Default::default();
    // One correlator per box side (constant in a run): its FFT grid is built once.
    let mut cors: Option<(f64, Correlator<D>)> = None;
    job.for_frames::<D>(|f| {
        let bx = PeriodicBox::<D>::new(f.box_side);
        let (s, d, _, r) = frame_fields(f, o.radius)?;
        let rabs: Vec<f64> = r.iter().map(|x| x.abs()).collect();
        let chis: Vec<Vec<u8>> = [&s, &d, &rabs]
            .iter()
            .map(|q| threshold(q, o.fraction))
            .collect();
        let correlator = match cors.take() {
            Some((l, c)) if l == f.box_side => c,
            _ => Correlator::new(
                bx,
                o.r_max,
                o.dr,
                o.method.method(D, f.len(), bx.volume(), o.r_max),
            ),
        };
        let cor = correlator.run(&f.positions, &chis, &s);
        cors = Some((f.box_side, correlator));
        let (all, c, cs) = (cor.pairs, cor.chi, cor.value);
        for k in 0..all.len() {
            rows[0].push(f.t);
            rows[1].push((k as f64 + 0.5) * o.dr);
            rows[2].push(c[0][k]);
            rows[3].push(c[1][k]);
            rows[4].push(c[2][k]);
            rows[5].push(cs[k]);
            pairs.push(all[k]);
        }
        ls[0].push(f.t);
        for (j, ck) in c.iter().enumerate() {
            ls[j + 1].push(correlation_length(ck, o.dr, o.threshold));
        }
        Ok(())
    })?;
    let [t, r, cv, cd, cr, csp] = rows;
    job.save(
        sink,
        "correlation",
        frame(vec![
            col("t", t),
            col("r", r),
            col("C_chi_v", cv),
            col("C_chi_D2", cd),
            col("C_chi_abs_dV_dt", cr),
            col("C_speed", csp),
            col("pairs", pairs),
        ])?,
    )?;
    let [lt, lv, ld, lr] = ls;
    // l* grows: fit l* ~ t^γ as a "decay" with exponent −γ.
    let lo = o
        .fit_min
        .unwrap_or(lt.iter().copied().fold(f64::INFINITY, f64::min));
    let hi = o.fit_max.unwrap_or(lt.iter().copied().fold(0.0, f64::max));
    let fit = power_law(&lt, &lv, lo, hi, 1000);
    job.save(
        sink,
        "l_star",
        frame(vec![
            col("t", lt),
            col("l_star_chi_v", lv),
            col("l_star_chi_D2", ld),
            col("l_star_chi_abs_dV_dt", lr),
        ])?,
    )?;
    if let Some(f) = fit {
        sink.note(&format!(
            "l*(chi_v) ~ t^{:.4} over [{}, {}] (stderr {:.4}, half-window spread {:.4}, {} frames)",
            -f.alpha, f.t_min, f.t_max, f.stderr, f.spread, f.points
        ));
        job.save(
            sink,
            "l_star_fit",
            frame(vec![
                col("quantity", vec!["l_star_chi_v".to_string()]),
                col("gamma", vec![-f.alpha]),
                col("stderr", vec![f.stderr]),
                col("spread", vec![f.spread]),
                col("t_min", vec![f.t_min]),
                col("t_max", vec![f.t_max]),
            ])?,
        )?;
    }
    Ok(())
}
