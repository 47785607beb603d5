//! `intermittency`: D² and dV_i/dt of the tracers at every recorded step, and the joint
//! histogram of log10 D² against log10 |dV_i/dt| at one frame.

use super::{frame_fields, Job, Recording, Sink, D2_RADIUS};
use crate::nonaffine::{d2, energies_and_rates, neighbours_within};
use crate::table::{col, frame};
use crate::{invalid, AnalysisError};
use softjam_core::PeriodicBox;
use softjam_record::ReplayError;

#[derive(Debug, Clone)]
pub struct IntermittencyOptions {
    /// Time of the joint histogram (nearest frame); None: the last frame.
    pub at: Option<f64>,
    /// Bin width of the joint histogram, in decades.
    pub width: f64,
    pub radius: f64,
}

impl Default for IntermittencyOptions {
    fn default() -> Self {
        Self {
            at: None,
            width: 0.2,
            radius: D2_RADIUS,
        }
    }
}

/// Tables `tracer_signals` and `joint_histogram`.
pub fn intermittency(
    rec: &Recording,
    o: &IntermittencyOptions,
    sink: &mut dyn Sink,
) -> Result<(), AnalysisError> {
    if !(o.width > 0.0) {
        return Err(invalid("width", o.width, "must be positive"));
    }
    let times = match o.at {
        Some(t) => rec.select(&[t], "at")?,
        None => rec.select(&[], "at")?,
    };
    let mut job = rec.job(
        "intermittency",
        times,
        &[
            ("at", format!("{:?}", o.at)),
            ("width", o.width.to_string()),
            ("radius", o.radius.to_string()),
        ],
    )?;
    if o.at.is_none() {
        let last = *job.frame_times.last().unwrap_or(&0.0);
        job.frame_times = vec![last];
    }
    if rec.replay.header().tracer_ids.is_empty() {
        return Err(rec
            .replay
            .missing("/tracers", " (record them with [record.tracers] count > 0)")
            .into());
    }
    match rec.dim() {
        2 => intermittency_dim::<2>(&job, o, sink),
        _ => intermittency_dim::<3>(&job, o, sink),
    }
}

fn intermittency_dim<const D: usize>(
    job: &Job<'_>,
    o: &IntermittencyOptions,
    sink: &mut dyn Sink,
) -> Result<(), AnalysisError> {
    let rec = job.rec;
    let h = rec.replay.header();
    let tracers = &h.tracer_ids;
    let bx = PeriodicBox::<D>::new(h.box_side);
    let (mut t, mut id, mut dd, mut rr) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let mut samples = 0;
    for s in rec.replay.tracer_samples::<D>()? {
        let s = match s {
            Ok(s) => s,
            Err(ReplayError::Truncated { .. }) if rec.allow_truncated => break,
            Err(e) => return Err(e.into()),
        };
        samples += 1;
        let list = neighbours_within(&s.positions, &bx, o.radius)?;
        let d = d2(&s.positions, &s.velocities, &bx, &list);
        let radii: Vec<f64> = s
            .ids
            .iter()
            .map(|&i| {
                h.radii.get(i as usize).copied().ok_or_else(|| {
                    AnalysisError::Other(format!(
                        "the tracer sample at t = {} names particle {i}, but the recording has {} (a corrupt message)",
                        s.t,
                        h.radii.len()
                    ))
                })
            })
            .collect::<Result<_, _>>()?;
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
        return Err(rec
            .replay
            .missing("/tracers", " (the tracer windows held no step)")
            .into());
    }
    job.save(
        sink,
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
    job.for_frames::<D>(|f| {
        at = f.t;
        let (_, d, _, r) = frame_fields(f, o.radius)?;
        for (x, y) in d.iter().zip(&r) {
            if *x > 0.0 && y.abs() > 0.0 && x.is_finite() && y.is_finite() {
                *hist
                    .entry((
                        (x.log10() / o.width).floor() as i64,
                        (y.abs().log10() / o.width).floor() as i64,
                    ))
                    .or_default() += 1;
            } else {
                skipped += 1;
            }
        }
        Ok(())
    })?;
    let (keys, counts): (Vec<(i64, i64)>, Vec<u64>) = hist.into_iter().unzip();
    let w = o.width;
    let n = keys.len();
    job.save(
        sink,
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
    )
}
