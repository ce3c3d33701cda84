"""Change evidence between two instance-aware 3DGS models (paper sec. 4.1-4.2), accumulated per primitive.

For every sample view k both models are rendered with PlenoCI (which renders the view itself with derivatives and a
3x3 camera array around it). Two ray sets are scored with eq. 10 (eqn:generalising_ray_change; "eq. 8" in the issues), ``delta = w_rgb delta_rgb + w_feat delta_feat``:

- edge rays R^e (detection): Canny edges of each model's render, each edge pixel displaced ``displacement_px``
  pixels towards the foreground, i.e. against the rendered depth gradient (``p' = p - s * grad D / |grad D|``,
  computed with the depth of the model whose edge it is; no displacement where |grad D| is below
  ``min_depth_grad`` of the median depth per pixel, i.e. on texture edges of one surface). The displacement puts the
  ray on the occluding (front) side of a depth edge, where both the colour and the DINOv2 patch are the
  foreground object's rather than a blend of the two sides;
- PlenoCI rays R (classification): pixels where either model's PlenoCI mask is set, weighted by
  ``w_geo = |e_0 - e_1|`` (sec. 4.2), with the same displacement.

``delta_rgb`` is the mean over channels of |rgb_0 - rgb_1| at the displaced pixel (in [0, 1]); ``delta_feat`` the
cosine dissimilarity of the two renders' features there (``plenoci_ns.change.features``). Each ray's delta is
pooled into the frontmost of the two models' dominant primitives (argmax alpha_i T_i) at that pixel: the one whose
centre has the smaller camera depth (sec. 4.1). The result per model is, for every primitive, the number of edge
rays and the sum of their delta, and the sum of w_geo and of w_geo * delta over PlenoCI rays. Gating into
instances is separate (``gating.py``), so thresholds can be searched without rendering again.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Dict, List, Optional, Sequence, Tuple

import torch
from torch import Tensor

from ..plenoptic import PlenoCIConfig, default_config, plenoci
from ..plenoptic.plenoci import canny_edges
from ..render import Camera, Gaussians


@dataclass
class EvidenceConfig:
    """How change evidence is gathered (sec. 4.1-4.2). Defaults follow the paper where it states a value."""

    w_rgb: float = 0.5
    """Weight of the RGB L1 term in eq. 10."""
    w_feat: float = 0.5
    """Weight of the feature cosine-dissimilarity term in eq. 10."""
    displacement_px: float = 2.0
    """Edge pixels move this many pixels towards the foreground (against the rendered depth gradient)."""
    min_depth_grad: float = 0.01
    """No displacement where |grad depth| per pixel is below this fraction of the median depth (one surface)."""
    canny_low: int = 50
    """Canny lower threshold for the edge rays R^e (8-bit grey render)."""
    canny_high: int = 120
    """Canny upper threshold for the edge rays R^e."""
    use_plenoci: bool = True
    """Also gather PlenoCI-weighted evidence for classification (sec. 4.2)."""


@dataclass
class ModelEvidence:
    """Per-primitive evidence of one model (N = its number of Gaussians)."""

    count: Tensor  # [N] edge rays pooled into each primitive
    delta_sum: Tensor  # [N] sum of their delta
    wgeo_sum: Tensor  # [N] sum of w_geo over PlenoCI rays pooled into each primitive
    wgeo_delta_sum: Tensor  # [N] sum of w_geo * delta
    plenoci_count: Tensor  # [N] PlenoCI rays pooled into each primitive

    @classmethod
    def zeros(cls, n: int) -> "ModelEvidence":
        z = torch.zeros(n, dtype=torch.float64)
        return cls(z.clone(), z.clone(), z.clone(), z.clone(), z.clone())


@dataclass
class Evidence:
    models: Tuple[ModelEvidence, ModelEvidence]
    n_edge_rays: int = 0
    n_plenoci_rays: int = 0
    per_view: List[Dict] = field(default_factory=list)
    seconds: Dict[str, float] = field(default_factory=dict)


def displace_towards_foreground(pix_yx: Tensor, depth: Tensor, alpha: Tensor, dist_px: float,
                                min_grad: float) -> Tensor:
    """Move edge pixels [Q,2] (y, x) ``dist_px`` against the depth gradient (central differences of ``depth``
    [H,W]); pixels on flat depth (|grad| < min_grad * median depth) stay. Returns int64 [Q,2], clipped."""
    H, W = depth.shape
    d = torch.where(alpha > 0.5, depth, torch.full_like(depth, float(depth[alpha > 0.5].max()) if (alpha > 0.5).any()
                                                           else 1.0))
    gy = torch.zeros_like(d)
    gx = torch.zeros_like(d)
    gy[1:-1] = (d[2:] - d[:-2]) / 2
    gx[:, 1:-1] = (d[:, 2:] - d[:, :-2]) / 2
    y, x = pix_yx[:, 0], pix_yx[:, 1]
    g = torch.stack([gy[y, x], gx[y, x]], -1)
    n = g.norm(dim=-1, keepdim=True)
    med = float(d[alpha > 0.5].median()) if (alpha > 0.5).any() else 1.0
    move = (n[:, 0] > min_grad * med)
    step = torch.where(move[:, None], -g / n.clamp_min(1e-12) * dist_px, torch.zeros_like(g))
    out = (pix_yx.to(step.dtype) + step).round().long()
    out[:, 0] = out[:, 0].clamp(0, H - 1)
    out[:, 1] = out[:, 1].clamp(0, W - 1)
    return out


def _camera_z(g: Gaussians, cam: Camera, ids: Tensor) -> Tensor:
    """Camera depth of the centres of Gaussians ``ids`` (inf where id = -1)."""
    R = cam.rotation_cv().to(g.means)
    z = (g.means[ids.clamp_min(0)] - cam.origin.to(g.means)) @ R[:, 2]
    return torch.where(ids >= 0, z, torch.full_like(z, float("inf")))


def _pool(ev0: ModelEvidence, ev1: ModelEvidence, g0: Gaussians, g1: Gaussians, cam: Camera, pix: Tensor,
          delta: Tensor, dom0: Tensor, dom1: Tensor, weight: Optional[Tensor]) -> None:
    """Pool per-ray delta into the frontmost of the two dominant primitives (sec. 4.1)."""
    y, x = pix[:, 0], pix[:, 1]
    i0, i1 = dom0[y, x], dom1[y, x]
    z0, z1 = _camera_z(g0, cam, i0), _camera_z(g1, cam, i1)
    to0 = (z0 <= z1) & (i0 >= 0)
    to1 = (~to0) & (i1 >= 0)
    for ev, sel, ids in ((ev0, to0, i0), (ev1, to1, i1)):
        if not bool(sel.any()):
            continue
        idx = ids[sel].cpu()
        dd = delta[sel].double().cpu()
        if weight is None:
            ev.count.index_add_(0, idx, torch.ones_like(dd))
            ev.delta_sum.index_add_(0, idx, dd)
        else:
            w = weight[sel].double().cpu()
            ev.plenoci_count.index_add_(0, idx, torch.ones_like(w))
            ev.wgeo_sum.index_add_(0, idx, w)
            ev.wgeo_delta_sum.index_add_(0, idx, w * dd)


def gather_evidence(g0: Gaussians, g1: Gaussians, sample_cams: Sequence[Camera], extractor,
                    cfg: Optional[EvidenceConfig] = None, plenoci_cfg: Optional[PlenoCIConfig] = None,
                    progress=None) -> Evidence:
    """Render both models at every sample view and accumulate per-primitive evidence (module docstring)."""
    from .features import cosine_dissimilarity

    cfg = cfg or EvidenceConfig()
    pcfg = plenoci_cfg or default_config()
    ev = Evidence((ModelEvidence.zeros(len(g0)), ModelEvidence.zeros(len(g1))))
    t_render = t_feat = t_score = 0.0
    for k, cam in enumerate(sample_cams):
        t = time.time()
        cam = cam.to(device=g0.device, dtype=g0.dtype)
        if cfg.use_plenoci:
            p = [plenoci(g, cam, pcfg) for g in (g0, g1)]
        else:
            from ..render import render

            p = [render(g, cam, backend=pcfg.backend, culling=pcfg.culling) for g in (g0, g1)]
        if g0.device.type == "cuda":
            torch.cuda.synchronize()
        t_render += time.time() - t
        t = time.time()
        f = [extractor.dense(q["rgb"]) for q in p]
        t_feat += time.time() - t
        t = time.time()
        H, W = cam.height, cam.width
        alpha = [q["alpha"][..., 0] for q in p]
        dom = [q["dominant_id"] for q in p]

        def ray_delta(pix):
            c0 = p[0]["rgb"][pix[:, 0], pix[:, 1]]
            c1 = p[1]["rgb"][pix[:, 0], pix[:, 1]]
            d_rgb = (c0 - c1).abs().mean(-1)
            xy = torch.stack([pix[:, 1], pix[:, 0]], -1).to(torch.float32) + 0.5
            a = extractor.sample(f[0], xy, (H, W))
            b = extractor.sample(f[1], xy, (H, W))
            d_feat = cosine_dissimilarity(a, b).to(d_rgb)
            return cfg.w_rgb * d_rgb + cfg.w_feat * d_feat

        # edge rays R^e (detection)
        pix_l = []
        for q, a in zip(p, alpha):
            e = canny_edges(q["rgb"], cfg.canny_low, cfg.canny_high)
            yx = torch.nonzero(e)
            pix_l.append(displace_towards_foreground(yx, q["depth"][..., 0], a, cfg.displacement_px,
                                                     cfg.min_depth_grad))
        pix = torch.unique(torch.cat(pix_l), dim=0)
        delta = ray_delta(pix)
        _pool(ev.models[0], ev.models[1], g0, g1, cam, pix, delta, dom[0], dom[1], None)
        ev.n_edge_rays += int(pix.shape[0])
        view = {"view": k, "edge_rays": int(pix.shape[0]), "mean_delta": float(delta.mean()) if delta.numel() else 0.0}
        # PlenoCI rays R (classification), weighted by w_geo = |e_0 - e_1|
        if cfg.use_plenoci:
            w_geo_img = (p[0]["e"] - p[1]["e"]).abs()
            pl_l, w_l = [], []
            for q, a in zip(p, alpha):
                yx = torch.nonzero(q["mask"])
                pl_l.append(displace_towards_foreground(yx, q["depth"][..., 0], a, cfg.displacement_px,
                                                        cfg.min_depth_grad))
                w_l.append(w_geo_img[yx[:, 0], yx[:, 1]])
            ppix = torch.cat(pl_l)
            if ppix.shape[0]:
                _pool(ev.models[0], ev.models[1], g0, g1, cam, ppix, ray_delta(ppix), dom[0], dom[1], torch.cat(w_l))
            ev.n_plenoci_rays += int(ppix.shape[0])
            view["plenoci_rays"] = int(ppix.shape[0])
        ev.per_view.append(view)
        t_score += time.time() - t
        if progress is not None:
            progress(k + 1, len(sample_cams))
    ev.seconds = {"render_and_plenoci": t_render, "features": t_feat, "scoring": t_score}
    return ev

