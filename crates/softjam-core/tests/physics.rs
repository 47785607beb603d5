//! The kernels checked as physics: forces are −∇V, Newton's third law, neighbour lists agree
//! with brute force, dV_i/dt agrees with the finite difference of V_i.

use softjam_core::fields::{energy_brute_force, energy_rates, force_pass, particle_energies};
use softjam_core::neighbour::brute_force;
use softjam_core::rng::{uniform, Purpose};
use softjam_core::{box_length, species_radii, Harmonic, PeriodicBox, Vector, VerletList};

fn random_config<const D: usize>(
    n: usize,
    phi: f64,
    seed: u64,
) -> (Vec<Vector<D>>, Vec<f64>, PeriodicBox<D>) {
    let radii = species_radii(n);
    let bx = PeriodicBox::<D>::new(box_length(D, &radii, phi));
    let pos = (0..n)
        .map(|i| {
            let mut x = [0.0; D];
            for k in 0..D {
                x[k] = uniform(seed, Purpose::InitialPosition, 0, (i * D + k) as u64) * bx.side();
            }
            x
        })
        .collect();
    (pos, radii, bx)
}

/// `f` on a pool of `threads` workers.
fn with_threads<T: Send>(threads: usize, f: impl FnOnce() -> T + Send) -> T {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .expect("pool")
        .install(f)
}

/// [`random_config`] re-sorted in cell order, as the simulator keeps its particles.
fn cell_ordered_config<const D: usize>(
    n: usize,
    phi: f64,
    seed: u64,
) -> (Vec<Vector<D>>, Vec<f64>, PeriodicBox<D>) {
    let (pos, radii, bx) = random_config::<D>(n, phi, seed);
    let cutoff = VerletList::<D>::contact_cutoff(&radii, 0.3);
    let order = softjam_core::neighbour::cell_order(&pos, &bx, cutoff);
    let pos = order.iter().map(|&o| pos[o as usize]).collect();
    let radii = order.iter().map(|&o| radii[o as usize]).collect();
    (pos, radii, bx)
}

fn list<const D: usize>(
    pos: &[Vector<D>],
    radii: &[f64],
    bx: &PeriodicBox<D>,
    skin: f64,
) -> VerletList<D> {
    let mut l = VerletList::new(skin);
    l.build(pos, radii, bx).expect("box is large enough");
    l
}

fn force_is_minus_gradient<const D: usize>(n: usize, phi: f64) {
    let (pos, radii, bx) = random_config::<D>(n, phi, 11);
    let l = list(&pos, &radii, &bx, 0.3);
    let mut f = vec![[0.0; D]; n];
    let sums = force_pass(
        &Harmonic,
        &pos,
        &radii,
        &l,
        &bx,
        &mut f,
        &mut Default::default(),
    );
    let e0 = energy_brute_force(&Harmonic, &pos, &radii, &bx);
    assert!(
        (sums.energy - e0).abs() <= 1e-12 * e0,
        "energy {} vs brute force {}",
        sums.energy,
        e0
    );
    assert!(
        sums.contacts > n as u64,
        "configuration should overlap, got {} contacts",
        sums.contacts
    );
    let h = 1e-6;
    let mut worst: f64 = 0.0;
    for i in (0..n).step_by(7) {
        for k in 0..D {
            let mut p = pos.clone();
            p[i][k] = pos[i][k] + h;
            let ep = energy_brute_force(&Harmonic, &p, &radii, &bx);
            p[i][k] = pos[i][k] - h;
            let em = energy_brute_force(&Harmonic, &p, &radii, &bx);
            let fd = -(ep - em) / (2.0 * h);
            worst = worst.max((fd - f[i][k]).abs());
        }
    }
    assert!(worst < 1e-6, "largest |F + dV/dx| = {worst}");
    for k in 0..D {
        let total: f64 = f.iter().map(|x| x[k]).sum();
        assert!(total.abs() < 1e-10, "ΣF_{k} = {total}");
    }
}

#[test]
fn force_is_minus_gradient_2d() {
    force_is_minus_gradient::<2>(200, 1.0);
}

#[test]
fn force_is_minus_gradient_3d() {
    force_is_minus_gradient::<3>(200, 0.8);
}

