//! Wire ⇄ application conversions.

use crate::{wire, WireError};
use softjam_core::{Frame, Vector};

/// [[x, y], …] → [x, y, …]
pub fn flatten<const D: usize, T: Copy>(v: &[[T; D]]) -> Vec<T> {
    v.iter().flat_map(|x| x.iter().copied()).collect()
}

/// [x, y, …] → [[x, y], …], checking the length against n particles.
pub fn unflatten<const D: usize, T: Copy + Default>(
    what: &'static str,
    v: &[T],
    n: usize,
) -> Result<Vec<[T; D]>, WireError> {
    if v.len() != n * D {
        return Err(WireError::Length {
            what,
            expected: n * D,
            found: v.len(),
        });
    }
    Ok(v.chunks_exact(D)
        .map(|c| {
            let mut a = [T::default(); D];
            a.copy_from_slice(c);
            a
        })
        .collect())
}

pub fn diagnostics_to_wire(d: &softjam_core::Diagnostics) -> wire::Diagnostics {
    wire::Diagnostics {
        step: d.step,
        t: d.t,
        dt: d.dt,
        energy: d.energy,
        v_rms: d.v_rms,
        v_max: d.v_max,
        dv_dt: d.dv_dt,
        z: d.z,
        rebuilds: d.rebuilds,
        stages: d.stages,
        rejected: d.rejected,
        error: (!d.error.is_nan()).then_some(d.error),
        rho: (!d.rho.is_nan()).then_some(d.rho),
        power: (!d.power.is_nan()).then_some(d.power),
        cg_iterations: (!d.cg_residual.is_nan()).then_some(d.cg_iterations),
        cg_residual: (!d.cg_residual.is_nan()).then_some(d.cg_residual),
    }
}

pub fn diagnostics_from_wire(w: &wire::Diagnostics) -> softjam_core::Diagnostics {
    softjam_core::Diagnostics {
        step: w.step,
        t: w.t,
        dt: w.dt,
        energy: w.energy,
        v_rms: w.v_rms,
        v_max: w.v_max,
        dv_dt: w.dv_dt,
        z: w.z,
        rebuilds: w.rebuilds,
        stages: w.stages,
        rejected: w.rejected,
        error: w.error.unwrap_or(f64::NAN),
        rho: w.rho.unwrap_or(f64::NAN),
        power: w.power.unwrap_or(f64::NAN),
        cg_iterations: w.cg_iterations.unwrap_or(0),
        cg_residual: w.cg_residual.unwrap_or(f64::NAN),
    }
}

/// A frame on the wire; `f32_velocities` halves the velocity field, `energies` is optional.
pub fn frame_to_wire<const D: usize>(
    f: &Frame<D>,
    f32_velocities: bool,
    energies: Option<&[f64]>,
) -> wire::Frame {
    let (velocities, velocities_f32) = if f32_velocities {
        (
            Vec::new(),
            f.velocities
                .iter()
                .flat_map(|v| v.iter().map(|&x| x as f32))
                .collect(),
        )
    } else {
        (flatten(&f.velocities), Vec::new())
    };
    wire::Frame {
        step: f.step,
        t: f.t,
        dim: D as u32,
        box_side: f.box_side,
        positions: flatten(&f.positions),
        images: flatten(&f.images),
        velocities,
        velocities_f32,
        energies: energies.map(<[f64]>::to_vec).unwrap_or_default(),
    }
}

/// A frame from the wire, given the radii of the header.
pub fn frame_from_wire<const D: usize>(
    w: &wire::Frame,
    radii: &[f64],
) -> Result<Frame<D>, WireError> {
    if w.dim as usize != D {
        return Err(WireError::Dimension {
            what: "frame",
            expected: D,
            found: w.dim,
        });
    }
    let n = radii.len();
    let velocities: Vec<Vector<D>> = if w.velocities_f32.is_empty() {
        unflatten("frame velocities", &w.velocities, n)?
    } else {
        let v: Vec<f64> = w.velocities_f32.iter().map(|&x| f64::from(x)).collect();
        unflatten("frame velocities (f32)", &v, n)?
    };
    check_box_side("frame", w.box_side)?;
    let positions = unflatten("frame positions", &w.positions, n)?;
    check_positions("frame", &positions)?;
    Ok(Frame {
        step: w.step,
        t: w.t,
        box_side: w.box_side,
        radii: radii.to_vec(),
        positions,
        images: unflatten("frame images", &w.images, n)?,
        velocities,
    })
}

