#!/usr/bin/env bash
# On the GPU machine (device tool), from the repo root, in ONE call:
#   1. benchmarks/bench_diff.py: a 1280x720 box pair, two plenoci-splat trainings, ns-plenoci-diff timed per stage
#      (median of repeats; fallback features and a random-weight DINOv2-small for the real model's cost), peak memory;
#   2. benchmarks/score_pairs.py on the scene pairs carried in .pairs/ (if any; ns-plenoci-synth output), with
#      the two baselines, scored by the field's protocol.
#   carry: [".whl", ".pairs"]; knobs: DIFF_STEPS (3000), DIFF_REPEATS (3), PAIR_STEPS (3000), SKIP_DIFF=1, SKIP_PAIRS=1
set -uo pipefail
source tools/device_env.sh || exit $?
LOG="$OUT/device_diff_bench.log"
exec > >(tee -a "$LOG") 2>&1
echo "[device_diff_bench $(date -u +%H:%M:%S)] $(python3 -c 'import torch;print("torch",torch.__version__,torch.cuda.get_device_name(0))')"
plenoci_build_extensions
if [ "${SKIP_DIFF:-0}" != "1" ]; then
  python3 benchmarks/bench_diff.py --out /tmp/bench_diff --report "$OUT" --steps "${DIFF_STEPS:-3000}" \
    --repeats "${DIFF_REPEATS:-3}" 2>&1 | grep -E "^\[bench_diff\]|^\||^#|GPU:|pair |peak|Error|error|Traceback|^  File"
fi
if [ "${SKIP_PAIRS:-0}" != "1" ] && [ -d .pairs ]; then
  python3 benchmarks/score_pairs.py --pairs .pairs --out /tmp/score_pairs --report "$OUT" --steps "${PAIR_STEPS:-3000}" \
    2>&1 | grep -E "^\[score_pairs\]|^\||device:|Error|error|Traceback|^  File"
fi
echo "[device_diff_bench $(date -u +%H:%M:%S)] done"
sleep 1
