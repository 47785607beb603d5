//! Analyses against known answers.

use softjam_analysis::correlate::{correlation_length, pair_histogram, threshold_correlation};
use softjam_analysis::msd::AgingMsd;
use softjam_analysis::nonaffine::{d2, energies_and_rates, neighbours_within};
use softjam_analysis::threshold::threshold;
use softjam_core::rng::{normal_pair, uniform, Purpose};
use softjam_core::{box_length, species_radii, Frame, PeriodicBox, Vector};

fn points(n: usize, l: f64, seed: u64) -> Vec<Vector<2>> {
    (0..n)
        .map(|i| {
            [
                uniform(seed, Purpose::InitialPosition, 0, 2 * i as u64) * l,
                uniform(seed, Purpose::InitialPosition, 0, 2 * i as u64 + 1) * l,
            ]
        })
        .collect()
}

fn random_vel(n: usize, seed: u64) -> Vec<Vector<2>> {
    (0..n)
        .map(|i| {
            let (a, b) = normal_pair(seed, Purpose::ThermalNoise, 0, i as u64);
            [a, b]
        })
        .collect()
}

fn affine(x: &Vector<2>) -> Vector<2> {
    [0.3 * x[0] - 0.7 * x[1], 0.2 * x[0] + 0.1 * x[1]]
}

fn interior(x: &Vector<2>, l: f64) -> bool {
    x.iter().all(|&c| c > 3.5 && c < l - 3.5)
}

#[test]
fn affine_field_has_no_nonaffine_part_and_d2_scales_quadratically() {
    let n = 100_000;
    let radii = species_radii(n);
    let l = box_length(2, &radii, 0.9);
    let bx = PeriodicBox::<2>::new(l);
    let pos = points(n, l, 1);
    let list = neighbours_within(&pos, &bx, 3.0).expect("list");
    let aff: Vec<Vector<2>> = pos.iter().map(affine).collect();
    let d = d2(&pos, &aff, &bx, &list);
    let inner: Vec<usize> = (0..n)
        .filter(|&i| interior(&pos[i], l) && !d[i].is_nan())
        .collect();
    assert!(inner.len() > n / 2);
    for &i in &inner {
        // Zero to rounding: relative to Σ_j |dv_ij|², the scale of D² for any field.
        let scale: f64 = list
            .neighbours(i)
            .map(|j| {
                let (a, b) = (aff[i], aff[j as usize]);
                (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)
            })
            .sum();
        assert!(
            d[i] < 1e-15 * scale,
            "D² = {} for an affine field at particle {i} (scale {scale})",
            d[i]
        );
    }
    let v = random_vel(n, 2);
    let v3: Vec<Vector<2>> = v.iter().map(|a| [3.0 * a[0], 3.0 * a[1]]).collect();
    let plus: Vec<Vector<2>> = v
        .iter()
        .zip(&aff)
        .map(|(a, b)| [a[0] + b[0], a[1] + b[1]])
        .collect();
    let (d1, d9, dp) = (
        d2(&pos, &v, &bx, &list),
        d2(&pos, &v3, &bx, &list),
        d2(&pos, &plus, &bx, &list),
    );
    let mut nan = 0;
    for i in 0..n {
        if d1[i].is_nan() {
            nan += 1;
            assert!(d9[i].is_nan());
            continue;
        }
        assert!(
            (d9[i] - 9.0 * d1[i]).abs() <= 1e-9 * d9[i] + 1e-12,
            "{i}: {} vs 9 × {}",
            d9[i],
            d1[i]
        );
        if interior(&pos[i], l) {
            assert!(
                (dp[i] - d1[i]).abs() <= 1e-8 * d1[i] + 1e-12,
                "{i}: {} vs {}",
                dp[i],
                d1[i]
            );
        }
    }
    // Particles with fewer than d neighbours within 3 get NaN.
    assert!(nan > 0 && nan < n / 10, "{nan} NaN");
    for i in 0..n {
        if list.neighbours(i).count() < 2 {
            assert!(d1[i].is_nan());
        }
    }
}

