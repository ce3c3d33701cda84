"""Scoring change masks against scene-pair ground truth (the protocol of ``shared/notes/field.md``, made explicit).

Inputs
------
* Predictions: the ``--output`` folder of ``ns-plenoci-diff``::

      <pred>/masks/binary/<stem>.png      uint8 0/255 (> 127 = changed)
      <pred>/masks/classes/<stem>.png     uint8 0 unchanged / 1 geometric / 2 appearance
      <pred>/masks/geometric/<stem>.png   uint8 0/255 (used only when classes/ is absent)
      <pred>/masks/appearance/<stem>.png  uint8 0/255 (used only when classes/ is absent)
      <pred>/report.json                  thresholds, thresholds_source, feature_backend, mask_source, resolution [W, H]

* Ground truth: ``<pair>/after/change/<stem>.png`` (``0`` unchanged, ``1`` geometric, ``2`` appearance, ``255`` ignore),
  read with :func:`plenoci_ns.data.scene_pair.read_change_mask`. The evaluation views are the ``test_filenames`` of
  ``after/transforms.json`` when it lists them (:meth:`ScenePair.eval_stems`), otherwise the ground-truth files.
  A pair without ``change/`` (or with all-zero masks) is a *no-change* pair and is scored by false positive rate.

Protocol (MV3DCD / OSCD on PASLCD, with the improvements field.md asks for)
--------------------------------------------------------------------------
* GT 1 or 2 -> changed, 0 -> unchanged, 255 -> ignored (never scored). Prediction ``> 127`` -> changed.
* The prediction is resized to the GT size by nearest neighbour (:func:`resize_nearest`, pixel-centre aligned); a
  prediction of another aspect ratio (e.g. transposed) is refused unless ``allow_aspect_change`` (``--resize``).
* Ground truth must be for the predicted views: ``<pair>/before`` is refused, and so is a capture other than the one
  report.json records, or one with no evaluation view in common with the predictions.
* IoU, F1, precision and recall of the changed class are computed per image and averaged over the scene's images;
  scenes are averaged with equal weight (:func:`aggregate_scenes`).
* A missing prediction is scored as an empty mask and listed by name (MV3DCD/OSCD silently skip it).
* Images where GT and prediction are both empty are reported under three conventions (:data:`CONVENTIONS`):
  ``"zero"`` (scored 0, torchmetrics ``zero_division=0`` as in the MV3DCD/OSCD code: the *headline*, comparable with
  the published tables), ``"one"`` (scored 1) and ``"excluded"`` (left out of the mean).
* A pooled variant (one confusion matrix over all images of a scene, as 3DGS-CD does) is reported and labelled as
  not comparable with the per-image numbers.
* Classification (paper Sec. "Multi-class Change Classification Results", table 4): over pixels changed in both the GT
  and the predicted class mask, pooled over the scene's images: balanced accuracy (mean recall of the GT classes
  present; both classes on PASLCD) and per-class precision / recall.
* False positive rate (paper table 5) of a no-change pair: percent of scored (non-ignore) pixels predicted changed,
  binary and per class (geometric, appearance), pooled over the scene's images.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from plenoci_ns.data.scene_pair import (
    APPEARANCE,
    GEOMETRIC,
    IGNORE,
    ScenePair,
    ScenePairError,
    load_transforms,
    read_change_mask,
    split_of,
)

#: Prediction masks are binarised as ``value > THRESHOLD`` (field.md: "binarised at 127").
THRESHOLD = 127
#: How images where GT and prediction are both empty are scored: 0 (MV3DCD/OSCD), 1, or left out of the mean.
CONVENTIONS = ("zero", "one", "excluded")
#: The convention of the headline numbers (comparable with field.md's table).
HEADLINE_CONVENTION = "zero"
#: Nearest-neighbour sampling conventions of :func:`resize_nearest`.
RESIZE_MODES = ("centre", "floor")
_METRICS = ("iou", "f1", "precision", "recall")

PROTOCOL = {
    "binarisation": "ground truth: 1 (geometric) or 2 (appearance) -> changed, 0 -> unchanged, 255 -> ignored "
    "(never scored); prediction masks/binary: value > 127 -> changed",
    "resize": "prediction resized to the ground-truth size by nearest neighbour at pixel centres "
    "(source index = floor((i + 0.5) * source_size / target_size))",
    "per_image": "IoU, F1, precision and recall of the changed class per image, averaged over the scene's evaluation "
    "images; multi-scene numbers average scenes with equal weight",
    "headline_convention": "zero: images where ground truth and prediction are both empty score 0 (torchmetrics "
    "zero_division=0, as the MV3DCD/OSCD code does), so the headline is comparable with the published tables",
    "other_conventions": "one: such images score 1; excluded: they are left out of the mean",
    "missing_predictions": "scored as empty masks and listed by name (MV3DCD/OSCD skip them silently)",
    "pooled": "3DGS-CD style: one confusion matrix over all images of a scene; NOT comparable with the per-image "
    "protocol",
    "classification": "pixels changed in both the ground truth and the predicted class mask (masks/classes), pooled "
    "over the scene's images; balanced accuracy = mean recall of the ground-truth classes present (geometric, "
    "appearance); undefined precision/recall (no pixel of that class) is null and left out of scene means",
    "false_positive_rate": "no-change pairs only: percent of scored (non-ignore) pixels predicted changed, pooled "
    "over the scene's images; binary (masks/binary), geometric and appearance (masks/classes)",
}


class EvalError(ValueError):
    """Bad evaluation input. The message names the offending file or folder and says how to fix it."""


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


# --------------------------------------------------------------------------------------------------------------
# Reading the folders
# --------------------------------------------------------------------------------------------------------------


def _imread(path: Path) -> np.ndarray:
    import cv2

    m = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if m is None:
        raise EvalError(f"{path}: cannot be read as an image; prediction masks are single-channel uint8 PNGs")
    if m.ndim == 3:
        if m.shape[2] == 4:
            m = m[..., :3]
        if not all(np.array_equal(m[..., 0], m[..., k]) for k in range(1, m.shape[2])):
            raise EvalError(f"{path}: a colour image ({m.shape}); masks must be single-channel uint8 (grey)")
        m = m[..., 0]
    if m.dtype != np.uint8:
        raise EvalError(f"{path}: dtype {m.dtype}; masks must be uint8 (binary 0/255, classes 0/1/2)")
    return m


def read_binary_prediction(path: Path, threshold: int = THRESHOLD) -> np.ndarray:
    """A 0/255 prediction mask ``[H, W]`` -> bool (``> threshold``). A 0/1 mask is refused (it would read as empty)."""
    m = _imread(path)
    if m.max(initial=0) == 1:
        raise EvalError(
            f"{path}: values are only 0/1; binary masks are 0/255 (> {threshold} = changed). Rewrite it with "
            "255 for changed pixels (e.g. mask * 255), or it would score as an empty mask"
        )
    return m > threshold


def read_class_prediction(path: Path) -> np.ndarray:
    """A class mask ``[H, W]`` uint8 with values in {0 unchanged, 1 geometric, 2 appearance}."""
    m = _imread(path)
    bad = np.setdiff1d(np.unique(m), [0, GEOMETRIC, APPEARANCE])
    if bad.size:
        raise EvalError(
            f"{path}: class mask has values {bad[:8].tolist()}; masks/classes/ holds 0 unchanged, 1 geometric, "
            "2 appearance (0/255 masks belong in masks/binary, masks/geometric, masks/appearance)"
        )
    return m


@dataclass
class _GtSource:
    stems: list[str]
    stems_source: str
    paths: dict[str, Path | None]  # None: no GT file (no-change pair): all-zero GT of size[stem]
    size_of: dict[str, tuple[int, int]]  # (H, W) for stems without a GT file
    name: str
    change_dir: Path
    unused_gt_files: list[str]


def _image_hw(after_dir: Path, meta: Mapping[str, Any], stem: str) -> tuple[int, int]:
    """Size (H, W) of an after/ view from its image file, else from transforms.json's w/h."""
    import cv2

    for fr in meta["frames"]:
        if Path(fr["file_path"]).stem == stem:
            p = after_dir / fr["file_path"]
            if p.is_file():
                im = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
                if im is not None:
                    return int(im.shape[0]), int(im.shape[1])
            w, h = fr.get("w", meta.get("w")), fr.get("h", meta.get("h"))
            return int(h), int(w)
    raise EvalError(f"{after_dir / 'transforms.json'}: no frame with stem {stem!r}")


