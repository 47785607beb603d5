//! The analyses as a library: each takes an open [`Recording`] and typed options and hands its
//! tables, with their provenance, to a [`Sink`]. The command line (`softjam-analyze`) writes
//! them to files ([`crate::table::FileSink`]); [`Tables`] keeps them in memory, for callers
//! such as the Python package. Defaults live here once; the front ends read them from here.

mod decay;
mod fields;
mod intermittency;
mod msd;

pub use decay::{decay, speeds, DecayOptions, SpeedsOptions};
pub use fields::{correlate, fields, CorrelateOptions, FieldsOptions, PairCounting};
pub use intermittency::{intermittency, IntermittencyOptions};
pub use msd::{displacements, msd, DisplacementOptions, MsdOptions};

use crate::nonaffine::{d2, energies_and_rates, neighbours_within};
use crate::speeds::magnitudes;
use crate::{invalid, AnalysisError};
use polars::prelude::DataFrame;
use softjam_core::{Frame, PeriodicBox};
use softjam_record::{Replay, ReplayError};
use std::path::Path;
use std::sync::OnceLock;

/// Neighbour radius of D² (MODEL.md: D² over the neighbours within 3 small radii).
pub const D2_RADIUS: f64 = 3.0;
/// Fraction of particles flagged hot in the χ fields.
pub const HOT_FRACTION: f64 = 0.1;

/// The analyses by name, as the command line and the pipelines spell them (and `all`, which
/// runs each that the recording supports).
pub const NAMES: [&str; 7] = [
    "decay",
    "speeds",
    "fields",
    "correlate",
    "msd",
    "intermittency",
    "displacements",
];

/// Provenance of a table: (key, value) pairs, written into Parquet's key-value metadata.
pub type Meta = Vec<(String, String)>;

/// Where an analysis puts its tables and the lines it has for the user.
pub trait Sink {
    /// A whole table.
    fn table(&mut self, name: &str, df: DataFrame, meta: &Meta) -> Result<(), AnalysisError>;
    /// The start of a table that comes in batches (one frame's rows each).
    fn begin(&mut self, name: &str, meta: &Meta) -> Result<(), AnalysisError>;
    /// One batch of the table begun last.
    fn batch(&mut self, df: &DataFrame) -> Result<(), AnalysisError>;
    /// The end of the table begun last.
    fn end(&mut self) -> Result<(), AnalysisError>;
    /// A line for the user: a fit, a choice made for them, a note on the input.
    fn note(&mut self, line: &str);
    /// A line about the input that the user should not miss (the CLI prints it to stderr).
    fn warning(&mut self, line: &str) {
        self.note(line);
    }
}

/// A table kept in memory, with its provenance.
#[derive(Debug, Clone)]
pub struct Table {
    pub name: String,
    pub frame: DataFrame,
    pub meta: Meta,
}

/// A [`Sink`] that keeps every table in memory (batched tables stacked), in the order written.
#[derive(Debug, Default)]
pub struct Tables {
    pub tables: Vec<Table>,
    pub notes: Vec<String>,
}

impl Tables {
    /// Runs one analysis into a new `Tables`.
    pub fn of(
        analysis: impl FnOnce(&mut dyn Sink) -> Result<(), AnalysisError>,
    ) -> Result<Self, AnalysisError> {
        let mut t = Self::default();
        analysis(&mut t)?;
        Ok(t)
    }

    pub fn get(&self, name: &str) -> Option<&Table> {
        self.tables.iter().find(|t| t.name == name)
    }
}

impl Sink for Tables {
    fn table(&mut self, name: &str, df: DataFrame, meta: &Meta) -> Result<(), AnalysisError> {
        self.tables.push(Table {
            name: name.to_string(),
            frame: df,
            meta: meta.clone(),
        });
        Ok(())
    }
    fn begin(&mut self, name: &str, meta: &Meta) -> Result<(), AnalysisError> {
        self.tables.push(Table {
            name: name.to_string(),
            frame: DataFrame::empty(),
            meta: meta.clone(),
        });
        Ok(())
    }
    fn batch(&mut self, df: &DataFrame) -> Result<(), AnalysisError> {
        let last = self
            .tables
            .last_mut()
            .ok_or_else(|| AnalysisError::Other("a batch before any table".into()))?;
        if last.frame.width() == 0 {
            last.frame = df.clone();
        } else {
            last.frame.vstack_mut(df)?;
        }
        Ok(())
    }
    fn end(&mut self) -> Result<(), AnalysisError> {
        if let Some(t) = self.tables.last_mut() {
            t.frame.align_chunks_par();
        }
        Ok(())
    }
    fn note(&mut self, line: &str) {
        self.notes.push(line.to_string());
    }
}

/// A recording opened for analysis: its replay and, from one pass over its messages made when
/// first needed, the times of its readable frames, whether it is cut short, and a hash of its
/// messages. A cut file is analysed only when asked to be.
pub struct Recording {
    replay: Replay,
    allow_truncated: bool,
    scan: OnceLock<Scan>,
}

