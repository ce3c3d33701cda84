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
from typing import Any, Dict, List, Sequence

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


def instance_coverage(g: Gaussians, cams: Dict[str, Camera], backend: str = "auto") -> Dict[str, torch.Tensor]:
    """Per view [H,W,n_inst] rendered weight of each instance (ids < 0 get no channel)."""
    ids = g.instance_ids
    n = int(ids.max()) + 1 if ids.numel() and int(ids.max()) >= 0 else 0
    onehot = torch.zeros(len(g), max(n, 1), device=g.device, dtype=g.dtype)
    valid = ids >= 0
    onehot[valid.nonzero().reshape(-1), ids[valid]] = 1
    return {k: render(g, c.to(device=g.device, dtype=g.dtype), features=onehot, backend=backend,
                      culling="gsplat")["features"] for k, c in cams.items()}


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


# ---------------------------------------------------------------------------------------------------------------
# Off-line search over several pairs (ns-plenoci-calibrate): evidence pooled from each pair's saved ray tables,
# masks from cached per-instance coverage, ground truth read once.
# ---------------------------------------------------------------------------------------------------------------

CALIB_GRID = {
    "tau_inst": [0.05, 0.08, 0.1, 0.12, 0.15, 0.18, 0.2, 0.25, 0.3, 0.4],
    "tau_anc": [0.0, 0.005, 0.01, 0.02, 0.05, 0.1, 0.2],
    "tau_mask": [0.3, 0.4, 0.5, 0.6],
    "min_opacity": [0.01, 0.05, 0.1],
    "tau2": [0.25, 0.5, 1.0, 2.0],
    "temperature": [0.05, 0.1, 0.2],
    "tau_inst_geo": [0.05, 0.1, 0.15, 0.2, 0.25, 0.3, 0.4],
    "tau_geo": [0.5, 1.0, 2.0, 4.0],
    "tau_wgeo": [0.0, 0.25, 0.5, 0.75],
}
"""Values ns-plenoci-calibrate searches (tau_inst..min_opacity: detection; tau2..tau_wgeo: classification)."""


class PairData:
    """One calibration pair, ready for off-line re-gating: the two models (instance ids, coverage renders at the
    evaluation views), the saved ray tables and the ground truth of the evaluation views."""

    def __init__(self, name: str, g0: Gaussians, g1: Gaussians, saved, eval_cams: Dict[str, Camera],
                 gt: Dict[str, np.ndarray], backend: str = "auto"):
        self.name, self.g0, self.g1, self.saved = name, g0, g1, saved
        self.stems = [s for s in eval_cams if s in gt]
        self.gt = {s: gt[s] for s in self.stems}
        self.kind = "change" if any(((g == 1) | (g == 2)).any() for g in self.gt.values()) else "no-change"
        cams = {s: eval_cams[s] for s in self.stems}
        self.cov = (instance_coverage(g0, cams, backend), instance_coverage(g1, cams, backend))
        self._pooled: Dict[tuple, Evidence] = {}

    def evidence(self, tau2: float, temperature: float, rgb_error: str) -> Evidence:
        key = (tau2, temperature, rgb_error)
        if key not in self._pooled:
            cfg = dataclasses.replace(self.saved.evidence_config, rgb_error=rgb_error)
            self._pooled[key] = self.saved.pool(tau2, temperature, cfg)
        return self._pooled[key]

    def evaluate(self, th: Thresholds, tau2: float, temperature: float, rgb_error: str) -> Dict[str, Any]:
        """Scores of one setting: per-image mean IoU / F1 (change pairs), balanced accuracy, or FPR % (no-change)."""
        from .gating import gate_model

        ev = self.evidence(tau2, temperature, rgb_error)
        ch, geo = [], []
        for t in (0, 1):
            c, g, _ = gate_model(ev.models[t], self.saved.instance_ids[t], self.saved.opacity[t], th, t)
            ch.append(c)
            geo.append(g)
        cls = masks_from_coverage(self.cov[0], self.cov[1], self.g0, self.g1, ch, geo, th.tau_mask)
        per_img, C = [], np.zeros((2, 2), np.int64)
        pred_px = scored_px = 0
        for s in self.stems:
            gt = self.gt[s]
            pc = resize_nearest(cls[s], gt.shape)
            per_img.append(image_metrics(binary_counts(gt, pc > 0)))
            C += classification_confusion(gt, pc)
            sc = gt != 255
            scored_px += int(sc.sum())
            pred_px += int(((pc > 0) & sc).sum())
        m = mean_metrics(per_img)
        out = {"kind": self.kind, "fpr_pct": 100.0 * pred_px / max(scored_px, 1)}
        if self.kind == "change":
            out.update({"miou": m["iou"], "f1": m["f1"], "balanced_accuracy": classification_metrics(C)["balanced_accuracy"]})
        return out


