"""softjam.open against the recording's own contents, read independently through the
`mcap` + `mcap-protobuf-support` packages (no softjam code), and its errors."""

import gc
import os
import shutil
import subprocess

import numpy as np
import polars as pl
import pytest
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

import softjam
from conftest import tool


def independent(path):
    """Header, diagnostics, frames and tracer samples through the generic MCAP readers."""
    out = {"/header": [], "/diagnostics": [], "/frames": [], "/tracers": []}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _s, channel, _m, msg in reader.iter_decoded_messages():
            if channel.topic in out:
                out[channel.topic].append(msg)
    return out


@pytest.mark.parametrize("which", ["rec2", "rec3", "rec32", "recdpd"])
def test_every_topic_matches_the_generic_reader(which, request):
    path = request.getfixturevalue(which)
    ref = independent(path)
    rec = softjam.open(path)
    h = ref["/header"][0]
    assert rec.header["n"] == h.n and rec.header["dim"] == h.dim
    assert rec.header["box_side"] == h.box_side and rec.header["seed"] == h.seed
    assert rec.header["config"]["n"] == h.n
    assert rec.header["config_toml"] == h.config_toml
    assert rec.header["tracer_ids"] == list(h.tracer_ids)
    np.testing.assert_array_equal(rec.radii, np.asarray(h.radii))
    # Diagnostics: every row, exact.
    diag = rec.diagnostics()
    assert diag.height == len(ref["/diagnostics"])
    np.testing.assert_array_equal(diag["t"].to_numpy(), [m.t for m in ref["/diagnostics"]])
    for name in ["v_rms", "dt", "energy", "v_max", "dv_dt", "z", "rebuilds", "stages", "rejected"]:
        np.testing.assert_array_equal(
            diag[name].to_numpy(), [getattr(m, name) for m in ref["/diagnostics"]], err_msg=name
        )
    # The optional fields (stabilized integrator, DPD drag): NaN, or 0 iterations, where absent.
    for name, absent in [("error", np.nan), ("rho", np.nan), ("power", np.nan),
                         ("cg_iterations", 0), ("cg_residual", np.nan)]:
        want = [getattr(m, name) if m.HasField(name) else absent for m in ref["/diagnostics"]]
        np.testing.assert_array_equal(diag[name].to_numpy(), want, err_msg=name)
    if which == "recdpd":
        assert diag["cg_iterations"].max() > 0 and diag["rho"].is_not_nan().any()
    # Frames: times, then every array of every frame, bit for bit.
    d = h.dim
    assert rec.times == [m.t for m in ref["/frames"]]
    frames = list(rec.frames())
    assert len(frames) == len(ref["/frames"]) > 2
    for f, m in zip(frames, ref["/frames"]):
        assert f.t == m.t and f.step == m.step and f.box_side == m.box_side
        np.testing.assert_array_equal(f.positions, np.asarray(m.positions).reshape(-1, d))
        np.testing.assert_array_equal(f.images, np.asarray(m.images).reshape(-1, d))
        v = m.velocities if len(m.velocities) else m.velocities_f32
        assert (len(m.velocities_f32) > 0) == (which == "rec32")
        np.testing.assert_array_equal(f.velocities, np.asarray(v).reshape(-1, d))
        assert f.velocities.dtype == np.float64
        assert f.positions.shape == (h.n, d) and f.ids[-1] == h.n - 1
    # frame(t) picks the nearest recorded frame.
    mid = ref["/frames"][len(frames) // 2]
    g = rec.frame(mid.t * 1.0001)
    assert g.t == mid.t
    np.testing.assert_array_equal(g.positions, frames[len(frames) // 2].positions)
    # Tracers: one row per (sample, particle in it).
    tr = rec.tracers()
    assert tr.height == sum(len(m.ids) for m in ref["/tracers"]) > 0
    first = ref["/tracers"][0]
    rows = tr.filter(pl.col("t") == first.t).sort("id")
    np.testing.assert_array_equal(rows["id"].to_numpy(), np.asarray(first.ids))
    np.testing.assert_array_equal(
        rows["x"].to_numpy(), np.asarray(first.positions).reshape(-1, d)[:, 0]
    )


def test_missing_file_raises_with_the_cli_message(tmp_path):
    with pytest.raises(softjam.SoftjamError, match="nothing.mcap"):
        softjam.open(tmp_path / "nothing.mcap")


def test_garbage_raises(tmp_path):
    p = tmp_path / "garbage.mcap"
    p.write_bytes(os.urandom(4096))
    with pytest.raises(softjam.SoftjamError, match="MCAP magic"):
        softjam.open(p)


def test_truncated_needs_allow_truncated(rec2, tmp_path):
    cut = tmp_path / "cut.mcap"
    data = open(rec2, "rb").read()
    cut.write_bytes(data[: len(data) * 2 // 3])
    with pytest.raises(softjam.SoftjamError, match="allow-truncated"):
        softjam.open(cut)
    rec = softjam.open(cut, allow_truncated=True)
    full = softjam.open(rec2)
    assert rec.truncated is True and full.truncated is False
    assert 0 < len(rec.times) < len(full.times)
    got = list(rec.frames())
    assert len(got) == len(rec.times)
    np.testing.assert_array_equal(got[-1].positions, full.frame(got[-1].t).positions)
    # The analyses read the same prefix, and say so.
    t = softjam.analyze.decay(rec)
    assert t.meta["decay"]["input_truncated"] == "true"
    assert 0 < t["decay"].height < full.diagnostics().height


def test_large_frames_are_views_that_outlive_the_reader(work):
    """Frames of 40 000 particles (chunks of ~2 MB) are decompressed ahead on other threads
    and handed out as read-only views of the chunk; every frame stays intact while all are
    held, after the recording object is gone, and equal to the generic reader's."""
    cfg = work / "large.toml"
    cfg.write_text(
        "version = 1\ndim = 2\nn = 40000\nt_end = 2.0\n[frames]\nper_decade = 6\nt_min = 0.5\n"
        "[record]\nchunk_size = 1048576\n"
    )
    path = work / "large.mcap"
    subprocess.run(
        [tool("softjam-sim"), "run", "--quiet", "--config", str(cfg), "--out", str(path)],
        check=True,
        capture_output=True,
    )
    frames = list(softjam.open(path).frames())
    gc.collect()
    ref = independent(path)["/frames"]
    assert len(frames) == len(ref) >= 3
    for f, m in zip(frames, ref):
        assert not f.positions.flags.writeable and not f.velocities.flags.writeable
        np.testing.assert_array_equal(f.positions, np.asarray(m.positions).reshape(-1, 2))
        np.testing.assert_array_equal(f.velocities, np.asarray(m.velocities).reshape(-1, 2))
        np.testing.assert_array_equal(f.images, np.asarray(m.images).reshape(-1, 2))
