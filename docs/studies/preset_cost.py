#!/usr/bin/env python3
"""Estimated wall time of a `shearjam reproduce` preset, from a finished run
of another (smaller) one.

The cost of a state point is its strain target times its steps per unit
strain times the cost of a step. Steps per unit strain are `1 / (dt
gamma-dot)`: with ROS2, whose automatic dt (about 0.2) does not depend on N,
they depend on the state point (rho, sigma) but hardly on N, so a finished
quick run (N = 256) gives them for every (rho, sigma) of the preset
(log-log interpolation in sigma at each measured density, log-linear in rho
between the two measured densities around the preset's; a point that jammed
at N = 256 takes the steps of the nearest flowing point at the same sigma and
a lower density, so the estimate is a lower bound there: larger systems
jam less and flow slowly). A step costs N times the measured nanoseconds per
particle-step (`--ns-ros2`, `--ns-heun`; from `shearjam bench` and the
instruction ratio of the two steps). Heun's steps per unit strain are ROS2's
times `dt_ros2 / dt_heun(N)`, with Heun's automatic dt `dt_heun_n / N`
(measured: 4.2 at N = 256, 4.5 at 1024 and 2048, rho = 0.83-0.84).

    python3 docs/studies/preset_cost.py --preset FULL --from runs/quick/sweep
"""
import argparse
import bisect
import csv
import json
import math
import re
import subprocess
import tempfile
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
    return m.group(1).strip().strip('"') if m else None


def measured(sweeps):
    """(rho, sigma) -> steps per unit strain of the finished points of the
    sweeps (None for a jammed one); where several N ran one (rho, sigma),
    the largest N that flowed (closest to the preset's sizes)."""
    best = {}
    for sweep in sweeps:
        for point in (Path(sweep) / "points").iterdir():
            f = point / "summary.json"
            if not f.exists():
                continue
            s = json.loads(f.read_text())
            sps = None if s.get("jammed") or not s.get("strain") else s["steps"] / s["strain"]
            key = (round(s["rho"], 6), s["sigma"])
            rank = (sps is not None, s["n"])
            if key not in best or rank > best[key][0]:
                best[key] = (rank, sps)
    return {k: v for k, (_, v) in best.items()}


def at_density(table, r, sigma):
    """Steps per unit strain at measured density r, log-log interpolated
    (or extrapolated from the two nearest stresses) in sigma; None if no
    point flowed there."""
    pts = sorted((s, v) for (rr, s), v in table.items() if rr == r and v)
    if not pts:
        return None
    xs = [math.log(s) for s, _ in pts]
    ys = [math.log(v) for _, v in pts]
    if len(pts) == 1:
        return math.exp(ys[0])
    x = math.log(sigma)
    k = min(max(bisect.bisect_left(xs, x), 1), len(xs) - 1)
    t = (x - xs[k - 1]) / (xs[k] - xs[k - 1])
    return math.exp(ys[k - 1] + t * (ys[k] - ys[k - 1]))


def steps_per_strain(table, rho, sigma):
    """Between two measured densities, log-linear in rho; at or outside
    them, the nearest (a jammed nearest density: the next lower one)."""
    rhos = sorted({r for r, _ in table})
    lo = [r for r in rhos if r <= rho]
    hi = [r for r in rhos if r >= rho]
    if lo and hi and lo[-1] != hi[0]:
        a, b = lo[-1], hi[0]
        va, vb = at_density(table, a, sigma), at_density(table, b, sigma)
        if va and vb:
            t = (rho - a) / (b - a)
            return math.exp((1 - t) * math.log(va) + t * math.log(vb)), f"{a}-{b}"
    near = min(rhos, key=lambda r: abs(r - rho))
    for r in [near] + [r for r in sorted(rhos, reverse=True) if r < near]:
        v = at_density(table, r, sigma)
        if v:
            return v, r
    return None, None


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--preset", default="FULL", help="the constant's name in reproduce.rs")
    p.add_argument("--from", dest="sweep", required=True, action="append",
                   help="a finished sweep folder (e.g. runs/quick/sweep); repeat to combine several")
    p.add_argument("--bin", default=str(ROOT / "target" / "release" / "shearjam"))
    p.add_argument("--ns-ros2", type=float, default=40.6, help="ns per particle-step of a ROS2 step")
    p.add_argument("--ns-heun", type=float, default=29.9, help="ns per particle-step of a Heun step")
    p.add_argument("--dt-ros2", type=float, default=0.2)
    p.add_argument("--dt-heun-n", type=float, default=4.5)
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--csv", help="write the per-point estimate here")
    a = p.parse_args()
    table = measured(a.sweep)
    with tempfile.TemporaryDirectory() as tmp:
        f = Path(tmp) / "preset.toml"
        f.write_text(preset_text(a.preset))
        subprocess.run([a.bin, "sweep", "plan", str(f), "--out", str(Path(tmp) / "plan")],
                       check=True, capture_output=True)
        rows = []
        for point in sorted((Path(tmp) / "plan" / "points").iterdir()):
            c = (point / "config.toml").read_text()
            n, rho, sigma = int(toml_value(c, "n")), float(toml_value(c, "rho")), float(toml_value(c, "sigma"))
            strain = float(toml_value(c, "strain"))
            sps, used = steps_per_strain(table, rho, sigma)
            if sps is None:
                raise SystemExit(f"no flowing point near rho = {rho}, sigma = {sigma} in {a.sweep}")
            ros2 = strain * sps * n * a.ns_ros2 * 1e-9
            heun = strain * sps * (a.dt_ros2 / (a.dt_heun_n / n)) * n * a.ns_heun * 1e-9
            rows.append({"n": n, "rho": rho, "sigma": sigma, "from_rho": used,
                         "steps_per_strain": sps, "ros2_s": ros2, "heun_s": heun})
    r, h = sum(x["ros2_s"] for x in rows), sum(x["heun_s"] for x in rows)
    print(f"preset {a.preset}: {len(rows)} points, steps per strain from {', '.join(a.sweep)}")
    print(f"ROS2: {r / 3600:.1f} core-hours, {r / 3600 / a.jobs:.1f} h on {a.jobs} workers")
    print(f"Heun: {h / 3600:.0f} core-hours, {h / 86400 / a.jobs:.1f} days on {a.jobs} workers "
          f"({h / r:.0f}x)")
    if a.csv:
        with open(a.csv, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(rows[0].keys()))
            w.writeheader()
            w.writerows(rows)


if __name__ == "__main__":
    main()
