#!/usr/bin/env python3
"""Read a softjam recording with the Python `mcap` and `mcap-protobuf-support` packages alone,
using only the protobuf schemas embedded in the file (no softjam code, no .proto files).

    python -m venv .venv && .venv/bin/pip install mcap mcap-protobuf-support numpy
    .venv/bin/python examples/python/read_recording.py run.mcap

Positions are wrapped into [0, L); unwrapped = position + image * box_side. log_time is
simulated time * 1e9; the exact t is in every message.
"""
import sys

import numpy as np
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory


def load(path):
    header, diagnostics, frames = None, [], []
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _schema, channel, _message, msg in reader.iter_decoded_messages():
            if channel.topic == "/header":
                header = msg
            elif channel.topic == "/diagnostics":
                diagnostics.append(msg)
            elif channel.topic == "/frames":
                frames.append(msg)
    return header, diagnostics, frames


def frame_arrays(frame):
    """(positions, images, velocities) as (N, d) numpy arrays."""
    d = frame.dim
    x = np.asarray(frame.positions, dtype=np.float64).reshape(-1, d)
    img = np.asarray(frame.images, dtype=np.int64).reshape(-1, d)
    v = frame.velocities if len(frame.velocities) else frame.velocities_f32
    v = np.asarray(v, dtype=np.float64).reshape(-1, d)
    return x, img, v


def diagnostics_columns(rows):
    """Diagnostics as a dict of numpy columns; `pandas.DataFrame(cols)` or
    `polars.DataFrame(cols)` turns it into a frame."""
    names = ["step", "t", "dt", "energy", "v_rms", "v_max", "dv_dt", "z", "rebuilds"]
    return {k: np.array([getattr(r, k) for r in rows]) for k in names}


def main(path):
    header, diagnostics, frames = load(path)
    print(f"softjam {header.softjam_version}: d = {header.dim}, N = {header.n}, L = {header.box_side:.4f}")
    cols = diagnostics_columns(diagnostics)
    print(f"{len(diagnostics)} diagnostics rows, t = {cols['t'][0]} .. {cols['t'][-1]}")
    for fr in frames:
        x, img, v = frame_arrays(fr)
        unwrapped = x + img * fr.box_side
        print(f"frame t = {fr.t:<12.6g} <|v|> = {np.linalg.norm(v, axis=1).mean():.3e}  "
              f"centre of mass = {unwrapped.mean(axis=0)}")


if __name__ == "__main__":
    main(sys.argv[1])
