//! Counter-based random numbers: every value is a pure function of
//! (seed, purpose, step, index), so a run is bit-identical for any number of threads and
//! any particle order. The mixer is SplitMix64's finaliser (Steele, Lea & Flood 2014) applied
//! to each counter word in turn, which passes BigCrush as a counter-based generator.

/// What a random number is for; part of the counter so that streams never overlap.
#[derive(Clone, Copy, Debug)]
#[repr(u64)]
pub enum Purpose {
    InitialPosition = 1,
    ThermalNoise = 2,
    TracerChoice = 3,
    /// The noise of a run at `temperature` > 0 (apart from the thermal-swell equilibration's).
    RunNoise = 4,
}

#[inline(always)]
fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// 64 random bits for (seed, purpose, step, index).
#[inline]
pub fn bits(seed: u64, purpose: Purpose, step: u64, index: u64) -> u64 {
    mix(mix(mix(mix(seed) ^ purpose as u64) ^ step) ^ index)
}

/// Uniform in [0, 1) with 53 random bits.
#[inline]
pub fn uniform(seed: u64, purpose: Purpose, step: u64, index: u64) -> f64 {
    (bits(seed, purpose, step, index) >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// A pair of independent standard normals (Box–Muller) for counter slot `index`.
#[inline]
pub fn normal_pair(seed: u64, purpose: Purpose, step: u64, index: u64) -> (f64, f64) {
    let u1 = 1.0 - uniform(seed, purpose, step, 2 * index); // (0, 1]
    let u2 = uniform(seed, purpose, step, 2 * index + 1);
    let r = (-2.0 * u1.ln()).sqrt();
    let (s, c) = (std::f64::consts::TAU * u2).sin_cos();
    (r * c, r * s)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn uniform_has_the_right_moments() {
        let n = 200_000;
        let xs: Vec<f64> = (0..n)
            .map(|i| uniform(7, Purpose::InitialPosition, 0, i))
            .collect();
        let mean = xs.iter().sum::<f64>() / n as f64;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n as f64;
        // Standard errors: 0.29/√n ≈ 6.5e-4 for the mean, ≈ 1.9e-4 for the variance.
        assert!((mean - 0.5).abs() < 4e-3, "mean {mean}");
        assert!((var - 1.0 / 12.0).abs() < 1.5e-3, "var {var}");
        assert!(xs.iter().all(|&x| (0.0..1.0).contains(&x)));
    }

    #[test]
    fn normals_have_unit_variance_and_streams_differ() {
        let n = 100_000u64;
        let mut s = 0.0;
        let mut s2 = 0.0;
        for i in 0..n {
            let (a, b) = normal_pair(3, Purpose::ThermalNoise, 5, i);
            s += a + b;
            s2 += a * a + b * b;
        }
        let m = s / (2 * n) as f64;
        let v = s2 / (2 * n) as f64 - m * m;
        assert!(m.abs() < 0.02 && (v - 1.0).abs() < 0.02, "mean {m} var {v}");
        assert_ne!(
            bits(1, Purpose::ThermalNoise, 0, 0),
            bits(1, Purpose::ThermalNoise, 1, 0)
        );
        assert_ne!(
            bits(1, Purpose::ThermalNoise, 0, 0),
            bits(2, Purpose::ThermalNoise, 0, 0)
        );
    }
}
