//! `softjam.v1.Frame` decoded straight into the application `Frame`: one pass over each packed
//! array, from the message bytes into `[f64; D]` rows, instead of prost's flat `Vec`s and a
//! second copy. Replay of frames is the analyses' inner loop. An encoding softjam never writes
//! (a repeated field not packed) goes through prost instead, so every valid message decodes.

use crate::{convert, wire, WireError};
use prost::Message;
use softjam_core::{Frame, Vector};

fn varint(b: &[u8], at: &mut usize) -> Option<u64> {
    let mut v = 0u64;
    for shift in (0..64).step_by(7) {
        let byte = *b.get(*at)?;
        *at += 1;
        // The tenth byte holds bit 63 only; more is not a varint (prost says so too).
        if shift == 63 && byte > 1 {
            return None;
        }
        v |= u64::from(byte & 0x7f) << shift;
        if byte < 0x80 {
            return Some(v);
        }
    }
    None
}

fn fixed64(b: &[u8], at: &mut usize) -> Option<u64> {
    let s = b.get(*at..*at + 8)?;
    *at += 8;
    let mut a = [0u8; 8];
    a.copy_from_slice(s);
    Some(u64::from_le_bytes(a))
}

/// Packed little-endian floats of W bytes, D per row, as f64 rows.
fn rows<const D: usize, const W: usize>(
    s: &[u8],
    value: impl Fn([u8; W]) -> f64,
) -> Option<Vec<Vector<D>>> {
    if s.len() % (W * D) != 0 {
        return None;
    }
    Some(
        s.chunks_exact(W * D)
            .map(|c| {
                std::array::from_fn(|k| {
                    let mut a = [0u8; W];
                    a.copy_from_slice(&c[W * k..W * k + W]);
                    value(a)
                })
            })
            .collect(),
    )
}

fn rows_f64<const D: usize>(s: &[u8]) -> Option<Vec<Vector<D>>> {
    rows::<D, 8>(s, f64::from_le_bytes)
}

fn rows_f32<const D: usize>(s: &[u8]) -> Option<Vec<Vector<D>>> {
    rows::<D, 4>(s, |a| f64::from(f32::from_le_bytes(a)))
}

fn rows_sint32<const D: usize>(s: &[u8], n: usize) -> Option<Vec<[i32; D]>> {
    let mut out = Vec::with_capacity(n);
    let mut at = 0;
    while at < s.len() {
        let mut row = [0i32; D];
        for r in row.iter_mut() {
            // Image counts are small: nearly always one byte.
            let v = match s.get(at) {
                Some(&b) if b < 0x80 => {
                    at += 1;
                    u32::from(b)
                }
                _ => u32::try_from(varint(s, &mut at)?).ok()?,
            };
            *r = ((v >> 1) as i32) ^ -((v & 1) as i32);
        }
        out.push(row);
    }
    Some(out)
}

struct Parts<'a> {
    step: u64,
    t: f64,
    dim: u32,
    box_side: f64,
    positions: &'a [u8],
    images: &'a [u8],
    velocities: &'a [u8],
    velocities_f32: &'a [u8],
}

