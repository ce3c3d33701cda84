#!/usr/bin/env bash
# Issue 10 on the GPU machine (device tool), one call: plenoci-splat trained with gsplat on the scene pairs in .pairs/
# (ground-truth instance maps; ns-plenoci-synth data), the instance layer against the ground truth (per-object
# purity / recall, largest-instance share: benchmarks/bench_instances.py) and PlenoCI vs the 2D and primitive
# baselines on the same models (benchmarks/score_pairs.py). Results packed into $OUT/results.tar.gz per stage.
#   carry: [".whl", ".pairs"]     .whl: tools/prepare_device_wheels.sh
#   .pairs: .venv/bin/ns-plenoci-synth --output-dir .pairs --width 160 --height 120 --spp 36 --points 20000 \
#           --pairs mixed_move_recolor geometric_add_remove nochange
set -uo pipefail
FINAL_OUT=${OUT:-$PWD/device_out}
mkdir -p "$FINAL_OUT"
export OUT=/tmp/plenoci_instances
mkdir -p "$OUT"
pack() { tar -C "$OUT" -czf "$FINAL_OUT/results.tar.gz.tmp" . && mv "$FINAL_OUT/results.tar.gz.tmp" "$FINAL_OUT/results.tar.gz"; }
stage() { local name=$1 limit=$2; shift 2; local t=$(date +%s)
  echo "=== $name (limit ${limit}s) $(date -u +%H:%M:%S)"
  timeout "$limit" "$@" > "$OUT/$name.log" 2>&1; local rc=$?
  echo "=== $name rc=$rc in $(( $(date +%s) - t )) s"; pack; }
source tools/device_env.sh || exit $?
[ -d .pairs ] || { echo "no .pairs/ (see the header)"; exit 2; }
nvidia-smi --query-gpu=name,memory.total --format=csv | tee "$OUT/gpu.txt"
stage builds 200 bash -c 'source tools/device_env.sh; plenoci_build_extensions'
stage score_pairs "${PAIRS_LIMIT:-330}" python3 benchmarks/score_pairs.py --pairs .pairs --out /tmp/sp_gpu \
  --report "$OUT" --steps "${PAIR_STEPS:-2000}" --cap-max "${CAP_MAX:-50000}"
grep -E "^\|" "$OUT/score_pairs.log" | tail -8
stage instances 120 bash -c 'python3 benchmarks/bench_instances.py --recluster --report "$OUT" \
  --runs $(ls /tmp/sp_gpu/runs/*/plenoci-splat/*/config.yml)'
grep -E "^###|largest|objects ok" "$OUT/instances.log" | head -20
echo "all done $(date -u +%H:%M:%S)"
