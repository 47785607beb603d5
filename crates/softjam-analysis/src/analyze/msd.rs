//! `msd` (the aging MSD from waiting times t_w and its local exponent ν) and `displacements`
//! (each particle's displacement between two frames).

use super::{select_times, Job, Recording, Sink};
use crate::msd::{crossings, AgingMsd};
use crate::table::{col, frame};
use crate::{invalid, AnalysisError};
use softjam_core::{Frame, Vector};

#[derive(Debug, Clone, Default)]
pub struct MsdOptions {
    /// Waiting times t_w (nearest frames); empty: the frames nearest each decade.
    pub waiting: Vec<f64>,
}

/// Tables `msd` (per t_w and lag Δt, with the collapse variable Δt·√⟨v²⟩), `msd_nu`, and
/// `msd_crossing` (per t_w, the lag where ν falls through 1).
pub fn msd(rec: &Recording, o: &MsdOptions, sink: &mut dyn Sink) -> Result<(), AnalysisError> {
    let all = rec.select(&[], "times")?;
    let job = rec.job(
        "msd",
        all.clone(),
        &[("waiting", format!("{:?}", o.waiting))],
    )?;
    let waiting = if o.waiting.is_empty() {
        let decades: Vec<f64> = (-2..=8)
            .map(|e| 10f64.powi(e))
            .filter(|t| *t >= all[0] && *t < all[all.len() - 1])
            .collect();
        select_times(&all, &decades, "waiting")?
    } else {
        select_times(&all, &o.waiting, "waiting")?
    };
    if waiting.is_empty() || all.len() < 2 {
        return Err(AnalysisError::Other(format!(
            "too few frames for an aging MSD: {} frames",
            all.len()
        )));
    }
    match rec.dim() {
        2 => msd_dim::<2>(&job, waiting, sink),
        _ => msd_dim::<3>(&job, waiting, sink),
    }
}

fn msd_dim<const D: usize>(
    job: &Job<'_>,
    waiting: Vec<f64>,
    sink: &mut dyn Sink,
) -> Result<(), AnalysisError> {
    let mut m = AgingMsd::<D>::new(waiting);
    job.for_frames::<D>(|f| {
        m.accumulate(f);
        Ok(())
    })?;
    let (rows, nu) = m.finish();
    if rows.is_empty() {
        return Err(AnalysisError::Other(
            "no frames after the waiting times: the aging MSD is empty".into(),
        ));
    }
    job.save(
        sink,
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
    job.save(
        sink,
        "msd_nu",
        frame(vec![
            col("t_w", nu.iter().map(|r| r.t_w).collect::<Vec<_>>()),
            col("dt", nu.iter().map(|r| r.dt).collect::<Vec<_>>()),
            col("nu", nu.iter().map(|r| r.nu).collect::<Vec<_>>()),
        ])?,
    )?;
    let cross = crossings(&nu);
    job.save(
        sink,
        "msd_crossing",
        frame(vec![
            col("t_w", cross.iter().map(|r| r.t_w).collect::<Vec<_>>()),
            col(
                "nu_first",
                cross.iter().map(|r| r.nu_first).collect::<Vec<_>>(),
            ),
            col(
                "dt_first",
                cross.iter().map(|r| r.dt_first).collect::<Vec<_>>(),
            ),
            col(
                "nu_below_1_lag",
                cross.iter().map(|r| r.dt_cross).collect::<Vec<_>>(),
            ),
        ])?,
    )
}

#[derive(Debug, Clone, Default)]
pub struct DisplacementOptions {
    pub from: f64,
    pub to: f64,
    /// Keep particles whose position at `from` lies in this box: x0,y0[,z0],x1,y1[,z1];
    /// empty: all.
    pub sub_box: Vec<f64>,
}

/// Table `displacements`: id, radius, position at `from` and displacement to `to`.
pub fn displacements(
    rec: &Recording,
    o: &DisplacementOptions,
    sink: &mut dyn Sink,
) -> Result<(), AnalysisError> {
    let mut times = rec.select(&[o.from], "from")?;
    times.extend(rec.select(&[o.to], "to")?);
    times.sort_by(f64::total_cmp);
    times.dedup();
    let job = rec.job(
        "displacements",
        times,
        &[
            ("from", o.from.to_string()),
            ("to", o.to.to_string()),
            ("sub_box", format!("{:?}", o.sub_box)),
        ],
    )?;
    if job.frame_times.len() != 2 {
        return Err(AnalysisError::Other(format!(
            "`from` = {} and `to` = {} select the same frame",
            o.from, o.to
        )));
    }
    match rec.dim() {
        2 => displacements_dim::<2>(&job, o, sink),
        _ => displacements_dim::<3>(&job, o, sink),
    }
}

fn displacements_dim<const D: usize>(
    job: &Job<'_>,
    o: &DisplacementOptions,
    sink: &mut dyn Sink,
) -> Result<(), AnalysisError> {
    if !o.sub_box.is_empty() && o.sub_box.len() != 2 * D {
        return Err(invalid(
            "sub_box",
            format!("{:?}", o.sub_box),
            format!(
                "give {} numbers (lower then upper corner), got {}",
                2 * D,
                o.sub_box.len()
            ),
        ));
    }
    let mut frames: Vec<Frame<D>> = Vec::new();
    job.for_frames::<D>(|f| {
        frames.push(f.clone());
        Ok(())
    })?;
    let [f0, f1] = &frames[..] else {
        return Err(AnalysisError::Other(format!(
            "`from` = {} and `to` = {}: {} of the two frames are readable",
            o.from,
            o.to,
            frames.len()
        )));
    };
    let inside = |x: &Vector<D>| {
        o.sub_box.is_empty() || (0..D).all(|k| x[k] >= o.sub_box[k] && x[k] < o.sub_box[D + k])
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
    let h = id.len();
    let mut columns = vec![col("id", id), col("radius", radius)];
    for (k, name) in ["x", "y", "z"].iter().take(D).enumerate() {
        columns.push(col(name, std::mem::take(&mut x[k])));
    }
    for (k, name) in ["dx", "dy", "dz"].iter().take(D).enumerate() {
        columns.push(col(name, std::mem::take(&mut dx[k])));
    }
    columns.push(col("t_from", vec![f0.t; h]));
    columns.push(col("t_to", vec![f1.t; h]));
    job.save(sink, "displacements", frame(columns)?)
}
