"""Per-image instance masks for the contrastive instance loss: where they come from, and their cache.

Sources (``InstanceMaskConfig.source``):

- ``sam``: automatic mask generation with transformers' SAM (``SamModel`` + ``pipeline("mask-generation")``) from a
  local model directory (``sam_model``) or the Hugging Face cache (``sam_model_id``, loaded with
  ``local_files_only=True``: nothing is downloaded). Overlapping masks are painted largest first, so smaller
  objects stay on top.
- ``folder``: precomputed masks, one PNG of integer ids per image named ``<image stem>.png`` (any segmenter).
  Without ``folder`` the frames' ``instance_path`` entries of the capture are used: those are synthetic ground
  truth, i.e. an **oracle**, and every output of such a run says so (log, checkpoint metadata).
- ``classical``: needs no weights. Where the frame has a depth map (``depth_file_path``, e.g. an RGB-D robot's or the
  synthetic data's) and the camera's intrinsics are known: a geometric segmentation (:func:`segment_geometric`:
  pixels connect across smooth or convex surface junctions, split at depth discontinuities and concave creases,
  so an object standing on a textured floor is one segment and the floor another, whatever its texture); by
  default (``classical_mode`` auto -> hybrid) its large surfaces are then split by colour
  (:func:`split_surfaces_by_colour`), so that a book or a plate lying on the floor, which has no depth step, gets
  its own segment. Without depth: Felzenszwalb's graph-based colour segmentation (which fragments textured
  surfaces). ``classical_mode`` chooses; the log and the checkpoint say which ran.
- ``auto``: ``sam`` when SAM weights are found, else ``classical``; the log and the checkpoint say which and why.

Computed masks are cached once per dataset beside it, in ``<capture>/instance_masks/<source>-<hash>/<stem>.png``
(uint16, value = id + 1, 0 = unlabelled) with a ``meta.json``; the hash covers the source's settings.
"""

from __future__ import annotations

import hashlib
import inspect
import json
import os
import threading
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, Callable, Dict, List, Literal, Optional, Sequence, Tuple

import cv2
import numpy as np
from PIL import Image

UNLABELLED = -1


class MaskSourceError(RuntimeError):
    """A mask source that cannot be used; the message names the file or model and the fix."""


