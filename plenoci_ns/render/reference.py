"""Pure-PyTorch reference renderer: 3DGUT eval3d colours plus closed-form plenoptic derivatives (paper eq. 2).

Semantics (identical to gsplat 1.5.3 ``rasterization(..., with_ut=True, with_eval3d=True)``, see
dependencies.md and ``RasterizeToPixelsFromWorld3DGSFwd.cu``), per pixel ray (o, d), Gaussians front to back:

    M = S^-1 R^T,  gro = M (o - mu),  grd = normalize(M d)
    beta = -0.5 |grd x gro|^2                       (eq. 3 and 9: max response along the ray)
    alpha = min(0.999, opacity * exp(beta)); skip if alpha < 1/255; stop before T (1 - alpha) <= 1e-4
    L = sum_i c_i alpha_i T_i + T_final * background

Derivatives of L w.r.t. the ray (eq. 2 and supplementary A), with a'_i = alpha_i beta_i* when alpha is not
clamped at 0.999 (else 0):

    L_* = sum_i alpha_i T_i ( (c_i)_* + c_i ( beta_i* [unclamped] - sum_{j<i} a'_j / (1 - alpha_j) ) )
          - background * T_final * sum_j a'_j / (1 - alpha_j)
    beta_o = -M^T perp,   beta_d = (gro . grd) / |M d| * M^T perp,   perp = gro - (gro . grd) grd

where ``beta_d`` is taken along the two tangent vectors (u, v) of the ray. ``(c_i)_*`` is non-zero only for the
origin (the SH direction runs from the camera centre to the Gaussian centre), see ``sh.py``.

The forward pass is differentiable by autograd w.r.t. every Gaussian parameter (CPU training); the analytic
derivatives are computed without autograd. Work is done per 16x16 tile in two steps: a float64 screening pass
(no autograd; two matrix products per chunk of Gaussians) finds the contributing (pixel, Gaussian) pairs --
alpha >= 1/255 and before the early stop -- and the blend, its autograd graph and the derivatives are then
computed on those pairs only, with per-pixel segmented scans. Memory is bounded by ``tile pixels x CHUNK`` for
the screening and by the contributing pairs of one tile for the blend.
"""

from __future__ import annotations

from typing import Dict, Optional

import torch
from torch import Tensor

from .camera import Camera, tangent_basis
from .sh import sh_colors
from .gaussians import Gaussians
from .intersect import ALPHA_MAX, ALPHA_THRESHOLD, T_MIN, TILE_SIZE, PreparedView, TileLists, prepare_view, tile_lists

CHUNK = 4096


class _Screen:
    """float64 per-Gaussian terms that turn the max-response test into two matrix products per tile.

    With g = M d:  |g|^2 = d^T A d (A = M^T M) and gro . g = b . d (b = M^T gro), so
    d_perp^2 = |gro|^2 - (b . d)^2 / (d^T A d). In float64 the cancellation is harmless; the blend itself
    (autograd, input dtype) uses gsplat's cross-product form |grd x gro|^2.
    """

    def __init__(self, prep: PreparedView):
        M = prep.M.detach().to(torch.float64)
        A = M.transpose(-1, -2) @ M
        self.A6 = torch.stack([A[:, 0, 0], A[:, 1, 1], A[:, 2, 2], 2 * A[:, 0, 1], 2 * A[:, 0, 2], 2 * A[:, 1, 2]], -1)
        gro = prep.gro.detach().to(torch.float64)
        self.b = torch.einsum("nji,nj->ni", M, gro)
        self.c = (gro * gro).sum(-1)
        self.opacity = prep.opacity.detach().to(torch.float64)
        # alpha >= 1/255  <=>  d_perp^2 <= 2 ln(255 opacity); a relative margin keeps borderline pairs for the
        # exact test on the survivors
        self.k2 = 2 * torch.log(self.opacity * 255.0) * (1 + 1e-6) + 1e-9