def _resolve_gt(gt: Path) -> _GtSource:
    gt = Path(gt)
    # Accept <pair>, <pair>/after or <pair>/after/change (the documented form).
    if (gt / "after").is_dir():
        after_dir, change_dir = gt / "after", gt / "after" / "change"
    elif (gt / "transforms.json").is_file():
        after_dir, change_dir = gt, gt / "change"
    else:
        after_dir, change_dir = gt.parent, gt
    if after_dir.name == "before":
        raise EvalError(
            f"--gt {gt}: that is the pair's before capture, which has no ground truth; pass --gt "
            f"{after_dir.parent / 'after' / 'change'} (change masks live in <pair>/after/change)"
        )
    tf = after_dir / "transforms.json"
    have_gt_dir = change_dir.is_dir()
    if not have_gt_dir and not tf.is_file():
        raise EvalError(
            f"ground truth {change_dir} not found, and no {tf} either. Pass --gt <pair>/after/change (a folder of "
            "<stem>.png masks: 0 unchanged, 1 geometric, 2 appearance, 255 ignore); a no-change pair without "
            "change/ needs <pair>/after/transforms.json so that its evaluation views are known"
        )
    gt_files = sorted(p.stem for p in change_dir.glob("*.png")) if have_gt_dir else []
    pair = ScenePair(after_dir.parent) if (after_dir.name == "after" and tf.is_file()) else None
    standard_change_dir = pair is not None and change_dir.resolve() == (pair.after / "change").resolve()
    meta = None
    if tf.is_file():
        try:
            meta = pair.transforms("after") if pair is not None else load_transforms(tf)
        except ScenePairError as e:
            raise EvalError(str(e)) from e
    name = after_dir.parent.name if after_dir.name == "after" else after_dir.name
    if pair is not None:
        try:
            name = pair.info().get("name", name)
        except ScenePairError:
            pass

    def gt_path(stem: str) -> Path:
        if pair is not None and standard_change_dir:
            return pair.change_mask_path(stem)
        return change_dir / f"{stem}.png"

    if meta is not None and "test_filenames" in meta:
        stems = pair.eval_stems() if pair is not None else [Path(t).stem for t in split_of(meta, after_dir)[1]]
        source = f"test_filenames of {tf}"
    elif gt_files:
        stems, source = gt_files, f"ground-truth files in {change_dir}"
    elif meta is not None:
        stems = pair.eval_stems() if pair is not None else [Path(t).stem for t in split_of(meta, after_dir)[1]]
        source = f"default split of {tf} (every 5th view, starting with the 5th; no <stem>.png in {change_dir})"
    else:
        raise EvalError(f"{change_dir}: no <stem>.png ground-truth masks in it; pass the pair's after/change folder")
    if not stems:
        raise EvalError(f"no evaluation views ({source}); list them in test_filenames of {tf} or add change/<stem>.png")

    paths: dict[str, Path | None] = {}
    size_of: dict[str, tuple[int, int]] = {}
    missing = [s for s in stems if not gt_path(s).is_file()]
    if missing and (gt_files or any(gt_path(s).is_file() for s in stems)):
        raise EvalError(
            f"ground truth missing for {len(missing)} evaluation view(s) of {source}: "
            f"{[str(gt_path(s)) for s in missing[:5]]}; write those masks (all 0 where nothing changed) or remove the "
            "views from test_filenames"
        )
    for s in stems:
        if s in missing:  # no GT anywhere: a no-change pair; all-zero GT at the view's image size
            paths[s] = None
            size_of[s] = _image_hw(after_dir, meta, s)  # type: ignore[arg-type]
        else:
            paths[s] = gt_path(s)
    unused = sorted(set(gt_files) - set(stems))
    return _GtSource(stems, source, paths, size_of, str(name), change_dir, unused)


