"""softjam's analyses, with the options and defaults of `softjam-analyze <name>`.

Each function takes a `softjam.Recording` and returns `Tables`: a dict from table name to
polars DataFrame (the tables the command line writes as `<name>.parquet`), with each table's
provenance in `.meta[name]` and the lines the command line prints in `.notes`. Frames are
chosen by `times` (nearest recorded; default every frame) where an analysis takes them.
"""

from __future__ import annotations

from typing import Dict, List, Optional, Sequence

import polars as pl

from . import _softjam

__all__ = [
    "Tables",
    "decay",
    "speeds",
    "fields",
    "correlate",
    "msd",
    "displacements",
    "intermittency",
    "all",
    "defaults",
]


class Tables(dict):
    """Table name → DataFrame, in the order written; `.meta[name]` holds a table's
    provenance (as in the Parquet file's key-value metadata), `.notes` the printed lines."""

    meta: Dict[str, Dict[str, str]]
    notes: List[str]

    def __init__(self, raw) -> None:
        tables, notes = raw
        super().__init__()
        self.meta = {}
        for name, stream, meta in tables:
            self[name] = pl.DataFrame(stream)
            self.meta[name] = dict(meta)
        self.notes = list(notes)


def _list(x: Optional[Sequence[float]]) -> Optional[List[float]]:
    return None if x is None else [float(v) for v in x]


def decay(rec, *, fit_min: float = 10.0, fit_max: Optional[float] = None) -> Tables:
    """v_rms, V and −dV/dt per recorded step (`decay`) and their power laws t^−α over
    [fit_min, fit_max] (`decay_fits`; fit_max defaults to the last time)."""
    return Tables(_softjam.decay(rec._inner, fit_min=fit_min, fit_max=fit_max))


def speeds(rec, *, times: Optional[Sequence[float]] = None, width: float = 0.1) -> Tables:
    """The pdf of log10 |v| per frame, with bins of `width` decades (`speeds`)."""
    return Tables(_softjam.speeds(rec._inner, times=_list(times), width=width))


def fields(
    rec,
    *,
    times: Optional[Sequence[float]] = None,
    fraction: float = 0.1,
    radius: float = 3.0,
) -> Tables:
    """Per particle and frame: position, speed, D² (neighbours within `radius`), V_i,
    dV_i/dt and the χ flags of the `fraction` hottest (`fields`)."""
    return Tables(
        _softjam.fields(rec._inner, times=_list(times), fraction=fraction, radius=radius)
    )


def correlate(
    rec,
    *,
    times: Optional[Sequence[float]] = None,
    r_max: float = 50.0,
    dr: float = 1.0,
    fraction: float = 0.1,
    threshold: float = 0.05,
    radius: float = 3.0,
    fit_min: Optional[float] = None,
    fit_max: Optional[float] = None,
    method: str = "auto",
) -> Tables:
    """C(r) of the χ fields and of the speed per frame (`correlation`), l*(t) where C first
    drops below `threshold` (`l_star`) and l*(χ_v) ~ t^γ (`l_star_fit`). `method`: `auto`,
    `exact` or `hybrid` pair counting (see docs/analyses.md)."""
    return Tables(
        _softjam.correlate(
            rec._inner,
            times=_list(times),
            r_max=r_max,
            dr=dr,
            fraction=fraction,
            threshold=threshold,
            radius=radius,
            fit_min=fit_min,
            fit_max=fit_max,
            method=method,
        )
    )


def msd(rec, *, waiting: Optional[Sequence[float]] = None) -> Tables:
    """The aging MSD from each waiting time t_w (default: the frames nearest each decade)
    against lag, with Δt·√⟨v²⟩ (`msd`), and its local exponent ν (`msd_nu`)."""
    return Tables(_softjam.msd(rec._inner, waiting=_list(waiting)))


def displacements(
    rec, *, from_: float, to: float, sub_box: Optional[Sequence[float]] = None
) -> Tables:
    """Each particle's displacement from the frame nearest `from_` to that nearest `to`,
    optionally only those in `sub_box` = (x0, y0[, z0], x1, y1[, z1]) (`displacements`)."""
    return Tables(
        _softjam.displacements(rec._inner, from_=from_, to=to, sub_box=_list(sub_box))
    )


def intermittency(
    rec, *, at: Optional[float] = None, width: float = 0.2, radius: float = 3.0
) -> Tables:
    """The tracers' D² and dV_i/dt at every recorded step (`tracer_signals`) and the joint
    histogram of log10 D² and log10 |dV_i/dt| at the frame nearest `at` (default the last)
    in bins of `width` decades (`joint_histogram`)."""
    return Tables(_softjam.intermittency(rec._inner, at=at, width=width, radius=radius))


def all(rec, *, times: Optional[Sequence[float]] = None) -> Tables:  # noqa: A001
    """Every analysis the recording supports, with default options."""
    return Tables(_softjam.all(rec._inner, times=_list(times)))


def defaults() -> Dict[str, Dict[str, object]]:
    """The library's defaults by analysis and option (what these signatures promise)."""
    return _softjam.defaults()