def _screen_tile(prep: PreparedView, scr: _Screen, rows: Tensor, dirs: Tensor, origins: Optional[Tensor],
                 chunk: int = CHUNK):
    """Which (pixel, row) pairs of one tile contribute: alpha >= 1/255 and before the early stop (float64, no
    autograd). Returns (pix, row): tile-local pixel and prepared row, pixel-major, front to back within a pixel.

    The 1/255 test ``d_perp^2 <= 2 ln(255 opacity)`` is dense (two matrix products per chunk of Gaussians); the
    early stop is then found on the surviving pairs only, with a per-pixel segmented scan.
    """
    dev = dirs.device
    d = dirs.detach().to(torch.float64)
    dd = torch.stack([d[:, 0] ** 2, d[:, 1] ** 2, d[:, 2] ** 2, d[:, 0] * d[:, 1], d[:, 0] * d[:, 2],
                      d[:, 1] * d[:, 2]], -1)
    pix_l, row_l, d2_l = [], [], []
    for start in range(0, rows.shape[0], chunk):
        r = rows[start:start + chunk]
        if origins is None:
            den = dd @ scr.A6[r].T  # |M d|^2     [P,n]
            num = d @ scr.b[r].T  # gro . M d    [P,n]
            d2 = scr.c[r][None] - num * num / den
        else:  # every ray its own origin: dense cross-product form
            M = prep.M[r].detach().to(torch.float64)
            mu = prep.means[r].detach().to(torch.float64)
            gro = torch.einsum("njk,pnk->pnj", M, origins.detach().to(torch.float64)[:, None, :] - mu[None])
            g = torch.einsum("njk,pk->pnj", M, d)
            cr = torch.linalg.cross(g / g.norm(dim=-1, keepdim=True), gro, dim=-1)
            d2 = (cr * cr).sum(-1)
        pi, ci = torch.nonzero(d2 <= scr.k2[r][None], as_tuple=True)
        pix_l.append(pi)
        row_l.append(r[ci])
        d2_l.append(d2[pi, ci])
    if not pix_l:
        e = torch.zeros(0, dtype=torch.long, device=dev)
        return e, e
    pix, row, d2 = torch.cat(pix_l), torch.cat(row_l), torch.cat(d2_l).clamp_min(0)
    if len(pix_l) > 1:  # regroup by pixel; the stable sort keeps front-to-back order within a pixel
        order = torch.sort(pix, stable=True).indices
        pix, row, d2 = pix[order], row[order], d2[order]
    alpha = (scr.opacity[row] * torch.exp(-0.5 * d2)).clamp_max(ALPHA_MAX)
    keep = alpha >= ALPHA_THRESHOLD  # the exact test (k2 has a small safety margin)
    pix, row, alpha = pix[keep], row[keep], alpha[keep]
    # early stop: exclude a pair once T (1 - alpha) <= 1e-4 would hold, and every pair after it in that pixel
    log1m = torch.log1p(-alpha)
    T_incl = torch.exp(_segment_exclusive_cumsum(log1m, pix) + log1m)
    stop = (T_incl <= T_MIN).to(torch.float64)
    inc = (_segment_exclusive_cumsum(stop, pix) + stop) == 0
    return pix[inc], row[inc]


def _segment_exclusive_cumsum(x: Tensor, pix: Tensor) -> Tensor:
    """Exclusive cumulative sum of x [Q, ...] within runs of equal ``pix`` (sorted), accumulated in float64."""
    x64 = x.to(torch.float64)
    cs = torch.cumsum(x64, 0) - x64
    if x.shape[0] == 0:
        return cs.to(x.dtype)
    first = torch.ones_like(pix, dtype=torch.bool)
    first[1:] = pix[1:] != pix[:-1]
    seg = torch.cumsum(first.to(torch.long), 0) - 1
    base = cs[first]
    return (cs - base[seg]).to(x.dtype)


