"""The notebook-style example runs as shipped and draws its two figures."""

import glob
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_notebook_example_runs(rec2, tmp_path):
    # The quickstart's recording when scripts/quickstart has made it (as in scripts/test),
    # else a small one made here.
    quick = sorted(glob.glob(str(ROOT / "results/quickstart/runs/*.mcap")))
    path = quick[0] if quick else str(rec2)
    o = subprocess.run(
        [sys.executable, str(ROOT / "examples/python/notebook.py"), path, "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert o.returncode == 0, o.stderr
    assert "v_rms ~ t^-" in o.stdout
    for png in ["v_rms.png", "d2_map.png"]:
        p = tmp_path / png
        assert p.stat().st_size > 10_000, png
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