@dataclass
class InstanceMaskConfig:
    """Where the per-image instance masks for the instance-feature loss come from."""

    source: Literal["auto", "sam", "folder", "classical"] = "auto"
    """'sam' (transformers SAM, local weights), 'folder' (precomputed id PNGs), 'classical' (graph-based
    segmentation, no weights) or 'auto' (sam if weights are found, else classical)."""
    folder: Optional[Path] = None
    """For source=folder: folder of <image stem>.png id maps (relative paths are relative to the capture). Unset:
    the frames' instance_path entries (synthetic ground truth: an oracle)."""
    folder_is_oracle: bool = False
    """For source=folder: mark the given folder as ground truth (an oracle run). instance_path is always an oracle."""
    folder_ignore_value: Optional[int] = None
    """For source=folder: id value that means 'unlabelled' (e.g. 0 or 255); None: every value is an instance."""
    sam_model: Optional[Path] = None
    """For sam/auto: local directory of a transformers SAM checkpoint (config.json + weights)."""
    sam_model_id: str = "facebook/sam-vit-base"
    """For sam/auto without sam_model: model id looked up in the Hugging Face cache only (never downloaded)."""
    sam_points_per_side: int = 32
    """SAM: prompt grid of points_per_side x points_per_side points over the image."""
    sam_points_per_batch: int = 64
    """SAM: prompt points per forward pass."""
    sam_pred_iou_thresh: float = 0.88
    """SAM: minimum predicted IoU of a kept mask."""
    sam_stability_score_thresh: float = 0.92
    """SAM: minimum stability score of a kept mask."""
    sam_crops_n_layers: int = 0
    """SAM: extra crop layers (0 = whole image only)."""
    sam_device: Optional[str] = None
    """SAM: torch device (default: cuda if available, else cpu)."""
    classical_scale: float = 100.0
    """classical: Felzenszwalb scale (larger = bigger segments), for the image resized to classical_max_side."""
    classical_sigma: float = 0.8
    """classical: Gaussian smoothing before segmentation."""
    classical_min_size_fraction: float = 0.002
    """classical: minimum segment size as a fraction of the image."""
    classical_depth_weight: float = 1.0
    """classical: weight of the normalised depth channel (when depth maps exist)."""
    classical_mode: Literal["auto", "geometric", "hybrid", "colour"] = "auto"
    """classical: 'geometric' (depth + surface convexity, needs depth maps and intrinsics), 'hybrid' (geometric, then
    large surfaces split by colour: objects with no depth step such as books or plates on a floor), 'colour'
    (Felzenszwalb on the image, plus depth as a fourth channel where present) or 'auto' (hybrid where every frame
    has a depth map, else colour; chosen on the benchmark's calib split, BENCHMARKS.md "hybrid instance masks")."""
    geometric_depth_jump: float = 1.0
    """geometric: neighbours whose distance off each other's tangent plane exceeds this many pixel footprints
    (depth / focal length) are split (a depth discontinuity; a flat object lying on the floor is about 2 high)."""
    geometric_keep_thin: float = 0.5
    """geometric (ours): a depth segment that the ``classical_boundary_px`` band would leave with fewer than this share
    of its pixels (a pole a few pixels wide) keeps them all; 0 = every segment loses its band. Depth edges are sharp,
    so the band's reason (blurred colour edges forming slivers) does not apply there; colour segments always lose it
    (in colour mode, keeping thin segments took the demo pair from mIoU 0.898 to 0.715). Default 0.5 since
    2026-12-24, with ``geometric_thin_px`` (candidate T, below); alone it had not gained (BENCHMARKS.md)."""
    geometric_thin_px: int = 3
    """geometric (ours): foreground structures at most this many pixels across (a pole, a cable, a chair leg), whose
    normals a depth map cannot give, are joined along their length by depth alone (`_thin_structure_pairs`), so that
    they form a segment instead of pixel fragments that ``min_mask_fraction`` erases; 0 = off (the masks before
    2026-12-24). Default 3 with ``geometric_keep_thin`` 0.5 (candidate T), chosen on calib by a rule written first
    (benchmarks/results_decision_rules_thin_s23_2026-12-24.md): calib_12..23 retrained 0.735 -> 0.817 mIoU (the
    retextured rod 0 -> 0.67), FPR 0, objects ok 79 -> 83 of 136; calib_04..11 0.870 -> 0.870 (BENCHMARKS.md,
    "Thin structures in the masks")."""
    geometric_thin_jump: float = 3.0
    """geometric_thin_px: neighbours of a thin structure are continuous when their depths differ by at most this many
    pixel footprints (depth / focal length)."""
    geometric_contact_chroma: float = 0.05
    """geometric, with the image (ours): two segments of the geometric stage (before the boundary band and the hybrid
    colour split) of at least ``min_mask_fraction`` and at most ``hybrid_piece_max_fraction`` of the image that touch
    (neighbours within ``geometric_contact_jump`` footprints) across a concave crease or a small step -- which stages
    1-2 keep apart, as they keep an object from the floor -- are joined when their mean chromaticities (rgb /
    (r+g+b)) differ by at most this: a pole and the disk base it stands on, one material under different shading.
    0 = off (the masks before 2026-12-24). Large segments (floors, walls) and fragments below ``min_mask_fraction``
    are never joined this way (`join_contacts`). Default 0.05 since 2026-12-24 (candidate KC, on top of creases of
    10 degrees; the value from calib contact statistics, twenty-fourth session): chosen on calib by a rule written
    first (benchmarks/results_decision_rules_contactKC_s27_2026-12-24.md; BENCHMARKS.md, "Poles joined to their
    bases, on top of K")."""
    geometric_contact_jump: float = 5.0
    """geometric_contact_chroma: the largest depth difference of two touching pixels, in pixel footprints (depth /
    focal length) per pixel of distance."""
    geometric_crease_deg: float = 10.0
    """geometric: neighbours whose normals differ by more than this are split unless the junction is convex. Default
    10 since 2026-12-24 (candidate K; 15 before): the normals are box-smoothed, so across a small step (a flat object,
    a box's bottom edge) they turn gradually and a chain of pairs each under 15 degrees leaked objects into the floor.
    Chosen on calib by a rule written first (benchmarks/results_decision_rules_crease_s26_2026-12-24.md; BENCHMARKS.md,
    "Creases of 10 degrees")."""
    geometric_convex_tolerance: float = 0.05
    """geometric: a junction counts as convex when (n_p - n_q) . (P - Q) / |P - Q| exceeds this."""
    geometric_normal_smoothing_px: int = 1
    """geometric: box-filter radius (pixels) applied to the depth-derived normals."""
    hybrid_surface_fraction: float = 0.05
    """hybrid: geometric segments larger than this fraction of the image (floors, walls, table tops) are split by
    colour."""
    hybrid_piece_max_fraction: float = 0.04
    """hybrid: a colour piece of such a surface becomes its own segment when it covers at most this fraction of the
    image (an object on the surface, not half of the floor) ..."""
    hybrid_depth_jump: float = 0.5
    """hybrid: ``geometric_depth_jump`` of its geometric stage (the colour split takes over where depth cannot)."""
    hybrid_colour_delta: float = 0.06
    """hybrid: ... and its mean colour differs from the surface's median colour by more than this (RGB in [0,1],
    Euclidean): texture pieces of the surface itself stay with it."""
    hybrid_colour_scale: float = 60.0
    """hybrid: Felzenszwalb scale of the colour pieces (image at its own resolution)."""
    classical_max_side: int = 512
    """classical: images are segmented at most this large (ids are resized back with nearest neighbour)."""
    classical_boundary_px: int = 1
    """classical, colour masks (no depth): pixels within this distance of a segment boundary are left unlabelled
    (blurred colour edges form thin spurious segments; those vanish entirely). Masks of frames with a depth map use
    ``geometric_boundary_px`` instead."""
    geometric_boundary_px: Optional[int] = 0
    """geometric and hybrid masks (frames with a depth map; ours, candidate B0H, the default since 2026-12-25): the
    band for the depth segmentation and its colour split; None = ``classical_boundary_px`` (1), the masks and cache of
    before. 0 (default): with the 1 px band the floor's pixels next to an object's edge are unlabelled, so the loss
    pulls the floor Gaussians rendering into that edge towards the object's feature alone, and they join its instance
    (the rods' floor ring; BENCHMARKS.md "Where the rods' floor ring comes from"). At 0, on four calib sets, objects
    ok 106 -> 118, 114 -> 120, 97 -> 110 and 106 -> 119, at mIoU +0.022, -0.008, -0.001 and +0.011; adopted by its
    second rule (benchmarks/results_decision_rules_band0h_second_s37_2026-12-25.md; BENCHMARKS.md "B0H adopted").
    Colour-only masks keep ``classical_boundary_px``: without a band there, a colour-only box scene's held-out
    instance ARI fell from >= 0.8 to 0.48 (candidate B0)."""
    min_mask_fraction: float = 0.001
    """Masks smaller than this fraction of the image are set to unlabelled (all sources)."""
    cache_dir: Optional[Path] = None
    """Where computed masks are cached; default <capture>/instance_masks."""
    recompute: bool = False
    """Ignore and overwrite cached masks."""


@dataclass
class MaskSet:
    """Masks for a list of images plus what produced them (goes into the checkpoint's metadata)."""

    masks: List[np.ndarray]
    source: str
    oracle: bool
    reason: str
    cache: Optional[str]
    details: Dict[str, Any] = field(default_factory=dict)

    def metadata(self) -> Dict[str, Any]:
        return {"source": self.source, "oracle": self.oracle, "reason": self.reason, "cache": self.cache,
                **self.details}


