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
from collections import OrderedDict
from pathlib import Path
from typing import Any, Dict, List, Sequence, Tuple

import numpy as np
import torch

from ..data.scene_pair import read_change_mask
from .scoring import binary_counts, classification_confusion, classification_metrics, image_metrics, \
    mean_metrics, resize_nearest
from ..render import Camera, Gaussians, render
from .changes import GroupingConfig, ModelGeometry
from .detect import decide, trim_sets
from .evidence import Evidence
from .gating import Thresholds
from .instance_check import split_large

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


def soft_masks_from_coverage(cov0, cov1, g0, g1, changed, geometric) -> Dict[str, tuple]:
    """Per view (soft changed mask [H,W], geometric-wins [H,W] bool): what rendering the change channels gives."""
    n0 = int(g0.instance_ids.max()) + 1
    n1 = int(g1.instance_ids.max()) + 1
    c = [_inst_vec(changed[0], g0.instance_ids, n0), _inst_vec(changed[1], g1.instance_ids, n1)]
    geo = [_inst_vec(changed[0] & geometric[0], g0.instance_ids, n0),
           _inst_vec(changed[1] & geometric[1], g1.instance_ids, n1)]
    out = {}
    for k in cov0:
        a, b = cov0[k].float().cpu(), cov1[k].float().cpu()
        ac, bc, ag, bg = a @ c[0], b @ c[1], a @ geo[0], b @ geo[1]  # coverage is linear: a @ (c - geo) = ac - ag
        soft_c = torch.maximum(ac, bc)
        out[k] = (soft_c.numpy(), (torch.maximum(ag, bg) >= torch.maximum(ac - ag, bc - bg)).numpy())
    return out


def classes_from_soft(soft: Dict[str, tuple], tau_mask: float) -> Dict[str, np.ndarray]:
    """Class masks (0 unchanged, 1 geometric, 2 appearance) of :func:`soft_masks_from_coverage` at ``tau_mask``."""
    out = {}
    for k, (soft_c, gw) in soft.items():
        bn = soft_c >= tau_mask
        cls = np.zeros(bn.shape, np.uint8)
        cls[bn & gw] = 1
        cls[bn & ~gw] = 2
        out[k] = cls
    return out


def masks_from_coverage(cov0, cov1, g0, g1, changed, geometric, tau_mask: float):
    return classes_from_soft(soft_masks_from_coverage(cov0, cov1, g0, g1, changed, geometric), tau_mask)


def score_views(classes: Dict[str, np.ndarray], gt: Dict[str, np.ndarray]):
    """(per-image mean metrics, classification metrics, FPR % of the scored pixels) of predicted class masks
    against ground-truth masks, view by view (a view without a prediction counts as empty)."""
    per_img, C = [], np.zeros((2, 2), np.int64)
    pred_px = scored_px = 0
    for s, g in gt.items():
        pc = resize_nearest(classes[s], g.shape) if s in classes else np.zeros(g.shape, np.uint8)
        per_img.append(image_metrics(binary_counts(g, pc > 0)))
        C += classification_confusion(g, pc)
        sc = g != 255
        scored_px += int(sc.sum())
        pred_px += int(((pc > 0) & sc).sum())
    return mean_metrics(per_img), classification_metrics(C), 100.0 * pred_px / max(scored_px, 1)


