"""Test-view PSNR of trained plenoci-splat runs (issue 10 item 6: how good the benchmark's models are).

    python benchmarks/psnr_runs.py --runs <out>/runs/*/plenoci-splat/*/config.yml [--report DIR] [--all-checkpoints]

Each run is loaded as ns-plenoci-diff loads it (checkpoint validation, the capture's own dataparser, so the same
normalisation); its capture's test views are rendered as the diff renders them (``render``, gsplat culling, the
backend ``auto`` picks) and compared with the photos: PSNR = 10 log10(1 / MSE) over all pixels and channels of a
view in [0, 1], averaged over the views. Background black, as the tiny preset trains. ``--all-checkpoints``: every
``step-*.ckpt`` of each run (a run trained with ``steps_per_save``), one row per checkpoint: the PSNR curve of one
training against its steps.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import cv2
import numpy as np
import torch

from _report import publish, stamp
from plenoci_ns.change.run import eval_and_sample_cameras, open_run
from plenoci_ns.render import Gaussians, render


def run_psnr(config: Path, device: str = "cpu", ckpt: Path | None = None) -> dict:
    """PSNR of the run's latest checkpoint, or of ``ckpt`` (another checkpoint of the same run)."""
    m = open_run(config)
    views = eval_and_sample_cameras(m, 1)
    g = (m.gaussians if ckpt is None else Gaussians.from_nerfstudio_checkpoint(ckpt)).to(device)
    per = {}
    for stem, cam in views.eval_cams.items():
        img = cv2.imread(str(views.eval_images[stem]), cv2.IMREAD_COLOR)
        if img is None:
            raise SystemExit(f"{views.eval_images[stem]}: cannot read the test image")
        gt = torch.from_numpy(img[..., ::-1].astype(np.float32) / 255.0)
        with torch.no_grad():
            out = render(g, cam.to(device=device, dtype=g.dtype), culling="gsplat")
        pred = out["rgb"].float().cpu().clamp(0, 1)
        if pred.shape[:2] != gt.shape[:2]:
            gt = torch.from_numpy(cv2.resize(gt.numpy(), (pred.shape[1], pred.shape[0]), interpolation=cv2.INTER_AREA))
        mse = float(((pred - gt) ** 2).mean())
        per[stem] = 10.0 * np.log10(1.0 / max(mse, 1e-12))
    steps = getattr(m.trainer_config, "max_num_iterations", None)
    if ckpt is not None:
        steps = int(ckpt.stem.split("-")[-1]) + 1  # step-000000299.ckpt is written after 300 steps
    return {"run": str(config), "capture": str(m.trainer_config.pipeline.datamanager.data), "n_gaussians": len(g),
            "steps": steps, "checkpoint": str(ckpt or m.ckpt_path), "psnr_db": float(np.mean(list(per.values()))),
            "per_view": per}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", nargs="+", type=Path, required=True, help="config.yml of trained plenoci-splat runs")
    ap.add_argument("--report", type=Path, default=None, help="folder for psnr_runs.md / psnr_runs.json")
    ap.add_argument("--all-checkpoints", action="store_true",
                    help="one row per step-*.ckpt of each run (its PSNR curve) instead of its latest checkpoint only")
    args = ap.parse_args(argv)
    dev = "cuda" if torch.cuda.is_available() else "cpu"
    rows = []
    for r in args.runs:
        if args.all_checkpoints:
            ckpts = sorted((Path(r).parent / "nerfstudio_models").glob("step-*.ckpt"))
            if not ckpts:
                raise SystemExit(f"{r}: no step-*.ckpt in {Path(r).parent / 'nerfstudio_models'}")
            rows += [run_psnr(r, dev, c) for c in ckpts]
        else:
            rows.append(run_psnr(r, dev))
    gpu, date, cmd = stamp(argv, dev == "cuda")
    lines = [f"device: {gpu}; date: {date}; command: `{cmd}`", "",
             "| run | Gaussians | steps | test views | test PSNR (dB) |", "|---|---|---|---|---|"]
    for r in rows:
        name = Path(r["run"]).parent.parent.parent.name
        lines.append(f"| {name} | {r['n_gaussians']} | {r['steps']} | {len(r['per_view'])} | {r['psnr_db']:.2f} |")
    ps = [r["psnr_db"] for r in rows]
    lines.append(f"| **mean over {len(ps)} runs** | | | | **{np.mean(ps):.2f}** (min {min(ps):.2f}, max {max(ps):.2f}) |")
    publish("\n".join(lines), args.report, "psnr_runs.md", "psnr_runs.json",
            {"rows": rows, "device": gpu, "date": date, "command": cmd})
    return 0


if __name__ == "__main__":
    sys.exit(main())
