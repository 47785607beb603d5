//! Species, volumes and the box side that follows from (N, φ, d).

pub const R_SMALL: f64 = 1.0;
pub const R_LARGE: f64 = 1.4;

/// Volume of a d-ball of radius r: πr² or 4πr³/3.
pub fn ball_volume(d: usize, r: f64) -> f64 {
    match d {
        2 => std::f64::consts::PI * r * r,
        3 => 4.0 / 3.0 * std::f64::consts::PI * r * r * r,
        _ => panic!("dimension {d} is not 2 or 3"),
    }
}

/// Radii of the bidisperse mixture: the first N/2 small (R = 1), the rest large (R = 1.4).
pub fn species_radii(n: usize) -> Vec<f64> {
    (0..n)
        .map(|i| if i < n / 2 { R_SMALL } else { R_LARGE })
        .collect()
}

/// Box side L with Σ v_d(R_i) / L^d = φ.
pub fn box_length(d: usize, radii: &[f64], phi: f64) -> f64 {
    let v: f64 = radii.iter().map(|&r| ball_volume(d, r)).sum();
    (v / phi).powf(1.0 / d as f64)
}

/// Packing fraction of the given radii in a box of side l.
pub fn packing_fraction(d: usize, radii: &[f64], l: f64) -> f64 {
    radii.iter().map(|&r| ball_volume(d, r)).sum::<f64>() / l.powi(d as i32)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn box_gives_back_phi() {
        for d in [2, 3] {
            let radii = species_radii(1000);
            let l = box_length(d, &radii, 0.9);
            assert!((packing_fraction(d, &radii, l) - 0.9).abs() < 1e-14);
        }
        // The peers' value for d = 2, N = 4, φ = 1: L² = 2π(1 + 1.96).
        let l = box_length(2, &species_radii(4), 1.0);
        assert!((l * l - 2.0 * std::f64::consts::PI * 2.96).abs() < 1e-12);
    }
}
