"""`make demo` / `ns-plenoci-demo`: the main job end to end on a generated scene pair.

Writes into ``--output`` (default ``outputs/demo``): ``pair/`` (the two captures in the scene-pair layout, with
ground truth), ``runs/`` (the two plenoci-splat trainings), ``diff/`` (what ns-plenoci-diff writes, plus
``eval.json``), ``plenoci_maps/`` (PlenoCI of a synthetic view: rgb, lambda0-2 heat maps, mask, overlay) and
``summary.json``. On 2 CPU cores it takes a few minutes.
"""

from __future__ import annotations

import dataclasses
import json
import shutil
import time
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import torch
import tyro

from plenoci_ns.scripts._cli import run

from ..plenoptic import default_config, plenoci
from ..change.features import FeatureConfig
from ..change.run import DiffCommandConfig, run_diff
from ..devices import resolve_device
from ..eval.metrics import evaluate_scene
from ..render import Camera, Gaussians
from ..render.shapes import checker, concat, plane_gaussians, uniform
from ..splat.config import tiny_trainer_config, train
from ..splat.synthetic import BOXES_AFTER, BOXES_BEFORE, write_box_capture, write_ground_truth  # noqa: F401



def demo_scene() -> Gaussians:
    """A uniform plane floating over a checker plane, plus a patch with strong view-dependent SH colour."""
    g = torch.Generator().manual_seed(3)
    rest = torch.randn(15, 3, generator=g) * 1.2
    f32 = torch.float32
    return concat(plane_gaussians(3.0, 90, checker(3.0), dtype=f32),
                  plane_gaussians(0.9, 30, uniform((0.8, 0.3, 0.2)), z=0.7, dtype=f32),
                  plane_gaussians(0.6, 20, uniform((0.4, 0.4, 0.45)), z=0.02, center=(-0.9, 0.8), sh_rest=rest,
                                  dtype=f32))


@dataclass
class DemoConfig:
    """The whole pipeline on a generated scene pair: captures -> plenoci-splat x2 -> ns-plenoci-diff -> eval.

    A plane with three boxes; in the after capture box 1 moved (geometric) and box 2 was repainted
    (appearance), captured on a different trajectory. Trains on CUDA when available (gsplat), else on CPU (the
    compiled CPU renderer, built on first use; the torch reference when no C++ compiler is present). Also writes
    the PlenoCI maps of a synthetic view.
    """

    output: Path = Path("outputs/demo")
    """Folder to write (refused if it exists, unless --overwrite)."""
    overwrite: bool = False
    """Replace an existing output folder."""
    steps: int = 800
    """Training steps per capture. (The defaults, 160x120 and 800 steps, give binary mIoU 0.929 and balanced
    accuracy 0.998, measured 2026-12-23 with superpoints of 8: 140 s on 2 CPU cores beside one other job;
    BENCHMARKS.md, "Superpoints of 8".)"""
    width: int = 160
    """Capture image width (height = 3/4 of it)."""
    views: int = 20
    """Views per capture (every 5th after view held out for evaluation)."""
    backend: str = "auto"
    """Renderer for PlenoCI maps: auto (CUDA kernel, else the compiled CPU backend, else torch), torch, cpu or cuda."""


def _heat(x: np.ndarray) -> np.ndarray:
    v = np.log1p(np.maximum(x, 0))
    v = (255 * v / max(v.max(), 1e-12)).astype(np.uint8)
    return cv2.applyColorMap(v, cv2.COLORMAP_INFERNO)


