"""Every ```python block of docs/python.md runs, in order, in a folder holding run.mcap."""

import os
import re
import shutil
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def blocks(text):
    return re.findall(r"^```python\n(.*?)^```", text, flags=re.S | re.M)


def test_python_docs_run(rec2, tmp_path):
    code = blocks((ROOT / "docs/python.md").read_text())
    assert len(code) >= 2
    shutil.copy(rec2, tmp_path / "run.mcap")
    cwd = os.getcwd()
    os.chdir(tmp_path)
    try:
        scope = {}
        for b in code:
            exec(compile(b, "docs/python.md", "exec"), scope)
    finally:
        os.chdir(cwd)
    assert scope["tables"]["decay_fits"].height == 2
    assert scope["f"].positions.shape == (2048, 2)
    assert scope["summary"]["reason"] == "ReachedEnd"


def test_the_benchmark_scripts_of_docs_performance_run(rec2):
    """The two Python benchmarks that docs/performance.md quotes, once on a small recording
    (freud is left out: it is installed for the benchmark only)."""
    import subprocess
    import sys

    env = dict(os.environ)
    read = subprocess.run(
        [sys.executable, str(ROOT / "bench/python_read.py"), str(rec2), "--rounds", "1"],
        check=True, capture_output=True, text=True, env=env,
    ).stdout
    assert re.search(r"softjam is [0-9.]+x faster than mcap", read), read
    cor = subprocess.run(
        [sys.executable, str(ROOT / "bench/python_correlate.py"), str(rec2), "--rounds", "1",
         "--no-freud"],
        check=True, capture_output=True, text=True, env=env,
    ).stdout
    assert re.search(r"python takes [0-9.]+x the command line's time", cor), cor
