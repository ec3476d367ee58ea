#!/usr/bin/env bash
# A hostile pass ("nothing lost, nothing mixed"): 110+
# cases not covered by tests/hostile.rs, tests/storms.rs,
# tests/folders_trusted.rs, tests/bad_inputs.rs or tests/outputs_fail.rs,
# each run as a user would type it, in its own fresh folder, under `timeout`.
#
#   docs/studies/hostile_pass.sh [BINARY]     (default target/release/shearjam)
#
# writes docs/hostile-pass.md (or $HOSTILE_PASS_OUT): one row per case with
# the command, the expected behaviour (written here beside the case) and the
# observed behaviour, which this script measures: the exit code, stderr's
# line count and first line, a panic ("panicked", "RUST_BACKTRACE" or exit
# 101), a timeout, whether anything changed outside the folder the command
# names (a listing and SHA-256 of the case's whole folder, its HOME and
# TMPDIR included, and of a sentinel folder beside all cases, before and
# after) and whether a folder that must be refused is byte for byte as it was.
# The verdict of each row is computed from those measurements.
#
# A case is
#   T ID CLASS SPEC MUST NAMED EXPECTED SETUP COMMAND [CHECK]
# SPEC   what the verdict requires, words of:
#          exit=A[,B...]  the exit code is one of these
#          oneline        stderr is exactly one non-empty line
#          quiet          stderr is empty
#          untouched      each NAMED path is as it was (absent stays absent)
#          absent         each NAMED path does not exist afterwards
#        and always: no panic, no timeout, nothing changed outside NAMED.
# MUST   substrings stderr must contain (case-insensitive), joined by "&&"
# NAMED  paths (relative to the case's working folder w/) the command names
#        as its output; changes there are the command's business
# SETUP  shell run in w/ before the "before" snapshot (fixtures: see below)
# CHECK  shell run in w/ afterwards; must exit 0 (e.g. `same o ref`: the run
#        in o has the data files of the uninterrupted reference run ref)
#
# Root or not: the cases that need a user without rights run the command
# under `setpriv` as uid 65534 (nobody) when the script runs as root.

set -u
BIN=$(readlink -f "${1:-target/release/shearjam}")
[ -x "$BIN" ] || { echo "hostile_pass.sh: $BIN is not an executable" >&2; exit 2; }
HERE=$(cd "$(dirname "$0")" && pwd)
REPO=$(cd "$HERE/../.." && pwd)
OUTMD=$(realpath -m "${HOSTILE_PASS_OUT:-$REPO/docs/hostile-pass.md}")
TO=${HOSTILE_PASS_TIMEOUT:-60}
ONLY=${HOSTILE_PASS_ONLY:-}
ROOT=$(mktemp -d /tmp/hostile-pass.XXXXXX)
chmod 755 "$ROOT"
START=$(date +%s)
unset SLURM_ARRAY_TASK_ID SLURM_ARRAY_TASK_COUNT SLURM_JOB_ID
for v in $(env | grep -o '^SHEARJAM_[A-Z_]*'); do unset "$v"; done

# ---------------------------------------------------------------------------
# Tools on the cases' PATH: `shearjam` (the binary under test) and `same`
# ---------------------------------------------------------------------------
mkdir -p "$ROOT/bin" "$ROOT/fix" "$ROOT/cases" "$ROOT/logs" "$ROOT/sentinel"
ln -s "$BIN" "$ROOT/bin/shearjam"
cat >"$ROOT/bin/same" <<'SH'
#!/usr/bin/env bash
# same A B: the run folders A and B hold the same data files, byte for byte
for f in summary.json timeseries.csv trajectory.gsd final.xyz gx.csv; do
  cmp -s "$1/$f" "$2/$f" || { echo "$1/$f differs from $2/$f"; exit 1; }
