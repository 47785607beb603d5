#!/usr/bin/env python3
"""Interop check run by the test suite: a reader that is not softjam's decodes every topic of
a recording from the embedded schemas and finds the values softjam wrote.

    check_recording.py RUN.mcap DIAGNOSTICS.csv EXPECTED.json
EXPECTED.json holds sums that softjam computed over the same recording.
"""
import csv
import json
import math
import sys

import numpy as np
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from read_recording import frame_arrays


def main(mcap_path, csv_path, expected_path):
    expected = json.load(open(expected_path))
    by_topic = {}
    with open(mcap_path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        for schema, channel in ((summary.schemas[c.schema_id], c) for c in summary.channels.values()):
            assert schema.encoding == "protobuf", schema.encoding
            assert channel.message_encoding == "protobuf", channel.message_encoding
            assert not schema.name.startswith("."), schema.name
        for _schema, channel, message, msg in reader.iter_decoded_messages():
            by_topic.setdefault(channel.topic, []).append((message, msg))
    header = by_topic["/header"][0][1]
    assert header.n == expected["n"] and header.dim == expected["dim"], header
    assert len(header.radii) == header.n
    assert "version = 1" in header.config_toml
    # Diagnostics: every field equals the CSV that softjam wrote beside the recording.
    rows = list(csv.DictReader(open(csv_path)))
    diags = [m for _, m in by_topic["/diagnostics"]]
    assert len(rows) == len(diags), (len(rows), len(diags))
    cols = {"step": "step", "t": "t", "dt": "dt", "V": "energy", "v_rms": "v_rms", "v_max": "v_max",
            "dV_dt": "dv_dt", "z": "z", "rebuilds": "rebuilds"}
    for r, d in zip(rows, diags):
        for c, field in cols.items():
            a, b = float(r[c]), float(getattr(d, field))
            assert (math.isnan(a) and math.isnan(b)) or a == b, (c, r[c], b)
    for message, d in by_topic["/diagnostics"]:
        assert message.log_time == round(d.t * 1e9), (message.log_time, d.t)
    # Frames: at the scheduled times, wrapped into the box, sums as softjam computed them.
    frames = [m for _, m in by_topic["/frames"]]
    assert [f.t for f in frames] == expected["frame_times"], [f.t for f in frames]
    pos_sum = vel_sum = 0.0
    for f in frames:
        x, img, v = frame_arrays(f)
        assert x.shape == (header.n, header.dim)
        assert (x >= 0).all() and (x < f.box_side).all()
        pos_sum += math.fsum((x + img * f.box_side).ravel())
        vel_sum += math.fsum(np.abs(v).ravel())
    assert math.isclose(pos_sum, expected["unwrapped_position_sum"], rel_tol=1e-12), (pos_sum, expected)
    assert math.isclose(vel_sum, expected["velocity_sum"], rel_tol=1e-9, abs_tol=1e-9), (vel_sum, expected)
    # Checkpoints decode to complete states.
    cps = [m for _, m in by_topic.get("/checkpoints", [])]
    assert len(cps) == expected["checkpoints"], len(cps)
    for c in cps:
        assert len(c.ids) == header.n and len(c.positions) == header.n * header.dim
        assert sorted(c.ids) == list(range(header.n))
    # Tracer samples: sorted ids that include every tracer of the header, arrays per id.
    tracers = [m for _, m in by_topic.get("/tracers", [])]
    assert len(tracers) == expected["tracer_samples"], len(tracers)
    for s in tracers:
        ids = list(s.ids)
        assert ids == sorted(ids) and set(header.tracer_ids) <= set(ids)
        assert len(s.positions) == len(ids) * header.dim == len(s.velocities)
    # The optional foxglove.PointCloud channel: one per frame, x, y, z, radius as f32.
    clouds = [(msg_, m) for msg_, m in by_topic.get("/particles", [])]
    assert len(clouds) == len(frames), (len(clouds), len(frames))
    for (message, pc), f in zip(clouds, frames):
        assert pc.point_stride == 16 and [fl.name for fl in pc.fields] == ["x", "y", "z", "radius"]
        pts = np.frombuffer(pc.data, dtype="<f4").reshape(-1, 4)
        x, _, _ = frame_arrays(f)
        assert pts.shape[0] == header.n
        assert np.allclose(pts[:, :header.dim], x, rtol=1e-6, atol=1e-4)
        assert np.allclose(pts[:, 3], np.asarray(header.radii), rtol=1e-6)
        assert abs(pc.timestamp.seconds + pc.timestamp.nanos * 1e-9 - f.t) < 1e-6
    print(f"python mcap reader: {sum(len(v) for v in by_topic.values())} messages on "
          f"{sorted(by_topic)} decoded and checked")


if __name__ == "__main__":
    main(*sys.argv[1:4])