fn sorted_rows<const D: usize>(l: &VerletList<D>) -> Vec<Vec<u32>> {
    (0..l.len())
        .map(|i| {
            let mut r: Vec<u32> = l.neighbours(i).collect();
            r.sort_unstable();
            r
        })
        .collect()
}

fn list_matches_brute_force<const D: usize>(n: usize, phi: f64, skin: f64) {
    let (pos, radii, bx) = random_config::<D>(n, phi, 5);
    let l = list(&pos, &radii, &bx, skin);
    let bf = brute_force(&pos, &bx, |i, j| (radii[i] + radii[j] + skin).powi(2));
    assert_eq!(sorted_rows(&l), bf);
    assert!(l.pairs() > 0);
    // Particles already in cell order (as the simulator keeps them) take the build's path
    // without a sort; it must find the same pairs.
    let cutoff = VerletList::<D>::contact_cutoff(&radii, skin);
    let order = softjam_core::neighbour::cell_order(&pos, &bx, cutoff);
    let pos: Vec<Vector<D>> = order.iter().map(|&o| pos[o as usize]).collect();
    let radii: Vec<f64> = order.iter().map(|&o| radii[o as usize]).collect();
    let l = list(&pos, &radii, &bx, skin);
    let bf = brute_force(&pos, &bx, |i, j| (radii[i] + radii[j] + skin).powi(2));
    assert_eq!(sorted_rows(&l), bf);
    let pairs: usize = (0..l.len()).map(|i| l.neighbours(i).count()).sum();
    assert_eq!(
        pairs,
        l.pairs(),
        "each pair once in each of its two particles' rows"
    );
}

#[test]
fn neighbour_list_is_brute_force_2d() {
    list_matches_brute_force::<2>(3000, 0.9, 0.3);
}

#[test]
fn neighbour_list_is_brute_force_3d() {
    list_matches_brute_force::<3>(3000, 0.7, 0.3);
}

/// Boxes only a little wider than twice the cutoff (2 cells per side) take the all-pairs path.
#[test]
fn neighbour_list_is_brute_force_in_small_boxes() {
    let cutoff = 2.8 + 0.3;
    for n in [16usize, 24] {
        // 2D: L = 2.1 × cutoff; choose φ accordingly.
        let radii = species_radii(n);
        let l2 = 2.1 * cutoff;
        let phi2 = softjam_core::geometry::packing_fraction(2, &radii, l2);
        list_matches_brute_force::<2>(n, phi2, 0.3);
        let l3 = 2.05 * cutoff;
        let phi3 = softjam_core::geometry::packing_fraction(3, &radii, l3);
        list_matches_brute_force::<3>(n, phi3, 0.3);
    }
    // Three cells per side: the smallest box where the cell stencil is used.
    let radii = species_radii(40);
    let phi = softjam_core::geometry::packing_fraction(2, &radii, 3.05 * cutoff);
    list_matches_brute_force::<2>(40, phi, 0.3);
}

#[test]
fn too_small_a_box_is_a_clear_error() {
    let radii = species_radii(4);
    let bx = PeriodicBox::<2>::new(5.0);
    let pos = vec![[0.5, 0.5], [1.5, 2.5], [3.0, 1.0], [4.0, 4.0]];
    let mut l = VerletList::new(0.3);
    let err = l.build(&pos, &radii, &bx).expect_err("L = 5 < 2 × 3.1");
    assert!(err.to_string().contains("box side L = 5.0000"), "{err}");
}

#[test]
fn particle_energies_sum_to_total() {
    let (pos, radii, bx) = random_config::<2>(500, 0.95, 2);
    let l = list(&pos, &radii, &bx, 0.3);
    let vi = particle_energies(&Harmonic, &pos, &radii, &l, &bx);
    let e = energy_brute_force(&Harmonic, &pos, &radii, &bx);
    assert!((vi.iter().sum::<f64>() - e).abs() < 1e-12 * e);
}