def grid_search(g0: Gaussians, g1: Gaussians, evidence: Evidence, eval_cams: Dict[str, Camera], gt_dir: Path,
                base: Thresholds, grid: Dict[str, List[float]] = GRID, geometry: ModelGeometry | None = None,
                grouping: GroupingConfig | None = None):
    """Returns (best thresholds, table of every evaluated setting). ``g0``/``g1`` carry the ids gated on; every
    setting is scored on the final decision (``detect.decide``: gating and grouping, as the diff writes it)."""
    stems = [s for s in eval_cams if (Path(gt_dir) / f"{s}.png").exists()]
    if not stems:
        raise FileNotFoundError(f"{gt_dir}: no ground-truth masks for the evaluation views ({list(eval_cams)[:3]}...)")
    geometry = geometry or ModelGeometry.of(g0, g1, {})
    ids, opac = (g0.instance_ids, g1.instance_ids), (g0.opacity(), g1.opacity())
    # the grid varies tau_inst, tau_anc and tau_inst_geo only: the trim's Gaussians are the same for every setting
    s0, s1, _ = scoring_models(g0, g1, ids, opac, geometry, base)
    cov0, cov1 = instance_coverage(s0, eval_cams), instance_coverage(s1, eval_cams)
    gt = {s: read_change_mask(Path(gt_dir) / f"{s}.png") for s in stems}  # read once, scored for every setting

    def run(th):
        d = decide(evidence.models, ids, opac, th, geometry, grouping)
        m, cm, _ = score_views(masks_from_coverage(cov0, cov1, s0, s1, d.changed, d.geometric, th.tau_mask), gt)
        return m, cm

    rows = []
    best, best_iou = None, -1.0
    for ti, ta in itertools.product(grid["tau_inst"], grid["tau_anc"]):
        th = dataclasses.replace(base, tau_inst=ti, tau_anc=ta)
        m, _ = run(th)
        rows.append({"tau_inst": ti, "tau_anc": ta, "miou": m["iou"], "f1": m["f1"]})
        if m["iou"] is not None and m["iou"] > best_iou + 1e-12:
            best, best_iou = th, m["iou"]
    best_ba = -1.0
    chosen = best
    for tg in grid["tau_inst_geo"]:
        th = dataclasses.replace(best, tau_inst_geo=tg)
        _, cm = run(th)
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
    "tau_inst": [0.03, 0.05, 0.08, 0.1, 0.12, 0.15, 0.2, 0.25, 0.3],
    "tau_anc": [0.0, 0.02, 0.05, 0.1, 0.2, 0.3],
    "tau_mask": [0.3, 0.5, 0.7],
    "min_opacity": [0.0, 0.05],
    "score_prior": [0.0, 5.0, 10.0],
    "score_relative": [0.0, 1.0],
    "tau_snr": [0.0],
    "tau_phi": [0.0, 0.7],
    "tau_shade": [0.6],
    "tau_colour": [1.2],
    "trim_colour": [0.4],
    "tau2": [0.25, 0.5, 1.0, 2.0],
    "temperature": [0.05, 0.1, 0.2],
    "tau_inst_geo": [0.05, 0.1, 0.2, 0.3],
    "tau_geo": [0.5, 1.0, 2.0, 4.0],
    "tau_wgeo": [0.0, 0.25, 0.5, 0.75],
    "tau_anc_geo": [0.0, 0.02, 0.05, 0.1, 0.2, 0.3],
    "tau_vac": [0.1, 0.2, 0.3, 0.5, 1.01],
    "vacancy_radius": [1.0, 2.0, 3.0],
    "max_largest_share": [0.8, 0.9, 1.0],
    "split_large_share": [1.0, 0.5],
}
"""Values ns-plenoci-calibrate searches (tau_inst..tau_shade -- tau_snr only at 0, i.e. off; tau_phi off and at the
preset's 0.7, its phi_sigmas / phi_level held at the preset, `--grid tau_phi 0 0.6 0.7` searches more; tau_shade held
at the preset's 0.6, `--grid tau_shade 0 0.5 0.6` searches it too, tau_colour at the preset's 1.2 likewise,
trim_colour at the preset's 0.4 likewise -- and
instance_check's max_largest_share, 1.0 = never fall back to the 2D baseline, and split_large_share, 1.0 = never
split: detection; tau2..tau_wgeo: classification; then tau_anc_geo x tau_inst_geo x tau_vac x vacancy_radius,
tau_vac 1.01 = no vacancy test). Every value of the global preset is on it, so the fit cannot score below the preset
on the split it is fitted on. Sized for a CPU (2026-12-17, before tau_phi's two values doubled the detection part;
not re-timed since): 1,296 detection decisions (x 3 tau_mask, x 3 collapse shares, which reuse them) and 768 + 360
classification settings per rgb_error; on the 24 pairs of the suite's two calib scales (96x72 and 128x96 CPU
models) 16 minutes with one thread, 2.9 GB resident (2026-12-17, beside another job). The grid of the fifth to
tenth sessions (10 x 9 x 4 x 3 x 2 x 6 x 3 x 5 detection cells, 30x the decisions) ran for hours on CPU."""

