#!/bin/bash
# Reproduces docs/studies/implicit_step.md.
#   docs/studies/implicit_step.sh states   # the program's steady states (ROS2, automatic dt)
#   docs/studies/implicit_step.sh tables   # program time series, spectra, prototype runs
# Work folder: $W (default /tmp/ij). Needs target/release/shearjam and a Python
# with numpy and scipy ($PY, default /tmp/ijvenv/bin/python:
#   python3 -m venv /tmp/ijvenv && /tmp/ijvenv/bin/pip install numpy scipy).
set -e
W=${W:-/tmp/ij}
PY=${PY:-/tmp/ijvenv/bin/python}
HERE=$(cd "$(dirname "$0")" && pwd)
S="$PY $HERE/implicit_step.py"
mkdir -p $W/spec $W/proto $W/ref
cd $W
[ -x $W/shearjam ] || cp $HERE/../../target/release/shearjam $W/shearjam
B=$W/shearjam

# chain START SIGMA T NSEG PREFIX: NSEG runs of time T at SIGMA, each from the last one's final.xyz
chain() {
  local start=$1 sigma=$2 T=$3 nseg=$4 pre=$5
  for k in $(seq 1 $nseg); do
    local o=${pre}_seg$k
    [ -e $o/summary.json ] || { rm -rf $o; $B run -q --out $o --set init=$start --set sigma=$sigma --set time=$T --set transient=0 --set frame_every=0 > $o.log 2>&1 || true; }
    start=$o/final.xyz
    [ -e $start ] || break
  done
}

states() {
  # sigma = 1e-4 from random starts, strain 2 (1 discarded)
  for n in 256 1024; do for rho in 0.83 0.838; do
    o=s1e-4_n${n}_rho${rho}
    [ -e $o/summary.json ] || $B run -q --out $o --set n=$n --set rho=$rho --set sigma=1e-4 --set strain=2 --set transient=1 --set seed=1 --set frame_every=0 > $o.log 2>&1 || true
  done; done
  # N = 256, rho = 0.838 jams at sigma = 1e-4 from a random start; second try through sigma = 1e-3
  o=s1e-3_n256_rho0.838
  [ -e $o/summary.json ] || $B run -q --out $o --set n=256 --set rho=0.838 --set sigma=1e-3 --set strain=2 --set transient=1 --set seed=2 --set frame_every=0 > $o.log 2>&1 || true
  o=s1e-4_n256_rho0.838b
  [ -e $o/summary.json ] || $B run -q --out $o --set init=s1e-3_n256_rho0.838/final.xyz --set sigma=1e-4 --set strain=1.5 --set transient=0.5 --set frame_every=0 > $o.log 2>&1 || true
  # sigma = 1e-5: four segments of time 1e5 from the sigma = 1e-4 states
  chain s1e-4_n256_rho0.83/final.xyz 1e-5 1e5 4 s1e-5_n256_rho0.83
  chain s1e-4_n1024_rho0.83/final.xyz 1e-5 1e5 4 s1e-5_n1024_rho0.83
  chain s1e-4_n1024_rho0.838/final.xyz 1e-5 1e5 4 s1e-5_n1024_rho0.838
  # sigma = 1e-6: two segments of time 1e5 from the last sigma = 1e-5 segment
  chain s1e-5_n256_rho0.83_seg4/final.xyz 1e-6 1e5 2 s1e-6_n256_rho0.83
  chain s1e-5_n1024_rho0.83_seg4/final.xyz 1e-6 1e5 2 s1e-6_n1024_rho0.83
}

