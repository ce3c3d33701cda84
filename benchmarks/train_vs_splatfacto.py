"""Train ``plenoci-splat`` and stock ``splatfacto`` on the same capture, same steps, same GPU; report test-view
PSNR / SSIM and time per 1k steps for both.

    python benchmarks/train_vs_splatfacto.py --data <capture> --steps 3000 --out <dir>
    python benchmarks/train_vs_splatfacto.py --make-capture <dir> ...   # generate the procedural box capture first

Both runs use nerfstudio's own trainer with the same schedule (optimiser schedules for 30k steps, as
``ns-train``), evaluation and checkpointing switched off during training, and the same evaluation code afterwards
(every test view of the capture's ``test_filenames``; PSNR as torchmetrics, SSIM as pytorch_msssim, the metrics
nerfstudio itself uses). Time per 1k steps is measured from step ``--warmup`` to the last step with CUDA
synchronisation at both ends, i.e. it excludes data loading at start-up, mask computation and the JIT compile.

Offline, torchmetrics' LPIPS cannot fetch its AlexNet weights and splatfacto's constructor fails; the LPIPS class
is replaced by a placeholder that raises if it is ever called (this script never calls it; LPIPS is not reported).
Seed points are not loaded for either method (``load_3D_points=False``: both start from splatfacto's random
initialisation; stock nerfstudio needs open3d to read them, which the GPU machine lacks).
"""

from __future__ import annotations

import argparse
import copy
import os
import sys
import time
from pathlib import Path

from _report import publish, stamp


def _patch_lpips() -> None:
    import torchmetrics.image
    import torchmetrics.image.lpip as lp

    class LPIPSUnavailable:  # noqa: D401 - placeholder, see module docstring
        def __init__(self, *a, **k):
            pass

        def to(self, *a, **k):
            return self

        def __call__(self, *a, **k):
            raise RuntimeError("LPIPS is unavailable offline (torchvision AlexNet weights cannot be downloaded)")

    lp.LearnedPerceptualImagePatchSimilarity = LPIPSUnavailable
    torchmetrics.image.LearnedPerceptualImagePatchSimilarity = LPIPSUnavailable


def _config(method: str, data: Path, out: Path, steps: int):
    import torch

    if method == "splatfacto":
        from nerfstudio.configs.method_configs import all_methods

        cfg = copy.deepcopy(all_methods["splatfacto"])
    elif method == "plenoci-splat":
        from plenoci_ns.splat.config import plenoci_trainer_config

        cfg = plenoci_trainer_config(30000)
    else:
        raise ValueError(method)
    cfg.data = data
    cfg.pipeline.datamanager.data = data
    cfg.pipeline.datamanager.dataparser.load_3D_points = False
    cfg.output_dir = out
    cfg.max_num_iterations = steps
    cfg.vis = "tensorboard"
    cfg.steps_per_eval_batch = 0
    cfg.steps_per_eval_image = 0
    cfg.steps_per_eval_all_images = 0
    cfg.steps_per_save = 10**9
    cfg.machine.device_type = "cuda" if torch.cuda.is_available() else "cpu"
    cfg.experiment_name = data.name
    cfg.timestamp = method
    return cfg


