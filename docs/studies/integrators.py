#!/usr/bin/env python3
"""Heun against ROS2 (the strain-implicit W-method) in the stress ensemble.

Two studies, each writing a CSV and a Markdown table (and a figure when
matplotlib is installed) into OUT:

  dt     inv_eta, pressure, energy, contacts and xi against dt: Heun at its
         automatic dt, ROS2 at fixed dts from there up to its own limit and
         at its automatic dt, several seeds per point, mean +- the error of
         the mean over seeds (the seed-to-seed spread, which includes each
         run's own statistical error).
  timing wall time per unit time and per unit strain against N for both
         integrators (same machine, same sitting, the same steady start at
         each N), from each run's own step count and the wall seconds in its
         run.log.

    python3 docs/studies/integrators.py dt --out docs/studies/dt
    python3 docs/studies/integrators.py timing --out docs/studies/timing
    python3 docs/studies/integrators.py merge --out ALL DIR1 DIR2 ...

Every run is a plain `shearjam run` (the binary from `cargo build
--release`, or --bin); a finished run folder is reused, so an interrupted
study continues where it stopped.
"""
import argparse
import csv
import json
import math
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
QUANTITIES = ["inv_eta", "pressure", "energy", "contacts", "xi"]


def run(binary, out, sets):
    """Runs one state point into `out` (reused when finished); its summary
    and wall seconds."""
    summary = out / "summary.json"
    if not summary.exists():
        if out.exists():
            subprocess.run([binary, "run", "--resume", str(out), "--quiet"], check=True)
        else:
            args = [binary, "run", "--out", str(out), "--quiet"]
            for k, v in sets.items():
                args += ["--set", f"{k}={v}"]
            subprocess.run(args, check=True)
    s = json.loads(summary.read_text())
    wall = 0.0
    for line in (out / "run.log").read_text().splitlines():
        if line.startswith("wall_seconds"):
            wall += float(line.split()[1])
    return s, wall


def mean_err(values):
    v = [x for x in values if x is not None and math.isfinite(x)]
    if not v:
        return None, None
    m = sum(v) / len(v)
    if len(v) < 2:
        return m, None
    var = sum((x - m) ** 2 for x in v) / (len(v) - 1)
    return m, math.sqrt(var / len(v))


def dt_study(a):
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for n in a.n:
        for rho in a.rho:
            for sigma in a.sigma:
                base = {
                    "n": n, "rho": rho, "sigma": sigma, "strain": a.strain,
                    "transient": a.transient, "sample_every": 1000,
                    "frame_every": 0, "checkpoint_every": 600,
                }
                # "cont": Heun again at its automatic dt, from its own final
                # state, the protocol of the fixed-dt ROS2 runs (which start
                # there too): it separates the start from the integrator.
                cases = ([("heun", None)] + [("heun", "cont")] * a.continued
                         + [("ros2", dt) for dt in a.dts] + [("ros2", None)])
                cases = [c for c in cases if c[0] in a.integrators]
                for integ, dt in cases:
                    results = []
                    for seed in range(a.first_seed, a.first_seed + a.seeds):
                        sets = dict(base, seed=seed, integrator=f'"{integ}"')
                        if dt is not None:
                            # A fixed dt starts from the Heun run's final
                            # state of the same seed: the stability check
                            # of a random start (large overlaps) would
                            # refuse it, rightly.
                            heun = f"n{n}_rho{rho}_s{sigma}_heun_dtauto_seed{seed}"
                            del sets["n"], sets["rho"], sets["seed"]
                            sets["init"] = f'"{out / "runs" / heun / "final.xyz"}"'
                            if dt != "cont":
                                sets["dt"] = dt
                        tag = f"n{n}_rho{rho}_s{sigma}_{integ}_dt{dt or 'auto'}_seed{seed}"
                        s, wall = run(a.bin, out / "runs" / tag, sets)
                        results.append((s, wall))
                    row = {"n": n, "rho": rho, "sigma": sigma, "integrator": integ,
                           "dt": mean_err([s["dt"] for s, _ in results])[0],
                           "dt_rule": {None: "auto", "cont": "auto, continued"}.get(dt, "fixed"),
                           "seeds": len(results),
                           "jammed": sum(bool(s["jammed"]) for s, _ in results),
                           "steps_per_strain": mean_err([s["steps"] / s["strain"] for s, _ in results])[0],
                           "power_balance_rel": mean_err([s["power_balance_rel"] for s, _ in results])[0]}
                    for q in QUANTITIES:
                        m, e = mean_err([s[q] for s, _ in results if not s["jammed"]])
                        row[q], row[q + "_err"] = m, e
                    rows.append(row)
                    print(row, flush=True)
    write_table(out / "dt_study.csv", out / "dt_study.md", rows,
                ["n", "rho", "sigma", "integrator", "dt_rule", "dt", "seeds", "jammed"]
                + sum([[q, q + "_err"] for q in QUANTITIES], [])
                + ["power_balance_rel", "steps_per_strain"])
    plot_dt(rows, out / "dt_study.png")


