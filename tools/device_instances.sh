#!/usr/bin/env bash
# Issue 10 on the GPU machine (device tool), one call: plenoci-splat trained with gsplat on the scene pairs in .pairs/
# (ground-truth instance maps; ns-plenoci-synth data), the instance layer against the ground truth (per-object
# purity / recall, largest-instance share: benchmarks/bench_instances.py) and PlenoCI vs the 2D and primitive
# baselines on the same models (benchmarks/score_pairs.py). Results packed into $OUT/results.tar.gz per stage.
#   carry: [".whl", ".pairs"]     .whl: tools/prepare_device_wheels.sh
#   .pairs: .venv/bin/ns-plenoci-synth --output-dir .pairs --width 160 --height 120 --spp 36 --points 20000 \
#           --pairs mixed_move_recolor geometric_add_remove nochange
set -uo pipefail
source tools/device_env.sh || exit $?
plenoci_results_dir /tmp/plenoci_instances
[ -d .pairs ] || { echo "no .pairs/ (see the header)"; exit 2; }
nvidia-smi --query-gpu=name,memory.total --format=csv | tee "$OUT/gpu.txt"
stage builds 200 bash -c 'source tools/device_env.sh; plenoci_build_extensions'
stage score_pairs "${PAIRS_LIMIT:-330}" python3 benchmarks/score_pairs.py --pairs .pairs --out /tmp/sp_gpu \
  --report "$OUT" --steps "${PAIR_STEPS:-2000}" --cap-max "${CAP_MAX:-50000}"
grep -E "^\|" "$OUT/score_pairs.log" | tail -8
stage instances 120 bash -c 'python3 benchmarks/bench_instances.py --recluster --report "$OUT" \
  --runs $(ls /tmp/sp_gpu/runs/*/plenoci-splat/*/config.yml)'
grep -E "^###|largest|objects ok" "$OUT/instances.log" | head -20
# the same models, gated on spatial superpoints always (--instance-check.path superpoints) instead of instances
sp_all() { for pair in $(ls .pairs); do
  b=$(ls /tmp/sp_gpu/runs/${pair}_before/plenoci-splat/*/config.yml | tail -1)
  a=$(ls /tmp/sp_gpu/runs/${pair}_after/plenoci-splat/*/config.yml | tail -1)
  ns-plenoci-diff --before "$b" --after "$a" --output /tmp/sp_gpu/superpoints_$pair --overwrite \
    --features.backend fallback --instance-check.path superpoints || continue
  ns-plenoci-eval --pred /tmp/sp_gpu/superpoints_$pair --gt .pairs/$pair/after/change --out $OUT/superpoints_$pair.json
  done; }
export -f sp_all
stage superpoints 120 bash -c sp_all
grep -iE "miou|fpr|balanced" "$OUT/superpoints.log" | head -12
echo "all done $(date -u +%H:%M:%S)"
# ablation: the same capture with the colour (Felzenszwalb) masks that the geometric masks replace
ABL=.pairs/mixed_move_recolor/before
if [ -d "$ABL" ]; then
  stage ablation_colour_masks 150 bash -c "ns-train plenoci-splat --data $ABL --output-dir /tmp/abl --experiment-name colour \
    --max-num-iterations ${PAIR_STEPS:-2000} --vis tensorboard --steps-per-eval-image 0 --steps-per-eval-all-images 0 \
    --pipeline.datamanager.masks.source classical --pipeline.datamanager.masks.classical-mode colour \
    --pipeline.model.cap-max ${CAP_MAX:-50000} --pipeline.model.sh-degree 1 --pipeline.model.num-downscales 0 \
    --pipeline.model.background-color black --pipeline.model.refine-every 25 --pipeline.model.refine-start-iter 50 \
    --pipeline.model.refine-stop-iter $(( ${PAIR_STEPS:-2000} * 8 / 10 )) --pipeline.model.instance-warmup $(( ${PAIR_STEPS:-2000} / 3 )) \
    && python3 benchmarks/bench_instances.py --report $OUT/ablation --runs \$(ls /tmp/abl/colour/plenoci-splat/*/config.yml)"
  grep -E "^###|largest|objects ok" "$OUT/ablation_colour_masks.log" | head -6
fi
echo "ablation done $(date -u +%H:%M:%S)"
