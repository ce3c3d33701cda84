"""The one random scene, camera and training loss of the renderer benchmarks (bench_render.py,
bench_cpu_backend.py, bench_cpu_ab.py).

Plain tensors and plain arguments only, so that bench_cpu_ab.py can build the same scene with two checkouts'
``plenoci_ns`` (the scene must not depend on the checkout under test)."""

from __future__ import annotations

import math
from typing import Dict

import torch

PARAMS = ("means", "quats", "scales", "opacities", "features_dc", "features_rest")
"""The Gaussians' parameter tensors, in the order of ``plenoci_ns.render.Gaussians``."""

CAMERA = dict(eye=(0.0, -1.0, 5.5), target=(0.0, 0.0, 0.0), up=(0.0, 1.0, 0.0), fov_deg=60.0)
"""``Camera.look_at`` arguments of the benchmark camera looking at :func:`scene_tensors`'s scene."""


def scene_tensors(n: int, seed: int = 0) -> Dict[str, torch.Tensor]:
    """n Gaussians in a 4 m box in front of the camera, sizes so that a 1M scene is not a solid wall, as the
    parameter tensors of ``Gaussians(**scene_tensors(n))`` (CPU, float32, SH degree 3)."""
    g = torch.Generator(device="cpu").manual_seed(seed)
    means = (torch.rand(n, 3, generator=g) * 2 - 1) * torch.tensor([2.0, 1.2, 2.0])
    quats = torch.randn(n, 4, generator=g)
    scales = math.log(0.02 * (200_000 / n) ** (1 / 3)) + torch.randn(n, 3, generator=g) * 0.3
    opac = torch.randn(n, 1, generator=g) * 1.5
    dc = torch.randn(n, 3, generator=g) * 0.5
    rest = torch.randn(n, 15, 3, generator=g) * 0.1
    return dict(means=means, quats=quats, scales=scales, opacities=opac, features_dc=dc, features_rest=rest)


def step_loss(out: Dict[str, torch.Tensor], target: torch.Tensor) -> torch.Tensor:
    """The benchmark training step's loss on a render's outputs: L1 to ``target`` plus small depth and alpha
    terms, so that every output's backward runs."""
    return (out["rgb"] - target).abs().mean() + 0.1 * out["depth_z"].mean() + 0.01 * out["alpha"].mean()
