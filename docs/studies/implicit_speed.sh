#!/usr/bin/env bash
# Wall time per unit strain of integrator = "ros2-implicit" against ROS2 (the
# default), in one sitting: for each N a chain of prepared states (ROS2,
# automatic dt) at sigma = 1e-3, 1e-4, 1e-5 (and 1e-6 at N = 1024), each
# started from the last one's final.xyz, then from each prepared state one
# stretch of the same time with each integrator (docs/integrators.md, "How
# fast"). Prints one tab-separated row per stretch.
#
#   cargo build --release && docs/studies/implicit_speed.sh [WORKDIR] [N...]
#
# WORKDIR defaults to /tmp/implicit_speed. GX_EVERY=K samples g(x) every K
# ticks in the stretches (default: the key's default, 200 ticks = 20 time
# units), whose cost per unit time is the same for both integrators. The prepared states are short
# (relaxation after each change of stress is part of them), so the stretches
# compare the integrators on the same flow, not steady states.
set -euo pipefail
W=${1:-/tmp/implicit_speed}
shift || true
SIZES=${*:-"256 1024"}
B=${SHEARJAM:-target/release/shearjam}
RHO=${RHO:-0.83}
mkdir -p "$W"

# Prepare: ROS2 at SIGMA for time T from INIT.
prep() { # name sigma time [init]
    local out="$W/prep_$1"
    [ -f "$out/final.xyz" ] && return
    rm -rf "$out"
    local init=()
    [ -n "${4:-}" ] && init=(--set "init=$4")
    "$B" run -q --allow-long --out "$out" "${init[@]}" --set "sigma=$2" --set "time=$3" \
        --set transient=0 --set frame_every=0 2>/dev/null || true
}

# One stretch: integrator from the prepared state, time T; prints the row.
stretch() { # n sigma time prep integrator
    local out="$W/run_n$1_s$2_$5"
    rm -rf "$out"
    /usr/bin/time -f "%U %S" -o "$out.cpu" "$B" run -q --allow-long --out "$out" --set "init=$W/prep_$4/final.xyz" --set "sigma=$2" \
        --set "time=$3" --set transient=0 --set frame_every=0 --set "gx_every=${GX_EVERY:-200}" --set "integrator=\"$5\"" 2>/dev/null || true
    python3 - "$out" "$1" "$2" "$5" <<'PY'
import json, sys
out, n, sigma, integ = sys.argv[1:]
# CPU seconds of the run (user + system, /usr/bin/time).
cpu = sum(float(v) for v in open(out + ".cpu").read().split()[-2:])
s = json.load(open(out + "/summary.json"))
wall = [float(l.split()[1]) for l in open(out + "/run.log") if l.startswith("wall_seconds")][-1]
strain = s["strain"]
log = open(out + "/run.log").read().split()
def logged(key):  # the implicit integrator's counts, from run.log
    return int(log[len(log) - 1 - log[::-1].index(key) + 1]) if key in log else None
cg = logged("cg_iterations")
rej = logged("rejected_steps")
steps = s["steps"]
print("\t".join(str(v) for v in [
    n, sigma, integ, "%.0f" % s["time"], "%.4g" % strain, steps, "%.3g" % (s["time"] / steps),
    "%.3g" % (cg / (steps + rej)) if cg is not None else "-",
    "%.3g" % (rej / (steps + rej)) if rej is not None else "-",
    "%.4g" % s["inv_eta"], "%.4g" % s["energy"], "%.4g" % s["pressure"], "%.4g" % s["contacts"],
    "%.2f" % wall, "%.4g" % (wall / strain if strain > 0 else float("nan")),
    "%.2f" % cpu, "%.4g" % (cpu / strain if strain > 0 else float("nan")),
]))
PY
}

printf "N\tsigma\tintegrator\ttime\tstrain\tsteps\tdt_mean\tcg_per_try\trejected\tinv_eta\tenergy\tpressure\tcontacts\twall_s\twall_per_strain\tcpu_s\tcpu_per_strain\n"
for N in $SIZES; do
    # The first state from a random start at rho: sigma = 1e-3 to strain 1.
    if [ ! -f "$W/prep_n${N}_s1e-3/final.xyz" ]; then
        "$B" run -q --allow-long --out "$W/prep_n${N}_s1e-3" --set "n=$N" --set "rho=$RHO" \
            --set sigma=1e-3 --set strain=1 --set transient=0 --set frame_every=0 2>/dev/null || true
    fi
    prep "n${N}_s1e-4" 1e-4 10000 "$W/prep_n${N}_s1e-3/final.xyz"
    prep "n${N}_s1e-5" 1e-5 20000 "$W/prep_n${N}_s1e-4/final.xyz"
    for SIG in 1e-3 1e-4 1e-5; do
        case $SIG in 1e-3) T=1000 ;; 1e-4) T=2000 ;; 1e-5) T=10000 ;; esac
        for I in ros2 ros2-implicit; do stretch "$N" "$SIG" "$T" "n${N}_s${SIG}" "$I"; done
    done
    if [ "$N" = 1024 ] && [ -z "${NO_1E6:-}" ]; then
        prep "n${N}_s1e-6" 1e-6 10000 "$W/prep_n${N}_s1e-5/final.xyz"
        for I in ros2 ros2-implicit; do stretch "$N" 1e-6 10000 "n${N}_s1e-6" "$I"; done
    fi
done