# ------------------------------------------------------------------------------------------- helpers
def _read_png_ids(path: Path) -> np.ndarray:
    if not path.is_file():
        raise MaskSourceError(f"{path}: instance mask not found (one <image stem>.png per training image)")
    m = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if m is None:
        raise MaskSourceError(f"{path}: cannot be read as an image; write masks as 8- or 16-bit PNGs of ids")
    if m.ndim == 3:
        if m.shape[2] >= 3 and not (np.array_equal(m[..., 0], m[..., 1]) and np.array_equal(m[..., 1], m[..., 2])):
            b, g, r = (m[..., i].astype(np.int64) for i in range(3))
            return (r << 16) | (g << 8) | b  # colour-coded ids: one id per colour
        m = m[..., 0]
    return m.astype(np.int64)


def _write_png_ids(path: Path, ids: np.ndarray) -> None:
    v = ids.astype(np.int64) + 1
    if v.max(initial=0) > 65535:
        raise MaskSourceError(f"{path}: more than 65534 instances in one image")
    # a temporary name of this process and thread alone: two trainings of one capture (benchmarks run several at
    # once) may fill the same cache, and with a shared name one renamed the other's file away (FileNotFoundError)
    tmp = path.with_name(f"{path.stem}.{os.getpid()}.{threading.get_ident()}.tmp.png")
    if not cv2.imwrite(str(tmp), v.astype(np.uint16)):
        raise MaskSourceError(f"{path}: cannot write (is the folder writable? set --pipeline.datamanager.masks."
                              "cache-dir to a writable folder)")
    os.replace(tmp, path)


def _resize_nearest(ids: np.ndarray, hw: Tuple[int, int]) -> np.ndarray:
    if ids.shape[:2] == tuple(hw):
        return ids
    return cv2.resize(ids.astype(np.float32), (hw[1], hw[0]), interpolation=cv2.INTER_NEAREST).astype(np.int64)


def relabel(ids: np.ndarray, min_fraction: float = 0.0, ignore_value: Optional[int] = None) -> np.ndarray:
    """Consecutive ids 0..K-1 (by first appearance in raster order), tiny masks and ``ignore_value`` -> -1."""
    ids = ids.astype(np.int64)
    out = np.full(ids.shape, UNLABELLED, dtype=np.int64)
    valid = ids >= 0
    if ignore_value is not None:
        valid &= ids != ignore_value
    if not valid.any():
        return out
    vals, first, inv, counts = np.unique(ids[valid], return_index=True, return_inverse=True, return_counts=True)
    keep = counts >= max(1, int(np.ceil(min_fraction * ids.size)))
    order = np.argsort(first)  # deterministic numbering
    rank = np.full(vals.size, -1, dtype=np.int64)
    k = 0
    for j in order:
        if keep[j]:
            rank[j] = k
            k += 1
    out[valid] = rank[inv]
    return out


def _code_fingerprint(source: str, classical_mode: Optional[str]) -> str:
    """A hash of the source code of the segmenter that writes a cache's masks (the classical segmentation's
    functions; SAM's wrapper), stored in the cache's meta.json: a cache written by other code -- an upgrade, a
    switch whose algorithm changed under the same settings -- is recomputed instead of silently reused. Any edit of
    those functions, comments included, invalidates the caches once."""
    if source == "sam":
        fns: list = [SamSegmenter, masks_to_ids, relabel]
    elif classical_mode in ("geometric", "hybrid"):
        fns = [segment_depth_frame, depth_band_px, segment_geometric, _thin_structure_pairs, join_contacts,
               split_surfaces_by_colour, erode_boundaries, relabel, _unit_rgb]
    else:
        fns = [segment_classical, erode_boundaries, relabel, _unit_rgb]
    return hashlib.sha1("".join(inspect.getsource(f) for f in fns).encode()).hexdigest()[:12]


def _hash(d: Dict[str, Any]) -> str:
    return hashlib.sha1(json.dumps(d, sort_keys=True, default=str).encode()).hexdigest()[:10]


# ------------------------------------------------------------------------------------------- segmenters
def _unit_rgb(image: np.ndarray) -> np.ndarray:
    """An image [H,W,C>=3] as float64 RGB [H,W,3] in [0,1]: integer images are divided by their dtype's maximum (255
    for uint8), float images are taken as [0,1] unless their maximum exceeds 1 (then as 0-255). The one conversion
    every classical segmenter uses."""
    if np.issubdtype(image.dtype, np.integer):
        return image[..., :3].astype(np.float64) / float(np.iinfo(image.dtype).max)
    img = image[..., :3].astype(np.float64)
    return img / 255.0 if img.max() > 1.0 else img


def segment_classical(image: np.ndarray, depth: Optional[np.ndarray], cfg: InstanceMaskConfig) -> np.ndarray:
    """Felzenszwalb graph-based segmentation of an RGB image [H,W,3] (uint8 or float in [0,1]), optional depth."""
    from skimage.segmentation import felzenszwalb  # deferred: slow import, only for this segmenter

    img = _unit_rgb(image)
    H, W = img.shape[:2]
    s = min(1.0, cfg.classical_max_side / max(H, W))
    hw = (max(1, round(H * s)), max(1, round(W * s)))
    if s < 1.0:
        img = cv2.resize(img, (hw[1], hw[0]), interpolation=cv2.INTER_AREA)
    chans = [img]
    if depth is not None:
        d = depth.astype(np.float64)
        d = cv2.resize(d, (hw[1], hw[0]), interpolation=cv2.INTER_NEAREST) if d.shape != hw else d
        ok = d > 0
        if ok.any():
            lo, hi = np.percentile(d[ok], 1), np.percentile(d[ok], 99)
            dn = np.clip((d - lo) / max(hi - lo, 1e-9), 0, 1) * cfg.classical_depth_weight
            chans.append(np.where(ok, dn, 0.0)[..., None])
    x = np.concatenate(chans, axis=-1)
    min_size = max(1, int(cfg.classical_min_size_fraction * hw[0] * hw[1]))
    seg = felzenszwalb(x, scale=cfg.classical_scale, sigma=cfg.classical_sigma, min_size=min_size, channel_axis=-1)
    seg = _resize_nearest(seg, (H, W))
    return erode_boundaries(seg, cfg.classical_boundary_px)


