"""Are a model's instance ids usable by the per-instance gating (paper sec. 4.1)? And the path taken when not.

The gating marks whole instances changed: it needs instances that follow objects. When one id holds most of a
model (issue 10: one id held 93-98 % of the Gaussians of GPU-trained rooms, with colour-segmentation masks on
textured floors), the instance score and the occupancy psi of that id can only flag everything or nothing, whatever
the thresholds. What runs instead (ours, not the paper's) is ``collapsed_fallback``:

- ``pairwise2d`` (default): the diff's masks come from the pairwise 2D baseline on the two models' renders of each
  evaluation view (``change.baselines.pairwise_2d``, eq. 10 per pixel), so a model whose instances failed is no
  worse than that baseline. Measured on CPU models of the Mitsuba ``mixed_move_recolor`` pair whose ids had
  collapsed (97 % / 96 % in one id): superpoint gating found no change (mIoU 0.000), the 2D baseline 0.421. It gives
  binary masks only (every change is reported as geometric, class 1) and no changes.json entries.
- ``superpoints``: every instance is split into compact groups of about ``points_per_superpoint`` Gaussians
  (farthest-point centres on the positions, nearest-centre assignment), and the same gating (``tau_inst``,
  ``tau_anc``, the geometric gates) runs on those groups. A superpoint never straddles two instances.

The path that ran is recorded per model (``instance_path`` in the diff's report: ``instances``, ``superpoints`` or
``pairwise2d``, with the reason).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Dict, Literal, Optional, Tuple

import numpy as np
import torch
from torch import Tensor

from ..render import Gaussians
from ..splat.instance import spatial_superpoints
from .gating import PRESET_PATH, read_preset_yaml


@dataclass
class InstanceCheckConfig:
    """When the gating uses the models' instance ids, and what it uses instead."""

    path: Literal["auto", "instances", "superpoints"] = "auto"
    """'instances' (the paper, always), 'superpoints' (always gate on spatial superpoints) or 'auto' (the instances,
    unless they look collapsed, see max_largest_share; then collapsed_fallback)."""
    collapsed_fallback: Literal["pairwise2d", "superpoints"] = "pairwise2d"
    """auto, collapsed ids: 'pairwise2d' (the 2D baseline's masks) or 'superpoints' (gate on spatial superpoints)."""
    max_largest_share: Optional[float] = None
    """auto: the ids count as collapsed when one id holds more than this share of the (opaque) Gaussians (the
    collapsed GPU-trained rooms of issue 10 had 93-98.5 %; a room's floor and walls alone may hold 80 %+). None:
    the threshold preset's ``instance_check: max_largest_share`` (--thresholds, else configs/change.yaml), which
    ns-plenoci-calibrate fits with the other thresholds."""
    split_large_share: Optional[float] = None
    """auto, ids not collapsed: instances holding more than this share of the opaque Gaussians (the floor, the
    walls: a support surface into which small flat objects and thin rods were merged) are gated as spatial
    superpoints, each inside its instance; the other instances keep their ids (ours, not the paper's). 1.0 = never
    split. None: the threshold preset's ``instance_check: split_large_share`` (fitted by ns-plenoci-calibrate)."""
    points_per_superpoint: int = 40
    """Superpoints: about this many Gaussians each."""
    min_opacity: float = 0.05
    """Gaussians below this opacity do not count in the shares."""


PRESET_KEYS = ("max_largest_share", "split_large_share")
"""The ``instance_check:`` keys a threshold preset carries (shares in (0, 1])."""


def preset_instance_check(path: Optional[Path] = None) -> Dict[str, float]:
    """``instance_check:`` of a threshold preset (default the global configs/change.yaml); keys a preset leaves out
    take the global one's."""
    src = Path(path) if path is not None else PRESET_PATH
    sec = read_preset_yaml(src).get("instance_check") or {}
    if not isinstance(sec, dict) or set(sec) - set(PRESET_KEYS):
        raise ValueError(f"{src}: `instance_check:` may hold only {list(PRESET_KEYS)}, got {sec!r}")
    out = {} if src.resolve() == PRESET_PATH.resolve() else preset_instance_check(None)
    for k, v in sec.items():
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0.0 < float(v) <= 1.0:
            raise ValueError(f"{src}: instance_check.{k} = {v!r}: a share in (0, 1]")
        out[k] = float(v)
    missing = [k for k in PRESET_KEYS if k not in out]
    if missing:
        raise ValueError(f"{src}: `instance_check:` {missing} missing from the global preset")
    return out


