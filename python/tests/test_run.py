"""shearjam.run against the CLI: the same numbers, bit for bit, and the same
errors."""

import csv
import json
import os
import signal
import struct
import threading
import time

import numpy as np
import pytest

import shearjam

# A stress-controlled point (ROS2, automatic dt) and a rate-controlled one
# (Heun), small enough for a second each, long enough to average.
CONFIGS = {
    "stress": dict(n=32, rho=0.84, sigma=1e-3, strain=0.05, transient=0.01,
                   sample_every=5, gx_every=5, seed=2),
    "rate": dict(n=32, rho=0.86, ensemble="rate", rate=1e-3, integrator="heun",
                 strain=0.02, transient=0.005, sample_every=3, gx_every=4,
                 gx_bin=0.5, seed=7),
}


def bits(x):
    return struct.pack("<d", x)


def read_csv_py(path):
    """A CSV of numbers read with Python's own float() (independent of the
    package's reader); an empty cell is NaN."""
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    cols = {name: [] for name in rows[0]}
    for row in rows[1:]:
        for name, cell in zip(rows[0], row):
            cols[name].append(float(cell) if cell else float("nan"))
    return {k: np.array(v) for k, v in cols.items()}


def assert_same_bits(a, b, what):
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    assert a.shape == b.shape, "%s: shapes %s and %s" % (what, a.shape, b.shape)
    nan_a, nan_b = np.isnan(a), np.isnan(b)
    assert (nan_a == nan_b).all(), "%s: NaN in different places" % what
    assert a[~nan_a].tobytes() == b[~nan_b].tobytes(), "%s: the numbers differ" % what


def read_final_py(path):
    """final.xyz by hand: the comment line's keys, the `reduced` and
    `radius` columns."""
    with open(path) as f:
        n = int(f.readline())
        comment = f.readline()
        lines = [f.readline().split() for _ in range(n)]
    keys = dict(kv.split("=", 1) for kv in comment.replace('"', "").split()
                if "=" in kv and not kv.startswith(("Lattice", "Properties")))
    props = comment.split("Properties=")[1].split()[0].split(":")
    col, where = 0, {}
    for name, _kind, width in zip(props[0::3], props[1::3], props[2::3]):
        where[name] = (col, int(width))
        col += int(width)
    rc, _ = where["reduced"]
    radc, _ = where["radius"]
    pos = np.array([[float(l[rc]), float(l[rc + 1])] for l in lines])
    radius = np.array([float(l[radc]) for l in lines])
    return keys, pos, radius


@pytest.mark.parametrize("name", sorted(CONFIGS))
def test_run_matches_the_cli_bit_for_bit(cli, tmp_path, name):
    cfg = CONFIGS[name]
    cli(tmp_path / "cli", cfg)
    res = shearjam.run(**cfg)
    assert res.path is None
    with open(tmp_path / "cli" / "summary.json") as f:
        want = json.load(f)
    assert list(res.summary) == list(want)
    for key, value in want.items():
        got = res.summary[key]
        assert type(got) is type(value), key
        if isinstance(value, float):
            assert bits(got) == bits(value), "%s: %r != %r" % (key, got, value)
        else:
            assert got == value, key
    assert res.summary["steps"] > 20 and res.summary["status"] == "done"
    assert res.summary["inv_eta"] is not None and res.summary["inv_eta"] > 0

    ts = read_csv_py(tmp_path / "cli" / "timeseries.csv")
    assert list(res.timeseries) == list(ts)
    assert list(ts) == ["time", "strain", "gamma_dot", "energy_per_particle",
                        "pressure", "p_xy", "contact_number", "max_speed", "dt",
                        "step_error"]
    # Rows on a time grid of sample_every ticks: one per grid time reached
    # (each at the first step at or after it).
    grid = cfg["sample_every"] * res.summary["tick"]
    slots = np.floor(ts["time"] / grid * (1 + 1e-9))
    assert slots[0] == 0 and np.all(np.diff(slots) >= 1)
    assert np.all(ts["time"] - slots * grid < ts["dt"] * (1 + 1e-9))
    for col in ts:
        assert res.timeseries[col].dtype == np.float64
        assert_same_bits(res.timeseries[col], ts[col], "timeseries " + col)

    gx = read_csv_py(tmp_path / "cli" / "gx.csv")
    assert sorted(res.gx) == ["err", "g", "x"]
    for col in gx:
        assert_same_bits(res.gx[col], gx[col], "gx " + col)
    assert np.isfinite(res.gx["g"]).any()

    keys, pos, radius = read_final_py(tmp_path / "cli" / "final.xyz")
    fin = res.final
    assert fin["positions"].shape == (cfg["n"], 2)
    assert_same_bits(fin["positions"], pos, "final positions")
    assert_same_bits(fin["radii"], radius, "final radii")
    assert_same_bits(fin["box"], [float(keys["Lx"]), float(keys["Ly"]), float(keys["gamma"])], "box")
    assert bits(fin["strain"]) == bits(float(keys["strain"]))
    assert fin["step"] == res.summary["steps"] == int(keys["step"])
    assert bits(fin["strain"]) == bits(res.summary["strain"])
    with open(tmp_path / "cli" / "config.toml") as f:
        assert res.config == f.read()


