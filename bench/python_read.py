"""Reading every frame of a recording into numpy arrays from Python, three ways, side by side
in one invocation, alternating rounds (this machine is shared and noisy; medians reported):

  softjam   softjam.open(path).frames(): positions, images and velocities as numpy arrays
  mcap      the generic route: mcap + mcap-protobuf-support, then numpy.asarray per field
  rust      `softjam-analyze bench --replay PATH`: the Rust replay decoding the same frames

    python bench/python_read.py run.mcap [--rounds 3] [--bin DIR]

Needs the softjam package, mcap and mcap-protobuf-support in the same venv."""

import argparse
import os
import re
import statistics
import subprocess
import time
from pathlib import Path

import numpy as np
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

import softjam


def via_softjam(path):
    rec = softjam.open(path)
    frames, n = 0, 0
    for f in rec.frames():
        n += f.positions.shape[0] + f.images.shape[0] + f.velocities.shape[0]
        frames += 1
    return frames, n


def via_mcap(path):
    frames, n = 0, 0
    with open(path, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for _s, ch, _m, msg in reader.iter_decoded_messages(topics=["/frames"]):
            d = msg.dim
            x = np.asarray(msg.positions, dtype=np.float64).reshape(-1, d)
            img = np.asarray(msg.images, dtype=np.int32).reshape(-1, d)
            v = msg.velocities if len(msg.velocities) else msg.velocities_f32
            v = np.asarray(v, dtype=np.float64).reshape(-1, d)
            n += x.shape[0] + img.shape[0] + v.shape[0]
            frames += 1
    return frames, n


def via_rust(path, bin_dir):
    o = subprocess.run(
        [str(Path(bin_dir) / "softjam-analyze"), "bench", "--replay", str(path), "--reps", "1"],
        check=True, capture_output=True, text=True,
    )
    m = re.search(r"(\d+) frames, (\d+) particle rows, ([0-9.]+) s", o.stdout)
    return int(m.group(1)), float(m.group(3))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("recording")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--bin", default=os.environ.get(
        "SOFTJAM_BIN_DIR", str(Path.home() / ".cache/softjam-target/release")))
    a = ap.parse_args()
    times = {"softjam": [], "mcap": [], "rust": []}
    frames = None
    for r in range(a.rounds):
        for name in (["softjam", "mcap", "rust"] if r % 2 == 0 else ["rust", "mcap", "softjam"]):
            if name == "rust":
                k, t = via_rust(a.recording, a.bin)
            else:
                s = time.perf_counter()
                k, _ = (via_softjam if name == "softjam" else via_mcap)(a.recording)
                t = time.perf_counter() - s
            assert frames is None or k == frames, (name, k, frames)
            frames = k
            times[name].append(t)
    med = {k: statistics.median(v) for k, v in times.items()}
    rec = softjam.open(a.recording)
    print(f"{a.recording}: N = {rec.header['n']}, d = {rec.dim}, {frames} frames, "
          f"{os.path.getsize(a.recording) / 1e6:.0f} MB; median of {a.rounds} rounds")
    print(f"{'route':<10} {'s total':>9} {'ms/frame':>9}")
    for k in ("softjam", "mcap", "rust"):
        print(f"{k:<10} {med[k]:>9.3f} {1e3 * med[k] / frames:>9.1f}")
    print(f"softjam is {med['mcap'] / med['softjam']:.1f}x faster than mcap, "
          f"and takes {med['softjam'] / med['rust']:.2f}x the Rust replay's time")


if __name__ == "__main__":
    main()