def _blend_tile(prep: PreparedView, scr: _Screen, rows: Tensor, dirs: Tensor, origins: Optional[Tensor],
                basis: Optional[Tensor], background: Tensor, derivatives: bool, want_features: bool,
                signature: bool = False) -> Dict[str, Tensor]:
    """Blend the prepared rows ``rows`` (front to back) for the rays ``dirs`` [P,3] of one tile.

    ``origins`` [P,3] gives every ray its own origin (used by the autograd checks); None uses the camera centre
    baked into ``prep`` (gro, colours). ``basis`` [P,2,3] are the (u, v) tangents when derivatives are wanted.
    The contributing pairs are found first (``_screen_tile``); everything differentiable is computed on those
    pairs only, with transmittance as a segmented (per pixel) product.
    """
    P = dirs.shape[0]
    dt, dev = dirs.dtype, dirs.device
    pi, rr = _screen_tile(prep, scr, rows, dirs, origins)
    d = dirs[pi]
    M = prep.M[rr]
    g = torch.einsum("qjk,qk->qj", M, d)  # M d
    gn = g.norm(dim=-1, keepdim=True)
    grd = g / gn
    if origins is None:
        gro = prep.gro[rr]
        col = prep.colors[rr]
        dcol = None if prep.dc_do is None else prep.dc_do[rr]
    else:
        o = origins[pi]
        mu = prep.means[rr]
        gro = torch.einsum("qjk,qk->qj", M, o - mu)
        col, dcol = sh_colors(prep.shs[rr], mu - o, prep.sh_degree, with_grad=derivatives)
    cross = torch.linalg.cross(grd, gro, dim=-1)
    d2 = (cross * cross).sum(-1)
    alpha_raw = prep.opacity[rr] * torch.exp(-0.5 * d2)
    a = alpha_raw.clamp_max(ALPHA_MAX)
    log1m = torch.log1p(-a)
    T_excl = torch.exp(_segment_exclusive_cumsum(log1m, pi))
    w = a * T_excl  # alpha_i T_i
    zeros = lambda *shape: torch.zeros(*shape, dtype=dt, device=dev)  # noqa: E731
    rgb = zeros(P, 3).index_add(0, pi, w[:, None] * col)
    T = torch.exp(zeros(P).to(torch.float64).index_add(0, pi, log1m.to(torch.float64))).to(dt)
    tau = -(gro * g).sum(-1) / (gn[:, 0] ** 2)  # distance to the max-response point (eq. 4, |d| = 1)
    out = {"rgb": rgb + T[:, None] * background[None], "alpha": 1 - T,
           "depth": zeros(P).index_add(0, pi, w * tau), "depth_z": zeros(P).index_add(0, pi, w * prep.z[rr]),
           "n_contrib": torch.bincount(pi, minlength=P)}
    F = prep.features.shape[1] if (want_features and prep.features is not None) else 0
    out["features"] = zeros(P, F).index_add(0, pi, w[:, None] * prep.features[rr]) if F else zeros(P, 0)
    with torch.no_grad():
        wd = w.detach()
        wmax = zeros(P).scatter_reduce(0, pi, wd, reduce="amax", include_self=True)
        q_idx = torch.arange(pi.shape[0], device=dev)
        cand = torch.where((wd == wmax[pi]) & (wd > 0), q_idx, torch.full_like(q_idx, pi.shape[0]))
        first = torch.full((P,), pi.shape[0], dtype=torch.long, device=dev).scatter_reduce(
            0, pi, cand, reduce="amin", include_self=True)
        has = first < pi.shape[0]
        out["dominant_row"] = torch.where(has, rr[first.clamp_max(max(pi.shape[0] - 1, 0))] if pi.numel() else first,
                                          torch.full_like(first, -1))
        out["dominant_weight"] = wmax
    if signature:  # which pairs contribute, which are clamped: changes mark discontinuities of L
        with torch.no_grad():
            rid = (rr + 1).to(torch.float64)
            ccl = (col.detach() <= 0).sum(-1).to(torch.float64)
            sig = torch.stack([torch.ones_like(rid), rid, (alpha_raw >= ALPHA_MAX).to(torch.float64) * rid, ccl * rid], -1)
            out["signature"] = torch.zeros(P, 4, dtype=torch.float64, device=dev).index_add(0, pi, sig)
    if derivatives:
        with torch.no_grad():
            gd, grdd, grod, ad = gn.detach(), grd.detach(), gro.detach(), a.detach()
            proj = (grod * grdd).sum(-1, keepdim=True)
            perp = grod - proj * grdd
            q = torch.einsum("qj,qjk->qk", perp, M.detach())  # M^T perp
            beta_d = (proj / gd) * q
            beta_uv = torch.einsum("qk,qak->qa", beta_d, basis[pi])
            B = torch.cat([-q, beta_uv], -1) * (alpha_raw.detach() < ALPHA_MAX)[:, None].to(dt)  # [Q,5]
            ratio = ad[:, None] * B / (1 - ad)[:, None]
            S_excl = _segment_exclusive_cumsum(ratio, pi)
            geo = (B - S_excl)[:, None, :] * col.detach()[:, :, None]  # [Q,3,5]
            if dcol is not None:
                geo[..., :3] = geo[..., :3] + dcol.detach()
            dL = zeros(P, 3, 5).index_add(0, pi, wd[:, None, None] * geo)
            S = zeros(P, 5).index_add(0, pi, ratio)
            out["dL"] = dL - background[None, :, None] * (T.detach()[:, None, None] * S[:, None, :])
    return out


