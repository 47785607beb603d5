//! What softjam logs to Rerun, shared by the live mirror and `softjam-analyze view`:
//! entity paths, timelines, the static scene, particle frames and the diagnostic series.

use super::{Colouring, Target};
use anyhow::{Context, Result};
use rerun::{RecordingStream, TimeColumn};
use softjam_analysis::colour::{by_log_speed, by_log_value, by_top_fraction, Rgba};
use softjam_analysis::nonaffine::{d2, energies_and_rates, neighbours_within};
use softjam_analysis::speeds::{log_pdf, magnitudes};
use softjam_core::{Diagnostics, Frame, PeriodicBox, Vector};

pub const PARTICLES: &str = "particles";
pub const BOX: &str = "box";
/// Simulated time as a duration (one model time unit shown as one second), and the step.
pub const TIME: &str = "t";
pub const STEP: &str = "step";
pub use softjam_analysis::analyze::{D2_RADIUS, HOT_FRACTION};

pub fn open(target: &Target, application: &'static str) -> Result<RecordingStream> {
    let b = rerun::RecordingStreamBuilder::new(application);
    Ok(match target {
        Target::Spawn => b
            .spawn()
            .context("cannot spawn a Rerun viewer (is `rerun` on PATH?)")?,
        Target::Connect(url) => b
            .connect_grpc_opts(url.clone())
            .with_context(|| format!("cannot connect to a Rerun viewer at {url}"))?,
        Target::Save(p) => b
            .save(p)
            .with_context(|| format!("cannot create {}", p.display()))?,
    })
}

fn f32s<const D: usize>(v: &[Vector<D>]) -> impl Iterator<Item = [f32; D]> + '_ {
    v.iter().map(|x| x.map(|c| c as f32))
}

/// True radii on a point entity, once and static (positions come per frame).
pub fn radii<const D: usize>(rec: &RecordingStream, entity: &str, radii: &[f64]) -> Result<()> {
    let r = radii.iter().map(|&r| r as f32);
    if D == 2 {
        rec.log_static(entity, &rerun::Points2D::update_fields().with_radii(r))?;
    } else {
        rec.log_static(entity, &rerun::Points3D::update_fields().with_radii(r))?;
    }
    Ok(())
}

/// The box outline and the particles' radii, once and static.
pub fn static_scene<const D: usize>(
    rec: &RecordingStream,
    box_side: f64,
    particle_radii: &[f64],
) -> Result<()> {
    radii::<D>(rec, PARTICLES, particle_radii)?;
    let l = box_side as f32;
    if D == 2 {
        rec.log_static(
            BOX,
            &rerun::Boxes2D::from_mins_and_sizes([(0.0, 0.0)], [(l, l)]),
        )?;
    } else {
        rec.log_static(
            BOX,
            &rerun::Boxes3D::from_mins_and_sizes([(0.0, 0.0, 0.0)], [(l, l, l)]),
        )?;
    }
    Ok(())
}

pub fn set_time(rec: &RecordingStream, t: f64, step: u64) {
    rec.set_duration_secs(TIME, t);
    rec.set_time_sequence(STEP, step as i64);
}

/// The colours of one frame's particles.
pub fn colours<const D: usize>(f: &Frame<D>, by: Colouring) -> Result<Vec<Rgba>> {
    let bx = PeriodicBox::<D>::new(f.box_side);
    Ok(match by {
        Colouring::Speed => {
            let s = magnitudes(&f.velocities);
            let mode = log_pdf(s.iter().copied(), 0.1).mode;
            by_log_speed(&s, mode)
        }
        Colouring::ChiV => by_top_fraction(&magnitudes(&f.velocities), HOT_FRACTION),
        Colouring::Energy => {
            by_log_value(&energies_and_rates(&f.positions, &f.velocities, &f.radii, &bx)?.0)
        }
        Colouring::ChiDvdt => {
            let (_, r) = energies_and_rates(&f.positions, &f.velocities, &f.radii, &bx)?;
            by_top_fraction(&r.iter().map(|x| x.abs()).collect::<Vec<_>>(), HOT_FRACTION)
        }
        Colouring::ChiD2 => {
            let list = neighbours_within(&f.positions, &bx, D2_RADIUS)?;
            by_top_fraction(&d2(&f.positions, &f.velocities, &bx, &list), HOT_FRACTION)
        }
    })
}

