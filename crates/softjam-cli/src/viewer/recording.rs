//! `softjam-analyze view`: a recording in the Rerun viewer, with the analysis fields computed
//! on the fly, so a run recorded without the live mirror can still be watched.

use super::{scene, Colouring, Target};
use anyhow::{Context, Result};
use rerun::RecordingStream;
use softjam_analysis::colour::{by_log_value, by_top_fraction};
use softjam_core::{Frame, Vector};
use softjam_record::{Replay, ReplayError};
use std::path::Path;

/// What to show besides the particles.
#[derive(Clone, Copy, Debug)]
pub struct Options {
    pub colour: Colouring,
    /// D², dV_i/dt and the χ maps per frame.
    pub fields: bool,
    /// Displacement arrows between consecutive frames.
    pub arrows: bool,
    /// Show the readable prefix of a truncated recording.
    pub allow_truncated: bool,
}

/// The field entities, each a copy of the particles coloured by one field.
const FIELDS: [&str; 5] = [
    "fields/D2",
    "fields/abs_dV_dt",
    "fields/chi_v",
    "fields/chi_D2",
    "fields/chi_abs_dV_dt",
];
pub const DISPLACEMENTS: &str = "displacements";

pub fn view(input: &Path, target: &Target, o: Options) -> Result<()> {
    let r = Replay::open(input)?;
    match r.dim() {
        2 => view_dim::<2>(&r, target, o),
        _ => view_dim::<3>(&r, target, o),
    }
}

fn view_dim<const D: usize>(r: &Replay, target: &Target, o: Options) -> Result<()> {
    let rec = scene::open(target, "softjam")?;
    let h = r.header();
    scene::static_scene::<D>(&rec, h.box_side, &h.radii)?;
    if o.fields {
        for e in FIELDS {
            scene::radii::<D>(&rec, e, &h.radii)?;
        }
    }
    let (rows, cut) = r.diagnostics(o.allow_truncated)?;
    for chunk in rows.chunks(4096) {
        scene::diagnostics(&rec, chunk)?;
    }
    let mut previous: Option<Frame<D>> = None;
    let mut shown = 0usize;
    for f in r.frames::<D>()? {
        let f = match f {
            Ok(f) => f,
            Err(e @ ReplayError::Truncated { .. }) if o.allow_truncated => {
                eprintln!("softjam-analyze view: showing the readable prefix only: {e}");
                break;
            }
            Err(e) => return Err(e).context("add --allow-truncated to show the readable prefix"),
        };
        scene::frame(&rec, &f, o.colour)?;
        if o.fields {
            fields(&rec, &f)?;
        }
        if o.arrows {
            if let Some(p) = &previous {
                let u: Vec<Vector<D>> = (0..f.len())
                    .map(|i| {
                        let (a, b) = (p.unwrapped(i), f.unwrapped(i));
                        std::array::from_fn(|k| b[k] - a[k])
                    })
                    .collect();
                scene::arrows(&rec, DISPLACEMENTS, &p.positions, &u)?;
            }
            previous = Some(f);
        }
        shown += 1;
    }
    anyhow::ensure!(
        shown > 0 || o.allow_truncated,
        "{} holds no frames (topic /frames)",
        input_name(r)
    );
    if let Some(why) = cut {
        eprintln!("softjam-analyze view: diagnostics end early: {why}");
    }
    rec.flush_with_timeout(std::time::Duration::from_secs(60))?;
    eprintln!(
        "softjam-analyze view: {shown} frames and {} diagnostics rows of {}",
        rows.len(),
        input_name(r)
    );
    Ok(())
}

fn input_name(r: &Replay) -> String {
    r.path().display().to_string()
}

fn fields<const D: usize>(rec: &RecordingStream, f: &Frame<D>) -> Result<()> {
    let (s, d2, _, rate) = softjam_analysis::analyze::frame_fields(f, scene::D2_RADIUS)?;
    let abs: Vec<f64> = rate.iter().map(|x| x.abs()).collect();
    let maps = [
        by_log_value(&d2),
        by_log_value(&abs),
        by_top_fraction(&s, scene::HOT_FRACTION),
        by_top_fraction(&d2, scene::HOT_FRACTION),
        by_top_fraction(&abs, scene::HOT_FRACTION),
    ];
    for (e, c) in FIELDS.iter().zip(maps) {
        scene::points(rec, e, &f.positions, &c)?;
    }
    Ok(())
}