def timing(a):
    """Both integrators from the same steady state at each N (a ROS2 run of
    strain --prep-strain from the random start: the timed runs average from
    their first step, and an automatic dt does not grow while a run averages,
    so a start still in the fast flow of the random start would keep dt
    small; at N = 4096 strain 1 is not enough), Heun for a strain that shrinks as 1/N
    (its cost per unit strain grows as N^2), ROS2 for strain 1. The wall
    time per unit of simulated time is the clean comparison (the strain a
    short window covers fluctuates with the flow); per unit strain it is that
    over the run's mean strain rate."""
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    base = {"rho": a.rho[0], "sigma": a.sigma[0], "transient": 0.0, "seed": 1,
            "sample_every": 1000, "frame_every": 0, "checkpoint_every": 600}
    for n in a.n:
        prep, _ = run(a.bin, out / "runs" / f"n{n}_prep",
                      dict(base, n=n, strain=a.prep_strain, integrator='"ros2"'))
        start = out / "runs" / f"n{n}_prep" / "final.xyz"
        for integ in ["heun", "ros2"]:
            strain = a.heun_strain * 256 / n if integ == "heun" else a.strain
            sets = dict(base, strain=strain, integrator=f'"{integ}"', init=f'"{start}"')
            del sets["rho"], sets["seed"]
            s, wall = run(a.bin, out / "runs" / f"n{n}_{integ}", sets)
            rows.append({"n": n, "integrator": integ, "dt": s["dt"], "steps": s["steps"],
                         "strain": s["strain"], "time": s["time"], "wall_s": wall,
                         "us_per_step": 1e6 * wall / s["steps"],
                         "wall_per_time_s": wall / s["time"],
                         "wall_per_strain_s": wall / s["strain"]})
            print(rows[-1], flush=True)
    by = {(r["n"], r["integrator"]): r for r in rows}
    for r in rows:
        h = by.get((r["n"], "heun"))
        ros2 = r["integrator"] == "ros2" and h
        r["heun_over_ros2_per_time"] = h["wall_per_time_s"] / r["wall_per_time_s"] if ros2 else None
        r["heun_over_ros2_per_strain"] = h["wall_per_strain_s"] / r["wall_per_strain_s"] if ros2 else None
    write_table(out / "timing.csv", out / "timing.md", rows,
                ["n", "integrator", "dt", "steps", "strain", "time", "wall_s", "us_per_step",
                 "wall_per_time_s", "wall_per_strain_s", "heun_over_ros2_per_time",
                 "heun_over_ros2_per_strain"])


def merge(a):
    """One table and one figure from several dt studies' dt_study.csv."""
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    rows, cols = [], None
    for d in a.dirs:
        with open(Path(d) / "dt_study.csv") as f:
            r = csv.DictReader(f)
            cols = cols or r.fieldnames
            for row in r:
                rows.append({k: num(v) for k, v in row.items()})
    write_table(out / "dt_study.csv", out / "dt_study.md", rows, cols)
    plot_dt(rows, out / "dt_study.png")


def num(v):
    if v == "":
        return None
    try:
        x = float(v)
        return int(x) if x.is_integer() and "." not in v and "e" not in v else x
    except ValueError:
        return v