def segment_geometric(depth_m: np.ndarray, intrinsics: Tuple[float, float, float, float],
                      cfg: InstanceMaskConfig, image: Optional[np.ndarray] = None) -> np.ndarray:
    """Geometric segmentation of a z-depth map [H,W] (metres, 0 = no surface) with pinhole ``intrinsics``
    (fx, fy, cx, cy, at the map's resolution): ids [H,W], -1 where unlabelled.

    Two 4-neighbours P, Q (back-projected) are depth-continuous when each lies within ``geometric_depth_jump``
    pixel footprints of the other's tangent plane. Stage 1: smooth patches, the connected components of
    depth-continuous pairs whose normals differ by less than ``geometric_crease_deg``. Stage 2: two adjacent
    patches merge when most depth-continuous pairs on their common boundary are convex ((n_p - n_q) . (P - Q) > 0:
    the surface bends away, as across a box's edge); concave creases (an object's contact with the floor or a
    table) and depth jumps keep them apart (the convexity criterion of LCCP-style segmentation, on a depth map).
    Stage 3 (``geometric_contact_chroma`` > 0, with the ``image`` [H,W,3]): `join_contacts` on these segments, before
    the boundary band and before any colour split, so that a floor (one large segment here) can never be joined.
    """
    # deferred: scipy.sparse.csgraph is slow to import, only for this segmenter
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    z = depth_m.astype(np.float64)
    H, W = z.shape
    fx, fy, cx, cy = (float(v) for v in intrinsics)
    valid = np.isfinite(z) & (z > 0)
    u, v = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
    P = np.stack([(u - cx) / fx * z, (v - cy) / fy * z, z], axis=-1)
    # normals from one-sided differences, on each axis the side with the smaller depth change (so that a normal
    # never straddles a depth discontinuity), oriented to the camera
    Pz = np.where(valid[..., None], P, np.nan)

    def one_sided(axis):
        fwd = np.full_like(P, np.nan)
        bwd = np.full_like(P, np.nan)
        if axis == 1:
            fwd[:, :-1] = Pz[:, 1:] - Pz[:, :-1]
            bwd[:, 1:] = Pz[:, 1:] - Pz[:, :-1]
        else:
            fwd[:-1] = Pz[1:] - Pz[:-1]
            bwd[1:] = Pz[1:] - Pz[:-1]
        use_bwd = np.isnan(fwd[..., 2]) | (np.abs(np.nan_to_num(bwd[..., 2], nan=np.inf)) < np.abs(fwd[..., 2]))
        return np.where(use_bwd[..., None], bwd, fwd)

    du, dv = one_sided(1), one_sided(0)
    n = np.cross(du, dv)
    n = np.nan_to_num(n)
    r = int(cfg.geometric_normal_smoothing_px)
    if r > 0:
        n = cv2.blur(n.astype(np.float32), (2 * r + 1, 2 * r + 1)).astype(np.float64)
    n /= np.linalg.norm(n, axis=-1, keepdims=True).clip(min=1e-12)
    flip = (n * P).sum(-1) > 0  # normals face the camera
    n[flip] *= -1
    footprint = z / max(fx, fy)
    cos_crease = np.cos(np.deg2rad(cfg.geometric_crease_deg))
    idx = np.arange(H * W).reshape(H, W)
    pa, pb, smooth_l, convex_l = [], [], [], []
    for sa, sb in (((slice(None), slice(None, -1)), (slice(None), slice(1, None))),
                   ((slice(None, -1), slice(None)), (slice(1, None), slice(None)))):
        Pa, Pb, na, nb = P[sa], P[sb], n[sa], n[sb]
        dvec = Pa - Pb
        off = 0.5 * (np.abs((na * dvec).sum(-1)) + np.abs((nb * dvec).sum(-1)))
        both = valid[sa] & valid[sb] & (off <= cfg.geometric_depth_jump * np.minimum(footprint[sa], footprint[sb]))
        dist = np.linalg.norm(dvec, axis=-1).clip(min=1e-12)
        pa.append(idx[sa][both])
        pb.append(idx[sb][both])
        smooth_l.append(((na * nb).sum(-1) >= cos_crease)[both])
        convex_l.append((((na - nb) * dvec).sum(-1) / dist > cfg.geometric_convex_tolerance)[both])
    if int(cfg.geometric_thin_px) > 0:  # thin foreground structures: joined along their length (smooth, not convex)
        ta, tb = _thin_structure_pairs(z, valid, footprint, int(cfg.geometric_thin_px), float(cfg.geometric_thin_jump))
        pa.append(ta)
        pb.append(tb)
        smooth_l.append(np.ones(ta.size, bool))
        convex_l.append(np.zeros(ta.size, bool))
    pa, pb = np.concatenate(pa), np.concatenate(pb)
    smooth, convex = np.concatenate(smooth_l), np.concatenate(convex_l)
    # stage 1: smooth surface patches (depth-continuous, normals within the crease angle)
    graph = coo_matrix((np.ones(int(smooth.sum())), (pa[smooth], pb[smooth])), shape=(H * W, H * W))
    _, comp = connected_components(graph, directed=False)
    # stage 2: adjacent patches merge when most of the depth-continuous pairs on their common boundary are convex
    # (a box's faces, a cylinder's cap); concave creases and depth jumps keep them apart. Deciding per boundary,
    # not per pixel pair, keeps one noisy pair at a contact line from joining an object to the floor.
    ca, cb = comp[pa], comp[pb]
    cross = ca != cb
    if cross.any():
        lo, hi = np.minimum(ca[cross], cb[cross]), np.maximum(ca[cross], cb[cross])
        key = lo.astype(np.int64) * (H * W) + hi
        uniq, inv = np.unique(key, return_inverse=True)
        total = np.bincount(inv)
        conv = np.bincount(inv, weights=convex[cross].astype(np.float64))
        join = conv > 0.5 * total
        ja, jb = uniq[join] // (H * W), uniq[join] % (H * W)
        g2 = coo_matrix((np.ones(ja.size), (ja, jb)), shape=(H * W, H * W))
        _, merged = connected_components(g2, directed=False)
        comp = merged[comp]
    comp = comp.reshape(H, W).astype(np.int64)
    comp[~valid] = UNLABELLED
    if cfg.geometric_contact_chroma > 0 and image is not None:  # stage 3: one material across a concave contact
        comp = join_contacts(comp, z, footprint, image, cfg)
    return erode_boundaries(comp, depth_band_px(cfg), cfg.geometric_keep_thin)


