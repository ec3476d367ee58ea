"""Fixtures of the shearjam Python tests: the `shearjam` binary to compare
with (SHEARJAM_BIN, else target/release/shearjam of this checkout), and the
`shearjam` command the installed wheel put beside this Python."""

import json
import os
import subprocess
import sysconfig
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="session")
def shearjam_bin():
    path = Path(os.environ.get("SHEARJAM_BIN", ROOT / "target" / "release" / "shearjam"))
    if not path.is_file():
        pytest.fail(
            "no shearjam binary at %s: build it with `cargo build --release` "
            "or set SHEARJAM_BIN" % path
        )
    return path


@pytest.fixture(scope="session")
def shearjam_cmd():
    """The console script `shearjam` of the installed package: in the
    scripts folder of this Python's environment."""
    path = Path(sysconfig.get_path("scripts")) / "shearjam"
    if not path.is_file():
        pytest.fail(
            "no shearjam command at %s: the installed package did not install its "
            "console script (pip install the wheel into this environment)" % path
        )
    return path


def wait_for_rows(path, proc, rows=2, timeout=300):
    """Waits until the CSV file `path` (a run's timeseries.csv; or a
    callable that gives its path, or None while there is none) holds `rows`
    rows below its header, while `proc` runs; fails if `proc` ends first.
    (`timeout` only keeps a broken run from hanging the tests.)"""
    t0 = time.monotonic()
    while True:
        try:
            where = path() if callable(path) else path
            if where is None:
                raise FileNotFoundError
            with open(where, "rb") as f:
                if f.read().count(b"\n") > rows:
                    return
        except FileNotFoundError:
            pass
        if proc.poll() is not None:
            out, err = proc.communicate()
            raise AssertionError("the process ended (%s) before %s had %d rows: %s %s"
                                 % (proc.returncode, path, rows, out, err))
        if time.monotonic() - t0 > timeout:
            raise AssertionError("%s: no %d rows after %d s" % (path, rows, timeout))
        time.sleep(0.02)


def cli_run(shearjam_bin, out, config, check=True):
    """`shearjam run --quiet --out OUT --set KEY=VALUE ...` for the dict
    `config` (values as TOML literals: strings quoted)."""
    args = [str(shearjam_bin), "run", "--quiet", "--out", str(out)]
    for key, value in config.items():
        args += ["--set", "%s=%s" % (key, toml_literal(value))]
    p = subprocess.run(args, capture_output=True, text=True)
    if check and p.returncode != 0:
        raise AssertionError("shearjam run failed (%d): %s" % (p.returncode, p.stderr))
    return p


def toml_literal(value):
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return json.dumps(value)
    return repr(value)


@pytest.fixture
def cli(shearjam_bin):
    def go(out, config, check=True):
        return cli_run(shearjam_bin, out, config, check)

    return go