def fmt(v):
    if v is None:
        return ""
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def write_table(csv_path, md_path, rows, cols):
    with open(csv_path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=cols, extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow({c: ("" if r.get(c) is None else r.get(c)) for c in cols})
    with open(md_path, "w") as f:
        f.write("| " + " | ".join(cols) + " |\n|" + "---|" * len(cols) + "\n")
        for r in rows:
            f.write("| " + " | ".join(fmt(r.get(c)) for c in cols) + " |\n")


def plot_dt(rows, path):
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("matplotlib not installed: no figure", file=sys.stderr)
        return
    groups = sorted({(r["n"], r["rho"], r["sigma"]) for r in rows})
    quantities = [("inv_eta", "inverse viscosity"), ("pressure", "pressure"),
                  ("contacts", "contact number")]
    fig, axes = plt.subplots(1, 3, figsize=(13, 4.2))
    for gi, (n, rho, sigma) in enumerate(groups):
        g = [r for r in rows if (r["n"], r["rho"], r["sigma"]) == (n, rho, sigma)
             and r["inv_eta"] is not None]
        ref = [r for r in g if r["integrator"] == "heun" and r["dt_rule"] == "auto"]
        if not ref:
            continue
        ref = ref[0]
        label = f"N={n}, rho={rho}, sigma={sigma:g}"
        # Side by side within a group, so the bars do not hide each other.
        shift = 1.0 + 0.03 * (gi - (len(groups) - 1) / 2)
        for ax, (q, _) in zip(axes, quantities):
            def rel(r):
                e = math.hypot((r[q + "_err"] or 0) / r[q], (ref[q + "_err"] or 0) / ref[q])
                return r[q] / ref[q], e * r[q] / ref[q]
            fixed = sorted([r for r in g if r["integrator"] == "ros2" and r["dt_rule"] == "fixed"],
                           key=lambda r: r["dt"])
            v = [rel(r) for r in fixed]
            line = ax.errorbar([r["dt"] * shift for r in fixed], [x for x, _ in v],
                               yerr=[e for _, e in v], marker="o", ms=4, capsize=2,
                               label=f"ROS2 fixed dt, {label}")
            c = line[0].get_color()
            for r in g:
                if r is ref or r in fixed:
                    continue
                x, e = rel(r)
                marker = "*" if r["integrator"] == "ros2" else "s"
                ax.errorbar([r["dt"] * shift], [x], yerr=[e], marker=marker, ms=7, mfc="none",
                            color=c, ls="none", capsize=2)
            ax.errorbar([ref["dt"] * shift], [1.0], yerr=[(ref[q + "_err"] or 0) / ref[q]],
                        marker="D", color=c, ls="none", capsize=2)
    for ax, (_, name) in zip(axes, quantities):
        ax.axhline(1.0, color="grey", lw=0.8)
        ax.set_xscale("log")
        ax.set_xlabel("time step dt")
        ax.set_ylabel(f"{name} / Heun's (automatic dt)")
    axes[0].legend(fontsize=6)
    fig.suptitle("Against Heun at its automatic dt (diamonds, random start): ROS2 at fixed dt (circles, "
                 "continued from Heun's end), Heun continued (open squares), ROS2 automatic (open stars); "
                 "mean over seeds", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("study", choices=["dt", "timing", "merge"])
    p.add_argument("dirs", nargs="*", help="merge: the dt studies' folders")
    p.add_argument("--out", required=True)
    p.add_argument("--bin", default=str(ROOT / "target" / "release" / "shearjam"))
    p.add_argument("--n", type=int, nargs="+", default=None)
    p.add_argument("--rho", type=float, nargs="+", default=[0.83])
    p.add_argument("--sigma", type=float, nargs="+", default=[1e-3])
    p.add_argument("--dts", type=float, nargs="+", default=[0.02, 0.05, 0.1, 0.2])
    p.add_argument("--seeds", type=int, default=4)
    p.add_argument("--first-seed", type=int, default=1)
    p.add_argument("--integrators", nargs="+", default=["heun", "ros2"],
                   help="which integrators' runs to make (heun first: the fixed-dt ROS2 runs start from its final states)")
    p.add_argument("--continued", action="store_true",
                   help="dt: also Heun continued from its own final state (the fixed-dt ROS2 runs' start)")
    p.add_argument("--strain", type=float, default=4.0)
    p.add_argument("--transient", type=float, default=1.0)
    p.add_argument("--prep-strain", type=float, default=3.0,
                   help="timing: the ROS2 run from the random start that makes each N's steady start")
    p.add_argument("--heun-strain", type=float, default=1.0,
                   help="timing: Heun's strain at N = 256 (scaled as 256/N)")
    a = p.parse_intermixed_args()
    if a.study == "merge":
        merge(a)
    elif a.study == "dt":
        a.n = a.n or [256, 1024]
        dt_study(a)
    else:
        a.n = a.n or [256, 512, 1024, 2048, 4096]
        if a.rho == [0.83]:
            a.rho = [0.84]
        if a.strain == 4.0:
            a.strain = 1.0
        timing(a)


if __name__ == "__main__":
    main()