def train_and_eval(method: str, data: Path, out: Path, steps: int, warmup: int, steady_from: int = 0) -> dict:
    import torch
    from pytorch_msssim import SSIM
    from torchmetrics.image import PeakSignalNoiseRatio

    cfg = _config(method, data, out, steps)
    cfg.save_config()
    trainer = cfg.setup(local_rank=0, world_size=1)
    t_setup = time.time()
    trainer.setup(test_mode="test")  # stock splatfacto raises on split 'val' when only test_filenames exist
    setup_s = time.time() - t_setup
    marks = {}
    orig = trainer.train_iteration

    def timed(step):
        if step in (warmup, steady_from, steps - 1):
            if torch.cuda.is_available():
                torch.cuda.synchronize()
            marks.setdefault(step, time.perf_counter())
        r = orig(step)
        if step == steps - 1:
            if torch.cuda.is_available():
                torch.cuda.synchronize()
            marks["end"] = time.perf_counter()
        return r

    trainer.train_iteration = timed
    t0 = time.time()
    trainer.train()
    total_s = time.time() - t0
    per_1k = (marks["end"] - marks[warmup]) / (steps - warmup) * 1000.0
    per_1k_steady = ((marks["end"] - marks[steady_from]) / (steps - steady_from) * 1000.0
                     if 0 < steady_from < steps - 1 and steady_from in marks else None)

    pipeline = trainer.pipeline
    model = pipeline.model
    model.eval()
    psnr = PeakSignalNoiseRatio(data_range=1.0).to(model.device)
    ssim = SSIM(data_range=1.0, size_average=True, channel=3)
    ps, ss = [], []
    with torch.no_grad():
        for camera, batch in pipeline.datamanager.fixed_indices_eval_dataloader:
            outputs = model.get_outputs_for_camera(camera)
            gt = batch["image"].to(model.device)
            gt = gt.float() / 255.0 if gt.dtype == torch.uint8 else gt
            gt = model.composite_with_background(gt, outputs["background"])[..., :3]
            pred = outputs["rgb"]
            g = gt.permute(2, 0, 1)[None]
            p = pred.permute(2, 0, 1)[None]
            ps.append(float(psnr(p, g)))
            ss.append(float(ssim(g, p)))
    res = {
        "method": method, "steps": steps, "test_views": len(ps), "psnr": sum(ps) / len(ps),
        "ssim": sum(ss) / len(ss), "s_per_1k_steps": per_1k,
        "s_per_1k_steps_from_steady": per_1k_steady, "steady_from": steady_from, "train_wall_s": total_s, "setup_s": setup_s,
        "num_gaussians": int(model.num_points), "psnr_per_view": ps,
    }
    if hasattr(model, "plenoci_metadata"):
        meta = model.plenoci_metadata()
        res["plenoci"] = {k: meta.get(k) for k in ("renderer", "mcmc_backend", "num_instances", "masks")}
    del trainer, pipeline, model
    torch.cuda.empty_cache() if torch.cuda.is_available() else None
    return res


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, help="capture folder (transforms.json with train/test_filenames)")
    ap.add_argument("--make-capture", type=Path, default=None,
                    help="generate the procedural box capture into this folder and use it as --data")
    ap.add_argument("--views", type=int, default=40)
    ap.add_argument("--width", type=int, default=320)
    ap.add_argument("--height", type=int, default=240)
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--warmup", type=int, default=100, help="steps excluded from the time per 1k steps")
    ap.add_argument("--steady-from", type=int, default=2000,
                    help="also time the steps from this one to the end: plenoci-splat's instance loss starts at step "
                         "2000 (instance_warmup), so this is the cost of the remaining ~93 %% of a 30k-step run")
    ap.add_argument("--out", type=Path, default=Path("outputs/bench"))
    ap.add_argument("--methods", nargs="+", default=["splatfacto", "plenoci-splat"])
    ap.add_argument("--report", type=Path, default=None, help="write the markdown table and JSON here (a folder)")
    args = ap.parse_args(argv)
    os.environ.setdefault("TORCH_FORCE_NO_WEIGHTS_ONLY_LOAD", "1")
    _patch_lpips()
    import torch

    if args.make_capture is not None:
        from plenoci_ns.splat.synthetic import write_box_capture

        t = time.time()
        dev = "cuda" if torch.cuda.is_available() else "cpu"
        write_box_capture(args.make_capture, n_views=args.views, width=args.width, height=args.height,
                          plane_cells=60, box_cells=14, device=dev)
        print(f"[bench] capture {args.make_capture} ({args.views} views {args.width}x{args.height}) "
              f"in {time.time() - t:.1f} s", flush=True)
        args.data = args.make_capture
    if args.data is None:
        ap.error("--data or --make-capture is required")
    results = []
    for m in args.methods:
        print(f"[bench] training {m} for {args.steps} steps on {args.data}", flush=True)
        r = train_and_eval(m, args.data, args.out, args.steps, args.warmup, args.steady_from)
        print(f"[bench] {m}: PSNR {r['psnr']:.2f} dB, SSIM {r['ssim']:.4f}, {r['s_per_1k_steps']:.2f} s/1k steps, "
              f"{r['num_gaussians']} Gaussians", flush=True)
        results.append(r)
    gpu, date, cmd = stamp(argv, torch.cuda.is_available())
    lines = [f"GPU: {gpu}; date: {date}; capture: {args.data}; steps: {args.steps}; command: `{cmd}`", "",
             f"| method | PSNR (dB) | SSIM | s / 1k steps | s / 1k steps from step {args.steady_from} | Gaussians | "
             "test views |", "|---|---|---|---|---|---|---|"]
    for r in results:
        st = r["s_per_1k_steps_from_steady"]
        lines.append(f"| {r['method']} | {r['psnr']:.2f} | {r['ssim']:.4f} | {r['s_per_1k_steps']:.2f} | "
                     f"{'-' if st is None else f'{st:.2f}'} | {r['num_gaussians']} | {r['test_views']} |")
    by = {r["method"]: r for r in results}
    if "splatfacto" in by and "plenoci-splat" in by:
        a, b = by["plenoci-splat"], by["splatfacto"]
        d_psnr = a["psnr"] - b["psnr"]
        ratio = a["s_per_1k_steps"] / b["s_per_1k_steps"]
        lines += ["", f"plenoci-splat - splatfacto: {d_psnr:+.2f} dB PSNR (goal >= -0.5: "
                  f"{'met' if d_psnr >= -0.5 else 'NOT met'}); time ratio {ratio:.2f}x (goal <= 1.5: "
                  f"{'met' if ratio <= 1.5 else 'NOT met'})"]
        if a["s_per_1k_steps_from_steady"] and b["s_per_1k_steps_from_steady"]:
            rs = a["s_per_1k_steps_from_steady"] / b["s_per_1k_steps_from_steady"]
            lines.append(f"time ratio from step {args.steady_from} (instance loss on): {rs:.2f}x "
                         f"(goal <= 1.5: {'met' if rs <= 1.5 else 'NOT met'})")
    publish("\n".join(lines), args.report, "bench_table.md", "bench_results.json",
            {"gpu": gpu, "date": date, "command": cmd, "results": results})
    return 0


if __name__ == "__main__":
    sys.exit(main())
