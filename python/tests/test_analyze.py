"""softjam.analyze.* against the command line's Parquet tables for the same recording: the
same frames (values, dtypes, column order) and the same provenance."""

import inspect

import polars as pl
import pytest

import softjam
from conftest import cli_tables

CASES = [
    ("decay", ["decay", "--fit-min", "5"], {"fit_min": 5.0}),
    ("speeds", ["speeds"], {}),
    ("fields", ["fields", "--times", "10,100"], {"times": [10, 100]}),
    ("correlate", ["correlate", "--r-max", "8"], {"r_max": 8.0}),
    ("msd", ["msd"], {}),
    ("displacements", ["displacements", "--from", "10", "--to", "100"], {"from_": 10, "to": 100}),
    ("intermittency", ["intermittency"], {}),
]


@pytest.mark.parametrize("name,args,kwargs", CASES, ids=[c[0] for c in CASES])
@pytest.mark.parametrize("which", ["rec2", "rec3"])
def test_tables_equal_the_command_line(name, args, kwargs, which, request, work):
    path = request.getfixturevalue(which)
    out = cli_tables(path, args, work / f"{which}-{name}")
    rec = softjam.open(path)
    tables = getattr(softjam.analyze, name)(rec, **kwargs)
    written = sorted(p.stem for p in out.glob("*.parquet"))
    assert sorted(tables) == written and written
    for t, df in tables.items():
        cli = pl.read_parquet(out / f"{t}.parquet")
        assert df.schema == cli.schema, t
        assert df.equals(cli), t
        kv = {
            k: v
            for k, v in pl.read_parquet_metadata(out / f"{t}.parquet").items()
            if not k.startswith("ARROW")
        }
        assert tables.meta[t] == kv, t


def test_all_runs_every_analysis(rec2):
    t = softjam.analyze.all(softjam.open(rec2))
    for name in ["decay", "decay_fits", "speeds", "fields", "correlation", "l_star", "msd",
                 "msd_nu", "msd_crossing", "tracer_signals", "joint_histogram"]:
        assert name in t and t[name].height > 0, name
    assert any("v_rms ~ t^-" in n for n in t.notes)


def test_signature_defaults_are_the_librarys():
    for name, want in softjam.analyze.defaults().items():
        sig = inspect.signature(getattr(softjam.analyze, name))
        for opt, value in want.items():
            got = sig.parameters[opt].default
            if value == []:
                assert got is None, (name, opt)
            else:
                assert got == value, (name, opt, got, value)


def test_bad_options_raise_with_the_field_named(rec2):
    rec = softjam.open(rec2)
    with pytest.raises(softjam.SoftjamError, match="invalid `fraction` = 1.5"):
        softjam.analyze.fields(rec, fraction=1.5)
    with pytest.raises(softjam.SoftjamError, match="invalid `method` = fft"):
        softjam.analyze.correlate(rec, method="fft")
    with pytest.raises(softjam.SoftjamError, match="invalid `times` = 1000000000"):
        softjam.analyze.speeds(rec, times=[1e9])
    # Each analysis names its own option for a time outside the recording.
    with pytest.raises(softjam.SoftjamError, match="invalid `waiting` = 1000000000"):
        softjam.analyze.msd(rec, waiting=[1e9])
    with pytest.raises(softjam.SoftjamError, match="invalid `at` = 1000000000"):
        softjam.analyze.intermittency(rec, at=1e9)
    with pytest.raises(softjam.SoftjamError, match="invalid `to` = 1000000000"):
        softjam.analyze.displacements(rec, from_=rec.times[0], to=1e9)
    with pytest.raises(softjam.SoftjamError, match="invalid `from` = 1000000000"):
        softjam.analyze.displacements(rec, from_=1e9, to=rec.times[-1])