/// Points at `entity` with the given colours, at the time already set.
pub fn points<const D: usize>(
    rec: &RecordingStream,
    entity: &str,
    pos: &[Vector<D>],
    colours: &[Rgba],
) -> Result<()> {
    let c = colours
        .iter()
        .map(|&[r, g, b, a]| rerun::Color::from_unmultiplied_rgba(r, g, b, a));
    if D == 2 {
        let p = f32s(pos).map(|x| [x[0], x[1]]);
        rec.log(entity, &rerun::Points2D::new(p).with_colors(c))?;
    } else {
        let p = f32s(pos).map(|x| [x[0], x[1], x[2]]);
        rec.log(entity, &rerun::Points3D::new(p).with_colors(c))?;
    }
    Ok(())
}

/// Arrows from `origins` along `vectors`, at the time already set.
pub fn arrows<const D: usize>(
    rec: &RecordingStream,
    entity: &str,
    origins: &[Vector<D>],
    vectors: &[Vector<D>],
) -> Result<()> {
    if D == 2 {
        let o = f32s(origins).map(|x| [x[0], x[1]]);
        let v = f32s(vectors).map(|x| [x[0], x[1]]);
        rec.log(entity, &rerun::Arrows2D::from_vectors(v).with_origins(o))?;
    } else {
        let o = f32s(origins).map(|x| [x[0], x[1], x[2]]);
        let v = f32s(vectors).map(|x| [x[0], x[1], x[2]]);
        rec.log(entity, &rerun::Arrows3D::from_vectors(v).with_origins(o))?;
    }
    Ok(())
}

/// One frame: positions and colours on the particle entity.
pub fn frame<const D: usize>(rec: &RecordingStream, f: &Frame<D>, by: Colouring) -> Result<()> {
    let c = colours(f, by)?;
    set_time(rec, f.t, f.step);
    points(rec, PARTICLES, &f.positions, &c)
}

type Series = (&'static str, fn(&Diagnostics) -> f64);

/// The diagnostic series: each as `diagnostics/<name>` and `diagnostics/log10_<name>`.
pub const SERIES: [Series; 4] = [
    ("V", |d| d.energy),
    ("v_rms", |d| d.v_rms),
    ("v_max", |d| d.v_max),
    ("dt", |d| d.dt),
];

fn columns(rows: &[&Diagnostics]) -> [TimeColumn; 2] {
    [
        TimeColumn::new_duration_secs(TIME, rows.iter().map(|d| d.t)),
        TimeColumn::new_sequence(STEP, rows.iter().map(|d| d.step as i64)),
    ]
}

/// A batch of diagnostics rows as scalar series, sent as columns (one chunk per series).
pub fn diagnostics(rec: &RecordingStream, rows: &[Diagnostics]) -> Result<()> {
    if rows.is_empty() {
        return Ok(());
    }
    for (name, get) in SERIES {
        let all: Vec<&Diagnostics> = rows.iter().filter(|d| get(d).is_finite()).collect();
        let v = all.iter().map(|d| get(d));
        rec.send_columns(
            format!("diagnostics/{name}"),
            columns(&all),
            rerun::Scalars::new(v).columns_of_unit_batches()?,
        )?;
        // Δt is 0 on the last row: the log series leaves out what has no logarithm.
        let pos: Vec<&Diagnostics> = all.into_iter().filter(|d| get(d) > 0.0).collect();
        let v = pos.iter().map(|d| get(d).log10());
        rec.send_columns(
            format!("diagnostics/log10_{name}"),
            columns(&pos),
            rerun::Scalars::new(v).columns_of_unit_batches()?,
        )?;
    }
    Ok(())
}