/// The fields of a Frame message, or None for anything but softjam's own encoding.
fn parts(b: &[u8]) -> Option<Parts<'_>> {
    let mut p = Parts {
        step: 0,
        t: 0.0,
        dim: 0,
        box_side: 0.0,
        positions: &[],
        images: &[],
        velocities: &[],
        velocities_f32: &[],
    };
    let mut at = 0;
    // Repeated fields seen so far: a second occurrence concatenates in protobuf, which the
    // slices here cannot, so prost takes such a message.
    let mut seen = 0u32;
    while at < b.len() {
        let key = varint(b, &mut at)?;
        let (field, wire_type) = (key >> 3, key & 7);
        match (field, wire_type) {
            (1, 0) => p.step = varint(b, &mut at)?,
            (2, 1) => p.t = f64::from_bits(fixed64(b, &mut at)?),
            (3, 0) => p.dim = u32::try_from(varint(b, &mut at)?).ok()?,
            (4, 1) => p.box_side = f64::from_bits(fixed64(b, &mut at)?),
            (5..=9, 2) => {
                if seen & (1 << field) != 0 {
                    return None;
                }
                seen |= 1 << field;
                let len = usize::try_from(varint(b, &mut at)?).ok()?;
                let s = b.get(at..at.checked_add(len)?)?;
                at += len;
                // Energies are not decoded here, but a packed double field of a length prost
                // cannot read makes the message invalid: leave it to prost to say so.
                if field == 9 && len % 8 != 0 {
                    return None;
                }
                match field {
                    5 => p.positions = s,
                    6 => p.images = s,
                    7 => p.velocities = s,
                    8 => p.velocities_f32 = s,
                    _ => {}
                }
            }
            // Another wire type for a known field (e.g. unpacked): let prost handle it.
            _ => return None,
        }
    }
    Some(p)
}

/// Decodes a Frame message into the application type (N from `radii`).
pub fn frame_from_bytes<const D: usize>(
    data: &[u8],
    radii: &[f64],
) -> Result<Frame<D>, FrameError> {
    let n = radii.len();
    let fast = parts(data).and_then(|p| {
        if p.dim as usize != D {
            return Some(Err(WireError::Dimension {
                what: "frame",
                expected: D,
                found: p.dim,
            }));
        }
        // The three arrays are independent: decode them on two threads.
        let ((positions, velocities), images) = rayon::join(
            || {
                rayon::join(
                    || rows_f64::<D>(p.positions),
                    || {
                        if p.velocities_f32.is_empty() {
                            rows_f64::<D>(p.velocities)
                        } else {
                            rows_f32::<D>(p.velocities_f32)
                        }
                    },
                )
            },
            || rows_sint32::<D>(p.images, n),
        );
        let (positions, velocities, images) = (positions?, velocities?, images?);
        for (what, len) in [
            ("frame positions", positions.len()),
            ("frame images", images.len()),
            ("frame velocities", velocities.len()),
        ] {
            if len != n {
                return Some(Err(WireError::Length {
                    what,
                    expected: n * D,
                    found: len * D,
                }));
            }
        }
        if let Err(e) = convert::check_box_side("frame", p.box_side)
            .and_then(|()| convert::check_positions("frame", &positions))
        {
            return Some(Err(e));
        }
        Some(Ok(Frame {
            step: p.step,
            t: p.t,
            box_side: p.box_side,
            radii: radii.to_vec(),
            positions,
            images,
            velocities,
        }))
    });
    match fast {
        Some(r) => r.map_err(FrameError::Wire),
        None => {
            let w = wire::Frame::decode(data).map_err(FrameError::Decode)?;
            convert::frame_from_wire::<D>(&w, radii).map_err(FrameError::Wire)
        }
    }
}

/// A frame's velocities as stored: packed f64 or, for `velocity_precision = "f32"`, packed f32.
pub enum PackedVelocities<'a> {
    F64(&'a [u8]),
    F32(&'a [u8]),
}

/// A Frame message's arrays as the packed little-endian bytes they are stored in, for readers
/// that copy them straight into buffers of their own (the Python package): positions are
/// n·D f64, images n·D zigzag varints (see [`images_into`]).
pub struct PackedFrame<'a> {
    pub step: u64,
    pub t: f64,
    pub box_side: f64,
    pub positions: &'a [u8],
    pub images: &'a [u8],
    pub velocities: PackedVelocities<'a>,
}

