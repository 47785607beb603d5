"""softjam from Python: read recordings of aging soft jammed packings and run softjam's
analyses on them, with the same options, defaults and messages as the command line.

>>> import softjam
>>> rec = softjam.open("run.mcap")
>>> rec.diagnostics()            # polars DataFrame, a row per recorded step
>>> f = rec.frame(1000.0)        # nearest frame: numpy arrays
>>> tables = softjam.analyze.decay(rec)
>>> tables["decay_fits"]
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Dict, Iterator, List

import numpy as np
import polars as pl

from . import _softjam
from ._softjam import SoftjamError, __version__

__all__ = ["open", "run", "Recording", "Frame", "SoftjamError", "analyze", "__version__"]


@dataclass(frozen=True)
class Frame:
    """One particle frame. Positions are wrapped into [0, L) with integer image counts
    (unwrapped = positions + images * box_side); velocities are v_i = F_i at t; particle i
    is row i (`ids` is 0..n-1). The arrays are read-only: positions and velocities view the
    recording's decompressed bytes without a copy."""

    step: int
    t: float
    box_side: float
    positions: np.ndarray
    images: np.ndarray
    velocities: np.ndarray
    radii: np.ndarray
    ids: np.ndarray

    def unwrapped(self) -> np.ndarray:
        """Positions with the images added back: continuous trajectories across frames."""
        return self.positions + self.images * self.box_side


class Recording:
    """A softjam recording opened for reading (see `softjam.open`)."""

    def __init__(self, inner: _softjam.Recording) -> None:
        self._inner = inner
        header = inner._header()
        self._radii = np.frombuffer(header.pop("radii"), dtype="<f8")
        # One read-only array shared by every frame (ids are always 0..n-1).
        self._ids = np.arange(len(self._radii), dtype=np.uint32)
        self._ids.flags.writeable = False
        self._dim = int(header["dim"])
        self.header: Dict[str, Any] = header
        """The run header, with `config` the resolved run configuration (every key)."""

    @property
    def times(self) -> List[float]:
        """Times of the readable frames, in file order."""
        return self._inner.times

    @property
    def truncated(self) -> bool:
        """True when the file was not finished (a killed run, a full disk) or is cut short."""
        return self._inner.truncated

    @property
    def dim(self) -> int:
        return self._dim

    @property
    def radii(self) -> np.ndarray:
        return self._radii

    def diagnostics(self) -> pl.DataFrame:
        """Per-step diagnostics as a DataFrame: step, t, dt, energy, v_rms, v_max, dv_dt, z,
        rebuilds; stages, rejected, error, rho (the stabilized integrator; NaN for Euler); power,
        cg_iterations, cg_residual (the DPD drag; NaN and 0 for the solvent drag)."""
        return pl.DataFrame(self._inner._diagnostics())

    def tracers(self) -> pl.DataFrame:
        """Tracer samples as one long table: t, step, id, x, y[, z], vx, vy[, vz] (each
        sample holds the tracers and their neighbours)."""
        return pl.DataFrame(self._inner._tracers())

    def frame(self, t: float) -> Frame:
        """The recorded frame nearest time t."""
        return self._shape(self._inner._frame(float(t)))

    def frames(self) -> Iterator[Frame]:
        """Every readable frame in time order, one decoded at a time."""
        for raw in self._inner._frames():
            yield self._shape(raw)

    def __iter__(self) -> Iterator[Frame]:
        return self.frames()

    def __len__(self) -> int:
        return len(self.times)

    def __repr__(self) -> str:
        h = self.header
        return (
            f"<softjam.Recording {h['path']}: d = {h['dim']}, N = {h['n']}, "
            f"phi = {h['phi']:.4f}, {len(self)} frames>"
        )

    def _shape(self, raw: tuple) -> Frame:
        step, t, box_side, pos, img, vel = raw
        d = self._dim
        n = len(self._radii)
        return Frame(
            step=step,
            t=t,
            box_side=box_side,
            positions=np.asarray(pos).reshape(n, d),
            images=np.asarray(img).reshape(n, d),
            velocities=np.asarray(vel).reshape(n, d),
            radii=self._radii,
            ids=self._ids,
        )


def open(path: "str | Any", *, allow_truncated: bool = False) -> Recording:  # noqa: A001
    """Opens a recording. A truncated or unfinished file raises SoftjamError unless
    `allow_truncated=True`; then its readable part (up to the last complete chunk) is read,
    and the analyses' tables say so in their metadata."""
    return Recording(_softjam.open(str(path), allow_truncated))


def run(config: "Dict[str, Any] | str | Any", out: "str | Any", *, threads: "int | None" = None) -> Dict[str, Any]:
    """Runs a simulation and records it to `out` (an MCAP file, as `softjam-sim run --out`).

    `config` is a dict of run-file keys (nested dicts for sections, e.g.
    `{"n": 4096, "t_end": 100.0, "frames": {"per_decade": 4}}`; every key not given takes its
    default, see docs/conventions.md) or the path of a run file. Bad values raise SoftjamError
    naming the key and its allowed range. The run does not hold the GIL; Ctrl-C stops it
    cleanly (the recording is finished, with a checkpoint, and `softjam-sim resume` continues
    it bit for bit) and then raises KeyboardInterrupt. Returns a summary: steps, t, reason,
    wall_s, evaluations, threads, particle_steps_per_s."""
    if not isinstance(config, dict):
        config = str(config)
    return _softjam.run(config, str(out), threads=threads)


from . import analyze  # noqa: E402  (needs Recording above)
