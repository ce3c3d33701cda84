"""Baselines scored in the same harness as PlenoCI (same models, same evaluation views, same eval).

- ``pairwise_2d``: render both models at each evaluation view, per-pixel eq. 10 change
  ``delta = w_rgb |rgb_0 - rgb_1|_1 + w_feat (1 - cos f_0 f_1)`` with the same feature backend, thresholded at
  ``tau_pixel``. No instances, no 3D aggregation (what a 2D pairwise method does on aligned renders).
- ``primitive_space``: a GS-Diff-like comparison without its drift model: each primitive (opacity >= 0.5) of one
  model looks for a primitive of the other within ``radius`` (a fraction of the scene extent) whose DC colour
  differs by less than ``color_tol``; primitives without such a match are changed, and their rendered channel gives
  the masks (M = max(M_0, M_1) >= 0.5, as ours). Position-only unmatched primitives are geometric, colour-only
  unmatched ones appearance.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Dict

import torch
from torch import Tensor

from ..render import Camera, Gaussians, render
from ..render.sh import C0
from .features import cosine_dissimilarity
from .masks import render_change_masks



@dataclass
class BaselineConfig:
    tau_pixel: float = 0.25
    """pairwise_2d: threshold on the per-pixel delta."""
    radius: float = 0.02
    """primitive_space: match radius as a fraction of the scene extent (bounding-box diagonal of model 0)."""
    color_tol: float = 0.15
    """primitive_space: maximum mean absolute DC-colour difference of a match."""
    min_opacity: float = 0.5
    """primitive_space: primitives below this opacity are ignored."""
    w_rgb: float = 0.5
    w_feat: float = 0.5


def pairwise_2d(g0: Gaussians, g1: Gaussians, eval_cams: Dict[str, Camera], extractor, cfg: BaselineConfig,
                backend: str = "auto") -> Dict[str, Dict[str, Tensor]]:
    out = {}
    for name, cam in eval_cams.items():
        cam = cam.to(device=g0.device, dtype=g0.dtype)
        r0, r1 = (render(g, cam, backend=backend, culling="gsplat") for g in (g0, g1))
        H, W = cam.height, cam.width
        d_rgb = (r0["rgb"] - r1["rgb"]).abs().mean(-1)
        yy, xx = torch.meshgrid(torch.arange(H, device=g0.device), torch.arange(W, device=g0.device), indexing="ij")
        xy = torch.stack([xx.reshape(-1), yy.reshape(-1)], -1).float() + 0.5
        f0 = extractor.sample(extractor.dense(r0["rgb"]), xy, (H, W))
        f1 = extractor.sample(extractor.dense(r1["rgb"]), xy, (H, W))
        d_feat = cosine_dissimilarity(f0, f1).reshape(H, W).to(d_rgb)
        delta = cfg.w_rgb * d_rgb + cfg.w_feat * d_feat
        binary = delta >= cfg.tau_pixel
        classes = binary.to(torch.uint8)  # no classification: every change reported as geometric (class 1)
        out[name] = {"binary": binary, "geometric": binary, "appearance": torch.zeros_like(binary),
                     "classes": classes}
    return out


def _rgb(g: Gaussians) -> Tensor:
    return (g.features_dc * C0 + 0.5).clamp(0, 1)


def _unmatched(a: Gaussians, b: Gaussians, radius: float, color_tol: float, min_opacity: float, chunk: int = 4096):
    """For each primitive of a: (has a position match in b, has a position+colour match in b)."""
    pa, pb = a.means.detach(), b.means.detach()
    ca, cb = _rgb(a).detach(), _rgb(b).detach()
    keep_b = b.opacity().detach() >= min_opacity
    pb, cb = pb[keep_b], cb[keep_b]
    pos_ok = torch.zeros(len(a), dtype=torch.bool, device=pa.device)
    both_ok = torch.zeros_like(pos_ok)
    for s in range(0, len(a), chunk):
        d = torch.cdist(pa[s:s + chunk], pb)  # [c, Nb]
        near = d <= radius
        pos_ok[s:s + chunk] = near.any(1)
        cdiff = (ca[s:s + chunk, None, :] - cb[None]).abs().mean(-1)
        both_ok[s:s + chunk] = (near & (cdiff <= color_tol)).any(1)
    return pos_ok, both_ok


def primitive_space(g0: Gaussians, g1: Gaussians, eval_cams: Dict[str, Camera], cfg: BaselineConfig,
                    backend: str = "auto") -> Dict[str, Dict[str, Tensor]]:
    ext = (g0.means.max(0).values - g0.means.min(0).values).norm()
    r = float(cfg.radius * ext)
    chans = []
    for a, b in ((g0, g1), (g1, g0)):
        pos_ok, both_ok = _unmatched(a, b, r, cfg.color_tol, cfg.min_opacity)
        live = a.opacity().detach() >= cfg.min_opacity
        changed = live & ~both_ok
        geo = live & ~pos_ok
        chans.append(torch.stack([changed.float(), geo.float(), (changed & ~geo).float()], -1))
    return {name: render_change_masks(g0, chans[0], g1, chans[1], cam, 0.5, backend=backend, culling="gsplat")
            for name, cam in eval_cams.items()}
