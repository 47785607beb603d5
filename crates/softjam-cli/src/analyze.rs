//! `softjam-analyze`: flags → options of `softjam_analysis::analyze`, tables → files.

use anyhow::{bail, Context, Result};
use clap::builder::PossibleValuesParser;
use clap::Args;
use polars::prelude::DataFrame;
use softjam_analysis::analyze::{
    self as lib, CorrelateOptions, DecayOptions, DisplacementOptions, FieldsOptions,
    IntermittencyOptions, Meta, MsdOptions, PairCounting, Recording, Sink, SpeedsOptions,
    D2_RADIUS, HOT_FRACTION,
};
use softjam_analysis::table::{write, TableWriter};
use softjam_analysis::AnalysisError;
use std::path::PathBuf;

pub use softjam_analysis::analyze::frame_fields;

/// Options every subcommand takes.
#[derive(Args, Debug, Clone)]
pub struct Common {
    /// The recording.
    pub input: PathBuf,
    /// Output folder (default: next to the input, `<name>.analysis/`).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// `parquet` or `csv`.
    #[arg(long, default_value = "parquet", value_parser = ["parquet", "csv"])]
    pub format: String,
    /// Frames to use, by time (nearest recorded frame); default every frame.
    #[arg(long, value_delimiter = ',', allow_negative_numbers = true)]
    pub times: Vec<f64>,
    /// Analyse the readable part of a truncated recording (and say so in the metadata).
    #[arg(long)]
    pub allow_truncated: bool,
}

/// Tables written as files in one folder, each line reported as it is written.
struct Files {
    out: PathBuf,
    format: String,
    open: Option<(PathBuf, TableWriter)>,
}

impl Files {
    fn new(c: &Common) -> Result<Self> {
        let out = c
            .out
            .clone()
            .unwrap_or_else(|| c.input.with_extension("analysis"));
        std::fs::create_dir_all(&out)
            .with_context(|| format!("cannot create {}", out.display()))?;
        Ok(Self {
            out,
            format: c.format.clone(),
            open: None,
        })
    }

    fn path(&self, name: &str) -> PathBuf {
        self.out.join(format!("{name}.{}", self.format))
    }
}

impl Sink for Files {
    fn table(&mut self, name: &str, mut df: DataFrame, meta: &Meta) -> Result<(), AnalysisError> {
        let p = self.path(name);
        write(&mut df, &p, &self.format, meta)?;
        println!("{} ({} rows)", p.display(), df.height());
        Ok(())
    }
    fn begin(&mut self, name: &str, meta: &Meta) -> Result<(), AnalysisError> {
        let p = self.path(name);
        let w = TableWriter::create(&p, &self.format, meta)?;
        self.open = Some((p, w));
        Ok(())
    }
    fn batch(&mut self, df: &DataFrame) -> Result<(), AnalysisError> {
        match self.open.as_mut() {
            Some((_, w)) => w.write(df),
            None => Err(AnalysisError::Other("a batch before any table".into())),
        }
    }
    fn end(&mut self) -> Result<(), AnalysisError> {
        if let Some((p, w)) = self.open.take() {
            let rows = w.finish()?;
            println!("{} ({rows} rows)", p.display());
        }
        Ok(())
    }
    fn note(&mut self, line: &str) {
        println!("{line}");
    }
    fn warning(&mut self, line: &str) {
        eprintln!("{line}");
    }
}

/// Opens the recording and the output folder, and runs one analysis into them.
fn run(
    c: &Common,
    analysis: impl FnOnce(&Recording, &mut dyn Sink) -> Result<(), AnalysisError>,
) -> Result<()> {
    let rec = Recording::open(&c.input, c.allow_truncated)?;
    let mut files = Files::new(c)?;
    analysis(&rec, &mut files)?;
    Ok(())
}

/// These analyses choose their own frames: a `--times` would be dropped, so it is refused.
fn refuse_times(common: &Common, analysis: &str, instead: &str) -> Result<()> {
    if !common.times.is_empty() {
        bail!("`--times` does not apply to {analysis}: its frames are chosen by {instead}");
    }
    Ok(())
}

#[derive(Args, Debug, Clone)]
pub struct DecayArgs {
    #[command(flatten)]
    pub common: Common,
    /// Fit window start.
    #[arg(long, default_value_t = DecayOptions::default().fit_min)]
    pub fit_min: f64,
    /// Fit window end (default: the last recorded time).
    #[arg(long)]
    pub fit_max: Option<f64>,
}

