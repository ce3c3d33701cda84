"""The CUDA pre-pass: gsplat 1.5.3's own projection and tile lists for C cameras, and our per-(camera, Gaussian) terms.

``prepare_views_gsplat`` runs exactly the ops ``gsplat.rasterization(..., with_ut=True, with_eval3d=True,
packed=False)`` runs before its rasteriser -- ``fully_fused_projection_with_ut`` (UT projection, culling,
opacity-aware radii), ``isect_tiles`` (tile ids and depth-sorted intersection lists) and ``isect_offset_encode``
(per-tile ranges) -- over all C cameras in one launch each, so our kernel (``kernels/plenoptic_render_fwd.cu``)
rasterises the same Gaussians in the same order with the same lists as gsplat trains and renders with. Colours come
from our fused SH kernel (``kernels/sh_colors_fwd.cu``: gsplat's basis, plus the origin derivative that gsplat does
not compute; gsplat's own ``spherical_harmonics`` over [C] cameras would also materialise [C, N, K, 3] coefficients).

``prepare_views_exact`` builds the same structure from the PyTorch exact culling (``intersect.tile_lists``), one
camera at a time (it needs host synchronisation); the pure-PyTorch twin of the gsplat path is
``intersect.gsplat_ut_tiles`` (``culling="gsplat"`` of the reference renderer), and ``PreparedViews.lists_for``
hands the CUDA lists to the reference (``render_torch(lists=...)``), so the two backends can be compared pair for
pair on the GPU.

Layout (gsplat's): ``flatten_ids`` [n_isects] int32 hold ``c * N + g``, grouped by (camera, tile) and depth-sorted
within each; ``tile_offsets`` [C, tiles_y, tiles_x] int32 are the range starts (end: the next start, n_isects for
the last one).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import List, Optional, Sequence

import torch
from torch import Tensor

from ..compat import require_gsplat
from .camera import Camera
from .gaussians import Gaussians
from .intersect import TILE_SIZE, TileLists, prepare_view, quat_to_rotmat, tile_lists

EPS2D = 0.3  # gsplat rasterization() default, as the training renders use


@dataclass
class PreparedViews:
    """Everything the rasteriser reads, for C cameras of one size (shapes in the module docstring).

    Attributes:
        cams: [C,16] float32 per camera: ``Rcv`` (camera-to-world rotation, OpenCV axes, row-major), origin, fx,
            fy, cx, cy. means: [N,3]; M: [N,9] ``S^-1 R^T`` row-major; opacity: [N]; colors: [C*N,3];
            dc_do: [C*N,9] colour derivative w.r.t. the ray origin (colour-major) or None; z: [C*N] camera depth of
            the centres; tile_offsets: [C*tiles_y*tiles_x] int32; flatten_ids: [n_isects] int32;
            radii: [C,N,2] int32 from gsplat's projection (None for the exact lists).
    """

    cams: Tensor
    means: Tensor
    M: Tensor
    opacity: Tensor
    colors: Tensor
    dc_do: Optional[Tensor]
    z: Tensor
    tile_offsets: Tensor
    flatten_ids: Tensor
    tiles_x: int
    tiles_y: int
    width: int
    height: int
    radii: Optional[Tensor] = None

    @property
    def n_cameras(self) -> int:
        return self.cams.shape[0]

    @property
    def n_gaussians(self) -> int:
        return self.means.shape[0]

    def lists_for(self, c: int) -> TileLists:
        """Camera c's lists as ``TileLists`` over ORIGINAL Gaussian indices (int64, offsets [n_tiles + 1]), for
        ``render_torch(lists=...)``. Synchronises with the host (test and debugging use)."""
        T = self.tiles_x * self.tiles_y
        starts = self.tile_offsets[c * T:(c + 1) * T].long()
        n = self.flatten_ids.shape[0]
        begin = int(starts[0]) if T else 0
        end = int(self.tile_offsets[(c + 1) * T]) if c + 1 < self.n_cameras else n
        flat = self.flatten_ids[begin:end].long() - c * self.n_gaussians
        offsets = torch.cat([starts - begin, torch.tensor([end - begin], device=starts.device)])
        return TileLists(offsets, flat, self.tiles_x, self.tiles_y)


def camera_params(cameras: Sequence[Camera], device) -> tuple:
    """(viewmats [C,4,4], Ks [C,3,3], cams [C,16], origins [C,3]) float32 on ``device``, for cameras of one size.
    Stays on the device (no host synchronisation: c2w may be device tensors computed from rendered depth)."""
    if len(cameras) == 0:
        raise ValueError("no cameras")
    W, H = cameras[0].width, cameras[0].height
    bad = [i for i, c in enumerate(cameras) if (c.width, c.height) != (W, H)]
    if bad:
        raise ValueError(f"cameras of one batch must share the image size {W}x{H}; cameras {bad} differ")
    c2w = torch.stack([c.c2w.to(device=device, dtype=torch.float32) for c in cameras])
    Rcv = c2w[:, :3, :3] * torch.tensor([1.0, -1.0, -1.0], device=device)
    o = c2w[:, :3, 3]
    viewmats = torch.zeros(len(cameras), 4, 4, device=device)
    viewmats[:, :3, :3] = Rcv.transpose(-1, -2)
    viewmats[:, :3, 3] = -(Rcv.transpose(-1, -2) @ o[:, :, None])[:, :, 0]
    viewmats[:, 3, 3] = 1.0
    intr = torch.tensor([[c.fx, c.fy, c.cx, c.cy] for c in cameras], dtype=torch.float32, device=device)
    Ks = torch.zeros(len(cameras), 3, 3, device=device)
    Ks[:, 0, 0], Ks[:, 1, 1], Ks[:, 0, 2], Ks[:, 1, 2], Ks[:, 2, 2] = intr[:, 0], intr[:, 1], intr[:, 2], intr[:, 3], 1.0
    cams = torch.cat([Rcv.reshape(-1, 9), o, intr], -1).contiguous()
    return viewmats, Ks, cams, o.contiguous()


def _activations(g: Gaussians, scale_eps: Optional[float]):
    q = g.quats / g.quats.norm(dim=-1, keepdim=True)
    s = g.scale(g.scale_eps if scale_eps is None else scale_eps)
    M = (quat_to_rotmat(q).transpose(-1, -2) / s[:, :, None]).reshape(-1, 9).contiguous()
    return q.contiguous(), s.contiguous(), g.opacity().contiguous(), M


def _colors(ext, g: Gaussians, origins: Tensor, deg: int, radii: Optional[Tensor], with_grad: bool):
    shs = g.shs().contiguous()
    empty = torch.zeros(0, dtype=torch.int32, device=origins.device)
    colors, dc = ext.sh_colors_fwd(g.means.contiguous(), shs, origins, empty if radii is None else radii.contiguous(),
                                   deg, with_grad)
    C, N = origins.shape[0], g.means.shape[0]
    return colors.reshape(C * N, 3), (dc.reshape(C * N, 9) if with_grad else None)


def prepare_views_gsplat(ext, gaussians: Gaussians, cameras: Sequence[Camera], *, sh_degree: int,
                         scale_eps: Optional[float], near_plane: float, with_color_grad: bool,
                         tile_size: int = TILE_SIZE) -> PreparedViews:
    """gsplat 1.5.3's UT projection + tile lists for all cameras (one launch each; module docstring)."""
    require_gsplat()
    # optional: gsplat (CUDA only), imported after the version check above
    from gsplat.cuda._wrapper import fully_fused_projection_with_ut, isect_offset_encode, isect_tiles

    g = gaussians
    dev = g.device
    W, H = cameras[0].width, cameras[0].height
    viewmats, Ks, cams, origins = camera_params(cameras, dev)
    q, s, op, M = _activations(g, scale_eps)
    C = len(cameras)
    radii, means2d, depths, _conics, _ = fully_fused_projection_with_ut(
        g.means.contiguous(), q, s, op, viewmats, Ks, W, H, eps2d=EPS2D, near_plane=near_plane,
        calc_compensations=False)
    tw, th = math.ceil(W / tile_size), math.ceil(H / tile_size)
    _, isect_ids, flatten_ids = isect_tiles(means2d, radii, depths, tile_size, tw, th)
    offsets = isect_offset_encode(isect_ids, C, tw, th)
    colors, dc = _colors(ext, g, origins, sh_degree, radii, with_color_grad)
    return PreparedViews(cams=cams, means=g.means.contiguous(), M=M, opacity=op, colors=colors, dc_do=dc,
                         z=depths.reshape(-1).contiguous(), tile_offsets=offsets.reshape(-1).contiguous(),
                         flatten_ids=flatten_ids.to(torch.int32).contiguous(), tiles_x=tw, tiles_y=th, width=W,
                         height=H, radii=radii)