done
SH
cat >"$ROOT/bin/sametable" <<'SH'
#!/usr/bin/env bash
# sametable A B: two sweep folders hold the same summary.csv and point files
cmp -s "$1/summary.csv" "$2/summary.csv" || { echo "$1/summary.csv differs"; exit 1; }
for p in "$2"/points/*/; do
  id=$(basename "$p"); same "$1/points/$id" "$p" || exit 1
done
SH
chmod 755 "$ROOT/bin/same" "$ROOT/bin/sametable"
export PATH="$ROOT/bin:$PATH"
echo "sentinel: nothing may change here" >"$ROOT/sentinel/keep.txt"
mkdir "$ROOT/sentinel/sub" && echo 1 >"$ROOT/sentinel/sub/one"

# ---------------------------------------------------------------------------
# Fixtures, made once by the binary under test and copied into each case
# ---------------------------------------------------------------------------
F=$ROOT/fix
cd "$F" || exit 2
cat >tiny.toml <<'TOML'
n = 16
rho = 0.6
sigma = 1e-2
strain = 0.05
transient = 0
TOML
# the same without n and rho, for a start file (which sets them)
grep -v -e "^n " -e "^rho " tiny.toml >init.toml
# a run long enough (about a second) to be signalled while it runs
cat >sig.toml <<'TOML'
n = 256
rho = 0.82
sigma = 2e-3
strain = 3
transient = 0.5
checkpoint_every = 1
sample_every = 10
TOML
cat >sweep.toml <<'TOML'
[run]
n = 16
strain = 0.05
transient = 0

[grid]
rho = [0.6, 0.7]
sigma = [1e-2, 2e-2]
TOML
# a sweep whose points take a few seconds each (for the concurrent cases)
cat >slow.toml <<'TOML'
[run]
n = 256
rho = 0.82
strain = 2
transient = 0.5
checkpoint_every = 1

[grid]
sigma = [2e-3, 3e-3, 4e-3, 5e-3]
TOML
shearjam run tiny.toml -q --out done 2>/dev/null
shearjam run sig.toml -q --out sigref 2>/dev/null
# a checkpointed, unfinished run: SIGTERM once its first checkpoint is down
cat >long.toml <<'TOML'
n = 64
rho = 0.8
sigma = 1e-3
strain = 150
transient = 0
checkpoint_every = 1
TOML
shearjam run long.toml -q --out ckref 2>/dev/null
shearjam run long.toml -q --out ckpt 2>/dev/null &
p=$!
for _ in $(seq 200); do [ -s ckpt/checkpoint ] && [ -s ckpt/timeseries.csv ] && break; sleep 0.05; done
sleep 1.2
kill -TERM $p; wait $p
shearjam run tiny.toml -q --set scalar=f32 --out done32 2>/dev/null
shearjam sweep plan sweep.toml --out swplan >/dev/null 2>&1
cp -a swplan swdone
shearjam sweep run swdone --jobs 1 >/dev/null 2>&1
shearjam sweep collect swdone >/dev/null 2>&1
shearjam sweep plan slow.toml --out slowplan >/dev/null 2>&1
cp -a slowplan slowref
shearjam sweep run slowref --jobs 2 >/dev/null 2>&1
shearjam sweep collect slowref >/dev/null 2>&1
shearjam reproduce --preset tiny --out rp >/dev/null 2>&1
cp "$REPO/tests/fixtures/tables/quick-determined.csv" table.csv
shearjam analyze collapse table.csv --bootstrap 3 --out fit.json >/dev/null 2>&1
for f in done/summary.json ckref/summary.json ckpt/checkpoint done32/checkpoint swdone/summary.csv \
  slowref/summary.csv sigref/summary.json rp/report.md fit.json; do
  [ -s "$f" ] || { echo "hostile_pass.sh: fixture $f was not made" >&2; exit 2; }
done
# a start file of 16 disks on a 4 x 4 grid in a 6 x 6 box; $1 replaces the
# body lines (for the hostile variants)
xyz() { # xyz COUNT LX LY [BODY-TRANSFORM-SED]
  local count=$1 lx=$2 ly=$3
  echo "$count"
  echo "Lattice=\"$lx 0 0 0 $ly 0 0 0 1\" Properties=species:S:1:pos:R:3:radius:R:1"
  for i in $(seq 0 15); do
    local r=0.5; [ $((i % 2)) = 1 ] && r=0.7
    echo "A $(echo "($i % 4) * 1.5 + 0.75" | bc -l) $(echo "($i / 4) * 1.5 + 0.75" | bc -l) 0 $r"
  done
}
xyz 16 6 6 >grid.xyz
chmod -R a+rX "$ROOT"

# helpers for SETUP
fix() { cp -a "$F/$1" "${2:-$1}"; }
line() { sed -n "$1p" "$2"; }

# ---------------------------------------------------------------------------
# The harness
# ---------------------------------------------------------------------------
snap() { # snap DIR [EXCLUDED...]: listing and hashes of DIR but the excluded
  local d=$1; shift
  local ex=()
  for x in "$@"; do ex+=(-path "./${x%/}" -prune -o); done
  (cd "$d" 2>/dev/null || exit 0
    find . "${ex[@]}" -printf '%p|%y|%m|%s|%l\n' 2>/dev/null | LC_ALL=C sort
    find . "${ex[@]}" -type f -print0 2>/dev/null | LC_ALL=C sort -z | xargs -0r sha256sum 2>/dev/null)
}
snapnamed() { # snapnamed W PATH: the same of one named path, or "absent"
  if [ -e "$1/$2" ] || [ -L "$1/$2" ]; then
    (cd "$1" && find "./${2%/}" -printf '%p|%y|%m|%s|%l\n' 2>/dev/null | LC_ALL=C sort
      find "./${2%/}" -type f -print0 2>/dev/null | LC_ALL=C sort -z | xargs -0r sha256sum 2>/dev/null)
  else
    echo absent
  fi
}
md() { # a table cell: no newlines, | escaped
  printf '%s' "$1" | tr '\n\r' '  ' | sed 's/|/\\|/g'
}
mdtext() { md "$1" | sed 's/</\&lt;/g; s/>/\&gt;/g'; }

ROWS=$ROOT/rows.md
: >"$ROWS"
NCASES=0 NPASS=0 FAILED_IDS=""
AS_NOBODY=""
[ "$(id -u)" = 0 ] && AS_NOBODY="setpriv --reuid=65534 --regid=65534 --clear-groups"
export AS_NOBODY

T() {
  local id=$1 cls=$2 spec=$3 must=$4 named=$5 expected=$6 setup=$7 cmd=$8 check=${9:-}
  if [ -n "$ONLY" ] && ! [[ " $ONLY " == *" $id "* ]]; then return; fi
  local C=$ROOT/cases/$id
  mkdir -p "$C/w" "$C/home" "$C/tmp"
  cp "$F/tiny.toml" "$F/init.toml" "$C/w/"
  (cd "$C/w" && eval "$setup") >"$ROOT/logs/$id.setup" 2>&1
  local s_rc=$?
  chmod a+rx "$C" "$C/w" 2>/dev/null
  local before sent_before
  local IFS_OLD=$IFS
  local -a names=()
  IFS=, read -r -a names <<<"$named"
  IFS=$IFS_OLD
  local ex=()
  for n in "${names[@]}"; do ex+=("w/$n"); done
  before=$(snap "$C" "${ex[@]}")
  sent_before=$(snap "$ROOT/sentinel")
  local -A nb=()
  for n in "${names[@]}"; do nb[$n]=$(snapnamed "$C/w" "$n"); done
  local t0 t1
  t0=$(date +%s.%N)
  (cd "$C/w" && HOME=$C/home TMPDIR=$C/tmp timeout -k 5 "$TO" bash -o pipefail -c "$cmd") \
    >"$ROOT/logs/$id.out" 2>"$ROOT/logs/$id.err" </dev/null
  local rc=$?
  t1=$(date +%s.%N)
  local after sent_after
  after=$(snap "$C" "${ex[@]}")
  sent_after=$(snap "$ROOT/sentinel")
  local err=$ROOT/logs/$id.err
  local nlines first
  nlines=$(grep -c . "$err")
  first=$(grep -m1 . "$err" | cut -c1-160)
  local obs="exit $rc" ok=1 why=""
  local secs
  secs=$(printf '%.1f' "$(echo "$t1 - $t0" | bc -l)")
  if [ "$rc" = 124 ] || [ "$rc" = 137 ]; then obs="TIMEOUT after ${TO} s (exit $rc)"; ok=0; why+=" timeout"; fi
  obs+="; ${secs} s; stderr $nlines line(s)"
  [ -n "$first" ] && obs+=": \"$first\""
  if grep -q -e panicked -e RUST_BACKTRACE "$err" "$ROOT/logs/$id.out" || [ "$rc" = 101 ]; then
    obs+="; PANIC"; ok=0; why+=" panic"
  fi
  if [ "$before" != "$after" ] || [ "$sent_before" != "$sent_after" ]; then
    local d
    d=$(diff <(echo "$before"; echo "$sent_before") <(echo "$after"; echo "$sent_after") | grep '^[<>]' | head -1 | cut -c1-100)
    obs+="; OUTSIDE CHANGED ($d)"; ok=0; why+=" outside"
  else
    obs+="; outside unchanged"
  fi
  [ $s_rc != 0 ] && { obs+="; SETUP FAILED (rc $s_rc)"; ok=0; why+=" setup"; }
  local w
  for w in $spec; do
    case $w in
      exit=*)
        local codes=${w#exit=}
        if ! [[ ",$codes," == *",$rc,"* ]]; then ok=0; why+=" exit"; fi ;;
      oneline) [ "$nlines" = 1 ] || { ok=0; why+=" lines"; } ;;
      quiet) [ "$nlines" = 0 ] || { ok=0; why+=" not-quiet"; } ;;
      untouched)
        for n in "${names[@]}"; do
          if [ "${nb[$n]}" = "$(snapnamed "$C/w" "$n")" ]; then
            obs+="; $n $([ "${nb[$n]}" = absent ] && echo "still absent" || echo "unchanged")"
          else
            obs+="; $n CHANGED"; ok=0; why+=" touched"
          fi
        done ;;
      absent)
        for n in "${names[@]}"; do
          if [ -e "$C/w/$n" ] || [ -L "$C/w/$n" ]; then obs+="; $n EXISTS"; ok=0; why+=" written"; else obs+="; $n absent"; fi
        done ;;
      *) echo "hostile_pass.sh: case $id: unknown spec word $w" >&2; exit 2 ;;
    esac
  done
  if [ -n "$must" ]; then
    local m rest=$must
    while [ -n "$rest" ]; do
      m=${rest%%&&*}
      [ "$m" = "$rest" ] && rest="" || rest=${rest#*&&}
      grep -qiF -- "$m" "$err" || { ok=0; why+=" no:'$m'"; }
    done
  fi
  if [ -n "$check" ]; then
    local c_out c_rc
    c_out=$(cd "$C/w" && HOME=$C/home TMPDIR=$C/tmp timeout -k 5 "$TO" bash -o pipefail -c "$check" 2>&1 </dev/null)
    c_rc=$?
    if [ $c_rc = 0 ]; then obs+="; check passed"; else
      obs+="; CHECK FAILED (exit $c_rc: $(echo "$c_out" | grep -m1 . | cut -c1-120))"; ok=0; why+=" check"
    fi
  fi
  local verdict=pass
  if [ $ok = 1 ]; then NPASS=$((NPASS + 1)); else verdict="FAIL:${why}"; FAILED_IDS+=" $id"; fi
  NCASES=$((NCASES + 1))
  printf '| %s | %s | `%s` | %s | %s | %s |\n' "$id" "$(md "$cls")" "$(md "$cmd")" \
    "$(mdtext "$expected")" "$(mdtext "$obs")" "$verdict" >>"$ROWS"
  printf '%-5s %-5s %s\n' "$id" "${verdict%%:*}" "$([ $ok = 1 ] || echo "$why: $obs")" >&2
  # a passing case's folder is not needed any more (a failing one is kept)
  [ $ok = 1 ] && { chmod -R u+rwX "$C" 2>/dev/null; rm -rf "$C"; }
}

R="exit=2 oneline"            # bad input: refused in one line, exit 2
RU="exit=2 oneline untouched" # ... and the named folder as it was
RA="exit=2 oneline absent"    # ... and the named folder not made

# ===========================================================================
# A. Numbers on the command line: run --set and --threads
# ===========================================================================
T A01 cli-number "$RA" "n = nan" o "refused, exit 2, one line naming n = nan" '' \
  'shearjam run tiny.toml --set n=nan --out o'
T A02 cli-number "$RA" "n" o "refused, exit 2, one line naming n (inf is not an integer)" '' \
  'shearjam run tiny.toml --set n=inf --out o'
T A03 cli-number "$RA" "n" o "refused, exit 2, one line naming n (1e308 is a float)" '' \
  'shearjam run tiny.toml --set n=1e308 --out o'
T A04 cli-number "$RA" "n" o "refused, exit 2, one line naming n and its range" '' \
  'shearjam run tiny.toml --set n=9223372036854775807 --out o'
T A05 cli-number "$RA" "n" o "refused, exit 2, one line naming n (a number with a unit)" '' \
  'shearjam run tiny.toml --set n=16particles --out o'
T A06 cli-number "$RA" "n" o "refused, exit 2, one line naming n (empty value)" '' \
  'shearjam run tiny.toml --set n= --out o'
T A07 cli-number "exit=0" "" o "accepted: TOML hex integer 0x10 = 16, exit 0" '' \
  'shearjam run tiny.toml --set n=0x10 -q --out o' 'grep -qx "n = 16" o/config.toml'
T A08 cli-number "exit=0" "" o "accepted: TOML 1_6 = 16, exit 0" '' \
  'shearjam run tiny.toml --set n=1_6 -q --out o' 'grep -qx "n = 16" o/config.toml'
T A09 cli-number "$RA" "n = 0&&[4, 10000000]" o "refused, exit 2: -0 is the TOML integer 0, named as n = 0 with [4, 10000000]" '' \
  'shearjam run tiny.toml --set n=-0 --out o'
T A10 cli-number "$RA" "rho = -0" o "refused, exit 2, one line naming rho = -0 and (0, 1.5]" '' \
  'shearjam run tiny.toml --set rho=-0.0 --out o'
T A11 cli-number "$RA" "rho = 1e308" o "refused, exit 2, one line naming rho = 1e308 and (0, 1.5]" '' \
  'shearjam run tiny.toml --set rho=1e308 --out o'
T A12 cli-number "$RA" "rho" o "refused, exit 2, one line naming rho (a percent sign)" '' \
  'shearjam run tiny.toml --set rho=60% --out o'
T A13 cli-number "$RA" "rho" o "refused, exit 2, one line naming rho (malformed exponent)" '' \
  'shearjam run tiny.toml --set rho=0.6e --out o'
T A14 cli-number "$RA" "sigma = -0" o "refused, exit 2, one line naming sigma = -0 and (0, 10]" '' \
  'shearjam run tiny.toml --set sigma=-0.0 --out o'
T A15 cli-number "$RA" "sigma = nan" o "refused, exit 2, one line naming sigma = nan" '' \
  'shearjam run tiny.toml --set sigma=nan --out o'
T A16 cli-number "$RA" "sigma = inf" o "refused, exit 2, one line naming sigma = inf" '' \
  'shearjam run tiny.toml --set sigma=inf --out o'
T A17 cli-number "$RA" "sigma" o "refused, exit 2, one line naming sigma (a unit)" '' \
  'shearjam run tiny.toml --set sigma=1e-2Pa --out o'
T A18 cli-number "$RA" "rate = nan" o "refused, exit 2, one line naming rate = nan" \
  'grep -v sigma tiny.toml >r.toml' 'shearjam run r.toml --set ensemble=rate --set rate=nan --out o'
T A19 cli-number "$RA" "rate = -0" o "refused, exit 2, one line naming rate = -0" \
  'grep -v sigma tiny.toml >r.toml' 'shearjam run r.toml --set ensemble=rate --set rate=-0.0 --out o'
T A20 cli-number "$RA" "dt = nan" o "refused, exit 2, one line naming dt = nan and (0, 1]" '' \
  'shearjam run tiny.toml --set dt=nan --out o'
T A21 cli-number "$RA" "dt = -0" o "refused, exit 2, one line naming dt = -0" '' \
  'shearjam run tiny.toml --set dt=-0.0 --out o'
T A22 cli-number "$RA" "dt = inf" o "refused, exit 2, one line naming dt = inf" '' \
  'shearjam run tiny.toml --set dt=inf --out o'
T A23 cli-number "$RA" "dt" o "refused, exit 2, one line: dt = 5e-324 needs too many steps" '' \
  'shearjam run tiny.toml --set dt=5e-324 --out o'
T A24 cli-number "$RA" "strain = nan" o "refused, exit 2, one line naming strain = nan" '' \
  'shearjam run tiny.toml --set strain=nan --out o'
T A25 cli-number "$RA" "strain = inf" o "refused, exit 2, one line naming strain = inf" '' \
  'shearjam run tiny.toml --set strain=inf --out o'
T A26 cli-number "$RA" "strain = 1e308" o "refused, exit 2, one line naming strain = 1e308 and (0, 1e7]" '' \
  'shearjam run tiny.toml --set strain=1e308 --out o'
T A27 cli-number "$RA" "strain = -0" o "refused, exit 2, one line naming strain = -0" '' \
  'shearjam run tiny.toml --set strain=-0.0 --out o'
T A28 cli-number "$RA" "time = nan" o "refused, exit 2, one line naming time = nan" '' \
  'shearjam run tiny.toml --set time=nan --out o'
T A29 cli-number "$RA" "time = inf" o "refused, exit 2, one line naming time = inf" '' \
  'shearjam run tiny.toml --set time=inf --out o'
T A30 cli-number "$RA" "seed" o "refused, exit 2, one line naming seed (2^63 is past its range)" '' \
  'shearjam run tiny.toml --set seed=9223372036854775808 --out o'
T A31 cli-number "$RA" "seed" o "refused, exit 2, one line naming seed (a float)" '' \
  'shearjam run tiny.toml --set seed=1e3 --out o'
T A32 cli-number "exit=0" "" o "accepted: seed 0x7fffffffffffffff is the largest seed, exit 0" '' \
  'shearjam run tiny.toml --set seed=0x7fffffffffffffff -q --out o' 'grep -qx "seed = 9223372036854775807" o/config.toml'
T A33 cli-number "$RA" "threads" o "refused, exit 2, one line naming --threads 0 and 1 to 256" '' \
  'shearjam run tiny.toml --threads 0 --out o'
T A34 cli-number "$RA" "threads" o "refused, exit 2, one line naming --threads -1" '' \
  'shearjam run tiny.toml --threads -1 --out o'
T A35 cli-number "$RA" "threads" o "refused, exit 2, one line naming --threads 100000 and 1 to 256" '' \
  'shearjam run tiny.toml --threads 100000 --out o'
T A36 cli-number "$RA" "threads" o "refused, exit 2, one line naming --threads nan" '' \
  'shearjam run tiny.toml --threads nan --out o'
T A37 cli-number "$RA" "checkpoint_every = nan" o "refused, exit 2, one line naming checkpoint_every = nan and [1, 1e6]" '' \
  'shearjam run tiny.toml --set checkpoint_every=nan --out o'
T A38 cli-number "$RA" "checkpoint_every = inf" o "refused, exit 2, one line naming checkpoint_every = inf" '' \
  'shearjam run tiny.toml --set checkpoint_every=inf --out o'
T A39 cli-number "$RA" "frame_every = nan" o "refused, exit 2, one line naming frame_every = nan and [0, 1e7]" '' \
  'shearjam run tiny.toml --set frame_every=nan --out o'
T A40 cli-number "$RA" "frame_every = inf" o "refused, exit 2, one line naming frame_every = inf" '' \
  'shearjam run tiny.toml --set frame_every=inf --out o'
T A41 cli-number "$RA" "sample_every" o "refused, exit 2, one line naming sample_every (1.5 is no integer)" '' \
  'shearjam run tiny.toml --set sample_every=1.5 --out o'
T A42 cli-number "$RA" "max_strain" o "refused, exit 2, one line naming max_strain = nan" '' \
  'shearjam run tiny.toml --set max_strain=nan --out o'
T A43 cli-number "$RA" "max_strain" o "refused, exit 2, one line: max_strain 0.01 below strain 0.05" '' \
  'shearjam run tiny.toml --set max_strain=0.01 --out o'
T A44 cli-number "$RA" "transient = nan" o "refused, exit 2, one line naming transient = nan" '' \
  'shearjam run tiny.toml --set transient=nan --out o'
T A45 cli-number "$RA" "dt_safety = nan" o "refused, exit 2, one line naming dt_safety = nan and (0, 0.9]" '' \
  'shearjam run tiny.toml --set dt_safety=nan --out o'
T A46 cli-number "$RA" "jam_tol = nan" o "refused, exit 2, one line naming jam_tol = nan" '' \
  'shearjam run tiny.toml --set jam_tol=nan --out o'
T A47 cli-number "$RA" "alpha = 2.25" o "refused, exit 2, one line naming alpha = 2.25 and 2 | 2.5" '' \
  'shearjam run tiny.toml --set alpha=2.25 --out o'
T A48 cli-number "$RA" "aspect = nan" o "refused, exit 2, one line naming aspect = nan and [0.25, 4]" '' \
  'shearjam run tiny.toml --set aspect=nan --out o'
T A49 cli-number "$RA" "d = inf" o "refused, exit 2, one line naming d = inf and (0, 1e3]" '' \
  'shearjam run tiny.toml --set d=inf --out o'
T A50 cli-number "$RA" "gx_every" o "refused, exit 2, one line naming gx_every = -5" '' \
  'shearjam run tiny.toml --set gx_every=-5 --out o'
T A51 cli-key "exit=0" "" o "the later --set wins: n = 20 in config.toml, exit 0" '' \
  'shearjam run tiny.toml --set n=16 --set n=20 -q --out o' 'grep -qx "n = 20" o/config.toml'
T A52 cli-key "$RA" "N" o "refused, exit 2, one line: unknown key N (keys are lower case)" '' \
  'shearjam run tiny.toml --set N=16 --out o'
T A53 cli-key "$RA" "init" o "refused, exit 2, one line naming init (an empty path)" '' \
  'shearjam run init.toml --set init= --out o'
T A54 cli-key "$RA" "sigma" o "refused, exit 2, one line naming sigma (a TOML table as the value)" '' \
  "shearjam run tiny.toml --set 'sigma={a=1}' --out o"
T A55 cli-key "$RA" "rho" o "refused, exit 2, one line naming rho (a list: a sweep grid is not a run value)" '' \
  "shearjam run tiny.toml --set 'rho=[0.6,0.7]' --out o"

# ===========================================================================
# B. Hostile configuration and sweep files
# ===========================================================================
T B01 config "$RA" "n" o "refused, exit 2, one line naming the duplicate key n" \
  'printf "n = 16\nn = 32\n" >c.toml' 'shearjam run c.toml --out o'
T B02 config "$RA" "n" o "refused, exit 2, one line naming n (a string where a number goes)" \
  'printf "n = \"16\"\n" >c.toml' 'shearjam run c.toml --out o'
T B03 config "$RA" "sigma" o "refused, exit 2, one line naming sigma (a table where a number goes)" \
  'printf "[sigma]\nvalue = 1e-3\n" >c.toml' 'shearjam run c.toml --out o'
T B04 config "$RA" "c.toml" o "refused, exit 2, one line naming the file (4 KiB of random bytes)" \
  'head -c 4096 /dev/urandom >c.toml' 'shearjam run c.toml --out o'
T B05 config "exit=0" "" o "a UTF-8 BOM before valid TOML: read as the TOML after it, or refused in one line; here: run, exit 0" \
  'printf "\xef\xbb\xbfn = 16\nrho = 0.6\nsigma = 1e-2\nstrain = 0.05\ntransient = 0\n" >c.toml' \
  'shearjam run c.toml -q --out o' 'grep -qx "n = 16" o/config.toml'
T B06 config "$RA" "c.toml" o "refused, exit 2, one line naming the file (a NUL byte in a value)" \
  'printf "n = 1\0006\n" >c.toml' 'shearjam run c.toml --out o'
T B07 config "exit=0" "" o "CRLF line ends are TOML: run, exit 0" \
  'sed "s/\$/\r/" tiny.toml >c.toml' 'shearjam run c.toml -q --out o' 'grep -qx "n = 16" o/config.toml'
T B08 config "$RA" "grid" o "refused, exit 2, one line: a sweep file ([run], [grid]) is not a run configuration" \
  'fix sweep.toml' 'shearjam run sweep.toml --out o'
T B09 config "$RA" "c.toml" o "refused, exit 2, one line naming the file (a list nested 100,000 deep: no stack overflow)" \
  'python3 -c "print(\"x = \" + \"[\"*100000 + \"]\"*100000)" >c.toml' 'shearjam run c.toml --out o'
T B10 config "$RA" "c.toml" o "refused, exit 2, one line naming the file (an inline table nested 50,000 deep)" \
  'python3 -c "print(\"x = \" + \"{a=\"*50000 + \"1\" + \"}\"*50000)" >c.toml' 'shearjam run c.toml --out o'
T B11 config "$RA" "c.toml" o "refused, exit 2, one line naming the file (a symlink loop)" \
  'ln -s d.toml c.toml; ln -s c.toml d.toml' 'shearjam run c.toml --out o'
T B12 config "exit=0" "" o "an empty file is the defaults (N = 256, strain 10 and on until the error bar converges): run, exit 0" \
  ': >c.toml' 'shearjam run c.toml -q --set strain=0.05 --set transient=0 --out o'
T B13 config "$RA" "unknown key" o "refused, exit 2, one line (a 200 kB key name): no panic" \
  'python3 -c "print(\"k\"*200000 + \" = 1\")" >c.toml' 'shearjam run c.toml --out o'
T B14 sweep-file "$RA" "geomspace" s "refused, exit 2, one line naming the geomspace of 1e9 values; nothing planned" \
  'printf "[run]\nn = 16\n[grid]\nsigma = { geomspace = [1e-4, 1e-2, 1000000000] }\n" >s.toml' \
  'shearjam sweep plan s.toml --out s'
T B15 sweep-file "$RA" "linspace" s "refused, exit 2, one line naming linspace with k = 0" \
  'printf "[run]\nn = 16\n[grid]\nrho = { linspace = [0.6, 0.7, 0] }\n" >s.toml' 'shearjam sweep plan s.toml --out s'
T B16 sweep-file "$RA" "linspace" s "refused, exit 2, one line naming linspace with k = -1" \
  'printf "[run]\nn = 16\n[grid]\nrho = { linspace = [0.6, 0.7, -1] }\n" >s.toml' 'shearjam sweep plan s.toml --out s'
T B17 sweep-file "$RA" "arange" s "refused, exit 2, one line naming arange with step 0 (an endless range)" \
  'printf "[run]\nn = 16\n[grid]\nrho = { arange = [0.6, 0.7, 0] }\n" >s.toml' 'shearjam sweep plan s.toml --out s'
T B18 sweep-file "$RA" "arange" s "refused, exit 2, one line naming arange with a nan bound" \
  'printf "[run]\nn = 16\n[grid]\nrho = { arange = [0.6, nan, 0.01] }\n" >s.toml' 'shearjam sweep plan s.toml --out s'
T B19 sweep-file "$RA" "when" s "refused, exit 2, one line naming the rule's when (>>= is no operator)" \
  'printf "[run]\nn = 16\n[grid]\nrho = [0.6]\n[[rule]]\nwhen = \"rho >>= 3\"\nskip = true\n" >s.toml' \
  'shearjam sweep plan s.toml --out s'
T B20 sweep-file "$RA" "rho" s "refused, exit 2, one line naming rho (an empty list)" \
  'printf "[run]\nn = 16\n[grid]\nrho = []\n" >s.toml' 'shearjam sweep plan s.toml --out s'
T B21 sweep-file "$RA" "0.6" s "refused, exit 2, one line: rho = 0.6 twice makes two points of one id (they would share a folder)" \
  'printf "[run]\nn = 16\nstrain = 0.05\ntransient = 0\n[grid]\nrho = [0.6, 0.6]\n" >s.toml' \
  'shearjam sweep plan s.toml --out s'
T B22 sweep-file "exit=0,2" "" s "a rule that maps two grid points onto one configuration: planned as two points of their own ids (exit 0) or refused in one line; never one folder for two points" \
  'printf "[run]\nn = 16\nstrain = 0.05\ntransient = 0\n[grid]\nsigma = [1e-2, 2e-2]\n[[rule]]\nwhen = \"sigma > 1.5e-2\"\nset = { sigma = 1e-2 }\n" >s.toml' \
  'shearjam sweep plan s.toml --out s' \
  '[ ! -e s ] || [ "$(ls s/points | wc -l)" = "$(($(wc -l <s/manifest.csv) - 1))" ]'
T B23 sweep-file "$RA" "seed" s "refused, exit 2, one line naming the range of 1e9 seeds" \
  'printf "[run]\nn = 16\n[grid]\nseed = { arange = [1, 1000000001, 1] }\n" >s.toml' 'shearjam sweep plan s.toml --out s'
T B24 sweep-file "$RA" "gird" s "refused, exit 2, one line naming the unknown table [gird]" \
  'printf "[run]\nn = 16\n[gird]\nrho = [0.6]\n" >s.toml' 'shearjam sweep plan s.toml --out s'
T B25 sweep-file "$RA" "set" s "refused, exit 2, one line: a rule with both set and skip" \
  'printf "[run]\nn = 16\n[grid]\nrho = [0.6]\n[[rule]]\nwhen = \"rho > 0\"\nskip = true\nset = { n = 32 }\n" >s.toml' \
  'shearjam sweep plan s.toml --out s'

# ===========================================================================
# C. Start files
# ===========================================================================
T C01 init "$RA" "init" o "refused, exit 2, one line: a count of 1e9 particles in a 4-line file (no 1e9 allocation)" \
  'fix grid.xyz; sed -i "1s/.*/1000000000/" grid.xyz' 'shearjam run init.toml --set init=grid.xyz --out o'
