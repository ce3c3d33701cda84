"""Random and synthetic scenes shared by the tests (built in code, nothing downloaded)."""

from __future__ import annotations

import math

import torch

from plenoci_ns.render import Camera, Gaussians


def random_scene(n: int = 200, *, sh_degree: int = 1, seed: int = 0, dtype=torch.float64, extent: float = 1.0,
                 scale_range=(-3.5, -1.5), opacity_range=(-1.0, 3.0), sh_rest_std: float = 0.3,
                 with_features: int = 0) -> Gaussians:
    """N random Gaussians in a cube of half-size ``extent`` around the origin."""
    g = torch.Generator().manual_seed(seed)
    K = (sh_degree + 1) ** 2 - 1
    means = (torch.rand(n, 3, generator=g, dtype=dtype) * 2 - 1) * extent
    quats = torch.randn(n, 4, generator=g, dtype=dtype)
    scales = torch.rand(n, 3, generator=g, dtype=dtype) * (scale_range[1] - scale_range[0]) + scale_range[0]
    opac = torch.rand(n, 1, generator=g, dtype=dtype) * (opacity_range[1] - opacity_range[0]) + opacity_range[0]
    dc = torch.randn(n, 3, generator=g, dtype=dtype) * 0.8
    rest = torch.randn(n, K, 3, generator=g, dtype=dtype) * sh_rest_std
    feats = torch.randn(n, with_features, generator=g, dtype=dtype) if with_features else None
    return Gaussians(means, quats, scales, opac, dc, rest, features=feats)


def orbit_camera(angle: float = 0.3, *, radius: float = 3.0, height: float = 0.8, width: int = 40, height_px: int = 30,
                 fov_deg: float = 50.0, dtype=torch.float64) -> Camera:
    eye = (radius * math.cos(angle), radius * math.sin(angle), height)
    return Camera.look_at(eye, (0.0, 0.0, 0.0), width=width, height=height_px, fov_deg=fov_deg, dtype=dtype)