pub fn decay(a: &DecayArgs) -> Result<()> {
    refuse_times(
        &a.common,
        "decay",
        "none: its rows are the diagnostics of every step",
    )?;
    let o = DecayOptions {
        fit_min: a.fit_min,
        fit_max: a.fit_max,
    };
    run(&a.common, |r, s| lib::decay(r, &o, s))
}

#[derive(Args, Debug, Clone)]
pub struct SpeedsArgs {
    #[command(flatten)]
    pub common: Common,
    /// Bin width in log10 |v|.
    #[arg(long, default_value_t = SpeedsOptions::default().width)]
    pub width: f64,
}

pub fn speeds(a: &SpeedsArgs) -> Result<()> {
    let o = SpeedsOptions {
        times: a.common.times.clone(),
        width: a.width,
    };
    run(&a.common, |r, s| lib::speeds(r, &o, s))
}

#[derive(Args, Debug, Clone)]
pub struct FieldsArgs {
    #[command(flatten)]
    pub common: Common,
    /// Fraction of particles flagged hot in the χ fields.
    #[arg(long, default_value_t = HOT_FRACTION)]
    pub fraction: f64,
    /// Neighbour radius of D².
    #[arg(long, default_value_t = D2_RADIUS)]
    pub radius: f64,
}

pub fn fields(a: &FieldsArgs) -> Result<()> {
    let o = FieldsOptions {
        times: a.common.times.clone(),
        fraction: a.fraction,
        radius: a.radius,
    };
    run(&a.common, |r, s| lib::fields(r, &o, s))
}

#[derive(Args, Debug, Clone)]
pub struct CorrelateArgs {
    #[command(flatten)]
    pub common: Common,
    /// Largest distance (must be below L/2).
    #[arg(long, default_value_t = CorrelateOptions::default().r_max)]
    pub r_max: f64,
    /// Bin width δr.
    #[arg(long, default_value_t = CorrelateOptions::default().dr)]
    pub dr: f64,
    #[arg(long, default_value_t = HOT_FRACTION)]
    pub fraction: f64,
    /// l* is where C first drops below this.
    #[arg(long, default_value_t = CorrelateOptions::default().threshold)]
    pub threshold: f64,
    #[arg(long, default_value_t = D2_RADIUS)]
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
    #[arg(long, default_value = "auto", value_parser = PossibleValuesParser::new(PairCounting::NAMES))]
    pub method: String,
}

pub fn correlate(a: &CorrelateArgs) -> Result<()> {
    let o = CorrelateOptions {
        times: a.common.times.clone(),
        r_max: a.r_max,
        dr: a.dr,
        fraction: a.fraction,
        threshold: a.threshold,
        radius: a.radius,
        fit_min: a.fit_min,
        fit_max: a.fit_max,
        method: PairCounting::parse(&a.method)?,
    };
    run(&a.common, |r, s| lib::correlate(r, &o, s))
}

#[derive(Args, Debug, Clone)]
pub struct MsdArgs {
    #[command(flatten)]
    pub common: Common,
    /// Waiting times t_w (nearest frames); default: the frames nearest each decade.
    #[arg(long, value_delimiter = ',')]
    pub waiting: Vec<f64>,
}

pub fn msd(a: &MsdArgs) -> Result<()> {
    refuse_times(&a.common, "msd", "`--waiting` (and every later frame)")?;
    let o = MsdOptions {
        waiting: a.waiting.clone(),
    };
    run(&a.common, |r, s| lib::msd(r, &o, s))
}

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
    let o = DisplacementOptions {
        from: a.from,
        to: a.to,
        sub_box: a.sub_box.clone(),
    };
    run(&a.common, |r, s| lib::displacements(r, &o, s))
}

#[derive(Args, Debug, Clone)]
pub struct IntermittencyArgs {
    #[command(flatten)]
    pub common: Common,
    /// Time of the joint histogram of log10|dV/dt| against log10 D² (nearest frame); default the last frame.
    #[arg(long)]
    pub at: Option<f64>,
    /// Bin width of the joint histogram, in decades.
    #[arg(long, default_value_t = IntermittencyOptions::default().width)]
    pub width: f64,
    #[arg(long, default_value_t = D2_RADIUS)]
    pub radius: f64,
}

pub fn intermittency(a: &IntermittencyArgs) -> Result<()> {
    refuse_times(&a.common, "intermittency", "`--at`")?;
    let o = IntermittencyOptions {
        at: a.at,
        width: a.width,
        radius: a.radius,
    };
    run(&a.common, |r, s| lib::intermittency(r, &o, s))
}

/// Every analysis the recording supports, with default parameters.
pub fn all(c: &Common) -> Result<()> {
    run(c, |r, s| lib::all(r, &c.times, s))
}