T C02 init "$RA" "init" o "refused, exit 2, one line: a count of -5" \
  'fix grid.xyz; sed -i "1s/.*/-5/" grid.xyz' 'shearjam run init.toml --set init=grid.xyz --out o'
T C03 init "$RA" "init" o "refused, exit 2, one line: 16 announced, 12 given (truncated)" \
  'fix grid.xyz; head -n 14 grid.xyz >g && mv g grid.xyz' 'shearjam run init.toml --set init=grid.xyz --out o'
T C04 init "$RA" "init" o "refused, exit 2, one line: 16 announced, 17 lines given" \
  'fix grid.xyz; tail -n 1 grid.xyz >>grid.xyz' 'shearjam run init.toml --set init=grid.xyz --out o'
T C05 init "$RA" "init" o "refused, exit 2, one line naming the NaN position" \
  'fix grid.xyz; sed -i "3s/^A [^ ]*/A nan/" grid.xyz' 'shearjam run init.toml --set init=grid.xyz --out o'
T C06 init "$RA" "init" o "refused, exit 2, one line naming the inf position" \
  'fix grid.xyz; sed -i "3s/^A [^ ]*/A inf/" grid.xyz' 'shearjam run init.toml --set init=grid.xyz --out o'
T C07 init "exit=0,2" "" o "a particle at x = 1e6, far outside the 6 x 6 box: wrapped into the box and run (exit 0) or refused in one line; never a hang or panic" \
  'fix grid.xyz; sed -i "3s/^A [^ ]*/A 1e6/" grid.xyz' 'shearjam run init.toml --set init=grid.xyz -q --out o'
