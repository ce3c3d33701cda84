"""Time ``ns-plenoci-diff`` end to end on a generated scene pair at about 1280x720 (issue: 20-view diff <= 30 s).

    python benchmarks/bench_diff.py --out /tmp/bench_diff --report $OUT [--width 1280 --height 720 --steps 3000]

1. Writes the procedural box pair (``plenoci_ns.scripts.demo``: box 1 moved, box 2 repainted, a different
   trajectory after) at ``--width x --height`` with ``--views`` views per capture, and its ground-truth change
   masks (every 5th after view is a test view).
2. Trains plenoci-splat on both captures (gsplat on CUDA, MCMC capped at ``--cap-max``; classical masks).
3. Runs ``run_diff`` (what ``ns-plenoci-diff`` runs) ``--repeats`` times per feature backend, in this one process
   (the first run of the process also pays CUDA/cuDNN start-up and our kernel's load), and scores each with
   ``evaluate_scene`` (the field's protocol). Backends: ``fallback`` (the weight-free descriptor) and
   ``dinov2-random``: transformers' Dinov2Model with dinov2-small's architecture (384 wide, 12 layers, 6 heads) and
   RANDOM weights saved to a local folder. No weights can be downloaded here; the random model costs exactly what
   the real one costs, so its timings stand for the real model, its accuracy means nothing and is not reported.

4. ``--synthetic-sizes N ...``: the core (``plenoci_ns.change.diff_models``: evidence, gating, masks; no file
   writing) on two random N-Gaussian scenes (the render benchmark's scene; 10 % of the after scene's Gaussians
   moved, instance ids from a 4x4x4 grid) with 20 sample and 6 evaluation views at ``--width x --height`` around it:
   the cost at the Gaussian counts of real captures, which short trainings of the box pair do not reach.

Writes ``bench_diff.json`` and ``bench_diff.md`` (per-stage seconds: median over repeats; wall time of every run;
peak GPU memory) into ``--report``.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

from _report import publish, stamp


def make_pair(root: Path, views: int, width: int, height: int, device: str) -> None:
    from plenoci_ns.splat.synthetic import BOXES_AFTER, BOXES_BEFORE, write_ground_truth
    from plenoci_ns.splat.synthetic import write_box_capture

    kw = dict(n_views=views, width=width, height=height, plane_cells=60, box_cells=14, device=device)
    before = write_box_capture(root / "before", boxes=BOXES_BEFORE, seed=0, **kw)
    after = write_box_capture(root / "after", boxes=BOXES_AFTER, seed=1, phase=0.13, radius=2.8, elevation_deg=38.0,
                              **kw)
    write_ground_truth(root / "after", before, after, device=device)


def train(capture: Path, out: Path, steps: int, cap_max: int, device: str) -> Path:
    from plenoci_ns.splat.config import tiny_trainer_config, train as run

    cfg = tiny_trainer_config(capture, out, steps, device=device, renderer="auto")
    cfg.pipeline.model.cap_max = cap_max
    cfg.pipeline.model.refine_every = 100
    cfg.pipeline.model.refine_start_iter = 500
    return run(cfg)


def random_dinov2_small(folder: Path) -> Path:
    import torch
    import transformers

    torch.manual_seed(0)
    cfg = transformers.Dinov2Config(hidden_size=384, num_hidden_layers=12, num_attention_heads=6,
                                    intermediate_size=1536, patch_size=14, image_size=518)
    transformers.Dinov2Model(cfg).save_pretrained(folder)
    return folder


def time_synthetic(n: int, width: int, height: int, extractor, repeats: int, device: str) -> dict:
    import math

    import torch

    from plenoci_ns.change import diff_models
    from plenoci_ns.render import Camera

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from bench_render import random_scene

    g0 = random_scene(n, seed=0, device=device)
    g1 = random_scene(n, seed=0, device=device)
    gen = torch.Generator().manual_seed(1)
    moved = torch.rand(n, generator=gen) < 0.1
    g1.means[moved.to(device)] += torch.tensor([0.3, 0.0, 0.0], device=device)
    lo, hi = g0.means.min(0).values, g0.means.max(0).values
    cell = ((g0.means - lo) / (hi - lo + 1e-9) * 4).long().clamp(0, 3)
    ids = cell[:, 0] * 16 + cell[:, 1] * 4 + cell[:, 2]
    g0.instance_ids, g1.instance_ids = ids.clone(), ids.clone()

    def cam(a, h):
        return Camera.look_at((5.5 * math.sin(a), -5.5 * math.cos(a), h), (0.0, 0.0, 0.0), (0.0, 0.0, 1.0),
                              width=width, height=height, fov_deg=60.0, device=device)

    sample = [cam(-0.6 + 1.2 * i / 19, 1.0 + 0.3 * (i % 3)) for i in range(20)]
    evals = {f"e{i}": cam(-0.5 + 0.2 * i, 1.4) for i in range(6)}
    walls, secs, peak = [], [], 0.0
    for _ in range(repeats):
        if device == "cuda":
            torch.cuda.synchronize()
            torch.cuda.reset_peak_memory_stats()
        t = time.time()
        res = diff_models(g0, g1, sample, evals, extractor, train_cams=(sample, sample))
        for m in res.masks.values():
            m["classes"].cpu()
        if device == "cuda":
            torch.cuda.synchronize()
            peak = max(peak, torch.cuda.max_memory_allocated() / 2**30)
        walls.append(time.time() - t)
        secs.append(res.seconds)
    return {"n": n, "wall_s": walls, "median_wall_s": statistics.median(walls),
            "seconds_median": {k: statistics.median(s[k] for s in secs) for k in secs[0]}, "peak_gpu_memory_gib": peak,
            "changed": [int(c.sum()) for c in res.changed]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=Path("outputs/bench_diff"))
    ap.add_argument("--report", type=Path, default=None)
    ap.add_argument("--width", type=int, default=1280)
    ap.add_argument("--height", type=int, default=720)
    ap.add_argument("--views", type=int, default=30, help="views per capture (>= 25 gives 20 after training views)")
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--cap-max", type=int, default=300_000)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--backends", nargs="+", default=["fallback", "dinov2-random"])
    ap.add_argument("--synthetic-sizes", type=int, nargs="*", default=[],
                    help="also time diff_models on two random scenes of these sizes (see module docstring)")
    ap.add_argument("--skip-pair", action="store_true", help="only the --synthetic-sizes part")
    args = ap.parse_args(argv)
    import os

    os.environ.setdefault("TORCH_FORCE_NO_WEIGHTS_ONLY_LOAD", "1")
    import torch

    from plenoci_ns.change.features import FeatureConfig
    from plenoci_ns.change.run import DiffCommandConfig, run_diff
    from plenoci_ns.eval.metrics import evaluate_scene

    dev = "cuda" if torch.cuda.is_available() else "cpu"
    args.out.mkdir(parents=True, exist_ok=True)
    synthetic = []
    dino_dir = None
    for n in args.synthetic_sizes:
        from plenoci_ns.change.features import FeatureExtractor

        for backend in args.backends:
            if backend == "fallback":
                fcfg = FeatureConfig(backend="fallback", device=dev)
            else:
                dino_dir = dino_dir or random_dinov2_small(args.out / "dinov2-small-RANDOM-INIT-timing-only")
                fcfg = FeatureConfig(backend="dinov2", dinov2_model=str(dino_dir), device=dev)
            r = time_synthetic(n, args.width, args.height, FeatureExtractor(fcfg), args.repeats, dev)
            r["backend"] = backend
            synthetic.append(r)
            print(f"[bench_diff] synthetic {n} Gaussians, {backend}: median {r['median_wall_s']:.2f} s "
                  f"(runs {', '.join(f'{x:.2f}' for x in r['wall_s'])}), peak {r['peak_gpu_memory_gib']:.2f} GiB, "
                  f"stages {', '.join(f'{k} {v:.2f}' for k, v in r['seconds_median'].items())}", flush=True)
    if args.skip_pair:
        if args.report is not None:
            args.report.mkdir(parents=True, exist_ok=True)
            (args.report / "bench_diff_synthetic.json").write_text(json.dumps(synthetic, indent=2))
        return 0
    pair = args.out / "pair"
    t = time.time()
    make_pair(pair, args.views, args.width, args.height, dev)
    t_pair = time.time() - t
    print(f"[bench_diff] pair {args.width}x{args.height}, {args.views}+{args.views} views in {t_pair:.1f} s", flush=True)
    runs = {}
    t_train = {}
    for side in ("before", "after"):
        t = time.time()
        runs[side] = train(pair / side, args.out / "runs", args.steps, args.cap_max, dev)
        t_train[side] = time.time() - t
        print(f"[bench_diff] trained {side} ({args.steps} steps) in {t_train[side]:.1f} s -> {runs[side]}", flush=True)
    rows = []
    for backend in args.backends:
        if backend == "fallback":
            fcfg = FeatureConfig(backend="fallback")
        elif backend == "dinov2-random":
            dino_dir = dino_dir or random_dinov2_small(args.out / "dinov2-small-RANDOM-INIT-timing-only")
            fcfg = FeatureConfig(backend="dinov2", dinov2_model=str(dino_dir))
        else:
            raise SystemExit(f"unknown backend {backend}")
        for r in range(args.repeats):
            out = args.out / f"diff_{backend}_{r}"
            if dev == "cuda":
                torch.cuda.synchronize()
            t = time.time()
            run_diff(DiffCommandConfig(before=runs["before"], after=runs["after"], output=out, overwrite=True,
                                       device=dev, features=fcfg))
            if dev == "cuda":
                torch.cuda.synchronize()
            wall = time.time() - t
            rep = json.loads((out / "report.json").read_text())
            ev = evaluate_scene(out, pair / "after" / "change")
            row = {"backend": backend, "feature_name": rep["feature_backend"]["name"], "repeat": r, "wall_s": wall,
                   "seconds": rep["seconds"], "peak_gpu_memory_gib": rep.get("peak_gpu_memory_gib"),
                   "n_gaussians": rep["n_gaussians"], "sample_views": len(rep["sample_views"]),
                   "evaluation_views": len(rep["evaluation_views"]), "resolution": rep["resolution"],
                   "n_edge_rays": rep["n_edge_rays"], "n_plenoci_rays": rep["n_plenoci_rays"],
                   "binary_mIoU": ev["binary"]["headline"]["mIoU"],
                   "balanced_accuracy": ev["classification"].get("balanced_accuracy")}
            rows.append(row)
            print(f"[bench_diff] {backend} run {r}: {wall:.2f} s wall, peak {row['peak_gpu_memory_gib']} GiB, "
                  f"mIoU {row['binary_mIoU']:.3f}" + ("" if backend == "fallback" else " (random weights: ignore)"),
                  flush=True)
    gpu, date, cmd = stamp(argv, dev == "cuda")
    lines = [f"GPU: {gpu}; date: {date}; command: `{cmd}`",
             f"pair {args.width}x{args.height}, {args.views} views per capture; models: {rows[0]['n_gaussians']} "
             f"Gaussians; {rows[0]['sample_views']} sample views, {rows[0]['evaluation_views']} evaluation views; "
             f"pair generation {t_pair:.0f} s, training {t_train['before']:.0f} s + {t_train['after']:.0f} s", ""]
    for backend in args.backends:
        rs = [r for r in rows if r["backend"] == backend]
        stages = list(rs[0]["seconds"])
        lines += [f"### features: {rs[0]['feature_name']}", "",
                  "| stage | median s | runs (s) |", "|---|---|---|"]
        for s in stages:
            v = [r["seconds"][s] for r in rs]
            lines.append(f"| {s} | {statistics.median(v):.2f} | {', '.join(f'{x:.2f}' for x in v)} |")
        w = [r["wall_s"] for r in rs]
        lines += [f"| **wall (whole run_diff)** | **{statistics.median(w):.2f}** | {', '.join(f'{x:.2f}' for x in w)} |",
                  "", f"peak GPU memory {max(r['peak_gpu_memory_gib'] or 0 for r in rs):.2f} GiB; "
                  + (f"binary mIoU {rs[0]['binary_mIoU']:.3f}, balanced accuracy {rs[0]['balanced_accuracy']}"
                     if backend == "fallback" else "random weights: accuracy not meaningful"), ""]
    if synthetic:
        lines += ["### diff_models on random scenes (core only: evidence, gating, masks)", "",
                  "| Gaussians per model | features | median s | runs (s) | peak GiB | stages (median s) |",
                  "|---|---|---|---|---|---|"]
        for r in synthetic:
            lines.append(f"| {r['n']} | {r['backend']} | {r['median_wall_s']:.2f} | "
                         f"{', '.join(f'{x:.2f}' for x in r['wall_s'])} | {r['peak_gpu_memory_gib']:.2f} | "
                         f"{', '.join(f'{k} {v:.2f}' for k, v in r['seconds_median'].items())} |")
    publish("\n".join(lines), args.report, "bench_diff.md", "bench_diff.json",
            {"rows": rows, "gpu": gpu, "date": date, "command": cmd, "t_pair": t_pair, "t_train": t_train,
             "synthetic": synthetic})
    return 0


if __name__ == "__main__":
    sys.exit(main())
