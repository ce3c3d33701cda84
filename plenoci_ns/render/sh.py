"""Real spherical harmonics (degree 0-3) exactly as gsplat / nerfstudio evaluate them, with analytic gradients.

Colour of a Gaussian (paper sec. 3.2, following 3DGS): ``c = max(SH(v) + 0.5, 0)`` with ``v`` the unit vector
from the camera centre to the Gaussian centre. It does not depend on a pixel's ray direction, only on the ray
origin (through v), so ``(c)_x`` is the only non-zero colour derivative (eq. 2).
"""

from __future__ import annotations

from typing import Optional, Tuple

import torch
from torch import Tensor

#: degree-0 SH constant 1 / (2 sqrt(pi)): colour = features_dc * C0 + 0.5 (the one definition in the package)
C0 = 0.28209479177387814
_C0 = C0
_C1 = 0.48860251190292
_A2 = 0.5462742152960395
_B2 = -1.092548430592079
_C2a, _C2b = 0.9461746957575601, 0.3153915652525201
_D3 = -0.5900435899266435
_E3 = 1.445305721320277
_F3a, _F3b = 2.285228997322329, 0.4570457994644658
_G3a, _G3b = 1.865881662950577, 1.119528997770346


def num_bases(degree: int) -> int:
    return (degree + 1) ** 2


def sh_basis(degree: int, v: Tensor) -> Tensor:
    """[..., (degree+1)^2] basis values at unit directions ``v`` [..., 3] (gsplat's ordering and signs)."""
    if not 0 <= degree <= 3:
        raise ValueError(f"SH degree must be 0..3, got {degree}")
    x, y, z = v.unbind(-1)
    out = [torch.full_like(x, _C0)]
    if degree >= 1:
        out += [-_C1 * y, _C1 * z, -_C1 * x]
    if degree >= 2:
        out += [_A2 * 2 * x * y, _B2 * z * y, _C2a * z * z - _C2b, _B2 * z * x, _A2 * (x * x - y * y)]
    if degree >= 3:
        fC1, fS1 = x * x - y * y, 2 * x * y
        fC2, fS2 = x * fC1 - y * fS1, x * fS1 + y * fC1
        F = -_F3a * z * z + _F3b
        out += [_D3 * fS2, _E3 * z * fS1, F * y, z * (_G3a * z * z - _G3b), F * x, _E3 * z * fC1, _D3 * fC2]
    return torch.stack(out, -1)


def sh_basis_grad(degree: int, v: Tensor) -> Tensor:
    """[..., (degree+1)^2, 3] gradients of the basis polynomials w.r.t. (x, y, z) (v treated as free)."""
    x, y, z = v.unbind(-1)
    zero = torch.zeros_like(x)

    def g(a, b, c):
        return torch.stack(torch.broadcast_tensors(a, b, c), -1)

    out = [g(zero, zero, zero)]
    if degree >= 1:
        c1 = torch.full_like(x, _C1)
        out += [g(zero, -c1, zero), g(zero, zero, c1), g(-c1, zero, zero)]
    if degree >= 2:
        out += [g(2 * _A2 * y, 2 * _A2 * x, zero),
                g(zero, _B2 * z, _B2 * y),
                g(zero, zero, 2 * _C2a * z),
                g(_B2 * z, zero, _B2 * x),
                g(2 * _A2 * x, -2 * _A2 * y, zero)]
    if degree >= 3:
        F = -_F3a * z * z + _F3b
        dF = -2 * _F3a * z
        out += [g(_D3 * 6 * x * y, _D3 * 3 * (x * x - y * y), zero),
                g(_E3 * 2 * y * z, _E3 * 2 * x * z, _E3 * 2 * x * y),
                g(zero, F, dF * y),
                g(zero, zero, 3 * _G3a * z * z - _G3b),
                g(F, zero, dF * x),
                g(_E3 * 2 * x * z, -_E3 * 2 * y * z, _E3 * (x * x - y * y)),
                g(_D3 * 3 * (x * x - y * y), -_D3 * 6 * x * y, zero)]
    return torch.stack(out, -2)


def sh_colors(shs: Tensor, dirs: Tensor, degree: int, *, with_grad: bool = False) -> Tuple[Tensor, Optional[Tensor]]:
    """Splatfacto colours and, optionally, their derivative w.r.t. the camera origin.

    Args:
        shs: [..., K, 3] SH coefficients (DC first), K >= (degree+1)^2 (extra ones are ignored, as gsplat).
        dirs: [..., 3] un-normalised directions ``mean - origin``.
        degree: SH degree to evaluate.
        with_grad: also return ``dc/d(origin)`` [..., 3 (colour), 3 (x, y, z)].

    Returns:
        colors [..., 3] = max(SH(dirs/|dirs|) + 0.5, 0), and the derivative (zero where clamped) or None.
    """
    k = num_bases(degree)
    if shs.shape[-2] < k:
        raise ValueError(f"SH degree {degree} needs {k} coefficients, got {shs.shape[-2]}")
    shs = shs[..., :k, :]
    dist = dirs.norm(dim=-1, keepdim=True)
    v = dirs / dist
    raw = (sh_basis(degree, v)[..., None] * shs).sum(-2) + 0.5
    colors = raw.clamp_min(0.0)
    if not with_grad:
        return colors, None
    # G[ch, m] = sum_k coef_k[ch] * d b_k / d v_m   -> [..., 3, 3]
    G = torch.einsum("...kc,...km->...cm", shs, sh_basis_grad(degree, v))
    # d v / d dirs = (I - v v^T) / |dirs| ; d dirs / d origin = -I
    G_tan = G - (G * v[..., None, :]).sum(-1, keepdim=True) * v[..., None, :]
    dc_do = -G_tan / dist[..., None]
    dc_do = dc_do * (raw > 0).to(dc_do)[..., None]
    return colors, dc_do
