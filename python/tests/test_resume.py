"""Ctrl-C in Python and `shearjam.run(resume=DIR)`: a real SIGINT to a child
Python process running `shearjam.run`, sent once the run has written rows
(no other timing), and the interrupted run continued from Python and by the
binary to the same bytes."""

import shutil
import signal
import subprocess
import sys
import textwrap

import pytest

import shearjam
from conftest import wait_for_rows

# A child that runs one point and reports its KeyboardInterrupt.
CHILD = textwrap.dedent("""
    import sys, shearjam
    out = None if sys.argv[1] == "-" else sys.argv[1]
    cfg = eval(sys.argv[2])
    try:
        shearjam.run(out, **cfg)
    except KeyboardInterrupt as e:
        print("KeyboardInterrupt: %s" % e, flush=True)
        sys.exit(7)
    print("finished", flush=True)
""")

LONG = dict(n=1024, strain=200.0, sample_every=10, allow_long=True)
# Seconds on a busy core: the rest after an interrupt is what the resumes run.
SHORT = dict(n=128, rho=0.84, sigma=1e-3, strain=3.0, transient=0.5, sample_every=20, seed=4)
FILES = ["config.toml", "summary.json", "timeseries.csv", "gx.csv", "final.xyz",
         "trajectory.gsd"]


def interrupt_child(tmp_path, out, cfg, rows_in, env=None):
    """Runs CHILD for `out` and `cfg`, sends SIGINT once `rows_in` (a
    timeseries.csv, or a callable giving it) has rows; returns the child's
    exit code, stdout and stderr."""
    p = subprocess.Popen([sys.executable, "-c", CHILD, "-" if out is None else str(out), repr(cfg)],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    try:
        wait_for_rows(rows_in, p)
        p.send_signal(signal.SIGINT)
        stdout, stderr = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    return p.returncode, stdout, stderr


def test_the_keyboard_interrupt_names_the_checkpoint_and_how_to_resume(tmp_path):
    out = tmp_path / "long"
    code, stdout, stderr = interrupt_child(tmp_path, out, LONG, out / "timeseries.csv")
    assert code == 7, (stdout, stderr)
    msg = stdout.strip()
    assert msg.startswith("KeyboardInterrupt: "), msg
    assert str(out) in msg and "checkpoint" in msg, msg
    assert "shearjam.run(resume=%r)" % str(out) in msg, msg
    assert "shearjam run --resume %s" % out in msg, msg
    assert (out / "checkpoint").is_file()
    assert not (out / "summary.json").exists()


def test_the_keyboard_interrupt_of_a_temporary_run_says_it_is_gone(tmp_path):
    import os

    tmp = tmp_path / "tmp"
    tmp.mkdir()
    env = dict(os.environ, TMPDIR=str(tmp))

    def timeseries():
        # run() without out: a folder shearjam-*/run under TMPDIR.
        found = list(tmp.glob("shearjam-*/run/timeseries.csv"))
        return found[0] if found else None

    code, stdout, stderr = interrupt_child(tmp_path, None, LONG, timeseries, env=env)
    assert code == 7, (stdout, stderr)
    assert "temporary folder" in stdout and "out=" in stdout, stdout
    assert "--resume" not in stdout, stdout
    assert list(tmp.iterdir()) == [], "the temporary folder was left"


@pytest.fixture(scope="module")
def interrupted(tmp_path_factory):
    """A run of SHORT interrupted by SIGINT from Python (a checkpoint, no
    summary)."""
    tmp = tmp_path_factory.mktemp("interrupted")
    out = tmp / "run"
    code, stdout, stderr = interrupt_child(tmp, out, SHORT, out / "timeseries.csv")
    assert code == 7, (stdout, stderr)
    assert (out / "checkpoint").is_file() and not (out / "summary.json").exists()
    return out


def test_run_resume_continues_to_the_bytes_of_the_clis_resume(interrupted, shearjam_bin, cli,
                                                              tmp_path):
    by_cli, by_py = tmp_path / "cli", tmp_path / "py"
    shutil.copytree(interrupted, by_cli)
    shutil.copytree(interrupted, by_py)
    p = subprocess.run([str(shearjam_bin), "run", "--quiet", "--resume", str(by_cli)],
                       capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    res = shearjam.run(resume=by_py)
    assert res.status == "done" and res.path == by_py
    for name in FILES:
        assert (by_py / name).read_bytes() == (by_cli / name).read_bytes(), name
    # And both are the run never interrupted.
    cli(tmp_path / "whole", SHORT)
    for name in ["summary.json", "timeseries.csv", "gx.csv", "final.xyz"]:
        assert (by_py / name).read_bytes() == (tmp_path / "whole" / name).read_bytes(), name


def test_run_resume_refuses_as_the_cli_does(tmp_path, shearjam_bin, interrupted):
    with pytest.raises(ValueError, match="give no out= and no keys"):
        shearjam.run(resume=interrupted, n=64)
    with pytest.raises(ValueError, match="give no out="):
        shearjam.run(tmp_path / "x", resume=interrupted)
    missing = tmp_path / "missing"
    p = subprocess.run([str(shearjam_bin), "run", "--resume", str(missing)],
                       capture_output=True, text=True)
    assert p.returncode == 2
    with pytest.raises(ValueError) as e:
        shearjam.run(resume=missing)
    assert "error: %s" % e.value == p.stderr.strip().splitlines()[-1]


def test_load_run_of_an_interrupted_run_says_how_to_continue(interrupted):
    with pytest.raises(FileNotFoundError) as e:
        shearjam.load_run(interrupted)
    assert "not finished" in str(e.value)
    assert "shearjam.run(resume=%r)" % str(interrupted) in str(e.value)
