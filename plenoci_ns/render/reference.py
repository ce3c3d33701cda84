"""Pure-PyTorch reference renderer: 3DGUT eval3d colours plus closed-form plenoptic derivatives (paper eq. 2).

Semantics (identical to gsplat 1.5.3 ``rasterization(..., with_ut=True, with_eval3d=True)``, see
dependencies.md and ``RasterizeToPixelsFromWorld3DGSFwd.cu``), per pixel ray (o, d), Gaussians front to back:

    M = S^-1 R^T,  gro = M (o - mu),  grd = normalize(M d)
    beta = -0.5 |grd x gro|^2                       (eq. 3/5: max response along the ray)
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
derivatives are computed without autograd. Work is done per 16x16 tile and in chunks of Gaussians carrying
transmittance across chunks, so memory stays bounded by ``tile pixels x chunk``.
"""

from __future__ import annotations

from typing import Dict, Optional

import torch
from torch import Tensor

from .camera import Camera, tangent_basis
from .sh import sh_colors
from .gaussians import Gaussians
from .intersect import ALPHA_MAX, ALPHA_THRESHOLD, T_MIN, TILE_SIZE, PreparedView, prepare_view, tile_lists

CHUNK = 1024


def _blend_tile(prep: PreparedView, rows: Tensor, dirs: Tensor, origins: Optional[Tensor], basis: Optional[Tensor],
                background: Tensor, derivatives: bool, want_features: bool, chunk: int = CHUNK,
                signature: bool = False) -> Dict[str, Tensor]:
    """Blend the prepared rows ``rows`` (front to back) for rays ``dirs`` [P,3].

    ``origins`` [P,3] gives every ray its own origin (used by the autograd checks); None uses the camera centre
    baked into ``prep`` (gro, colours). ``basis`` [P,2,3] are the (u, v) tangents when derivatives are wanted.
    """
    P = dirs.shape[0]
    dt, dev = dirs.dtype, dirs.device
    T = torch.ones(P, dtype=dt, device=dev)
    done = torch.zeros(P, dtype=torch.bool, device=dev)
    rgb = torch.zeros(P, 3, dtype=dt, device=dev)
    depth = torch.zeros(P, dtype=dt, device=dev)
    depth_z = torch.zeros(P, dtype=dt, device=dev)
    dom_w = torch.zeros(P, dtype=dt, device=dev)
    dom_row = torch.full((P,), -1, dtype=torch.long, device=dev)
    F = prep.features.shape[1] if (want_features and prep.features is not None) else 0
    feats = torch.zeros(P, F, dtype=dt, device=dev)
    sig = torch.zeros(P, 4, dtype=torch.float64, device=dev)
    if derivatives:
        S = torch.zeros(P, 5, dtype=dt, device=dev)  # running sum_j a'_j / (1 - alpha_j)
        dL = torch.zeros(P, 3, 5, dtype=dt, device=dev)
    for start in range(0, rows.shape[0], chunk):
        if bool(done.all()):
            break
        r = rows[start:start + chunk]
        n = r.shape[0]
        M = prep.M[r]  # [n,3,3]
        mu = prep.means[r]
        g = torch.einsum("njk,pk->pnj", M, dirs)  # M d  [P,n,3]
        gn = g.norm(dim=-1, keepdim=True)
        grd = g / gn
        if origins is None:
            gro = prep.gro[r][None].expand(P, n, 3)
            col = prep.colors[r][None]  # [1,n,3]
            dcol = None if prep.dc_do is None else prep.dc_do[r][None]
        else:
            # every ray its own origin (autograd checks): gro and colours per (ray, Gaussian)
            gro = torch.einsum("njk,pnk->pnj", M, origins[:, None, :] - mu[None])
            col, dcol = sh_colors(prep.shs[r][None].expand(P, n, -1, 3), mu[None] - origins[:, None, :],
                                  prep.sh_degree, with_grad=derivatives)
        cross = torch.linalg.cross(grd, gro, dim=-1)
        d2 = (cross * cross).sum(-1)
        alpha_raw = prep.opacity[r][None] * torch.exp(-0.5 * d2)
        alpha = alpha_raw.clamp_max(ALPHA_MAX)
        valid = (alpha >= ALPHA_THRESHOLD) & ~done[:, None]
        with torch.no_grad():
            a_nograd = torch.where(valid, alpha, torch.zeros_like(alpha))
            T_incl = T.detach()[:, None] * torch.cumprod(1 - a_nograd, dim=1)
            stop = valid & (T_incl <= T_MIN)
            inc = valid & (torch.cumsum(stop.to(torch.int32), dim=1) == 0)
        a = torch.where(inc, alpha, torch.zeros_like(alpha))
        one_minus = 1 - a
        Tloc = torch.cumprod(one_minus, dim=1)
        T_excl = T[:, None] * torch.cat([torch.ones_like(Tloc[:, :1]), Tloc[:, :-1]], dim=1)
        w = a * T_excl  # [P,n]
        rgb = rgb + (w[..., None] * col).sum(1)
        # depth: distance to the max-response point tau = -(gro . M d) / |M d|^2 (eq. 4, |d| = 1)
        tau = -(gro * g).sum(-1) / (gn[..., 0] ** 2)
        depth = depth + (w * tau).sum(1)
        depth_z = depth_z + (w * prep.z[r][None]).sum(1)
        if F:
            feats = feats + w @ prep.features[r]
        with torch.no_grad():
            wmax, arg = w.detach().max(dim=1)
            better = wmax > dom_w
            dom_w = torch.where(better, wmax, dom_w)
            dom_row = torch.where(better, r[arg], dom_row)
        if signature:  # which pairs contribute, which are clamped: changes mark discontinuities of L
            with torch.no_grad():
                rid = (r + 1).to(torch.float64)[None]
                incf = inc.to(torch.float64)
                sig[:, 0] += incf.sum(1)
                sig[:, 1] += (incf * rid).sum(1)
                sig[:, 2] += (incf * (alpha_raw >= ALPHA_MAX).to(torch.float64) * rid).sum(1)
                ccl = (prep.colors[r] <= 0).sum(-1).to(torch.float64)[None] if origins is None else (col <= 0).sum(-1).to(torch.float64)
                sig[:, 3] += (incf * ccl * rid).sum(1)
        if derivatives:
            with torch.no_grad():
                proj = (gro * grd).sum(-1, keepdim=True)
                perp = gro - proj * grd
                q = torch.einsum("pnj,njk->pnk", perp, M)  # M^T perp
                beta_o = -q
                beta_d = (proj / gn) * q
                beta_uv = torch.einsum("pnk,pak->pna", beta_d, basis)
                B = torch.cat([beta_o, beta_uv], dim=-1) * (alpha_raw < ALPHA_MAX)[..., None].to(dt)  # [P,n,5]
                aw = a.detach()
                ratio = aw[..., None] * B / (1 - aw)[..., None]
                S_excl = S[:, None, :] + torch.cumsum(ratio, dim=1) - ratio
                geo = (B - S_excl)[:, :, None, :] * col.detach()[..., None]  # [P,n,3,5]
                if dcol is not None:
                    geo[..., :3] = geo[..., :3] + dcol.detach()
                dL = dL + (w.detach()[..., None, None] * geo).sum(1)
                S = S + ratio.sum(1)
        T = T * Tloc[:, -1]
        done = done | stop.any(dim=1)
    rgb = rgb + T[:, None] * background[None]
    out = {"rgb": rgb, "alpha": 1 - T, "depth": depth, "depth_z": depth_z, "dominant_row": dom_row,
           "dominant_weight": dom_w, "features": feats}
    if signature:
        out["signature"] = sig
    if derivatives:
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


