#!/usr/bin/env python3
"""A notebook-style walk through the quickstart's recording with the `softjam` package:
v_rms(t) with its fitted power law, and a map of D² at one frame.

    bash scripts/quickstart                      # makes results/quickstart/
    python examples/python/notebook.py [run.mcap] [--out figures/]

Each cell below is what you would type in Jupyter.
"""
import argparse
import glob
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import polars as pl  # noqa: E402

import softjam  # noqa: E402

ap = argparse.ArgumentParser()
ap.add_argument("recording", nargs="?", help="default: the quickstart's recording")
ap.add_argument("--out", default=".", help="folder for the two PNGs")
args = ap.parse_args()
path = args.recording or sorted(glob.glob("results/quickstart/runs/*.mcap"))[0]
out = Path(args.out)
out.mkdir(parents=True, exist_ok=True)

# %% Open the recording: header, frame times, diagnostics.
rec = softjam.open(path)
print(rec)
print("config:", {k: rec.header["config"][k] for k in ("dim", "n", "phi", "seed")})
diag = rec.diagnostics()

# %% The decay and its power law, as `softjam-analyze decay` computes them.
fits = softjam.analyze.decay(rec)["decay_fits"]
alpha = fits.filter(pl.col("quantity") == "v_rms")["alpha"][0]
print(f"v_rms ~ t^-{alpha:.3f}")
fig, ax = plt.subplots(figsize=(4.5, 3.5))
ax.loglog(diag["t"], diag["v_rms"], lw=1, label="v_rms")
t = np.geomspace(10, diag["t"].max(), 20)
v10 = np.interp(10, diag["t"].to_numpy(), diag["v_rms"].to_numpy())
ax.loglog(t, v10 * (t / 10) ** -alpha, "k--", lw=0.8, label=f"t^-{alpha:.2f}")
ax.set_xlabel("t")
ax.set_ylabel("v_rms")
ax.legend()
fig.tight_layout()
fig.savefig(out / "v_rms.png", dpi=100)

# %% D² at the last frame: per-particle fields from the library, positions from the frame.
t_map = rec.times[-1]
f = softjam.analyze.fields(rec, times=[t_map])["fields"]
fig, ax = plt.subplots(figsize=(4.5, 4))
sc = ax.scatter(f["x"], f["y"], c=np.log10(f["D2"].to_numpy() + 1e-300), s=0.3, cmap="viridis")
ax.set_aspect("equal")
ax.set_title(f"log10 D² at t = {t_map:g}")
fig.colorbar(sc, ax=ax, shrink=0.8)
fig.tight_layout()
fig.savefig(out / "d2_map.png", dpi=100)
frame = rec.frame(t_map)
assert np.array_equal(frame.positions[:, 0], f["x"].to_numpy())
print("wrote", out / "v_rms.png", out / "d2_map.png")