/// dV_i/dt from one frame equals (V_i(x + h v) − V_i(x − h v)) / 2h for any velocity field.
fn energy_rate_is_finite_difference<const D: usize>(phi: f64) {
    let n = 400;
    let (pos, radii, bx) = random_config::<D>(n, phi, 9);
    let vel: Vec<Vector<D>> = (0..n)
        .map(|i| {
            let mut v = [0.0; D];
            for k in 0..D {
                v[k] = uniform(4, Purpose::InitialPosition, 1, (i * D + k) as u64) - 0.5;
            }
            v
        })
        .collect();
    let l = list(&pos, &radii, &bx, 0.5);
    let rates = energy_rates(&Harmonic, &pos, &vel, &radii, &l, &bx);
    let h = 1e-6;
    let shifted = |s: f64| -> Vec<f64> {
        let p: Vec<Vector<D>> = pos
            .iter()
            .zip(&vel)
            .map(|(x, v)| {
                let mut y = *x;
                for k in 0..D {
                    y[k] += s * v[k];
                }
                bx.wrap(&y).0
            })
            .collect();
        particle_energies(&Harmonic, &p, &radii, &l, &bx)
    };
    let (ep, em) = (shifted(h), shifted(-h));
    for i in 0..n {
        let fd = (ep[i] - em[i]) / (2.0 * h);
        assert!(
            (fd - rates[i]).abs() < 1e-6,
            "particle {i}: {fd} vs {}",
            rates[i]
        );
    }
}

#[test]
fn energy_rate_is_finite_difference_2d() {
    energy_rate_is_finite_difference::<2>(0.95);
}

#[test]
fn energy_rate_is_finite_difference_3d() {
    energy_rate_is_finite_difference::<3>(0.75);
}

#[test]
fn radius_queries_are_brute_force() {
    let (pos, _, bx) = random_config::<2>(2000, 0.9, 3);
    let q = softjam_core::neighbour::RadiusQuery::new(&pos, &bx, 3.0).expect("wide box");
    let bf = brute_force(&pos, &bx, |_, _| 9.0);
    for i in (0..2000).step_by(37) {
        let mut got = Vec::new();
        q.around(i, &mut got);
        got.sort_unstable();
        assert_eq!(got, bf[i]);
    }
    let (pos, _, bx) = random_config::<3>(300, 0.7, 3);
    let q = softjam_core::neighbour::RadiusQuery::new(&pos, &bx, 3.0).expect("wide box");
    let bf = brute_force(&pos, &bx, |_, _| 9.0);
    for i in (0..300).step_by(7) {
        let mut got = Vec::new();
        q.around(i, &mut got);
        got.sort_unstable();
        assert_eq!(got, bf[i]);
    }
}

/// The tiles of one phase of the force pass run in parallel and add each pair's force to both
/// of its particles: no particle may be written by two tiles of one phase, and every holder
/// must be in exactly one tile. Box sizes from 3 to 12 cells a side (odd and even counts, one
/// band and several), and the tiles do not depend on the thread count.
fn tiles_of_a_phase_write_disjoint_particles<const D: usize>(sizes: &[usize], phi: f64) {
    for &n in sizes {
        let (pos, radii, bx) = cell_ordered_config::<D>(n, phi, 17);
        let l = list(&pos, &radii, &bx, 0.3);
        let tiles = l.tiles();
        assert!(
            tiles.count() > 1,
            "n = {n}: a cell-ordered list has several tiles"
        );
        let mut holder_seen = vec![0u32; n];
        for p in 0..softjam_core::tiles::PHASES {
            let mut writer = vec![usize::MAX; n];
            for t in tiles.phase(p) {
                for &(lo, hi) in tiles.ranges(t) {
                    for i in lo as usize..hi as usize {
                        holder_seen[i] += 1;
                        for j in
                            std::iter::once(i as u32).chain(l.half_neighbours(i).iter().copied())
                        {
                            let w = &mut writer[j as usize];
                            assert!(
                                *w == usize::MAX || *w == t,
                                "n = {n}, phase {p}: particle {j} written by tiles {} and {t}",
                                *w
                            );
                            *w = t;
                        }
                    }
                }
            }
        }
        assert!(
            holder_seen.iter().all(|&c| c == 1),
            "n = {n}: holders in one tile each"
        );
        let other = with_threads(3, || list(&pos, &radii, &bx, 0.3));
        assert_eq!(other.tiles(), tiles);
    }
}

