"""Score ns-plenoci-diff and the two baselines on every scene pair of a folder, with the field's protocol.

    python benchmarks/score_pairs.py --pairs data/synth --out /tmp/score --report $OUT [--steps 3000]

For each ``<pairs>/<name>/`` in the scene-pair layout (``../shared/spec/scene-pair-format.md``; e.g. what
``ns-plenoci-synth`` writes): trains plenoci-splat on ``before/`` and ``after/`` (classical masks, no ground truth:
not an oracle; gsplat on CUDA, the reference renderer on CPU), runs ``ns-plenoci-diff`` with the global threshold
preset (``configs/change.yaml``) and the weight-free fallback features (no DINOv2 weights can be had here), runs
the baselines ``pairwise2d`` and ``primitive`` on the same models and views, and scores all three with
``evaluate_scene`` (``ns-plenoci-eval``). Pairs whose ground truth has no changed pixel are scored by their false
positive rate. Writes ``score_pairs.md`` and ``score_pairs.json`` into ``--report``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

from _report import publish, stamp


def train(capture: Path, out: Path, steps: int, cap_max: int, device: str, reuse: bool = False) -> Path:
    from plenoci_ns.splat.config import tiny_trainer_config, train as run

    name = f"{capture.parent.name}_{capture.name}"
    if reuse:
        done = sorted((out / name / "plenoci-splat").glob("*/config.yml"))
        if done:
            print(f"[score_pairs] reusing {done[-1]}", flush=True)
            return done[-1]
    cfg = tiny_trainer_config(capture, out, steps, device=device, renderer="auto")
    cfg.pipeline.model.cap_max = cap_max
    cfg.experiment_name = name
    return run(cfg)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--pairs", type=Path, required=True, help="folder of scene pairs (<name>/before, <name>/after)")
    ap.add_argument("--out", type=Path, default=Path("outputs/score_pairs"))
    ap.add_argument("--report", type=Path, default=None)
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--cap-max", type=int, default=50_000)
    ap.add_argument("--only", nargs="*", default=None, help="pair names to score (default: all)")
    ap.add_argument("--reuse-runs", action="store_true",
                    help="use the trainings already in --out/runs (the latest of each capture) instead of training")
    args = ap.parse_args(argv)
    os.environ.setdefault("TORCH_FORCE_NO_WEIGHTS_ONLY_LOAD", "1")
    import torch

    from plenoci_ns.change.features import FeatureConfig
    from plenoci_ns.change.run import DiffCommandConfig, run_diff
    from plenoci_ns.eval.metrics import evaluate_scene

    dev = "cuda" if torch.cuda.is_available() else "cpu"
    names = sorted(p.name for p in args.pairs.iterdir() if (p / "before").is_dir() and (p / "after").is_dir())
    if args.only:
        names = [n for n in names if n in args.only]
    if not names:
        raise SystemExit(f"no scene pairs (<name>/before and <name>/after) in {args.pairs}")
    rows = []
    for name in names:
        pair = args.pairs / name
        t = time.time()
        runs = {s: train(pair / s, args.out / "runs", args.steps, args.cap_max, dev, args.reuse_runs)
                for s in ("before", "after")}
        t_train = time.time() - t
        row = {"pair": name, "train_s": t_train}
        for method in ("plenoci", "pairwise2d", "primitive"):
            out = args.out / ("diff_reused" if args.reuse_runs else "diff") / f"{name}_{method}"
            run_diff(DiffCommandConfig(before=runs["before"], after=runs["after"], output=out, overwrite=True,
                                       device=dev, method=method, features=FeatureConfig(backend="fallback")))
            ev = evaluate_scene(out, pair / "after" / "change")
            rep = json.loads((out / "report.json").read_text())
            r = {"kind": ev["kind"], "seconds": rep["seconds"].get("total")}
            if ev["kind"] == "change":
                r["mIoU"] = ev["binary"]["headline"]["mIoU"]
                r["F1"] = ev["binary"]["headline"]["F1"]
                r["balanced_accuracy"] = ev["classification"].get("balanced_accuracy")
            else:
                r["fpr_pct"] = ev["false_positive_rate"]["binary_pct"]
            row[method] = r
            print(f"[score_pairs] {name} {method}: {r}", flush=True)
        rows.append(row)
    gpu, date, cmd = stamp(argv, dev == "cuda")
    from plenoci_ns.change.features import FALLBACK_NAME

    lines = [f"device: {gpu}; date: {date}; {args.steps} training steps per capture; global preset; fallback "
             f"features ({FALLBACK_NAME}, no DINOv2 weights here); command: `{cmd}`", "",
             "| pair | PlenoCI mIoU | F1 | balanced acc. | FPR % | pairwise2d mIoU / FPR % | primitive mIoU / FPR % | diff s |",
             "|---|---|---|---|---|---|---|---|"]

    def f(x, d=3):
        return "-" if x is None else f"{x:.{d}f}"

    for r in rows:
        p, a, b = r["plenoci"], r["pairwise2d"], r["primitive"]
        if p["kind"] == "change":
            lines.append(f"| {r['pair']} | {f(p['mIoU'])} | {f(p['F1'])} | {f(p['balanced_accuracy'])} | - | "
                         f"{f(a['mIoU'])} | {f(b['mIoU'])} | {f(p['seconds'], 1)} |")
        else:
            lines.append(f"| {r['pair']} (no change) | - | - | - | {f(p['fpr_pct'])} | {f(a['fpr_pct'])} | "
                         f"{f(b['fpr_pct'])} | {f(p['seconds'], 1)} |")
    publish("\n".join(lines), args.report, "score_pairs.md", "score_pairs.json",
            {"rows": rows, "device": gpu, "date": date, "command": cmd})
    return 0


if __name__ == "__main__":
    sys.exit(main())