def resolved(cfg: "InstanceCheckConfig", preset: Optional[Path] = None) -> "InstanceCheckConfig":
    """``cfg`` with the shares left None filled from ``preset`` (or the global preset)."""
    if all(getattr(cfg, k) is not None for k in PRESET_KEYS):
        return cfg
    vals = preset_instance_check(preset)
    return dataclasses.replace(cfg, **{k: vals[k] for k in PRESET_KEYS if getattr(cfg, k) is None})


def opaque_counts(ids: Tensor, opacity: Tensor, min_opacity: float = 0.05) -> Tuple[Tensor, int]:
    """([max id + 1] number of Gaussians of opacity >= ``min_opacity`` per instance id, their total); ids < 0 are
    left out. What both the collapse check and the large-instance split count."""
    ids = ids.reshape(-1).long().cpu()
    keep = (opacity.reshape(-1).detach().cpu() >= min_opacity) & (ids >= 0)
    n = int(ids.max()) + 1 if bool((ids >= 0).any()) else 0
    return torch.bincount(ids[keep], minlength=n), int(keep.sum())


def split_large(ids: Tensor, means: Tensor, opacity: Tensor, share: float, points_per_superpoint: int = 40,
                min_opacity: float = 0.05, seed: int = 0) -> Tuple[Tensor, list]:
    """([N] ids, the split instances): every instance holding more than ``share`` of the Gaussians of opacity
    >= ``min_opacity`` replaced by spatial superpoints inside it (new ids after the largest), the others unchanged."""
    ids = ids.reshape(-1).long().cpu()
    if share >= 1.0 or not bool((ids >= 0).any()):
        return ids, []
    cnt, total = opaque_counts(ids, opacity, min_opacity)
    large = torch.nonzero(cnt.double() > share * max(float(total), 1.0)).reshape(-1)
    if large.numel() == 0:
        return ids, []
    sel = torch.isin(ids, large)
    sp = spatial_superpoints(means, torch.where(sel, ids, torch.full_like(ids, -1)), points_per_superpoint, seed=seed)
    out = ids.clone()
    out[sel] = int(ids.max()) + 1 + sp[sel]
    return out, large.tolist()


def instance_stats(ids: Tensor, opacity: Tensor, min_opacity: float = 0.05) -> Dict[str, float]:
    """Share of the largest id and number of ids among the Gaussians of opacity >= ``min_opacity``."""
    cnt, total = opaque_counts(ids, opacity, min_opacity)
    if total == 0:
        return {"largest_share": 1.0, "num_instances": 0, "counted": 0}
    return {"largest_share": float(cnt.max()) / float(total), "num_instances": int((cnt > 0).sum()),
            "counted": total}


def gating_ids(g: Gaussians, cfg: InstanceCheckConfig, seed: int = 0) -> Tuple[Tensor, Dict]:
    """([N] ids the gating uses, record of the path and why) for one model with instance ids."""
    if g.instance_ids is None:
        raise ValueError("the model has no instance ids: train it with `ns-train plenoci-splat`")
    cfg = resolved(cfg)
    st = instance_stats(g.instance_ids, g.opacity(), cfg.min_opacity)
    if cfg.path == "instances":
        return g.instance_ids, {"path": "instances", "reason": "requested (path=instances)", **st}
    if cfg.path == "superpoints":
        reason = "requested (path=superpoints)"
    elif st["largest_share"] > cfg.max_largest_share:
        reason = (f"instance ids look collapsed: the largest holds {100 * st['largest_share']:.1f} % of the opaque "
                  f"Gaussians (> {100 * cfg.max_largest_share:.0f} %)")
    else:
        reason = f"largest instance {100 * st['largest_share']:.1f} % <= {100 * cfg.max_largest_share:.0f} %"
        ids, split = split_large(g.instance_ids, g.means, g.opacity(), cfg.split_large_share,  # type: ignore[arg-type]
                                 cfg.points_per_superpoint, cfg.min_opacity, seed)
        if split:
            reason += (f"; instances {split} (> {100 * cfg.split_large_share:.0f} % each) gated as spatial "
                       "superpoints (split_large_share)")
        return ids.to(g.instance_ids.device), {"path": "instances", "reason": reason, "split_instances": split, **st}
    collapsed = cfg.path == "auto"
    ids = spatial_superpoints(g.means, g.instance_ids, cfg.points_per_superpoint, seed=seed)
    n_sp = int(ids.max()) + 1 if ids.numel() else 0
    path = cfg.collapsed_fallback if collapsed else "superpoints"
    return ids, {"path": path, "reason": reason, "collapsed": collapsed, "num_superpoints": n_sp, **st}


def use_pairwise2d(infos) -> bool:
    """True when either model's check chose the pairwise 2D fallback (the diff then renders the 2D baseline)."""
    return any(i.get("path") == "pairwise2d" for i in infos)