def write_plenoci_maps(out: Path, backend: str, width: int = 160, height: int = 120) -> dict:
    """PlenoCI of one synthetic view: rgb, lambda0-2 heat maps, mask, overlay."""
    device = "cuda" if (backend != "torch" and torch.cuda.is_available()) else "cpu"
    g = demo_scene().to(device)
    cam = Camera.look_at((0.4, -1.6, 2.4), (0.0, 0.0, 0.0), width=width, height=height, fov_deg=45.0, device=device)
    pcfg = dataclasses.replace(default_config(), backend=backend)
    res = plenoci(g, cam, pcfg)
    out.mkdir(parents=True, exist_ok=True)
    rgb = (res["rgb"].clamp(0, 1).cpu().numpy() * 255).round().astype(np.uint8)[..., ::-1]
    cv2.imwrite(str(out / "rgb.png"), rgb)
    ev = res["eigenvalues"].cpu().numpy()
    for i in range(3):
        cv2.imwrite(str(out / f"lambda{i}.png"), _heat(ev[..., i]))
    mask = res["mask"].cpu().numpy()
    cv2.imwrite(str(out / "plenoci_mask.png"), (mask * 255).astype(np.uint8))
    ov = rgb.copy()
    ov[mask] = (0, 255, 255)
    cv2.imwrite(str(out / "overlay.png"), ov)
    return {"plenoci_pixels": int(mask.sum()), "edge_pixels": int(res["edges"].sum())}


def _train(cap: Path, out: Path, steps: int, device: str) -> Path:
    return train(tiny_trainer_config(cap, out, steps, device=device, renderer="auto"))


def main(cfg: DemoConfig) -> Path:

    if cfg.output.exists() and not cfg.overwrite:
        raise SystemExit(f"{cfg.output} exists; pass --overwrite to replace it (nothing was written).")
    if cfg.output.exists():
        shutil.rmtree(cfg.output)
    t0 = time.time()
    out = cfg.output
    device = resolve_device("auto").type
    w, h = cfg.width, cfg.width * 3 // 4
    print(f"[demo 1/5] captures: {cfg.views} + {cfg.views} views at {w}x{h} -> {out / 'pair'}")
    before = write_box_capture(out / "pair" / "before", boxes=BOXES_BEFORE, seed=0, n_views=cfg.views, width=w, height=h)
    after = write_box_capture(out / "pair" / "after", boxes=BOXES_AFTER, seed=1, phase=0.13, radius=2.8,
                              elevation_deg=38.0, n_views=cfg.views, width=w, height=h)
    write_ground_truth(out / "pair" / "after", before, after)
    print(f"[demo 2/5] ns-train plenoci-splat on before/ ({cfg.steps} steps, {device})")
    cb = _train(out / "pair" / "before", out / "runs", cfg.steps, device)
    print(f"[demo 3/5] ns-train plenoci-splat on after/ ({cfg.steps} steps, {device})")
    ca = _train(out / "pair" / "after", out / "runs", cfg.steps, device)
    print("[demo 4/5] ns-plenoci-diff")
    diff = run_diff(DiffCommandConfig(before=cb, after=ca, output=out / "diff", features=FeatureConfig()))
    print("[demo 5/5] ns-plenoci-eval")
    ev = evaluate_scene(diff, out / "pair" / "after" / "change")
    (diff / "eval.json").write_text(json.dumps(ev, indent=2, default=str))
    maps = write_plenoci_maps(out / "plenoci_maps", cfg.backend)
    head = ev["binary"]["headline"]
    summary = {"binary_mIoU": head["mIoU"], "binary_F1": head["F1"],
               "balanced_accuracy": ev["classification"].get("balanced_accuracy"),
               "changes": json.loads((diff / "changes.json").read_text()), "plenoci_maps": maps,
               "seconds": time.time() - t0, "device": device}
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=str))
    print(f"demo done in {summary['seconds']:.0f} s: mIoU {head['mIoU']:.3f}, F1 {head['F1']:.3f}, balanced accuracy "
          f"{summary['balanced_accuracy']}; open {diff}/overlays/, {diff}/report.md, or `ns-plenoci-view {diff}`")
    return out


def entrypoint() -> None:
    run("ns-plenoci-demo", main, tyro.cli(DemoConfig))


if __name__ == "__main__":
    entrypoint()
