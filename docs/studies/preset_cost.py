#!/usr/bin/env python3
"""Estimated wall time of a `shearjam reproduce` preset, from short probes.

Plans the preset's sweep (the preset text is read from host/src/reproduce.rs,
so it is the one the binary runs), runs every point for a short strain from
its own start with the preset's integrator, and measures two things per
point: the steps per unit strain late in the probe (from timeseries.csv) and
the wall time per step (from run.log). The estimate for the whole preset is
then

    sum over points of  strain target * steps per strain * seconds per step

on one core; with J workers (the sweep runs points in parallel) divide by J.
A point that jams in its probe counts with the probe's own wall time (a run
that jams stops there). For Heun, whose time step shrinks as 1/N while
ROS2's does not, `--timing timing.csv` (from `integrators.py timing`, same
machine) gives the cost per unit of simulated time of Heun over ROS2 at each
N; the same physics means the same strain per unit time, so the Heun estimate
is the ROS2 one times that ratio (interpolated in log N).

    python3 docs/studies/preset_cost.py --preset FULL --out /tmp/cost \\
        --timing docs/studies/timing/timing.csv
"""
import argparse
import csv
import json
import math
import re
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def preset_text(name):
    src = (ROOT / "host" / "src" / "reproduce.rs").read_text()
    m = re.search(r"pub const " + name + r': &str = r#"(.*?)"#;', src, re.S)
    if not m:
        raise SystemExit(f"no preset {name} in host/src/reproduce.rs")
    return m.group(1)


def toml_value(text, key):
    m = re.search(r"^" + key + r"\s*=\s*(.+)$", text, re.M)
    return m.group(1).strip() if m else None


def probe(binary, out, cfg, strain):
    """One short run of a planned point; steps per strain late in it, seconds
    per step, and whether it jammed."""
    summary = out / "summary.json"
    if not summary.exists():
        if out.exists():
            subprocess.run([binary, "run", "--resume", str(out), "--quiet"], check=False)
        else:
            sets = {"n": cfg["n"], "rho": cfg["rho"], "sigma": cfg["sigma"], "seed": cfg["seed"],
                    "integrator": cfg["integrator"], "jam_tol": cfg["jam_tol"], "strain": strain,
                    "transient": 0, "sample_every": 100, "frame_every": 0, "checkpoint_every": 600}
            args = [binary, "run", "--out", str(out), "--quiet"]
            for k, v in sets.items():
                if v is not None:
                    args += ["--set", f"{k}={v}"]
            subprocess.run(args, check=False)
    s = json.loads(summary.read_text())
    wall = sum(float(l.split()[1]) for l in (out / "run.log").read_text().splitlines()
               if l.startswith("wall_seconds"))
    rows = list(csv.DictReader(open(out / "timeseries.csv")))
    late = [r for r in rows if float(r["strain"]) >= strain / 3]
    sps = None
    if len(late) >= 2:
        d = float(late[-1]["strain"]) - float(late[0]["strain"])
        if d > 0:
            sps = 100 * (len(late) - 1) / d
    return s, wall, sps


def ratio_at(timing, n):
    pts = sorted((r["n"], r["ratio"]) for r in timing)
    if n <= pts[0][0]:
        return pts[0][1]
    if n >= pts[-1][0]:
        return pts[-1][1]
    for (n0, r0), (n1, r1) in zip(pts, pts[1:]):
        if n0 <= n <= n1:
            t = (math.log(n) - math.log(n0)) / (math.log(n1) - math.log(n0))
            return math.exp((1 - t) * math.log(r0) + t * math.log(r1))


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--preset", default="FULL", help="the constant's name in reproduce.rs")
    p.add_argument("--out", required=True)
    p.add_argument("--bin", default=str(ROOT / "target" / "release" / "shearjam"))
    p.add_argument("--strain", type=float, default=0.1, help="each probe's strain")
    p.add_argument("--timing", help="integrators.py timing's timing.csv, for the Heun estimate")
    p.add_argument("--jobs", type=int, default=2, help="workers the estimate divides by")
    a = p.parse_args()
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    text = preset_text(a.preset)
    (out / "preset.toml").write_text(text)
    plan = out / "plan"
    if not plan.exists():
        subprocess.run([a.bin, "sweep", "plan", str(out / "preset.toml"), "--out", str(plan)], check=True)
    timing = None
    if a.timing:
        timing = [{"n": int(r["n"]), "ratio": float(r["heun_over_ros2_per_time"])}
                  for r in csv.DictReader(open(a.timing)) if r["heun_over_ros2_per_time"]]
    rows = []
    for point in sorted((plan / "points").iterdir()):
        cfg_text = (point / "config.toml").read_text()
        cfg = {k: toml_value(cfg_text, k) for k in
               ["n", "rho", "sigma", "seed", "integrator", "jam_tol", "strain"]}
        s, wall, sps = probe(a.bin, out / "probes" / point.name, cfg, a.strain)
        target = float(cfg["strain"])
        per_step = wall / max(s["steps"], 1)
        if s.get("jammed") or sps is None:
            seconds = wall
        else:
            seconds = target * sps * per_step
        row = {"point": point.name, "n": int(cfg["n"]), "rho": float(cfg["rho"]),
               "sigma": float(cfg["sigma"]), "jammed": bool(s.get("jammed")),
               "steps_per_strain": sps, "us_per_step": 1e6 * per_step, "estimate_s": seconds}
        if timing:
            row["heun_estimate_s"] = seconds * ratio_at(timing, row["n"])
        rows.append(row)
        print(row, flush=True)
    total = sum(r["estimate_s"] for r in rows)
    lines = [f"preset {a.preset}: {len(rows)} points, probes of strain {a.strain}",
             f"estimated: {total / 3600:.2f} core-hours, {total / 3600 / a.jobs:.2f} h on {a.jobs} workers"]
    if timing:
        heun = sum(r["heun_estimate_s"] for r in rows)
        lines.append(f"with Heun: {heun / 3600:.1f} core-hours, {heun / 3600 / a.jobs:.1f} h "
                     f"({heun / 86400 / a.jobs:.1f} days) on {a.jobs} workers")
    (out / "estimate.txt").write_text("\n".join(lines) + "\n")
    with open(out / "probes.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0].keys()))
        w.writeheader()
        w.writerows(rows)
    print("\n".join(lines))


if __name__ == "__main__":
    main()