def prepare_views_exact(ext, gaussians: Gaussians, cameras: Sequence[Camera], *, sh_degree: int,
                        scale_eps: Optional[float], near_plane: float, with_color_grad: bool) -> PreparedViews:
    """The reference's exact culling and lists (``intersect.tile_lists``), per camera, in the gsplat layout."""
    g = gaussians
    dev = g.device
    W, H = cameras[0].width, cameras[0].height
    _, _, cams, origins = camera_params(cameras, dev)
    _, _, op, M = _activations(g, scale_eps)
    N = g.means.shape[0]
    starts: List[Tensor] = []
    flats: List[Tensor] = []
    zs: List[Tensor] = []
    total = 0
    tw = th = 0
    for c, cam in enumerate(cameras):
        cam = cam.to(device=dev, dtype=torch.float32)
        prep = prepare_view(g, cam, sh_degree=sh_degree, scale_eps=scale_eps, near_plane=near_plane)
        lists = tile_lists(prep, cam, culling="exact")
        tw, th = lists.tiles_x, lists.tiles_y
        flat = prep.ids[lists.flatten_ids] + c * N
        starts.append(lists.tile_offsets[:-1] + total)
        flats.append(flat)
        total += flat.shape[0]
        zs.append((g.means - cam.origin[None]) @ cam.rotation_cv()[:, 2])
    colors, dc = _colors(ext, g, origins, sh_degree, None, with_color_grad)
    return PreparedViews(cams=cams, means=g.means.contiguous(), M=M, opacity=op, colors=colors, dc_do=dc,
                         z=torch.cat(zs).contiguous(), tile_offsets=torch.cat(starts).to(torch.int32).contiguous(),
                         flatten_ids=torch.cat(flats).to(torch.int32).contiguous(), tiles_x=tw, tiles_y=th, width=W,
                         height=H)