def render_torch(gaussians: Gaussians, camera: Camera, *, derivatives: bool = False, features: Optional[Tensor] = None,
                 sh_degree: Optional[int] = None, background: Optional[Tensor] = None, scale_eps: float = 0.0,
                 near_plane: float = 0.01, tangent: str = "camera",
                 dirs_override: Optional[Tensor] = None, origins_override: Optional[Tensor] = None,
                 chunk: int = CHUNK, signature: bool = False) -> Dict[str, Tensor]:
    """Reference render of one view. See ``plenoci_ns.render.render`` for the outputs.

    ``dirs_override`` [H,W,3] / ``origins_override`` [H,W,3] replace the pixel rays (leaf tensors for the
    autograd checks); tile lists and depth order still come from ``camera``. ``signature=True`` adds
    ``signature [H,W,4]``: per pixel, sums over the contributing pairs (count, ids, ids with alpha clamped at
    0.999, ids with a colour channel clamped at 0). L is smooth in the ray wherever it does not change; the
    finite-difference tests use it to exclude discontinuities (a pair crossing 1/255, the early stop, a clamp).
    """
    H, W = camera.height, camera.width
    dt, dev = gaussians.dtype, gaussians.device
    cam = camera.to(device=dev, dtype=dt)
    bg = torch.zeros(3, dtype=dt, device=dev) if background is None else torch.as_tensor(background).to(dev, dt)
    prep = prepare_view(gaussians, cam, sh_degree=sh_degree, scale_eps=scale_eps, near_plane=near_plane,
                        with_color_grad=derivatives, features=features)
    lists = tile_lists(prep, cam)
    dirs = cam.ray_directions() if dirs_override is None else dirs_override
    basis = tangent_basis(dirs.detach(), cam, tangent) if derivatives else None
    F = 0 if features is None else features.shape[1]
    acc = {k: [] for k in ("rgb", "alpha", "depth", "depth_z", "dominant_row", "dominant_weight", "features", "dL",
                           "signature")}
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
            res = _blend_tile(prep, rows, d, o, b, bg, derivatives, F > 0, chunk=chunk, signature=signature)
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
    if F:
        out["features"] = assemble("features", (H, W, F))
    if derivatives:
        out["dL"] = assemble("dL", (H, W, 3, 5))
        out["tangent_basis"] = basis
    if signature:
        out["signature"] = assemble("signature", (H, W, 4))
    return out
