"""Render change masks (sec. 4.1): each model renders its per-Gaussian change channels; M = max(M_0, M_1) >= 0.5."""

from __future__ import annotations

from typing import Dict

import torch
from torch import Tensor

from ..render import Camera, Gaussians, render


def render_change_masks(g0: Gaussians, c0: Tensor, g1: Gaussians, c1: Tensor, cam: Camera, tau_mask: float = 0.5,
                        backend: str = "auto") -> Dict[str, Tensor]:
    """Masks at one view from per-Gaussian channels c_t [N_t, 3] = (changed, geometric, appearance).

    Returns ``binary``, ``geometric``, ``appearance`` [H,W] bool and ``classes`` [H,W] uint8 (0 unchanged,
    1 geometric, 2 appearance: where a pixel is changed, the larger of its geometric and appearance values wins),
    and the soft maps ``soft`` [H,W,3] = max over the two models.
    """
    cam = cam.to(device=g0.device, dtype=g0.dtype)
    m0 = render(g0, cam, features=c0.to(g0.means), backend=backend)["features"]
    m1 = render(g1, cam, features=c1.to(g1.means), backend=backend)["features"]
    soft = torch.maximum(m0, m1)
    binary = soft[..., 0] >= tau_mask
    geo_wins = soft[..., 1] >= soft[..., 2]
    classes = torch.zeros(binary.shape, dtype=torch.uint8, device=binary.device)
    classes[binary & geo_wins] = 1
    classes[binary & ~geo_wins] = 2
    return {"binary": binary, "geometric": classes == 1, "appearance": classes == 2, "classes": classes, "soft": soft}


def render_change_ids(g0: Gaussians, id0: Tensor, g1: Gaussians, id1: Tensor, cam: Camera, n_changes: int,
                      tau_mask: float = 0.5, backend: str = "auto") -> Tensor:
    """Per-pixel change id ``[H,W]`` int64 (-1 none) from per-Gaussian ids ``id_t [N_t]`` (-1 = unchanged): each
    model renders one channel per change (one-hot), the two are combined by max as the masks are, and a pixel takes
    the id of its largest channel where that reaches ``tau_mask``."""
    cam = cam.to(device=g0.device, dtype=g0.dtype)
    soft = None
    for g, ids in ((g0, id0), (g1, id1)):
        onehot = torch.nn.functional.one_hot(ids.to(g.device).long() + 1, n_changes + 1)[:, 1:].to(g.means)
        f = render(g, cam, features=onehot, backend=backend)["features"]
        soft = f if soft is None else torch.maximum(soft, f)
    val, idx = soft.max(-1)
    return torch.where(val >= tau_mask, idx, torch.full_like(idx, -1))