SELECTIONS = ("smoothed", "best")
"""How calibrate_offline picks the detection setting: ``best`` (default) -- the highest mean mIoU within the FPR
budget (ties: first in grid order); ``smoothed`` -- the highest mean, over the setting and its grid neighbours (one
step along each threshold axis), of the objective ``J = mIoU`` within the FPR budget and ``mIoU - 1 - FPR`` outside
it, which prefers a plateau to a knife-edge optimum. Chosen on the seed-2026 calib split by each rule's own
leave-one-pair-out estimate (BENCHMARKS.md, sixth session): best 0.679, smoothed 0.569."""


SOFT_CACHE = 16
"""Soft masks kept per pair (least recently used first out). The detection grid varies tau_mask just before the
split share (``calibrate_offline``), so the settings that share one decision come within a few rows of each other."""


def scoring_models(g0: Gaussians, g1: Gaussians, ids, opacities, geometry: ModelGeometry,
                   th: Thresholds) -> Tuple[Gaussians, Gaussians, bool]:
    """The two models whose per-instance coverage (:func:`instance_coverage`) renders a decision of ``th`` exactly
    (:func:`soft_masks_from_coverage`): ``g0`` / ``g1`` with the gating ``ids`` when every instance is marked whole,
    and with the per-Gaussian trim on (``trim_colour > 0``, ``detect.trim_sets``) the Gaussians the trim never marks
    without an instance channel (id -1), so that each instance's coverage holds only Gaussians whose mark is its
    instance's; the third item says whether the trim took any Gaussian out. Used by :func:`grid_search` (the
    diff's ``--grid-search``) and :meth:`PairData.trimmed_variant`."""
    same = trim_sets(geometry, ids, opacities, th)
    if same is None:
        return dataclasses.replace(g0, instance_ids=ids[0]), dataclasses.replace(g1, instance_ids=ids[1]), False
    out = [dataclasses.replace(g, instance_ids=torch.where(s.to(i.device), torch.full_like(i, -1), i))
           for g, i, s in zip((g0, g1), ids, same)]
    return out[0], out[1], True


