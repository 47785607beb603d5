//! `softjam-analyze`: replay a recording, compute the letter's observables, write long tables.

use anyhow::{bail, Context, Result};
use clap::Args;
use polars::prelude::DataFrame;
use softjam_analysis::correlate::{correlation_length, Correlator, Method};
use softjam_analysis::fit::power_law;
use softjam_analysis::msd::AgingMsd;
use softjam_analysis::nonaffine::{d2, energies_and_rates, neighbours_within};
use softjam_analysis::speeds::{log_speed_pdf, magnitudes};
use softjam_analysis::table::{col, frame, write, TableWriter};
use softjam_analysis::threshold::threshold;
use softjam_core::{Frame, PeriodicBox, Vector};
use softjam_record::{Replay, ReplayError};
use std::path::PathBuf;

/// Options every subcommand takes.
#[derive(Args, Debug, Clone)]
pub struct Common {
    /// The recording.
    pub input: PathBuf,
    /// Output folder (default: next to the input, `<name>.analysis/`).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// `parquet` or `csv`.
    #[arg(long, default_value = "parquet")]
    pub format: String,
    /// Frames to use, by time (nearest recorded frame); default every frame.
    #[arg(long, value_delimiter = ',', allow_negative_numbers = true)]
    pub times: Vec<f64>,
    /// Analyse the readable part of a truncated recording (and say so in the metadata).
    #[arg(long)]
    pub allow_truncated: bool,
}

pub struct Ctx {
    pub replay: Replay,
    pub out: PathBuf,
    pub format: String,
    pub meta: Vec<(String, String)>,
    pub frame_times: Vec<f64>,
    pub allow_truncated: bool,
    pub truncated: bool,
}

impl Ctx {
    pub fn open(c: &Common, analysis: &str, params: &[(&str, String)]) -> Result<Self> {
        let replay = Replay::open(&c.input)?;
        let st = replay.stats()?;
        let truncated = st.truncated.is_some() || !replay.is_finished();
        if let Some(why) = &st.truncated {
            if !c.allow_truncated {
                bail!("{why}\nanalyse the readable part with --allow-truncated, or repair the file with `softjam-sim recover`");
            }
        }
        let out = c
            .out
            .clone()
            .unwrap_or_else(|| c.input.with_extension("analysis"));
        std::fs::create_dir_all(&out)
            .with_context(|| format!("cannot create {}", out.display()))?;
        let recorded: Vec<f64> = frame_times(&replay)?;
        let frame_times = select_times(&recorded, &c.times)?;
        let mut meta = vec![
            (
                "softjam_version".to_string(),
                crate::recording::VERSION.to_string(),
            ),
            ("analysis".to_string(), analysis.to_string()),
            // The file name only, and a hash of the messages rather than of the bytes (chunk
            // boundaries follow wall-clock flushes), so re-running a pipeline elsewhere gives
            // byte-identical tables.
            (
                "input".to_string(),
                c.input
                    .file_name()
                    .map_or_else(String::new, |f| f.to_string_lossy().into_owned()),
            ),
            ("input_messages_blake3".to_string(), hash_messages(&replay)?),
            ("input_truncated".to_string(), truncated.to_string()),
            ("frame_times".to_string(), format!("{frame_times:?}")),
            // The box, so plots need not guess it from the coordinates.
            ("box_side".to_string(), replay.header().box_side.to_string()),
            ("dim".to_string(), replay.header().dim.to_string()),
        ];
        meta.extend(
            params
                .iter()
                .map(|(k, v)| (format!("param.{k}"), v.clone())),
        );
        Ok(Self {
            replay,
            out,
            format: c.format.clone(),
            meta,
            frame_times,
            allow_truncated: c.allow_truncated,
            truncated,
        })
    }

    fn table_path(&self, name: &str) -> PathBuf {
        let ext = if self.format == "csv" {
            "csv"
        } else {
            "parquet"
        };
        self.out.join(format!("{name}.{ext}"))
    }

    /// A table written batch by batch (see [`TableWriter`]); close it with [`Ctx::close`].
    pub fn stream(&self, name: &str) -> Result<(PathBuf, TableWriter)> {
        let p = self.table_path(name);
        let w = TableWriter::create(&p, &self.format, &self.meta)?;
        Ok((p, w))
    }

