#!/usr/bin/env bash
# Issue 20's acceptance runs (Remark 5: a persistent contact and the post-impact strategy),
# each step one ppcr command, timed:
#   c1. the Panda's nominally tuned (14 N, 1,200 N/m) gains, hand clamped at 0.25 m/s with
#       the path going on 0.2 m past first contact: strategy none, stop, retract
#       (ppcr stiffness --gains ... --region hand --speed 0.25 --strategy NAME);
#   c2. tuning with the strategy: ppcr tune --region hand --contact clamped --speed 0.25
#       --strategy stop, its report (the speed table with the clamping's columns for hand,
#       lower arm and chest: the largest safe speed with and without the strategy);
#   c3. the saved gains file re-simulated by independent ppcr stiffness calls (the
#       strategy read from the file; and --strategy none with the same gains);
#   c4. the arm3 wall (Fig. 8) with each strategy: ppcr reproduce --quick (metrics
#       wall.strategy).
# Usage: bash benchmarks/clamping.sh [OUT_DIR] [STEP...]   (steps: c1 c2 c3 c4)
set -u
OUT=${1:-benchmarks/results/clamping}
shift || true
STEPS=${*:-c1 c2 c3 c4}
mkdir -p "$OUT"
NOMINAL=benchmarks/results/robust/panda_nominal_gains.json
. "$(dirname "$0")/timed.sh"
for s in $STEPS; do
  case $s in
    c1) for st in none stop retract; do
          timed "panda_nominal_hand_$st" ppcr stiffness --gains "$NOMINAL" --region hand \
            --speed 0.25 --strategy "$st" --json
        done ;;
    c2) timed panda_strategy_tune ppcr tune --robot panda --scenario pulse --threshold 14 \
          --stiffness 1200 --tune k,ks,rho_inf,kv --region hand --contact clamped --speed 0.25 \
          --strategy stop --save "$OUT/panda_strategy_gains.json" --report "$OUT/panda_strategy" \
          --regions hand,lower_arm,chest --json ;;
    c3) timed panda_strategy_resim ppcr stiffness --gains "$OUT/panda_strategy_gains.json" \
          --region hand --speed 0.25 --json
        timed panda_strategy_resim_none ppcr stiffness --gains "$OUT/panda_strategy_gains.json" \
          --region hand --speed 0.25 --strategy none --json ;;
    c4) timed arm3_wall_reproduce ppcr reproduce --quick --out "$OUT/reproduce" ;;
    *) echo "unknown step $s" >&2 ;;
  esac
done