class PairData:
    """One calibration pair, ready for off-line re-gating: the two models (the instance ids the evidence was gated
    on, coverage renders at the evaluation views), the saved ray tables, the ground truth of the evaluation views,
    and -- for the collapse check of ``change.instance_check`` -- each model's largest-instance share and the
    pairwise 2D baseline's class masks (``masks_2d``), which the diff writes instead when the ids look collapsed."""

    def __init__(self, name: str, g0: Gaussians, g1: Gaussians, saved, eval_cams: Dict[str, Camera],
                 gt: Dict[str, np.ndarray], backend: str = "auto", record: Dict[str, Any] | None = None,
                 grouping: GroupingConfig | None = None, masks_2d: Dict[str, np.ndarray] | None = None,
                 largest_share: Sequence[float] = (0.0, 0.0)):
        self.name, self.g0, self.g1, self.saved = name, g0, g1, saved
        self.stems = [s for s in eval_cams if s in gt]
        self.gt = {s: gt[s] for s in self.stems}
        self.kind = "change" if any(((g == 1) | (g == 2)).any() for g in self.gt.values()) else "no-change"
        self._cams = {s: eval_cams[s] for s in self.stems}
        self._backend, self._record = backend, record or {}
        self._variants: Dict[float, tuple] = {}
        self._trimmed: Dict[tuple, tuple | None] = {}  # trimmed_variant's, per key
        self.grouping = grouping
        self.masks_2d = masks_2d
        self.largest_share = float(max(largest_share))
        self._pooled: Dict[tuple, Evidence] = {}
        self._scores_2d: Dict[str, Any] | None = None
        self._memo: Dict[tuple, Dict[str, Any]] = {}
        self._soft: "OrderedDict[tuple, Dict[str, tuple]]" = OrderedDict()  # the last SOFT_CACHE decisions' masks

    def evidence(self, tau2: float, temperature: float, rgb_error: str) -> Evidence:
        key = (tau2, temperature, rgb_error)
        if key not in self._pooled:
            cfg = dataclasses.replace(self.saved.evidence_config, rgb_error=rgb_error)
            self._pooled[key] = self.saved.pool(tau2, temperature, cfg)
        return self._pooled[key]

    def variant(self, split_large_share: float = 1.0):
        """(ids, g0, g1, coverage, geometry) of the gating ids the diff uses with ``split_large_share``
        (``instance_check.split_large``; 1.0: the trained ids), built once per value."""
        key = float(split_large_share)
        if key not in self._variants:
            ids = tuple(split_large(g.instance_ids, g.means, g.opacity(), key)[0].to(g.device) for g in (self.g0, self.g1))
            g0, g1 = (dataclasses.replace(g, instance_ids=i) for g, i in zip((self.g0, self.g1), ids))
            cov = (instance_coverage(g0, self._cams, self._backend), instance_coverage(g1, self._cams, self._backend))
            self._variants[key] = (ids, g0, g1, cov, ModelGeometry.of(g0, g1, self._record))
        return self._variants[key]

    def trimmed_variant(self, split_large_share: float, th: Thresholds):
        """(g0, g1, coverage) for scoring a decision with the per-Gaussian trim on, or None when it is off
        (``detect.trim_sets``): the Gaussians the trim never marks get no instance channel, so every instance's
        coverage holds only Gaussians whose mark is its instance's, and :func:`soft_masks_from_coverage` is exact
        again. Built once per (split, trim_colour, min_opacity, vacancy_radius)."""
        key = (float(split_large_share), th.trim_colour, th.min_opacity, th.vacancy_radius)
        if key not in self._trimmed:
            ids, g0, g1, _, geometry = self.variant(split_large_share)
            s0, s1, trimmed = scoring_models(g0, g1, ids, self.saved.opacity, geometry, th)
            self._trimmed[key] = (s0, s1, (instance_coverage(s0, self._cams, self._backend),
                                           instance_coverage(s1, self._cams, self._backend))) if trimmed else None
        return self._trimmed[key]

    def uses_2d(self, max_largest_share: float | None) -> bool:
        """Would the diff (``instance_check`` auto, fallback pairwise2d) take the 2D path on this pair?"""
        return self.masks_2d is not None and max_largest_share is not None and self.largest_share > max_largest_share

    def _score(self, cls: Dict[str, np.ndarray]) -> Dict[str, Any]:
        m, cm, fpr = score_views(cls, self.gt)
        out = {"kind": self.kind, "fpr_pct": fpr}
        if self.kind == "change":
            out.update({"miou": m["iou"], "f1": m["f1"], "balanced_accuracy": cm["balanced_accuracy"]})
        return out

    def evaluate(self, th: Thresholds, tau2: float, temperature: float, rgb_error: str,
                 max_largest_share: float | None = None, split_large_share: float = 1.0) -> Dict[str, Any]:
        """Scores of one setting: per-image mean IoU / F1 (change pairs), balanced accuracy, or FPR % (no-change),
        of what the diff would write: the 2D baseline's masks when :meth:`uses_2d`, else the final decision
        (``detect.decide``: gating and grouping) rendered through the coverage."""
        if self.uses_2d(max_largest_share):
            if self._scores_2d is None:
                self._scores_2d = {**self._score(self.masks_2d), "path": "pairwise2d"}  # type: ignore[arg-type]
            return self._scores_2d
        # the memo keys on everything a decision reads that can change between calls (also the grouping, which a
        # caller may swap: ``pd.grouping = ...``); the saved evidence itself is fixed at construction
        grouping = None if self.grouping is None else tuple(dataclasses.astuple(self.grouping))
        key = (tuple(th.to_dict().items()), tau2, temperature, rgb_error, float(split_large_share), grouping)
        if key not in self._memo:
            # the decision does not depend on tau_mask: one decide + soft masks for every tau_mask
            skey = (tuple(dataclasses.replace(th, tau_mask=0.0).to_dict().items()),) + key[1:]
            if skey not in self._soft:
                ev = self.evidence(tau2, temperature, rgb_error)
                ids, g0, g1, cov, geometry = self.variant(split_large_share)
                d = decide(ev.models, ids, self.saved.opacity, th, geometry, self.grouping)
                trimmed = self.trimmed_variant(split_large_share, th)
                if trimmed is not None:  # partial marks: coverage without the trimmed Gaussians
                    g0, g1, cov = trimmed
                self._soft[skey] = soft_masks_from_coverage(cov[0], cov[1], g0, g1, d.changed, d.geometric)
                if len(self._soft) > SOFT_CACHE:  # bounded: one entry per setting held 16 GB on a 12-pair grid
                    self._soft.popitem(last=False)
            else:
                self._soft.move_to_end(skey)
            cls = classes_from_soft(self._soft[skey], th.tau_mask)
            self._memo[key] = {**self._score(cls), "path": "instances"}
        return self._memo[key]