struct Scan {
    frame_times: Vec<f64>,
    /// Why the readable part ends early, if it does.
    cut: Option<String>,
    messages: String,
    /// The latest log time of any readable message, in simulated time.
    t_last: f64,
}

impl Recording {
    /// Opens `path`. A file that was not finished (no summary at its end: a killed run, a full
    /// disk) is read through at once, and one that is cut short is an error unless
    /// `allow_truncated`; then its readable part is analysed (and the tables say so in their
    /// metadata). A finished file is read only when an analysis needs it.
    pub fn open(path: &Path, allow_truncated: bool) -> Result<Self, AnalysisError> {
        Self::from_replay(Replay::open(path)?, allow_truncated)
    }

    pub fn from_replay(replay: Replay, allow_truncated: bool) -> Result<Self, AnalysisError> {
        let r = Self {
            replay,
            allow_truncated,
            scan: OnceLock::new(),
        };
        if !r.replay.is_finished() {
            r.scan()?;
        }
        Ok(r)
    }

    /// The one pass: frame times (read without decoding the arrays), where the file is cut,
    /// and BLAKE3 of every readable message (topic, log_time, sequence, data) in file order.
    /// The tables name their input by that hash rather than by the file's bytes, whose chunk
    /// boundaries follow wall-clock flushes, so a rerun elsewhere gives byte-identical tables.
    fn scan(&self) -> Result<&Scan, AnalysisError> {
        if self.scan.get().is_none() {
            let mut h = blake3::Hasher::new();
            let mut frame_times = Vec::new();
            let mut cut = None;
            let mut t_last = f64::NEG_INFINITY;
            for s in self.replay.samples()? {
                match s {
                    Ok(s) => {
                        t_last = t_last.max(s.log_time as f64 * 1e-9);
                        h.update(s.topic.as_bytes());
                        h.update(&s.log_time.to_le_bytes());
                        h.update(&s.sequence.to_le_bytes());
                        h.update(&(s.data.len() as u64).to_le_bytes());
                        h.update(&s.data);
                        if s.topic == softjam_record::topics::FRAMES {
                            frame_times.push(
                                softjam_schema::fast_frame::frame_time(&s.data).map_err(|e| {
                                    AnalysisError::Other(format!(
                                        "{}: a /frames message at log_time {} does not decode: {e}",
                                        self.replay.path().display(),
                                        s.log_time
                                    ))
                                })?,
                            );
                        }
                    }
                    Err(e @ ReplayError::Truncated { .. }) => {
                        cut = Some(e.to_string());
                        break;
                    }
                    Err(e) => return Err(e.into()),
                }
            }
            if let Some(why) = &cut {
                if !self.allow_truncated {
                    return Err(AnalysisError::Other(format!(
                        "{why}\nanalyse the readable part with --allow-truncated, or repair the file with `softjam-sim recover`"
                    )));
                }
            }
            let _ = self.scan.set(Scan {
                frame_times,
                cut,
                messages: h.finalize().to_hex().to_string(),
                t_last,
            });
        }
        self.scan
            .get()
            .ok_or_else(|| AnalysisError::Other("the recording's scan was not kept".into()))
    }

    pub fn replay(&self) -> &Replay {
        &self.replay
    }

    /// Times of the readable frames, in file order.
    pub fn frame_times(&self) -> Result<&[f64], AnalysisError> {
        Ok(&self.scan()?.frame_times)
    }

    /// The latest simulated time the readable part reaches (of any message).
    pub fn t_last(&self) -> Result<f64, AnalysisError> {
        Ok(self.scan()?.t_last)
    }

    /// True when the file was not finished or is cut short (this reads it through once).
    pub fn truncated(&self) -> Result<bool, AnalysisError> {
        Ok(!self.replay.is_finished() || self.scan()?.cut.is_some())
    }

    pub fn allow_truncated(&self) -> bool {
        self.allow_truncated
    }

    pub fn dim(&self) -> usize {
        self.replay.dim()
    }

    pub fn box_side(&self) -> f64 {
        self.replay.header().box_side
    }

    /// One analysis' view: the frames it uses and its tables' metadata.
    fn job(
        &self,
        analysis: &str,
        frame_times: Vec<f64>,
        params: &[(&str, String)],
    ) -> Result<Job<'_>, AnalysisError> {
        let mut meta = vec![
            ("softjam_version".to_string(), crate::VERSION.to_string()),
            ("analysis".to_string(), analysis.to_string()),
            (
                "input".to_string(),
                self.replay
                    .path()
                    .file_name()
                    .map_or_else(String::new, |f| f.to_string_lossy().into_owned()),
            ),
            (
                "input_messages_blake3".to_string(),
                self.scan()?.messages.clone(),
            ),
            ("input_truncated".to_string(), self.truncated()?.to_string()),
            ("frame_times".to_string(), format!("{frame_times:?}")),
            // The box, so plots need not guess it from the coordinates.
            ("box_side".to_string(), self.box_side().to_string()),
            ("dim".to_string(), self.dim().to_string()),
        ];
        meta.extend(
            params
                .iter()
                .map(|(k, v)| (format!("param.{k}"), v.clone())),
        );
        Ok(Job {
            rec: self,
            meta,
            frame_times,
        })
    }

    /// The recorded frames nearest the asked times (all frames when none are asked); a time
    /// outside the recording is an error naming the option `field`.
    fn select(&self, asked: &[f64], field: &'static str) -> Result<Vec<f64>, AnalysisError> {
        select_times(self.frame_times()?, asked, field)
    }
}