#[test]
fn tiles_of_a_phase_write_disjoint_particles_2d() {
    // 3, 4, 5, 7 and 12 cells a side at φ = 0.9 with the cutoff 1.7.
    tiles_of_a_phase_write_disjoint_particles::<2>(&[24, 40, 64, 120, 360], 0.9);
}

#[test]
fn tiles_of_a_phase_write_disjoint_particles_3d() {
    tiles_of_a_phase_write_disjoint_particles::<3>(&[110, 240, 500, 1300, 4096], 0.7);
}

/// The force pass skips the minimum image in the components of a block of pairs that cannot
/// cross a face of the box before the next build. After moves of up to a skin (the most the
/// rebuild criterion allows one particle), many across the faces of a small box, its forces and
/// sums are those of the pass that takes the image everywhere, bit for bit.
fn image_shortcut_is_exact<const D: usize>(n: usize, phi: f64) {
    let (pos, radii, bx) = cell_ordered_config::<D>(n, phi, 5);
    let l = list(&pos, &radii, &bx, 0.3);
    let mut crossed = 0;
    for round in 0..4u64 {
        // Random directions, lengths just under the skin.
        let moved: Vec<Vector<D>> = pos
            .iter()
            .enumerate()
            .map(|(i, x)| {
                let mut step = [0.0; D];
                for k in 0..D {
                    step[k] = uniform(round, Purpose::ThermalNoise, i as u64, k as u64) - 0.5;
                }
                let norm = softjam_core::dot(&step, &step).sqrt().max(1e-12);
                let mut y = *x;
                for k in 0..D {
                    let (w, c) = bx.wrap1(x[k] + 0.2999 * step[k] / norm);
                    y[k] = w;
                    crossed += usize::from(c != 0);
                }
                y
            })
            .collect();
        let mut fast = vec![[0.0; D]; n];
        let mut reference = vec![[0.0; D]; n];
        let a = force_pass(
            &Harmonic,
            &moved,
            &radii,
            &l,
            &bx,
            &mut fast,
            &mut Default::default(),
        );
        let mut full = softjam_core::fields::PairScratch::with_full_image();
        let b = force_pass(
            &Harmonic,
            &moved,
            &radii,
            &l,
            &bx,
            &mut reference,
            &mut full,
        );
        assert_eq!(a, b);
        assert!(fast
            .iter()
            .zip(&reference)
            .all(|(x, y)| x.map(f64::to_bits) == y.map(f64::to_bits)));
    }
    assert!(crossed > 10, "the moves should cross the faces of the box");
}

#[test]
fn image_shortcut_is_exact_2d() {
    image_shortcut_is_exact::<2>(3000, 0.9);
}

#[test]
fn image_shortcut_is_exact_3d() {
    image_shortcut_is_exact::<3>(3000, 0.7);
}

/// The cell order (a counting sort done piece by piece in parallel) is a permutation, sorted
/// by cell and stable, and the same for any number of threads.
#[test]
fn cell_order_does_not_depend_on_the_thread_count() {
    let (pos, radii, bx) = random_config::<2>(50_000, 0.9, 3);
    let cutoff = VerletList::<2>::contact_cutoff(&radii, 0.3);
    let order = |threads: usize| {
        with_threads(threads, || {
            softjam_core::neighbour::cell_order(&pos, &bx, cutoff)
        })
    };
    let one = order(1);
    let mut seen = vec![false; pos.len()];
    for &i in &one {
        assert!(!std::mem::replace(&mut seen[i as usize], true));
    }
    // Sorted by cell: rebuilding the order of the sorted positions changes nothing.
    let sorted: Vec<Vector<2>> = one.iter().map(|&o| pos[o as usize]).collect();
    let again = softjam_core::neighbour::cell_order(&sorted, &bx, cutoff);
    assert!(again.iter().enumerate().all(|(k, &o)| o as usize == k));
    assert_eq!(one, order(3));
    assert_eq!(one, order(8));
}