#[test]
fn random_threshold_field_is_uncorrelated() {
    let n = 50_000;
    let l = 500.0;
    let bx = PeriodicBox::<2>::new(l);
    let pos = points(n, l, 3);
    let q: Vec<f64> = (0..n)
        .map(|i| uniform(9, Purpose::TracerChoice, 0, i as u64))
        .collect();
    let chi = threshold(&q, 0.1);
    let (all, _) = pair_histogram(&pos, &bx, 40.0, 2.0, None);
    let c = threshold_correlation(&pos, &chi, &bx, 40.0, 2.0, &all);
    for (k, ck) in c.iter().enumerate().skip(2) {
        // Pairs per bin ≥ ~2π·5·2·0.2·5e4 ≈ 6e5, so |C| ≲ 3 σ ≈ 0.02.
        assert!(ck.abs() < 0.03, "C[{k}] = {ck}");
    }
}

/// Hot particles inside a disc of radius R: G(r) = A(r)/L² with A the overlap area of two
/// discs of radius R at distance r, p = πR²/L².
#[test]
fn a_hot_disc_gives_the_overlap_area_formula() {
    let n = 40_000;
    let l = 400.0;
    let bx = PeriodicBox::<2>::new(l);
    let pos = points(n, l, 5);
    let r0 = 60.0;
    let centre = [200.0, 200.0];
    let chi: Vec<u8> = pos
        .iter()
        .map(|x| u8::from((x[0] - centre[0]).powi(2) + (x[1] - centre[1]).powi(2) < r0 * r0))
        .collect();
    let p = chi.iter().map(|&c| c as f64).sum::<f64>() / n as f64;
    let (dr, rmax) = (5.0, 100.0);
    let (all, _) = pair_histogram(&pos, &bx, rmax, dr, None);
    let c = threshold_correlation(&pos, &chi, &bx, rmax, dr, &all);
    let overlap = |r: f64| {
        if r >= 2.0 * r0 {
            0.0
        } else {
            2.0 * r0 * r0 * (r / (2.0 * r0)).acos() - 0.5 * r * (4.0 * r0 * r0 - r * r).sqrt()
        }
    };
    let disc = std::f64::consts::PI * r0 * r0;
    for (k, ck) in c.iter().enumerate() {
        let r = (k as f64 + 0.5) * dr;
        // Given the realised hot count, the density inside the disc is p N / (π R²), so
        // G = p² (L² / πR²) Ā / πR², with Ā the overlap area averaged over the bin (weight r).
        let sub: Vec<f64> = (0..50)
            .map(|s| (k as f64 + (s as f64 + 0.5) / 50.0) * dr)
            .collect();
        let a_bar = sub.iter().map(|&x| overlap(x) * x).sum::<f64>() / sub.iter().sum::<f64>();
        let g = p * p * (l * l / disc) * a_bar / disc;
        let expect = (g - p * p) / (p - p * p);
        assert!(
            (ck - expect).abs() < 0.02,
            "r = {r}: C = {ck}, formula {expect}"
        );
    }
    let ls = correlation_length(&c, dr, 0.05);
    assert!(ls > 60.0 && ls < 120.0, "l* = {ls}");
}

fn frame_at(t: f64, pos: Vec<Vector<2>>, l: f64) -> Frame<2> {
    let bx = PeriodicBox::<2>::new(l);
    let (wrapped, images): (Vec<_>, Vec<_>) = pos.iter().map(|x| bx.wrap(x)).unzip();
    let n = pos.len();
    Frame {
        step: 0,
        t,
        box_side: l,
        radii: vec![1.0; n],
        positions: wrapped,
        images,
        velocities: vec![[1.0, 0.0]; n],
    }
}

