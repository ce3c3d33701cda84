"""Per-scene threshold selection (the paper's grid search over tau_inst, tau_inst_geo, tau_anc; sec. 5).

Evidence is gathered once; each threshold set only re-gates instances. Masks are linear in the per-Gaussian change
channel, so each model renders its per-instance coverage ``R_t[h, w, m] = sum_{i in m} alpha_i T_i`` once per view
and any gating becomes ``M = max_t R_t @ indicator_t`` -- exactly what rendering the indicator would give.
Selection: (tau_inst, tau_anc) maximise the per-image mean IoU of the changed class (MV3DCD/OSCD convention);
then tau_inst_geo maximises balanced accuracy of geometric vs appearance. Reports say the thresholds were tuned.
"""

from __future__ import annotations

import dataclasses
import itertools
from pathlib import Path
from typing import Dict, List, Sequence

import numpy as np
import torch

from ..data.scene_pair import read_change_mask
from .scoring import binary_counts, classification_confusion, classification_metrics, image_metrics, \
    mean_metrics, resize_nearest
from ..render import Camera, Gaussians, render
from .detect import gate
from .evidence import Evidence
from .gating import Thresholds

GRID = {
    "tau_inst": [0.05, 0.1, 0.15, 0.2, 0.25, 0.3, 0.4],
    "tau_anc": [0.0, 0.01, 0.02, 0.05, 0.1, 0.2],
    "tau_inst_geo": [0.05, 0.1, 0.15, 0.2, 0.25, 0.3, 0.4],
}


def instance_coverage(g: Gaussians, cams: Dict[str, Camera]) -> Dict[str, torch.Tensor]:
    """Per view [H,W,n_inst] rendered weight of each instance (ids < 0 get no channel)."""
    ids = g.instance_ids
    n = int(ids.max()) + 1 if ids.numel() and int(ids.max()) >= 0 else 0
    onehot = torch.zeros(len(g), max(n, 1), device=g.device, dtype=g.dtype)
    valid = ids >= 0
    onehot[valid.nonzero().reshape(-1), ids[valid]] = 1
    return {k: render(g, c.to(device=g.device, dtype=g.dtype), features=onehot, culling="gsplat")["features"] for k, c in cams.items()}


def _inst_vec(per_gauss: torch.Tensor, ids: torch.Tensor, n: int) -> torch.Tensor:
    v = torch.zeros(max(n, 1), dtype=torch.float32)
    sel = ids.cpu() >= 0
    v[ids.cpu()[sel]] = per_gauss.cpu()[sel].float()
    return v


def masks_from_coverage(cov0, cov1, g0, g1, changed, geometric, tau_mask: float):
    n0 = int(g0.instance_ids.max()) + 1
    n1 = int(g1.instance_ids.max()) + 1
    c = [_inst_vec(changed[0], g0.instance_ids, n0), _inst_vec(changed[1], g1.instance_ids, n1)]
    geo = [_inst_vec(changed[0] & geometric[0], g0.instance_ids, n0),
           _inst_vec(changed[1] & geometric[1], g1.instance_ids, n1)]
    out = {}
    for k in cov0:
        a, b = cov0[k].float().cpu(), cov1[k].float().cpu()
        soft_c = torch.maximum(a @ c[0], b @ c[1])
        soft_g = torch.maximum(a @ geo[0], b @ geo[1])
        soft_a = torch.maximum(a @ (c[0] - geo[0]), b @ (c[1] - geo[1]))
        binary = soft_c >= tau_mask
        cls = np.zeros(binary.shape, np.uint8)
        gw = (soft_g >= soft_a).numpy()
        bn = binary.numpy()
        cls[bn & gw] = 1
        cls[bn & ~gw] = 2
        out[k] = cls
    return out


def score(classes: Dict[str, np.ndarray], gt_dir: Path, stems: Sequence[str]):
    per_img, C = [], np.zeros((2, 2), np.int64)
    for s in stems:
        gt = read_change_mask(gt_dir / f"{s}.png")
        pc = resize_nearest(classes[s], gt.shape) if s in classes else np.zeros(gt.shape, np.uint8)
        per_img.append(image_metrics(binary_counts(gt, pc > 0)))
        C += classification_confusion(gt, pc)
    return mean_metrics(per_img), classification_metrics(C)


def grid_search(g0: Gaussians, g1: Gaussians, evidence: Evidence, eval_cams: Dict[str, Camera], gt_dir: Path,
                base: Thresholds, grid: Dict[str, List[float]] = GRID):
    """Returns (best thresholds, table of every evaluated setting)."""
    stems = [s for s in eval_cams if (Path(gt_dir) / f"{s}.png").exists()]
    if not stems:
        raise FileNotFoundError(f"{gt_dir}: no ground-truth masks for the evaluation views ({list(eval_cams)[:3]}...)")
    cov0, cov1 = instance_coverage(g0, eval_cams), instance_coverage(g1, eval_cams)
    rows = []
    best, best_iou = None, -1.0
    for ti, ta in itertools.product(grid["tau_inst"], grid["tau_anc"]):
        th = dataclasses.replace(base, tau_inst=ti, tau_anc=ta)
        ch, geo, _ = gate(g0, g1, evidence, th)
        m, _ = score(masks_from_coverage(cov0, cov1, g0, g1, ch, geo, th.tau_mask), gt_dir, stems)
        rows.append({"tau_inst": ti, "tau_anc": ta, "miou": m["iou"], "f1": m["f1"]})
        if m["iou"] is not None and m["iou"] > best_iou + 1e-12:
            best, best_iou = th, m["iou"]
    best_ba = -1.0
    chosen = best
    for tg in grid["tau_inst_geo"]:
        th = dataclasses.replace(best, tau_inst_geo=tg)
        ch, geo, _ = gate(g0, g1, evidence, th)
        _, cm = score(masks_from_coverage(cov0, cov1, g0, g1, ch, geo, th.tau_mask), gt_dir, stems)
        ba = cm["balanced_accuracy"]
        rows.append({"tau_inst": th.tau_inst, "tau_anc": th.tau_anc, "tau_inst_geo": tg, "balanced_accuracy": ba})
        if ba is not None and ba > best_ba + 1e-12:
            chosen, best_ba = th, ba
    return chosen, rows
