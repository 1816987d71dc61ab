#!/usr/bin/env bash
# Issue 19's acceptance runs (the plant != model): each step is one ppcr command, timed.
#   1. the problem shown: the Panda's derived defaults and its nominally tuned (14 N,
#      1,200 N/m) gains over 256 plants of a realistic spec (ppcr robustness);
#   2. robust tuning of the Panda to (14 N, 1,200 N/m) and of the LWR4+ push to (25 N,
#      850 N/m) with an unknown 0-2 kg payload (ppcr tune --plant), each re-simulated on 256
#      fresh plants by an independent ppcr robustness call (another seed); where the pair is
#      infeasible the gains file holds the closest feasible pair, which that call re-checks;
#   3. the ISO/TS 15066 clamped-hand collision at 0.25 m/s over the same 256 fresh plants
#      with the Panda's robust gains (ppcr robustness --region).
# Usage: bash benchmarks/robust_tuning.sh [OUT_DIR] [STEP...]   (steps: 1a 1b 1c 2p 2pv 2l 2lv 3h;
#   2ps 2psv 2ls 2lsv: 2p/2l with --search 3, the gains x plants grid when the rounds miss)
# Outputs: OUT_DIR/<step>/ (robustness.md/.json + PNGs), OUT_DIR/<step>.json, times.txt.
set -u
OUT=${1:-benchmarks/results/robust}
shift || true
STEPS=${*:-1a 1b 1c 2p 2pv 2l 2lv 3h}
mkdir -p "$OUT"
PANDA_SPEC="payload=0:1.5,payload_com=0.1,link_mass=0.1,coulomb=0:0.5,viscous=0:0.1,delay=0:2,q_counts=2**19,q_noise=1e-5,qd_noise=1e-3,seed=1"
LWR_SPEC="payload=0:2,seed=2"
N=256
# Tuning plants of the robust tunes (2p 2l 2ps 2ls): S=64 bash ... for a finer 95 % quantile.
S=${S:-32}
. "$(dirname "$0")/timed.sh"
for s in $STEPS; do
  case $s in
    1a) timed panda_nominal_tune ppcr tune --robot panda --scenario pulse --threshold 14 \
          --stiffness 1200 --tune k,ks,rho_inf,kv --method grad --json --save "$OUT/panda_nominal_gains.json" ;;
    1b) timed panda_defaults_robustness ppcr robustness --robot panda --scenario pulse \
          --plant "$PANDA_SPEC" --samples $N --seed 0 --target-threshold 14 \
          --target-stiffness 1200 --json --out "$OUT/panda_defaults" ;;
    1c) timed panda_nominal_robustness ppcr robustness --gains "$OUT/panda_nominal_gains.json" \
          --plant "$PANDA_SPEC" --samples $N --seed 0 --json --out "$OUT/panda_nominal" ;;
    2p) timed panda_robust_tune ppcr tune --robot panda --scenario pulse --threshold 14 \
          --stiffness 1200 --tune k,ks,rho_inf,kv --method grad --plant "$PANDA_SPEC" \
          --samples $S --validate 0 --json --save "$OUT/panda_robust_gains.json" ;;
    2pv) timed panda_robust_validation ppcr robustness --gains "$OUT/panda_robust_gains.json" \
          --plant "$PANDA_SPEC" --samples $N --seed 7 --json --out "$OUT/panda_robust" ;;
    2l) timed lwr_robust_tune ppcr tune --robot lwr4plus --scenario push --threshold 25 \
          --stiffness 850 --tune k,ks,rho_inf,kv --method grid --plant "$LWR_SPEC" \
          --samples $S --validate 0 --json --save "$OUT/lwr_robust_gains.json" ;;
    2lv) timed lwr_robust_validation ppcr robustness --gains "$OUT/lwr_robust_gains.json" \
          --plant "$LWR_SPEC" --samples $N --seed 7 --json --out "$OUT/lwr_robust" ;;
    2ps) timed panda_search_tune ppcr tune --robot panda --scenario pulse --threshold 14 \
          --stiffness 1200 --tune k,ks,rho_inf,kv --method grad --plant "$PANDA_SPEC" \
          --samples $S --validate 0 --search 3 --json --save "$OUT/panda_search_gains.json" ;;
    2psv) timed panda_search_validation ppcr robustness --gains "$OUT/panda_search_gains.json" \
          --plant "$PANDA_SPEC" --samples $N --seed 7 --json --out "$OUT/panda_search" ;;
    2ls) timed lwr_search_tune ppcr tune --robot lwr4plus --scenario push --threshold 25 \
          --stiffness 850 --tune k,ks,rho_inf,kv --method grid --plant "$LWR_SPEC" \
          --samples $S --validate 0 --search 3 --json --save "$OUT/lwr_search_gains.json" ;;
    2lsv) timed lwr_search_validation ppcr robustness --gains "$OUT/lwr_search_gains.json" \
          --plant "$LWR_SPEC" --samples $N --seed 7 --json --out "$OUT/lwr_search" ;;
    3h) timed panda_robust_hand ppcr robustness --gains "$OUT/panda_robust_gains.json" \
          --plant "$PANDA_SPEC" --samples $N --seed 7 --region hand --contact clamped \
          --speed 0.25 --json --out "$OUT/panda_robust_hand" ;;
    *) echo "unknown step $s" >&2 ;;
  esac
done
