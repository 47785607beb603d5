"""softjam.run: the same trajectory as `softjam-sim run` for the same configuration, clear
errors for bad keys, and Ctrl-C that finishes the recording so that it can be resumed."""

import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

import softjam
from conftest import tool

CONFIG = {"n": 1024, "t_end": 30.0, "seed": 3, "frames": {"per_decade": 3}}


def test_the_same_trajectory_as_the_command_line(tmp_path):
    s = softjam.run(CONFIG, tmp_path / "py.mcap", threads=2)
    assert s["reason"] == "ReachedEnd" and s["t"] == pytest.approx(30.0) and s["steps"] > 10
    cfg = tmp_path / "run.toml"
    cfg.write_text('version = 1\nn = 1024\nt_end = 30.0\nseed = 3\n[frames]\nper_decade = 3\n')
    subprocess.run(
        [tool("softjam-sim"), "run", "--quiet", "--threads", "1", "--config", str(cfg),
         "--out", str(tmp_path / "cli.mcap")],
        check=True, capture_output=True,
    )
    a, b = softjam.open(tmp_path / "py.mcap"), softjam.open(tmp_path / "cli.mcap")
    assert a.header["config_toml"] == b.header["config_toml"]
    assert a.times == b.times
    for fa, fb in zip(a.frames(), b.frames()):
        np.testing.assert_array_equal(fa.positions, fb.positions)
        np.testing.assert_array_equal(fa.velocities, fb.velocities)
    assert a.diagnostics().equals(b.diagnostics())
    # A run file's path works as well as a dict.
    s2 = softjam.run(cfg, tmp_path / "file.mcap")
    assert s2["steps"] == s["steps"]


def test_bad_keys_are_named(tmp_path):
    with pytest.raises(softjam.SoftjamError, match="invalid `t_end` = -1"):
        softjam.run({"t_end": -1.0}, tmp_path / "x.mcap")
    with pytest.raises(softjam.SoftjamError, match="unknown field `nn`"):
        softjam.run({"nn": 10}, tmp_path / "x.mcap")
    with pytest.raises(softjam.SoftjamError, match="cannot be written in a run file"):
        softjam.run({"n": object()}, tmp_path / "x.mcap")


def test_ctrl_c_finishes_the_recording_and_resume_completes_it(tmp_path):
    out = tmp_path / "long.mcap"
    script = textwrap.dedent(f"""
        import softjam
        try:
            softjam.run({{"n": 16384, "t_end": 2000.0}}, {str(out)!r}, threads=1)
            print("finished")
        except KeyboardInterrupt:
            print("interrupted")
    """)
    p = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    time.sleep(3.0)
    p.send_signal(signal.SIGINT)
    stdout, _ = p.communicate(timeout=120)
    assert "interrupted" in stdout, stdout
    rec = softjam.open(out)  # finished by the interrupted run: no allow_truncated needed
    assert rec.truncated is False
    assert 0 < rec.diagnostics()["t"].max() < 2000.0
    o = subprocess.run(
        [tool("softjam-sim"), "resume", "--quiet", str(out)], capture_output=True, text=True
    )
    assert o.returncode == 0, o.stderr
    assert softjam.open(out).diagnostics()["t"].max() == pytest.approx(2000.0)
