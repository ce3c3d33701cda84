#!/usr/bin/env bash
# Runs on the GPU machine (the `device` tool), in a copy of this repository, in ONE call:
# the GPU tests of the rendering core (tests/test_cuda.py) and the render benchmark.
#   carry: [".whl"]   (prepare it here first: bash tools/prepare_device_wheels.sh)
#   command: bash tools/device_gpu_tests.sh
# Writes logs and JSON under $OUT (or ./device_out when OUT is unset).
set -uo pipefail
source tools/device_env.sh || exit $?
LOG="$OUT/render_gpu_tests.log"
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv | tee "$LOG"
python3 -c "import torch, gsplat; print('torch', torch.__version__, 'gsplat', gsplat.__version__)" | tee -a "$LOG"
plenoci_build_extensions | tee -a "$LOG"
python3 -m pytest -q -rA -s -p no:cacheprovider tests/test_cuda.py 2>&1 | tee -a "$LOG" | grep -E "err|passed|failed|Error|assert" | tail -40
python3 benchmarks/bench_render.py --out "$OUT/bench_render.json" 2>&1 | tee -a "$LOG" | tail -12