    pub fn close(&self, (p, w): (PathBuf, TableWriter)) -> Result<PathBuf> {
        let rows = w.finish()?;
        println!("{} ({rows} rows)", p.display());
        Ok(p)
    }

    pub fn save(&self, name: &str, mut df: DataFrame) -> Result<PathBuf> {
        let p = self.table_path(name);
        write(&mut df, &p, &self.format, &self.meta)?;
        println!("{} ({} rows)", p.display(), df.height());
        Ok(p)
    }

    /// The selected frames in time order, one at a time.
    pub fn for_frames<const D: usize>(
        &self,
        mut f: impl FnMut(&Frame<D>) -> Result<()>,
    ) -> Result<()> {
        let mut seen = 0;
        for fr in self.replay.frames::<D>()? {
            let fr = match fr {
                Ok(x) => x,
                Err(ReplayError::Truncated { .. }) if self.allow_truncated => break,
                Err(e) => return Err(e.into()),
            };
            if self.frame_times.contains(&fr.t) {
                f(&fr)?;
                seen += 1;
            }
        }
        if seen == 0 {
            bail!(
                "{} has no frames at the selected times",
                self.replay.path().display()
            );
        }
        Ok(())
    }
}

/// BLAKE3 of every readable message (topic, log_time, sequence, data) in file order.
fn hash_messages(r: &Replay) -> Result<String> {
    let mut h = blake3::Hasher::new();
    for s in r.samples()? {
        match s {
            Ok(s) => {
                h.update(s.topic.as_bytes());
                h.update(&s.log_time.to_le_bytes());
                h.update(&s.sequence.to_le_bytes());
                h.update(&(s.data.len() as u64).to_le_bytes());
                h.update(&s.data);
            }
            Err(ReplayError::Truncated { .. }) => break,
            Err(e) => return Err(e.into()),
        }
    }
    Ok(h.finalize().to_hex().to_string())
}

/// Times of the frames actually in the (readable part of the) file.
fn frame_times(r: &Replay) -> Result<Vec<f64>> {
    let mut t = Vec::new();
    for s in r.samples()? {
        match s {
            Ok(s) if s.topic == softjam_record::topics::FRAMES => {
                let f = <softjam_schema::wire::Frame as prost::Message>::decode(s.data.as_slice())
                    .context("frame")?;
                t.push(f.t);
            }
            Ok(_) | Err(ReplayError::Truncated { .. }) => {}
            Err(e) => return Err(e.into()),
        }
    }
    Ok(t)
}

/// Nearest recorded frame for each asked time; a time outside the recording is an error.
fn select_times(recorded: &[f64], asked: &[f64]) -> Result<Vec<f64>> {
    if recorded.is_empty() {
        bail!("the recording holds no frames (its [frames] schedule was empty)");
    }
    if asked.is_empty() {
        return Ok(recorded.to_vec());
    }
    let (lo, hi) = (recorded[0], recorded[recorded.len() - 1]);
    let mut out = Vec::new();
    for &t in asked {
        if !(t >= lo * 0.999 - 1e-12 && t <= hi * 1.001 + 1e-12) {
            bail!("invalid `times` = {t}: frames span t = {lo} .. {hi}");
        }
        let best = recorded
            .iter()
            .copied()
            .min_by(|a, b| (a - t).abs().total_cmp(&(b - t).abs()))
            .unwrap_or(lo);
        if !out.contains(&best) {
            out.push(best);
        }
    }
    out.sort_by(f64::total_cmp);
    Ok(out)
}

/// Per-particle fields of one frame: (speed, D², V_i, dV_i/dt).
pub fn frame_fields<const D: usize>(
    f: &Frame<D>,
    radius: f64,
) -> Result<(Vec<f64>, Vec<f64>, Vec<f64>, Vec<f64>)> {
    let bx = PeriodicBox::<D>::new(f.box_side);
    let list = neighbours_within(&f.positions, &bx, radius)?;
    let d = d2(&f.positions, &f.velocities, &bx, &list);
    let (v, r) = energies_and_rates(&f.positions, &f.velocities, &f.radii, &bx)?;
    Ok((magnitudes(&f.velocities), d, v, r))
}