T C08 init "$RA" "radius" o "refused, exit 2, one line naming the zero radius" \
  'fix grid.xyz; sed -i "3s/ 0.5\$/ 0/" grid.xyz' 'shearjam run init.toml --set init=grid.xyz --out o'
T C09 init "$RA" "radius" o "refused, exit 2, one line naming the negative radius" \
  'fix grid.xyz; sed -i "3s/ 0.5\$/ -0.5/" grid.xyz' 'shearjam run init.toml --set init=grid.xyz --out o'
T C10 init "exit=0,2" "" o "a radius of 1e6 in a 6 x 6 box: refused in one line, or run; never a panic, a hang or a huge allocation" \
  'fix grid.xyz; sed -i "3s/ 0.5\$/ 1e6/" grid.xyz' 'shearjam run init.toml --set init=grid.xyz --out o'
T C11 init "$RA" "init" o "refused, exit 2, one line: a box side of 0" \
  'fix grid.xyz; sed -i "2s/Lattice=\"6 0 0 0 6/Lattice=\"0 0 0 0 6/" grid.xyz' 'shearjam run init.toml --set init=grid.xyz --out o'
T C12 init "$RA" "init" o "refused, exit 2, one line: a negative box side" \
  'fix grid.xyz; sed -i "2s/Lattice=\"6 0 0 0 6/Lattice=\"-6 0 0 0 6/" grid.xyz' 'shearjam run init.toml --set init=grid.xyz --out o'
T C13 init "$RA" "init" o "refused, exit 2, one line: a NaN box side" \
  'fix grid.xyz; sed -i "2s/Lattice=\"6 0 0 0 6/Lattice=\"nan 0 0 0 6/" grid.xyz' 'shearjam run init.toml --set init=grid.xyz --out o'
T C14 init "exit=0" "" o "CRLF line ends in the XYZ: read, run, exit 0" \
  'fix grid.xyz; sed -i "s/\$/\r/" grid.xyz' 'shearjam run init.toml --set init=grid.xyz -q --out o'
T C15 init "$RA" "init" o "refused, exit 2, one line: a trajectory.gsd cut in half" \
  'cp '"$F"'/done/trajectory.gsd t.gsd; truncate -s $(($(stat -c %s t.gsd) / 2)) t.gsd' \
  'shearjam run init.toml --set init=t.gsd --out o'
T C16 init "exit=0,2" "" o "a trajectory.gsd with one byte of its index flipped: refused in one line or read; never a panic" \
  'cp '"$F"'/done/trajectory.gsd t.gsd; printf "\xff" | dd of=t.gsd bs=1 seek=300 conv=notrunc 2>/dev/null' \
  'shearjam run init.toml --set init=t.gsd -q --out o'
T C17 init "$RA" "init" o "refused, exit 2, one line: a GSD file's magic but nothing else (24 bytes)" \
  'head -c 24 '"$F"'/done/trajectory.gsd >t.gsd' 'shearjam run init.toml --set init=t.gsd --out o'
