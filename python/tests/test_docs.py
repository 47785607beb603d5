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