def finish_outputs(prep: PreparedView, *, rgb: Tensor, alpha: Tensor, depth_acc: Tensor, depthz_acc: Tensor,
                   dom_row: Tensor, dom_w: Tensor) -> Dict[str, Tensor]:
    """Turn accumulated sums into the public outputs (both backends): expected depths, original Gaussian ids."""
    dom_row = dom_row.long()
    if prep.ids.numel():
        dom_id = torch.where(dom_row >= 0, prep.ids[dom_row.clamp_min(0)], torch.full_like(dom_row, -1))
    else:
        dom_id = torch.full_like(dom_row, -1)
    covered = (alpha > 0).to(alpha.dtype)
    acc_a = alpha.clamp_min(1e-10)
    return {"rgb": rgb, "alpha": alpha, "depth": depth_acc / acc_a * covered, "depth_z": depthz_acc / acc_a * covered,
            "dominant_id": dom_id, "dominant_weight": dom_w}


def lists_to_rows(lists: TileLists, prep: PreparedView, n_gaussians: int) -> TileLists:
    """Tile lists over original Gaussian indices -> the same lists over ``prep``'s rows (order kept)."""
    dev = prep.ids.device
    row_of = torch.full((n_gaussians,), -1, dtype=torch.long, device=dev)
    row_of[prep.ids] = torch.arange(prep.ids.shape[0], device=dev)
    ids = lists.flatten_ids.to(device=dev, dtype=torch.long)
    if ids.numel() and (int(ids.min()) < 0 or int(ids.max()) >= n_gaussians):
        raise ValueError(f"tile lists name Gaussians outside [0, {n_gaussians})")
    rows = row_of[ids]
    if bool((rows < 0).any()):
        raise ValueError(f"{int((rows < 0).sum())} listed pairs name Gaussians that prepare_view culled (centre "
                         "nearer than near_plane or opacity < 1/255): the lists do not belong to this scene/camera")
    return TileLists(lists.tile_offsets.to(device=dev, dtype=torch.long), rows, lists.tiles_x, lists.tiles_y)