#[test]
fn ballistic_motion_has_nu_two_and_a_random_walk_nu_one() {
    let (n, l) = (2000, 50.0);
    let x0 = points(n, l, 7);
    let v = random_vel(n, 8);
    let times = [1.0, 2.0, 5.0, 10.0, 20.0, 50.0, 100.0];
    let mut m = AgingMsd::<2>::new(vec![1.0, 5.0]);
    for &t in &times {
        m.accumulate(&frame_at(
            t,
            x0.iter()
                .zip(&v)
                .map(|(x, u)| [x[0] + u[0] * t, x[1] + u[1] * t])
                .collect(),
            l,
        ));
    }
    assert!(m.missing().is_empty());
    let (_, nu) = m.finish();
    assert!(!nu.is_empty());
    // MSD(Δt) = ⟨|v|²⟩ Δt²: ν = 2 between any two lags.
    for r in &nu {
        assert!((r.nu - 2.0).abs() < 1e-9, "{r:?}");
    }
    // A random walk: independent unit-variance steps every unit of time.
    let mut m = AgingMsd::<2>::new(vec![10.0]);
    let mut x = x0.clone();
    for step in 1..=1000u64 {
        for (i, xi) in x.iter_mut().enumerate() {
            let (a, b) = normal_pair(11, Purpose::ThermalNoise, step, i as u64);
            xi[0] += a;
            xi[1] += b;
        }
        if [10, 20, 50, 100, 200, 500, 1000].contains(&step) {
            m.accumulate(&frame_at(step as f64, x.clone(), l));
        }
    }
    let (rows, nu) = m.finish();
    for r in &rows {
        assert!((r.msd / (2.0 * r.dt) - 1.0).abs() < 0.1, "{r:?}");
    }
    for r in &nu {
        assert!((r.nu - 1.0).abs() < 0.1, "{r:?}");
    }
}

#[test]
fn energy_rates_equal_the_finite_difference_of_particle_energies() {
    let n = 2000;
    let radii = species_radii(n);
    let l = box_length(2, &radii, 0.95);
    let bx = PeriodicBox::<2>::new(l);
    let pos = points(n, l, 12);
    let v = random_vel(n, 13);
    let h = 1e-6;
    let moved = |s: f64| -> Vec<Vector<2>> {
        pos.iter()
            .zip(&v)
            .map(|(x, u)| bx.wrap(&[x[0] + s * u[0], x[1] + s * u[1]]).0)
            .collect()
    };
    let (_, rate) = energies_and_rates(&pos, &v, &radii, &bx).expect("fields");
    let (ep, _) = energies_and_rates(&moved(h), &v, &radii, &bx).expect("fields");
    let (em, _) = energies_and_rates(&moved(-h), &v, &radii, &bx).expect("fields");
    for i in 0..n {
        let fd = (ep[i] - em[i]) / (2.0 * h);
        assert!((fd - rate[i]).abs() < 1e-6, "{i}: {fd} vs {}", rate[i]);
    }
}

#[test]
fn pair_histogram_is_brute_force() {
    for (n, l, rmax) in [
        (3000usize, 100.0, 30.0),
        (500, 100.0, 45.0),
        (40, 20.0, 9.0),
    ] {
        let bx = PeriodicBox::<2>::new(l);
        let pos = points(n, l, 21);
        let w: Vec<f64> = (0..n).map(|i| i as f64 * 0.01).collect();
        let (c, s) = pair_histogram(&pos, &bx, rmax, 1.5, Some(&w));
        let bins = (rmax / 1.5f64).ceil() as usize;
        let (mut bc, mut bs) = (vec![0u64; bins], vec![0.0; bins]);
        for i in 0..n {
            for j in 0..n {
                let d = bx.delta(&pos[i], &pos[j]);
                let r = (d[0] * d[0] + d[1] * d[1]).sqrt();
                if i != j && r < rmax {
                    let k = ((r / 1.5) as usize).min(bins - 1);
                    bc[k] += 1;
                    bs[k] += w[i] * w[j];
                }
            }
        }
        assert_eq!(c, bc, "n = {n}");
        for k in 0..bins {
            assert!((s[k] - bs[k]).abs() <= 1e-9 * bs[k].abs().max(1.0));
        }
    }
}