/// The simulator's build from its cell sort (the cells taken from the sort, 1/D_ij worked out
/// with the rows) is the plain build pair for pair, its 1/D_ij are those of the radii, and a
/// force pass over it gives the forces and sums of a list that carries no 1/D_ij (built with a
/// cutoff function, the pass then works them out itself) bit for bit.
fn build_from_the_cell_sort_is_the_plain_build<const D: usize>(n: usize, phi: f64) {
    let (pos, radii, bx) = random_config::<D>(n, phi, 11);
    let skin = 0.3;
    let cutoff = VerletList::<D>::contact_cutoff(&radii, skin);
    let sort = softjam_core::neighbour::cell_sort(&pos, &bx, cutoff);
    assert_eq!(
        sort.order,
        softjam_core::neighbour::cell_order(&pos, &bx, cutoff)
    );
    let pos: Vec<Vector<D>> = sort.order.iter().map(|&o| pos[o as usize]).collect();
    let radii: Vec<f64> = sort.order.iter().map(|&o| radii[o as usize]).collect();
    let mut from_sort = VerletList::<D>::new(skin);
    from_sort
        .build_sorted(&pos, &radii, &bx, &sort)
        .expect("box");
    let plain = list(&pos, &radii, &bx, skin);
    assert_eq!(from_sort.pair_firsts(), plain.pair_firsts());
    assert_eq!(from_sort.pair_seconds(), plain.pair_seconds());
    assert_eq!(from_sort.inverse_diameters(), plain.inverse_diameters());
    assert_eq!(plain.inverse_diameters().len(), plain.half_pairs());
    for (k, (&i, &j)) in plain
        .pair_firsts()
        .iter()
        .zip(plain.pair_seconds())
        .enumerate()
    {
        let want = 1.0 / (radii[i as usize] + radii[j as usize]);
        assert_eq!(plain.inverse_diameters()[k].to_bits(), want.to_bits());
    }
    // A sort for another cutoff is not used: the list is still the plain one.
    let other = softjam_core::neighbour::cell_sort(&pos, &bx, 1.5 * cutoff);
    let mut ignored = VerletList::<D>::new(skin);
    ignored
        .build_sorted(&pos, &radii, &bx, &other)
        .expect("box");
    assert_eq!(ignored.pair_seconds(), plain.pair_seconds());
    let mut by_fn = VerletList::<D>::new(skin);
    let r = &radii;
    by_fn
        .build_with(&pos, &bx, cutoff, |i, j| (r[i] + r[j] + skin).powi(2))
        .expect("box");
    assert!(by_fn.inverse_diameters().is_empty());
    assert_eq!(by_fn.pair_seconds(), plain.pair_seconds());
    let forces = |l: &VerletList<D>| {
        let mut f = vec![[0.0; D]; n];
        let mut scratch = softjam_core::fields::PairScratch::default();
        let sums = force_pass(&Harmonic, &pos, &radii, l, &bx, &mut f, &mut scratch);
        (f, sums)
    };
    let (f_list, s_list) = forces(&from_sort);
    let (f_fn, s_fn) = forces(&by_fn);
    assert!(s_list.contacts > 0);
    assert_eq!(s_list, s_fn);
    assert!(f_list
        .iter()
        .flatten()
        .zip(f_fn.iter().flatten())
        .all(|(a, b)| a.to_bits() == b.to_bits()));
}

#[test]
fn build_from_the_cell_sort_is_the_plain_build_2d() {
    build_from_the_cell_sort_is_the_plain_build::<2>(20_000, 0.9);
}

#[test]
fn build_from_the_cell_sort_is_the_plain_build_3d() {
    build_from_the_cell_sort_is_the_plain_build::<3>(8_000, 0.7);
}