/// A box side that the geometry can use: finite and positive.
pub fn check_box_side(what: &'static str, side: f64) -> Result<(), WireError> {
    if side.is_finite() && side > 0.0 {
        Ok(())
    } else {
        Err(WireError::Value {
            what,
            field: "box_side",
            value: side.to_string(),
            allowed: "must be finite and positive",
        })
    }
}

/// Positions that the geometry can use: every component finite.
pub fn check_positions<const D: usize>(
    what: &'static str,
    positions: &[Vector<D>],
) -> Result<(), WireError> {
    match positions.iter().flatten().find(|x| !x.is_finite()) {
        None => Ok(()),
        Some(x) => Err(WireError::Value {
            what,
            field: "positions",
            value: x.to_string(),
            allowed: "must be finite",
        }),
    }
}

pub fn checkpoint_to_wire<const D: usize>(c: &softjam_core::Checkpoint<D>) -> wire::Checkpoint {
    wire::Checkpoint {
        step: c.step,
        t: c.t,
        dim: D as u32,
        box_side: c.box_side,
        skin: c.skin,
        ids: c.ids.clone(),
        radii: c.radii.clone(),
        positions: flatten(&c.positions),
        images: flatten(&c.images),
        build_positions: flatten(&c.build_positions),
        builds: c.builds,
        has_previous: c.previous.is_some(),
        previous_t: c.previous.map_or(0.0, |p| p.0),
        previous_energy: c.previous.map_or(0.0, |p| p.1),
        forces: flatten(&c.forces),
        step_h: c.step_state.h,
        step_h_prev: c.step_state.h_prev,
        step_err_prev: c.step_state.err_prev,
        step_stages: c.step_state.stages,
        step_rejected: c.step_state.rejected,
        step_error: (!c.step_state.error.is_nan()).then_some(c.step_state.error),
        probe: flatten(&c.probe),
        probe_rho: c.step_state.probe_rho,
        probe_iterations: c.step_state.probe_iterations,
    }
}

pub fn checkpoint_from_wire<const D: usize>(
    w: &wire::Checkpoint,
) -> Result<softjam_core::Checkpoint<D>, WireError> {
    if w.dim as usize != D {
        return Err(WireError::Dimension {
            what: "checkpoint",
            expected: D,
            found: w.dim,
        });
    }
    let n = w.ids.len();
    if w.radii.len() != n {
        return Err(WireError::Length {
            what: "checkpoint radii",
            expected: n,
            found: w.radii.len(),
        });
    }
    check_box_side("checkpoint", w.box_side)?;
    Ok(softjam_core::Checkpoint {
        step: w.step,
        t: w.t,
        box_side: w.box_side,
        skin: w.skin,
        ids: w.ids.clone(),
        radii: w.radii.clone(),
        positions: unflatten("checkpoint positions", &w.positions, n)?,
        images: unflatten("checkpoint images", &w.images, n)?,
        build_positions: unflatten("checkpoint build positions", &w.build_positions, n)?,
        builds: w.builds,
        previous: w.has_previous.then_some((w.previous_t, w.previous_energy)),
        forces: if w.forces.is_empty() {
            Vec::new()
        } else {
            unflatten("checkpoint forces", &w.forces, n)?
        },
        step_state: softjam_core::StepState {
            h: w.step_h,
            h_prev: w.step_h_prev,
            err_prev: w.step_err_prev,
            stages: w.step_stages,
            rejected: w.step_rejected,
            error: w.step_error.unwrap_or(f64::NAN),
            probe_rho: w.probe_rho,
            probe_iterations: w.probe_iterations,
        },
        probe: if w.probe.is_empty() {
            Vec::new()
        } else {
            unflatten("checkpoint probe", &w.probe, n)?
        },
    })
}