/// One analysis' frames and metadata.
struct Job<'a> {
    rec: &'a Recording,
    meta: Meta,
    frame_times: Vec<f64>,
}

impl Job<'_> {
    fn save(&self, sink: &mut dyn Sink, name: &str, df: DataFrame) -> Result<(), AnalysisError> {
        sink.table(name, df, &self.meta)
    }

    /// The selected frames in time order, one at a time.
    fn for_frames<const D: usize>(
        &self,
        mut f: impl FnMut(&Frame<D>) -> Result<(), AnalysisError>,
    ) -> Result<(), AnalysisError> {
        let mut seen = 0;
        for fr in self.rec.replay.frames::<D>()? {
            let fr = match fr {
                Ok(x) => x,
                Err(ReplayError::Truncated { .. }) if self.rec.allow_truncated => break,
                Err(e) => return Err(e.into()),
            };
            if self.frame_times.contains(&fr.t) {
                f(&fr)?;
                seen += 1;
            }
        }
        if seen == 0 {
            return Err(AnalysisError::Other(format!(
                "{} has no frames at the selected times",
                self.rec.replay.path().display()
            )));
        }
        Ok(())
    }
}

/// Nearest recorded frame for each asked time; a time outside the recording is an error.
fn select_times(
    recorded: &[f64],
    asked: &[f64],
    field: &'static str,
) -> Result<Vec<f64>, AnalysisError> {
    if recorded.is_empty() {
        return Err(AnalysisError::Other(
            "the recording holds no frames (its [frames] schedule was empty)".into(),
        ));
    }
    if asked.is_empty() {
        return Ok(recorded.to_vec());
    }
    let (lo, hi) = (recorded[0], recorded[recorded.len() - 1]);
    let mut out = Vec::new();
    for &t in asked {
        if !(t >= lo * 0.999 - 1e-12 && t <= hi * 1.001 + 1e-12) {
            return Err(invalid(field, t, format!("frames span t = {lo} .. {hi}")));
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

fn check_fraction(f: f64) -> Result<(), AnalysisError> {
    if !(f > 0.0 && f < 1.0) {
        return Err(invalid("fraction", f, "must be in (0, 1)"));
    }
    Ok(())
}

/// Per-particle fields of one frame: (speed, D², V_i, dV_i/dt).
pub fn frame_fields<const D: usize>(
    f: &Frame<D>,
    radius: f64,
) -> Result<(Vec<f64>, Vec<f64>, Vec<f64>, Vec<f64>), AnalysisError> {
    let bx = PeriodicBox::<D>::new(f.box_side);
    let list = neighbours_within(&f.positions, &bx, radius)?;
    let d = d2(&f.positions, &f.velocities, &bx, &list);
    let (v, r) = energies_and_rates(&f.positions, &f.velocities, &f.radii, &bx)?;
    Ok((magnitudes(&f.velocities), d, v, r))
}

/// Every analysis the recording supports, with default parameters, on the frames at `times`
/// (all frames when empty) where an analysis takes frames by time; msd and intermittency
/// choose their own.
pub fn all(rec: &Recording, times: &[f64], sink: &mut dyn Sink) -> Result<(), AnalysisError> {
    let t_last = rec.t_last()?;
    // The power law starts at t ≈ 10; a shorter recording is fitted over its last decade.
    let fit_min = if t_last > 100.0 { 10.0 } else { t_last / 10.0 };
    decay(
        rec,
        &DecayOptions {
            fit_min,
            ..DecayOptions::default()
        },
        sink,
    )?;
    speeds(
        rec,
        &SpeedsOptions {
            times: times.to_vec(),
            ..SpeedsOptions::default()
        },
        sink,
    )?;
    fields(
        rec,
        &FieldsOptions {
            times: times.to_vec(),
            ..FieldsOptions::default()
        },
        sink,
    )?;
    correlate(
        rec,
        &CorrelateOptions {
            times: times.to_vec(),
            r_max: 50f64.min(0.45 * rec.box_side()).floor(),
            ..CorrelateOptions::default()
        },
        sink,
    )?;
    if !times.is_empty() {
        sink.note("msd, intermittency: `--times` does not apply, they choose their own frames");
    }
    msd(rec, &MsdOptions::default(), sink)?;
    if rec.replay.header().tracer_ids.is_empty() {
        sink.note("intermittency: skipped, the recording has no tracer stream");
    } else {
        intermittency(rec, &IntermittencyOptions::default(), sink)?;
    }
    Ok(())
}
