"""The thresholded spatial correlators of one recording, side by side in one invocation,
rounds alternated (this machine is shared and noisy; medians reported):

  cli       `softjam-analyze correlate REC --out DIR` (a process: open, read, compute, write)
  python    `softjam.analyze.correlate(softjam.open(REC))` in this process
  exact     the same with `method="exact"` (every pair counted, as freud does)
  freud     freud's `density.CorrelationFunction` on the same frames: the four correlators
            (χ_v, χ_D², χ_|dV/dt| and the speed fluctuation) computed from the per-particle
            fields that `softjam.analyze.fields` gives (not timed: freud has no D² or χ)

    python bench/python_correlate.py run.mcap [--rounds 3] [--bin DIR] [--no-freud]

It also prints the largest difference between freud's C(r) (⟨χ_i χ_j⟩ over the pairs of a bin,
turned into softjam's C = (G − p²)/(p − p²)) and softjam's exact one, so that the two are seen to
compute the same thing. Needs the softjam package, and freud-analysis for the freud route."""

import argparse
import os
import statistics
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np
import polars as pl

import softjam

R_MAX, DR = 50.0, 1.0


def via_cli(path, bin_dir):
    with tempfile.TemporaryDirectory() as out:
        s = time.perf_counter()
        subprocess.run(
            [str(Path(bin_dir) / "softjam-analyze"), "correlate", str(path), "--out", out],
            check=True, capture_output=True,
        )
        return time.perf_counter() - s


def via_python(path, method="auto"):
    s = time.perf_counter()
    tables = softjam.analyze.correlate(softjam.open(path), method=method)
    return time.perf_counter() - s, tables["correlation"]


def freud_inputs(path):
    """Per frame: time, box side, positions (float32, centred, z = 0), and the four fields."""
    rec = softjam.open(path)
    per = softjam.analyze.fields(rec)["fields"]
    out = []
    for f in rec.frames():
        rows = per.filter(pl.col("t") == f.t).sort("id")
        if rows.height == 0:
            continue
        pts = np.zeros((f.positions.shape[0], 3), dtype=np.float32)
        pts[:, : rec.dim] = f.positions - 0.5 * f.box_side
        speed = rows["speed"].to_numpy()
        values = [rows[c].to_numpy().astype(np.float64)
                  for c in ("chi_v", "chi_D2", "chi_abs_dV_dt")]
        values.append((speed - speed.mean()) / speed.std())
        out.append((f.t, f.box_side, pts, values))
    return out


def via_freud(inputs, dim):
    import freud

    cf = freud.density.CorrelationFunction(bins=int(R_MAX / DR), r_max=R_MAX)
    curves = {}
    s = time.perf_counter()
    for t, side, pts, values in inputs:
        box = freud.box.Box.square(side) if dim == 2 else freud.box.Box.cube(side)
        for k, v in enumerate(values):
            cf.compute((box, pts), values=v)
            curves[(t, k)] = np.real(np.asarray(cf.correlation)).copy()
    return time.perf_counter() - s, curves


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("recording")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--bin", default=os.environ.get(
        "SOFTJAM_BIN_DIR", str(Path.home() / ".cache/softjam-target/release")))
    ap.add_argument("--no-freud", action="store_true")
    a = ap.parse_args()
    rec = softjam.open(a.recording)
    inputs = None if a.no_freud else freud_inputs(a.recording)
    names = ["cli", "python", "exact"] + ([] if a.no_freud else ["freud"])
    times = {k: [] for k in names}
    exact_table, curves = None, None
    for r in range(a.rounds):
        for name in (names if r % 2 == 0 else names[::-1]):
            if name == "cli":
                times[name].append(via_cli(a.recording, a.bin))
            elif name == "python":
                times[name].append(via_python(a.recording)[0])
            elif name == "exact":
                t, exact_table = via_python(a.recording, "exact")
                times[name].append(t)
            else:
                t, curves = via_freud(inputs, rec.dim)
                times[name].append(t)
    med = {k: statistics.median(v) for k, v in times.items()}
    frames = exact_table["t"].n_unique()
    print(f"{a.recording}: N = {rec.header['n']}, d = {rec.dim}, {frames} frames, "
          f"r_max = {R_MAX}, dr = {DR}; median of {a.rounds} rounds")
    print(f"{'route':<8} {'s total':>9} {'s/frame':>9}")
    for k in names:
        print(f"{k:<8} {med[k]:>9.2f} {med[k] / frames:>9.2f}")
    print(f"python takes {med['python'] / med['cli']:.3f}x the command line's time")
    if curves is not None:
        print(f"freud takes {med['freud'] / med['exact']:.1f}x softjam exact's time "
              f"and {med['freud'] / med['python']:.1f}x softjam auto's (freud: the four "
              "correlations alone)")
        worst = 0.0
        for k, col in enumerate(["C_chi_v", "C_chi_D2", "C_chi_abs_dV_dt"]):
            for t, _side, _pts, values in inputs:
                p = values[k].mean()
                c_freud = (curves[(t, k)] - p * p) / (p - p * p)
                ours = exact_table.filter(pl.col("t") == t).sort("r")[col].to_numpy()
                if len(ours) != len(c_freud):
                    continue
                worst = max(worst, float(np.nanmax(np.abs(c_freud - ours))))
        print(f"largest |C_freud - C_softjam exact| over the three χ fields: {worst:.2e}")


if __name__ == "__main__":
    main()