pub fn tracers_to_wire<const D: usize>(s: &softjam_core::TracerSample<D>) -> wire::TracerSample {
    wire::TracerSample {
        step: s.step,
        t: s.t,
        dim: D as u32,
        box_side: s.box_side,
        radius: s.radius,
        ids: s.ids.clone(),
        positions: flatten(&s.positions),
        images: flatten(&s.images),
        velocities: flatten(&s.velocities),
    }
}

pub fn tracers_from_wire<const D: usize>(
    w: &wire::TracerSample,
) -> Result<softjam_core::TracerSample<D>, WireError> {
    if w.dim as usize != D {
        return Err(WireError::Dimension {
            what: "tracer sample",
            expected: D,
            found: w.dim,
        });
    }
    check_box_side("tracer sample", w.box_side)?;
    let n = w.ids.len();
    Ok(softjam_core::TracerSample {
        step: w.step,
        t: w.t,
        box_side: w.box_side,
        radius: w.radius,
        ids: w.ids.clone(),
        positions: unflatten("tracer positions", &w.positions, n)?,
        images: unflatten("tracer images", &w.images, n)?,
        velocities: unflatten("tracer velocities", &w.velocities, n)?,
    })
}

/// A frame as a `foxglove.PointCloud`: x, y, z (0 in d = 2) and radius as little-endian f32,
/// 16 bytes per particle, in the frame of reference "box"; timestamp = simulated time.
pub fn frame_to_point_cloud<const D: usize>(f: &Frame<D>) -> crate::foxglove::PointCloud {
    use crate::foxglove::{
        packed_element_field::NumericType, PackedElementField, Pose, Quaternion, Vector3,
    };
    let mut data = Vec::with_capacity(16 * f.len());
    for (x, r) in f.positions.iter().zip(&f.radii) {
        for k in 0..3 {
            let c = if k < D { x[k] } else { 0.0 };
            data.extend_from_slice(&(c as f32).to_le_bytes());
        }
        data.extend_from_slice(&(*r as f32).to_le_bytes());
    }
    let field = |name: &str, offset: u32| PackedElementField {
        name: name.into(),
        offset,
        r#type: NumericType::Float32 as i32,
    };
    let secs = f.t.floor();
    crate::foxglove::PointCloud {
        timestamp: Some(prost_types::Timestamp {
            seconds: secs as i64,
            nanos: ((f.t - secs) * 1e9).round().min(999_999_999.0) as i32,
        }),
        frame_id: "box".into(),
        pose: Some(Pose {
            position: Some(Vector3 {
                x: 0.0,
                y: 0.0,
                z: 0.0,
            }),
            orientation: Some(Quaternion {
                x: 0.0,
                y: 0.0,
                z: 0.0,
                w: 1.0,
            }),
        }),
        point_stride: 16,
        fields: vec![
            field("x", 0),
            field("y", 4),
            field("z", 8),
            field("radius", 12),
        ],
        data,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_round_trip_in_both_precisions() {
        let f = Frame::<3> {
            step: 7,
            t: 1.5,
            box_side: 10.0,
            radii: vec![1.0, 1.4],
            positions: vec![[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]],
            images: vec![[0, -1, 2], [3, 0, 0]],
            velocities: vec![[0.1, 0.2, 0.3], [-0.4, 0.5, 1e-3]],
        };
        let back: Frame<3> =
            frame_from_wire(&frame_to_wire(&f, false, None), &f.radii).expect("round trip");
        assert_eq!(back, f);
        let lossy: Frame<3> =
            frame_from_wire(&frame_to_wire(&f, true, None), &f.radii).expect("round trip");
        for (a, b) in lossy
            .velocities
            .iter()
            .flatten()
            .zip(f.velocities.iter().flatten())
        {
            assert!((a - b).abs() <= 1e-7 * b.abs());
        }
        let e = frame_from_wire::<2>(&frame_to_wire(&f, false, None), &f.radii)
            .expect_err("wrong dimension");
        assert!(e.to_string().contains("dimension"));
        let e = frame_from_wire::<3>(&frame_to_wire(&f, false, None), &[1.0]).expect_err("wrong n");
        assert!(e.to_string().contains("expected 3"));
    }
}
