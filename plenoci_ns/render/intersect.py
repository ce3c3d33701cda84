"""Per-view preparation of the reference renderer (and of the CUDA backend's ``culling="exact"``): activations,
depth order, tile lists. (The CUDA backend's ``culling="gsplat"`` takes gsplat's own CUDA pre-pass instead,
``gsplat_prepass.py``; the reference can consume those lists, ``render_torch(lists=...)``.)

With the same culling both backends evaluate exactly the same (pixel, Gaussian) pairs in exactly the same order, so
they can be compared pair for pair. The order is gsplat's: Gaussians sorted by the camera-space depth of their
centres (front to back), centres nearer than ``near_plane`` culled.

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


def view_sh_degree(gaussians: Gaussians, sh_degree: Optional[int]) -> int:
    """The SH degree a view evaluates (default: the highest the coefficients allow); refuses a higher one."""
    deg = gaussians.sh_degree if sh_degree is None else int(sh_degree)
    if deg > gaussians.sh_degree:
        raise ValueError(f"sh_degree={deg} but the Gaussians only carry degree {gaussians.sh_degree}")
    return deg


def view_rows(gaussians: Gaussians, z_all: Tensor, near_plane: float) -> Tensor:
    """[n] int64 ids of the Gaussians a view keeps (centre camera depth ``z_all`` >= near_plane, opacity >= 1/255),
    front to back (stable sort on depth): the rows of every backend's prepared view."""
    keep = (z_all >= near_plane) & (gaussians.opacity() >= ALPHA_THRESHOLD)
    ids = torch.nonzero(keep).squeeze(-1)
    return ids[torch.argsort(z_all[ids].detach(), stable=True)]


def prepare_view(gaussians: Gaussians, camera: Camera, *, sh_degree: Optional[int] = None,
                 scale_eps: Optional[float] = None, near_plane: float = 0.01, with_color_grad: bool = False, features: Optional[Tensor] = None
                 ) -> PreparedView:
    """Activate, cull (centre depth < near_plane, opacity < 1/255) and depth-sort the Gaussians for ``camera``."""
    deg = view_sh_degree(gaussians, sh_degree)
    o = camera.origin.to(gaussians.means)
    z_all = (gaussians.means - o) @ camera.rotation_cv().to(gaussians.means)[:, 2]
    ids = view_rows(gaussians, z_all, near_plane)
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
    # [n,4] int32 inclusive pixel ranges (j0, j1, i0, i1) of each row's 1/255 ellipsoid (``ellipsoid_pixel_ranges``),
    # when the lists were built from them (exact culling); the CPU rasteriser skips pixels outside them
    pixel_ranges: Optional[Tensor] = None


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


# gsplat 1.5.3 UnscentedTransformParameters defaults as rasterization() passes them (gsplat/cuda/_wrapper.py)
UT_ALPHA, UT_BETA, UT_KAPPA, UT_MARGIN = 0.1, 2.0, 0.0, 0.1
EPS2D = 0.3


