"""Pictures of change masks that read on any scene colour: hatching and outlines drawn in black and white around a
class colour, change ids, and a legend band (``ns-plenoci-diff`` overlays, ``ns-plenoci-eval`` montage).

Geometric change: solid outline and ``/`` hatching; appearance change: dashed outline and ``\\`` hatching. Every
stroke is a black, a class-coloured and a white pixel side by side, so it stays visible on dark, light and saturated
scenes alike (no tinting, which a red or blue object would mimic).
"""

from __future__ import annotations

import math
from typing import Dict, Optional, Sequence

import cv2
import numpy as np

GEOMETRIC, APPEARANCE = 1, 2
#: RGB class colours (chosen away from typical scene colours; the patterns, not the colours, carry the class)
CLASS_RGB = {GEOMETRIC: (255, 0, 255), APPEARANCE: (0, 230, 255)}
CLASS_NAMES = {GEOMETRIC: "geometric (moved / added / removed)", APPEARANCE: "appearance (new texture / colour)"}
#: overlays narrower than this are enlarged by an integer factor (nearest) so the legend and ids stay legible
MIN_WIDTH = 480
_PERIOD = 10


def enlargement(width: int, min_width: int = MIN_WIDTH) -> int:
    """Integer factor that brings ``width`` to at least ``min_width`` (1 when it already is)."""
    return max(1, math.ceil(min_width / max(int(width), 1)))


def _nearest(a: np.ndarray, hw: Sequence[int]) -> np.ndarray:
    if a.shape[:2] == tuple(hw):
        return a
    return cv2.resize(a, (int(hw[1]), int(hw[0])), interpolation=cv2.INTER_NEAREST)


def _stripes(h: int, w: int, sign: int) -> np.ndarray:
    """[h,w] phase 0.._PERIOD-1 of diagonal stripes: sign +1 -> '/', -1 -> '\\'."""
    yy, xx = np.mgrid[0:h, 0:w]
    return (xx + sign * yy) % _PERIOD


def _stroke(img: np.ndarray, phase: np.ndarray, region: np.ndarray, rgb) -> None:
    """Three-pixel stroke (black | colour | white) wherever ``phase`` is 0, 1, 2 inside ``region``."""
    img[region & (phase == 0)] = (0, 0, 0)
    img[region & (phase == 1)] = rgb
    img[region & (phase == 2)] = (255, 255, 255)