def join_contacts(ids: np.ndarray, z: np.ndarray, footprint: np.ndarray, image: np.ndarray,
                  cfg: InstanceMaskConfig) -> np.ndarray:
    """Stage 3 of `segment_geometric` (``geometric_contact_chroma``, ours): its segments ``ids`` [H,W] (-1
    unlabelled, before the boundary band) with those joined that are both between ``min_mask_fraction`` and
    ``hybrid_piece_max_fraction`` of the image, touch, and have mean chromaticities (rgb / (r+g+b) of their mean
    colour ``image`` [H,W,3]) within ``geometric_contact_chroma``. Two segments touch where 8-neighbours of the one
    and the other differ in z-depth ``z`` [H,W] by at most ``geometric_contact_jump`` pixel ``footprint`` s [H,W]
    (depth / focal length) per pixel of distance. Returns the joined ids (each group takes its smallest id). Chosen
    on calib images (BENCHMARKS.md, "Poles joined to their bases"): among such contacts one object's two segments
    pass far more often than an object and a support surface, two objects never."""
    # deferred: scipy.sparse.csgraph is slow to import, only for this switch
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    H, W = ids.shape
    lab = ids >= 0
    if not lab.any():
        return ids
    n = int(ids.max()) + 1
    img = _unit_rgb(image)
    flat = ids[lab]
    size = np.bincount(flat, minlength=n).astype(np.float64)
    col = np.stack([np.bincount(flat, weights=img[..., k][lab], minlength=n) for k in range(3)], -1) / size.clip(1)[:, None]
    chroma = col / col.sum(-1, keepdims=True).clip(min=1e-6)
    small = (size >= max(1.0, cfg.min_mask_fraction * H * W)) & (size <= cfg.hybrid_piece_max_fraction * H * W)
    ja, jb = [], []
    for dy, dx in ((0, 1), (1, -1), (1, 0), (1, 1)):  # each 8-neighbour offset once
        sa = (slice(0, H - dy), slice(max(0, -dx), W - max(0, dx)))
        sb = (slice(dy, H), slice(max(0, dx), W - max(0, -dx)))
        a, b = ids[sa], ids[sb]
        ok = (a >= 0) & (b >= 0) & (a != b) & (z[sa] > 0) & (z[sb] > 0) & \
            (np.abs(z[sa] - z[sb]) <= cfg.geometric_contact_jump * np.hypot(dy, dx) * np.minimum(footprint[sa], footprint[sb]))
        a, b = a[ok], b[ok]
        ok = small[a] & small[b] & (np.linalg.norm(chroma[a] - chroma[b], axis=-1) <= cfg.geometric_contact_chroma)
        ja.append(a[ok])
        jb.append(b[ok])
    ja, jb = np.concatenate(ja), np.concatenate(jb)
    if not ja.size:
        return ids
    _, group = connected_components(coo_matrix((np.ones(ja.size), (ja, jb)), shape=(n, n)), directed=False)
    first = np.full(int(group.max()) + 1, n, np.int64)
    np.minimum.at(first, group, np.arange(n))
    return np.where(lab, first[group][ids.clip(min=0)], ids)


def _thin_structure_pairs(z: np.ndarray, valid: np.ndarray, footprint: np.ndarray, max_px: int, jump: float
                          ) -> Tuple[np.ndarray, np.ndarray]:
    """Pixel pairs (flat indices a [E], b [E]) that join thin foreground structures of a z-depth map (ours).

    Along each row (then each column), a *run* is a maximal stretch of neighbours whose depths differ by at most
    ``jump`` footprints. A run of at most ``max_px`` pixels whose both ends border something farther away (or no
    surface, or the image edge) is a cross-section of a thin structure in front of its background: a pole 1-3 pixels
    wide. Its normals are noise (every difference across it meets a depth jump), so `segment_geometric`'s smooth test
    fragments it; here its pixels are joined across the run and to the thin pixels of the next row (same or
    diagonal column) within ``jump`` footprints."""
    H, W = z.shape
    idx = np.arange(H * W).reshape(H, W)
    out_a, out_b = [], []
    for zz, vv, fp, ii in ((z, valid, footprint, idx), (z.T, valid.T, footprint.T, idx.T)):
        h, w = zz.shape
        near = vv[:, :-1] & vv[:, 1:] & (np.abs(zz[:, 1:] - zz[:, :-1]) <= jump * np.minimum(fp[:, :-1], fp[:, 1:]))
        start = np.ones((h, w), bool)
        start[:, 1:] = ~near
        last = np.ones((h, w), bool)
        last[:, :-1] = ~near
        run = np.cumsum(start.ravel()).reshape(h, w) - 1
        length = np.bincount(run.ravel())[run]
        before_far = np.ones((h, w), bool)  # the pixel before is farther, or no surface (image edge: True)
        before_far[:, 1:] = ~vv[:, :-1] | (zz[:, :-1] > zz[:, 1:])
        after_far = np.ones((h, w), bool)
        after_far[:, :-1] = ~vv[:, 1:] | (zz[:, 1:] > zz[:, :-1])
        nrun = int(run.max()) + 1
        ok_first = np.zeros(nrun, bool)
        ok_first[run[start]] = before_far[start]
        ok_last = np.zeros(nrun, bool)
        ok_last[run[last]] = after_far[last]
        thin = vv & (length <= max_px) & ok_first[run] & ok_last[run]
        across = near & thin[:, :-1] & thin[:, 1:]
        out_a.append(ii[:, :-1][across])
        out_b.append(ii[:, 1:][across])
        for dc in (-1, 0, 1):  # along the structure: the next row, same or diagonal column
            c0, c1 = slice(max(0, -dc), w - max(0, dc)), slice(max(0, dc), w - max(0, -dc))
            za, zb = zz[:-1, c0], zz[1:, c1]
            ok = thin[:-1, c0] & thin[1:, c1] & (np.abs(zb - za) <= jump * np.minimum(fp[:-1, c0], fp[1:, c1]))
            out_a.append(ii[:-1, c0][ok])
            out_b.append(ii[1:, c1][ok])
    return np.concatenate(out_a), np.concatenate(out_b)