def gsplat_ut_tiles(prep: PreparedView, camera: Camera, tile_size: int = TILE_SIZE):
    """gsplat 1.5.3's culling and tile ranges for 3DGUT (``ProjectionUT3DGSFused.cu`` + ``IntersectTile.cu``).

    7 sigma points (mean, mean +- sqrt(3 + lambda) s_i R_i with lambda = alpha^2 (3 + kappa) - 3); a Gaussian is
    dropped unless every sigma point projects in front of the camera and within the image widened by 10 % per side
    (``require_all_sigma_points_valid=True``); the UT mean / covariance of the projected points, + 0.3 px^2 blur,
    give the box ``mean2d +- ceil(min(k sqrt(C_xx), k sqrt(v_max)))`` with ``k = min(3.33, sqrt(2 ln(255 o c)))``
    (c the blur compensation), and tiles ``[floor((m - r)/16), ceil((m + r)/16))``. Returns per-row inclusive tile
    ranges (tx0, tx1, ty0, ty1) and a keep mask.
    """
    with torch.no_grad():
        dt = torch.float64
        o = camera.origin.to(prep.means).to(dt)
        Rcv = camera.rotation_cv().to(prep.means).to(dt)
        RS = prep.RS.to(dt)  # columns s_i R_i
        lam = UT_ALPHA ** 2 * (3 + UT_KAPPA) - 3
        c = math.sqrt(3 + lam)
        mu = prep.means.to(dt)
        pts = [mu] + [mu + c * RS[:, :, i] for i in range(3)] + [mu - c * RS[:, :, i] for i in range(3)]
        P = torch.stack(pts, 1)  # [n,7,3]
        pc = (P - o) @ Rcv  # camera coords
        z = pc[..., 2]
        W, H = camera.width, camera.height
        zs = torch.where(z > 0, z, torch.ones_like(z))
        u = camera.fx * pc[..., 0] / zs + camera.cx
        v = camera.fy * pc[..., 1] / zs + camera.cy
        ok = (z > 0) & (u >= -UT_MARGIN * W) & (u < W * (1 + UT_MARGIN)) & (v >= -UT_MARGIN * H) & \
            (v < H * (1 + UT_MARGIN))
        valid = ok.all(1)
        wm = torch.full((7,), 1 / (2 * (3 + lam)), dtype=dt, device=mu.device)
        wm[0] = lam / (3 + lam)
        wc = wm.clone()
        wc[0] = lam / (3 + lam) + (1 - UT_ALPHA ** 2 + UT_BETA)
        uv = torch.stack([u, v], -1)  # [n,7,2]
        m2 = (wm[None, :, None] * uv).sum(1)
        d = uv - m2[:, None, :]
        cov = torch.einsum("k,nki,nkj->nij", wc, d, d)
        det0 = cov[:, 0, 0] * cov[:, 1, 1] - cov[:, 0, 1] * cov[:, 1, 0]
        cov = cov + EPS2D * torch.eye(2, dtype=dt, device=mu.device)
        det = cov[:, 0, 0] * cov[:, 1, 1] - cov[:, 0, 1] * cov[:, 1, 0]
        comp = torch.sqrt((det0 / det).clamp_min(0))
        op = prep.opacity.to(dt) * comp
        valid &= (det > 0) & (op >= ALPHA_THRESHOLD)
        ext = torch.sqrt(2 * torch.log((op * 255).clamp_min(1.0))).clamp_max(3.33)
        b = 0.5 * (cov[:, 0, 0] + cov[:, 1, 1])
        v1 = b + torch.sqrt((b * b - det).clamp_min(0.01))
        r1 = ext * v1.sqrt()
        rx = torch.ceil(torch.minimum(ext * cov[:, 0, 0].clamp_min(0).sqrt(), r1))
        ry = torch.ceil(torch.minimum(ext * cov[:, 1, 1].clamp_min(0).sqrt(), r1))
        valid &= (rx > 0) | (ry > 0)
        valid &= ~((m2[:, 0] + rx <= 0) | (m2[:, 0] - rx >= W) | (m2[:, 1] + ry <= 0) | (m2[:, 1] - ry >= H))
        valid &= (rx > 0) & (ry > 0)  # IntersectTile skips either radius <= 0
        tw, th = math.ceil(W / tile_size), math.ceil(H / tile_size)
        tx0 = torch.floor((m2[:, 0] - rx) / tile_size).clamp(0, tw).long()
        tx1 = torch.ceil((m2[:, 0] + rx) / tile_size).clamp(0, tw).long() - 1  # inclusive
        ty0 = torch.floor((m2[:, 1] - ry) / tile_size).clamp(0, th).long()
        ty1 = torch.ceil((m2[:, 1] + ry) / tile_size).clamp(0, th).long() - 1
        valid &= (tx1 >= tx0) & (ty1 >= ty0)
    return tx0, tx1, ty0, ty1, valid


def tile_lists(prep: PreparedView, camera: Camera, tile_size: int = TILE_SIZE, culling: str = "exact") -> TileLists:
    """Build per-tile lists of prepared rows (depth order is kept by a stable sort on tile id).

    ``culling="exact"`` (default): every tile whose pixels can reach alpha >= 1/255 (module docstring).
    ``culling="gsplat"``: gsplat 1.5.3's 3DGUT culling and tile boxes (``gsplat_ut_tiles``), to reproduce what
    gsplat renders (and trains with) pair for pair; it drops Gaussians partly off-screen and a few low-alpha pairs.
    """
    W, H = camera.width, camera.height
    tx_n, ty_n = math.ceil(W / tile_size), math.ceil(H / tile_size)
    dev = prep.means.device
    n = prep.ids.shape[0]
    if culling not in ("exact", "gsplat"):
        raise ValueError(f"culling must be 'exact' or 'gsplat', got {culling!r}")
    if n == 0:
        return TileLists(torch.zeros(tx_n * ty_n + 1, dtype=torch.long, device=dev),
                         torch.zeros(0, dtype=torch.long, device=dev), tx_n, ty_n)
    if culling == "gsplat":
        tx0, tx1, ty0, ty1, onscreen = gsplat_ut_tiles(prep, camera, tile_size)
        return _expand_tiles(tx0, tx1, ty0, ty1, onscreen, tx_n, ty_n, dev)
    j0, j1, i0, i1, onscreen = ellipsoid_pixel_ranges(prep, camera)
    tx0, tx1 = j0 // tile_size, j1.clamp_min(0) // tile_size
    ty0, ty1 = i0 // tile_size, i1.clamp_min(0) // tile_size
    lists = _expand_tiles(tx0, tx1, ty0, ty1, onscreen, tx_n, ty_n, dev)
    lists.pixel_ranges = torch.stack([j0, j1, i0, i1], -1).to(torch.int32)
    return lists


def ellipsoid_pixel_ranges(prep: PreparedView, camera: Camera):
    """Inclusive pixel index ranges (j0, j1, i0, i1) [n] int64 of the pixels whose centre ray can meet each row's
    1/255 ellipsoid (``ellipsoid_pixel_bounds``, 1 px margin; ellipsoids reaching the camera plane: the whole image),
    clipped to the image, and ``onscreen`` [n] bool (the range is not empty). A pixel outside a row's range cannot
    reach alpha >= 1/255 with it, whatever lists it appears in."""
    W, H = camera.width, camera.height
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
    return j0, j1, i0, i1, onscreen


def _expand_tiles(tx0, tx1, ty0, ty1, onscreen, tx_n: int, ty_n: int, dev) -> TileLists:
    """Lists from per-row inclusive tile ranges (rows in depth order)."""
    n = tx0.shape[0]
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
