"""The analysis kernels of `softjam-analyze bench` with scipy, on the same kind of frame
(N uniform points at the density of φ = 0.9 in d = 2, normal random velocities):
neighbours within 3 plus the per-pair D² loop, and the χ correlation to r_max by pair counting
(cKDTree.count_neighbors on the hot and on all particles). Run beside
`softjam-analyze bench --n N --r-max R`, e.g.

    python bench/compare_python_analysis.py --n 100000 --r-max 50

Needs numpy and scipy (pip install numpy scipy)."""

import argparse
import time

import numpy as np
from scipy.spatial import cKDTree


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=100_000)
    ap.add_argument("--r-max", type=float, default=50.0)
    a = ap.parse_args()
    n = a.n
    radii = np.where(np.arange(n) < n // 2, 1.0, 1.4)
    l = np.sqrt(np.pi * np.sum(radii**2) / 0.9)
    rng = np.random.default_rng(1)
    pos = rng.random((n, 2)) * l
    vel = rng.normal(size=(n, 2))
    tree = cKDTree(pos, boxsize=l)

    t0 = time.perf_counter()
    pairs = tree.query_pairs(3.0, output_type="ndarray")
    i, j = np.concatenate([pairs[:, 0], pairs[:, 1]]), np.concatenate([pairs[:, 1], pairs[:, 0]])
    dr = pos[j] - pos[i]
    dr -= l * np.round(dr / l)
    dv = vel[j] - vel[i]
    x = np.zeros((n, 2, 2))
    y = np.zeros((n, 2, 2))
    np.add.at(x, i, dr[:, :, None] * dr[:, None, :])
    np.add.at(y, i, dv[:, :, None] * dr[:, None, :])
    k = y @ np.linalg.pinv(x)
    res = dv - np.einsum("pab,pb->pa", k[i], dr)
    d2 = np.zeros(n)
    np.add.at(d2, i, np.sum(res**2, axis=1))
    t_d2 = time.perf_counter() - t0

    hot = np.argsort(-d2, kind="stable")[: int(0.1 * n + 0.5)]
    edges = np.arange(0.0, a.r_max + 1e-9, 1.0)
    t0 = time.perf_counter()
    hot_tree = cKDTree(pos[hot], boxsize=l)
    hh = np.diff(hot_tree.count_neighbors(hot_tree, edges))
    aa = np.diff(tree.count_neighbors(tree, edges))
    p = len(hot) / n
    with np.errstate(invalid="ignore", divide="ignore"):
        c = (hh / aa - p * p) / (p - p * p)
    t_c = time.perf_counter() - t0
    print(f"scipy {__import__('scipy').__version__}, N = {n}, r_max = {a.r_max}")
    print(f"neighbours within 3 + D² (cKDTree + per-pair numpy)   {t_d2:10.4f} s")
    print(f"χ correlation (cKDTree.count_neighbors, hot and all)  {t_c:10.4f} s   C[5] = {c[5]:.4f}")


if __name__ == "__main__":
    main()