#[test]
fn the_fft_grid_gives_the_exact_correlations_within_1e_3() {
    use softjam_analysis::correlate::{correlations, Method};
    // A smooth random field of wavelengths L/5 .. L/2 (65..160) thresholded at its top 10 %, on uniform
    // points at the density of φ = 0.9: C(r) decays over tens of units, as in aged runs.
    let n = 100_000;
    let l = (n as f64 / 0.19).sqrt();
    let pos = points(n, l, 5);
    let f = softjam_analysis::synthetic::smooth_field(&pos, l, 9, 12, 2.0, 4.0);
    let chis = vec![
        threshold(&f, 0.1),
        threshold(&f.iter().map(|v| -v).collect::<Vec<_>>(), 0.2),
    ];
    let bx = PeriodicBox::<2>::new(l);
    let exact = correlations(&pos, &bx, 50.0, 1.0, &chis, &f, Method::Exact);
    let hybrid = correlations(
        &pos,
        &bx,
        50.0,
        1.0,
        &chis,
        &f,
        Method::Hybrid {
            split: 20.0,
            cell: 1.0,
        },
    );
    let worst = |e: &[f64], h: &[f64]| (0..50).map(|k| (e[k] - h[k]).abs()).fold(0.0, f64::max);
    for (e, h) in exact
        .chi
        .iter()
        .chain([&exact.value])
        .zip(hybrid.chi.iter().chain([&hybrid.value]))
    {
        assert!(e[15] > 0.1, "the field is correlated at r = 15: {}", e[15]);
        for k in 0..20 {
            // Below the split both count exactly (sums in another order: 1e-12).
            assert!((e[k] - h[k]).abs() < 1e-12, "bin {k}: {} vs {}", e[k], h[k]);
        }
    }
    for (e, h) in exact.chi.iter().zip(&hybrid.chi) {
        let w = worst(e, h);
        eprintln!("χ: largest |ΔC| = {w:.2e}");
        assert!(w < 1e-3, "χ: largest |ΔC| = {w}");
    }
    // The value correlation's grid pairs carry products δq_i δq_j of either sign: its grid
    // error is noise: 2e-3 at N = 10⁵, 0.8e-3 at N = 10⁶ (`softjam-analyze bench --exact`).
    let w = worst(&exact.value, &hybrid.value);
    eprintln!("value: largest |ΔC| = {w:.2e}");
    assert!(w < 4e-3, "value: largest |ΔC| = {w}");
    // And it agrees with the one-field functions.
    let (all, _) = pair_histogram(&pos, &bx, 50.0, 1.0, None);
    assert_eq!(exact.pairs, all);
    assert_eq!(
        exact.chi[0],
        threshold_correlation(&pos, &chis[0], &bx, 50.0, 1.0, &all)
    );
}

#[test]
fn auto_counts_exactly_where_the_grid_is_too_coarse_and_stays_within_1e_3_beyond() {
    use softjam_analysis::correlate::{correlations, Method};
    let density: f64 = 0.19;
    // N = 10⁵ to r_max = 50 (7.5×10⁷ pairs): exact, so C_speed has no grid error at all.
    let l = (1e5 / density).sqrt();
    assert_eq!(Method::auto(2, 100_000, l * l, 50.0), Method::Exact);
    assert_eq!(Method::auto(3, 1_000_000, 1e7, 50.0), Method::Exact);
    // N = 3×10⁵: hybrid on cells of 0.4·√3, and every correlator within 10⁻³ of exact.
    let n = 300_000;
    let l = (n as f64 / density).sqrt();
    let auto = Method::auto(2, n, l * l, 50.0);
    let Method::Hybrid { cell, .. } = auto else {
        panic!("N = 3e5 to r_max = 50 should use the grid: {auto:?}");
    };
    assert!((cell - 0.4 * 3f64.sqrt()).abs() < 1e-12);
    let pos = points(n, l, 8);
    let f = softjam_analysis::synthetic::smooth_field(&pos, l, 4, 16, 10.0, 40.0);
    let chis = vec![threshold(&f, 0.1)];
    let bx = PeriodicBox::<2>::new(l);
    let exact = correlations(&pos, &bx, 50.0, 1.0, &chis, &f, Method::Exact);
    let got = correlations(&pos, &bx, 50.0, 1.0, &chis, &f, auto);
    for (e, h, what) in [
        (&exact.chi[0], &got.chi[0], "χ"),
        (&exact.value, &got.value, "value"),
    ] {
        let w = (0..50).map(|k| (e[k] - h[k]).abs()).fold(0.0, f64::max);
        eprintln!("{what}: largest |ΔC| = {w:.2e}");
        assert!(w < 1e-3, "{what}: largest |ΔC| = {w}");
    }
}