def draw_classes(img: np.ndarray, classes: np.ndarray) -> np.ndarray:
    """Hatching and outlines of ``classes [h,w]`` (0/1/2, nearest-resized to the image) on ``img [H,W,3]`` uint8
    RGB; returns a new image."""
    out = img.copy()
    H, W = out.shape[:2]
    cls = _nearest(np.asarray(classes, dtype=np.uint8), (H, W))
    for c, sign in ((GEOMETRIC, 1), (APPEARANCE, -1)):
        region = cls == c
        if not region.any():
            continue
        _stroke(out, _stripes(H, W, sign), region, CLASS_RGB[c])
        contours, _ = cv2.findContours(region.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        line = np.zeros((H, W), np.uint8)
        cv2.drawContours(line, contours, -1, 1, 3)
        core = np.zeros((H, W), np.uint8)
        cv2.drawContours(core, contours, -1, 1, 1)
        out[line > 0] = (0, 0, 0)
        core = core > 0
        if c == APPEARANCE:  # dashed: colour and white dashes along the black line
            yy, xx = np.mgrid[0:H, 0:W]
            dash = ((xx + yy) // 6) % 2 == 0
            out[core & dash] = CLASS_RGB[c]
            out[core & ~dash] = (255, 255, 255)
        else:
            out[core] = CLASS_RGB[c]
    return out


def _text(img: np.ndarray, s: str, org, scale: float) -> None:
    """White text with a black outline (readable on anything)."""
    th = max(1, int(round(2 * scale)))
    cv2.putText(img, s, org, cv2.FONT_HERSHEY_SIMPLEX, scale, (0, 0, 0), th + 2, cv2.LINE_AA)
    cv2.putText(img, s, org, cv2.FONT_HERSHEY_SIMPLEX, scale, (255, 255, 255), th, cv2.LINE_AA)


def draw_ids(img: np.ndarray, ids: np.ndarray) -> np.ndarray:
    """Label each change id (``ids [h,w]`` int, -1 none) as ``#k`` at the centre of its largest visible part."""
    out = img.copy()
    H, W = out.shape[:2]
    ids = _nearest(np.asarray(ids, dtype=np.int32), (H, W))
    scale = max(0.35, W / 1200)
    for k in sorted(int(v) for v in np.unique(ids) if v >= 0):
        n, lab, stats, cent = cv2.connectedComponentsWithStats((ids == k).astype(np.uint8))
        if n < 2:
            continue
        j = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
        s = f"#{k}"
        (tw, th), _ = cv2.getTextSize(s, cv2.FONT_HERSHEY_SIMPLEX, scale, 1)
        x = int(np.clip(cent[j][0] - tw / 2, 0, max(W - tw, 0)))
        y = int(np.clip(cent[j][1] + th / 2, th, H - 1))
        _text(out, s, (x, y), scale)
    return out


def legend(width: int, entries: Optional[Dict[int, str]] = None, note: Optional[str] = None) -> np.ndarray:
    """A white band [h, width, 3] explaining the class patterns (and ``note``, e.g. what ``#k`` means)."""
    entries = entries or CLASS_NAMES
    lines = [(c, f"{name}: {'solid' if c == GEOMETRIC else 'dashed'} outline, "
                 f"{'/' if c == GEOMETRIC else chr(92)} hatching") for c, name in entries.items()]
    if note:
        lines.append((0, note))
    sw = 28
    scale = 0.5
    longest = max(cv2.getTextSize(s, cv2.FONT_HERSHEY_SIMPLEX, 1.0, 1)[0][0] for _, s in lines)
    scale = min(scale, max(0.25, (width - sw - 16) / max(longest, 1)))
    row = int(math.ceil(26 * scale / 0.5))
    band = np.full((row * len(lines) + 8, width, 3), 255, np.uint8)
    for i, (c, s) in enumerate(lines):
        y0 = 4 + i * row
        if c:
            sw_img = draw_classes(np.full((row - 4, sw, 3), 128, np.uint8), np.full((row - 4, sw), c, np.uint8))
            band[y0 + 2:y0 + row - 2, 6:6 + sw] = sw_img
        cv2.putText(band, s, (sw + 12, y0 + int(row * 0.72)), cv2.FONT_HERSHEY_SIMPLEX, scale, (0, 0, 0), 1,
                    cv2.LINE_AA)
    return band


def overlay(image: np.ndarray, classes: np.ndarray, ids: Optional[np.ndarray] = None,
            min_width: int = MIN_WIDTH) -> np.ndarray:
    """Change overlay of one view: ``image [H,W,3]`` uint8 RGB (the capture's photo, at its resolution; enlarged by
    :func:`enlargement` when narrower than ``min_width``), class hatching/outlines, ids, and a legend band below."""
    k = enlargement(image.shape[1], min_width)
    img = np.repeat(np.repeat(image, k, 0), k, 1) if k > 1 else image.copy()
    img = draw_classes(img, classes)
    if ids is not None:
        img = draw_ids(img, ids)
    note = "#k: change id in changes.json and changed_gaussians.ply" if ids is not None else None
    return np.concatenate([img, legend(img.shape[1], note=note)], 0)


def class_panel(classes: np.ndarray, hw: Sequence[int], ignore: int = 255) -> np.ndarray:
    """A class map as a picture [H,W,3]: dark grey unchanged, hatched classes, mid grey for ``ignore`` pixels."""
    cls = _nearest(np.asarray(classes, dtype=np.uint8), hw)
    img = np.full((int(hw[0]), int(hw[1]), 3), 40, np.uint8)
    img[cls == ignore] = (150, 150, 150)
    return draw_classes(img, np.where(cls == ignore, 0, cls).astype(np.uint8))