def split_surfaces_by_colour(ids: np.ndarray, image: np.ndarray, cfg: InstanceMaskConfig) -> np.ndarray:
    """classical_mode='hybrid': geometric segments ``ids`` [H,W] (-1 unlabelled) whose area exceeds
    ``hybrid_surface_fraction`` of the image are split by colour. Felzenszwalb pieces of the RGB image inside such
    a surface that are small (<= ``hybrid_piece_max_fraction``, >= ``min_mask_fraction``) and differ in mean colour
    from the surface's median colour by more than ``hybrid_colour_delta`` get their own ids (ours: InstanceGaussian
    uses SAM masks, which separate a book from a table by appearance; a depth map alone cannot)."""
    from skimage.segmentation import felzenszwalb  # deferred: slow import, only for this segmenter

    img = _unit_rgb(image)
    H, W = ids.shape
    col = felzenszwalb(img, scale=cfg.hybrid_colour_scale, sigma=cfg.classical_sigma,
                       min_size=max(2, int(cfg.min_mask_fraction * H * W)), channel_axis=-1)
    out = ids.copy()
    nxt = int(ids.max()) + 1
    area = H * W
    labels, counts = np.unique(ids[ids >= 0], return_counts=True)
    for lab in labels[counts > cfg.hybrid_surface_fraction * area]:
        surf = ids == lab
        ref = np.median(img[surf], axis=0)
        pieces, pcount = np.unique(col[surf], return_counts=True)
        for pc, n in zip(pieces, pcount):
            if n > cfg.hybrid_piece_max_fraction * area or n < cfg.min_mask_fraction * area:
                continue
            m = surf & (col == pc)
            if np.linalg.norm(img[m].mean(0) - ref) > cfg.hybrid_colour_delta:
                out[m] = nxt
                nxt += 1
    px = depth_band_px(cfg)
    if px <= 0 or nxt == int(ids.max()) + 1:
        return out
    # unlabelled bands at the new pieces' boundaries only (the geometric ones are already there)
    near = cv2.dilate((out != ids).astype(np.uint8), np.ones((2 * px + 1, 2 * px + 1), np.uint8)) > 0
    return np.where(near, erode_boundaries(out, px), out)


def depth_band_px(cfg: InstanceMaskConfig) -> int:
    """The unlabelled band of masks from a depth map: ``geometric_boundary_px``, or ``classical_boundary_px`` where
    that is None."""
    return int(cfg.classical_boundary_px if cfg.geometric_boundary_px is None else cfg.geometric_boundary_px)


def unbanded(cfg: InstanceMaskConfig) -> InstanceMaskConfig:
    """The same masks without any boundary band (the clustering's vote masks, ``vote_masks unbanded``)."""
    return replace(cfg, classical_boundary_px=0, geometric_boundary_px=0)


def segment_depth_frame(image: np.ndarray, depth_m: np.ndarray, intrinsics: Tuple[float, float, float, float],
                        cfg: InstanceMaskConfig, mode: str = "") -> np.ndarray:
    """Masks of one frame with a depth map, as training computes them: ``segment_geometric``, and for
    ``classical_mode`` (or ``mode``) 'hybrid' or 'auto' its large surfaces split by colour
    (``split_surfaces_by_colour``, at ``hybrid_depth_jump``)."""
    if (mode or cfg.classical_mode) not in ("hybrid", "auto"):
        return segment_geometric(depth_m, intrinsics, cfg, image)
    ids = segment_geometric(depth_m, intrinsics, replace(cfg, geometric_depth_jump=cfg.hybrid_depth_jump), image)
    return split_surfaces_by_colour(ids, image, cfg)


def erode_boundaries(ids: np.ndarray, px: int, keep_thin: float = 0.0) -> np.ndarray:
    """Set pixels within ``px`` pixels of a label change to unlabelled (-1), except in segments that would keep
    fewer than ``keep_thin`` of their pixels (those are left whole)."""
    if px <= 0:
        return ids
    ids = ids.astype(np.int64)
    k = np.ones((2 * px + 1, 2 * px + 1), np.uint8)
    f = ids.astype(np.float32)
    same = cv2.erode(f, k, borderType=cv2.BORDER_REPLICATE) == cv2.dilate(f, k, borderType=cv2.BORDER_REPLICATE)
    if keep_thin > 0:
        lab, inv = np.unique(ids, return_inverse=True)
        inv = inv.reshape(ids.shape)
        total = np.bincount(inv.ravel(), minlength=lab.size)
        kept = np.bincount(inv[same], minlength=lab.size)
        thin = (kept < keep_thin * total) & (lab >= 0)
        same = same | thin[inv]
    return np.where(same, ids, UNLABELLED)


def find_sam_weights(cfg: InstanceMaskConfig) -> Tuple[Optional[str], str]:
    """(model path or id to load, explanation). None when no weights are available locally."""
    if cfg.sam_model is not None:
        p = Path(cfg.sam_model).expanduser()
        if (p / "config.json").is_file() and (any(p.glob("*.safetensors")) or any(p.glob("*.bin"))):
            return str(p), f"local SAM weights at {p}"
        return None, f"{p}: no SAM checkpoint there (needs config.json and *.safetensors or *.bin)"
    try:
        from huggingface_hub import try_to_load_from_cache  # optional: comes with transformers (SAM only)

        hit = try_to_load_from_cache(cfg.sam_model_id, "config.json")
        if isinstance(hit, str):
            snap = Path(hit).parent
            if any(snap.glob("*.safetensors")) or any(snap.glob("*.bin")):
                return str(snap), f"SAM weights '{cfg.sam_model_id}' in the Hugging Face cache ({snap})"
        return None, f"'{cfg.sam_model_id}' is not in the Hugging Face cache (nothing is downloaded)"
    except ImportError:
        return None, "huggingface_hub is not installed"