def _mean(v):
    v = [x for x in v if x is not None]
    return float(np.mean(v)) if v else None


def aggregate(rows: Sequence[Dict[str, Any]]) -> Dict[str, Any]:
    """Equal-weight means over pairs: mIoU and balanced accuracy over change pairs, FPR over no-change pairs."""
    ch = [r for r in rows if r["kind"] == "change"]
    nc = [r for r in rows if r["kind"] == "no-change"]
    return {"miou": _mean([r["miou"] for r in ch]), "balanced_accuracy": _mean([r["balanced_accuracy"] for r in ch]),
            "fpr_pct": _mean([r["fpr_pct"] for r in nc]), "n_change": len(ch), "n_no_change": len(nc)}


def neighbourhood_mean(J: np.ndarray) -> np.ndarray:
    """Mean of ``J`` over each cell and its neighbours one step along each axis (a 3^d box; cells outside the grid
    are left out of the mean, not padded)."""
    tot, cnt = J.astype(np.float64).copy(), np.ones(J.shape)
    for ax in range(J.ndim):
        t, c = tot.copy(), cnt.copy()
        n = J.shape[ax]
        if n > 1:
            sl = lambda a, b: tuple(slice(a, b) if i == ax else slice(None) for i in range(J.ndim))  # noqa: E731
            t[sl(1, n)] += tot[sl(0, n - 1)]
            t[sl(0, n - 1)] += tot[sl(1, n)]
            c[sl(1, n)] += cnt[sl(0, n - 1)]
            c[sl(0, n - 1)] += cnt[sl(1, n)]
        tot, cnt = t, c
    return tot / cnt


def _score_arrays(per_setting: Sequence[tuple]) -> tuple:
    """(M, F): [settings, pairs] float64 arrays of mIoU and FPR from (mIoU per pair, FPR per pair) rows, None -> NaN."""
    M = np.array([[np.nan if v is None else v for v in m] for m, _ in per_setting], dtype=np.float64)
    F = np.array([[np.nan if v is None else v for v in f] for _, f in per_setting], dtype=np.float64)
    return M, F