/// The packed arrays of a Frame message of n particles in D dimensions, with the lengths, the
/// box side and the positions checked as [`frame_from_bytes`] checks them; None for an
/// encoding softjam does not write (then decode with [`frame_from_bytes`]).
pub fn packed_frame<const D: usize>(
    data: &[u8],
    n: usize,
) -> Option<Result<PackedFrame<'_>, WireError>> {
    let p = parts(data)?;
    let check = || -> Result<PackedFrame<'_>, WireError> {
        if p.dim as usize != D {
            return Err(WireError::Dimension {
                what: "frame",
                expected: D,
                found: p.dim,
            });
        }
        let len = |what, bytes: &[u8], width: usize| {
            if bytes.len() == n * D * width {
                Ok(())
            } else {
                Err(WireError::Length {
                    what,
                    expected: n * D,
                    found: bytes.len() / width,
                })
            }
        };
        len("frame positions", p.positions, 8)?;
        let velocities = if p.velocities_f32.is_empty() {
            len("frame velocities", p.velocities, 8)?;
            PackedVelocities::F64(p.velocities)
        } else {
            len("frame velocities", p.velocities_f32, 4)?;
            PackedVelocities::F32(p.velocities_f32)
        };
        convert::check_box_side("frame", p.box_side)?;
        if let Some(x) = p
            .positions
            .chunks_exact(8)
            .map(|c| f64::from_le_bytes(c.try_into().unwrap_or([0; 8])))
            .find(|x| !x.is_finite())
        {
            return Err(WireError::Value {
                what: "frame",
                field: "positions",
                value: x.to_string(),
                allowed: "must be finite",
            });
        }
        Ok(PackedFrame {
            step: p.step,
            t: p.t,
            box_side: p.box_side,
            positions: p.positions,
            images: p.images,
            velocities,
        })
    };
    Some(check())
}

/// Decodes packed zigzag-varint image counts into `out`; false unless they fill it exactly.
pub fn images_into(images: &[u8], out: &mut [i32]) -> bool {
    let mut at = 0;
    for slot in out.iter_mut() {
        let v = match images.get(at) {
            Some(&b) if b < 0x80 => {
                at += 1;
                u32::from(b)
            }
            Some(_) => match varint(images, &mut at).and_then(|v| u32::try_from(v).ok()) {
                Some(v) => v,
                None => return false,
            },
            None => return false,
        };
        *slot = ((v >> 1) as i32) ^ -((v & 1) as i32);
    }
    at == images.len()
}

/// A Frame message's time, without decoding its arrays.
pub fn frame_time(data: &[u8]) -> Result<f64, prost::DecodeError> {
    match parts(data) {
        Some(p) => Ok(p.t),
        None => wire::Frame::decode(data).map(|w| w.t),
    }
}

/// The fast reader against prost + `convert` on one message: `Ok` when both give the same
/// frame (compared as Debug text, which tells -0.0 from 0.0 and matches NaN with NaN) or both
/// an error. What the differential fuzz target (`fuzz/`) and its regression test check.
pub fn agrees_with_prost<const D: usize>(msg: &[u8], radii: &[f64]) -> Result<(), String> {
    let fast = frame_from_bytes::<D>(msg, radii).map_err(|e| e.to_string());
    let slow = wire::Frame::decode(msg)
        .map_err(|e| e.to_string())
        .and_then(|w| convert::frame_from_wire::<D>(&w, radii).map_err(|e| e.to_string()));
    match (&fast, &slow) {
        (Ok(a), Ok(b)) if format!("{a:?}") == format!("{b:?}") => Ok(()),
        (Err(_), Err(_)) => Ok(()),
        _ => Err(format!(
            "the decoders disagree: fast {fast:?}, prost {slow:?}"
        )),
    }
}

#[derive(Debug, thiserror::Error)]
pub enum FrameError {
    #[error(transparent)]
    Decode(prost::DecodeError),
    #[error(transparent)]
    Wire(WireError),
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame() -> Frame<2> {
        Frame {
            step: 7,
            t: 1.25,
            box_side: 10.0,
            radii: vec![1.0, 1.4, 1.0],
            positions: vec![[0.5, 9.9], [3.0, 4.0], [7.25, 0.0]],
            images: vec![[0, -1], [300, -70000], [-1, 2]],
            velocities: vec![[1e-3, -2e-7], [0.0, 5.0], [-1.0, 1e300]],
        }
    }

