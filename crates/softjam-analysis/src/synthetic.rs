//! A smooth random scalar field on the periodic box (d = 2): a sum of cosines with wave numbers
//! 2π·m/L, m in [m_min, m_min + m_span), random directions and phases. Thresholded at its top
//! 10 % it gives a χ with structure over L/m, as in an aged run, for checking and timing the
//! correlators (a χ of random values has C ≈ 0 at every r and tests little).

use softjam_core::rng::{uniform, Purpose};
use softjam_core::Vector;

pub fn smooth_field(
    pos: &[Vector<2>],
    l: f64,
    seed: u64,
    modes: u64,
    m_min: f64,
    m_span: f64,
) -> Vec<f64> {
    let waves: Vec<(f64, f64, f64)> = (0..modes)
        .map(|k| {
            let u = |j| uniform(seed, Purpose::ThermalNoise, 1, 3 * k + j);
            let ang = u(0) * std::f64::consts::TAU;
            let m = m_min + (u(1) * m_span).floor();
            let kk = std::f64::consts::TAU * m / l;
            (kk * ang.cos(), kk * ang.sin(), u(2) * std::f64::consts::TAU)
        })
        .collect();
    pos.iter()
        .map(|x| {
            waves
                .iter()
                .map(|(kx, ky, ph)| (kx * x[0] + ky * x[1] + ph).cos())
                .sum()
        })
        .collect()
}
