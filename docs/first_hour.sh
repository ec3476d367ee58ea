#!/usr/bin/env bash
# A new user's first hour, replayed: the README's commands as written, in a
# scratch folder (so that their relative `runs/...` folders land there, not
# in the repository), failing on any error:
#
#   1. the build (`cargo build --release`; reuses target/release),
#   2. the first run, `cargo run --release -- run --out runs/first`, which
#      must pass its own checks (no "checks failed" warning),
#   3. `shearjam plot run runs/first`, whose CSV must be plain CSV,
#   4. a small sweep (plan, run in the background, `sweep status` while it
#      runs, collect),
#   5. `shearjam --version`, `completions bash` and `man`,
#   6. the Python install in a fresh venv and python/README.md's blocks as
#      written (python/readme_example.py).
#
# Usage: docs/first_hour.sh            (from anywhere in the repository)
#   SHEARJAM_WHEEL=path/to.whl  install this wheel (with the README's extras)
#                               instead of building `./python` (CI passes the
#                               wheel it has just built)
#   FIRST_HOUR_KEEP=1           keep the scratch folder
# About a minute after the builds (measured on 2 busy cores).
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
scratch="$(mktemp -d "${TMPDIR:-/tmp}/shearjam-first-hour.XXXXXX")"
cleanup() {
  local rc=$?
  if [ "${FIRST_HOUR_KEEP:-}" = 1 ] || [ "$rc" != 0 ]; then
    echo "first hour: the scratch folder is $scratch"
  else
    rm -rf "$scratch"
  fi
  if [ "$rc" != 0 ]; then
    echo "first hour: FAILED (exit $rc)"
  fi
}
trap cleanup EXIT
wheel=""
if [ -n "${SHEARJAM_WHEEL:-}" ]; then
  wheel="$(cd "$(dirname "$SHEARJAM_WHEEL")" && pwd)/$(basename "$SHEARJAM_WHEEL")"
fi
cd "$scratch"
t0=$(date +%s)
say() { echo "== first hour ($(( $(date +%s) - t0 )) s): $*"; }
# The README's `shearjam ARGS`: the binary the build made (what `cargo
# install --path host` would put on PATH).
shearjam() { "${CARGO_TARGET_DIR:-$root/target}/release/shearjam" "$@"; }

say "the build"
cargo build --quiet --release --manifest-path "$root/Cargo.toml"

say "the first run: cargo run --release -- run --out runs/first"
cargo run --quiet --release --manifest-path "$root/Cargo.toml" -- run --out runs/first --quiet \
  2> first.err || { cat first.err; exit 1; }
cat first.err
if grep -q "checks failed" first.err; then
  echo "the first run failed its own checks"
  exit 1
fi
test -s runs/first/summary.json

say "shearjam plot run runs/first"
shearjam plot run runs/first
test -s runs/first/run.png && test -s runs/first/run.svg
if grep -q '^#' runs/first/run_timeseries.csv; then
  echo "run_timeseries.csv has comment lines: not plain CSV"
  exit 1
fi

say "a small sweep, with sweep status while it runs"
# Points of several seconds each (N = 256 to strain 60), so that a running
# point's progress (progress.json, every 2 s) is there to be seen on a fast
# machine too.
cat > small.toml <<'TOML'
[run]
n = 256
strain = 60
transient = 1

[grid]
rho = [0.80]
sigma = [1e-3, 2e-3]
TOML
shearjam sweep plan small.toml --out runs/small
shearjam sweep run runs/small --jobs 2 > sweep.log 2>&1 &
sweep_pid=$!
seen=""
for _ in $(seq 1 120); do
  status=$(shearjam sweep status runs/small)
  # A running point with its strain done shown (x/60, x > 0).
  if echo "$status" | awk '$3 == "running" && $4 ~ /^[0-9.]+\/60/ && $4 !~ /^0\// {f=1} END {exit !f}'; then
    seen=yes
    echo "$status"
    break
  fi
  if ! kill -0 "$sweep_pid" 2>/dev/null; then
    break
  fi
  sleep 0.5
done
wait "$sweep_pid" || { cat sweep.log; exit 1; }
cat sweep.log
if [ -z "$seen" ]; then
  echo "sweep status never showed a running point's strain progress"
  exit 1
fi
shearjam sweep status runs/small | tail -n 1
shearjam sweep collect runs/small
test -s runs/small/summary.csv

say "shearjam --version, completions and the man page"
shearjam --version
shearjam completions bash | grep -q "_shearjam()"
shearjam man | grep -q "^\.TH"

say "the Python package in a fresh venv, and python/README.md's blocks as written"
python3 -m venv venv
if [ -n "$wheel" ]; then
  venv/bin/pip install --quiet --disable-pip-version-check "$wheel[pandas]"
else
  (cd "$root" && "$scratch/venv/bin/pip" install --quiet --disable-pip-version-check "./python[pandas]")
fi
PATH="$scratch/venv/bin:$PATH" venv/bin/shearjam --version
PATH="$scratch/venv/bin:$PATH" venv/bin/python "$root/python/readme_example.py" "$root/python/README.md"

say "done: every step passed"
