"""Per-view preparation shared by the torch and CUDA renderers: activations, depth order, tile lists.

Both backends evaluate exactly the same (pixel, Gaussian) pairs in exactly the same order, so they can be
compared pair for pair. The order is gsplat's: Gaussians sorted by the camera-space depth of their centres
(front to back), centres nearer than ``near_plane`` culled.

Tile lists are conservative and exact: a Gaussian is listed for a 16x16 tile when the tile's pixel rays can
meet the ellipsoid ``{x : |S^-1 R^T (x - mu)| <= k}`` with ``k^2 = 2 ln(255 * opacity)``, i.e. where the
eval3d response ``opacity * exp(-d_perp^2 / 2)`` can reach gsplat's skip threshold 1/255. The ellipsoid's
image-space bounding box is found in closed form from its tangent planes through the camera centre (a
quadratic per image axis). gsplat instead bounds the UT-projected 2D covariance at 3.33 sigma; its lists can
miss a few pairs above 1/255 for large Gaussians near the camera, ours cannot.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional

import torch
from torch import Tensor

from .camera import Camera
from .gaussians import Gaussians
from .sh import sh_colors

TILE_SIZE = 16
ALPHA_THRESHOLD = 1.0 / 255.0
ALPHA_MAX = 0.999
T_MIN = 1e-4


def quat_to_rotmat(quats: Tensor) -> Tensor:
    """[N,3,3] rotation matrices from [N,4] wxyz quaternions (normalised here)."""
    q = quats / quats.norm(dim=-1, keepdim=True)
    w, x, y, z = q.unbind(-1)
    return torch.stack([
        1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
        2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
        2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
    ], -1).reshape(-1, 3, 3)


@dataclass
class PreparedView:
    """Per-Gaussian quantities for one camera, depth-sorted (row r is Gaussian ``ids[r]``).

    Attributes:
        ids: [n] int64 original indices of the kept Gaussians, front to back.
        means: [n,3]; M: [n,3,3] ``S^-1 R^T`` (eq. S: world -> canonical), RS: [n,3,3] its inverse; opacity: [n];
        colors: [n,3] splatfacto colours from the camera centre; dc_do: [n,3,3] their origin derivative or None;
        gro: [n,3] camera centre in each Gaussian's canonical frame, ``M (o - mu)``; z: [n] camera depth;
        features: [n,F] or None; shs: [n,K,3] SH coefficients (for per-ray origins).
    """

    ids: Tensor
    means: Tensor
    M: Tensor
    RS: Tensor
    opacity: Tensor
    colors: Tensor
    dc_do: Optional[Tensor]
    gro: Tensor
    z: Tensor
    features: Optional[Tensor]
    shs: Tensor
    sh_degree: int


def prepare_view(gaussians: Gaussians, camera: Camera, *, sh_degree: Optional[int] = None,
                 scale_eps: Optional[float] = None, near_plane: float = 0.01, with_color_grad: bool = False, features: Optional[Tensor] = None
                 ) -> PreparedView:
    """Activate, cull (centre depth < near_plane, opacity < 1/255) and depth-sort the Gaussians for ``camera``."""
    deg = gaussians.sh_degree if sh_degree is None else int(sh_degree)
    if deg > gaussians.sh_degree:
        raise ValueError(f"sh_degree={deg} but the Gaussians only carry degree {gaussians.sh_degree}")
    o = camera.origin.to(gaussians.means)
    Rcv = camera.rotation_cv().to(gaussians.means)
    z_all = (gaussians.means - o) @ Rcv[:, 2]
    opacity_all = gaussians.opacity()
    keep = (z_all >= near_plane) & (opacity_all >= ALPHA_THRESHOLD)
    ids = torch.nonzero(keep).squeeze(-1)
    ids = ids[torch.argsort(z_all[ids].detach(), stable=True)]
    g = gaussians.index(ids)
    feats = None if features is None else features[ids]
    R = quat_to_rotmat(g.quats)
    s = g.scale(gaussians.scale_eps if scale_eps is None else scale_eps)
    M = R.transpose(-1, -2) / s[:, :, None]  # S^-1 R^T: row i of R^T divided by s_i
    gro = torch.einsum("nij,nj->ni", M, o[None, :] - g.means)
    colors, dc_do = sh_colors(g.shs(), g.means - o[None, :], deg, with_grad=with_color_grad)
    return PreparedView(ids=ids, means=g.means, M=M, RS=R * s[:, None, :], opacity=g.opacity(), colors=colors, dc_do=dc_do, gro=gro,
                        z=z_all[ids], features=feats, shs=g.shs(), sh_degree=deg)


@dataclass
class TileLists:
    """gsplat-style intersection lists: rows of the prepared view per tile, front to back.

    ``flatten_ids[tile_offsets[t]:tile_offsets[t+1]]`` are the prepared rows listed for tile t
    (t = ty * tiles_x + tx).
    """

    tile_offsets: Tensor  # [n_tiles + 1] int64
    flatten_ids: Tensor  # [n_isects] int64
    tiles_x: int
    tiles_y: int


def ellipsoid_pixel_bounds(prep: PreparedView, camera: Camera, margin_px: float = 1.0):
    """Image-space bounding boxes [n] x (xmin, xmax, ymin, ymax) of each Gaussian's 1/255 ellipsoid.

    Returns (x0, x1, y0, y1, full) where ``full`` marks ellipsoids that reach the camera plane (z <= 0):
    those are listed for every tile.
    """
    with torch.no_grad():
        o = camera.origin.to(prep.means)
        Rcv = camera.rotation_cv().to(prep.means)
        mc = (prep.means - o) @ Rcv  # camera coords (OpenCV)
        A = Rcv.T[None] @ prep.RS  # camera-frame R S
        Sig = A @ A.transpose(-1, -2)  # Sigma in camera coords
        k2 = 2.0 * torch.log(prep.opacity.clamp_min(ALPHA_THRESHOLD) / ALPHA_THRESHOLD) * (1.0 + 1e-3) + 1e-6
        X, Y, Z = mc.unbind(-1)
        a = Z * Z - k2 * Sig[:, 2, 2]
        full = a <= 1e-12

        def axis(P, Spp, Spz, f, c):
            b = P * Z - k2 * Spz
            cc = P * P - k2 * Spp
            disc = b * b - a * cc
            bad = disc < 0
            sq = disc.clamp_min(0).sqrt()
            aa = torch.where(full, torch.ones_like(a), a)
            t0, t1 = (b - sq) / aa, (b + sq) / aa
            return f * t0 + c - margin_px, f * t1 + c + margin_px, bad

        x0, x1, badx = axis(X, Sig[:, 0, 0], Sig[:, 0, 2], camera.fx, camera.cx)
        y0, y1, bady = axis(Y, Sig[:, 1, 1], Sig[:, 1, 2], camera.fy, camera.cy)
        full = full | badx | bady
    return x0, x1, y0, y1, full


def tile_lists(prep: PreparedView, camera: Camera, tile_size: int = TILE_SIZE) -> TileLists:
    """Build per-tile lists of prepared rows (depth order is kept by a stable sort on tile id)."""
    W, H = camera.width, camera.height
    tx_n, ty_n = math.ceil(W / tile_size), math.ceil(H / tile_size)
    dev = prep.means.device
    n = prep.ids.shape[0]
    if n == 0:
        return TileLists(torch.zeros(tx_n * ty_n + 1, dtype=torch.long, device=dev),
                         torch.zeros(0, dtype=torch.long, device=dev), tx_n, ty_n)
    x0, x1, y0, y1, full = ellipsoid_pixel_bounds(prep, camera)
    big = float(max(W, H) * 4 + 10)
    x0 = torch.where(full, torch.full_like(x0, -big), x0).clamp(-big, big)
    x1 = torch.where(full, torch.full_like(x1, big), x1).clamp(-big, big)
    y0 = torch.where(full, torch.full_like(y0, -big), y0).clamp(-big, big)
    y1 = torch.where(full, torch.full_like(y1, big), y1).clamp(-big, big)
    # pixels whose centre (j + 0.5) lies in [x0, x1]
    j0 = torch.ceil(x0 - 0.5).long().clamp(0, W - 1)
    j1 = torch.floor(x1 - 0.5).long().clamp(-1, W - 1)
    i0 = torch.ceil(y0 - 0.5).long().clamp(0, H - 1)
    i1 = torch.floor(y1 - 0.5).long().clamp(-1, H - 1)
    onscreen = (j1 >= j0) & (i1 >= i0) & (x1 >= 0.5) & (x0 <= W - 0.5) & (y1 >= 0.5) & (y0 <= H - 0.5)
    tx0, tx1 = j0 // tile_size, j1.clamp_min(0) // tile_size
    ty0, ty1 = i0 // tile_size, i1.clamp_min(0) // tile_size
    wx = torch.where(onscreen, tx1 - tx0 + 1, torch.zeros_like(tx0))
    wy = torch.where(onscreen, ty1 - ty0 + 1, torch.zeros_like(ty0))
    counts = wx * wy
    total = int(counts.sum())
    rows = torch.repeat_interleave(torch.arange(n, device=dev), counts)
    starts = torch.cumsum(counts, 0) - counts
    local = torch.arange(total, device=dev) - starts[rows]
    wxr = wx[rows].clamp_min(1)
    tx = tx0[rows] + local % wxr
    ty = ty0[rows] + local // wxr
    tile = ty * tx_n + tx
    tile_sorted, perm = torch.sort(tile, stable=True)
    flatten_ids = rows[perm]
    counts_t = torch.bincount(tile_sorted, minlength=tx_n * ty_n)
    offsets = torch.zeros(tx_n * ty_n + 1, dtype=torch.long, device=dev)
    offsets[1:] = torch.cumsum(counts_t, 0)
    return TileLists(offsets, flatten_ids, tx_n, ty_n)