def _read_report(pred: Path) -> dict:
    p = pred / "report.json"
    if not p.is_file():
        return {}
    try:
        rep = json.loads(p.read_text())
    except json.JSONDecodeError as e:
        raise EvalError(f"{p}: not valid JSON ({e}); re-run ns-plenoci-diff or fix the file") from e
    if not isinstance(rep, dict):
        raise EvalError(f"{p}: top level must be a JSON object")
    return rep


def _check_pred_dir(pred: Path) -> Path:
    pred = Path(pred)
    if not pred.is_dir():
        raise EvalError(
            f"prediction folder {pred} not found; pass the --output folder of ns-plenoci-diff "
            "(it holds masks/binary/<stem>.png and report.json)"
        )
    if not (pred / "masks" / "binary").is_dir():
        hint = ""
        if pred.name == "binary" and pred.parent.name == "masks":
            hint = f" (you passed masks/binary itself: use --pred {pred.parent.parent})"
        elif pred.name == "masks":
            hint = f" (you passed masks/ itself: use --pred {pred.parent})"
        raise EvalError(
            f"{pred / 'masks' / 'binary'} not found: --pred must be the folder given to ns-plenoci-diff --output, "
            f"which contains masks/binary/<stem>.png{hint}"
        )
    return pred


# --------------------------------------------------------------------------------------------------------------
# One scene
# --------------------------------------------------------------------------------------------------------------


