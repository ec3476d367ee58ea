"""shearjam from Python.

- ``run(**config)`` runs one state point in this process, through the code of
  ``shearjam run`` (same keys, same checks, same numbers), and returns a
  :class:`Run`; ``run(resume=DIR)`` continues an interrupted one, as
  ``shearjam run --resume DIR``.
- ``load_run(dir)`` reads a run folder the CLI wrote (the same :class:`Run`).
- ``load_sweep(dir)`` reads a sweep folder (``shearjam sweep plan``/``run``):
  a pandas DataFrame, or a dict of numpy arrays without pandas.
- ``System(**config)`` is the kernel for a loop of your own.

Installing the package also installs the ``shearjam`` command: the same
command line as the binary, run by this package's compiled module.

Configuration keys are those of ``shearjam run --help`` (``n``, ``rho``,
``ensemble``, ``sigma``, ``rate``, ``strain``, ``dt``, ``seed``, ...); a value
of ``None`` means the key is not given. A bad key or value raises
``ValueError`` with the CLI's one-line message.
"""

import json
import math
import os
import tempfile

import numpy as np

from . import _shearjam
from ._shearjam import System

__all__ = ["run", "load_run", "load_sweep", "resolve_config", "System", "Run"]
__version__ = _shearjam.VERSION

_SUMMARY = "summary.json"
_TIMESERIES = "timeseries.csv"
_GX = "gx.csv"
_FINAL = "final.xyz"
_CONFIG = "config.toml"


class Run:
    """A finished run: what ``run`` returns and ``load_run`` reads.

    Attributes:
        summary: dict, the keys and values of ``summary.json`` (``null`` is
            ``None``).
        timeseries: dict of float64 numpy arrays, one per column of
            ``timeseries.csv`` (``time``, ``strain``, ``gamma_dot``,
            ``energy_per_particle``, ``pressure``, ``p_xy``,
            ``contact_number``, ``max_speed``).
        gx: dict of float64 arrays ``x``, ``g``, ``err`` (``gx.csv``; an
            empty cell is NaN).
        final: dict of the final configuration (``final.xyz``):
            ``positions`` (n, 2), ``radii`` (n,), ``box`` = [Lx, Ly, gamma]
            (gamma the Lees-Edwards tilt), ``strain`` (total), ``time``,
            ``step``.
        config: the resolved configuration, the text of ``config.toml``.
        path: the run folder, or None for a run in a temporary folder.
        status: ``summary["status"]``, "done" or "jammed".
    """

    def __init__(self, summary, timeseries, gx, final, config, path):
        self.summary = summary
        self.timeseries = timeseries
        self.gx = gx
        self.final = final
        self.config = config
        self.path = path

    @property
    def status(self):
        return self.summary.get("status")

    def __repr__(self):
        s = self.summary
        where = "" if self.path is None else " in %r" % str(self.path)
        return "<shearjam.Run n=%s %s status=%s inv_eta=%s%s>" % (
            s.get("n"),
            "sigma=%s" % s.get("sigma") if s.get("ensemble") == "stress" else "rate=%s" % s.get("rate"),
            s.get("status"),
            s.get("inv_eta"),
            where,
        )


def _columns(path):
    names, table = _shearjam.read_csv(os.fspath(path))
    return {name: np.ascontiguousarray(table[:, i]) for i, name in enumerate(names)}


def _resume_hint(d):
    return "shearjam.run(resume=%r) or `shearjam run --resume %s`" % (d, d)


def load_run(dir):
    """Reads the run folder ``dir`` (``shearjam run --out DIR``, or a sweep
    point) into a :class:`Run`. The folder must hold a finished run (its
    ``summary.json``); floats are read exactly. FileNotFoundError if it
    does not: the message says whether the folder is missing, holds an
    unfinished run (with a checkpoint: how to continue it) or no run."""
    d = os.fspath(dir)
    summary_path = os.path.join(d, _SUMMARY)
    if not os.path.isdir(d):
        raise FileNotFoundError("%s: no such folder" % d)
    if not os.path.isfile(summary_path):
        if os.path.isfile(os.path.join(d, "checkpoint")):
            raise FileNotFoundError(
                "%s: no %s there: the run has not finished; continue it with %s"
                % (d, _SUMMARY, _resume_hint(d))
            )
        raise FileNotFoundError(
            "%s: no %s and no checkpoint there: not a run folder" % (d, _SUMMARY)
        )
    with open(summary_path, encoding="utf-8") as f:
        summary = json.load(f)
    timeseries = _columns(os.path.join(d, _TIMESERIES))
    gx = _columns(os.path.join(d, _GX))
    snap = _shearjam.read_xyz(os.path.join(d, _FINAL))
    final = {
        "positions": np.column_stack([snap["x"], snap["y"]]),
        "radii": snap["radius"],
        "box": np.array([snap["lx"], snap["ly"], snap["gamma"]]),
        "strain": snap["strain"],
        "time": snap["time"],
        "step": snap["step"],
    }
    config_path = os.path.join(d, _CONFIG)
    config = None
    if os.path.isfile(config_path):
        with open(config_path, encoding="utf-8") as f:
            config = f.read()
    return Run(summary, timeseries, gx, final, config, dir)


