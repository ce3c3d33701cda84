"""Flat-Gaussian building blocks for synthetic scenes (tests, demo): planes with a colour function, concatenation."""

from __future__ import annotations

import torch

from .gaussians import Gaussians
from .sh import C0


def plane_gaussians(size: float, n: int, color_fn, *, z: float = 0.0, center=(0.0, 0.0), opacity_logit: float = 6.0,
                    sh_rest=None, dtype=torch.float64) -> Gaussians:
    """A square of n x n flat Gaussians in the plane z = ``z``; ``color_fn(x, y) -> [.., 3]`` in [0,1] gives each
    Gaussian's colour (SH DC), ``sh_rest`` [K,3] (optional) the same view-dependent SH for all of them."""
    h = size / n
    t = (torch.arange(n, dtype=dtype) + 0.5) * h - size / 2
    X, Y = torch.meshgrid(t + center[0], t + center[1], indexing="ij")
    X, Y = X.reshape(-1), Y.reshape(-1)
    N = X.numel()
    means = torch.stack([X, Y, torch.full_like(X, z)], -1)
    quats = torch.tensor([1.0, 0, 0, 0], dtype=dtype).expand(N, 4).clone()
    scales = torch.log(torch.tensor([0.7 * h, 0.7 * h, 1e-3], dtype=dtype)).expand(N, 3).clone()
    opac = torch.full((N, 1), opacity_logit, dtype=dtype)
    rgb = color_fn(X, Y).to(dtype)
    dc = (rgb - 0.5) / C0
    if sh_rest is None:
        rest = torch.zeros(N, 0, 3, dtype=dtype)
    else:
        rest = torch.as_tensor(sh_rest, dtype=dtype).expand(N, -1, 3).clone()
    return Gaussians(means, quats, scales, opac, dc, rest)


def concat(*gs: Gaussians) -> Gaussians:
    K = max(g.features_rest.shape[1] for g in gs)

    def pad(r):
        return torch.cat([r, r.new_zeros(r.shape[0], K - r.shape[1], 3)], 1)

    return Gaussians(torch.cat([g.means for g in gs]), torch.cat([g.quats for g in gs]),
                     torch.cat([g.scales for g in gs]), torch.cat([g.opacities.reshape(-1, 1) for g in gs]),
                     torch.cat([g.features_dc for g in gs]), torch.cat([pad(g.features_rest) for g in gs]))


def checker(freq: float, c0=(0.15, 0.2, 0.25), c1=(0.9, 0.85, 0.7)):
    def f(x, y):
        k = ((torch.floor(x * freq) + torch.floor(y * freq)) % 2)[:, None]
        return torch.tensor(c0, dtype=x.dtype) * (1 - k) + torch.tensor(c1, dtype=x.dtype) * k
    return f


def uniform(c):
    return lambda x, y: torch.tensor(c, dtype=x.dtype).expand(x.shape[0], 3)