// ---------------------------------------------------------------- decay

#[derive(Args, Debug, Clone)]
pub struct DecayArgs {
    #[command(flatten)]
    pub common: Common,
    /// Fit window start.
    #[arg(long, default_value_t = 10.0)]
    pub fit_min: f64,
    /// Fit window end (default: the last recorded time).
    #[arg(long)]
    pub fit_max: Option<f64>,
}

pub fn decay(a: &DecayArgs) -> Result<()> {
    let ctx = Ctx::open(
        &a.common,
        "decay",
        &[
            ("fit_min", a.fit_min.to_string()),
            ("fit_max", format!("{:?}", a.fit_max)),
        ],
    )?;
    let (rows, why) = ctx.replay.diagnostics(ctx.allow_truncated)?;
    if rows.len() < 3 {
        bail!("too few diagnostics rows ({}) for a decay", rows.len());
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
    ctx.save("decay", frame(columns)?)?;
    let t_max = a.fit_max.unwrap_or(t[t.len() - 1]);
    if !(a.fit_min > 0.0 && t_max > a.fit_min) {
        bail!(
            "invalid fit window [{}, {t_max}]: need 0 < fit_min < fit_max",
            a.fit_min
        );
    }
    let mut names = Vec::new();
    let mut cols: [Vec<f64>; 6] = Default::default();
    for (name, x, y) in [("v_rms", &t, &v_rms), ("minus_dV_dt", &t_mid, &minus)] {
        if let Some(f) = power_law(x, y, a.fit_min, t_max, 20) {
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
            println!(
                "{name} ~ t^-{:.4} over [{}, {}] (stderr {:.4}, half-window spread {:.4})",
                f.alpha, f.t_min, f.t_max, f.stderr, f.spread
            );
        }
    }
    let [alpha, se, spread, lo, hi, pts] = cols;
    ctx.save(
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
        eprintln!("note: {w}");
    }
    Ok(())
}

// ---------------------------------------------------------------- speeds

#[derive(Args, Debug, Clone)]
pub struct SpeedsArgs {
    #[command(flatten)]
    pub common: Common,
    /// Bin width in log10 |v|.
    #[arg(long, default_value_t = 0.1)]
    pub width: f64,
}

pub fn speeds(a: &SpeedsArgs) -> Result<()> {
    if !(a.width > 0.0) {
        bail!("invalid `width` = {}: must be positive", a.width);
    }
    let ctx = Ctx::open(&a.common, "speeds", &[("width", a.width.to_string())])?;
    let mut c: (Vec<f64>, Vec<f64>, Vec<f64>, Vec<f64>, Vec<u64>, Vec<u64>) = Default::default();
    let mut each = |p: softjam_analysis::speeds::LogSpeedPdf, t: f64| {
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
    match ctx.replay.dim() {
        2 => ctx.for_frames::<2>(|f| Ok(each(log_speed_pdf(&f.velocities, a.width), f.t)))?,
        _ => ctx.for_frames::<3>(|f| Ok(each(log_speed_pdf(&f.velocities, a.width), f.t)))?,
    }
    ctx.save(
        "speeds",
        frame(vec![
            col("t", c.0),
            col("log10_v", c.1),
            col("log10_v_minus_mode", c.2),
            col("pdf", c.3),
            col("count", c.4),
            col("zero_speeds", c.5),
        ])?,
    )?;
    Ok(())
}

// ---------------------------------------------------------------- fields

#[derive(Args, Debug, Clone)]
pub struct FieldsArgs {
    #[command(flatten)]
    pub common: Common,
    /// Fraction of particles flagged hot in the χ fields.
    #[arg(long, default_value_t = 0.1)]
    pub fraction: f64,
    /// Neighbour radius of D².
    #[arg(long, default_value_t = 3.0)]
    pub radius: f64,
}

fn check_fraction(f: f64) -> Result<()> {
    if !(f > 0.0 && f < 1.0) {
        bail!("invalid `fraction` = {f}: must be in (0, 1)");
    }
    Ok(())
}

pub fn fields(a: &FieldsArgs) -> Result<()> {
    check_fraction(a.fraction)?;
    let ctx = Ctx::open(
        &a.common,
        "fields",
        &[
            ("fraction", a.fraction.to_string()),
            ("radius", a.radius.to_string()),
        ],
    )?;
    match ctx.replay.dim() {
        2 => fields_dim::<2>(&ctx, a),
        _ => fields_dim::<3>(&ctx, a),
    }
}

fn fields_dim<const D: usize>(ctx: &Ctx, a: &FieldsArgs) -> Result<()> {
    // One row group per frame: memory holds one frame's rows, whatever the recording's length.
    let mut table = ctx.stream("fields")?;
    ctx.for_frames::<D>(|f| {
        let (s, d, v, r) = frame_fields(f, a.radius)?;
        let rabs: Vec<f64> = r.iter().map(|x| x.abs()).collect();
        let as_i32 = |v: Vec<u8>| v.into_iter().map(i32::from).collect::<Vec<i32>>();
        let [cv, cd, cr] = [&s, &d, &rabs].map(|q| as_i32(threshold(q, a.fraction)));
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
        table.1.write(&frame(columns)?)?;
        Ok(())
    })?;
    ctx.close(table)?;
    Ok(())
}

// ---------------------------------------------------------------- correlate

#[derive(Args, Debug, Clone)]
pub struct CorrelateArgs {
    #[command(flatten)]
    pub common: Common,
    /// Largest distance (must be below L/2).
    #[arg(long, default_value_t = 50.0)]
    pub r_max: f64,
    /// Bin width δr.
    #[arg(long, default_value_t = 1.0)]
    pub dr: f64,
    #[arg(long, default_value_t = 0.1)]
    pub fraction: f64,
    /// l* is where C first drops below this.
    #[arg(long, default_value_t = 0.05)]
    pub threshold: f64,
    #[arg(long, default_value_t = 3.0)]
    pub radius: f64,
    /// Fit window of l* ~ t^γ (default: every frame with a finite l*).
    #[arg(long)]
    pub fit_min: Option<f64>,
    #[arg(long)]
    pub fit_max: Option<f64>,
    /// Pair counting: `exact` enumerates every pair to r_max; `hybrid` (d = 2) counts hot–hot
    /// pairs exactly and all pairs exactly below r = 20, by FFT on a grid beyond (README,
    /// "Analyses"); `auto` counts exactly up to 2×10⁸ pairs within r_max and in d = 3, and
    /// is hybrid beyond, with cells of 0.4·√(N/10⁵), at most 1 (C(r) within 10⁻³ of exact).
    #[arg(long, default_value = "auto", value_parser = ["auto", "exact", "hybrid"])]
    pub method: String,
}

/// The pair-counting method `--method` asks for, for n particles in a box of that volume.
fn method_for(a: &CorrelateArgs, d: usize, n: usize, volume: f64) -> Method {
    match a.method.as_str() {
        "exact" => Method::Exact,
        "hybrid" => Method::Hybrid {
            split: softjam_analysis::correlate::SPLIT,
            cell: softjam_analysis::correlate::CELL,
        },
        _ => Method::auto(d, n, volume, a.r_max),
    }
}

pub fn correlate(a: &CorrelateArgs) -> Result<()> {
    check_fraction(a.fraction)?;
    if !(a.dr > 0.0 && a.r_max > a.dr) {
        bail!(
            "invalid `dr` = {}, `r_max` = {}: need 0 < dr < r_max",
            a.dr,
            a.r_max
        );
    }
    let mut ctx = Ctx::open(
        &a.common,
        "correlate",
        &[
            ("r_max", a.r_max.to_string()),
            ("dr", a.dr.to_string()),
            ("fraction", a.fraction.to_string()),
            ("threshold", a.threshold.to_string()),
            ("radius", a.radius.to_string()),
            ("method", a.method.clone()),
        ],
    )?;
    let l = ctx.replay.header().box_side;
    if a.r_max >= 0.5 * l {
        bail!(
            "invalid `r_max` = {}: must be below L/2 = {}",
            a.r_max,
            0.5 * l
        );
    }
    // What `auto` resolves to goes into every table's metadata.
    let h = ctx.replay.header();
    let chosen = method_for(a, h.dim as usize, h.n as usize, l.powi(h.dim as i32)).to_string();
    println!("pair counting: {chosen}");
    ctx.meta.push(("method_used".to_string(), chosen));
    match ctx.replay.dim() {
        2 => correlate_dim::<2>(&ctx, a),
        _ => correlate_dim::<3>(&ctx, a),
    }
}

fn correlate_dim<const D: usize>(ctx: &Ctx, a: &CorrelateArgs) -> Result<()> {
    let mut rows: [Vec<f64>; 6] = Default::default();
    let mut pairs: Vec<u64> = Vec::new();
    let mut ls: [Vec<f64>; 4] = Default::default();
    // One correlator per box side (constant in a run): its FFT grid is built once.
    let mut cors: Option<(f64, Correlator<D>)> = None;
    ctx.for_frames::<D>(|f| {
        let bx = PeriodicBox::<D>::new(f.box_side);
        let (s, d, _, r) = frame_fields(f, a.radius)?;
        let rabs: Vec<f64> = r.iter().map(|x| x.abs()).collect();
        let chis: Vec<Vec<u8>> = [&s, &d, &rabs]
            .iter()
            .map(|q| threshold(q, a.fraction))
            .collect();
        let correlator = match cors.take() {
            Some((l, c)) if l == f.box_side => c,
            _ => Correlator::new(bx, a.r_max, a.dr, method_for(a, D, f.len(), bx.volume())),
        };
        let cor = correlator.run(&f.positions, &chis, &s);
        cors = Some((f.box_side, correlator));
        let (all, c, cs) = (cor.pairs, cor.chi, cor.value);
        for k in 0..all.len() {
            rows[0].push(f.t);
            rows[1].push((k as f64 + 0.5) * a.dr);
            rows[2].push(c[0][k]);
            rows[3].push(c[1][k]);
            rows[4].push(c[2][k]);
            rows[5].push(cs[k]);
            pairs.push(all[k]);
        }
        ls[0].push(f.t);
        for (j, ck) in c.iter().enumerate() {
            ls[j + 1].push(correlation_length(ck, a.dr, a.threshold));
        }
        Ok(())
    })?;
    let [t, r, cv, cd, cr, csp] = rows;
    ctx.save(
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
    let lo = a
        .fit_min
        .unwrap_or(lt.iter().copied().fold(f64::INFINITY, f64::min));
    let hi = a.fit_max.unwrap_or(lt.iter().copied().fold(0.0, f64::max));
    let fit = power_law(&lt, &lv, lo, hi, 1000);
    ctx.save(
        "l_star",
        frame(vec![
            col("t", lt),
            col("l_star_chi_v", lv),
            col("l_star_chi_D2", ld),
            col("l_star_chi_abs_dV_dt", lr),
        ])?,
    )?;
    if let Some(f) = fit {
        println!(
            "l*(chi_v) ~ t^{:.4} over [{}, {}] (stderr {:.4}, half-window spread {:.4}, {} frames)",
            -f.alpha, f.t_min, f.t_max, f.stderr, f.spread, f.points
        );
        ctx.save(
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

// ---------------------------------------------------------------- msd

#[derive(Args, Debug, Clone)]
pub struct MsdArgs {
    #[command(flatten)]
    pub common: Common,
    /// Waiting times t_w (nearest frames); default: the frames nearest each decade.
    #[arg(long, value_delimiter = ',')]
    pub waiting: Vec<f64>,
}

/// These analyses choose their own frames: a `--times` would be dropped, so it is refused.
fn refuse_times(common: &Common, analysis: &str, instead: &str) -> Result<()> {
    if !common.times.is_empty() {
        bail!("`--times` does not apply to {analysis}: its frames are chosen by {instead}");
    }
    Ok(())
}

pub fn msd(a: &MsdArgs) -> Result<()> {
    refuse_times(&a.common, "msd", "`--waiting` (and every later frame)")?;
    let mut common = a.common.clone();
    common.times.clear();
    let ctx = Ctx::open(&common, "msd", &[("waiting", format!("{:?}", a.waiting))])?;
    let all = ctx.frame_times.clone();
    let waiting = if a.waiting.is_empty() {
        let decades: Vec<f64> = (-2..=8)
            .map(|e| 10f64.powi(e))
            .filter(|t| *t >= all[0] && *t < all[all.len() - 1])
            .collect();
        select_times(&all, &decades)?
    } else {
        select_times(&all, &a.waiting)?
    };
    if waiting.is_empty() || all.len() < 2 {
        bail!("too few frames for an aging MSD: {} frames", all.len());
    }
    match ctx.replay.dim() {
        2 => msd_dim::<2>(&ctx, waiting),
        _ => msd_dim::<3>(&ctx, waiting),
    }
}

fn msd_dim<const D: usize>(ctx: &Ctx, waiting: Vec<f64>) -> Result<()> {
    let mut m = AgingMsd::<D>::new(waiting);
    ctx.for_frames::<D>(|f| {
        m.accumulate(f);
        Ok(())
    })?;
    let (rows, nu) = m.finish();
    if rows.is_empty() {
        bail!("no frames after the waiting times: the aging MSD is empty");
    }
    ctx.save(
        "msd",
        frame(vec![
            col("t_w", rows.iter().map(|r| r.t_w).collect::<Vec<_>>()),
            col("dt", rows.iter().map(|r| r.dt).collect::<Vec<_>>()),
            col("msd", rows.iter().map(|r| r.msd).collect::<Vec<_>>()),
            col(
                "dt_sqrt_v2",
                rows.iter().map(|r| r.collapse).collect::<Vec<_>>(),
            ),
        ])?,
    )?;
    ctx.save(
        "msd_nu",
        frame(vec![
            col("t_w", nu.iter().map(|r| r.t_w).collect::<Vec<_>>()),
            col("dt", nu.iter().map(|r| r.dt).collect::<Vec<_>>()),
            col("nu", nu.iter().map(|r| r.nu).collect::<Vec<_>>()),
        ])?,
    )?;
    Ok(())
}

// ---------------------------------------------------------------- displacements

#[derive(Args, Debug, Clone)]
pub struct DisplacementArgs {
    #[command(flatten)]
    pub common: Common,
    #[arg(long)]
    pub from: f64,
    #[arg(long)]
    pub to: f64,
    /// Keep particles whose position at `from` lies in this box: x0,y0[,z0],x1,y1[,z1].
    #[arg(long, value_delimiter = ',')]
    pub sub_box: Vec<f64>,
}

pub fn displacements(a: &DisplacementArgs) -> Result<()> {
    refuse_times(&a.common, "displacements", "`--from` and `--to`")?;
    let mut common = a.common.clone();
    common.times = vec![a.from, a.to];
    let ctx = Ctx::open(
        &common,
        "displacements",
        &[
            ("from", a.from.to_string()),
            ("to", a.to.to_string()),
            ("sub_box", format!("{:?}", a.sub_box)),
        ],
    )?;
    if ctx.frame_times.len() != 2 {
        bail!(
            "`from` = {} and `to` = {} select the same frame",
            a.from,
            a.to
        );
    }
    match ctx.replay.dim() {
        2 => displacements_dim::<2>(&ctx, a),
        _ => displacements_dim::<3>(&ctx, a),
    }
}

fn displacements_dim<const D: usize>(ctx: &Ctx, a: &DisplacementArgs) -> Result<()> {
    if !a.sub_box.is_empty() && a.sub_box.len() != 2 * D {
        bail!(
            "invalid `sub_box`: give {} numbers (lower then upper corner), got {}",
            2 * D,
            a.sub_box.len()
        );
    }
    let mut frames: Vec<Frame<D>> = Vec::new();
    ctx.for_frames::<D>(|f| {
        frames.push(f.clone());
        Ok(())
    })?;
    let (f0, f1) = (&frames[0], &frames[1]);
    let inside = |x: &Vector<D>| {
        a.sub_box.is_empty() || (0..D).all(|k| x[k] >= a.sub_box[k] && x[k] < a.sub_box[D + k])
    };
    let mut id = Vec::new();
    let mut radius = Vec::new();
    let mut x: Vec<Vec<f64>> = vec![Vec::new(); D];
    let mut dx: Vec<Vec<f64>> = vec![Vec::new(); D];
    for i in 0..f0.len() {
        if inside(&f0.positions[i]) {
            id.push(i as u32);
            radius.push(f0.radii[i]);
            let (u0, u1) = (f0.unwrapped(i), f1.unwrapped(i));
            for k in 0..D {
                x[k].push(f0.positions[i][k]);
                dx[k].push(u1[k] - u0[k]);
            }
        }
    }
    let mut columns = vec![col("id", id), col("radius", radius)];
    for (k, name) in ["x", "y", "z"].iter().take(D).enumerate() {
        columns.push(col(name, std::mem::take(&mut x[k])));
    }
    for (k, name) in ["dx", "dy", "dz"].iter().take(D).enumerate() {
        columns.push(col(name, std::mem::take(&mut dx[k])));
    }
    let mut df = frame(columns)?;
    df = df.lazy_free_with_time(f0.t, f1.t)?;
    ctx.save("displacements", df)?;
    Ok(())
}

trait WithTimes {
    fn lazy_free_with_time(self, t0: f64, t1: f64) -> Result<DataFrame>;
}

impl WithTimes for DataFrame {
    fn lazy_free_with_time(mut self, t0: f64, t1: f64) -> Result<DataFrame> {
        let h = self.height();
        self.with_column(col("t_from", vec![t0; h]))?;
        self.with_column(col("t_to", vec![t1; h]))?;
        Ok(self)
    }
}

// ---------------------------------------------------------------- intermittency

#[derive(Args, Debug, Clone)]
pub struct IntermittencyArgs {
    #[command(flatten)]
    pub common: Common,
    /// Time of the joint histogram of log10|dV/dt| against log10 D² (nearest frame); default the last frame.
    #[arg(long)]
    pub at: Option<f64>,
    /// Bin width of the joint histogram, in decades.
    #[arg(long, default_value_t = 0.2)]
    pub width: f64,
    #[arg(long, default_value_t = 3.0)]
    pub radius: f64,
}

pub fn intermittency(a: &IntermittencyArgs) -> Result<()> {
    if !(a.width > 0.0) {
        bail!("invalid `width` = {}: must be positive", a.width);
    }
    refuse_times(&a.common, "intermittency", "`--at`")?;
    let mut common = a.common.clone();
    common.times = a.at.map(|t| vec![t]).unwrap_or_default();
    let mut ctx = Ctx::open(
        &common,
        "intermittency",
        &[
            ("at", format!("{:?}", a.at)),
            ("width", a.width.to_string()),
            ("radius", a.radius.to_string()),
        ],
    )?;
    if a.at.is_none() {
        let last = *ctx.frame_times.last().unwrap_or(&0.0);
        ctx.frame_times = vec![last];
    }
    if ctx.replay.header().tracer_ids.is_empty() {
        return Err(ctx
            .replay
            .missing("/tracers", " (record them with [record.tracers] count > 0)")
            .into());
    }
    match ctx.replay.dim() {
        2 => intermittency_dim::<2>(&ctx, a),
        _ => intermittency_dim::<3>(&ctx, a),
    }
}

fn intermittency_dim<const D: usize>(ctx: &Ctx, a: &IntermittencyArgs) -> Result<()> {
    let h = ctx.replay.header();
    let tracers = &h.tracer_ids;
    let bx = PeriodicBox::<D>::new(h.box_side);
    let (mut t, mut id, mut dd, mut rr) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let mut samples = 0;
    for s in ctx.replay.tracer_samples::<D>()? {
        let s = match s {
            Ok(s) => s,
            Err(ReplayError::Truncated { .. }) if ctx.allow_truncated => break,
            Err(e) => return Err(e.into()),
        };
        samples += 1;
        let list = neighbours_within(&s.positions, &bx, a.radius)?;
        let d = d2(&s.positions, &s.velocities, &bx, &list);
        let radii: Vec<f64> = s
            .ids
            .iter()
            .map(|&i| {
                h.radii.get(i as usize).copied().ok_or_else(|| {
                    anyhow::anyhow!(
                        "the tracer sample at t = {} names particle {i}, but the recording has {} (a corrupt message)",
                        s.t,
                        h.radii.len()
                    )
                })
            })
            .collect::<Result<_>>()?;
        let (_, r) = energies_and_rates(&s.positions, &s.velocities, &radii, &bx)?;
        for &tr in tracers {
            if let Ok(k) = s.ids.binary_search(&tr) {
                t.push(s.t);
                id.push(tr);
                dd.push(d[k]);
                rr.push(r[k]);
            }
        }
    }
    if samples == 0 {
        return Err(ctx
            .replay
            .missing("/tracers", " (the tracer windows held no step)")
            .into());
    }
    ctx.save(
        "tracer_signals",
        frame(vec![
            col("t", t),
            col("id", id),
            col("D2", dd),
            col("dV_i_dt", rr),
        ])?,
    )?;
    let mut hist: std::collections::BTreeMap<(i64, i64), u64> = Default::default();
    let mut skipped = 0u64;
    let mut at = f64::NAN;
    ctx.for_frames::<D>(|f| {
        at = f.t;
        let (_, d, _, r) = frame_fields(f, a.radius)?;
        for (x, y) in d.iter().zip(&r) {
            if *x > 0.0 && y.abs() > 0.0 && x.is_finite() && y.is_finite() {
                *hist
                    .entry((
                        (x.log10() / a.width).floor() as i64,
                        (y.abs().log10() / a.width).floor() as i64,
                    ))
                    .or_default() += 1;
            } else {
                skipped += 1;
            }
        }
        Ok(())
    })?;
    let (keys, counts): (Vec<(i64, i64)>, Vec<u64>) = hist.into_iter().unzip();
    let w = a.width;
    let n = keys.len();
    ctx.save(
        "joint_histogram",
        frame(vec![
            col("t", vec![at; n]),
            col(
                "log10_D2",
                keys.iter()
                    .map(|k| (k.0 as f64 + 0.5) * w)
                    .collect::<Vec<_>>(),
            ),
            col(
                "log10_abs_dV_dt",
                keys.iter()
                    .map(|k| (k.1 as f64 + 0.5) * w)
                    .collect::<Vec<_>>(),
            ),
            col("count", counts),
            col("skipped_nonpositive_or_nan", vec![skipped; n]),
        ])?,
    )?;
    Ok(())
}

// ---------------------------------------------------------------- all

/// Every analysis the recording supports, with default parameters.
pub fn all(c: &Common) -> Result<()> {
    let r = Replay::open(&c.input)?;
    let l = r.header().box_side;
    let has_tracers = !r.header().tracer_ids.is_empty();
    let t_last = r.stats()?.t_last;
    drop(r);
    // The power law starts at t ≈ 10; a shorter recording is fitted over its last decade.
    let fit_min = if t_last > 100.0 { 10.0 } else { t_last / 10.0 };
    decay(&DecayArgs {
        common: c.clone(),
        fit_min,
        fit_max: None,
    })?;
    speeds(&SpeedsArgs {
        common: c.clone(),
        width: 0.1,
    })?;
    fields(&FieldsArgs {
        common: c.clone(),
        fraction: 0.1,
        radius: 3.0,
    })?;
    let r_max = 50f64.min(0.45 * l).floor();
    correlate(&CorrelateArgs {
        common: c.clone(),
        r_max,
        dr: 1.0,
        fraction: 0.1,
        threshold: 0.05,
        radius: 3.0,
        fit_min: None,
        fit_max: None,
        method: "auto".into(),
    })?;
    // msd and intermittency choose their own frames; `--times` is for the others.
    let own = Common {
        times: Vec::new(),
        ..c.clone()
    };
    if !c.times.is_empty() {
        println!("msd, intermittency: `--times` does not apply, they choose their own frames");
    }
    msd(&MsdArgs {
        common: own.clone(),
        waiting: Vec::new(),
    })?;
    if has_tracers {
        intermittency(&IntermittencyArgs {
            common: own,
            at: None,
            width: 0.2,
            radius: 3.0,
        })?;
    } else {
        println!("intermittency: skipped, the recording has no tracer stream");
    }
    Ok(())
}