class SamSegmenter:
    """transformers' automatic mask generation; build from weights (``from_pretrained``) or from a model object."""

    def __init__(self, cfg: InstanceMaskConfig, model_path: Optional[str] = None, model=None, processor=None):
        try:
            # optional and heavy (SAM only): this module imports neither torch nor transformers at the top
            import torch
            from transformers import SamModel, SamProcessor, pipeline
        except ImportError as e:
            raise MaskSourceError("source=sam needs the 'transformers' package: pip install transformers") from e
        self.cfg = cfg
        from plenoci_ns.devices import resolve_device  # deferred: it imports torch (see above)

        device = str(resolve_device(cfg.sam_device or "auto"))
        if model is None:
            if model_path is None:
                raise MaskSourceError("source=sam: no SAM weights (set --pipeline.datamanager.masks.sam-model "
                                      "to a local transformers SAM directory, or use source=classical)")
            model = SamModel.from_pretrained(model_path, local_files_only=True)
            processor = SamProcessor.from_pretrained(model_path, local_files_only=True)
        if processor is None:
            from transformers import SamImageProcessor  # optional: SAM only (as above)

            processor = SamProcessor(image_processor=SamImageProcessor())
        model = model.to(device).eval()
        self.pipe = pipeline("mask-generation", model=model, image_processor=processor.image_processor,
                             device=torch.device(device))

    def __call__(self, image: np.ndarray) -> np.ndarray:
        img = image if image.dtype == np.uint8 else (np.clip(image, 0, 1) * 255).astype(np.uint8)
        out = self.pipe(Image.fromarray(img[..., :3]), points_per_batch=self.cfg.sam_points_per_batch,
                        points_per_crop=self.cfg.sam_points_per_side,
                        pred_iou_thresh=self.cfg.sam_pred_iou_thresh,
                        stability_score_thresh=self.cfg.sam_stability_score_thresh,
                        crops_n_layers=self.cfg.sam_crops_n_layers)
        return masks_to_ids([np.asarray(m, dtype=bool) for m in out["masks"]], img.shape[:2])


def masks_to_ids(masks: Sequence[np.ndarray], hw: Tuple[int, int]) -> np.ndarray:
    """Paint binary masks into one id map, largest first (smaller masks end on top); uncovered = -1."""
    ids = np.full(hw, UNLABELLED, dtype=np.int64)
    order = sorted(range(len(masks)), key=lambda i: (-int(masks[i].sum()), i))
    for k, i in enumerate(order):
        m = masks[i]
        if m.shape != tuple(hw):
            m = _resize_nearest(m.astype(np.int64), hw).astype(bool)
        ids[m] = k
    return ids


