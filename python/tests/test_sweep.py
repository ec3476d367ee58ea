"""shearjam.load_sweep on a sweep the CLI planned and (partly) ran."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

import shearjam

SWEEP = """[run]
n = 16
sigma = 1e-3
strain = 0.05
transient = 0.01

[grid]
rho = [0.78, 0.8]
seed = [1, 2]
"""


@pytest.fixture(scope="module")
def sweep(shearjam_bin, tmp_path_factory):
    """Four points planned; points 0, 1 and 3 run, point 2 left unstarted."""
    tmp = tmp_path_factory.mktemp("sweep")
    (tmp / "sweep.toml").write_text(SWEEP)
    out = tmp / "plan"
    def cli(*args):
        p = subprocess.run([str(shearjam_bin), "sweep", *args], capture_output=True, text=True)
        assert p.returncode == 0, p.stderr
    cli("plan", str(tmp / "sweep.toml"), "--out", str(out))
    for i in ["0", "1", "3"]:
        cli("run", str(out), "--index", i, "--jobs", "1")
    return out


def check_columns(cols, sweep):
    ids = list(cols["id"])
    assert ids == ["rho0.78_seed1", "rho0.78_seed2", "rho0.8_seed1", "rho0.8_seed2"]
    assert list(cols["index"]) == [0, 1, 2, 3] and cols["index"].dtype == np.int64
    assert list(cols["status"]) == ["done", "done", "not started", "done"]
    # The grid values as planned, typed.
    assert cols["rho"].dtype == np.float64 and list(cols["rho"]) == [0.78, 0.78, 0.8, 0.8]
    assert cols["seed"].dtype == np.int64 and list(cols["seed"]) == [1, 2, 1, 2]
    # The summaries' values, the missing point as NaN / None.
    for i, pid in enumerate(ids):
        if i == 2:
            continue
        with open(sweep / "points" / pid / "summary.json") as f:
            s = json.load(f)
        assert cols["inv_eta"][i] == s["inv_eta"]
        assert cols["steps"][i] == s["steps"]
        assert cols["stationary"][i] == s["stationary"]
        assert cols["ensemble"][i] == "stress"
    assert np.isnan(cols["inv_eta"][2]) and np.isnan(cols["steps"][2])
    assert cols["steps"].dtype == np.float64  # int with a missing value
    assert cols["jammed"].dtype == object and cols["jammed"][2] is None
    assert [cols["jammed"][i] for i in (0, 1, 3)] == [False, False, False]
    assert cols["ensemble"][2] is None
    # null in every summary: a float column of NaN.
    assert cols["rate"].dtype == np.float64 and np.isnan(cols["rate"]).all()


def need_pandas():
    """pandas, or a skip where it is not installed (a failure under CI=true,
    as the project's other tests that need a tool)."""
    try:
        import pandas
    except ImportError:
        if os.environ.get("CI") == "true":
            raise
        pytest.skip("pandas is not installed (under CI=true this fails)")
    return pandas


def test_load_sweep_gives_a_typed_dataframe(sweep):
    pd = need_pandas()

    df = shearjam.load_sweep(sweep)
    assert isinstance(df, pd.DataFrame)
    assert list(df.columns[:6]) == ["index", "id", "dir", "status", "rho", "seed"]
    check_columns({c: df[c].to_numpy() for c in df.columns}, sweep)
    done = shearjam.load_sweep(sweep, complete_only=True)
    assert len(done) == 3 and "not started" not in set(done["status"])
    assert done["steps"].dtype == np.int64
    assert done["jammed"].dtype == bool and done["dt_auto"].dtype == bool
    # null in some summaries (too short to judge): object, None kept.
    assert done["stationary"].dtype == object
    assert all(v is None or isinstance(v, bool) for v in done["stationary"])
    assert done["inv_eta"].dtype == np.float64
    # A point's row is its run.
    run = shearjam.load_run(done["dir"].iloc[0])
    assert run.summary["inv_eta"] == done["inv_eta"].iloc[0]
    assert done.groupby("rho")["inv_eta"].mean().index.tolist() == [0.78, 0.8]


def test_load_sweep_without_pandas_gives_numpy_arrays(sweep, monkeypatch):
    monkeypatch.setitem(sys.modules, "pandas", None)  # `import pandas` fails
    with pytest.raises(ImportError):
        import pandas  # noqa: F401
    cols = shearjam.load_sweep(sweep)
    assert isinstance(cols, dict)
    assert all(isinstance(v, np.ndarray) for v in cols.values())
    check_columns(cols, sweep)
    done = shearjam.load_sweep(sweep, complete_only=True)
    assert done["steps"].dtype == np.int64 and done["jammed"].dtype == bool


def test_load_sweep_refuses_a_folder_without_a_manifest(tmp_path):
    with pytest.raises(FileNotFoundError, match="manifest.csv"):
        shearjam.load_sweep(tmp_path)