/// K·w as the force pass forms it (the power iteration of the stabilized integrator): the
/// contact stiffness matrix K = Σ_contacts (2/D²)(e_i − e_j)(e_i − e_j)ᵀ ⊗ r̂r̂ᵀ applied to w,
/// against the sum over every pair in contact by brute force; the same bits on 1 and 3
/// threads; and zero for a uniform translation (K is a Laplacian: moving every particle
/// alike stretches no contact).
fn contact_stiffness_times_vector<const D: usize>(n: usize, phi: f64) {
    use softjam_core::fields::{pair_terms_with_stiffness, take_probe, PairScratch, CHUNK};
    let (pos, radii, bx) = cell_ordered_config::<D>(n, phi, 5);
    let l = list(&pos, &radii, &bx, 0.3);
    let w: Vec<Vector<D>> = (0..n)
        .map(|i| {
            std::array::from_fn(|a| {
                uniform(9, Purpose::InitialPosition, 1, (i * D + a) as u64) - 0.5
            })
        })
        .collect();
    let kernel = |w: &[Vector<D>]| {
        let mut scratch = PairScratch::<D>::default();
        pair_terms_with_stiffness(
            &Harmonic,
            &pos,
            &radii,
            &l,
            &bx,
            &mut scratch,
            Some(w),
            false,
        );
        let mut out = w.to_vec();
        for (c, chunk) in out.chunks_mut(CHUNK).enumerate() {
            take_probe(&scratch, c, chunk, 1.0);
        }
        out
    };
    let mut reference = vec![[0.0; D]; n];
    for i in 0..n {
        for j in i + 1..n {
            let d = bx.delta(&pos[i], &pos[j]);
            let r2 = softjam_core::dot(&d, &d);
            let dij = radii[i] + radii[j];
            if r2 < dij * dij {
                let proj: f64 = (0..D).map(|a| d[a] * (w[i][a] - w[j][a])).sum();
                for a in 0..D {
                    let y = 2.0 / (dij * dij) * proj / r2 * d[a];
                    reference[i][a] += y;
                    reference[j][a] -= y;
                }
            }
        }
    }
    let one = with_threads(1, || kernel(&w));
    let three = with_threads(3, || kernel(&w));
    let scale = reference
        .iter()
        .flatten()
        .fold(0.0f64, |m, x| m.max(x.abs()));
    assert!(
        scale > 0.1,
        "a dense packing has contacts: max |K·w| {scale}"
    );
    for i in 0..n {
        for a in 0..D {
            assert_eq!(
                one[i][a].to_bits(),
                three[i][a].to_bits(),
                "threads, particle {i}"
            );
            assert!(
                (one[i][a] - reference[i][a]).abs() <= 1e-12 * scale,
                "particle {i}: {} vs brute force {}",
                one[i][a],
                reference[i][a]
            );
        }
    }
    let shift = kernel(&vec![[0.25; D]; n]);
    let most = shift.iter().flatten().fold(0.0f64, |m, x| m.max(x.abs()));
    assert!(most < 1e-12, "a translation: max |K·w| {most}");
}

#[test]
fn contact_stiffness_times_vector_2d() {
    contact_stiffness_times_vector::<2>(1500, 0.9);
}

#[test]
fn contact_stiffness_times_vector_3d() {
    contact_stiffness_times_vector::<3>(1500, 0.7);
}

/// The Euler move keeps the unwrapped trajectory: after steps that stay inside, cross a face
/// either way, or jump several box sides, the wrapped position is in [0, L) and position plus
/// images times L is the start plus the steps; the displacement it returns is the squared
/// minimum-image distance from the build position.
#[test]
fn euler_move_wraps_counts_crossings_and_measures_from_the_build() {
    use softjam_core::fields::euler_move;
    let bx = PeriodicBox::<3>::new(5.0);
    let start = [4.9, 0.05, 2.5];
    let (mut x, mut im, mut unwrapped) = (start, [0i32; 3], start);
    let steps = [
        [0.05, 0.01, 0.0],
        [0.3, -0.1, 0.2],
        [-0.6, 0.2, -0.1],
        [11.0, -7.3, 0.4],
        [-1e-17, 0.0, -0.3],
        [0.0, 0.0, 0.0],
    ];
    for step in steps {
        let d2 = euler_move(&bx, &mut x, &mut im, &step, &start);
        let back = bx.unwrap(&x, &im);
        for a in 0..3 {
            unwrapped[a] += step[a];
            assert!((0.0..5.0).contains(&x[a]), "{x:?}");
            assert!(
                (back[a] - unwrapped[a]).abs() < 1e-12,
                "{back:?} vs {unwrapped:?}"
            );
        }
        let d = bx.delta(&x, &start);
        assert_eq!(d2, d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
    }
    assert_eq!(im, [3, -2, 0]);
}