# ------------------------------------------------------------------------------------------- entry point
def compute_masks(
    cfg: InstanceMaskConfig,
    capture_dir: Path,
    image_paths: Sequence[Path],
    images: Callable[[int], np.ndarray],
    *,
    instance_paths: Optional[Sequence[Optional[Path]]] = None,
    depth_paths: Optional[Sequence[Optional[Path]]] = None,
    intrinsics: Optional[Sequence[Tuple[float, float, float, float]]] = None,
    log: Callable[[str], None] = print,
    sam_model=None,
    sam_processor=None,
) -> MaskSet:
    """Masks for ``image_paths`` (the training images), computed or read once and cached.

    ``images(i)`` returns image i as the model sees it ([H,W,3], undistorted). ``instance_paths`` are the frames'
    ``instance_path`` (ground truth) entries, ``depth_paths`` their ``depth_file_path`` entries (uint16 millimetres,
    the scene-pair format), ``intrinsics`` each image's pinhole (fx, fy, cx, cy) at the image's resolution.
    ``sam_model``/``sam_processor`` inject a model object (tests build a randomly initialised small SAM).
    """
    source = cfg.source
    reason = f"source={source} requested"
    sam_path = None
    if source in ("auto", "sam") and sam_model is None:
        sam_path, why = find_sam_weights(cfg)
        if source == "sam" and sam_path is None:
            raise MaskSourceError(f"source=sam: {why}. Put a transformers SAM checkpoint in a local folder and pass "
                                  "--pipeline.datamanager.masks.sam-model <folder>, or use source=classical")
        if source == "auto":
            source = "sam" if sam_path is not None else "classical"
            reason = f"auto -> {source}: {why}"
    elif source == "auto":
        source, reason = "sam", "auto -> sam: SAM model object given"
    log(f"plenoci-splat masks: {reason}")

    n = len(image_paths)
    stems = [Path(p).stem for p in image_paths]
    if len(set(stems)) != n:
        raise MaskSourceError(f"{capture_dir}: two training images share a file stem; masks are keyed by stem")

    if source == "folder":
        ignore = cfg.folder_ignore_value
        if cfg.folder is None:
            if instance_paths is None or any(p is None for p in instance_paths):
                missing = [str(image_paths[i]) for i, p in enumerate(instance_paths or [None] * n) if p is None]
                raise MaskSourceError(f"{capture_dir}/transforms.json: source=folder without a folder needs an "
                                      f"'instance_path' for every training frame; missing for {missing[:3]}. Pass "
                                      "--pipeline.datamanager.masks.folder <dir of <stem>.png id maps>")
            paths = [Path(p) for p in instance_paths]  # type: ignore[arg-type]
            oracle = True
            where = "frames' instance_path (synthetic ground truth)"
        else:
            folder = cfg.folder if Path(cfg.folder).is_absolute() else Path(capture_dir) / cfg.folder
            if not Path(folder).is_dir():
                raise MaskSourceError(f"{folder}: mask folder not found (source=folder)")
            paths = [Path(folder) / f"{s}.png" for s in stems]
            gt_dirs = {Path(p).parent.resolve() for p in (instance_paths or []) if p is not None}
            oracle = cfg.folder_is_oracle or Path(folder).resolve() in gt_dirs
            where = str(folder)
        masks = []
        for i, p in enumerate(paths):
            hw = images(i).shape[:2]
            m = _read_png_ids(p)
            if m.shape[:2] != tuple(hw):
                m = _resize_nearest(m, hw)
            masks.append(relabel(m, cfg.min_mask_fraction, ignore))
        if oracle:
            log("plenoci-splat masks: ORACLE instance masks (ground truth) -- results of this run are an oracle study")
        return MaskSet(masks, "folder", oracle, reason, None, {"folder": where})

    classical_mode = None
    if source == "classical":
        have_depth = (depth_paths is not None and intrinsics is not None
                      and all(p is not None and Path(p).is_file() for p in depth_paths))
        classical_mode = cfg.classical_mode
        if classical_mode in ("geometric", "hybrid") and not have_depth:
            raise MaskSourceError(f"{capture_dir}: classical_mode={classical_mode} needs a depth map (depth_file_path) for "
                                  "every training frame and the camera intrinsics; use classical_mode=colour")
        if classical_mode == "auto":
            classical_mode = "hybrid" if have_depth else "colour"
            reason += (f"; classical -> {classical_mode} "
                       f"({'every frame has a depth map' if have_depth else 'no depth maps'})")
        log(f"plenoci-splat masks: classical segmentation mode {classical_mode}")
    settings = {k: v for k, v in asdict(cfg).items()
                if k.startswith(source + "_") or k in ("min_mask_fraction",)
                or (classical_mode in ("geometric", "hybrid") and k.startswith("geometric_"))
                or (classical_mode == "hybrid" and k.startswith("hybrid_"))}
    if not cfg.geometric_thin_px:  # off: the hash of the masks cached before the switch existed (they are the same)
        settings.pop("geometric_thin_px", None)
        settings.pop("geometric_thin_jump", None)
    if cfg.geometric_boundary_px is None:  # the band of classical_boundary_px: the masks and cache of before 2026-12-25
        settings.pop("geometric_boundary_px", None)
    if not cfg.geometric_contact_chroma:  # off: the same masks as before the switch existed, the same cache
        settings.pop("geometric_contact_chroma", None)
        settings.pop("geometric_contact_jump", None)
    if classical_mode is not None:
        settings["classical_mode"] = classical_mode
    if source == "sam":
        settings["model"] = sam_path or (type(sam_model).__name__ + "(injected)")
    tag = f"{source}-{_hash(settings)}"
    cache_root = Path(cfg.cache_dir) if cfg.cache_dir is not None else Path(capture_dir) / "instance_masks"
    cache = cache_root / tag
    try:
        cache.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise MaskSourceError(f"{cache}: cannot create the mask cache ({e}); set "
                              "--pipeline.datamanager.masks.cache-dir to a writable folder") from e
    meta_path = cache / "meta.json"
    code = _code_fingerprint(source, classical_mode)
    recompute = cfg.recompute
    if meta_path.exists() and not recompute:
        try:
            written_by = json.loads(meta_path.read_text()).get("code")
        except (OSError, ValueError):
            written_by = None
        if written_by != code:
            log(f"plenoci-splat masks: {cache} was written by other segmentation code ({written_by or 'unrecorded'}, "
                f"now {code}): recomputing its masks")
            recompute = True
    if not meta_path.exists() or recompute:
        meta_path.write_text(json.dumps({"source": source, "settings": settings, "reason": reason, "code": code},
                                        indent=2, default=str))
    segmenter = None
    masks = []
    n_computed = 0
    for i in range(n):
        out = cache / f"{stems[i]}.png"
        img = None
        if out.exists() and not recompute:
            hw = images(i).shape[:2]
            m = _read_png_ids(out) - 1
            if m.shape == tuple(hw):
                masks.append(relabel(m, cfg.min_mask_fraction))
                continue
        img = images(i)
        if classical_mode in ("geometric", "hybrid"):
            d_mm = cv2.imread(str(depth_paths[i]), cv2.IMREAD_UNCHANGED)  # type: ignore[index]
            if d_mm is None or d_mm.ndim != 2:
                raise MaskSourceError(f"{depth_paths[i]}: not a single-channel depth PNG (uint16 millimetres)")
            fx, fy, cx, cy = intrinsics[i]  # type: ignore[index]
            if d_mm.shape != img.shape[:2]:  # intrinsics are at the image's resolution: rescale the depth map
                d_mm = cv2.resize(d_mm.astype(np.float32), (img.shape[1], img.shape[0]),
                                  interpolation=cv2.INTER_NEAREST)
            m = segment_depth_frame(img, d_mm.astype(np.float64) / 1000.0, (fx, fy, cx, cy), cfg, classical_mode)
        elif source == "classical":
            depth = None
            if depth_paths is not None and depth_paths[i] is not None and Path(depth_paths[i]).is_file():
                depth = cv2.imread(str(depth_paths[i]), cv2.IMREAD_UNCHANGED)
                if depth is not None and depth.shape[:2] != img.shape[:2]:
                    depth = cv2.resize(depth.astype(np.float32), (img.shape[1], img.shape[0]),
                                       interpolation=cv2.INTER_NEAREST)
            m = segment_classical(img, depth, cfg)
        else:
            if segmenter is None:
                segmenter = SamSegmenter(cfg, sam_path, model=sam_model, processor=sam_processor)
            m = segmenter(img)
        m = relabel(m, cfg.min_mask_fraction)
        _write_png_ids(out, m)
        masks.append(m)
        n_computed += 1
    log(f"plenoci-splat masks: {source}, {n - n_computed} cached + {n_computed} computed, cache {cache}")
    details = {"settings": settings}
    if classical_mode is not None:
        details["classical_mode"] = classical_mode
    return MaskSet(masks, source, False, reason, str(cache), details)