def _finish(status, where, shown):
    """Raises the KeyboardInterrupt of a run interrupted in ``where`` (None:
    a temporary folder, deleted)."""
    if status == "interrupted":
        if where is None:
            raise KeyboardInterrupt(
                "the run was interrupted; it ran in a temporary folder, which is deleted: "
                "give run() an out= folder to keep an interrupted run and continue it"
            )
        raise KeyboardInterrupt(
            "the run was interrupted and its checkpoint written in %s: continue it with %s"
            % (shown, _resume_hint(shown))
        )
    if status == "interrupted after it finished":
        raise KeyboardInterrupt(
            "the run had finished when it was interrupted"
            + ("" if where is None else ": read it with shearjam.load_run(%r)" % shown)
        )


def run(out=None, *, resume=None, allow_unstable=False, allow_long=False, progress=False, **config):
    """Runs one state point with these configuration keys, as ``shearjam run
    --set KEY=VALUE ...`` would, and returns its :class:`Run`.

    ``out``: a new or empty folder for the CLI's files (config.toml,
    summary.json, timeseries.csv, gx.csv, final.xyz, trajectory.gsd, the
    checkpoint); without it the run goes to a temporary folder, deleted once
    read. ``allow_unstable``, ``allow_long``: the CLI's ``--allow-unstable``,
    ``--allow-long``. ``progress``: the CLI's progress line, on the
    process's stderr (in a notebook: the terminal that runs it, not the cell).

    ``resume=DIR`` (without ``out`` and keys) continues the interrupted run
    in DIR, as ``shearjam run --resume DIR`` does (the same code: the same
    checks, the same files, the same bits as a run never interrupted).

    The GIL is released while it runs. Ctrl-C stops it cleanly: the run
    writes its checkpoint and ``run`` raises KeyboardInterrupt, whose
    message names the folder and how to continue (``run(resume=OUT)``, or
    ``shearjam run --resume OUT``); Ctrl-C again while the checkpoint is
    written does not cut it short. Bad input raises ValueError with the
    CLI's message and writes nothing.
    """
    opts = dict(allow_unstable=allow_unstable, allow_long=allow_long, progress=progress)
    if resume is not None:
        if out is not None or config:
            given = (["out"] if out is not None else []) + sorted(config)
            raise ValueError(
                "resume=%s continues the run with the configuration it started with: "
                "give no out= and no keys (given: %s)" % (os.fspath(resume), ", ".join(given))
            )
        d = os.fspath(resume)
        _finish(_shearjam.resume_point(d, **opts), d, d)
        return load_run(resume)
    if out is not None:
        d = os.fspath(out)
        _finish(_shearjam.run_point(d, **opts, **config), d, d)
        return load_run(out)
    with tempfile.TemporaryDirectory(prefix="shearjam-") as tmp:
        where = os.path.join(tmp, "run")
        status = _shearjam.run_point(where, **opts, **config)
        _finish(status, None, where)
        result = load_run(where)
        result.path = None
        return result


class _Report(dict):
    """What ``System.step`` and ``System.measure`` return: a dict, whose
    retired keys raise a KeyError that names the new ones."""

    _RETIRED = {
        "energy": "energy_per_particle (U/N, as timeseries.csv's column and summary.json's "
                  "energy) or energy_total (U)",
        "contacts": "contact_number (z = 2 pairs / N, as timeseries.csv's column and "
                    "summary.json's contacts) or contact_pairs (the overlapping pairs)",
    }

    def __missing__(self, key):
        if key in self._RETIRED:
            raise KeyError("%r: a System's report has %s" % (key, self._RETIRED[key]))
        raise KeyError(key)


