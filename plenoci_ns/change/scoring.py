"""The scoring of change masks that the grid search (``change/grid.py``) and ``ns-plenoci-eval``
(``eval/metrics.py``) share: per-image counts of the changed class, IoU/F1/precision/recall under the empty-vs-empty
conventions, pooled variants, the geometric/appearance confusion and balanced accuracy, nearest-neighbour resizing.

Array level only (no files): ``eval/metrics.py`` reads the folders and applies the protocol; it lives here, in
``change/``, so that the grid search does not import ``eval/`` (no arrow back up the pipeline).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from ..data.scene_pair import APPEARANCE, GEOMETRIC, IGNORE

#: Prediction masks are binarised as ``value > THRESHOLD`` (field.md: "binarised at 127").
THRESHOLD = 127
#: How images where GT and prediction are both empty are scored: 0 (MV3DCD/OSCD), 1, or left out of the mean.
CONVENTIONS = ("zero", "one", "excluded")
#: The convention of the headline numbers (comparable with field.md's table).
HEADLINE_CONVENTION = "zero"
#: Nearest-neighbour sampling conventions of :func:`resize_nearest`.
RESIZE_MODES = ("centre", "floor")
_METRICS = ("iou", "f1", "precision", "recall")

# --------------------------------------------------------------------------------------------------------------
# Array-level metrics
# --------------------------------------------------------------------------------------------------------------


def resize_nearest(mask: np.ndarray, hw: Sequence[int], mode: str = "centre") -> np.ndarray:
    """Nearest-neighbour resize of ``mask [H, W]`` (any dtype) to ``hw = (H', W')``.

    ``mode="centre"`` (default): target pixel ``i`` takes source pixel ``floor((i + 0.5) * H / H')`` (same for
    columns), the source pixel whose area contains the target pixel's centre (PIL ``NEAREST``, torch
    ``nearest-exact``). ``mode="floor"``: source ``floor(i * H / H')`` (OpenCV ``INTER_NEAREST``, torch ``nearest``),
    shifted by up to one source pixel towards the top-left. Both agree for integer upscaling (each pixel repeated);
    downscaling by 2 takes the odd (centre) or even (floor) rows/columns. Returns a new ``[H', W']`` array.
    """
    if mode not in RESIZE_MODES:
        raise ValueError(f"resize mode must be one of {RESIZE_MODES}, got {mode!r}")
    mask = np.asarray(mask)
    if mask.ndim != 2:
        raise ValueError(f"resize_nearest: mask must be 2-D [H, W], got shape {mask.shape}")
    H, W = mask.shape
    h, w = int(hw[0]), int(hw[1])
    if (h, w) == (H, W):
        return mask.copy()
    off = 0.5 if mode == "centre" else 0.0
    rows = np.minimum(np.floor((np.arange(h) + off) * H / h).astype(np.int64), H - 1)
    cols = np.minimum(np.floor((np.arange(w) + off) * W / w).astype(np.int64), W - 1)
    return mask[rows[:, None], cols[None, :]]


@dataclass(frozen=True)
class Counts:
    """Pixel counts of the changed class over scored pixels (GT != 255) of one image or a pool of images."""

    tp: int = 0
    fp: int = 0
    fn: int = 0
    tn: int = 0

    def __add__(self, o: "Counts") -> "Counts":
        return Counts(self.tp + o.tp, self.fp + o.fp, self.fn + o.fn, self.tn + o.tn)

    @property
    def scored(self) -> int:
        return self.tp + self.fp + self.fn + self.tn

    @property
    def gt_empty(self) -> bool:
        return self.tp + self.fn == 0

    @property
    def pred_empty(self) -> bool:
        return self.tp + self.fp == 0

    @property
    def both_empty(self) -> bool:
        return self.gt_empty and self.pred_empty


def binary_counts(gt: np.ndarray, pred: np.ndarray) -> Counts:
    """Counts of the changed class. ``gt [H, W]`` uint8 in {0, 1, 2, 255}; ``pred [H, W]`` bool (already binarised
    and at the GT size). Pixels with GT 255 are not counted."""
    gt = np.asarray(gt)
    pred = np.asarray(pred, dtype=bool)
    if gt.shape != pred.shape:
        raise ValueError(f"binary_counts: GT {gt.shape} and prediction {pred.shape} differ; resize first")
    scored = gt != IGNORE
    g = (gt == GEOMETRIC) | (gt == APPEARANCE)
    tp = int(np.count_nonzero(g & pred))
    fp = int(np.count_nonzero(~g & pred & scored))
    fn = int(np.count_nonzero(g & ~pred))
    tn = int(np.count_nonzero(scored)) - tp - fp - fn
    return Counts(tp, fp, fn, tn)


def _div(a: float, b: float) -> float:
    """a / b with 0 for 0 / 0 (torchmetrics ``zero_division=0``)."""
    return float(a) / float(b) if b else 0.0


def image_metrics(c: Counts, convention: str = HEADLINE_CONVENTION) -> dict[str, float] | None:
    """IoU, F1, precision, recall of the changed class for one image.

    Any 0 / 0 is 0 (torchmetrics ``zero_division=0``), except that an image whose GT and prediction are both empty
    scores 0 (``"zero"``), 1 (``"one"``) or is excluded (``"excluded"``: returns None). A missed change (GT non-empty,
    prediction empty) and a false alarm on an empty GT score 0 under every convention.
    """
    if convention not in CONVENTIONS:
        raise ValueError(f"convention must be one of {CONVENTIONS}, got {convention!r}")
    if c.both_empty:
        if convention == "excluded":
            return None
        v = 0.0 if convention == "zero" else 1.0
        return {k: v for k in _METRICS}
    return {
        "iou": _div(c.tp, c.tp + c.fp + c.fn),
        "f1": _div(2 * c.tp, 2 * c.tp + c.fp + c.fn),
        "precision": _div(c.tp, c.tp + c.fp),
        "recall": _div(c.tp, c.tp + c.fn),
    }


def mean_metrics(per_image: Iterable[Mapping[str, float] | None]) -> dict[str, Any]:
    """Mean of each metric over the images that are not None; ``num_images`` counts them (metrics None if 0)."""
    rows = [r for r in per_image if r is not None]
    out: dict[str, Any] = {k: (float(np.mean([r[k] for r in rows])) if rows else None) for k in _METRICS}
    out["num_images"] = len(rows)
    return out


def pooled_metrics(counts: Iterable[Counts]) -> dict[str, Any]:
    """3DGS-CD style: IoU/F1/precision/recall from one confusion matrix summed over images (0 / 0 -> 0)."""
    c = sum(counts, Counts())
    return {
        "iou": _div(c.tp, c.tp + c.fp + c.fn),
        "f1": _div(2 * c.tp, 2 * c.tp + c.fp + c.fn),
        "precision": _div(c.tp, c.tp + c.fp),
        "recall": _div(c.tp, c.tp + c.fn),
        "tp": c.tp, "fp": c.fp, "fn": c.fn, "tn": c.tn,
        "note": "pooled confusion matrix over all images (3DGS-CD style); not comparable with the per-image protocol",
    }


def classification_confusion(gt: np.ndarray, pred_classes: np.ndarray) -> np.ndarray:
    """2x2 confusion ``C[g, p]`` (0 geometric, 1 appearance) over pixels changed in both GT and prediction.

    ``gt [H, W]`` in {0, 1, 2, 255}; ``pred_classes [H, W]`` in {0, 1, 2} at the GT size. Returns int64 ``[2, 2]``,
    rows = ground-truth class, columns = predicted class.
    """
    gt = np.asarray(gt)
    pc = np.asarray(pred_classes)
    if gt.shape != pc.shape:
        raise ValueError(f"classification_confusion: GT {gt.shape} and prediction {pc.shape} differ; resize first")
    C = np.zeros((2, 2), dtype=np.int64)
    for i, gv in enumerate((GEOMETRIC, APPEARANCE)):
        for j, pv in enumerate((GEOMETRIC, APPEARANCE)):
            C[i, j] = np.count_nonzero((gt == gv) & (pc == pv))
    return C


def classification_metrics(C: np.ndarray) -> dict[str, Any]:
    """Balanced accuracy and per-class precision/recall from a 2x2 confusion (rows GT geo/app, columns predicted).

    Balanced accuracy (Brodersen et al. 2010, the paper's table 4) is the mean recall over the GT classes present
    (as sklearn's ``balanced_accuracy_score``): the mean of the geometric and appearance recalls when both occur.
    A precision or recall with an empty denominator is None (undefined), not 0.
    """
    C = np.asarray(C, dtype=np.int64)

    def ratio(a: int, b: int) -> float | None:
        return float(a) / float(b) if b else None

    geo_recall, app_recall = ratio(C[0, 0], C[0].sum()), ratio(C[1, 1], C[1].sum())
    recalls = [r for r in (geo_recall, app_recall) if r is not None]
    return {
        "balanced_accuracy": float(np.mean(recalls)) if recalls else None,
        "geo_precision": ratio(C[0, 0], C[:, 0].sum()),
        "geo_recall": geo_recall,
        "app_precision": ratio(C[1, 1], C[:, 1].sum()),
        "app_recall": app_recall,
        "gt_classes_present": [n for n, r in (("geometric", geo_recall), ("appearance", app_recall)) if r is not None],
        "confusion": {"rows_gt_cols_pred": ["geometric", "appearance"], "matrix": C.tolist()},
        "num_pixels": int(C.sum()),
    }
