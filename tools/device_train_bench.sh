#!/usr/bin/env bash
# On the GPU machine (device tool), from the repo root, in ONE call:
#   1. install the carried wheels and set the environment (tools/device_env.sh),
#   2. JIT-compile gsplat 1.5.3 (~1 min the first time on a fresh machine),
#   3. check that `ns-train plenoci-splat --help` and `ns-train splatfacto --help` work,
#   4. run the GPU tests: pytest -m gpu tests/test_splat_*.py,
#   5. train plenoci-splat and stock splatfacto on the same capture, same steps, same GPU, and write the
#      PSNR / SSIM / time-per-1k-steps table to $OUT (bench_table.md, bench_results.json).
#
# Environment knobs: STEPS (default 3000), BENCH_DATA (a capture folder to use instead of the generated box
# capture; carry it), BENCH_VIEWS / BENCH_W / BENCH_H (generated capture size), SKIP_TESTS=1, SKIP_BENCH=1.
set -uo pipefail
OUT=${OUT:-/tmp/plenoci_out}
mkdir -p "$OUT"
LOG="$OUT/device_train_bench.log"
exec > >(tee -a "$LOG") 2>&1
say() { echo "[device_train_bench $(date -u +%H:%M:%S)] $*"; }

source tools/device_env.sh || exit $?
say "CUDA_HOME=${CUDA_HOME:-unset}; $(python3 -c 'import torch;print("torch",torch.__version__,torch.cuda.get_device_name(0))')"

t0=$(date +%s)
python3 - <<'EOF' || { say "gsplat CUDA build failed"; exit 4; }
import time, torch
t = time.time()
from gsplat.cuda._backend import _C
assert _C is not None, "gsplat extension did not build"
from gsplat.rendering import rasterization
m = torch.zeros(1, 3, device="cuda"); m[0, 2] = 2
q = torch.tensor([[1.0, 0, 0, 0]], device="cuda")
r, a, _ = rasterization(m, q, torch.full((1, 3), 0.2, device="cuda"), torch.ones(1, device="cuda"),
                        torch.ones(1, 3, device="cuda"), torch.eye(4, device="cuda")[None],
                        torch.tensor([[[50.0, 0, 16], [0, 50.0, 16], [0, 0, 1]]], device="cuda"), 32, 32,
                        packed=False, with_ut=True, with_eval3d=True)
print(f"gsplat ready in {time.time() - t:.1f} s, 3DGUT centre alpha {float(a[0, 16, 16, 0]):.3f}")
EOF
say "gsplat ready after $(( $(date +%s) - t0 )) s"

ns-train plenoci-splat --help > "$OUT/help_plenoci.txt" 2>&1 && say "ns-train plenoci-splat --help: ok" \
  || { say "ns-train plenoci-splat --help FAILED"; tail -20 "$OUT/help_plenoci.txt"; }
ns-train splatfacto --help > /dev/null 2>&1 && say "ns-train splatfacto --help: ok" || say "ns-train splatfacto --help FAILED"

if [ "${SKIP_TESTS:-0}" != "1" ]; then
  say "GPU tests"
  python3 -m pytest -q -m gpu -p no:cacheprovider tests/test_splat_*.py 2>&1 | tee "$OUT/gpu_tests.log" | tail -40
fi

if [ "${SKIP_BENCH:-0}" != "1" ]; then
  STEPS=${STEPS:-3000}
  if [ -n "${BENCH_DATA:-}" ]; then DATA=(--data "$BENCH_DATA"); else
    DATA=(--make-capture /tmp/plenoci_bench_capture --views "${BENCH_VIEWS:-40}" --width "${BENCH_W:-320}" --height "${BENCH_H:-240}"); fi
  say "benchmark: $STEPS steps each"
  python3 benchmarks/train_vs_splatfacto.py "${DATA[@]}" --steps "$STEPS" --out /tmp/plenoci_bench_runs --report "$OUT" \
    2>&1 | grep -v -E "Warning|warnings.warn|^\s*$|it/s\]|Train Iter|^---" | tail -60
fi
say "done after $(( $(date +%s) - t0 )) s; outputs in $OUT"
sleep 1  # let tee flush
