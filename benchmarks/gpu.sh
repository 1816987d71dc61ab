#!/usr/bin/env bash
# One command on a CUDA machine: the throughput benchmark at batch 65,536, both precisions,
# the 3-DOF arm and the LWR4+, in under 5 minutes; JSON and log to ${OUT:-benchmarks/results}.
#
#   bash benchmarks/gpu.sh                 # pip-installs jax's CUDA 12 wheels (network)
#   WHEELS=dir bash benchmarks/gpu.sh      # or from a folder of wheels (no network)
#
# The wheels: the project's pins (pyproject.toml: jax 0.10.2, mujoco/mujoco-mjx 3.17.0) plus
# jax's CUDA 12 plugin of the same version: "jax[cuda12]==0.10.2" (jax-cuda12-plugin,
# jax-cuda12-pjrt and the nvidia-* CUDA 12 runtime wheels it names). The CPU tests never
# use this script; CI has no GPU.
set -euo pipefail
cd "$(dirname "$0")/.."
OUT="${OUT:-benchmarks/results}"
mkdir -p "$OUT"
PY="${PYTHON:-python3}"
if [ -n "${WHEELS:-}" ]; then
  "$PY" -m pip install -q --no-index --find-links "$WHEELS" -e . "jax[cuda12]==0.10.2"
else
  "$PY" -m pip install -q -e . "jax[cuda12]==0.10.2"
fi
"$PY" -c "import jax; d = jax.devices(); print(d); assert d[0].platform == 'gpu', 'no GPU seen by JAX'"
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader || true
# 65,536 rollouts × 200 control steps per call; the MuJoCo-C peers run on the host CPU.
timeout 290 "$PY" -u benchmarks/throughput.py --json --robots arm3,lwr4plus \
  --batches 65536 --dtypes float32,float64 --steps 200 --target-s 5 --point-timeout 120 \
  --no-sharded > "$OUT/gpu-throughput.json" 2> >(tee "$OUT/gpu-throughput.log" >&2)
echo "wrote $OUT/gpu-throughput.json"
