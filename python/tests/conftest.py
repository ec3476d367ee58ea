"""Fixtures of the shearjam Python tests: the `shearjam` binary to compare
with (SHEARJAM_BIN, else target/release/shearjam of this checkout)."""

import json
import os
import subprocess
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