def _select(M: np.ndarray, F: np.ndarray, cols: np.ndarray, max_fpr_pct: float, selection: str = "best",
            shape: Sequence[int] | None = None) -> int:
    """Index of the detection setting the fit picks from the pairs ``cols`` (rows of M, F: settings in grid order,
    ``shape`` the grid's; ``selection``: see SELECTIONS)."""
    with np.errstate(invalid="ignore"):
        miou = np.nan_to_num(np.nanmean(M[:, cols], axis=1), nan=0.0) if np.isfinite(M[:, cols]).any() else \
            np.zeros(M.shape[0])
        fpr = np.nan_to_num(np.nanmean(F[:, cols], axis=1), nan=0.0) if np.isfinite(F[:, cols]).any() else \
            np.zeros(M.shape[0])
    ok = fpr <= max_fpr_pct
    if not ok.any():
        low = np.flatnonzero(fpr == fpr.min())
        return int(low[np.argmax(miou[low])])
    if selection == "best":
        return int(np.flatnonzero(ok)[np.argmax(miou[ok])])
    if selection != "smoothed":
        raise ValueError(f"selection {selection!r}: one of {SELECTIONS}")
    J = np.where(ok, miou, miou - 1.0 - fpr)
    Js = neighbourhood_mean(J.reshape(tuple(shape) if shape is not None else (-1,))).reshape(-1)
    return int(np.flatnonzero(ok)[np.argmax(Js[ok])])


def _other_groups(names: Sequence[str], groups: Sequence[str] | None) -> List[np.ndarray]:
    """Per pair j, the columns (pairs) outside j's group -- what a fit that holds j's group out may look at.
    ``groups``: one label per pair (None: each pair its own)."""
    groups = list(names) if groups is None else list(groups)
    if len(groups) != len(names):
        raise ValueError(f"leave-one-out: {len(groups)} groups for {len(names)} pairs")
    return [np.array([c for c, g in enumerate(groups) if g != gj], dtype=np.int64) for gj in groups]


def leave_one_out(per_setting: Sequence[tuple], names: Sequence[str], max_fpr_pct: float, selection: str = "best",
                  shape: Sequence[int] | None = None, groups: Sequence[str] | None = None) -> Dict[str, Any]:
    """The detection fit's own estimate of how it generalises: each calib pair scored with the setting fitted on
    the other pairs (leave-one-pair-out, same ``selection`` rule). Mean held-out mIoU over change pairs and FPR over
    no-change pairs; the gap to the in-sample score is the fit's overfit, measured on the calib split alone.

    ``groups`` (one label per pair; default each pair its own): the pairs held out together. ns-plenoci-calibrate
    passes the scene name when it fits several splits of the same scenes at once (the same calib split at two model
    scales): a scene then never helps to pick the setting it is scored with, at any scale (leave-one-scene-out).
    With a single group there is no held-out estimate: every pair's entry and the means are None."""
    M, F = _score_arrays(per_setting)
    out: Dict[str, Any] = {}
    for j, cols in enumerate(_other_groups(names, groups)):
        if cols.size == 0:  # one group only: nothing to fit on without it, so no held-out estimate (not setting 0)
            out[names[j]] = {"miou": None, "fpr_pct": None, "setting": None}
            continue
        k = _select(M, F, cols, max_fpr_pct, selection, shape)
        out[names[j]] = {"miou": None if np.isnan(M[k, j]) else float(M[k, j]),
                         "fpr_pct": None if np.isnan(F[k, j]) else float(F[k, j]), "setting": k}
    ch = [v["miou"] for v in out.values() if v["miou"] is not None]
    nc = [v["fpr_pct"] for v in out.values() if v["fpr_pct"] is not None]
    return {"miou": float(np.mean(ch)) if ch else None, "fpr_pct": float(np.mean(nc)) if nc else None,
            "per_pair": out}


def classification_leave_one_out(ba_rows: Sequence[Sequence], names: Sequence[str],
                                 groups: Sequence[str] | None = None) -> Dict[str, Any]:
    """The classification fit's held-out estimate: each pair's balanced accuracy under the classification row
    (of stages 2 and 3 together, ``ba_rows`` [rows][pairs], None where a pair has no classified change) with the
    best mean balanced accuracy over the pairs of the *other* groups (``groups`` as :func:`leave_one_out`; ties:
    the first row). An approximation of re-running the two stages without the held-out group: stage 3's rows
    vary around the in-sample stage-2 pick, which the held-out pairs helped to choose."""
    B = np.array([[np.nan if v is None else float(v) for v in r] for r in ba_rows], dtype=np.float64)
    out: Dict[str, Any] = {}
    for j, (n, cols) in enumerate(zip(names, _other_groups(names, groups))):
        if B.size == 0 or np.isnan(B[:, j]).all():
            continue
        with np.errstate(invalid="ignore"):
            m = np.nan_to_num(np.nanmean(B[:, cols], axis=1), nan=-1.0) if cols.size else np.zeros(B.shape[0])
        k = int(np.argmax(m))
        out[n] = {"balanced_accuracy": None if np.isnan(B[k, j]) else float(B[k, j]), "row": k}
    v = [x["balanced_accuracy"] for x in out.values() if x["balanced_accuracy"] is not None]
    return {"balanced_accuracy": float(np.mean(v)) if v else None, "per_pair": out}


