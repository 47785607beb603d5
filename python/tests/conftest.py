"""Shared fixtures: small recordings made by the built `softjam-sim`, and the command line's
tables for the same recordings, to compare the Python route against."""

import os
import shutil
import subprocess
from pathlib import Path

import pytest

BIN = Path(os.environ.get("SOFTJAM_BIN_DIR", Path.home() / ".cache/softjam-target/release"))


def tool(name: str) -> str:
    p = BIN / name
    if not p.exists():
        pytest.fail(f"{p} not found: build the workspace first (SOFTJAM_BIN_DIR names its folder)")
    return str(p)


def simulate(d: Path, name: str, extra: str = "", dim: int = 2, top: str = "") -> Path:
    cfg = d / f"{name}.toml"
    cfg.write_text(
        f"version = 1\ndim = {dim}\nn = {2048 if dim == 2 else 1000}\nt_end = 100.0\n{top}"
        "[frames]\nper_decade = 3\n"
        "[record.tracers]\ncount = 10\nevery = 4\nwindows = [[20.0, 30.0]]\n" + extra
    )
    out = d / f"{name}.mcap"
    subprocess.run(
        [tool("softjam-sim"), "run", "--quiet", "--config", str(cfg), "--out", str(out)],
        check=True,
        capture_output=True,
    )
    return out


@pytest.fixture(scope="session")
def work(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("softjam")


@pytest.fixture(scope="session")
def rec2(work) -> Path:
    return simulate(work, "d2")


@pytest.fixture(scope="session")
def rec32(work) -> Path:
    """Velocities stored as f32 (the Python side widens them to float64)."""
    return simulate(work, "d2f32", extra='[record]\nvelocities = "f32"\n')


@pytest.fixture(scope="session")
def recdpd(work) -> Path:
    """The stabilized integrator with the DPD drag: every optional diagnostics column set."""
    return simulate(
        work, "d2dpd", top='drag = "dpd"\nintegrator = "rkc"\n', extra="[dpd]\nzeta0 = 0.1\n"
    )


@pytest.fixture(scope="session")
def rec3(work) -> Path:
    return simulate(work, "d3", dim=3)


def cli_tables(rec: Path, args, out: Path) -> Path:
    if out.exists():
        shutil.rmtree(out)
    subprocess.run(
        [tool("softjam-analyze"), *args[:1], str(rec), "--out", str(out), *args[1:]],
        check=True,
        capture_output=True,
    )
    return out
