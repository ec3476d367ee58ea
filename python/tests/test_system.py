"""shearjam.System: the kernel stepped by hand gives the run's numbers."""

import numpy as np
import pytest

import shearjam

from test_run import assert_same_bits, bits


# A fixed dt: the run's automatic dt follows the flow step by step, a
# System's stays what it was chosen as (or what it is set to).
@pytest.mark.parametrize("cfg", [
    dict(n=32, rho=0.84, sigma=2e-3, time=4.0, transient=0.0, sample_every=1, seed=5,
         dt=0.01),
    dict(n=32, rho=0.86, ensemble="rate", rate=1e-3, integrator="heun", time=6.0,
         transient=0.0, sample_every=1, seed=3, dt=0.02),
], ids=["stress-ros2-dt", "rate-heun-dt"])
def test_steps_reproduce_the_runs_timeseries(cfg):
    res = shearjam.run(**cfg)
    steps = res.summary["steps"]
    assert 50 < steps < 1000  # below the run's first stability re-check
    sys = shearjam.System(**cfg)
    assert bits(sys.dt) == bits(res.summary["dt"])
    assert sys.n == cfg["n"] and len(sys) == cfg["n"]
    inv_n = 1.0 / sys.n
    ts = res.timeseries
    assert len(ts["time"]) == steps
    for i in range(steps):
        m = sys.measure()
        assert bits(ts["time"][i]) == bits(sys.time)
        assert bits(ts["strain"][i]) == bits(m["strain"]) == bits(sys.strain)
        rep = sys.step()
        # The report's names are the time series' columns, with its values.
        for k in ["gamma_dot", "energy_per_particle", "pressure", "p_xy", "contact_number",
                  "max_speed"]:
            assert bits(ts[k][i]) == bits(rep[k]), "step %d: %s" % (i + 1, k)
        assert bits(rep["energy_per_particle"]) == bits(rep["energy_total"] * inv_n)
        assert bits(rep["contact_number"]) == bits(2.0 * rep["contact_pairs"] * inv_n)
        assert isinstance(rep["contact_pairs"], int)
        # measure() before the step is the state the step started from,
        # bit for bit.
        assert m["contact_pairs"] == rep["contact_pairs"]
        for k in ["energy_per_particle", "energy_total", "contact_number", "pressure", "p_xy",
                  "max_speed"]:
            assert bits(m[k]) == bits(rep[k]), "step %d: measure()'s %s" % (i + 1, k)
        assert bits(m["gamma_dot"]) == bits(rep["gamma_dot_start"])
        if cfg.get("ensemble") == "rate":
            assert m["gamma_dot"] == cfg["rate"]
    assert sys.steps == steps
    assert_same_bits(sys.positions, res.final["positions"], "final positions")
    assert_same_bits(sys.radius, res.final["radii"], "radii")
    assert_same_bits(sys.box, res.final["box"], "box")
    assert bits(sys.strain) == bits(res.summary["strain"])


def test_a_systems_automatic_dt_is_the_runs_first():
    cfg = dict(n=32, rho=0.84, sigma=2e-3, time=4.0, transient=0.0, sample_every=1, seed=5)
    res = shearjam.run(**cfg)
    sys = shearjam.System(**cfg)
    assert bits(sys.dt) == bits(res.timeseries["dt"][0])
    # The run's went on to follow the flow.
    assert res.summary["dt"] != sys.dt


def test_views_share_the_kernels_memory_and_are_read_only():
    sys = shearjam.System(n=64, rho=0.84, sigma=1e-3, seed=1)
    x = sys.x
    assert x.shape == (64,) and x.dtype == np.float64
    assert not x.flags.writeable
    with pytest.raises(ValueError):
        x[0] = 1.0
    assert np.shares_memory(x, sys.x)
    pos = sys.positions
    assert pos.shape == (64, 2) and not np.shares_memory(pos, x)
    before = x.copy()
    e0 = sys.measure()["energy_total"]
    sys.step(50)
    # The view shows the new state; the copy does not.
    assert not np.array_equal(x, before)
    assert_same_bits(x, sys.positions[:, 0], "x view")
    assert_same_bits(pos[:, 0], before, "copy")
    assert sys.measure()["energy_total"] < e0  # a random packing relaxes
    del sys
    assert np.isfinite(x).all()  # the view keeps the System alive
    radius = shearjam.System(n=16, rho=0.8).radius
    assert radius.min() == 0.5 and radius.max() == 0.7


def test_step_and_dt_refuse_bad_values():
    sys = shearjam.System(n=16, rho=0.8)
    with pytest.raises(ValueError, match="k = 0"):
        sys.step(0)
    with pytest.raises(ValueError, match="dt = -1"):
        sys.dt = -1.0
    sys.dt = 0.01
    assert sys.dt == 0.01
    with pytest.raises(ValueError, match="f64 only"):
        shearjam.System(n=16, scalar="f32")
    assert "n=16" in repr(sys)


def test_ctrl_c_stops_a_long_step_between_steps():
    import os
    import signal
    import threading

    sys = shearjam.System(n=256, rho=0.84, sigma=1e-3)
    timer = threading.Timer(0.3, os.kill, (os.getpid(), signal.SIGINT))
    timer.start()
    try:
        with pytest.raises(KeyboardInterrupt):
            sys.step(10**9)
    finally:
        timer.cancel()
    assert 0 < sys.steps < 10**9
    # Whole steps only: the system goes on.
    before = sys.steps
    sys.step(2)
    assert sys.steps == before + 2
    assert np.isfinite(sys.measure()["energy_total"])


def test_the_reports_names_say_per_particle_or_total():
    sys = shearjam.System(n=64, rho=0.84, sigma=1e-3, seed=1)
    for report in (sys.measure(), sys.step(3)):
        assert isinstance(report, dict)
        assert {"energy_per_particle", "energy_total", "contact_number",
                "contact_pairs"} <= set(report)
        # The names summary.json uses per particle are not totals here:
        # asked for, they name what to ask instead.
        for old, new in (("energy", "energy_per_particle"), ("contacts", "contact_number")):
            assert old not in report
            with pytest.raises(KeyError, match=new):
                report[old]
        assert report.get("energy") is None