def _pct(a: int, b: int) -> float | None:
    return 100.0 * a / b if b else None


def _aspect_differs(a: tuple[int, int], b: tuple[int, int], tol: float = 0.01) -> bool:
    """Whether two (H, W) sizes have aspect ratios more than ``tol`` (relative) apart (a transposed mask included)."""
    ra, rb = a[1] / max(a[0], 1), b[1] / max(b[0], 1)
    return abs(ra - rb) > tol * rb


def check_views_match(pred: Path, report: Mapping[str, Any], src: "_GtSource") -> None:
    """Refuse ground truth that is not for the predicted views: another capture than the one ns-plenoci-diff
    recorded, or no evaluation view in common."""
    caps = report.get("captures")
    if isinstance(caps, list) and len(caps) == 2 and caps[1] and Path(caps[1]).is_dir():
        after_dir = src.change_dir.parent
        if after_dir.resolve() != Path(caps[1]).resolve():
            raise EvalError(
                f"--gt {src.change_dir}: {pred / 'report.json'} says the predictions are views of {caps[1]}, not of "
                f"{after_dir}; pass --gt {Path(caps[1]) / 'change'}"
            )
    predicted = set(report.get("evaluation_views") or []) or {p.stem for p in (pred / "masks" / "binary").glob("*.png")}
    if predicted and not predicted & set(src.stems):
        raise EvalError(
            f"--gt {src.change_dir}: none of its {len(src.stems)} evaluation views ({src.stems[:4]}...) is among the "
            f"{len(predicted)} predicted views in {pred / 'masks' / 'binary'} ({sorted(predicted)[:4]}...): the ground "
            "truth is for another capture"
        )


