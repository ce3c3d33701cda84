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


from plenoci_ns.render.shapes import C0, checker, concat, plane_gaussians, uniform  # noqa: E402,F401


def plenoci_camera(width=64, height=48, dtype=torch.float64) -> Camera:
    return Camera.look_at((0.4, -1.6, 2.4), (0.0, 0.0, 0.0), width=width, height=height, fov_deg=45.0, dtype=dtype)


def lambertian_plane_scene(dtype=torch.float64) -> Gaussians:
    return plane_gaussians(3.0, 90, checker(2.0), dtype=dtype)


def occlusion_scene(dtype=torch.float64) -> Gaussians:
    back = plane_gaussians(3.0, 90, checker(3.0), dtype=dtype)
    front = plane_gaussians(0.9, 30, uniform((0.8, 0.3, 0.2)), z=0.7, dtype=dtype)
    return concat(back, front)


def specular_scene(dtype=torch.float64, strength: float = 1.0) -> Gaussians:
    g = torch.Generator().manual_seed(3)
    rest = torch.randn(15, 3, generator=g, dtype=dtype) * 0.6 * strength
    return plane_gaussians(3.0, 90, uniform((0.4, 0.4, 0.45)), sh_rest=rest, dtype=dtype)


def box_gaussians(center, size: float, color, n: int = 10, *, opacity_logit: float = 6.0, jitter: float = 0.0,
                  seed: int = 0, dtype=torch.float64) -> Gaussians:
    """A cube of side ``size`` made of 6 faces of n x n flat Gaussians (uniform ``color``)."""
    g = torch.Generator().manual_seed(seed)
    h = size / n
    t = (torch.arange(n, dtype=dtype) + 0.5) * h - size / 2
    U, V = torch.meshgrid(t, t, indexing="ij")
    U, V = U.reshape(-1), V.reshape(-1)
    half = torch.full_like(U, size / 2)
    faces = []
    # (points, quaternion wxyz rotating the flat z-axis onto the face normal)
    s2 = math.sqrt(0.5)
    for pts, q in (
        (torch.stack([U, V, half], -1), (1.0, 0, 0, 0)),
        (torch.stack([U, V, -half], -1), (1.0, 0, 0, 0)),
        (torch.stack([half, U, V], -1), (s2, 0, s2, 0)),
        (torch.stack([-half, U, V], -1), (s2, 0, s2, 0)),
        (torch.stack([U, half, V], -1), (s2, s2, 0, 0)),
        (torch.stack([U, -half, V], -1), (s2, s2, 0, 0)),
    ):
        faces.append((pts, torch.tensor(q, dtype=dtype).expand(pts.shape[0], 4)))
    means = torch.cat([f[0] for f in faces]) + torch.as_tensor(center, dtype=dtype)
    if jitter:
        means = means + torch.randn(means.shape, generator=g, dtype=dtype) * jitter * h
    quats = torch.cat([f[1] for f in faces]).clone()
    N = means.shape[0]
    scales = torch.log(torch.tensor([0.75 * h, 0.75 * h, 1e-3], dtype=dtype)).expand(N, 3).clone()
    dc = ((torch.as_tensor(color, dtype=dtype) - 0.5) / C0).expand(N, 3).clone()
    return Gaussians(means, quats, scales, torch.full((N, 1), opacity_logit, dtype=dtype), dc,
                     torch.zeros(N, 0, 3, dtype=dtype))


def with_instances(parts, ids) -> Gaussians:
    """Concatenate parts, giving part k the instance id ids[k]."""
    g = concat(*parts)
    inst = torch.cat([torch.full((len(p),), int(i), dtype=torch.long) for p, i in zip(parts, ids)])
    return Gaussians(g.means, g.quats, g.scales, g.opacities, g.features_dc, g.features_rest, instance_ids=inst)


def change_scene(*, box_a=(-0.5, 0.0, 0.2), color_b=(0.85, 0.15, 0.1), n_plane: int = 60, jitter: float = 0.0,
                 seed: int = 0, dtype=torch.float32) -> Gaussians:
    """Table-top: checker plane (instance 0), grey-green box A (instance 1), box B (instance 2, colour color_b)."""
    plane = plane_gaussians(3.0, n_plane, checker(2.0), dtype=dtype)
    if jitter:
        gg = torch.Generator().manual_seed(seed + 100)
        plane.means[:, :2] += torch.randn(len(plane), 2, generator=gg, dtype=dtype) * jitter * 3.0 / n_plane
    a = box_gaussians(box_a, 0.4, (0.3, 0.6, 0.35), 10, jitter=jitter, seed=seed + 1, dtype=dtype)
    b = box_gaussians((0.5, 0.3, 0.2), 0.4, color_b, 10, jitter=jitter, seed=seed + 2, dtype=dtype)
    return with_instances([plane, a, b], [0, 1, 2])


def ring_cameras(n: int, *, radius: float = 2.6, height: float = 1.8, phase: float = 0.0, width: int = 64,
                 height_px: int = 48, dtype=torch.float32):
    return [Camera.look_at((radius * math.cos(phase + 2 * math.pi * k / n), radius * math.sin(phase + 2 * math.pi * k / n),
                            height), (0.0, 0.0, 0.1), width=width, height=height_px, fov_deg=50.0, dtype=dtype)
            for k in range(n)]