tables() {
  # 1. the program's stability dt, accuracy-rule dt and step error (steady windows)
  for d in s1e-4_n256_rho0.83 s1e-4_n1024_rho0.83 s1e-4_n1024_rho0.838; do
    $S series $d > spec/series_$d.json
  done
  for d in s1e-5_*_seg[234] s1e-6_*_seg[12]; do
    [ -e $d/summary.json ] && $S series $d > spec/series_$d.json
  done
  # 2. spectra at the end of each steady run
  for d in s1e-4_n256_rho0.83 s1e-4_n1024_rho0.83 s1e-5_n256_rho0.83_seg4 s1e-5_n1024_rho0.83_seg4 s1e-5_n1024_rho0.838_seg4 s1e-6_n256_rho0.83_seg2 s1e-6_n1024_rho0.83_seg2; do
    sig=$(python3 -c "import json;print(json.load(open('$d/summary.json'))['sigma'])")
    [ -e $d/final.xyz ] && $S spectrum $d/final.xyz $sig --dt 0.2 0.45 1 3 10 30 100 300 1000 > spec/$d.json
  done
  # 3. the prototype (fully implicit ROS2, embedded error control) against the program over the same stretch
  proto() { # NAME START SIGMA TIME TOL REFRUN [EXTRA OPTIONS]
    local name=$1 start=$2 sigma=$3 T=$4 tol=$5 refrun=$6; shift 6
    $S implicit $start $sigma --time $T --tol $tol --cg-frac 0.1 --warm --wall 1500 "$@" --out proto/$name.csv > proto/$name.json
    $S reference $refrun --time $T > proto/$name.ref.json
  }
  for n in 256 1024; do
    [ -e ref/s1e-4_n${n}_rho0.83 ] || $B run -q --out ref/s1e-4_n${n}_rho0.83 --set init=s1e-4_n${n}_rho0.83/final.xyz --set sigma=1e-4 --set time=3000 --set transient=0 --set frame_every=0 || true
  done
  proto n256_rho0.83_s1e-4_tol1e-5 s1e-4_n256_rho0.83/final.xyz 1e-4 3000 1e-5 ref/s1e-4_n256_rho0.83
  proto n1024_rho0.83_s1e-4_tol1e-5 s1e-4_n1024_rho0.83/final.xyz 1e-4 1500 1e-5 ref/s1e-4_n1024_rho0.83
  for tol in 1e-5 3e-5 1e-4 3e-4; do
    proto n256_rho0.83_s1e-5_tol$tol s1e-5_n256_rho0.83_seg1/final.xyz 1e-5 2e4 $tol s1e-5_n256_rho0.83_seg2
  done
  for tol in 1e-5 1e-4; do
    proto n1024_rho0.83_s1e-5_tol$tol s1e-5_n1024_rho0.83_seg1/final.xyz 1e-5 1e4 $tol s1e-5_n1024_rho0.83_seg2
    proto n1024_rho0.838_s1e-5_tol$tol s1e-5_n1024_rho0.838_seg1/final.xyz 1e-5 1e4 $tol s1e-5_n1024_rho0.838_seg2
  done
  proto n1024_rho0.83_s1e-5_tol1e-5_cg1 s1e-5_n1024_rho0.83_seg1/final.xyz 1e-5 1e4 1e-5 s1e-5_n1024_rho0.83_seg2 --cg-frac 1
  proto n1024_rho0.83_s1e-5_tol1e-5_ant s1e-5_n1024_rho0.83_seg1/final.xyz 1e-5 1e4 1e-5 s1e-5_n1024_rho0.83_seg2 --anticipate 1
  proto n1024_rho0.838_s1e-5_tol1e-5_ant s1e-5_n1024_rho0.838_seg1/final.xyz 1e-5 1e4 1e-5 s1e-5_n1024_rho0.838_seg2 --anticipate 1
  proto n1024_rho0.838late_s1e-5_tol1e-5 s1e-5_n1024_rho0.838_seg3/final.xyz 1e-5 1e4 1e-5 s1e-5_n1024_rho0.838_seg4
  proto n256_rho0.83_s1e-6_tol1e-5 s1e-6_n256_rho0.83_seg1/final.xyz 1e-6 5e4 1e-5 s1e-6_n256_rho0.83_seg2
  proto n1024_rho0.83_s1e-6_tol1e-5 s1e-6_n1024_rho0.83_seg1/final.xyz 1e-6 2e4 1e-5 s1e-6_n1024_rho0.83_seg2
  # 4. local error of one step against a converged reference, at the end of sigma = 1e-5 segments
  $S localerr s1e-5_n256_rho0.83_seg1/final.xyz 1e-5 --dt 1 4 16 64 256 > spec/localerr_n256_s1e-5.json
  $S localerr s1e-5_n1024_rho0.83_seg1/final.xyz 1e-5 --dt 1 4 16 64 256 > spec/localerr_n1024_s1e-5.json
  for f in proto/n1024_rho0.83_s1e-5_tol1e-5 proto/n1024_rho0.838_s1e-5_tol1e-5 proto/n256_rho0.83_s1e-5_tol1e-5 proto/n256_rho0.83_s1e-6_tol1e-5; do
    $S events $f.csv > $f.events
  done
  # 5. the cost of a CG iteration against the program's ROS2 step, the same minute
  $S export s1e-5_n1024_rho0.83_seg2/final.xyz 1e-5 net_n1024.txt
  rustc -C opt-level=3 -C target-cpu=native $HERE/../../host/examples/cg_cost.rs -o $W/cg_cost
  for k in 1 2 3; do
    rm -rf tcost; t0=$(date +%s.%N)
    $B run -q --out tcost --set init=s1e-5_n1024_rho0.83_seg2/final.xyz --set sigma=1e-5 --set time=2000 --set transient=0 --set frame_every=0 > /dev/null 2>&1
    t1=$(date +%s.%N)
    python3 -c "import json; print('program us per ROS2 step', ($t1 - $t0) / json.load(open('tcost/summary.json'))['steps'] * 1e6)"
    ./cg_cost net_n1024.txt 3 10000
  done
  # the same in instructions (load-independent): two run lengths each, subtracted
  for r in 2000 4000; do valgrind --tool=callgrind --callgrind-out-file=cg_$r.out ./cg_cost net_n1024.txt 3 $r cg 2>&1 | grep Collected; done
  for T in 200 400; do
    rm -rf vg$T
    valgrind --tool=callgrind --callgrind-out-file=prog_$T.out $B run -q --out vg$T --set init=s1e-5_n1024_rho0.83_seg2/final.xyz --set sigma=1e-5 --set time=$T --set transient=0 --set frame_every=0 2>&1 | grep Collected
    python3 -c "import json; print('steps', json.load(open('vg$T/summary.json'))['steps'])"
  done
}

"$@"
