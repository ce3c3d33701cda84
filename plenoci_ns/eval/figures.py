"""Pictures of an evaluation (``ns-plenoci-eval``): a montage per scene (after image | prediction | ground truth,
one row per evaluation view), a per-view IoU plot, the class confusion, and ``eval.md`` linking them with the
headline numbers.

Class panels use the hatching of :mod:`plenoci_ns.change.overlay` (geometric ``/``, appearance ``\\``), ignored
ground-truth pixels are mid grey.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any, Dict, List, Mapping, Optional, Sequence

import cv2
import numpy as np
from matplotlib.figure import Figure  # no pyplot: no display backend, no global state

from ..change.overlay import class_panel, legend
from ..data.scene_pair import read_change_mask

PANEL_MIN_WIDTH = 240


def _after_image(after_dir: Path, stem: str) -> Optional[np.ndarray]:
    tf = after_dir / "transforms.json"
    if tf.is_file():
        for fr in json.loads(tf.read_text()).get("frames", []):
            if Path(fr["file_path"]).stem == stem:
                im = cv2.imread(str(after_dir / fr["file_path"]), cv2.IMREAD_COLOR)
                return None if im is None else im[..., ::-1]
    return None


def _label(img: np.ndarray, text: str) -> np.ndarray:
    band = np.full((22, img.shape[1], 3), 255, np.uint8)
    cv2.putText(band, text, (4, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    return np.concatenate([band, img], 0)


def montage(scene: Mapping[str, Any], max_views: int = 12) -> np.ndarray:
    """RGB montage [H, W, 3] of up to ``max_views`` views of one scored scene (``evaluate_scene``'s result)."""
    pred, gt_dir = Path(scene["pred"]), Path(scene["gt"])
    after_dir = gt_dir.parent
    rows: List[np.ndarray] = []
    for r in scene["images"][:max_views]:
        stem = r["stem"]
        gp = gt_dir / f"{stem}.png"
        gt = read_change_mask(gp) if gp.is_file() else None
        cp = pred / "masks" / "classes" / f"{stem}.png"
        pc = cv2.imread(str(cp), cv2.IMREAD_UNCHANGED) if cp.is_file() else None
        photo = _after_image(after_dir, stem)
        hw = gt.shape if gt is not None else (photo.shape[:2] if photo is not None else pc.shape[:2])
        k = max(1, -(-PANEL_MIN_WIDTH // hw[1]))
        big = (hw[0] * k, hw[1] * k)
        blank = np.full(big + (3,), 90, np.uint8)
        a = cv2.resize(photo, big[::-1], interpolation=cv2.INTER_NEAREST) if photo is not None else blank
        p = class_panel(pc, big) if pc is not None else blank
        g = class_panel(gt, big) if gt is not None else class_panel(np.zeros(hw, np.uint8), big)
        iou = r.get("iou")
        panels = [_label(a, f"{stem}: after"),
                  _label(p, "prediction" + (f" (IoU {iou:.3f})" if iou is not None else "") +
                         (" MISSING" if r.get("missing_prediction") else "")),
                  _label(g, "ground truth" if gt is not None else "ground truth (no change)")]
        sep = np.full((panels[0].shape[0], 4, 3), 255, np.uint8)
        rows.append(np.concatenate([panels[0], sep, panels[1], sep, panels[2]], 1))
    width = max(r.shape[1] for r in rows)
    rows = [np.pad(r, ((0, 4), (0, width - r.shape[1]), (0, 0)), constant_values=255) for r in rows]
    return np.concatenate(rows + [legend(width, note="grey: ignored in the ground truth (255)")], 0)


def _slug(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name) or "scene"


def plot_per_view_iou(scene: Mapping[str, Any], path: Path) -> None:
    rows = scene["images"]
    stems = [r["stem"] for r in rows]
    fig = Figure(figsize=(max(4.0, 0.35 * len(stems) + 1.5), 3.0), dpi=120)
    ax = fig.subplots()
    if scene["kind"] == "change":
        vals = [r.get("iou") or 0.0 for r in rows]
        ax.bar(range(len(stems)), vals, color="#4c72b0")
        m = scene["binary"]["headline"]["mIoU"]
        ax.axhline(m, color="k", ls="--", lw=1, label=f"mIoU {m:.3f}")
        ax.set_ylim(0, 1)
        ax.set_ylabel("IoU (changed class)")
        ax.legend(loc="lower right", fontsize=8)
    else:
        vals = [100.0 * r["pred_changed_px"] / max(r["scored_px"], 1) for r in rows]
        ax.bar(range(len(stems)), vals, color="#c44e52")
        ax.set_ylabel("predicted changed (% of px)")
    ax.set_xticks(range(len(stems)), stems, rotation=90, fontsize=7)
    ax.set_title(f"{scene['name']}: per view", fontsize=9)
    fig.tight_layout()
    fig.savefig(path)


def plot_confusion(scene: Mapping[str, Any], path: Path) -> bool:
    c = scene.get("classification") or {}
    if not c.get("available") or "confusion" not in c:
        return False
    C = np.asarray(c["confusion"]["matrix"], dtype=float)
    fig = Figure(figsize=(3.4, 3.0), dpi=120)
    ax = fig.subplots()
    norm = C / np.maximum(C.sum(1, keepdims=True), 1)
    ax.imshow(norm, cmap="Blues", vmin=0, vmax=1)
    names = ["geometric", "appearance"]
    ax.set_xticks([0, 1], names)
    ax.set_yticks([0, 1], names)
    ax.set_xlabel("predicted")
    ax.set_ylabel("ground truth")
    for i in range(2):
        for j in range(2):
            ax.text(j, i, f"{int(C[i, j])}\n{norm[i, j]:.2f}", ha="center", va="center",
                    color="white" if norm[i, j] > 0.5 else "black", fontsize=8)
    ba = c.get("balanced_accuracy")
    ax.set_title("class confusion (px)" + (f", bal. acc. {ba:.3f}" if ba is not None else ""), fontsize=9)
    fig.tight_layout()
    fig.savefig(path)
    return True


def write_report(result: Mapping[str, Any], out_json: Path) -> Dict[str, Any]:
    """Figures into ``<out>_figures/<scene>/`` and ``<out>.md`` beside ``out_json``; returns the files written."""
    out_json = Path(out_json)
    fig_dir = out_json.with_name(out_json.stem + "_figures")
    fig_dir.mkdir(parents=True, exist_ok=True)
    md = [f"# ns-plenoci-eval report", "", f"JSON: `{out_json.name}`. Protocol: {result['protocol']['per_image']}.", ""]
    written: Dict[str, Any] = {"markdown": str(out_json.with_suffix(".md")), "scenes": {}}
    for s in result["scenes"]:
        d = fig_dir / _slug(s["name"])
        d.mkdir(parents=True, exist_ok=True)
        files = {"montage": d / "montage.png", "per_view": d / "per_view.png"}
        cv2.imwrite(str(files["montage"]), np.ascontiguousarray(montage(s)[..., ::-1]))
        plot_per_view_iou(s, files["per_view"])
        if plot_confusion(s, d / "confusion.png"):
            files["confusion"] = d / "confusion.png"
        rel = {k: v.relative_to(out_json.parent).as_posix() for k, v in files.items()}
        md += [f"## {s['name']} ({s['kind']} pair, {s['num_images']} views)", ""]
        if s["kind"] == "change":
            h = s["binary"]["headline"]
            c = s.get("classification") or {}
            md += [f"- mIoU {h['mIoU']:.3f}, F1 {h['F1']:.3f}, precision {h['precision']:.3f}, recall "
                   f"{h['recall']:.3f} (per-image mean, empty/empty scored 0)"]
            if c.get("available") and c.get("balanced_accuracy") is not None:
                md += [f"- classification: balanced accuracy {c['balanced_accuracy']:.3f}"]
        else:
            md += [f"- false positive rate {s['false_positive_rate']['binary_pct']:.4f} % of scored pixels"]
        md += [f"- {w}" for w in s["warnings"]]
        md += ["", f"![after | prediction | ground truth]({rel['montage']})", "",
               f"![per view]({rel['per_view']})" + (f" ![class confusion]({rel['confusion']})" if "confusion" in rel
                                                    else ""), ""]
        if len(s["images"]) > 12:
            md += [f"(montage: the first 12 of {len(s['images'])} views)", ""]
        written["scenes"][s["name"]] = {k: str(v) for k, v in files.items()}
    out_json.with_suffix(".md").write_text("\n".join(md) + "\n")
    return written


__all__: Sequence[str] = ["montage", "plot_per_view_iou", "plot_confusion", "write_report"]
