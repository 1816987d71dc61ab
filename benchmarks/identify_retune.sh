#!/usr/bin/env bash
# Issue 21's acceptance: the gains re-tuned on the *identified* plant meet their targets when
# re-simulated on the hidden *true* plant. Each step is one command, timed (timed.sh):
#   h   the hidden true Panda plant as a plant file (hidden.json: 1 kg payload at
#       (0.02, -0.015, 0.04) m in the flange frame, viscous 0.05 / Coulomb 0.3 on every
#       joint, 1-period delay, q noise 1e-5), checked equal to the Plant it records a 20 s
#       1 kHz log from (hidden_check.json), and that log (log.csv)  [identify_retune.py];
#   id  ppcr identify log.csv -> identified.json (the plant file) and identify.json;
#   rt  ppcr tune --plant identified.json to (T, K) -> retuned.json;
#   nt  the control: the nominal tune (no --plant) to the same pair -> nominal.json;
#   rv, nv  each gains file re-simulated on the hidden plant by an independent call:
#       ppcr robustness --plant hidden.json --samples 8 --seed 5 (8 noise draws of it);
#   s   summary.md (the table of the numbers and the wall times).
# Usage: bash benchmarks/identify_retune.sh [OUT_DIR] [STEP...]   (steps: h id rt nt rv nv s)
# Env: T (threshold [N], 14), K (stiffness [N/m], 1200).
set -u
OUT=${1:-benchmarks/results/identify_retune}
shift || true
STEPS=${*:-h id rt nt rv nv s}
T=${T:-14}
K=${K:-1200}
HERE=$(dirname "$0")
PY=${PY:-python}
mkdir -p "$OUT"
. "$HERE/timed.sh"
for s in $STEPS; do
  case $s in
    h) timed hidden_and_log "$PY" "$HERE/identify_retune.py" hidden "$OUT" ;;
    id) timed identify ppcr identify "$OUT/log.csv" --robot panda --out "$OUT/identified.json" \
          --json ;;
    rt) timed retune ppcr tune --robot panda --scenario pulse --threshold "$T" --stiffness "$K" \
          --tune k,ks,rho_inf,kv --method grad --plant "$OUT/identified.json" --samples 16 \
          --validate 0 --json --save "$OUT/retuned.json" ;;
    nt) timed nominal_tune ppcr tune --robot panda --scenario pulse --threshold "$T" \
          --stiffness "$K" --tune k,ks,rho_inf,kv --method grad --json --save "$OUT/nominal.json" ;;
    rv) timed retuned_hidden ppcr robustness --gains "$OUT/retuned.json" --plant "$OUT/hidden.json" \
          --samples 8 --seed 5 --json --out "$OUT/retuned_hidden" ;;
    nv) timed nominal_hidden ppcr robustness --gains "$OUT/nominal.json" --plant "$OUT/hidden.json" \
          --samples 8 --seed 5 --json --out "$OUT/nominal_hidden" ;;
    s) "$PY" "$HERE/identify_retune.py" summary "$OUT" > /dev/null ;;
    *) echo "unknown step $s" >&2 ;;
  esac
done