def calibrate_offline(pairs: Sequence[PairData], base: Thresholds, tau2: float, temperature: float,
                      rgb_error: str, grid: Dict[str, List[float]] = CALIB_GRID, max_fpr_pct: float = 0.05,
                      progress=None, selection: str = "best", groups: Sequence[str] | None = None) -> Dict[str, Any]:
    """Fit the preset on ``pairs`` in three stages (binary masks do not depend on the classification thresholds):

    1. detection: tau_inst x tau_anc x min_opacity x score_prior x score_relative (the score's form, gating.py) x
       tau_mask x split_large_share (which instances are gated as
       superpoints) x max_largest_share (which pairs take the 2D fallback): the setting ``selection`` picks (see
       SELECTIONS) from the mean binary mIoU over change pairs and the mean false-positive rate over no-change
       pairs (budget ``max_fpr_pct``; if no setting meets it, the lowest FPR wins, then mIoU);
    2. classification, with those fixed: tau2 x T (PlenoCI rays re-pooled) x tau_inst_geo x tau_geo x tau_wgeo
       maximise the mean balanced accuracy over change pairs;
    3. with those fixed, tau_anc_geo x tau_inst_geo x tau_vac x vacancy_radius maximise it again (the geometric
       occupancy gate and the vacancy test, gating.py).
    Every setting is scored on what the diff would write (``PairData.evaluate``). Ties keep the first setting in
    grid order (stage 2 and 3: strictly better only). Returns the chosen values, their scores and every row."""
    if selection not in SELECTIONS:
        raise ValueError(f"selection {selection!r}: one of {SELECTIONS}")
    # tau_mask last: the settings that differ only in it share one decision and its soft masks (PairData cache)
    det_keys = ("tau_inst", "tau_anc", "min_opacity", "score_prior", "score_relative", "tau_snr", "tau_phi", "tau_shade",
                "tau_colour", "trim_colour", "tau_mask")
    shares = list(grid.get("max_largest_share", [None]))
    splits = list(grid.get("split_large_share", [1.0]))
    rows_a = []
    per_setting: List[tuple] = []  # per detection setting: (mIoU per pair, FPR per no-change pair)
    settings: List[tuple] = []  # (thresholds, max_largest_share, split_large_share) per row, in grid order
    combos = list(itertools.product(*(grid[k] for k in det_keys), splits))
    for i, vals in enumerate(combos):
        th = dataclasses.replace(base, **dict(zip(det_keys, vals[:-1])))
        sp = vals[-1]
        for sh in shares:
            res = [p.evaluate(th, tau2, temperature, rgb_error, sh, sp) for p in pairs]
            per_setting.append(([r.get("miou") for r in res], [r["fpr_pct"] if r["kind"] == "no-change" else None
                                                                for r in res]))
            settings.append((th, sh, sp))
            rows_a.append({**dict(zip(det_keys, vals[:-1])), "split_large_share": sp, "max_largest_share": sh,
                           **aggregate(res), "n_pairwise2d": sum(p.uses_2d(sh) for p in pairs)})
        if progress is not None:
            progress("detection", i + 1, len(combos))
    shape = [len(grid[k]) for k in det_keys] + [len(splits), len(shares)]
    M, F = _score_arrays(per_setting)
    every = np.arange(len(pairs), dtype=np.int64)
    k_best = _select(M, F, every, max_fpr_pct, "best", shape)
    k = _select(M, F, every, max_fpr_pct, selection, shape)
    best_a, best_share, best_split = settings[k]
    cls_keys = ("tau2", "temperature", "tau_inst_geo", "tau_geo", "tau_wgeo")
    rows_b = []
    ba_rows: List[List] = []  # balanced accuracy per pair of every classification row (stage 2, then stage 3)
    best_b, best_ba, best_pl = best_a, -1.0, (tau2, temperature)
    combos = list(itertools.product(*(grid[k] for k in cls_keys)))
    for i, (t2, T, tg, tgeo, tw) in enumerate(combos):
        th = dataclasses.replace(best_a, tau_inst_geo=tg, tau_geo=tgeo, tau_wgeo=tw)
        res = [p.evaluate(th, t2, T, rgb_error, best_share, best_split) for p in pairs]
        agg = aggregate(res)
        ba_rows.append([r.get("balanced_accuracy") for r in res])
        rows_b.append({"tau2": t2, "temperature": T, "tau_inst_geo": tg, "tau_geo": tgeo, "tau_wgeo": tw, **agg})
        ba = agg["balanced_accuracy"]
        if ba is not None and ba > best_ba + 1e-12:
            best_b, best_ba, best_pl = th, ba, (t2, T)
        if progress is not None:
            progress("classification", i + 1, len(combos))
    rows_c = []
    stage3 = list(itertools.product(grid.get("tau_anc_geo", [best_b.tau_anc_geo]), grid["tau_inst_geo"],
                                    grid.get("tau_vac", [best_b.tau_vac]),
                                    grid.get("vacancy_radius", [best_b.vacancy_radius])))
    best_c = best_b
    for i, (tag, tg, tv, vr) in enumerate(stage3):
        th = dataclasses.replace(best_b, tau_anc_geo=tag, tau_inst_geo=tg, tau_vac=tv, vacancy_radius=vr)
        res = [p.evaluate(th, best_pl[0], best_pl[1], rgb_error, best_share, best_split) for p in pairs]
        agg = aggregate(res)
        ba_rows.append([r.get("balanced_accuracy") for r in res])
        rows_c.append({"tau_anc_geo": tag, "tau_inst_geo": tg, "tau_vac": tv, "vacancy_radius": vr, **agg})
        ba = agg["balanced_accuracy"]
        if ba is not None and ba > best_ba + 1e-12:
            best_c, best_ba = th, ba
        if progress is not None:
            progress("geometric occupancy", i + 1, len(stage3))
    per_pair = {p.name: p.evaluate(best_c, best_pl[0], best_pl[1], rgb_error, best_share, best_split) for p in pairs}
    loo = leave_one_out(per_setting, [p.name for p in pairs], max_fpr_pct, selection, shape, groups)
    loo_cls = classification_leave_one_out(ba_rows, [p.name for p in pairs], groups)
    paper_rule = [r for r in rows_b if r["tau_wgeo"] == 0.0 and r["balanced_accuracy"] is not None]
    paper_anc = [r for r in rows_c if r["tau_anc_geo"] == best_c.tau_anc and r["balanced_accuracy"] is not None]
    return {"thresholds": best_c, "tau2": best_pl[0], "temperature": best_pl[1], "rgb_error": rgb_error,
            "max_largest_share": best_share, "split_large_share": best_split, "selection": selection,
            "score": aggregate(list(per_pair.values())), "per_pair": per_pair,
            "best_in_sample": {**rows_a[k_best]}, "selected_detection_row": {**rows_a[k]},
            "best_balanced_accuracy_with_tau_wgeo_0": max((r["balanced_accuracy"] for r in paper_rule), default=None),
            "best_balanced_accuracy_with_tau_anc_geo_eq_tau_anc": max((r["balanced_accuracy"] for r in paper_anc),
                                                                      default=None),
            "leave_one_out": loo, "classification_leave_one_out": loo_cls, "rows_detection": rows_a, "rows_classification": rows_b,
            "rows_geometric_occupancy": rows_c}