    #[test]
    fn the_fast_decoder_equals_prost_and_handles_what_prost_handles() {
        let f = frame();
        for f32_vel in [false, true] {
            let bytes = convert::frame_to_wire(&f, f32_vel, None).encode_to_vec();
            let slow = convert::frame_from_wire::<2>(
                &wire::Frame::decode(bytes.as_slice()).expect("prost"),
                &f.radii,
            )
            .expect("slow");
            assert_eq!(frame_from_bytes::<2>(&bytes, &f.radii).expect("fast"), slow);
        }
        // Unpacked repeated fields (valid protobuf softjam never writes) go through prost.
        let mut b = Vec::new();
        prost::encoding::uint64::encode(1, &7, &mut b);
        prost::encoding::uint32::encode(3, &2, &mut b);
        prost::encoding::double::encode(4, &10.0, &mut b);
        for x in [1.0f64, 2.0] {
            prost::encoding::double::encode(5, &x, &mut b);
        }
        for x in [0i32, 0] {
            prost::encoding::sint32::encode(6, &x, &mut b);
        }
        for x in [0.5f64, 0.25] {
            prost::encoding::double::encode(7, &x, &mut b);
        }
        let g = frame_from_bytes::<2>(&b, &[1.0]).expect("unpacked");
        assert_eq!((g.positions[0], g.velocities[0]), ([1.0, 2.0], [0.5, 0.25]));
        // Wrong dimension and wrong N are errors, not panics; so is garbage.
        let bytes = convert::frame_to_wire(&f, false, None).encode_to_vec();
        assert!(frame_from_bytes::<3>(&bytes, &f.radii).is_err());
        assert!(frame_from_bytes::<2>(&bytes, &[1.0]).is_err());
        assert!(frame_from_bytes::<2>(&bytes[..bytes.len() - 3], &f.radii).is_err());
        // A box side no writer produces is an error from the fast path, as from prost's.
        let mut bad = f.clone();
        bad.box_side = 0.0;
        let bytes = convert::frame_to_wire(&bad, false, None).encode_to_vec();
        let e = frame_from_bytes::<2>(&bytes, &f.radii).expect_err("box side 0");
        assert!(e.to_string().contains("box_side"), "{e}");
    }

    /// Found by the differential fuzz target: a packed field that occurs twice concatenates
    /// in protobuf; the fast reader kept the last occurrence only (it now leaves such a
    /// message to prost).
    #[test]
    fn a_repeated_field_in_two_pieces_is_read_whole() {
        let f = frame();
        let mut b = convert::frame_to_wire(&f, true, None).encode_to_vec();
        b.extend_from_slice(&[8 << 3 | 2, 0]); // field 8 (velocities_f32) again, empty
        agrees_with_prost::<2>(&b, &f.radii).expect("the same answer");
        let g = frame_from_bytes::<2>(&b, &f.radii).expect("valid protobuf");
        assert_eq!(g.velocities.len(), f.velocities.len());
    }

    /// Found by the differential fuzz target: a step whose varint has a tenth byte above 1
    /// was read (bits past 63 dropped) by the fast decoder and refused by prost.
    #[test]
    fn an_overlong_varint_is_refused_as_prost_refuses_it() {
        let f = frame();
        let mut b = Vec::new();
        b.push(0x08); // field 1 (step), varint
        b.extend_from_slice(&[0xff; 9]);
        b.push(0x7f);
        b.extend(convert::frame_to_wire(&f, false, None).encode_to_vec());
        assert!(frame_from_bytes::<2>(&b, &f.radii).is_err());
        agrees_with_prost::<2>(&b, &f.radii).expect("both refuse it");
    }
}