def evaluate_scene(pred: str | os.PathLike, gt: str | os.PathLike, threshold: int = THRESHOLD,
                   name: str | None = None, resize: str = "centre", allow_aspect_change: bool = False
                   ) -> dict[str, Any]:
    """Score one prediction folder against one ground-truth folder; returns a JSON-ready dict.

    ``pred``: the ``ns-plenoci-diff --output`` folder. ``gt``: ``<pair>/after/change`` (``<pair>`` or
    ``<pair>/after`` are accepted too). Keys: ``name``, ``kind`` ("change" or "no-change"), ``images`` (per-image
    rows), ``missing_predictions``, ``empty_vs_empty``, ``binary`` (``headline``, ``conventions``, ``pooled``;
    None for a no-change pair), ``classification``, ``false_positive_rate`` (no-change pairs), ``resolution``,
    ``prediction_report`` (report.json as written), ``warnings``.
    """
    pred = _check_pred_dir(Path(pred))
    src = _resolve_gt(Path(gt))
    report = _read_report(pred)
    check_views_match(pred, report, src)
    warnings: list[str] = []
    bdir, cdir = pred / "masks" / "binary", pred / "masks" / "classes"
    gdir, adir = pred / "masks" / "geometric", pred / "masks" / "appearance"
    class_source = ("masks/classes" if cdir.is_dir() else
                    "masks/geometric + masks/appearance" if (gdir.is_dir() and adir.is_dir()) else None)

    rows: list[dict[str, Any]] = []
    counts: dict[str, Counts] = {}
    missing: list[str] = []
    missing_classes: list[str] = []
    pred_sizes: list[tuple[int, int]] = []
    gt_sizes: list[tuple[int, int]] = []
    conf = np.zeros((2, 2), dtype=np.int64)
    gt_changed_total = 0
    disagree = 0
    both_geo_app = 0
    fpr_px = {"scored": 0, "binary": 0, "geo": 0, "app": 0}
    any_gt_change = False

    for stem in src.stems:
        p = src.paths[stem]
        if p is None:
            gtm = np.zeros(src.size_of[stem], dtype=np.uint8)
        else:
            try:
                gtm = read_change_mask(p)
            except ScenePairError as e:
                raise EvalError(str(e)) from e
        hw = gtm.shape
        gt_sizes.append((hw[1], hw[0]))
        bp = bdir / f"{stem}.png"
        if bp.is_file():
            pb_raw = read_binary_prediction(bp, threshold)
            if _aspect_differs(pb_raw.shape, hw) and not allow_aspect_change:
                raise EvalError(
                    f"{bp}: {pb_raw.shape[1]}x{pb_raw.shape[0]} but its ground truth {src.paths[stem] or stem} is "
                    f"{hw[1]}x{hw[0]}: another aspect ratio (transposed, cropped or another camera?). Re-run "
                    "ns-plenoci-diff for these views, or pass --resize to stretch the predictions anyway"
                )
            pred_sizes.append((pb_raw.shape[1], pb_raw.shape[0]))
            pb = resize_nearest(pb_raw, hw, resize)
        else:
            missing.append(stem)
            pb = np.zeros(hw, dtype=bool)
        # predicted classes at the GT size (0/1/2), or None
        pc = None
        if class_source == "masks/classes":
            cp = cdir / f"{stem}.png"
            if cp.is_file():
                pc = resize_nearest(read_class_prediction(cp), hw, resize)
        elif class_source is not None:
            gp, ap = gdir / f"{stem}.png", adir / f"{stem}.png"
            if gp.is_file() and ap.is_file():
                g = resize_nearest(read_binary_prediction(gp, threshold), hw, resize)
                a = resize_nearest(read_binary_prediction(ap, threshold), hw, resize)
                both_geo_app += int(np.count_nonzero(g & a))
                pc = np.where(g, GEOMETRIC, np.where(a, APPEARANCE, 0)).astype(np.uint8)
        if class_source is not None and pc is None and stem not in missing:
            missing_classes.append(stem)
        if pc is None and stem in missing:
            pc = np.zeros(hw, dtype=np.uint8)

        c = binary_counts(gtm, pb)
        counts[stem] = c
        scored = gtm != IGNORE
        gchanged = (gtm == GEOMETRIC) | (gtm == APPEARANCE)
        any_gt_change |= bool(gchanged.any())
        gt_changed_total += int(np.count_nonzero(gchanged))
        row: dict[str, Any] = {
            "stem": stem, "missing_prediction": stem in missing, "scored_px": c.scored,
            "gt_changed_px": c.tp + c.fn, "pred_changed_px": c.tp + c.fp, "tp": c.tp, "fp": c.fp, "fn": c.fn,
            "both_empty": c.both_empty,
        }
        if c.scored:
            row.update(image_metrics(c, HEADLINE_CONVENTION))  # type: ignore[arg-type]
        else:  # all-ignore GT: left out of every mean
            row.update({k: None for k in _METRICS})
        if pc is not None:
            conf += classification_confusion(gtm, pc)
            disagree += int(np.count_nonzero(((pc > 0) != pb) & scored))
            row["pred_geo_px"] = int(np.count_nonzero((pc == GEOMETRIC) & scored))
            row["pred_app_px"] = int(np.count_nonzero((pc == APPEARANCE) & scored))
        fpr_px["scored"] += c.scored
        fpr_px["binary"] += c.tp + c.fp
        if pc is not None:
            fpr_px["geo"] += row["pred_geo_px"]
            fpr_px["app"] += row["pred_app_px"]
        rows.append(row)

    no_scored = [r["stem"] for r in rows if r["scored_px"] == 0]
    if no_scored:
        warnings.append(f"{len(no_scored)} image(s) are all-ignore (GT 255) and are left out of every mean: {no_scored}")
    scored_stems = [s for s in src.stems if counts[s].scored > 0]
    kind = "change" if any_gt_change else "no-change"
    empty_both = [s for s in scored_stems if counts[s].both_empty]
    if missing:
        warnings.append(f"{len(missing)} prediction(s) missing in {bdir}, scored as empty masks: {missing}")
    if missing_classes:
        warnings.append(f"{len(missing_classes)} class mask(s) missing ({class_source}); those images are left out "
                        f"of classification and per-class false positive rates: {missing_classes}")
    if both_geo_app:
        warnings.append(f"{both_geo_app} pixel(s) are set in both masks/geometric and masks/appearance; counted as geometric")
    if disagree:
        warnings.append(f"{disagree} scored pixel(s) where masks/binary and the class masks disagree on changed/unchanged")

    binary = None
    if kind == "change":
        conventions = {cv: mean_metrics(image_metrics(counts[s], cv) for s in scored_stems) for cv in CONVENTIONS}
        head = dict(conventions[HEADLINE_CONVENTION])
        binary = {
            "headline": {
                "mIoU": head["iou"], "F1": head["f1"], "precision": head["precision"], "recall": head["recall"],
                "num_images": head["num_images"], "convention": HEADLINE_CONVENTION,
                "note": "per-image mean; images with empty GT and empty prediction score 0 (MV3DCD/OSCD, torchmetrics "
                        "zero_division=0): comparable with field.md's table",
            },
            "conventions": conventions,
            "pooled": pooled_metrics(counts[s] for s in scored_stems),
        }

    classification: dict[str, Any] | None = None
    if class_source is None:
        classification = {"available": False, "reason": f"no masks/classes (or masks/geometric + masks/appearance) in {pred / 'masks'}"}
    elif kind == "change":
        classification = {"available": True, "source": class_source, **classification_metrics(conf),
                          "gt_changed_px": gt_changed_total,
                          "coverage": (int(conf.sum()) / gt_changed_total) if gt_changed_total else None,
                          "note": "pixels changed in both GT and predicted class mask, pooled over the scene's images; "
                                  "coverage = their fraction of GT-changed pixels"}
    fpr = None
    if kind == "no-change":
        have_cls = class_source is not None and not missing_classes
        fpr = {
            "binary_pct": _pct(fpr_px["binary"], fpr_px["scored"]),
            "geo_pct": _pct(fpr_px["geo"], fpr_px["scored"]) if have_cls else None,
            "app_pct": _pct(fpr_px["app"], fpr_px["scored"]) if have_cls else None,
            "scored_px": fpr_px["scored"], "pred_changed_px": fpr_px["binary"],
            "pred_geo_px": fpr_px["geo"] if have_cls else None, "pred_app_px": fpr_px["app"] if have_cls else None,
            "note": "percent of scored pixels predicted changed, pooled over the scene's images (paper table 5)",
        }

    odd = sorted({f"{w}x{h}" for (w, h) in pred_sizes for (gw, gh) in gt_sizes
                  if _aspect_differs((h, w), (gh, gw))})
    if odd:
        warnings.append(f"--resize: predictions of another aspect ratio ({odd}) were stretched to the ground truth's "
                        f"{sorted({f'{w}x{h}' for w, h in gt_sizes})}")
    rep_res = report.get("resolution")
    file_res = [list(r) for r in sorted(set(pred_sizes))]
    if rep_res is not None and file_res and file_res != [list(rep_res)]:
        warnings.append(f"report.json resolution {rep_res} differs from the mask files' {file_res}")
    resolution = {
        "masks_produced_at": list(rep_res) if rep_res is not None else (file_res[0] if len(file_res) == 1 else file_res),
        "source": "report.json" if rep_res is not None else ("mask files" if file_res else "unknown (no mask files)"),
        "mask_files_wh": file_res,
        "ground_truth_wh": [list(r) for r in sorted(set(gt_sizes))],
    }
    keep = ("method", "thresholds", "thresholds_source", "feature_backend", "mask_source", "oracle", "resolution")
    if report.get("oracle"):
        warnings.append("report.json says ORACLE instance masks were used (an oracle study, not a method result)")
    return {
        "name": name or src.name,
        "pred": str(pred),
        "gt": str(src.change_dir),
        "kind": kind,
        "stems_source": src.stems_source,
        "num_images": len(src.stems),
        "missing_predictions": missing,
        "empty_vs_empty": empty_both,
        "no_scored_pixels": no_scored,
        "unused_gt_files": src.unused_gt_files,
        "extra_predictions": sorted({p.stem for p in bdir.glob("*.png")} - set(src.stems)),
        "binary": binary,
        "classification": classification,
        "false_positive_rate": fpr,
        "resolution": resolution,
        **{k: report.get(k) for k in keep if k != "resolution"},
        "prediction_report": report if report else None,
        "images": rows,
        "warnings": warnings,
    }