def _mean(v):
    v = [x for x in v if x is not None]
    return float(np.mean(v)) if v else None


def aggregate(rows: Sequence[Dict[str, Any]]) -> Dict[str, Any]:
    """Equal-weight means over pairs: mIoU and balanced accuracy over change pairs, FPR over no-change pairs."""
    ch = [r for r in rows if r["kind"] == "change"]
    nc = [r for r in rows if r["kind"] == "no-change"]
    return {"miou": _mean([r["miou"] for r in ch]), "balanced_accuracy": _mean([r["balanced_accuracy"] for r in ch]),
            "fpr_pct": _mean([r["fpr_pct"] for r in nc]), "n_change": len(ch), "n_no_change": len(nc)}


def calibrate_offline(pairs: Sequence[PairData], base: Thresholds, tau2: float, temperature: float,
                      rgb_error: str, grid: Dict[str, List[float]] = CALIB_GRID, max_fpr_pct: float = 0.05,
                      progress=None) -> Dict[str, Any]:
    """Fit the preset on ``pairs`` in two stages (binary masks do not depend on the classification thresholds):

    1. detection: tau_inst x tau_anc x tau_mask x min_opacity maximise the mean binary mIoU over change pairs among
       the settings whose mean false-positive rate over no-change pairs is <= ``max_fpr_pct`` (if none is, the
       lowest FPR wins, then mIoU);
    2. classification, with those fixed: tau2 x T (PlenoCI rays re-pooled) x tau_inst_geo x tau_geo x tau_wgeo
       maximise the mean balanced accuracy over change pairs.
    Ties keep the first setting in grid order. Returns the chosen values, their scores and every row."""
    det_keys = ("tau_inst", "tau_anc", "tau_mask", "min_opacity")
    rows_a = []
    best_a, best_key = None, None
    combos = list(itertools.product(*(grid[k] for k in det_keys)))
    for i, vals in enumerate(combos):
        th = dataclasses.replace(base, **dict(zip(det_keys, vals)))
        agg = aggregate([p.evaluate(th, tau2, temperature, rgb_error) for p in pairs])
        fpr = agg["fpr_pct"] if agg["fpr_pct"] is not None else 0.0
        miou = agg["miou"] if agg["miou"] is not None else 0.0
        key = (fpr <= max_fpr_pct, -fpr if fpr > max_fpr_pct else 0.0, miou)
        rows_a.append({**dict(zip(det_keys, vals)), **agg})
        if best_key is None or key > best_key:
            best_key, best_a = key, th
        if progress is not None:
            progress("detection", i + 1, len(combos))
    cls_keys = ("tau2", "temperature", "tau_inst_geo", "tau_geo", "tau_wgeo")
    rows_b = []
    best_b, best_ba, best_pl = best_a, -1.0, (tau2, temperature)
    combos = list(itertools.product(*(grid[k] for k in cls_keys)))
    for i, (t2, T, tg, tgeo, tw) in enumerate(combos):
        th = dataclasses.replace(best_a, tau_inst_geo=tg, tau_geo=tgeo, tau_wgeo=tw)
        agg = aggregate([p.evaluate(th, t2, T, rgb_error) for p in pairs])
        rows_b.append({"tau2": t2, "temperature": T, "tau_inst_geo": tg, "tau_geo": tgeo, "tau_wgeo": tw, **agg})
        ba = agg["balanced_accuracy"]
        if ba is not None and ba > best_ba + 1e-12:
            best_b, best_ba, best_pl = th, ba, (t2, T)
        if progress is not None:
            progress("classification", i + 1, len(combos))
    per_pair = {p.name: p.evaluate(best_b, best_pl[0], best_pl[1], rgb_error) for p in pairs}
    paper_rule = [r for r in rows_b if r["tau_wgeo"] == 0.0 and r["balanced_accuracy"] is not None]
    return {"thresholds": best_b, "tau2": best_pl[0], "temperature": best_pl[1], "rgb_error": rgb_error,
            "score": aggregate(list(per_pair.values())), "per_pair": per_pair,
            "best_balanced_accuracy_with_tau_wgeo_0": max((r["balanced_accuracy"] for r in paper_rule), default=None),
            "rows_detection": rows_a, "rows_classification": rows_b}
