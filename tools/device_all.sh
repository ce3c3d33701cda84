#!/usr/bin/env bash
# Every GPU measurement in ONE device call (the device tool returns at most 8 files: everything is packed into
# $OUT/results.tar.gz after each stage, so a call cut short still brings back what finished):
#   render GPU tests (tests/test_cuda.py), the render benchmark, diff_models at 1280x720 on random 1M/200k scenes
#   (bench_diff.py --synthetic-sizes), splat GPU tests + plenoci-splat vs splatfacto (device_train_bench.sh),
#   ns-plenoci-diff at 1280x720 on a trained pair (bench_diff.py), the scene pairs in .pairs/ (score_pairs.py).
#   carry: [".whl", ".pairs"] (and ".gpu_stage" for .gpu_stage/prepass.patch, see device_env.sh); per-stage time limits below (seconds) keep the call inside 10 minutes.
#   .whl:   bash tools/prepare_device_wheels.sh
#   .pairs: .venv/bin/ns-plenoci-synth --output-dir .pairs --width 160 --height 120 --spp 36 --points 20000
#           (~6 min on 2 CPU cores, 24 MB; ignored by git). Without it the score_pairs stage is skipped.
set -uo pipefail
source tools/device_env.sh || exit $?
plenoci_results_dir /tmp/plenoci_results
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv | tee "$OUT/gpu.txt"
plenoci_patch_and_build
tail -3 "$OUT/builds.log"
stage test_cuda "${CUDA_TEST_LIMIT:-150}" python3 -m pytest -q -rA -s -p no:cacheprovider tests/test_cuda.py
grep -E "seed|plenoci eigen|passed|failed|Error" "$OUT/test_cuda.log" | tail -14
stage bench_render "${RENDER_LIMIT:-90}" python3 benchmarks/bench_render.py --out "$OUT/bench_render.json"
tail -8 "$OUT/bench_render.log"
stage diff_synth "${SYNTH_LIMIT:-150}" python3 benchmarks/bench_diff.py --out /tmp/bench_diff_synth --report "$OUT" \
  --skip-pair --repeats "${DIFF_REPEATS:-2}" --synthetic-sizes ${DIFF_SYNTH:-1000000 200000}
grep -E "^\[bench_diff\]" "$OUT/diff_synth.log" | tail -6
stage splat_tests 150 python3 -m pytest -q -rA -m gpu -p no:cacheprovider tests/test_splat_model.py tests/test_splat_strategy.py
grep -E "passed|failed|Error|assert" "$OUT/splat_tests.log" | tail -8
stage ns_train_help 60 ns-train plenoci-splat --help
head -c 600 "$OUT/ns_train_help.log"; echo
stage train_bench "${TRAIN_LIMIT:-200}" python3 benchmarks/train_vs_splatfacto.py --make-capture /tmp/bench_capture --views 40 \
  --width 320 --height 240 --steps "${STEPS:-3000}" --out /tmp/bench_runs --report "$OUT"
grep -E "^\[bench\]|^\||goal" "$OUT/train_bench.log" | tail -8
stage diff_pair "${DIFF_LIMIT:-240}" python3 benchmarks/bench_diff.py --out /tmp/bench_diff --report "$OUT" \
  --steps "${DIFF_STEPS:-2000}" --repeats "${DIFF_REPEATS:-2}"
grep -E "^\[bench_diff\]|wall|peak" "$OUT/diff_pair.log" | tail -12
if [ -d .pairs ]; then
  stage score_pairs "${PAIRS_LIMIT:-300}" python3 benchmarks/score_pairs.py --pairs .pairs --out /tmp/score_pairs \
    --report "$OUT" --steps "${PAIR_STEPS:-2000}"
  grep -E "^\|" "$OUT/score_pairs.log" | tail -9
fi
echo "all done $(date -u +%H:%M:%S)"