T C18 init "exit=0" "" o "another run's trajectory.gsd (its last frame) as the start: run, exit 0" \
  'cp '"$F"'/done/trajectory.gsd t.gsd' 'shearjam run init.toml --set init=t.gsd -q --out o'
T C19 init "$RA" "gamma" o "an XYZ whose Lattice has a tilt of 1e6 in a 6 x 6 box (gamma = 1.7e5): refused in one line naming gamma and its window, nothing written" \
  'fix grid.xyz; sed -i "2s/Lattice=\"6 0 0 0 6/Lattice=\"6 0 0 1e6 6/" grid.xyz' 'shearjam run init.toml --set init=grid.xyz -q --out o'
T C20 init "$RA" "init" o "refused, exit 2, one line: an XYZ with a count header of 1e400 (no integer)" \
  'fix grid.xyz; sed -i "1s/.*/1e400/" grid.xyz' 'shearjam run init.toml --set init=grid.xyz --out o'

# ===========================================================================
# D. Folders
# ===========================================================================
T D01 folder "$R" "/dev/null" "" "refused, exit 2, one line: --out /dev/null is no folder" '' \
  'shearjam run tiny.toml --out /dev/null'
T D02 folder "exit=1,2 oneline untouched" "file" "file" "refused in one line: --out through a regular file (file/sub); the file as it was" \
  'echo mine >file' 'shearjam run tiny.toml --out file/sub'
T D03 folder "$R" "loop" "" "refused, exit 2, one line: --out a symlink loop" \
  'ln -s loop2 loop; ln -s loop loop2' 'shearjam run tiny.toml --out loop'
T D04 folder "exit=1,2 oneline" "" "" "refused, exit 2, one line: a 300-byte folder name (longer than NAME_MAX)" '' \
  'shearjam run tiny.toml --out $(printf "x%.0s" $(seq 300))'
T D05 folder "exit=1,2 oneline" "" "" "refused in one line: a path of 5000 bytes (longer than PATH_MAX); nothing written" '' \
  'shearjam run tiny.toml --out $(printf "d/%.0s" $(seq 2500))'
T D06 folder "exit=0" "" "rün ✓ 1" "a name with unicode and spaces: run into it, exit 0" '' \
  'shearjam run tiny.toml -q --out "rün ✓ 1"' 'same "rün ✓ 1" '"$F"'/done'
T D07 folder "exit=0" "" "done/sub" "--out inside another run's folder (done/sub): a new folder, run there, exit 0; every file of the run in done as it was and its resume still says done" \
  'fix done' 'shearjam run tiny.toml -q --out done/sub' 'same done/sub '"$F"'/done && shearjam run --resume done -q 2>/dev/null'
T D08 folder "$RU" "not a run folder" swplan "run --resume of a sweep folder: refused in one line, untouched" \
  'fix swplan' 'shearjam run --resume swplan'
T D09 folder "$RU" "sweep" done "sweep run of a run folder: refused in one line, untouched" \
  'fix done' 'shearjam sweep run done'
T D10 folder "$RU" "e" e "sweep collect of an empty folder: refused in one line, nothing written" \
  'mkdir e' 'shearjam sweep collect e'
T D11 folder "$RU" "e" e "sweep status of an empty folder: refused in one line" \
  'mkdir e' 'shearjam sweep status e'
T D12 folder "$RU" "done" done "sweep status of a run folder: refused in one line" \
  'fix done' 'shearjam sweep status done'
T D13 folder "exit=0" "checkpoint.prev" "ckpt,ref" "resume of a checkpoint cut to half: falls back to checkpoint.prev with a warning naming both; ends as the uninterrupted run" \
  'cp -a '"$F"'/ckref ref; fix ckpt; truncate -s $(($(stat -c %s ckpt/checkpoint) / 2)) ckpt/checkpoint' 'shearjam run --resume ckpt -q' 'same ckpt ref'
T D14 folder "exit=0" "CRC32" "ckpt,ref" "resume of a checkpoint with one byte flipped in the middle: its CRC32 says so, falls back to checkpoint.prev; ends as the uninterrupted run" \
  'cp -a '"$F"'/ckref ref; fix ckpt; s=$(stat -c %s ckpt/checkpoint); b=$(dd if=ckpt/checkpoint bs=1 skip=$((s/2)) count=1 2>/dev/null | od -An -tu1 | tr -d " "); printf "\\$(printf %o $(( (b ^ 1) )))" | dd of=ckpt/checkpoint bs=1 seek=$((s/2)) conv=notrunc 2>/dev/null' \
  'shearjam run --resume ckpt -q' 'same ckpt ref'
T D15 folder "exit=2 oneline untouched" "scalar" done "an f32 run's checkpoint in an f64 run's folder: refused in one line naming the scalar, untouched" \
  'fix done; cp '"$F"'/done32/checkpoint done/checkpoint' 'shearjam run --resume done'
T D16 folder "exit=1,2 oneline untouched" "timeseries.csv" ckpt "resume, as a user without write rights to timeseries.csv (read-only): refused in one line naming it, untouched" \
  'fix ckpt; chown -R 65534:65534 ckpt; chmod 444 ckpt/timeseries.csv' '$AS_NOBODY shearjam run --resume ckpt'
T D17 folder "exit=1,2 oneline untouched" "summary.json" done "resume of a finished run whose summary.json is a folder: refused in one line, untouched" \
  'fix done; rm done/summary.json; mkdir done/summary.json' 'shearjam run --resume done'
T D18 folder "exit=0" "" swdone/summary.csv "sweep collect where one point's summary.json is a folder: exit 0, that point not complete and not in the table, the other 3 collected" \
  'fix swdone; p=$(ls -d swdone/points/* | head -1); rm $p/summary.json; mkdir $p/summary.json' \
  'shearjam sweep collect swdone' '[ $(wc -l <swdone/summary.csv) = 4 ]' 
T D19 folder "exit=2 oneline untouched" "a folder" ckpt "resume where the checkpoint is a folder (checkpoint.prev good): refused in one line, untouched (the next save could never replace it)" \
  'fix ckpt; rm ckpt/checkpoint; mkdir ckpt/checkpoint' 'shearjam run --resume ckpt'
T D20 folder "exit=0" "not a shearjam checkpoint" "ckpt,ref" "resume where the checkpoint is a link to /etc/passwd: falls back to checkpoint.prev; the link replaced, never written through (/etc/passwd as it was); ends as the uninterrupted run" \
  'cp -a '"$F"'/ckref ref; cp /etc/passwd passwd.orig; fix ckpt; rm ckpt/checkpoint; ln -s /etc/passwd ckpt/checkpoint' 'shearjam run --resume ckpt -q' \
  'cmp /etc/passwd passwd.orig && same ckpt ref'
T D21 folder "exit=0" "config.toml" "ckpt,ref" "resume of a checkpointed run whose config.toml is gone: written back from the checkpoint (said in a warning); ends as the uninterrupted run" \
  'cp -a '"$F"'/ckref ref; fix ckpt; rm ckpt/config.toml' 'shearjam run --resume ckpt -q' 'same ckpt ref'
T D22 folder "exit=2 oneline untouched" "" ckpt "run --resume DIR with --set: refused in one line (a resume has its configuration), untouched" \
  'fix ckpt' 'shearjam run --resume ckpt --set sigma=2e-3'
T D23 folder "exit=2 oneline untouched" "" ckpt "run --resume DIR with a CONFIG file too: refused in one line, untouched" \
  'fix ckpt' 'shearjam run tiny.toml --resume ckpt'
T D24 folder "$R" "out" "" "--out with an empty name: refused in one line" '' \
  'shearjam run tiny.toml --out ""'
T D25 folder "$R" "resume" "" "--resume with an empty name: refused in one line" '' \
  'shearjam run --resume ""'
T D26 folder "exit=0" "" "o" "--out o/ (trailing slash): run, exit 0" '' \
  'shearjam run tiny.toml -q --out o/' 'same o '"$F"'/done'
T D27 folder "$R" "." "" "--out . where the working folder holds tiny.toml: refused in one line, nothing written" '' \
  'shearjam run tiny.toml --out .'
T D28 folder "exit=1,2 oneline absent" "denied" "ro/o" "--out under a folder the user may not write (as nobody): refused in one line naming Permission denied, nothing written" \
  'mkdir ro' '$AS_NOBODY shearjam run tiny.toml --out ro/o'
T D29 folder "exit=2 oneline untouched" "" swplan "sweep plan of another sweep file into a planned folder: refused in one line, untouched" \
  'fix swplan; fix slow.toml' 'shearjam sweep plan slow.toml --out swplan'
T D30 folder "exit=2 oneline untouched" "" "done" "sweep plan --out a run folder: refused in one line, the run untouched" \
  'fix done; fix sweep.toml' 'shearjam sweep plan sweep.toml --out done'
T D31 folder "exit=2 oneline untouched" "" rp "run --resume of a reproduce folder: refused in one line, untouched" \
  'fix rp' 'shearjam run --resume rp'
T D32 folder "exit=2 oneline untouched" "" "file" "sweep collect of a regular file: refused in one line" \
  'echo mine >file' 'shearjam sweep collect file'
T D33 folder "exit=2 oneline untouched" "" "swplan" "sweep run --index 999 of a 4-point sweep: refused in one line naming the index and range, untouched" \
  'fix swplan' 'shearjam sweep run swplan --index 999'

# ===========================================================================
# E. Output failures: a full device and closed pipes on what D did not cover
# ===========================================================================
T E01 output "exit=0 quiet" "" "" "--help into a closed pipe: quiet, no panic" '' \
  'shearjam --help | head -c1 >/dev/null'
