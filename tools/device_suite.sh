#!/usr/bin/env bash
# Issue 10 + 11 on the GPU machine (device tool), ONE call: the kernel builds, the render GPU tests and benchmark
# (issue 11), then the randomized suite (ns-plenoci-synth --suite) trained on the GPU with gsplat and scored with the
# global preset against the 2D and primitive baselines (benchmarks/score_pairs.py --jobs: several pairs share the GPU),
# and the instance layer of those GPU models against the ground-truth instance maps (benchmarks/bench_instances.py).
#   carry: [".whl", ".gpu_stage"]    .whl: tools/prepare_device_wheels.sh
#   .gpu_stage/suite.tgz: tar -czf .gpu_stage/suite.tgz -C <parent of suite> <suite folder name>, or some pairs of a suite
#     with tools/suite_archive.py (a suite of its own, under the 64 MiB carry limit)  (SUITE_DIR names the folder;
#     SUITE_TGZ=<archive> for another one, e.g. a calib archive: carry only the archive the call needs, 64 MiB in all)
#   .gpu_stage/preset.yaml (optional): a calibrated preset; the split(s) are then also scored with it (--reuse-runs)
#   .gpu_stage/prepass.patch (optional): kernels not yet on main (git show 0021329 -- kernels plenoci_ns tests), applied
#     here before the build; reversed and rebuilt if the build fails; tests/test_cuda.py then checks them
#   env: SPLITS="test" (or "calib test"), DIAGNOSE=1 (ns-plenoci-eval --diagnose of every PlenoCI diff, into
#     $OUT/diag.tar.gz; DIAG_LIMIT=90), JOBS=6, REUSE=1 (a second call on the warm machine: trainings that finished
#     in the first are reused, the rest trained), PAIR_STEPS=2000, CAP_MAX=20000, SKIP_RENDER=1 (suite only),
#     CANDIDATES="NAME:FIELD=V,FIELD=V ..." (clustering candidates: the split's runs re-clustered with
#     benchmarks/recluster_runs.py --set FIELD=V into /tmp/cand_NAME, scored with --reuse-runs into
#     $OUT/suite_<split>_NAME and their instances into $OUT/instances_NAME; same models, no retraining),
#   MASK_SET="FIELD=V" (a mask candidate: score_pairs.py --mask-set, the trainings' InstanceMaskConfig field changed),
#   PACK_LIMIT=90 (the trained runs packed into $OUT/runs_<i>.pt after the suite stages, PACK_PER_FILE=8 runs a file:
#     fewer for large models, each returned file must stay under 16 MiB; tools/pack_runs.py unpack here)
# Results packed into $OUT/results.tar.gz after every stage, so a call cut short still brings back what finished.
set -uo pipefail
source tools/device_env.sh || exit $?
plenoci_results_dir /tmp/plenoci_suite
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv | tee "$OUT/gpu.txt"
SUITE=/tmp/suite/${SUITE_DIR:-suite_data}
# trainings and diffs of this suite only: on a warm machine another suite's runs stay in their own folder, so
# pack_runs, the instances stage and REUSE=1 see this suite's runs and no other
export RUNS=/tmp/suite_runs/${SUITE_DIR:-suite_data}
# config.yml of every run under $1 that has a checkpoint (a training cut short leaves a config.yml alone)
runs_with_ckpt() { ls "$1"/*/plenoci-splat/*/nerfstudio_models/*.ckpt | sed "s#/nerfstudio_models/.*#/config.yml#" | sort -u; }
export -f runs_with_ckpt
if [ ! -d "$SUITE" ]; then mkdir -p /tmp/suite && tar -xzf "${SUITE_TGZ:-.gpu_stage/suite.tgz}" -C /tmp/suite || exit 4; fi
[ -d "$SUITE" ] || { echo "no $SUITE in ${SUITE_TGZ:-.gpu_stage/suite.tgz} (SUITE_DIR names the folder inside)"; exit 4; }
plenoci_patch_and_build
tail -3 "$OUT/builds.log"
if [ -z "${SKIP_RENDER:-}" ]; then
  stage test_cuda "${CUDA_TEST_LIMIT:-120}" python3 -m pytest -q -rA -s -p no:cacheprovider tests/test_cuda.py
  grep -E "passed|failed|Error" "$OUT/test_cuda.log" | tail -12
  stage bench_render "${RENDER_LIMIT:-70}" python3 benchmarks/bench_render.py --out "$OUT/bench_render.json"
  tail -6 "$OUT/bench_render.log"
fi
for sp in ${SPLITS:-test}; do
  stage suite_$sp "${SUITE_LIMIT:-260}" python3 benchmarks/score_pairs.py --suite "$SUITE" --split $sp --jobs "${JOBS:-6}" \
    --out "$RUNS" ${REUSE:+--reuse-runs} --report "$OUT/suite_$sp" --steps "${PAIR_STEPS:-2000}" --cap-max "${CAP_MAX:-20000}" \
    ${MASK_SET:+--mask-set $MASK_SET}
  grep -E "^\| (all|move|add|remove|repaint|retexture|multi|none|relit)" "$OUT/suite_$sp.log" | head -14
  grep -E "FAILED" "$OUT/suite_$sp.log" | head -5
done
# the trained models, packed to come back (tools/pack_runs.py: no optimiser state, fp16 but the means; 8 runs a file),
# written beside results.tar.gz so that a re-clustering or rescoring can run here later on the same models
stage pack_runs "${PACK_LIMIT:-90}" python3 tools/pack_runs.py pack --runs-dir $RUNS/runs --out "$FINAL_OUT" --per-file "${PACK_PER_FILE:-8}"
tail -4 "$OUT/pack_runs.log"
if [ -f .gpu_stage/preset.yaml ]; then  # the same models with a preset fitted on the calib split (ns-plenoci-calibrate)
  for sp in ${SPLITS:-test}; do
    stage suite_${sp}_calibrated "${CAL_LIMIT:-120}" python3 benchmarks/score_pairs.py --suite "$SUITE" --split $sp \
      --jobs "${JOBS:-6}" --out "$RUNS" --reuse-runs --thresholds .gpu_stage/preset.yaml --report "$OUT/suite_${sp}_calibrated"
    grep -E "^\| (all|move|add|remove|repaint|retexture|multi|none|relit)" "$OUT/suite_${sp}_calibrated.log" | head -14
  done
fi
for sp in ${SPLITS:-test}; do  # clustering candidates on the same models (recluster_runs.py: no retraining)
  for cand in ${CANDIDATES:-}; do
    name=${cand%%:*}; sets=""; IFS=, read -ra kv <<< "${cand#*:}"; for x in "${kv[@]}"; do sets="$sets --set $x"; done
    stage recluster_${sp}_$name "${RECLUSTER_LIMIT:-120}" python3 benchmarks/recluster_runs.py --src $RUNS/runs \
      --dest /tmp/cand_$name --only "${sp}_*" --jobs "${RECLUSTER_JOBS:-8}" --overwrite $sets
    stage suite_${sp}_$name "${CAND_LIMIT:-120}" python3 benchmarks/score_pairs.py --suite "$SUITE" --split $sp \
      --jobs "${JOBS:-6}" --out /tmp/cand_$name --reuse-runs --report "$OUT/suite_${sp}_$name"
    grep -E "^\| (all|move|add|remove|repaint|retexture|multi|none|relit)" "$OUT/suite_${sp}_$name.log" | head -14
  done
done
stage instances "${INST_LIMIT:-90}" bash -c 'python3 benchmarks/bench_instances.py --report "$OUT/instances" \
  --runs $(runs_with_ckpt $RUNS/runs)'
grep -E "^###|largest|objects ok" "$OUT/instances.log" | head -30
for cand in ${CANDIDATES:-}; do
  name=${cand%%:*}
  stage instances_$name "${INST_LIMIT:-90}" bash -c 'python3 benchmarks/bench_instances.py --report "$OUT/instances_$1" \
    --runs $(runs_with_ckpt /tmp/cand_$1/runs)' _ "$name"
  grep -E "objects ok" "$OUT/instances_$name.log" | head -30
done
# stage diagnostics of every PlenoCI diff of the suite run (score_pairs' diffs folder: diff, or diff_reused with REUSE),
# timed like stage() but archived apart: stage() packs $OUT into results.tar.gz, which must stay under 16 MiB
if [ -n "${DIAGNOSE:-}" ]; then
  D=/tmp/plenoci_diag; mkdir -p "$D"; t=$(date +%s); echo "=== diagnose (limit ${DIAG_LIMIT:-90}s) $(date -u +%H:%M:%S)"
  timeout "${DIAG_LIMIT:-90}" bash -c 'for d in $RUNS/$3/*_plenoci; do n=$(basename "$d" _plenoci)
      python3 -m plenoci_ns.scripts.eval --pred "$d" --gt "$1/${n%%_*}/$n/after/change" --out "$2/$n/eval.json" \
        --diagnose > "$2/$n.log" 2>&1 || echo "diagnose $n failed (log $n.log)"; done' _ "$SUITE" "$D" "diff${REUSE:+_reused}"
  echo "=== diagnose rc=$? in $(( $(date +%s) - t )) s"; tar -C "$D" -czf "$FINAL_OUT/diag.tar.gz" . ; ls -la "$FINAL_OUT"
fi
echo "all done $(date -u +%H:%M:%S)"