def resolve_config(**config):
    """The configuration these keys resolve to, as the text of the
    ``config.toml`` a run writes; raises ValueError as ``run`` does."""
    return _shearjam.resolve_config(**config)


# ---------------------------------------------------------------------------
# Sweeps
# ---------------------------------------------------------------------------


def _point_status(pdir, summary):
    if summary is not None:
        return summary.get("status")
    if os.path.exists(os.path.join(pdir, "failed")):
        return "failed"
    if os.path.exists(os.path.join(pdir, "checkpoint")):
        return "checkpointed"
    return "not started"


def _typed(values):
    """A column as a numpy array: bool when every value is a bool, int64 when
    every value is an int, float64 when every present value is a number
    (missing: NaN; an int column with a missing value is float64 too, as in
    pandas), else object with None for missing."""
    present = [v for v in values if v is not None]
    missing = len(present) < len(values)
    if not present:
        return np.full(len(values), np.nan)
    if all(isinstance(v, bool) for v in present):
        if not missing:
            return np.array(values, dtype=bool)
        return np.array(values, dtype=object)
    if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in present):
        if not missing and all(isinstance(v, int) for v in present):
            return np.array(values, dtype=np.int64)
        return np.array([math.nan if v is None else float(v) for v in values], dtype=np.float64)
    return np.array(values, dtype=object)


def load_sweep(dir, complete_only=False):
    """Reads the sweep folder ``dir`` (``shearjam sweep plan`` / ``sweep
    run``): one row per point of ``manifest.csv``, in index order.

    Columns: ``index``, ``id``, ``dir`` (the point's folder), ``status``
    ("done", "jammed", "failed", "checkpointed" or "not started"), the grid
    keys as planned (from each point's ``value.json``: exact grid values,
    good for grouping; ``rho`` there is the planned value, summary.json's is
    the packing's, equal up to rounding), then every other key of the
    points' ``summary.json``. Typed: booleans bool, integers int64, other
    numbers float64, strings object; a point without a summary (not run
    yet, failed) has NaN in the number columns and None in the others, and
    then an integer column is float64 and a bool column object (True, False,
    None). ``complete_only=True`` keeps only the finished points.

    Returns a pandas DataFrame when pandas can be imported, else a dict of
    numpy arrays (column name to array, in column order).
    """
    root = os.fspath(dir)
    manifest = os.path.join(root, "manifest.csv")
    if not os.path.isfile(manifest):
        raise FileNotFoundError("%s: no manifest.csv there: not a sweep folder (shearjam sweep plan)" % root)
    import csv

    with open(manifest, newline="", encoding="utf-8") as f:
        rows = list(csv.reader(f))
    header, rows = rows[0], rows[1:]
    if header[:2] != ["index", "id"]:
        raise ValueError("%s: expected the columns index,id,... (got %s)" % (manifest, ",".join(header)))
    grid_keys = header[2:]
    records = []
    summary_keys = []
    for row in rows:
        index, pid = int(row[0]), row[1]
        pdir = os.path.join(root, "points", pid)
        with open(os.path.join(pdir, "value.json"), encoding="utf-8") as f:
            value = json.load(f)
        summary = None
        spath = os.path.join(pdir, _SUMMARY)
        if os.path.isfile(spath):
            try:
                with open(spath, encoding="utf-8") as f:
                    summary = json.load(f)
            except ValueError:
                summary = None
        if complete_only and summary is None:
            continue
        if summary is not None:
            for k in summary:
                if k not in summary_keys and k not in grid_keys and k != "status":
                    summary_keys.append(k)
        records.append((index, pid, pdir, value, summary))
    columns = {
        "index": np.array([r[0] for r in records], dtype=np.int64),
        "id": np.array([r[1] for r in records], dtype=object),
        "dir": np.array([r[2] for r in records], dtype=object),
        "status": np.array([_point_status(r[2], r[4]) for r in records], dtype=object),
    }
    for k in grid_keys:
        columns[k] = _typed([r[3].get(k) for r in records])
    for k in summary_keys:
        columns[k] = _typed([None if r[4] is None else r[4].get(k) for r in records])
    try:
        import pandas
    except ImportError:
        return columns
    # Each column with its numpy dtype: object columns keep None (pandas
    # would otherwise infer a string dtype with NaN for the missing).
    return pandas.DataFrame({k: pandas.Series(v, dtype=v.dtype) for k, v in columns.items()})
