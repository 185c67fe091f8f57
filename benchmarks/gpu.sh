#!/usr/bin/env bash
# GPU benchmark (issue 6, item 5): run on an H100/H200 machine from the repository root.
#   bash benchmarks/gpu.sh            # ~5-10 min: float32 and float64, 1e3 .. 1e6 seeds (budget-capped)
#   QUICK=1 bash benchmarks/gpu.sh    # ~2 min
#   SMOKE=1 bash benchmarks/gpu.sh    # seconds, on any device: that the scripts run
# Needs jax with CUDA (pip install -U "jax[cuda12]") in the active Python (PY=...).
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-python}
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv 2>/dev/null || true
export XLA_PYTHON_CLIENT_PREALLOCATE=false
OUT=${OUT:-benchmarks/results/gpu-$(date +%Y%m%d-%H%M).json}
if [[ "${SMOKE:-0}" == "1" ]]; then
  timeout 300 "$PY" benchmarks/gpu.py --smoke --out "$OUT"
elif [[ "${QUICK:-0}" == "1" ]]; then
  timeout 300 "$PY" benchmarks/gpu.py --quick --out "$OUT" --budget-s 200
else
  timeout 590 "$PY" benchmarks/gpu.py --out "$OUT" --budget-s 480
fi
echo "results: $OUT"
