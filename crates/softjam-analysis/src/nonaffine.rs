//! Per-particle fields of one frame: the non-affine deformation rate D², particle energies V_i
//! and their exact rates dV_i/dt.

use rayon::prelude::*;
use softjam_core::{PeriodicBox, Vector, VerletList};

/// Neighbours within `cutoff` (strict), as a full list.
pub fn neighbours_within<const D: usize>(
    pos: &[Vector<D>],
    bx: &PeriodicBox<D>,
    cutoff: f64,
) -> Result<VerletList<D>, softjam_core::NeighbourError> {
    let mut l = VerletList::new(0.0);
    l.build_with(pos, bx, cutoff, |_, _| cutoff * cutoff)?;
    Ok(l)
}

/// D²_i = Σ_j |dv_ij − K_i dr_ij|² with K_i = Y_i X_i⁻¹, X_i = Σ dr drᵀ, Y_i = Σ dv drᵀ, over
/// neighbours with |dr_ij| < cutoff (3 in MODEL.md); a sum, not a mean. NaN with fewer than d
/// neighbours or a singular X_i.
pub fn d2<const D: usize>(
    pos: &[Vector<D>],
    vel: &[Vector<D>],
    bx: &PeriodicBox<D>,
    list: &VerletList<D>,
) -> Vec<f64> {
    (0..pos.len())
        .into_par_iter()
        .map(|i| {
            let mut x = [[0.0; D]; D];
            let mut y = [[0.0; D]; D];
            let mut count = 0;
            for j in list.neighbours(i) {
                let (dr, dv) = pair(pos, vel, bx, i, j as usize);
                for a in 0..D {
                    for b in 0..D {
                        x[a][b] += dr[a] * dr[b];
                        y[a][b] += dv[a] * dr[b];
                    }
                }
                count += 1;
            }
            if count < D {
                return f64::NAN;
            }
            let Some(xi) = invert(&x) else {
                return f64::NAN;
            };
            let mut k = [[0.0; D]; D];
            for a in 0..D {
                for b in 0..D {
                    for c in 0..D {
                        k[a][b] += y[a][c] * xi[c][b];
                    }
                }
            }
            let mut s = 0.0;
            for j in list.neighbours(i) {
                let (dr, dv) = pair(pos, vel, bx, i, j as usize);
                for a in 0..D {
                    let mut r = dv[a];
                    for b in 0..D {
                        r -= k[a][b] * dr[b];
                    }
                    s += r * r;
                }
            }
            s
        })
        .collect()
}

#[inline]
fn pair<const D: usize>(
    pos: &[Vector<D>],
    vel: &[Vector<D>],
    bx: &PeriodicBox<D>,
    i: usize,
    j: usize,
) -> (Vector<D>, Vector<D>) {
    let dr = bx.delta(&pos[i], &pos[j]);
    let mut dv = [0.0; D];
    for a in 0..D {
        dv[a] = vel[i][a] - vel[j][a];
    }
    (dr, dv)
}

/// Inverse of a small symmetric positive semi-definite matrix by Gauss–Jordan with partial
/// pivoting; None when a pivot falls below 1e-12 of the largest diagonal (singular X).
pub fn invert<const D: usize>(m: &[[f64; D]; D]) -> Option<[[f64; D]; D]> {
    let scale = (0..D).map(|k| m[k][k].abs()).fold(0.0, f64::max);
    if !(scale > 0.0) || !scale.is_finite() {
        return None;
    }
    let mut a = *m;
    let mut inv = [[0.0; D]; D];
    for (k, row) in inv.iter_mut().enumerate() {
        row[k] = 1.0;
    }
    for c in 0..D {
        let p = (c..D).max_by(|&r, &s| a[r][c].abs().total_cmp(&a[s][c].abs()))?;
        if a[p][c].abs() <= 1e-12 * scale {
            return None;
        }
        a.swap(c, p);
        inv.swap(c, p);
        let d = a[c][c];
        for k in 0..D {
            a[c][k] /= d;
            inv[c][k] /= d;
        }
        for r in 0..D {
            if r != c {
                let f = a[r][c];
                for k in 0..D {
                    a[r][k] -= f * a[c][k];
                    inv[r][k] -= f * inv[c][k];
                }
            }
        }
    }
    Some(inv)
}

/// (V_i, dV_i/dt) of every particle: contact list with a small skin, then the core kernels.
pub fn energies_and_rates<const D: usize>(
    pos: &[Vector<D>],
    vel: &[Vector<D>],
    radii: &[f64],
    bx: &PeriodicBox<D>,
) -> Result<(Vec<f64>, Vec<f64>), softjam_core::NeighbourError> {
    let mut l = VerletList::new(0.05);
    l.build(pos, radii, bx)?;
    let v = softjam_core::fields::particle_energies(&softjam_core::Harmonic, pos, radii, &l, bx);
    let r = softjam_core::fields::energy_rates(&softjam_core::Harmonic, pos, vel, radii, &l, bx);
    Ok((v, r))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn inverse_of_a_known_matrix() {
        let m = [[4.0, 1.0], [1.0, 3.0]];
        let i = invert(&m).expect("regular");
        let id = [
            [
                m[0][0] * i[0][0] + m[0][1] * i[1][0],
                m[0][0] * i[0][1] + m[0][1] * i[1][1],
            ],
            [
                m[1][0] * i[0][0] + m[1][1] * i[1][0],
                m[1][0] * i[0][1] + m[1][1] * i[1][1],
            ],
        ];
        assert!(
            (id[0][0] - 1.0).abs() < 1e-15
                && id[0][1].abs() < 1e-15
                && (id[1][1] - 1.0).abs() < 1e-15
        );
        assert!(invert(&[[1.0, 2.0], [2.0, 4.0]]).is_none());
    }
}