T E02 output "exit=1,2 oneline" "standard output" "" "run --help >/dev/full: one line naming standard output, non-zero exit" '' \
  'shearjam run --help >/dev/full'
T E03 output "exit=1,2 oneline" "standard output" "" "--version >/dev/full: one line naming standard output, non-zero exit" '' \
  'shearjam --version >/dev/full'
T E04 output "exit=1 oneline" "standard output" "" "analyze collapse >/dev/full: one line naming standard output, exit 1" \
  'fix table.csv' 'shearjam analyze collapse table.csv --bootstrap 3 >/dev/full'
T E05 output "exit=0 quiet" "" "" "analyze collapse into a closed pipe: quiet, no panic" \
  'fix table.csv' 'shearjam analyze collapse table.csv --bootstrap 3 | head -c1 >/dev/null'
T E06 output "exit=1 oneline" "standard output" "" "bench >/dev/full: one line naming standard output" '' \
  'shearjam bench --n 64 --seconds 0.05 --repeat 1 >/dev/full'
T E07 output "exit=0 quiet" "" "" "bench into a closed pipe: quiet, no panic" '' \
  'shearjam bench --n 64 --seconds 0.05 --repeat 1 | head -c1 >/dev/null'
T E08 output "exit=0,1" "" "o" "run with its standard error on /dev/full (the checks' warning cannot be written): no panic; the run is written" '' \
  'shearjam run tiny.toml -q --out o 2>/dev/full' 'same o '"$F"'/done'
T E09 output "exit=2" "" "" "a bad value with standard error on /dev/full: still exit 2, no panic" '' \
  'shearjam run tiny.toml --set n=nan --out o 2>/dev/full'
T E10 output "exit=2" "" "" "a bad value with standard error closed: still exit 2, no panic" '' \
  'shearjam run tiny.toml --set n=nan --out o 2>&-'
T E11 output "exit=0" "" "s,ref" "sweep run with standard output closed (>&-): exit 0 (Rust puts /dev/null on a closed descriptor); no point file takes descriptor 1: the table is the uninterrupted one" \
  'fix swplan s; cp -a '"$F"'/swdone ref' 'shearjam sweep run s --jobs 1 >&- 2>/dev/null' 'shearjam sweep collect s >/dev/null && sametable s ref'
T E12 output "exit=0,3" "" "r,ref" "reproduce into a closed pipe: stops as on SIGTERM (exit 3) or ends; no panic; the same command finishes with the uninterrupted table" \
  'cp -a '"$F"'/rp ref' 'shearjam reproduce --preset tiny --out r | head -c1 >/dev/null' \
  'shearjam reproduce --preset tiny --out r >/dev/null 2>&1; test -s r/report.md && cmp r/sweep/summary.csv ref/sweep/summary.csv'
T E13 output "exit=1" "standard output" "r" "reproduce >/dev/full: after its plan line, one error line naming standard output, exit 1" '' \
  'shearjam reproduce --preset tiny --out r >/dev/full'
T E14 output "exit=0" "" "f" "plot of a sweep into a closed pipe: figures written, no panic" \
  'fix rp' 'shearjam plot rp/sweep --out f | head -c1 >/dev/null' 'ls f/*.svg >/dev/null'
T E15 output "exit=0,1" "" "o" "run (not quiet) with standard output on /dev/full: no panic; the run is written" '' \
  'shearjam run tiny.toml --out o >/dev/full' 'same o '"$F"'/done'
T E16 output "exit=1 oneline" "" "" "bench --csv into a missing folder: one line naming the file, non-zero" '' \
  'shearjam bench --n 64 --seconds 0.05 --repeat 1 --csv nowhere/b.csv'

# ===========================================================================
# F. Signals: the run ends as the uninterrupted run after a resume
# ===========================================================================
SIGSETUP='fix sig.toml; cp -a '"$F"'/sigref ref'
T F01 signal "exit=0,3" "" "o,ref" "SIGINT 0.05 s after the start: exit 3 (checkpointed) or done; then --resume ends as the uninterrupted run" \
  "$SIGSETUP" 'shearjam run sig.toml -q --out o & p=$!; sleep 0.05; kill -INT $p; wait $p' \
  'shearjam run --resume o -q 2>/dev/null; same o ref'
T F02 signal "exit=0,3" "" "o,ref" "SIGTERM twice in a row: exit 3 or done; --resume ends as the uninterrupted run" \
  "$SIGSETUP" 'shearjam run sig.toml -q --out o & p=$!; sleep 0.3; kill -TERM $p; kill -TERM $p; wait $p' \
  'shearjam run --resume o -q 2>/dev/null; same o ref'
T F03 signal "exit=0,3,129" "" "o,ref" "SIGHUP: the run stops (3 or the signal's 129); --resume ends as the uninterrupted run" \
  "$SIGSETUP" 'shearjam run sig.toml -q --out o & p=$!; sleep 0.3; kill -HUP $p; wait $p' \
  'shearjam run --resume o -q 2>/dev/null; same o ref'
T F04 signal "exit=0" "" "o,ref" "SIGSTOP, then SIGCONT: the run goes on and ends as the uninterrupted run, exit 0" \
  "$SIGSETUP" 'shearjam run sig.toml -q --out o & p=$!; sleep 0.2; kill -STOP $p; sleep 1; kill -CONT $p; wait $p' \
  'same o ref'
T F05 signal "exit=0,3,131" "" "o,ref" "SIGQUIT: stops; --resume ends as the uninterrupted run" \
  "$SIGSETUP" 'shearjam run sig.toml -q --out o & p=$!; sleep 0.3; kill -QUIT $p; wait $p' \
  'shearjam run --resume o -q 2>/dev/null; same o ref'
T F06 signal "exit=0,3" "" "s,ref" "SIGINT to sweep run 0.3 s in: exit 3; the same command finishes the table of the uninterrupted sweep" \
  'fix slowplan s; cp -a '"$F"'/slowref ref' 'shearjam sweep run s --jobs 2 2>/dev/null & p=$!; sleep 0.3; kill -INT $p; wait $p' \
  'shearjam sweep run s --jobs 2 >/dev/null 2>&1; shearjam sweep collect s >/dev/null 2>&1; sametable s ref'
T F07 signal "exit=0,3" "" "o,ref" "SIGINT then SIGTERM 0.01 s apart: exit 3 (or at once, the last checkpoint valid); --resume ends as the uninterrupted run" \
  "$SIGSETUP" 'shearjam run sig.toml -q --out o & p=$!; sleep 0.4; kill -INT $p; sleep 0.01; kill -TERM $p; wait $p' \
  'shearjam run --resume o -q 2>/dev/null; same o ref'
T F08 signal "exit=0,3" "" "o,ref" "SIGTERM to reproduce 0.3 s in: exit 3; the same command finishes, its table the uninterrupted one" \
  'cp -a '"$F"'/rp ref' 'shearjam reproduce --preset tiny --out o >/dev/null 2>&1 & p=$!; sleep 0.3; kill -TERM $p; wait $p' \
  'shearjam reproduce --preset tiny --out o >/dev/null 2>&1; cmp o/sweep/summary.csv ref/sweep/summary.csv'

# ===========================================================================
# G. Concurrency: two processes on one sweep
# ===========================================================================
T G01 concurrency "exit=0,4" "" "s,ref" "two sweep run on one sweep at once: each ends 0 or 4 (busy points elsewhere); the table is the single runner's, no point mixed" \
  'fix slowplan s; cp -a '"$F"'/slowref ref' \
  'shearjam sweep run s --jobs 2 2>/dev/null & a=$!; shearjam sweep run s --jobs 2 2>/dev/null & b=$!; wait $a; ra=$?; wait $b; rb=$?; [ $ra = 4 ] && ra=0; [ $rb = 4 ] && rb=0; exit $((ra + rb))' \
  'shearjam sweep collect s >/dev/null 2>&1; sametable s ref'
T G02 concurrency "exit=0" "" "s,ref" "sweep plan of the same file into a folder being run: a no-op, exit 0; the run goes on to the uninterrupted table" \
  'fix slowplan s; cp -a '"$F"'/slowref ref; fix slow.toml' \
  'shearjam sweep run s --jobs 2 >/dev/null 2>&1 & p=$!; sleep 0.5; shearjam sweep plan slow.toml --out s >/dev/null; r=$?; wait $p; exit $r' \
  'shearjam sweep collect s >/dev/null 2>&1; sametable s ref'
T G03 concurrency "exit=0" "" "s,ref" "sweep collect while the sweep runs: exit 0 (the complete points so far); after the run, the table is the uninterrupted one" \
  'fix slowplan s; cp -a '"$F"'/slowref ref' \
  'shearjam sweep run s --jobs 2 >/dev/null 2>&1 & p=$!; sleep 0.5; shearjam sweep collect s >/dev/null; r=$?; wait $p; exit $r' \
  'shearjam sweep collect s >/dev/null 2>&1; sametable s ref'
T G04 concurrency "exit=0" "" "s,ref" "sweep run --index 0 and --index 1 side by side with a full sweep run: the table is the single runner's" \
  'fix slowplan s; cp -a '"$F"'/slowref ref' \
  'shearjam sweep run s --index 0 2>/dev/null & a=$!; shearjam sweep run s --index 1 2>/dev/null & b=$!; shearjam sweep run s --jobs 1 2>/dev/null; c=$?; wait $a; wait $b; [ $c = 4 ] && c=0; exit $c' \
  'shearjam sweep run s >/dev/null 2>&1; shearjam sweep collect s >/dev/null 2>&1; sametable s ref'
T G05 concurrency "exit=0" "" "a,b" "two runs of one configuration into two folders at once: each its own, both the uninterrupted run" \
  'cp -a '"$F"'/sigref ref; fix sig.toml' \
  'shearjam run sig.toml -q --out a & p=$!; shearjam run sig.toml -q --out b; r=$?; wait $p; exit $((r + $?))' \
  'same a ref && same b ref'

