"""Are a model's instance ids usable by the per-instance gating (paper sec. 4.1)? And the path taken when not.

The gating marks whole instances changed: it needs instances that follow objects. When one id holds most of a
model (issue 10: one id held 93-98 % of the Gaussians of GPU-trained rooms, with colour-segmentation masks on
textured floors), the instance score and the occupancy psi of that id can only flag everything or nothing, whatever
the thresholds. Such a model is gated on **spatial superpoints** instead (ours, not the paper's): every instance is
split into compact groups of about ``points_per_superpoint`` Gaussians (farthest-point centres on the positions,
nearest-centre assignment), and the same gating (``tau_inst``, ``tau_anc``, the geometric gates) runs on those
groups. A superpoint never straddles two instances, so good instances keep their boundaries. The path that ran is
recorded per model (``instance_path`` in the diff's report: ``instances`` or ``superpoints``, with the reason).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Dict, Literal, Tuple

import numpy as np
import torch
from torch import Tensor

from ..render import Gaussians
from ..splat.instance import spatial_superpoints


@dataclass
class InstanceCheckConfig:
    """When the gating uses the models' instance ids, and what it uses instead."""

    path: Literal["auto", "instances", "superpoints"] = "auto"
    """'instances' (the paper), 'superpoints' (always split into spatial superpoints) or 'auto' (superpoints when the
    instance ids look collapsed: see max_largest_share)."""
    max_largest_share: float = 0.85
    """auto: the ids count as collapsed when one id holds more than this share of the (opaque) Gaussians."""
    points_per_superpoint: int = 40
    """Superpoints: about this many Gaussians each."""
    min_opacity: float = 0.05
    """Gaussians below this opacity do not count in the shares."""


def instance_stats(ids: Tensor, opacity: Tensor, min_opacity: float = 0.05) -> Dict[str, float]:
    """Share of the largest id and number of ids among the Gaussians of opacity >= ``min_opacity``."""
    ids = ids.reshape(-1).long().cpu()
    keep = (opacity.reshape(-1).detach().cpu() >= min_opacity) & (ids >= 0)
    if not bool(keep.any()):
        return {"largest_share": 1.0, "num_instances": 0, "counted": 0}
    cnt = torch.bincount(ids[keep])
    return {"largest_share": float(cnt.max()) / float(keep.sum()), "num_instances": int((cnt > 0).sum()),
            "counted": int(keep.sum())}


def gating_ids(g: Gaussians, cfg: InstanceCheckConfig, seed: int = 0) -> Tuple[Tensor, Dict]:
    """([N] ids the gating uses, record of the path and why) for one model with instance ids."""
    if g.instance_ids is None:
        raise ValueError("the model has no instance ids: train it with `ns-train plenoci-splat`")
    st = instance_stats(g.instance_ids, g.opacity(), cfg.min_opacity)
    if cfg.path == "instances":
        return g.instance_ids, {"path": "instances", "reason": "requested (path=instances)", **st}
    if cfg.path == "superpoints":
        reason = "requested (path=superpoints)"
    elif st["largest_share"] > cfg.max_largest_share:
        reason = (f"instance ids look collapsed: the largest holds {100 * st['largest_share']:.1f} % of the opaque "
                  f"Gaussians (> {100 * cfg.max_largest_share:.0f} %)")
    else:
        return g.instance_ids, {"path": "instances", "reason": (
            f"largest instance {100 * st['largest_share']:.1f} % <= {100 * cfg.max_largest_share:.0f} %"), **st}
    ids = spatial_superpoints(g.means, g.instance_ids, cfg.points_per_superpoint, seed=seed)
    n_sp = int(ids.max()) + 1 if ids.numel() else 0
    return ids, {"path": "superpoints", "reason": reason, "num_superpoints": n_sp, **st}