def render_torch(gaussians: Gaussians, camera: Camera, *, derivatives: bool = False, features: Optional[Tensor] = None,
                 sh_degree: Optional[int] = None, background: Optional[Tensor] = None, scale_eps: Optional[float] = None,
                 near_plane: float = 0.01, tangent: str = "camera", culling: str = "exact",
                 dirs_override: Optional[Tensor] = None, origins_override: Optional[Tensor] = None,
                 signature: bool = False, lists: Optional[TileLists] = None) -> Dict[str, Tensor]:
    """Reference render of one view. See ``plenoci_ns.render.render`` for the outputs.

    ``dirs_override`` [H,W,3] / ``origins_override`` [H,W,3] replace the pixel rays (leaf tensors for the
    autograd checks); tile lists and depth order still come from ``camera``. ``signature=True`` adds
    ``signature [H,W,4]``: per pixel, sums over the contributing pairs (count, ids, ids with alpha clamped at
    0.999, ids with a colour channel clamped at 0). L is smooth in the ray wherever it does not change; the
    finite-difference tests use it to exclude discontinuities (a pair crossing 1/255, the early stop, a clamp).

    ``lists`` replaces ``culling``: given tile lists over ORIGINAL Gaussian indices, in their order (e.g. gsplat's
    own lists from the CUDA pre-pass, ``gsplat_prepass.PreparedViews.lists_for``), so that the reference evaluates
    exactly the pairs the CUDA kernel does. Every listed Gaussian must survive ``prepare_view``'s culling (centre
    depth >= near_plane, opacity >= 1/255; gsplat's projection culls both).
    """
    H, W = camera.height, camera.width
    dt, dev = gaussians.dtype, gaussians.device
    cam = camera.to(device=dev, dtype=dt)
    bg = torch.zeros(3, dtype=dt, device=dev) if background is None else torch.as_tensor(background).to(dev, dt)
    prep = prepare_view(gaussians, cam, sh_degree=sh_degree, scale_eps=scale_eps, near_plane=near_plane,
                        with_color_grad=derivatives, features=features)
    scr = _Screen(prep)
    lists = tile_lists(prep, cam, culling=culling) if lists is None else lists_to_rows(lists, prep, len(gaussians))
    dirs = cam.ray_directions() if dirs_override is None else dirs_override
    basis = tangent_basis(dirs.detach(), cam, tangent) if derivatives else None
    F = 0 if features is None else features.shape[1]
    acc = {k: [] for k in ("rgb", "alpha", "depth", "depth_z", "dominant_row", "dominant_weight", "features", "dL",
                           "signature", "n_contrib")}
    pix_all = []
    ar = torch.arange(TILE_SIZE, device=dev)
    for ty in range(lists.tiles_y):
        for tx in range(lists.tiles_x):
            t = ty * lists.tiles_x + tx
            ii = ty * TILE_SIZE + ar
            jj = tx * TILE_SIZE + ar
            ii, jj = ii[ii < H], jj[jj < W]
            pix = (ii[:, None] * W + jj[None, :]).reshape(-1)
            rows = lists.flatten_ids[lists.tile_offsets[t]:lists.tile_offsets[t + 1]]
            d = dirs.reshape(-1, 3)[pix]
            o = None if origins_override is None else origins_override.reshape(-1, 3)[pix]
            b = None if basis is None else basis.reshape(-1, 2, 3)[pix]
            res = _blend_tile(prep, scr, rows, d, o, b, bg, derivatives, F > 0, signature=signature)
            pix_all.append(pix)
            for k, v in res.items():
                acc[k].append(v)
    pix = torch.cat(pix_all)

    def assemble(k, shape):
        vals = torch.cat(acc[k])
        out = torch.zeros((H * W,) + vals.shape[1:], dtype=vals.dtype, device=dev)
        out = out.index_copy(0, pix, vals)
        return out.reshape(shape)

    out = finish_outputs(prep, rgb=assemble("rgb", (H, W, 3)), alpha=assemble("alpha", (H, W, 1)),
                         depth_acc=assemble("depth", (H, W, 1)), depthz_acc=assemble("depth_z", (H, W, 1)),
                         dom_row=assemble("dominant_row", (H, W)), dom_w=assemble("dominant_weight", (H, W)))
    out["n_contrib"] = assemble("n_contrib", (H, W))
    if F:
        out["features"] = assemble("features", (H, W, F))
    if derivatives:
        out["dL"] = assemble("dL", (H, W, 3, 5))
        out["tangent_basis"] = basis
    if signature:
        out["signature"] = assemble("signature", (H, W, 4))
    return out