def test_out_writes_the_cli_files(cli, tmp_path):
    cfg = CONFIGS["rate"]
    cli(tmp_path / "cli", cfg)
    res = shearjam.run(out=tmp_path / "py", **cfg)
    assert res.path == tmp_path / "py"
    for name in ["config.toml", "summary.json", "timeseries.csv", "gx.csv",
                 "final.xyz", "trajectory.gsd"]:
        a = (tmp_path / "cli" / name).read_bytes()
        b = (tmp_path / "py" / name).read_bytes()
        assert a == b, "%s differs from the CLI's" % name
    again = shearjam.load_run(tmp_path / "cli")
    assert again.summary == res.summary
    for col in res.timeseries:
        assert_same_bits(again.timeseries[col], res.timeseries[col], col)
    assert_same_bits(again.final["positions"], res.final["positions"], "positions")


def test_load_run_refuses_a_folder_without_a_summary(tmp_path):
    with pytest.raises(FileNotFoundError, match="summary.json") as e:
        shearjam.load_run(tmp_path)
    # No checkpoint either: nothing to resume.
    assert "not a run folder" in str(e.value) and "resume" not in str(e.value)


def test_load_run_of_a_missing_folder_says_so_and_not_to_resume(tmp_path):
    missing = tmp_path / "no-such-run"
    with pytest.raises(FileNotFoundError) as e:
        shearjam.load_run(missing)
    assert str(e.value) == "%s: no such folder" % missing


# (keyword arguments, the same as --set arguments)
BAD = [
    dict(sigma=-1.0),
    dict(n=1.5),
    dict(n=2),
    dict(bogus=1),
    dict(ensemble="rate", sigma=1e-3),
    dict(ensemble="shear"),
    dict(strain=1.0, transient=2.0),
    dict(integrator="euler"),
    dict(dt=True),
]


@pytest.mark.parametrize("kw", BAD, ids=lambda kw: ",".join("%s=%s" % i for i in kw.items()))
def test_bad_input_is_a_value_error_with_the_cli_message(cli, tmp_path, kw):
    p = cli(tmp_path / "cli", kw, check=False)
    assert p.returncode == 2, p.stderr
    line = p.stderr.strip().splitlines()[-1]
    assert line.startswith("error: ")
    with pytest.raises(ValueError) as e:
        shearjam.run(out=tmp_path / "py", **kw)
    assert str(e.value) == line[len("error: "):]
    assert not (tmp_path / "py").exists(), "bad input wrote the folder"
    with pytest.raises(ValueError) as e2:
        shearjam.System(**kw)
    assert str(e2.value) == str(e.value)


def test_a_value_of_another_type_is_a_type_error():
    with pytest.raises(TypeError, match="rho = \\[0.8\\]"):
        shearjam.run(rho=[0.8])


def test_none_leaves_a_key_unset_and_numpy_scalars_are_numbers():
    assert shearjam.resolve_config(dt=None, strain=None) == shearjam.resolve_config()
    assert shearjam.resolve_config(n=np.int64(64), rho=np.float64(0.8)) == \
        shearjam.resolve_config(n=64, rho=0.8)
    assert "n = 64\n" in shearjam.resolve_config(n=64)


def test_ctrl_c_stops_the_run_with_a_checkpoint(tmp_path):
    # A point of minutes; SIGINT after half a second, as Ctrl-C in a notebook.
    timer = threading.Timer(0.5, os.kill, (os.getpid(), signal.SIGINT))
    timer.start()
    t0 = time.monotonic()
    try:
        with pytest.raises(KeyboardInterrupt) as e:
            shearjam.run(out=tmp_path / "long", n=1024, strain=200.0, allow_long=True)
    finally:
        timer.cancel()
    assert time.monotonic() - t0 < 20
    assert "checkpoint written in %s" % (tmp_path / "long") in str(e.value)
    assert (tmp_path / "long" / "checkpoint").exists()
    assert not (tmp_path / "long" / "summary.json").exists()


def test_run_releases_the_gil():
    # While a run works in one thread, Python code runs in another: counted
    # from the moment the run starts until it ends (with the GIL held, the
    # counting thread could not run in between).
    started, done = threading.Event(), threading.Event()
    result = {}

    def work():
        started.set()
        result["run"] = shearjam.run(n=256, rho=0.84, sigma=1e-3, strain=0.5, transient=0.1,
                                     sample_every=1000, frame_every=0.0)
        done.set()

    t = threading.Thread(target=work)
    t.start()
    started.wait()
    count = 0
    while not done.is_set():
        count += 1
    t.join()
    assert result["run"].summary["status"] == "done"
    assert count > 50000, "only %d loop turns while the run ran" % count


def test_an_interrupted_run_resumes_with_the_cli_to_the_uninterrupted_result(cli, shearjam_bin, tmp_path):
    import subprocess

    cfg = dict(n=256, rho=0.84, sigma=1e-3, strain=8.0, transient=1.0, sample_every=50, seed=4)
    timer = threading.Timer(0.3, os.kill, (os.getpid(), signal.SIGINT))
    timer.start()
    try:
        with pytest.raises(KeyboardInterrupt):
            shearjam.run(out=tmp_path / "py", **cfg)
    finally:
        timer.cancel()
    assert not (tmp_path / "py" / "summary.json").exists()
    p = subprocess.run([str(shearjam_bin), "run", "--quiet", "--resume", str(tmp_path / "py")],
                       capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    cli(tmp_path / "cli", cfg)
    for name in ["summary.json", "timeseries.csv", "gx.csv", "final.xyz"]:
        assert (tmp_path / "py" / name).read_bytes() == (tmp_path / "cli" / name).read_bytes(), name
    assert shearjam.load_run(tmp_path / "py").summary["status"] == "done"
