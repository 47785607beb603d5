"""How many iterations the DPD drag's linear system needs under other preconditioners.

Builds A = ζ Σ_pairs n̂n̂ᵀ ⊗ (e_i − e_j)(e_i − e_j)ᵀ + ζ₀ I over the pairs with
r < R_i + R_j + range (the `contact` weight, ζ = 1, `dpd.range`) and a compatible right-hand
side F = Σ central pair forces (pairs in contact) from one frame of a recording, and
counts preconditioned CG iterations to a relative residual from v = 0 with scipy:
no preconditioner (what the simulator runs at ζ₀ = 0), 2×2 block Jacobi (what it runs at
ζ₀ > 0), and smoothed-aggregation algebraic multigrid (pyamg) with translations and the
rotation as near-null space, with two smoothers and with energy-minimising prolongation.
A V-cycle costs about (pre + post sweeps + 1) × operator complexity products with A, so an
AMG iteration is several CG iterations of work; the table prints that estimate.

Needs numpy, scipy, pyamg and the softjam package (`pip install pyamg` beside the package):

    python bench/dpd_preconditioners.py RECORDING.mcap T [--zeta0 0.1,0.01,0] [--tol 1e-6,1e-3]
        [--range 0,0.1,0.2] [--quick]

`--quick` leaves out the two Gauss–Seidel variants. The table also gives the solution's
v_rms and v_max (from the first preconditioner, to the tolerance) against the force's rms.
"""

import argparse
import sys
import time

import numpy as np

try:
    import pyamg
    import scipy.sparse as sp
    import scipy.sparse.linalg as sla
    from scipy.spatial import cKDTree

    import softjam
except ImportError as e:
    sys.exit(f"dpd_preconditioners.py needs numpy, scipy, pyamg and softjam: {e}")


def system(path, t, ranges):
    frame = softjam.open(path).frame(t)
    if frame.positions.shape[1] != 2:
        sys.exit("dpd_preconditioners.py: only d = 2 recordings")
    side = frame.box_side
    x, radii = frame.positions % side, frame.radii
    n = len(x)
    reach = 2 * radii.max() + max(ranges)
    pairs = cKDTree(x, boxsize=side).query_pairs(reach, output_type="ndarray")
    i, j = pairs[:, 0], pairs[:, 1]
    d = x[i] - x[j]
    d -= side * np.round(d / side)
    r = np.sqrt((d * d).sum(1))
    contact = radii[i] + radii[j]

    def incidence(keep):
        ii, jj, nh = i[keep], j[keep], d[keep] / r[keep][:, None]
        m = len(ii)
        rows = np.repeat(np.arange(m), 4)
        cols = np.stack([2 * ii, 2 * ii + 1, 2 * jj, 2 * jj + 1], 1).ravel()
        vals = np.stack([nh[:, 0], nh[:, 1], -nh[:, 0], -nh[:, 1]], 1).ravel()
        return sp.csr_matrix((vals, (rows, cols)), shape=(m, 2 * n))

    touching = r < contact
    force = incidence(touching).T @ (1.0 - r[touching] / contact[touching])
    stiffness = {}
    for rng in ranges:
        keep = r < contact + rng
        stiffness[rng] = ((incidence(keep).T @ incidence(keep)).tocsr(), 2 * keep.sum() / n)
    centred = x - x.mean(0)
    near_null = np.zeros((2 * n, 3))
    near_null[0::2, 0] = 1.0
    near_null[1::2, 1] = 1.0
    near_null[0::2, 2] = -centred[:, 1]
    near_null[1::2, 2] = centred[:, 0]
    z = 2 * touching.sum() / n
    print(f"N = {n}, contacts a particle z = {z:.2f}, t = {frame.t}, "
          f"force rms {np.sqrt((force ** 2).sum() / n):.3e}")
    return stiffness, force, near_null


def block_jacobi(a, n):
    blocks = np.zeros((n, 2, 2))
    diag = a.diagonal()
    off = a.diagonal(1)[0::2]
    blocks[:, 0, 0], blocks[:, 1, 1] = diag[0::2], diag[1::2]
    blocks[:, 0, 1] = blocks[:, 1, 0] = off
    inv = np.linalg.inv(blocks)
    return sla.LinearOperator(a.shape, matvec=lambda r: (inv @ r.reshape(n, 2, 1)).ravel())


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("recording")
    ap.add_argument("t", type=float)
    ap.add_argument("--zeta0", default="0.1,0.01,0")
    ap.add_argument("--tol", default="1e-6,1e-3")
    ap.add_argument("--range", default="0")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--max-iterations", type=int, default=20000)
    args = ap.parse_args()
    ranges = [float(r) for r in args.range.split(",")]
    stiffness, force, near_null = system(args.recording, args.t, ranges)
    n = force.shape[0] // 2
    sgs = ("gauss_seidel", {"sweep": "symmetric", "iterations": 2})
    print("| range | pairs a particle | ζ₀ | tolerance | preconditioner | iterations "
          "| products with A per iteration | v_rms | v_max | seconds |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for rng, zeta0 in [(g, float(z)) for g in ranges for z in args.zeta0.split(",")]:
        stiff, pairs = stiffness[rng]
        a = (stiff + zeta0 * sp.identity(2 * n)).tocsr()
        # AMG needs a definite matrix to build its levels; the shift is far below ζ₀'s.
        shifted = (a + 1e-10 * sp.identity(2 * n)).tocsr() if zeta0 == 0 else a
        cases = [("none", lambda: None, 1.0)]
        if zeta0 > 0:
            cases.append(("2×2 block Jacobi", lambda: block_jacobi(a, n), 1.0))
        amg = [
            ("SA-AMG, Jacobi smoother", {}, 3),
            ("SA-AMG, 2 symmetric Gauss–Seidel", {"presmoother": sgs, "postsmoother": sgs}, 9),
            (
                "SA-AMG, energy prolongation",
                {"smooth": "energy", "presmoother": sgs, "postsmoother": sgs},
                9,
            ),
        ]
        if args.quick:
            amg = amg[:1]
        for name, kw, sweeps in amg:
            def make(kw=kw, sweeps=sweeps):
                ml = pyamg.smoothed_aggregation_solver(shifted, B=near_null, max_coarse=500, **kw)
                make.work = sweeps * ml.operator_complexity()
                return ml.aspreconditioner(cycle="V")
            cases.append((name, make, None))
        for tol in [float(t) for t in args.tol.split(",")]:
            for name, make, work in cases:
                m = make()
                work = work if work is not None else make.work
                its = []
                t0 = time.time()
                v, info = sla.cg(a, force, rtol=tol, maxiter=args.max_iterations, M=m,
                                 callback=lambda xk: its.append(1))
                mark = "" if info == 0 else " (not converged)"
                speed = np.sqrt((v.reshape(-1, 2) ** 2).sum(1))
                print(f"| {rng:g} | {pairs:.2f} | {zeta0:g} | {tol:g} | {name} | {len(its)}{mark} "
                      f"| {work:.1f} | {np.sqrt((speed ** 2).mean()):.3g} | {speed.max():.3g} "
                      f"| {time.time() - t0:.1f} |", flush=True)


if __name__ == "__main__":
    main()