# --------------------------------------------------------------------------------------------------------------
# Several scenes
# --------------------------------------------------------------------------------------------------------------


def _mean_defined(vals: Iterable[float | None]) -> tuple[float | None, int]:
    v = [x for x in vals if x is not None and not (isinstance(x, float) and math.isnan(x))]
    return (float(np.mean(v)) if v else None), len(v)


def aggregate_scenes(scenes: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Equal-weight mean over scenes: binary metrics over change scenes (each convention, and the pooled variant
    separately), classification over scenes where each metric is defined, false positive rates over no-change
    scenes. Each entry records how many scenes it averages."""
    change = [s for s in scenes if s["kind"] == "change"]
    nochange = [s for s in scenes if s["kind"] == "no-change"]
    out: dict[str, Any] = {"num_scenes": len(scenes), "change_scenes": [s["name"] for s in change],
                           "no_change_scenes": [s["name"] for s in nochange], "weighting": "equal weight per scene"}
    if change:
        b: dict[str, Any] = {"conventions": {}}
        for cv in CONVENTIONS:
            b["conventions"][cv] = {}
            for k in _METRICS:
                b["conventions"][cv][k], n = _mean_defined(s["binary"]["conventions"][cv][k] for s in change)
                b["conventions"][cv]["num_scenes"] = n
        h = b["conventions"][HEADLINE_CONVENTION]
        b["headline"] = {"mIoU": h["iou"], "F1": h["f1"], "precision": h["precision"], "recall": h["recall"],
                         "num_scenes": len(change), "convention": HEADLINE_CONVENTION,
                         "note": "mean over scenes of per-image means, empty-vs-empty scored 0 (MV3DCD/OSCD)"}
        b["pooled_scene_mean"] = {k: _mean_defined(s["binary"]["pooled"][k] for s in change)[0] for k in _METRICS}
        b["pooled_scene_mean"]["note"] = "mean over scenes of 3DGS-CD style pooled scores; not comparable"
        out["binary"] = b
        cls = [s["classification"] for s in change if s["classification"] and s["classification"].get("available")]
        if cls:
            c: dict[str, Any] = {}
            for k in ("balanced_accuracy", "geo_precision", "geo_recall", "app_precision", "app_recall"):
                v, n = _mean_defined(x[k] for x in cls)
                c[k] = v
                c[f"{k}_num_scenes"] = n
            out["classification"] = c
    if nochange:
        f: dict[str, Any] = {}
        for k in ("binary_pct", "geo_pct", "app_pct"):
            f[k], f[f"{k}_num_scenes"] = _mean_defined(s["false_positive_rate"][k] for s in nochange)
        out["false_positive_rate"] = f
    return out


def evaluate(pairs: Sequence[tuple[str | os.PathLike, str | os.PathLike]], threshold: int = THRESHOLD,
             resize: str = "centre", allow_aspect_change: bool = False) -> dict[str, Any]:
    """Score several (pred, gt) scenes: ``{"protocol", "scenes", "aggregate"}`` (aggregate only for 2+ scenes).
    Scene names are made unique by appending ``#2``, ``#3``..."""
    if not pairs:
        raise EvalError("nothing to evaluate: give --pred <diff output> --gt <pair>/after/change, or --pairs PRED:GT ...")
    if resize not in RESIZE_MODES:
        raise EvalError(f"resize must be one of {RESIZE_MODES}, got {resize!r}")
    scenes = [evaluate_scene(p, g, threshold, resize=resize, allow_aspect_change=allow_aspect_change)
              for p, g in pairs]
    seen: dict[str, int] = {}
    for s in scenes:
        n = seen.get(s["name"], 0) + 1
        seen[s["name"]] = n
        if n > 1:
            s["name"] = f"{s['name']}#{n}"
    protocol = dict(PROTOCOL, threshold=threshold, resize_mode=resize)
    if resize != "centre":
        protocol["resize"] = "prediction resized to the ground-truth size by nearest neighbour, source index = " \
                             "floor(i * source_size / target_size) (OpenCV INTER_NEAREST)"
    out: dict[str, Any] = {"protocol": protocol, "scenes": scenes}
    if len(scenes) > 1:
        out["aggregate"] = aggregate_scenes(scenes)
    return out