# ===========================================================================
# H. analyze and plot on malformed tables, figures and fits
# ===========================================================================
T H01 table "exit=2 oneline untouched" "t.csv" "" "analyze collapse of an empty file: refused in one line naming it" \
  ': >t.csv' 'shearjam analyze collapse t.csv'
T H02 table "exit=2 oneline" "t.csv" "" "analyze collapse of a header only: refused in one line (no rows)" \
  'head -1 '"$F"'/table.csv >t.csv' 'shearjam analyze collapse t.csv'
T H03 table "exit=2 oneline" "inv_eta" "" "analyze collapse of a table without the inv_eta column: refused in one line naming it" \
  'python3 -c "
import csv,sys
r=list(csv.reader(open(\"'"$F"'/table.csv\")));i=r[0].index(\"inv_eta\")
csv.writer(open(\"t.csv\",\"w\",newline=\"\")).writerows([x[:i]+x[i+1:] for x in r])"' \
  'shearjam analyze collapse t.csv'
T H04 table "exit=0" "" "a.json" "analyze collapse of the table with an extra column: the same fit as without it, exit 0" \
  'sed "1s/\$/,extra/; 2,\$s/\$/,7/" '"$F"'/table.csv >t.csv; cp '"$F"'/table.csv u.csv' \
  'shearjam analyze collapse t.csv --bootstrap 3 --out a.json >/dev/null' \
  'shearjam analyze collapse u.csv --bootstrap 3 --out b.json >/dev/null && cmp <(grep -v table a.json) <(grep -v table b.json)'
T H05 table "exit=2 oneline" "nan" "" "analyze collapse of a table with inv_eta = nan in a row the fit uses: refused in one line naming the line and the value (it read as an empty cell)" \
  'python3 -c "
import csv,json
r=list(csv.reader(open(\"'"$F"'/table.csv\")));i=r[0].index(\"inv_eta\");u=json.load(open(\"'"$F"'/fit.json\"))[\"used\"][0];k=r[0].index(\"index\");j=[x for x in range(1,len(r)) if r[x][k]==str(u)][0];r[j][i]=\"nan\"
csv.writer(open(\"t.csv\",\"w\",newline=\"\")).writerows(r)"' \
  'shearjam analyze collapse t.csv --bootstrap 3'
T H06 table "exit=0" "" "a.json" "analyze collapse of the table with CRLF line ends: the same fit, exit 0" \
  'sed "s/\$/\r/" '"$F"'/table.csv >t.csv; cp '"$F"'/table.csv u.csv' \
  'shearjam analyze collapse t.csv --bootstrap 3 --out a.json >/dev/null' \
  'shearjam analyze collapse u.csv --bootstrap 3 --out b.json >/dev/null && cmp <(grep -v table a.json) <(grep -v table b.json)'
T H07 table "exit=2 oneline" "1e308" "" "analyze collapse of a table with inv_eta = 1e308 in a row the fit uses: refused in one line naming the value and the range" \
  'python3 -c "
import csv,json
r=list(csv.reader(open(\"'"$F"'/table.csv\")));i=r[0].index(\"inv_eta\");u=json.load(open(\"'"$F"'/fit.json\"))[\"used\"][0];k=r[0].index(\"index\");j=[x for x in range(1,len(r)) if r[x][k]==str(u)][0];r[j][i]=\"1e308\"
csv.writer(open(\"t.csv\",\"w\",newline=\"\")).writerows(r)"' \
  'shearjam analyze collapse t.csv --bootstrap 3'
T H08 table "exit=2 oneline" "inv_eta" "" "analyze collapse of a table with inv_eta twice in the header: refused in one line naming it" \
  'sed "1s/\$/,inv_eta/; 2,\$s/\$/,1/" '"$F"'/table.csv >t.csv' 'shearjam analyze collapse t.csv'
T H09 table "exit=2 oneline" "t.csv" "" "analyze collapse of a folder: refused in one line" \
  'mkdir t.csv' 'shearjam analyze collapse t.csv'
T H10 table "exit=2 oneline" "/dev/null" "" "analyze collapse of /dev/null: refused in one line" '' \
  'shearjam analyze collapse /dev/null'
T H11 table "$R" "bootstrap" "" "analyze --bootstrap 0: refused in one line naming the range" 'fix table.csv' \
  'shearjam analyze collapse table.csv --bootstrap 0'
T H12 table "$R" "bootstrap" "" "analyze --bootstrap -1: refused in one line" 'fix table.csv' \
  'shearjam analyze collapse table.csv --bootstrap -1'
T H13 table "$R" "rho-c-range" "" "analyze --rho-c-range 0.9,0.8 (reversed): refused in one line naming the range" 'fix table.csv' \
  'shearjam analyze collapse table.csv --rho-c-range 0.9,0.8'
T H14 table "$R" "rho-c-range" "" "analyze --rho-c-range nan,1: refused in one line" 'fix table.csv' \
  'shearjam analyze collapse table.csv --rho-c-range nan,1'
T H15 table "$R" "rho-c-range" "" "analyze --rho-c-range 0.84 (one number): refused in one line" 'fix table.csv' \
  'shearjam analyze collapse table.csv --rho-c-range 0.84'
T H16 table "$R" "min-overlap" "" "analyze --min-overlap nan: refused in one line naming the range" 'fix table.csv' \
  'shearjam analyze collapse table.csv --min-overlap nan'
T H17 table "$R" "seed" "" "analyze --seed -1: refused in one line" 'fix table.csv' \
  'shearjam analyze collapse table.csv --seed -1'
T H18 table "exit=1,2 oneline absent" "x/f.json" "x/f.json" "analyze --out through a regular file (x is a file): refused in one line before the fit" \
  'fix table.csv; echo mine >x' 'shearjam analyze collapse table.csv --bootstrap 3 --out x/f.json'
T H19 plot "exit=2 oneline absent" "timeseries.csv" "d/run.svg" "plot run of a folder whose timeseries.csv lacks a column: refused in one line naming it" \
  'fix done d; cut -d, -f1,2,4- d/timeseries.csv >t && mv t d/timeseries.csv' 'shearjam plot run d'
T H20 plot "exit=0,2" "" "f" "plot run of a folder whose timeseries.csv has NaN cells: drawn without them, or refused in one line; no panic" \
  'fix done d; sed -i "2s/^[^,]*,[^,]*,[^,]*/0,0,nan/" d/timeseries.csv' 'shearjam plot run d --out f'
T H21 plot "exit=2 oneline untouched" "" "e" "plot run of an empty folder: refused in one line" \
  'mkdir e' 'shearjam plot run e'
T H22 plot "exit=2 oneline untouched" "" "" "plot run --out /dev/null: refused in one line" \
  'fix done d' 'shearjam plot run d --out /dev/null'
T H23 plot "exit=2 oneline untouched" "fit" "f" "plot --fit of a file that is not JSON: refused in one line naming it, nothing drawn" \
  'fix rp; echo "not json" >fit.json' 'shearjam plot rp/sweep --fit fit.json --out f'
T H24 plot "exit=2 oneline untouched" "fit" "f" "plot --fit of a JSON array: refused in one line" \
  'fix rp; echo "[1,2,3]" >fit.json' 'shearjam plot rp/sweep --fit fit.json --out f'
T H25 plot "exit=2 oneline untouched" "fit" "f" "plot --fit with rho_c a string: refused in one line naming rho_c" \
  'fix rp; python3 -c "import json; f=json.load(open(\"'"$F"'/fit.json\")); f[\"rho_c\"]=\"x\"; json.dump(f, open(\"fit.json\", \"w\"))"' 'shearjam plot rp/sweep --fit fit.json --out f'
T H26 plot "exit=1,2 oneline untouched" "file" "file" "plot --out a regular file: refused in one line, the file as it was" \
  'fix rp; echo mine >file' 'shearjam plot rp/sweep --out file'
T H27 plot "exit=2 oneline absent" "summary.csv" "f" "plot of a sweep whose summary.csv is empty: refused in one line, nothing drawn" \
  'fix rp; : >rp/sweep/summary.csv' 'shearjam plot rp/sweep --out f'
T H28 plot "exit=2 oneline absent" "" "f" "plot of a sweep folder that does not exist: refused in one line" '' \
  'shearjam plot nowhere --out f'

# ===========================================================================
# I. Environment
# ===========================================================================
T I01 environment "exit=0" "" "o" "HOME unset: run, exit 0" '' \
  'env -u HOME shearjam run tiny.toml -q --out o' 'same o '"$F"'/done'
T I02 environment "exit=0" "" "o" "TMPDIR a missing folder: run, exit 0" '' \
  'TMPDIR=/nonexistent shearjam run tiny.toml -q --out o' 'same o '"$F"'/done'
T I03 environment "exit=0" "" "o" "LANG=tr_TR.UTF-8 LC_ALL=de_DE (comma decimals elsewhere): the same bytes, exit 0" '' \
  'LANG=tr_TR.UTF-8 LC_ALL=de_DE.UTF-8 shearjam run tiny.toml -q --out o' 'same o '"$F"'/done'
T I04 environment "exit=0,2" "" "o" "SHEARJAM_ISA=junk: ignored or refused in one line; never a panic" '' \
  'SHEARJAM_ISA=junk shearjam run tiny.toml -q --out o'
T I05 environment "$RU" "SLURM_ARRAY_TASK_ID" "s" "sweep run with SLURM_ARRAY_TASK_ID=abc: refused in one line naming it, untouched" \
  'fix swplan s' 'SLURM_ARRAY_TASK_ID=abc shearjam sweep run s'
T I06 environment "$RU" "SLURM_ARRAY_TASK_ID" "s" "sweep run with SLURM_ARRAY_TASK_ID=999 of 4 points: refused in one line naming it, untouched" \
  'fix swplan s' 'SLURM_ARRAY_TASK_ID=999 shearjam sweep run s'
T I07 environment "$RU" "SLURM_ARRAY_TASK_COUNT" "s" "SLURM_ARRAY_TASK_ID=0 SLURM_ARRAY_TASK_COUNT=0: refused in one line naming the count, untouched" \
  'fix swplan s' 'SLURM_ARRAY_TASK_ID=0 SLURM_ARRAY_TASK_COUNT=0 shearjam sweep run s'
T I08 environment "exit=0" "" "o" "TERM=dumb COLUMNS=0 LINES=0 without -q: run, exit 0" '' \
  'TERM=dumb COLUMNS=0 LINES=0 shearjam run tiny.toml --out o' 'same o '"$F"'/done'
T I09 environment "exit=0" "" "o" "PATH empty, the binary by its path: run, exit 0" '' \
  'env PATH= "$(command -v shearjam)" run tiny.toml -q --out o' 'same o '"$F"'/done'
T I10 environment "exit=0" "" "o" "an empty environment (env -i): run, exit 0" '' \
  'env -i "$(command -v shearjam)" run tiny.toml -q --out o' 'same o '"$F"'/done'

# ===========================================================================
# J. bench, sweep and reproduce arguments
# ===========================================================================
T J01 bench "$R" "--n" "" "bench --n 0: refused in one line naming --n and its range" '' 'shearjam bench --n 0'
T J02 bench "$R" "--n" "" "bench --n 3: refused in one line naming --n and its range" '' 'shearjam bench --n 3'
T J03 bench "$R" "1000000000" "" "bench --n 1000000000: refused in one line (range or memory)" '' 'shearjam bench --n 1000000000'
T J04 bench "$R" "--seconds" "" "bench --seconds nan: refused in one line naming the value" '' 'shearjam bench --seconds nan'
T J05 bench "$R" "--seconds" "" "bench --seconds -1: refused in one line" '' 'shearjam bench --seconds -1'
T J06 bench "$R" "--seconds" "" "bench --seconds inf: refused in one line (an endless bench)" '' 'shearjam bench --seconds inf'
T J07 bench "$R" "--repeat" "" "bench --repeat 0: refused in one line" '' 'shearjam bench --repeat 0'
T J08 bench "$R" "--dt" "" "bench --dt nan: refused in one line" '' 'shearjam bench --dt nan'
T J09 bench "$R" "--dt" "" "bench --dt 10: refused in one line (unstable)" '' 'shearjam bench --dt 10 --n 64'
T J10 bench "$R" "--rate" "" "bench --rate nan: refused in one line" '' 'shearjam bench --rate nan'
T J11 bench "$R" "--threads" "" "bench --threads 0: refused in one line" '' 'shearjam bench --threads 0'
T J12 bench "$R" "f16" "" "bench --scalar f16: refused in one line naming it" '' 'shearjam bench --scalar f16'
T J13 bench "$R" "junk" "" "bench --layout junk: refused in one line naming it" '' 'shearjam bench --layout junk'
T J14 bench "$R" "--n" "" "bench --n ,, (an empty list): refused in one line" '' 'shearjam bench --n ,,'
T J15 bench "exit=1,2 oneline" "lmp" "" "bench --lammps --lmp /nonexistent: one line naming the executable" '' \
  'shearjam bench --n 64 --seconds 0.05 --repeat 1 --lammps --lmp /nonexistent'
T J16 bench "exit=1,2 oneline untouched" "" "file" "bench --plot at a regular file: one line, the file as it was" \
  'echo mine >file' 'shearjam bench --n 64 --seconds 0.05 --repeat 1 --plot file'
T J17 bench "$R" "--seconds" "" "bench --seconds 1e9: refused in one line (a 30-year bench)" '' 'shearjam bench --seconds 1e9'
T J18 sweep-args "exit=2 oneline untouched" "watch" "s" "sweep status --watch nan: refused in one line naming the range" \
  'fix swplan s' 'shearjam sweep status s --watch nan'
T J19 sweep-args "exit=2 oneline untouched" "watch" "s" "sweep status --watch 0: refused in one line naming 0.1 to 86400" \
  'fix swplan s' 'shearjam sweep status s --watch 0'
T J20 sweep-args "exit=2 oneline untouched" "jobs" "s" "sweep run --jobs 0: refused in one line, untouched" \
  'fix swplan s' 'shearjam sweep run s --jobs 0'
T J21 sweep-args "exit=2 oneline untouched" "jobs" "s" "sweep run --jobs 1000000: refused in one line naming the range, untouched" \
  'fix swplan s' 'shearjam sweep run s --jobs 1000000'
T J22 sweep-args "exit=2 oneline untouched" "shard" "s" "sweep run --shard 3/2: refused in one line naming I < K, untouched" \
  'fix swplan s' 'shearjam sweep run s --shard 3/2'
T J23 sweep-args "exit=2 oneline untouched" "shard" "s" "sweep run --shard 0/0: refused in one line, untouched" \
  'fix swplan s' 'shearjam sweep run s --shard 0/0'
T J24 sweep-args "exit=2 oneline untouched" "shard" "s" "sweep run --shard a/b: refused in one line, untouched" \
  'fix swplan s' 'shearjam sweep run s --shard a/b'
T J25 sweep-args "exit=2 oneline untouched" "index" "s" "sweep run --index -1: refused in one line, untouched" \
  'fix swplan s' 'shearjam sweep run s --index -1'
T J26 sweep-args "exit=2 oneline untouched" "time" "s" "sweep slurm --time junk: refused in one line naming it, nothing written" \
  'fix swplan s' 'shearjam sweep slurm s --time junk'
T J27 sweep-args "exit=2 oneline untouched" "time" "s" "sweep slurm --time 1:2:3:4 (four fields; sbatch takes M, M:S, H:M:S, D-H, D-H:M, D-H:M:S): refused in one line, nothing written" \
  'fix swplan s' 'shearjam sweep slurm s --time 1:2:3:4'
T J28 sweep-args "exit=2 oneline untouched" "throttle" "s" "sweep slurm --throttle 0: refused in one line, nothing written" \
  'fix swplan s' 'shearjam sweep slurm s --throttle 0'
T J29 sweep-args "exit=2 oneline untouched" "partition" "s" "sweep slurm --partition with a newline and an #SBATCH line: refused in one line (it would inject a line into the script), nothing written" \
  'fix swplan s' "shearjam sweep slurm s --partition \$'x\\n#SBATCH --uid=0'"
T J30 sweep-args "exit=2 oneline untouched" "partition" "s" "sweep slurm --partition 'a; rm -rf ~': refused in one line (no shell words in a partition name)" \
  'fix swplan s' "shearjam sweep slurm s --partition 'a; rm -rf ~'"
T J31 reproduce "exit=2 oneline absent" "nope" "r" "reproduce --preset nope: refused in one line naming quick, full, tiny; nothing written" '' \
  'shearjam reproduce --preset nope --out r'
T J32 reproduce "exit=2 oneline absent" "" "r" "reproduce --quick --preset tiny: refused in one line (two presets), nothing written" '' \
  'shearjam reproduce --quick --preset tiny --out r'
T J33 reproduce "exit=2 oneline absent" "jobs" "r" "reproduce --jobs 1000000000: refused in one line naming the range, nothing written" '' \
  'shearjam reproduce --preset tiny --jobs 1000000000 --out r'
T J34 reproduce "exit=2 oneline untouched" "" "done" "reproduce --out a run folder: refused in one line, untouched" \
  'fix done' 'shearjam reproduce --preset tiny --out done'

# ---------------------------------------------------------------------------
# The table
# ---------------------------------------------------------------------------
END=$(date +%s)
{
  echo "# A hostile pass: the command line against a hostile user"
  echo
  echo "Generated by \`docs/studies/hostile_pass.sh target/release/shearjam\` (regenerate: \`cargo build --release -p shearjam --bin shearjam && docs/studies/hostile_pass.sh\`)"
  echo "on $(date -u +%Y-%m-%d) with $("$BIN" --version), $(nproc) cores, $((END - START)) s in all."
  echo "Each case runs in a fresh folder under \`timeout $TO\`; *expected* is written in the script beside the case,"
  echo "*observed* and the verdict are the script's measurements (exit code, stderr's lines and first line, panic,"
  echo "timeout, a listing and SHA-256 of everything outside the named folder, the named folder before and after, the case's check)."
  echo "\`tiny.toml\` in every case folder: \`n = 16, rho = 0.6, sigma = 1e-2, strain = 0.05, transient = 0\`; \`init.toml\` the same without n and rho (a start file sets them);"
  echo "\`same A B\`: the run folders hold the same summary.json, timeseries.csv, trajectory.gsd, final.xyz and gx.csv."
  echo
  echo "**$NCASES cases, $NPASS passed, $((NCASES - NPASS)) failed.**$([ -n "$FAILED_IDS" ] && echo " Failed:$FAILED_IDS")"
  echo
  echo "| id | class | command | expected | observed | verdict |"
  echo "|---|---|---|---|---|---|"
  cat "$ROWS"
} >"$OUTMD"
echo "hostile_pass.sh: $NCASES cases, $NPASS passed, $((NCASES - NPASS)) failed; table in $OUTMD$([ -n "$FAILED_IDS" ] && echo "; failed cases kept in $ROOT/cases")" >&2
[ "$NCASES" = "$NPASS" ] && { chmod -R u+rwX "$ROOT"; rm -rf "$ROOT"; }
[ "$NCASES" = "$NPASS" ]
